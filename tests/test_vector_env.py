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


# ------------------------------------------------ infos as Gymnasium's vector envs give them
def _early(name: str):
    """A catalogue scenario with its faults from 20 ms: faults within a short episode."""
    from maglev_gym.scenarios import Scenario, get_scenario

    sc = get_scenario(name)
    return Scenario(sc.name, sc.version, sc.description, dict(sc.track),
                    tuple({**f, "onset": 0.02} for f in sc.faults), duration=sc.duration)


EARLY = [_early(s) for s in SCENARIOS]


def _sync(mode: gym.vector.AutoresetMode, limit: int):
    from gymnasium.vector import SyncVectorEnv

    return SyncVectorEnv([lambda s=s: gym.wrappers.TimeLimit(MaglevEMSEnv(scenario=s), limit)
                          for s in EARLY], autoreset_mode=mode)


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP,
                                  gym.vector.AutoresetMode.SAME_STEP])
def test_one_fixed_scenario_autoresets_equal_single_envs(mode):
    """All sub-envs on one fault-free scenario: the autoreset keeps each sub-env's
    configuration and stream (the engine's one-call reset), and every step tuple is still
    SyncVectorEnv's of single envs, across several episodes per sub-env."""
    from gymnasium.utils.env_checker import data_equivalence
    from gymnasium.vector import SyncVectorEnv

    n = 4
    ref = SyncVectorEnv([lambda: gym.wrappers.TimeLimit(MaglevEMSEnv(scenario="nominal-rough"),
                                                        120) for _ in range(n)],
                        autoreset_mode=mode)
    venv = MaglevEMSVectorEnv(n, scenario="nominal-rough", max_episode_steps=120,
                              autoreset_mode=mode)
    assert data_equivalence(venv.reset(seed=5), ref.reset(seed=5), exact=True)
    rng = np.random.default_rng(2)
    ends = np.zeros(n, dtype=int)
    for _ in range(700):
        a = rng.uniform(-0.3, 0.3, (n, 1)).astype(np.float32)
        got, want = venv.step(a), ref.step(a)
        assert data_equivalence(got, want, exact=True)
        ends += got[2] | got[3]
    assert (ends >= 3).all()  # several autoresets of every sub-env were compared


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.NEXT_STEP,
                                  gym.vector.AutoresetMode.SAME_STEP])
def test_infos_equal_sync_vector_env_by_gymnasiums_data_equivalence(mode):
    """Step by step, the native env's whole step tuple, infos included (object arrays of
    str and tuples, None where a sub-env has no value, same-step final infos), is what
    SyncVectorEnv of single envs gives, by Gymnasium's own comparison (exact and not)."""
    from gymnasium.utils.env_checker import data_equivalence

    n = len(EARLY)
    ref = _sync(mode, 250)
    venv = MaglevEMSVectorEnv(n, scenario=EARLY, max_episode_steps=250, autoreset_mode=mode)
    got, want = venv.reset(seed=3), ref.reset(seed=3)
    assert data_equivalence(got, want) and data_equivalence(got, want, exact=True)
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(600):  # open loop: lost within a few hundred steps, or truncated at 250
        a = rng.uniform(-0.3, 0.3, (n, 1)).astype(np.float32)
        got, want = venv.step(a), ref.step(a)
        assert data_equivalence(got, want), sorted(
            k for k in set(got[4]) | set(want[4])
            if not data_equivalence(got[4].get(k), want[4].get(k)))
        seen |= {k for k in ("termination_reason", "final_info") if k in got[4]}
        if "termination_reason" in got[4].get("final_info", {}):  # same step: only there
            seen.add("termination_reason")
        seen |= {"fault" for f in got[4]["fault_active"] if f.any()}
    assert "termination_reason" in seen and "fault" in seen  # the cases were exercised
    if mode is gym.vector.AutoresetMode.SAME_STEP:
        assert "final_info" in seen
    info = got[4]
    assert info["sensor_names"].dtype == object and info["sensor_names"][0] == (
        "gap", "flux", "current")


def test_copied_and_pickled_envs_compare_with_data_equivalence():
    """A deep copy or a pickle of the env steps on the same: Gymnasium's non-exact
    comparison of their step tuples (allclose on numbers) works on every info entry."""
    import copy
    import pickle

    from gymnasium.utils.env_checker import data_equivalence

    venv = MaglevEMSVectorEnv(3, scenario=SCENARIOS[1:], max_episode_steps=100)
    venv.reset(seed=0)
    a = np.zeros((3, 1), np.float32)
    for _ in range(60):
        venv.step(a)
    twins = [copy.deepcopy(venv), pickle.loads(pickle.dumps(venv))]
    for _ in range(120):
        out = venv.step(a)
        for twin in twins:
            other = twin.step(a)
            assert data_equivalence(out, other) and data_equivalence(out, other, exact=True)
