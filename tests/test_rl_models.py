"""The shipped RL models: registered, loaded the safe way, and reproducing their cards; a tiny
training run that improves its val figure (slow)."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from maglev_gym.evaluation import make_policy, registered_policies  # noqa: E402
from training.rl.registration import MODELS_DIR, shipped_models  # noqa: E402
from training.rl.ship import CARD_KEYS, reference_figures  # noqa: E402
from training.rl.train import Args, TrainError, check_args, parse_args, train  # noqa: E402

MODELS = shipped_models()


def test_shipped_models_are_registered():
    assert MODELS, f"no model shipped under {MODELS_DIR}"
    assert set(MODELS) <= set(registered_policies())
    assert "ppo-residual" in MODELS


@pytest.mark.parametrize("name", MODELS)
def test_shipped_model_reproduces_its_card(name):
    card = json.loads((MODELS_DIR / name / "card.json").read_text())
    assert card["name"] == name and card["train_wall_s"] <= 20 * 60  # the training budget
    for key in ("command", "seed", "versions", "val", "test"):
        assert card[key] not in (None, "", {})
    got = reference_figures(make_policy(name))
    assert [(g["scenario"], g["seed"]) for g in got] == [
        (r["scenario"], r["seed"]) for r in card["reference_episodes"]]
    for g, r in zip(got, card["reference_episodes"], strict=True):
        for k in CARD_KEYS:
            if r[k] is None:  # undefined figure (NaN in the card's JSON)
                assert g[k] is None or np.isnan(g[k])
            else:
                assert g[k] == pytest.approx(r[k], rel=1e-6), (name, r["scenario"], k)


@pytest.mark.parametrize("name", MODELS)
def test_shipped_model_loads_without_unpickling(name, monkeypatch):
    import pickle

    def refuse(*a, **k):
        raise AssertionError("the safe path unpickled something")

    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "loads", refuse)
    pol = make_policy(name)
    a, _ = pol.predict(np.array([[0.015, 1.0, 10.0]]), episode_start=np.ones(1, bool))
    assert a.shape == (1, 1) and -1 <= a[0, 0] <= 1


def test_args_errors_name_the_value_and_range():
    with pytest.raises(TrainError, match=r"--algo 'a2c' unknown; allowed: \['ppo', 'sac'"):
        check_args(Args(algo="a2c"))
    with pytest.raises(TrainError, match="--n-envs = 0 must be an integer >= 1"):
        check_args(Args(n_envs=0))
    with pytest.raises(TrainError, match=r"--gamma = 1.5 must be in \[0.0, 1.0\]"):
        check_args(Args(gamma=1.5))
    with pytest.raises(TrainError, match="--train-payload = 'x' must be 'low,high'"):
        check_args(Args(train_payload="x"))
    a = parse_args(["--algo", "sac", "--residual", "none", "--no-progress"])
    assert a.algo == "sac" and a.residual == "none" and a.progress is False


@pytest.mark.slow
def test_tiny_training_run_improves_its_val_figure(tmp_path):
    out = tmp_path / "run"
    summary = train(Args(timesteps=300_000, n_envs=32, n_steps=128, batch_size=2048,
                         eval_freq=150_000, eval_episodes=8, checkpoint_freq=150_000,
                         out=str(out), progress=False))
    ev = json.loads((out / "evaluations.json").read_text())["evaluations"]
    first = ev[0]["metrics"]
    assert ev[0]["timesteps"] <= 32  # the untrained residual: paper-ftc itself
    assert summary["best"]["survived"] >= first["survived"]
    assert summary["best"]["zddot_rms"] < 0.98 * first["zddot_rms"]
    # and --resume goes on from the last checkpoint with nothing lost
    more = train(Args(timesteps=400_000, n_envs=32, n_steps=128, batch_size=2048,
                      eval_freq=150_000, eval_episodes=8, checkpoint_freq=150_000,
                      out=str(out), progress=False, resume=True))
    assert more["timesteps"] >= 400_000 and len(more["parts"]) == 2
    assert more["parts"][1]["start_timesteps"] == summary["timesteps"]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_off_policy_runs_train_and_load_the_safe_way(algo, tmp_path):
    out = tmp_path / algo
    train(Args(algo=algo, timesteps=3000, n_envs=8, batch_size=128, learning_starts=500,
               gradient_steps=1, eval_freq=100_000, eval_episodes=2, out=str(out),
               progress=False))
    pol = make_policy(f"rl:{out / 'best'}")
    a, _ = pol.predict(np.array([[0.015, 1.0, 10.0]]), episode_start=np.ones(1, bool))
    assert a.shape == (1, 1) and -1 <= a[0, 0] <= 1
    assert (out / "checkpoints").is_dir() and any((out / "checkpoints").glob("*replay*"))


@pytest.mark.parametrize("name", ["ppo", "sac", "td3"])
def test_algorithm_table_entries_act_like_their_sb3_models(name):
    """Each table entry's BC head is the model's deterministic action, its output layer
    zeroed gives a zero action (a residual's start), and a target actor follows."""
    import gymnasium as gym
    import stable_baselines3 as sb3
    import torch

    from training.rl.algorithms import ALGORITHMS
    from training.rl.train import _zero_correction

    entry = ALGORITHMS[name]
    assert entry.model_class() is getattr(sb3, name.upper())
    env = gym.make("MaglevEMS-v0")
    kw = {"net_arch": {"pi": [8], "vf": [8]}} if entry.actor_critic else {"net_arch": [8]}
    extra = {} if not entry.off_policy else {"buffer_size": 100, "learning_starts": 10}
    model = entry.model_class()("MlpPolicy", env, seed=0, device="cpu", policy_kwargs=kw,
                                **extra)
    assert isinstance(model.policy, entry.policy_class())
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    with torch.no_grad():
        head = entry.bc_action(model, torch.as_tensor(obs)).numpy()
    act, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(np.clip(head, -1, 1), act, rtol=1e-6, atol=1e-7)
    assert {id(p) for p in entry.bc_module(model).parameters()} >= \
        {id(p) for p in entry.output_layer(model).parameters()}
    _zero_correction(model, name)
    act0, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(act0, 0.0)
    if entry.target_actor:
        for a, b in zip(model.actor.parameters(), model.actor_target.parameters(), strict=True):
            assert torch.equal(a, b)
    assert entry.off_policy == hasattr(model, "replay_buffer")
    assert (entry.actor_params is not None) == entry.actor_critic


def test_training_callbacks_checkpoint_freeze_the_actor_and_stop(tmp_path):
    import time

    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from training.rl.algorithms import ALGORITHMS
    from training.rl.callbacks import (
        ActorWarmupCallback,
        ResumeCheckpointCallback,
        TimeLimitCallback,
    )

    venv = VecNormalize(DummyVecEnv([lambda: gym.make("MaglevEMS-v0")]))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=16, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}})
    entry = ALGORITHMS["ppo"]
    actor0 = [p.detach().clone() for p in entry.actor_params(model)]
    value0 = [p.detach().clone() for p in model.policy.value_net.parameters()]
    ckpt = ResumeCheckpointCallback(model, venv, tmp_path, 16, off_policy=False)
    warm = ActorWarmupCallback(entry, 10_000)
    limit = TimeLimitCallback(time.perf_counter(), 0, {"flag": False})
    model.learn(32, callback=CallbackList([ckpt, warm, limit]))
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "model_16_steps.zip", "model_32_steps.zip", "model_vecnormalize_16_steps.pkl",
        "model_vecnormalize_32_steps.pkl"]
    assert all(torch.equal(a, b) for a, b in zip(actor0, entry.actor_params(model), strict=True))
    assert not all(torch.equal(a, b) for a, b in
                   zip(value0, model.policy.value_net.parameters(), strict=True))
    assert warm.frozen and not any(p.requires_grad for p in entry.actor_params(model))
    # a stop flag (a signal) ends learn() at once; the time limit sets it
    stop = {"flag": True}
    n0 = model.num_timesteps
    model.learn(64, callback=TimeLimitCallback(time.perf_counter(), 0, stop),
                reset_num_timesteps=False)
    assert model.num_timesteps - n0 <= 1
    late = TimeLimitCallback(time.perf_counter() - 120.0, 1.0, stop := {"flag": False})
    model.learn(64, callback=late, reset_num_timesteps=False)
    assert stop["flag"] is True
