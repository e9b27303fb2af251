"""Scenarios as data: a named catalogue and a split-aware random sampler.

Modules: :mod:`~maglev_gym.scenarios.scenario` (the :class:`Scenario` data
and its validation), :mod:`~maglev_gym.scenarios.catalogue` (the versioned
catalogue) and :mod:`~maglev_gym.scenarios.sampler` (the split-aware sampler
and the severity table); every public name is importable from here.

A :class:`Scenario` is plain, JSON-serialisable data: a track spec
(:class:`~maglev_gym.track.TrackSpec` dict), a tuple of fault specs
(:func:`~maglev_gym.faults.make_fault` dicts), optional parameter and sensor
overrides, an optional initial state and an episode duration. It is validated
on construction; :meth:`Scenario.to_options` gives the env's ``reset`` options.

Catalogue (:data:`CATALOGUE`, version 1, episodes of 5 s). Track modes:
``deterministic`` = 5 % gradient at 15 m/s starting at 0.5 s (TrackSpec
defaults), ``stochastic`` = roughness A_r = 1e-7 m at 15 m/s, ``both`` = sum.

==============================  =============  ===========================================
name                            track          fault
==============================  =============  ===========================================
``nominal-gradient``            deterministic  none
``nominal-rough``               stochastic     none
``paper-gap-failure-gradient``  deterministic  gap ``coloured_zero`` at 1 s, permanent:
                                               level 0 m, std 1e-3 m, 20 Hz (spec sec. 10)
``paper-gap-failure-rough``     stochastic     same as above
``{type}-{sensor}`` (24)        both           ``type`` on ``sensor`` at 1 s, permanent
==============================  =============  ===========================================

The 24 single-fault scenarios, ``{type}-{sensor}`` for every type of
:data:`~maglev_gym.faults.FAULT_TYPES` and sensor ``gap``, ``flux``,
``current`` (e.g. ``bias-gap``, ``coloured_zero-current``), use the nominal
magnitudes :data:`~maglev_gym.faults.DEFAULT_MAGNITUDES`:

=================  ===================  =================  =================
type               gap                  flux               current
=================  ===================  =================  =================
``bias``           +2 mm                +0.1 T             +1 A
``drift``          +2 mm/s              +0.1 T/s           +1 A/s
``gain``           x 0.8                x 0.8              x 0.8
``stuck``          last pre-onset       last pre-onset     last pre-onset
``noise``          +1 mm std            +0.05 T std        +0.5 A std
``dropout``        reads 0              reads 0            reads 0
``intermittent``   0 for ~50 ms, every  same               same
                   ~250 ms on average
``coloured_zero``  0 m +- 1 mm, 20 Hz   0 T +- 0.05 T      0 A +- 0.5 A
=================  ===================  =================  =================

(For scale: G_o = 15 mm, B_o = 1 T, I_o = 10 A; healthy noise 0.15 mm,
0.01 T, 0.1 A.)

Sampler (:class:`ScenarioSampler`). Each sample draws, in this order: the
track (mode uniform over ``deterministic``/``stochastic``/``both``, speed
U[10, 20) m/s, roughness log-uniform [3e-8, 3e-7) m, gradient U[0.02, 0.06)
with a random sign), then with probability ``fault_prob`` one fault: type
uniform over :data:`~maglev_gym.faults.FAULT_TYPES`, sensor uniform over
gap/flux/current, a severity ``scale`` and an onset from the split's ranges,
and with probability ``transient_prob`` a finite duration U[0.5, 1.5) s
(else permanent). The test split holds out severities and onset times:

=====  ========================  ===============  ==========
split  severity ``scale``        onset [s]        split seed
=====  ========================  ===============  ==========
train  [0.5, 1.0) u [1.5, 2.0)   [0.5, 2.0)       1001
val    [0.5, 1.0) u [1.5, 2.0)   [0.5, 2.0)       2002
test   [1.0, 1.5)                [2.0, 3.0)       3003
ood    [0.1, 0.4) u [2.5, 4.0)   [0.1, 0.5) u     4004
                                 [3.0, 4.5)
=====  ========================  ===============  ==========

``ood`` also draws the track speed, roughness, sensor noise, coil resistance and
near-simultaneous fault pairs outside the others' ranges
(:data:`~maglev_gym.scenarios.sampler.OOD_RANGES`); it is the generalisation test,
never read by training, tuning, calibration or model selection
(:func:`check_training_split`).

(``val`` is an independent draw from the training distribution; the union
is drawn by picking either half with probability 1/2.) The severity maps to
the fault parameters relative to the nominal magnitude ``m0`` of
:data:`~maglev_gym.faults.DEFAULT_MAGNITUDES` by one table,
:data:`SEVERITY_RULES` (the sampler applies it; :func:`fault_severity`
inverts it):

* ``bias``, ``drift``: ``magnitude = +-scale * m0`` (random sign);
* ``gain``: ``magnitude = 1 +- scale * (1 - m0)`` (deviation 0.2 at scale 1);
* ``noise``, ``coloured_zero``: ``magnitude = scale * m0``;
* ``intermittent``: ``mean_on = scale * 0.05 s`` (``mean_off`` 0.2 s);
* ``stuck``, ``dropout``: no severity; only the onset is held out.

The generator is ``np.random.default_rng(np.random.SeedSequence([SPLIT_SEEDS[split],
seed]))``; its samples are named ``sampled-{split}-{k:06d}``; a sample drawn
from a generator passed in (an env's ``np_random``) is named
``sampled-{split}-{tag}`` after that generator's state, so that the name, like
the draw, does not depend on what the sampler drew before
(:meth:`ScenarioSampler.sample`). :func:`fixed_split`
gives the deterministic evaluation list of a split (seed 0; a shorter list is
a prefix of a longer one).
"""

from __future__ import annotations

from maglev_gym.scenarios.catalogue import CATALOGUE, get_scenario, list_scenarios
from maglev_gym.scenarios.sampler import (
    OOD,
    OOD_RANGES,
    SEVERITY_RULES,
    SPLIT_ONSET_RANGES,
    SPLIT_SCALE_RANGES,
    SPLIT_SEEDS,
    SPLITS,
    HeldOutSplitError,
    ScenarioSampler,
    SeverityRule,
    check_training_split,
    fault_severity,
    fixed_split,
)
from maglev_gym.scenarios.scenario import (
    EPISODE_DURATION,
    FAULT_SENSORS,
    INITIAL_STATE_KEYS,
    Scenario,
    ScenarioError,
)

__all__ = [
    "ScenarioError",
    "Scenario",
    "CATALOGUE",
    "get_scenario",
    "list_scenarios",
    "SPLITS",
    "OOD",
    "OOD_RANGES",
    "HeldOutSplitError",
    "check_training_split",
    "SPLIT_SEEDS",
    "SPLIT_SCALE_RANGES",
    "SPLIT_ONSET_RANGES",
    "FAULT_SENSORS",
    "INITIAL_STATE_KEYS",
    "EPISODE_DURATION",
    "SEVERITY_RULES",
    "SeverityRule",
    "ScenarioSampler",
    "fixed_split",
    "fault_severity",
]
