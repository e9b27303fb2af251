"""Sensor faults as small composable objects.

A :class:`Fault` corrupts the reading of one sensor (``gap``, ``flux``,
``current`` or ``accel``, see :data:`maglev_gym.sensors.SENSOR_NAMES`) inside
its *window* ``onset <= t < onset + duration`` (``duration=None``: permanent).
Its :meth:`Fault.apply` is called at **every** control step with the (noisy)
healthy reading, also before the onset, so that stateful faults (``stuck``)
can remember the last healthy value. A :class:`FaultSet` composes several
faults over the sensors of one environment.

Fault types (ids are 1-based positions in :data:`FAULT_TYPES`; 0 = healthy):

==  =================  ================================  =====================  ===================
id  type               reading inside the window         ``magnitude`` (unit)   extra parameters
==  =================  ================================  =====================  ===================
1   ``bias``           ``y + magnitude``                 offset (sensor unit)   --
2   ``drift``          ``y + magnitude * (t - onset)``   rate (unit / s)        --
3   ``gain``           ``y * magnitude``                 factor (-)             --
4   ``stuck``          last reading before the onset     unused                 --
5   ``noise``          ``y + N(0, magnitude^2)``         extra std (unit)       --
6   ``dropout``        ``value`` (0.0 or NaN)            unused                 ``value``
7   ``intermittent``   0.0 while "on", else ``y``        unused                 ``mean_on`` [s],
                                                                                ``mean_off`` [s]
8   ``coloured_zero``  ``level + x`` (coloured ``x``)    stationary std of x    ``level`` (unit),
                                                                                ``cutoff_hz`` [Hz]
==  =================  ================================  =====================  ===================

Details:

* ``stuck``: frozen at the reading of the last step before the window; if the
  window starts at the first step seen, at the first reading inside it.
* ``dropout``: reads ``value``: 0.0 by default, NaN with ``value="nan"``
  (a string, so that specs stay plain JSON).
* ``intermittent``: a two-state continuous-time Markov chain with mean dwell
  times ``mean_on`` / ``mean_off`` [s] (defaults 0.05 s / 0.2 s), sampled
  exactly at the step times; it starts "on" at the onset. The long-run
  on-fraction is ``mean_on / (mean_on + mean_off)``.
* ``coloured_zero``: the failure of docs/model.md §8.4 -- the output varies
  around the absolute reading ``level`` (default 0.0) as first-order low-pass
  coloured noise: an Ornstein-Uhlenbeck process with corner frequency
  ``cutoff_hz`` (default 20 Hz) and stationary std ``magnitude``, discretised
  exactly: ``x_k = phi x_{k-1} + magnitude sqrt(1 - phi^2) w_k`` with
  ``phi = exp(-2 pi cutoff_hz dt)``; ``x`` starts from its stationary
  distribution at the onset.

Default magnitudes (:data:`DEFAULT_MAGNITUDES`, used when ``magnitude`` is
omitted and as the scenarios' nominal severities). They are chosen to be
clearly significant against the healthy noise (1.5e-4 m, 0.01 T, 0.1 A,
0.01 m/s^2) and the operating point (G_o = 15 mm, B_o = 1 T, I_o = 10 A) while
staying physically plausible:

===============  ==========  =========  ========  ===========
type             gap [m]     flux [T]   current   accel
===============  ==========  =========  ========  ===========
bias             2e-3        0.1        1.0 A     0.5 m/s^2
drift (per s)    2e-3        0.1        1.0 A     0.5 m/s^2
gain             0.8         0.8        0.8       0.8
noise (std)      1e-3        0.05       0.5 A     0.1 m/s^2
coloured_zero    1e-3        0.05       0.5 A     0.1 m/s^2
stuck, dropout,  0 (unused)  0          0         0
intermittent
===============  ==========  =========  ========  ===========

All randomness comes from the ``numpy.random.Generator`` passed to
:meth:`Fault.apply`; the same generator state gives the same output. Faults
are built from plain dicts (``{"type": "bias", "sensor": "gap", "onset": 1.0,
"magnitude": 0.002}``) with :func:`make_fault`; unknown types, unknown keys and
bad values raise :class:`FaultError` naming the value and what is allowed.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from maglev_gym import fault_kernel as fk
from maglev_gym._spec import is_real
from maglev_gym.fault_registry import (
    FAULT_REGISTRY,
    FAULT_TYPE_IDS,
    FAULT_TYPES,
    FaultError,
    fault_type_id,
    fault_type_name,
    register_fault,
    unregister_fault,
)
from maglev_gym.rng import seed_state
from maglev_gym.sensors import SENSOR_NAMES

__all__ = [
    "FaultError",
    "Fault",
    "BiasFault",
    "DriftFault",
    "GainFault",
    "StuckFault",
    "NoiseFault",
    "DropoutFault",
    "IntermittentFault",
    "ColouredZeroFault",
    "FaultSet",
    "FAULT_TYPES",
    "FAULT_REGISTRY",
    "FAULT_TYPE_IDS",
    "DEFAULT_MAGNITUDES",
    "register_fault",
    "unregister_fault",
    "make_fault",
    "make_faults",
    "check_faults",
    "fault_type_id",
    "fault_type_name",
]


DEFAULT_MAGNITUDES: dict[str, dict[str, float]] = {
    "bias": {"gap": 2e-3, "flux": 0.1, "current": 1.0, "accel": 0.5},
    "drift": {"gap": 2e-3, "flux": 0.1, "current": 1.0, "accel": 0.5},
    "gain": {"gap": 0.8, "flux": 0.8, "current": 0.8, "accel": 0.8},
    "stuck": {"gap": 0.0, "flux": 0.0, "current": 0.0, "accel": 0.0},
    "noise": {"gap": 1e-3, "flux": 0.05, "current": 0.5, "accel": 0.1},
    "dropout": {"gap": 0.0, "flux": 0.0, "current": 0.0, "accel": 0.0},
    "intermittent": {"gap": 0.0, "flux": 0.0, "current": 0.0, "accel": 0.0},
    "coloured_zero": {"gap": 1e-3, "flux": 0.05, "current": 0.5, "accel": 0.1},
}
"""Default ``magnitude`` per fault type and sensor (see the module docstring)."""

_BASE_KEYS = ("type", "sensor", "onset", "duration", "magnitude")


def _real(owner: str, name: str, value: Any, *, low: float = -math.inf,
          low_open: bool = False) -> float:
    """Check that ``value`` is a finite real number ``>= low`` (``> low`` if open)."""
    if not is_real(value):
        raise FaultError(f"{owner}.{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise FaultError(f"{owner}.{name} = {value!r} must be finite")
    if (low_open and not value > low) or value < low:
        bound = f"> {low}" if low_open else f">= {low}"
        raise FaultError(f"{owner}.{name} = {value!r} must be {bound}")
    return value


@dataclass(kw_only=True)
class Fault(abc.ABC):
    """Base class of a fault on one sensor.

    Attributes:
        sensor: Sensor name, one of :data:`~maglev_gym.sensors.SENSOR_NAMES`.
        onset: Start of the fault window [s] (finite, >= 0).
        duration: Length of the window [s] (finite, > 0), or ``None`` for a
            permanent fault.
        magnitude: Severity; its meaning depends on the type (module
            docstring). ``None`` takes :data:`DEFAULT_MAGNITUDES` for the
            type and sensor.
    """

    type_name: ClassVar[str] = ""
    magnitude_min: ClassVar[float] = -math.inf
    """Smallest allowed magnitude (e.g. 0 for a std)."""

    sensor: str
    onset: float = 0.0
    duration: float | None = None
    magnitude: float | None = None

    def __post_init__(self) -> None:
        owner = f"{self.type_name or type(self).__name__} fault"
        if not isinstance(self.sensor, str) or self.sensor not in SENSOR_NAMES:
            raise FaultError(f"{owner}.sensor = {self.sensor!r} unknown; allowed: {SENSOR_NAMES}")
        self.onset = _real(owner, "onset", self.onset, low=0.0)
        if self.duration is not None:
            self.duration = _real(owner, "duration", self.duration, low=0.0, low_open=True)
        if self.magnitude is None:
            self.magnitude = DEFAULT_MAGNITUDES.get(self.type_name, {}).get(self.sensor, 0.0)
        self.magnitude = _real(owner, "magnitude", self.magnitude, low=self.magnitude_min)
        self._validate_params(owner)

    def _validate_params(self, owner: str) -> None:  # noqa: B027 - optional hook
        """Validate (and normalise) type-specific parameters; override in subclasses."""

    # ------------------------------------------------------------------ window
    @property
    def end(self) -> float:
        """End of the window [s] (``inf`` when permanent)."""
        return math.inf if self.duration is None else self.onset + self.duration

    def window_active(self, t: float) -> bool:
        """Whether ``onset <= t < onset + duration``."""
        return self.onset <= t < self.end

    def label(self, t: float) -> bool:
        """Whether the fault currently corrupts the reading.

        Equal to :meth:`window_active` except for ``intermittent``, where it is
        also false during "off" dwells. Stateful types answer for the state
        after the most recent :meth:`apply`.
        """
        return self.window_active(t)

    # ------------------------------------------------------------------- state
    def reset(self, rng: np.random.Generator) -> None:  # noqa: B027 - optional hook
        """Clear internal state; called at every episode reset.

        Args:
            rng: The fault generator of the episode (unused by the built-in
                types, which draw lazily in :meth:`apply`).
        """

    @abc.abstractmethod
    def apply(self, t: float, value: float, rng: np.random.Generator) -> float:
        """Return the (possibly faulty) reading at time ``t``.

        Call at every control step, with non-decreasing ``t``, also outside
        the window.

        Args:
            t: Time of the reading [s].
            value: The healthy (noisy) reading of the sensor.
            rng: Generator for the fault's randomness.

        Returns:
            The reading the controller sees.
        """

    # ----------------------------------------------------------- conversions
    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        """Names of the type-specific parameters."""
        return tuple(
            f.name for f in dataclasses.fields(cls)
            if f.init and not f.name.startswith("_") and f.name not in _BASE_KEYS
        )

    @classmethod
    def allowed_keys(cls) -> tuple[str, ...]:
        """Keys accepted in a spec dict of this type."""
        return _BASE_KEYS + cls.param_names()

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly spec dict, with defaults resolved."""
        out: dict[str, Any] = {
            "type": self.type_name,
            "sensor": self.sensor,
            "onset": self.onset,
            "duration": self.duration,
            "magnitude": self.magnitude,
        }
        for name in self.param_names():
            out[name] = getattr(self, name)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Fault:
        """Build a fault from a spec dict.

        On :class:`Fault` itself the ``"type"`` key picks the class; on a
        subclass it may be omitted but must match if given.

        Raises:
            FaultError: not a mapping, missing/unknown type, unknown keys, or a bad value.
        """
        if not isinstance(data, Mapping):
            raise FaultError(f"fault spec must be a dict, got {type(data).__name__}: {data!r}")
        data = dict(data)
        type_name = data.pop("type", None)
        if cls is Fault:
            if type_name is None:
                raise FaultError(f"fault spec {data!r} lacks 'type'; registered: "
                                 f"{sorted(FAULT_REGISTRY)}")
            if type_name not in FAULT_REGISTRY:
                raise FaultError(
                    f"unknown fault type {type_name!r}; registered: {sorted(FAULT_REGISTRY)}"
                )
            target = FAULT_REGISTRY[type_name]
        else:
            if type_name is not None and type_name != cls.type_name:
                raise FaultError(
                    f"spec type {type_name!r} does not match class {cls.__name__} "
                    f"({cls.type_name!r})"
                )
            target = cls
        allowed = target.allowed_keys()
        unknown = sorted(set(data) - set(allowed))
        if unknown:
            raise FaultError(
                f"unknown key(s) {unknown} for fault type {target.type_name!r}; "
                f"allowed: {list(allowed)}"
            )
        if "sensor" not in data:
            raise FaultError(f"fault spec of type {target.type_name!r} lacks 'sensor'; "
                             f"allowed: {SENSOR_NAMES}")
        return target(**data)

    def copy(self) -> Fault:
        """A fresh fault with the same spec and cleared state."""
        return type(self).from_dict(self.to_dict())


