"""Track inputs: roughness statistics and the gradient S-curve."""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_gym.env import MaglevEMSEnv
from maglev_gym.track import TrackError, TrackSpec, gradient_profile, roughness_std


def test_roughness_std_closed_form():
    spec = TrackSpec(mode="stochastic")
    q = 2 * math.pi**2 * 1e-7 * 15
    assert spec.intensity == pytest.approx(q)
    assert roughness_std(spec, 1e-3) == pytest.approx(math.sqrt(q / 1e-3))
    assert roughness_std(TrackSpec(mode="deterministic"), 1e-3) == 0.0


def _rail_velocity_samples(n_steps: int, seed: int) -> np.ndarray:
    # The env's rail input, held over each step, taken from info (the rail
    # velocity does not depend on the action, so hold the voltage at u_o and
    # stop before the unstable open loop drifts away).
    env = MaglevEMSEnv(track={"mode": "stochastic"}, sensors={"gap_noise": 0.0})
    out = []
    while len(out) < n_steps:
        env.reset(seed=seed + len(out))
        for _ in range(200):
            _, _, term, _, info = env.step(np.zeros(1))
            out.append(info["rail_velocity"])
            if term:
                break
    return np.array(out[:n_steps])


def test_roughness_samples_have_variance_q_over_dt_and_are_white():
    v = _rail_velocity_samples(40_000, seed=3)
    q_over_dt = TrackSpec(mode="stochastic").intensity / 1e-3
    n = v.size
    # Sample variance of n Gaussian samples has relative std sqrt(2/n) ~ 0.7 %.
    assert v.var() == pytest.approx(q_over_dt, rel=4 * math.sqrt(2 / n))
    assert abs(v.mean()) < 4 * math.sqrt(q_over_dt / n)
    # Whiteness: autocorrelations at lags 1..20 within 4/sqrt(n) of zero.
    vc = v - v.mean()
    for lag in range(1, 21):
        rho = np.dot(vc[:-lag], vc[lag:]) / np.dot(vc, vc)
        assert abs(rho) < 4 / math.sqrt(n), (lag, rho)
    # Flat PSD: mean periodogram in low and high bands agree.
    psd = np.abs(np.fft.rfft(vc.reshape(40, -1), axis=1)) ** 2
    band = psd.mean(axis=0)
    lo, hi = band[1 : band.size // 4].mean(), band[3 * band.size // 4 :].mean()
    assert lo == pytest.approx(hi, rel=0.1)


def test_gradient_profile_limits_and_final_velocity():
    spec = TrackSpec(mode="deterministic")
    dt = 1e-4
    t = np.arange(0.0, 5.0, dt)
    v, a, j = gradient_profile(t, spec)
    assert v[-1] == pytest.approx(0.75)
    assert v.max() <= 0.75 + 1e-12
    assert np.all(v[t <= spec.start_time] == 0.0)
    # Limits, checked on finite differences of the velocity (independent of a, j).
    a_fd = np.diff(v) / dt
    assert np.abs(a_fd).max() <= 0.5 + 1e-9
    assert np.abs(a_fd).max() == pytest.approx(0.5, abs=1e-6)
    j_fd = np.diff(a_fd) / dt
    assert np.abs(j_fd).max() <= 1.0 + 1e-6
    np.testing.assert_allclose(a[1:-1], a_fd[:-1], atol=2 * dt)
    # Duration: jerk 0.5 s + constant 1 s + jerk 0.5 s.
    assert t[np.argmax(v >= 0.75)] == pytest.approx(spec.start_time + 2.0, abs=2 * dt)


def test_small_gradient_gives_triangular_profile():
    spec = TrackSpec(mode="deterministic", gradient=0.01)  # 0.15 m/s < a^2/j = 0.25
    t = np.arange(0, 4, 1e-4)
    v, a, _ = gradient_profile(t, spec)
    assert v[-1] == pytest.approx(0.15)
    assert np.abs(a).max() == pytest.approx(math.sqrt(0.15 * 1.0), rel=1e-3)


def test_env_rail_position_follows_profile():
    env = MaglevEMSEnv(track={"mode": "deterministic"}, sensors={"gap_noise": 0.0})
    env.reset(seed=0)
    z = 0.0
    for _ in range(1500):
        _, _, term, _, info = env.step(np.zeros(1))
        z += info["rail_velocity"] * env.dt
        assert not term or info["time"] > 0.5
        if term:
            break
    t = info["time"]
    # Exact rail position: integral of the S-curve, by fine quadrature.
    tt = np.linspace(0, t, 200_001)
    z_ref = np.trapezoid(gradient_profile(tt, TrackSpec(mode="deterministic"))[0], tt)
    assert z == pytest.approx(z_ref, rel=1e-6, abs=1e-12)


@pytest.mark.parametrize(
    "bad", [{"mode": "bumpy"}, {"speed": -1.0}, {"roughness": float("nan")}, {"jerk": 1.0}]
)
def test_bad_track_spec_raises(bad):
    with pytest.raises(TrackError):
        TrackSpec.from_dict(bad)
