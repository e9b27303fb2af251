"""The steps table's columns and the compiled kernels that fill them, sample by sample.

One home for what a stored sample is: :data:`STEP_SCHEMA` (the columns, their
types), and :func:`collect_row` (one env's sample into a row of the columnar
buffers) with :func:`oracle_row` (the data loop's ground-truth isolation after
the sample, :func:`baselines.fdi.oracle.due_isolation`'s rule). Both data loops
of :mod:`training.fdi.data` call them: the reference loop (the benchmark's
:func:`~maglev_gym.evaluation.rollout.run_vector`, one :func:`collect_step` per
sample over the batch, buffers laid out sample-major) and the fused loop of
:mod:`training.fdi.fused` (buffers laid out episode-major, padded to the longest
episode). :func:`compact` and :func:`compact_padded` turn either layout into the
table's rows: episode order, then sample.

Buffers: ``floats (len(FLOATS), R)`` float32, ``active`` / ``label
(len(SENSORS), R)`` bool / int8, ``R`` rows.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from baselines.fdi.kernel import STATE_INDEX, isolate_row
from training.fdi.features import SENSORS

__all__ = ["SIGNALS", "FLOATS", "STEP_SCHEMA", "SIG_COLS", "collect_row", "oracle_row",
           "collect_step", "compact", "compact_padded"]

SIGNALS: tuple[str, ...] = (
    "gap_measured", "gap_estimated", "gap_calculated", "gap_used", "flux_used",
    "residual_me", "residual_mc", "residual_ec", "residual_circuit",
    "residual_circuit_flux_free", "residual_circuit_current_free", "R_estimate",
)
"""FDI signals stored per step (:meth:`baselines.fdi.FaultTolerantGap.signals`)."""

FLOATS: tuple[str, ...] = ("time", "gap_reading", "flux_reading", "current_reading", "u_prev",
                           "voltage", *SIGNALS, "true_gap", "reward")
"""The float32 columns of the steps table, in buffer order."""

STEP_SCHEMA: tuple[tuple[str, str], ...] = (
    ("episode", "int32"), ("step", "int32"),
    *((c, "float32") for c in FLOATS),
    *((f"fault_active_{s}", "bool") for s in SENSORS),
    *((f"fault_label_{s}", "int8") for s in SENSORS),
)
"""Columns of the steps table and their types."""

_SIGNAL_COLUMN = {"gap_measured": "gap_measured", "gap_estimated": "gap_estimated",
                  "gap_calculated": "gap_calculated", "gap_used": "gap_used",
                  "flux_used": "flux_used", "residual_me": "s_me", "residual_mc": "s_mc",
                  "residual_ec": "s_ec", "residual_circuit": "s_u",
                  "residual_circuit_flux_free": "s_ub",
                  "residual_circuit_current_free": "s_ui", "R_estimate": "R_hat"}
SIG_COLS = np.array([STATE_INDEX[_SIGNAL_COLUMN[n]] for n in SIGNALS], dtype=np.int64)
"""The FDI state column of each stored signal (:data:`SIGNALS` order)."""

_C_TIME, _C_GAP, _C_FLUX, _C_CUR, _C_UPREV, _C_VOLT = (FLOATS.index(c) for c in (
    "time", "gap_reading", "flux_reading", "current_reading", "u_prev", "voltage"))
_C_SIG0 = FLOATS.index(SIGNALS[0])
_C_TRUE_GAP = FLOATS.index("true_gap")
_C_REWARD = FLOATS.index("reward")
assert FLOATS[_C_SIG0:_C_SIG0 + len(SIGNALS)] == SIGNALS
_N_SENSORS = len(SENSORS)


@njit(cache=True, inline="always")
def collect_row(j, r, obs, t, voltage, true_gap, reward, active, label, state, gs0, sig_cols,
                u_last, floats, act_out, lab_out):  # pragma: no cover - numba
    """Env ``j``'s sample into row ``r`` of the buffers: its readings ``obs[j, :3]``, the
    voltage applied over the last period ``u_last[j]``, the ground truth (time, voltage,
    true gap, reward of the step into the sample, per-sensor fault flags and labels) and
    the FDI signals of its state row ``state[j]`` (the FDI's columns from ``gs0``)."""
    floats[_C_TIME, r] = t[j]
    floats[_C_GAP, r] = obs[j, 0]
    floats[_C_FLUX, r] = obs[j, 1]
    floats[_C_CUR, r] = obs[j, 2]
    floats[_C_UPREV, r] = u_last[j]
    floats[_C_VOLT, r] = voltage[j]
    floats[_C_TRUE_GAP, r] = true_gap[j]
    floats[_C_REWARD, r] = reward[j]
    for i in range(sig_cols.shape[0]):
        floats[_C_SIG0 + i, r] = state[j, gs0 + sig_cols[i]]
    for s in range(act_out.shape[0]):
        act_out[s, r] = active[j, s]
        lab_out[s, r] = label[j, s]


@njit(cache=True, inline="always")
def oracle_row(j, tk, action, u_last, u_o, u_span, active, onset, delays, state,
               gs0):  # pragma: no cover - numba
    """After env ``j``'s sample at ``t_k = tk``: the voltage its action commands into
    ``u_last[j]``, and the oracle's isolation of its FDI row (every sensor whose fault is
    active and whose onset is at least ``delays[j]`` past)."""
    u_last[j] = u_o + u_span * action[j, 0]
    bits = 0
    for s in range(_N_SENSORS):
        if active[j, s] and tk >= onset[j, s] + delays[j]:
            bits |= 1 << s
    if bits:
        isolate_row(state[j, gs0:], bits)



@njit(cache=True)
def collect_step(k, obs, t, voltage, true_gap, reward, active, label, onset, state, gs0,
                 sig_cols, action, u_last, u_o, u_span, delays, dt, floats, act_out,
                 lab_out):  # pragma: no cover - numba
    """Sample ``k`` of every env (the reference loop's ``on_sample``): row ``k n + j`` of
    the sample-major buffers (``R = steps n``; samples from ``steps`` on are not kept),
    then the oracle's isolation."""
    n = obs.shape[0]
    keep = k * n < floats.shape[1]
    tk = k * dt
    for j in range(n):
        if keep:
            collect_row(j, k * n + j, obs, t, voltage, true_gap, reward, active, label, state,
                        gs0, sig_cols, u_last, floats, act_out, lab_out)
        oracle_row(j, tk, action, u_last, u_o, u_span, active, onset, delays, state, gs0)


@njit(cache=True, nogil=True)
def compact(cols, act, lab, offsets, floats, active, label):  # pragma: no cover - numba
    """Sample-major buffers (row ``k n + i``, ``n = len(offsets) - 1`` envs) into rows in
    episode order, then sample: env ``i``'s first ``offsets[i + 1] - offsets[i]`` samples
    at ``offsets[i]``."""
    n = offsets.shape[0] - 1
    steps = cols.shape[1] // n
    for c in range(cols.shape[0]):  # one column at a time: n write streams, not n x cols
        for k in range(steps):
            for i in range(n):
                r = offsets[i] + k
                if r < offsets[i + 1]:
                    floats[c, r] = cols[c, k * n + i]
    for s in range(act.shape[0]):
        for k in range(steps):
            for i in range(n):
                r = offsets[i] + k
                if r < offsets[i + 1]:
                    active[s, r] = act[s, k * n + i]
                    label[s, r] = lab[s, k * n + i]


@njit(cache=True, nogil=True)
def compact_padded(floats, act, lab, lengths, stride):  # pragma: no cover - numba
    """Episode-major buffers (env ``i``'s samples from row ``i stride``) into rows in
    episode order, in place: env ``i``'s ``lengths[i]`` samples moved to the sum of the
    lengths before it (never past where they were, so a forward copy in env order is
    safe); returns the number of rows."""
    dst = 0
    for i in range(lengths.shape[0]):
        src = i * stride
        m = lengths[i]
        if dst != src:
            for c in range(floats.shape[0]):
                for q in range(m):
                    floats[c, dst + q] = floats[c, src + q]
            for s in range(act.shape[0]):
                for q in range(m):
                    act[s, dst + q] = act[s, src + q]
                    lab[s, dst + q] = lab[s, src + q]
        dst += m
    return dst
