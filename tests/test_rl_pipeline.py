"""The RL observation pipeline, its training wrappers, weights-only policy directories and the
registry entries."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.vec_env import VecNormalize  # noqa: E402

from maglev_gym.evaluation import (  # noqa: E402  # noqa: E402
    Diagnoser,  # noqa: E402
    PolicyError,
    make_policy,
    policy_label,
    rollout,
    rollout_vector,
)
from training import make_sb3_vec_env  # noqa: E402
from training.rl.pipeline import Pipeline, PipelineConfig, PipelineError  # noqa: E402
from training.rl.policy import (  # noqa: E402
    PolicyLoadError,
    SB3Policy,
    load_policy_dir,
    load_sb3_zip,
    save_policy_dir,
)
from training.rl.sampler import RandomisedSampler, SamplerError  # noqa: E402
from training.rl.train import _zero_correction  # noqa: E402
from training.rl.wrappers import PipelineEnv, PipelineVecEnv  # noqa: E402

PK = {"net_arch": {"pi": [16], "vf": [16]}, "activation": "tanh", "log_std_init": -1.0}


def _model(config: PipelineConfig, n_envs: int = 4, seed: int = 0):
    venv = VecNormalize(PipelineVecEnv(make_sb3_vec_env(
        n_envs=n_envs, seed=seed, env_kwargs={"max_episode_steps": 60}), config))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=1, seed=seed,
                device="cpu", policy_kwargs={"net_arch": {"pi": [16], "vf": [16]},
                                             "activation_fn": torch.nn.Tanh,
                                             "log_std_init": -1.0})
    return model, venv


def test_check_env_on_the_training_wrappers():
    check_env(PipelineEnv(gym.make("MaglevEMS-v0")), skip_render_check=True)
    check_env(PipelineEnv(gym.make("MaglevEMS-v0"), residual=None), skip_render_check=True)


def test_zero_residual_is_exactly_paper_ftc():
    model, _ = _model(PipelineConfig())
    _zero_correction(model, "ppo")
    pol = SB3Policy(model.policy.eval(), PipelineConfig())
    assert isinstance(pol, SB3Policy) and not isinstance(pol, Diagnoser)  # plain class here
    ref = rollout(make_policy("paper-ftc"), "stuck-gap", 3)
    got = rollout(pol, "stuck-gap", 3)
    np.testing.assert_array_equal(got.gap, ref.gap)
    np.testing.assert_array_equal(got.voltage, ref.voltage)


def test_residual_writes_the_applied_voltage_into_the_fdi_state():
    cfg = PipelineConfig(authority=90.0)
    pipe = Pipeline(cfg)
    obs = np.array([[0.015, 1.0, 10.0], [0.016, 1.01, 10.1]])
    pipe.observe(obs, np.ones(2, dtype=bool))
    base = pipe.base_action.copy()
    a = pipe.act(np.array([[0.5], [-1.0]]))
    np.testing.assert_allclose(a[:, 0], np.clip(base + 0.3 * np.array([0.5, -1.0]), -1, 1))
    u_o = pipe._u_o
    np.testing.assert_allclose(pipe.base_state[:, 2], u_o + 300.0 * a[:, 0])
    f = pipe.observe(obs, None)
    assert f.shape == (2, cfg.n_features)
    np.testing.assert_allclose(f[:, 3 * cfg.frame_stack + 1], [0.5, -1.0])  # previous action


def test_wrapper_features_equal_the_policy_pipeline_through_resets():
    """What training sees (PipelineVecEnv, terminal observations included) is what the
    shipped policy's pipeline computes from the raw observations."""
    cfg = PipelineConfig(frame_stack=3)
    n, steps = 3, 130
    wrapped = PipelineVecEnv(make_sb3_vec_env(n_envs=n, seed=4, monitor=False,
                                              env_kwargs={"max_episode_steps": 50}), cfg)
    raw = make_sb3_vec_env(n_envs=n, seed=4, monitor=False, env_kwargs={"max_episode_steps": 50})
    pipe = Pipeline(cfg)
    rng = np.random.default_rng(1)
    f = wrapped.reset()
    ref = pipe.observe(raw.reset(), np.ones(n, dtype=bool))
    np.testing.assert_allclose(f, ref, rtol=1e-6, atol=1e-6)
    ends = 0
    for _ in range(steps):
        a = rng.uniform(-1, 1, (n, 1)).astype(np.float32)
        f, _, done, infos = wrapped.step(a)
        obs, _, done2, infos2 = raw.step(pipe.act(a).astype(np.float32))
        assert (done == done2).all()
        if done.any():
            ends += int(done.sum())
            term = np.stack([infos2[i]["terminal_observation"] if done[i] else obs[i]
                             for i in range(n)])
            last = pipe.observe(term, None)
            for i in np.flatnonzero(done):
                np.testing.assert_allclose(infos[i]["terminal_observation"], last[i],
                                           rtol=1e-6, atol=1e-6)
            # the new episodes: rows that ended start afresh, the others are unchanged
            ref = last.copy()
            ref[done] = pipe.observe(obs[done], np.ones(int(done.sum()), dtype=bool),
                                     rows=np.flatnonzero(done))
        else:
            ref = pipe.observe(obs, None)
        np.testing.assert_allclose(f, ref, rtol=1e-6, atol=1e-6)
    assert ends >= n


