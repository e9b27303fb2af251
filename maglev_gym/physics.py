"""Nonlinear EMS quarter-car physics as pure, batched functions.

This module is the only place where the equations of spec section 3 are
written. Every caller (the single env, the native vector env, the tuner's
time simulations and the tests) goes through it.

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
period. The kernels are compiled with numba; each also has a pure-Python
``.py_func`` with the same code.

Parameter rows follow :data:`maglev_gym.params.PARAM_FIELDS`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from maglev_gym.params import PARAM_INDEX, EMSParams

__all__ = [
    "STATE_NAMES",
    "as_param_matrix",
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

_MASS = PARAM_INDEX["mass"]
_PAYLOAD = PARAM_INDEX["payload"]
_G = PARAM_INDEX["g"]
_GO = PARAM_INDEX["G_o"]
_BO = PARAM_INDEX["B_o"]
_IO = PARAM_INDEX["I_o"]
_FO = PARAM_INDEX["F_o"]
_R = PARAM_INDEX["R"]
_RF = PARAM_INDEX["R_factor"]
_L = PARAM_INDEX["L"]
_N = PARAM_INDEX["N"]
_A = PARAM_INDEX["A"]
_BSAT = PARAM_INDEX["B_sat"]
_NSAT = PARAM_INDEX["sat_exponent"]
_FEXT = PARAM_INDEX["f_ext"]


def as_param_matrix(params: EMSParams | np.ndarray, n: int) -> np.ndarray:
    """Broadcast parameters to an ``(n, n_params)`` C-contiguous float64 matrix."""
    arr = params.as_array() if isinstance(params, EMSParams) else np.asarray(params, np.float64)
    if arr.ndim == 1:
        arr = np.broadcast_to(arr, (n, arr.shape[0]))
    if arr.shape[0] != n:
        raise ValueError(f"parameter matrix has {arr.shape[0]} rows, expected {n}")
    return np.ascontiguousarray(arr, dtype=np.float64)


# ---------------------------------------------------------------- scalar core
@njit(cache=True, inline="always")
def _flux_scalar(current, gap, p):
    """Return (B, dB/dB_lin, B_lin) for one magnet."""
    b_lin = p[_BO] * p[_GO] / p[_IO] * current / gap
    bsat = p[_BSAT]
    if math.isinf(bsat):
        return b_lin, 1.0, b_lin
    n = p[_NSAT]
    r = abs(b_lin) / bsat
    s = 1.0 + r**n
    b = b_lin * s ** (-1.0 / n)
    # d/db_lin [b_lin s^(-1/n)] = s^(-1/n) - b_lin (1/n) s^(-1/n-1) n r^(n-1) sign/bsat
    h = s ** (-1.0 / n) - r**n * s ** (-1.0 / n - 1.0)
    return b, h, b_lin


@njit(cache=True, inline="always")
def _deriv_scalar(current, vel, gap, u, zt_dot, p):
    """Time derivatives (dI/dt, zddot, dG/dt) of one quarter-car."""
    k = p[_BO] * p[_GO] / p[_IO]
    b, h, _ = _flux_scalar(current, gap, p)
    gdot = zt_dot - vel
    na = p[_N] * p[_A]
    r_eff = p[_R] * p[_RF]
    idot = (u - r_eff * current + na * h * k * current * gdot / (gap * gap)) / (
        p[_L] + na * h * k / gap
    )
    m = p[_MASS] + p[_PAYLOAD]
    force = p[_FO] * (b / p[_BO]) ** 2
    zddot = (force + p[_FEXT]) / m - p[_G]
    return idot, zddot, gdot


@njit(cache=True)
def _rk4_scalar(x0, x1, x2, u, zt_dot, dt, n_sub, p):
    h = dt / n_sub
    for _ in range(n_sub):
        k1a, k1b, k1c = _deriv_scalar(x0, x1, x2, u, zt_dot, p)
        k2a, k2b, k2c = _deriv_scalar(
            x0 + 0.5 * h * k1a, x1 + 0.5 * h * k1b, x2 + 0.5 * h * k1c, u, zt_dot, p
        )
        k3a, k3b, k3c = _deriv_scalar(
            x0 + 0.5 * h * k2a, x1 + 0.5 * h * k2b, x2 + 0.5 * h * k2c, u, zt_dot, p
        )
        k4a, k4b, k4c = _deriv_scalar(x0 + h * k3a, x1 + h * k3b, x2 + h * k3c, u, zt_dot, p)
        x0 = x0 + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
        x1 = x1 + h / 6.0 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
        x2 = x2 + h / 6.0 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
    return x0, x1, x2


# --------------------------------------------------------------- batched API
@njit(cache=True)
def _flux_batch(current, gap, P, out):
    for i in range(current.shape[0]):
        out[i] = _flux_scalar(current[i], gap[i], P[i])[0]
    return out


@njit(cache=True)
def _deriv_batch(x, u, zt_dot, P, out):
    for i in range(x.shape[0]):
        a, b, c = _deriv_scalar(x[i, 0], x[i, 1], x[i, 2], u[i], zt_dot[i], P[i])
        out[i, 0] = a
        out[i, 1] = b
        out[i, 2] = c
    return out


@njit(cache=True)
def _transition_batch(x, u, zt_dot, dt, n_sub, P, x_out, zddot_out, b_out):
    for i in range(x.shape[0]):
        p = P[i]
        a, b, c = _rk4_scalar(x[i, 0], x[i, 1], x[i, 2], u[i], zt_dot[i], dt, n_sub, p)
        x_out[i, 0] = a
        x_out[i, 1] = b
        x_out[i, 2] = c
        if c > 0.0 and math.isfinite(a) and math.isfinite(c):
            _, acc, _ = _deriv_scalar(a, b, c, u[i], zt_dot[i], p)
            b_out[i] = _flux_scalar(a, c, p)[0]
        else:
            acc = math.nan
            b_out[i] = math.nan
        zddot_out[i] = acc


def _rows(a, n) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(np.asarray(a, np.float64), (n,)))


def flux_density(current, gap, params) -> np.ndarray:
    """Flux density B [T] for batched current [A] and gap [m]."""
    current = np.atleast_1d(np.asarray(current, np.float64))
    n = current.shape[0]
    P = as_param_matrix(params, n)
    return _flux_batch(_rows(current, n), _rows(gap, n), P, np.empty(n))


def magnet_force(current, gap, params) -> np.ndarray:
    """Magnet lift force F = F_o (B/B_o)^2 [N], batched."""
    current = np.atleast_1d(np.asarray(current, np.float64))
    P = as_param_matrix(params, current.shape[0])
    b = flux_density(current, gap, P)
    return P[:, _FO] * (b / P[:, _BO]) ** 2


def derivatives(x, u, zt_dot, params) -> np.ndarray:
    """State derivative ``[dI/dt, zddot, dG/dt]`` for a batch ``x`` of shape (n, 3)."""
    x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, np.float64)))
    n = x.shape[0]
    return _deriv_batch(x, _rows(u, n), _rows(zt_dot, n), as_param_matrix(params, n),
                        np.empty((n, 3)))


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
    x = np.ascontiguousarray(np.atleast_2d(np.asarray(x, np.float64)))
    n = x.shape[0]
    x_out = np.empty_like(x)
    zddot = np.empty(n)
    b = np.empty(n)
    _transition_batch(x, _rows(u, n), _rows(zt_dot, n), float(dt), int(n_substeps),
                      as_param_matrix(params, n), x_out, zddot, b)
    return x_out, zddot, b


# ----------------------------------------------------------- operating point
def equilibrium_current(params: EMSParams, gap: float | None = None) -> float:
    """Current [A] whose lift balances the load at ``gap`` (default ``G_o``).

    Solves ``F_o (B(I, G)/B_o)^2 + f_ext = (M + payload) g`` for ``I > 0`` by
    bisection (closed form for the ideal magnet).

    Raises:
        ValueError: the load cannot be lifted (saturation caps the force).
    """
    gap = params.G_o if gap is None else float(gap)
    need = params.total_mass * params.g - params.f_ext
    if need <= 0:
        raise ValueError(f"net load {need!r} N must be > 0 for a suspended equilibrium")
    b_need = params.B_o * math.sqrt(need / params.F_o)
    k = params.flux_constant
    if math.isinf(params.B_sat):
        return b_need * gap / k
    if b_need >= params.B_sat:
        raise ValueError(
            f"flux {b_need:.3f} T needed for the load exceeds B_sat = {params.B_sat} T"
        )
    p = params.as_array()
    lo, hi = 0.0, b_need * gap / k
    while _flux_scalar(hi, gap, p)[0] < b_need:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _flux_scalar(mid, gap, p)[0] < b_need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def equilibrium_state(params: EMSParams) -> np.ndarray:
    """Equilibrium state ``[I_eq, 0, G_o]`` (shape (3,))."""
    return np.array([equilibrium_current(params), 0.0, params.G_o])


def numerical_linearisation(params: EMSParams, eps: float = 1e-6):
    """Central-difference Jacobians of the nonlinear model at equilibrium.

    Returns ``(A, B_u, B_zt)`` in the linear coordinates of spec section 4,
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
