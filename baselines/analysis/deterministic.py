"""Deterministic response to the gradient S-curve: peaks and settling times."""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from baselines.analysis.closed_loop import ClosedLoop, closed_loop, stable_mask
from baselines.analysis.common import DEFAULT_DETERMINISTIC_TRACK, AnalysisError
from baselines.controllers import ClassicalGains
from maglev_gym.evaluation.metrics import settling_instants
from maglev_gym.params import EMSParams
from maglev_gym.track import TrackSpec, gradient_profile, step_mean_velocities, transition_end

__all__ = ["deterministic_batch"]


@njit(cache=True)
def _simulate_batch(A, Bw, Cu, w, gap, u):  # pragma: no cover - numba
    P, n = A.shape[0], A.shape[1]
    x = np.zeros(n)
    xn = np.zeros(n)
    for p in range(P):
        for i in range(n):
            x[i] = 0.0
        for k in range(w.shape[0]):
            gap[p, k] = x[2]
            s = 0.0
            for i in range(n):
                s += Cu[p, i] * x[i]
            u[p, k] = s
            for i in range(n):
                acc = Bw[p, i] * w[k]
                for j in range(n):
                    acc += A[p, i, j] * x[j]
                xn[i] = acc
            for i in range(n):
                x[i] = xn[i]
    return gap, u


_step_mean_velocity = step_mean_velocities
"""Mean rail velocity held over each step, as the env does (``track.step_mean_velocities``)."""


def _response_figures(t: np.ndarray, gap: np.ndarray, u: np.ndarray, track: TrackSpec,
                      settle_frac: float) -> dict[str, np.ndarray]:
    # the settling rule of the metrics, with no floor (a noise-free linear response)
    inst = settling_instants(t, np.abs(gap), settle_frac, 0.0)
    return {"gap_peak": np.abs(gap).max(axis=1), "u_peak": np.abs(u).max(axis=1),
            "settling_time": np.maximum(inst - track.start_time, 0.0),
            "settling_time_after_transition": np.maximum(inst - transition_end(track), 0.0)}


def deterministic_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
    method: str = "tustin",
    duration: float | None = None,
    settle_frac: float = 0.02,
    return_traces: bool = False,
) -> dict[str, np.ndarray]:
    """Discrete linear response to the gradient S-curve (batched over designs).

    Args:
        duration: Simulated time [s]; default: end of the transition + 6 s.
        settle_frac: Settling band as a fraction of the peak gap deviation.
        return_traces: Also return ``t`` (T,), ``gap`` and ``u`` (P, T).

    Returns:
        ``gap_peak`` [m], ``u_peak`` [V] (peak ``|u - u_o|``), ``settling_time``
        [s] (from the transition's start), ``settling_time_after_transition``
        [s]; arrays ``(P,)``. Unstable or unsettled designs get ``inf``.
    """
    return deterministic_of(closed_loop(gains, params, dt, "discrete", method), track, duration,
                            settle_frac, return_traces)


def deterministic_of(cl: ClosedLoop, track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
                     duration: float | None = None, settle_frac: float = 0.02,
                     return_traces: bool = False) -> dict[str, np.ndarray]:
    """:func:`deterministic_batch` of a built discrete closed loop (any controller's
    :class:`~baselines.analysis.closed_loop.ClosedLoop`)."""
    if not 0 < settle_frac < 1:
        raise AnalysisError(f"settle_frac = {settle_frac!r} must be in (0, 1)")
    dt = cl.dt
    if duration is None:
        duration = transition_end(track) + 6.0
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    w = np.ascontiguousarray(_step_mean_velocity(t, dt, track))
    P = cl.A.shape[0]
    gap = np.empty((P, n))
    u = np.empty((P, n))
    _simulate_batch(np.ascontiguousarray(cl.A), np.ascontiguousarray(cl.B_w),
                    np.ascontiguousarray(cl.C_u), w, gap, u)
    ok = stable_mask(cl)
    gap[~ok] = np.inf
    u[~ok] = np.inf
    out = _response_figures(t, gap, u, track, settle_frac)
    if return_traces:
        out.update(t=t, gap=gap, u=u)
    return out


def deterministic_continuous(gains: ClassicalGains, params: EMSParams | None, dt: float,
                              track: TrackSpec, settle_frac: float, duration: float | None,
                              substeps: int = 10) -> dict[str, float]:
    """Continuous closed loop's response (``control.forced_response`` on a fine grid)."""
    import control

    cl = closed_loop(gains, params, dt, "continuous")
    if duration is None:
        duration = transition_end(track) + 6.0
    h = dt / substeps
    t = np.arange(int(round(duration / h)) + 1) * h
    v = gradient_profile(t, track)[0]
    sys = control.ss(cl.A[0], cl.B_w[0][:, None], np.vstack([np.eye(5)[2], cl.C_u[0]]),
                     np.zeros((2, 1)))
    r = control.forced_response(sys, t, v[None, :])
    y = np.asarray(r.outputs)
    figs = _response_figures(t, y[0][None], y[1][None], track, settle_frac)
    return {k: float(val[0]) for k, val in figs.items()}
