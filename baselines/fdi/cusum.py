"""``cusum-ftc``: the published FTC isolated by CUSUM change tests on the voting FDI's residuals.

The voting FDI (:mod:`baselines.fdi`) confirms a test once a smoothed residual has
stayed above a fixed threshold for a few samples. This detector runs **Page's
two-sided CUSUM** (Page 1954, "Continuous inspection schemes", *Biometrika* 41;
Basseville & Nikiforov 1993, *Detection of Abrupt Changes*, §2.2) on the same
smoothed residuals, so that a small persistent shift accumulates evidence instead of
having to cross the fixed threshold.

**Residuals** (:data:`RESIDUALS`, read from the FDI's state row after its step):
``s_me``, ``s_mc`` (measured-estimated and measured-calculated gap [m]), ``s_u``
(circuit), ``s_ub`` (flux-free circuit) and ``s_ui`` (current-free circuit) [V],
each scaled by its fault-free spread ``sigma`` (the RMS over the validation split's
samples before any onset, after the FDI's start-up window).

**Pre-change mean.** Fault-free, the residuals are not zero-mean: each episode's
track gradient, payload and coil-resistance error leave a standing offset of a few
``sigma`` (measured on val: a CUSUM of the raw residuals with drift 0.25 ``sigma``
reached 2000 ``sigma`` before any fault). The pre-change mean is not known in advance,
so it is estimated online: a reference
``m_k`` per residual, the running mean over the first samples and then an exponential
mean of time constant ``tau_ref`` (gain ``max(1/n, 1 - exp(-dt/tau_ref))``), frozen
while that residual's statistic is above ``h_k / 2`` (a change building up is not
learnt; as the FDI freezes its resistance estimate). The CUSUM tests the innovation
``x = (s - m) / sigma``.

**Statistics** (per residual ``k``, drift ``nu_k >= 0`` in units of ``sigma``)::

    g+_k <- max(0, g+_k + x_k - nu_k)        g-_k <- max(0, g-_k - x_k - nu_k)
    G_k = max(g+_k, g-_k)

both starting at 0 at the episode's start (the gap residuals from the first sample;
the circuit residuals after the FDI's start-up window, over which it holds them at 0).
A test **alarms** while ``G_k > h_k`` (``h_k > 0``, in units of ``sigma``). For a
residual that steps by ``m`` (in ``sigma``) at sample ``k0`` from a settled reference,
the reference moves by ``a m`` at ``k0`` (``a`` its gain there), so ``G`` starts at
``x = (1 - a) m - nu``; where ``h/2 < x`` the reference freezes at once, ``G`` grows by
``x`` a sample and the alarm comes at ``k0 + floor(h / x)``. The tests check this and
the recursion against an independent implementation.

**Decision** (the voting FDI's isolation rules 1 and 2 with the tests replaced, the
same residual signature table, :mod:`baselines.fdi`), per sample while nothing or only
the gap sensor is isolated:

1. circuit test (``s_u``) alarmed -> the flux sensor if ``G_ub < G_ui`` (the
   flux-free residual is the quieter one), else the current sensor, provided that
   quieter statistic is quiet (``<= h / 2``); if it is not, no pair of sensors agrees
   (more than one fault, which the residuals cannot tell apart) and nothing is
   isolated (the voting FDI raises its fail-safe flag there and keeps the
   configuration);
2. otherwise, with nothing isolated, ``s_me`` or ``s_mc`` alarmed -> the gap sensor.

The isolation goes through :func:`baselines.fdi.kernel.isolate_row` (the one rule of an
external isolation: added to the latched set, two sensors raise the fail-safe flag),
and the published reconfiguration and vote run from the next sample on (the FDI runs
with ``external_isolation=True``, as ``clf-ftc``). An invalid reading still isolates
its sensor at once (the FDI's rule 0), and from then on the CUSUM isolates nothing more
in that episode (the residuals then hold values derived from the last valid reading).
``s_ub`` and ``s_ui``'s thresholds (the tuning sets them to the circuit test's) only
serve the ambiguity check and the reference's freeze, and the estimated-calculated
residual ``s_ec`` (an alarm without isolation in the voting FDI) is not used.

**Parameters** (:class:`CusumParams`; the shipped file
``baselines/data/cusum_ftc.json``, with its provenance): ``sigma``, ``nu`` and ``h``
are tuned on the validation split only (``python -m training.fdi tune-cusum``), with
the learned detector's criterion (:func:`training.fdi.decision.tune_rule`): no false
alarm over the validation episodes' fault-free time, then the most faulty episodes
detected with a correct first diagnosis, then the lowest median delay, then the
thresholds raised by a guard factor.

The compiled step :func:`cusum_step` (numba) runs over a batch of FDI rows (the native
vector env's); :func:`cusum_step_reference` is the same in plain Python (the tests
check them bit for bit).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from baselines.controllers import STATE_FIELDS as CTRL_FIELDS
from baselines.controllers import observation_batch
from baselines.fdi.kernel import SENSORS, STATE_INDEX, isolate_row
from baselines.fdi.thresholds import FDIError
from maglev_gym.evaluation import Diagnosis
from maglev_gym.io import write_json
from maglev_gym.params import EMSParams

__all__ = [
    "RESIDUALS",
    "ALARM_TESTS",
    "CUSUM_PATH",
    "CusumError",
    "CusumParams",
    "load_cusum_params",
    "cusum_step",
    "cusum_step_reference",
    "cusum_replay",
    "statistic_max",
    "replay",
    "CusumFTC",
    "cusum_ftc",
]

RESIDUALS: tuple[str, ...] = ("s_me", "s_mc", "s_u", "s_ub", "s_ui")
"""The FDI state columns the CUSUM reads (:data:`baselines.fdi.kernel.STATE_FIELDS`)."""

ALARM_TESTS: tuple[str, ...] = ("s_me", "s_mc", "s_u")
"""Residuals whose alarm isolates (``s_ub``, ``s_ui``: which sensor, and ambiguity)."""

CUSUM_PATH = Path(__file__).resolve().parents[1] / "data" / "cusum_ftc.json"
"""The shipped, val-tuned parameters (with their provenance)."""

_R = len(RESIDUALS)
_I_ME, _I_MC, _I_U, _I_UB, _I_UI = range(_R)
_RES_COLS = np.array([STATE_INDEX[n] for n in RESIDUALS], dtype=np.int64)
_MASK = STATE_INDEX["isolated_mask"]
_M_GAP = 1 << SENSORS.index("gap")
_M_FLUX = 1 << SENSORS.index("flux")
_M_CURRENT = 1 << SENSORS.index("current")

# the CUSUM's own columns after the controller's and the FDI's: g+ (R), g- (R), then
# the isolated set seen after the last CUSUM step and the rule-0 stop flag
CUSUM_FIELDS: tuple[str, ...] = (
    *(f"gp_{n}" for n in RESIDUALS), *(f"gm_{n}" for n in RESIDUALS),
    *(f"ref_{n}" for n in RESIDUALS), "mask_seen", "rule0")
"""Columns of the CUSUM's per-env state (after the controller's and the FDI's)."""
_GP = 0
_GM = _R
_REF = 2 * _R
_NG = 3 * _R  # statistics and references
_SEEN = 3 * _R
_RULE0 = 3 * _R + 1
_STEP = STATE_INDEX["step"]


