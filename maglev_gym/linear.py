"""Linearised EMS model of docs/model.md §4 (source eqs. 3-6).

State ``x = [i, zdot, z_t - z]`` (deviations from the operating point:
current [A], carriage velocity [m/s], gap deviation [m]); inputs: coil
voltage deviation ``u - u_o`` [V] and rail velocity ``zt_dot`` [m/s];
outputs ``[i, b, z_t - z]`` (current [A], flux deviation [T], gap [m]).

:func:`published_matrices` writes the source's matrices from the parameters
(closed form). :func:`linear_model` wraps them in a ``control.StateSpace``
(python-control is an optional dependency, the ``baselines`` extra).
The nonlinear model's numerical Jacobian is
:func:`maglev_gym.physics.numerical_linearisation`; the tests check that the
two agree.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from maglev_gym.params import EMSParams

__all__ = ["LinearMatrices", "published_matrices", "linear_model"]


class LinearMatrices(NamedTuple):
    """The matrices of docs/model.md §4."""

    A: np.ndarray
    """(3, 3) state matrix A_g."""
    B_u: np.ndarray
    """(3, 1) voltage input."""
    B_zt: np.ndarray
    """(3, 1) rail-velocity input."""
    C: np.ndarray
    """(3, 3) outputs [i, b, z_t - z]."""


def published_matrices(params: EMSParams | None = None) -> LinearMatrices:
    """The source's linear matrices (eqs. 3-6) evaluated at ``params``.

    Uses ``R_eff`` and the total mass, so a heated coil or a payload gives the
    matrices of that plant at the nominal operating point (for the nominal
    plant these are exactly the published ones).
    """
    p = params or EMSParams()
    d = p.d
    M = p.total_mass
    A = np.array(
        [
            [-p.R_eff / d, -p.K_g * p.N * p.A / d, 0.0],
            [p.K_b * p.K_i / M, 0.0, -p.K_b * p.K_g / M],
            [0.0, -1.0, 0.0],
        ]
    )
    B_u = np.array([[1.0 / d], [0.0], [0.0]])
    B_zt = np.array([[p.K_g * p.N * p.A / d], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 0.0], [p.K_i, 0.0, -p.K_g], [0.0, 0.0, 1.0]])
    return LinearMatrices(A, B_u, B_zt, C)


def linear_model(params: EMSParams | None = None):
    """``control.StateSpace`` of the linear plant.

    Inputs ``[u - u_o (V), zt_dot (m/s)]``; outputs ``[i (A), b (T), z_t - z (m)]``.

    Raises:
        ImportError: python-control is not installed (``pip install maglev-gym[baselines]``).
    """
    try:
        import control
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise ImportError(
            "linear_model needs python-control: pip install 'maglev-gym[baselines]'"
        ) from exc
    m = published_matrices(params)
    return control.ss(
        m.A,
        np.hstack([m.B_u, m.B_zt]),
        m.C,
        np.zeros((3, 2)),
        inputs=["u", "zt_dot"],
        outputs=["i", "b", "gap"],
        states=["i", "zdot", "gap"],
    )
