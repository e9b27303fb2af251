"""Zero-order-hold discretisation of a continuous linear model: the one home.

Used by the linear analysis (:func:`baselines.analysis.plant_model`, plant with
voltage and rail-velocity inputs) and the Kalman estimator
(:func:`baselines.kalman.discrete_model`, voltage input only).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["zoh"]


def zoh(A: Any, B: Any, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``xdot = A x + B w`` with ``w`` held over each period ``dt``.

    Exact: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``.

    Args:
        A: ``(n, n)`` state matrix.
        B: ``(n,)`` or ``(n, m)`` input matrix (one column per held input).
        dt: Sampling period [s].

    Returns:
        ``Ad`` ``(n, n)`` and ``Bd`` ``(n, m)``, views into one ``(n + m, n + m)``
        matrix exponential.
    """
    import scipy.linalg

    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B[:, None]
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]
