"""Nonlinear EMS quarter-car physics as pure, batched functions.

This module is the only place where the equations of docs/model.md §3 are
written (the magnet's flux law, which :class:`~maglev_gym.params.EMSParams`
also needs for its equilibrium current, lives in :mod:`maglev_gym.magnet` and
is compiled in here). Every nonlinear simulation (the single env, the native
vector env, the rollouts and the tests) goes through it. The tuner
(``baselines.tuning``, ``baselines.analysis``) does not: it designs and scores
controllers on the linear model of docs/model.md §4 (:mod:`maglev_gym.linear`),
which the tests check against this module's :func:`numerical_linearisation`;
only its final checks of the chosen designs run the env, through rollouts.

State (absolute values, one row per environment, leading axis = batch)::

    x = [I, zdot, G]
        I     coil current [A]
        zdot  carriage vertical velocity [m/s], positive upward
        G     air gap [m], G = G_o + (z_t - z)

Inputs per row: coil voltage ``u`` [V] (applied, after any amplifier limit)
and rail vertical velocity ``zt_dot`` [m/s], both held over the step (zero
order hold).

Equations (ideal magnet; ``k = B_o G_o / I_o``)::

    B_lin = k I / G
    B     = B_lin / (1 + (|B_lin| / B_sat)^n)^(1/n)     (B_sat = inf: B = B_lin)
    F     = F_o (B / B_o)^2
    (M + payload) zddot = F + f_ext - (M + payload) g
    u     = R_eff I + L dI/dt + N A dB/dt,   dG/dt = zt_dot - zdot

With ``h = dB/dB_lin`` the circuit gives::

    dI/dt = (u - R_eff I + N A h k I Gdot / G^2) / (L + N A h k / G)

Integration is classical fixed-step RK4 with ``n_substeps`` per control
period. The equations are written once, in :func:`plant_rhs`; the kernels are
compiled with numba and work on a *structure of arrays* (states (3, n),
parameters (n_params, n), one column per env) so that the batch loop
vectorises. The public functions below take the natural ``(n, 3)`` states and
convert.

Parameter columns follow :data:`maglev_gym.params.KERNEL_FIELDS`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maglev_gym import magnet
from maglev_gym.errors import MaglevGymError
from maglev_gym.magnet import EquilibriumError
from maglev_gym.params import KERNEL_FIELDS, PARAM_INDEX, EMSParams

__all__ = [
    "PhysicsError",
    "EquilibriumError",
    "STATE_NAMES",
    "as_param_matrix",
    "param_columns",
    "flux_ideal",
    "flux_saturating",
    "plant_rhs",
    "rk4_rows",
    "outputs_rows",
    "flux_density",
    "magnet_force",
    "derivatives",
    "rk4_step",
    "transition",
    "equilibrium_state",
    "equilibrium_current",
    "numerical_linearisation",
]

STATE_NAMES = ("current", "velocity", "gap")


class PhysicsError(MaglevGymError, ValueError):
    """An argument of the batched physics functions has the wrong shape."""


_G = PARAM_INDEX["g"]
_BO = PARAM_INDEX["B_o"]
_FO = PARAM_INDEX["F_o"]
_L = PARAM_INDEX["L"]
_BSAT = PARAM_INDEX["B_sat"]
_NSAT = PARAM_INDEX["sat_exponent"]
_FEXT = PARAM_INDEX["f_ext"]
_K = PARAM_INDEX["flux_constant"]
_NAK = PARAM_INDEX["flux_linkage_gain"]
_REFF = PARAM_INDEX["R_eff"]
_INVM = PARAM_INDEX["inv_total_mass"]
_FC = PARAM_INDEX["force_coeff"]


def as_param_matrix(params: EMSParams | np.ndarray, n: int) -> np.ndarray:
    """Broadcast parameters to an ``(n, n_kernel)`` C-contiguous float64 matrix.

    Args:
        params: :class:`EMSParams`, or kernel vectors (:meth:`EMSParams.as_array`),
            shape ``(n_kernel,)`` or ``(n, n_kernel)``.
        n: Batch size.
    """
    arr = params.as_array() if isinstance(params, EMSParams) else np.asarray(params, np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != len(KERNEL_FIELDS):
        raise PhysicsError(
            f"parameter vectors have shape {arr.shape}; allowed: ({len(KERNEL_FIELDS)},) or "
            f"(n, {len(KERNEL_FIELDS)}) (EMSParams.as_array() entries)"
        )
    if arr.ndim == 1:
        arr = np.broadcast_to(arr, (n, arr.shape[0]))
    if arr.shape[0] != n:
        raise PhysicsError(
            f"parameter matrix has {arr.shape[0]} rows; allowed: 1 vector or n = {n} rows"
        )
    return np.ascontiguousarray(arr, dtype=np.float64)


# ------------------------------------------------------------------ flux laws
# A flux law (maglev_gym.magnet, where it is written once) maps the ideal
# (linear) flux density ``B_lin = k I / G`` to the actual ``B`` and returns
# ``h = dB/dB_lin``. The kernels take a loop-invariant flag ``sat`` choosing
# the law; ``rk4_rows`` runs its loop in one branch per law (the flag a constant
# there), so the ideal magnet's straight-line code vectorises (SIMD over the
# batch) while the saturating law's power functions run only where asked for.
flux_ideal = njit(cache=True, inline="always")(magnet.flux_ideal)
flux_saturating = njit(cache=True, inline="always")(magnet.flux_saturating)


def _law(P: np.ndarray) -> bool:
    """The ``sat`` flag for parameter columns ``P`` (n_params, n): any finite ``B_sat``."""
    return not bool(np.isinf(P[_BSAT]).all())


# ------------------------------------------------------------------ equations
@njit(cache=True, inline="always")
def plant_rhs(sat, current, vel, gap, u, zt_dot, P, i):
    """The equations of docs/model.md §3 for batch row ``i``.

    Args:
        sat: Use :func:`flux_saturating` (else :func:`flux_ideal`).
        current, vel, gap: State ``I`` [A], ``zdot`` [m/s], ``G`` [m].
        u: Coil voltage [V]; zt_dot: rail velocity [m/s].
        P: Parameter columns, shape (n_params, n) (structure of arrays).
        i: Row.

    Returns:
        ``(dI/dt, zddot, dG/dt, B)``.
    """
    k = P[_K, i]
    # A gap of exactly 0 (off the physical domain) must not raise: treat it as tiny.
    ginv = 1.0 / (gap if gap != 0.0 else 1e-300)
    if sat:
        b, h = flux_saturating(k * current * ginv, P[_BSAT, i], P[_NSAT, i])
    else:
        b, h = flux_ideal(k * current * ginv, P[_BSAT, i], P[_NSAT, i])
    gdot = zt_dot - vel
    nahk = P[_NAK, i] * h
    idot = (u - P[_REFF, i] * current + nahk * current * gdot * ginv * ginv) / (
        P[_L, i] + nahk * ginv
    )
    zddot = (P[_FC, i] * b * b + P[_FEXT, i]) * P[_INVM, i] - P[_G, i]
    return idot, zddot, gdot, b


@njit(cache=True, error_model="numpy")
def rk4_rows(sat, X, U, ZT, P, active, dt, n_sub):
    """Classical RK4 over ``dt`` in ``n_sub`` substeps, in place on active rows.

    Args:
        sat: Flux-law flag (see :func:`plant_rhs`).
        X: States, shape (3, n): rows ``I``, ``zdot``, ``G`` (structure of arrays).
        U, ZT: Held voltage [V] and rail velocity [m/s], shape (n,).
        P: Parameter columns (n_params, n).
        active: Bool (n,); inactive rows are left as they are.
        dt: Period [s]; n_sub: substeps.

    The loop over rows is compiled once per flux law (the flag a constant in each
    branch), so that the ideal law's straight-line code runs SIMD over the batch; with
    NumPy's error model a division by zero gives inf (a non-finite state, terminal)
    instead of raising. Either way every operation on a row is the same, in the same
    order, as in a scalar loop: the results are identical bit for bit.
    """
    h = dt / n_sub
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(n_sub):
        if sat:
            _rk4_pass(True, X, U, ZT, P, active, h, hh, h6)
        else:
            _rk4_pass(False, X, U, ZT, P, active, h, hh, h6)


@njit(cache=True, inline="always", error_model="numpy")
def _rk4_pass(sat, X, U, ZT, P, active, h, hh, h6):
    """One RK4 substep of ``h`` on every active row (``rk4_rows``' loop)."""
    for i in range(X.shape[1]):
        a0 = X[0, i]
        a1 = X[1, i]
        a2 = X[2, i]
        u = U[i]
        z = ZT[i]
        k1a, k1b, k1c, _ = plant_rhs(sat, a0, a1, a2, u, z, P, i)
        k2a, k2b, k2c, _ = plant_rhs(sat, a0 + hh * k1a, a1 + hh * k1b, a2 + hh * k1c, u, z,
                                     P, i)
        k3a, k3b, k3c, _ = plant_rhs(sat, a0 + hh * k2a, a1 + hh * k2b, a2 + hh * k2c, u, z,
                                     P, i)
        k4a, k4b, k4c, _ = plant_rhs(sat, a0 + h * k3a, a1 + h * k3b, a2 + h * k3c, u, z, P, i)
        on = active[i]
        X[0, i] = a0 + h6 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a) if on else a0
        X[1, i] = a1 + h6 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b) if on else a1
        X[2, i] = a2 + h6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c) if on else a2


