"""The training distribution: a scenario split with plant-parameter randomisation.

:class:`RandomisedSampler` draws a scenario of a :class:`~maglev_gym.scenarios.ScenarioSampler`
split (track, fault) and then, from the same generator, the coil-resistance factor
(coil heating, ``R_factor``) and the payload as a fraction of the carriage mass. It is an
env ``scenario_sampler``: sub-env ``i`` draws from its own generator, so env seeds fix the
episodes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.params import EMSParams
from maglev_gym.scenarios import Scenario, ScenarioSampler, check_training_split

__all__ = ["RandomisedSampler", "SamplerError"]


class SamplerError(MaglevGymError, ValueError):
    """Bad randomisation range."""


def _range(name: str, r: Sequence[float], lo: float, hi: float) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in r)
    except (TypeError, ValueError) as exc:
        raise SamplerError(f"{name} = {r!r} must be a pair (low, high)") from exc
    if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
        raise SamplerError(f"{name} = {r!r} must satisfy {lo} <= low <= high <= {hi}")
    return a, b


class RandomisedSampler:
    """A split's scenarios with ``R_factor`` and payload drawn uniformly.

    Args:
        split: ``"train"``, ``"val"`` or ``"test"``.
        r_factor: ``(low, high)`` of the coil-resistance factor (``1.0`` nominal;
            within [0.5, 2]).
        payload: ``(low, high)`` of the payload as a fraction of the mass
            (within [-0.5, 0.5]; ``(0, 0)``: none).
        fault_prob: Probability of a fault (see :class:`ScenarioSampler`).
        seed: The base sampler's seed.
    """

    def __init__(self, split: str = "train", r_factor: Sequence[float] = (0.9, 1.3),
                 payload: Sequence[float] = (-0.02, 0.02), fault_prob: float = 0.8,
                 seed: int = 0) -> None:
        check_training_split(split, "the RL training distribution (RandomisedSampler)")
        self.base = ScenarioSampler(split, seed=seed, fault_prob=fault_prob)
        self.r_factor = _range("r_factor", r_factor, 0.5, 2.0)
        self.payload = _range("payload", payload, -0.5, 0.5)
        self._mass = EMSParams().mass
        # own stream for draws without a given generator (the base sampler keeps its own)
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5A3]))

    def __call__(self, rng: np.random.Generator | None = None) -> Scenario:
        """A scenario of the split with the drawn plant parameters (``rng``: the env's)."""
        sc = self.base(rng)
        rng = rng if rng is not None else self._rng
        params = dict(sc.params)
        params["R_factor"] = float(rng.uniform(*self.r_factor))
        params["payload"] = float(rng.uniform(*self.payload)) * self._mass
        return dataclasses.replace(sc, params=params)
