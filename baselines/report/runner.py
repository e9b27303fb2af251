"""The report's shared pieces: its constants, the cached :class:`Runner` and the statistics.

Every section module (:mod:`baselines.report.reproduction`, ...) runs its
episodes through one :class:`Runner`, so a (controller, scenario, seeds,
env_kwargs) combination needed by several tables runs once.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.evaluation import EpisodeRecord, make_policy
from maglev_gym.evaluation.evaluate import NOISELESS, evaluate
from maglev_gym.evaluation.metrics import TRANSIENT
from maglev_gym.scenarios import EPISODE_DURATION, Scenario

__all__ = [
    "ReportError",
    "CONTROLLERS",
    "DEFAULT_SEEDS",
    "DEFAULT_FA_SEEDS",
    "FA_SEED_OFFSET",
    "DT",
    "NO_TRACK",
    "NOMINAL_BOTH",
    "STOCHASTIC_KEYS",
    "DETERMINISTIC_KEYS",
    "Runner",
    "mean_se",
    "rel_diff",
]

CONTROLLERS: tuple[str, ...] = ("paper", "paper-ftc")
"""The published baseline: the source's classical controller, without and with FTC."""

DEFAULT_SEEDS = 20
"""Default number of seeds (``0 .. N-1``) per scenario and controller."""

DEFAULT_FA_SEEDS = 50
"""Default number of fault-free seeds per track for the false-alarm count."""

FA_SEED_OFFSET = 200_000
"""First false-alarm seed (outside the FDI's calibration and validation seeds)."""

DT = 1e-3
"""Control period [s] of the env (``MaglevEMS-v0`` default) and of the linear analysis."""

NO_TRACK = Scenario(
    "report-no-track", 1, "Fault-free, no track input (track mode none): every voltage "
    "variation is caused by sensor noise.", {"mode": "none"}, (), duration=EPISODE_DURATION)
"""Scenario of the nonlinear ``u_noise_rms`` and of the sensor-noise-only RMS."""

NOMINAL_BOTH = Scenario(
    "report-nominal-both", 1, "Fault-free; gradient + rough track (the track of the "
    "single-fault catalogue scenarios).", {"mode": "both"}, (), duration=EPISODE_DURATION)
"""Fault-free rough + gradient track, for the false-alarm count."""

STOCHASTIC_KEYS: tuple[str, ...] = ("zddot_rms", "i_rms", "gap_rms")
DETERMINISTIC_KEYS: tuple[str, ...] = ("gap_peak", "u_peak", "settling_time")


class ReportError(MaglevGymError, ValueError):
    """Bad argument to the report generator."""


def log_progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def mean_se(values: Sequence[float]) -> tuple[float, float]:
    """Mean and standard error ``std(ddof=1) / sqrt(n)`` of the finite values.

    Returns:
        ``(mean, se)``; ``se`` is NaN for fewer than two values, both NaN for none.
    """
    a = np.asarray([v for v in values if v is not None], dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return math.nan, math.nan
    se = float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else math.nan
    return float(a.mean()), se


def rel_diff(value: float, reference: float) -> float:
    """``(value - reference) / reference`` (NaN when the reference is 0 or not finite)."""
    if not (math.isfinite(reference) and reference != 0 and math.isfinite(value)):
        return math.nan
    return (value - reference) / reference


@dataclass
class Runner:
    """Runs (controller, scenario, seeds, env_kwargs) once through :func:`evaluate`; cached.

    Attributes:
        vector: Use the native vector env.
        transient: RMS transient [s].
        dt: Control period [s] the policies are built for.
        log: Progress sink (stderr by default).
    """

    vector: bool = False
    transient: float = TRANSIENT
    dt: float = DT
    log: Callable[[str], None] = log_progress
    _policies: dict[str, Any] = field(default_factory=dict)
    _cache: dict[tuple, tuple[dict[str, Any], dict[int, EpisodeRecord] | None]] = field(
        default_factory=dict)
    n_runs: int = 0

    def policy(self, name: str) -> Any:
        """The (cached) policy of a registered name."""
        if name not in self._policies:
            self._policies[name] = make_policy(name, dt=self.dt)
        return self._policies[name]

    def run(self, controller: str, scenario: str | Scenario, seeds: Sequence[int],
            env_kwargs: dict[str, Any] | None = None, keep: bool = False
            ) -> tuple[dict[str, Any], dict[int, EpisodeRecord]]:
        """Result object (:mod:`baselines.evaluate` schema) and, with ``keep``, the records.

        The result's ``scenario`` is the scenario's name.
        """
        name = scenario.name if isinstance(scenario, Scenario) else scenario
        kw_key = repr(sorted((env_kwargs or {}).items()))
        key = (controller, name, tuple(seeds), kw_key)
        hit = self._cache.get(key)
        if hit is not None and (not keep or hit[1] is not None):
            return hit[0], hit[1] or {}
        t0 = time.perf_counter()
        res, recs = evaluate(self.policy(controller), scenario, list(seeds), label=controller,
                             spec=controller, vector=self.vector, transient=self.transient,
                             keep=list(seeds) if keep else (), env_kwargs=env_kwargs)
        res["scenario"] = name
        self._cache[key] = (res, recs if keep else None)
        self.n_runs += 1
        noise = " (noiseless sensors)" if env_kwargs == NOISELESS else ""
        self.log(f"  {name}{noise} / {controller}: {len(seeds)} seeds in "
                 f"{time.perf_counter() - t0:.1f} s")
        return res, recs
