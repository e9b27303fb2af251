"""maglev-gym: a benchmark for fault-tolerant control of maglev EMS suspensions.

Importing the package registers ``MaglevEMS-v0``::

    import gymnasium as gym
    import maglev_gym  # noqa: F401

    env = gym.make("MaglevEMS-v0")
    venv = gym.make_vec("MaglevEMS-v0", num_envs=1024, vectorization_mode="vector_entry_point")
"""

from __future__ import annotations

import gymnasium as gym

from maglev_gym.params import EMSParams, ParameterError

__version__ = "0.1.0"
__all__ = ["EMSParams", "ParameterError", "ENV_ID", "MAX_EPISODE_STEPS", "register_envs"]

ENV_ID = "MaglevEMS-v0"
MAX_EPISODE_STEPS = 5000
"""Registered time limit: 5000 control periods = 5 s at the default 1 ms."""


def register_envs() -> None:
    """Register ``MaglevEMS-v0`` with Gymnasium (idempotent; also the entry point hook)."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="maglev_gym.env:MaglevEMSEnv",
        vector_entry_point="maglev_gym.vector_env:MaglevEMSVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


register_envs()
