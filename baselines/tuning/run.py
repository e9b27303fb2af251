"""NSGA-II runs with per-generation checkpoints, and the tuning outputs.

**Algorithm** (:func:`make_algorithm`, the source's settings, spec section 7):
pymoo ``NSGA2`` with random initial sampling in the bounds, binary tournament
selection, SBX crossover (probability 0.9 per mating, distribution index 20;
each variable exchanged with pymoo's default per-variable probability 0.5),
polynomial mutation (distribution index 20, probability ``1/n_var`` per
variable), rank-and-crowding survival, duplicate elimination. Constraint
handling is pymoo's constrained domination (no penalty functions).

**Reproducibility.** All randomness is the algorithm's own
``numpy.random.Generator`` (``algorithm.random_state``), seeded from ``seed``;
the problem evaluation is deterministic. The same seed therefore gives the
same front.

**Checkpoint / resume.** After every generation the whole algorithm (population,
archive, its random generator) is pickled to ``<out>/checkpoint.pkl`` with
the problem description, budget and per-generation history, atomically (tmp
file + ``os.replace``): a run killed at any moment leaves the last completed
generation's checkpoint. ``resume=True`` continues from it, and a run of ``g``
generations stopped and resumed to ``G`` ends exactly as a straight ``G``-
generation run with the same seed. Resuming checks that the problem
description, population size and seed are those of the checkpoint.

**Outputs** (:func:`write_outputs`, in ``<out>``): ``pareto.csv`` and
``pareto.json`` (the final non-dominated set, feasible designs only when any
exists, else pymoo's least-infeasible design), ``selected.json``,
``hypervolume.json``, ``history.json``, ``front.png``, ``config.json``.

**Hypervolume** (pymoo ``HV``) of the feasible front in objectives divided by
a fixed reference point, so it is the fraction of the box ``[0, ref]``
dominated (0 when no design is feasible):

* controller: ``ref = (I_o, zddot_rms_max, u_peak_max) = (10 A, 0.5 m/s^2,
  300 V)`` for ``(i_rms, zddot_rms, u_noise_rms)`` (current deviation as large
  as the operating current, the ride-quality limit, the peak-voltage budget);
* Kalman: ``ref = (iae_max, iae_max) = (0.05, 0.05)`` (the constraint limits).

The raw hypervolume (in the objectives' units) is written too.
"""

from __future__ import annotations

import csv
import io
import json
import math
import pickle
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.population import Population
from pymoo.indicators.hv import HV
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.operators.sampling.rnd import FloatRandomSampling
from pymoo.termination.max_gen import MaximumGenerationTermination

from baselines.controllers import GAIN_FIELDS, PAPER_GAINS, ClassicalGains
from baselines.tuning.controller_problem import (
    CONTROLLER_OBJECTIVES,
    ControllerProblem,
    TuningError,
    published_row,
    requirement_table,
)
from baselines.tuning.kalman_problem import KALMAN_OBJECTIVES, W_FIELDS, KalmanProblem
from maglev_gym.io import (
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    to_jsonable,
    write_json,
)

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_VERSION",
    "make_algorithm",
    "optimise",
    "RunResult",
    "hypervolume",
    "controller_ref_point",
    "kalman_ref_point",
    "select_controller",
    "select_kalman",
    "write_outputs",
    "atomic_write_text",
    "write_json",
    "to_jsonable",
]

CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_VERSION = 1

SBX_PROB = 0.9
SBX_ETA = 20.0
PM_ETA = 20.0


# ----------------------------------------------------------------- I/O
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


