"""The SB3 VecEnv adapter over the native vector env: SB3's contract, and DummyVecEnv episode for
episode."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.vec_env import (  # noqa: E402
    VecEnv,
    VecFrameStack,
    VecMonitor,
    VecNormalize,
)

from maglev_gym.errors import MaglevGymError  # noqa: E402
from training import make_sb3_vec_env  # noqa: E402
from training.rl.vec_env import MaglevSB3VecEnv, VecEnvError  # noqa: E402

LIMIT = 120


def _actions(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """PD on the measured gap plus noise, biased down in odd envs (contact/lift lost there)."""
    n = obs.shape[0]
    bias = np.where(np.arange(n) % 2 == 1, -0.5, 0.0)[:, None]
    a = 60.0 * (obs[:, :1] - 0.015) + bias + rng.normal(0, 0.2, (n, 1))
    return np.clip(a, -1, 1).astype(np.float32)


def _run(venv: VecEnv, steps: int) -> dict[str, list]:
    rng = np.random.default_rng(0)
    obs = venv.reset()
    out = {"obs": [obs.copy()], "rew": [], "done": [], "trunc": [], "terminal": [], "ep": []}
    for _ in range(steps):
        obs, rew, done, infos = venv.step(_actions(obs, rng))
        assert rew.dtype == np.float32 and done.dtype == bool and len(infos) == venv.num_envs
        out["obs"].append(obs.copy())
        out["rew"].append(rew.copy())
        out["done"].append(done.copy())
        out["trunc"].append([d["TimeLimit.truncated"] for d in infos])
        for i in np.flatnonzero(done):
            out["terminal"].append((i, infos[i]["terminal_observation"].copy()))
            out["ep"].append((i, float(infos[i]["episode"]["r"]), infos[i]["episode"]["l"]))
    return out


def test_adapter_equals_dummy_vec_env_episode_for_episode():
    n, seed = 4, 7
    kw = {"max_episode_steps": LIMIT}
    ours = _run(make_sb3_vec_env("MaglevEMS-v0", n_envs=n, seed=seed, env_kwargs=kw), 400)
    ref = _run(make_vec_env("MaglevEMS-v0", n_envs=n, seed=seed, env_kwargs=kw), 400)
    np.testing.assert_array_equal(np.stack(ours["obs"]), np.stack(ref["obs"]))
    np.testing.assert_array_equal(np.stack(ours["rew"]), np.stack(ref["rew"]))
    np.testing.assert_array_equal(np.stack(ours["done"]), np.stack(ref["done"]))
    assert ours["trunc"] == ref["trunc"]
    assert len(ours["terminal"]) == len(ref["terminal"]) >= 2 * n
    for (i, a), (j, b) in zip(ours["terminal"], ref["terminal"], strict=True):
        assert i == j
        np.testing.assert_array_equal(a, b)
    for (i, r, ln), (j, r2, ln2) in zip(ours["ep"], ref["ep"], strict=True):
        assert i == j and ln == ln2 and r == pytest.approx(r2, rel=1e-6)
    trunc = np.array(ours["trunc"])
    done = np.stack(ours["done"])
    assert trunc.any() and (done & ~trunc).any()  # time limits and terminations both seen


def test_seed_and_options_reach_the_next_reset_only():
    venv = make_sb3_vec_env(n_envs=3, seed=5, monitor=False)
    assert isinstance(venv, MaglevSB3VecEnv)
    first = venv.reset()
    venv.seed(5)
    np.testing.assert_array_equal(venv.reset(), first)  # same seeds, same readings
    assert not np.array_equal(venv.reset(), first)       # no seed: the streams go on
    assert venv.seed(10) == [10, 11, 12]
    venv.set_options([{"scenario": "nominal-gradient"}, {}, {"scenario": "stuck-flux"}])
    venv.reset()
    names = [c.scenario for c in venv.get_attr("configs")]
    assert names[0] == "nominal-gradient" and names[2] == "stuck-flux" and names[1] == ""
    venv.reset()  # options are used once
    assert [c.scenario for c in venv.get_attr("configs")] == ["", "", ""]


def test_attributes_methods_and_errors():
    venv = make_sb3_vec_env(n_envs=2, seed=0, monitor=False,
                            env_kwargs={"render_mode": "rgb_array"})
    venv.reset()
    assert venv.get_attr("dt") == [1e-3, 1e-3]
    assert venv.get_attr("render_mode", indices=[1]) == ["rgb_array"]
    assert venv.env_is_wrapped(VecMonitor) == [False, False]
    frames = venv.get_images()
    assert len(frames) == 2 and frames[0].ndim == 3
    assert len(venv.env_method("render", indices=[0])) == 1
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_attribute")
    with pytest.raises(VecEnvError, match=r"indices \[5\] out of range \[-2, 1\]"):
        venv.get_attr("dt", indices=[5])
    with pytest.raises(VecEnvError, match=r"indices \[-3\] out of range"):
        venv.get_attr("dt", indices=[-3])
    with pytest.raises(VecEnvError, match="every sub-env at once"):
        venv.set_attr("max_episode_steps", 10, indices=[0])
    with pytest.raises(VecEnvError, match="no method 'nope'"):
        venv.env_method("nope")
    with pytest.raises(VecEnvError, match="n_envs = 0 must be an integer >= 1"):
        make_sb3_vec_env(n_envs=0)
    with pytest.raises(VecEnvError, match="seed = -1"):
        make_sb3_vec_env(n_envs=1, seed=-1)
    with pytest.raises(VecEnvError, match="may not set 'autoreset_mode'"):
        make_sb3_vec_env(n_envs=1, env_kwargs={"autoreset_mode": "same_step"})
    with pytest.raises(VecEnvError, match="no vector_entry_point"):
        make_sb3_vec_env("Pendulum-v1", n_envs=1)


def test_next_step_vector_env_is_refused():
    import gymnasium as gym

    venv = gym.make_vec("MaglevEMS-v0", num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(VecEnvError, match="SAME_STEP"):
        MaglevSB3VecEnv(venv)


def test_info_keys_carry_the_ended_steps_values():
    venv = make_sb3_vec_env(n_envs=2, seed=1, monitor=False, info_keys=("true_gap", "time"),
                            env_kwargs={"max_episode_steps": 10})
    venv.reset()
    for k in range(10):
        _, _, done, infos = venv.step(np.zeros((2, 1), np.float32))
        if k < 9:
            assert not done.any() and infos[0]["time"] == pytest.approx((k + 1) * 1e-3)
    assert done.all() and infos[0]["time"] == pytest.approx(10e-3)  # the final step's time
    assert infos[0]["termination_reason"] == ""


def test_vec_normalize_frame_stack_monitor_compose_and_ppo_learns_a_little():
    venv = VecNormalize(VecFrameStack(VecMonitor(make_sb3_vec_env(
        n_envs=8, seed=0, monitor=False, env_kwargs={"max_episode_steps": 50})), n_stack=4))
    obs = venv.reset()
    assert obs.shape == (8, 12)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(512)
    assert model.num_timesteps >= 512 and len(model.ep_info_buffer) > 0
    assert venv.obs_rms.count > 512  # VecNormalize saw the adapter's observations


def test_negative_indices_as_dummy_vec_env():
    """SB3 indexes sub-envs as a Python list does: -1 is the last one (DummyVecEnv)."""
    ours = make_sb3_vec_env(n_envs=3, seed=0, monitor=False,
                            env_kwargs={"scenario": ["nominal-rough", "bias-gap", "drift-flux"],
                                        "render_mode": "rgb_array"})
    ref = make_vec_env("MaglevEMS-v0", n_envs=3, seed=0)
    for idx in ([-1], [-3, -1], -2, [0, -1], None):
        got = [c.scenario for c in ours.get_attr("configs", indices=idx)]
        want = ["nominal-rough", "bias-gap", "drift-flux"]
        pos = ref._get_indices(idx)  # DummyVecEnv's own resolution of the indices
        assert got == [want[i] for i in pos], idx
        assert len(ours.env_is_wrapped(VecMonitor, indices=idx)) == len(ref.env_is_wrapped(
            VecMonitor, indices=idx))
        ours.reset()
        frames = ours.env_method("render", indices=idx)
        assert len(frames) == len(list(pos)) and all(f.ndim == 3 for f in frames)
    ours.set_attr("max_episode_steps", 7, indices=[-3, -2, -1])  # every sub-env
    assert ours.get_attr("max_episode_steps", indices=-1) == [7]


def test_set_attr_refuses_what_cannot_take_effect():
    venv = make_sb3_vec_env(n_envs=2, seed=0, monitor=False)
    for name, value in (("dt", 2e-3), ("u_span", 100.0), ("n_substeps", 2),
                        ("reward_spec", None), ("num_envs", 5)):
        with pytest.raises(VecEnvError, match=f"set_attr\\('{name}'\\).*not take effect"):
            venv.set_attr(name, value)
    assert venv.get_attr("dt") == [1e-3, 1e-3]  # unchanged
    with pytest.raises(VecEnvError, match="no attribute 'nope'"):
        venv.set_attr("nope", 1)
    with pytest.raises(MaglevGymError, match="max_episode_steps = 0 must be None or"):
        venv.set_attr("max_episode_steps", 0)  # checked as the constructor checks it
    # what can be set takes effect: the time limit at the next reset
    venv.set_attr("max_episode_steps", 5)
    venv.reset()
    done_at = [int(venv.step(np.zeros((2, 1), np.float32))[2].all()) for _ in range(6)]
    assert done_at == [0, 0, 0, 0, 1, 0]  # truncated at step 5, then the next episode
