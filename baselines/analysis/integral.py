"""Linear analysis of the cascade with integral action on the gap (:mod:`baselines.integral`).

The same plant model (:func:`~baselines.analysis.plant.plant_model`) and the same
figures as the cascade's analysis, with the gap integrator as a sixth closed-loop
state: ``X = [i, zdot, gap_dev, x_a, x_i, x_g]``. The outer controller is
``PA + G_I/s`` (discrete: the very coefficients that run,
:func:`baselines.integral.integral_coefficients`). Batched over designs ``(P, 6)``
(order :data:`baselines.integral.INTEGRAL_GAIN_FIELDS`).

* :func:`closed_loop_integral`: the matrices (a
  :class:`~baselines.analysis.closed_loop.ClosedLoop` with 6 states);
* :func:`figures_integral_batch`: every figure of
  :func:`~baselines.analysis.figures.figures_batch` (same keys; Table I is checked
  with :func:`~baselines.analysis.requirements.check_requirements`);
* :func:`loop_tfs_integral`: the python-control reference of the loops.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baselines.analysis.closed_loop import ClosedLoop, stable_mask
from baselines.analysis.common import (
    DEFAULT_DETERMINISTIC_TRACK,
    DEFAULT_STOCHASTIC_TRACK,
    AnalysisError,
    check_time,
)
from baselines.analysis.deterministic import deterministic_of
from baselines.analysis.frequency import (
    INNER_HOLDS,
    Loops,
    loops_of_blocks,
    margins_of,
    plant_blocks,
)
from baselines.analysis.lyapunov import sensor_noise_rms_of
from baselines.analysis.plant import plant_model
from baselines.integral import IntegralGains, as_integral_array, integral_coefficients
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = [
    "closed_loop_integral",
    "closed_loop_integral_ss",
    "poles_integral_batch",
    "stochastic_rms_integral_batch",
    "sensor_noise_rms_integral_batch",
    "margins_integral_batch",
    "deterministic_integral_batch",
    "figures_integral_batch",
    "loop_tfs_integral",
]

_N = 6


def closed_loop_integral(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                         time: str = "discrete", method: str = "tustin") -> ClosedLoop:
    """Batched closed loop with the gap integrator (6 states; see the module docstring).

    As :func:`~baselines.analysis.closed_loop.closed_loop`: ``X' = A X + B_w zt_dot +
    B_n n``, ``u - u_o = C_u X + D_n n``, noise ``n = [n_gap, n_flux]``.
    """
    check_time(time)
    p = params or EMSParams()
    pm = plant_model(p, float(dt))
    if time == "discrete":
        c = integral_coefficients(gains, dt, method)
        Ap, Bu, Bw = pm.Ad, pm.Bud, pm.Bztd
    else:
        c = integral_coefficients(gains, None)
        Ap, Bu, Bw = pm.A, pm.B_u, pm.B_zt
    P = c["a_A"].shape[0]
    d_out = c["a_D"] + c["q_D"]  # direct gain from the measured gap to b_ref
    Ee = np.zeros((P, _N))  # flux error e = Ee X + Fe n
    Ee[:, 0] = -p.K_i
    Ee[:, 2] = d_out + p.K_g
    Ee[:, 3] = c["a_C"]
    Ee[:, 5] = c["q_C"]
    Fe = np.stack([d_out, -np.ones(P)], axis=1)
    C_u = c["p_D"][:, None] * Ee
    C_u[:, 4] += c["p_C"]
    D_n = c["p_D"][:, None] * Fe
    A = np.zeros((P, _N, _N))
    A[:, :3, :3] = Ap
    A[:, :3, :] += Bu[None, :, None] * C_u[:, None, :]
    A[:, 3, 2] = c["a_B"]
    A[:, 3, 3] = c["a_A"]
    A[:, 4, :] = c["p_B"][:, None] * Ee
    A[:, 4, 4] += c["p_A"]
    A[:, 5, 2] = c["q_B"]
    A[:, 5, 5] = c["q_A"]
    B_w = np.zeros((P, _N))
    B_w[:, :3] = Bw
    B_n = np.zeros((P, _N, 2))
    B_n[:, :3, :] = Bu[None, :, None] * D_n[:, None, :]
    B_n[:, 3, 0] = c["a_B"]
    B_n[:, 4, :] = c["p_B"][:, None] * Fe
    B_n[:, 5, 0] = c["q_B"]
    c_acc = np.zeros(_N)
    c_acc[:3] = pm.c_acc
    return ClosedLoop(A, B_w, B_n, C_u, D_n, c_acc, time, float(dt))


def closed_loop_integral_ss(gains: IntegralGains, params: EMSParams | None = None,
                            dt: float = 1e-3, time: str = "discrete", method: str = "tustin"):
    """One design's closed loop as a ``control.StateSpace`` (inputs ``[zt_dot, n_gap,
    n_flux]``, outputs ``[i, zddot, gap, u]``)."""
    import control

    cl = closed_loop_integral(gains, params, dt, time, method)
    C = np.zeros((4, _N))
    C[0, 0] = 1.0
    C[1] = cl.c_acc
    C[2, 2] = 1.0
    C[3] = cl.C_u[0]
    D = np.zeros((4, 3))
    D[3, 1:] = cl.D_n[0]
    return control.ss(cl.A[0], np.column_stack([cl.B_w[0], cl.B_n[0]]), C, D,
                      dt if time == "discrete" else 0,
                      inputs=["zt_dot", "n_gap", "n_flux"], outputs=["i", "zddot", "gap", "u"])


def poles_integral_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                         time: str = "discrete", method: str = "tustin"
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop poles ``(P, 6)`` and stability flags ``(P,)``."""
    cl = closed_loop_integral(gains, params, dt, time, method)
    return np.linalg.eigvals(cl.A), stable_mask(cl)


