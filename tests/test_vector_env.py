"""The native vector env against N single envs, and Gymnasium's vector API."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401
from maglev_gym.config import OptionsError
from maglev_gym.env import ActionError, MaglevEMSEnv
from maglev_gym.vector_env import MaglevEMSVectorEnv

SCENARIOS = ["nominal-rough", "paper-gap-failure-gradient", "stuck-flux", "intermittent-current"]


def _policy(obs: np.ndarray) -> np.ndarray:
    """A crude stabilising PD on the measured gap (enough to live a while, then fail)."""
    gap_dev = obs[..., 0] - 0.015
    return np.clip(60.0 * gap_dev + 0.0, -1, 1)[..., None]


def test_vector_env_matches_single_envs_step_for_step():
    n, steps, seed = 4, 700, 11
    venv = MaglevEMSVectorEnv(n, scenario=SCENARIOS, max_episode_steps=150)
    singles = [gym.wrappers.TimeLimit(MaglevEMSEnv(scenario=s), 150) for s in SCENARIOS]
    vobs, vinfo = venv.reset(seed=seed)
    sobs = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    rng = np.random.default_rng(0)
    done = np.zeros(n, dtype=bool)
    n_resets = 0
    for _ in range(steps):
        actions = np.clip(_policy(vobs) + rng.normal(0, 0.2, (n, 1)), -1, 1)
        vobs, vrew, vterm, vtrunc, vinfo = venv.step(actions)
        for i, e in enumerate(singles):
            if done[i]:  # NEXT_STEP autoreset: this step resets env i
                o, info = e.reset()
                r, te, tr = 0.0, False, False
                n_resets += 1
            else:
                o, r, te, tr, info = e.step(actions[i])
            np.testing.assert_array_equal(vobs[i], o)
            assert vrew[i] == r and vterm[i] == te and vtrunc[i] == tr
            assert vinfo["true_gap"][i] == info["true_gap"]
            np.testing.assert_array_equal(vinfo["fault_active"][i], info["fault_active"])
            if te:
                assert vinfo["termination_reason"][i] == info["termination_reason"]
            done[i] = te or tr
    assert n_resets >= n  # autoreset was exercised


def test_make_vec_and_spaces():
    venv = gym.make_vec("MaglevEMS-v0", num_envs=8, vectorization_mode="vector_entry_point")
    assert venv.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    obs, info = venv.reset(seed=0)
    assert obs.shape == (8, 3) and venv.observation_space.contains(obs)
    obs, r, te, tr, info = venv.step(venv.action_space.sample())
    assert r.shape == (8,) and te.dtype == bool and info["state"].shape == (8, 3)
    assert info["_true_gap"].all()


def test_vector_env_time_limit_truncates():
    venv = MaglevEMSVectorEnv(2, max_episode_steps=5, track="none",
                              sensors={"gap_noise": 0, "flux_noise": 0, "current_noise": 0})
    venv.reset(seed=0)
    for _k in range(5):
        _, _, te, tr, _ = venv.step(np.zeros((2, 1)))
    assert tr.all() and not te.any()
    obs, r, te, tr, info = venv.step(np.zeros((2, 1)))  # autoreset step
    assert (r == 0).all() and not tr.any() and (info["time"] == 0).all()


def test_vector_env_per_env_options_and_errors():
    venv = MaglevEMSVectorEnv(3)
    _, info = venv.reset(seed=0, options={"per_env": [{"scenario": s} for s in SCENARIOS[:3]]})
    assert list(info["scenario"]) == SCENARIOS[:3]
    with pytest.raises(OptionsError, match="per_env"):
        venv.reset(options={"per_env": [{}]})
    with pytest.raises(ActionError):
        venv.step(np.full((3, 1), np.nan))
    with pytest.raises(ActionError, match="shape"):
        venv.step(np.zeros((2, 1)))
    with pytest.raises(OptionsError, match="scenario list"):
        MaglevEMSVectorEnv(2, scenario=SCENARIOS)
