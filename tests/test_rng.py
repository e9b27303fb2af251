"""The compiled noise streams: distribution, independence and seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from maglev_gym.rng import _R, normals, seed_state


@pytest.fixture(scope="module")
def sample() -> np.ndarray:
    return normals(seed_state(np.random.default_rng(12345)), 1_000_000)


def test_moments(sample):
    n = sample.size
    assert abs(sample.mean()) < 4 / math.sqrt(n)
    assert sample.var() == pytest.approx(1.0, abs=4 * math.sqrt(2 / n))
    assert abs(stats.skew(sample)) < 4 * math.sqrt(6 / n)
    assert abs(stats.kurtosis(sample)) < 4 * math.sqrt(24 / n)


def test_kolmogorov_smirnov_and_tails(sample):
    assert stats.kstest(sample, "norm").pvalue > 1e-3
    # Tail beyond the ziggurat's base R (sampled by the slow path) and far tails.
    for x in (1.0, 2.5, _R, 4.2):
        p = 2 * stats.norm.sf(x)
        k = np.count_nonzero(np.abs(sample) > x)
        n = sample.size
        assert abs(k - n * p) < 5 * math.sqrt(n * p * (1 - p)) + 2, (x, k, n * p)


def test_stream_is_white(sample):
    x = sample[:200_000]
    for lag in (1, 2, 3, 7, 64, 255, 256):
        rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
        assert abs(rho) < 4 / math.sqrt(x.size), lag


def test_seeding_is_deterministic_and_streams_independent():
    a = normals(seed_state(np.random.default_rng(7)), 1000)
    b = normals(seed_state(np.random.default_rng(7)), 1000)
    c = normals(seed_state(np.random.default_rng(8)), 100_000)
    d = normals(seed_state(np.random.default_rng(9)), 100_000)
    np.testing.assert_array_equal(a, b)
    assert abs(np.corrcoef(c, d)[0, 1]) < 4 / math.sqrt(c.size)


def test_state_advances_in_place():
    s = seed_state(np.random.default_rng(3))
    first = normals(s, 5)
    second = normals(s, 5)
    assert not np.array_equal(first, second)
    assert s.dtype == np.uint64 and s.any()
