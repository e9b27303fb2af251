"""Scenarios as data: a named catalogue and a split-aware random sampler.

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
=====  ========================  ===============  ==========

(``val`` is an independent draw from the training distribution; the union
is drawn by picking either half with probability 1/2.) The severity maps to
the fault parameters relative to the nominal magnitude ``m0`` of
:data:`~maglev_gym.faults.DEFAULT_MAGNITUDES` (:func:`fault_severity` inverts
it):

* ``bias``, ``drift``: ``magnitude = +-scale * m0`` (random sign);
* ``gain``: ``magnitude = 1 +- scale * (1 - m0)`` (deviation 0.2 at scale 1);
* ``noise``, ``coloured_zero``: ``magnitude = scale * m0``;
* ``intermittent``: ``mean_on = scale * 0.05 s`` (``mean_off`` 0.2 s);
* ``stuck``, ``dropout``: no severity; only the onset is held out.

The generator is ``np.random.default_rng(np.random.SeedSequence([SPLIT_SEEDS[split],
seed]))``; samples are named ``sampled-{split}-{k:06d}``. :func:`fixed_split`
gives the deterministic evaluation list of a split (seed 0; a shorter list is
a prefix of a longer one).
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_gym.faults import (
    DEFAULT_MAGNITUDES,
    FAULT_TYPES,
    FaultError,
    FaultSet,
    IntermittentFault,
    make_faults,
)
from maglev_gym.params import EMSParams, ParameterError
from maglev_gym.sensors import SensorError, SensorSpec
from maglev_gym.track import TrackError, TrackSpec

__all__ = [
    "ScenarioError",
    "Scenario",
    "CATALOGUE",
    "get_scenario",
    "list_scenarios",
    "SPLITS",
    "SPLIT_SEEDS",
    "SPLIT_SCALE_RANGES",
    "SPLIT_ONSET_RANGES",
    "FAULT_SENSORS",
    "INITIAL_STATE_KEYS",
    "ScenarioSampler",
    "fixed_split",
    "fault_severity",
]


class ScenarioError(ValueError):
    """A scenario is invalid, or an unknown scenario or split was requested."""


INITIAL_STATE_KEYS: tuple[str, ...] = ("gap", "current", "velocity")
"""Allowed initial-state keys: absolute gap [m], coil current [A], carriage velocity [m/s]."""

FAULT_SENSORS: tuple[str, ...] = ("gap", "flux", "current")
"""Sensors the catalogue and the sampler put faults on."""

EPISODE_DURATION = 5.0
"""Duration [s] of catalogue and sampled episodes."""

_NOMINAL_MEAN_ON: float = IntermittentFault.__dataclass_fields__["mean_on"].default


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


@dataclass(frozen=True)
class Scenario:
    """One benchmark scenario (plain data, validated on construction).

    Attributes:
        name: Unique, non-empty name.
        version: Integer version (>= 1); bump when the content changes.
        description: Human-readable description.
        track: :class:`~maglev_gym.track.TrackSpec` dict (stored with all
            fields filled in).
        faults: Fault spec dicts (stored with defaults resolved).
        params: :class:`~maglev_gym.params.EMSParams` overrides.
        sensors: :class:`~maglev_gym.sensors.SensorSpec` overrides.
        initial_state: ``None`` (env default) or a dict with keys among
            :data:`INITIAL_STATE_KEYS` (absolute gap [m] > 0, current [A],
            velocity [m/s]).
        duration: Episode duration [s] (> 0), or ``None`` for the env default.

    Raises:
        ScenarioError: any invalid field (the message names the scenario,
            the field and the value).
    """

    name: str
    version: int
    description: str
    track: dict[str, Any]
    faults: tuple[dict[str, Any], ...]
    params: dict[str, Any] = field(default_factory=dict)
    sensors: dict[str, Any] = field(default_factory=dict)
    initial_state: dict[str, float] | None = None
    duration: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ScenarioError(f"scenario name must be a non-empty string, got {self.name!r}")
        where = f"scenario {self.name!r}"
        if not isinstance(self.version, (int, np.integer)) or isinstance(self.version, bool) \
                or self.version < 1:
            raise ScenarioError(f"{where}: version = {self.version!r} must be an integer >= 1")
        if not isinstance(self.description, str):
            raise ScenarioError(f"{where}: description must be a string, got "
                                f"{self.description!r}")
        set_ = object.__setattr__
        set_(self, "version", int(self.version))
        try:
            set_(self, "track", TrackSpec.from_dict(self.track).to_dict())
        except TrackError as err:
            raise ScenarioError(f"{where}: track: {err}") from err
        for key in ("params", "sensors"):
            if not isinstance(getattr(self, key), Mapping):
                raise ScenarioError(f"{where}: {key} must be a dict, got "
                                    f"{getattr(self, key)!r}")
        try:
            EMSParams.from_dict(self.params)
        except ParameterError as err:
            raise ScenarioError(f"{where}: params: {err}") from err
        set_(self, "params", copy.deepcopy(dict(self.params)))
        try:
            sensor_spec = SensorSpec.from_dict(dict(self.sensors))
        except (SensorError, TypeError, ValueError) as err:
            raise ScenarioError(f"{where}: sensors: {err}") from err
        set_(self, "sensors", {k: (list(v) if isinstance(v, tuple) else copy.deepcopy(v))
                               for k, v in self.sensors.items()})
        if isinstance(self.faults, (Mapping, str)) or not isinstance(self.faults, Sequence):
            raise ScenarioError(f"{where}: faults must be a list of dicts, got {self.faults!r}")
        try:
            built = make_faults(list(self.faults))
            FaultSet(built, sensor_spec.names)
        except FaultError as err:
            raise ScenarioError(f"{where}: faults: {err}") from err
        set_(self, "faults", tuple(f.to_dict() for f in built))
        if self.initial_state is not None:
            set_(self, "initial_state", self._check_initial_state(where, self.initial_state))
        if self.duration is not None:
            if not _is_real(self.duration) or not (math.isfinite(self.duration)
                                                   and self.duration > 0):
                raise ScenarioError(f"{where}: duration = {self.duration!r} must be a finite "
                                    "number > 0 or None")
            set_(self, "duration", float(self.duration))

    @staticmethod
    def _check_initial_state(where: str, state: Any) -> dict[str, float]:
        if not isinstance(state, Mapping):
            raise ScenarioError(f"{where}: initial_state must be a dict or None, got {state!r}")
        unknown = sorted(set(state) - set(INITIAL_STATE_KEYS))
        if unknown:
            raise ScenarioError(f"{where}: unknown initial_state key(s) {unknown}; allowed: "
                                f"{list(INITIAL_STATE_KEYS)}")
        out = {}
        for key, value in state.items():
            if not _is_real(value) or not math.isfinite(value):
                raise ScenarioError(f"{where}: initial_state[{key!r}] = {value!r} must be a "
                                    "finite number")
            out[key] = float(value)
        if "gap" in out and not out["gap"] > 0:
            raise ScenarioError(f"{where}: initial_state['gap'] = {out['gap']!r} must be > 0 "
                                "(absolute gap in m)")
        return out

    # ----------------------------------------------------------- conversions
    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict of all fields (deep copy)."""
        return {
            "name": self.name,
            "version": self.version,
            "description": self.description,
            "track": dict(self.track),
            "faults": [dict(f) for f in self.faults],
            "params": copy.deepcopy(self.params),
            "sensors": copy.deepcopy(self.sensors),
            "initial_state": None if self.initial_state is None else dict(self.initial_state),
            "duration": self.duration,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        """Build from a dict as written by :meth:`to_dict`.

        Raises:
            ScenarioError: not a dict, unknown or missing keys, or invalid content.
        """
        if not isinstance(data, Mapping):
            raise ScenarioError(f"scenario must be a dict, got {type(data).__name__}")
        fields_ = list(dataclasses.fields(cls))
        allowed = [f.name for f in fields_]
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise ScenarioError(f"unknown scenario key(s) {unknown}; allowed: {allowed}")
        missing_ = dataclasses.MISSING
        required = [f.name for f in fields_
                    if f.default is missing_ and f.default_factory is missing_]
        missing = [k for k in required if k not in data]
        if missing:
            raise ScenarioError(f"scenario {data.get('name')!r} lacks key(s) {missing}; "
                                f"required: {required}")
        kwargs = dict(data)
        if isinstance(kwargs.get("faults"), list):
            kwargs["faults"] = tuple(kwargs["faults"])
        return cls(**kwargs)

    def to_json(self, **kwargs: Any) -> str:
        """JSON text of :meth:`to_dict` (keyword arguments go to :func:`json.dumps`)."""
        return json.dumps(self.to_dict(), **kwargs)

    @classmethod
    def from_json(cls, text: str) -> Scenario:
        """Build from JSON text.

        Raises:
            ScenarioError: invalid JSON or content.
        """
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ScenarioError(f"scenario JSON is invalid: {err}") from err
        return cls.from_dict(data)

    def replace(self, **changes: Any) -> Scenario:
        """Copy with some fields changed (validated).

        Raises:
            ScenarioError: unknown field or invalid content.
        """
        return Scenario.from_dict({**self.to_dict(), **changes})

    def to_options(self) -> dict[str, Any]:
        """Options for the env's ``reset(options=...)``.

        Returns:
            ``{"track": dict, "faults": [dict, ...], "params": dict,
            "sensors": dict, "initial_state": dict | None}`` (fresh copies).
        """
        d = self.to_dict()
        return {k: d[k] for k in ("track", "faults", "params", "sensors", "initial_state")}


# ---------------------------------------------------------------- catalogue
def _fault_phrase(ftype: str, sensor: str) -> str:
    m = DEFAULT_MAGNITUDES[ftype][sensor]
    unit = {"gap": "m", "flux": "T", "current": "A"}[sensor]
    return {
        "bias": f"offset +{m:g} {unit}",
        "drift": f"drift +{m:g} {unit}/s",
        "gain": f"gain x{m:g}",
        "stuck": "frozen at the last pre-onset reading",
        "noise": f"extra white noise, std {m:g} {unit}",
        "dropout": "reads 0",
        "intermittent": f"drops to 0 for ~{_NOMINAL_MEAN_ON:g} s at random (two-state Markov)",
        "coloured_zero": f"coloured noise around 0 {unit}, std {m:g} {unit}, 20 Hz",
    }[ftype]


def _build_catalogue() -> dict[str, Scenario]:
    det = {"mode": "deterministic"}
    rough = {"mode": "stochastic"}
    both = {"mode": "both"}
    paper_fault = {"type": "coloured_zero", "sensor": "gap", "onset": 1.0, "duration": None,
                   "magnitude": 1e-3, "level": 0.0, "cutoff_hz": 20.0}
    items = [
        Scenario("nominal-gradient", 1, "Fault-free; 5 % gradient transition at 15 m/s "
                 "(jerk-limited S-curve from 0.5 s).", det, (), duration=EPISODE_DURATION),
        Scenario("nominal-rough", 1, "Fault-free; rough track A_r = 1e-7 m at 15 m/s.", rough,
                 (), duration=EPISODE_DURATION),
        Scenario("paper-gap-failure-gradient", 1, "Source's fault (spec section 10): at t = 1 s "
                 "the gap sensor reads coloured noise around 0 m (std 1 mm, 20 Hz); gradient "
                 "track.", det, (paper_fault,), duration=EPISODE_DURATION),
        Scenario("paper-gap-failure-rough", 1, "Source's fault (spec section 10): at t = 1 s "
                 "the gap sensor reads coloured noise around 0 m (std 1 mm, 20 Hz); rough "
                 "track.", rough, (paper_fault,), duration=EPISODE_DURATION),
    ]
    for ftype in FAULT_TYPES:
        for sensor in FAULT_SENSORS:
            spec = {"type": ftype, "sensor": sensor, "onset": 1.0, "duration": None,
                    "magnitude": DEFAULT_MAGNITUDES[ftype][sensor]}
            items.append(Scenario(
                f"{ftype}-{sensor}", 1,
                f"{sensor} sensor {ftype} fault at t = 1 s, permanent: "
                f"{_fault_phrase(ftype, sensor)}; gradient + rough track.",
                both, (spec,), duration=EPISODE_DURATION,
            ))
    return {s.name: s for s in items}


CATALOGUE: dict[str, Scenario] = _build_catalogue()
"""Named scenarios (see the module docstring)."""


def list_scenarios() -> list[str]:
    """Names of the catalogue scenarios, in catalogue order."""
    return list(CATALOGUE)


def get_scenario(name: str) -> Scenario:
    """Catalogue scenario by name (a deep copy: mutating it leaves the catalogue intact).

    Raises:
        ScenarioError: unknown name (the message lists close names, or all names).
    """
    try:
        return copy.deepcopy(CATALOGUE[name])
    except (KeyError, TypeError):
        pass
    close = difflib.get_close_matches(str(name), list(CATALOGUE), n=5, cutoff=0.5)
    hint = f"did you mean {close}?" if close else f"available: {list(CATALOGUE)}"
    raise ScenarioError(f"unknown scenario {name!r}; {hint}")


# ------------------------------------------------------------------ sampler
SPLITS: tuple[str, ...] = ("train", "val", "test")
SPLIT_SEEDS: dict[str, int] = {"train": 1001, "val": 2002, "test": 3003}
SPLIT_SCALE_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "train": ((0.5, 1.0), (1.5, 2.0)),
    "val": ((0.5, 1.0), (1.5, 2.0)),
    "test": ((1.0, 1.5),),
}
"""Half-open severity-scale intervals per split (a union when several)."""
SPLIT_ONSET_RANGES: dict[str, tuple[float, float]] = {
    "train": (0.5, 2.0),
    "val": (0.5, 2.0),
    "test": (2.0, 3.0),
}
"""Half-open onset-time intervals [s] per split."""

