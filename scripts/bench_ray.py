"""Measure the Ray sweeps and datasets: 1 against 2 workers, and one RL-suite trial's cost.

Three measurements, each on a fresh local Ray (``--workers`` CPUs), with the machine and its
load (``workbench.machine``) before and after:

1. dataset: ``--dataset-samples`` rows of ``--robot`` in shards of ``--shard-size``
   (``scripts/dataset.py``'s ``build_dataset``), wall time and rows/s per worker count;
2. sweep: the sweep file ``--sweep`` (default the smoke sweep: 4 short trainings), wall time
   per worker count and each trial's CPU seconds;
3. cost: one trial of ``--cost-sweep``'s first configuration (the configs/sac.yml
   training) for ``--cost-steps`` steps on one CPU; the CPU seconds per env step between the
   first report after ``learning_starts`` and the last give the projection of a full grid.

Writes ``OUT.json`` (default ``benchmarks/ray``; ``benchmarks/ray.md`` discusses it).
Progress is printed by the sweeps and the dataset's bar.

Example::

    nice python scripts/bench_ray.py --workers 1 2 --cost-steps 8000
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")  # as scripts/train.py

from workbench.dataset import DatasetSpec, build_dataset  # noqa: E402
from workbench.distributed import (  # noqa: E402
    aggregate,
    load_sweep,
    ray_init,
    results_table,
    run_sweep,
)
from workbench.machine import load, machine, other_busy_processes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                    help="Ray CPU counts to compare (0 in the dataset: no Ray, the shards in "
                    "this process with numba's threads)")
    ap.add_argument("--robot", default="three_tube", help="dataset robot (solver preset)")
    ap.add_argument("--dataset-samples", type=int, default=2000, help="dataset rows")
    ap.add_argument("--shard-size", type=int, default=250, help="dataset rows per shard")
    ap.add_argument("--sweep", default=str(ROOT / "configs" / "sweeps" / "smoke.yml"),
                    help="sweep file timed per worker count")
    ap.add_argument("--cost-sweep", default=str(ROOT / "configs" / "sweeps" / "reach_seeds.yml"),
                    help="sweep whose first configuration's per-step cost is measured")
    ap.add_argument("--cost-steps", type=int, default=8000,
                    help="steps of the cost trial (0 skips it); reports every quarter")
    ap.add_argument("--skip", nargs="*", default=[], choices=("dataset", "sweep", "cost"),
                    help="measurements to skip")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "ray"),
                    help="output stem (OUT.json)")
    return ap


def _fresh_ray(cpus: int) -> None:
    import ray

    if ray.is_initialized():
        ray.shutdown()
    ray_init(num_cpus=cpus)


def bench_dataset(args, tmp: Path) -> list[dict]:
    spec = DatasetSpec(robot=args.robot, samples=args.dataset_samples,
                       shard_size=args.shard_size, seed=0)
    # the kernels compiled (or loaded from the cache) once, before any timing
    build_dataset(DatasetSpec(robot=args.robot, samples=1, shard_size=1), tmp / "warm",
                  workers=0, progress=False)
    rows = []
    for w in args.workers:
        if w > 0:
            _fresh_ray(w)
        before = load()
        res = build_dataset(spec, tmp / f"dataset_w{w}", workers=0 if w == 0 else None,
                            progress=True)
        rows.append({"workers": w, "rows": spec.samples, "shards": spec.n_shards,
                     "seconds": res["seconds"], "rows_per_s": spec.samples / res["seconds"],
                     "load_before": before, "load_after": load()})
        print(f"dataset, {w} worker(s): {res['seconds']:.1f} s", flush=True)
    return rows


def bench_sweep(args, tmp: Path) -> list[dict]:
    spec = load_sweep(args.sweep)
    rows = []
    for w in (w for w in args.workers if w > 0):
        _fresh_ray(w)
        before = load()
        t0 = time.perf_counter()
        trials = run_sweep(spec, storage=tmp / f"sweep_w{w}")
        wall = time.perf_counter() - t0
        groups = aggregate(trials, spec.table_metrics)
        rows.append({"workers": w, "trials": len(trials), "seconds": wall,
                     "table": results_table(groups, spec.table_metrics),
                     "failed": sum(t["error"] is not None for t in trials),
                     "trial_cpu_s": [t["metrics"].get("cpu_s") for t in trials],
                     "trial_wall_s": [t["metrics"].get("wall_s") for t in trials],
                     "load_before": before, "load_after": load()})
        print(f"sweep {spec.name}, {w} worker(s): {wall:.1f} s", flush=True)
    return rows


def bench_cost(args, tmp: Path) -> dict:
    """CPU seconds per env step of one full-size trial (after learning_starts)."""
    import dataclasses

    from workbench.distributed import REPORTED, sample_points, trial_args

    spec = load_sweep(args.cost_sweep)
    point = sample_points(spec)[0]
    n, every = int(args.cost_steps), max(1, int(args.cost_steps) // 4)
    extra = ("-n", str(n), "--checkpoint-freq", str(every), "--eval-freq", str(every),
             "--eval-episodes", "5")
    spec1 = dataclasses.replace(spec, name="cost", seeds=(0,), train_args=spec.train_args + extra,
                                grid={k: (v,) for k, v in point.items()}, search={},
                                num_samples=1, scheduler={"type": "none"})
    from workbench.training import resolve_config

    # the full trial's configuration: the sweep's own options, without the short run's
    cfg = resolve_config(trial_args(spec.train_args, point, 0))
    _fresh_ray(1)
    before = load()
    history: list[dict] = []
    import ray.tune  # noqa: F401  (the progress file below is Tune's)

    t0 = time.perf_counter()
    trials = run_sweep(spec1, storage=tmp / "cost")
    wall = time.perf_counter() - t0
    # the per-report history of the one trial: Tune's progress.csv in its trial folder
    import csv

    prog = sorted((tmp / "cost" / "cost").glob("*/progress.csv"))
    if prog:
        with open(prog[0]) as f:
            history = [{k: float(v) for k, v in r.items() if k in REPORTED + ("cpu_s", "wall_s")
                        and v not in ("", None)} for r in csv.DictReader(f)]
    starts = int(cfg.get("learning_starts", 0))
    after = [h for h in history if h.get("timesteps", 0) >= starts + every - 1]
    per_step = None
    if len(after) >= 2:
        a, b = after[0], after[-1]
        per_step = (b["cpu_s"] - a["cpu_s"]) / (b["timesteps"] - a["timesteps"])
    cfg_path = Path(args.cost_sweep).resolve()
    shown = cfg_path.relative_to(ROOT) if cfg_path.is_relative_to(ROOT) else cfg_path
    return {"config": str(shown), "point": point, "steps": n,
            "n_timesteps_full": int(cfg["n_timesteps"]), "learning_starts": starts,
            "wall_s": wall, "history": history, "cpu_s_per_step": per_step,
            "error": trials[0]["error"] if trials else "no trial",
            "load_before": before, "load_after": load()}


def projection(cost: dict, cpus: int = 64) -> list[dict]:
    """Wall time of RL-suite grids on ``cpus`` CPUs, one trial per CPU, from the measured CPU
    seconds per step (a dedicated core: wall ~ CPU)."""
    per_step = cost.get("cpu_s_per_step")
    if not per_step:
        return []
    steps = cost["n_timesteps_full"]
    trial_h = per_step * steps / 3600
    out = []
    for label, trials in (("6 tasks x 2 robots x 3 seeds", 36),
                          ("6 tasks x 2 robots x 2 dynamics x 3 seeds", 72),
                          ("6 tasks x 2 robots x 2 dynamics x 2 algorithms x 3 seeds", 144)):
        waves = math.ceil(trials / cpus)
        out.append({"grid": label, "trials": trials, "cpus": cpus, "waves": waves,
                    "trial_h": trial_h, "wall_h": waves * trial_h,
                    "cpu_h": trials * trial_h})
    return out


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    res: dict = {"machine": machine(), "load_start": load(), "busy": other_busy_processes(),
                 "command": "python scripts/bench_ray.py " + " ".join(argv or []),
                 "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    with tempfile.TemporaryDirectory(prefix="bench_ray_") as d:
        tmp = Path(d)
        if "dataset" not in args.skip:
            res["dataset"] = bench_dataset(args, tmp)
        if "sweep" not in args.skip:
            res["sweep"] = bench_sweep(args, tmp)
        if "cost" not in args.skip and args.cost_steps > 0:
            res["cost"] = bench_cost(args, tmp)
            res["projection"] = projection(res["cost"])
    import ray

    ray.shutdown()
    res["load_end"] = load()
    out = Path(args.out)
    out.with_suffix(".json").write_text(json.dumps(res, indent=2, default=str) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "cost"}, indent=2, default=str))
    return res


if __name__ == "__main__":
    main()
