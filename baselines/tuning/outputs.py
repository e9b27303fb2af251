"""What a tuning run leaves in its folder (atomic writes through :mod:`maglev_gym.io`).

**Outputs** (:func:`write_outputs`, in ``<out>``): ``pareto.csv`` and
``pareto.json`` (the final non-dominated set, feasible designs only when any
exists, else pymoo's least-infeasible design), ``selected.json``,
``hypervolume.json``, ``history.json``, ``front.png``, ``config.json``.
Also ``summary.json`` (:func:`write_outputs`'s return value) and, for the
controller with ``check_seeds > 0``, ``selection_check.json``: every design the
nonlinear-env check (:mod:`baselines.tuning.deploy`) ran on, in selection
order, and the one selected.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pymoo.core.population import Population

from baselines.controllers import GAIN_FIELDS, PAPER_GAINS, ClassicalGains
from baselines.tuning.algorithm import PM_ETA, SBX_ETA, SBX_PROB, RunResult
from baselines.tuning.controller_problem import (
    CONTROLLER_OBJECTIVES,
    published_row,
    requirement_table,
)
from baselines.tuning.kalman_problem import W_FIELDS
from baselines.tuning.selection import (
    hypervolume,
    objective_names,
    reference_meaning,
    reference_point,
    select_controller,
    select_kalman,
)
from maglev_gym.io import atomic_write_bytes, atomic_write_text, to_jsonable, write_json

__all__ = [
    "write_csv",
    "write_outputs",
    "plot_front",
    "log",
    "gains_of",
    "population_from",
]


def write_csv(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Rows of scalars as CSV (non-scalar values JSON-encoded), atomically."""
    keys: list[str] = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (json.dumps(to_jsonable(v)) if isinstance(v, (list, dict)) else v)
                    for k, v in r.items()})
    return atomic_write_text(path, buf.getvalue())


def _front_rows(problem: Any, result: RunResult) -> list[dict[str, Any]]:
    order = np.lexsort(result.F.T[::-1]) if result.F.ndim == 2 else np.arange(len(result.X))
    X = result.X[order]
    rows = problem.rows(X)
    for r, x in zip(rows, X, strict=True):
        r["x"] = [float(v) for v in x]
    return rows


