"""The learned detector's per-step inputs and targets, defined once.

Both the dataset (:mod:`training.fdi.data`, columns stored per step) and the
deployed detector (:mod:`training.fdi.policy`, the FDI's signals of the
running loop) build the feature matrix with :func:`feature_matrix` from the
same named columns, so training and deployment cannot drift apart.

**Columns** (:data:`SIGNAL_COLUMNS`; names of
:meth:`baselines.fdi.FaultTolerantGap.signals`, plus ``u_prev``, the voltage
the controller applied over the last period, which the FDI's circuit
residuals used, and the flux and current readings).

**Features** (:data:`FEATURES`, in this order; deviations from the operating
point, before the per-feature normalisation fitted on the training split):

========================  =======================================================
``r_me``, ``r_mc``,       unsmoothed gap residuals: measured - estimated,
``r_ec``                  measured - calculated, estimated - calculated [mm]
``s_me``, ``s_mc``,       the FDI's smoothed gap residuals [mm]
``s_ec``
``s_u``, ``s_ub``,        the coil-circuit residual and its flux-free and
``s_ui``                  current-free variants [V]
``gap``                   measured gap (the FDI's cleaned reading) - ``G_o`` [mm]
``flux``, ``current``     flux [T] and current [A] readings - ``B_o``, ``I_o``
                          (an invalid, i.e. non-finite, reading reads 0: the
                          FDI's rule 0 isolates its sensor anyway)
``u``                     ``u_prev - u_o`` [V / 10]
``dR``                    online coil-resistance estimate - ``R`` [ohm]
========================  =======================================================

These are the **per-step** features (:data:`STEP_FEATURES`). Then the
**history** features (:data:`HISTORY_FEATURES`), causal multi-timescale
statistics of the per-step features :data:`HISTORY_SOURCES` (the three gap
residuals, the three circuit residuals and the three readings) over the
episode so far, each defined by one recursion per sample (:func:`history_row`):

* ``<x>_m<tau>``: exponential mean with time constant ``tau`` [ms] of
  :data:`MEAN_TAUS_MS`, ``m <- m + a (x - m)``, ``a = 1 - exp(-dt / tau)``;
* ``<x>_sd<tau>``: noise level over ``tau`` of :data:`NOISE_TAUS_MS`, the
  exponentially weighted standard deviation (``d = x - m``, ``m <- m + a d``,
  ``v <- (1 - a) (v + a d^2)``, ``sqrt(v)``).

At an episode's first sample every mean starts at that sample and every
variance at 0. The same compiled recursion computes them offline from the
stored columns (:func:`history_features`, episode by episode) and in the loop
(:class:`History`, and the compiled step of :mod:`training.fdi.compiled`), so
the two agree (tested); the detector's lag windows then give "means some time
back".

**Targets** (:data:`CLASSES`): per sensor (:data:`SENSORS`), ``0`` healthy or
the env's fault type code (:func:`maglev_gym.faults.fault_type_name`), i.e.
``info["fault_label"]`` of that sensor, which is the fault's window (onset to
end) whatever its momentary effect.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numba import njit

from maglev_gym.faults import FAULT_TYPES, fault_type_name
from maglev_gym.params import EMSParams

__all__ = ["SENSORS", "FEATURES", "STEP_FEATURES", "HISTORY_FEATURES", "HISTORY_SOURCES",
           "MEAN_TAUS_MS", "NOISE_TAUS_MS", "SIGNAL_COLUMNS", "CLASSES", "N_CLASSES",
           "NOISE_LEVELS", "NOISE_SCALED", "NOISE_WINDOW_MS", "NOISE_WINDOW_SAMPLES",
           "N_NOISE_STATE",
           "feature_matrix", "f32_clip", "history_features",
           "history_row", "History", "noise_row", "noise_scale", "noise_reference",
           "class_names", "invalid_readings"]

SENSORS: tuple[str, ...] = ("gap", "flux", "current")
"""Sensors the detector diagnoses (observation order)."""

STEP_FEATURES: tuple[str, ...] = ("r_me", "r_mc", "r_ec", "s_me", "s_mc", "s_ec", "s_u",
                                  "s_ub", "s_ui", "gap", "flux", "current", "u", "dR")
"""Per-step feature columns of :func:`feature_matrix` (module docstring)."""

HISTORY_SOURCES: tuple[str, ...] = ("r_me", "r_mc", "r_ec", "s_u", "s_ub", "s_ui", "gap",
                                    "flux", "current")
"""Per-step features whose history :func:`history_row` summarises."""
MEAN_TAUS_MS: tuple[int, ...] = (5, 20, 80, 300, 800)
"""Time constants of the exponential means [ms]."""
NOISE_TAUS_MS: tuple[int, ...] = (30, 200)
"""Time constants of the noise levels [ms]."""
HISTORY_FEATURES: tuple[str, ...] = tuple(
    [f"{x}_m{t}" for x in HISTORY_SOURCES for t in MEAN_TAUS_MS]
    + [f"{x}_sd{t}" for x in HISTORY_SOURCES for t in NOISE_TAUS_MS])
"""History feature columns (module docstring), after :data:`STEP_FEATURES`."""
FEATURES: tuple[str, ...] = STEP_FEATURES + HISTORY_FEATURES
"""The detector's input columns: per-step, then history (module docstring)."""

