"""The FDI's compiled step and its named layouts (:mod:`baselines.fdi`).

:func:`fdi_step` runs, per env and control step, the Kalman filter
(:func:`baselines.kalman.kalman_step`, skipping a non-finite reading's
correction), the three gap signals, the smoothed residuals, the persistence
counters, the latched isolation and the vote (package docstring). Its per-env
state row has the columns :data:`STATE_FIELDS` and its coefficient vector the
entries :data:`COEF_FIELDS` (:func:`coefficient_vector` builds it by name); the
kernel reads both through named column constants only.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from baselines.kalman import kalman_step
from maglev_gym.params import EMSParams

__all__ = [
    "SENSORS",
    "STATE_FIELDS",
    "STATE_INDEX",
    "COEF_FIELDS",
    "COEF_INDEX",
    "coefficient_vector",
    "initial_row",
    "isolate_row",
    "fdi_step",
]

SENSORS: tuple[str, ...] = ("gap", "flux", "current")
"""Sensor indices of ``isolated`` (observation order)."""

STATE_FIELDS: tuple[str, ...] = (
    "x_i", "x_zdot", "x_gap",            # 0-2 Kalman posterior (deviations)
    "gap_measured", "gap_estimated", "gap_calculated", "gap_used", "flux_used",  # 3-7
    "s_me", "s_mc", "s_ec", "s_u",       # 8-11 smoothed residuals
    "I_prev", "B_prev",                  # 12-13 previous current/flux readings
    "c_me", "c_mc", "c_ec", "c_u",       # 14-17 run lengths above threshold
    "alarm", "isolated", "alarm_step", "step",  # 18-21
    "s_ub", "s_ui", "bv_prev", "iv_prev",  # 22-25 flux-free / current-free circuit residuals
    # and the low-passed virtual flux / current of the previous step
    "isolated_mask", "failsafe", "c_ub", "c_ui",  # 26-29 isolated set (bits 1 gap, 2 flux,
    # 4 current), redundancy exhausted (1.0), run lengths of |s_ub|, |s_ui| above h_u
    "R_hat", "R_num", "R_den",           # 30-32 online coil-resistance estimate [ohm]
    # = R_num / R_den, the means of u - L dI/dt - N A dB/dt [V] and of the current [A]
    "I_eq", "B_eq", "I_f", "B_f", "u_f",  # 33-37 operating point (start-up window means
    # of current [A] and flux [T]; the Kalman filter's linearisation point) and the
    # low-passed current, flux and voltage of the circuit residuals
    "q_ub", "q_ui",                      # 38-39 run lengths of |s_ub|, |s_ui| below h_u / 2
)
"""Columns of :class:`~baselines.fdi.FaultTolerantGap`'s per-env state."""

STATE_INDEX: dict[str, int] = {n: i for i, n in enumerate(STATE_FIELDS)}
"""Column of each :data:`STATE_FIELDS` entry."""

COEF_FIELDS: tuple[str, ...] = (
    "G_o", "B_o", "I_o", "k_mag", "b_min", "gap_clip",   # operating point, magnet law, guards
    "R", "L", "NA", "dt", "u_o",                          # coil circuit, control period
    "a_gap", "a_u",                                       # smoothing factors 1 - exp(-dt/T)
    "h_me", "h_mc", "h_ec", "h_u",                        # thresholds
    "persistence", "persistence_u",                       # run lengths that confirm a test
    "isolate_flux_current", "suspect_exclusion",          # switches (1.0 on, 0.0 off)
    "gap_lo", "gap_hi", "flux_lo", "flux_hi", "current_lo", "current_hi",  # sensor ranges
    "R_learn_steps", "a_R",              # resistance estimate: start-up window, tracking gain
    "external_isolation",                # 1.0: rules 1-4 and the r_ec alarm off; the isolated
    # set comes from outside (FaultTolerantGap.isolate), rule 0 and the vote stay
)
"""Entries of :func:`fdi_step`'s coefficient vector (``k_mag = G_o B_o / I_o``, ``NA = N A``)."""

COEF_INDEX: dict[str, int] = {n: i for i, n in enumerate(COEF_FIELDS)}
"""Position of each :data:`COEF_FIELDS` entry."""