# ------------------------------------------------------------------ algorithm
def make_algorithm(pop_size: int, n_var: int, initial_x: np.ndarray | None = None) -> NSGA2:
    """NSGA-II with the source's settings (module docstring).

    Args:
        pop_size: Population size (>= 4).
        n_var: Number of decision variables (mutation probability ``1/n_var``).
        initial_x: Optional designs ``(m, n_var)`` placed in the initial
            population (the rest random).

    Raises:
        TuningError: bad ``pop_size``.
    """
    if not (isinstance(pop_size, int) and pop_size >= 4):
        raise TuningError(f"population size {pop_size!r} must be an integer >= 4")
    sampling: Any = FloatRandomSampling()
    if initial_x is not None:
        sampling = _SeededSampling(np.atleast_2d(initial_x))
    return NSGA2(
        pop_size=pop_size,
        sampling=sampling,
        crossover=SBX(prob=SBX_PROB, eta=SBX_ETA),
        mutation=PM(prob=1.0, prob_var=1.0 / n_var, eta=PM_ETA),
        eliminate_duplicates=True,
    )


class _SeededSampling(FloatRandomSampling):
    """Random sampling with given designs in the first rows (clipped to the bounds)."""

    def __init__(self, x0: np.ndarray) -> None:
        super().__init__()
        self.x0 = np.asarray(x0, dtype=float)

    def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
        X = super()._do(problem, n_samples, *args, random_state=random_state, **kwargs)
        m = min(len(self.x0), n_samples)
        X[:m] = np.clip(self.x0[:m], problem.xl, problem.xu)
        return X


class RunResult:
    """Outcome of :func:`optimise`.

    Attributes:
        X, F, G, CV: Final non-dominated set (pymoo's ``opt``): decision
            vectors, objectives, constraints, total violation.
        pop_X, pop_F, pop_CV: Final population.
        n_gen: Generations completed. n_eval: Evaluations.
        history: Per-generation statistics (list of dicts).
        wall_s: Wall time of this call [s] (not counting earlier, resumed-from runs).
        resumed_from: Generation the run resumed from (0 for a fresh run).
    """

    def __init__(self, algorithm: NSGA2, history: list[dict[str, Any]], wall_s: float,
                 resumed_from: int) -> None:
        opt = algorithm.opt
        self.X = np.asarray(opt.get("X"), dtype=float)
        self.F = np.asarray(opt.get("F"), dtype=float)
        self.G = np.asarray(opt.get("G"), dtype=float)
        self.CV = np.asarray(opt.get("CV"), dtype=float).reshape(-1)
        pop = algorithm.pop
        self.pop_X = np.asarray(pop.get("X"), dtype=float)
        self.pop_F = np.asarray(pop.get("F"), dtype=float)
        self.pop_CV = np.asarray(pop.get("CV"), dtype=float).reshape(-1)
        self.n_gen = completed_generations(algorithm)
        self.n_eval = int(algorithm.evaluator.n_eval)
        self.history = history
        self.wall_s = float(wall_s)
        self.resumed_from = int(resumed_from)

    @property
    def feasible(self) -> np.ndarray:
        """Feasibility of the final non-dominated designs, (n,) bool."""
        return self.CV <= 0.0


def completed_generations(algorithm: NSGA2) -> int:
    """Generations completed (the initial population counts as the first); pymoo's
    ``n_gen`` is the number of the generation to come."""
    return 0 if algorithm.n_gen is None else int(algorithm.n_gen) - 1


def _gen_stats(algorithm: NSGA2, ref: np.ndarray, t0: float) -> dict[str, Any]:
    pop = algorithm.pop
    cv = np.asarray(pop.get("CV"), dtype=float).reshape(-1)
    F = np.asarray(pop.get("F"), dtype=float)
    feas = cv <= 0
    st: dict[str, Any] = {
        "gen": completed_generations(algorithm),
        "n_eval": int(algorithm.evaluator.n_eval),
        "n_feasible": int(feas.sum()),
        "cv_min": float(cv.min()),
        "elapsed_s": time.perf_counter() - t0,
    }
    if feas.any():
        st["best"] = [float(v) for v in F[feas].min(axis=0)]
        st["hv_normalised"] = hypervolume(F[feas], ref)[1]
    else:
        st["best"] = None
        st["hv_normalised"] = 0.0
    return st


