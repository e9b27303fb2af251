"""Linear analysis of the cascade controller on the linear EMS model (spec sections 4 and 6).

Every figure is available for one design (:func:`analyse`, which uses
python-control where it fits) and batched over a leading design axis
(``gains`` of shape ``(P, 5)``, order :data:`baselines.controllers.GAIN_FIELDS`)
for the tuner: :func:`stochastic_rms_batch`, :func:`noise_rms_batch`,
:func:`margins_batch`, :func:`deterministic_batch`, :func:`poles_batch`,
:func:`figures_batch`. ``time="discrete"`` (default) analyses the plant
ZOH-discretised at ``dt`` with the very controller that runs
(:func:`baselines.controllers.discrete_coefficients`); ``time="continuous"``
the continuous design.

**Closed loop.** State ``X = [i, zdot, gap_dev, x_a, x_i]`` (plant, PA state,
PI integrator). Inputs: rail velocity ``zt_dot`` and sensor noise
``[n_gap, n_flux]``; the controller sees ``gap_dev + n_gap`` and
``b + n_flux`` with ``b = K_i i - K_g gap_dev``. The acceleration is
``zddot = A[1, :] x`` (no feedthrough from ``zt_dot``).

**Stochastic RMS** (rough track, white rail velocity of intensity ``q``):
continuous ``A P + P A' + q B_w B_w' = 0``; discrete (what the env does: each
sample ``N(0, q/dt)`` held over the step) ``P = A P A' + (q/dt) B_w B_w'``.

**Control noise** ``u_noise_rms``: RMS of ``u - u_o`` from white gap and flux
sensor noise of per-sample std ``sigma`` (:class:`maglev_gym.sensors.SensorSpec`)
alone. Discrete: ``P = A P A' + B_n S B_n'``, ``var u = C_u P C_u' + D_n S D_n'``
(``S = diag(sigma^2)``). The controller has direct feedthrough, so in continuous
time white noise would give infinite variance: the continuous figure uses
intensity ``S dt`` for the state part and the band-limited (per-sample)
``D_n S D_n'`` for the direct part.

**Loops.**
* Outer (gap) loop: broken at the gap measurement, inner flux loop closed:
  ``L_o = -PA * G_gap/u * C_PI / (1 + C_PI G_b/u)``. Phase margin and gain
  crossover as ``control.stability_margins`` (minimum ``|PM|`` over gain
  crossovers).
* Gain margins, by what they mean: with the loop gain scaled by ``k``
  (``1 + k L_o = 0``), ``gm_upper`` is the smallest ``k > 1`` and ``gm_lower``
  the largest ``k < 1`` at which a closed-loop pole crosses the stability
  boundary (imaginary axis / unit circle); ``inf`` / ``0`` where there is
  none, ``nan`` for a design that is unstable at ``k = 1``. The outer loop is
  conditionally stable (open-loop unstable plant), so it has both; there is
  no single "the" gain margin, and none is reported. :func:`margins_batch`
  finds them at the phase crossovers (``L_o`` real and negative, ``k = 1/|L_o|``);
  :func:`gain_margins_scan` (the reference) by scanning the closed-loop poles
  over ``k``.
* Inner (flux) loop: broken at the flux measurement. ``inner_hold="open"``
  (default): outer loop open (``b_ref`` held at ``B_o``, carriage free),
  ``L_i = C_PI G_b/u``; ``"closed"``: outer loop closed,
  ``L_i = C_PI G_b/u / (1 - C_PI PA G_gap/u)``; ``"gap_fixed"``: carriage held
  at the nominal gap, ``L_i = C_PI K_i/(d s + R)``.
* Bandwidths: gain crossover frequency of the loop (``"crossover"``; the
  crossover of minimum ``|PM|`` when there are several) and the closed-loop
  -3 dB bandwidth of ``T = L/(1+L)``, defined as the **highest** frequency at
  which ``|T|`` crosses ``1/sqrt(2)`` from above (Skogestad's ``w_BT``; the
  free-carriage ``G_b/u`` has a double zero at ``s = 0`` so ``T`` has no unit
  DC gain to measure 3 dB from), in rad/s and Hz.

**Deterministic response** (gradient S-curve, discrete at ``dt``): rail
velocity held per step at its exact mean over the step (Simpson), as the env
does. Figures: peak ``|gap_dev|`` [m], peak ``|u - u_o|`` [V], settling time
[s]: the time, **measured from the start of the gradient transition**, after
which ``|gap_dev|`` stays within ``settle_frac`` (default 2 %) of its peak;
``settling_time_after_transition`` measures the same from the end of the
transition (when the rail acceleration is back to zero).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

from baselines.controllers import (
    ClassicalGains,
    ControllerError,
    as_gains_array,
    continuous_coefficients,
    discrete_coefficients,
    pa_tf,
    pi_tf,
)
from baselines.zoh import zoh
from maglev_gym.evaluation.metrics import settling_instants
from maglev_gym.linear import published_matrices
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec, gradient_profile, step_mean_velocities, transition_end

__all__ = [
    "AnalysisError",
    "TIMES",
    "PlantModel",
    "ClosedLoop",
    "plant_model",
    "closed_loop",
    "closed_loop_ss",
    "loop_tfs",
    "poles_batch",
    "lyap_batch",
    "stochastic_rms_batch",
    "noise_rms_batch",
    "sensor_noise_rms_batch",
    "margins_batch",
    "gain_margins_scan",
    "deterministic_batch",
    "transition_end",
    "figures_batch",
    "analyse",
    "Requirements",
    "check_requirements",
    "DEFAULT_STOCHASTIC_TRACK",
    "DEFAULT_DETERMINISTIC_TRACK",
]

TIMES = ("discrete", "continuous")
DEFAULT_STOCHASTIC_TRACK = TrackSpec(mode="stochastic")
DEFAULT_DETERMINISTIC_TRACK = TrackSpec(mode="deterministic")
TWO_PI = 2.0 * math.pi


class AnalysisError(ValueError):
    """Bad argument to an analysis function."""


def _check_time(time: str) -> None:
    if time not in TIMES:
        raise AnalysisError(f"time {time!r} unknown; allowed: {TIMES}")


# ---------------------------------------------------------------------- plant model
@dataclass(frozen=True)
class PlantModel:
    """Continuous plant and its ZOH discretisation at ``dt``.

    Attributes:
        A, B_u, B_zt, C: Continuous matrices (spec section 4); ``B_*`` shape (3,).
        Ad, Bud, Bztd: ZOH-discretised at ``dt``.
        c_acc: Row giving ``zddot = c_acc @ x``, shape (3,).
        dt: Sampling period [s].
        poly: ``{"continuous"|"discrete": (num_b, num_gap, den)}`` polynomial
            coefficients (highest power first) of ``b/u`` and ``gap/u``.
    """

    A: np.ndarray
    B_u: np.ndarray
    B_zt: np.ndarray
    C: np.ndarray
    Ad: np.ndarray
    Bud: np.ndarray
    Bztd: np.ndarray
    c_acc: np.ndarray
    dt: float
    poly: dict


def _ss2tf_siso(A: np.ndarray, B: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import scipy.signal

    num, den = scipy.signal.ss2tf(A, B.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    return np.asarray(num[0]), np.asarray(den)


@functools.lru_cache(maxsize=32)
def plant_model(params: EMSParams | None = None, dt: float = 1e-3) -> PlantModel:
    """Plant matrices, ZOH discretisation and transfer-function polynomials (cached)."""
    p = params or EMSParams()
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise AnalysisError(f"dt = {dt!r} s must be finite and > 0")
    m = published_matrices(p)
    A, B_u, B_zt, C = m.A, m.B_u[:, 0], m.B_zt[:, 0], m.C
    Ad, Bd = zoh(A, np.column_stack([B_u, B_zt]), dt)
    Bud, Bztd = Bd[:, 0], Bd[:, 1]
    poly = {}
    for name, (AA, BB) in {"continuous": (A, B_u), "discrete": (Ad, Bud)}.items():
        nb, den = _ss2tf_siso(AA, BB, C[1])
        ng, _ = _ss2tf_siso(AA, BB, C[2])
        poly[name] = (nb, ng, den)
    # flux per volt with the carriage held at the nominal gap: K_i / (d s + R)
    a = math.exp(-p.R_eff * dt / p.d)
    poly["continuous_gap_fixed"] = (np.array([p.K_i]), np.array([p.d, p.R_eff]))
    poly["discrete_gap_fixed"] = (np.array([p.K_i / p.R_eff * (1.0 - a)]), np.array([1.0, -a]))
    return PlantModel(A, B_u, B_zt, C, Ad, Bud, Bztd, A[1].copy(), float(dt), poly)


# ---------------------------------------------------------------------- closed loop
@dataclass(frozen=True)
class ClosedLoop:
    """Batched closed loop ``X' = A X + B_w zt_dot + B_n n``, ``u - u_o = C_u X + D_n n``.

    Attributes:
        A: (P, 5, 5). B_w: (P, 5). B_n: (P, 5, 2) for noise ``[n_gap, n_flux]``.
        C_u: (P, 5). D_n: (P, 2). c_acc: (5,), ``zddot = c_acc @ X``.
        time: ``"discrete"`` or ``"continuous"``. dt: sampling period [s].
    """

    A: np.ndarray
    B_w: np.ndarray
    B_n: np.ndarray
    C_u: np.ndarray
    D_n: np.ndarray
    c_acc: np.ndarray
    time: str
    dt: float


def closed_loop(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    time: str = "discrete",
    method: str = "tustin",
) -> ClosedLoop:
    """Batched closed-loop matrices (see :class:`ClosedLoop` and the module docstring)."""
    _check_time(time)
    p = params or EMSParams()
    pm = plant_model(p, float(dt))
    if time == "discrete":
        c = discrete_coefficients(gains, dt, method)
        Ap, Bu, Bw = pm.Ad, pm.Bud, pm.Bztd
    else:
        c = continuous_coefficients(gains)
        Ap, Bu, Bw = pm.A, pm.B_u, pm.B_zt
    P = c["a_A"].shape[0]
    # flux error e = Ee @ X + Fe @ n
    Ee = np.zeros((P, 5))
    Ee[:, 0] = -p.K_i
    Ee[:, 2] = c["a_D"] + p.K_g
    Ee[:, 3] = c["a_C"]
    Fe = np.stack([c["a_D"], -np.ones(P)], axis=1)
    C_u = c["p_D"][:, None] * Ee
    C_u[:, 4] += c["p_C"]
    D_n = c["p_D"][:, None] * Fe
    A = np.zeros((P, 5, 5))
    A[:, :3, :3] = Ap
    A[:, :3, :] += Bu[None, :, None] * C_u[:, None, :]
    A[:, 3, 2] = c["a_B"]
    A[:, 3, 3] = c["a_A"]
    A[:, 4, :] = c["p_B"][:, None] * Ee
    A[:, 4, 4] += c["p_A"]
    B_w = np.zeros((P, 5))
    B_w[:, :3] = Bw
    B_n = np.zeros((P, 5, 2))
    B_n[:, :3, :] = Bu[None, :, None] * D_n[:, None, :]
    B_n[:, 3, 0] = c["a_B"]
    B_n[:, 4, :] = c["p_B"][:, None] * Fe
    c_acc = np.zeros(5)
    c_acc[:3] = pm.c_acc
    return ClosedLoop(A, B_w, B_n, C_u, D_n, c_acc, time, float(dt))


def closed_loop_ss(gains: ClassicalGains, params: EMSParams | None = None, dt: float = 1e-3,
                   time: str = "discrete", method: str = "tustin"):
    """One design's closed loop as a ``control.StateSpace``.

    Inputs ``[zt_dot, n_gap, n_flux]``; outputs ``[i, zddot, gap_dev, u - u_o]``.
    """
    import control

    cl = closed_loop(gains, params, dt, time, method)
    A = cl.A[0]
    B = np.column_stack([cl.B_w[0], cl.B_n[0]])
    C = np.zeros((4, 5))
    C[0, 0] = 1.0
    C[1] = cl.c_acc
    C[2, 2] = 1.0
    C[3] = cl.C_u[0]
    D = np.zeros((4, 3))
    D[3, 1:] = cl.D_n[0]
    return control.ss(A, B, C, D, dt if time == "discrete" else 0,
                      inputs=["zt_dot", "n_gap", "n_flux"], outputs=["i", "zddot", "gap", "u"])


def poles_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                time: str = "discrete", method: str = "tustin") -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop poles ``(P, 5)`` and stability flags ``(P,)``.

    Continuous: all real parts < 0; discrete: all ``|z| < 1``.
    """
    cl = closed_loop(gains, params, dt, time, method)
    ev = np.linalg.eigvals(cl.A)
    stable = np.abs(ev).max(axis=1) < 1.0 if time == "discrete" else ev.real.max(axis=1) < 0.0
    return ev, stable


