"""Classical cascade controller of the source (spec section 7) and the policy interface.

Structure (SI units, deviations from the operating point):

* outer gap loop, phase advance (PA):
  ``b_ref - B_o = G_p (k tau s + 1)/(tau s + 1) * (gap - G_o)``;
* inner flux loop, PI:
  ``u - u_o = G_i (t_i s + 1)/(t_i s) * (b_ref - b)``.

**Discretisation.** The controller runs at the env's control period ``dt``. The
default is **Tustin** (bilinear, no prewarping) for both sections; ``"zoh"``
(zero-order hold on the controller's input, i.e. exact discretisation of each
section's state space: forward-Euler integrator for the PI) is available.
Each section is a one-state discrete state space whose coefficients come from
:func:`discrete_coefficients`; the linear analysis (:mod:`baselines.analysis`)
uses the very same coefficients, so the analysed and the running controller
are identical. With observation ``y_k`` taken at the end of period ``k`` the
voltage ``u_k`` is computed at once (no computation delay) and held over the
next period (the env's zero-order hold).

PA section (state ``x_a``, input ``g = gap - G_o``, output ``b_ref - B_o``)::

    x_a[k+1] = a_A x_a[k] + a_B g[k]
    b_ref[k] = a_C x_a[k] + a_D g[k]

PI section (state ``x_i``, integral of the flux error ``e = b_ref - b``)::

    x_i[k+1] = x_i[k] + dt e[k]                (integration, see anti-windup)
    u[k] - u_o = p_C x_i[k] + p_D e[k]

**Anti-windup.** Conditional integration (clamping): when the voltage
demanded is outside the range the coil can get (``u_o +/- u_span`` and the
amplifier limits ``params.u_min``, ``params.u_max``) and the flux error would
drive it further out, the integrator is frozen for that step. This keeps the
PI from winding up while a failed gap sensor (or a large disturbance) holds the
action at a limit. ``anti_windup="none"`` disables it (pure linear controller).

**Policy interface.** :class:`~maglev_gym.evaluation.interfaces.Policy` (the
benchmark's) mirrors stable-baselines3's
``predict(observation, state, episode_start, deterministic) -> (action, state)``;
one controller object serves a batch of envs, the per-env controller states
travelling in ``state`` (shape ``(n_envs, n_states)``).

**Gap source.** The gap fed to the outer loop comes from a pluggable
:class:`GapSource` (default: the gap sensor, ``obs[..., 0]``). The
fault-tolerant variant (Kalman estimate + analytic redundancy + voting,
:mod:`baselines.fdi`) implements the same protocol.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit

from maglev_gym.evaluation.interfaces import Policy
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
    "Policy",
    "GapSource",
    "MeasuredGap",
    "ClassicalController",
    "load_controller",
    "observation_batch",
]

GAIN_FIELDS: tuple[str, ...] = ("G_i", "t_i", "G_p", "k", "tau")
"""Order of the decision vector ``[G_i, t_i, G_p, k, tau]`` used by batched functions."""

GAIN_UNITS: dict[str, str] = {"G_i": "V/T", "t_i": "s", "G_p": "T/m", "k": "-", "tau": "s"}

DISCRETISATIONS: tuple[str, ...] = ("tustin", "zoh")

ANTI_WINDUP: tuple[str, ...] = ("clamp", "none")


class ControllerError(ValueError):
    """Invalid controller gains, configuration or controller file."""


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class ClassicalGains:
    """Gains of the cascade PA + PI controller (spec section 7).

    Attributes:
        G_i: PI gain [V/T] (> 0).
        t_i: PI integral time [s] (> 0).
        G_p: Phase-advance gain [T/m] (> 0).
        k: Advance ratio [-] (> 0; lead for k > 1).
        tau: Phase-advance pole time constant [s] (> 0).
    """

    G_i: float
    t_i: float
    G_p: float
    k: float
    tau: float

    def __post_init__(self) -> None:
        for name in GAIN_FIELDS:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
                raise ControllerError(f"ClassicalGains.{name} must be a number, got {v!r}")
            v = float(v)
            if not (math.isfinite(v) and v > 0):
                raise ControllerError(
                    f"ClassicalGains.{name} = {v!r} [{GAIN_UNITS[name]}] must be finite and > 0"
                )
            object.__setattr__(self, name, v)

    def as_array(self) -> np.ndarray:
        """Decision vector ``[G_i, t_i, G_p, k, tau]``, shape (5,)."""
        return np.array([getattr(self, n) for n in GAIN_FIELDS])

    @classmethod
    def from_array(cls, x: Any) -> ClassicalGains:
        """Build from a length-5 vector in :data:`GAIN_FIELDS` order."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (5,):
            raise ControllerError(f"gain vector must have 5 entries {GAIN_FIELDS}, got {x.shape}")
        return cls(*map(float, x))

    def to_dict(self) -> dict[str, float]:
        """``{field: value}``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ClassicalGains:
        """Build from a dict with exactly the keys of :data:`GAIN_FIELDS`."""
        if not isinstance(data, dict):
            raise ControllerError(f"gains must be a dict, got {type(data).__name__}")
        missing = sorted(set(GAIN_FIELDS) - set(data))
        unknown = sorted(set(data) - set(GAIN_FIELDS))
        if missing or unknown:
            raise ControllerError(
                f"gains dict: missing {missing}, unknown {unknown}; expected {list(GAIN_FIELDS)}"
            )
        return cls(**{n: data[n] for n in GAIN_FIELDS})

    def to_json(self, **kwargs: Any) -> str:
        """JSON text ``{"gains": {...}}`` (the format of :func:`load_controller`)."""
        return json.dumps({"gains": self.to_dict()}, **kwargs)

    @classmethod
    def from_json(cls, text: str) -> ClassicalGains:
        """Parse JSON text: either ``{"gains": {...}}`` or the bare gains dict."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ControllerError(f"invalid JSON for controller gains: {exc}") from exc
        if isinstance(data, dict) and "gains" in data:
            data = data["gains"]
        return cls.from_dict(data)