@njit(cache=True)
def outputs_rows(sat, X, U, ZT, P, zddot_out, b_out):
    """Acceleration [m/s^2] and flux density [T] of each row (NaN off the domain)."""
    for i in range(X.shape[1]):
        c = X[0, i]
        v = X[1, i]
        g = X[2, i]
        if g > 0.0 and math.isfinite(c) and math.isfinite(v) and math.isfinite(g):
            _, acc, _, b = plant_rhs(sat, c, v, g, U[i], ZT[i], P, i)
        else:
            acc = math.nan
            b = math.nan
        zddot_out[i] = acc
        b_out[i] = b


@njit(cache=True)
def _rhs_rows(sat, X, U, ZT, P, out):
    for i in range(X.shape[1]):
        a, b, c, _ = plant_rhs(sat, X[0, i], X[1, i], X[2, i], U[i], ZT[i], P, i)
        out[0, i] = a
        out[1, i] = b
        out[2, i] = c


# --------------------------------------------------------------- batched API
def param_columns(params, n: int) -> np.ndarray:
    """Parameters as C-contiguous columns, shape (n_params, n) (the kernels' layout)."""
    return np.ascontiguousarray(as_param_matrix(params, n).T)


def _rows(a, n) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float64), (n,)))


def _soa(x) -> np.ndarray:
    x = np.atleast_2d(np.asarray(x, np.float64))
    if x.ndim != 2 or x.shape[-1] != len(STATE_NAMES):
        raise PhysicsError(
            f"states have shape {x.shape}; allowed: (3,) or (n, 3) ([I, zdot, G] per row)"
        )
    return np.array(x.T, dtype=np.float64, order="C", copy=True)  # kernels work in place


