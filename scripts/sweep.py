"""Run a sweep of trainings (a grid, a search space, seeds) as Ray Tune trials.

Each trial is one ``scripts/train.py`` training (``workbench.training.train``) in a standard
run folder (``<storage>/<name>/runs/<algo>_<env>_s<seed>_<trial id>``). The sweep file
(``configs/sweeps/*.yml``; fields in ``workbench/distributed.py``) gives the shared training
options, the grid, the search space (drawn before the run) and the seeds, the resources per
trial, the scheduler (ASHA) and the restarts of a trial whose worker dies (from its last
checkpoint). Local Ray by default; ``--address`` uses an existing cluster. At the end the final
metrics of every trial, whichever node ran it, are aggregated over the seeds into
``<storage>/<name>/sweep_results.md`` (mean with its 95 % bootstrap interval, and the IQM) and
``sweep_results.json``; ``--readme FILE`` also writes the table into FILE between
``<!-- sweep:NAME -->`` and ``<!-- /sweep:NAME -->``.

Examples::

    python scripts/sweep.py configs/sweeps/reach_seeds.yml --dry-run      # list the trials
    python scripts/sweep.py configs/sweeps/reach_seeds.yml                # local Ray
    python scripts/sweep.py configs/sweeps/reach_asha.yml --address auto  # running cluster
    python scripts/sweep.py configs/sweeps/reach_seeds.yml --resume       # continue it
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")  # as scripts/train.py

from workbench.distributed import (  # noqa: E402
    aggregate,
    load_sweep,
    point_label,
    results_table,
    run_sweep,
    sample_points,
    trial_args,
    update_markdown_block,
)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", help="sweep file (YAML, e.g. configs/sweeps/reach_seeds.yml)")
    ap.add_argument("--address", help="Ray cluster address (from `ray start --head`, or 'auto' "
                    "for the cluster this node belongs to); default: a new local Ray")
    ap.add_argument("--num-cpus", type=int,
                    help="CPUs of the local Ray (default: all of this machine's)")
    ap.add_argument("--storage", default="sweeps",
                    help="Ray Tune storage path or URI (results, checkpoints); on a multi-node "
                    "cluster a folder all nodes share or s3://...")
    ap.add_argument("--runs", help="parent folder of the trials' run folders (default "
                    "STORAGE/NAME/runs)")
    ap.add_argument("--max-concurrent", type=int,
                    help="trials running at once (default: as many as the resources allow)")
    ap.add_argument("--resume", action="store_true",
                    help="continue an interrupted sweep of this name from its checkpoints")
    ap.add_argument("--readme", help="markdown file whose <!-- sweep:NAME --> block gets the "
                    "table (appended if it has none)")
    ap.add_argument("--verbose", type=int, default=0,
                    help="SB3 verbosity inside the trials (0: only the sweep's progress lines)")
    ap.add_argument("--dry-run", action="store_true",
                    help="print the trials and their training options, run nothing")
    return ap


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    try:
        spec = load_sweep(args.config)
    except ValueError as exc:
        raise SystemExit(f"{args.config}: {exc}") from None
    if args.dry_run:
        points = sample_points(spec)
        for p in points:
            for seed in spec.seeds:
                a = trial_args(spec.train_args, p, seed)
                print(f"{point_label(p)} | seed {seed} | {a.algo} {a.env} "
                      f"n={a.total_timesteps} hyperparams={a.hyperparams} "
                      f"env_kwargs={a.env_kwargs}")
        print(f"{spec.n_trials} trials ({spec.n_configurations} configurations x "
              f"{len(spec.seeds)} seeds), {spec.resources} each")
        return {"trials": spec.n_trials}
    rows = run_sweep(spec, storage=args.storage, address=args.address, num_cpus=args.num_cpus,
                     resume=args.resume, verbose=args.verbose,
                     max_concurrent=args.max_concurrent, runs=args.runs)
    groups = aggregate(rows, spec.table_metrics)
    table = results_table(groups, spec.table_metrics)
    hosts = sorted({str(r["host"]) for r in rows if r["host"]})
    note = (f"\n{len(rows)} trials of sweep `{spec.name}` ({args.config}) on "
            f"{len(hosts)} node(s); final reported values, intervals over the seeds "
            "(percentile bootstrap of the mean, 95 %), IQM = interquartile mean.\n")
    out = Path(args.storage) / spec.name if "://" not in args.storage else Path(spec.name)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep_results.md").write_text(table + note)
    (out / "sweep_results.json").write_text(json.dumps(
        {"sweep": spec.name, "config": str(args.config), "trials": rows,
         "groups": [{k: (v.__dict__ if hasattr(v, "__dict__") else v) for k, v in g.items()}
                    for g in groups]}, indent=2, default=str))
    if args.readme:
        update_markdown_block(args.readme, spec.name, table + note)
    print(table + note)
    print(f"results: {out / 'sweep_results.md'}")
    return {"rows": rows, "groups": groups, "table": table, "out": out}


if __name__ == "__main__":
    main()
