# PPO in nullspace mode (on top of the paper's controller), rl-zoo3 format, keyed by
# env id. Used by `uvms-gym train --algo ppo --mode nullspace` and by
# `python -m rl_zoo3.train --algo ppo --env UVMS-v0 --gym-packages uvms_gym --conf-file <this>`.
# How these were chosen: docs/rl.md ("Hyperparameters").
UVMS-v0:
  n_envs: 64
  n_timesteps: !!float 1e7
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: nullspace

UVMS6DOF-v0:
  n_envs: 64
  n_timesteps: !!float 1e7
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 2048
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: nullspace