def _check_time(fault: Fault, t: float, last_t: float | None) -> float:
    """Step length since the previous call; time must not go backwards."""
    if last_t is None:
        return 0.0
    dt = t - last_t
    if dt < 0:
        raise FaultError(
            f"{fault.type_name} fault: apply(t={t!r}) after t={last_t!r}; time must be "
            "non-decreasing within an episode (call reset() between episodes)"
        )
    return dt


@dataclass(kw_only=True)
class CompiledFault(Fault):
    """A built-in fault whose step is :func:`maglev_gym.fault_kernel.fault_step`.

    The same compiled step runs here (one reading at a time) and in the env's
    batch engine (all faulty envs at once), so each type's logic exists once.
    Randomness comes from the fault's own xoshiro256** stream, seeded from the
    generator given to :meth:`reset` (or to the first :meth:`apply` after
    construction); types that draw nothing take nothing from it.
    """

    kind: ClassVar[int] = 0
    _st: np.ndarray = field(default=None, init=False, repr=False, compare=False)
    _S: np.ndarray | None = field(default=None, init=False, repr=False, compare=False)
    _last_t: float | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        self._st = fk.initial_state().reshape(fk.N_STATE, 1)

    def kernel_params(self) -> tuple[float, float]:
        """``(p0, p1)`` of the compiled step (:data:`maglev_gym.fault_kernel.PARAMS`)."""
        return 0.0, 0.0

    def reset(self, rng: np.random.Generator) -> None:
        self._st = fk.initial_state().reshape(fk.N_STATE, 1)
        self._S = seed_state(rng).reshape(4, 1) if self.kind in fk.RANDOM_KINDS else None
        self._last_t = None

    def apply(self, t: float, value: float, rng: np.random.Generator) -> float:
        _check_time(self, t, self._last_t)
        self._last_t = t
        if self._S is None:
            self._S = (seed_state(rng) if self.kind in fk.RANDOM_KINDS
                       else np.zeros(4, dtype=np.uint64)).reshape(4, 1)
        p0, p1 = self.kernel_params()
        return fk.fault_step(self.kind, float(t), float(value), self.onset, self.end,
                             float(self.magnitude), p0, p1, self._st, self._S, 0)


