"""Solver sweeps in Parquet shards, as Ray tasks: a workspace dataset of one robot.

Uniform random valid actuations (seeded per shard), each shard one ``solver.solve_batch`` call:
actuations, tip pose, stability, status and residual, the shooting unknowns, the elastic
energy, and optionally the backbone at k points (columns and their units:
``workbench/dataset.py``). Shards are written as ``OUT/shard-NNNNN.parquet``; complete shards
are skipped, so an interrupted run continues where it stopped, and the same seed gives
identical files. ``OUT/dataset.json`` is the specification and the columns,
``OUT/workspace.png`` the workspace map (tip cloud coloured by stability). Read the data with
``pyarrow.parquet.read_table("OUT/shards")``, ``pandas.read_parquet("OUT/shards")`` or
``ray.data.read_parquet("OUT/shards")``.

Examples::

    python scripts/dataset.py --robot three_tube --samples 20000 --out data/three_tube
    python scripts/dataset.py --robot table2 --samples 100000 --backbone-points 16 \\
        --out data/table2 --address auto          # on a running Ray cluster
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")  # as scripts/train.py

import numpy as np  # noqa: E402

from workbench.dataset import DatasetSpec, build_dataset, workspace_figure  # noqa: E402
from workbench.machine import load, machine  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="three_tube", help="solver preset (solver.presets)")
    ap.add_argument("--samples", type=int, default=10_000, help="rows in all")
    ap.add_argument("--shard-size", type=int, default=1_000,
                    help="rows per shard (one solve_batch call, one Ray task)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the actuations")
    ap.add_argument("--backbone-points", type=int, default=0,
                    help="backbone points per row (0: no backbone column; else >= 2)")
    ap.add_argument("--model", default="torsion", choices=("torsion", "transmission", "bending"),
                    help="solver model")
    ap.add_argument("--rotation-range", type=float, default=float(np.pi),
                    help="rotations uniform in [-R, R] [rad]")
    ap.add_argument("--min-extension", type=float, default=1e-3,
                    help="every tip at least this far beyond the exit [m]")
    ap.add_argument("--out", required=True,
                    help="output folder (shards/, dataset.json, workspace.png, last_run.json)")
    ap.add_argument("--workers", type=int,
                    help="CPUs of the local Ray (one shard per CPU at a time; default all); "
                    "0: no Ray, the shards one after another in this process")
    ap.add_argument("--address", help="Ray cluster address (from `ray start --head`, or 'auto'); "
                    "every node must see --out")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace a dataset of another specification in --out")
    ap.add_argument("--no-figure", action="store_true", help="skip the workspace map")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    try:
        spec = DatasetSpec(robot=args.robot, samples=args.samples, shard_size=args.shard_size,
                           seed=args.seed, backbone_points=args.backbone_points,
                           model=args.model, rotation_range=args.rotation_range,
                           min_extension=args.min_extension)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    before = load()
    res = build_dataset(spec, args.out, workers=args.workers, address=args.address,
                        overwrite=args.overwrite, progress=not args.no_progress)
    rows = sum(w["rows"] for w in res["written"])
    res.update(machine=machine(), load_before=before, load_after=load(),
               workers=args.workers, rows_written=rows,
               rows_per_s=rows / res["seconds"] if res["seconds"] > 0 else None)
    if not args.no_figure:
        res["figure"] = str(workspace_figure(args.out))
    (Path(args.out) / "last_run.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"{len(res['written'])} shards written ({rows} rows, {res['seconds']:.1f} s), "
          f"{len(res['skipped'])} complete shards skipped; {args.out}")
    if "figure" in res:
        print(f"workspace map: {res['figure']}")
    return res


if __name__ == "__main__":
    main()
