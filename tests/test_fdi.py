"""Tests of the fault detection, isolation and voting (baselines.fdi)."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401  (registers MaglevEMS-v0)
from baselines.calibrate_fdi import calibrate
from baselines.calibrate_fdi import main as calibrate_main
from baselines.controllers import ClassicalController, load_controller
from baselines.fdi import (
    THRESHOLDS_PATH,
    FaultTolerantGap,
    FDIError,
    FDIThresholds,
    FTCController,
    calculated_gap,
    paper_ftc,
)
from maglev_gym.params import EMSParams
from maglev_gym.physics import flux_density
from maglev_gym.vector_env import MaglevEMSVectorEnv

MAX_DEV = 0.3e-3  # max |G_ftc - G_nominal| after the onset [m]
MAX_DELAY = 0.02  # detection delay [s]


def _episode(policy, scenario: str, seed: int = 0):
    """Run one 5 s episode; returns (terminated, true gaps, first alarm time, isolated, onset)."""
    env = gym.make("MaglevEMS-v0")
    obs, info = env.reset(seed=seed, options={"scenario": scenario})
    gaps, alarm_t, iso, st, term = [], None, -1, None, False
    for k in range(5000):
        a, st = policy.predict(obs, st, episode_start=np.array([k == 0]))
        assert np.all(np.isfinite(a))
        obs, _, term, trunc, info = env.step(a)
        gaps.append(info["true_gap"])
        if isinstance(policy, FTCController):
            al, isv = policy.diagnosis(st)[:2]
            if al[0] and alarm_t is None:
                alarm_t = info["time"]
            iso = int(isv[0])
        if term or trunc:
            break
    env.close()
    return term, np.array(gaps), alarm_t, iso, float(np.min(info["fault_onset"]))


# ------------------------------------------------------------------ analytic gap
def test_calculated_gap_exact_for_ideal_magnet():
    p = EMSParams()
    rng = np.random.default_rng(0)
    current = rng.uniform(2.0, 30.0, 200)
    gap = rng.uniform(0.003, 0.03, 200)
    b = flux_density(current, gap, p)
    np.testing.assert_allclose(calculated_gap(current, b, p), gap, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(calculated_gap(p.I_o, p.B_o, p), p.G_o, rtol=1e-15)


def test_calculated_gap_guards_small_and_nonfinite_flux():
    g = calculated_gap([10.0, 10.0, 10.0, np.nan, 10.0], [0.0, 1e-9, np.nan, 1.0, -1.0])
    assert np.all(np.isfinite(g))
    np.testing.assert_array_equal(g, 0.1)
    assert calculated_gap(1e6, 1.0) == 0.1  # clipped


# --------------------------------------------------------------- registry / api
def test_registry_and_protocols():
    from maglev_gym.evaluation.interfaces import Diagnoser, SignalProvider
    from maglev_gym.evaluation.registry import make_policy

    pol = make_policy("paper-ftc")
    assert isinstance(pol, FTCController)
    assert isinstance(pol, Diagnoser) and isinstance(pol, SignalProvider)
    plain = make_policy("paper")
    assert isinstance(plain, ClassicalController) and not isinstance(plain, FTCController)
    a, st = pol.predict(np.array([0.015, 1.0, 10.0]))
    assert a.shape == (1,) and st.shape == (1, pol.n_states)
    alarm, iso = pol.diagnosis(st)[:2]
    assert alarm.dtype == bool and not alarm[0] and iso[0] == -1
    sig = pol.signals(st)
    for k in ("gap_measured", "gap_estimated", "gap_calculated", "gap_used"):
        assert sig[k].shape == (1,)
        assert abs(sig[k][0] - 0.015) < 1e-3


def test_batched_equals_single_and_episode_start_resets():
    rng = np.random.default_rng(1)
    pol = paper_ftc()
    n = 4
    obs = np.tile([0.015, 1.0, 10.0], (n, 1)) + rng.normal(0, 1e-4, (300, n, 3))
    obs[150:, 2, 0] = 0.0  # env 2: gap sensor reads 0 from step 150
    st = pol.initial_state(n)
    singles = [pol.initial_state(1) for _ in range(n)]
    for k in range(300):
        a, st = pol.predict(obs[k], st)
        for j in range(n):
            aj, singles[j] = pol.predict(obs[k, j], singles[j])
            np.testing.assert_allclose(aj, a[j], rtol=1e-12, atol=1e-15)
    alarm, iso = pol.diagnosis(st)[:2]
    assert alarm.tolist() == [False, False, True, False]
    assert iso.tolist() == [-1, -1, 0, -1]
    _, st2 = pol.predict(obs[-1], st, episode_start=np.array([False, False, True, False]))
    alarm, iso = pol.diagnosis(st2)[:2]
    assert not alarm[2] and iso[2] == -1  # latch cleared by the reset


def test_nan_readings_do_not_leak():
    gs = FaultTolerantGap()
    st = gs.initial_state(3)
    obs = np.array([[np.nan, 1.0, 10.0], [0.015, np.nan, 10.0], [0.015, 1.0, np.inf]])
    for _ in range(50):
        gap, flux, st = gs.update(obs, np.full(3, 100.0), st)
        assert np.all(np.isfinite(gap)) and np.all(np.isfinite(st))
    pol = paper_ftc()
    a, _ = pol.predict(np.array([np.nan, np.nan, np.nan]))
    assert np.all(np.isfinite(a))


def test_bad_config_raises():
    with pytest.raises(FDIError, match="h_me"):
        FDIThresholds(h_me=-1.0)
    with pytest.raises(FDIError, match="persistence"):
        FDIThresholds(persistence=0)
    with pytest.raises(FDIError, match="unknown threshold"):
        FDIThresholds.from_dict({"h_xx": 1.0})
    with pytest.raises(FDIError, match="cannot read"):
        FDIThresholds.load("/nonexistent/fdi.json")
    with pytest.raises(FDIError, match="shape"):
        FaultTolerantGap().update(np.zeros((2, 2)), np.zeros(2), np.zeros((2, 26)))


def test_thresholds_file_records_inputs_and_false_alarms():
    data = json.loads(THRESHOLDS_PATH.read_text())
    th = FDIThresholds.load()
    assert th.to_dict() == data["thresholds"]
    assert data["validation"]["total"]["alarms"] == 0
    assert data["inputs"]["seeds_per_track"] >= 50
    assert set(data["calibration"]) == {"nominal-rough", "nominal-gradient", "both"}


def test_calibrate_small_run(tmp_path):
    res = calibrate(seeds=2, n_steps=600, verbose=False)  # past the R-learning window
    assert res["thresholds"]["h_mc"] > 0 and res["validation"]["total"]["alarms"] == 0
    out = tmp_path / "th.json"
    assert calibrate_main(["--seeds", "0", "--out", str(out)]) == 2  # bad value, typed error
    assert not out.exists()


# ------------------------------------------------------ the source's scenario
@pytest.mark.parametrize("track", ["gradient", "rough"])
def test_paper_gap_failure(track):
    scen = f"paper-gap-failure-{track}"
    lost, _, _, _, _ = _episode(load_controller("paper"), scen)
    assert lost, "raw measured gap should lose the suspension"
    _, ref, _, _, _ = _episode(paper_ftc(), f"nominal-{track}")
    term, g, alarm_t, iso, onset = _episode(paper_ftc(), scen)
    assert not term and len(g) == 5000
    assert iso == 0
    assert alarm_t is not None and 0 <= alarm_t - onset < MAX_DELAY
    k0 = int(round(onset / 1e-3))
    dev = np.abs(g[k0:] - ref[k0:]).max()
    assert dev < MAX_DEV, f"max |G_ftc - G_nominal| = {dev * 1e3:.3f} mm"


# ---------------------------------------------------------------- false alarms
@pytest.mark.parametrize("scenario", ["nominal-rough", "nominal-gradient"])
def test_no_false_alarm_fault_free(scenario):
    n = 50
    env = MaglevEMSVectorEnv(n, max_episode_steps=None)
    pol = paper_ftc()
    obs, _ = env.reset(seed=5000, options={"scenario": scenario})
    st = pol.initial_state(n)
    for _ in range(5000):
        a, st = pol.predict(obs, st)
        obs, _, term, _, _ = env.step(a)
        assert not term.any()
    alarm, iso = pol.diagnosis(st)[:2]
    assert not alarm.any() and (iso == -1).all()


# ------------------------------------------------------------------- isolation
EXPECTED = {
    **{f"{t}-gap": 0 for t in ("bias", "drift", "gain", "stuck", "noise", "dropout",
                                "intermittent", "coloured_zero")},
    **{f"{t}-flux": 1 for t in ("bias", "gain", "stuck", "dropout", "intermittent",
                                 "coloured_zero")},
    **{f"{t}-current": 2 for t in ("bias", "drift", "gain", "stuck", "dropout",
                                    "intermittent", "coloured_zero")},
}
"""Catalogue scenarios whose faulty sensor the FDI isolates (module docstring of
baselines.fdi for the others: drift-flux, noise-flux, noise-current)."""


def test_isolation_catalogue():
    names = list(EXPECTED)
    n = len(names)
    env = MaglevEMSVectorEnv(n, max_episode_steps=None, scenario=names)
    pol = paper_ftc()
    obs, _ = env.reset(seed=0)
    st = pol.initial_state(n)
    alive = np.ones(n, dtype=bool)
    for _ in range(5000):
        a, st = pol.predict(obs, st)
        obs, _, term, _, _ = env.step(a)
        alive &= ~term
    _, iso = pol.diagnosis(st)[:2]
    got = dict(zip(names, iso.tolist(), strict=True))
    assert got == EXPECTED
    assert alive.all(), [nm for nm, ok in zip(names, alive, strict=True) if not ok]


def test_noise_current_sometimes_misisolated_as_gap_and_survives():
    """Extra current noise (0.5 A): the r_mc test fires on some seeds and isolates the gap
    sensor (never flux/current); the loop survives (module docstring of baselines.fdi)."""
    from maglev_gym.evaluation.rollout import rollout_vector

    recs = rollout_vector(paper_ftc(), "noise-current", list(range(20)), record_signals=False)
    iso = np.array([r.isolated[-1] for r in recs])
    assert set(iso.tolist()) <= {-1, 0}
    assert 0 < (iso == 0).sum() < 20
    assert all(r.metrics()["survived"] for r in recs)
