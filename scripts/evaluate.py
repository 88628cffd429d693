"""Evaluate a trained policy: success at 0.5 / 1 / 2 mm and tip errors over seeded goals.

Runs ``--episodes`` (default 100) episodes with goals from ``reset(seed=SEED + k)``,
deterministic actions, and records the true tip error (``info["tip_error"]``, without sensor
noise) at the end of each episode (the time limit, or termination on success). The environment
is the run's (``config.yml``) without its tolerance curriculum; ``--env-kwargs`` overrides it,
e.g. ``"{'dynamics': 'mujoco'}"`` to evaluate a policy trained on solver dynamics on the MuJoCo
rod model (sim-to-sim). Writes ``eval_<tag>.json`` and ``eval_<tag>.md`` (the table) into the run
folder and optionally a rollout video (``--video``; MP4 with imageio-ffmpeg, else GIF) rendered
headless with ``rgb_array``.

Examples::

    python scripts/evaluate.py runs/sac_CannulaReachGoal-v0_s0_...            # solver dynamics
    python scripts/evaluate.py RUN --env-kwargs "{'dynamics': 'mujoco'}" --video rollout.gif
    python scripts/evaluate.py --pretrained cannula_env/CannulaReachGoal-v0   # shipped policy
    python scripts/evaluate.py --baseline cannula_env/CannulaPathFollow-v0    # Jacobian control
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from workbench.evaluation import evaluate, evaluate_baseline, evaluate_pretrained, rollouts, table

__all__ = ["evaluate", "evaluate_pretrained", "evaluate_baseline", "rollouts", "main"]


def main(argv: list[str] | None = None) -> dict:
    from workbench.training import parse_literal

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", nargs="?", help="run folder written by scripts/train.py")
    ap.add_argument("--pretrained", metavar="ENV_ID",
                    help="evaluate the policy shipped for ENV_ID instead of a run folder "
                    "(cannula_env.pretrained)")
    ap.add_argument("--baseline", metavar="ENV_ID",
                    help="evaluate the model-based baseline on ENV_ID's training environment "
                    "(cannula_env.baselines.JacobianTracker: the solver's tip Jacobian, "
                    "least squares, every --refresh steps)")
    ap.add_argument("--refresh", type=int, default=1,
                    help="with --baseline: env steps between Jacobian updates (>= 1)")
    ap.add_argument("--greedy", action="store_true",
                    help="with --baseline: head straight for the target (no obstacle or snap "
                    "avoidance; by default the baseline keeps clear of obstacles, and of folds "
                    "where the env observes the stability)")
    ap.add_argument("--safety-filter", action="store_true",
                    help="with a run folder or --pretrained: the policy acts through the env's "
                    "safety filter (env option safety_filter: each action kept within the "
                    "model's obstacle clearances and off folds, checked on the model)")
    ap.add_argument("--out", help="with --pretrained or --baseline: folder for the result files")
    ap.add_argument("--model", help="model zip (default RUN/model.zip)")
    ap.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=1_000_000, help="first goal seed")
    ap.add_argument("--env-kwargs", help="dict literal overriding the run's env_kwargs")
    ap.add_argument("--max-episode-steps", type=int,
                    help="time limit per episode (default: the run's)")
    ap.add_argument("--video", help="rollout video path (.mp4 or .gif)")
    ap.add_argument("--video-episodes", type=int, default=1,
                    help="episodes recorded in the video")
    ap.add_argument("--tag", help="suffix of the result files (default: the dynamics)")
    args = ap.parse_args(argv)
    extra = parse_literal(args.env_kwargs) if args.env_kwargs else {}
    video = Path(args.video) if args.video else None
    if sum(x is not None for x in (args.run, args.pretrained, args.baseline)) != 1:
        ap.error("give one of a run folder, --pretrained ENV_ID or --baseline ENV_ID")
    if args.baseline:
        try:
            if args.model or args.tag:
                ap.error("--model and --tag are for run folders")
            if args.safety_filter:
                ap.error("--safety-filter is for policies (the baseline keeps its margins "
                         "itself)")
            res = evaluate_baseline(args.baseline, args.episodes, args.seed, extra, args.refresh,
                                    args.max_episode_steps, Path(args.out) if args.out else None,
                                    video, avoid=not args.greedy)
        except ValueError as exc:
            raise SystemExit(str(exc)) from exc
    elif args.pretrained:
        try:
            res = evaluate_pretrained(args.pretrained, args.episodes, args.seed, extra, video,
                                      args.video_episodes, args.max_episode_steps,
                                      Path(args.out) if args.out else None,
                                      safety_filter=args.safety_filter)
        except ValueError as exc:
            raise SystemExit(str(exc)) from exc
    else:
        res = evaluate(Path(args.run), args.episodes, args.seed, extra, video,
                       args.video_episodes, args.max_episode_steps,
                       Path(args.model) if args.model else None, args.tag,
                       safety_filter=args.safety_filter)
    print(table(res))
    print(json.dumps({k: v for k, v in res.items() if k not in ("env_kwargs",)}, indent=2))
    return res


if __name__ == "__main__":
    main()
