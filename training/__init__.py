"""Learned methods, each plugged into the benchmark through the ``maglev_gym.policies`` entry
points and scored by the same harness as the classical baseline:

* :mod:`training.fdi`: learned residual fault classifiers (torch) and ``clf-ftc``, the published
  fault-tolerant controller with the learned isolation;
* :mod:`training.rl`: RL policies (stable-baselines3), end-to-end and residual on the baseline;
  :func:`make_sb3_vec_env` is an SB3 ``VecEnv`` over the native vector env.
"""

from __future__ import annotations

from typing import Any

__all__ = ["make_sb3_vec_env"]


def __getattr__(name: str) -> Any:  # lazy: ``import training.fdi`` does not load SB3
    if name == "make_sb3_vec_env":
        from training.rl.vec_env import make_sb3_vec_env

        return make_sb3_vec_env
    raise AttributeError(f"module 'training' has no attribute {name!r}")