class CusumError(FDIError):
    """Invalid CUSUM parameters or parameter file (a :class:`~baselines.fdi.FDIError`)."""


def _vector(name: str, v: Any, lo: float, lo_open: bool, unit: str) -> tuple[float, ...]:
    """``v`` as a tuple of :data:`_R` floats in ``(lo, inf)`` (``[lo, inf)`` unless
    ``lo_open``); :class:`CusumError` naming the value and the range otherwise."""
    if isinstance(v, dict):
        missing = [n for n in RESIDUALS if n not in v]
        extra = sorted(set(v) - set(RESIDUALS))
        if missing or extra:
            raise CusumError(f"{name}: needs exactly the residuals {list(RESIDUALS)}, "
                             f"missing {missing}, unknown {extra}")
        v = [v[n] for n in RESIDUALS]
    try:
        vals = [float(x) for x in v]
    except (TypeError, ValueError):
        raise CusumError(f"{name} = {v!r} must be {_R} numbers, one per residual "
                         f"{list(RESIDUALS)}") from None
    if len(vals) != _R:
        raise CusumError(f"{name} = {v!r}: {len(vals)} values, expected {_R} "
                         f"(one per residual {list(RESIDUALS)})")
    rng = f"({lo:g}, inf)" if lo_open else f"[{lo:g}, inf)"
    for n, x in zip(RESIDUALS, vals, strict=True):
        if not math.isfinite(x) or x < lo or (lo_open and x == lo):
            raise CusumError(f"{name}[{n}] = {x!r} {unit} must be finite and in {rng}")
    return tuple(vals)


