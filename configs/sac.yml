# SAC hyperparameters per environment (scripts/train.py --algo sac). Loaded with yaml.safe_load.
# env_kwargs are the environment's keyword arguments (cannula_env.EnvConfig); the
# tolerance_curriculum "steps" count each env instance's own steps.

cannula_env/CannulaReachGoal-v0: &reach_goal
  # Fast learner (benchmarks/learner.md): 64 native vector envs (one compiled solver step for
  # all), one SAC update per 8 env steps (train_freq 1 vector step, gradient_steps 8), HER,
  # sbx's JAX SAC (the "jax" extra; without it the same SAC runs on torch, ~2.7x slower).
  # 500k steps take ~10 min alone on the 2-core machine (18-23 min beside a second training).
  # Dense reward (-100 d per step, +1 within the tolerance) with HER learnt 1 mm reaching; the
  # sparse reward (-1 / 0) with the same curriculum had 0 % at 1 mm after 50k steps (dense: 18 %).
  # The curriculum's steps count each env's own steps: 2,000 per env = 128k in all.
  # observe_goal_delta: the policy sees desired - achieved goal (recomputed after HER
  # relabelling). Without it the final tip rests 0.2-0.7 mm off the goal (the policy's fixed
  # point, not jitter) and 0.5 mm succeeds in ~60 %; with it 87 / 90 / 91 % and 98 / 100 / 98 %
  # at 1 mm over 3 seeds on MuJoCo (cannula_env/README.md, "Fast learner").
  n_timesteps: 500000
  policy: MultiInputPolicy
  n_envs: 64
  vec_env: native
  backend: sbx
  normalize: {norm_obs: true, norm_reward: false}
  max_episode_steps: 100
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    observe_goal_delta: true
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 2000, schedule: exponential}
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: {n_sampled_goal: 4, goal_selection_strategy: future}
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 8
  policy_kwargs: {net_arch: [256, 256]}

cannula_env/CannulaReach-v0:
  n_timesteps: 1000000
  policy: MlpPolicy
  n_envs: 1
  normalize: {norm_obs: true, norm_reward: false}
  max_episode_steps: 100
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 400000, schedule: exponential}
  learning_rate: 0.0003
  buffer_size: 500000
  batch_size: 256
  gamma: 0.98
  tau: 0.01
  learning_starts: 1000
  policy_kwargs: {net_arch: [256, 256, 256]}

cannula_env/CannulaPathFollow-v0:
  # Track a 20 mm circle (default path) at 5 mm/s, 0.5 mm per step; the episode is one
  # traversal (126 steps; the env's own time limit: max_episode_steps null). The fast learner's
  # settings (64 envs, one update per 8 env steps, sbx) on single envs in one process (no native
  # vector env for the task ids). Circles within reach only: 8 points of each, traced from the
  # start by least-squares steps within the limits (about 30 % of the unchecked circles leave
  # the reach in part; a reset draws a new start instead, ~60 ms). Dense tracking reward
  # (-100 e) plus 1 for every step within 0.5 mm (the tolerance's curriculum from 2 mm over the
  # first 2,000 steps of each env).
  n_timesteps: 500000
  policy: MlpPolicy
  n_envs: 64
  vec_env: dummy
  backend: sbx
  normalize: {norm_obs: true, norm_reward: false}
  max_episode_steps: null
  env_kwargs:
    dynamics: solver
    path: circle
    radius: 0.01
    speed: 0.005
    control_period: 0.1
    reachability_points: 8
    reward_ctrl_weight: 0.01
    reward_success_bonus: 1.0
    goal_tolerance: 0.0005
    tolerance_curriculum: {start: 0.002, end: 0.0005, steps: 2000, schedule: exponential}
  learning_rate: 0.001
  buffer_size: 1000000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_starts: 10000
  train_freq: 1
  gradient_steps: 8
  policy_kwargs: {net_arch: [256, 256]}

cannula_env/CannulaReachPose-v0:
  # Pose goals (1 mm, 5 degrees) with HER and the fast learner's settings of
  # CannulaReachGoal-v0 on single envs in one process (no native vector env for this id).
  # Dense reward: -100 d - theta, +1 on success.
  <<: *reach_goal
  vec_env: dummy
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 2000, schedule: exponential}

cannula_env/CannulaReachConstrained-v0:
  # Reach with spheres beside the straight approach (default scene) and HER, the fast
  # learner's settings of CannulaReachGoal-v0 on single envs in one process (no native vector
  # env for this id); success needs a clean episode, info["cost"] is 1 per step in collision.
  # The goal error and the model's step observed and a collision penalty of 5 per step:
  # success 55 % with 35 % of the episodes colliding (solver dynamics, seed 0), against 18 %
  # / 45 % without them and the greedy Jacobian baseline's 47 % / 46 % (cannula_env/README.md).
  # observe_clearance: the model's whole-body clearances and their gradients observed, and the
  # observed model step kept clear of the obstacles to first order (followed as it is: 80 %
  # success, no collision on 40 seeded scenes). Seed 0 of this entry: 85 % / 83 % success with
  # 14-15 % of the episodes colliding (solver / MuJoCo); evaluated through the env's safety
  # filter (evaluate.py --safety-filter) 92 % / 93 % with no collision (cannula_env/README.md).
  <<: *reach_goal
  vec_env: dummy
  env_kwargs:
    dynamics: solver
    obstacles: spheres
    reward_type: dense
    reward_success_bonus: 1.0
    collision_penalty: 5.0
    observe_goal_delta: true
    observe_model_step: true
    observe_clearance: true
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 2000, schedule: exponential}

cannula_env/CannulaReachSnap-v0:
  # The snapping benchmark (Table 1 pair, branch observed): the CannulaReachGoal-v0 settings
  # with a penalty of 1 per snap (the reward's unit is the success bonus); info["cost"] counts
  # the snaps. The model's step in the observation (observe_model_step: single envs, no native
  # vector env) took 1 mm success from 39-42 % to 95 % (solver) / 94 % (MuJoCo), seed 0; snaps
  # stay in ~20 % of the episodes (cannula_env/README.md, "The snapping benchmark").
  # observe_stability: the model's stability determinant and its gradient observed, and the
  # observed model step kept off the fold to first order (the Jacobian baseline with it: no
  # snap in 120 seeded episodes, against 12 without); alone it did not stop the policy from
  # snapping (20 % of episodes). safety_filter: trained through the env's safety filter, the
  # policy learns to go round the fold: 97-98 % within 1 mm with no snap (seeds 0 and 1, both
  # dynamics), and 1-2 snaps in 100 episodes with the filter off (cannula_env/README.md).
  <<: *reach_goal
  vec_env: dummy
  env_kwargs:
    dynamics: solver
    reward_type: dense
    reward_success_bonus: 1.0
    snap_penalty: 1.0
    observe_goal_delta: true
    observe_model_step: true
    observe_stability: true
    safety_filter: true
    tolerance_curriculum: {start: 0.02, end: 0.001, steps: 2000, schedule: exponential}