PAPER_GAINS = ClassicalGains(G_i=1164.2, t_i=0.0052, G_p=3.98, k=0.1323 / 0.0244, tau=0.0244)
"""The source's selected controller (eq. 19):
``PA = 3.98 (0.1323 s + 1)/(0.0244 s + 1)``, ``PI = 1.1642e3 (0.0052 s + 1)/(0.0052 s)``."""


def as_gains_array(gains: Any) -> np.ndarray:
    """Gains as a ``(P, 5)`` float array.

    Args:
        gains: A :class:`ClassicalGains`, a sequence of them, or an array of
            shape ``(5,)`` or ``(P, 5)`` in :data:`GAIN_FIELDS` order.

    Raises:
        ControllerError: wrong shape, or a non-positive / non-finite gain.
    """
    if isinstance(gains, ClassicalGains):
        return gains.as_array()[None, :]
    if isinstance(gains, (list, tuple)) and gains and isinstance(gains[0], ClassicalGains):
        return np.stack([g.as_array() for g in gains])
    x = np.asarray(gains, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != 5:
        raise ControllerError(
            f"gains array must have shape (5,) or (P, 5) {GAIN_FIELDS}, got {np.shape(gains)}"
        )
    bad = ~(np.isfinite(x) & (x > 0))
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ControllerError(
            f"gain {GAIN_FIELDS[c]} of design {r} = {x[r, c]!r} must be finite and > 0"
        )
    return x


# --------------------------------------------------------------------- coefficients
class ControllerCoefficients(dict):
    """State-space coefficients of the two sections, each an array of shape ``(P,)``.

    Keys: ``a_A, a_B, a_C, a_D`` (PA) and ``p_A, p_B, p_C, p_D`` (PI), as in the
    module docstring; continuous ones are ``xdot = A x + B in``, discrete ones
    ``x[k+1] = A x[k] + B in[k]``.
    """

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(name) from exc


def continuous_coefficients(gains: Any) -> ControllerCoefficients:
    """Continuous state-space coefficients of the PA and PI sections (batched)."""
    x = as_gains_array(gains)
    G_i, t_i, G_p, k, tau = x.T
    one = np.ones_like(G_i)
    return ControllerCoefficients(
        a_A=-1.0 / tau, a_B=1.0 / tau, a_C=G_p * (1.0 - k), a_D=G_p * k,
        p_A=0.0 * one, p_B=one, p_C=G_i / t_i, p_D=G_i,
    )


def discrete_coefficients(gains: Any, dt: float, method: str = "tustin") -> ControllerCoefficients:
    """Discrete state-space coefficients of the PA and PI sections (batched).

    Args:
        gains: See :func:`as_gains_array`.
        dt: Control period [s] (> 0).
        method: ``"tustin"`` (default) or ``"zoh"``.

    Returns:
        Coefficients, each of shape ``(P,)``. Tustin: with
        ``a = (2 tau - dt)/(2 tau + dt)`` and ``beta = dt/(2 tau + dt)`` the lag
        ``1/(tau s + 1)`` becomes ``x+ = a x + beta (1 + a) g``, ``y = x + beta g``;
        the integrator ``1/s`` becomes ``x+ = x + dt e``, ``y = x + dt/2 e``.
        ZOH: ``x+ = e^(-dt/tau) x + (1 - e^(-dt/tau)) g``, ``y = x`` and
        ``x+ = x + dt e``, ``y = x``.

    Raises:
        ControllerError: bad ``dt`` or ``method``.
    """
    _check_dt(dt)
    if method not in DISCRETISATIONS:
        raise ControllerError(f"discretisation {method!r} unknown; allowed: {DISCRETISATIONS}")
    x = as_gains_array(gains)
    G_i, t_i, G_p, k, tau = x.T
    one = np.ones_like(G_i)
    if method == "tustin":
        a = (2.0 * tau - dt) / (2.0 * tau + dt)
        beta = dt / (2.0 * tau + dt)
        return ControllerCoefficients(
            a_A=a, a_B=beta * (1.0 + a), a_C=G_p * (1.0 - k), a_D=G_p * (k + (1.0 - k) * beta),
            p_A=one, p_B=dt * one, p_C=G_i / t_i, p_D=G_i * (1.0 + 0.5 * dt / t_i),
        )
    a = np.exp(-dt / tau)
    return ControllerCoefficients(
        a_A=a, a_B=1.0 - a, a_C=G_p * (1.0 - k), a_D=G_p * k,
        p_A=one, p_B=dt * one, p_C=G_i / t_i, p_D=G_i.copy(),
    )


def _check_dt(dt: float) -> None:
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating)):
        raise ControllerError(f"dt must be a number, got {dt!r}")
    if not (math.isfinite(dt) and dt > 0):
        raise ControllerError(f"dt = {dt!r} s must be finite and > 0")


