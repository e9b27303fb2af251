"""RL policies (stable-baselines3) for ``MaglevEMS-v0``, scored like the classical baseline.

Modules, one job each: :mod:`~training.rl.vec_env` (the SB3 ``VecEnv`` over the native
vector env), :mod:`~training.rl.pipeline` (a policy's own observation pipeline and
residual action), :mod:`~training.rl.wrappers` (that pipeline as a training
``VecEnvWrapper``), :mod:`~training.rl.policy` (a trained model behind the benchmark's
``predict()``; safe loading), :mod:`~training.rl.sampler` (the train split with plant
randomisation), :mod:`~training.rl.train` (the training CLI, ``python -m training.rl
train``), :mod:`~training.rl.callbacks` (the val-split eval callback),
:mod:`~training.rl.registration` (the policy registry entries).
"""