@register_fault
@dataclass(kw_only=True)
class BiasFault(CompiledFault):
    """Constant offset: ``y + magnitude`` [sensor unit]."""

    type_name: ClassVar[str] = "bias"
    kind: ClassVar[int] = fk.BIAS


@register_fault
@dataclass(kw_only=True)
class DriftFault(CompiledFault):
    """Linear drift from the onset: ``y + magnitude * (t - onset)`` (magnitude per s)."""

    type_name: ClassVar[str] = "drift"
    kind: ClassVar[int] = fk.DRIFT


@register_fault
@dataclass(kw_only=True)
class GainFault(CompiledFault):
    """Scale-factor error: ``y * magnitude`` (dimensionless factor)."""

    type_name: ClassVar[str] = "gain"
    kind: ClassVar[int] = fk.GAIN


@register_fault
@dataclass(kw_only=True)
class StuckFault(CompiledFault):
    """Output frozen at the last reading before the onset (``magnitude`` unused)."""

    type_name: ClassVar[str] = "stuck"
    kind: ClassVar[int] = fk.STUCK


@register_fault
@dataclass(kw_only=True)
class NoiseFault(CompiledFault):
    """Precision loss: ``y + N(0, magnitude^2)`` (magnitude = extra std, >= 0)."""

    type_name: ClassVar[str] = "noise"
    kind: ClassVar[int] = fk.NOISE
    magnitude_min: ClassVar[float] = 0.0


