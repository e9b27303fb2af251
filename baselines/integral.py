"""The payload-capable classical variant: the cascade with integral action on the gap.

The published cascade (:mod:`baselines.gains`, :mod:`baselines.controllers`) has no
integral action on the gap: a constant extra load needs a constant extra flux, which
the PA gives only from a constant gap error (1.25 mm per 1 % payload). This variant
adds an integral term on the gap error to the flux reference::

    b_ref - B_o = G_p (k tau s + 1)/(tau s + 1) (G - G_o) + G_I/s (G - G_o)

with the inner flux PI unchanged (``u - u_o = G_i (t_i s + 1)/(t_i s) (b_ref - b)``),
so that the gap returns to ``G_o`` under any constant load the magnet can carry.

**Discretisation** as the rest (:func:`integral_coefficients`): Tustin by default,
the gap integrator ``x_g[k+1] = x_g[k] + dt g[k]`` with output
``q_C x_g[k] + q_D g[k]`` (``q_C = G_I``, ``q_D = G_I dt/2``; ``"zoh"``: forward
Euler, ``q_D = 0``).

**Anti-windup.** Conditional integration as the PI's: the gap integrator is frozen
while the demanded voltage is outside what the coil can get and the gap error would
drive it further out; its output is also held within ``+/- b_int_max`` [T] (default
0.5 T, about a 125 % payload), so that a wrong gap signal cannot wind it without bound.

**Running controller.** :class:`IntegralController` is a
:class:`~baselines.controllers.ClassicalController` with its own compiled step and
one more column of its own: state rows ``[x_a, x_i, u_prev, x_g, *gap_source]``
(:data:`INTEGRAL_STATE_FIELDS`). The published controller's step is not touched:
``paper`` stays the reproduction, bit for bit.
:class:`IntegralFTCController` / :func:`integral_ftc_controller` feed it the same
fault-tolerant gap as ``paper-ftc`` (:class:`baselines.fdi.FaultTolerantGap`).

**Gains files** ``{"gains": {"G_i", "t_i", "G_p", "k", "tau", "G_I"}, ...}``;
``"paper-i"`` is the shipped NSGA-II-tuned design ``baselines/data/paper_i.json``
(:func:`load_integral_gains`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.controllers import (
    COEF_FIELDS,
    INTEGRAL_COEF_EXTRA,
    INTEGRAL_STATE_EXTRA,
    STATE_FIELDS,
    ClassicalController,
    ControllerError,
    cascade_step,
    observation_batch,
)
from baselines.fdi.ftc import GS_KEYS, FaultTolerantGap, FTCController
from baselines.gains import (
    FDI_TRAINED_BY,
    GAIN_FIELDS,
    GAIN_UNITS,
    ClassicalGains,
    design_trained_by,
    discrete_coefficients,
)
from baselines.gap_source import GapSource
from maglev_gym.io import read_json_object
from maglev_gym.params import EMSParams

__all__ = [
    "INTEGRAL_GAIN_FIELDS",
    "INTEGRAL_GAIN_UNITS",
    "INTEGRAL_STATE_FIELDS",
    "INTEGRAL_COEF_FIELDS",
    "PAPER_I_PATH",
    "IntegralGains",
    "as_integral_array",
    "integral_coefficients",
    "integral_tf",
    "is_integral_file",
    "load_integral_gains",
    "IntegralController",
    "IntegralFTCController",
    "integral_controller",
    "integral_ftc_controller",
]

INTEGRAL_GAIN_FIELDS: tuple[str, ...] = GAIN_FIELDS + ("G_I",)
"""Decision vector order ``[G_i, t_i, G_p, k, tau, G_I]``."""

INTEGRAL_GAIN_UNITS: dict[str, str] = GAIN_UNITS | {"G_I": "T/(m s)"}

INTEGRAL_STATE_FIELDS: tuple[str, ...] = STATE_FIELDS + INTEGRAL_STATE_EXTRA
"""The controller's own columns: the cascade's, the gap integrator ``x_g`` [m s], and
``fresh`` (1.0 until the first step of an episode: bumpless start)."""

INTEGRAL_COEF_FIELDS: tuple[str, ...] = COEF_FIELDS + INTEGRAL_COEF_EXTRA
"""The cascade's coefficient vector, then the gap integrator's, its output limit [T],
bumpless start on (1.0) / off, and the coil resistance [ohm] and current [A] it uses."""

PAPER_I_PATH = Path(__file__).resolve().parent / "data" / "paper_i.json"
"""The shipped, NSGA-II-tuned ``paper-i`` design."""

_N_OWN = len(INTEGRAL_STATE_FIELDS)
_U_PREV = INTEGRAL_STATE_FIELDS.index("u_prev")
_FRESH = INTEGRAL_STATE_FIELDS.index("fresh")


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class IntegralGains:
    """Gains of the cascade with integral action on the gap (module docstring).

    Attributes:
        G_i, t_i, G_p, k, tau: As :class:`~baselines.gains.ClassicalGains` (> 0).
        G_I: Gap integral gain [T/(m s)] (>= 0; 0 is the plain cascade).
    """

    G_i: float
    t_i: float
    G_p: float
    k: float
    tau: float
    G_I: float

    def __post_init__(self) -> None:
        ClassicalGains(*(getattr(self, n) for n in GAIN_FIELDS))  # validates the five
        for name in GAIN_FIELDS:
            object.__setattr__(self, name, float(getattr(self, name)))
        v = self.G_I
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
            raise ControllerError(f"IntegralGains.G_I must be a number, got {v!r}")
        if not (math.isfinite(float(v)) and v >= 0):
            raise ControllerError(f"IntegralGains.G_I = {v!r} [T/(m s)] must be finite and >= 0")
        object.__setattr__(self, "G_I", float(v))

    @property
    def cascade(self) -> ClassicalGains:
        """The five cascade gains as :class:`~baselines.gains.ClassicalGains`."""
        return ClassicalGains(*(getattr(self, n) for n in GAIN_FIELDS))

    @classmethod
    def from_cascade(cls, gains: ClassicalGains, G_I: float) -> IntegralGains:
        """A cascade design plus the gap integral gain ``G_I``."""
        return cls(**gains.to_dict(), G_I=G_I)

    def as_array(self) -> np.ndarray:
        """Decision vector ``[G_i, t_i, G_p, k, tau, G_I]``, shape (6,)."""
        return np.array([getattr(self, n) for n in INTEGRAL_GAIN_FIELDS])

    @classmethod
    def from_array(cls, x: Any) -> IntegralGains:
        """Build from a length-6 vector in :data:`INTEGRAL_GAIN_FIELDS` order."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (6,):
            raise ControllerError(
                f"gain vector must have 6 entries {INTEGRAL_GAIN_FIELDS}, got {x.shape}")
        return cls(*map(float, x))

    def to_dict(self) -> dict[str, float]:
        """``{field: value}``."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> IntegralGains:
        """Build from a dict with exactly the keys of :data:`INTEGRAL_GAIN_FIELDS`."""
        if not isinstance(data, dict):
            raise ControllerError(f"gains must be a dict, got {type(data).__name__}")
        missing = sorted(set(INTEGRAL_GAIN_FIELDS) - set(data))
        unknown = sorted(set(data) - set(INTEGRAL_GAIN_FIELDS))
        if missing or unknown:
            raise ControllerError(f"gains dict: missing {missing}, unknown {unknown}; "
                                  f"expected {list(INTEGRAL_GAIN_FIELDS)}")
        return cls(**{n: data[n] for n in INTEGRAL_GAIN_FIELDS})


def as_integral_array(gains: Any) -> np.ndarray:
    """Gains as a ``(P, 6)`` float array (from :class:`IntegralGains`, a list of them
    or an array ``(6,)``/``(P, 6)``).

    Raises:
        ControllerError: wrong shape, a non-positive cascade gain or a negative ``G_I``.
    """
    if isinstance(gains, IntegralGains):
        return gains.as_array()[None, :]
    if isinstance(gains, (list, tuple)) and gains and isinstance(gains[0], IntegralGains):
        return np.stack([g.as_array() for g in gains])
    x = np.asarray(gains, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != 6:
        raise ControllerError(f"gains array must have shape (6,) or (P, 6) "
                              f"{INTEGRAL_GAIN_FIELDS}, got {np.shape(gains)}")
    bad = ~np.isfinite(x)
    bad[:, :5] |= x[:, :5] <= 0
    bad[:, 5] |= x[:, 5] < 0
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ControllerError(f"gain {INTEGRAL_GAIN_FIELDS[c]} of design {r} = {x[r, c]!r} "
                              "is out of range")
    return x


def integral_coefficients(gains: Any, dt: float | None, method: str = "tustin"
                          ) -> dict[str, np.ndarray]:
    """Section coefficients of the cascade and the gap integrator (batched, ``(P,)`` each).

    ``dt=None``: continuous (``x_g' = g``, output ``G_I x_g``); else the discrete
    cascade of :func:`~baselines.gains.discrete_coefficients` plus
    ``q_A = 1, q_B = dt, q_C = G_I, q_D = G_I dt/2`` (Tustin) or ``q_D = 0`` (``"zoh"``).
    """
    from baselines.gains import continuous_coefficients

    x = as_integral_array(gains)
    G_I = x[:, 5]
    one = np.ones_like(G_I)
    if dt is None:
        c = dict(continuous_coefficients(x[:, :5]))
        c.update(q_A=0.0 * one, q_B=one, q_C=G_I.copy(), q_D=0.0 * one)
        return c
    c = dict(discrete_coefficients(x[:, :5], dt, method))
    c.update(q_A=one, q_B=dt * one, q_C=G_I.copy(),
             q_D=(0.5 * dt * G_I) if method == "tustin" else 0.0 * one)
    return c


def integral_tf(gains: IntegralGains, dt: float | None = None, method: str = "tustin"):
    """The outer-loop controller ``PA + G_I/s`` [T/m] as a ``control.TransferFunction``."""
    import control

    from baselines.gains import pa_tf

    integ = control.tf([gains.G_I], [1.0, 0.0])
    if dt is not None:
        integ = control.c2d(integ, dt, method=method)
    return pa_tf(gains.cascade, dt, method) + integ


def is_integral_file(path: str | Path) -> bool:
    """Whether a controller JSON file holds integral gains (a ``"G_I"`` entry)."""
    try:
        gains = read_json_object(Path(path), "controller file", ControllerError, key="gains")
    except ControllerError:
        return False
    return isinstance(gains, dict) and "G_I" in gains


def load_integral_gains(name_or_path: str | Path = "paper-i") -> IntegralGains:
    """``"paper-i"`` (the shipped tuned design) or a JSON file ``{"gains": {...6...}}``.

    Raises:
        ControllerError: unknown name, missing/unreadable file or bad gains.
    """
    if isinstance(name_or_path, str) and name_or_path.lower() == "paper-i":
        path = PAPER_I_PATH
    else:
        path = Path(name_or_path)
    if not path.is_file():
        raise ControllerError(f"integral controller {str(name_or_path)!r} is neither "
                              "'paper-i' nor an existing JSON file")
    gains = read_json_object(path, "controller file", ControllerError, key="gains")
    try:
        return IntegralGains.from_dict(gains)
    except ControllerError as exc:
        raise ControllerError(f"controller file {str(path)!r}: {exc}") from exc


class IntegralController(ClassicalController):
    """The cascade with integral action on the gap, a :class:`Policy` (module docstring).

    Args:
        gains: :class:`IntegralGains`.
        params, dt, u_span, gap_source, method, anti_windup, source_flux: As
            :class:`~baselines.controllers.ClassicalController`.
        b_int_max: Limit on the gap integrator's output ``|G_I x_g|`` [T] (> 0).
        bumpless: Bumpless start (default True): at an episode's first step the
            gap integrator starts where the flux reference equals the flux read
            and the PI integrator where the voltage is the one that holds the
            current read (``R I``), so that a plant already carrying a payload at
            its equilibrium is not kicked by a controller that assumes the
            nominal load. The observation then needs ``[gap, flux, current]``.

    State layout per env: ``[x_a, x_i, u_prev, x_g, fresh, *gap_source_state]``.
    """

    def __init__(
        self,
        gains: IntegralGains,
        params: EMSParams | None = None,
        dt: float = 1e-3,
        u_span: float = 300.0,
        gap_source: GapSource | None = None,
        method: str = "tustin",
        anti_windup: str = "clamp",
        source_flux: bool = False,
        b_int_max: float = 0.5,
        bumpless: bool = True,
    ) -> None:
        if not isinstance(gains, IntegralGains):
            raise ControllerError(f"gains must be IntegralGains, got {type(gains).__name__}")
        if not (isinstance(b_int_max, (int, float)) and math.isfinite(b_int_max)
                and b_int_max > 0):
            raise ControllerError(f"b_int_max = {b_int_max!r} T must be finite and > 0")
        super().__init__(gains.cascade, params=params, dt=dt, u_span=u_span,
                         gap_source=gap_source, method=method, anti_windup=anti_windup,
                         source_flux=source_flux)
        self.gains = gains
        self.b_int_max = float(b_int_max)
        self.bumpless = bool(bumpless)
        q = integral_coefficients(gains, self.dt, method)
        p = self.params
        self._coef = np.concatenate([
            self._coef, [float(q[n][0]) for n in ("q_A", "q_B", "q_C", "q_D")],
            [self.b_int_max, 1.0 if self.bumpless else 0.0, p.R_eff, p.I_o]])
        self._n_states = _N_OWN + int(self.gap_source.n_states)
        if self.bumpless and self._obs_min < 3:
            self._obs_min, self._obs_names = 3, "[gap, flux, current, ...]"

    def initial_state(self, n_envs: int = 1) -> np.ndarray:
        """Initial state (operating point; ``u_prev = u_o``), ``(n_envs, n_states)``."""
        s = np.zeros((n_envs, self.n_states))
        s[:, _U_PREV] = self.params.u_o
        s[:, _FRESH] = 1.0
        if self.gap_source.n_states:
            s[:, _N_OWN:] = self.gap_source.initial_state(n_envs)
        return s

    def gap_source_state(self, state: np.ndarray | None = None) -> np.ndarray:
        """The gap source's columns of ``state`` (default: the last ``predict``'s)."""
        st = self._state if state is None else state
        if st is None:
            raise ControllerError("no state yet: call predict() first or pass state")
        st = np.atleast_2d(np.asarray(st, dtype=np.float64))
        if st.shape[1] != self.n_states:
            raise ControllerError(f"state must have {self.n_states} columns, got {st.shape}")
        return st[:, _N_OWN:]

    def predict(self, observation: np.ndarray, state: np.ndarray | None = None,
                episode_start: np.ndarray | None = None, deterministic: bool = True
                ) -> tuple[np.ndarray, np.ndarray]:
        """Action for ``observation``; as :meth:`ClassicalController.predict`."""
        obs2, single = observation_batch(observation, self._obs_min, self._obs_names)
        n = obs2.shape[0]
        new = self._next_state(n, state, episode_start)
        cur = (np.ascontiguousarray(obs2[:, 2]) if self.bumpless else self._empty)
        if self._default_gap:
            gap, use_gap = self._empty, False
        elif self.source_flux:
            ctrl_obs = np.empty((n, 2))
            self.gap_source.step_into(obs2, new[:, _U_PREV], new[:, _N_OWN:], ctrl_obs)
            obs2, gap, use_gap = ctrl_obs, self._empty, False
        else:
            gap, gs = self.gap_source(obs2, new[:, _U_PREV], new[:, _N_OWN:])
            new[:, _N_OWN:] = gs
            gap = np.ascontiguousarray(gap, dtype=np.float64).reshape(-1)
            use_gap = True
        out = np.empty((n, 1))
        cascade_step(obs2, gap, use_gap, cur, new, self._coef, out, True)
        self._state = new
        return (out[0] if single else out), new

    def __repr__(self) -> str:
        return (f"IntegralController({self.gains}, dt={self.dt}, method={self.method!r}, "
                f"anti_windup={self.anti_windup!r}, gap_source={type(self.gap_source).__name__})")


class IntegralFTCController(FTCController, IntegralController):
    """:class:`IntegralController` fed by the same fault-tolerant gap as ``paper-ftc``.

    As :class:`baselines.fdi.FTCController` (voted gap for the outer loop,
    reconfigured flux for the inner one, ``diagnosis``/``signals``; the
    observation needs ``[gap, flux, current]``), with the integral step.

    Args:
        gains: :class:`IntegralGains`.
        params: Plant parameters.
        dt: Control period [s].
        gap_source: The FDI (default ``FaultTolerantGap(params, dt)``).
        **kwargs: Passed to :class:`IntegralController` (``u_span``, ``method``,
            ``anti_windup``, ``b_int_max``).
    """


def integral_controller(gains: IntegralGains | str | Path = "paper-i", **kwargs: Any
                        ) -> IntegralController:
    """:class:`IntegralController` from gains, ``"paper-i"`` or a JSON file."""
    design = PAPER_I_PATH if isinstance(gains, str) and gains.lower() == "paper-i" else gains
    if not isinstance(gains, IntegralGains):
        gains = load_integral_gains(gains)
    ctrl = IntegralController(gains, **kwargs)
    ctrl.trained_by = design_trained_by(design)
    return ctrl


def integral_ftc_controller(gains: IntegralGains | str | Path = "paper-i",
                            params: EMSParams | None = None, dt: float = 1e-3,
                            thresholds: Any = None, **kwargs: Any):
    """The integral design made fault-tolerant by :class:`baselines.fdi.FaultTolerantGap`.

    As :func:`baselines.fdi.ftc_controller` (same FDI, same default thresholds;
    ``isolate_flux_current``, ``suspect_exclusion``, ``b_min``, ``gap_clip``,
    ``kalman`` go to the FDI, the rest to the controller, e.g. ``b_int_max``).
    """
    design = PAPER_I_PATH if isinstance(gains, str) and gains.lower() == "paper-i" else gains
    if not isinstance(gains, IntegralGains):
        gains = load_integral_gains(gains)
    gs_kw = {k: kwargs.pop(k) for k in GS_KEYS if k in kwargs}
    gs = FaultTolerantGap(params, dt, thresholds=thresholds, **gs_kw)
    ctrl = IntegralFTCController(gains, params=params, dt=dt, gap_source=gs, **kwargs)
    ctrl.trained_by = f"{design_trained_by(design)}; {FDI_TRAINED_BY}"
    return ctrl