def write_outputs(problem: Any, result: RunResult, out_dir: str | Path,
                  extra: dict[str, Any] | None = None, check_seeds: int = 0
                  ) -> dict[str, Any]:
    """Write the Pareto set, selection, hypervolume, history, config and front plot.

    ``check_seeds > 0`` (controller): the selected design is the first in the
    selection order that passes :func:`baselines.tuning.deploy.nonlinear_check`
    (``check_seeds`` seeds per scenario); with none passing, the linear rule's
    design, marked as failing. ``extra["fallback"]`` (from the command line)
    is copied into ``selected.json`` and the summary.

    Returns:
        The summary dict (also ``summary.json``): selected design, hypervolume,
        feasibility counts, wall time.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = _front_rows(problem, result)
    kind = problem.describe()["kind"]
    ref = reference_point(problem)
    feas_F = np.array([[r[k] for k in objective_names(kind)] for r in rows if r["feasible"]])
    hv_raw, hv_n = hypervolume(feas_F, ref) if feas_F.size else (0.0, 0.0)
    config = {"problem": problem.describe(), "pop_size": extra.get("pop_size") if extra else None,
              "n_gen": result.n_gen, "seed": extra.get("seed") if extra else None,
              "algorithm": {"name": "NSGA2", "sbx_prob": SBX_PROB, "sbx_eta": SBX_ETA,
                            "pm_eta": PM_ETA, "pm_prob_var": 1.0 / problem.n_var,
                            "sampling": "uniform random in the (log10) bounds"
                            + (" + seeded designs" if extra and extra.get("initial") else ""),
                            "constraint_handling": "pymoo constrained domination "
                            "(replaces the source's penalty functions)"}}
    if extra:
        config.update({k: v for k, v in extra.items() if k not in config})
    write_json(config, out / "config.json")
    write_csv(rows, out / "pareto.csv")
    write_json({"kind": kind, "objectives": objective_names(kind), "n": len(rows),
                "n_feasible": int(sum(r["feasible"] for r in rows)), "designs": rows},
               out / "pareto.json")
    hv = {"hypervolume": hv_raw, "hypervolume_normalised": hv_n,
          "ref_point": ref.tolist(), "objectives": objective_names(kind),
          "ref_point_meaning": reference_meaning(kind), "n_points": int(len(feas_F)),
          "feasible_only": True, "indicator": "pymoo.indicators.hv.HV"}
    sel_i = select_controller(rows) if kind == "controller" else select_kalman(rows)
    check = None
    if kind == "controller" and check_seeds > 0:
        from baselines.tuning.deploy import deployable_selection

        chosen, check = deployable_selection(problem, rows, n_seeds=check_seeds)
        sel_i = sel_i if chosen is None else chosen
        write_json(check, out / "selection_check.json")
    sel = dict(rows[sel_i])
    if kind == "controller":
        ref_row = published_row(problem)
        pub_hv = hypervolume(np.array([[ref_row[k] for k in CONTROLLER_OBJECTIVES]]), ref)
        hv["published_point_hypervolume_normalised"] = pub_hv[1]
        req_table = requirement_table(sel, problem.requirements)
        selected = {
            "gains": {n: sel[n] for n in GAIN_FIELDS},
            "trained_by": f"NSGA-II tuning (baselines.tune controller, {result.n_gen} "
                          "generations)",
            **{k: v for k, v in sel.items() if k not in GAIN_FIELDS},
            "selection": _controller_selection_text(sel, check),
            "requirements": req_table,
            "missed_requirements": [k for k, v in req_table.items() if not v["met"]],
            "requirement_preset": problem.config.preset,
            "published": {"gains": PAPER_GAINS.to_dict(), **{
                k: v for k, v in ref_row.items() if k not in GAIN_FIELDS},
                "requirements": requirement_table(ref_row, problem.requirements)},
            "ride_quality_vs_published": sel["zddot_rms"] - ref_row["zddot_rms"],
        }
        if check is not None:
            mine = [c for c in check["checked"] if c["row"] == sel_i]
            selected["nonlinear_check"] = {
                **{k: check[k] for k in ("rule", "scenarios", "n_seeds", "seed0",
                                         "sensor_noise", "n_candidates", "n_checked")},
                "passed": bool(mine and mine[0]["check"]["passed"]),
                **(mine[0]["check"] if mine else {"failed": ["not checked (not feasible)"]})}
        if extra and extra.get("fallback"):
            selected["fallback"] = extra["fallback"]
    else:
        ref_row = problem.default_row()
        selected = {
            "W": [sel[n] for n in W_FIELDS],
            "W_diag": {n: sel[n] for n in W_FIELDS},
            **{k: v for k, v in sel.items() if k not in W_FIELDS},
            "V": problem.V.tolist(),
            "controller_gains": problem.gains.to_dict(),
            "selection": ("least max(det_iae, sto_iae) among feasible Pareto designs"
                          if sel["feasible"] else "NO FEASIBLE DESIGN: least constraint "
                          "violation (see summary.json)"),
            "default_W": {**ref_row},
        }
    write_json(selected, out / "selected.json")
    write_json(hv, out / "hypervolume.json")
    write_json(result.history, out / "history.json")
    summary = {"kind": kind, "n_gen": result.n_gen, "n_eval": result.n_eval,
               "wall_s_this_call": result.wall_s, "resumed_from": result.resumed_from,
               "n_front": len(rows), "n_feasible_front": int(sum(r["feasible"] for r in rows)),
               "n_feasible_final_population": int((result.pop_CV <= 0).sum()),
               "hypervolume_normalised": hv_n, "hypervolume": hv_raw,
               "selected": {k: selected[k] for k in (("gains",) if kind == "controller"
                                                     else ("W",))},
               "selected_feasible": bool(sel["feasible"]),
               **({"selected_passes_nonlinear_check": selected["nonlinear_check"]["passed"],
                   "selected_missed_requirements": selected["missed_requirements"]}
                  if kind == "controller" and check is not None else {}),
               **({"fallback": extra["fallback"]} if extra and extra.get("fallback") else {}),
               "selected_objectives": {k: sel[k] for k in objective_names(kind)},
               "reference_objectives": {k: ref_row[k] for k in objective_names(kind)}}
    write_json(summary, out / "summary.json")
    plot_front(kind, rows, ref_row, {**sel, **({"nonlinear_check": True} if check else {})},
               out / "front.png", problem)
    return summary


def _controller_selection_text(sel: dict[str, Any], check: dict[str, Any] | None) -> str:
    if not sel["feasible"]:
        return "NO FEASIBLE DESIGN: least constraint violation"
    if check is None:
        return "least zddot_rms among feasible Pareto designs (the source's rule)"
    if check["passed"]:
        return ("least zddot_rms among the feasible Pareto designs that pass the nonlinear-env "
                "check with sensor noise (selection_check.json)")
    return ("NO DESIGN PASSES THE NONLINEAR-ENV CHECK: least zddot_rms among feasible Pareto "
            "designs (the source's rule); see selection_check.json")


def plot_front(kind: str, rows: Sequence[dict[str, Any]], ref_row: dict[str, Any],
               sel: dict[str, Any], path: Path, problem: Any) -> Path:
    """Front plot (atomic PNG): controller ``i_rms`` against ``zddot_rms`` (source fig. 6)
    coloured by ``u_noise_rms``, published controller marked; Kalman ``sto_iae`` against
    ``det_iae``, default ``W`` marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.8), dpi=110)
    feas = [r for r in rows if r["feasible"]]
    infe = [r for r in rows if not r["feasible"]]
    if kind == "controller":
        xk, yk, ck = "zddot_rms", "i_rms", "u_noise_rms"
        if feas:
            sc = ax.scatter([r[xk] for r in feas], [r[yk] for r in feas],
                            c=[r[ck] for r in feas], cmap="viridis", s=22,
                            label=f"Pareto designs (feasible, {len(feas)})")
            fig.colorbar(sc, ax=ax, label="u_noise_rms [V]")
        if infe:
            ax.scatter([r[xk] for r in infe], [r[yk] for r in infe], marker="x", c="grey",
                       label=f"least-infeasible ({len(infe)})")
        pub_ok = "meets all" if ref_row["meets_spec"] else "misses " + ", ".join(
            k[4:] for k, v in ref_row.items() if k.startswith("met_") and not v)
        ax.scatter([ref_row[xk]], [ref_row[yk]], marker="*", s=220, c="red", edgecolors="k",
                   label=f"published (eq. 19; {pub_ok})", zorder=5)
        ax.scatter([sel[xk]], [sel[yk]], marker="o", s=120, facecolors="none",
                   edgecolors="k", linewidths=1.8, label="selected (best ride"
                   + (" passing the nonlinear check)" if "nonlinear_check" in sel else ")"),
                   zorder=6)
        ax.set_xlabel("zddot_rms (ride quality) [m/s$^2$]")
        ax.set_ylabel("i_rms [A]")
        ax.set_title(f"Controller Pareto front (preset {problem.config.preset!r}, "
                     f"dt = {problem.config.dt:g} s)", fontsize=10)
    else:
        xk, yk = "det_iae", "sto_iae"
        if feas:
            ax.scatter([r[xk] for r in feas], [r[yk] for r in feas], s=22,
                       label=f"Pareto designs (feasible, {len(feas)})")
        if infe:
            ax.scatter([r[xk] for r in infe], [r[yk] for r in infe], marker="x", c="grey",
                       label=f"least-infeasible ({len(infe)})")
        ax.scatter([ref_row[xk]], [ref_row[yk]], marker="*", s=220, c="red", edgecolors="k",
                   label="default W", zorder=5)
        ax.scatter([sel[xk]], [sel[yk]], marker="o", s=120, facecolors="none",
                   edgecolors="k", linewidths=1.8, label="selected", zorder=6)
        ax.axhline(problem.iae_max, ls="--", c="k", lw=0.8)
        ax.axvline(problem.iae_max, ls="--", c="k", lw=0.8)
        ax.set_xlabel("deterministic relative IAE of the gap estimate [-]")
        ax.set_ylabel("stochastic relative IAE [-]")
        ax.set_title(f"Kalman W Pareto front (noise scale {problem.noise_scale:g})", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def log(msg: str) -> None:
    """Progress line on stderr."""
    print(msg, file=sys.stderr, flush=True)


def gains_of(row: dict[str, Any]) -> ClassicalGains:
    """:class:`ClassicalGains` of a Pareto row."""
    return ClassicalGains(**{n: row[n] for n in GAIN_FIELDS})


def population_from(problem: Any, X: np.ndarray) -> Population:
    """Evaluated pymoo population of ``X`` (helper for tests and reports)."""
    from pymoo.core.evaluator import Evaluator

    pop = Population.new(X=np.atleast_2d(X))
    Evaluator().eval(problem, pop)
    return pop
