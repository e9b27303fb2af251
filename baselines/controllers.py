"""Classical cascade controller of the source (docs/model.md §8.1), running: the policy.

The gains, the discretisation coefficients of the PA and PI sections and the
gains files live in :mod:`baselines.gains` (what the analysis and the tuners
need); this module re-exports every name of it and adds the controller that
runs them. Structure and discretisation: :mod:`baselines.gains`. With
observation ``y_k`` taken at the end of period ``k`` the voltage ``u_k`` is
computed at once (no computation delay) and held over the next period (the
env's zero-order hold).

**Anti-windup.** Conditional integration (clamping): when the voltage
demanded is outside the range the coil can get (``u_o +/- u_span`` and the
amplifier limits ``params.u_min``, ``params.u_max``) and the flux error would
drive it further out, the integrator is frozen for that step. This keeps the
PI from winding up while a failed gap sensor (or a large disturbance) holds the
action at a limit. ``anti_windup="none"`` disables it (pure linear controller).

**Policy interface.** :class:`~maglev_gym.evaluation.Policy` (the
benchmark's) mirrors stable-baselines3's
``predict(observation, state, episode_start, deterministic) -> (action, state)``;
one controller object serves a batch of envs, the per-env controller states
travelling in ``state`` (shape ``(n_envs, n_states)``: the controller's own
columns :data:`STATE_FIELDS`, then the gap source's).

**Gap source.** The gap fed to the outer loop comes from a pluggable
:class:`GapSource` (:mod:`baselines.gap_source`, re-exported here; default: the
gap sensor, ``obs[..., 0]``). A :class:`FluxGapSource` also supplies the flux
for the inner loop and advances its state rows in place;
``ClassicalController(..., source_flux=True)`` uses both. The fault-tolerant
variant (Kalman estimate + analytic redundancy + voting, :mod:`baselines.fdi`)
is one.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from baselines.gains import (
    DISCRETISATIONS,
    GAIN_FIELDS,
    GAIN_UNITS,
    PAPER_GAINS,
    ClassicalGains,
    ControllerCoefficients,
    ControllerError,
    as_gains_array,
    check_dt,
    continuous_coefficients,
    design_trained_by,
    discrete_coefficients,
    load_gains,
    pa_tf,
    pi_tf,
)
from baselines.gap_source import FluxGapSource, GapSource, MeasuredGap
from maglev_gym.evaluation import Policy, as_observation
from maglev_gym.params import EMSParams

__all__ = [
    "GAIN_FIELDS",
    "GAIN_UNITS",
    "DISCRETISATIONS",
    "ControllerError",
    "ClassicalGains",
    "PAPER_GAINS",
    "ControllerCoefficients",
    "as_gains_array",
    "continuous_coefficients",
    "discrete_coefficients",
    "pa_tf",
    "pi_tf",
    "load_gains",
    "Policy",
    "GapSource",
    "FluxGapSource",
    "MeasuredGap",
    "ClassicalController",
    "STATE_FIELDS",
    "COEF_FIELDS",
    "INTEGRAL_STATE_EXTRA",
    "INTEGRAL_COEF_EXTRA",
    "cascade_step",
    "load_controller",
    "observation_batch",
]

ANTI_WINDUP: tuple[str, ...] = ("clamp", "none")

STATE_FIELDS: tuple[str, ...] = ("x_a", "x_i", "u_prev")
"""The controller's own columns of a state row (PA state, PI state, absolute voltage
applied [V]); the gap source's columns follow."""

COEF_FIELDS: tuple[str, ...] = (
    "G_o", "B_o", "u_o", "u_span", "v_lo", "v_hi", "clamp",
    "a_A", "a_B", "a_C", "a_D", "p_A", "p_B", "p_C", "p_D",
)
"""Entries of the compiled step's coefficient vector: operating point, voltage per
unit action, voltage deviation limits, anti-windup on (1.0) / off (0.0), then the
discrete section coefficients (:func:`~baselines.gains.discrete_coefficients`)."""

