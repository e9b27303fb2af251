"""The environment's step as pure batched functions (transition, observation, reward, terminal).

Everything the single env and the native vector env compute per control period
lives here, written once, compiled with numba and batched on the leading axis.
The env classes are glue: they hold the arrays, draw the random numbers, apply
sensor faults and build ``info``.

One control period for row ``i`` (time ``t`` at the start of the period):

1. ``u_cmd = u_o + u_span * a`` (``u_o = R I_o``), applied ``u = clip(u_cmd, u_min, u_max)``.
2. Rail velocity held over the period: the gradient S-curve's mean velocity
   over ``[t, t + dt]`` (if enabled) plus roughness ``sqrt(q/dt) * n_0``.
3. RK4 over the period (:func:`maglev_gym.physics.transition` semantics).
4. True readings at ``t + dt``: ``[G, B, I, zddot]``, plus white noise
   ``std_k * n_k`` (before faults and clipping, which the env applies).
5. Reward from the true state and terminal code.

``n_0 .. n_4`` are standard normals read from a per-row buffer at the row's
cursor, so that a row's random stream depends only on its own generator.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maglev_gym.physics import _deriv_scalar, _flux_scalar, _rk4_scalar
from maglev_gym.params import PARAM_INDEX
from maglev_gym.track import step_mean_velocity

__all__ = [
    "N_NOISE",
    "TERMINATION_REASONS",
    "TRACK_FIELDS",
    "REWARD_FIELDS",
    "batch_step",
    "reward_scalar",
    "terminal_scalar",
]

N_NOISE = 5
"""Standard normals per step and env: roughness, gap, flux, current, accel noise."""

TERMINATION_REASONS = ("", "contact", "lift_lost", "non_finite")
"""Terminal codes: 0 alive; 1 gap <= gap_min (magnet touches the rail);
2 gap >= gap_max (suspension lost, carriage on its landing skids); 3 non-finite state."""

TRACK_FIELDS = ("deterministic", "rough_std", "v_final", "accel_limit", "jerk_limit", "start_time")
"""Row layout of the track array given to :func:`batch_step`."""

REWARD_FIELDS = ("w_gap", "gap_scale", "w_acc", "acc_scale", "w_current", "current_scale",
                 "termination_penalty", "gap_min", "gap_max")
"""Row layout of the reward/termination array given to :func:`batch_step`."""

_GO = PARAM_INDEX["G_o"]
_IO = PARAM_INDEX["I_o"]
_R = PARAM_INDEX["R"]
_UMIN = PARAM_INDEX["u_min"]
_UMAX = PARAM_INDEX["u_max"]


@njit(cache=True, inline="always")
def terminal_scalar(current, gap, zddot, gap_min, gap_max):
    """Terminal code (index into :data:`TERMINATION_REASONS`) of one state."""
    if not (math.isfinite(current) and math.isfinite(gap) and math.isfinite(zddot)):
        return 3
    if gap <= gap_min:
        return 1
    if gap >= gap_max:
        return 2
    return 0


@njit(cache=True, inline="always")
def reward_scalar(gap_dev, zddot, current_dev, rw):
    """Dense reward in (0, 1] of one alive step.

    ``exp(-(w_gap (dG/s_gap)^2 + w_acc (zddot/s_acc)^2 + w_current (di/s_i)^2))``.
    """
    c = (
        rw[0] * (gap_dev / rw[1]) ** 2
        + rw[2] * (zddot / rw[3]) ** 2
        + rw[4] * (current_dev / rw[5]) ** 2
    )
    return math.exp(-c)


@njit(cache=True, inline="always")
def _deriv_acc(c, v, g, u, zt, p):
    return _deriv_scalar(c, v, g, u, zt, p)[1]


@njit(cache=True)
def batch_step(x, action, t, active, P, T, RW, noise, cursor, sens_std, u_span, dt, n_sub,
               x_out, y_out, aux_out, reward_out, term_out):
    """Advance every active row by one control period (in place).

    Args:
        x: (n, 3) true states [I, zdot, G] at ``t``.
        action: (n,) normalised actions in [-1, 1].
        t: (n,) time at the start of the period [s].
        active: (n,) bool; inactive rows are left untouched.
        P: (n, n_params) parameter rows.
        T: (n, 6) track rows, see :data:`TRACK_FIELDS`.
        RW: (n, 9) reward rows, see :data:`REWARD_FIELDS`.
        noise: (n, block, 5) standard normals; ``cursor`` (n,) the next row to read.
        sens_std: (n, 4) noise std of [gap, flux, current, accel].
        u_span: (n,) volts per unit action.
        dt: control period [s]; n_sub: RK4 substeps.
        x_out: (n, 3) next states (may alias ``x``).
        y_out: (n, 4) noisy readings [G, B, I, zddot] (before faults/clipping).
        aux_out: (n, 6) [u_applied, u_cmd, zt_dot, zddot, B_true, t_next].
        reward_out: (n,) rewards; term_out: (n,) terminal codes.
    """
    for i in range(x.shape[0]):
        if not active[i]:
            continue
        p = P[i]
        tr = T[i]
        rw = RW[i]
        k = cursor[i]
        nz = noise[i, k]
        cursor[i] = k + 1
        u_o = p[_R] * p[_IO]
        u_cmd = u_o + u_span[i] * action[i]
        u = min(max(u_cmd, p[_UMIN]), p[_UMAX])
        zt = tr[1] * nz[0]
        if tr[0] != 0.0:
            zt += step_mean_velocity(t[i], dt, tr[2], tr[3], tr[4], tr[5])
        c, v, g = _rk4_scalar(x[i, 0], x[i, 1], x[i, 2], u, zt, dt, n_sub, p)
        x_out[i, 0] = c
        x_out[i, 1] = v
        x_out[i, 2] = g
        if g > 0.0 and math.isfinite(c) and math.isfinite(g) and math.isfinite(v):
            b, _, _ = _flux_scalar(c, g, p)
            from_deriv = _deriv_acc(c, v, g, u, zt, p)
        else:
            b = math.nan
            from_deriv = math.nan
        code = terminal_scalar(c, g, from_deriv, rw[7], rw[8])
        term_out[i] = code
        if code == 0:
            reward_out[i] = reward_scalar(g - p[_GO], from_deriv, c - p[_IO], rw)
            y_out[i, 0] = g + sens_std[i, 0] * nz[1]
            y_out[i, 1] = b + sens_std[i, 1] * nz[2]
            y_out[i, 2] = c + sens_std[i, 2] * nz[3]
            y_out[i, 3] = from_deriv + sens_std[i, 3] * nz[4]
        else:
            reward_out[i] = -rw[6]
            # Keep readings finite so the observation stays in its space.
            y_out[i, 0] = g if math.isfinite(g) else 0.0
            y_out[i, 1] = b if math.isfinite(b) else 0.0
            y_out[i, 2] = c if math.isfinite(c) else 0.0
            y_out[i, 3] = from_deriv if math.isfinite(from_deriv) else 0.0
        aux_out[i, 0] = u
        aux_out[i, 1] = u_cmd
        aux_out[i, 2] = zt
        aux_out[i, 3] = from_deriv
        aux_out[i, 4] = b
        aux_out[i, 5] = t[i] + dt
        t[i] = t[i] + dt


def empty_outputs(n: int) -> dict[str, np.ndarray]:
    """Preallocated output arrays for :func:`batch_step`."""
    return {
        "y": np.zeros((n, 4)),
        "aux": np.zeros((n, 6)),
        "reward": np.zeros(n),
        "term": np.zeros(n, dtype=np.int64),
    }
