"""Table 4: the whole catalogue (package docstring, section 4)."""

from __future__ import annotations

from typing import Any

from baselines.report.markdown import fmt_num, md_table
from baselines.report.runner import CONTROLLERS, Runner

_CAT_KEYS: tuple[tuple[str, str, float], ...] = (
    ("survived", "survived", 1.0), ("zddot_rms", "zddot_rms [m/s^2]", 1.0),
    ("gap_rms", "gap_rms [mm]", 1e3), ("gap_peak", "gap_peak [mm]", 1e3),
    ("u_peak", "u_peak [V]", 1.0), ("detection_delay", "detection_delay [ms]", 1e3),
    ("isolation_correct", "isolation_correct", 1.0),
)


def catalogue_rows(runner: Runner, scenarios: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    out = []
    for i, sc in enumerate(scenarios):
        runner.log(f"[catalogue {i + 1}/{len(scenarios)}] {sc}")
        for ctrl in CONTROLLERS:
            out.append(runner.run(ctrl, sc, seeds)[0])
    return out


def format_catalogue(results: list[dict[str, Any]]) -> str:
    head = ["scenario", "controller"] + [h for _, h, _ in _CAT_KEYS]
    body = []
    for r in results:
        m = r["metrics"]
        cells = [f"`{r['scenario']}`", r["policy"]]
        for key, _, sc in _CAT_KEYS:
            v = m.get(key)
            if key in ("survived", "isolation_correct"):
                cell = "-" if v is None else f"{v:.2f}"
            else:
                cell = fmt_num(None if v is None else v * sc)
            n_key = m.get("n_per_figure", {}).get(key)
            if cell != "-" and n_key is not None and n_key < m["n_seeds"]:
                cell += f" ({n_key})"  # the mean of fewer than all seeds
            cells.append(cell)
        body.append(cells)
    n = results[0]["metrics"]["n_seeds"] if results else 0
    lines = [
        "### 4. Whole catalogue",
        "",
        f"Means over seeds 0..{n - 1} (`baselines.evaluate.evaluate`, definitions in "
        "`maglev_gym.evaluation.metrics`; RMS after the start-up transient; survived and "
        "isolation_correct are fractions of seeds; detection_delay is the mean over the "
        "seeds where the alarm sounded, '-' when it never did or there is no FDI; "
        "`mean (n)`: only n seeds stand behind the mean, the others lost before its window). "
        "Environment defaults (sensor noise on). Fault-free rows: seeds 0..127 are the FDI's "
        "calibration seeds, so their false-alarm figures are in-sample (see table 3 for "
        "fresh seeds).",
        "",
        md_table(head, body, "ll" + "r" * len(_CAT_KEYS)),
    ]
    return "\n".join(lines)