# ------------------------------------------------------------------------ Lyapunov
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


def _stable(cl: ClosedLoop) -> np.ndarray:
    ev = np.linalg.eigvals(cl.A)
    return np.abs(ev).max(axis=1) < 1.0 if cl.time == "discrete" else ev.real.max(axis=1) < 0.0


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
    ok = _stable(cl)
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
    s = sensors or SensorSpec()
    cl = closed_loop(gains, params, dt, time, method)
    S = np.diag([s.gap_noise**2, s.flux_noise**2])
    discrete = time == "discrete"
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
    ok = _stable(cl)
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


# ------------------------------------------------------------------ frequency domain
INNER_HOLDS = ("open", "closed", "gap_fixed")


class _Loops:
    """Vectorised evaluation of the loop transfer functions at arbitrary points."""

    def __init__(self, gains: Any, params: EMSParams | None, dt: float, time: str, method: str,
                 inner_hold: str) -> None:
        _check_time(time)
        if inner_hold not in INNER_HOLDS:
            raise AnalysisError(f"inner_hold {inner_hold!r} unknown; allowed: {INNER_HOLDS}")
        pm = plant_model(params or EMSParams(), float(dt))
        self.discrete = time == "discrete"
        self.dt = float(dt)
        self.c = (discrete_coefficients(gains, dt, method) if self.discrete
                  else continuous_coefficients(gains))
        self.nb, self.ng, self.den = pm.poly[time]
        self.nbf, self.denf = pm.poly[time + "_gap_fixed"]
        self.inner_hold = inner_hold

    def lam(self, w: np.ndarray) -> np.ndarray:
        return np.exp(1j * w * self.dt) if self.discrete else 1j * w

    def parts(self, w: np.ndarray, idx: np.ndarray | slice):
        """``PA, C, G_b, G_gap, lam`` at ``w``; ``idx`` selects designs (broadcast with w)."""
        lam = self.lam(w)
        c = {k: v[idx] for k, v in self.c.items()}
        pa = c["a_C"] * c["a_B"] / (lam - c["a_A"]) + c["a_D"]
        pi = c["p_C"] * c["p_B"] / (lam - c["p_A"]) + c["p_D"]
        d = np.polyval(self.den, lam)
        gb = np.polyval(self.nb, lam) / d
        gg = np.polyval(self.ng, lam) / d
        return pa, pi, gb, gg, lam

    def outer(self, w, idx):
        pa, pi, gb, gg, _ = self.parts(w, idx)
        return -pa * gg * pi / (1.0 + pi * gb)

    def inner(self, w, idx):
        pa, pi, gb, gg, lam = self.parts(w, idx)
        if self.inner_hold == "gap_fixed":
            return pi * np.polyval(self.nbf, lam) / np.polyval(self.denf, lam)
        li = pi * gb
        return li if self.inner_hold == "open" else li / (1.0 - pi * pa * gg)


