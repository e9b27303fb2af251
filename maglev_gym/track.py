"""Track inputs (docs/model.md §5): stochastic roughness and a deterministic gradient.

The plant's track input is the rail's vertical velocity ``zt_dot`` [m/s],
held over each control period.

* **Stochastic (rough track).** ``zt_dot`` is white noise of intensity
  ``q = 2 pi^2 A_r V_v`` [m^2/s] (double-sided PSD ``pi A_r V_v``). Held over a
  step ``dt``, each sample is ``N(0, q/dt)``: :func:`roughness_std`.
* **Deterministic (gradient).** Onto a gradient ``grade`` at speed ``V_v`` the
  rail's vertical velocity rises from 0 to ``grade * V_v`` along a jerk-limited
  S-curve with ``|acceleration| <= accel_limit`` and ``|jerk| <= jerk_limit``,
  starting at ``start_time``: :func:`gradient_profile`. If the target velocity
  is too small to reach ``accel_limit``, the profile is triangular in
  acceleration with peak ``sqrt(v_final * jerk_limit)``.

Modes: ``"none"``, ``"stochastic"``, ``"deterministic"``, ``"both"`` (the sum).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from maglev_gym._spec import spec_from_dict
from maglev_gym.errors import MaglevGymError

__all__ = [
    "TrackSpec",
    "TrackError",
    "TRACK_MODES",
    "ROUGHNESS_MAX",
    "SPEED_MAX",
    "GRADIENT_MAX",
    "roughness_std",
    "gradient_profile",
    "step_mean_velocity",
    "step_mean_velocities",
    "transition_end",
]

TRACK_MODES = ("none", "stochastic", "deterministic", "both")


ROUGHNESS_MAX: float = 1e-5
"""Largest plausible track roughness A_r [m]: 100 times the high-quality track (1e-7 m). The
published controller's linearised gap RMS, 1.6 mm at 1e-7 m, grows as sqrt(A_r) and reaches
the nominal gap (15 mm) at this bound: no suspension of this gap rides a rougher track."""
SPEED_MAX: float = 200.0
"""Largest plausible vehicle speed V_v [m/s], above the fastest maglev run (603 km/h,
168 m/s)."""
GRADIENT_MAX: float = 0.2
"""Largest plausible ``|gradient|`` (20 %), twice the steepest maglev guideways (~10 %)."""


class TrackError(MaglevGymError, ValueError):
    """A track specification is invalid."""


@dataclass(frozen=True)
class TrackSpec:
    """Track input specification.

    Attributes:
        mode: One of ``none``, ``stochastic``, ``deterministic``, ``both``.
        speed: Vehicle speed V_v [m/s] (> 0, <= :data:`SPEED_MAX`).
        roughness: Track roughness A_r [m] (0 .. :data:`ROUGHNESS_MAX`); 1e-7 is a
            high-quality track.
        gradient: Gradient as a fraction (0.05 = 5 %); may be negative (descent);
            ``|gradient| <=`` :data:`GRADIENT_MAX`.
        accel_limit: Max |vertical acceleration| of the rail profile [m/s^2] (> 0).
        jerk_limit: Max |vertical jerk| of the rail profile [m/s^3] (> 0).
        start_time: Time the gradient transition starts [s] (>= 0).
    """

    mode: str = "none"
    speed: float = 15.0
    roughness: float = 1e-7
    gradient: float = 0.05
    accel_limit: float = 0.5
    jerk_limit: float = 1.0
    start_time: float = 0.5

    def __post_init__(self) -> None:
        if self.mode not in TRACK_MODES:
            raise TrackError(f"track mode {self.mode!r} unknown; allowed: {TRACK_MODES}")
        for name in ("speed", "roughness", "gradient", "accel_limit", "jerk_limit", "start_time"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise TrackError(f"track.{name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise TrackError(f"track.{name} = {v!r} must be finite")
            object.__setattr__(self, name, float(v))
        for name in ("speed", "accel_limit", "jerk_limit"):
            if getattr(self, name) <= 0:
                raise TrackError(f"track.{name} = {getattr(self, name)!r} must be > 0")
        for name in ("roughness", "start_time"):
            if getattr(self, name) < 0:
                raise TrackError(f"track.{name} = {getattr(self, name)!r} must be >= 0")
        for name, high, unit in (("roughness", ROUGHNESS_MAX, "m"), ("speed", SPEED_MAX, "m/s")):
            if getattr(self, name) > high:
                raise TrackError(f"track.{name} = {getattr(self, name)!r} {unit} is implausible; "
                                 f"allowed: {'0' if name == 'roughness' else '> 0'} .. {high:g} "
                                 f"{unit} (docs/model.md, plausibility bounds)")
        if abs(self.gradient) > GRADIENT_MAX:
            raise TrackError(f"track.gradient = {self.gradient!r} is implausible; allowed: "
                             f"-{GRADIENT_MAX:g} .. {GRADIENT_MAX:g} (a fraction; docs/model.md, "
                             "plausibility bounds)")

    @property
    def stochastic(self) -> bool:
        """Whether roughness is applied."""
        return self.mode in ("stochastic", "both")

    @property
    def deterministic(self) -> bool:
        """Whether the gradient transition is applied."""
        return self.mode in ("deterministic", "both")

    @property
    def intensity(self) -> float:
        """White-noise intensity ``q = 2 pi^2 A_r V_v`` of ``zt_dot`` [m^2/s]."""
        return 2.0 * math.pi**2 * self.roughness * self.speed

    @property
    def final_velocity(self) -> float:
        """Rail vertical velocity after the transition ``gradient * speed`` [m/s]."""
        return self.gradient * self.speed

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-friendly)."""
        # every field is a scalar: no recursive copy (dataclasses.asdict)
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | TrackSpec | None) -> TrackSpec:
        """Build from a dict (``None``: defaults), rejecting unknown keys."""
        return spec_from_dict(cls, data, TrackError, "track")

    def replace(self, **changes: Any) -> TrackSpec:
        """Copy with fields changed (validated)."""
        return TrackSpec.from_dict({**self.to_dict(), **changes})


