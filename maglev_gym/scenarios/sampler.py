"""The split-aware scenario sampler: random scenarios of a train, val, test or ood split.

The draw, the split ranges and the severity mapping are described in the
docstring of :mod:`maglev_gym.scenarios`; :data:`SEVERITY_RULES` is the one
table of the severity mapping, from which both the sampler's forward map
(severity -> fault parameter) and its inverse :func:`fault_severity` derive.

The ``ood`` split (:data:`OOD`) is the generalisation test: everything outside the
training distribution on both sides (``docs/benchmark.md``). No training, tuning,
calibration or model-selection step may read it: they call
:func:`check_training_split`, which raises :class:`HeldOutSplitError` for it.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_gym._spec import is_real
from maglev_gym.errors import MaglevGymError
from maglev_gym.faults import DEFAULT_MAGNITUDES, FAULT_REGISTRY, FAULT_TYPES
from maglev_gym.scenarios.scenario import (
    EPISODE_DURATION,
    FAULT_SENSORS,
    NOMINAL_MEAN_ON,
    Scenario,
    ScenarioError,
)

__all__ = [
    "SPLITS",
    "OOD",
    "OOD_RANGES",
    "OOD_FACTORS",
    "HeldOutSplitError",
    "check_training_split",
    "SPLIT_SEEDS",
    "SPLIT_SCALE_RANGES",
    "SPLIT_ONSET_RANGES",
    "SEVERITY_RULES",
    "SeverityRule",
    "ScenarioSampler",
    "fixed_split",
    "fault_severity",
]

SPLITS: tuple[str, ...] = ("train", "val", "test", "ood")
OOD = "ood"
"""The off-distribution split: evaluation only (:func:`check_training_split`)."""
SPLIT_SEEDS: dict[str, int] = {"train": 1001, "val": 2002, "test": 3003, "ood": 4004}
SPLIT_SCALE_RANGES: dict[str, tuple[tuple[float, float], ...]] = {
    "train": ((0.5, 1.0), (1.5, 2.0)),
    "val": ((0.5, 1.0), (1.5, 2.0)),
    "test": ((1.0, 1.5),),
    "ood": ((0.1, 0.4), (2.5, 4.0)),
}
"""Half-open severity-scale intervals per split (a union when several)."""
SPLIT_ONSET_RANGES: dict[str, tuple[float, float]] = {
    "train": (0.5, 2.0),
    "val": (0.5, 2.0),
    "test": (2.0, 3.0),
}
"""Half-open onset-time intervals [s] per split (``ood``: :data:`OOD_RANGES`)."""

OOD_RANGES: dict[str, Any] = {
    "onset": ((0.1, 0.5), (3.0, 4.5)),
    "speed": (25.0, 35.0),
    "roughness_intensity": (1.5, 3.0),
    "noise_scale": (2.5, 4.0),
    "R_factor": (1.4, 1.5),
    "pair_share": 0.3,
    "pair_lag": (0.0, 0.1),
}
"""What the ``ood`` split draws beyond :data:`SPLIT_SCALE_RANGES`: fault onsets [s]
before and after training's 0.5-2.0 s (a union of half-open intervals); track speed
[m/s] above training's 10-20; roughness ``A_r`` [m] such that the track's input
intensity ``2 pi^2 A_r V`` (what the suspension feels, :func:`maglev_gym.track.roughness_std`)
is 1.5-3x (log-uniform, ``roughness_intensity``) that of the default track (1e-7 m at
15 m/s), i.e. ``A_r`` = 0.64-1.8e-7 m at 25-35 m/s (a rougher input at the same speed
loses the suspension fault-free for every controller, the oracle included: measured
at 30 m/s with ``A_r`` 2.4e-7 m); each sensor's white-noise std (gap, flux, current) times a
factor drawn per sensor, beyond the 0.5-2x the classifier's data draw; the coil
resistance factor ``R_factor`` (coil heating) above the 0.9-1.4 the FDI thresholds
are calibrated over; in a share ``pair_share`` of the faulty episodes a second fault
on another sensor ``pair_lag`` [s] after the first (near-simultaneous: the
classifier's data pair faults 0.2-1.0 s apart, the other splits never), kept where
its onset is still in the ``onset`` ranges."""

OOD_FACTORS: dict[str, str] = {"sensors": "sensor noise", "params": "coil resistance",
                               "track": "track"}
"""The :class:`~maglev_gym.scenarios.Scenario` fields in which a fault-free ``ood`` draw
differs from the other splits' (:data:`OOD_RANGES`), each with what it holds."""


class HeldOutSplitError(MaglevGymError, ValueError):
    """A training, tuning, calibration or model-selection step was given a held-out split."""


def check_training_split(split: Any, what: str) -> str:
    """``split`` if ``what`` (a training, tuning, calibration or selection step) may read it.

    Raises:
        HeldOutSplitError: ``split`` is :data:`OOD` (the generalisation test, which
            only the evaluation reads).
    """
    if split == OOD:
        raise HeldOutSplitError(
            f"{what}: split {split!r} is the off-distribution generalisation test; "
            "training, tuning, calibration and model selection never read it (allowed: "
            f"{[s for s in SPLITS if s != OOD]}); score on it with python -m "
            "maglev_gym.evaluate --split ood")
    return split

_TRACK_MODES = ("deterministic", "stochastic", "both")
_SPEED_RANGE = (10.0, 20.0)
_LOG10_ROUGHNESS_RANGE = (math.log10(3e-8), math.log10(3e-7))
_GRADIENT_RANGE = (0.02, 0.06)
_TRANSIENT_DURATION_RANGE = (0.5, 1.5)
_DEFAULT_ROUGHNESS_RATE = 1e-7 * 15.0  # A_r V of the default track [m^2/s]


@dataclass(frozen=True)
class SeverityRule:
    """How a severity scale ``s`` sets one fault type's parameter.

    ``spec[key] = base + sign * s * unit`` (``sign`` random +-1 when
    ``signed``, else +1); the inverse is ``s = |spec[key] - base| / |unit|``
    (signed) or ``(spec[key] - base) / unit``.

    Attributes:
        key: The spec field the severity sets.
        base: Its value at severity 0 (no effect).
        signed: Whether the deviation from ``base`` takes a random sign.
        unit: The deviation at severity 1: a number, or ``"m0"`` / ``"1 - m0"``
            of the nominal magnitude ``m0`` of the type and sensor
            (:data:`~maglev_gym.faults.DEFAULT_MAGNITUDES`).
    """

    key: str
    base: float
    signed: bool
    unit: float | str

    def unit_for(self, sensor: Any, ftype: str) -> float | None:
        """``unit`` as a number for ``ftype`` on ``sensor`` (``None``: no nominal magnitude)."""
        if not isinstance(self.unit, str):
            return float(self.unit)
        m0 = DEFAULT_MAGNITUDES.get(ftype, {}).get(sensor)
        if m0 is None:
            return None
        return _NOMINAL_UNITS[self.unit](m0)


_NOMINAL_UNITS = {"m0": lambda m0: m0, "1 - m0": lambda m0: 1.0 - m0}

SEVERITY_RULES: dict[str, SeverityRule] = {
    "bias": SeverityRule("magnitude", 0.0, True, "m0"),
    "drift": SeverityRule("magnitude", 0.0, True, "m0"),
    "gain": SeverityRule("magnitude", 1.0, True, "1 - m0"),
    "noise": SeverityRule("magnitude", 0.0, False, "m0"),
    "coloured_zero": SeverityRule("magnitude", 0.0, False, "m0"),
    "intermittent": SeverityRule("mean_on", 0.0, False, NOMINAL_MEAN_ON),
}
"""The severity mapping, one rule per fault type (``stuck`` and ``dropout`` have none).

The sampler's forward map and :func:`fault_severity` both derive from it."""


def fault_severity(spec: Mapping[str, Any]) -> float | None:
    """Severity scale of a fault spec relative to its nominal magnitude.

    The inverse of the sampler's mapping (:data:`SEVERITY_RULES`): 1.0 for
    the catalogue's nominal faults; ``None`` for types without a severity
    (``stuck``, ``dropout``) or unknown types.
    """
    ftype = spec.get("type")
    rule = SEVERITY_RULES.get(ftype)
    if rule is None:
        return None
    unit = rule.unit_for(spec.get("sensor"), ftype)
    if unit is None:
        return None
    value = spec.get(rule.key)
    if value is None:  # the fault's default: the nominal magnitude, or the class default
        value = (DEFAULT_MAGNITUDES[ftype][spec["sensor"]] if rule.key == "magnitude"
                 else FAULT_REGISTRY[ftype].__dataclass_fields__[rule.key].default)
    deviation = float(value) - rule.base
    return abs(deviation) / abs(unit) if rule.signed else deviation / unit


def _state_tag(rng: np.random.Generator) -> str:
    """12 hex digits of a hash of ``rng``'s bit-generator state."""
    text = repr(rng.bit_generator.state).encode()
    return hashlib.blake2b(text, digest_size=6).hexdigest()


class ScenarioSampler:
    """Random scenarios for one split (ranges per split: :mod:`maglev_gym.scenarios`).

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
            if not is_real(p) or not 0.0 <= p <= 1.0:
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
        if not is_real(duration) or not (math.isfinite(duration) and duration > 0):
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
        """Number of scenarios sampled so far (from any generator)."""
        return self._count

    def _scale(self, rng: np.random.Generator) -> float:
        ranges = SPLIT_SCALE_RANGES[self.split]
        lo, hi = ranges[int(rng.integers(len(ranges)))]
        return float(rng.uniform(lo, hi))

    def _onset(self, rng: np.random.Generator) -> float:
        if self.split == OOD:
            ranges = OOD_RANGES["onset"]
            return float(rng.uniform(*ranges[int(rng.integers(len(ranges)))]))
        return float(rng.uniform(*SPLIT_ONSET_RANGES[self.split]))

    def _fault(self, rng: np.random.Generator, sensors: Sequence[str] | None = None
               ) -> tuple[dict[str, Any], str]:
        ftype = self.fault_types[int(rng.integers(len(self.fault_types)))]
        sensors = self.sensors if sensors is None else sensors
        sensor = sensors[int(rng.integers(len(sensors)))]
        scale = self._scale(rng)
        onset = self._onset(rng)
        sign = 1.0 if rng.random() < 0.5 else -1.0
        duration = (float(rng.uniform(*_TRANSIENT_DURATION_RANGE))
                    if rng.random() < self.transient_prob else None)
        spec: dict[str, Any] = {"type": ftype, "sensor": sensor, "onset": onset,
                                "duration": duration}
        rule = SEVERITY_RULES.get(ftype)
        if rule is not None:
            unit = rule.unit_for(sensor, ftype)
            spec[rule.key] = rule.base + (sign if rule.signed else 1.0) * scale * unit
        severity = "" if rule is None else f", severity {scale:.3f}"
        span = "permanent" if duration is None else f"for {duration:.3f} s"
        return spec, f"{ftype} on {sensor} at {onset:.3f} s {span}{severity}"

    def sample(self, rng: np.random.Generator | None = None) -> Scenario:
        """Draw the next scenario.

        Args:
            rng: Draw from this generator instead of the sampler's own
                split-seeded one (e.g. the env's ``np_random``, so that env
                seeds fix the scenarios); the split's ranges still apply.

        Returns:
            From the sampler's own generator, the ``k``-th sample is named
            ``sampled-{split}-{k:06d}``. From a given ``rng``, the name is
            ``sampled-{split}-{tag}`` with ``tag`` 12 hex digits of a hash of
            the generator's state before the draw: like the draw itself, it
            depends on that generator alone, not on what else the sampler has
            drawn, so vector sub-env ``i`` and a single env seeded ``seed + i``
            sharing (or not) one sampler get the same scenarios, names included.
        """
        if rng is None:
            rng = self._rng
            name = f"sampled-{self.split}-{self._count:06d}"
        else:
            name = f"sampled-{self.split}-{_state_tag(rng)}"
        return Scenario(name, 1, **self.draw(rng))

    def draw(self, rng: np.random.Generator | None = None) -> dict[str, Any]:
        """Draw the next scenario's content, unvalidated: what :meth:`sample` validates.

        The same draws from ``rng`` as :meth:`sample` (``Scenario(name, 1, **fields)`` is
        the scenario it returns), without building the :class:`Scenario`: for a caller
        that builds one scenario of its own from the draw and more (the classifier
        dataset's episodes), so that it is validated once.

        Returns:
            ``{"description", "track", "faults", "params", "sensors", "duration"}``.
        """
        if rng is None:
            rng = self._rng
        if self.split == OOD:
            return self._draw_ood(rng)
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
        self._count += 1
        desc = (f"Sampled ({self.split} split, seed {self.seed}): {what}; track {mode}, "
                f"{speed:.2f} m/s, A_r {roughness:.3g} m, gradient {gradient:+.4f}.")
        return {"description": desc, "track": track, "faults": faults, "params": {},
                "sensors": {}, "duration": self.duration}

    def _draw_ood(self, rng: np.random.Generator) -> dict[str, Any]:
        """One ``ood`` scenario (:data:`OOD_RANGES`); the other splits' draws are untouched."""
        from maglev_gym.sensors import SensorSpec

        o = OOD_RANGES
        mode = _TRACK_MODES[int(rng.integers(len(_TRACK_MODES)))]
        speed = float(rng.uniform(*o["speed"]))
        lo, hi = (math.log10(v) for v in o["roughness_intensity"])
        roughness = float(10.0 ** rng.uniform(lo, hi)) * _DEFAULT_ROUGHNESS_RATE / speed
        gradient = float(rng.uniform(*_GRADIENT_RANGE)) * (1.0 if rng.random() < 0.5 else -1.0)
        track = {"mode": mode, "speed": speed, "roughness": roughness, "gradient": gradient}
        noise = rng.uniform(*o["noise_scale"], size=3)
        base = SensorSpec()
        sensors = {f"{s}_noise": getattr(base, f"{s}_noise") * float(f)
                   for s, f in zip(("gap", "flux", "current"), noise, strict=True)}
        r_factor = float(rng.uniform(*o["R_factor"]))
        faults: list[dict[str, Any]] = []
        what = "no fault"
        if rng.random() < self.fault_prob:
            spec, what = self._fault(rng)
            faults.append(spec)
            others = [s for s in self.sensors if s != spec["sensor"]]
            if others and rng.random() < o["pair_share"]:
                second, what2 = self._fault(rng, others)
                second["onset"] = float(spec["onset"] + rng.uniform(*o["pair_lag"]))
                if second["onset"] < self.duration and any(
                        lo <= second["onset"] < hi for lo, hi in o["onset"]):
                    faults.append(second)
                    what += f" + {what2.split(' at ')[0]} at {second['onset']:.3f} s"
        self._count += 1
        desc = (f"Sampled ({self.split} split, seed {self.seed}): {what}; track {mode}, "
                f"{speed:.2f} m/s, A_r {roughness:.3g} m, gradient {gradient:+.4f}; noise x "
                f"{noise[0]:.2f}/{noise[1]:.2f}/{noise[2]:.2f} (gap/flux/current); R_factor "
                f"{r_factor:.3f}.")
        return {"description": desc, "track": track, "faults": tuple(faults),
                "params": {"R_factor": r_factor}, "sensors": sensors,
                "duration": self.duration}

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
