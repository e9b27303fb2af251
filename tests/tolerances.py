"""Tolerances for comparing linear-algebra results (see docs/testing.md).

LAPACK, BLAS, scipy and python-control results differ in their last digits between CPUs
(vector width, blocking, threading and the library build all change the order of the
floating-point operations). A test that compares such a result, or anything computed from
one (a margin, an eigenvalue, a Riccati or Kalman gain, a discretisation, a tuned design, a
stored reference figure), uses these bounds, never ``==`` or a tolerance tighter than
:data:`LINALG_RTOL`. Bit-for-bit comparisons are kept for our own compiled kernels fed with
inputs that are themselves exact (fixed gains, seeded noise).
"""

from __future__ import annotations

import numpy as np

LINALG_RTOL = 1e-6
"""Relative tolerance for a linear-algebra result compared with an independent computation
or with a value stored on another machine. Backward-stable solvers give errors of order
``cond * eps``; 1e-6 leaves room for condition numbers up to ~1e9 on every CPU."""

LINALG_ATOL_SCALE = 1e-9
"""Absolute tolerance of an array's entries as a fraction of its largest entry: solvers bound
the error by the norm of the result, so an entry far below the norm carries an error of the
norm's size, not its own."""


def norm_atol(ref: np.ndarray) -> float:
    """Absolute tolerance for the entries of ``ref``: :data:`LINALG_ATOL_SCALE` times its
    largest magnitude (0 for an all-zero array)."""
    return LINALG_ATOL_SCALE * float(np.max(np.abs(ref), initial=0.0))
