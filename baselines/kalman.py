"""Kalman estimator of the EMS state from current and flux (docs/model.md §8.2).

Model (linear coordinates ``x = [i, zdot, gap_dev]``)::

    xdot = A x + B_u (u - u_o) + w,     y = [i, b] = C x + v,

``C`` = first two rows of the paper's ``C_m`` (``b = K_i i - K_g gap_dev``, which
is what makes the gap observable without the gap sensor), ``B_w = I_3``,
``W = diag(W_i, W_zdot, W_gap)`` the process-noise intensity and
``V = diag(V_i, V_b)`` the measurement noise.

**Discretisation (default, fast).** The filter runs at the control period
``dt`` on the ZOH-discretised plant ``(Ad, Bud)``. The continuous intensity
``W`` becomes the per-step covariance ``W dt`` (first-order approximation of
``int_0^dt e^(A s) W e^(A' s) ds``); ``V`` is read as the **per-sample**
variance of the measurements (spec: "the square of 1 % of that signal's
peak", as for a sampled sensor). The steady-state gain is ``control.dlqe(Ad,
I, C, W dt, V)``; the continuous Kalman-Bucy gain of the same design,
``control.lqe(A, I, C, W, V dt)`` (``V dt``: the intensity of white noise of
per-sample variance ``V``), is available as :attr:`SteadyStateKalman.L_continuous`
for reference. It is computed on first access only: for extreme ``W`` (e.g.
``diag(1e3, 6e2, 3e-8)``, reachable by the tuner's wide bounds) the continuous
Riccati solver rejects the problem as ill-conditioned although the discrete
filter is fine; the property is then ``None`` and
:attr:`SteadyStateKalman.L_continuous_error` says why.

**Default noise.** ``V = diag((0.01 I_o)^2, (0.01 B_o)^2)``: 1 % of the nominal
values, used in place of the deterministic response's peaks (which are close
to them: the peaks are ``I_o`` and ``B_o`` plus a few per cent). This equals the
env's default sensor noise. ``W``: see :func:`default_W`.

**Timing.** The observation ``y_k`` arrives at the end of period ``k``; the
voltage applied over that period, ``u_{k-1}``, is known. One call
``update(obs, u_prev)`` predicts ``x_{k|k-1} = Ad x_{k-1|k-1} + Bud (u_prev -
u_o)`` and corrects ``x_{k|k} = x_{k|k-1} + K (y_k - C x_{k|k-1})`` with the
filter-form gain ``K = P C'(C P C' + V)^-1`` (``P`` the a-priori steady-state
covariance; dlqe's predictor gain is ``Ad K``).
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any

import numpy as np
from numba import njit

from baselines.zoh import zoh
from maglev_gym.errors import MaglevGymError
from maglev_gym.linear import published_matrices
from maglev_gym.params import EMSParams

__all__ = [
    "KalmanError",
    "default_V",
    "default_W",
    "discrete_model",
    "kalman_step",
    "SteadyStateKalman",
    "FilterPyKalman",
]


class KalmanError(MaglevGymError, ValueError):
    """Invalid Kalman filter configuration or input."""


def default_V(params: EMSParams | None = None) -> np.ndarray:
    """``diag((0.01 I_o)^2, (0.01 B_o)^2)``: measurement noise of current [A^2], flux [T^2]."""
    p = params or EMSParams()
    return np.diag([(0.01 * p.I_o) ** 2, (0.01 * p.B_o) ** 2])


DEFAULT_W_Q = 1e-4
"""Rail-velocity intensity [m^2/s] behind the default ``W`` (about 3.4 x the rough
track's ``2 pi^2 1e-7 * 15 = 2.96e-5``, to allow for the gradient)."""

DEFAULT_W_ZDOT = 1e-5
"""Default ``W_zdot`` [(m/s^2)^2 s]: a force disturbance of about 0.3 % of the weight."""


def default_W(params: EMSParams | None = None, q: float = DEFAULT_W_Q,
              w_zdot: float = DEFAULT_W_ZDOT, scale: float = 1.0) -> np.ndarray:
    """Default (diagonal, docs/model.md §8.2) process-noise intensity ``diag(W_i, W_zdot, W_gap)``.

    The rail velocity (intensity ``q``) enters the plant through
    ``B_zt = [K_g N A/d, 0, 1]``; the diagonal of ``q B_zt B_zt'`` gives
    ``W_i = q (K_g N A/d)^2`` and ``W_gap = q``. With the paper controller on the
    linear loop (rough track + gradient, default sensor noise) this ``q`` was
    the best of a decade sweep (1e-7 ... 1e2 m^2/s): gap error RMS 1.7-1.9e-4 m
    against 2.1e-4 m for a measurement-only estimate. A full covariance
    ``q B_zt B_zt' + diag(...)`` (accepted as ``W``) does better (about 1.3e-4 m)
    because it knows the rail moves current and gap together; the paper's
    diagonal form is the default and the tuner's search space.

    Args:
        params: Plant parameters.
        q: Rail-velocity intensity [m^2/s].
        w_zdot: ``W_zdot``.
        scale: Overall multiplier.
    """
    p = params or EMSParams()
    b_i = p.K_g * p.N * p.A / p.d
    return scale * np.diag([q * b_i**2, w_zdot, q])


def discrete_model(params: EMSParams | None = None, dt: float = 1e-3):
    """``(A, B_u, C, Ad, Bud)``: continuous and ZOH-discretised (:func:`baselines.zoh.zoh`)
    estimator model."""
    m = published_matrices(params or EMSParams())
    A, B_u, C = m.A, m.B_u, m.C[:2]
    Ad, Bud = zoh(A, B_u, dt)
    return A, B_u, C, Ad, Bud


def _check_cov(name: str, X: Any, n: int) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim == 1:
        X = np.diag(X)
    if X.shape != (n, n):
        raise KalmanError(f"{name} must be ({n},) diagonal or ({n}, {n}), got shape {X.shape}")
    if not np.all(np.isfinite(X)) or not np.allclose(X, X.T):
        raise KalmanError(f"{name} must be finite and symmetric, got {X.tolist()}")
    ev = np.linalg.eigvalsh(X)
    if ev.min() < 0 or (name == "V" and ev.min() <= 0):
        raise KalmanError(
            f"{name} must be positive {'definite' if name == 'V' else 'semidefinite'}; "
            f"eigenvalues {ev.tolist()}"
        )
    return X


@njit(cache=True, inline="always")
def kalman_step(x0, x1, x2, du, y0, y1, use_i, use_b, F, G, H, K):  # pragma: no cover
    """One steady-state predict + correct of one env's estimate: the one home of the
    filter step (:class:`SteadyStateKalman` and the FDI kernel of :mod:`baselines.fdi`).

    ``x = [x0, x1, x2]`` is the posterior ``[i, zdot, gap_dev]``: ``x_p = F x + G du``,
    then ``x = x_p + K (y - H x_p)``; returns the new ``(x0, x1, x2)``. ``du =
    u_prev - u_o`` [V]; ``y0``, ``y1``: the current and flux deviations [A, T];
    ``use_i`` / ``use_b`` False: that channel is not corrected (its innovation is
    taken as 0, e.g. a non-finite reading). Scalars in and out, so that the batched
    loops keep the estimate in registers (an in-place version on the state array
    made the FDI step 2.5x slower at 1024 envs).
    """
    p0 = G[0] * du + F[0, 0] * x0 + F[0, 1] * x1 + F[0, 2] * x2
    p1 = G[1] * du + F[1, 0] * x0 + F[1, 1] * x1 + F[1, 2] * x2
    p2 = G[2] * du + F[2, 0] * x0 + F[2, 1] * x1 + F[2, 2] * x2
    e0 = y0 - (H[0, 0] * p0 + H[0, 1] * p1 + H[0, 2] * p2) if use_i else 0.0
    e1 = y1 - (H[1, 0] * p0 + H[1, 1] * p1 + H[1, 2] * p2) if use_b else 0.0
    return (p0 + K[0, 0] * e0 + K[0, 1] * e1, p1 + K[1, 0] * e0 + K[1, 1] * e1,
            p2 + K[2, 0] * e0 + K[2, 1] * e1)


@njit(cache=True)
def _kf_kernel(x, y, du, F, G, H, K):  # pragma: no cover - numba
    """Batched predict + correct in place on ``x`` (n, 3). y: (n, 2), du: (n,)."""
    for j in range(x.shape[0]):
        x[j, 0], x[j, 1], x[j, 2] = kalman_step(x[j, 0], x[j, 1], x[j, 2], du[j], y[j, 0],
                                                y[j, 1], True, True, F, G, H, K)
    return x


class SteadyStateKalman:
    """Steady-state discrete Kalman filter on current and flux (batched over envs).

    Also a :class:`baselines.controllers.GapSource` (``n_states = 3``): pass it as
    ``ClassicalController(gap_source=...)`` to feed the estimated gap.

    Args:
        params: Plant parameters (operating point and linear model).
        dt: Sampling period [s].
        W: Process-noise intensity, (3,) diagonal or (3, 3); default :func:`default_W`.
        V: Measurement noise per-sample variance, (2,) or (2, 2); default :func:`default_V`.
        obs_index: Columns of ``obs`` holding ``(current, flux)``; default ``(2, 1)``.

    Attributes:
        K: (3, 2) filter-form gain. L: (3, 2) dlqe predictor gain (``Ad K``).
        P: (3, 3) a-priori steady-state error covariance.
        L_continuous: (3, 2) continuous Kalman-Bucy gain (reference; lazy, ``None``
            if the continuous Riccati equation cannot be solved, see
            :attr:`L_continuous_error`).
        L_continuous_error: Why ``L_continuous`` is ``None`` (set on its first
            access), else ``None``.
        x_hat: (n_envs, 3) current posterior estimate ``[i, zdot, gap_dev]``.
    """

    n_states = 3

    def __init__(self, params: EMSParams | None = None, dt: float = 1e-3, W: Any = None,
                 V: Any = None, obs_index: tuple[int, int] = (2, 1)) -> None:
        import control

        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise KalmanError(f"dt = {dt!r} s must be finite and > 0")
        self.params = params or EMSParams()
        self.dt = float(dt)
        self.W = _check_cov("W", default_W(self.params) if W is None else W, 3)
        self.V = _check_cov("V", default_V(self.params) if V is None else V, 2)
        self.obs_index = tuple(int(i) for i in obs_index)
        A, B_u, C, Ad, Bud = discrete_model(self.params, self.dt)
        self.A, self.B_u, self.C, self.Ad, self.Bud = A, B_u, C, Ad, Bud
        try:
            L, P, _ = control.dlqe(Ad, np.eye(3), C, self.W * self.dt, self.V)
        except (ValueError, np.linalg.LinAlgError) as exc:
            raise KalmanError(
                f"discrete Riccati equation failed for W = {self.W.tolist()}, "
                f"V = {self.V.tolist()}: {exc}"
            ) from exc
        self.L = np.asarray(L)
        self.P = np.asarray(P)
        self.K = self.P @ C.T @ np.linalg.inv(C @ self.P @ C.T + self.V)
        self.L_continuous_error: str | None = None
        self._G = np.ascontiguousarray(Bud[:, 0])
        self._F = np.ascontiguousarray(Ad)
        self._H = np.ascontiguousarray(C)
        self._Kc = np.ascontiguousarray(self.K)
        self.x_hat = np.zeros((1, 3))

    @cached_property
    def L_continuous(self) -> np.ndarray | None:
        """(3, 2) continuous Kalman-Bucy gain ``lqe(A, I, C, W, V dt)`` (reference only).

        Computed on first access. ``None`` if the continuous Riccati solver
        fails (ill-conditioned for extreme ``W``); the reason is then in
        :attr:`L_continuous_error`. The filter itself never uses it.
        """
        import control

        try:
            Lc, _, _ = control.lqe(self.A, np.eye(3), self.C, self.W, self.V * self.dt)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self.L_continuous_error = (
                f"continuous reference gain lqe(A, I, C, W, V dt) unavailable for "
                f"W = {self.W.tolist()}: {exc}"
            )
            return None
        return np.asarray(Lc)

    # ------------------------------------------------------------ batched use
    def reset(self, n_envs: int = 1) -> np.ndarray:
        """Reset the stored estimate to the operating point for ``n_envs`` envs."""
        self.x_hat = np.zeros((int(n_envs), 3))
        return self.x_hat

    def measurements(self, obs: np.ndarray) -> np.ndarray:
        """``[i, b]`` deviations from ``obs`` (absolute), shape ``(n, 2)``."""
        obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        p = self.params
        y = np.empty((obs.shape[0], 2))
        y[:, 0] = obs[:, self.obs_index[0]] - p.I_o
        y[:, 1] = obs[:, self.obs_index[1]] - p.B_o
        return y

    def step(self, x_post: np.ndarray, obs: np.ndarray, u_prev: Any) -> np.ndarray:
        """Pure step: new posterior from the previous one (no stored state changed).

        Args:
            x_post: (n, 3) previous posterior.
            obs: (n, obs_dim) or (obs_dim,) absolute observation.
            u_prev: Absolute voltage [V] applied over the last period, scalar or (n,).
        """
        y = self.measurements(obs)
        x = np.array(x_post, dtype=np.float64, copy=True).reshape(-1, 3)
        if x.shape[0] != y.shape[0]:
            raise KalmanError(f"state has {x.shape[0]} envs but obs has {y.shape[0]}")
        du = np.broadcast_to(np.asarray(u_prev, dtype=np.float64) - self.params.u_o,
                             (x.shape[0],)).copy()
        return _kf_kernel(x, y, du, self._F, self._G, self._H, self._Kc)

    def update(self, obs: np.ndarray, u_applied: Any) -> np.ndarray:
        """Advance the stored estimate with a new observation.

        Args:
            obs: (n_envs, obs_dim) or (obs_dim,) observation ``[gap, flux, current]``.
            u_applied: Absolute voltage [V] applied over the period that ended
                with ``obs`` (``u_o`` right after a reset).

        Returns:
            The posterior ``x_hat`` (n_envs, 3) = ``[i, zdot, gap_dev]``.
        """
        n = np.atleast_2d(obs).shape[0]
        if self.x_hat.shape[0] != n:
            self.reset(n)
        self.x_hat = self.step(self.x_hat, obs, u_applied)
        return self.x_hat

    @property
    def gap(self) -> np.ndarray:
        """Estimated absolute gap ``G_o + gap_dev`` [m], shape (n_envs,)."""
        return self.params.G_o + self.x_hat[:, 2]

    # ------------------------------------------------------- GapSource protocol
    def initial_state(self, n_envs: int) -> np.ndarray:
        """Zero deviation estimate, shape ``(n_envs, 3)``."""
        return np.zeros((n_envs, 3))

    def __call__(self, obs: np.ndarray, u_prev: np.ndarray, state: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """GapSource: ``(estimated absolute gap (n,), new state (n, 3))``."""
        x = self.step(state, obs, u_prev)
        return self.params.G_o + x[:, 2], x


class FilterPyKalman:
    """Time-varying Kalman filter (``filterpy.kalman.KalmanFilter``) on the same model.

    Single env. Exposes the innovation ``y`` and its covariance ``S`` of the
    last update, and the current gain ``K``.

    Args:
        params, dt, W, V: As :class:`SteadyStateKalman`.
        P0: Initial error covariance (default ``diag(1, 0.01, 1e-6)``).
    """

    def __init__(self, params: EMSParams | None = None, dt: float = 1e-3, W: Any = None,
                 V: Any = None, P0: Any = None) -> None:
        from filterpy.kalman import KalmanFilter

        self.params = params or EMSParams()
        self.dt = float(dt)
        W = _check_cov("W", default_W(self.params) if W is None else W, 3)
        V = _check_cov("V", default_V(self.params) if V is None else V, 2)
        _, _, C, Ad, Bud = discrete_model(self.params, self.dt)
        kf = KalmanFilter(dim_x=3, dim_z=2, dim_u=1)
        kf.F = Ad.copy()
        kf.B = Bud.copy()
        kf.H = C.copy()
        kf.Q = W * self.dt
        kf.R = V.copy()
        self._P0 = np.diag([1.0, 1e-2, 1e-6]) if P0 is None else _check_cov("P0", P0, 3)
        self.kf = kf
        self.reset()

    def reset(self) -> None:
        """Estimate back to the operating point, covariance to ``P0``."""
        self.kf.x = np.zeros((3, 1))
        self.kf.P = self._P0.copy()

    def update(self, obs: np.ndarray, u_applied: float) -> np.ndarray:
        """Predict with ``u_applied`` (absolute V over the last period), correct with ``obs``.

        Returns:
            Posterior ``[i, zdot, gap_dev]``, shape (3,).
        """
        obs = np.asarray(obs, dtype=float).reshape(-1)
        p = self.params
        self.kf.predict(u=np.array([[float(u_applied) - p.u_o]]))
        self.kf.update(np.array([[obs[2] - p.I_o], [obs[1] - p.B_o]]))
        return self.kf.x[:, 0].copy()

    @property
    def innovation(self) -> np.ndarray:
        """Last innovation ``y - C x_prior`` [A, T], shape (2,)."""
        return np.asarray(self.kf.y).reshape(-1)

    @property
    def innovation_cov(self) -> np.ndarray:
        """Last innovation covariance ``S`` (2, 2)."""
        return np.asarray(self.kf.S)

    @property
    def K(self) -> np.ndarray:
        """Current gain (3, 2)."""
        return np.asarray(self.kf.K)

    @property
    def gap(self) -> float:
        """Estimated absolute gap [m]."""
        return self.params.G_o + float(self.kf.x[2, 0])
