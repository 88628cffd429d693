n_timesteps: 260000
policy: MultiInputPolicy
n_envs: 1
normalize:
  norm_obs: true
  norm_reward: false
max_episode_steps: 100
env_kwargs:
  dynamics: solver
  reward_type: dense
  tolerance_curriculum:
    start: 0.02
    end: 0.001
    steps: 150000
    schedule: exponential
  reward_success_bonus: 1.0
replay_buffer_class: HerReplayBuffer
replay_buffer_kwargs:
  n_sampled_goal: 4
  goal_selection_strategy: future
learning_rate: 0.001
buffer_size: 1000000
batch_size: 256
gamma: 0.95
tau: 0.05
learning_starts: 1000
train_freq: 1
gradient_steps: 1
policy_kwargs:
  net_arch:
  - 256
  - 256
vec_env: dummy
config_file: /work/main/configs/sac.yml
env_id: cannula_env/CannulaReachGoal-v0
algo: sac