def _save_checkpoint(path: Path, algorithm: NSGA2, meta: dict[str, Any],
                     history: list[dict[str, Any]]) -> None:
    state = {"version": CHECKPOINT_VERSION, "meta": meta, "history": history,
             "algorithm": algorithm}
    atomic_write_bytes(path, pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`optimise`.

    Raises:
        TuningError: missing, unreadable or of another version.
    """
    path = Path(path)
    if not path.is_file():
        raise TuningError(f"no checkpoint at {str(path)!r}")
    try:
        with open(path, "rb") as fh:
            state = pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError) as exc:
        raise TuningError(f"checkpoint {str(path)!r} unreadable: {exc}") from exc
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION:
        raise TuningError(f"checkpoint {str(path)!r} has version "
                          f"{state.get('version') if isinstance(state, dict) else None!r}; "
                          f"expected {CHECKPOINT_VERSION}")
    return state


def optimise(
    problem: ControllerProblem | KalmanProblem,
    pop_size: int,
    n_gen: int,
    seed: int,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: Callable[[dict[str, Any]], None] | None = None,
    initial_x: np.ndarray | None = None,
) -> RunResult:
    """Run NSGA-II, checkpointing after every generation.

    Args:
        problem: The tuning problem.
        pop_size: Population size.
        n_gen: Total number of generations (including resumed ones).
        seed: Seed of the algorithm's generator (integer >= 0).
        checkpoint: Checkpoint file (``None``: no checkpoints).
        resume: Continue from ``checkpoint`` if it exists (else start afresh).
        progress: Called with each generation's statistics (may raise to stop
            the run; the checkpoint of that generation is already written).
        initial_x: Designs placed in the initial population (see :func:`make_algorithm`).

    Returns:
        The :class:`RunResult`.

    Raises:
        TuningError: bad budget or seed, or a checkpoint of another run.
    """
    if not (isinstance(n_gen, int) and n_gen >= 1):
        raise TuningError(f"number of generations {n_gen!r} must be an integer >= 1")
    if not (isinstance(seed, int) and seed >= 0):
        raise TuningError(f"seed {seed!r} must be an integer >= 0")
    meta = {"problem": to_jsonable(problem.describe()), "pop_size": pop_size, "seed": seed,
            "initial_x": None if initial_x is None else to_jsonable(np.asarray(initial_x))}
    ref = _ref_point(problem)
    t0 = time.perf_counter()
    path = Path(checkpoint) if checkpoint is not None else None
    history: list[dict[str, Any]] = []
    resumed_from = 0
    if resume and path is not None and path.is_file():
        state = load_checkpoint(path)
        diff = _meta_diff(state["meta"], meta)
        if diff:
            raise TuningError(f"checkpoint {str(path)!r} belongs to another run "
                              f"(differs in {diff}); remove it or drop --resume")
        algorithm = state["algorithm"]
        history = list(state["history"])
        resumed_from = completed_generations(algorithm)
        if resumed_from > n_gen:
            raise TuningError(f"checkpoint has {resumed_from} generations, more than the "
                              f"{n_gen} requested")
        algorithm.termination = MaximumGenerationTermination(n_gen)
        algorithm.problem = problem
    else:
        algorithm = make_algorithm(pop_size, problem.n_var, initial_x)
        algorithm.setup(problem, termination=("n_gen", n_gen), seed=seed, verbose=False)
    while completed_generations(algorithm) < n_gen:
        algorithm.next()
        st = _gen_stats(algorithm, ref, t0)
        history.append(st)
        if path is not None:
            _save_checkpoint(path, algorithm, meta, history)
        if progress is not None:
            progress(st)
    return RunResult(algorithm, history, time.perf_counter() - t0, resumed_from)


def _meta_diff(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    out = []
    for k in sorted(set(a) | set(b)):
        if k == "problem":
            pa, pb = a.get(k, {}), b.get(k, {})
            out += [f"problem.{kk}" for kk in sorted(set(pa) | set(pb)) if pa.get(kk) != pb.get(kk)]
        elif a.get(k) != b.get(k):
            out.append(k)
    return out


# ---------------------------------------------------------------- hypervolume
def controller_ref_point(problem: ControllerProblem) -> np.ndarray:
    """``(I_o, zddot_rms_max, u_peak_max)`` for ``(i_rms, zddot_rms, u_noise_rms)``."""
    r = problem.requirements
    return np.array([problem.params.I_o, r.zddot_rms_max, r.u_peak_max])


def kalman_ref_point(problem: KalmanProblem) -> np.ndarray:
    """``(iae_max, iae_max)`` for ``(det_iae, sto_iae)``."""
    return np.array([problem.iae_max, problem.iae_max])


def _ref_point(problem: Any) -> np.ndarray:
    if isinstance(problem, ControllerProblem):
        return controller_ref_point(problem)
    if isinstance(problem, KalmanProblem):
        return kalman_ref_point(problem)
    raise TuningError(f"unknown problem type {type(problem).__name__}")


def hypervolume(F: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """``(raw, normalised)`` hypervolume of ``F`` w.r.t. ``ref`` (pymoo ``HV``).

    ``normalised`` is the dominated fraction of the box ``[0, ref]``: the HV of
    ``F / ref`` w.r.t. ``(1, ..., 1)``. Points not strictly better than ``ref``
    in every objective contribute nothing. Empty ``F`` gives ``(0, 0)``.
    """
    F = np.atleast_2d(np.asarray(F, dtype=float))
    ref = np.asarray(ref, dtype=float)
    if F.size == 0:
        return 0.0, 0.0
    Fn = F / ref
    keep = np.all(Fn < 1.0, axis=1)
    if not keep.any():
        return 0.0, 0.0
    hv_n = float(HV(ref_point=np.ones(ref.size))(Fn[keep]))
    return hv_n * float(np.prod(ref)), hv_n


# ------------------------------------------------------------------ selection
def select_controller(rows: Sequence[dict[str, Any]]) -> int:
    """Index of the selected design: best ride quality (least ``zddot_rms``) among the
    feasible ones, as the source selects; with none feasible, the least violation
    (ties by ``zddot_rms``)."""
    feas = [i for i, r in enumerate(rows) if r["feasible"]]
    if feas:
        return min(feas, key=lambda i: rows[i]["zddot_rms"])
    return min(range(len(rows)), key=lambda i: (rows[i]["cv"], rows[i]["zddot_rms"]))


def select_kalman(rows: Sequence[dict[str, Any]]) -> int:
    """Index of the selected ``W``: among the feasible designs the one with the smallest
    larger relative IAE (``max(det_iae, sto_iae)``, ties by their sum); with none
    feasible, the least violation."""
    feas = [i for i, r in enumerate(rows) if r["feasible"]]
    pool = feas or list(range(len(rows)))

    def key(i: int) -> tuple[float, ...]:
        r = rows[i]
        m = (max(r["det_iae"], r["sto_iae"]), r["det_iae"] + r["sto_iae"])
        return m if feas else (r["cv"], *m)

    return min(pool, key=key)


# -------------------------------------------------------------------- outputs
def _front_rows(problem: Any, result: RunResult) -> list[dict[str, Any]]:
    order = np.lexsort(result.F.T[::-1]) if result.F.ndim == 2 else np.arange(len(result.X))
    X = result.X[order]
    rows = problem.rows(X)
    for r, x in zip(rows, X, strict=True):
        r["x"] = [float(v) for v in x]
    return rows


def write_outputs(problem: Any, result: RunResult, out_dir: str | Path,
                  extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write the Pareto set, selection, hypervolume, history, config and front plot.

    Returns:
        The summary dict (also ``summary.json``): selected design, hypervolume,
        feasibility counts, wall time.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = _front_rows(problem, result)
    kind = problem.describe()["kind"]
    ref = _ref_point(problem)
    feas_F = np.array([[r[k] for k in _objectives(kind)] for r in rows if r["feasible"]])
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
    write_json({"kind": kind, "objectives": _objectives(kind), "n": len(rows),
                "n_feasible": int(sum(r["feasible"] for r in rows)), "designs": rows},
               out / "pareto.json")
    hv = {"hypervolume": hv_raw, "hypervolume_normalised": hv_n,
          "ref_point": ref.tolist(), "objectives": _objectives(kind),
          "ref_point_meaning": _ref_meaning(kind), "n_points": int(len(feas_F)),
          "feasible_only": True, "indicator": "pymoo.indicators.hv.HV"}
    sel_i = select_controller(rows) if kind == "controller" else select_kalman(rows)
    sel = dict(rows[sel_i])
    if kind == "controller":
        ref_row = published_row(problem)
        pub_hv = hypervolume(np.array([[ref_row[k] for k in CONTROLLER_OBJECTIVES]]), ref)
        hv["published_point_hypervolume_normalised"] = pub_hv[1]
        selected = {
            "gains": {n: sel[n] for n in GAIN_FIELDS},
            **{k: v for k, v in sel.items() if k not in GAIN_FIELDS},
            "selection": "least zddot_rms among feasible Pareto designs (the source's rule)"
            if sel["feasible"] else "NO FEASIBLE DESIGN: least constraint violation",
            "requirements": requirement_table(sel, problem.requirements),
            "requirement_preset": problem.config.preset,
            "published": {"gains": PAPER_GAINS.to_dict(), **{
                k: v for k, v in ref_row.items() if k not in GAIN_FIELDS},
                "requirements": requirement_table(ref_row, problem.requirements)},
            "ride_quality_vs_published": sel["zddot_rms"] - ref_row["zddot_rms"],
        }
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
                          "violation (see README / summary)"),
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
               "selected_objectives": {k: sel[k] for k in _objectives(kind)},
               "reference_objectives": {k: ref_row[k] for k in _objectives(kind)}}
    write_json(summary, out / "summary.json")
    plot_front(kind, rows, ref_row, sel, out / "front.png", problem)
    return summary


def _objectives(kind: str) -> list[str]:
    return list(CONTROLLER_OBJECTIVES if kind == "controller" else KALMAN_OBJECTIVES)


def _ref_meaning(kind: str) -> str:
    if kind == "controller":
        return ("(I_o [A], zddot_rms_max [m/s^2], u_peak_max [V]): current deviation as large "
                "as the operating current, the ride-quality limit, the peak-voltage budget")
    return "(iae_max, iae_max): the constraint limits on the relative IAE"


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
                   edgecolors="k", linewidths=1.8, label="selected (best ride)", zorder=6)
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


# ------------------------------------------------------------------ validation
class _DesignBatch:
    """One policy over a batch of envs, rows ``[d * n_seeds, (d + 1) * n_seeds)`` driven by
    design ``d``'s :class:`~baselines.controllers.ClassicalController` (rows independent)."""

    def __init__(self, controllers: Sequence[Any], n_seeds: int) -> None:
        self.controllers = list(controllers)
        self.n_seeds = int(n_seeds)

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        S = self.n_seeds
        acts, states = [], []
        for d, c in enumerate(self.controllers):
            sl = slice(d * S, (d + 1) * S)
            st = None if state is None else state[sl]
            es = None if episode_start is None else np.asarray(episode_start)[sl]
            a, s = c.predict(obs[sl], state=st, episode_start=es)
            acts.append(a)
            states.append(s)
        return np.concatenate(acts), np.concatenate(states)


