"""Fault detection, isolation and voting for the gap sensor (spec sections 9-10).

The fault-tolerant controller of the source: three gap signals, residuals
between them, and a vote that drops the gap sensor once it is isolated.

**Signals** (absolute gaps [m], per env, every control step):

* ``gap_measured`` ``g_m``: the gap sensor, ``obs[:, 0]``;
* ``gap_estimated`` ``g_e``: :class:`~baselines.kalman.SteadyStateKalman` on
  current and flux (``G_o + x_hat[2]``);
* ``gap_calculated`` ``g_c``: the magnet law ``G_calc = G_o B_o I / (I_o B)``
  (spec section 9). For ``B <= b_min`` (default 0.05 T, i.e. a flux reading
  that no suspended magnet can have) or a non-finite reading it is set to
  ``gap_clip`` (0.1 m), so that the residuals become large but stay finite;
  every gap signal is clipped to ``[-gap_clip, gap_clip]``, so no NaN or inf
  leaks into the controller.

**Residuals.** ``r_me = g_m - g_e``, ``r_mc = g_m - g_c``, ``r_ec = g_e - g_c``
[m] and the coil-circuit residual [V]::

    r_u = u_prev - R (I_k + I_{k-1})/2 - (L (I_k - I_{k-1}) + N A (B_k - B_{k-1}))/dt

(the circuit law ``u = R I + L dI/dt + N A dB/dt`` of spec section 3 over one
control period, with the measured current and flux and the voltage the
controller applied, which it knows exactly). Each residual is smoothed by a
first-order filter (exponentially weighted mean) ``s += a (r - s)`` with
``a = 1 - exp(-dt/T)``: ``T = tau_gap`` (5 ms) for the three gap residuals,
``T = tau_u`` for ``r_u``.

**Tests and persistence.** A test fires when ``|s| > h`` for ``persistence``
consecutive samples (``persistence_u`` for the circuit test). Smoothing plus
run length reject a single-sample outlier of size ``A`` as long as it keeps
``|s|`` above ``h`` for fewer than ``persistence`` samples, i.e.
``A < h exp(persistence dt/T) / a`` (about 15 ``h``, 10 mm on ``r_mc``, with
the defaults); a larger one-sample jump raises an alarm (and, while not
confirmed, is excluded from the vote by the suspect rule below).
The thresholds ``h`` come from fault-free
closed-loop runs (:mod:`baselines.calibrate_fdi`, stored in
``baselines/data/fdi_thresholds.json``): threshold = safety factor x the
largest ``|s|`` seen over all calibration episode-steps; the false-alarm
figure achieved on separate seeds is stored beside them.

**Residual signatures** (why each sensor is or is not isolable). In steady
state, with ``k_G = dG_calc/dI = G_o/I_o`` = 1.5 mm/A:

=============  =========  =========  ==============================  =================
fault on       ``r_me``   ``r_mc``   ``r_ec``                        ``r_u``
=============  =========  =========  ==============================  =================
gap            fires      fires      0 (neither uses the gap sensor) 0
current        fires      fires      ~0 (Kalman 1.503 mm/A ~ calc)   ``-R dI`` persists
flux           fires      fires      grows (Kalman -24.5 vs calc     transient only
                                     -15 mm/T; time constant ~1 s)   (``-N A dB/dt``)
=============  =========  =========  ==============================  =================

So with the three gap signals alone, a **current** fault has the signature of
a gap fault (the steady Kalman filter's gap sensitivity to a current offset
equals the magnet law's to 0.2 %): est and calc move together and the gap
sensor looks like the odd one out. The coil-circuit residual ``r_u`` breaks
the tie: it does not use the gap sensor and only a current fault leaves it
biased (``-R dI``, 10 V per A against about 1 V of noise). A **flux** fault
changes est and calc differently (the Kalman filter also uses the force
balance ``M zddot ~ K_b b``, which a flux offset violates), so ``r_ec``
grows, but slowly; a step in the flux reading also kicks ``r_u`` (by
``N A dB / T``), which decays with ``tau_u``.

Two more circuit residuals, of the same form, tell flux from current once
``r_u`` fires: ``r_ub`` uses the *virtual flux* ``B_o (I/I_o)(G_o/g_m)``
instead of the flux reading (flux-free) and ``r_ui`` the *virtual current*
``I_o (B/B_o)(g_m/G_o)`` instead of the current reading (current-free); both
are smoothed like ``r_u``. Under a flux fault ``r_ub`` stays quiet and
``r_ui`` fires; under a current fault the reverse.

**Isolation rule** (evaluated every step; the result is latched until the
env's ``episode_start``):

1. circuit test confirmed -> flux sensor (1) if ``|s_ub| < |s_ui|``, else
   current sensor (2);
2. otherwise ``r_me`` or ``r_mc`` test confirmed -> gap sensor (0);
3. ``r_ec`` test confirmed alone -> alarm without isolation.

Because the circuit test (time constant ``tau_u``, persistence 20) confirms
later than the gap tests, a gap isolation (0) may later be *re-isolated* as
flux or current (never back to healthy, never between flux and current).
``isolate_flux_current=False`` disables rule 1 (every detection then isolates
the gap sensor, the source's scheme).

**Not isolable** (catalogue magnitudes, checked in ``tests/test_fdi.py``): a
slow flux *drift* (0.1 T/s) leaves ``r_u`` at ``N A dB/dt`` ~ 2 V, below the
threshold, while the gap tests fire: it is isolated as a gap fault and the
suspension is lost (as without FTC). Extra white *noise* on the flux reading
is isolated as a gap fault (``r_u`` averages it out); the loop survives.
Extra white noise on the current (0.5 A, scenario ``noise-current``, track
``both``) is detected only now and then and then *misisolated as a gap
fault*: it reaches the calculated gap as ``k_G x 0.5 A`` = 0.75 mm per
sample, about 0.24 mm RMS after the 5 ms smoothing against ``h_mc`` = 0.69 mm,
so the ``r_mc`` test is confirmed on the odd run of large samples, while
``r_me`` (Kalman, about 0.4-0.7 ``h_me``) and the circuit test (``r_u``
averages the noise out, about 0.1 ``h_u``) stay quiet. Measured with the
paper gains, seeds 0-19: an alarm in 8 of 20 episodes (delay after the 1 s
onset 0.2-3.2 s, mean 1.7 s), each isolating the gap sensor (isolation
correct in 0 of 20); the other 12 pass without alarm. The loop survives in
all 20 either way (after the wrong isolation it runs on the mean of est and
calc, which both carry the current noise), with gap figures as without FTC.

**Voting and reconfiguration** (``gap_used``, the gap fed to the outer loop,
and ``flux_used``, the flux fed to the inner loop):

* healthy (nothing isolated): mean of the three (spec eq. 12); while the
  circuit test is above its threshold (not yet confirmed: current or flux
  suspect) the measured gap alone; while a gap
  test is above its threshold but not yet confirmed (a *suspect* gap
  reading, ``suspect_exclusion=True``, default) the mean of est and calc is
  used for that step instead, so that the few samples of persistence do not
  feed a failed reading to the controller; a one-sample outlier then only
  costs one step of eq. 13, and no alarm;
* gap sensor isolated: mean of est and calc (spec eq. 13), or the measured
  gap while the circuit test is above its threshold (a current or flux fault
  that the gap tests caught first);
* current sensor isolated: est and calc both use the current, so the
  measured gap alone; the inner loop keeps the measured flux;
* flux sensor isolated: the measured gap alone, and the inner loop is fed the
  *virtual flux* ``B_o (I/I_o) (G_o/g_m)`` from current and measured gap
  (the magnet law again) in place of the failed flux reading.

``diagnosis(state)`` returns ``alarm`` (a test has been confirmed since the
last reset; latched) and ``isolated`` (0 gap, 1 flux, 2 current, -1 none).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from baselines.controllers import (
    PAPER_GAINS,
    ClassicalController,
    ClassicalGains,
    ControllerError,
    _step_kernel,
    load_controller,
    observation_batch,
)
from baselines.kalman import SteadyStateKalman
from maglev_gym.evaluation.interfaces import UNKNOWN_TYPE, Diagnosis
from maglev_gym.params import EMSParams

__all__ = [
    "FDIError",
    "FDIThresholds",
    "THRESHOLDS_PATH",
    "SENSORS",
    "STATE_FIELDS",
    "calculated_gap",
    "FaultTolerantGap",
    "FTCController",
    "ftc_controller",
    "paper_ftc",
]

THRESHOLDS_PATH = Path(__file__).with_name("data") / "fdi_thresholds.json"
"""Default thresholds file (written by :mod:`baselines.calibrate_fdi`)."""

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
)
"""Columns of :class:`FaultTolerantGap`'s per-env state."""