# state columns
_ST_X = STATE_INDEX["x_i"]  # first of the three Kalman columns [i, zdot, gap_dev]
_ST_X_GAP = STATE_INDEX["x_gap"]
_ST_GM = STATE_INDEX["gap_measured"]
_ST_GE = STATE_INDEX["gap_estimated"]
_ST_GC = STATE_INDEX["gap_calculated"]
_ST_GUSED = STATE_INDEX["gap_used"]
_ST_FUSED = STATE_INDEX["flux_used"]
_ST_S_ME = STATE_INDEX["s_me"]
_ST_S_MC = STATE_INDEX["s_mc"]
_ST_S_EC = STATE_INDEX["s_ec"]
_ST_S_U = STATE_INDEX["s_u"]
_ST_I_PREV = STATE_INDEX["I_prev"]
_ST_B_PREV = STATE_INDEX["B_prev"]
_ST_C_ME = STATE_INDEX["c_me"]
_ST_C_MC = STATE_INDEX["c_mc"]
_ST_C_EC = STATE_INDEX["c_ec"]
_ST_C_U = STATE_INDEX["c_u"]
_ST_ALARM = STATE_INDEX["alarm"]
_ST_ISOLATED = STATE_INDEX["isolated"]
_ST_ALARM_STEP = STATE_INDEX["alarm_step"]
_ST_STEP = STATE_INDEX["step"]
_ST_S_UB = STATE_INDEX["s_ub"]
_ST_S_UI = STATE_INDEX["s_ui"]
_ST_BV_PREV = STATE_INDEX["bv_prev"]
_ST_IV_PREV = STATE_INDEX["iv_prev"]
_ST_MASK = STATE_INDEX["isolated_mask"]
_ST_FAILSAFE = STATE_INDEX["failsafe"]
_ST_C_UB = STATE_INDEX["c_ub"]
_ST_C_UI = STATE_INDEX["c_ui"]
_ST_R_HAT = STATE_INDEX["R_hat"]
_ST_R_NUM = STATE_INDEX["R_num"]
_ST_R_DEN = STATE_INDEX["R_den"]
_ST_I_EQ = STATE_INDEX["I_eq"]
_ST_B_EQ = STATE_INDEX["B_eq"]
_ST_I_F = STATE_INDEX["I_f"]
_ST_B_F = STATE_INDEX["B_f"]
_ST_U_F = STATE_INDEX["u_f"]
_ST_Q_UB = STATE_INDEX["q_ub"]
_ST_Q_UI = STATE_INDEX["q_ui"]

# coefficients
_C_GO = COEF_INDEX["G_o"]
_C_BO = COEF_INDEX["B_o"]
_C_IO = COEF_INDEX["I_o"]
_C_KMAG = COEF_INDEX["k_mag"]
_C_BMIN = COEF_INDEX["b_min"]
_C_CLIP = COEF_INDEX["gap_clip"]
_C_R = COEF_INDEX["R"]
_C_L = COEF_INDEX["L"]
_C_NA = COEF_INDEX["NA"]
_C_DT = COEF_INDEX["dt"]
_C_UO = COEF_INDEX["u_o"]
_C_AGAP = COEF_INDEX["a_gap"]
_C_AU = COEF_INDEX["a_u"]
_C_HME = COEF_INDEX["h_me"]
_C_HMC = COEF_INDEX["h_mc"]
_C_HEC = COEF_INDEX["h_ec"]
_C_HU = COEF_INDEX["h_u"]
_C_PERS = COEF_INDEX["persistence"]
_C_PERS_U = COEF_INDEX["persistence_u"]
_C_ISO_FC = COEF_INDEX["isolate_flux_current"]
_C_SUSPECT = COEF_INDEX["suspect_exclusion"]
_C_GAP_LO = COEF_INDEX["gap_lo"]
_C_GAP_HI = COEF_INDEX["gap_hi"]
_C_FLUX_LO = COEF_INDEX["flux_lo"]
_C_FLUX_HI = COEF_INDEX["flux_hi"]
_C_CUR_LO = COEF_INDEX["current_lo"]
_C_CUR_HI = COEF_INDEX["current_hi"]
_C_R_LEARN = COEF_INDEX["R_learn_steps"]
_C_A_R = COEF_INDEX["a_R"]
_C_EXT = COEF_INDEX["external_isolation"]

# resistance estimate: samples skipped at the start (the low-passed readings settle)
# and the low-pass gain of the readings whose differences it telescopes
_R_SKIP = 25.0
_A_F = 0.2

# observation columns (sensor order)
_OBS_GAP = SENSORS.index("gap")
_OBS_FLUX = SENSORS.index("flux")
_OBS_CURRENT = SENSORS.index("current")