def test_policy_directory_round_trip_and_the_sb3_scheme(tmp_path):
    cfg = PipelineConfig()
    model, venv = _model(cfg)
    model.learn(256)
    live = SB3Policy(model.policy.eval(), cfg, venv.obs_rms.mean, venv.obs_rms.var,
                     venv.clip_obs, venv.epsilon)
    d = save_policy_dir(tmp_path / "pol", model, cfg, "ppo", PK, venv)
    safe = load_policy_dir(d)
    assert isinstance(safe, Diagnoser)  # paper-ftc's diagnosis comes through
    recs = [rollout_vector(p, "nominal-rough", [0, 1]) for p in (live, safe, make_policy(
        f"rl:{d}"), make_policy(f"sb3:{d / 'model.zip'}"), load_sb3_zip(d / "model.zip"))]
    assert not np.array_equal(recs[0][0].voltage, rollout(make_policy("paper-ftc"),
                                                          "nominal-rough", 0).voltage)
    for r in recs[1:]:
        for a, b in zip(recs[0], r, strict=True):
            np.testing.assert_array_equal(a.voltage, b.voltage)
    assert policy_label(f"sb3:{d / 'model.zip'}") == "sb3:pol"
    assert policy_label(f"rl:{d}") == "rl:pol"


def test_bad_inputs_raise_typed_errors(tmp_path):
    with pytest.raises(PipelineError, match=r"authority = 400.0 V must be in \(0, u_span"):
        PipelineConfig(authority=400.0)
    with pytest.raises(PipelineError, match=r"frame_stack = 0 must be an integer in \[1, 64\]"):
        PipelineConfig(frame_stack=0)
    with pytest.raises(PipelineError, match="end-to-end: authority"):
        PipelineConfig(residual=None, authority=90.0)
    with pytest.raises(PipelineError, match="unknown pipeline keys"):
        PipelineConfig.from_dict({"residual": None, "colour": 1})
    with pytest.raises(PipelineError, match=r"shape \(3,\)"):
        Pipeline(PipelineConfig()).observe(np.zeros(3))
    with pytest.raises(PolicyError, match="has no policy.pth"):
        make_policy(f"rl:{tmp_path}")
    with pytest.raises(PolicyError, match="does not exist"):
        make_policy(f"sb3:{tmp_path / 'nope.zip'}")
    zipf = tmp_path / "x.zip"
    zipf.write_bytes(b"PK")
    with pytest.raises(PolicyError, match="give it as 'sb3:"):
        make_policy(str(zipf))
    with pytest.raises(PolicyLoadError, match="algo 'a2c'"):
        save_policy_dir(tmp_path / "p", None, PipelineConfig(), "a2c", {})
    with pytest.raises(SamplerError, match=r"r_factor = \(1.5, 1.2\) must satisfy"):
        RandomisedSampler(r_factor=(1.5, 1.2))


def test_randomised_sampler_draws_plant_parameters_from_the_env_generator():
    s = RandomisedSampler("train", r_factor=(1.1, 1.2), payload=(0.01, 0.02))
    a = s(np.random.default_rng(3))
    b = s(np.random.default_rng(3))
    assert a == b and 1.1 <= a.params["R_factor"] <= 1.2 and 10.0 <= a.params["payload"] <= 20.0
    venv = make_sb3_vec_env(n_envs=2, seed=0, monitor=False,
                            env_kwargs={"scenario_sampler": s, "max_episode_steps": 5})
    venv.reset()
    p = [c.params for c in venv.get_attr("configs")]
    assert p[0].R_factor != p[1].R_factor and all(1.1 <= q.R_factor <= 1.2 for q in p)


def test_behaviour_cloning_fits_the_baseline_and_clone_data_are_seeded():
    from training.rl.bc import collect, fit

    cfg = PipelineConfig(residual=None, authority=300.0, frame_stack=2)

    def make():
        return make_sb3_vec_env(n_envs=4, seed=0, monitor=False,
                                env_kwargs={"max_episode_steps": 100})

    f1, a1 = collect(make, cfg, "paper", 150, 0.05, seed=1)
    f2, a2 = collect(make, cfg, "paper", 150, 0.05, seed=1)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(a1, a2)
    assert f1.shape == (600, cfg.n_features) and a1.shape == (600, 1)
    model, venv = _model(cfg)
    losses = fit(model, "ppo", venv, f1, a1, epochs=30, seed=0, batch=256)
    assert losses[-1] < 0.5 * losses[0]
    assert venv.obs_rms.count > 600  # the clone's statistics are the policy's


def test_goal_robustness_cases_and_figures(tmp_path):
    import json

    from training.rl.figures import learning_curves
    from training.rl.goals import robustness_scenarios

    scs = robustness_scenarios()
    assert [s.params for s in scs] == [{"payload": 100.0, "R_factor": 1.3}] * 3
    assert [s.track["mode"] for s in scs] == ["stochastic", "deterministic", "both"]
    run = tmp_path / "run"
    run.mkdir()
    ev = [{"timesteps": t, "metrics": {"survived": 1.0, "zddot_rms": z, "gap_peak": 0.008}}
          for t, z in ((0, 0.39), (10, 0.35))]
    (run / "evaluations.json").write_text(json.dumps({"evaluations": ev}))
    png = learning_curves([run], tmp_path / "lc.png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_frozen_statistics_do_not_move_and_a_used_run_directory_is_refused(tmp_path):
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    from training.rl.train import Args, TrainError, train
    from training.rl.wrappers import FrozenRunningMeanStd

    rms = RunningMeanStd(shape=(2,))
    rms.update(np.array([[1.0, 2.0], [3.0, 4.0]]))
    frozen = FrozenRunningMeanStd.freeze(rms)
    frozen.update(np.full((5, 2), 100.0))
    np.testing.assert_array_equal(frozen.mean, rms.mean)
    np.testing.assert_array_equal(frozen.var, rms.var)
    (tmp_path / "evaluations.json").write_text("{}")
    with pytest.raises(TrainError, match="holds a run already: pass --resume"):
        train(Args(out=str(tmp_path), timesteps=10, progress=False))