def _bisect(f, lo: np.ndarray, hi: np.ndarray, idx: np.ndarray, iters: int = 36) -> np.ndarray:
    """Vectorised bisection in log-frequency for a sign change of ``f(w, idx)``."""
    a, b = np.log(lo), np.log(hi)
    fa = f(np.exp(a), idx)
    for _ in range(iters):
        m = 0.5 * (a + b)
        fm = f(np.exp(m), idx)
        left = np.sign(fm) == np.sign(fa)
        a = np.where(left, m, a)
        fa = np.where(left, fm, fa)
        b = np.where(left, b, m)
    return np.exp(0.5 * (a + b))


def _crossings(vals: np.ndarray, w: np.ndarray):
    """Design index and bracketing frequencies of every sign change along axis 1."""
    s = np.sign(vals)
    p, j = np.nonzero((s[:, :-1] * s[:, 1:]) < 0)
    return p, w[j], w[j + 1]


def _margins_from_loop(loop, P: int, w: np.ndarray, discrete: bool = False,
                       dt: float = 1.0) -> dict[str, np.ndarray]:
    idx_all = np.arange(P)[:, None]
    L = loop(w[None, :], idx_all)
    # gain crossovers -> phase margin (min |PM|)
    p, lo, hi = _crossings(np.log(np.abs(L)), w)
    wc = _bisect(lambda ww, ii: np.log(np.abs(loop(ww, ii))), lo, hi, p)
    pm_all = np.remainder(np.angle(loop(wc, p), deg=True), 360.0) - 180.0
    pm = np.full(P, np.inf)
    wgc = np.full(P, np.nan)
    wgc_max = np.full(P, np.nan)
    for pp, val, ww in zip(p, pm_all, wc, strict=True):
        if abs(val) < abs(pm[pp]):
            pm[pp], wgc[pp] = val, ww
        if not ww <= wgc_max[pp]:
            wgc_max[pp] = ww
    # phase crossovers (Im L = 0 with Re L < 0): a closed-loop pole is on the
    # stability boundary at loop-gain factor k = 1/|L|. Nearest on each side of 1.
    p2, lo2, hi2 = _crossings(L.imag, w)
    w180 = _bisect(lambda ww, ii: loop(ww, ii).imag, lo2, hi2, p2)
    if discrete:  # z = -1 (Nyquist): L is real there, a crossing if negative
        wn = np.full(P, math.pi / dt)
        ln = loop(wn, np.arange(P))
        neg = ln.real < 0
        p2 = np.concatenate([p2, np.nonzero(neg)[0]])
        w180 = np.concatenate([w180, wn[neg]])
    r = loop(w180, p2)
    keep = r.real <= 0
    with np.errstate(divide="ignore"):
        gms = 1.0 / np.abs(r[keep])
    gm_up = np.full(P, np.inf)
    gm_low = np.zeros(P)
    wpc_up = np.full(P, np.nan)
    wpc_low = np.full(P, np.nan)
    for pp, g, ww in zip(p2[keep], gms, w180[keep], strict=True):
        if g >= 1 and g < gm_up[pp]:
            gm_up[pp], wpc_up[pp] = g, ww
        if g < 1 and g > gm_low[pp]:
            gm_low[pp], wpc_low[pp] = g, ww
    # closed-loop -3 dB bandwidth of L/(1+L): highest frequency where |T| crosses
    # 1/sqrt(2) from above
    def tdb(ww, ii):
        lv = loop(ww, ii)
        return np.log(np.abs(lv / (1.0 + lv))) + 0.5 * math.log(2.0)

    T = tdb(w[None, :], idx_all)
    down = (T[:, :-1] > 0) & (T[:, 1:] <= 0)
    has = down.any(axis=1)
    bw = np.full(P, np.nan)
    if has.any():
        pb = np.nonzero(has)[0]
        j = down.shape[1] - 1 - down[pb, ::-1].argmax(axis=1)
        bw[pb] = _bisect(tdb, w[j], w[j + 1], pb)
    return {"pm": pm, "gm_upper": gm_up, "gm_lower": gm_low, "wgc": wgc,
            "wgc_max": wgc_max, "wpc_upper": wpc_up, "wpc_lower": wpc_low, "bw3db": bw}