_TRACK_MODES = ("deterministic", "stochastic", "both")
_SPEED_RANGE = (10.0, 20.0)
_LOG10_ROUGHNESS_RANGE = (math.log10(3e-8), math.log10(3e-7))
_GRADIENT_RANGE = (0.02, 0.06)
_TRANSIENT_DURATION_RANGE = (0.5, 1.5)


def fault_severity(spec: Mapping[str, Any]) -> float | None:
    """Severity scale of a fault spec relative to its nominal magnitude.

    The inverse of the sampler's mapping (module docstring): 1.0 for the
    catalogue's nominal faults; ``None`` for types without a severity
    (``stuck``, ``dropout``) or unknown types.
    """
    ftype = spec.get("type")
    sensor = spec.get("sensor")
    if ftype == "intermittent":
        return float(spec.get("mean_on", _NOMINAL_MEAN_ON)) / _NOMINAL_MEAN_ON
    if ftype not in DEFAULT_MAGNITUDES or sensor not in DEFAULT_MAGNITUDES[ftype]:
        return None
    m0 = DEFAULT_MAGNITUDES[ftype][sensor]
    m = spec.get("magnitude")
    m = m0 if m is None else float(m)
    if ftype in ("bias", "drift"):
        return abs(m) / m0
    if ftype == "gain":
        return abs(m - 1.0) / abs(1.0 - m0)
    if ftype in ("noise", "coloured_zero"):
        return m / m0
    return None


