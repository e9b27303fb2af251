"""Physical parameters of the EMS quarter-car, with units.

One frozen dataclass holds every number of the plant (docs/model.md §2) and of
the optional realism extensions (amplifier limits, payload, coil heating,
magnet saturation). Derived constants of the linearisation (docs/model.md §2 and
4) are read-only properties. Values are validated on construction; a bad value
raises :class:`ParameterError` naming the field, the value and the allowed
range.

The physics kernels take the parameters as a flat ``float64`` vector (see
:meth:`EMSParams.as_array` and :data:`KERNEL_FIELDS`: the parameters followed
by a few derived constants) so that a batch of environments can carry one
column each.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_gym.errors import MaglevGymError
from maglev_gym.magnet import equilibrium_current

__all__ = [
    "EMSParams",
    "ParameterError",
    "PARAM_FIELDS",
    "DERIVED_FIELDS",
    "KERNEL_FIELDS",
    "PARAM_INDEX",
]


class ParameterError(MaglevGymError, ValueError):
    """A physical parameter is outside its allowed range or unknown."""


@dataclass(frozen=True)
class EMSParams:
    """Parameters of the nonlinear EMS quarter-car (SI units).

    Defaults are the values of the reference paper (Michail et al.,
    docs/model.md §2); realism extensions default to the ideal plant.

    Attributes:
        mass: Carriage (quarter-car) mass M [kg]. The magnet law below keeps
            ``F_o`` fixed, so a heavier carriage needs more than ``I_o``.
        payload: Extra mass carried on top of ``mass`` [kg] (payload change).
            Default 0.
        g: Gravitational acceleration [m/s^2].
        G_o: Nominal air gap [m].
        B_o: Nominal flux density [T].
        I_o: Nominal coil current [A].
        F_o: Magnet force at (I_o, G_o) [N]. ``None`` means ``mass * g``
            (the paper's ``F_o = M g``), fixed at construction.
        R: Coil resistance at nominal temperature [ohm].
        R_factor: Multiplier on ``R`` (coil heating raises resistance;
            copper gains about 0.39 %/K). Default 1.
        L: Leakage inductance [H].
        N: Number of coil turns [-].
        A: Pole face area [m^2].
        B_sat: Saturation flux density [T] of the smooth saturation law
            ``B = B_lin / (1 + (|B_lin|/B_sat)^n)^(1/n)``. ``inf`` (default)
            is the ideal magnet of docs/model.md §3.
        sat_exponent: Sharpness ``n`` of the saturation knee [-].
        u_min: Lowest voltage the coil amplifier can apply [V]
            (``-inf``: no amplifier limit beyond the action range).
        u_max: Highest voltage the coil amplifier can apply [V].
        f_ext: Constant external vertical force on the carriage [N],
            positive upward (e.g. ``-payload_weight`` for a payload step
            applied as a force). Default 0.
    """

    mass: float = 1000.0
    payload: float = 0.0
    g: float = 9.81
    G_o: float = 0.015
    B_o: float = 1.0
    I_o: float = 10.0
    F_o: float | None = None
    R: float = 10.0
    R_factor: float = 1.0
    L: float = 0.1
    N: float = 2000.0
    A: float = 0.01
    B_sat: float = math.inf
    sat_exponent: float = 4.0
    u_min: float = -math.inf
    u_max: float = math.inf
    f_ext: float = 0.0
    _validated: bool = field(default=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.F_o is None:
            object.__setattr__(self, "F_o", float(self.mass * self.g))
        for f in dataclasses.fields(self):
            if f.name.startswith("_"):
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(
                value, bool
            ):
                raise ParameterError(f"EMSParams.{f.name} must be a real number, got {value!r}")
            if math.isnan(value):
                raise ParameterError(f"EMSParams.{f.name} is NaN")
            object.__setattr__(self, f.name, float(value))
        positive = ("mass", "g", "G_o", "B_o", "I_o", "F_o", "R", "R_factor", "N", "A", "B_sat")
        for name in positive:
            value = getattr(self, name)
            if not value > 0:
                raise ParameterError(f"EMSParams.{name} = {value!r} must be > 0")
        finite = ("mass", "payload", "g", "G_o", "B_o", "I_o", "F_o", "R", "R_factor", "L", "N",
                  "A", "sat_exponent", "f_ext")
        for name in finite:
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"EMSParams.{name} = {getattr(self, name)!r} must be finite")
        if self.L < 0:
            raise ParameterError(f"EMSParams.L = {self.L!r} must be >= 0")
        if self.payload <= -self.mass:
            raise ParameterError(
                f"EMSParams.payload = {self.payload!r} must be > -mass ({-self.mass!r})"
            )
        if not self.sat_exponent >= 1:
            raise ParameterError(f"EMSParams.sat_exponent = {self.sat_exponent!r} must be >= 1")
        if not self.u_min < self.u_max:
            raise ParameterError(
                f"EMSParams.u_min = {self.u_min!r} must be < u_max = {self.u_max!r}"
            )
        object.__setattr__(self, "_validated", True)

    # ------------------------------------------------------------------ derived
    @property
    def total_mass(self) -> float:
        """Suspended mass including payload [kg]."""
        return self.mass + self.payload

    @property
    def R_eff(self) -> float:
        """Coil resistance after heating [ohm]."""
        return self.R * self.R_factor

    @property
    def K_i(self) -> float:
        """Flux-current gain ``B_o / I_o`` [T/A]."""
        return self.B_o / self.I_o

    @property
    def K_g(self) -> float:
        """Flux-gap gain ``B_o / G_o`` [T/m] (the source's K_(z_t - z))."""
        return self.B_o / self.G_o

    @property
    def K_b(self) -> float:
        """Force-flux gain ``2 F_o / B_o`` [N/T]."""
        return 2.0 * self.F_o / self.B_o

    @property
    def u_o(self) -> float:
        """Nominal coil voltage ``R I_o`` [V] (nominal resistance and current)."""
        return self.R * self.I_o

    @property
    def d(self) -> float:
        """Effective inductance ``L + K_i N A`` [H] at the operating point."""
        return self.L + self.K_i * self.N * self.A

    @property
    def flux_constant(self) -> float:
        """``B_o G_o / I_o`` [T m/A]: the ideal magnet's ``B = k I / G``."""
        return self.B_o * self.G_o / self.I_o

    @property
    def I_eq(self) -> float:
        """Equilibrium current [A] at the nominal gap for the actual load.

        The current at which the magnet force balances
        ``total_mass * g - f_ext``; equals ``I_o`` for the nominal plant.
        Saturation is taken into account by bisection on the flux law
        (:func:`maglev_gym.magnet.equilibrium_current`).

        Raises:
            maglev_gym.magnet.EquilibriumError: no current lifts the load.
        """
        return equilibrium_current(self)

    # ------------------------------------------------------------- conversions
    def replace(self, **changes: Any) -> EMSParams:
        """Return a copy with some fields changed (validated).

        ``F_o`` is kept unless given; to re-derive it from a new mass, pass
        ``F_o=None`` explicitly.

        Raises:
            ParameterError: an unknown field or a bad value.
        """
        names = {f.name for f in dataclasses.fields(self) if not f.name.startswith("_")}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ParameterError(
                f"unknown EMSParams field(s) {unknown}; allowed: {sorted(names)}"
            )
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, float]:
        """Plain ``{field: value}`` dict (JSON-friendly; ``inf`` stays float)."""
        return {name: getattr(self, name) for name in PARAM_FIELDS}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EMSParams:
        """Build from a dict of field values, rejecting unknown keys."""
        return _defaults(cls).replace(**dict(data))

    @property
    def flux_linkage_gain(self) -> float:
        """``N A k`` [Wb m/A]: the ideal magnet's flux linkage is ``N A k I / G``."""
        return self.N * self.A * self.flux_constant

    @property
    def inv_total_mass(self) -> float:
        """``1 / (M + payload)`` [1/kg]."""
        return 1.0 / self.total_mass

    @property
    def force_coeff(self) -> float:
        """``F_o / B_o^2`` [N/T^2]: the magnet law is ``F = force_coeff B^2``."""
        return self.F_o / self.B_o**2

    def as_array(self) -> np.ndarray:
        """Flat ``float64`` kernel vector: :data:`PARAM_FIELDS` then :data:`DERIVED_FIELDS`."""
        return np.array([getattr(self, n) for n in KERNEL_FIELDS], dtype=np.float64)


@functools.cache
def _defaults(cls: type[EMSParams]) -> EMSParams:
    """``cls()``, built once (frozen: :meth:`EMSParams.from_dict` starts from it)."""
    return cls()


PARAM_FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(EMSParams) if not f.name.startswith("_")
)
"""The parameters, in the order of the kernels' parameter vector."""

DERIVED_FIELDS: tuple[str, ...] = (
    "flux_constant", "flux_linkage_gain", "R_eff", "inv_total_mass", "force_coeff"
)
"""Derived constants appended to the kernel vector, so that the step kernels do
not recompute them (and their divisions) at every evaluation."""

KERNEL_FIELDS: tuple[str, ...] = PARAM_FIELDS + DERIVED_FIELDS
"""Layout of the parameter vector (one column per env) used by the numba kernels."""

PARAM_INDEX: dict[str, int] = {name: i for i, name in enumerate(KERNEL_FIELDS)}