INTEGRAL_STATE_EXTRA: tuple[str, ...] = ("x_g", "fresh")
"""The integral variant's columns after :data:`STATE_FIELDS`: the gap integrator ``x_g``
[m s] and ``fresh`` (1.0 until the first step of an episode: bumpless start)."""

INTEGRAL_COEF_EXTRA: tuple[str, ...] = (
    "q_A", "q_B", "q_C", "q_D", "b_int_max", "bumpless", "R", "I_o")
"""The integral variant's coefficients after :data:`COEF_FIELDS`: the gap integrator's
section, its output limit [T], bumpless start on (1.0) / off, and the coil resistance
[ohm] and current [A] it uses."""

_SECTION_COEFS = COEF_FIELDS[COEF_FIELDS.index("a_A"):]

_OBS_GAP = 0  # observation columns [gap, flux, ...] (and the step input [gap, flux])
_OBS_FLUX = 1

_N_OWN = len(STATE_FIELDS)
_X_A = STATE_FIELDS.index("x_a")
_X_I = STATE_FIELDS.index("x_i")
_U_PREV = STATE_FIELDS.index("u_prev")
_X_G = len(STATE_FIELDS) + INTEGRAL_STATE_EXTRA.index("x_g")
_X_FRESH = len(STATE_FIELDS) + INTEGRAL_STATE_EXTRA.index("fresh")

_C_GO = COEF_FIELDS.index("G_o")
_C_BO = COEF_FIELDS.index("B_o")
_C_UO = COEF_FIELDS.index("u_o")
_C_SPAN = COEF_FIELDS.index("u_span")
_C_VLO = COEF_FIELDS.index("v_lo")
_C_VHI = COEF_FIELDS.index("v_hi")
_C_CLAMP = COEF_FIELDS.index("clamp")
_C_AA = COEF_FIELDS.index("a_A")
_C_AB = COEF_FIELDS.index("a_B")
_C_AC = COEF_FIELDS.index("a_C")
_C_AD = COEF_FIELDS.index("a_D")
_C_PA = COEF_FIELDS.index("p_A")
_C_PB = COEF_FIELDS.index("p_B")
_C_PC = COEF_FIELDS.index("p_C")
_C_PD = COEF_FIELDS.index("p_D")
_CI = {n: i for i, n in enumerate(COEF_FIELDS + INTEGRAL_COEF_EXTRA)}
_C_QA, _C_QB, _C_QC, _C_QD = _CI["q_A"], _CI["q_B"], _CI["q_C"], _CI["q_D"]
_C_BINT, _C_BUMP, _C_R = _CI["b_int_max"], _CI["bumpless"], _CI["R"]


def observation_batch(observation: Any, min_dim: int, names: str) -> tuple[np.ndarray, bool]:
    """``(obs (n_envs, obs_dim) float64, single)`` from one observation or a batch.

    Raises:
        ObservationError: not real numbers (strings, object arrays;
            :func:`maglev_gym.evaluation.interfaces.as_observation`).
        ControllerError: not of shape ``(obs_dim,)`` or ``(n_envs, obs_dim)`` with
            ``obs_dim >= min_dim`` (``names`` says what the columns are).
    """
    obs = as_observation(observation)
    single = obs.ndim == 1
    obs2 = obs.reshape(1, -1) if single else obs
    if obs2.ndim != 2 or obs2.shape[1] < min_dim:
        raise ControllerError(
            f"observation must have shape (obs_dim>={min_dim},) or (n_envs, obs_dim>={min_dim})"
            f" {names}, got {obs.shape}"
        )
    return obs2, single


