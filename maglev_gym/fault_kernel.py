"""The built-in sensor faults' step, compiled once and shared.

:class:`~maglev_gym.faults.Fault` objects (one reading at a time, from Python)
and the batch engine (every faulty env of a vector env in one compiled loop)
both call :func:`fault_step`, so the fault logic exists once. Each fault has

* ``kind``: its id in :data:`~maglev_gym.faults.FAULT_TYPE_IDS` (1..8);
* its window ``[onset, end)`` and ``magnitude``;
* two type parameters ``p0, p1`` (:data:`PARAMS`);
* a state column ``st[:, j]`` of :data:`N_STATE` floats: ``[memory, last_t, on]``
  (held value of ``stuck``, AR state of ``coloured_zero``; time of the previous
  in-window step, NaN if none; the ``intermittent`` on/off flag);
* a random stream ``S[:, j]`` (xoshiro256**, :mod:`maglev_gym.rng`), seeded at
  reset from the episode's fault generator for the types that draw
  (:data:`RANDOM_KINDS`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maglev_gym.rng import normal_local, xoshiro_next

__all__ = ["BIAS", "DRIFT", "GAIN", "STUCK", "NOISE", "DROPOUT", "INTERMITTENT", "COLOURED",
           "N_STATE", "PARAMS", "RANDOM_KINDS", "initial_state", "fault_step", "apply_slots"]

BIAS, DRIFT, GAIN, STUCK, NOISE, DROPOUT, INTERMITTENT, COLOURED = range(1, 9)
N_STATE = 3
PARAMS = {DROPOUT: ("value", None), INTERMITTENT: ("mean_on", "mean_off"),
          COLOURED: ("level", "cutoff_hz")}
"""Meaning of ``p0, p1`` per kind (others use neither)."""
RANDOM_KINDS = (NOISE, INTERMITTENT, COLOURED)


def initial_state() -> np.ndarray:
    """A fault's state at reset: no memory, no previous step, "off"."""
    return np.array([math.nan, math.nan, 0.0])


@njit(cache=True, inline="always")
def _uniform(S, j):
    r, S[0, j], S[1, j], S[2, j], S[3, j] = xoshiro_next(S[0, j], S[1, j], S[2, j], S[3, j])
    return float(r >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def _normal(S, j):
    x, S[0, j], S[1, j], S[2, j], S[3, j] = normal_local(S[0, j], S[1, j], S[2, j], S[3, j])
    return x


@njit(cache=True)
def fault_step(kind, t, value, onset, end, mag, p0, p1, st, S, j):
    """The reading of a sensor with fault ``j`` at time ``t`` (updates ``st[:, j]``, ``S[:, j]``).

    Call at every step, also outside the window, with non-decreasing ``t``.
    """
    inside = onset <= t < end
    if kind == BIAS:
        return value + mag if inside else value
    if kind == DRIFT:
        return value + mag * (t - onset) if inside else value
    if kind == GAIN:
        return value * mag if inside else value
    if kind == DROPOUT:
        return p0 if inside else value
    if kind == STUCK:  # frozen at the last reading before the window
        if not inside:
            st[0, j] = value
            return value
        if math.isnan(st[0, j]):
            st[0, j] = value
        return st[0, j]
    if kind == NOISE:
        return value + mag * _normal(S, j) if inside else value
    if kind == INTERMITTENT:  # two-state Markov chain, exact transition over dt
        if not inside:
            st[2, j] = 0.0
            return value
        if math.isnan(st[1, j]):
            st[2, j] = 1.0
        else:
            dt = t - st[1, j]
            a = 1.0 / p0
            b = 1.0 / p1
            decay = 1.0 - math.exp(-(a + b) * dt)
            p_switch = (a if st[2, j] != 0.0 else b) / (a + b) * decay
            if _uniform(S, j) < p_switch:
                st[2, j] = 0.0 if st[2, j] != 0.0 else 1.0
        st[1, j] = t
        return 0.0 if st[2, j] != 0.0 else value
    if kind == COLOURED:  # Ornstein-Uhlenbeck around p0, exact AR(1) over dt
        if not inside:
            return value
        w = _normal(S, j)
        if math.isnan(st[1, j]):
            st[0, j] = mag * w
        else:
            phi = math.exp(-2.0 * math.pi * p1 * (t - st[1, j]))
            st[0, j] = phi * st[0, j] + mag * math.sqrt(1.0 - phi * phi) * w
        st[1, j] = t
        return p0 + st[0, j]
    return math.nan  # unknown kind: never reached for validated faults


@njit(cache=True)
def apply_slots(rows, t, Y, count, kind, sensor, onset, end, mag, p0, p1, st, S, label, active):
    """Apply every compiled fault of ``rows`` to their readings ``Y`` (in place).

    Faults of env ``i`` occupy slots ``j = i * K + k``, ``k < count[i]``, in list
    order (faults on one sensor chain). ``label[i, s]`` gets the kind of the
    first fault on sensor ``s`` whose window holds ``t[i]`` (0 if none) and
    ``active[i, s]`` whether there is one.
    """
    K = kind.shape[0] // Y.shape[0]
    for r in range(rows.shape[0]):
        i = rows[r]
        for s in range(label.shape[1]):
            label[i, s] = 0
        ti = t[i]
        for k in range(count[i]):
            j = i * K + k
            s = sensor[j]
            Y[i, s] = fault_step(kind[j], ti, Y[i, s], onset[j], end[j], mag[j], p0[j], p1[j],
                                 st, S, j)
            if label[i, s] == 0 and onset[j] <= ti < end[j]:
                label[i, s] = kind[j]
        for s in range(label.shape[1]):
            active[i, s] = label[i, s] != 0
