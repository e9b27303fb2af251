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

``n_0 .. n_4`` are standard normals drawn, in that order and only for the
channels in use, from the row's own random stream (:mod:`maglev_gym.rng`), so
that a row's randomness depends only on its own seed.
The arrays are laid out as a structure of arrays (one column per env) so
that the RK4 loop (:func:`maglev_gym.physics.rk4_rows`) vectorises.
"""

from __future__ import annotations

import math

from numba import njit

from maglev_gym.params import PARAM_INDEX
from maglev_gym.physics import STATE_NAMES, plant_rhs, rk4_rows
from maglev_gym.rng import normal_local, standard_normal
from maglev_gym.track import step_mean_velocity

__all__ = [
    "N_NOISE",
    "NOISE_CHANNELS",
    "TERMINATION_REASONS",
    "STATE_FIELDS",
    "TRACK_FIELDS",
    "REWARD_FIELDS",
    "AUX_FIELDS",
    "READING_FIELDS",
    "INFO_BLOCK_FIELDS",
    "batch_step",
    "single_step",
    "observe_rows",
    "reward_scalar",
    "terminal_scalar",
]

TERMINATION_REASONS = ("", "contact", "lift_lost", "non_finite")
"""Terminal codes: 0 alive; 1 gap <= gap_min (magnet touches the rail);
2 gap >= gap_max (suspension lost, carriage on its landing skids); 3 non-finite state."""

# ------------------------------------------------------------ array layouts
# Each array below is a structure of arrays (one column per env); its rows are
# named here once, and the kernels index them through the constants that follow
# (module-level integers, which numba compiles as constants), as
# maglev_gym.physics does for the parameter columns.
STATE_FIELDS = STATE_NAMES
"""Row layout of the true state ``X`` (3, n): ``[I, zdot, G]``
(:data:`maglev_gym.physics.STATE_NAMES`)."""

TRACK_FIELDS = ("deterministic", "rough_std", "v_final", "accel_limit", "jerk_limit", "start_time")
"""Row layout of the track array given to :func:`batch_step`."""

REWARD_FIELDS = ("w_gap", "gap_scale", "w_acc", "acc_scale", "w_current", "current_scale",
                 "termination_penalty", "gap_min", "gap_max")
"""Row layout of the reward/termination array given to :func:`batch_step`."""

AUX_FIELDS = ("u", "u_cmd", "zt_dot", "zddot", "flux", "t_next")
"""Row layout of the per-step outputs ``AUX`` (6, n): applied voltage [V], voltage command
[V], rail velocity [m/s], carriage acceleration [m/s^2], true flux density [T] and the time
at the end of the period [s]."""

NOISE_CHANNELS = ("roughness", "gap", "flux", "current", "accel")
"""Row layout of the channel flags ``CH`` (5, n): which random draws a row makes."""

N_NOISE = len(NOISE_CHANNELS)
"""Noise channels per step and env: roughness, gap, flux, current, accel noise."""

READING_FIELDS = ("gap", "flux", "current", "accel")
"""Column layout of the readings ``Y`` (n, 4) and row layout of the noise stds (4, n)."""

INFO_BLOCK_FIELDS = ("time", *STATE_FIELDS, *AUX_FIELDS[:-1], "gap_deviation")
"""Row layout of the info block (10, n) written by :func:`info_block`: ``t``, the state
rows, the ``AUX`` rows but ``t_next``, and ``G - G_o``."""

_GO = PARAM_INDEX["G_o"]
_IO = PARAM_INDEX["I_o"]
_R = PARAM_INDEX["R"]
_UMIN = PARAM_INDEX["u_min"]
_UMAX = PARAM_INDEX["u_max"]

_XI = STATE_FIELDS.index("current")
_XV = STATE_FIELDS.index("velocity")
_XG = STATE_FIELDS.index("gap")

_T_DET = TRACK_FIELDS.index("deterministic")
_T_ROUGH = TRACK_FIELDS.index("rough_std")
_T_VF = TRACK_FIELDS.index("v_final")
_T_ACC = TRACK_FIELDS.index("accel_limit")
_T_JERK = TRACK_FIELDS.index("jerk_limit")
_T_START = TRACK_FIELDS.index("start_time")

_W_GAP = REWARD_FIELDS.index("w_gap")
_S_GAP = REWARD_FIELDS.index("gap_scale")
_W_ACC = REWARD_FIELDS.index("w_acc")
_S_ACC = REWARD_FIELDS.index("acc_scale")
_W_CUR = REWARD_FIELDS.index("w_current")
_S_CUR = REWARD_FIELDS.index("current_scale")
_PENALTY = REWARD_FIELDS.index("termination_penalty")
_GAP_MIN = REWARD_FIELDS.index("gap_min")
_GAP_MAX = REWARD_FIELDS.index("gap_max")

_A_U = AUX_FIELDS.index("u")
_A_UCMD = AUX_FIELDS.index("u_cmd")
_A_ZT = AUX_FIELDS.index("zt_dot")
_A_ACC = AUX_FIELDS.index("zddot")
_A_B = AUX_FIELDS.index("flux")
_A_T = AUX_FIELDS.index("t_next")

_CH_ROUGH = NOISE_CHANNELS.index("roughness")
_CH_GAP = NOISE_CHANNELS.index("gap")
_CH_FLUX = NOISE_CHANNELS.index("flux")
_CH_CUR = NOISE_CHANNELS.index("current")
_CH_ACC = NOISE_CHANNELS.index("accel")

_Y_GAP = READING_FIELDS.index("gap")
_Y_FLUX = READING_FIELDS.index("flux")
_Y_CUR = READING_FIELDS.index("current")
_Y_ACC = READING_FIELDS.index("accel")

_B_T = INFO_BLOCK_FIELDS.index("time")
_B_STATE = INFO_BLOCK_FIELDS.index(STATE_FIELDS[0])  # the state rows, in order
_B_AUX = INFO_BLOCK_FIELDS.index(AUX_FIELDS[0])  # the AUX rows but t_next, in order
_N_BLOCK_AUX = len(AUX_FIELDS) - 1
_B_DEV = INFO_BLOCK_FIELDS.index("gap_deviation")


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
def reward_scalar(gap_dev, zddot, current_dev, RW, i):
    """Dense reward in (0, 1] of one alive step (row ``i`` of the reward columns).

    ``exp(-(w_gap (dG/s_gap)^2 + w_acc (zddot/s_acc)^2 + w_current (di/s_i)^2))``.
    """
    c = (
        RW[_W_GAP, i] * (gap_dev / RW[_S_GAP, i]) ** 2
        + RW[_W_ACC, i] * (zddot / RW[_S_ACC, i]) ** 2
        + RW[_W_CUR, i] * (current_dev / RW[_S_CUR, i]) ** 2
    )
    return math.exp(-c)


@njit(cache=True, inline="always")
def _sensor_normals(S, CH, i):
    """Normals of the four sensor channels of row ``i`` (0, no draw, where unused).

    The stream's state is held in locals over the four draws.
    """
    s0, s1, s2, s3 = S[0, i], S[1, i], S[2, i], S[3, i]
    n1 = n2 = n3 = n4 = 0.0
    if CH[_CH_GAP, i]:
        n1, s0, s1, s2, s3 = normal_local(s0, s1, s2, s3)
    if CH[_CH_FLUX, i]:
        n2, s0, s1, s2, s3 = normal_local(s0, s1, s2, s3)
    if CH[_CH_CUR, i]:
        n3, s0, s1, s2, s3 = normal_local(s0, s1, s2, s3)
    if CH[_CH_ACC, i]:
        n4, s0, s1, s2, s3 = normal_local(s0, s1, s2, s3)
    S[0, i], S[1, i], S[2, i], S[3, i] = s0, s1, s2, s3
    return n1, n2, n3, n4


@njit(cache=True)
def batch_step(sat, X, action, t, active, P, T, RW, S, CH, sens_std, u_span, dt, n_sub, Y, AUX,
               reward_out, term_out):
    """Advance every active row by one control period (in place).

    Layout is a structure of arrays: one column per env.

    Args:
        sat: Flux-law flag (``physics.plant_rhs``): True if any row saturates.
        X: (3, n) true states, see :data:`STATE_FIELDS`, at ``t``; updated in place.
        action: (n,) normalised actions in [-1, 1].
        t: (n,) time at the start of the period [s]; advanced by ``dt``.
        active: (n,) bool; inactive rows are left untouched.
        P: (n_params, n) parameter columns.
        T: (6, n) track columns, see :data:`TRACK_FIELDS`.
        RW: (9, n) reward columns, see :data:`REWARD_FIELDS`.
        S: (4, n) uint64 random states (:mod:`maglev_gym.rng`), advanced in place.
        CH: (5, n) bool: whether row ``i`` uses channel ``c``, see
            :data:`NOISE_CHANNELS`; unused channels read 0 and draw nothing.
        sens_std: (4, n) noise std per reading, see :data:`READING_FIELDS`.
        u_span: (n,) volts per unit action.
        dt: control period [s]; n_sub: RK4 substeps.
        Y: (n, 4) noisy readings, see :data:`READING_FIELDS` (before faults and clipping).
        AUX: (6, n) per-step outputs, see :data:`AUX_FIELDS`.
        reward_out: (n,) rewards; term_out: (n,) terminal codes.
    """
    n = X.shape[1]
    U = AUX[_A_U]
    ZT = AUX[_A_ZT]
    # 1. inputs held over the period
    for i in range(n):
        if not active[i]:
            continue
        u_cmd = P[_R, i] * P[_IO, i] + u_span[i] * action[i]
        AUX[_A_UCMD, i] = u_cmd
        U[i] = min(max(u_cmd, P[_UMIN, i]), P[_UMAX, i])
        zt = 0.0
        if CH[_CH_ROUGH, i]:
            zt = T[_T_ROUGH, i] * standard_normal(S, i)
        if T[_T_DET, i] != 0.0:
            zt += step_mean_velocity(t[i], dt, T[_T_VF, i], T[_T_ACC, i], T[_T_JERK, i],
                                     T[_T_START, i])
        ZT[i] = zt
    # 2. plant (vectorised RK4)
    rk4_rows(sat, X, U, ZT, P, active, dt, n_sub)
    # 3. acceleration and flux at the end of the period (vectorised; off-domain rows fixed below)
    end_outputs(sat, X, U, ZT, P, active, AUX)
    # 4. readings, termination, reward
    for i in range(n):
        if not active[i]:
            continue
        c = X[_XI, i]
        v = X[_XV, i]
        g = X[_XG, i]
        if g > 0.0 and math.isfinite(c) and math.isfinite(v) and math.isfinite(g):
            acc = AUX[_A_ACC, i]
            b = AUX[_A_B, i]
        else:
            acc = math.nan
            b = math.nan
            AUX[_A_ACC, i] = acc
            AUX[_A_B, i] = b
        code = terminal_scalar(c, g, acc, RW[_GAP_MIN, i], RW[_GAP_MAX, i])
        term_out[i] = code
        if code == 0:
            reward_out[i] = reward_scalar(g - P[_GO, i], acc, c - P[_IO, i], RW, i)
            n1, n2, n3, n4 = _sensor_normals(S, CH, i)
            Y[i, _Y_GAP] = g + sens_std[_Y_GAP, i] * n1
            Y[i, _Y_FLUX] = b + sens_std[_Y_FLUX, i] * n2
            Y[i, _Y_CUR] = c + sens_std[_Y_CUR, i] * n3
            Y[i, _Y_ACC] = acc + sens_std[_Y_ACC, i] * n4
        else:
            reward_out[i] = -RW[_PENALTY, i]
            # Keep readings finite so that the observation stays in its space.
            Y[i, _Y_GAP] = g if math.isfinite(g) else 0.0
            Y[i, _Y_FLUX] = b if math.isfinite(b) else 0.0
            Y[i, _Y_CUR] = c if math.isfinite(c) else 0.0
            Y[i, _Y_ACC] = acc if math.isfinite(acc) else 0.0
        # k dt exactly (k = number of periods), not a running sum that drifts by ulps.
        t[i] = math.floor(t[i] / dt + 1.5) * dt
        AUX[_A_T, i] = t[i]


@njit(cache=True, error_model="numpy")
def end_outputs(sat, X, U, ZT, P, active, AUX):
    """Acceleration and flux density of every active row's state into ``AUX`` (step 3 of
    :func:`batch_step`): the loop compiled once per flux law so that it vectorises, as in
    :func:`maglev_gym.physics.rk4_rows` (the same operations per row, bit for bit)."""
    if sat:
        _end_outputs_pass(True, X, U, ZT, P, active, AUX)
    else:
        _end_outputs_pass(False, X, U, ZT, P, active, AUX)


@njit(cache=True, inline="always", error_model="numpy")
def _end_outputs_pass(sat, X, U, ZT, P, active, AUX):
    for i in range(X.shape[1]):
        _, acc, _, b = plant_rhs(sat, X[_XI, i], X[_XV, i], X[_XG, i], AUX[_A_U, i],
                                 AUX[_A_ZT, i], P, i)
        on = active[i]
        AUX[_A_ACC, i] = acc if on else AUX[_A_ACC, i]
        AUX[_A_B, i] = b if on else AUX[_A_B, i]


@njit(cache=True)
def observe_rows(sat, X, P, S, CH, sens_std, rows, Y, AUX):
    """Noisy readings (:data:`READING_FIELDS`) of ``rows`` without stepping (at a reset)."""
    for r in range(rows.shape[0]):
        i = rows[r]
        c = X[_XI, i]
        g = X[_XG, i]
        _, acc, _, b = plant_rhs(sat, c, X[_XV, i], g, 0.0, 0.0, P, i)
        n1, n2, n3, n4 = _sensor_normals(S, CH, i)
        Y[i, _Y_GAP] = g + sens_std[_Y_GAP, i] * n1
        Y[i, _Y_FLUX] = b + sens_std[_Y_FLUX, i] * n2
        Y[i, _Y_CUR] = c + sens_std[_Y_CUR, i] * n3
        Y[i, _Y_ACC] = acc + sens_std[_Y_ACC, i] * n4
        AUX[_A_ACC, i] = acc
        AUX[_A_B, i] = b


@njit(cache=True)
def vector_step(sat, X, action, t, active, P, T, RW, S, CH, sens_std, u_span, dt, n_sub, Y, AUX,
                reward, term, steps, limits, lo, hi, clip, terminated, truncated, rewards,
                autoreset, obs, block):
    """:func:`batch_step` plus the vector env's bookkeeping, in one compiled call.

    After the step: episode step counts, Gymnasium flags with
    :class:`gymnasium.wrappers.TimeLimit` semantics against each row's step
    limit ``limits`` (n,) (``< 0``: no limit),
    rewards (0 for rows that were reset instead of stepped: NEXT_STEP
    autoreset), the next autoreset mask, the observation clipped to the sensor
    ranges (if ``clip``; with faults the env clips after applying them) and
    the info block (10, n), see :data:`INFO_BLOCK_FIELDS`.

    Returns:
        ``(n_terminated, n_autoreset)``.
    """
    batch_step(sat, X, action, t, active, P, T, RW, S, CH, sens_std, u_span, dt, n_sub, Y, AUX,
               reward, term)
    n = X.shape[1]
    n_term = 0
    n_reset = 0
    for i in range(n):
        if active[i]:
            steps[i] += 1
            terminated[i] = term[i] != 0
            truncated[i] = (limits[i] >= 0) & (steps[i] >= limits[i])  # no branch
            rewards[i] = reward[i]
        else:
            terminated[i] = False
            truncated[i] = False
            rewards[i] = 0.0
        autoreset[i] = terminated[i] or truncated[i]
        n_term += terminated[i]
        n_reset += autoreset[i]
    if clip:
        clip_rows(Y, lo, hi, obs)
    info_block(t, X, AUX, P, block)
    return n_term, n_reset


@njit(cache=True)
def single_step(sat, clip, X, action, t, active, P, T, RW, S, CH, sens_std, u_span, dt, n_sub, Y,
                AUX, reward, term, lo, hi, obs, block):
    """:func:`batch_step` plus the observation and the info block, in one compiled call (the
    single env's step: one dispatch instead of one per stage).

    Writes the readings clipped to the sensor ranges into ``obs`` (n, n_sensors) if ``clip``
    (with faults the env clips after applying them) and the ground truth into ``block``
    (10, n), see :data:`INFO_BLOCK_FIELDS`.
    """
    batch_step(sat, X, action, t, active, P, T, RW, S, CH, sens_std, u_span, dt, n_sub, Y, AUX,
               reward, term)
    if clip:
        clip_rows(Y, lo, hi, obs)
    info_block(t, X, AUX, P, block)


@njit(cache=True)
def info_block(t, X, AUX, P, block):
    """Ground truth of every row into ``block`` (10, n), see :data:`INFO_BLOCK_FIELDS`
    (the vector env's info arrays are views of it)."""
    n = X.shape[1]
    for i in range(n):
        block[_B_T, i] = t[i]
    for k in range(X.shape[0]):
        for i in range(n):
            block[_B_STATE + k, i] = X[k, i]
    for k in range(_N_BLOCK_AUX):
        for i in range(n):
            block[_B_AUX + k, i] = AUX[k, i]
    for i in range(n):
        block[_B_DEV, i] = X[_XG, i] - P[_GO, i]
    return block


@njit(cache=True)
def clip_rows(Y, lo, hi, out):
    """Readings ``Y[:, :n_sensors]`` clipped to ``[lo, hi]`` into ``out`` (NaN stays NaN)."""
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            v = Y[i, j]
            v = lo[j] if v < lo[j] else v  # selects, not branches (lo < hi: as if/elif)
            out[i, j] = hi[j] if v > hi[j] else v
    return out
