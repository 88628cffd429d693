# PPO hyperparameters per environment (scripts/train.py --algo ppo). Loaded with yaml.safe_load.

cannula_env/CannulaReach-v0:
  n_timesteps: 3000000
  policy: MlpPolicy
  n_envs: 2
  vec_env: subproc
  normalize: {norm_obs: true, norm_reward: true}
  max_episode_steps: 100
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    terminate_on_success: true
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 750000, schedule: exponential}
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}}

cannula_env/CannulaReachGoal-v0:
  n_timesteps: 3000000
  policy: MultiInputPolicy
  n_envs: 2
  vec_env: subproc
  normalize: {norm_obs: true, norm_reward: true}
  max_episode_steps: 100
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    terminate_on_success: true
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 750000, schedule: exponential}
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}}

cannula_env/CannulaPathFollow-v0:
  # One traversal of a 20 mm circle per episode (126 steps, the env's own limit). Untuned.
  n_timesteps: 3000000
  policy: MlpPolicy
  n_envs: 2
  vec_env: subproc
  normalize: {norm_obs: true, norm_reward: true}
  max_episode_steps: null
  env_kwargs:
    dynamics: solver
    path: circle
    radius: 0.01
    speed: 0.005
    control_period: 0.1
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: {pi: [256, 256], vf: [256, 256]}}