def flux_density(current, gap, params) -> np.ndarray:
    """Flux density B [T] for batched current [A] and gap [m]."""
    current = np.atleast_1d(np.asarray(current, np.float64))
    n = current.shape[0]
    P = param_columns(params, n)
    X = np.stack([current, np.zeros(n), _rows(gap, n)])
    zddot, b = np.empty(n), np.empty(n)
    outputs_rows(_law(P), X, np.zeros(n), np.zeros(n), P, zddot, b)
    return b


def magnet_force(current, gap, params) -> np.ndarray:
    """Magnet lift force F = F_o (B/B_o)^2 [N], batched."""
    current = np.atleast_1d(np.asarray(current, np.float64))
    M = as_param_matrix(params, current.shape[0])
    b = flux_density(current, gap, M)
    return M[:, _FO] * (b / M[:, _BO]) ** 2


def derivatives(x, u, zt_dot, params) -> np.ndarray:
    """State derivative ``[dI/dt, zddot, dG/dt]`` for a batch ``x`` of shape (n, 3)."""
    X = _soa(x)
    n = X.shape[1]
    P = param_columns(params, n)
    out = np.empty((3, n))
    _rhs_rows(_law(P), X, _rows(u, n), _rows(zt_dot, n), P, out)
    return out.T.copy()


