"""Tables of RL results over training seeds, with intervals (rl-baselines3-zoo / rliable style).

Each ``--group LABEL FILE [FILE ...]`` is one result: the ``eval_*.json`` files that
``scripts/evaluate.py`` wrote for the training seeds of one configuration (one file per seed,
each with its per-episode final tip errors). Per group and tolerance the table gives the success
rate averaged over seeds with two 95 % intervals: the two-stage bootstrap (seeds, then episodes
within each seed: the spread between seeds and the finite number of episodes) and the Wilson
interval of all episodes pooled (which does not collapse onto 100 % as a bootstrap does when
nearly every episode succeeds); then the IQM over seeds of the per-seed success and the mean
final error. ``--measure is_success`` tables the env's own success (pose goals: position and
direction) and ``--measure tracking_error`` the mean tracking error per path traversal [mm]
(mean over seeds, two-stage bootstrap, IQM over seeds, median traversal) instead.
``--readme FILE --block NAME`` writes the table between
``<!-- sweep:NAME -->`` markers (e.g. into ``cannula_env/README.md``).

Example::

    python scripts/rl_results.py \\
        --group "reach, solver-trained, MuJoCo eval" runs/reach_s*/eval_mujoco.json \\
        --readme cannula_env/README.md --block reach
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from workbench.evaluation import (
    MEASURES,
    load_group,
    markdown,
    publish_table,
    task_markdown,
    task_row,
)

__all__ = ["task_row", "load_group", "markdown", "main"]


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--group", nargs="+", action="append", metavar=("LABEL", "FILE"),
                    required=True, help="a label and the eval_*.json files of its seeds")
    ap.add_argument("--readme", help="markdown file to write the table into")
    ap.add_argument("--block", default="rl-results",
                    help="marker name of the table's block in --readme")
    ap.add_argument("--json", help="also write the statistics to this JSON file")
    ap.add_argument("--measure", choices=MEASURES, default="final_error",
                    help="final_error: success at 0.5 / 1 / 2 mm from the final tip errors "
                    "(reach); is_success: the env's own success at the end (pose goals); "
                    "tracking_error: the mean tracking error per traversal [mm] (path)")
    args = ap.parse_args(argv)
    rows = []
    for g in args.group:
        if len(g) < 2:
            ap.error(f"--group {g[0]!r}: give a label and at least one eval_*.json file")
        rows.append(task_row(g[0], load_group(g[1:]), args.measure))
    text = markdown(rows) if args.measure == "final_error" else task_markdown(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    publish_table(text, args.readme, args.block)
    return text


if __name__ == "__main__":
    main()
