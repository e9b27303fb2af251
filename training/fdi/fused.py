"""The oracle-flown data loop in compiled calls: the reference loop's samples, bit for bit.

:func:`fly_oracle` flies a chunk of the classifier dataset's episodes as the
reference loop of :mod:`training.fdi.data` does (the benchmark's
:func:`~maglev_gym.evaluation.rollout.run_vector` flying
:func:`~baselines.fdi.paper_ftc` with ``external_isolation``, one
:func:`~training.fdi.collect.collect_step` per sample), with the whole sample loop
of a block of episodes in one compiled call (:func:`_fly_block`) instead of a
Python round per sample. The vector env is built and reset as ``run_vector`` does
it (:func:`~maglev_gym.evaluation.rollout.start_vector`: seeds, scenarios, fault
slots, noise streams); each sample of each episode then runs the same compiled
functions in the same order as the reference loop:

1. the FTC's step (``predict``): :func:`~baselines.fdi.kernel.fdi_step` on the FDI's
   columns, then :func:`~baselines.controllers.cascade_step` fed its voted gap and flux;
2. the sample into the buffers and the oracle's isolation
   (:func:`~training.fdi.collect.collect_row`, :func:`~training.fdi.collect.oracle_row`);
3. the env's step: the action through float32 (the loop hands the env ``float32``
   actions; the cascade's are finite and in ``[-1, 1]``, which the env's clip keeps),
   :func:`~maglev_gym.functional.vector_step` (physics,
   reward, termination, time limit), the sensor faults
   (:func:`~maglev_gym.fault_kernel.apply_slots`) and the clip to the sensor ranges.

An episode's last sample is the one after the step that terminated or truncated it
(as in ``run_vector``); from then on its env is no longer stepped (the reference
loop autoresets it and discards what follows). Envs never interact, so a block of
episodes runs alone; the flux-law flag of the whole chunk is kept. Samples go to
episode-major buffers padded to the longest episode and are compacted in place
(:func:`~training.fdi.collect.compact_padded`). A chunk with a fault type stepped in
Python (a user-registered one) is not fused (:func:`fly_oracle` returns ``None``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import njit

from baselines.controllers import STATE_FIELDS as CTRL_FIELDS
from baselines.controllers import cascade_step
from baselines.fdi.kernel import fdi_step
from maglev_gym.fault_kernel import apply_slots
from maglev_gym.functional import INFO_BLOCK_FIELDS, clip_rows, info_block, vector_step
from training.fdi.collect import FLOATS, SIG_COLS, collect_row, compact_padded, oracle_row
from training.fdi.episodes import DataError
from training.fdi.features import SENSORS

__all__ = ["BLOCK", "fly_oracle", "start_oracle"]

BLOCK = 64
"""Episodes per compiled call: each call's working set (the env's and controller's
columns and the lines of the output buffers it writes per sample) stays in a core's
L2 cache (measured, ``benchmarks/fdi_speed.py --data-only --blocks 16,32,64,128,256``:
32-128 alike, 16 and 256 slower)."""

_U_PREV = CTRL_FIELDS.index("u_prev")
_GS0 = len(CTRL_FIELDS)  # the FDI's columns of the controller's state rows
_B_TIME = INFO_BLOCK_FIELDS.index("time")
_B_VOLT = INFO_BLOCK_FIELDS.index("u")
_B_GAP = INFO_BLOCK_FIELDS.index("gap")


@njit(cache=True, nogil=True)
def _fly_block(sat, X, t, P, T, RW, S, CH, sens_std, u_span_env, dt, n_sub, Y, AUX, reward,
               term, steps, limits, lo, hi, faulty, f_count, f_kind, f_sensor, f_onset, f_end,
               f_mag, f_p0, f_p1, f_state, f_S, f_label, f_active, onset, obs, state, ccoef,
               F, Gv, H, K, fcoef, u_o, u_span, delays, sig_cols, first, stride, floats,
               act_out, lab_out, lengths, lost):  # pragma: no cover - numba
    """Every sample of a block of ``n`` episodes (module docstring), env ``j``'s sample
    ``k`` into row ``first + j stride + k``; ``lengths[j]`` its samples, ``lost[j]``
    whether it terminated. The env's arrays (the engine's, restricted to the block) and
    the controller's state rows are advanced in place."""
    n = X.shape[1]
    alive = np.ones(n, dtype=np.bool_)
    valid = np.ones(n, dtype=np.bool_)
    n_alive = n
    terminated = np.zeros(n, dtype=np.bool_)
    truncated = np.zeros(n, dtype=np.bool_)
    autoreset = np.zeros(n, dtype=np.bool_)
    rewards = np.zeros(n)  # the step into sample 0: none
    ctrl_in = np.empty((n, 2))
    act = np.empty((n, 1))
    action = np.empty(n)
    empty = np.zeros(1)
    rows = np.empty(n, dtype=np.int64)
    u_last = np.full(n, u_o)
    block = np.empty((len(INFO_BLOCK_FIELDS), n))
    info_block(t, X, AUX, P, block)
    any_faulty = False
    for j in range(n):
        any_faulty = any_faulty or faulty[j]
    gs = state[:, _GS0:]
    u_prev = state[:, _U_PREV]
    k = 0
    while True:
        # 1. the controller's step on the sample (rows that ended step on, unread)
        fdi_step(obs, u_prev, gs, F, Gv, H, K, fcoef, ctrl_in)
        cascade_step(ctrl_in, empty, False, empty, state, ccoef, act, False)
        # 2. the sample of the episodes it belongs to, and the oracle's isolation
        tk = k * dt
        for j in range(n):
            if valid[j]:
                collect_row(j, first + j * stride + k, obs, block[_B_TIME], block[_B_VOLT],
                            block[_B_GAP], rewards, f_active, f_label, state, _GS0, sig_cols,
                            u_last, floats, act_out, lab_out)
                oracle_row(j, tk, act, u_last, u_o, u_span, f_active, onset, delays, state,
                           _GS0)
        if n_alive == 0:
            break
        # 3. the env's step of the episodes still running
        for j in range(n):  # the env gets float32 actions (finite, in [-1, 1]: its clip
            action[j] = np.float32(act[j, 0])  # leaves them as they are)
        vector_step(sat, X, action, t, alive, P, T, RW, S, CH, sens_std, u_span_env, dt,
                    n_sub, Y, AUX, reward, term, steps, limits, lo, hi, False, terminated,
                    truncated, rewards, autoreset, obs, block)
        if any_faulty:
            m = 0
            for j in range(n):
                if faulty[j] and alive[j]:
                    rows[m] = j
                    m += 1
            if m:
                apply_slots(rows[:m], t, Y, f_count, f_kind, f_sensor, f_onset, f_end, f_mag,
                            f_p0, f_p1, f_state, f_S, f_label, f_active)
        clip_rows(Y, lo, hi, obs)
        k += 1
        for j in range(n):
            valid[j] = alive[j]
            if alive[j] and (terminated[j] or truncated[j]):
                lengths[j] = k + 1
                lost[j] = terminated[j]
                alive[j] = False
                n_alive -= 1


