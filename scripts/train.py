"""Train a stable-baselines3 agent on a cannula_env environment.

Default: SAC + HER on ``cannula_env/CannulaReachGoal-v0``; PPO (and TD3) supported. Hyper-
parameters come from ``configs/<algo>.yml`` (one entry per env id, loaded with
``yaml.safe_load``); ``--env-kwargs`` and ``--hyperparams`` override them (values parsed with
``ast.literal_eval``, never ``eval``).

Every run gets a folder (``--log-folder``/<algo>_<env>_s<seed>_<time>) holding
``config.yml`` (resolved hyperparameters), ``args.yml``, ``command.txt``, ``versions.yml``,
``progress.csv`` and the TensorBoard event file, ``monitor/`` episode logs, ``checkpoints/``
(model, replay buffer, VecNormalize statistics every ``--checkpoint-freq`` steps),
``evaluations.npz`` (``--eval-freq``), the final ``model.zip`` and ``vecnormalize.pkl``.
``--resume RUN_DIR`` continues the latest checkpoint of a run in the same folder.

Examples::

    python scripts/train.py                                   # SAC + HER, solver dynamics
    python scripts/train.py --algo ppo --env cannula_env/CannulaReach-v0
    python scripts/train.py -n 2000 --hyperparams learning_starts=200  # smoke run
    python scripts/train.py --resume runs/sac_CannulaReachGoal-v0_s0_20261214-031500
    tensorboard --logdir runs
"""

from __future__ import annotations

import os
from pathlib import Path

# numba's OpenMP threading layer shares libgomp with torch: after the vector env's parallel
# step its worker threads slowed every SAC update ~8x (50 -> 420 ms CPU, benchmarks/learner.md);
# numba's own workqueue layer does not interfere
os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")

from workbench.training import build_parser as _parser  # noqa: E402
from workbench.training import train  # noqa: E402


def build_parser():
    return _parser(__doc__.split("\n\n")[0])


def main(argv: list[str] | None = None) -> Path:
    return train(build_parser().parse_args(argv))


if __name__ == "__main__":
    main()