# codes of the ``isolated`` column, consecutive and ascending (the vote tests midpoints)
_ISO_NONE = -1.0
_ISO_GAP = float(SENSORS.index("gap"))
_ISO_FLUX = float(SENSORS.index("flux"))
_ISO_CURRENT = float(SENSORS.index("current"))
_ISO_NONE_MAX = _ISO_NONE + 0.5  # isolated < this: nothing isolated
_ISO_GAP_MAX = _ISO_GAP + 0.5  # else isolated < this: the gap sensor
_ISO_FLUX_MAX = _ISO_FLUX + 0.5  # else isolated < this: the flux sensor (else the current)

# bits of the ``isolated_mask`` column (bit k: sensor SENSORS[k] isolated)
_M_GAP = 1 << SENSORS.index("gap")
_M_FLUX = 1 << SENSORS.index("flux")
_M_CURRENT = 1 << SENSORS.index("current")
_CODE_OF_BIT = (-1.0, _ISO_GAP, _ISO_FLUX, -1.0, _ISO_CURRENT)  # code of a single-bit mask


def coefficient_vector(values: dict[str, Any]) -> np.ndarray:
    """The coefficient vector of :func:`fdi_step` from ``{name: value}`` (exactly
    the names of :data:`COEF_FIELDS`).

    Raises:
        KeyError: a name missing or unknown.
    """
    if set(values) != set(COEF_FIELDS):
        raise KeyError(f"FDI coefficients: missing {sorted(set(COEF_FIELDS) - set(values))}, "
                       f"unknown {sorted(set(values) - set(COEF_FIELDS))}")
    return np.array([values[n] for n in COEF_FIELDS])


def initial_row(params: EMSParams) -> np.ndarray:
    """Healthy state row at the operating point: every gap ``G_o``, flux ``B_o``,
    current ``I_o``, residuals, counters and the Kalman deviations 0, nothing
    isolated (-1), no alarm step (-1); shape ``(len(STATE_FIELDS),)``."""
    p = params
    row = np.zeros(len(STATE_FIELDS))
    for n in ("gap_measured", "gap_estimated", "gap_calculated", "gap_used"):
        row[STATE_INDEX[n]] = p.G_o
    row[STATE_INDEX["flux_used"]] = p.B_o
    row[STATE_INDEX["I_prev"]] = p.I_o
    row[STATE_INDEX["B_prev"]] = p.B_o
    row[STATE_INDEX["bv_prev"]] = p.B_o
    row[STATE_INDEX["iv_prev"]] = p.I_o
    row[STATE_INDEX["isolated"]] = _ISO_NONE
    row[STATE_INDEX["alarm_step"]] = -1.0
    row[STATE_INDEX["R_hat"]] = p.R_eff
    row[STATE_INDEX["R_num"]] = p.R_eff * p.I_o
    row[STATE_INDEX["R_den"]] = p.I_o
    row[STATE_INDEX["I_eq"]] = p.I_o
    row[STATE_INDEX["B_eq"]] = p.B_o
    row[STATE_INDEX["I_f"]] = p.I_o
    row[STATE_INDEX["B_f"]] = p.B_o
    row[STATE_INDEX["u_f"]] = p.u_o
    return row


@njit(cache=True)
def isolate_row(g, bits):  # pragma: no cover - numba
    """Add the sensors of the bit set ``bits`` (bit ``k``: ``SENSORS[k]``) to one FDI row ``g``
    (in place): the first isolated sensor is kept in ``isolated``, two or more raise
    ``failsafe``, and the alarm is raised (its step: the last sample processed) where it was
    not. The one rule of an external isolation (:meth:`baselines.fdi.FaultTolerantGap.isolate`,
    the learned detector's compiled step, the data loop's oracle)."""
    mask = int(np.rint(g[_ST_MASK]))
    nm = mask | bits
    if nm == mask:
        return
    if g[_ST_ISOLATED] < -0.5:
        added = nm & ~mask
        low = 0
        while not (added >> low) & 1:
            low += 1
        g[_ST_ISOLATED] = float(low)
    g[_ST_MASK] = float(nm)
    if (nm & 1) + ((nm >> 1) & 1) + ((nm >> 2) & 1) >= 2:
        g[_ST_FAILSAFE] = 1.0
    if g[_ST_ALARM] < 0.5:
        g[_ST_ALARM] = 1.0
        g[_ST_ALARM_STEP] = g[_ST_STEP] - 1.0


@njit(cache=True)
def _clipg(g, lim):  # pragma: no cover - numba
    if g != g:
        return lim
    if g > lim:
        return lim
    if g < -lim:
        return -lim
    return g


