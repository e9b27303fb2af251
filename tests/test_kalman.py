"""Tests of baselines.kalman: steady-state gain, filterpy convergence, gap tracking."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import LINALG_RTOL, norm_atol

from baselines.analysis import plant_model
from baselines.analysis.deterministic import _step_mean_velocity
from baselines.controllers import ClassicalController, GapSource
from baselines.kalman import FilterPyKalman, KalmanError, SteadyStateKalman, default_W
from maglev_gym.params import EMSParams
from maglev_gym.track import TrackSpec, roughness_std

P = EMSParams()
DT = 1e-3


def test_gain_relations():
    kf = SteadyStateKalman()
    np.testing.assert_allclose(kf.L, kf.Ad @ kf.K, rtol=LINALG_RTOL, atol=norm_atol(kf.L))
    # the continuous Kalman-Bucy design is a stable observer too (the discrete filter is
    # measurement-dominated at 1 kHz, so the two gains are not close)
    assert np.all(np.linalg.eigvals(kf.A - kf.L_continuous @ kf.C).real < 0)
    assert np.all(np.abs(np.linalg.eigvals(kf.Ad - kf.L @ kf.C)) < 1)


def test_filterpy_gain_converges_to_steady_state():
    ss = SteadyStateKalman()
    fp = FilterPyKalman()
    rng = np.random.default_rng(0)
    obs = np.array([P.G_o, P.B_o, P.I_o])
    for _ in range(9000):  # slowest Riccati mode ~ |0.999|^2 per step
        fp.update(obs + rng.normal(0, [1.5e-4, 0.01, 0.1]), P.u_o)
    np.testing.assert_allclose(fp.K, ss.K, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(fp.kf.P_prior, ss.P, rtol=1e-6, atol=1e-15)
    assert fp.innovation.shape == (2,) and fp.innovation_cov.shape == (2, 2)


def test_steady_state_filter_equals_filterpy_after_convergence():
    ss = SteadyStateKalman()
    # start filterpy at the steady-state posterior covariance: its prior is then ss.P
    fp = FilterPyKalman(P0=(np.eye(3) - ss.K @ ss.C) @ ss.P)
    obs0 = np.array([P.G_o, P.B_o, P.I_o])
    rng = np.random.default_rng(1)
    ss.reset(1)
    for _ in range(50):
        o = obs0 + rng.normal(0, [1.5e-4, 0.01, 0.1])
        u = P.u_o + rng.normal(0, 5)
        np.testing.assert_allclose(ss.update(o, u)[0], fp.update(o, u), rtol=1e-6, atol=1e-9)


def test_batched_update_equals_single():
    rng = np.random.default_rng(2)
    obs = np.array([P.G_o, P.B_o, P.I_o]) + rng.normal(0, [1e-3, 0.02, 0.3], (20, 4, 3))
    u = P.u_o + rng.normal(0, 10, (20, 4))
    kb = SteadyStateKalman()
    kb.reset(4)
    for k in range(20):
        xb = kb.update(obs[k], u[k])
    for j in range(4):
        k1 = SteadyStateKalman()
        for k in range(20):
            x1 = k1.update(obs[k, j], u[k, j])
        np.testing.assert_allclose(xb[j], x1[0], rtol=1e-12, atol=1e-15)
    assert kb.gap.shape == (4,)


def _closed_loop_run(mode, gap_source=None, T=5.0, seed=0):
    """Linear plant (ZOH at dt) under the paper controller; returns true gap dev and estimates."""
    pm = plant_model(P, DT)
    rng = np.random.default_rng(seed)
    tr = TrackSpec(mode=mode)
    n = int(T / DT)
    t = np.arange(n) * DT
    w = np.zeros(n)
    if tr.deterministic:
        w += _step_mean_velocity(t, DT, tr)
    if tr.stochastic:
        w += rng.normal(0, roughness_std(tr, DT), n)
    c = ClassicalController(gap_source=gap_source)
    kf = SteadyStateKalman()
    kf.reset(1)
    x = np.zeros(3)
    u = P.u_o
    true, est = np.empty(n), np.empty(n)
    for k in range(n):
        y = pm.C @ x
        obs = np.array([P.G_o + y[2], P.B_o + y[1], P.I_o + y[0]])
        obs += rng.normal(0, [1.5e-4, 0.01, 0.1])
        est[k] = kf.update(obs, u)[0, 2]
        true[k] = x[2]
        a, _ = c.predict(obs)
        u = P.u_o + 300.0 * a[0]
        x = pm.Ad @ x + pm.Bud * (u - P.u_o) + pm.Bztd * w[k]
    return true, est


@pytest.mark.parametrize("mode", ["stochastic", "deterministic"])
def test_estimator_tracks_gap(mode):
    true, est = _closed_loop_run(mode)
    err = est[500:] - true[500:]
    assert np.sqrt(np.mean(err**2)) < 2.5e-4  # the gap sensor's own noise is 1.5e-4 m
    assert abs(np.mean(err)) < 1.5e-4  # the unmodelled gradient biases the estimate a little
    assert np.sqrt(np.mean(err**2)) < 0.2 * np.sqrt(np.mean(true[500:] ** 2))


def test_kalman_as_gap_source_keeps_loop_stable():
    kf = SteadyStateKalman()
    assert isinstance(kf, GapSource)
    true, _ = _closed_loop_run("both", gap_source=kf, T=4.0)
    ref, _ = _closed_loop_run("both", T=4.0)
    assert np.abs(true).max() < 0.012
    assert np.std(true[500:]) < 1.5 * np.std(ref[500:])


def test_bad_covariances():
    with pytest.raises(KalmanError, match="W"):
        SteadyStateKalman(W=np.ones(2))
    with pytest.raises(KalmanError, match="V"):
        SteadyStateKalman(V=[1.0, 0.0])
    with pytest.raises(KalmanError, match="W"):
        SteadyStateKalman(W=[-1.0, 1.0, 1.0])
    with pytest.raises(KalmanError, match="dt"):
        SteadyStateKalman(dt=-1.0)
    assert default_W(scale=2.0)[2, 2] == pytest.approx(2 * default_W()[2, 2])


@pytest.mark.parametrize("W", [
    np.diag([1e-12, 8.86, 1e-16]),        # the tuner's selected W (rounded)
    np.diag([1e3, 6e2, 3e-8]),            # continuous Riccati: "very ill-conditioned"
])
def test_extreme_W_builds_filter_and_lazy_continuous_reference(W):
    kf = SteadyStateKalman(W=W)
    assert np.all(np.isfinite(kf.K)) and np.all(np.abs(np.linalg.eigvals(kf.Ad - kf.L @ kf.C)) < 1)
    Lc = kf.L_continuous  # never raises: a gain, or None with the reason
    if Lc is None:
        assert "unavailable for W = " in kf.L_continuous_error
    else:
        assert Lc.shape == (3, 2) and kf.L_continuous_error is None


def test_continuous_reference_failure_is_reported(monkeypatch):
    import control

    def boom(*args, **kwargs):
        raise ValueError("the problem is very ill-conditioned")

    kf = SteadyStateKalman(W=np.diag([1e3, 6e2, 3e-8]))
    monkeypatch.setattr(control, "lqe", boom)
    kf.__dict__.pop("L_continuous", None)
    assert kf.L_continuous is None
    assert "very ill-conditioned" in kf.L_continuous_error
    assert "3e-08" in kf.L_continuous_error
    x = kf.update(np.array([P.G_o, P.B_o, P.I_o]), P.u_o)  # the filter still runs
    assert x.shape == (1, 3) and np.all(np.isfinite(x))


def test_discrete_riccati_failure_is_kalman_error(monkeypatch):
    import control

    def boom(*args, **kwargs):
        raise np.linalg.LinAlgError("singular")

    monkeypatch.setattr(control, "dlqe", boom)
    with pytest.raises(KalmanError, match="discrete Riccati equation failed for W = "):
        SteadyStateKalman()
