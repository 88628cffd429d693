# The RL-suite grid on Ray Tune: each robot x 3 training seeds, the configs/sac.yml entry of
# CannulaReachGoal-v0 (SAC + HER, 16 native vector envs, 400k steps). One trial per CPU.
#   python scripts/sweep.py configs/sweeps/reach_seeds.yml --dry-run
name: reach_seeds
train_args: ["--env", "cannula_env/CannulaReachGoal-v0", "--algo", "sac", "--threads", "1",
             "--checkpoint-freq", "25000", "--eval-freq", "25000", "--eval-episodes", "50",
             "--verbose", "0"]
seeds: [0, 1, 2]
grid:
  env_kwargs.robot: [three_tube, table2]
resources: {cpu: 1, gpu: 0}
max_failures: 3
table_metrics: [eval_success, rollout_success_1mm, rollout_tip_error_mm]