@njit(cache=True)
def _valid(y, lo, hi):  # pragma: no cover - numba
    """A reading strictly inside its sensor's range (NaN, inf, and a reading clipped
    to a range end are not)."""
    return y > lo and y < hi


@njit(cache=True)
def _clipr(r):  # pragma: no cover - numba
    if r != r:
        return 0.0
    if r > 1e6:
        return 1e6
    if r < -1e6:
        return -1e6
    return r


@njit(cache=True, inline="always")
def _kalman_stage(st, j, i, b, u_p, i_ok, b_ok, c, F, Gv, H, K):  # pragma: no cover
    """The operating point (learnt over the start-up window) and the Kalman update of
    env ``j``; returns the gap ``G_lin`` the estimate is linearised around."""
    G_o = c[_C_GO]
    B_o = c[_C_BO]
    I_o = c[_C_IO]
    kmag = c[_C_KMAG]
    b_min = c[_C_BMIN]
    u_o = c[_C_UO]
    n_learn = c[_C_R_LEARN]
    # ---- Kalman filter (skip a channel's correction if its reading is invalid)
    # and the correction of an isolated sensor's channel)
    k_i = i_ok
    k_b = b_ok
    # the coil resistance: the online estimate (the plant's R drifts as the coil
    # warms); the Kalman input is the voltage deviation from R_hat I_o
    R_hat = st[j, _ST_R_HAT]
    step = st[j, _ST_STEP]
    learning = step < n_learn
    # the operating point: over the start-up window the means of the current and
    # flux readings (a payload or a drifted plant moves the equilibrium off
    # (I_o, B_o)), then held; the Kalman filter is linearised around it
    if learning and i_ok and b_ok:
        g_q = 1.0 / (step + 1.0)
        st[j, _ST_I_EQ] = st[j, _ST_I_EQ] + g_q * (i - st[j, _ST_I_EQ])
        st[j, _ST_B_EQ] = st[j, _ST_B_EQ] + g_q * (b - st[j, _ST_B_EQ])
    if n_learn > 0.0:
        I_lin = st[j, _ST_I_EQ]
        B_lin = st[j, _ST_B_EQ]
        u_lin = R_hat * I_lin
        G_lin = kmag * I_lin / B_lin if B_lin > b_min else G_o
    else:
        I_lin = I_o
        B_lin = B_o
        u_lin = R_hat * I_o if n_learn > 0.0 else u_o
        G_lin = G_o
    x0, x1, x2 = kalman_step(st[j, _ST_X], st[j, _ST_X + 1], st[j, _ST_X + 2],
                             u_p - u_lin, i - I_lin, b - B_lin, k_i, k_b, F, Gv, H, K)
    # a diverged estimate restarts from the operating point
    st[j, _ST_X] = x0 if abs(x0) < 1e6 else 0.0
    st[j, _ST_X + 1] = x1 if abs(x1) < 1e6 else 0.0
    st[j, _ST_X + 2] = x2 if abs(x2) < 1e6 else 0.0
    return G_lin


@njit(cache=True, inline="always")
def _gap_signals(st, j, gm_raw, i, b, g_ok, i_ok, b_ok, G_lin, c):  # pragma: no cover
    """The measured, estimated and calculated gaps ``(g_m, g_e, g_c)`` of env ``j``."""
    kmag = c[_C_KMAG]
    b_min = c[_C_BMIN]
    lim = c[_C_CLIP]
    # ---- three gap signals
    # an invalid reading's signals hold their last value (none of them votes:
    # its sensor is isolated below)
    g_m = _clipg(gm_raw, lim) if g_ok else st[j, _ST_GM]
    g_e = _clipg(G_lin + st[j, _ST_X_GAP], lim)
    if i_ok and b_ok and b > b_min:
        g_c = _clipg(kmag * i / b, lim)
    elif i_ok and b_ok:
        g_c = lim
    else:
        g_c = st[j, _ST_GC]
    return g_m, g_e, g_c