def roughness_std(spec: TrackSpec, dt: float) -> float:
    """Standard deviation ``sqrt(q/dt)`` [m/s] of a rail-velocity sample held over ``dt``."""
    return math.sqrt(spec.intensity / dt) if spec.stochastic else 0.0


@njit(cache=True)
def _scurve(tau, v_final, a_max, j_max):
    """Velocity, acceleration, jerk of the jerk-limited S-curve ``tau`` s after its start."""
    v = abs(v_final)
    if v == 0.0 or tau <= 0.0:
        return 0.0, 0.0, 0.0
    sgn = 1.0 if v_final > 0 else -1.0
    if v >= a_max * a_max / j_max:
        tj = a_max / j_max
        ta = v / a_max - tj
        a_pk = a_max
    else:
        a_pk = math.sqrt(v * j_max)
        tj = a_pk / j_max
        ta = 0.0
    t1 = tj
    t2 = tj + ta
    t3 = 2.0 * tj + ta
    v1 = 0.5 * j_max * tj * tj
    v2 = v1 + a_pk * ta
    if tau < t1:
        return sgn * 0.5 * j_max * tau * tau, sgn * j_max * tau, sgn * j_max
    if tau < t2:
        return sgn * (v1 + a_pk * (tau - t1)), sgn * a_pk, 0.0
    if tau < t3:
        s = tau - t2
        return sgn * (v2 + a_pk * s - 0.5 * j_max * s * s), sgn * (a_pk - j_max * s), -sgn * j_max
    return v_final, 0.0, 0.0


@njit(cache=True)
def _scurve_batch(tau, v_final, a_max, j_max, out):
    for i in range(tau.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = _scurve(tau[i], v_final, a_max, j_max)
    return out


@njit(cache=True, inline="always")
def step_mean_velocity(t0, dt, v_final, a_max, j_max, start):
    """Mean rail velocity over ``[t0, t0 + dt]`` by Simpson's rule.

    Exact for the piecewise-quadratic profile when the step does not straddle a
    phase change; holding this mean over the step keeps the rail position exact
    at the step boundaries within O(dt^3) per phase change.
    """
    va = _scurve(t0 - start, v_final, a_max, j_max)[0]
    vm = _scurve(t0 + 0.5 * dt - start, v_final, a_max, j_max)[0]
    vb = _scurve(t0 + dt - start, v_final, a_max, j_max)[0]
    return (va + 4.0 * vm + vb) / 6.0


def gradient_profile(t, spec: TrackSpec):
    """Rail vertical velocity, acceleration and jerk of the gradient transition.

    Args:
        t: Time(s) [s], scalar or array.
        spec: Track spec (its ``deterministic`` flag is *not* checked here).

    Returns:
        ``(velocity, acceleration, jerk)`` arrays of ``t``'s shape [m/s, m/s^2, m/s^3].
    """
    t = np.asarray(t, dtype=np.float64)
    tau = np.ascontiguousarray(t.reshape(-1) - spec.start_time)
    out = _scurve_batch(tau, spec.final_velocity, spec.accel_limit, spec.jerk_limit,
                        np.empty((tau.shape[0], 3)))
    return tuple(out[:, k].reshape(t.shape) for k in range(3))


@njit(cache=True)
def _step_means(t, dt, v_final, a_max, j_max, start, out):
    for i in range(t.shape[0]):
        out[i] = step_mean_velocity(t[i], dt, v_final, a_max, j_max, start)
    return out


def step_mean_velocities(t, dt: float, spec: TrackSpec) -> np.ndarray:
    """:func:`step_mean_velocity` at every step start ``t`` (what the env holds over each
    step; the linear analysis and the Kalman tuner drive their models with it)."""
    t = np.asarray(t, dtype=np.float64)
    flat = np.ascontiguousarray(t.reshape(-1))
    out = _step_means(flat, float(dt), spec.final_velocity, spec.accel_limit, spec.jerk_limit,
                      spec.start_time, np.empty(flat.shape[0]))
    return out.reshape(t.shape)


def transition_end(spec: TrackSpec) -> float:
    """Time [s] at which the gradient S-curve ends (rail acceleration back to zero)."""
    v = abs(spec.final_velocity)
    a, j = spec.accel_limit, spec.jerk_limit
    if v == 0:
        return spec.start_time
    dur = v / a + a / j if v >= a * a / j else 2.0 * math.sqrt(v / j)
    return spec.start_time + dur