class ScenarioSampler:
    """Random scenarios for one split (module docstring: ranges per split).

    Args:
        split: One of :data:`SPLITS`.
        seed: User seed, combined with the split's fixed seed.
        fault_prob: Probability that a sample has a fault, in [0, 1].
        fault_types: Fault types to draw from (default all of
            :data:`~maglev_gym.faults.FAULT_TYPES`).
        sensors: Sensors to put faults on (subset of :data:`FAULT_SENSORS`).
        transient_prob: Probability that a fault has a finite duration
            (U[0.5, 1.5) s) instead of being permanent, in [0, 1].
        duration: Episode duration [s] of the sampled scenarios (> 0).

    The sampler is callable (``sampler(rng)`` is :meth:`sample`), so it can be
    passed as an env's ``scenario_sampler``.

    Raises:
        ScenarioError: an unknown split, type or sensor, or a probability outside [0, 1].
    """

    def __init__(self, split: str, seed: int = 0, fault_prob: float = 0.8, *,
                 fault_types: Sequence[str] = FAULT_TYPES,
                 sensors: Sequence[str] = FAULT_SENSORS,
                 transient_prob: float = 0.25,
                 duration: float = EPISODE_DURATION) -> None:
        if split not in SPLITS:
            raise ScenarioError(f"unknown split {split!r}; allowed: {SPLITS}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ScenarioError(f"seed = {seed!r} must be an integer >= 0")
        for name, p in (("fault_prob", fault_prob), ("transient_prob", transient_prob)):
            if not _is_real(p) or not 0.0 <= p <= 1.0:
                raise ScenarioError(f"{name} = {p!r} must be in [0, 1]")
        fault_types = tuple(fault_types)
        bad = [t for t in fault_types if t not in FAULT_TYPES]
        if bad or not fault_types:
            raise ScenarioError(f"fault_types {list(fault_types)!r} must be a non-empty subset "
                                f"of {FAULT_TYPES}")
        sensors = tuple(sensors)
        bad = [s for s in sensors if s not in FAULT_SENSORS]
        if bad or not sensors:
            raise ScenarioError(f"sensors {list(sensors)!r} must be a non-empty subset of "
                                f"{FAULT_SENSORS}")
        if not _is_real(duration) or not (math.isfinite(duration) and duration > 0):
            raise ScenarioError(f"duration = {duration!r} must be a finite number > 0")
        self.split = split
        self.seed = int(seed)
        self.fault_prob = float(fault_prob)
        self.transient_prob = float(transient_prob)
        self.fault_types = fault_types
        self.sensors = sensors
        self.duration = float(duration)
        self._rng = np.random.default_rng(np.random.SeedSequence([SPLIT_SEEDS[split], seed]))
        self._count = 0

    @property
    def fault_free_prob(self) -> float:
        """Probability that a sample has no fault (``1 - fault_prob``)."""
        return 1.0 - self.fault_prob

    @property
    def count(self) -> int:
        """Number of scenarios sampled so far."""
        return self._count

    def _scale(self, rng: np.random.Generator) -> float:
        ranges = SPLIT_SCALE_RANGES[self.split]
        lo, hi = ranges[int(rng.integers(len(ranges)))]
        return float(rng.uniform(lo, hi))

    def _fault(self, rng: np.random.Generator) -> tuple[dict[str, Any], str]:
        ftype = self.fault_types[int(rng.integers(len(self.fault_types)))]
        sensor = self.sensors[int(rng.integers(len(self.sensors)))]
        scale = self._scale(rng)
        onset = float(rng.uniform(*SPLIT_ONSET_RANGES[self.split]))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        duration = (float(rng.uniform(*_TRANSIENT_DURATION_RANGE))
                    if rng.random() < self.transient_prob else None)
        m0 = DEFAULT_MAGNITUDES[ftype][sensor]
        spec: dict[str, Any] = {"type": ftype, "sensor": sensor, "onset": onset,
                                "duration": duration}
        if ftype in ("bias", "drift"):
            spec["magnitude"] = sign * scale * m0
        elif ftype == "gain":
            spec["magnitude"] = 1.0 + sign * scale * (1.0 - m0)
        elif ftype in ("noise", "coloured_zero"):
            spec["magnitude"] = scale * m0
        elif ftype == "intermittent":
            spec["mean_on"] = scale * _NOMINAL_MEAN_ON
        severity = "" if fault_severity(spec) is None else f", severity {scale:.3f}"
        span = "permanent" if duration is None else f"for {duration:.3f} s"
        return spec, f"{ftype} on {sensor} at {onset:.3f} s {span}{severity}"

    def sample(self, rng: np.random.Generator | None = None) -> Scenario:
        """Draw the next scenario (named ``sampled-{split}-{k:06d}``).

        Args:
            rng: Draw from this generator instead of the sampler's own
                split-seeded one (e.g. the env's ``np_random``, so that env
                seeds fix the scenarios); the split's ranges still apply.
        """
        rng = self._rng if rng is None else rng
        mode = _TRACK_MODES[int(rng.integers(len(_TRACK_MODES)))]
        speed = float(rng.uniform(*_SPEED_RANGE))
        roughness = float(10.0 ** rng.uniform(*_LOG10_ROUGHNESS_RANGE))
        gradient = float(rng.uniform(*_GRADIENT_RANGE)) * (1.0 if rng.random() < 0.5 else -1.0)
        track = {"mode": mode, "speed": speed, "roughness": roughness, "gradient": gradient}
        faults: tuple[dict[str, Any], ...] = ()
        what = "no fault"
        if rng.random() < self.fault_prob:
            spec, what = self._fault(rng)
            faults = (spec,)
        name = f"sampled-{self.split}-{self._count:06d}"
        self._count += 1
        desc = (f"Sampled ({self.split} split, seed {self.seed}): {what}; track {mode}, "
                f"{speed:.2f} m/s, A_r {roughness:.3g} m, gradient {gradient:+.4f}.")
        return Scenario(name, 1, desc, track, faults, duration=self.duration)

    def __call__(self, rng: np.random.Generator | None = None) -> Scenario:
        """Same as :meth:`sample`, so the sampler is an env ``scenario_sampler``."""
        return self.sample(rng)

    def samples(self, n: int) -> list[Scenario]:
        """Draw the next ``n`` scenarios.

        Raises:
            ScenarioError: ``n`` is not an integer >= 0.
        """
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ScenarioError(f"n = {n!r} must be an integer >= 0")
        return [self.sample() for _ in range(int(n))]


def fixed_split(split: str, n: int) -> list[Scenario]:
    """The split's fixed scenario list (sampler seed 0, default settings).

    Deterministic: the same every call, and a prefix of any longer list.

    Raises:
        ScenarioError: unknown split or bad ``n``.
    """
    return ScenarioSampler(split, seed=0).samples(n)