@njit(cache=True, inline="always")
def _residual_stage(st, j, i, b, u_p, i_ok, b_ok, g_m, g_e, g_c, mask, c):  # pragma: no cover
    """The smoothed gap residuals, the circuit residuals (and the resistance estimate) of
    env ``j``, stored in its row; returns ``(s_me, s_mc, s_ec, s_u, ii, bb)`` (``ii``,
    ``bb``: the current and flux readings, the last valid ones where invalid)."""
    I_o = c[_C_IO]
    kmag = c[_C_KMAG]
    R = c[_C_R]
    L = c[_C_L]
    NA = c[_C_NA]
    dt = c[_C_DT]
    a_g = c[_C_AGAP]
    a_u = c[_C_AU]
    h_u = c[_C_HU]
    n_learn = c[_C_R_LEARN]
    a_R = c[_C_A_R]
    R_hat = st[j, _ST_R_HAT]
    step = st[j, _ST_STEP]
    learning = step < n_learn
    # ---- residuals, smoothed
    s_me = st[j, _ST_S_ME] + a_g * ((g_m - g_e) - st[j, _ST_S_ME])
    s_mc = st[j, _ST_S_MC] + a_g * ((g_m - g_c) - st[j, _ST_S_MC])
    s_ec = st[j, _ST_S_EC] + a_g * ((g_e - g_c) - st[j, _ST_S_EC])
    i_prev = st[j, _ST_I_PREV]
    b_prev = st[j, _ST_B_PREV]
    ii = i if i_ok else i_prev
    bb = b if b_ok else b_prev
    # the circuit law on low-passed signals (voltage, current, flux, each through
    # the same first-order filter: running means over the first samples, then the
    # gain _A_F, time constant about 5 ms; the law is linear, so it holds for the
    # filtered signals too): a raw reading's difference over one period carries
    # its sensor noise times N A / dt (0.01 T -> 200 V per sample), whose latest
    # sample the tau_u smoothing cannot average (about 1 V RMS on s_u); a fault's
    # step passes over a few samples instead
    i_f_prev = st[j, _ST_I_F]
    b_f_prev = st[j, _ST_B_F]
    g_f = 1.0 / (step + 1.0)
    if g_f < _A_F:
        g_f = _A_F
    i_f = i_f_prev + g_f * (ii - i_f_prev)
    b_f = b_f_prev + g_f * (bb - b_f_prev)
    u_f = st[j, _ST_U_F] + g_f * (u_p - st[j, _ST_U_F])
    st[j, _ST_I_F] = i_f
    st[j, _ST_B_F] = b_f
    st[j, _ST_U_F] = u_f
    i_mid = 0.5 * (i_f + i_f_prev)
    u_l = u_f - (L * (i_f - i_f_prev) + NA * (b_f - b_f_prev)) / dt  # = R I, healthy
    r_u = _clipr(u_l - R_hat * i_mid)
    s_u = st[j, _ST_S_U] + a_u * (r_u - st[j, _ST_S_U])
    # resistance estimate from the circuit residual's low-frequency part: the
    # ratio of the means of u_l and of the current (the derivative terms of u_l
    # telescope in a mean; a mean of ratios would not): plain means since the
    # start (exponential means of time constant dt / a_R once longer); after the
    # start-up window frozen once an alarm is raised, while a gap test is above
    # its threshold, and
    # while the circuit test is above half its threshold (a fault's step is not
    # learnt) and once flux or current is isolated
    # (the derivative terms of u_l telescope to the end-point difference of the
    # low-passed readings; raw ones would leave the full sensor noise in the
    # estimate, N A x 0.01 T over the window: +-0.07 ohm; the first _R_SKIP
    # samples, while the low-passed readings settle, are skipped)
    if n_learn > 0.0 and step >= _R_SKIP and i_ok and b_ok and \
            (mask & (_M_FLUX | _M_CURRENT)) == 0:
        if learning:
            g_r = 1.0 / (step - _R_SKIP + 1.0)
        elif a_R > 0.0 and abs(s_u) < 0.5 * h_u and st[j, _ST_ALARM] < 0.5 and \
                st[j, _ST_C_ME] + st[j, _ST_C_MC] + st[j, _ST_C_EC] < 0.5:
            g_r = 1.0 / step if 1.0 / step > a_R else a_R
        else:
            g_r = 0.0
        num = st[j, _ST_R_NUM] + g_r * (_clipr(u_l) - st[j, _ST_R_NUM])
        den = st[j, _ST_R_DEN] + g_r * (i_mid - st[j, _ST_R_DEN])
        st[j, _ST_R_NUM] = num
        st[j, _ST_R_DEN] = den
        if den > 0.1 * I_o:
            r_new = num / den
            if r_new < 0.5 * R:
                r_new = 0.5 * R
            elif r_new > 2.0 * R:
                r_new = 2.0 * R
            st[j, _ST_R_HAT] = r_new
    if learning:  # the circuit tests start from zero after the start-up window
        s_u = 0.0
    # flux-free (virtual flux from current and measured gap) and current-free
    # (virtual current from flux and measured gap) circuit residuals
    gq = g_m if g_m > 1e-4 else 1e-4
    bv = kmag * ii / gq
    iv = bb * gq / kmag
    # low-passed virtual flux and current (as u_l's derivative terms)
    bv_f = st[j, _ST_BV_PREV] + g_f * (bv - st[j, _ST_BV_PREV])
    iv_f = st[j, _ST_IV_PREV] + g_f * (iv - st[j, _ST_IV_PREV])
    r_ub = u_f - R_hat * i_f - (L * (i_f - i_f_prev)
                                + NA * (bv_f - st[j, _ST_BV_PREV])) / dt
    r_ui = u_f - R_hat * iv_f - (L * (iv_f - st[j, _ST_IV_PREV])
                                 + NA * (b_f - b_f_prev)) / dt
    if learning:
        st[j, _ST_S_UB] = 0.0
        st[j, _ST_S_UI] = 0.0
    else:
        st[j, _ST_S_UB] = st[j, _ST_S_UB] + a_u * (_clipr(r_ub) - st[j, _ST_S_UB])
        st[j, _ST_S_UI] = st[j, _ST_S_UI] + a_u * (_clipr(r_ui) - st[j, _ST_S_UI])
    st[j, _ST_BV_PREV] = bv_f
    st[j, _ST_IV_PREV] = iv_f
    st[j, _ST_S_ME] = s_me
    st[j, _ST_S_MC] = s_mc
    st[j, _ST_S_EC] = s_ec
    st[j, _ST_S_U] = s_u
    st[j, _ST_I_PREV] = ii
    st[j, _ST_B_PREV] = bb
    return s_me, s_mc, s_ec, s_u, ii, bb


