"""The magnet's flux law and the current that holds the load (docs/model.md §3).

The flux law maps the ideal (linear) flux density ``B_lin = k I / G`` to the
actual ``B`` and gives ``h = dB/dB_lin``; it is written here once, as plain
Python. :mod:`maglev_gym.physics` compiles it (numba, inlined) into its
kernels, and :func:`equilibrium_current` (also :attr:`EMSParams.I_eq
<maglev_gym.params.EMSParams.I_eq>`) evaluates it directly, with the same
floating-point operations as the kernels. This module imports nothing from
the package, so :mod:`maglev_gym.params` and :mod:`maglev_gym.physics` both
use it and neither imports the other the wrong way round.
"""

from __future__ import annotations

import math
from typing import Any

from maglev_gym.errors import MaglevGymError

__all__ = ["EquilibriumError", "flux_ideal", "flux_saturating", "equilibrium_current"]


class EquilibriumError(MaglevGymError, ValueError):
    """The plant has no suspended equilibrium: no current lifts the load."""


def flux_ideal(b_lin, b_sat, n_sat):
    """Ideal magnet: ``B = B_lin``, ``h = 1``."""
    return b_lin, 1.0


def flux_saturating(b_lin, b_sat, n_sat):
    """Smooth saturation ``B = B_lin / (1 + (|B_lin|/B_sat)^n)^(1/n)`` and ``h``.

    ``h = s^(-1/n) - r^n s^(-1/n - 1)`` with ``r = |B_lin|/B_sat``,
    ``s = 1 + r^n``; ``B_sat = inf`` gives the ideal magnet.
    """
    rn = (abs(b_lin) / b_sat) ** n_sat
    s = 1.0 + rn
    f = s ** (-1.0 / n_sat)
    return b_lin * f, f - rn * f / s


def _saturated_flux(current: float, gap: float, k: float, b_sat: float, n_sat: float) -> float:
    """``B`` of one (current, gap) as the kernels compute it (NaN off the domain)."""
    if not (gap > 0.0 and math.isfinite(current) and math.isfinite(gap)):
        return math.nan
    return flux_saturating(k * current * (1.0 / gap), b_sat, n_sat)[0]


def equilibrium_current(params: Any, gap: float | None = None) -> float:
    """Current [A] whose lift balances the load at ``gap`` (default ``G_o``).

    ``params`` is a :class:`~maglev_gym.params.EMSParams` (not imported here:
    params imports this module).

    Solves ``F_o (B(I, G)/B_o)^2 + f_ext = (M + payload) g`` for ``I > 0`` by
    bisection (closed form for the ideal magnet).

    Raises:
        EquilibriumError: the net load ``(M + payload) g - f_ext`` is not
            positive, or the flux it needs is not below ``B_sat`` (saturation
            caps the force); the message names the value and the bound.
    """
    gap = params.G_o if gap is None else float(gap)
    need = params.total_mass * params.g - params.f_ext
    if need <= 0:
        raise EquilibriumError(
            f"net load (M + payload) g - f_ext = {need!r} N must be > 0 for a suspended "
            "equilibrium"
        )
    b_need = params.B_o * math.sqrt(need / params.F_o)
    k = params.flux_constant
    if math.isinf(params.B_sat):
        return b_need * gap / k
    if b_need >= params.B_sat:
        raise EquilibriumError(
            f"flux {b_need:.3f} T needed for the load must be < B_sat = {params.B_sat} T "
            "(saturation caps the force below the load)"
        )
    b_sat, n_sat = params.B_sat, params.sat_exponent
    lo, hi = 0.0, b_need * gap / k
    while _saturated_flux(hi, gap, k, b_sat, n_sat) < b_need:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _saturated_flux(mid, gap, k, b_sat, n_sat) < b_need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