def pa_tf(gains: ClassicalGains, dt: float | None = None, method: str = "tustin"):
    """Phase advance ``G_p (k tau s + 1)/(tau s + 1)`` [T/m] as a ``control.TransferFunction``.

    With ``dt`` the discrete version by ``control.c2d(..., method)``.
    """
    import control

    sys = control.tf([gains.G_p * gains.k * gains.tau, gains.G_p], [gains.tau, 1.0])
    return sys if dt is None else control.c2d(sys, dt, method=method)


def pi_tf(gains: ClassicalGains, dt: float | None = None, method: str = "tustin"):
    """PI ``G_i (t_i s + 1)/(t_i s)`` [V/T] as a ``control.TransferFunction`` (discrete with dt)."""
    import control

    sys = control.tf([gains.G_i * gains.t_i, gains.G_i], [gains.t_i, 0.0])
    return sys if dt is None else control.c2d(sys, dt, method=method)


# ------------------------------------------------------------------------ protocols
@runtime_checkable
class GapSource(Protocol):
    """Where the outer loop's gap signal comes from.

    A gap source is stateless itself: its per-env state lives in a slice of the
    controller's ``state`` array, so that one object serves batched envs.

    Attributes:
        n_states: Number of state entries per env.
    """

    n_states: int

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Initial state, shape ``(n_envs, n_states)``."""
        ...

    def __call__(
        self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Gap estimate for each env.

        Args:
            obs: Observations, shape ``(n_envs, obs_dim)`` (absolute units).
            u_prev: Absolute coil voltage [V] applied over the period that ended
                with ``obs`` (shape ``(n_envs,)``; ``u_o`` after a reset).
            state: This source's state rows, shape ``(n_envs, n_states)``.

        Returns:
            ``(gap, new_state)``: absolute gap [m], shape ``(n_envs,)``, and the
            updated state of the same shape as ``state``.
        """
        ...


