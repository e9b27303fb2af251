"""Behaviour-cloning warm start for end-to-end policies (``--bc-baseline paper``).

Plain PPO on ``MaglevEMS-v0`` from a random network spends its budget learning not to fall
(the end-to-end runs in ``docs/rl.md``). With ``--bc-baseline`` the
end-to-end network is first fitted to imitate a classical controller and then trained by RL.
It stays end-to-end: at run time the network alone computes the action from its features;
the baseline is not run.

Data: the baseline drives the training envs (the train split with plant randomisation)
with a little Gaussian noise on its actions (DART-style, so the data covers the states the
imperfect clone will visit); each step records the policy's features and the baseline's
noiseless action. The ``VecNormalize`` statistics are updated with those features (the
clone trains on normalised inputs, as RL will), then the network's deterministic action is
fitted by mean-squared error (Adam).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from maglev_gym.evaluation import make_policy
from training.rl.algorithms import ALGORITHMS
from training.rl.pipeline import Pipeline, PipelineConfig

__all__ = ["collect", "fit", "deterministic_action"]


def collect(make_raw_env, config: PipelineConfig, baseline: str, steps: int, noise: float,
            seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``(features, baseline actions)`` from ``steps`` vector steps of ``make_raw_env()``.

    Args:
        make_raw_env: Builds the raw SB3 VecEnv (no pipeline, no normalisation).
        config: The policy's (end-to-end) pipeline.
        baseline: Registered name of the controller to imitate.
        steps: Vector steps to record.
        noise: Std of the Gaussian noise added to the applied action.
        seed: Seed of the noise generator.
    """
    venv = make_raw_env()
    n = venv.num_envs
    pipe = Pipeline(config)
    base = make_policy(baseline)
    rng = np.random.default_rng(seed)
    raw = venv.reset()
    start = np.ones(n, dtype=bool)
    feats, acts = [], []
    state = None
    for _ in range(steps):
        f = pipe.observe(raw, start)
        a, state = base.predict(raw, state=state, episode_start=start)
        a = np.asarray(a, dtype=np.float64).reshape(n, 1)
        feats.append(f)
        acts.append(a)
        applied = np.clip(a + rng.normal(0.0, noise, a.shape), -1.0, 1.0)
        pipe.act(applied)  # the features' previous action is the one applied
        raw, _, done, _ = venv.step(applied.astype(np.float32))
        start = done
    venv.close()
    return np.concatenate(feats), np.concatenate(acts)


def deterministic_action(model: Any, algo: str, obs: torch.Tensor) -> torch.Tensor:
    """The network's deterministic action (differentiable), before the env's clip."""
    return ALGORITHMS[algo].bc_action(model, obs)


def fit(model: Any, algo: str, vecnormalize: Any, feats: np.ndarray, acts: np.ndarray,
        epochs: int, seed: int, lr: float = 1e-3, batch: int = 4096) -> list[float]:
    """Fit the network's deterministic action to ``acts``; returns the loss per epoch."""
    if vecnormalize is not None and vecnormalize.norm_obs:
        vecnormalize.obs_rms.update(feats)
        x = vecnormalize.normalize_obs(feats.astype(np.float32))
    else:
        x = feats
    xt = torch.as_tensor(x, dtype=torch.float32)
    yt = torch.as_tensor(acts, dtype=torch.float32)
    net = ALGORITHMS[algo].bc_module(model)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    g = torch.Generator().manual_seed(seed)
    losses = []
    net.train()
    for _ in range(epochs):
        perm = torch.randperm(len(xt), generator=g)
        tot = 0.0
        for i in range(0, len(xt), batch):
            idx = perm[i:i + batch]
            loss = torch.mean((deterministic_action(model, algo, xt[idx]) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(idx)
        losses.append(tot / len(xt))
    net.eval()
    ALGORITHMS[algo].sync_target(model)
    return losses