HISTORY_DT = 1e-3
"""Sample period the history's time constants assume [s] (the benchmark's control period)."""
_SRC = np.array([STEP_FEATURES.index(x) for x in HISTORY_SOURCES], dtype=np.int64)
_A_MEAN = np.array([1.0 - math.exp(-HISTORY_DT / (t * 1e-3)) for t in MEAN_TAUS_MS])
_A_NOISE = np.array([1.0 - math.exp(-HISTORY_DT / (t * 1e-3)) for t in NOISE_TAUS_MS])
_F0 = len(STEP_FEATURES)
N_HISTORY_STATE = len(HISTORY_SOURCES) * (len(MEAN_TAUS_MS) + 2 * len(NOISE_TAUS_MS))
"""Float64 state values per env of the history recursion."""

SIGNAL_COLUMNS: tuple[str, ...] = (
    "gap_measured", "gap_estimated", "gap_calculated", "residual_me", "residual_mc",
    "residual_ec", "residual_circuit", "residual_circuit_flux_free",
    "residual_circuit_current_free", "R_estimate", "flux_reading", "current_reading", "u_prev",
)
"""Columns :func:`feature_matrix` reads."""

CLASSES: tuple[str, ...] = ("healthy", *FAULT_TYPES)
"""Per-sensor classes: index 0 healthy, then the env's fault type codes 1..8."""
N_CLASSES = len(CLASSES)

assert all(fault_type_name(i + 1) == t for i, t in enumerate(FAULT_TYPES))


def class_names() -> tuple[str, ...]:
    """:data:`CLASSES`."""
    return CLASSES


