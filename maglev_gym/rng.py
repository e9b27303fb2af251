"""Per-environment random streams inside the compiled step: xoshiro256** + ziggurat normals.

Each simulated quarter-car owns a 256-bit xoshiro256** state (Blackman and
Vigna, 2018), stored as a column of a ``(4, n)`` ``uint64`` array so that the
step kernel draws the track roughness and sensor noise of thousands of
environments without calling back into Python. The state is seeded from the
environment's ``numpy.random.Generator`` (itself seeded through
``SeedSequence``), see :func:`seed_state`: the same env seed gives the same
stream, in the single env and in every row of the vector env alike.

Standard normals come from a 256-layer ziggurat (Marsaglia and Tsang, 2000)
in the 64-bit form NumPy uses: 8 bits choose the layer, 1 bit the sign and 52
bits the abscissa, so layer and value are independent; the rare wedge and tail
cases are sampled exactly. ``tests/test_rng.py`` checks the distribution
(moments, Kolmogorov-Smirnov, tail mass) and the whiteness of the stream.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "seed_state",
    "xoshiro_next",
    "normal_local",
    "next_u64",
    "next_double",
    "standard_normal",
    "normals",
]

_R = 3.6541528853610088  # start of the ziggurat's tail
_V = 4.92867323399e-3  # area of each layer
_M52 = float(1 << 52)


def _tables() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ki = np.zeros(256, dtype=np.uint64)
    wi = np.zeros(256)
    fi = np.zeros(256)
    dn = tn = _R
    q = _V / math.exp(-0.5 * dn * dn)
    ki[0] = np.uint64(int((dn / q) * _M52))
    ki[1] = np.uint64(0)
    wi[0] = q / _M52
    wi[255] = dn / _M52
    fi[0] = 1.0
    fi[255] = math.exp(-0.5 * dn * dn)
    for i in range(254, 0, -1):
        dn = math.sqrt(-2.0 * math.log(_V / dn + math.exp(-0.5 * dn * dn)))
        ki[i + 1] = np.uint64(int((dn / tn) * _M52))
        tn = dn
        fi[i] = math.exp(-0.5 * dn * dn)
        wi[i] = dn / _M52
    return ki, wi, fi


_KI, _WI, _FI = _tables()
_INV_R = 1.0 / _R
_U11 = np.uint64(11)
_U8 = np.uint64(8)
_U1 = np.uint64(1)
_UFF = np.uint64(0xFF)
_M52MASK = np.uint64(0x000FFFFFFFFFFFFF)


@njit(cache=True, inline="always")
def _rotl(x, k):
    return (x << np.uint64(k)) | (x >> np.uint64(64 - k))


@njit(cache=True, inline="always")
def xoshiro_next(s0, s1, s2, s3):
    """One xoshiro256** step on a state held in locals: ``(bits, s0, s1, s2, s3)``."""
    result = _rotl(s1 * np.uint64(5), 7) * np.uint64(9)
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = _rotl(s3, 45)
    return result, s0, s1, s2, s3


@njit(cache=True, inline="always")
def _u01(bits):
    return float(bits >> _U11) * (1.0 / 9007199254740992.0)


@njit(cache=True, inline="always")
def normal_local(s0, s1, s2, s3):
    """One standard normal (256-layer ziggurat) from a state in locals: ``(x, s0..s3)``.

    Keeping the state in locals (not in the state array) lets the compiler hold
    it in registers across the draws of one row.
    """
    while True:
        r, s0, s1, s2, s3 = xoshiro_next(s0, s1, s2, s3)
        idx = r & _UFF
        r = r >> _U8
        rabs = (r >> _U1) & _M52MASK
        # Branch-free sign: the sign bit is random, a branch would mispredict half the time.
        x = float(np.int64(rabs)) * _WI[idx] * (1.0 - 2.0 * float(np.int64(r & _U1)))
        if rabs < _KI[idx]:
            return x, s0, s1, s2, s3
        if idx == 0:  # the tail beyond R, sampled exactly (Marsaglia's method)
            while True:
                b1, s0, s1, s2, s3 = xoshiro_next(s0, s1, s2, s3)
                b2, s0, s1, s2, s3 = xoshiro_next(s0, s1, s2, s3)
                xx = -_INV_R * math.log1p(-_u01(b1))
                yy = -math.log1p(-_u01(b2))
                if yy + yy > xx * xx:
                    x = -(_R + xx) if (rabs >> _U8) & _U1 else _R + xx
                    return x, s0, s1, s2, s3
        b, s0, s1, s2, s3 = xoshiro_next(s0, s1, s2, s3)
        if (_FI[idx - 1] - _FI[idx]) * _u01(b) + _FI[idx] < math.exp(-0.5 * x * x):
            return x, s0, s1, s2, s3


@njit(cache=True, inline="always")
def next_u64(S, i):
    """Next 64 random bits of stream ``i`` (xoshiro256**), updating ``S[:, i]``."""
    r, S[0, i], S[1, i], S[2, i], S[3, i] = xoshiro_next(S[0, i], S[1, i], S[2, i], S[3, i])
    return r


@njit(cache=True, inline="always")
def next_double(S, i):
    """Uniform double in [0, 1) with 53 random bits."""
    return _u01(next_u64(S, i))


@njit(cache=True, inline="always")
def standard_normal(S, i):
    """One standard normal from stream ``i`` (256-layer ziggurat), updating ``S[:, i]``."""
    x, S[0, i], S[1, i], S[2, i], S[3, i] = normal_local(S[0, i], S[1, i], S[2, i], S[3, i])
    return x


def seed_state(rng: np.random.Generator) -> np.ndarray:
    """A fresh 256-bit xoshiro256** state (4 ``uint64``) drawn from ``rng``."""
    while True:
        s = rng.integers(0, 2**64, size=4, dtype=np.uint64, endpoint=False)
        if s.any():  # the all-zero state is the generator's only fixed point
            return s


@njit(cache=True)
def _fill_normals(S, i, out):
    for k in range(out.shape[0]):
        out[k] = standard_normal(S, i)
    return out


def normals(state: np.ndarray, n: int) -> np.ndarray:
    """``n`` standard normals from a ``(4,)`` state (updated in place); for tests and tools."""
    S = np.ascontiguousarray(state.reshape(4, 1), dtype=np.uint64)
    out = _fill_normals(S, 0, np.empty(n))
    state[:] = S[:, 0]
    return out