@register_fault
@dataclass(kw_only=True)
class DropoutFault(CompiledFault):
    """Signal lost: the reading is ``value`` (default 0.0; ``"nan"`` for NaN).

    Attributes:
        value: A finite number, or the string ``"nan"``.
    """

    type_name: ClassVar[str] = "dropout"
    kind: ClassVar[int] = fk.DROPOUT
    value: float | str = 0.0
    _out: float = field(default=0.0, init=False, repr=False, compare=False)

    def _validate_params(self, owner: str) -> None:
        if isinstance(self.value, str):
            if self.value.lower() != "nan":
                raise FaultError(f"{owner}.value = {self.value!r} must be a number or 'nan'")
            self.value = "nan"
            self._out = math.nan
        else:
            self.value = _real(owner, "value", self.value)
            self._out = self.value

    def kernel_params(self) -> tuple[float, float]:
        return self._out, 0.0


@register_fault
@dataclass(kw_only=True)
class IntermittentFault(CompiledFault):
    """Random on/off dropouts to 0.0 (a two-state Markov chain).

    Starts "on" at the onset; each later step switches with the exact
    two-state transition probability over the step (rates ``1/mean_on``,
    ``1/mean_off``).

    Attributes:
        mean_on: Mean dwell time in the "on" (dropped-out) state [s] (> 0).
        mean_off: Mean dwell time in the "off" (healthy) state [s] (> 0).
    """

    type_name: ClassVar[str] = "intermittent"
    kind: ClassVar[int] = fk.INTERMITTENT
    mean_on: float = 0.05
    mean_off: float = 0.2

    def _validate_params(self, owner: str) -> None:
        self.mean_on = _real(owner, "mean_on", self.mean_on, low=0.0, low_open=True)
        self.mean_off = _real(owner, "mean_off", self.mean_off, low=0.0, low_open=True)

    @property
    def on_fraction(self) -> float:
        """Long-run fraction of time "on": ``mean_on / (mean_on + mean_off)``."""
        return self.mean_on / (self.mean_on + self.mean_off)

    def kernel_params(self) -> tuple[float, float]:
        return self.mean_on, self.mean_off

    def label(self, t: float) -> bool:
        return self.window_active(t) and bool(self._st[2, 0])