def _noise_free_sensors():
    from maglev_gym.sensors import SensorSpec

    return SensorSpec(gap_noise=0.0, flux_noise=0.0, current_noise=0.0, accel_noise=0.0)


def linear_with_noise(gains: np.ndarray, problem: ControllerProblem) -> dict[str, np.ndarray]:
    """Linear discrete stationary RMS of ``zddot``, ``i``, ``gap`` under the rough track
    **plus** the sensors' noise (what the env with its default sensors gives), batched."""
    from baselines import analysis as an

    c = problem.config
    cl = an.closed_loop(gains, problem.params, c.dt, "discrete", c.method)
    s = problem.sensors
    S = np.diag([s.gap_noise**2, s.flux_noise**2])
    q = problem.stochastic_track.intensity
    Q = ((q / c.dt) * cl.B_w[:, :, None] * cl.B_w[:, None, :]
         + np.einsum("pia,ab,pjb->pij", cl.B_n, S, cl.B_n))
    X = an.lyap_batch(cl.A, Q, True)
    return {"zddot_rms": np.sqrt(np.einsum("i,pij,j->p", cl.c_acc, X, cl.c_acc)),
            "i_rms": np.sqrt(X[:, 0, 0]), "gap_rms": np.sqrt(X[:, 2, 2])}


