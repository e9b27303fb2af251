"""Shared pieces of the linear analysis: the error type, the two times, the default tracks."""

from __future__ import annotations

import math

from maglev_gym.errors import MaglevGymError
from maglev_gym.track import TrackSpec

__all__ = [
    "AnalysisError",
    "TIMES",
    "TWO_PI",
    "DEFAULT_STOCHASTIC_TRACK",
    "DEFAULT_DETERMINISTIC_TRACK",
]


TIMES = ("discrete", "continuous")
DEFAULT_STOCHASTIC_TRACK = TrackSpec(mode="stochastic")
DEFAULT_DETERMINISTIC_TRACK = TrackSpec(mode="deterministic")
TWO_PI = 2.0 * math.pi


class AnalysisError(MaglevGymError, ValueError):
    """Bad argument to an analysis function."""


def check_time(time: str) -> None:
    if time not in TIMES:
        raise AnalysisError(f"time {time!r} unknown; allowed: {TIMES}")
