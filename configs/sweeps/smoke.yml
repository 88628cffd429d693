# A few-minute check of a Ray installation or cluster: 2 learning rates x 2 seeds, 3000 steps
# of SAC + HER on 2 native envs with small networks (the measurements of benchmarks/ray.md).
#   python scripts/sweep.py configs/sweeps/smoke.yml --num-cpus 2
name: smoke
train_args: ["--env", "cannula_env/CannulaReachGoal-v0", "--algo", "sac", "-n", "3000",
             "--n-envs", "2", "--checkpoint-freq", "1000", "--eval-freq", "1000",
             "--eval-episodes", "2", "--verbose", "0", "--threads", "1",
             "--hyperparams", "max_episode_steps=25", "learning_starts=200", "batch_size=64",
             "buffer_size=5000", "policy_kwargs={'net_arch': [64, 64]}"]
seeds: [0, 1]
grid:
  hyperparams.learning_rate: [0.001, 0.0003]
resources: {cpu: 1, gpu: 0}
max_failures: 2
table_metrics: [eval_success, rollout_tip_error_mm]