@njit(cache=True, inline="always")
def _persistence_stage(st, j, s_me, s_mc, s_ec, s_u, c):  # pragma: no cover
    """Run lengths of the tests above (and of the pair residuals below) their thresholds;
    returns ``(over_me, over_mc, over_ec, over_u, over_ub, over_ui, conf_me, conf_mc,
    conf_ec, conf_u, conf_ub, conf_ui)``."""
    h_me = c[_C_HME]
    h_mc = c[_C_HMC]
    h_ec = c[_C_HEC]
    h_u = c[_C_HU]
    kp = c[_C_PERS]
    kpu = c[_C_PERS_U]
    # ---- persistence counters
    over_me = abs(s_me) > h_me
    over_mc = abs(s_mc) > h_mc
    over_ec = abs(s_ec) > h_ec
    over_u = abs(s_u) > h_u
    st[j, _ST_C_ME] = st[j, _ST_C_ME] + 1.0 if over_me else 0.0
    st[j, _ST_C_MC] = st[j, _ST_C_MC] + 1.0 if over_mc else 0.0
    st[j, _ST_C_EC] = st[j, _ST_C_EC] + 1.0 if over_ec else 0.0
    st[j, _ST_C_U] = st[j, _ST_C_U] + 1.0 if over_u else 0.0
    conf_me = st[j, _ST_C_ME] >= kp
    conf_mc = st[j, _ST_C_MC] >= kp
    conf_ec = st[j, _ST_C_EC] >= kp
    conf_u = st[j, _ST_C_U] >= kpu
    over_ub = abs(st[j, _ST_S_UB]) > h_u
    over_ui = abs(st[j, _ST_S_UI]) > h_u
    st[j, _ST_C_UB] = st[j, _ST_C_UB] + 1.0 if over_ub else 0.0
    st[j, _ST_C_UI] = st[j, _ST_C_UI] + 1.0 if over_ui else 0.0
    conf_ub = st[j, _ST_C_UB] >= kpu
    conf_ui = st[j, _ST_C_UI] >= kpu
    # a pair residual counts as quiet only after persistence_u quiet samples (a
    # meaningless one, e.g. from a failed gap reading, may cross zero on its way)
    st[j, _ST_Q_UB] = st[j, _ST_Q_UB] + 1.0 if abs(st[j, _ST_S_UB]) < 0.5 * h_u else 0.0
    st[j, _ST_Q_UI] = st[j, _ST_Q_UI] + 1.0 if abs(st[j, _ST_S_UI]) < 0.5 * h_u else 0.0
    return (over_me, over_mc, over_ec, over_u, over_ub, over_ui,
            conf_me, conf_mc, conf_ec, conf_u, conf_ub, conf_ui)


