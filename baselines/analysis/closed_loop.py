"""The batched closed loop of plant, PA and PI: matrices, python-control form, poles, stability."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from baselines.analysis.common import check_time
from baselines.analysis.plant import plant_model
from baselines.controllers import ClassicalGains, continuous_coefficients, discrete_coefficients
from maglev_gym.params import EMSParams

__all__ = ["ClosedLoop", "closed_loop", "closed_loop_ss", "poles_batch"]


@dataclass(frozen=True)
class ClosedLoop:
    """Batched closed loop ``X' = A X + B_w zt_dot + B_n n``, ``u - u_o = C_u X + D_n n``.

    Attributes:
        A: (P, 5, 5). B_w: (P, 5). B_n: (P, 5, 2) for noise ``[n_gap, n_flux]``.
        C_u: (P, 5). D_n: (P, 2). c_acc: (5,), ``zddot = c_acc @ X``.
        time: ``"discrete"`` or ``"continuous"``. dt: sampling period [s].
    """

    A: np.ndarray
    B_w: np.ndarray
    B_n: np.ndarray
    C_u: np.ndarray
    D_n: np.ndarray
    c_acc: np.ndarray
    time: str
    dt: float


def closed_loop(
    gains: Any,
    params: EMSParams | None = None,
    dt: float = 1e-3,
    time: str = "discrete",
    method: str = "tustin",
) -> ClosedLoop:
    """Batched closed-loop matrices (see :class:`ClosedLoop` and the module docstring)."""
    check_time(time)
    p = params or EMSParams()
    pm = plant_model(p, float(dt))
    if time == "discrete":
        c = discrete_coefficients(gains, dt, method)
        Ap, Bu, Bw = pm.Ad, pm.Bud, pm.Bztd
    else:
        c = continuous_coefficients(gains)
        Ap, Bu, Bw = pm.A, pm.B_u, pm.B_zt
    P = c["a_A"].shape[0]
    # flux error e = Ee @ X + Fe @ n
    Ee = np.zeros((P, 5))
    Ee[:, 0] = -p.K_i
    Ee[:, 2] = c["a_D"] + p.K_g
    Ee[:, 3] = c["a_C"]
    Fe = np.stack([c["a_D"], -np.ones(P)], axis=1)
    C_u = c["p_D"][:, None] * Ee
    C_u[:, 4] += c["p_C"]
    D_n = c["p_D"][:, None] * Fe
    A = np.zeros((P, 5, 5))
    A[:, :3, :3] = Ap
    A[:, :3, :] += Bu[None, :, None] * C_u[:, None, :]
    A[:, 3, 2] = c["a_B"]
    A[:, 3, 3] = c["a_A"]
    A[:, 4, :] = c["p_B"][:, None] * Ee
    A[:, 4, 4] += c["p_A"]
    B_w = np.zeros((P, 5))
    B_w[:, :3] = Bw
    B_n = np.zeros((P, 5, 2))
    B_n[:, :3, :] = Bu[None, :, None] * D_n[:, None, :]
    B_n[:, 3, 0] = c["a_B"]
    B_n[:, 4, :] = c["p_B"][:, None] * Fe
    c_acc = np.zeros(5)
    c_acc[:3] = pm.c_acc
    return ClosedLoop(A, B_w, B_n, C_u, D_n, c_acc, time, float(dt))


def closed_loop_ss(gains: ClassicalGains, params: EMSParams | None = None, dt: float = 1e-3,
                   time: str = "discrete", method: str = "tustin"):
    """One design's closed loop as a ``control.StateSpace``.

    Inputs ``[zt_dot, n_gap, n_flux]``; outputs ``[i, zddot, gap_dev, u - u_o]``.
    """
    import control

    cl = closed_loop(gains, params, dt, time, method)
    A = cl.A[0]
    B = np.column_stack([cl.B_w[0], cl.B_n[0]])
    C = np.zeros((4, 5))
    C[0, 0] = 1.0
    C[1] = cl.c_acc
    C[2, 2] = 1.0
    C[3] = cl.C_u[0]
    D = np.zeros((4, 3))
    D[3, 1:] = cl.D_n[0]
    return control.ss(A, B, C, D, dt if time == "discrete" else 0,
                      inputs=["zt_dot", "n_gap", "n_flux"], outputs=["i", "zddot", "gap", "u"])


def poles_batch(gains: Any, params: EMSParams | None = None, dt: float = 1e-3,
                time: str = "discrete", method: str = "tustin") -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop poles ``(P, 5)`` and stability flags ``(P,)``.

    Continuous: all real parts < 0; discrete: all ``|z| < 1``.
    """
    cl = closed_loop(gains, params, dt, time, method)
    ev = np.linalg.eigvals(cl.A)
    stable = np.abs(ev).max(axis=1) < 1.0 if time == "discrete" else ev.real.max(axis=1) < 0.0
    return ev, stable


def stable_mask(cl: ClosedLoop) -> np.ndarray:
    ev = np.linalg.eigvals(cl.A)
    return np.abs(ev).max(axis=1) < 1.0 if cl.time == "discrete" else ev.real.max(axis=1) < 0.0