@register_fault
@dataclass(kw_only=True)
class ColouredZeroFault(CompiledFault):
    """Sensor damaged: output is coloured noise around ``level`` (docs/model.md §8.4).

    ``x_k = phi x_{k-1} + magnitude sqrt(1 - phi^2) w_k``, ``phi = exp(-2 pi cutoff_hz dt)``
    (exact discretisation of an Ornstein-Uhlenbeck process), ``x`` drawn from its
    stationary distribution at the first step in the window.

    Attributes:
        level: Absolute reading the output varies around (sensor unit).
        cutoff_hz: Corner frequency of the first-order low-pass [Hz] (> 0).
    """

    type_name: ClassVar[str] = "coloured_zero"
    kind: ClassVar[int] = fk.COLOURED
    magnitude_min: ClassVar[float] = 0.0
    level: float = 0.0
    cutoff_hz: float = 20.0

    def _validate_params(self, owner: str) -> None:
        self.level = _real(owner, "level", self.level)
        self.cutoff_hz = _real(owner, "cutoff_hz", self.cutoff_hz, low=0.0, low_open=True)

    def ar_coefficient(self, dt: float) -> float:
        """AR(1) coefficient ``exp(-2 pi cutoff_hz dt)`` for a step ``dt`` [s]."""
        return math.exp(-2.0 * math.pi * self.cutoff_hz * dt)

    def kernel_params(self) -> tuple[float, float]:
        return self.level, self.cutoff_hz


def make_fault(spec: Mapping[str, Any] | Fault) -> Fault:
    """Build a fault from a spec dict (or a fresh copy of a :class:`Fault`).

    Raises:
        FaultError: invalid spec (see :meth:`Fault.from_dict`).
    """
    if isinstance(spec, Fault):
        return spec.copy()
    return Fault.from_dict(spec)