@njit(cache=True, inline="always")
def _isolation_stage(st, j, mask, g_ok, b_ok, i_ok, conf_me, conf_mc, conf_ec, conf_u,
                     conf_ub, conf_ui, c):  # pragma: no cover
    """The latched isolated set, fail-safe mode and alarm of env ``j``; returns
    ``(mask, failsafe)``."""
    kpu = c[_C_PERS_U]
    iso_fc = c[_C_ISO_FC] > 0.5
    external = c[_C_EXT] > 0.5
    # ---- isolation: a set of sensors (mask), latched (package docstring)
    failsafe = st[j, _ST_FAILSAFE] > 0.5
    new = mask
    if not g_ok:  # an invalid reading isolates its sensor at once
        new |= _M_GAP
    if not b_ok:
        new |= _M_FLUX
    if not i_ok:
        new |= _M_CURRENT
    if new == mask and not failsafe and not external:
        if mask == 0 or mask == _M_GAP:
            if iso_fc and conf_u:
                # one quiet pair residual tells the faulty one of flux and current
                # and clears the gap sensor; none quiet: more than one fault and
                # no redundancy to tell which -> fail-safe, keep the configuration
                quiet_ub = st[j, _ST_Q_UB] >= kpu
                quiet_ui = st[j, _ST_Q_UI] >= kpu
                if not quiet_ub and not quiet_ui:
                    failsafe = True
                else:
                    new = _M_FLUX if abs(st[j, _ST_S_UB]) < abs(st[j, _ST_S_UI]) else _M_CURRENT
            elif mask == 0 and (conf_me or conf_mc):
                new = _M_GAP
        elif mask == _M_CURRENT and conf_ui or mask == _M_FLUX and conf_ub:
            # the pair left (gap and flux, or gap and current) disagrees: a second
            # fault, and no redundancy left to tell which -> fail-safe
            failsafe = True
    if new != mask:
        n_iso = (new & 1) + ((new >> 1) & 1) + ((new >> 2) & 1)
        if n_iso >= 2:
            failsafe = True  # no analytic redundancy left
        if new & mask != mask:  # a re-isolation (gap -> flux/current) replaces the set
            st[j, _ST_ISOLATED] = _CODE_OF_BIT[new & -new]
        elif st[j, _ST_ISOLATED] < _ISO_NONE_MAX:  # the first isolated sensor
            add = new & ~mask
            st[j, _ST_ISOLATED] = _CODE_OF_BIT[add & -add]
        st[j, _ST_MASK] = float(new)
        mask = new
        if st[j, _ST_ALARM] < 0.5:
            st[j, _ST_ALARM] = 1.0
            st[j, _ST_ALARM_STEP] = st[j, _ST_STEP]
    if failsafe and st[j, _ST_FAILSAFE] < 0.5:
        st[j, _ST_FAILSAFE] = 1.0
        if st[j, _ST_ALARM] < 0.5:
            st[j, _ST_ALARM] = 1.0
            st[j, _ST_ALARM_STEP] = st[j, _ST_STEP]
    if conf_ec and st[j, _ST_ALARM] < 0.5 and not external:  # detected, not isolated
        st[j, _ST_ALARM] = 1.0
        st[j, _ST_ALARM_STEP] = st[j, _ST_STEP]
    return mask, failsafe


