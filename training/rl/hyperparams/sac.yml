# rl-zoo3 hyperparameters for MaglevEMS-v0 (pip install -c constraints.txt -e ".[zoo]";
# run with rl_zoo3 2.9.2, tiny runs tested in tests/test_rl_zoo.py):
#   python -m rl_zoo3.train --algo sac --env MaglevEMS-v0 --gym-packages maglev_gym \
#     --conf-file training/rl/hyperparams/sac.yml
MaglevEMS-v0:
  env_wrapper:
    - training.rl.wrappers.PipelineEnv:
        residual: paper-ftc
        authority: 90.0
        frame_stack: 4
        integral_tau: 1.0
  normalize: "dict(norm_obs=True, norm_reward=False)"
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 300000
  batch_size: 256
  learning_starts: 10000
  gamma: 0.99
  train_freq: 1
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"
