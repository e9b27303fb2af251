# rl-zoo3 hyperparameters for MaglevEMS-v0 (pip install -c constraints.txt -e ".[zoo]";
# run with rl_zoo3 2.9.2, tiny runs tested in tests/test_rl_zoo.py):
#   python -m rl_zoo3.train --algo ppo --env MaglevEMS-v0 --gym-packages maglev_gym \
#     --conf-file training/rl/hyperparams/ppo.yml
# rl-zoo3 builds single envs (DummyVecEnv) with the pipeline as a Gymnasium wrapper
# (training.rl.wrappers.PipelineEnv); python -m training.rl train is the fast path
# (native vector env) with the same pipeline and the same settings as ppo-residual.
MaglevEMS-v0:
  env_wrapper:
    - training.rl.wrappers.PipelineEnv:
        residual: paper-ftc
        authority: 90.0
        frame_stack: 4
        integral_tau: 1.0
  normalize: true
  n_envs: 64
  n_timesteps: !!float 4e6
  policy: 'MlpPolicy'
  n_steps: 256
  batch_size: 4096
  n_epochs: 5
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
