"""Shared test helpers: sample times and a minimal record the metrics accept."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def sample_times(duration: float = 5.0, dt: float = 1e-3) -> np.ndarray:
    """``t_k = k dt`` for an episode of ``duration`` (``T + 1`` samples)."""
    return np.arange(int(round(duration / dt)) + 1) * dt


@dataclass
class FakeRecord:
    """The fields :func:`maglev_gym.evaluation.episode_metrics` reads."""

    t: np.ndarray
    gap: np.ndarray
    zddot: np.ndarray
    current: np.ndarray
    voltage: np.ndarray
    alarm: np.ndarray | None = None
    isolated: np.ndarray | None = None
    G_o: float = 0.015
    I_eq: float = 10.0
    u_o: float = 100.0
    gradient_start: float | None = None
    fault_onset: float = math.inf
    fault_sensors: tuple[int, ...] = field(default_factory=tuple)
    truncated: bool = True
    terminated: bool = False
    isolated_mask: np.ndarray | None = None
    fault_sensor_onsets: tuple[float, ...] | None = None
