"""Learning curves and time traces: ``python -m training.rl figures``.

* ``learning_curves.png``: the val-split benchmark metrics (survival, ``zddot_rms``,
  ``gap_peak``) against env steps, one line per run (``evaluations.json``);
* ``time_trace.png``: the learned policy beside its baseline on the same scenario and
  seed (true gap deviation, carriage acceleration, coil voltage).

``python -m training.rl figures --run results/rl/ppo-residual --run ... --policy
ppo-residual --baseline paper-ftc --scenario nominal-rough --seed 0 --out docs/figures``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from maglev_gym.evaluation import make_policy, policy_label, rollout
from maglev_gym.io import atomic_path

__all__ = ["learning_curves", "time_trace", "main"]


def learning_curves(runs: list[Path], out: Path) -> Path:
    """One figure, three panels: val survival, zddot_rms, gap_peak against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for run in runs:
        ev = json.loads((Path(run) / "evaluations.json").read_text())["evaluations"]
        x = np.array([e["timesteps"] for e in ev]) / 1e6
        for ax, key, scale in zip(axes, ("survived", "zddot_rms", "gap_peak"), (1, 1, 1e3),
                                  strict=True):
            y = np.array([np.nan if e["metrics"][key] is None else e["metrics"][key]
                          for e in ev], dtype=float) * scale
            ax.plot(x, y, marker=".", label=Path(run).name)
    for ax, title in zip(axes, ("val survival", "val zddot_rms [m/s²]", "val gap_peak [mm]"),
                         strict=True):
        ax.set_title(title)
        ax.set_xlabel("env steps [M]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return out


def time_trace(policies: list[str], scenario: str, seed: int, out: Path,
               window: tuple[float, float] = (1.0, 2.0)) -> Path:
    """Gap deviation, acceleration and voltage of each policy on one episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for spec in policies:
        rec = rollout(make_policy(spec), scenario, seed, record_signals=False)
        m = rec.metrics()
        sel = (rec.t >= window[0]) & (rec.t <= window[1])
        lab = f"{policy_label(spec)} (zddot_rms {m['zddot_rms']:.3f})"
        axes[0].plot(rec.t[sel], 1e3 * rec.gap_deviation[sel], lw=0.8, label=lab)
        axes[1].plot(rec.t[sel], rec.zddot[sel], lw=0.6, label=lab)
        axes[2].plot(rec.t[sel], rec.voltage[sel], lw=0.6, label=lab)
    for ax, yl in zip(axes, ("G - G_o [mm]", "zddot [m/s²]", "u [V]"), strict=True):
        ax.set_ylabel(yl)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{scenario}, seed {seed}")
    axes[2].set_xlabel("t [s]")
    fig.tight_layout()
    with atomic_path(out, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    """CLI (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m training.rl figures")
    p.add_argument("--run", action="append", default=[], help="run directory (repeatable)")
    p.add_argument("--policy", action="append", default=[], help="policy spec (repeatable)")
    p.add_argument("--baseline", default="paper-ftc")
    p.add_argument("--scenario", default="nominal-rough")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="docs/figures")
    a = p.parse_args(argv)
    out = Path(a.out)
    if a.run:
        print(learning_curves([Path(r) for r in a.run], out / "rl_learning_curves.png"))
    if a.policy:
        print(time_trace([a.baseline, *a.policy], a.scenario, a.seed,
                         out / f"rl_time_trace_{a.scenario}.png"))
    return 0