def rk4_step(x, u, zt_dot, dt: float, n_substeps: int, params) -> np.ndarray:
    """Advance a batch of states by ``dt`` with ``n_substeps`` RK4 steps (ZOH inputs)."""
    return transition(x, u, zt_dot, dt, n_substeps, params)[0]


def transition(x, u, zt_dot, dt: float, n_substeps: int, params):
    """One control period of the plant, batched.

    Args:
        x: States, shape (n, 3): [I (A), zdot (m/s), G (m)].
        u: Applied coil voltage (V), shape (n,) or scalar.
        zt_dot: Rail vertical velocity (m/s) held over the step, (n,) or scalar.
        dt: Control period (s).
        n_substeps: RK4 substeps per period (>= 1).
        params: :class:`EMSParams` or an (n, n_params) / (n_params,) array.

    Returns:
        ``(x_next, zddot, b)``: next states (n, 3), carriage acceleration at the
        end of the step (m/s^2, with the held inputs) and flux density (T).
        Rows whose state has left the physical domain (G <= 0 or non-finite)
        get NaN acceleration and flux.
    """
    X = _soa(x)
    n = X.shape[1]
    P = param_columns(params, n)
    U, ZT = _rows(u, n), _rows(zt_dot, n)
    sat = _law(P)
    rk4_rows(sat, X, U, ZT, P, np.ones(n, dtype=np.bool_), float(dt), int(n_substeps))
    zddot, b = np.empty(n), np.empty(n)
    outputs_rows(sat, X, U, ZT, P, zddot, b)
    return X.T.copy(), zddot, b


# ----------------------------------------------------------- operating point
equilibrium_current = magnet.equilibrium_current


def equilibrium_state(params: EMSParams) -> np.ndarray:
    """Equilibrium state ``[I_eq, 0, G_o]`` (shape (3,))."""
    return np.array([equilibrium_current(params), 0.0, params.G_o])


def numerical_linearisation(params: EMSParams, eps: float = 1e-6):
    """Central-difference Jacobians of the nonlinear model at equilibrium.

    Returns ``(A, B_u, B_zt)`` in the linear coordinates of docs/model.md §4,
    ``x = [i, zdot, z_t - z]`` (deviations), inputs ``u - u_eq`` and ``zt_dot``.
    The gap deviation is ``G - G_o``, so the Jacobian in (I, zdot, G) is already
    the Jacobian in these coordinates.
    """
    x0 = equilibrium_state(params)
    u0 = params.R_eff * x0[0]
    scale = np.array([params.I_o, 1.0, params.G_o])
    A = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = eps * scale[j]
        fp = derivatives(x0 + dx, u0, 0.0, params)[0]
        fm = derivatives(x0 - dx, u0, 0.0, params)[0]
        A[:, j] = (fp - fm) / (2 * dx[j])
    du = eps * max(abs(u0), 1.0)
    B_u = (derivatives(x0, u0 + du, 0.0, params)[0] - derivatives(x0, u0 - du, 0.0, params)[0]) / (
        2 * du
    )
    dv = eps
    B_zt = (derivatives(x0, u0, dv, params)[0] - derivatives(x0, u0, -dv, params)[0]) / (2 * dv)
    return A, B_u.reshape(3, 1), B_zt.reshape(3, 1)