def margins_batch(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    time: str = "discrete",
    method: str = "tustin",
    inner_hold: str = "open",
    n_freq: int = 600,
    w_min: float = 1e-2,
    w_max: float | None = None,
) -> dict[str, np.ndarray]:
    """Loop margins, crossovers and bandwidths (batched), from a log grid refined by bisection.

    Args:
        n_freq: Grid points in ``[w_min, w_max]`` rad/s (``w_max`` default:
            just below Nyquist ``pi/dt`` in discrete time, ``2e4`` rad/s in
            continuous time). Crossings closer together than the grid spacing
            may be missed.

    Returns:
        Arrays ``(P,)``: ``pm`` [deg]; ``gm_upper`` (smallest loop-gain factor
        ``k > 1`` at which a closed-loop pole crosses the stability boundary,
        ``inf`` if none) and ``gm_lower`` (largest such ``k < 1``, ``0`` if none;
        the outer loop is conditionally stable), both ``nan`` for a design
        unstable at ``k = 1``, with ``gm_upper_db``/``gm_lower_db`` and their
        phase-crossover frequencies ``outer_wpc_upper``/``outer_wpc_lower``;
        ``outer_wgc``, ``outer_bw3db``, ``inner_wgc``, ``inner_wgc_max`` (highest inner
        crossover), ``inner_bw3db`` [rad/s] and
        the same in Hz as ``*_hz``: ``outer_crossover_hz``, ``outer_bw3db_hz``,
        ``inner_crossover_hz``, ``inner_bw3db_hz``. ``nan`` where there is no
        such frequency, ``pm`` ``inf`` where there is no gain crossover.
    """
    loops = _Loops(gains, params, dt, time, method, inner_hold)
    P = loops.c["a_A"].shape[0]
    if w_max is None:
        w_max = math.pi / dt * (1 - 1e-6) if time == "discrete" else 2e4
    w = np.geomspace(w_min, w_max, int(n_freq))
    discrete = time == "discrete"
    o = _margins_from_loop(loops.outer, P, w, discrete, dt)
    i = _margins_from_loop(loops.inner, P, w, discrete, dt)
    _, stable = poles_batch(gains, params, dt, time, method)
    for k in ("gm_upper", "gm_lower", "wpc_upper", "wpc_lower"):
        o[k] = np.where(stable, o[k], np.nan)
    with np.errstate(divide="ignore"):
        gdb = {k: 20 * np.log10(o[k]) for k in ("gm_upper", "gm_lower")}
    out = {
        "pm": o["pm"],
        "gm_upper": o["gm_upper"], "gm_lower": o["gm_lower"],
        "gm_upper_db": gdb["gm_upper"], "gm_lower_db": gdb["gm_lower"],
        "outer_wpc_upper": o["wpc_upper"], "outer_wpc_lower": o["wpc_lower"],
        "outer_wgc": o["wgc"], "outer_bw3db": o["bw3db"],
        "inner_wgc": i["wgc"], "inner_wgc_max": i["wgc_max"], "inner_bw3db": i["bw3db"],
    }
    out["outer_crossover_hz"] = out["outer_wgc"] / TWO_PI
    out["outer_bw3db_hz"] = out["outer_bw3db"] / TWO_PI
    out["inner_crossover_hz"] = out["inner_wgc"] / TWO_PI
    out["inner_bw3db_hz"] = out["inner_bw3db"] / TWO_PI
    return out


