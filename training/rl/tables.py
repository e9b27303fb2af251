"""The RL pages' tables, rendered from result files (``docs/rl.md``).

Each function takes what :mod:`maglev_gym.docs_tables` loads for its block (a record of
a command's JSON, or the shipped models' cards) and returns Markdown. Policies, models and
scenarios are whatever the files hold, in their order.
"""

from __future__ import annotations

import math
from typing import Any

from training.rl.goals import U_SPAN

__all__ = ["sb3_speed", "models", "goals"]

GAP_RMS_MAX = 5e-3
"""Table I's gap RMS limit [m] on ``nominal-gradient``."""
GAP_PEAK_MAX = 7.5e-3
"""Table I's gap peak limit [m] on ``nominal-gradient``."""
RIDE_GOAL = 0.30
"""The ride-quality goal on ``nominal-rough`` [m/s²]."""
SURVIVAL_GOAL = 0.9
"""The survival goal with +10 % payload and ``R_factor`` 1.3."""


def _result(data: dict[str, Any]) -> Any:
    return data.get("result", data) if isinstance(data, dict) else data


def _f(v: Any, fmt: str = ".3f") -> str:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return "-"
    return format(v, fmt)


def _k(v: float) -> str:
    return f"{v / 1e3:.0f}k" if v >= 1e4 else f"{v / 1e3:.1f}k"


def sb3_speed(data: dict[str, Any]) -> str:
    """``benchmarks/sb3_throughput.py --json``: the adapter against ``make_vec_env``."""
    res = _result(data)
    lines = ["| n_envs | predict + step, adapter [steps/s] | predict + step, `make_vec_env` "
             "[steps/s] | ratio | PPO, adapter [fps] | PPO, `make_vec_env` [fps] | ratio |",
             "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in res["rows"]:
        lines.append(f"| {r['n_envs']} | {_k(r['adapter_collect'])} | {_k(r['dummy_collect'])} | "
                     f"x{r['collect_ratio']:.1f} | {_k(r['adapter_ppo'])} | {_k(r['dummy_ppo'])} "
                     f"| x{r['ppo_ratio']:.1f} |")
    cp = res.get("cartpole_64")
    prov = data.get("provenance") or {}
    tail = []
    if cp:
        tail.append(f"In the same run, `CartPole-v1` through `make_vec_env` at 64 envs gave "
                    f"{_k(cp['collect'])} steps/s and {_k(cp['ppo'])} PPO fps.")
    if "load_before" in prov:
        tail.append(f"torch {res.get('threads')} thread(s), {res.get('seconds')} s per figure; "
                    f"load average {prov['load_before']} before, {prov.get('load_after')} after.")
    return "\n".join(lines + ([""] + [" ".join(tail)] if tail else []))


def models(cards: dict[str, dict[str, Any]]) -> str:
    """The shipped models, one row per ``training/rl/models/<name>/card.json``."""
    lines = ["| name | trained by | residual on | trained [steps] | wall time [min] | best val "
             "at [steps] | val: survived / zddot_rms [m/s²] (episodes) | test: survived / "
             "zddot_rms [m/s²] (episodes) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for c in cards.values():
        pipe = c.get("pipeline") or {}
        res = pipe.get("residual")
        on = f"`{res}` ({pipe.get('authority'):g} V)" if res else \
            f"none: end-to-end ({pipe.get('u_span', U_SPAN):g} V)"
        wall = c.get("train_wall_s")
        cells = [f"`{c['name']}`", str(c.get("trained_by", "-")), on,
                 f"{c.get('timesteps_trained', 0) / 1e6:.2f} M",
                 _f(None if wall is None else wall / 60.0, ".1f"),
                 f"{c['best_at_timesteps']:,}" if c.get("best_at_timesteps") is not None else "-"]
        for part in ("val", "test"):
            v = c.get(part) or {}
            cells.append(f"{_f(v.get('survived'), '.2f')} / {_f(v.get('zddot_rms'))} "
                         f"({v.get('episodes', '-')})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _met(ok: bool) -> str:
    return "met" if ok else "**missed**"


def _goal_cells(g: dict[str, Any]) -> list[str]:
    r, t, n = g["ride"], g["table1"], g["seeds"]
    z, zb = r["zddot_rms"], r["baseline_zddot_rms"]
    cells = [f"{_met(z <= RIDE_GOAL)}: {z:.3f} (baseline {zb:.3f}, {100 * (z / zb - 1):+.0f} %)",
             f"{_met(r['seeds_lower_than_baseline'] == n)}: {r['seeds_lower_than_baseline']}/{n}"]
    ok = t["gradient_gap_rms_max"] < GAP_RMS_MAX and t["gradient_gap_peak_max"] < GAP_PEAK_MAX
    cells.append(f"{_met(ok)}: max {1e3 * t['gradient_gap_rms_max']:.2f} / "
                 f"{1e3 * t['gradient_gap_peak_max']:.2f} mm (peak mean "
                 f"{1e3 * t['gradient_gap_peak_mean']:.2f})")
    cells.append(f"{_met(t['u_peak_max'] < U_SPAN)}: max {t['u_peak_max']:.0f} V")
    worse = [c for c in g["catalogue"] if c["policy"] < c["baseline"]]
    text = "; ".join(f"`{c['scenario']}` {c['policy']:.2f} against {c['baseline']:.2f}"
                     for c in worse)
    cells.append(f"{_met(not worse)}: " + (text if worse else
                                            f"equal or higher on all {len(g['catalogue'])}"))
    rob = g["robustness"]
    cells.append(f"{_met(all(c['policy'] >= SURVIVAL_GOAL for c in rob))}: "
                 + " / ".join(f"{100 * c['policy']:.0f} %" for c in rob)
                 + " (baseline " + " / ".join(f"{100 * c['baseline']:.0f} %" for c in rob) + ")")
    return cells


def goals(records: dict[str, dict[str, Any]]) -> str:
    """``python -m training.rl goals --out``: one column per policy (against its baseline)."""
    gs = [_result(r) for r in records.values()]
    rows = [f"`nominal-rough` zddot_rms <= {RIDE_GOAL:.2f} m/s²",
            "lower zddot_rms than the baseline on every seed",
            f"Table I on `nominal-gradient`: gap RMS < {1e3 * GAP_RMS_MAX:g} mm, peak < "
            f"{1e3 * GAP_PEAK_MAX:g} mm",
            f"no amplifier saturation (`u_peak` < {U_SPAN:g} V, nominal scenarios)",
            "catalogue survival >= the baseline's on every scenario",
            f"+10 % payload and R 1.3 (rough / gradient / both): survival >= "
            f"{100 * SURVIVAL_GOAL:.0f} %"]
    cols = [_goal_cells(g) for g in gs]
    seeds = sorted({g["seeds"] for g in gs})
    lines = [f"Seeds 0..{seeds[-1] - 1} of each scenario." if len(seeds) == 1 else "", "",
             "| goal | " + " | ".join(f"`{g['policy']}` (against `{g['baseline']}`)"
                                     for g in gs) + " |",
             "| --- |" + " --- |" * len(gs)]
    for i, name in enumerate(rows):
        lines.append(f"| {name} | " + " | ".join(c[i] for c in cols) + " |")
    return "\n".join(lines).lstrip("\n")
