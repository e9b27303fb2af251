"""Frequency domain: the outer and inner loops, margins, crossovers, bandwidths.

Batched (:class:`Loops`, :func:`margins_batch`) and the python-control

__all__ = ["INNER_HOLDS", "margins_batch", "loop_tfs", "gain_margins_scan"]


reference for one design (:func:`loop_tfs`, :func:`margins_reference`,
:func:`gain_margins_scan`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines.analysis.closed_loop import poles_batch
from baselines.analysis.common import TWO_PI, AnalysisError, check_time
from baselines.analysis.plant import plant_model
from baselines.controllers import (
    ClassicalGains,
    continuous_coefficients,
    discrete_coefficients,
    pa_tf,
    pi_tf,
)
from maglev_gym.params import EMSParams

INNER_HOLDS = ("open", "closed", "gap_fixed")


class Loops:
    """Vectorised evaluation of the loop transfer functions at arbitrary points."""

    def __init__(self, gains: Any, params: EMSParams | None, dt: float, time: str, method: str,
                 inner_hold: str) -> None:
        check_time(time)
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
    _, stable = poles_batch(gains, params, dt, time, method)
    return margins_of(Loops(gains, params, dt, time, method, inner_hold), stable, dt, time,
                      n_freq, w_min, w_max)


def margins_of(loops: Loops, stable: np.ndarray, dt: float, time: str, n_freq: int = 600,
               w_min: float = 1e-2, w_max: float | None = None) -> dict[str, np.ndarray]:
    """:func:`margins_batch` of built loops (any outer controller's :class:`Loops`) and
    their closed-loop stability flags."""
    P = loops.c["a_A"].shape[0]
    if w_max is None:
        w_max = math.pi / dt * (1 - 1e-6) if time == "discrete" else 2e4
    w = np.geomspace(w_min, w_max, int(n_freq))
    discrete = time == "discrete"
    o = _margins_from_loop(loops.outer, P, w, discrete, dt)
    i = _margins_from_loop(loops.inner, P, w, discrete, dt)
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
    check_time(time)
    if inner_hold not in INNER_HOLDS:
        raise AnalysisError(f"inner_hold {inner_hold!r} unknown; allowed: {INNER_HOLDS}")
    plant, fixed = plant_blocks(params, dt, time)
    if time == "discrete":
        pa, pi = pa_tf(gains, dt, method), pi_tf(gains, dt, method)
    else:
        pa, pi = pa_tf(gains), pi_tf(gains)
    return loops_of_blocks(plant, fixed, pa, pi, inner_hold)


def plant_blocks(params: EMSParams | None, dt: float, time: str):
    """The plant ``u -> [i, b, gap]`` and the gap-fixed coil ``u -> b`` (python-control,
    ZOH at ``dt`` in discrete time)."""
    import control

    from maglev_gym.linear import linear_model

    p = params or EMSParams()
    plant = linear_model(p)
    fixed = control.ss(control.tf([p.K_i], [p.d, p.R_eff]))
    if time == "discrete":
        plant = control.c2d(plant, dt, method="zoh")
        fixed = control.c2d(fixed, dt, method="zoh")
    return plant, fixed


def loops_of_blocks(plant, fixed, outer, pi, inner_hold: str = "open"):
    """``(L_o, L_i)`` of the cascade from its blocks: any outer (gap) controller
    ``outer`` (the PA, or the PA plus a gap integral) around the PI flux loop ``pi``.

    The outer loop is built minimal: the flux loop closed around ``[b, gap]`` (static
    flux selector), then the outer controller in series (the closed loop's order).
    """
    import control

    outer, pi = control.ss(outer), control.ss(pi)
    gb = plant[1, 0]
    A, B, C, D = (np.asarray(m) for m in (plant.A, plant.B, plant.C, plant.D))
    g_bg = control.ss(A, B[:, :1], C[1:3], D[1:3, :1], plant.dt)  # u -> [b, gap]
    inner = control.feedback(g_bg * pi, np.array([[1.0, 0.0]]))
    L_o = -outer * inner[1, 0]
    if inner_hold == "gap_fixed":
        L_i = pi * fixed
    elif inner_hold == "open":
        L_i = pi * gb
    else:
        L_i = pi * gb * control.feedback(1, -pi * outer * plant[2, 0])
    return L_o, L_i


def margins_reference(L, time: str, dt: float) -> tuple[float, float, float]:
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
