"""Multi-objective tuning of the classical baseline (NSGA-II, pymoo; docs/model.md §7, §8.1, §8.2).

* :mod:`baselines.tuning.controller_problem`: the cascade PA + PI controller's
  five gains against the three design objectives under the section 6
  requirements as constraints (:class:`ControllerProblem`).
* :mod:`baselines.tuning.kalman_problem`: the Kalman estimator's process noise
  ``W`` against the deterministic and stochastic gap-estimation IAE
  (:class:`KalmanProblem`).
* :mod:`baselines.tuning.algorithm`: NSGA-II with the published settings, a
  checkpoint per generation (atomic) with exact resume (:func:`optimise`).
* :mod:`baselines.tuning.selection`: the hypervolume and the selection rules.
* :mod:`baselines.tuning.outputs`: the run folder (Pareto set, selected design,
  hypervolume, history, config, summary, front plot).
* :mod:`baselines.tuning.validation`: the tuned designs on the nonlinear env.
* :mod:`baselines.tuning.run`: the former single module, a re-export of these four.

Command line: ``python -m baselines.tune controller|kalman|validate``.
"""

from baselines.tuning.controller_problem import (
    CONSTRAINT_NAMES,
    CONTROLLER_BOUNDS,
    CONTROLLER_OBJECTIVES,
    REQUIREMENT_PRESETS,
    ControllerProblem,
    TuningError,
)
from baselines.tuning.kalman_problem import KALMAN_BOUNDS, KALMAN_OBJECTIVES, KalmanProblem

__all__ = [
    "CONSTRAINT_NAMES",
    "CONTROLLER_BOUNDS",
    "CONTROLLER_OBJECTIVES",
    "REQUIREMENT_PRESETS",
    "ControllerProblem",
    "TuningError",
    "KALMAN_BOUNDS",
    "KALMAN_OBJECTIVES",
    "KalmanProblem",
]