@dataclass(frozen=True)
class CusumParams:
    """Page's two-sided CUSUM per residual (module docstring).

    Attributes:
        sigma: Fault-free spread of each residual of :data:`RESIDUALS` (RMS over the
            validation split's fault-free time) [m for ``s_me``, ``s_mc``; V for the
            circuit residuals]; > 0.
        nu: Drift (reference value) of each residual's CUSUM [sigma]; >= 0.
        h: Alarm threshold of each residual's CUSUM [sigma]; > 0 (``s_ub``, ``s_ui``:
            the ambiguity check of the decision's rule 1 and the reference's freeze).
        tau_ref: Time constant of the pre-change mean's exponential tracking [s]; > 0.
    """

    sigma: tuple[float, ...]
    nu: tuple[float, ...]
    h: tuple[float, ...]
    tau_ref: float = 1.0
    provenance: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _vector("sigma", self.sigma, 0.0, True,
                                                  "[m or V]"))
        object.__setattr__(self, "nu", _vector("nu", self.nu, 0.0, False, "[sigma]"))
        object.__setattr__(self, "h", _vector("h", self.h, 0.0, True, "[sigma]"))
        t = self.tau_ref
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) \
                or t <= 0:
            raise CusumError(f"tau_ref = {t!r} [s] must be a finite number in (0, inf)")
        object.__setattr__(self, "tau_ref", float(t))

    def arrays(self, dt: float = 1e-3) -> tuple[Any, ...]:
        """The kernel's arguments ``(inv_sigma, nu, h, a_ref, first)``: float64 ``(R,)``
        vectors, the reference's gain ``1 - exp(-dt / tau_ref)`` and ``first (R,)``, the
        sample from which each residual is tested (the circuit residuals after the FDI's
        start-up window, :attr:`~baselines.fdi.FaultTolerantGap.R_LEARN`)."""
        from baselines.fdi.ftc import FaultTolerantGap

        n_learn = float(round(FaultTolerantGap.R_LEARN / dt))
        first = np.array([0.0 if n in ("s_me", "s_mc") else n_learn for n in RESIDUALS])
        return (1.0 / np.array(self.sigma), np.array(self.nu), np.array(self.h),
                1.0 - math.exp(-dt / self.tau_ref), first)

    def to_dict(self) -> dict[str, Any]:
        """JSON form: each vector as ``{residual: value}``, and the provenance."""
        d = asdict(self)
        for k in ("sigma", "nu", "h"):
            d[k] = dict(zip(RESIDUALS, d[k], strict=True))
        d["residuals"] = list(RESIDUALS)
        return d

    def save(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` as JSON (atomic)."""
        write_json(self.to_dict(), path)
        return Path(path)


def load_cusum_params(path: str | Path | None = None) -> CusumParams:
    """The parameters of a file written by :meth:`CusumParams.save` (default: shipped).

    Raises:
        CusumError: missing or unreadable file, or bad values (naming them).
    """
    p = Path(path) if path is not None else CUSUM_PATH
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as exc:
        raise CusumError(f"CUSUM parameter file {str(p)!r}: {exc}") from None
    if not isinstance(d, dict) or any(k not in d for k in ("sigma", "nu", "h")):
        raise CusumError(f"CUSUM parameter file {str(p)!r}: needs 'sigma', 'nu' and 'h'")
    return CusumParams(d["sigma"], d["nu"], d["h"], d.get("tau_ref", 1.0),
                       d.get("provenance", {}))


@njit(cache=True)
def _decide(z, g, k, inv_sigma, nu, h, a_ref, first, mask):  # pragma: no cover - numba
    """One sample ``k`` of one env: update the references and statistics ``g``
    (``(3 R,)``: g+, g-, reference) with the raw residuals ``z`` and return the sensors
    to isolate (bit set) for the isolated set ``mask``."""
    for r in range(_R):
        if k < first[r]:  # not active yet (the circuit tests' start-up window)
            continue
        ref = g[_REF + r]
        n = k - first[r] + 1.0
        a = 1.0 / n if 1.0 / n > a_ref else a_ref
        if max(g[_GP + r], g[_GM + r]) <= 0.5 * h[r]:  # frozen while a change builds up
            ref = ref + a * (z[r] - ref)
            g[_REF + r] = ref
        x = (z[r] - ref) * inv_sigma[r]
        gp = g[_GP + r] + x - nu[r]
        gm = g[_GM + r] - x - nu[r]
        g[_GP + r] = gp if gp > 0.0 else 0.0
        g[_GM + r] = gm if gm > 0.0 else 0.0
    s_u = max(g[_GP + _I_U], g[_GM + _I_U])
    if (mask == 0 or mask == _M_GAP) and s_u > h[_I_U]:
        s_ub = max(g[_GP + _I_UB], g[_GM + _I_UB])
        s_ui = max(g[_GP + _I_UI], g[_GM + _I_UI])
        if s_ub < s_ui:
            return _M_FLUX if s_ub <= 0.5 * h[_I_UB] else 0
        # the quieter pair residual not quiet: no pair of sensors agrees (more than one
        # fault), nothing isolated
        return _M_CURRENT if s_ui <= 0.5 * h[_I_UI] else 0
    if mask == 0 and (max(g[_GP + _I_ME], g[_GM + _I_ME]) > h[_I_ME]
                      or max(g[_GP + _I_MC], g[_GM + _I_MC]) > h[_I_MC]):
        return _M_GAP
    return 0


@njit(cache=True)
def _score(g, h):  # pragma: no cover - numba
    """Detection score: the largest alarm-test statistic over its threshold."""
    best = 0.0
    for r in (_I_ME, _I_MC, _I_U):
        v = max(g[_GP + r], g[_GM + r]) / h[r]
        if v > best:
            best = v
    return best


@njit(cache=True)
def cusum_step(rows, prev, start, gs0, c0, inv_sigma, nu, h, a_ref, first, score
               ):  # pragma: no cover - numba
    """The CUSUM's sample for every env, in place on ``rows (n, m)``, after the FDI's step.

    ``rows``: the state rows after the FDI's step (the FDI's columns from ``gs0``, the
    CUSUM's :data:`CUSUM_FIELDS` from ``c0``); ``prev``: the rows before this sample
    (the CUSUM's columns read from it; ignored where ``start``, which begins from zero
    statistics and an empty isolated set); ``score (n,)`` receives the detection score.
    The isolation is :func:`~baselines.fdi.kernel.isolate_row` on the FDI's columns.
    """
    z = np.empty(_R)
    g = np.empty(_NG)
    for j in range(rows.shape[0]):
        if start[j]:
            for r in range(_NG):
                g[r] = 0.0
            seen = 0
            rule0 = False
        else:
            for r in range(_NG):
                g[r] = prev[j, c0 + r]
            seen = int(prev[j, c0 + _SEEN] + 0.5)
            rule0 = prev[j, c0 + _RULE0] > 0.5
        mask = int(rows[j, gs0 + _MASK] + 0.5)
        if mask != seen:  # the FDI's own rule 0 (an invalid reading) added a sensor
            rule0 = True
        for r in range(_R):
            z[r] = rows[j, gs0 + _RES_COLS[r]]
        k = rows[j, gs0 + _STEP] - 1.0  # the sample the FDI just processed
        bits = _decide(z, g, k, inv_sigma, nu, h, a_ref, first, mask)
        if bits and not rule0:
            isolate_row(rows[j, gs0:], bits)
            mask = int(rows[j, gs0 + _MASK] + 0.5)
        for r in range(_NG):
            rows[j, c0 + r] = g[r]
        rows[j, c0 + _SEEN] = float(mask)
        rows[j, c0 + _RULE0] = 1.0 if rule0 else 0.0
        score[j] = _score(g, h)


def cusum_step_reference(rows: np.ndarray, prev: np.ndarray, start: np.ndarray, gs0: int,
                         c0: int, params: CusumParams, score: np.ndarray,
                         dt: float = 1e-3) -> None:
    """:func:`cusum_step` in plain Python (the reference the tests compare it with)."""
    inv_sigma, nu, h, a_ref, first = params.arrays(dt)
    for j in range(rows.shape[0]):
        if start[j]:
            gp, gm, ref = [0.0] * _R, [0.0] * _R, [0.0] * _R
            seen, rule0 = 0, False
        else:
            gp = [float(prev[j, c0 + _GP + r]) for r in range(_R)]
            gm = [float(prev[j, c0 + _GM + r]) for r in range(_R)]
            ref = [float(prev[j, c0 + _REF + r]) for r in range(_R)]
            seen = int(prev[j, c0 + _SEEN] + 0.5)
            rule0 = bool(prev[j, c0 + _RULE0] > 0.5)
        mask = int(rows[j, gs0 + _MASK] + 0.5)
        rule0 = rule0 or mask != seen
        k = float(rows[j, gs0 + _STEP]) - 1.0
        for r, name in enumerate(RESIDUALS):
            if k < first[r]:
                continue
            zr = float(rows[j, gs0 + STATE_INDEX[name]])
            n = k - float(first[r]) + 1.0
            a = 1.0 / n if 1.0 / n > a_ref else a_ref
            if max(gp[r], gm[r]) <= 0.5 * float(h[r]):
                ref[r] = ref[r] + a * (zr - ref[r])
            x = (zr - ref[r]) * float(inv_sigma[r])
            gp[r] = max(0.0, gp[r] + x - float(nu[r]))
            gm[r] = max(0.0, gm[r] - x - float(nu[r]))
        G = [max(a, b) for a, b in zip(gp, gm, strict=True)]
        bits = 0
        if mask in (0, _M_GAP) and G[_I_U] > h[_I_U]:
            if G[_I_UB] < G[_I_UI]:
                bits = _M_FLUX if G[_I_UB] <= 0.5 * h[_I_UB] else 0
            else:
                bits = _M_CURRENT if G[_I_UI] <= 0.5 * h[_I_UI] else 0
        elif mask == 0 and (G[_I_ME] > h[_I_ME] or G[_I_MC] > h[_I_MC]):
            bits = _M_GAP
        if bits and not rule0:
            isolate_row(rows[j, gs0:], bits)
            mask = int(rows[j, gs0 + _MASK] + 0.5)
        rows[j, c0 + _GP:c0 + _GP + _R] = gp
        rows[j, c0 + _GM:c0 + _GM + _R] = gm
        rows[j, c0 + _REF:c0 + _REF + _R] = ref
        rows[j, c0 + _SEEN] = float(mask)
        rows[j, c0 + _RULE0] = 1.0 if rule0 else 0.0
        score[j] = max(G[r] / h[r] for r in (_I_ME, _I_MC, _I_U))


@njit(cache=True)
def _replay_kernel(res, inv_sigma, nu, h, a_ref, first, iso_bits, iso_step
                   ):  # pragma: no cover - numba
    """CUSUM and decision over stored residual traces ``res (T, E, R)`` with nothing
    isolated by anything else: per env the first isolation's sample and bits
    (``iso_step (E,)``: -1 none; ``iso_bits (E,)``)."""
    T, E = res.shape[0], res.shape[1]
    g = np.empty(_NG)
    for e in range(E):
        for r in range(_NG):
            g[r] = 0.0
        iso_bits[e] = 0
        iso_step[e] = -1
        for t in range(T):
            bits = _decide(res[t, e], g, float(t), inv_sigma, nu, h, a_ref, first, 0)
            if bits:
                iso_bits[e] = bits
                iso_step[e] = t
                break


def cusum_replay(residuals: np.ndarray, params: CusumParams, dt: float = 1e-3
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The first isolation of each episode from stored residual traces (fast tuning path).

    With nothing isolated before, the FDI's residuals do not depend on the detector, so
    up to the first isolation this equals the loop's :func:`cusum_step` on the same
    readings (tested); what comes after (a second isolation) is not computed.

    Args:
        residuals: ``(T, E, len(RESIDUALS))`` float64 raw residuals (the FDI's columns).
        params: The CUSUM.

    Returns:
        ``(step (E,) int64, -1 none; bits (E,) int64)``.
    """
    res = np.ascontiguousarray(residuals, dtype=np.float64)
    if res.ndim != 3 or res.shape[2] != _R:
        raise CusumError(f"residuals must have shape (T, E, {_R}), got {res.shape}")
    E = res.shape[1]
    first = np.zeros(E, dtype=np.int64)
    step = np.zeros(E, dtype=np.int64)
    _replay_kernel(res, *params.arrays(dt), first, step)
    return step, first


@njit(cache=True)
def _stat_max_kernel(res, inv_sigma, nu, h, a_ref, first, sel, best):  # pragma: no cover
    """Per residual, the largest ``max(g+, g-)`` over the samples where ``sel (T, E)``."""
    T, E = res.shape[0], res.shape[1]
    g = np.empty(_NG)
    for e in range(E):
        for r in range(_NG):
            g[r] = 0.0
        for t in range(T):
            _decide(res[t, e], g, float(t), inv_sigma, nu, h, a_ref, first, 7)
            if sel[t, e]:
                for r in range(_R):
                    v = max(g[_GP + r], g[_GM + r])
                    if v > best[r]:
                        best[r] = v


def statistic_max(residuals: np.ndarray, select: np.ndarray, params: CusumParams,
                  dt: float = 1e-3) -> np.ndarray:
    """Per residual, the largest statistic ``max(g+, g-)`` over the samples ``select``
    (``(T, E)`` bool) of the traces ``residuals (T, E, R)``, nothing isolated."""
    res = np.ascontiguousarray(residuals, dtype=np.float64)
    sel = np.ascontiguousarray(select, dtype=np.bool_)
    if res.ndim != 3 or res.shape[2] != _R or sel.shape != res.shape[:2]:
        raise CusumError(f"residuals (T, E, {_R}) and select (T, E), got {res.shape}, "
                         f"{sel.shape}")
    best = np.zeros(_R)
    _stat_max_kernel(res, *params.arrays(dt), sel, best)
    return best


_U_PREV = CTRL_FIELDS.index("u_prev")
_N_CTRL = len(CTRL_FIELDS)  # the FDI's rows follow the controller's own columns


class CusumFTC:
    """``paper-ftc`` with its isolation from the CUSUM tests (module docstring).

    A :class:`~maglev_gym.evaluation.Policy` (batched ``predict``: the native vector
    env's), ``Diagnoser`` (the FDI's alarm and isolated set; fault type unknown) and
    ``SignalProvider`` (the FDI's signals and ``cusum_score``, the largest alarm-test
    statistic over its threshold).

    Args:
        params: :class:`CusumParams` or a parameter file (default: the shipped one).
        env_params: Plant parameters the controller and the FDI assume.
        dt: Control period [s].
    """

    def __init__(self, params: CusumParams | str | Path | None = None,
                 env_params: EMSParams | None = None, dt: float = 1e-3) -> None:
        from baselines.fdi.ftc import paper_ftc

        self.cusum = params if isinstance(params, CusumParams) else load_cusum_params(params)
        self._args = self.cusum.arrays(dt)
        self.ctrl = paper_ftc(env_params, dt, external_isolation=True)
        self.fdi = self.ctrl.fdi
        self.params = self.ctrl.params
        prov = self.cusum.provenance or {}
        self.trained_by = (f"Page's two-sided CUSUM on the voting FDI's residuals, "
                           f"{prov.get('produced_by', 'parameters given')}; cascade: "
                           f"{self.ctrl.trained_by}")
        self.card = {"policy": "paper-ftc with CUSUM isolation", **prov}
        self._nc = self.ctrl.n_states
        self.n_states = self._nc + len(CUSUM_FIELDS)
        self._state: np.ndarray | None = None
        self._score: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the stored state."""
        self._state = None
        self._score = None
        self.ctrl.reset()

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Rows at the operating point, zero statistics, ``(n_envs, n_states)``."""
        st = np.zeros((int(n_envs), self.n_states))
        st[:, : self._nc] = self.ctrl.initial_state(n_envs)
        return st

    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Action ``(n, 1)`` (or ``(1,)``) and the new state (see :class:`Policy`)."""
        obs2, single = observation_batch(observation, 3, "[gap, flux, current]")
        n = obs2.shape[0]
        st = self._state if state is None else np.asarray(state, dtype=np.float64)
        if st is None or st.shape != (n, self.n_states):
            st = self.initial_state(n)
            start = np.ones(n, dtype=bool)
        else:
            start = (np.zeros(n, dtype=bool) if episode_start is None
                     else np.asarray(episode_start, dtype=bool).reshape(n))
        action, cs = self.ctrl.predict(obs2, st[:, : self._nc], start)
        new = np.empty((n, self.n_states))
        new[:, : self._nc] = cs
        sc = self._score
        if sc is None or sc.shape[0] != n:
            sc = self._score = np.empty(n)
        cusum_step(new, st, start, _N_CTRL, self._nc, *self._args, sc)
        self._state = new
        return (action[0] if single else action), new

    def _rows(self, state: np.ndarray | None) -> np.ndarray:
        st = self._state if state is None else np.atleast_2d(np.asarray(state, dtype=float))
        if st is None:
            raise CusumError("no state yet: call predict() first or pass state")
        if st.shape[1] != self.n_states:
            raise CusumError(f"state must have {self.n_states} columns, got shape {st.shape}")
        return st

    def gap_source_state(self, state: np.ndarray | None = None) -> np.ndarray:
        """The FDI's rows of ``state`` (default: the last returned), a view."""
        return self._rows(state)[:, _N_CTRL: self._nc]

    def statistics(self, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """``{residual: G = max(g+, g-)}`` [sigma], each ``(n,)``."""
        st = self._rows(state)[:, self._nc:]
        return {r: np.maximum(st[:, _GP + k], st[:, _GM + k]) for k, r in enumerate(RESIDUALS)}

    def diagnosis(self, state: np.ndarray | None = None) -> Diagnosis:
        """The FDI's alarm, first isolated sensor and set (fault type unknown)."""
        return self.fdi.diagnosis(self.gap_source_state(state))

    def signals(self, state: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """The FDI's signals and ``cusum_score`` of the last sample."""
        st = self._rows(state)
        out = self.fdi.signals(st[:, _N_CTRL: self._nc])
        h = self._args[2]
        stats = self.statistics(st)
        out["cusum_score"] = np.max(np.stack([stats[r] / h[RESIDUALS.index(r)]
                                              for r in ALARM_TESTS]), axis=0)
        return out


def cusum_ftc(env_params: Any = None, dt: float = 1e-3, params: Any = None) -> CusumFTC:
    """The registry's ``cusum-ftc`` (the shipped parameters) or ``cusum-ftc:<file>``."""
    return CusumFTC(params, env_params, dt)


def replay(obs: np.ndarray, u_prev: np.ndarray, params: CusumParams | None,
           dt: float = 1e-3, residuals: bool = False) -> dict[str, np.ndarray]:
    """The FDI (``external_isolation=True``) and the CUSUM over stored readings, batched.

    Open loop: the readings and applied voltages are those of the stored episodes (the
    offline evaluation's replay, as the voting FDI's in :mod:`training.fdi.evaluate`).

    Args:
        obs: ``(T, E, 3)`` readings ``[gap, flux, current]`` per sample and episode.
        u_prev: ``(T, E)`` voltage applied over the last period [V].
        params: The CUSUM, or ``None``: the FDI alone (nothing isolated but by rule 0).
        dt: Control period [s].
        residuals: Also return the raw residual traces.

    Returns:
        ``{"isolated" (T, E, S) bool, "score" (T, E)}`` (and ``"residuals"``
        ``(T, E, R)``).
    """
    from baselines.fdi.ftc import FaultTolerantGap

    obs = np.asarray(obs, dtype=np.float64)
    u = np.asarray(u_prev, dtype=np.float64)
    if obs.ndim != 3 or obs.shape[2] != 3 or u.shape != obs.shape[:2]:
        raise CusumError(f"obs must be (T, E, 3) and u_prev (T, E), got {obs.shape}, "
                         f"{u.shape}")
    T, E = obs.shape[:2]
    fdi = FaultTolerantGap(dt=dt, external_isolation=True)
    nf = fdi.n_states
    rows = np.zeros((E, nf + len(CUSUM_FIELDS)))
    rows[:, :nf] = fdi.initial_state(E)
    prev = rows.copy()
    out = np.empty((E, 2))
    iso = np.zeros((T, E, len(SENSORS)), dtype=bool)
    score = np.zeros((T, E))
    res = np.zeros((T, E, _R)) if residuals else None
    sc = np.zeros(E)
    start = np.ones(E, dtype=bool)
    args = params.arrays(dt) if params is not None else None
    bits = 1 << np.arange(len(SENSORS))
    for k in range(T):
        fdi.step_into(np.ascontiguousarray(obs[k]), np.ascontiguousarray(u[k]), rows[:, :nf],
                      out)
        if res is not None:
            res[k] = rows[:, _RES_COLS]
        if args is not None:
            cusum_step(rows, prev, start, 0, nf, *args, sc)
            score[k] = sc
        iso[k] = (np.rint(rows[:, _MASK]).astype(np.int64)[:, None] & bits) != 0
        prev, rows = rows, prev
        rows[:] = prev
        start[:] = False
    ret = {"isolated": iso, "score": score}
    if res is not None:
        ret["residuals"] = res
    return ret
