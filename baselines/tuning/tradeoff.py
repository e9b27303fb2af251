"""What the inner-bandwidth bound costs in noise-driven voltage: :func:`tradeoff`.

A two-objective NSGA-II (the settings of :func:`baselines.tuning.algorithm.make_algorithm`)
over the same five gains: **maximise the inner (flux) loop crossover** and
**minimise** ``u_noise_rms``, subject to every other constraint of
:class:`~baselines.tuning.controller_problem.ControllerProblem` (stability,
Table I, the 100 Hz upper side of the inner band), but neither the 50 Hz
lower side nor the 25 V noise bound. Its front is the least noise voltage
any design needs for a given inner crossover; the figure draws it with the
50 Hz bound, the 25 V limit, the published design and, from a run folder, the
selected and the all-bounds least-infeasible design.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from pymoo.core.problem import Problem
from pymoo.optimize import minimize

from baselines.controllers import PAPER_GAINS
from baselines.tuning.algorithm import make_algorithm
from baselines.tuning.controller_problem import BIG, CONSTRAINT_NAMES, ControllerProblem
from maglev_gym.io import atomic_write_bytes, write_json

__all__ = ["TRADEOFF_FREE", "TradeoffProblem", "tradeoff", "plot_tradeoff"]

TRADEOFF_FREE: tuple[str, ...] = ("inner_bandwidth_low", "u_noise_rms")
"""Constraints left out of the trade-off problem (they are its two objectives)."""


class TradeoffProblem(Problem):
    """``(u_noise_rms, -inner_crossover_hz)``, minimised, under the other constraints."""

    def __init__(self, base: ControllerProblem | None = None) -> None:
        self.base = base or ControllerProblem()
        self.mask = np.array([n not in TRADEOFF_FREE for n in CONSTRAINT_NAMES])
        super().__init__(n_var=5, n_obj=2, n_ieq_constr=int(self.mask.sum()),
                         xl=self.base.xl, xu=self.base.xu)

    def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        figs = self.base.figures(x)
        u = np.asarray(figs["u_noise_rms"], dtype=float)
        f = np.asarray(figs["inner_crossover_hz"], dtype=float)
        out["F"] = np.stack([np.where(np.isfinite(u), np.minimum(u, BIG), BIG),
                             np.where(np.isfinite(f), -f, 0.0)], axis=1)
        out["G"] = figs["G_all"][:, self.mask]


def _at(front_u: np.ndarray, front_f: np.ndarray, u_max: float, f_min: float
        ) -> dict[str, float | None]:
    ok_u = front_u < u_max
    ok_f = front_f > f_min
    return {"max_inner_crossover_hz_within_u_noise_max":
            float(front_f[ok_u].max()) if ok_u.any() else None,
            "min_u_noise_rms_for_inner_bw_min":
            float(front_u[ok_f].min()) if ok_f.any() else None}


def tradeoff(out_dir: str | Path, pop_size: int = 60, n_gen: int = 200, seed: int = 0,
             problem: ControllerProblem | None = None) -> dict[str, Any]:
    """Run the trade-off front and write ``tradeoff.json`` and ``tradeoff.png`` in ``out_dir``.

    Returns:
        The ``tradeoff.json`` dict: the front (gains, ``u_noise_rms``,
        ``inner_crossover_hz``), the largest crossover within ``u_noise_max``
        and the least noise voltage that meets ``inner_bw_min``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    tp = TradeoffProblem(problem)
    res = minimize(tp, make_algorithm(pop_size, 5), ("n_gen", n_gen), seed=seed, verbose=False)
    opt = res.opt if res.opt is not None else res.pop  # None: no feasible design found
    X = np.asarray(opt.get("X"), dtype=float).reshape(len(opt), -1)
    F = np.asarray(opt.get("F"), dtype=float).reshape(len(opt), -1)
    feas = np.asarray(opt.get("CV"), dtype=float).reshape(-1) <= 0
    X, F = X[feas], F[feas]
    order = np.argsort(F[:, 0])
    X, F = X[order], F[order]
    req = tp.base.requirements
    rows = tp.base.rows(X) if len(X) else []
    front = [{"gains": {k: r[k] for k in ("G_i", "t_i", "G_p", "k", "tau")},
              **{k: r[k] for k in ("u_noise_rms", "inner_crossover_hz", "zddot_rms", "i_rms")}}
             for r in rows]
    fu = np.array([r["u_noise_rms"] for r in front])
    ff = np.array([r["inner_crossover_hz"] for r in front])
    pub = tp.base.rows(tp.base.x_from_gains(PAPER_GAINS))[0]
    result = {"objectives": ["u_noise_rms (min)", "inner_crossover_hz (max)"],
              "constraints": [n for n, m in zip(CONSTRAINT_NAMES, tp.mask, strict=True) if m],
              "free": list(TRADEOFF_FREE), "pop_size": pop_size, "n_gen": n_gen, "seed": seed,
              "u_noise_max": req.u_noise_max, "inner_bw_min": req.inner_bw_min,
              **_at(fu, ff, req.u_noise_max, req.inner_bw_min),
              "published": {k: pub[k] for k in ("u_noise_rms", "inner_crossover_hz")},
              "n_front": len(front), "front": front}
    result["bound_met_together"] = result["min_u_noise_rms_for_inner_bw_min"] is not None and (
        result["min_u_noise_rms_for_inner_bw_min"] < req.u_noise_max)
    marks = {"published (eq. 19)": result["published"]}
    for name, path in (("selected", out / "selected.json"),
                       ("all-bounds least-infeasible", out / "all-bounds" / "selected.json")):
        if path.is_file():
            d = json.loads(path.read_text())
            marks[name] = {k: d[k] for k in ("u_noise_rms", "inner_crossover_hz")}
    result["marked"] = marks
    result["png"] = str(plot_tradeoff(fu, ff, marks, req, out / "tradeoff.png"))
    result["wall_s"] = time.perf_counter() - t0
    write_json(result, out / "tradeoff.json")
    return result


