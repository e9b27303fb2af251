"""Kalman estimator tuning as a vectorised pymoo problem (docs/model.md §8.2).

**Decision variables** (3, log10 scale): ``x = log10([W_i, W_zdot, W_gap])``,
the diagonal of the process-noise intensity ``W`` of
:class:`baselines.kalman.SteadyStateKalman`, within :data:`KALMAN_BOUNDS`
(wide: effectively ``[0, large]`` for ``W_i`` and ``W_gap``). The
measurement noise ``V`` stays the paper's (:func:`baselines.kalman.default_V`,
the square of 1 % of each signal's level): the steady-state gain depends only
on the ratio ``W : V``, so tuning ``W`` alone loses nothing.

**Objectives** (2, minimised): the integral absolute error between the
measured and the estimated gap, relative to the integral of ``|measured gap
deviation|`` (our reading of the source's "0.05", docs/model.md §9):

* ``det_iae``: deterministic response (gradient S-curve, no sensor noise):
  ``sum_k |gap_k - gap_hat_k| / sum_k |gap_k|`` over the same window as
  :func:`baselines.analysis.deterministic_batch` (transition end + 6 s);
* ``sto_iae``: stochastic response (rough track **and** the sensors' noise on
  the estimator's current and flux inputs): for these stationary Gaussian
  signals ``E|e| / E|gap| = std(e) / std(gap)`` exactly, computed from
  discrete Lyapunov equations (no sampling error).

"Measured gap" is the gap the gap sensor would read without its own noise
(the true gap): with the sensor's noise in the reference, its 0.15 mm alone
would put a floor of about 10 % under ``sto_iae``.

**Constraints** (2): ``det_iae / 0.05 - 1 <= 0`` and ``sto_iae / 0.05 - 1 <= 0``
(limit :attr:`KalmanProblem.iae_max`). pymoo's constrained domination replaces
the source's penalty functions.

**Fast evaluation.** The filter (``x+ = (I - K C)(Ad x + Bud u) + K y``) runs on
a linear plant whose model it knows exactly, so its error ``e = x - x_hat``
obeys ``e[k+1] = (I - K C)(Ad e[k] + Bztd w[k]) - K v[k+1]``: it does not depend
on the controller, only on the rail velocity ``w`` and the measurement noise
``v``. The controller (default the published one; any gains) sets the
denominators: the closed loop's gap response (deterministic trace from
:func:`baselines.analysis.deterministic_batch`, stochastic variance from the
loop's Lyapunov equation with track and sensor noise). The deterministic error
is a batched time simulation over the population (numba); the stochastic one a
batched 3x3 Lyapunov solve. ``tests/test_tune.py`` checks both against a
simulation of the full loop with :class:`~baselines.kalman.SteadyStateKalman`.

The gain is the filter-form ``K = P C'(C P C' + V)^-1`` of the discrete
steady-state Riccati equation for ``(Ad, C, W dt, V)``, as
:class:`~baselines.kalman.SteadyStateKalman` computes it (here solved for the
whole population at once by structured doubling, :func:`kalman_gains_batch`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import scipy.linalg
from numba import njit
from pymoo.core.problem import Problem

from baselines import analysis as an
from baselines.controllers import PAPER_GAINS, ClassicalGains
from baselines.kalman import default_V, default_W, discrete_model
from baselines.tuning.controller_problem import BIG, CAP, TuningError, check_bounds
from maglev_gym.params import EMSParams
from maglev_gym.sensors import SensorSpec
from maglev_gym.track import TrackSpec, step_mean_velocities

__all__ = [
    "KALMAN_BOUNDS",
    "KALMAN_OBJECTIVES",
    "KALMAN_CONSTRAINTS",
    "W_FIELDS",
    "kalman_gains_batch",
    "KalmanProblem",
]

W_FIELDS: tuple[str, ...] = ("W_i", "W_zdot", "W_gap")
"""Order of the decision vector (diagonal of ``W``)."""

KALMAN_BOUNDS: dict[str, tuple[float, float]] = {
    "W_i": (1e-12, 1e6),
    "W_zdot": (1e-10, 1e8),
    "W_gap": (1e-16, 1e2),
}
"""Search bounds of ``W``'s diagonal (natural units: A^2/s, (m/s^2)^2 s, m^2/s), searched
as log10. The default ``W`` is about (40, 1e-5, 1e-4). The lower bounds of ``W_i`` and
``W_gap`` are effectively zero: the tuned filters drive both there (they do best modelling
the rail disturbance as a force, ``W_zdot``, alone)."""

KALMAN_OBJECTIVES: tuple[str, ...] = ("det_iae", "sto_iae")
"""Objectives (relative IAE of the estimated gap), both minimised."""

KALMAN_CONSTRAINTS: tuple[str, ...] = ("det_iae", "sto_iae")
"""Constraint names (each relative IAE <= ``iae_max``)."""


def _dare_sda(A: np.ndarray, G: np.ndarray, H: np.ndarray, iters: int = 80,
              rtol: float = 1e-13) -> tuple[np.ndarray, np.ndarray]:
    """Batched structured doubling for ``X = A' X (I + G X)^-1 A + H`` (Chu et al. 2004).

    Args:
        A: (n, n). G: (n, n) (>= 0). H: (P, n, n) (>= 0).

    Returns:
        ``(X, converged)``: (P, n, n) and (P,) bool.
    """
    P, n, _ = H.shape
    eye = np.eye(n)
    Ak = np.broadcast_to(A, (P, n, n)).copy()
    Gk = np.broadcast_to(G, (P, n, n)).copy()
    Hk = H.copy()
    conv = np.zeros(P, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(iters):
            Wm = eye + Gk @ Hk
            WiA = np.linalg.solve(Wm, Ak)
            WiG = np.linalg.solve(Wm, Gk)
            AkT = np.swapaxes(Ak, 1, 2)
            H_new = Hk + AkT @ Hk @ WiA
            Gk = Gk + Ak @ WiG @ AkT
            Ak = Ak @ WiA
            scale = np.abs(H_new).max(axis=(1, 2))
            conv = np.abs(H_new - Hk).max(axis=(1, 2)) <= rtol * scale
            Hk = H_new
            if conv.all():
                break
    conv &= np.all(np.isfinite(Hk), axis=(1, 2))
    return 0.5 * (Hk + np.swapaxes(Hk, 1, 2)), conv


def kalman_gains_batch(W: np.ndarray, params: EMSParams | None = None, dt: float = 1e-3,
                       V: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """Filter-form steady-state gains for a population of diagonal ``W``.

    The a-priori covariance solves ``P = Ad P Ad' - Ad P C'(C P C' + V)^-1 C P Ad'
    + W dt`` (batched structured doubling; designs where it does not converge
    fall back to ``scipy.linalg.solve_discrete_are``), ``K = P C'(C P C' + V)^-1``.

    Args:
        W: ``(P, 3)`` diagonals of the process-noise intensity.
        params: Plant parameters.
        dt: Sampling period [s].
        V: Measurement noise per-sample variance (2, 2) (default :func:`default_V`).

    Returns:
        ``(K, ok)``: ``K`` (P, 3, 2) (``nan`` where no solution was found),
        ``ok`` (P,) bool.
    """
    p = params or EMSParams()
    V = default_V(p) if V is None else np.asarray(V, dtype=float)
    _, _, C, Ad, _ = discrete_model(p, dt)
    W = np.atleast_2d(np.asarray(W, dtype=float))
    Q = np.zeros((W.shape[0], 3, 3))
    Q[:, np.arange(3), np.arange(3)] = W * dt
    Pm, ok = _dare_sda(Ad.T, C.T @ np.linalg.solve(V, C), Q)
    for j in np.flatnonzero(~ok):
        try:
            Pm[j] = scipy.linalg.solve_discrete_are(Ad.T, C.T, Q[j], V)
            ok[j] = bool(np.all(np.isfinite(Pm[j])))
        except (np.linalg.LinAlgError, ValueError):
            ok[j] = False
    S = C[None] @ Pm @ C.T[None] + V[None]
    K = np.swapaxes(np.linalg.solve(S, C[None] @ Pm), 1, 2)  # P C' S^-1 (S, P symmetric)
    K[~ok] = np.nan
    return K, ok


@njit(cache=True)
def _error_sim(F, G, w, out):  # pragma: no cover - numba
    """Gap error ``e[k][2]`` of ``e[k+1] = F e[k] + G w[k]``, ``e[0] = 0``, per design."""
    P = F.shape[0]
    e = np.zeros(3)
    en = np.zeros(3)
    for p in range(P):
        for i in range(3):
            e[i] = 0.0
        for k in range(w.shape[0]):
            out[p, k] = e[2]
            for i in range(3):
                acc = G[p, i] * w[k]
                for j in range(3):
                    acc += F[p, i, j] * e[j]
                en[i] = acc
            for i in range(3):
                e[i] = en[i]
    return out


class KalmanProblem(Problem):
    """NSGA-II problem over the Kalman filter's ``W`` (module docstring).

    Args:
        gains: Controller closing the loop (default the published one).
        params: Plant parameters.
        dt: Control / filter period [s].
        method: Controller discretisation.
        V: Filter's measurement noise (default :func:`default_V`).
        sensors: Actual sensor noise in the stochastic response (default the env's).
        noise_scale: Multiplier on the actual sensor noise (1 = the env's; a study knob).
        iae_max: Constraint limit on each relative IAE (default 0.05).
        stochastic_track, deterministic_track: Track inputs.
        bounds: ``W`` bounds (default :data:`KALMAN_BOUNDS`).

    Raises:
        TuningError: bad ``dt``, ``noise_scale``, ``iae_max`` or bounds; an
            unstable closed loop.
    """

    def __init__(
        self,
        gains: ClassicalGains = PAPER_GAINS,
        params: EMSParams | None = None,
        dt: float = 1e-3,
        method: str = "tustin",
        V: Any = None,
        sensors: SensorSpec | None = None,
        noise_scale: float = 1.0,
        iae_max: float = 0.05,
        stochastic_track: TrackSpec = an.DEFAULT_STOCHASTIC_TRACK,
        deterministic_track: TrackSpec = an.DEFAULT_DETERMINISTIC_TRACK,
        bounds: dict[str, tuple[float, float]] | None = None,
    ) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise TuningError(f"dt = {dt!r} s must be finite and > 0")
        if not (math.isfinite(noise_scale) and noise_scale >= 0):
            raise TuningError(f"noise_scale = {noise_scale!r} must be finite and >= 0")
        if not (math.isfinite(iae_max) and 0 < iae_max < 1):
            raise TuningError(f"iae_max = {iae_max!r} must be in (0, 1)")
        if not isinstance(gains, ClassicalGains):
            raise TuningError(f"gains must be ClassicalGains, got {type(gains).__name__}")
        self.var_bounds = check_bounds(KALMAN_BOUNDS if bounds is None else bounds, W_FIELDS)
        self.gains = gains
        self.params = params or EMSParams()
        self.dt = float(dt)
        self.method = method
        self.V = default_V(self.params) if V is None else np.asarray(V, dtype=float)
        base = sensors or SensorSpec()
        s = float(noise_scale)
        self.sensors = replace(base, gap_noise=base.gap_noise * s, flux_noise=base.flux_noise * s,
                               current_noise=base.current_noise * s,
                               accel_noise=base.accel_noise * s)
        self.noise_scale = s
        self.iae_max = float(iae_max)
        self.stochastic_track = stochastic_track
        self.deterministic_track = deterministic_track
        self._prepare()
        xl = np.log10([self.var_bounds[n][0] for n in W_FIELDS])
        xu = np.log10([self.var_bounds[n][1] for n in W_FIELDS])
        super().__init__(n_var=3, n_obj=2, n_ieq_constr=2, xl=xl, xu=xu)

    def _prepare(self) -> None:
        """Loop-side quantities shared by every individual (denominators, inputs)."""
        p, dt = self.params, self.dt
        _, _, C, Ad, _ = discrete_model(p, dt)
        self.C, self.Ad = C, Ad
        self.Bztd = an.plant_model(p, dt).Bztd
        _, stable = an.poles_batch(self.gains, p, dt, "discrete", self.method)
        if not stable[0]:
            raise TuningError(f"the controller {self.gains} does not stabilise the discrete loop")
        det = an.deterministic_batch(self.gains, p, dt, self.deterministic_track, self.method,
                                     return_traces=True)
        self.t = det["t"]
        self.gap_det = det["gap"][0]
        self.w_det = np.ascontiguousarray(
            step_mean_velocities(self.t, dt, self.deterministic_track))
        self.det_denominator = float(np.abs(self.gap_det).sum())
        cl = an.closed_loop(self.gains, p, dt, "discrete", self.method)
        q = self.stochastic_track.intensity
        S = np.diag([self.sensors.gap_noise**2, self.sensors.flux_noise**2])
        Q = ((q / dt) * cl.B_w[:, :, None] * cl.B_w[:, None, :]
             + np.einsum("pia,ab,pjb->pij", cl.B_n, S, cl.B_n))
        X = an.lyap_batch(cl.A, Q, True)
        self.gap_std = float(math.sqrt(X[0, 2, 2]))
        self.q = q
        self.V_true = np.diag([self.sensors.current_noise**2, self.sensors.flux_noise**2])

    # ------------------------------------------------------------ conversions
    @staticmethod
    def W_from_x(x: Any) -> np.ndarray:
        """``W`` diagonals ``(P, 3)`` from decision vectors ``log10(W)``."""
        return 10.0 ** np.atleast_2d(np.asarray(x, dtype=float))

    @staticmethod
    def x_from_W(W: Any) -> np.ndarray:
        """Decision vectors from ``W`` diagonals (``(3,)``, ``(P, 3)`` or a (3, 3) diagonal)."""
        W = np.asarray(W, dtype=float)
        if W.shape == (3, 3):
            W = np.diag(W)
        return np.log10(np.atleast_2d(W))

    def describe(self) -> dict[str, Any]:
        """Plain-dict description (written to outputs, checked on resume)."""
        return {
            "kind": "kalman",
            "dt": self.dt,
            "method": self.method,
            "controller_gains": self.gains.to_dict(),
            "V": self.V.tolist(),
            "noise_scale": self.noise_scale,
            "sensors": self.sensors.to_dict(),
            "iae_max": self.iae_max,
            "bounds": {n: list(v) for n, v in self.var_bounds.items()},
            "variables": [f"log10({n})" for n in W_FIELDS],
            "objectives": list(KALMAN_OBJECTIVES),
            "constraints": list(KALMAN_CONSTRAINTS),
            "stochastic_track": self.stochastic_track.to_dict(),
            "deterministic_track": self.deterministic_track.to_dict(),
            "params": self.params.to_dict(),
        }

    # -------------------------------------------------------------- figures
    def figures(self, x: Any, return_traces: bool = False) -> dict[str, np.ndarray]:
        """Figures of decision vectors ``x`` ``(P, 3)`` (batched).

        Returns:
            ``det_iae``, ``sto_iae`` (relative IAE), ``det_err_peak`` [m],
            ``sto_err_rms`` [m], ``ok`` (Riccati solved, filter stable), ``K``
            (P, 3, 2) and, with ``return_traces``, ``t`` and ``det_err`` (P, T).
        """
        W = self.W_from_x(x)
        K, ok = kalman_gains_batch(W, self.params, self.dt, self.V)
        P = W.shape[0]
        IKC = np.eye(3)[None] - np.einsum("pij,jk->pik", np.nan_to_num(K), self.C)
        F = IKC @ self.Ad
        Gw = IKC @ self.Bztd
        ok &= np.abs(np.linalg.eigvals(F)).max(axis=1) < 1.0
        F = np.where(ok[:, None, None], F, 0.0)
        Gw = np.where(ok[:, None], Gw, 0.0)
        err = np.empty((P, self.t.size))
        _error_sim(np.ascontiguousarray(F), np.ascontiguousarray(Gw), self.w_det, err)
        Kz = np.nan_to_num(K)
        Qe = ((self.q / self.dt) * Gw[:, :, None] * Gw[:, None, :]
              + np.einsum("pia,ab,pjb->pij", Kz, self.V_true, Kz))
        Pe = an.lyap_batch(F, Qe, True)
        sto_rms = np.sqrt(np.abs(Pe[:, 2, 2]))
        out = {
            "det_iae": np.where(ok, np.abs(err).sum(axis=1) / self.det_denominator, np.inf),
            "sto_iae": np.where(ok, sto_rms / self.gap_std, np.inf),
            "det_err_peak": np.where(ok, np.abs(err).max(axis=1), np.inf),
            "sto_err_rms": np.where(ok, sto_rms, np.inf),
            "ok": ok,
            "K": K,
        }
        if return_traces:
            out.update(t=self.t, det_err=err)
        return out

    def objectives(self, figs: dict[str, np.ndarray]) -> np.ndarray:
        """``F`` (P, 2); non-finite -> :data:`BIG`."""
        F = np.stack([figs[k] for k in KALMAN_OBJECTIVES], axis=1)
        return np.where(np.isfinite(F), np.minimum(F, BIG), BIG)

    def constraints(self, figs: dict[str, np.ndarray]) -> np.ndarray:
        """``G`` (P, 2): ``iae / iae_max - 1`` clipped at :data:`CAP`."""
        G = np.stack([figs[k] for k in KALMAN_CONSTRAINTS], axis=1) / self.iae_max - 1.0
        return np.where(np.isfinite(G), np.minimum(G, CAP), CAP)

    def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        figs = self.figures(x)
        out["F"] = self.objectives(figs)
        out["G"] = self.constraints(figs)

    def rows(self, x: Any) -> list[dict[str, Any]]:
        """One flat dict per design: ``W``, figures, constraints, feasibility, gain ``K``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        figs = self.figures(x)
        G = self.constraints(figs)
        W = self.W_from_x(x)
        out = []
        for p in range(x.shape[0]):
            row: dict[str, Any] = {n: float(W[p, j]) for j, n in enumerate(W_FIELDS)}
            for k in ("det_iae", "sto_iae", "det_err_peak", "sto_err_rms"):
                row[k] = float(figs[k][p])
            for j, n in enumerate(KALMAN_CONSTRAINTS):
                row[f"G_{n}"] = float(G[p, j])
            row["cv"] = float(np.maximum(G[p], 0.0).sum())
            row["feasible"] = bool(figs["ok"][p] and row["cv"] <= 0.0)
            row["K"] = figs["K"][p].tolist()
            out.append(row)
        return out

    def default_row(self) -> dict[str, Any]:
        """:meth:`rows` of :func:`baselines.kalman.default_W` (the reference design)."""
        return self.rows(self.x_from_W(default_W(self.params)))[0]