_ROUGH = ("zddot_rms", "i_rms", "gap_rms")
_GRAD = ("gap_peak", "u_peak", "settling_time")


def _env_figures(gain_list: Sequence[ClassicalGains], problem: ControllerProblem, n_seeds: int,
                 seed0: int, noisy: bool) -> list[dict[str, float]]:
    """Nonlinear env figures of each design (rough: mean over seeds; gradient: one run
    without noise, several with), through :func:`maglev_gym.evaluation.rollout.rollout_vector`."""
    from baselines.controllers import ClassicalController
    from maglev_gym.evaluation.rollout import rollout_vector

    c = problem.config
    kw: dict[str, Any] = {"dt": c.dt}
    if not noisy:
        kw["sensors"] = _noise_free_sensors()
    ctrls = [ClassicalController(g, problem.params, c.dt, method=c.method) for g in gain_list]
    out: list[dict[str, float]] = [{} for _ in gain_list]
    for scen, keys, S in (("nominal-rough", _ROUGH, n_seeds),
                          ("nominal-gradient", _GRAD, n_seeds if noisy else 1)):
        pol = _DesignBatch(ctrls, S)
        seeds = list(range(seed0, seed0 + S * len(ctrls)))
        recs = rollout_vector(pol, scen, seeds, env_kwargs=kw, record_signals=False)
        for d in range(len(ctrls)):
            ms = [r.metrics(**({} if noisy else {"settle_floor": 0.0}))
                  for r in recs[d * S:(d + 1) * S]]
            for k in keys:
                out[d][k] = float(np.mean([m[k] for m in ms]))
            out[d]["survived_" + scen] = bool(all(m["survived"] for m in ms))
    return out


