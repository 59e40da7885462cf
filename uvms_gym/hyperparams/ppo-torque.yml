# PPO in torque mode (thrusters and joint torques from scratch), rl-zoo3 format, keyed by
# env id. Used by `uvms-gym train --algo ppo --mode torque` and by
# `python -m rl_zoo3.train --algo ppo --env UVMS-v0 --gym-packages uvms_gym --conf-file <this>`.
# How these were chosen: docs/rl.md ("Hyperparameters").
UVMS-v0:
  n_envs: 128
  n_timesteps: !!float 3e7
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 4096
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: torque
    # A joint-limit term that starts earlier and weighs more (the default 0.8 / 0.25 let
    # 6.6 % of the validation episodes end at a joint limit after 30M steps; this 2 %).
    jl_buffer: 0.6
    w_jl: 0.5

UVMS6DOF-v0:
  n_envs: 128
  n_timesteps: !!float 3e7
  policy: 'MlpPolicy'
  normalize: true
  n_steps: 128
  batch_size: 4096
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0)"
  env_kwargs:
    action_mode: torque
    # A joint-limit term that starts earlier and weighs more (the default 0.8 / 0.25 let
    # 6.6 % of the validation episodes end at a joint limit after 30M steps; this 2 %).
    jl_buffer: 0.6
    w_jl: 0.5
