"""Gains and coefficients of the source's classical cascade controller (docs/model.md §8.1).

What the linear analysis (:mod:`baselines.analysis`) and the tuners
(:mod:`baselines.tuning`) need, apart from the running controller
(:mod:`baselines.controllers`, which re-exports every name here).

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
:func:`discrete_coefficients`; the linear analysis uses the very same
coefficients, so the analysed and the running controller are identical.

PA section (state ``x_a``, input ``g = gap - G_o``, output ``b_ref - B_o``)::

    x_a[k+1] = a_A x_a[k] + a_B g[k]
    b_ref[k] = a_C x_a[k] + a_D g[k]

PI section (state ``x_i``, integral of the flux error ``e = b_ref - b``)::

    x_i[k+1] = x_i[k] + dt e[k]                (integration, see anti-windup)
    u[k] - u_o = p_C x_i[k] + p_D e[k]

(anti-windup: :mod:`baselines.controllers`.)

**Gains files.** :func:`load_gains` reads ``"paper"`` (:data:`PAPER_GAINS`) or a
controller JSON file ``{"gains": {...}, ...}``; :func:`baselines.controllers.load_controller`
builds the controller from it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.io import read_json_object

__all__ = [
    "GAIN_FIELDS",
    "GAIN_UNITS",
    "GAIN_RANGES",
    "DISCRETISATIONS",
    "ControllerError",
    "ClassicalGains",
    "PAPER_GAINS",
    "ControllerCoefficients",
    "as_gains_array",
    "check_dt",
    "continuous_coefficients",
    "discrete_coefficients",
    "pa_tf",
    "pi_tf",
    "load_gains",
    "PAPER_TRAINED_BY",
    "FDI_TRAINED_BY",
    "design_trained_by",
]

GAIN_FIELDS: tuple[str, ...] = ("G_i", "t_i", "G_p", "k", "tau")
"""Order of the decision vector ``[G_i, t_i, G_p, k, tau]`` used by batched functions."""

GAIN_UNITS: dict[str, str] = {"G_i": "V/T", "t_i": "s", "G_p": "T/m", "k": "-", "tau": "s"}

DISCRETISATIONS: tuple[str, ...] = ("tustin", "zoh")

GAIN_RANGES: dict[str, tuple[float, float]] = {
    "G_i": (1.0, 1e7),
    "t_i": (1e-6, 100.0),
    "G_p": (1e-3, 1e4),
    "k": (1e-2, 1e4),
    "tau": (1e-5, 100.0),
}
"""Physically plausible range ``[low, high]`` of each gain (natural units): two
decades beyond each side of the tuner's search bounds
(:data:`baselines.tuning.controller_problem.CONTROLLER_BOUNDS`: G_i 1e2..1e5 V/T,
t_i 1e-4..1 s, G_p 0.1..100 T/m, k 1..100, tau 1e-3..1 s). The published gains
(:data:`PAPER_GAINS`) lie well inside; a value outside (e.g. 1e300) is rejected."""

class ControllerError(MaglevGymError, ValueError):
    """Invalid controller gains, configuration or controller file."""


# --------------------------------------------------------------------------- gains
@dataclass(frozen=True)
class ClassicalGains:
    """Gains of the cascade PA + PI controller (docs/model.md §8.1).

    Attributes:
        G_i: PI gain [V/T] (> 0).
        t_i: PI integral time [s] (> 0).
        G_p: Phase-advance gain [T/m] (> 0).
        k: Advance ratio [-] (> 0; lead for k > 1).
        tau: Phase-advance pole time constant [s] (> 0).

    Each gain must be a finite number within its plausible range
    :data:`GAIN_RANGES`.

    Raises:
        ControllerError: a non-number, or a value outside its range (the
            message names the gain, the value and the range).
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
            lo, hi = GAIN_RANGES[name]
            if not lo <= v <= hi:
                raise ControllerError(
                    f"ClassicalGains.{name} = {v!r} [{GAIN_UNITS[name]}] is not physically "
                    f"plausible: allowed [{lo:g}, {hi:g}] {GAIN_UNITS[name]} (GAIN_RANGES)"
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

PAPER_TRAINED_BY = "NSGA-II tuning in the source (published gains, eq. 19)"
"""What produced :data:`PAPER_GAINS` (the policies' ``trained_by``,
:func:`maglev_gym.evaluation.interfaces.trained_by`)."""
FDI_TRAINED_BY = "FDI thresholds calibrated on fault-free seeds (baselines.calibrate_fdi)"
"""What the fault-tolerant controllers add to their cascade's ``trained_by``."""


def design_trained_by(design: Any) -> str:
    """What produced a controller design: :data:`PAPER_TRAINED_BY` for ``"paper"`` or
    :data:`PAPER_GAINS`, a controller JSON file's ``"trained_by"`` entry, else
    ``"not stated"``."""
    if (isinstance(design, str) and design.lower() == "paper") or design == PAPER_GAINS:
        return PAPER_TRAINED_BY
    if isinstance(design, (str, Path)) and Path(design).is_file():
        try:
            text = json.loads(Path(design).read_text()).get("trained_by")
        except (OSError, ValueError, AttributeError):
            text = None
        if isinstance(text, str) and text.strip():
            return text
    return "not stated"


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
    check_dt(dt)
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


def check_dt(dt: float) -> None:
    """Raise :class:`ControllerError` unless ``dt`` is a finite number > 0 [s]."""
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


# ---------------------------------------------------------------------- gains files
def load_gains(name_or_path: str | Path) -> ClassicalGains:
    """Gains by name or from a controller JSON file.

    Args:
        name_or_path: ``"paper"`` (the source's controller, :data:`PAPER_GAINS`)
            or a path to a JSON file ``{"gains": {"G_i": .., "t_i": .., "G_p": ..,
            "k": .., "tau": ..}, ...}`` (other top-level keys are ignored).

    Raises:
        ControllerError: unknown name, missing/unreadable file or bad gains.
    """
    if isinstance(name_or_path, str) and name_or_path.lower() == "paper":
        return PAPER_GAINS
    path = Path(name_or_path)
    if not path.is_file():
        raise ControllerError(
            f"controller {str(name_or_path)!r} is neither a known name ('paper') "
            "nor an existing JSON file"
        )
    gains = read_json_object(path, "controller file", ControllerError, key="gains")
    try:
        return ClassicalGains.from_dict(gains)
    except ControllerError as exc:
        raise ControllerError(f"controller file {str(path)!r}: {exc}") from exc