def loop_tfs(gains: ClassicalGains, params: EMSParams | None = None, dt: float = 1e-3,
             time: str = "discrete", method: str = "tustin", inner_hold: str = "open"):
    """Outer and inner loop transfer functions ``(L_o, L_i)`` built with python-control.

    Independent of the batched code: plant from :func:`maglev_gym.linear.linear_model`
    (``control.c2d`` ZOH in discrete time), controllers from
    :func:`baselines.controllers.pa_tf`/:func:`pi_tf`, combined with
    python-control's state-space algebra (well conditioned; the discrete
    polynomial form of ``L_o`` has poles clustered at ``z = 1`` and is not).
    """
    import control

    from maglev_gym.linear import linear_model

    _check_time(time)
    if inner_hold not in INNER_HOLDS:
        raise AnalysisError(f"inner_hold {inner_hold!r} unknown; allowed: {INNER_HOLDS}")
    p = params or EMSParams()
    plant = linear_model(p)
    fixed = control.ss(control.tf([p.K_i], [p.d, p.R_eff]))
    if time == "discrete":
        plant = control.c2d(plant, dt, method="zoh")
        fixed = control.c2d(fixed, dt, method="zoh")
        pa, pi = pa_tf(gains, dt, method), pi_tf(gains, dt, method)
    else:
        pa, pi = pa_tf(gains), pi_tf(gains)
    pa, pi = control.ss(pa), control.ss(pi)
    gb = plant[1, 0]
    # outer loop, minimal: the flux loop closed around [b, gap] (static flux
    # selector), then the PA in series; 5 states, the closed loop's order
    A, B, C, D = (np.asarray(m) for m in (plant.A, plant.B, plant.C, plant.D))
    g_bg = control.ss(A, B[:, :1], C[1:3], D[1:3, :1], plant.dt)  # u -> [b, gap]
    inner = control.feedback(g_bg * pi, np.array([[1.0, 0.0]]))
    L_o = -pa * inner[1, 0]
    if inner_hold == "gap_fixed":
        L_i = pi * fixed
    elif inner_hold == "open":
        L_i = pi * gb
    else:
        L_i = pi * gb * control.feedback(1, -pi * pa * plant[2, 0])
    return L_o, L_i


