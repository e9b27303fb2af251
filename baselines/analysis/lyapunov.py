"""Exact stationary RMS from batched Lyapunov equations: rough track and sensor noise."""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.analysis.closed_loop import ClosedLoop, closed_loop, stable_mask
from baselines.analysis.common import DEFAULT_STOCHASTIC_TRACK
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = ["lyap_batch", "stochastic_rms_batch", "sensor_noise_rms_batch", "noise_rms_batch"]


def lyap_batch(A: np.ndarray, Q: np.ndarray, discrete: bool) -> np.ndarray:
    """Batched Lyapunov solution.

    Continuous: ``A X + X A' + Q = 0``; discrete: ``X = A X A' + Q``.

    Args:
        A: (P, n, n). Q: (P, n, n) or (n, n).

    Returns:
        X, shape (P, n, n) (symmetrised).
    """
    P, n, _ = A.shape
    Q = np.broadcast_to(Q, (P, n, n))
    eye = np.eye(n)
    if discrete:
        K = np.eye(n * n) - np.einsum("pij,pkl->pikjl", A, A).reshape(P, n * n, n * n)
        rhs = Q.reshape(P, n * n)
    else:
        K = (np.einsum("pij,kl->pikjl", A, eye) + np.einsum("ij,pkl->pikjl", eye, A)).reshape(
            P, n * n, n * n)
        rhs = -Q.reshape(P, n * n)
    X = np.linalg.solve(K, rhs[..., None])[..., 0].reshape(P, n, n)
    return 0.5 * (X + np.swapaxes(X, 1, 2))


def stochastic_rms_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    track: TrackSpec = DEFAULT_STOCHASTIC_TRACK,
    time: str = "discrete",
    method: str = "tustin",
) -> dict[str, np.ndarray]:
    """Exact stationary RMS under the rough track (batched).

    Args:
        track: Supplies the intensity ``q = 2 pi^2 A_r V_v`` (mode not checked).

    Returns:
        ``{"zddot_rms" [m/s^2], "i_rms" [A], "gap_rms" [m], "u_rms" [V]}``,
        arrays ``(P,)``; ``inf`` for unstable designs.
    """
    cl = closed_loop(gains, params, dt, time, method)
    q = track.intensity
    discrete = time == "discrete"
    w = q / dt if discrete else q
    Q = w * cl.B_w[:, :, None] * cl.B_w[:, None, :]
    X = lyap_batch(cl.A, Q, discrete)
    ok = stable_mask(cl)
    out = {
        "zddot_rms": np.einsum("i,pij,j->p", cl.c_acc, X, cl.c_acc),
        "i_rms": X[:, 0, 0],
        "gap_rms": X[:, 2, 2],
        "u_rms": np.einsum("pi,pij,pj->p", cl.C_u, X, cl.C_u),
    }
    return {k: np.where(ok, np.sqrt(np.abs(v)), np.inf) for k, v in out.items()}


def sensor_noise_rms_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    sensors: SensorSpec | None = None,
    time: str = "discrete",
    method: str = "tustin",
    track: TrackSpec | None = None,
) -> dict[str, np.ndarray]:
    """Exact stationary RMS caused by white gap and flux sensor noise (batched).

    The closed loop driven by the noise ``[n_gap, n_flux]`` of per-sample std
    ``sensors.gap_noise``, ``sensors.flux_noise`` (``S = diag(sigma^2)``; the
    current sensor is not used by the classical controller): discrete
    ``X = A X A' + B_n S B_n'``, ``var(u - u_o) = C_u X C_u' + D_n S D_n'``
    (continuous convention: module docstring). With ``track``, its rail velocity
    (intensity ``q``, as :func:`stochastic_rms_batch`) drives the loop too, in the
    same Lyapunov equation (independent inputs): what the env with its sensor
    noise gives on that track.

    Returns:
        ``{"zddot_rms" [m/s^2], "i_rms" [A], "gap_rms" [m] (true gap), "u_rms" [V]}``
        (``u_rms`` of ``u - u_o``: without ``track`` it is ``u_noise_rms``), arrays
        ``(P,)``; ``inf`` for unstable designs.
    """
    return sensor_noise_rms_of(closed_loop(gains, params, dt, time, method), sensors, track)


def sensor_noise_rms_of(cl: ClosedLoop, sensors: SensorSpec | None = None,
                        track: TrackSpec | None = None) -> dict[str, np.ndarray]:
    """:func:`sensor_noise_rms_batch` of a built closed loop (any controller's
    :class:`~baselines.analysis.closed_loop.ClosedLoop`)."""
    s = sensors or SensorSpec()
    dt = cl.dt
    S = np.diag([s.gap_noise**2, s.flux_noise**2])
    discrete = cl.time == "discrete"
    Q = np.einsum("pia,ab,pjb->pij", cl.B_n, S if discrete else S * dt, cl.B_n)
    if track is not None:
        w = track.intensity / dt if discrete else track.intensity
        Q = w * cl.B_w[:, :, None] * cl.B_w[:, None, :] + Q
    X = lyap_batch(cl.A, Q, discrete)
    var = {
        "zddot_rms": (cl.c_acc @ X) @ cl.c_acc,
        "i_rms": X[:, 0, 0],
        "gap_rms": X[:, 2, 2],
        "u_rms": (np.einsum("pi,pij,pj->p", cl.C_u, X, cl.C_u)
                  + np.einsum("pa,ab,pb->p", cl.D_n, S, cl.D_n)),
    }
    ok = stable_mask(cl)
    return {k: np.where(ok, np.sqrt(np.abs(v)), np.inf) for k, v in var.items()}


def noise_rms_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    sensors: SensorSpec | None = None,
    time: str = "discrete",
    method: str = "tustin",
) -> np.ndarray:
    """RMS control voltage ``u - u_o`` [V] due to gap and flux sensor noise alone, ``(P,)``.

    The ``u_rms`` of :func:`sensor_noise_rms_batch` without a track; ``inf`` for
    unstable designs. See the module docstring for the continuous convention.
    """
    return sensor_noise_rms_batch(gains, params, dt, sensors, time, method)["u_rms"]
