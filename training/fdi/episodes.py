"""The classifier dataset's episodes: scenario, plant, sensor noise and env seed per episode.

Episode ``i`` of split ``s`` is drawn from its own generator
``SeedSequence([SPLIT_SEEDS[s], seed, i])`` (so any chunk of episodes can be
generated, or regenerated after a kill, without the others):

* the scenario: :class:`maglev_gym.scenarios.ScenarioSampler` of split ``s``
  (its track, fault type, sensor, severity and onset ranges: the test split
  has the held-out severities 1.0-1.5 and onsets 2-3 s), episode duration
  :attr:`EpisodeConfig.duration` of the split;
* a **second fault** on another sensor in a share ``double_share`` of the faulty
  episodes, with an onset 0.2-1.0 s after the first one's;
* the **plant**: coil resistance ``R_factor`` ~ U(0.9, 1.4) (the range the FDI's
  thresholds are calibrated over) and payload ~ U(-2 %, +2 %) of the mass (the
  +-20 kg they are calibrated over): the published controller has no integral
  action on the gap and loses the suspension beyond a few per cent even
  fault-free (measured: +10 % lifts off within 0.4-2 s, -10 % hits the rail
  within 0.3 s, -4 % on a -5.4 % gradient within 1.2 s), so a wider range would
  only add crashing episodes;
* the **sensor noise** of gap, flux and current, each scaled by a log-uniform
  factor in 0.5-2x, so that no detector can key on an exact noise figure;
* the **oracle delay** ~ U(0, 50 ms) of the data loop: the ground-truth
  isolation that reconfigures the loop comes that long after each sensor's
  onset (:mod:`training.fdi.data`), so the data hold both the residuals of the
  loop before any isolation and after it;
* the env seed ``SPLIT_OFFSETS[s] + seed * 1_000_000 + i``: disjoint between
  splits (and between dataset seeds below 10).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.params import EMSParams
from maglev_gym.scenarios import (
    SPLIT_SEEDS,
    SPLITS,
    Scenario,
    ScenarioSampler,
    check_training_split,
)
from maglev_gym.scenarios.sampler import fault_severity
from maglev_gym.sensors import SensorSpec

__all__ = ["EpisodeConfig", "EpisodeSpec", "episode_spec", "SPLIT_OFFSETS", "DataError"]

SPLIT_OFFSETS: dict[str, int] = {"train": 0, "val": 10_000_000, "test": 20_000_000}
"""Env-seed offset of each split (disjoint ranges)."""


class DataError(MaglevGymError, ValueError):
    """Bad dataset configuration or files."""


@dataclass(frozen=True)
class EpisodeConfig:
    """How the dataset's episodes are drawn (module docstring).

    Attributes:
        seed: Dataset seed (0-9), combined with each split's fixed seed.
        duration: Episode duration [s] per split.
        fault_prob: Share of episodes with a fault.
        double_share: Share of the faulty episodes with a second fault.
        r_factor: Coil-resistance factor range.
        payload: Payload range as a fraction of the mass.
        noise_scale: Range of the log-uniform sensor-noise factor.
        oracle_delay: Range of the data loop's ground-truth isolation delay [s].
        fault_types: Fault types drawn (default all; a generalisation split
            leaves one out of training).
    """

    seed: int = 0
    duration: dict[str, float] = field(
        default_factory=lambda: {"train": 3.0, "val": 3.0, "test": 5.0})
    fault_prob: float = 0.8
    double_share: float = 0.1
    r_factor: tuple[float, float] = (0.9, 1.4)
    payload: tuple[float, float] = (-0.02, 0.02)
    noise_scale: tuple[float, float] = (0.5, 2.0)
    oracle_delay: tuple[float, float] = (0.0, 0.05)
    fault_types: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= 9:
            raise DataError(f"seed = {self.seed!r} must be an integer in [0, 9]")
        for name in ("fault_prob", "double_share"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise DataError(f"{name} = {v!r} must be in [0, 1]")
        for name in ("r_factor", "payload", "noise_scale", "oracle_delay"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise DataError(f"{name} = {(lo, hi)!r} must be a finite range lo <= hi")
        if self.noise_scale[0] <= 0 or self.r_factor[0] <= 0 or self.payload[0] <= -1:
            raise DataError("noise_scale and r_factor must be > 0, payload > -1 (of the mass)")
        for s in self.duration:
            check_training_split(s, "EpisodeConfig.duration")
        bad = [s for s in self.duration if s not in SPLITS or not self.duration[s] > 0]
        if bad:
            raise DataError(f"duration {self.duration!r}: keys must be among {SPLITS}, "
                            "values > 0")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON)."""
        return asdict(self)