@njit(cache=True, inline="always")
def _vote_stage(st, j, mask, failsafe, g_ok, i_ok, g_m, g_e, g_c, bb, i, over_me, over_mc,
                over_ec, over_u, over_ub, over_ui, c):  # pragma: no cover
    """The controller's gap and flux ``(g_used, flux_used)`` from the healthy set."""
    kmag = c[_C_KMAG]
    suspect = c[_C_SUSPECT] > 0.5
    # ---- voting / reconfiguration from the healthy set
    flux_used = bb  # last finite flux reading if this one is not finite
    if mask == 0:
        if suspect and over_u and not failsafe:
            g_used = g_m
        elif failsafe:
            g_used = g_m  # ambiguous multiple fault: the loop without FDI
        elif suspect and (over_me or over_mc) and not over_ec:
            g_used = 0.5 * (g_e + g_c)
        else:
            g_used = (g_m + g_e + g_c) / 3.0
    elif mask == _M_GAP:
        # a current or flux fault that the gap tests caught first: the measured gap
        # while the circuit test is high, if it agrees with the current or the flux
        # (s_ub or s_ui below h_u; both high: the gap sensor has failed too)
        if suspect and over_u and g_ok and not failsafe and not (over_ub and over_ui):
            g_used = g_m
        else:
            g_used = 0.5 * (g_e + g_c)
    elif mask == _M_FLUX:
        # gap and current left; once they disagree for good (fail-safe) the Kalman
        # estimate (s_ub alone is too slow and noisy for the suspect rule here)
        g_used = g_e if failsafe else g_m
        if i_ok and g_used > 1e-4:
            flux_used = kmag * i / g_used
        else:
            flux_used = st[j, _ST_FUSED]
    elif mask == _M_CURRENT:
        # gap and flux left; while they disagree (s_ui high) the Kalman estimate
        g_used = g_e if (failsafe or (suspect and over_ui)) else g_m
    elif mask == _M_GAP | _M_CURRENT:  # flux alone: the Kalman estimate on flux
        g_used = g_e
    elif mask == _M_GAP | _M_FLUX:  # current alone: Kalman on current, virtual flux
        g_used = g_e
        if i_ok and g_e > 1e-4:
            flux_used = kmag * i / g_e
        else:
            flux_used = st[j, _ST_FUSED]
    elif mask == _M_FLUX | _M_CURRENT:  # gap alone: hold the last flux fed
        g_used = g_m
        flux_used = st[j, _ST_FUSED]
    else:  # nothing left: hold the last values fed
        g_used = st[j, _ST_GUSED]
        flux_used = st[j, _ST_FUSED]
    return g_used, flux_used


@njit(cache=True)
def fdi_step(obs, u_prev, st, F, Gv, H, K, c, out):  # pragma: no cover
    """Batched FDI update in place on the state rows ``st`` (n, :data:`STATE_FIELDS`).

    ``obs`` (n, >= 3) absolute ``[gap, flux, current, ...]``; ``u_prev`` (n,) the
    voltage applied over the last period [V]; ``F, Gv, H, K`` the Kalman model
    and filter-form gain; ``c`` the :data:`COEF_FIELDS` vector. Writes the voted
    gap and the inner loop's flux into ``out`` (n, 2) (the controller's ``[gap, flux]``).

    Per env, in order: reading validity, the Kalman stage, the three gap signals, the
    residuals, the persistence counters, isolation, and the vote (each an inlined stage).
    """
    for j in range(obs.shape[0]):
        gm_raw = obs[j, _OBS_GAP]
        b = obs[j, _OBS_FLUX]
        i = obs[j, _OBS_CURRENT]
        # ---- reading validity: a non-finite or out-of-range reading (outside, or
        # clipped to an end of, its sensor's range) is a fault of that sensor
        g_ok = _valid(gm_raw, c[_C_GAP_LO], c[_C_GAP_HI])
        b_ok = _valid(b, c[_C_FLUX_LO], c[_C_FLUX_HI])
        i_ok = _valid(i, c[_C_CUR_LO], c[_C_CUR_HI])
        mask = int(st[j, _ST_MASK] + 0.5)
        G_lin = _kalman_stage(st, j, i, b, u_prev[j], i_ok, b_ok, c, F, Gv, H, K)
        g_m, g_e, g_c = _gap_signals(st, j, gm_raw, i, b, g_ok, i_ok, b_ok, G_lin, c)
        s_me, s_mc, s_ec, s_u, ii, bb = _residual_stage(st, j, i, b, u_prev[j], i_ok, b_ok,
                                                        g_m, g_e, g_c, mask, c)
        (over_me, over_mc, over_ec, over_u, over_ub, over_ui, conf_me, conf_mc, conf_ec,
         conf_u, conf_ub, conf_ui) = _persistence_stage(st, j, s_me, s_mc, s_ec, s_u, c)
        mask, failsafe = _isolation_stage(st, j, mask, g_ok, b_ok, i_ok, conf_me, conf_mc,
                                          conf_ec, conf_u, conf_ub, conf_ui, c)
        st[j, _ST_STEP] += 1.0
        g_used, flux_used = _vote_stage(st, j, mask, failsafe, g_ok, i_ok, g_m, g_e, g_c, bb,
                                        i, over_me, over_mc, over_ec, over_u, over_ub,
                                        over_ui, c)
        st[j, _ST_GM] = g_m
        st[j, _ST_GE] = g_e
        st[j, _ST_GC] = g_c
        st[j, _ST_GUSED] = g_used
        st[j, _ST_FUSED] = flux_used
        out[j, _OBS_GAP] = g_used  # the controller's input [gap, flux]
        out[j, _OBS_FLUX] = flux_used
    return out