def _cols(a: np.ndarray, a0: int, a1: int) -> np.ndarray:
    """Columns ``a0:a1`` (the env axis last) as a C-contiguous copy."""
    return np.ascontiguousarray(a[..., a0:a1])


def _check_buffers(block: Any, n: int, stride: int, floats: Any, active: Any,
                   label: Any) -> None:
    """:func:`fly_oracle`'s ``block`` and buffers for ``n`` episodes of ``stride`` rows."""
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise DataError(f"block = {block!r} must be an integer >= 1 (episodes per call)")
    for name, buf, rows, dtype in (("floats", floats, len(FLOATS), np.float32),
                                   ("active", active, len(SENSORS), np.bool_),
                                   ("label", label, len(SENSORS), np.int8)):
        if not isinstance(buf, np.ndarray) or buf.dtype != dtype or buf.ndim != 2 \
                or buf.shape[0] != rows or buf.shape[1] < n * stride:
            raise DataError(f"{name} buffer must be a {np.dtype(dtype).name} array of shape "
                            f"({rows}, >= {n * stride}), got "
                            f"{getattr(buf, 'dtype', type(buf).__name__)} "
                            f"{getattr(buf, 'shape', '')}")


def start_oracle(scenarios: Sequence[Any], seeds: Sequence[int], dt: float
                 ) -> tuple[Any, Any]:
    """The vector env of :func:`fly_oracle`, built and reset as ``run_vector`` starts its
    loop (:func:`~maglev_gym.evaluation.rollout.start_vector`): ``(venv, obs)``.

    Python work only (scenario configurations, seeds, fault slots), so that the data
    loop can start the next chunk's env on another thread while a chunk flies; pass the
    result to :func:`fly_oracle` as ``started`` (which closes the env).
    """
    from maglev_gym.evaluation.rollout import start_vector

    venv, obs0, _ = start_vector(list(scenarios), list(seeds), {"dt": dt})
    return venv, obs0


