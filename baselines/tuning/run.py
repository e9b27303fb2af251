"""The former single module of the NSGA-II runs, kept as a re-export of its jobs' modules.

* :mod:`baselines.tuning.algorithm`: NSGA-II with the source's settings, the
  per-generation checkpoint and exact resume (:func:`optimise`);
* :mod:`baselines.tuning.selection`: the hypervolume and the selection rules;
* :mod:`baselines.tuning.outputs`: the run folder's files and the front plot;
* :mod:`baselines.tuning.validation`: the tuned designs on the nonlinear env.

Checkpoints written before the split pickled ``baselines.tuning.run._SeededSampling``;
that name is bound here so that they still load.
"""

from __future__ import annotations

from baselines.tuning.algorithm import (
    CHECKPOINT,
    CHECKPOINT_VERSION,
    PM_ETA,
    SBX_ETA,
    SBX_PROB,
    RunResult,
    completed_generations,
    load_checkpoint,
    make_algorithm,
    optimise,
)
from baselines.tuning.algorithm import SeededSampling as _SeededSampling  # noqa: F401 (pickled)
from baselines.tuning.outputs import (
    gains_of,
    log,
    plot_front,
    population_from,
    write_csv,
    write_outputs,
)
from baselines.tuning.selection import (
    controller_ref_point,
    hypervolume,
    kalman_ref_point,
    select_controller,
    select_kalman,
)
from baselines.tuning.validation import (
    linear_with_noise,
    plot_estimate_failure,
    validate_controller,
    validate_kalman,
)
from maglev_gym.io import atomic_write_text, to_jsonable, write_json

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
    # also importable from here, as before the split
    "PM_ETA",
    "SBX_ETA",
    "SBX_PROB",
    "completed_generations",
    "load_checkpoint",
    "gains_of",
    "log",
    "plot_front",
    "population_from",
    "write_csv",
    "linear_with_noise",
    "plot_estimate_failure",
    "validate_controller",
    "validate_kalman",
]