class MeasuredGap:
    """Default gap source: the gap sensor reading ``obs[..., 0]`` (no state)."""

    n_states = 0

    def initial_state(self, n_envs: int) -> np.ndarray:
        """Empty state ``(n_envs, 0)``."""
        return np.zeros((n_envs, 0))

    def __call__(
        self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return the measured gap."""
        return obs[:, 0], state


def observation_batch(observation: Any, min_dim: int, names: str) -> tuple[np.ndarray, bool]:
    """``(obs (n_envs, obs_dim) float64, single)`` from one observation or a batch.

    Raises:
        ControllerError: not of shape ``(obs_dim,)`` or ``(n_envs, obs_dim)`` with
            ``obs_dim >= min_dim`` (``names`` says what the columns are).
    """
    obs = observation
    if not (isinstance(obs, np.ndarray) and obs.dtype == np.float64):
        obs = np.asarray(obs, dtype=np.float64)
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
def _step_kernel(obs, gap, use_gap, state, coef, out):  # pragma: no cover - numba
    """One control step for each env (in place on ``state``; action into ``out``).

    coef = [G_o, B_o, u_o, u_span, v_lo, v_hi, clamp,
            a_A, a_B, a_C, a_D, p_A, p_B, p_C, p_D]
    state columns: 0 x_a, 1 x_i, 2 u_prev (absolute V).
    """
    G_o = coef[0]
    B_o = coef[1]
    u_o = coef[2]
    u_span = coef[3]
    v_lo = coef[4]
    v_hi = coef[5]
    clamp = coef[6] > 0.5
    for j in range(obs.shape[0]):
        g = (gap[j] if use_gap else obs[j, 0]) - G_o
        b = obs[j, 1] - B_o
        x_a = state[j, 0]
        x_i = state[j, 1]
        b_ref = coef[9] * x_a + coef[10] * g
        e = b_ref - b
        v = coef[13] * x_i + coef[14] * e
        v_sat = v
        if v_sat > v_hi:
            v_sat = v_hi
        elif v_sat < v_lo:
            v_sat = v_lo
        if not (v != v):  # finite-safe (NaN obs keep the state)
            state[j, 0] = coef[7] * x_a + coef[8] * g
            winding = clamp and ((v > v_hi and e > 0.0) or (v < v_lo and e < 0.0))
            if not winding:
                state[j, 1] = coef[11] * x_i + coef[12] * e
        a = v_sat / u_span
        if a > 1.0:
            a = 1.0
        elif a < -1.0:
            a = -1.0
        elif a != a:
            a = 0.0
        out[j, 0] = a
        state[j, 2] = u_o + u_span * a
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
    ) -> None:
        if not isinstance(gains, ClassicalGains):
            raise ControllerError(f"gains must be ClassicalGains, got {type(gains).__name__}")
        _check_dt(dt)
        if not (isinstance(u_span, (int, float)) and math.isfinite(u_span) and u_span > 0):
            raise ControllerError(f"u_span = {u_span!r} V must be finite and > 0")
        if anti_windup not in ANTI_WINDUP:
            raise ControllerError(f"anti_windup {anti_windup!r} unknown; allowed: {ANTI_WINDUP}")
        self.gains = gains
        self.params = params or EMSParams()
        self.dt = float(dt)
        self.u_span = float(u_span)
        self.method = method
        self.anti_windup = anti_windup
        self.gap_source: GapSource = gap_source if gap_source is not None else MeasuredGap()
        c = discrete_coefficients(gains, self.dt, method)
        p = self.params
        v_lo = max(-self.u_span, p.u_min - p.u_o)
        v_hi = min(self.u_span, p.u_max - p.u_o)
        self._coef = np.array(
            [p.G_o, p.B_o, p.u_o, self.u_span, v_lo, v_hi, 1.0 if anti_windup == "clamp" else 0.0]
            + [float(c[n][0]) for n in ("a_A", "a_B", "a_C", "a_D", "p_A", "p_B", "p_C", "p_D")]
        )
        self._default_gap = isinstance(self.gap_source, MeasuredGap)
        self._n_states = 3 + int(self.gap_source.n_states)
        self._empty = np.zeros(1)
        self._state: np.ndarray | None = None

    # ------------------------------------------------------------------ state
    @property
    def n_states(self) -> int:
        """State entries per env."""
        return self._n_states

    def _next_state(self, n: int, state: np.ndarray | None,
                    episode_start: np.ndarray | None) -> np.ndarray:
        """A fresh copy of the state to update: ``state`` (or the stored one), with
        the ``episode_start`` rows reset; the initial state if there is none for ``n`` envs.

        Raises:
            ControllerError: ``state`` has the wrong shape.
        """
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
        s[:, 2] = self.params.u_o
        if self.gap_source.n_states:
            s[:, 3:] = self.gap_source.initial_state(n_envs)
        return s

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
                ``[gap (m), flux (T), current (A), ...]``.
            state: ``(n_envs, n_states)`` or None (use the stored state).
            episode_start: Bool ``(n_envs,)``; true rows are reset first.
            deterministic: Ignored (the controller is deterministic).

        Returns:
            ``(action, state)``: action ``(1,)`` or ``(n_envs, 1)`` in [-1, 1];
            the new state (a fresh array, also stored).
        """
        obs2, single = observation_batch(observation, 2, "[gap, flux, ...]")
        n = obs2.shape[0]
        new = self._next_state(n, state, episode_start)
        if self._default_gap:
            gap = self._empty
            use_gap = False
        else:
            gap, gs = self.gap_source(obs2, new[:, 2], new[:, 3:])
            new[:, 3:] = gs
            gap = np.ascontiguousarray(gap, dtype=np.float64).reshape(-1)
            use_gap = True
        out = np.empty((n, 1))
        _step_kernel(obs2, gap, use_gap, new, self._coef, out)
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
            "k": .., "tau": ..}, ...}`` (other top-level keys are ignored).
        **kwargs: Passed to :class:`ClassicalController` (``params``, ``dt``, ...).

    Raises:
        ControllerError: unknown name, missing/unreadable file or bad gains.
    """
    if isinstance(name_or_path, str) and name_or_path.lower() == "paper":
        return ClassicalController(PAPER_GAINS, **kwargs)
    path = Path(name_or_path)
    if not path.is_file():
        raise ControllerError(
            f"controller {str(name_or_path)!r} is neither a known name ('paper') "
            "nor an existing JSON file"
        )
    try:
        text = path.read_text()
    except OSError as exc:
        raise ControllerError(f"cannot read controller file {str(path)!r}: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ControllerError(f"controller file {str(path)!r} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or "gains" not in data:
        raise ControllerError(f"controller file {str(path)!r} must hold an object with 'gains'")
    try:
        gains = ClassicalGains.from_dict(data["gains"])
    except ControllerError as exc:
        raise ControllerError(f"controller file {str(path)!r}: {exc}") from exc
    return ClassicalController(gains, **kwargs)