def plot_tradeoff(fu: np.ndarray, ff: np.ndarray, marks: dict[str, dict[str, float]],
                  req: Any, path: Path) -> Path:
    """Inner crossover [Hz] against ``u_noise_rms`` [V] (atomic PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=110)
    ax.plot(fu, ff, "o-", ms=3.5, lw=1, color="C0",
            label=f"front: least u_noise_rms per inner crossover ({len(fu)} designs;\n"
                  "every other bound met)")
    ax.axhline(req.inner_bw_min, color="C3", ls="--", lw=1,
               label=f"inner bandwidth bound {req.inner_bw_min:g} Hz")
    ax.axvline(req.u_noise_max, color="C2", ls="--", lw=1,
               label=f"noise voltage limit {req.u_noise_max:g} V rms")
    left = 0.7 * min([float(np.min(fu, initial=req.u_noise_max))]
                     + [m["u_noise_rms"] for m in marks.values()])
    ax.fill_between([left, req.u_noise_max], req.inner_bw_min, req.inner_bw_max, color="C2",
                    alpha=0.12, lw=0, label="both bounds met")
    styles = {"published (eq. 19)": ("*", "red", 220), "selected": ("o", "k", 90),
              "all-bounds least-infeasible": ("D", "C1", 60)}
    for name, m in marks.items():
        mk, c, s = styles.get(name, ("s", "C4", 60))
        ax.scatter([m["u_noise_rms"]], [m["inner_crossover_hz"]], marker=mk, s=s, c=c,
                   edgecolors="k", zorder=5,
                   label=f"{name}: {m['u_noise_rms']:.1f} V, {m['inner_crossover_hz']:.1f} Hz")
    ax.set_xscale("log")
    ax.set_xlim(left=left)
    ax.set_xlabel("u_noise_rms: control voltage from the sensor noise [V rms]")
    ax.set_ylabel("inner (flux) loop crossover [Hz]")
    ax.set_title("What the inner-bandwidth bound costs in noise voltage", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", framealpha=0.9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
