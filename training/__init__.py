"""Learned residual fault classifiers (torch) and RL policies (stable-baselines3).

To come: they will train on :class:`maglev_gym.scenarios.ScenarioSampler` splits and
implement the same ``predict()`` protocol as :mod:`baselines.controllers`, so that
:mod:`baselines.evaluate` scores them with :mod:`maglev_gym.evaluation.metrics`.
RL: :mod:`training.rl` (:func:`make_sb3_vec_env`, an SB3 ``VecEnv`` over the native vector env).
"""

from training.rl.vec_env import make_sb3_vec_env

__all__ = ["make_sb3_vec_env"]
