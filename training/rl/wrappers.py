"""The observation pipeline as training wrappers: an SB3 ``VecEnvWrapper`` and a Gymnasium
``Wrapper`` (for ``check_env`` and rl-zoo3), both over :class:`~training.rl.pipeline.Pipeline`.

The network acts on features and its output goes through :meth:`Pipeline.act`, so what
is trained is exactly what the shipped policy runs (:mod:`training.rl.policy`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from training.rl.pipeline import Pipeline, PipelineConfig

__all__ = ["PipelineVecEnv", "PipelineEnv", "feature_space", "FrozenRunningMeanStd"]


def feature_space(config: PipelineConfig) -> gym.spaces.Box:
    """Observation space of the features (every feature is clipped to +-5 or [-1, 1])."""
    return gym.spaces.Box(-5.0, 5.0, shape=(config.n_features,), dtype=np.float32)


_ACTION_SPACE = gym.spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


class FrozenRunningMeanStd(RunningMeanStd):
    """``VecNormalize`` observation statistics that no longer update (``update`` is a no-op).

    For a network fitted to fixed statistics (behaviour cloning): had they kept moving
    with the RL rollouts, the same network would see other inputs.
    """

    @classmethod
    def freeze(cls, rms: RunningMeanStd) -> FrozenRunningMeanStd:
        """A frozen copy of ``rms``."""
        out = cls(shape=rms.mean.shape)
        out.mean, out.var, out.count = rms.mean.copy(), rms.var.copy(), rms.count
        return out

    def update(self, arr: np.ndarray) -> None:
        """Do nothing."""


class PipelineVecEnv(VecEnvWrapper):
    """Features in, network actions out, over an SB3 ``VecEnv`` of the raw env.

    ``infos[i]["terminal_observation"]`` is the feature vector of the ended step (the
    pipeline's state of the old episode), so value bootstrapping on time limits sees
    what the policy would have seen.
    """

    def __init__(self, venv: VecEnv, config: PipelineConfig) -> None:
        self.pipeline = Pipeline(config, None)
        super().__init__(venv, observation_space=feature_space(config),
                         action_space=_ACTION_SPACE)
        self.pipeline.reset(self.num_envs)

    def reset(self) -> np.ndarray:
        """Reset the envs and every env's pipeline state."""
        raw = self.venv.reset()
        self.pipeline.reset(self.num_envs)
        return self.pipeline.observe(raw, np.ones(self.num_envs, dtype=bool)).astype(np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        """Map the network's actions to env actions and step the envs."""
        self.venv.step_async(self.pipeline.act(actions).astype(np.float32))

    def step_wait(self):
        """Features of the new observations (the ended envs': of their next episode)."""
        raw, rew, dones, infos = self.venv.step_wait()
        n = self.num_envs
        pipe = self.pipeline
        if not dones.any():
            return pipe.observe(raw, None).astype(np.float32), rew, dones, infos
        ended = np.flatnonzero(dones)
        live = np.flatnonzero(~dones)
        feats = np.empty((n, pipe.config.n_features))
        if len(live):
            feats[live] = pipe.observe(raw[live], None, rows=live)
        term = np.stack([np.asarray(infos[i]["terminal_observation"]) for i in ended])
        last = pipe.observe(term, None, rows=ended).astype(np.float32)
        for j, i in enumerate(ended.tolist()):
            infos[i]["terminal_observation"] = last[j]
        feats[ended] = pipe.observe(raw[ended], np.ones(len(ended), dtype=bool), rows=ended)
        return feats.astype(np.float32), rew, dones, infos


class PipelineEnv(gym.Wrapper):
    """The pipeline around one Gymnasium env (``check_env``, rl-zoo3's ``env_wrapper``).

    Args:
        env: A ``MaglevEMS-v0`` env.
        residual, authority, frame_stack, integral_tau: :class:`PipelineConfig`
            fields (keyword arguments, so rl-zoo3 hyperparameter files can set them).
    """

    def __init__(self, env: gym.Env, residual: str | None = "paper-ftc",
                 authority: float | None = None, frame_stack: int = 4,
                 integral_tau: float = 1.0) -> None:
        super().__init__(env)
        base = env.unwrapped
        u_span = float(getattr(base, "u_span", 300.0))
        if authority is None:
            authority = 90.0 if residual is not None else u_span
        self.config = PipelineConfig(residual=residual, authority=float(authority),
                                     frame_stack=frame_stack, integral_tau=integral_tau,
                                     u_span=u_span, dt=float(getattr(base, "dt", 1e-3)))
        self.pipeline = Pipeline(self.config, None)
        self.observation_space = feature_space(self.config)
        self.action_space = _ACTION_SPACE

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the env and the pipeline."""
        obs, info = self.env.reset(seed=seed, options=options)
        self.pipeline.reset(1)
        feats = self.pipeline.observe(np.asarray(obs)[None], np.ones(1, dtype=bool))
        return feats[0].astype(np.float32), info

    def step(self, action):
        """Step with the pipeline's env action; features of the new observation."""
        a = self.pipeline.act(np.asarray(action).reshape(1, -1))[0].astype(np.float32)
        obs, r, te, tr, info = self.env.step(a)
        feats = self.pipeline.observe(np.asarray(obs)[None], None)
        return feats[0].astype(np.float32), r, te, tr, info