def fly_oracle(ctrl: Any, scenarios: Sequence[Any], seeds: Sequence[int],
               delays: np.ndarray, dt: float, floats: np.ndarray, active: np.ndarray,
               label: np.ndarray, stride: int, block: int = BLOCK,
               started: tuple[Any, Any] | None = None
               ) -> tuple[np.ndarray, np.ndarray] | None:
    """Fly one episode per seed with the oracle-isolated FTC ``ctrl`` (module docstring).

    Args:
        ctrl: :func:`~baselines.fdi.paper_ftc` with ``external_isolation=True``.
        scenarios, seeds: One per episode (as ``run_vector``'s).
        delays: ``(n,)`` the oracle's isolation delay of each episode [s].
        dt: Control period [s].
        floats, active, label: The buffers (:mod:`training.fdi.collect`), at least
            ``n stride`` rows; episode ``i``'s samples start at row ``i stride``.
        stride: Rows per episode in the buffers (>= the longest episode's samples).
        block: Episodes per compiled call.
        started: :func:`start_oracle` of the same ``scenarios``, ``seeds`` and ``dt``
            (closed here, whatever happens); ``None``: started here.

    Returns:
        ``(lengths, terminated)`` per episode, ``(n,)`` int64 and bool; ``None`` (nothing
        flown) where a fault type is stepped in Python.

    Raises:
        DataError: ``block`` not an integer >= 1, buffers of the wrong types or too few
            rows, an episode longer than ``stride`` samples (or without a time limit),
            or a ``started`` env of another number of episodes.
    """
    n = len(seeds)
    try:
        _check_buffers(block, n, stride, floats, active, label)
        if started is None:
            started = start_oracle(scenarios, seeds, dt)
        venv, obs0 = started
        env = venv.unwrapped
        if env.num_envs != n:
            raise DataError(f"started env of {env.num_envs} episodes for {n} seeds")
        eng = env.engine  # the env's own arrays, stepped by the env's own kernels below
        limits = env.episode_limits
        if limits.min() < 0 or limits.max() + 1 > stride:
            raise DataError(f"episodes of up to {int(limits.max()) + 1} samples (-1: no time "
                            f"limit) do not fit stride = {stride} rows per episode")
        if eng.python_faults:
            return None
        K = eng.f_kind.shape[0] // n  # fault slots per env
        fdi = ctrl.fdi
        F, Gv, H, Kg, fcoef = fdi.step_constants
        ccoef = ctrl.step_coefficients
        state = ctrl.initial_state(n)
        obs0 = np.asarray(obs0, dtype=np.float64)
        delays = np.ascontiguousarray(delays, dtype=np.float64)
        lengths = np.zeros(n, dtype=np.int64)
        lost = np.zeros(n, dtype=bool)
        sat = bool(eng.sat)
        for a in range(0, n, block):
            b = min(n, a + block)
            fs = slice(a * K, b * K)
            _fly_block(
                sat, _cols(eng.X, a, b), eng.t[a:b].copy(), _cols(eng.P, a, b),
                _cols(eng.T, a, b), _cols(eng.RW, a, b), _cols(eng.S, a, b),
                _cols(eng.CH, a, b), _cols(eng.sens_std, a, b), eng.u_span[a:b].copy(),
                eng.dt, eng.n_substeps, eng.Y[a:b].copy(), _cols(eng.AUX, a, b),
                eng.reward[a:b].copy(), eng.term[a:b].copy(), np.zeros(b - a, dtype=np.int64),
                limits[a:b].copy(), eng.lo, eng.hi, eng.faulty[a:b].copy(),
                eng.fault_count[a:b].copy(), eng.f_kind[fs].copy(), eng.f_sensor[fs].copy(),
                eng.f_onset[fs].copy(), eng.f_end[fs].copy(), eng.f_mag[fs].copy(),
                eng.f_p0[fs].copy(), eng.f_p1[fs].copy(), np.ascontiguousarray(eng.f_state[:, fs]),
                np.ascontiguousarray(eng.f_S[:, fs]), eng.fault_label[a:b].copy(),
                eng.fault_active[a:b].copy(), eng.fault_onset[a:b].copy(), obs0[a:b].copy(),
                state[a:b].copy(), ccoef, F, Gv, H, Kg, fcoef, float(ctrl.params.u_o),
                float(ctrl.u_span), delays[a:b].copy(), SIG_COLS, a * stride, stride, floats,
                active, label, lengths[a:b], lost[a:b])
        n_rows = compact_padded(floats, active, label, lengths, stride)
        assert n_rows == int(lengths.sum())
        return lengths, lost
    finally:
        if started is not None:
            started[0].close()