_IDX = {n: i for i, n in enumerate(STATE_FIELDS)}


class FDIError(ValueError):
    """Invalid FDI configuration, thresholds or thresholds file."""


def _pos(name: str, v: Any, unit: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise FDIError(f"{name} must be a number [{unit}], got {v!r}")
    v = float(v)
    if not (math.isfinite(v) and v > 0):
        raise FDIError(f"{name} = {v!r} [{unit}] must be finite and > 0")
    return v


def _count(name: str, v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 100000:
        raise FDIError(f"{name} = {v!r} must be an integer in [1, 100000]")
    return int(v)


@dataclass(frozen=True)
class FDIThresholds:
    """Detection thresholds, filters and persistence.

    Attributes:
        h_me: Threshold on the smoothed ``g_m - g_e`` [m].
        h_mc: Threshold on the smoothed ``g_m - g_c`` [m].
        h_ec: Threshold on the smoothed ``g_e - g_c`` [m].
        h_u: Threshold on the smoothed coil-circuit residual [V].
        tau_gap: Smoothing time constant of the gap residuals [s].
        tau_u: Smoothing time constant of the circuit residual [s].
        persistence: Consecutive samples above threshold for the gap tests.
        persistence_u: Consecutive samples above threshold for the circuit test.
    """

    h_me: float = 1.0e-3
    h_mc: float = 1.0e-3
    h_ec: float = 1.0e-3
    h_u: float = 5.0
    tau_gap: float = 5e-3
    tau_u: float = 0.2
    persistence: int = 5
    persistence_u: int = 20

    def __post_init__(self) -> None:
        for n, unit in (("h_me", "m"), ("h_mc", "m"), ("h_ec", "m"), ("h_u", "V"),
                        ("tau_gap", "s"), ("tau_u", "s")):
            object.__setattr__(self, n, _pos(f"FDIThresholds.{n}", getattr(self, n), unit))
        for n in ("persistence", "persistence_u"):
            object.__setattr__(self, n, _count(f"FDIThresholds.{n}", getattr(self, n)))

    def to_dict(self) -> dict[str, float | int]:
        """Plain dict of the fields."""
        return {n: getattr(self, n) for n in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FDIThresholds:
        """Build from a dict holding a subset of the fields (unknown keys are an error)."""
        if not isinstance(data, dict):
            raise FDIError(f"thresholds must be a dict, got {type(data).__name__}")
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise FDIError(
                f"unknown threshold key(s) {unknown}; allowed: {sorted(cls.__dataclass_fields__)}"
            )
        return cls(**data)

    @classmethod
    def load(cls, path: str | Path = THRESHOLDS_PATH) -> FDIThresholds:
        """Read the ``"thresholds"`` entry of a calibration file.

        Raises:
            FDIError: missing or unreadable file, or bad content.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except OSError as exc:
            raise FDIError(f"cannot read FDI thresholds file {str(path)!r}: {exc}") from exc
        except json.JSONDecodeError as exc:
            raise FDIError(f"FDI thresholds file {str(path)!r} is not valid JSON: {exc}") from exc
        if not isinstance(data, dict) or "thresholds" not in data:
            raise FDIError(f"FDI thresholds file {str(path)!r} must hold an object 'thresholds'")
        try:
            return cls.from_dict(data["thresholds"])
        except FDIError as exc:
            raise FDIError(f"FDI thresholds file {str(path)!r}: {exc}") from exc

    @classmethod
    def default(cls) -> FDIThresholds:
        """The calibrated thresholds if the data file exists, else the class defaults."""
        if THRESHOLDS_PATH.is_file():
            return cls.load(THRESHOLDS_PATH)
        return cls()


def calculated_gap(current: Any, flux: Any, params: EMSParams | None = None,
                   b_min: float = 0.05, gap_clip: float = 0.1) -> np.ndarray:
    """Gap from current and flux by the ideal magnet law, ``G_o B_o I / (I_o B)`` [m].

    Args:
        current: Coil current reading(s) [A].
        flux: Flux density reading(s) [T].
        params: Plant parameters (``G_o``, ``B_o``, ``I_o``).
        b_min: Flux [T] at or below which (or non-finite) the result is ``gap_clip``.
        gap_clip: The result is clipped to ``[-gap_clip, gap_clip]`` [m].

    Returns:
        Absolute calculated gap, broadcast shape of the inputs, always finite.
    """
    p = params or EMSParams()
    i = np.asarray(current, dtype=float)
    b = np.asarray(flux, dtype=float)
    ok = np.isfinite(i) & np.isfinite(b) & (b > b_min)
    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.where(ok, (p.G_o * p.B_o / p.I_o) * i / np.where(ok, b, 1.0), gap_clip)
    return np.clip(g, -gap_clip, gap_clip)


# --------------------------------------------------------------------------- kernel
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
def _clipr(r):  # pragma: no cover - numba
    if r != r:
        return 0.0
    if r > 1e6:
        return 1e6
    if r < -1e6:
        return -1e6
    return r


@njit(cache=True)
def _fdi_kernel(obs, u_prev, st, o, F, Gv, H, K, c, gap_out, flux_out):  # pragma: no cover
    """Batched FDI update in place on ``st[:, o:o + 26]``; writes gap_out, flux_out (n,).

    c = [G_o, B_o, I_o, k_mag, b_min, gap_clip, R, L, NA, dt, u_o,
         a_gap, a_u, h_me, h_mc, h_ec, h_u, k, k_u, iso_fc, suspect]
    """
    G_o = c[0]
    B_o = c[1]
    I_o = c[2]
    kmag = c[3]
    b_min = c[4]
    lim = c[5]
    R = c[6]
    L = c[7]
    NA = c[8]
    dt = c[9]
    u_o = c[10]
    a_g = c[11]
    a_u = c[12]
    h_me = c[13]
    h_mc = c[14]
    h_ec = c[15]
    h_u = c[16]
    kp = c[17]
    kpu = c[18]
    iso_fc = c[19] > 0.5
    suspect = c[20] > 0.5
    xp = np.empty(3)
    for j in range(obs.shape[0]):
        gm_raw = obs[j, 0]
        b = obs[j, 1]
        i = obs[j, 2]
        # ---- Kalman filter (skip a channel's correction if its reading is not finite)
        du = u_prev[j] - u_o
        for r in range(3):
            s = Gv[r] * du
            for q in range(3):
                s += F[r, q] * st[j, o + q]
            xp[r] = s
        i_ok = i == i and abs(i) < 1e300
        b_ok = b == b and abs(b) < 1e300
        e0 = 0.0
        e1 = 0.0
        if i_ok:
            e0 = (i - I_o) - (H[0, 0] * xp[0] + H[0, 1] * xp[1] + H[0, 2] * xp[2])
        if b_ok:
            e1 = (b - B_o) - (H[1, 0] * xp[0] + H[1, 1] * xp[1] + H[1, 2] * xp[2])
        for r in range(3):
            v = xp[r] + K[r, 0] * e0 + K[r, 1] * e1
            st[j, o + r] = v if abs(v) < 1e6 else 0.0
        # ---- three gap signals
        g_m = _clipg(gm_raw, lim)
        g_e = _clipg(G_o + st[j, o + 2], lim)
        if i_ok and b_ok and b > b_min:
            g_c = _clipg(kmag * i / b, lim)
        else:
            g_c = lim
        # ---- residuals, smoothed
        s_me = st[j, o + 8] + a_g * ((g_m - g_e) - st[j, o + 8])
        s_mc = st[j, o + 9] + a_g * ((g_m - g_c) - st[j, o + 9])
        s_ec = st[j, o + 10] + a_g * ((g_e - g_c) - st[j, o + 10])
        i_prev = st[j, o + 12]
        b_prev = st[j, o + 13]
        ii = i if i_ok else i_prev
        bb = b if b_ok else b_prev
        r_u = u_prev[j] - R * 0.5 * (ii + i_prev) - (L * (ii - i_prev) + NA * (bb - b_prev)) / dt
        r_u = _clipr(r_u)
        s_u = st[j, o + 11] + a_u * (r_u - st[j, o + 11])
        # flux-free (virtual flux from current and measured gap) and current-free
        # (virtual current from flux and measured gap) circuit residuals
        gq = g_m if g_m > 1e-4 else 1e-4
        bv = kmag * ii / gq
        iv = bb * gq / kmag
        r_ub = u_prev[j] - R * ii - (L * (ii - i_prev) + NA * (bv - st[j, o + 24])) / dt
        r_ui = u_prev[j] - R * iv - (L * (iv - st[j, o + 25]) + NA * (bb - b_prev)) / dt
        st[j, o + 22] = st[j, o + 22] + a_u * (_clipr(r_ub) - st[j, o + 22])
        st[j, o + 23] = st[j, o + 23] + a_u * (_clipr(r_ui) - st[j, o + 23])
        st[j, o + 24] = bv
        st[j, o + 25] = iv
        st[j, o + 8] = s_me
        st[j, o + 9] = s_mc
        st[j, o + 10] = s_ec
        st[j, o + 11] = s_u
        st[j, o + 12] = ii
        st[j, o + 13] = bb
        # ---- persistence counters
        over_me = abs(s_me) > h_me
        over_mc = abs(s_mc) > h_mc
        over_ec = abs(s_ec) > h_ec
        over_u = abs(s_u) > h_u
        st[j, o + 14] = st[j, o + 14] + 1.0 if over_me else 0.0
        st[j, o + 15] = st[j, o + 15] + 1.0 if over_mc else 0.0
        st[j, o + 16] = st[j, o + 16] + 1.0 if over_ec else 0.0
        st[j, o + 17] = st[j, o + 17] + 1.0 if over_u else 0.0
        conf_me = st[j, o + 14] >= kp
        conf_mc = st[j, o + 15] >= kp
        conf_ec = st[j, o + 16] >= kp
        conf_u = st[j, o + 17] >= kpu
        # ---- isolation (latched; gap may be re-isolated as flux/current)
        iso = st[j, o + 19]
        if iso < -0.5 or (iso > -0.5 and iso < 0.5):
            new = iso
            if iso_fc and conf_u:
                new = 1.0 if abs(st[j, o + 22]) < abs(st[j, o + 23]) else 2.0
            elif iso < -0.5 and (conf_me or conf_mc):
                new = 0.0
            if new != iso:
                st[j, o + 19] = new
                iso = new
                if st[j, o + 18] < 0.5:
                    st[j, o + 18] = 1.0
                    st[j, o + 20] = st[j, o + 21]
        if conf_ec and st[j, o + 18] < 0.5:  # detected, not isolated
            st[j, o + 18] = 1.0
            st[j, o + 20] = st[j, o + 21]
        st[j, o + 21] += 1.0
        # ---- voting / reconfiguration
        flux_used = bb  # last finite flux reading if this one is not finite
        if iso < -0.5:
            if suspect and over_u:
                g_used = g_m
            elif suspect and (over_me or over_mc) and not over_ec:
                g_used = 0.5 * (g_e + g_c)
            else:
                g_used = (g_m + g_e + g_c) / 3.0
        elif iso < 0.5:
            g_used = g_m if (suspect and over_u) else 0.5 * (g_e + g_c)
        elif iso < 1.5:
            g_used = g_m
            if i_ok and g_m > 1e-4:
                flux_used = kmag * i / g_m
            else:
                flux_used = B_o
        else:
            g_used = g_m
        st[j, o + 3] = g_m
        st[j, o + 4] = g_e
        st[j, o + 5] = g_c
        st[j, o + 6] = g_used
        st[j, o + 7] = flux_used
        gap_out[j] = g_used
        flux_out[j] = flux_used
    return gap_out


class FaultTolerantGap:
    """Gap source with Kalman estimate, analytic redundancy, FDI and voting (module docstring).

    Implements :class:`baselines.controllers.GapSource` (batched; per-env state
    of :data:`STATE_FIELDS`, ``n_states = 26``) and the diagnosis methods
    ``diagnosis(state)`` / ``signals(state)`` on its own state rows.

    Args:
        params: Plant parameters (operating point, coil constants).
        dt: Control period [s].
        thresholds: :class:`FDIThresholds`, a dict of its fields, a path to a
            calibration JSON, or ``None`` (the calibrated default file, else
            the class defaults).
        kalman: The estimator (default ``SteadyStateKalman(params, dt)``).
        isolate_flux_current: Apply the flux/current isolation rules (default
            True); False: every detection isolates the gap sensor.
        suspect_exclusion: Exclude a gap reading whose test is above threshold
            but not yet confirmed (default True).
        b_min: Flux [T] at or below which the calculated gap is invalid.
        gap_clip: Every gap signal is clipped to ``[-gap_clip, gap_clip]`` [m].
    """

    n_states = len(STATE_FIELDS)

    def __init__(self, params: EMSParams | None = None, dt: float = 1e-3,
                 thresholds: FDIThresholds | dict | str | Path | None = None,
                 kalman: SteadyStateKalman | None = None, isolate_flux_current: bool = True,
                 suspect_exclusion: bool = True, b_min: float = 0.05,
                 gap_clip: float = 0.1) -> None:
        self.params = params or EMSParams()
        self.dt = _pos("dt", dt, "s")
        if thresholds is None:
            th = FDIThresholds.default()
        elif isinstance(thresholds, FDIThresholds):
            th = thresholds
        elif isinstance(thresholds, dict):
            th = FDIThresholds.from_dict(thresholds)
        elif isinstance(thresholds, (str, Path)):
            th = FDIThresholds.load(thresholds)
        else:
            raise FDIError(
                "thresholds must be FDIThresholds, a dict, a path or None, got "
                f"{type(thresholds).__name__}"
            )
        self.thresholds = th
        self.kalman = kalman or SteadyStateKalman(self.params, self.dt)
        if abs(self.kalman.dt - self.dt) > 1e-12:
            raise FDIError(f"kalman.dt = {self.kalman.dt!r} s differs from dt = {self.dt!r} s")
        self.isolate_flux_current = bool(isolate_flux_current)
        self.suspect_exclusion = bool(suspect_exclusion)
        self.b_min = _pos("b_min", b_min, "T")
        self.gap_clip = _pos("gap_clip", gap_clip, "m")
        p = self.params
        kf = self.kalman
        self._F = np.ascontiguousarray(kf.Ad, dtype=np.float64)
        self._G = np.ascontiguousarray(kf.Bud[:, 0], dtype=np.float64)
        self._H = np.ascontiguousarray(kf.C, dtype=np.float64)
        self._K = np.ascontiguousarray(kf.K, dtype=np.float64)
        self._coef = np.array([
            p.G_o, p.B_o, p.I_o, p.G_o * p.B_o / p.I_o, self.b_min, self.gap_clip,
            p.R_eff, p.L, p.N * p.A, self.dt, p.u_o,
            1.0 - math.exp(-self.dt / th.tau_gap), 1.0 - math.exp(-self.dt / th.tau_u),
            th.h_me, th.h_mc, th.h_ec, th.h_u, float(th.persistence), float(th.persistence_u),
            1.0 if self.isolate_flux_current else 0.0, 1.0 if self.suspect_exclusion else 0.0,
        ])
        self._row0 = self._initial_row()

    def _initial_row(self) -> np.ndarray:
        p = self.params
        row = np.zeros(self.n_states)
        for n in ("gap_measured", "gap_estimated", "gap_calculated", "gap_used"):
            row[_IDX[n]] = p.G_o
        row[_IDX["flux_used"]] = p.B_o
        row[_IDX["I_prev"]] = p.I_o
        row[_IDX["B_prev"]] = p.B_o
        row[_IDX["bv_prev"]] = p.B_o
        row[_IDX["iv_prev"]] = p.I_o
        row[_IDX["isolated"]] = -1.0
        row[_IDX["alarm_step"]] = -1.0
        return row

    # ------------------------------------------------------- GapSource protocol
    def initial_state(self, n_envs: int) -> np.ndarray:
        """Healthy state at the operating point, shape ``(n_envs, n_states)``."""
        return np.tile(self._row0, (int(n_envs), 1))

    def update(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One FDI step: ``(gap_used (n,), flux_used (n,), new_state (n, n_states))``.

        Args:
            obs: ``(n, obs_dim >= 3)`` absolute readings ``[gap, flux, current, ...]``.
            u_prev: ``(n,)`` absolute voltage applied over the last period [V].
            state: ``(n, n_states)`` state rows (not modified).

        Raises:
            FDIError: wrong shapes.
        """
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] < 3:
            raise FDIError(f"obs must have shape (n_envs, >=3) [gap, flux, current], "
                           f"got {obs.shape}")
        n = obs.shape[0]
        st = np.array(state, dtype=np.float64, copy=True)
        if st.shape != (n, self.n_states):
            raise FDIError(f"state must have shape ({n}, {self.n_states}), got {st.shape}")
        u = np.ascontiguousarray(np.broadcast_to(np.asarray(u_prev, dtype=np.float64), (n,)))
        gap = np.empty(n)
        flux = np.empty(n)
        _fdi_kernel(obs, u, st, 0, self._F, self._G, self._H, self._K, self._coef, gap, flux)
        return gap, flux, st

    def __call__(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """GapSource: ``(gap_used (n,), new_state (n, n_states))``."""
        gap, _, st = self.update(obs, u_prev, state)
        return gap, st

    # ------------------------------------------------------------ diagnosis
    def _rows(self, state: np.ndarray) -> np.ndarray:
        st = np.atleast_2d(np.asarray(state, dtype=np.float64))
        if st.shape[1] != self.n_states:
            raise FDIError(f"state must have {self.n_states} columns, got shape {st.shape}")
        return st

    def diagnosis(self, state: np.ndarray) -> Diagnosis:
        """``Diagnosis(alarm bool (n,), isolated int (n,): 0 gap, 1 flux, 2 current, -1 none,
        fault_type (n,))``: the voting FDI isolates a sensor but does not tell the fault's
        type, so ``fault_type`` is ``UNKNOWN_TYPE`` (-1) wherever it alarms, 0 elsewhere."""
        st = self._rows(state)
        alarm = st[:, _IDX["alarm"]] > 0.5
        return Diagnosis(alarm, np.rint(st[:, _IDX["isolated"]]).astype(np.int64),
                         np.where(alarm, UNKNOWN_TYPE, 0).astype(np.int64))

    def signals(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Internal signals of the last step, each ``(n,)``.

        Keys: ``gap_measured``, ``gap_estimated``, ``gap_calculated``,
        ``gap_used`` [m], ``flux_used`` [T], the smoothed residuals
        ``residual_me``, ``residual_mc``, ``residual_ec`` [m] and
        ``residual_circuit`` [V], and ``alarm_time_steps`` (step index of the
        first confirmed test since reset, -1 if none).
        """
        st = self._rows(state)
        out = {n: st[:, _IDX[n]].copy() for n in
               ("gap_measured", "gap_estimated", "gap_calculated", "gap_used", "flux_used")}
        out["residual_me"] = st[:, _IDX["s_me"]].copy()
        out["residual_mc"] = st[:, _IDX["s_mc"]].copy()
        out["residual_ec"] = st[:, _IDX["s_ec"]].copy()
        out["residual_circuit"] = st[:, _IDX["s_u"]].copy()
        out["alarm_time_steps"] = st[:, _IDX["alarm_step"]].copy()
        return out


class FTCController(ClassicalController):
    """Classical controller fed by a :class:`FaultTolerantGap` (voting + reconfiguration).

    As :class:`~baselines.controllers.ClassicalController`, with the FDI's
    ``gap_used`` for the outer loop and ``flux_used`` (the measured flux, or
    the virtual flux once the flux sensor is isolated) for the inner loop.
    Also a Diagnoser: :meth:`diagnosis` and :meth:`signals` read the gap-source
    columns of the state ``predict`` returned.

    Args:
        gains: Controller gains (default :data:`PAPER_GAINS`).
        params: Plant parameters.
        dt: Control period [s].
        gap_source: The FDI (default ``FaultTolerantGap(params, dt)``).
        **kwargs: Passed to :class:`ClassicalController` (``u_span``, ``method``,
            ``anti_windup``).
    """

    def __init__(self, gains: ClassicalGains = PAPER_GAINS, params: EMSParams | None = None,
                 dt: float = 1e-3, gap_source: FaultTolerantGap | None = None,
                 **kwargs: Any) -> None:
        params = params or EMSParams()
        gs = gap_source if gap_source is not None else FaultTolerantGap(params, dt)
        if not isinstance(gs, FaultTolerantGap):
            raise ControllerError(
                f"FTCController needs a FaultTolerantGap, got {type(gs).__name__}"
            )
        super().__init__(gains, params=params, dt=dt, gap_source=gs, **kwargs)
        self.fdi: FaultTolerantGap = gs

    def predict(
        self,
        observation: np.ndarray,
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Action for ``observation`` (see :meth:`ClassicalController.predict`).

        The observation needs at least ``[gap, flux, current]``.
        """
        obs2, single = observation_batch(observation, 3, "[gap, flux, current]")
        n = obs2.shape[0]
        new = self._next_state(n, state, episode_start)
        gs = self.fdi
        if not obs2.flags.c_contiguous:
            obs2 = np.ascontiguousarray(obs2)
        gap = np.empty(n)
        flux = np.empty(n)
        _fdi_kernel(obs2, new[:, 2], new, 3, gs._F, gs._G, gs._H, gs._K, gs._coef, gap, flux)
        ctrl_obs = np.empty((n, 2))
        ctrl_obs[:, 0] = gap
        ctrl_obs[:, 1] = flux
        out = np.empty((n, 1))
        _step_kernel(ctrl_obs, gap, True, new, self._coef, out)
        self._state = new
        return (out[0] if single else out), new

    def _gs_state(self, state: np.ndarray | None) -> np.ndarray:
        st = self._state if state is None else state
        if st is None:
            raise ControllerError("no state yet: call predict() first or pass state")
        st = np.atleast_2d(np.asarray(st, dtype=np.float64))
        if st.shape[1] != self.n_states:
            raise ControllerError(f"state must have {self.n_states} columns, got {st.shape}")
        return st[:, 3:]

    def diagnosis(self, state: np.ndarray | None = None) -> Diagnosis:
        """``Diagnosis(alarm, isolated, fault_type)``; see :meth:`FaultTolerantGap.diagnosis`."""
        return self.fdi.diagnosis(self._gs_state(state))

    def signals(self, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Internal signals; see :meth:`FaultTolerantGap.signals`."""
        return self.fdi.signals(self._gs_state(state))


_GS_KEYS: tuple[str, ...] = ("isolate_flux_current", "suspect_exclusion", "b_min", "gap_clip",
                             "kalman")
"""Keyword arguments of :func:`ftc_controller` that go to :class:`FaultTolerantGap`."""


def ftc_controller(gains: ClassicalGains | str | Path, params: EMSParams | None = None,
                   dt: float = 1e-3,
                   thresholds: FDIThresholds | dict | str | Path | None = None,
                   **kwargs: Any) -> FTCController:
    """Any classical cascade controller made fault-tolerant by a :class:`FaultTolerantGap`.

    The FDI (Kalman estimate, calculated gap, residual tests, voting and
    reconfiguration; module docstring) does not depend on the controller
    gains, but its default thresholds were calibrated on the closed loop of
    :data:`PAPER_GAINS` (:mod:`baselines.calibrate_fdi`). A design whose
    fault-free residuals are larger (e.g. a higher inner-loop gain that makes
    the voltage noisier, which the circuit residual sees) may raise false
    alarms with them: check it fault-free and, if needed, calibrate its own
    thresholds file (``python -m baselines.calibrate_fdi --controller PATH
    --out PATH``) and pass it as ``thresholds``.

    Args:
        gains: :class:`ClassicalGains`, ``"paper"``, or the path of a controller
            JSON file (:func:`baselines.controllers.load_controller` format).
        params: Plant parameters.
        dt: Control period [s].
        thresholds: See :class:`FaultTolerantGap` (``None``: the calibrated
            default file).
        **kwargs: ``isolate_flux_current``, ``suspect_exclusion``, ``b_min``,
            ``gap_clip``, ``kalman`` go to :class:`FaultTolerantGap`; the rest
            (``u_span``, ``method``, ``anti_windup``) to :class:`FTCController`.

    Raises:
        ControllerError: bad gains or unreadable controller file.
        FDIError: bad FDI configuration or thresholds.
    """
    if not isinstance(gains, ClassicalGains):
        if not isinstance(gains, (str, Path)):
            raise ControllerError(
                "gains must be ClassicalGains, 'paper' or a controller JSON path, got "
                f"{type(gains).__name__}"
            )
        gains = load_controller(gains).gains
    gs_kw = {k: kwargs.pop(k) for k in _GS_KEYS if k in kwargs}
    gs = FaultTolerantGap(params, dt, thresholds=thresholds, **gs_kw)
    return FTCController(gains, params=params, dt=dt, gap_source=gs, **kwargs)


def paper_ftc(params: EMSParams | None = None, dt: float = 1e-3,
              thresholds: FDIThresholds | dict | str | Path | None = None,
              **kwargs: Any) -> FTCController:
    """The source's fault-tolerant controller: ``ftc_controller(PAPER_GAINS, ...)``.

    Args:
        params: Plant parameters.
        dt: Control period [s].
        thresholds: See :class:`FaultTolerantGap`.
        **kwargs: See :func:`ftc_controller`.
    """
    return ftc_controller(PAPER_GAINS, params, dt, thresholds, **kwargs)
