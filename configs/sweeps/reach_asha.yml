# Learning rate and batch size of SAC + HER on CannulaReachGoal-v0: 8 configurations drawn
# from the search space (search_seed), each with 2 seeds, scheduled by ASHA on the periodic
# evaluation's success rate (one report per 25k-step checkpoint; max_t 16 reports = 400k steps).
#   python scripts/sweep.py configs/sweeps/reach_asha.yml --address auto
name: reach_asha
train_args: ["--env", "cannula_env/CannulaReachGoal-v0", "--algo", "sac", "--threads", "1",
             "--checkpoint-freq", "25000", "--eval-freq", "25000", "--eval-episodes", "20",
             "--verbose", "0"]
seeds: [0, 1]
search:
  hyperparams.learning_rate: {loguniform: [1.0e-4, 3.0e-3]}
  hyperparams.batch_size: {choice: [128, 256, 512]}
num_samples: 8
search_seed: 0
scheduler: {type: asha, grace_period: 4, max_t: 16, reduction_factor: 2}
metric: eval_success
mode: max
resources: {cpu: 1, gpu: 0}
max_failures: 2
table_metrics: [eval_success, rollout_success_1mm]