def validate_controller(problem: ControllerProblem, out_dir: str | Path, n_seeds: int = 4,
                        seed0: int = 1000, headline_seeds: int = 16) -> dict[str, Any]:
    """Validate the Pareto set (``<out>/pareto.json``) on the nonlinear env.

    Every front design, the selected and the published one are run on
    ``nominal-rough`` (``n_seeds`` seeds each; ``zddot_rms``, ``i_rms``,
    ``gap_rms``) and ``nominal-gradient`` (``gap_peak``, ``u_peak``,
    ``settling_time``) **without sensor noise**, against the tuner's linear
    discrete figures (relative differences reported). The selected and the
    published design are also run with the env's default sensor noise
    (``headline_seeds`` common seeds) against the linear figures with noise.
    Writes ``validation.json`` and ``validation.csv``.
    """
    out = Path(out_dir)
    front = json.loads((out / "pareto.json").read_text())["designs"]
    selected = json.loads((out / "selected.json").read_text())
    gains = [gains_of(r) for r in front]
    t0 = time.perf_counter()
    env = _env_figures(gains, problem, n_seeds, seed0, noisy=False)
    rows = []
    keys = _ROUGH + _GRAD
    for r, e in zip(front, env, strict=True):
        row = {n: r[n] for n in GAIN_FIELDS}
        for k in keys:
            lin = r[k]
            row[f"linear_{k}"] = lin
            row[f"env_{k}"] = e[k]
            row[f"reldiff_{k}"] = (e[k] - lin) / lin if lin else math.nan
        row["survived"] = e["survived_nominal-rough"] and e["survived_nominal-gradient"]
        rows.append(row)
    rel = {k: np.array([row[f"reldiff_{k}"] for row in rows]) for k in keys}
    stats = {k: {"mean": float(np.nanmean(v)), "mean_abs": float(np.nanmean(np.abs(v))),
                 "max_abs": float(np.nanmax(np.abs(v)))} for k, v in rel.items()}
    # headline: selected vs published, common seeds, noise-free and with the env's noise
    sel_g = ClassicalGains.from_dict(selected["gains"])
    pair = [sel_g, PAPER_GAINS]
    lin = problem.rows(problem.x_from_gains(np.stack([g.as_array() for g in pair])))
    lin_noise = linear_with_noise(np.stack([g.as_array() for g in pair]), problem)
    env_clean = _env_figures(pair, problem, headline_seeds, seed0, noisy=False)
    env_noisy = _env_figures(pair, problem, headline_seeds, seed0, noisy=True)
    headline = {}
    for j, name in enumerate(("selected", "published")):
        headline[name] = {
            "gains": pair[j].to_dict(),
            "linear": {k: lin[j][k] for k in keys},
            "env_noise_free": {k: env_clean[j][k] for k in keys},
            "linear_with_sensor_noise": {k: float(v[j]) for k, v in lin_noise.items()},
            "env_with_sensor_noise": {k: env_noisy[j][k] for k in keys},
            "survived": bool(env_noisy[j]["survived_nominal-rough"]
                             and env_noisy[j]["survived_nominal-gradient"]),
        }
    res = {"n_designs": len(rows), "n_seeds_per_design": n_seeds,
           "headline_seeds": headline_seeds, "seed0": seed0,
           "note": "front: env without sensor noise (settling band floor 0, as the linear "
                   "analysis); reldiff = (env - linear) / linear",
           "reldiff_stats": stats, "all_survived": bool(all(r["survived"] for r in rows)),
           "headline": headline, "wall_s": time.perf_counter() - t0}
    write_csv(rows, out / "validation.csv")
    write_json(res, out / "validation.json")
    return res


