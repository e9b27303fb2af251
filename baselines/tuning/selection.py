"""The hypervolume of a front and the rule that selects one design from it.

**Hypervolume** (pymoo ``HV``) of the feasible front in objectives divided by
a fixed reference point, so it is the fraction of the box ``[0, ref]``
dominated (0 when no design is feasible):

* controller: ``ref = (I_o, zddot_rms_max, u_peak_max) = (10 A, 0.5 m/s^2,
  300 V)`` for ``(i_rms, zddot_rms, u_noise_rms)`` (current deviation as large
  as the operating current, the ride-quality limit, the peak-voltage budget);
* Kalman: ``ref = (iae_max, iae_max) = (0.05, 0.05)`` (the constraint limits).

The raw hypervolume (in the objectives' units) is written too.

The selected design: :func:`select_controller` (the source's rule, least
``zddot_rms`` among the feasible designs) and :func:`select_kalman`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pymoo.indicators.hv import HV

from baselines.tuning.controller_problem import (
    CONTROLLER_OBJECTIVES,
    ControllerProblem,
    TuningError,
)
from baselines.tuning.kalman_problem import KALMAN_OBJECTIVES, KalmanProblem

__all__ = [
    "controller_ref_point",
    "kalman_ref_point",
    "hypervolume",
    "select_controller",
    "select_kalman",
]


def controller_ref_point(problem: ControllerProblem) -> np.ndarray:
    """``(I_o, zddot_rms_max, u_peak_max)`` for ``(i_rms, zddot_rms, u_noise_rms)``."""
    r = problem.requirements
    return np.array([problem.params.I_o, r.zddot_rms_max, r.u_peak_max])


def kalman_ref_point(problem: KalmanProblem) -> np.ndarray:
    """``(iae_max, iae_max)`` for ``(det_iae, sto_iae)``."""
    return np.array([problem.iae_max, problem.iae_max])


def reference_point(problem: Any) -> np.ndarray:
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


def objective_names(kind: str) -> list[str]:
    return list(CONTROLLER_OBJECTIVES if kind == "controller" else KALMAN_OBJECTIVES)


def reference_meaning(kind: str) -> str:
    if kind == "controller":
        return ("(I_o [A], zddot_rms_max [m/s^2], u_peak_max [V]): current deviation as large "
                "as the operating current, the ride-quality limit, the peak-voltage budget")
    return "(iae_max, iae_max): the constraint limits on the relative IAE"
