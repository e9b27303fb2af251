"""NSGA-II with the source's settings, run with a checkpoint per generation.

**Algorithm** (:func:`make_algorithm`, the source's settings, docs/model.md §8.1):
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
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM
from pymoo.operators.sampling.rnd import FloatRandomSampling
from pymoo.termination.max_gen import MaximumGenerationTermination

from baselines.tuning.controller_problem import ControllerProblem, TuningError
from baselines.tuning.kalman_problem import KalmanProblem
from baselines.tuning.selection import hypervolume, reference_point
from maglev_gym.io import atomic_write_bytes, to_jsonable

__all__ = [
    "CHECKPOINT",
    "CHECKPOINT_VERSION",
    "SBX_PROB",
    "SBX_ETA",
    "PM_ETA",
    "make_algorithm",
    "RunResult",
    "completed_generations",
    "load_checkpoint",
    "optimise",
]

CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_VERSION = 1

SBX_PROB = 0.9
SBX_ETA = 20.0
PM_ETA = 20.0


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
        sampling = SeededSampling(np.atleast_2d(initial_x))
    return NSGA2(
        pop_size=pop_size,
        sampling=sampling,
        crossover=SBX(prob=SBX_PROB, eta=SBX_ETA),
        mutation=PM(prob=1.0, prob_var=1.0 / n_var, eta=PM_ETA),
        eliminate_duplicates=True,
    )


class SeededSampling(FloatRandomSampling):
    """Random sampling with given designs in the first rows (clipped to the bounds)."""

    def __init__(self, x0: np.ndarray) -> None:
        super().__init__()
        self.x0 = np.asarray(x0, dtype=float)

    def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
        X = super()._do(problem, n_samples, *args, random_state=random_state, **kwargs)
        m = min(len(self.x0), n_samples)
        X[:m] = np.clip(self.x0[:m], problem.xl, problem.xu)
        return X


_SeededSampling = SeededSampling  # the class's name in checkpoints (pickled by name)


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
    ref = reference_point(problem)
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
