"""The linear plant (docs/model.md §4): matrices, ZOH discretisation, transfer functions."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from baselines.analysis.common import AnalysisError
from baselines.zoh import zoh
from maglev_gym.linear import published_matrices
from maglev_gym.params import EMSParams

__all__ = ["PlantModel", "plant_model"]


@dataclass(frozen=True)
class PlantModel:
    """Continuous plant and its ZOH discretisation at ``dt``.

    Attributes:
        A, B_u, B_zt, C: Continuous matrices (docs/model.md §4); ``B_*`` shape (3,).
        Ad, Bud, Bztd: ZOH-discretised at ``dt``.
        c_acc: Row giving ``zddot = c_acc @ x``, shape (3,).
        dt: Sampling period [s].
        poly: ``{"continuous"|"discrete": (num_b, num_gap, den)}`` polynomial
            coefficients (highest power first) of ``b/u`` and ``gap/u``.
    """

    A: np.ndarray
    B_u: np.ndarray
    B_zt: np.ndarray
    C: np.ndarray
    Ad: np.ndarray
    Bud: np.ndarray
    Bztd: np.ndarray
    c_acc: np.ndarray
    dt: float
    poly: dict


def _ss2tf_siso(A: np.ndarray, B: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import scipy.signal

    num, den = scipy.signal.ss2tf(A, B.reshape(-1, 1), c.reshape(1, -1), np.zeros((1, 1)))
    return np.asarray(num[0]), np.asarray(den)


@functools.lru_cache(maxsize=32)
def plant_model(params: EMSParams | None = None, dt: float = 1e-3) -> PlantModel:
    """Plant matrices, ZOH discretisation and transfer-function polynomials (cached)."""
    p = params or EMSParams()
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise AnalysisError(f"dt = {dt!r} s must be finite and > 0")
    m = published_matrices(p)
    A, B_u, B_zt, C = m.A, m.B_u[:, 0], m.B_zt[:, 0], m.C
    Ad, Bd = zoh(A, np.column_stack([B_u, B_zt]), dt)
    Bud, Bztd = Bd[:, 0], Bd[:, 1]
    poly = {}
    for name, (AA, BB) in {"continuous": (A, B_u), "discrete": (Ad, Bud)}.items():
        nb, den = _ss2tf_siso(AA, BB, C[1])
        ng, _ = _ss2tf_siso(AA, BB, C[2])
        poly[name] = (nb, ng, den)
    # flux per volt with the carriage held at the nominal gap: K_i / (d s + R)
    a = math.exp(-p.R_eff * dt / p.d)
    poly["continuous_gap_fixed"] = (np.array([p.K_i]), np.array([p.d, p.R_eff]))
    poly["discrete_gap_fixed"] = (np.array([p.K_i / p.R_eff * (1.0 - a)]), np.array([1.0, -a]))
    return PlantModel(A, B_u, B_zt, C, Ad, Bud, Bztd, A[1].copy(), float(dt), poly)
