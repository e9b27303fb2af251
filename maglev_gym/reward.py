"""Reward and termination settings.

Per alive step the reward is computed from the *true* state (never from the
possibly faulty readings)::

    r = exp(-(w_gap (dG / gap_scale)^2 + w_acc (zddot / acc_scale)^2
              + w_current (dI / current_scale)^2))          in (0, 1]

with ``dG = G - G_o`` the gap deviation, ``zddot`` the carriage acceleration
(ride quality) and ``dI = I - I_o`` the current deviation (power use). The
defaults scale each term by its requirement of docs/model.md §7 (5 mm RMS gap,
0.5 m/s^2 RMS acceleration) and the nominal current.

The terminal step (contact, lift lost, non-finite state) gives
``-termination_penalty`` (default 0). Since every alive step pays more than 0,
an episode that ends early never returns more than one that survives the same
steps and then goes on.

Termination: ``gap <= gap_min`` (magnet touches the rail; the 1/G^2 magnet law
is meaningless below) or ``gap >= gap_max`` (the carriage has dropped onto its
landing skids: suspension lost), or a non-finite state.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_gym._spec import spec_from_dict
from maglev_gym.errors import MaglevGymError
from maglev_gym.functional import REWARD_FIELDS

__all__ = ["RewardSpec", "RewardError"]


class RewardError(MaglevGymError, ValueError):
    """A reward or termination setting is invalid."""


@dataclass(frozen=True)
class RewardSpec:
    """Reward weights and scales, and the termination gap limits.

    Attributes:
        w_gap: Weight of the gap-deviation term [-] (>= 0).
        gap_scale: Gap deviation that costs ``w_gap`` [m] (> 0).
        w_acc: Weight of the ride-quality term [-] (>= 0).
        acc_scale: Acceleration that costs ``w_acc`` [m/s^2] (> 0).
        w_current: Weight of the current term [-] (>= 0).
        current_scale: Current deviation that costs ``w_current`` [A] (> 0).
        termination_penalty: Paid (negated) on the terminal step [-] (>= 0).
        gap_min: Contact gap [m]; the episode terminates at or below it.
        gap_max: Lift-lost gap [m]; the episode terminates at or above it.
    """

    w_gap: float = 1.0
    gap_scale: float = 5e-3
    w_acc: float = 1.0
    acc_scale: float = 0.5
    w_current: float = 0.1
    current_scale: float = 10.0
    termination_penalty: float = 0.0
    gap_min: float = 1e-3
    gap_max: float = 0.03

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise RewardError(f"reward.{f.name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise RewardError(f"reward.{f.name} = {v!r} must be finite")
            object.__setattr__(self, f.name, float(v))
        for name in ("w_gap", "w_acc", "w_current", "termination_penalty"):
            if getattr(self, name) < 0:
                raise RewardError(f"reward.{name} = {getattr(self, name)!r} must be >= 0")
        for name in ("gap_scale", "acc_scale", "current_scale", "gap_min"):
            if getattr(self, name) <= 0:
                raise RewardError(f"reward.{name} = {getattr(self, name)!r} must be > 0")
        if not self.gap_min < self.gap_max:
            raise RewardError(
                f"reward.gap_min = {self.gap_min!r} must be < gap_max = {self.gap_max!r}"
            )

    def as_array(self) -> np.ndarray:
        """Row in :data:`maglev_gym.functional.REWARD_FIELDS` order."""
        return np.array([getattr(self, k) for k in REWARD_FIELDS])

    @classmethod
    def from_dict(cls, data: dict[str, Any] | RewardSpec | None) -> RewardSpec:
        """Build from a dict (``None``: defaults), rejecting unknown keys."""
        return spec_from_dict(cls, data, RewardError, "reward")
