"""Table 3: fault tolerance on the source's gap-sensor failure (package docstring, section 3).

The false-alarm half of the section is :mod:`baselines.report.false_alarms`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.report.false_alarms import format_false_alarms
from baselines.report.markdown import fmt_num, md_table
from baselines.report.runner import CONTROLLERS, ReportError, Runner
from maglev_gym.evaluation import EpisodeRecord

__all__ = ["FAILURE_SCENARIOS", "max_deviation_after_onset"]

FAILURE_SCENARIOS: dict[str, str] = {
    "paper-gap-failure-gradient": "nominal-gradient",
    "paper-gap-failure-rough": "nominal-rough",
}
"""Source's fault scenario -> its fault-free counterpart (same track)."""


def max_deviation_after_onset(faulty: EpisodeRecord, fault_free: EpisodeRecord) -> float:
    """Largest ``|G_faulty - G_fault-free|`` [m] over the common samples at ``t >= onset``.

    Raises:
        ReportError: the records have different time grids.
    """
    n = min(faulty.t.size, fault_free.t.size)
    if not np.allclose(faulty.t[:n], fault_free.t[:n]):
        raise ReportError("records have different time grids")
    mask = faulty.t[:n] >= faulty.fault_onset
    if not mask.any():
        return math.nan
    return float(np.max(np.abs(faulty.gap[:n][mask] - fault_free.gap[:n][mask])))


def fault_tolerance_rows(runner: Runner, seeds: list[int]) -> list[dict[str, Any]]:
    rows = []
    for sc_fault, sc_free in FAILURE_SCENARIOS.items():
        for ctrl in CONTROLLERS:
            res, recs = runner.run(ctrl, sc_fault, seeds, keep=True)
            _, free = runner.run(ctrl, sc_free, seeds, keep=True)
            dev = [max_deviation_after_onset(recs[s], free[s]) for s in seeds]
            delays = [r["detection_delay"] for r in res["per_seed"]]
            d = np.asarray([x for x in delays if x is not None and math.isfinite(x)])
            reasons: dict[str, int] = {}
            for r in res["per_seed"]:
                reason = r["termination_reason"] or ("survived" if r["survived"] else "?")
                reasons[reason] = reasons.get(reason, 0) + 1
            m = res["metrics"]
            rows.append({
                "scenario": sc_fault, "fault_free_scenario": sc_free, "controller": ctrl,
                "n_seeds": len(seeds), "survived": m["survived"],
                "detection_delay_mean": m["detection_delay"],
                "detection_delay_min": float(d.min()) if d.size else math.nan,
                "detection_delay_max": float(d.max()) if d.size else math.nan,
                "detected": int(d.size) if m["isolation_correct"] is not None else None,
                "isolation_correct": m["isolation_correct"],
                "max_dev_mean": float(np.mean(dev)), "max_dev_max": float(np.max(dev)),
                "max_dev_per_seed": dev, "outcomes": reasons,
            })
    return rows


def format_fault_tolerance(rows: list[dict[str, Any]], fa: dict[str, Any]) -> str:
    head = ["scenario", "controller", "survived", "detection delay [ms] mean (min-max)",
            "isolation correct", "max abs(G - G_fault-free) after onset [mm] mean (max)",
            "outcomes"]
    body = []
    for r in rows:
        if r["isolation_correct"] is None:
            delay, iso = "- (no FDI)", "-"
        elif r["detected"] == 0:
            delay, iso = "missed", fmt_num(r["isolation_correct"], 2)
        else:
            delay = (f"{fmt_num(r['detection_delay_mean'] * 1e3)} "
                     f"({fmt_num(r['detection_delay_min'] * 1e3)}-"
                     f"{fmt_num(r['detection_delay_max'] * 1e3)})")
            if r["detected"] < r["n_seeds"]:
                delay += f", {r['n_seeds'] - r['detected']} missed"
            iso = f"{r['isolation_correct']:.2f}"
        out = ", ".join(f"{k}: {v}" for k, v in sorted(r["outcomes"].items()))
        body.append([f"`{r['scenario']}`", r["controller"], f"{r['survived']:.2f}", delay, iso,
                     f"{fmt_num(r['max_dev_mean'] * 1e3)} "
                     f"({fmt_num(r['max_dev_max'] * 1e3)})", out])
    n = rows[0]["n_seeds"]
    lines = [
        "### 3. Fault tolerance: the source's gap-sensor failure (docs/model.md §8.4)",
        "",
        f"At t = 1 s the gap sensor reads coloured noise around 0 m. Seeds 0..{n - 1}. "
        "Detection delay: first alarm at or after the onset; isolation correct: the gap "
        "sensor isolated at the end of the episode (`maglev_gym.evaluation.metrics`). The "
        "deviation "
        "compares the true gap after the onset with the same controller's run on the "
        "fault-free scenario with the same track and seed (identical rail and sensor noise "
        "up to the onset); for a lost suspension it stops at the termination.",
        "",
        md_table(head, body, "llrrrrl"),
        "",
        *format_false_alarms(fa),
    ]
    return "\n".join(lines)