def _offline_estimate(r: Any, kf: Any) -> np.ndarray:
    """Gap-deviation estimate [m] of ``kf`` run offline on a record's current, flux and voltage."""
    obs = np.asarray(r.obs, dtype=float)
    volt = np.asarray(r.voltage, dtype=float)
    x = np.zeros((1, 3))
    est = np.zeros(obs.shape[0])
    for k in range(1, obs.shape[0]):
        x = kf.step(x, obs[k:k + 1], volt[k])
        est[k] = x[0, 2]
    return est


def _iae_env(records: Sequence[Any], kf: Any, transient: float) -> float:
    """Mean relative IAE of the offline Kalman gap estimate over records (``t >= transient``)."""
    vals = []
    for r in records:
        est = _offline_estimate(r, kf)
        g = np.asarray(r.gap, dtype=float) - float(r.G_o)
        m = np.asarray(r.t) >= transient
        vals.append(np.abs(g[m] - est[m]).sum() / np.abs(g[m]).sum())
    return float(np.mean(vals))


def validate_kalman(problem: KalmanProblem, out_dir: str | Path, n_seeds: int = 8,
                    seed0: int = 1000) -> dict[str, Any]:
    """Validate the selected and the default ``W`` on the nonlinear env.

    The loop runs with the problem's controller on the measured gap; the filter
    runs offline on the recorded current, flux and applied voltage.
    ``nominal-gradient`` without sensor noise (deterministic IAE over the whole
    episode), ``nominal-rough`` with the env's sensor noise times
    ``noise_scale`` (stochastic IAE after the 0.5 s start-up, mean over
    ``n_seeds``). Writes ``validation.json``.
    """
    from dataclasses import replace

    from baselines.controllers import ClassicalController
    from baselines.kalman import SteadyStateKalman, default_W
    from maglev_gym.evaluation.rollout import rollout_vector

    out = Path(out_dir)
    selected = json.loads((out / "selected.json").read_text())
    t0 = time.perf_counter()
    ctrl = ClassicalController(problem.gains, problem.params, problem.dt, method=problem.method)
    base = {"dt": problem.dt}
    grad = rollout_vector(ctrl, "nominal-gradient", [seed0],
                          env_kwargs={**base, "sensors": _noise_free_sensors()})
    rough = rollout_vector(ctrl, "nominal-rough", list(range(seed0, seed0 + n_seeds)),
                           env_kwargs={**base, "sensors": replace(problem.sensors)})
    res: dict[str, Any] = {"n_seeds": n_seeds, "seed0": seed0,
                           "noise_scale": problem.noise_scale}
    for name, W in (("selected", np.diag(selected["W"])), ("default_W", default_W())):
        kf = SteadyStateKalman(problem.params, problem.dt, W=W, V=problem.V)
        lin = problem.rows(problem.x_from_W(W))[0]
        res[name] = {"W": np.diag(W).tolist(),
                     "linear": {"det_iae": lin["det_iae"], "sto_iae": lin["sto_iae"]},
                     "env": {"det_iae": _iae_env(grad, kf, 0.0),
                             "sto_iae": _iae_env(rough, kf, 0.5)}}
    res["estimate_failure_png"] = str(plot_estimate_failure(
        {name: SteadyStateKalman(problem.params, problem.dt, W=W, V=problem.V)
         for name, W in (("tuned W", np.diag(selected["W"])), ("default W", default_W()))},
        out / "estimate_failure.png", problem.dt))
    res["wall_s"] = time.perf_counter() - t0
    write_json(res, out / "validation.json")
    return res