def _margins_reference(L, time: str, dt: float) -> tuple[float, float, float]:
    """``(pm, wgc, bw3db)`` of a loop with python-control.

    Continuous: ``control.stability_margins`` (polynomial method). Discrete: on
    an FRD over a dense grid up to Nyquist (the polynomial method is
    ill-conditioned here). ``bw3db``: highest frequency where ``|L/(1+L)|``
    crosses ``1/sqrt(2)`` from above (brentq on python-control's response).
    """
    import warnings

    import control
    import scipy.optimize

    w = np.geomspace(1e-2, (math.pi / dt * (1 - 1e-6)) if time == "discrete" else 2e4, 3000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sysm = control.frd(L, w) if time == "discrete" else control.ss2tf(L)
        _, pm, _, _, wgc, _ = control.stability_margins(sysm)
    T = control.feedback(L, 1)

    def f(x):
        r = control.frequency_response(T, np.atleast_1d(x)).magnitude
        return float(np.log(np.ravel(r)[0]) + 0.5 * math.log(2.0))

    mag = np.ravel(control.frequency_response(T, w).magnitude)
    v = np.log(mag) + 0.5 * math.log(2.0)
    down = np.nonzero((v[:-1] > 0) & (v[1:] <= 0))[0]
    bw = (scipy.optimize.brentq(f, w[down[-1]], w[down[-1] + 1], xtol=1e-12) if down.size
          else math.nan)
    return float(pm), float(wgc), float(bw)


def gain_margins_scan(
    gains: ClassicalGains,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    time: str = "discrete",
    method: str = "tustin",
    k_min: float = 1e-4,
    k_max: float = 1e4,
    n_k: int = 2001,
) -> dict[str, Any]:
    """Gain margins by their definition: a closed-loop pole scan over the loop-gain factor.

    The outer loop ``L_o`` (:func:`loop_tfs`, a minimal realisation ``(A, B, C, D)``)
    is closed with gain ``k``: ``A_cl(k) = A - k B C / (1 + k D)``. Stability
    (all ``Re s < 0``, or all ``|z| < 1``) is evaluated on a log grid of ``k`` in
    ``[k_min, k_max]`` and each change is refined by bisection in ``log k``. No
    frequency response and no library's choice among crossings is involved.

    Returns:
        ``crossings`` (sorted loop-gain factors where stability changes),
        ``gm_lower`` (largest crossing below 1, ``0`` if none), ``gm_upper``
        (smallest above 1, ``inf`` if none), ``stable`` at ``k = 1``; both
        margins ``nan`` if the loop is unstable at ``k = 1``.
    """
    L_o, _ = loop_tfs(gains, params, dt, time, method)
    A, B, C, D = (np.asarray(x, dtype=float) for x in (L_o.A, L_o.B, L_o.C, L_o.D))
    BC, d = B @ C, float(D[0, 0])
    discrete = time == "discrete"

    def unstable(k: np.ndarray) -> np.ndarray:
        ev = np.linalg.eigvals(A[None] - (k / (1.0 + k * d))[:, None, None] * BC[None])
        return (np.abs(ev).max(axis=1) >= 1.0) if discrete else (ev.real.max(axis=1) >= 0.0)

    ks = np.geomspace(k_min, k_max, int(n_k))
    u = unstable(ks)
    crossings = []
    for j in np.nonzero(u[:-1] != u[1:])[0]:
        a, b = math.log(ks[j]), math.log(ks[j + 1])
        for _ in range(60):
            m = 0.5 * (a + b)
            if unstable(np.array([math.exp(m)]))[0] == u[j]:
                a = m
            else:
                b = m
        crossings.append(math.exp(0.5 * (a + b)))
    stable = not bool(unstable(np.array([1.0]))[0])
    below = [k for k in crossings if k < 1.0]
    above = [k for k in crossings if k > 1.0]
    return {
        "crossings": crossings,
        "stable": stable,
        "gm_lower": (max(below) if below else 0.0) if stable else math.nan,
        "gm_upper": (min(above) if above else math.inf) if stable else math.nan,
    }


# ------------------------------------------------------------------- deterministic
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
    if not 0 < settle_frac < 1:
        raise AnalysisError(f"settle_frac = {settle_frac!r} must be in (0, 1)")
    cl = closed_loop(gains, params, dt, "discrete", method)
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
    ok = _stable(cl)
    gap[~ok] = np.inf
    u[~ok] = np.inf
    out = _response_figures(t, gap, u, track, settle_frac)
    if return_traces:
        out.update(t=t, gap=gap, u=u)
    return out


def _deterministic_continuous(gains: ClassicalGains, params: EMSParams | None, dt: float,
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


# ------------------------------------------------------------------------ combined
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
    bandwidth from ``control.bandwidth``, RMS from ``control.lyap``/``dlyap``,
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

    _check_time(time)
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
    pm, wgc, bw_o = _margins_reference(L_o, time, dt)
    _, wgc_i, bw_i = _margins_reference(L_i, time, dt)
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
        out.update(_deterministic_continuous(gains, p, dt, deterministic_track, settle_frac, None))
    return out


# -------------------------------------------------------------------- requirements
@dataclass(frozen=True)
class Requirements:
    """Spec section 6 limits (source Table I), configurable.

    Attributes:
        zddot_rms_max: RMS vertical acceleration [m/s^2] (stochastic).
        gap_rms_max: RMS air-gap variation [m] (stochastic).
        gap_peak_max: Peak air-gap deviation [m] (deterministic).
        u_peak_max: Peak control effort ``|u - u_o|`` [V] (deterministic).
        settling_max: Settling time [s] (deterministic).
        pm_min, pm_max: Outer loop phase margin bounds [deg].
        inner_bw_min, inner_bw_max: Inner (flux) loop bandwidth bounds.
        outer_bw_max: Outer (gap) loop bandwidth bound.
        bandwidth_unit: ``"Hz"`` or ``"rad/s"`` (unit of the bandwidth bounds).
        bandwidth_measure: ``"crossover"`` (loop gain crossover) or ``"-3dB"``
            (closed-loop -3 dB bandwidth).
    """

    zddot_rms_max: float = 0.5
    gap_rms_max: float = 5e-3
    gap_peak_max: float = 7.5e-3
    u_peak_max: float = 300.0
    settling_max: float = 3.0
    pm_min: float = 35.0
    pm_max: float = 45.0
    inner_bw_min: float = 50.0
    inner_bw_max: float = 100.0
    outer_bw_max: float = 10.0
    bandwidth_unit: str = "Hz"
    bandwidth_measure: str = "crossover"

    def __post_init__(self) -> None:
        if self.bandwidth_unit not in ("Hz", "rad/s"):
            raise AnalysisError(
                f"bandwidth_unit {self.bandwidth_unit!r} unknown; allowed: ('Hz', 'rad/s')")
        if self.bandwidth_measure not in ("crossover", "-3dB"):
            raise AnalysisError(f"bandwidth_measure {self.bandwidth_measure!r} unknown; "
                                "allowed: ('crossover', '-3dB')")

    def to_dict(self) -> dict[str, Any]:
        """Plain dict."""
        return asdict(self)


def check_requirements(figures: dict[str, Any], requirements: Requirements | None = None
                       ) -> dict[str, tuple[Any, Any, Any]]:
    """Compare figures (from :func:`analyse` or :func:`figures_batch`) to the limits.

    Returns:
        ``{name: (value, limit, met)}``; ``limit`` is a float (upper bound) or a
        ``(low, high)`` tuple. Works elementwise on batched arrays.
    """
    r = requirements or Requirements()
    scale = 1.0 if r.bandwidth_unit == "Hz" else TWO_PI
    key = "crossover_hz" if r.bandwidth_measure == "crossover" else "bw3db_hz"
    inner = np.asarray(figures[f"inner_{key}"]) * scale
    outer = np.asarray(figures[f"outer_{key}"]) * scale
    res: dict[str, tuple[Any, Any, Any]] = {}

    def upper(name: str, value: Any, lim: float) -> None:
        value = np.asarray(value, dtype=float)
        met = value < lim
        res[name] = (_unwrap(value), lim, _unwrap(met))

    def band(name: str, value: Any, lo: float, hi: float) -> None:
        value = np.asarray(value, dtype=float)
        met = (value > lo) & (value < hi)
        res[name] = (_unwrap(value), (lo, hi), _unwrap(met))

    upper("zddot_rms", figures["zddot_rms"], r.zddot_rms_max)
    upper("gap_rms", figures["gap_rms"], r.gap_rms_max)
    upper("gap_peak", figures["gap_peak"], r.gap_peak_max)
    upper("u_peak", figures["u_peak"], r.u_peak_max)
    upper("settling_time", figures["settling_time"], r.settling_max)
    band("phase_margin", figures["pm"], r.pm_min, r.pm_max)
    band("inner_bandwidth", inner, r.inner_bw_min, r.inner_bw_max)
    upper("outer_bandwidth", outer, r.outer_bw_max)
    return res


def _unwrap(x: np.ndarray) -> Any:
    return x.item() if x.ndim == 0 else x
