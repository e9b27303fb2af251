"""The Gymnasium API, determinism, termination and input validation of MaglevEMS-v0."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import maglev_gym  # noqa: F401  (registers the env)
from maglev_gym.config import OptionsError
from maglev_gym.env import ActionError, MaglevEMSEnv
from maglev_gym.params import ParameterError
from maglev_gym.track import TrackError


def test_gymnasium_env_checker_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("MaglevEMS-v0", render_mode="rgb_array").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env, skip_render_check=False)


def test_sb3_env_checker_passes_without_warnings():
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    env = MaglevEMSEnv()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3.check_env(env, warn=True)


def test_registration_and_time_limit():
    env = gym.make("MaglevEMS-v0")
    assert env.spec.max_episode_steps == maglev_gym.MAX_EPISODE_STEPS == 5000
    assert isinstance(env.unwrapped, MaglevEMSEnv)
    venv = gym.make_vec("MaglevEMS-v0", num_envs=3, vectorization_mode="vector_entry_point")
    from maglev_gym.vector_env import MaglevEMSVectorEnv

    assert isinstance(venv.unwrapped, MaglevEMSVectorEnv)
    assert venv.unwrapped.max_episode_steps == 5000


def _episode(env, seed, actions, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    infos = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(np.append(obs, [r, term]))
        infos.append(info)
        if term or trunc:
            break
    return out, infos


def test_same_seed_same_episode_and_different_seed_differs():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(300, 1))
    opts = {"scenario": "paper-gap-failure-rough"}
    a1, _ = _episode(MaglevEMSEnv(), 7, actions, opts)
    a2, _ = _episode(MaglevEMSEnv(), 7, actions, opts)
    a3, _ = _episode(MaglevEMSEnv(), 8, actions, opts)
    assert len(a1) == len(a2)
    for x, y in zip(a1, a2, strict=False):
        np.testing.assert_array_equal(x, y)
    assert not all(np.array_equal(x, y) for x, y in zip(a1, a3, strict=False))


def test_env_pickles_mid_episode_and_continues_identically():
    env = MaglevEMSEnv(scenario="bias-gap")
    env.reset(seed=3)
    for _ in range(50):
        env.step(np.array([0.01]))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(30):
        o1, r1, *_ = env.step(np.array([0.02]))
        o2, r2, *_ = clone.step(np.array([0.02]))
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2


def test_voltage_held_at_u_o_loses_the_suspension():
    env = gym.make("MaglevEMS-v0")  # default: rough track
    for seed in range(5):
        env.reset(seed=seed)
        for _k in range(5000):
            _, r, term, trunc, info = env.step(np.zeros(1, dtype=np.float32))
            if term:
                break
        assert term and not trunc, "open loop should be unstable"
        assert info["termination_reason"] in ("contact", "lift_lost")
        assert info["time"] < 1.5
        assert r == 0.0
        g = info["true_gap"]
        if info["termination_reason"] == "contact":
            assert g <= 1e-3
        else:
            assert g >= 0.03


def test_full_voltage_pulls_magnet_to_the_rail():
    env = MaglevEMSEnv(track="none")
    env.reset(seed=0)
    for _ in range(2000):
        _, _, term, _, info = env.step(np.ones(1))
        if term:
            break
    assert term and info["termination_reason"] == "contact"


def test_info_ground_truth_keys_and_values():
    env = MaglevEMSEnv(scenario="paper-gap-failure-gradient")
    obs, info = env.reset(seed=0)
    assert info["true_gap"] == pytest.approx(0.015) and info["current"] == pytest.approx(10.0)
    for _ in range(1100):  # the gap sensor fails at 1 s
        obs, r, term, trunc, info = env.step(np.zeros(1))
        if term:
            break
    for key in ("true_gap", "zddot", "voltage", "fault_active", "fault_type", "fault_onset",
                "state", "fault_label"):
        assert key in info
    assert info["state"][2] == info["true_gap"]
    assert info["sensor_names"] == ("gap", "flux", "current")
    if info["time"] >= 1.0:
        assert info["fault_active"].tolist() == [True, False, False]
        assert info["fault_type"][0] == "coloured_zero"
        assert info["fault_onset"][0] == pytest.approx(1.0)


def test_reward_is_positive_while_alive_and_max_at_equilibrium():
    env = MaglevEMSEnv(track="none", sensors={"gap_noise": 0.0})
    env.reset(seed=0)
    _, r, term, _, _ = env.step(np.zeros(1))
    assert not term and r == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize(
    ("action", "exc"),
    [(np.array([np.nan]), ActionError), (np.array([np.inf]), ActionError),
     (np.zeros(2), ActionError), (np.zeros((1, 1, 2)), ActionError)],
)
def test_bad_actions_raise(action, exc):
    env = MaglevEMSEnv()
    env.reset(seed=0)
    with pytest.raises(exc):
        env.step(action)


def test_out_of_range_action_is_clipped():
    env = MaglevEMSEnv(track="none")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0]))
    assert info["voltage"] == pytest.approx(400.0)
    assert info["voltage_command"] == pytest.approx(400.0)


def test_amplifier_saturation_limits_applied_voltage():
    env = MaglevEMSEnv(track="none", params={"u_max": 250.0})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0]))
    assert info["voltage_command"] == pytest.approx(400.0)
    assert info["voltage"] == pytest.approx(250.0)


@pytest.mark.parametrize(
    ("options", "exc", "match"),
    [
        ({"scenario": "no-such-scenario"}, ValueError, "no-such-scenario"),
        ({"colour": 1}, OptionsError, "unknown reset option"),
        ({"faults": [{"type": "wobble", "sensor": "gap"}]}, ValueError, "wobble"),
        ({"faults": [{"type": "bias", "sensor": "accel", "magnitude": 1.0}]}, ValueError, "accel"),
        ({"params": {"mass": -5}}, ParameterError, "mass"),
        ({"track": {"mode": "bumpy"}}, TrackError, "bumpy"),
        ({"initial_state": {"gap": 0.5}}, OptionsError, "gap"),
        ({"initial_state": {"spin": 0.5}}, OptionsError, "spin"),
        ({"sensors": {"accelerometer": True}}, OptionsError, "accelerometer"),
        ("paper", OptionsError, "dict"),
    ],
)
def test_bad_reset_options_raise(options, exc, match):
    env = MaglevEMSEnv()
    with pytest.raises(exc, match=match):
        env.reset(seed=0, options=options)


def test_reset_options_set_the_episode():
    env = MaglevEMSEnv()
    _, info = env.reset(seed=0, options={"initial_state": {"gap": 0.016}, "params": {"payload":
                                                                                      100.0}})
    assert info["true_gap"] == pytest.approx(0.016)
    assert env.params.payload == 100.0
    # Equilibrium current at the initial gap for the heavier carriage: F ~ (I/G)^2.
    assert info["current"] == pytest.approx(10 * np.sqrt(1.1) * 0.016 / 0.015)
    _, info = env.reset(seed=0)  # options hold for one episode only
    assert env.params.payload == 0.0 and info["true_gap"] == pytest.approx(0.015)


def test_accelerometer_extends_observation():
    env = MaglevEMSEnv(sensors={"accelerometer": True})
    obs, info = env.reset(seed=0)
    assert obs.shape == (4,) and env.observation_space.shape == (4,)
    assert info["sensor_names"][-1] == "accel"
    obs, *_ = env.step(np.array([0.1]))
    assert env.observation_space.contains(obs)


def test_bad_constructor_arguments_raise():
    with pytest.raises(OptionsError, match="dt"):
        MaglevEMSEnv(dt=0.5)
    with pytest.raises(OptionsError, match="n_substeps"):
        MaglevEMSEnv(n_substeps=0)
    with pytest.raises(OptionsError, match="render_mode"):
        MaglevEMSEnv(render_mode="human")


def test_render_frame():
    env = MaglevEMSEnv(render_mode="rgb_array", scenario="paper-gap-failure-gradient")
    env.reset(seed=0)
    for _ in range(1050):
        *_, term, _, _ = env.step(np.zeros(1))
        if term:  # open loop: the suspension is lost
            break
    frame = env.render()
    assert frame.shape == (360, 640, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # something is drawn


def test_sb3_ppo_runs_on_the_env():
    """End-to-end: an SB3 algorithm trains a few steps and its predict() drives the env."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(MaglevEMSEnv, n_envs=2, seed=0,
                        env_kwargs={"scenario_sampler": _train_sampler()})
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=1, seed=0,
                    device="cpu")
    model.learn(total_timesteps=128)
    env = MaglevEMSEnv()
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    env.step(action)


def _train_sampler():
    from maglev_gym.scenarios import ScenarioSampler

    return ScenarioSampler("train")


def test_time_is_exactly_steps_times_dt():
    env = MaglevEMSEnv(track="none", sensors={"gap_noise": 0, "flux_noise": 0,
                                              "current_noise": 0})
    env.reset(seed=0)
    for k in range(1, 3001):
        *_, info = env.step(np.zeros(1))
        assert info["time"] == k * env.dt
