"""The split-aware scenario sampler: random scenarios of a train, val or test split.

The draw, the split ranges and the severity mapping are described in the
docstring of :mod:`maglev_gym.scenarios`; :data:`SEVERITY_RULES` is the one
table of the severity mapping, from which both the sampler's forward map
(severity -> fault parameter) and its inverse :func:`fault_severity` derive.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_gym._spec import is_real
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
    "SPLIT_SEEDS",
    "SPLIT_SCALE_RANGES",
    "SPLIT_ONSET_RANGES",
    "SEVERITY_RULES",
    "SeverityRule",
    "ScenarioSampler",
    "fixed_split",
    "fault_severity",
]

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

    def _fault(self, rng: np.random.Generator) -> tuple[dict[str, Any], str]:
        ftype = self.fault_types[int(rng.integers(len(self.fault_types)))]
        sensor = self.sensors[int(rng.integers(len(self.sensors)))]
        scale = self._scale(rng)
        onset = float(rng.uniform(*SPLIT_ONSET_RANGES[self.split]))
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