def stochastic_rms_integral_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                                  track: TrackSpec = DEFAULT_STOCHASTIC_TRACK,
                                  time: str = "discrete", method: str = "tustin"
                                  ) -> dict[str, np.ndarray]:
    """As :func:`~baselines.analysis.lyapunov.stochastic_rms_batch`, with the integrator."""
    return sensor_noise_rms_integral_batch(gains, params, dt, SensorSpec(gap_noise=0.0,
                                           flux_noise=0.0), time, method, track)


def sensor_noise_rms_integral_batch(gains: Any, params: EMSParams | None = None,
                                    dt: float = 1e-3, sensors: SensorSpec | None = None,
                                    time: str = "discrete", method: str = "tustin",
                                    track: TrackSpec | None = None) -> dict[str, np.ndarray]:
    """As :func:`~baselines.analysis.lyapunov.sensor_noise_rms_batch`, with the integrator."""
    return sensor_noise_rms_of(closed_loop_integral(gains, params, dt, time, method), sensors,
                               track)


class _IntegralLoops(Loops):
    """The loops with ``PA + G_I/s`` as the outer controller."""

    def __init__(self, gains: Any, params: EMSParams | None, dt: float, time: str, method: str,
                 inner_hold: str) -> None:
        x = as_integral_array(gains)
        super().__init__(x[:, :5], params, dt, time, method, inner_hold)
        q = integral_coefficients(x, dt if self.discrete else None, method)
        self.c.update({k: q[k] for k in ("q_A", "q_B", "q_C", "q_D")})

    def parts(self, w: np.ndarray, idx: np.ndarray | slice):
        pa, pi, gb, gg, lam = super().parts(w, idx)
        qA, qB, qC, qD = (self.c[k][idx] for k in ("q_A", "q_B", "q_C", "q_D"))
        return pa + qC * qB / (lam - qA) + qD, pi, gb, gg, lam


def margins_integral_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                           time: str = "discrete", method: str = "tustin",
                           inner_hold: str = "open", n_freq: int = 600, w_min: float = 1e-2,
                           w_max: float | None = None) -> dict[str, np.ndarray]:
    """As :func:`~baselines.analysis.frequency.margins_batch` (same keys), outer
    controller ``PA + G_I/s``."""
    _, stable = poles_integral_batch(gains, params, dt, time, method)
    return margins_of(_IntegralLoops(gains, params, dt, time, method, inner_hold), stable, dt,
                      time, n_freq, w_min, w_max)


def deterministic_integral_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                                 track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
                                 method: str = "tustin", duration: float | None = None,
                                 settle_frac: float = 0.02, return_traces: bool = False
                                 ) -> dict[str, np.ndarray]:
    """As :func:`~baselines.analysis.deterministic.deterministic_batch`, with the integrator."""
    return deterministic_of(closed_loop_integral(gains, params, dt, "discrete", method), track,
                            duration, settle_frac, return_traces)


def figures_integral_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                           method: str = "tustin",
                           stochastic_track: TrackSpec = DEFAULT_STOCHASTIC_TRACK,
                           deterministic_track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
                           sensors: SensorSpec | None = None, inner_hold: str = "open",
                           deterministic: bool = True, n_freq: int = 600
                           ) -> dict[str, np.ndarray]:
    """Every discrete-time figure of :func:`~baselines.analysis.figures.figures_batch`
    (same keys, plus ``spectral_radius``) for designs ``(P, 6)``."""
    g = as_integral_array(gains)
    out: dict[str, np.ndarray] = {}
    ev, out["stable"] = poles_integral_batch(g, params, dt, "discrete", method)
    out["spectral_radius"] = np.abs(ev).max(axis=1)
    out.update(stochastic_rms_integral_batch(g, params, dt, stochastic_track, "discrete",
                                             method))
    out["u_noise_rms"] = sensor_noise_rms_integral_batch(g, params, dt, sensors, "discrete",
                                                         method)["u_rms"]
    out.update(margins_integral_batch(g, params, dt, "discrete", method, inner_hold, n_freq))
    if deterministic:
        out.update(deterministic_integral_batch(g, params, dt, deterministic_track, method))
    return out


def loop_tfs_integral(gains: IntegralGains, params: EMSParams | None = None, dt: float = 1e-3,
                      time: str = "discrete", method: str = "tustin", inner_hold: str = "open"):
    """Outer and inner loops ``(L_o, L_i)`` built with python-control (the reference).

    As :func:`~baselines.analysis.frequency.loop_tfs`, with the outer controller
    :func:`baselines.integral.integral_tf` (``PA + G_I/s``).
    """
    from baselines.gains import pi_tf
    from baselines.integral import integral_tf

    check_time(time)
    if inner_hold not in INNER_HOLDS:
        raise AnalysisError(f"inner_hold {inner_hold!r} unknown; allowed: {INNER_HOLDS}")
    plant, fixed = plant_blocks(params, dt, time)
    if time == "discrete":
        outer, pi = integral_tf(gains, dt, method), pi_tf(gains.cascade, dt, method)
    else:
        outer, pi = integral_tf(gains), pi_tf(gains.cascade)
    return loops_of_blocks(plant, fixed, outer, pi, inner_hold)