def make_faults(specs: Sequence[Mapping[str, Any] | Fault] | None) -> list[Fault]:
    """Build a list of faults from spec dicts (``None`` -> ``[]``).

    Raises:
        FaultError: a spec is invalid; the message gives its position.
    """
    if specs is None:
        return []
    _check_list(specs)
    return [_build(k, spec, copy=True) for k, spec in enumerate(specs)]


def check_faults(faults: Sequence[Mapping[str, Any] | Fault],
                 sensor_names: Sequence[str]) -> tuple[Fault, ...]:
    """Faults validated for an env observing ``sensor_names``: the one check on the way to a reset.

    Spec dicts are built (which validates them); :class:`Fault` objects are
    taken as they are (already valid; not copied). Every fault must be on an
    observed sensor.

    Raises:
        FaultError: not a list, an invalid spec (the message gives its
            position), bad sensor names or a fault on a sensor that is not observed.
    """
    _check_list(faults)
    index = _sensor_index(sensor_names)
    built = tuple(_build(k, f, copy=False) for k, f in enumerate(faults))
    _check_observed(built, index)
    return built


def _check_list(specs: Any) -> None:
    if isinstance(specs, (Mapping, str, bytes)) or not isinstance(specs, Sequence):
        raise FaultError(f"fault specs must be a list of dicts, got {type(specs).__name__}")


def _build(k: int, spec: Mapping[str, Any] | Fault, copy: bool) -> Fault:
    if isinstance(spec, Fault) and not copy:
        return spec
    try:
        return make_fault(spec)
    except FaultError as err:
        raise FaultError(f"fault #{k}: {err}") from None


def _sensor_index(sensor_names: Sequence[str]) -> dict[str, int]:
    """Position of each observed sensor (the names must be distinct sensor names)."""
    names = tuple(sensor_names)
    bad = [s for s in names if s not in SENSOR_NAMES]
    if bad or len(set(names)) != len(names) or not names:
        raise FaultError(
            f"sensor_names {names!r} must be distinct names among {SENSOR_NAMES}"
        )
    return {s: i for i, s in enumerate(names)}


def _check_observed(faults: Sequence[Fault], index: dict[str, int]) -> None:
    """Every fault must be on an observed sensor (a key of ``index``)."""
    for k, f in enumerate(faults):
        if f.sensor not in index:
            raise FaultError(
                f"fault #{k} ({f.type_name}) is on sensor {f.sensor!r}, which is not "
                f"observed; observed sensors: {tuple(index)}"
            )