def plot_estimate_failure(filters: dict[str, Any], path: str | Path, dt: float = 1e-3,
                          seed: int = 0) -> Path:
    """The Kalman gap estimates in the source's gap-sensor failure (spec section 10).

    ``paper-ftc`` keeps the suspension on ``paper-gap-failure-gradient``; each
    filter of ``filters`` runs offline on the recorded current, flux and
    applied voltage (it never uses the failing gap sensor). Top: true,
    measured and estimated gaps; bottom: estimation errors. Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from maglev_gym.evaluation.registry import make_policy
    from maglev_gym.evaluation.rollout import rollout

    rec = rollout(make_policy("paper-ftc", dt=dt), "paper-gap-failure-gradient", seed,
                  env_kwargs={"dt": dt})
    t = np.asarray(rec.t)
    g = (np.asarray(rec.gap) - rec.G_o) * 1e3
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax1.plot(t, (np.asarray(rec.measured_gap) - rec.G_o) * 1e3, lw=0.6, color="0.6",
             label="measured (sensor fails at 1 s)")
    ax1.plot(t, g, color="k", lw=1.5, label="true")
    for name, kf in filters.items():
        est = _offline_estimate(rec, kf) * 1e3
        ax1.plot(t, est, lw=1.0, label=f"Kalman estimate, {name}")
        ax2.plot(t, est - g, lw=0.8, label=f"{name}: rms {np.sqrt(np.mean((est - g) ** 2)):.3f} mm")
    ax1.axvline(1.0, color="r", ls=":", lw=1)
    ax1.set_ylabel("gap deviation G - G_o [mm]")
    ax1.set_ylim(-20, 12)
    ax1.legend(fontsize=8, loc="lower left")
    ax1.set_title("paper-gap-failure-gradient (paper-ftc in the loop, seed 0)")
    ax2.set_ylabel("estimate - true [mm]")
    ax2.set_xlabel("time [s]")
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        plt.close(fig)
    return path
