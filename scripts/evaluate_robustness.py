"""Evaluate policies in and out of distribution: sensor noise, actuation noise, unseen robots,
unmodelled tip loads.

Each condition of ``--conditions`` (default ``configs/robustness.yml``) is a set of env_kwargs
put on top of the policy's training environment; every policy runs the same seeded episodes
(``scripts/evaluate.py``'s protocol: goals from ``reset(seed=SEED + k)``, deterministic actions,
the true final tip error) under every condition and dynamics. The policies are training runs
(one per seed: the table's intervals then cover the spread between seeds, as in
``scripts/rl_results.py``) or a shipped policy (``--pretrained ENV_ID``: one seed, the interval
is over episodes only). Writes ``OUT/<condition>/<policy>/eval_<dynamics>.json`` per run,
``OUT/robustness.md`` / ``.json`` (the table), and with ``--readme FILE`` the table into FILE
between ``<!-- sweep:BLOCK -->`` markers.

Example::

    python scripts/evaluate_robustness.py --pretrained cannula_env/CannulaReachGoal-v0 \\
        --dynamics solver mujoco --episodes 100 --out runs/robustness \\
        --readme cannula_env/README.md --block robustness
    python scripts/evaluate_robustness.py runs/reach_s0 runs/reach_s1 runs/reach_s2
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from workbench.evaluation import (
    DEFAULT_CONDITIONS,
    evaluate_conditions,
    load_conditions,
    markdown,
    publish_table,
    slug,
)

__all__ = ["main", "slug"]


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", help="training run folders (one per seed)")
    ap.add_argument("--pretrained", metavar="ENV_ID",
                    help="evaluate the shipped policy of ENV_ID instead of run folders")
    ap.add_argument("--conditions", type=Path, default=DEFAULT_CONDITIONS,
                    help="YAML file of named conditions (default configs/robustness.yml)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these conditions")
    ap.add_argument("--dynamics", nargs="+", choices=("solver", "mujoco"), default=["solver"])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per condition")
    ap.add_argument("--seed", type=int, default=1_000_000, help="first goal seed")
    ap.add_argument("--max-episode-steps", type=int, help="time limit (default: the policy's)")
    ap.add_argument("--out", type=Path, default=Path("runs") / "robustness",
                    help="output folder (default runs/robustness)")
    ap.add_argument("--readme", help="markdown file to write the table into")
    ap.add_argument("--block", default="robustness", help="marker name of the table's block")
    args = ap.parse_args(argv)
    if bool(args.runs) == bool(args.pretrained):
        ap.error("give either run folders or --pretrained ENV_ID")
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    conditions = load_conditions(args.conditions, args.only)
    policies = [args.pretrained] if args.pretrained else list(args.runs)
    n = len(conditions) * len(args.dynamics) * len(policies)
    print(f"{len(conditions)} conditions x {len(args.dynamics)} dynamics x {len(policies)} "
          f"policies = {n} evaluations of {args.episodes} episodes; results in {args.out}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = evaluate_conditions(policies, conditions, list(args.dynamics),
                               pretrained=bool(args.pretrained), episodes=args.episodes,
                               seed=args.seed, out=args.out,
                               max_episode_steps=args.max_episode_steps)
    text = markdown(rows)
    (args.out / "robustness.md").write_text(text)
    (args.out / "robustness.json").write_text(json.dumps(rows, indent=2))
    publish_table(text, args.readme, args.block)
    return text


if __name__ == "__main__":
    main()
