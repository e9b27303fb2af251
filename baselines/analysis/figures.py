"""All figures together: batched for the tuner, and one design's python-control reference."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.analysis.closed_loop import closed_loop, poles_batch
from baselines.analysis.common import (
    DEFAULT_DETERMINISTIC_TRACK,
    DEFAULT_STOCHASTIC_TRACK,
    TWO_PI,
    check_time,
)
from baselines.analysis.deterministic import deterministic_batch, deterministic_continuous
from baselines.analysis.frequency import (
    gain_margins_scan,
    loop_tfs,
    margins_batch,
    margins_reference,
)
from baselines.analysis.lyapunov import noise_rms_batch, stochastic_rms_batch
from baselines.controllers import ClassicalGains, ControllerError, as_gains_array
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec

__all__ = ["figures_batch", "analyse"]


def figures_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    method: str = "tustin",
    stochastic_track: TrackSpec = DEFAULT_STOCHASTIC_TRACK,
    deterministic_track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
    sensors: SensorSpec | None = None,
    inner_hold: str = "open",
    deterministic: bool = True,
    n_freq: int = 600,
) -> dict[str, np.ndarray]:
    """All discrete-time figures for a population (what the tuner evaluates), arrays ``(P,)``."""
    g = as_gains_array(gains)
    out: dict[str, np.ndarray] = {}
    _, out["stable"] = poles_batch(g, params, dt, "discrete", method)
    out.update(stochastic_rms_batch(g, params, dt, stochastic_track, "discrete", method))
    out["u_noise_rms"] = noise_rms_batch(g, params, dt, sensors, "discrete", method)
    out.update(margins_batch(g, params, dt, "discrete", method, inner_hold, n_freq))
    if deterministic:
        out.update(deterministic_batch(g, params, dt, deterministic_track, method))
    return out


def analyse(
    gains: ClassicalGains,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    time: str = "discrete",
    method: str = "tustin",
    stochastic_track: TrackSpec = DEFAULT_STOCHASTIC_TRACK,
    deterministic_track: TrackSpec = DEFAULT_DETERMINISTIC_TRACK,
    sensors: SensorSpec | None = None,
    inner_hold: str = "open",
    settle_frac: float = 0.02,
) -> dict[str, Any]:
    """All figures of one design, computed with python-control (reference path).

    Phase margin from ``control.stability_margins`` on :func:`loop_tfs`, gain
    margins from the closed-loop pole scan :func:`gain_margins_scan`, closed-loop
    -3 dB bandwidth by root finding on python-control's frequency response of
    ``L/(1+L)`` (:func:`~baselines.analysis.frequency.margins_reference`), RMS
    from ``control.lyap``/``dlyap``,
    deterministic response from the batched simulation (discrete) or
    ``control.forced_response`` (continuous).

    Returns:
        Flat dict: ``poles``, ``stable``, ``pm`` [deg], ``gm_lower``, ``gm_upper``
        (:func:`gain_margins_scan`), ``outer_wgc``/``inner_wgc`` [rad/s], ``outer_crossover_hz``,
        ``inner_crossover_hz``, ``outer_bw3db_hz``, ``inner_bw3db_hz``,
        ``zddot_rms``, ``i_rms``, ``gap_rms``, ``u_noise_rms``, ``gap_peak``,
        ``u_peak``, ``settling_time``, ``settling_time_after_transition``.
    """
    import control

    check_time(time)
    if not isinstance(gains, ClassicalGains):
        raise ControllerError(f"analyse takes one ClassicalGains, got {type(gains).__name__}")
    p = params or EMSParams()
    s = sensors or SensorSpec()
    discrete = time == "discrete"
    cl = closed_loop(gains, p, dt, time, method)
    A = cl.A[0]
    poles = np.linalg.eigvals(A)
    stable = bool(np.abs(poles).max() < 1 if discrete else poles.real.max() < 0)
    out: dict[str, Any] = {"time": time, "poles": poles, "stable": stable}
    L_o, L_i = loop_tfs(gains, p, dt, time, method, inner_hold)
    pm, wgc, bw_o = margins_reference(L_o, time, dt)
    _, wgc_i, bw_i = margins_reference(L_i, time, dt)
    gmr = gain_margins_scan(gains, p, dt, time, method)
    out.update(pm=pm, gm_lower=gmr["gm_lower"], gm_upper=gmr["gm_upper"], outer_wgc=wgc,
               inner_wgc=wgc_i, outer_crossover_hz=wgc / TWO_PI,
               inner_crossover_hz=wgc_i / TWO_PI, outer_bw3db_hz=bw_o / TWO_PI,
               inner_bw3db_hz=bw_i / TWO_PI)
    lyap = control.dlyap if discrete else control.lyap
    q = stochastic_track.intensity * (1 / dt if discrete else 1.0)
    Bw = cl.B_w[0][:, None]
    X = lyap(A, q * Bw @ Bw.T)
    out.update(zddot_rms=float(np.sqrt(cl.c_acc @ X @ cl.c_acc)), i_rms=float(np.sqrt(X[0, 0])),
               gap_rms=float(np.sqrt(X[2, 2])))
    S = np.diag([s.gap_noise**2, s.flux_noise**2])
    Bn = cl.B_n[0]
    Xn = lyap(A, Bn @ (S if discrete else S * dt) @ Bn.T)
    out["u_noise_rms"] = float(np.sqrt(cl.C_u[0] @ Xn @ cl.C_u[0] + cl.D_n[0] @ S @ cl.D_n[0]))
    if not stable:
        for k in ("zddot_rms", "i_rms", "gap_rms", "u_noise_rms"):
            out[k] = math.inf
    if discrete:
        det = deterministic_batch(gains, p, dt, deterministic_track, method,
                                  settle_frac=settle_frac)
        out.update({k: float(v[0]) for k, v in det.items()})
    else:
        out.update(deterministic_continuous(gains, p, dt, deterministic_track, settle_frac, None))
    return out