# --------------------------------------------------------------------------- kernel
@njit(cache=True)
def cascade_step(obs, gap, use_gap, cur, state, coef, out, integral):  # pragma: no cover
    """One control step of the cascade for each env (in place on ``state``; action into
    ``out``), with or without integral action on the gap (``integral``).

    ``coef``: :data:`COEF_FIELDS` (then, with ``integral``, :data:`INTEGRAL_COEF_EXTRA`);
    ``state`` columns: :data:`STATE_FIELDS` (then, with ``integral``,
    :data:`INTEGRAL_STATE_EXTRA`; a gap source's columns follow, untouched). The flux is
    ``obs[:, 1]``, the gap ``gap`` if ``use_gap`` else ``obs[:, 0]``; ``cur``: the
    current readings [A], read by the integral variant's bumpless start only.
    """
    G_o = coef[_C_GO]
    B_o = coef[_C_BO]
    u_o = coef[_C_UO]
    u_span = coef[_C_SPAN]
    v_lo = coef[_C_VLO]
    v_hi = coef[_C_VHI]
    clamp = coef[_C_CLAMP] > 0.5
    q_c = coef[_C_QC] if integral else 0.0
    b_int = coef[_C_BINT] if integral else 0.0
    for j in range(obs.shape[0]):
        g = (gap[j] if use_gap else obs[j, _OBS_GAP]) - G_o
        b = obs[j, _OBS_FLUX] - B_o
        if integral and state[j, _X_FRESH] > 0.5:
            state[j, _X_FRESH] = 0.0
            if coef[_C_BUMP] > 0.5 and g == g and b == b and cur[j] == cur[j]:
                # bumpless start: integrators at the values that hold the first reading
                # (flux reference = flux read, voltage = the one that holds the current read)
                if q_c > 0.0:
                    xg0 = (b - coef[_C_AD] * g - coef[_C_QD] * g) / q_c
                    lim = b_int / q_c
                    state[j, _X_G] = min(max(xg0, -lim), lim)
                state[j, _X_I] = (coef[_C_R] * cur[j] - u_o) / coef[_C_PC]
        x_a = state[j, _X_A]
        x_i = state[j, _X_I]
        b_ref = coef[_C_AC] * x_a + coef[_C_AD] * g
        x_g = 0.0
        if integral:
            x_g = state[j, _X_G]
            b_ref = b_ref + (q_c * x_g + coef[_C_QD] * g)
        e = b_ref - b
        v = coef[_C_PC] * x_i + coef[_C_PD] * e
        v_sat = v
        if v_sat > v_hi:
            v_sat = v_hi
        elif v_sat < v_lo:
            v_sat = v_lo
        if not (v != v):  # finite-safe (NaN obs keep the state)
            state[j, _X_A] = coef[_C_AA] * x_a + coef[_C_AB] * g
            # conditional integration: no integrator winds further into a saturation
            if not (clamp and ((v > v_hi and e > 0.0) or (v < v_lo and e < 0.0))):
                state[j, _X_I] = coef[_C_PA] * x_i + coef[_C_PB] * e
            if integral and not (clamp and ((v > v_hi and g > 0.0) or (v < v_lo and g < 0.0))):
                xg = coef[_C_QA] * x_g + coef[_C_QB] * g
                if q_c > 0.0:
                    lim = b_int / q_c
                    if xg > lim:
                        xg = lim
                    elif xg < -lim:
                        xg = -lim
                state[j, _X_G] = xg
        a = v_sat / u_span
        if a > 1.0:
            a = 1.0
        elif a < -1.0:
            a = -1.0
        elif a != a:
            a = 0.0
        out[j, 0] = a
        state[j, _U_PREV] = u_o + u_span * a
    return out