@dataclass(frozen=True)
class EpisodeSpec:
    """One dataset episode: the scenario to run and what was drawn for it."""

    split: str
    index: int
    env_seed: int
    scenario: Scenario
    oracle_delay: float
    r_factor: float
    payload: float
    noise_scale: tuple[float, float, float]

    def row(self) -> dict[str, Any]:
        """The episode table's row (scalars; the scenario as JSON)."""
        faults = self.scenario.faults
        first = faults[0] if faults else {}
        second = faults[1] if len(faults) > 1 else {}
        sev = fault_severity(first) if first else None
        return {
            "episode": self.index, "split": self.split, "env_seed": self.env_seed,
            "scenario": self.scenario.to_json(), "n_faults": len(faults),
            "fault_type": first.get("type", ""), "fault_sensor": first.get("sensor", ""),
            "fault_onset": float(first.get("onset", math.inf)),
            "fault_duration": float(first["duration"]) if first.get("duration") else math.inf,
            "severity": math.nan if sev is None else float(sev),
            "second_type": second.get("type", ""), "second_sensor": second.get("sensor", ""),
            "second_onset": float(second.get("onset", math.inf)),
            "oracle_delay": self.oracle_delay, "r_factor": self.r_factor,
            "payload": self.payload, "gap_noise_scale": self.noise_scale[0],
            "flux_noise_scale": self.noise_scale[1], "current_noise_scale": self.noise_scale[2],
        }


@lru_cache(maxsize=64)
def _sampler(split: str, seed: int, fault_prob: float, duration: float,
             fault_types: tuple[str, ...] | None,
             sensors: tuple[str, ...] | None = None) -> ScenarioSampler:
    """The scenario sampler of one configuration, built once: :meth:`ScenarioSampler.draw`
    with a given generator draws from that generator alone (its own state is unused)."""
    kw: dict[str, Any] = {} if fault_types is None else {"fault_types": fault_types}
    if sensors is not None:
        kw["sensors"] = sensors
    return ScenarioSampler(split, seed, fault_prob, duration=duration, **kw)


@lru_cache(maxsize=1)
def _defaults() -> tuple[EMSParams, SensorSpec]:
    """The default plant and sensors (frozen), built once."""
    return EMSParams(), SensorSpec()


def episode_spec(split: str, index: int, config: EpisodeConfig) -> EpisodeSpec:
    """Episode ``index`` of ``split`` (module docstring).

    Raises:
        DataError: unknown split or a negative index.
    """
    check_training_split(split, "the classifier dataset's episodes")
    if split not in SPLITS:
        raise DataError(f"unknown split {split!r}; allowed: {SPLITS}")
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise DataError(f"episode index = {index!r} must be an integer >= 0")
    index = int(index)
    rng = np.random.default_rng(np.random.SeedSequence([SPLIT_SEEDS[split], config.seed, index]))
    duration = float(config.duration.get(split, 5.0))
    types = None if config.fault_types is None else tuple(config.fault_types)
    sampler = _sampler(split, config.seed, config.fault_prob, duration, types)
    sc = sampler.draw(rng)  # validated once, in the episode's own scenario below
    faults = list(sc["faults"])
    if faults and rng.random() < config.double_share:
        first = faults[0]
        others = tuple(s for s in ("gap", "flux", "current") if s != first["sensor"])
        second_sampler = _sampler(split, config.seed, 1.0, duration, types, others)
        second = dict(second_sampler.draw(rng)["faults"][0])
        second["onset"] = float(first["onset"] + rng.uniform(0.2, 1.0))
        if second["onset"] < duration - 0.2:
            faults.append(second)
    r_factor = float(rng.uniform(*config.r_factor))
    payload = float(rng.uniform(*config.payload)) * _defaults()[0].mass
    lo, hi = np.log(config.noise_scale[0]), np.log(config.noise_scale[1])
    scales = tuple(float(v) for v in np.exp(rng.uniform(lo, hi, size=3)))
    base = _defaults()[1]
    sensors = {"gap_noise": base.gap_noise * scales[0], "flux_noise": base.flux_noise * scales[1],
               "current_noise": base.current_noise * scales[2]}
    delay = float(rng.uniform(*config.oracle_delay))
    name = f"{split}-{config.seed}-{index:06d}"
    scenario = Scenario(name, 1, sc["description"], sc["track"], tuple(faults),
                        params={"R_factor": r_factor, "payload": payload}, sensors=sensors,
                        duration=duration)
    env_seed = SPLIT_OFFSETS[split] + config.seed * 1_000_000 + index
    return EpisodeSpec(split, index, env_seed, scenario, delay, r_factor, payload, scales)