class FaultSet:
    """The faults of one environment, over its observed sensors.

    Per step call ``readings = faultset.apply(t, readings, rng)`` with the
    noisy healthy readings (shape ``(n_sensors,)``), before clipping to the
    sensor ranges. Faults on the same sensor are chained in list order (the
    second sees the output of the first). An empty set is falsy and its
    :meth:`apply` returns the input array itself.

    Args:
        faults: :class:`Fault` objects (or spec dicts). The set keeps the
            objects, so do not share one fault object between environments.
        sensor_names: The observed sensors in observation order, e.g.
            ``SensorSpec().names``.

    Raises:
        FaultError: a fault on a sensor that is not observed, or bad sensor names.
    """

    __slots__ = ("_faults", "_names", "_n", "_steps", "_onsets", "_empty_bool", "_empty_int")

    def __init__(self, faults: Sequence[Fault | Mapping[str, Any]],
                 sensor_names: Sequence[str]) -> None:
        names = tuple(sensor_names)
        index = _sensor_index(names)
        built = [f if isinstance(f, Fault) else make_fault(f) for f in faults]
        _check_observed(built, index)
        steps = [(index[f.sensor], f) for f in built]
        self._faults: tuple[Fault, ...] = tuple(built)
        self._names = names
        self._n = len(names)
        self._steps = tuple(steps)
        onsets = np.full(self._n, np.nan)
        for i, f in steps:
            onsets[i] = f.onset if np.isnan(onsets[i]) else min(onsets[i], f.onset)
        self._onsets = onsets
        self._empty_bool = np.zeros(self._n, dtype=bool)
        self._empty_int = np.zeros(self._n, dtype=np.int64)

    @classmethod
    def from_specs(cls, specs: Sequence[Mapping[str, Any] | Fault] | None,
                   sensor_names: Sequence[str]) -> FaultSet:
        """Build from spec dicts (fresh fault objects).

        Raises:
            FaultError: an invalid spec or a fault on an unobserved sensor.
        """
        return cls(make_faults(specs), sensor_names)

    # ------------------------------------------------------------- container
    def __bool__(self) -> bool:
        return bool(self._faults)

    def __len__(self) -> int:
        return len(self._faults)

    def __iter__(self) -> Iterator[Fault]:
        return iter(self._faults)

    def __repr__(self) -> str:
        return f"FaultSet({list(self._faults)!r}, sensor_names={self._names!r})"

    @property
    def faults(self) -> tuple[Fault, ...]:
        """The faults, in list order."""
        return self._faults

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """Observed sensors, in observation order."""
        return self._names

    @property
    def onsets(self) -> np.ndarray:
        """Earliest fault onset per sensor [s], NaN where the sensor has no fault."""
        return self._onsets.copy()

    # --------------------------------------------------------------- stepping
    def reset(self, rng: np.random.Generator) -> None:
        """Clear every fault's state (call at each episode reset)."""
        for f in self._faults:
            f.reset(rng)

    def apply(self, t: float, readings: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Apply the faults to one step's readings.

        Args:
            t: Time of the readings [s] (non-decreasing within an episode).
            readings: Healthy (noisy) readings, shape ``(n_sensors,)``.
            rng: The episode's fault generator.

        Returns:
            A new float64 array of faulty readings; when the set is empty, the
            input array itself (not copied).

        Raises:
            FaultError: ``readings`` has the wrong shape.
        """
        if not self._faults:
            return readings
        out = np.array(readings, dtype=np.float64)
        if out.shape != (self._n,):
            raise FaultError(f"readings shape {out.shape} must be ({self._n},) for sensors "
                             f"{self._names}")
        for i, f in self._steps:
            out[i] = f.apply(t, float(out[i]), rng)
        return out

    def active(self, t: float) -> np.ndarray:
        """Per sensor, whether any fault window is active at ``t`` (bool, ``(n_sensors,)``)."""
        if not self._faults:
            return self._empty_bool.copy()
        out = np.zeros(self._n, dtype=bool)
        for i, f in self._steps:
            if f.window_active(t):
                out[i] = True
        return out

    def affected(self, t: float) -> np.ndarray:
        """Per sensor, whether a fault corrupts the reading now (see :meth:`Fault.label`)."""
        if not self._faults:
            return self._empty_bool.copy()
        out = np.zeros(self._n, dtype=bool)
        for i, f in self._steps:
            if f.label(t):
                out[i] = True
        return out

    def labels(self, t: float) -> np.ndarray:
        """Per sensor, the type id of the first fault (list order) whose window is active.

        Ids are :data:`FAULT_TYPE_IDS` (0 = healthy, built-ins 1..8 in
        :data:`FAULT_TYPES` order). An intermittent fault is labelled over its
        whole window, including "off" dwells (use :meth:`affected` for those).
        """
        if not self._faults:
            return self._empty_int.copy()
        out = np.zeros(self._n, dtype=np.int64)
        for i, f in self._steps:
            if out[i] == 0 and f.window_active(t):
                out[i] = FAULT_TYPE_IDS[f.type_name]
        return out

    def fault_types(self, t: float) -> tuple[str, ...]:
        """Per sensor, the name of the labelled fault type (``"none"`` when healthy)."""
        return tuple(fault_type_name(k) for k in self.labels(t))

    def to_list(self) -> list[dict[str, Any]]:
        """Spec dicts of the faults, in list order."""
        return [f.to_dict() for f in self._faults]