def feature_matrix(cols: Mapping[str, np.ndarray], params: EMSParams | None = None,
                   out: np.ndarray | None = None) -> np.ndarray:
    """Per-step features :data:`STEP_FEATURES` from the columns :data:`SIGNAL_COLUMNS`.

    Args:
        cols: Each column an array of the same shape ``S`` (e.g. ``(T,)`` or ``(n,)``).
        params: Nominal plant parameters (operating point, ``R``).
        out: Optional float32 output of shape ``S + (len(STEP_FEATURES),)``.

    Returns:
        float32 array ``S + (len(STEP_FEATURES),)``, finite.

    Raises:
        KeyError: a column missing.
    """
    p = params or EMSParams()
    missing = [c for c in SIGNAL_COLUMNS if c not in cols]
    if missing:
        raise KeyError(f"feature_matrix: columns {missing} missing; needs {SIGNAL_COLUMNS}")
    gm = np.asarray(cols["gap_measured"], dtype=np.float64)
    ge = np.asarray(cols["gap_estimated"], dtype=np.float64)
    gc = np.asarray(cols["gap_calculated"], dtype=np.float64)
    if out is None:
        out = np.empty(gm.shape + (len(STEP_FEATURES),), dtype=np.float32)
    mm = 1e3
    out[..., 0] = (gm - ge) * mm
    out[..., 1] = (gm - gc) * mm
    out[..., 2] = (ge - gc) * mm
    out[..., 3] = np.asarray(cols["residual_me"]) * mm
    out[..., 4] = np.asarray(cols["residual_mc"]) * mm
    out[..., 5] = np.asarray(cols["residual_ec"]) * mm
    out[..., 6] = cols["residual_circuit"]
    out[..., 7] = cols["residual_circuit_flux_free"]
    out[..., 8] = cols["residual_circuit_current_free"]
    out[..., 9] = (gm - p.G_o) * mm
    out[..., 10] = np.asarray(cols["flux_reading"], dtype=np.float64) - p.B_o
    out[..., 11] = np.asarray(cols["current_reading"], dtype=np.float64) - p.I_o
    out[..., 12] = (np.asarray(cols["u_prev"], dtype=np.float64) - p.u_o) / 10.0
    out[..., 13] = np.asarray(cols["R_estimate"], dtype=np.float64) - p.R_eff
    np.nan_to_num(out, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
    np.clip(out, -1e4, 1e4, out=out)
    return out


@njit(cache=True)
def f32_clip(v):  # pragma: no cover - numba
    """feature_matrix's cast of one value: float32, non-finite -> 0, clipped to +-1e4."""
    x = np.float32(v)
    if x != x or x == np.inf or x == -np.inf:
        return np.float32(0.0)
    if x > np.float32(1e4):
        return np.float32(1e4)
    if x < np.float32(-1e4):
        return np.float32(-1e4)
    return x


@njit(cache=True)
def history_row(feat, h, reset):  # pragma: no cover - numba
    """One sample of the history recursion (module docstring), in place.

    Args:
        feat: ``(len(FEATURES),)`` float32 with the per-step features filled; writes
            the history features after them.
        h: ``(N_HISTORY_STATE,)`` float64 state of this env (means, then per noise
            level its mean and variance), updated.
        reset: The episode's first sample (the state starts from this sample).
    """
    nm = _A_MEAN.shape[0]
    nn_ = _A_NOISE.shape[0]
    ns = _SRC.shape[0]
    per = nm + 2 * nn_
    o_sd = _F0 + ns * nm
    for i in range(ns):
        x = np.float64(feat[_SRC[i]])
        b = i * per
        for t in range(nm):
            if reset:
                h[b + t] = x
            else:
                h[b + t] += _A_MEAN[t] * (x - h[b + t])
            feat[_F0 + i * nm + t] = f32_clip(h[b + t])
        for t in range(nn_):
            km = b + nm + 2 * t
            if reset:
                h[km] = x
                h[km + 1] = 0.0
            else:
                a = _A_NOISE[t]
                d = x - h[km]
                h[km] += a * d
                h[km + 1] = (1.0 - a) * (h[km + 1] + a * d * d)
            feat[o_sd + i * nn_ + t] = f32_clip(math.sqrt(max(h[km + 1], 0.0)))


NOISE_LEVELS: tuple[str, ...] = ("r_me", "r_mc", "r_ec", "s_me", "s_mc", "s_ec", "gap",
                                  "flux", "current", "u")
"""Per-step features whose noise level the noise scaling (:func:`noise_row`) estimates."""
NOISE_SCALED: dict[str, tuple[str, ...]] = {
    **{x: (x,) for x in NOISE_LEVELS},
    "s_u": ("flux", "current"), "s_ub": ("current",), "s_ui": ("flux",)}
"""Per-step features the noise scaling divides by a noise factor, each with the features
whose levels give it (the largest of their factors): its own, except the coil-circuit
residuals, which the FDI starts only after its first 0.4 s (after the calibration
window) and whose noise is that of the readings they use (the flux-free variant the
current's, the current-free one the flux's, the residual both). Not ``dR``, a slow
estimate."""
NOISE_WINDOW_MS = 100
"""The noise scaling's calibration window [ms]: each episode's levels are estimated over
its first samples and then kept (:func:`noise_row`)."""
NOISE_WINDOW_SAMPLES = int(round(NOISE_WINDOW_MS * 1e-3 / HISTORY_DT))
"""Samples of the calibration window."""
NOISE_PRIOR_SAMPLES = 20
"""Weight of the reference level in the noise factor [samples] (:func:`noise_row`)."""
NOISE_CAP = 9.0
"""Winsorising cap of one squared first difference, in units of the mean so far (3
standard deviations of a difference; from the window's 11th sample on): a spike moves
the level little."""
_CAP_AFTER = 10.0
_NL = len(NOISE_LEVELS)
_LV = np.array([STEP_FEATURES.index(x) for x in NOISE_LEVELS], dtype=np.int64)
_SC = np.array([STEP_FEATURES.index(x) for x in NOISE_SCALED], dtype=np.int64)
_SC_SRC = np.array([[NOISE_LEVELS.index(v) for v in srcs] + [-1] * (2 - len(srcs))
                    for srcs in NOISE_SCALED.values()], dtype=np.int64)
_NSC = len(NOISE_SCALED)
N_NOISE_STATE = 2 * _NL + 2 + _NSC
"""Float64 state values per env of the noise scaling (previous values, levels, count,
whether any factor is above 1, the factors)."""


@njit(cache=True)
def noise_row(feat, ns, reset, ref):  # pragma: no cover - numba
    """One sample of the noise scaling, in place: each of :data:`NOISE_SCALED`'s values
    divided by its noise factor, the largest ``max(1, sqrt(level / ref))`` of its sources.

    The level of a feature (:data:`NOISE_LEVELS`) is the mean square of its first
    differences over the episode's first :data:`NOISE_WINDOW_MS` (each winsorised at
    :data:`NOISE_CAP` times the mean of the ones before), a calibration at the start kept for the
    rest of the episode: for white noise of std ``s`` on a slowly varying signal it is
    about ``2 s^2``; a spike or a slow change (the track, a drift) barely moves it, and a
    fault that comes after the window, however noisy, is never scaled away. The factor
    reads the level shrunk towards ``ref`` with :data:`NOISE_PRIOR_SAMPLES`' weight
    (``(P ref + n level) / (P + n)`` after ``n`` samples), so it starts at 1 and
    settles as the window fills. ``ref`` is the level at the top of the training data's
    noise (:mod:`training.fdi.noise`), so on the training distribution every factor is
    1 and the features are unchanged; with more noise than training saw, the features
    are brought back to training's noise, their fault signatures shrunk by the same
    factor.

    Args:
        feat: ``(>= len(STEP_FEATURES),)`` float32 per-step features, scaled in place.
        ns: ``(N_NOISE_STATE,)`` float64 state of this env, updated.
        reset: The episode's first sample (the state starts here; factors 1).
        ref: ``(len(NOISE_LEVELS),)`` float64 reference levels (a level 0: no factor;
            :func:`noise_scale` computes the levels a reference is fitted on so); empty:
            nothing done at all.
    """
    if ref.shape[0] == 0:
        return
    f0 = 2 * _NL + 2  # the factors, kept once the window is full
    if reset:
        for i in range(_NL):
            ns[i] = feat[_LV[i]]
            ns[_NL + i] = 0.0
        ns[2 * _NL] = 0.0
        ns[2 * _NL + 1] = 0.0
        return
    n = ns[2 * _NL]
    if n < NOISE_WINDOW_SAMPLES:
        n += 1.0
        ns[2 * _NL] = n
        for i in range(_NL):
            x = np.float64(feat[_LV[i]])
            d = x - ns[i]
            ns[i] = x
            v = ns[_NL + i]
            d2 = d * d
            if n > _CAP_AFTER and d2 > NOISE_CAP * v:
                d2 = NOISE_CAP * v
            ns[_NL + i] = v + (d2 - v) / n
        w = n / (NOISE_PRIOR_SAMPLES + n)
        anyc = 0.0
        for k in range(_NSC):
            c = 1.0
            for m in range(_SC_SRC.shape[1]):
                i = _SC_SRC[k, m]
                if i >= 0 and ref[i] > 0.0:
                    v = (1.0 - w) * ref[i] + w * ns[_NL + i]
                    if v > ref[i]:
                        c = max(c, math.sqrt(v / ref[i]))
            ns[f0 + k] = c
            if c > 1.0:
                anyc = 1.0
        ns[2 * _NL + 1] = anyc
    if ns[2 * _NL + 1] > 0.0:
        for k in range(_NSC):
            c = ns[f0 + k]
            if c > 1.0:
                feat[_SC[k]] = np.float32(np.float64(feat[_SC[k]]) / c)


@njit(cache=True)
def _noise_rows(feats, reset, ns, ref, levels):  # pragma: no cover - numba
    for k in range(feats.shape[0]):
        noise_row(feats[k], ns, reset[k], ref)
        for i in range(levels.shape[1]):
            levels[k, i] = ns[_NL + i]


def _resets(n: int, starts: np.ndarray) -> np.ndarray:
    reset = np.zeros(n, dtype=np.bool_)
    st = np.asarray(starts, dtype=np.int64)
    reset[st[(st >= 0) & (st < n)]] = True
    if reset.size:
        reset[0] = True
    return reset


def noise_scale(step: np.ndarray, starts: np.ndarray, ref: np.ndarray | None,
                levels: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """:func:`noise_row` over stored episodes: the per-step features ``(N, F0)``
    scaled (a copy), and with ``levels`` also the levels ``(N, len(NOISE_LEVELS))``.

    ``ref`` None: nothing scaled (the levels are still computed, started from 0)."""
    out = np.array(step, dtype=np.float32, copy=True)
    if out.ndim != 2 or out.shape[1] != _F0:
        raise ValueError(f"noise_scale: step features of shape {out.shape}, expected "
                         f"(N, {_F0})")
    r = np.zeros(_NL) if ref is None else noise_reference(ref)
    lv = np.zeros((out.shape[0], _NL) if levels else (out.shape[0], 0))
    _noise_rows(out, _resets(out.shape[0], starts), np.zeros(N_NOISE_STATE), r, lv)
    return (out, lv) if levels else out


@njit(cache=True)
def _history_rows(feats, reset, h):  # pragma: no cover - numba
    for k in range(feats.shape[0]):
        history_row(feats[k], h, reset[k])


def noise_reference(ref: np.ndarray | None) -> np.ndarray:
    """``ref`` as :func:`noise_row` takes it: float64 ``(len(NOISE_LEVELS),)``, or empty
    for no scaling (``None``).

    Raises:
        ValueError: another length, or a level that is not finite and positive.
    """
    if ref is None:
        return np.zeros(0)
    r = np.asarray(ref, dtype=np.float64).reshape(-1)
    if r.shape != (_NL,) or not np.all(np.isfinite(r) & (r > 0.0)):
        raise ValueError(f"noise reference levels {r.tolist()}: expected {_NL} finite "
                         f"positive values, one per feature of {NOISE_LEVELS}")
    return r


def history_features(step: np.ndarray, starts: np.ndarray,
                     noise_ref: np.ndarray | None = None) -> np.ndarray:
    """All :data:`FEATURES` of stored episodes from their per-step features.

    Args:
        step: ``(N, len(STEP_FEATURES))`` float32 (:func:`feature_matrix`), episodes
            one after the other.
        starts: Row offsets of the episodes' first samples (``(E,)`` or ``(E + 1,)``).
        noise_ref: The noise scaling's reference levels (:func:`noise_row`), applied to
            the per-step features first; ``None``: none.

    Returns:
        ``(N, len(FEATURES))`` float32.
    """
    step = np.asarray(step, dtype=np.float32)
    if step.ndim != 2 or step.shape[1] != _F0:
        raise ValueError(f"history_features: step features of shape {step.shape}, expected "
                         f"(N, {_F0})")
    out = np.zeros((step.shape[0], len(FEATURES)), dtype=np.float32)
    out[:, :_F0] = step
    reset = _resets(step.shape[0], starts)
    if noise_ref is not None:
        _noise_rows(out, reset, np.zeros(N_NOISE_STATE), noise_reference(noise_ref),
                    np.zeros((out.shape[0], 0)))
    _history_rows(out, reset, np.zeros(N_HISTORY_STATE))
    return out


class History:
    """The history recursion (after the noise scaling, where ``noise_ref`` is given:
    :func:`noise_row`) for ``n`` envs stepped one sample at a time (the loop)."""

    def __init__(self, n: int = 0, noise_ref: np.ndarray | None = None) -> None:
        self.h = np.zeros((n, N_HISTORY_STATE))
        self.ns = np.zeros((n, N_NOISE_STATE))
        self.noise_ref = None if noise_ref is None else noise_reference(noise_ref)

    def step(self, step: np.ndarray, start: np.ndarray) -> np.ndarray:
        """All :data:`FEATURES` ``(n, F)`` from this sample's per-step features ``(n, F0)``;
        ``start (n,)`` bool: envs at their episode's first sample."""
        step = np.asarray(step, dtype=np.float32)
        n = step.shape[0]
        start = np.asarray(start, dtype=bool)
        if self.h.shape[0] != n:
            self.h = np.zeros((n, N_HISTORY_STATE))
            self.ns = np.zeros((n, N_NOISE_STATE))
            start = np.ones(n, dtype=bool)
        out = np.zeros((n, len(FEATURES)), dtype=np.float32)
        out[:, :_F0] = step
        for j in range(n):
            if self.noise_ref is not None:
                noise_row(out[j], self.ns[j], bool(start[j]), self.noise_ref)
            history_row(out[j], self.h[j], bool(start[j]))
        return out


def invalid_readings(readings: np.ndarray, ranges: tuple[tuple[float, float], ...]
                     ) -> np.ndarray:
    """Readings that are not finite or not strictly inside their sensor's range.

    The FDI's rule 0 (:mod:`baselines.fdi`): such a reading isolates its sensor
    at once, for every method alike.

    Args:
        readings: ``(..., len(SENSORS))`` gap, flux, current readings.
        ranges: ``(lo, hi)`` per sensor.

    Returns:
        bool array of ``readings``' shape.
    """
    r = np.asarray(readings, dtype=np.float64)
    lo = np.array([a for a, _ in ranges])
    hi = np.array([b for _, b in ranges])
    with np.errstate(invalid="ignore"):
        return ~((r > lo) & (r < hi))