class ClassicalController:
    """Discrete cascade PA + PI controller implementing :class:`Policy`.

    Args:
        gains: Controller gains.
        params: Plant parameters (operating point ``G_o``, ``B_o``, ``u_o`` and
            amplifier limits ``u_min``, ``u_max``).
        dt: Control period [s] (the env's ``dt``).
        u_span: Voltage per unit action [V] (``u = u_o + u_span * a``).
        gap_source: Gap signal for the outer loop (default :class:`MeasuredGap`).
        method: Discretisation, ``"tustin"`` (default) or ``"zoh"``.
        anti_windup: ``"clamp"`` (conditional integration, default) or ``"none"``.
        source_flux: Feed the inner loop the gap source's flux in place of the
            flux reading (``gap_source`` must be a :class:`FluxGapSource`; the
            observation then needs its ``obs_columns``). Default False.

    State layout per env: ``[x_a, x_i, u_prev, *gap_source_state]``.

    ``predict(obs)`` with ``state=None`` uses (and updates) the controller's own
    stored state, so the usual ``action, _ = policy.predict(obs)`` loop works;
    pass ``state`` explicitly to run several independent episodes with one
    object. ``episode_start[j]`` true resets env ``j``'s state before acting.
    """

    def __init__(
        self,
        gains: ClassicalGains = PAPER_GAINS,
        params: EMSParams | None = None,
        dt: float = 1e-3,
        u_span: float = 300.0,
        gap_source: GapSource | None = None,
        method: str = "tustin",
        anti_windup: str = "clamp",
        source_flux: bool = False,
    ) -> None:
        if not isinstance(gains, ClassicalGains):
            raise ControllerError(f"gains must be ClassicalGains, got {type(gains).__name__}")
        check_dt(dt)
        if not (isinstance(u_span, (int, float)) and math.isfinite(u_span) and u_span > 0):
            raise ControllerError(f"u_span = {u_span!r} V must be finite and > 0")
        if anti_windup not in ANTI_WINDUP:
            raise ControllerError(f"anti_windup {anti_windup!r} unknown; allowed: {ANTI_WINDUP}")
        if source_flux and not isinstance(gap_source, FluxGapSource):
            raise ControllerError(
                f"source_flux=True needs a FluxGapSource, got {type(gap_source).__name__}"
            )
        self.gains = gains
        self.params = params or EMSParams()
        self.dt = float(dt)
        self.u_span = float(u_span)
        self.method = method
        self.anti_windup = anti_windup
        self.gap_source: GapSource = gap_source if gap_source is not None else MeasuredGap()
        self.source_flux = bool(source_flux)
        c = discrete_coefficients(gains, self.dt, method)
        p = self.params
        coef = {
            "G_o": p.G_o, "B_o": p.B_o, "u_o": p.u_o, "u_span": self.u_span,
            "v_lo": max(-self.u_span, p.u_min - p.u_o), "v_hi": min(self.u_span, p.u_max - p.u_o),
            "clamp": 1.0 if anti_windup == "clamp" else 0.0,
        } | {n: float(c[n][0]) for n in _SECTION_COEFS}
        self._coef = np.array([coef[n] for n in COEF_FIELDS])
        if self.source_flux:
            cols = tuple(self.gap_source.obs_columns)
            self._obs_min, self._obs_names = len(cols), "[" + ", ".join(cols) + "]"
        else:
            self._obs_min, self._obs_names = 2, "[gap, flux, ...]"
        self._default_gap = isinstance(self.gap_source, MeasuredGap)
        self._n_states = _N_OWN + int(self.gap_source.n_states)
        self._empty = np.zeros(1)
        self._state: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    @property
    def step_coefficients(self) -> np.ndarray:
        """The coefficient vector :func:`cascade_step` takes (:data:`COEF_FIELDS`; read-only:
        a compiled loop that calls the kernel itself, e.g. :mod:`training.fdi.fused`)."""
        v = self._coef.view()
        v.flags.writeable = False
        return v

    @property
    def n_states(self) -> int:
        """State entries per env."""
        return self._n_states

    def _next_state(self, n: int, state: np.ndarray | None,
                    episode_start: np.ndarray | None) -> np.ndarray:
        """A fresh copy of the state to update: ``state`` (or the stored one), with
        the ``episode_start`` rows reset; the initial state if there is none for ``n`` envs.

        Raises:
            ControllerError: ``state`` has the wrong shape, or ``episode_start``
                is not ``None`` or one flag (bool or number) per env.
        """
        if episode_start is not None:
            es = np.asarray(episode_start)
            if es.size != n or es.dtype.kind not in "biuf":
                raise ControllerError(
                    f"episode_start must be None or {n} bool(s), one per env, got "
                    f"{es.size} of dtype {es.dtype}")
        if state is None:
            state = self._state
        if state is None or state.shape[0] != n:
            return self.initial_state(n)
        if state.shape != (n, self._n_states):
            raise ControllerError(
                f"state must have shape ({n}, {self._n_states}), got {state.shape}"
            )
        new = np.array(state, dtype=np.float64, copy=True)
        if episode_start is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            k = np.count_nonzero(mask)  # much cheaper than mask.any() on tiny arrays
            if k:
                new[mask] = self.initial_state(k)
        return new

    def initial_state(self, n_envs: int = 1) -> np.ndarray:
        """Initial state (operating point; ``u_prev = u_o``), shape ``(n_envs, n_states)``."""
        s = np.zeros((n_envs, self.n_states))
        s[:, _U_PREV] = self.params.u_o
        if self.gap_source.n_states:
            s[:, _N_OWN:] = self.gap_source.initial_state(n_envs)
        return s

    def gap_source_state(self, state: np.ndarray | None = None) -> np.ndarray:
        """The gap source's columns of ``state`` (default: the state of the last
        ``predict``), shape ``(n_envs, gap_source.n_states)``.

        Raises:
            ControllerError: no state yet, or ``state`` has the wrong number of columns.
        """
        st = self._state if state is None else state
        if st is None:
            raise ControllerError("no state yet: call predict() first or pass state")
        st = np.atleast_2d(np.asarray(st, dtype=np.float64))
        if st.shape[1] != self.n_states:
            raise ControllerError(f"state must have {self.n_states} columns, got {st.shape}")
        return st[:, _N_OWN:]

    def reset(self) -> None:
        """Forget the stored state (next ``predict`` without state starts afresh)."""
        self._state = None

    # ---------------------------------------------------------------- predict
    def predict(
        self,
        observation: np.ndarray,
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Action for ``observation`` (see :class:`Policy`).

        Args:
            observation: ``(obs_dim,)`` or ``(n_envs, obs_dim)``:
                ``[gap (m), flux (T), current (A), ...]`` (with ``source_flux``:
                at least the gap source's ``obs_columns``).
            state: ``(n_envs, n_states)`` or None (use the stored state).
            episode_start: Bool ``(n_envs,)``; true rows are reset first.
            deterministic: Ignored (the controller is deterministic).

        Returns:
            ``(action, state)``: action ``(1,)`` or ``(n_envs, 1)`` in [-1, 1];
            the new state (a fresh array, also stored).
        """
        obs2, single = observation_batch(observation, self._obs_min, self._obs_names)
        n = obs2.shape[0]
        new = self._next_state(n, state, episode_start)
        if self._default_gap:
            gap = self._empty
            use_gap = False
        elif self.source_flux:  # the source writes the step's input [gap, flux]
            ctrl_obs = np.empty((n, 2))
            self.gap_source.step_into(obs2, new[:, _U_PREV], new[:, _N_OWN:], ctrl_obs)
            obs2 = ctrl_obs
            gap = self._empty
            use_gap = False
        else:
            gap, gs = self.gap_source(obs2, new[:, _U_PREV], new[:, _N_OWN:])
            new[:, _N_OWN:] = gs
            gap = np.ascontiguousarray(gap, dtype=np.float64).reshape(-1)
            use_gap = True
        out = np.empty((n, 1))
        cascade_step(obs2, gap, use_gap, self._empty, new, self._coef, out, False)
        self._state = new
        return (out[0] if single else out), new

    # ------------------------------------------------------------------ misc
    def __repr__(self) -> str:
        return (
            f"ClassicalController({self.gains}, dt={self.dt}, method={self.method!r}, "
            f"anti_windup={self.anti_windup!r}, gap_source={type(self.gap_source).__name__})"
        )


def load_controller(name_or_path: str | Path, **kwargs: Any) -> ClassicalController:
    """Build a classical controller by name or from a JSON file.

    Args:
        name_or_path: ``"paper"`` (the source's controller, :data:`PAPER_GAINS`)
            or a path to a JSON file ``{"gains": {"G_i": .., "t_i": .., "G_p": ..,
            "k": .., "tau": ..}, ...}`` (other top-level keys are ignored;
            :func:`~baselines.gains.load_gains`).
        **kwargs: Passed to :class:`ClassicalController` (``params``, ``dt``, ...).

    Raises:
        ControllerError: unknown name, missing/unreadable file or bad gains.
    """
    ctrl = ClassicalController(load_gains(name_or_path), **kwargs)
    ctrl.trained_by = design_trained_by(name_or_path)
    return ctrl
