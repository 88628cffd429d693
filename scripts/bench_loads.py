"""Loaded-solver benchmark: warm-started single solves and batch throughput under load.

Robot: the ``three_tube`` preset. Loads: a tip force (``--force``, across the exit axis) and the
tubes' weight under gravity along -y (``--gravity``).

Measures, in one run and interleaved so that both see the same machine load:
  (i)  single ``solver.solve`` along a random walk of actuations (rotation steps ``--rot-step``,
       translation steps ``--shift-step``), each started from the previous state on the walk
       (``guess=``): unloaded and loaded, median / p90 wall time and their ratio;
  (ii) ``solver.solve_batch`` throughput [solves/s] for B random valid actuations with the loads
       and without, default strategy (no guess), and the loaded batch warm-started from the
       previous batch's distal angles; besides the wall-clock rate, the rate per CPU second of
       the process (both threads) times the cores, what an idle machine would give: on shared
       cores the wall rate falls with the other processes' load, the CPU rate much less.

  (iii) the split of a loaded batch row's cost (``--profile``, default on): the row of
       ``solver._loaded_kernels.solve_batch_const`` run serially in one compiled loop up to each
       of its stages (grid and loads, coupling gate, direct solve, stability), best of
       ``--profile-reps`` runs, differenced.
  (iv) with ``--baseline CHECKOUT``: the batch (loaded and unloaded) of another checkout's
       ``solver`` (e.g. the commit before a change) and of this one, alternating in one
       process, on 1 and all threads: the honest before/after ratio on a machine whose speed
       drifts between runs.

Writes loads.json and loads.md to ``--out`` (default: a fresh temporary folder) or, with
``--update``, to benchmarks/; prints the table.

    python scripts/bench_loads.py [--single 400] [--batch 10000] [--baseline DIR] [--update]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from solver import Loads, presets, solve, solve_batch, validate_actuation
from solver._jit import HAVE_NUMBA
from solver.tubes import ActuationError
from workbench.machine import load, machine, other_busy_processes
from workbench.scipy_reference import sample_translations

ROOT = Path(__file__).resolve().parents[1]

TARGET_RATIO = 2.0
TARGET_BATCH = 3000.0


def walk(robot, rng, steps: int, rot_step: float, shift_step: float):
    """A random walk of valid actuations (steps that leave the valid set are redrawn)."""
    a = rng.uniform(-np.pi, np.pi, robot.n)
    b = sample_translations(robot, rng, 1)[0]
    out = [(a, b)]
    while len(out) < steps:
        a2 = a + rng.normal(scale=rot_step, size=robot.n)
        b2 = b + rng.normal(scale=shift_step, size=robot.n)
        try:
            validate_actuation(robot, a2, b2)
        except ActuationError:
            continue
        a, b = a2, b2
        out.append((a, b))
    return out


def bench_single(robot, loads, path):
    """Interleaved warm-started solves along ``path``: (unloaded times, loaded times) [s]."""
    a, b = path[0]
    ru = solve(robot, a, b)
    rl = solve(robot, a, b, loads=loads)
    tu, tl = [], []
    fails = 0
    for a, b in path[1:]:
        t0 = time.perf_counter()
        nu = solve(robot, a, b, guess=ru)
        t1 = time.perf_counter()
        nl = solve(robot, a, b, guess=rl, loads=loads)
        t2 = time.perf_counter()
        tu.append(t1 - t0)
        tl.append(t2 - t1)
        if nu.success:
            ru = nu
        if nl.success:
            rl = nl
        else:
            fails += 1
    return np.array(tu), np.array(tl), fails


def _timed(fn):
    """(result, wall seconds, CPU seconds of the process: all its threads)."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = fn()
    return res, time.perf_counter() - t0, time.process_time() - c0


def bench_batch(robot, loads, A, B, repeats: int = 5):
    """(median wall s, median CPU s, success rate, fastest wall s) of each batch configuration
    over ``repeats`` runs in turn (so that all see the same drift of the machine's speed: on
    the shared cores the same call varies ~1.4x within a minute)."""
    solve_batch(robot, A[:8], B[:8], loads=loads)  # warm-up (numba compile / cache load)
    solve_batch(robot, A[:8], B[:8])
    rl = solve_batch(robot, A, B, loads=loads)
    runs = {"unloaded": lambda: solve_batch(robot, A, B),
            "loaded": lambda: solve_batch(robot, A, B, loads=loads),
            "loaded, warm": lambda: solve_batch(robot, A, B, loads=loads,
                                                guess=rl.distal_angles)}
    times: dict[str, list] = {k: [] for k in runs}
    for _ in range(repeats):
        for k, fn in runs.items():
            r, t, c = _timed(fn)
            times[k].append((t, c, float(r.success.mean())))
    return {k: (float(np.median([v[0] for v in tv])), float(np.median([v[1] for v in tv])),
                min(v[2] for v in tv), min(v[0] for v in tv)) for k, tv in times.items()}


def import_baseline(checkout: Path):
    """The ``solver`` package of another checkout, imported as ``solver_baseline`` (a copy in a
    temporary folder named after the checkout, so that numba caches its kernels apart from this
    checkout's; the copy keeps the files' times, so a second run loads them from that cache)."""
    import hashlib
    import importlib.util
    import shutil
    import sys

    src = Path(checkout) / "solver"
    if not (src / "__init__.py").is_file():
        raise SystemExit(f"--baseline: {checkout} has no solver package")
    key = hashlib.sha1(str(src.resolve()).encode()).hexdigest()[:12]
    pkg = Path(tempfile.gettempdir()) / f"bench_loads_baseline_{key}" / "solver_baseline"
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"), dirs_exist_ok=True)
    # a package spec of its own: its relative imports resolve inside the copy
    spec = importlib.util.spec_from_file_location("solver_baseline", pkg / "__init__.py",
                                                  submodule_search_locations=[str(pkg)])
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["solver_baseline"] = module
    spec.loader.exec_module(module)
    return module


def bench_pairs(base, robot, loads, A, B, pairs: int, threads: tuple[int, ...]):
    """``solve_batch`` with and without the loads, of the baseline package and of this one,
    alternating, for each numba thread count: the fastest wall and CPU time of ``pairs`` runs
    each, and their ratios. Returns {threads: {"loaded" | "unloaded": figures}}."""
    import numba

    probot = base.presets.get("three_tube").robot
    ploads = base.Loads(tip_force=loads.tip_force, gravity=loads.gravity)
    runs = {("loaded", "baseline"): lambda: base.solve_batch(probot, A, B, loads=ploads),
            ("loaded", "this"): lambda: solve_batch(robot, A, B, loads=loads),
            ("unloaded", "baseline"): lambda: base.solve_batch(probot, A, B),
            ("unloaded", "this"): lambda: solve_batch(robot, A, B)}
    print("baseline: compiling / loading its kernels ...", flush=True)
    for fn in runs.values():
        fn()
    out: dict[int, dict[str, dict[str, float]]] = {}
    before = numba.get_num_threads()
    try:
        for t in threads:
            numba.set_num_threads(t)
            best = {k: [np.inf, np.inf] for k in runs}
            for _ in range(pairs):
                for k, fn in runs.items():
                    _, w, c = _timed(fn)
                    best[k] = [min(best[k][0], w), min(best[k][1], c)]
            out[t] = {kind: {"baseline_per_s": A.shape[0] / best[(kind, "baseline")][0],
                             "this_per_s": A.shape[0] / best[(kind, "this")][0],
                             "wall_ratio": best[(kind, "baseline")][0] / best[(kind, "this")][0],
                             "cpu_ratio": best[(kind, "baseline")][1] / best[(kind, "this")][1]}
                      for kind in ("loaded", "unloaded")}
            print(f"  {t} thread(s): {out[t]}", flush=True)
    finally:
        numba.set_num_threads(before)
    return out


PROFILE_STAGES = ("grid and internal force", "coupling gate (chi of the row)",
                  "direct solve: moment predictor, Newton then Broyden shots",
                  "loaded stability (Jacobi fields from the tips)")


def _profile_kernel():
    """The loaded batch row up to stage ``stage`` (0..3), serially over the rows: the path of
    a row whose direct solve is kept (all of them on the three_tube preset)."""
    from numba import njit

    from solver import _coupling as C
    from solver import _kernels as K
    from solver import _loaded_kernels as LK

    @njit
    def rows(stage, alpha, beta, lengths, straight, ucon, EI, GJ, max_step, tol, maxiter,
             weights, F, Mtip):
        acc = 0.0
        ny = 15 + 2 * alpha.shape[1]
        for b in range(alpha.shape[0]):
            s0, p0, c0, u0, offset = K.grid_and_offset_const(
                alpha[b], beta[b], lengths, straight, ucon, 0, max_step, 2)
            s, present, comp, ustar = LK.refine_grid(s0, p0, c0, u0, max_step)
            M = s.size - 1
            nn, nm = LK.internal_force(s, present, weights, np.zeros((M, 3, 3)), False, F)
            tip_index = LK.tip_index_of(s, beta[b] + lengths)
            if stage == 0:
                acc += nn[0, 0] + tip_index[0]
                continue
            acc += C.unique_by_coupling(s0, p0, c0, u0, EI, GJ, beta[b], 1.0)
            if stage == 1:
                continue
            Y = np.empty((M + 1, ny))
            x, _, _, _ = LK.direct_solve(s, present, comp, ustar, EI, GJ, beta[b], offset, 1.0,
                                         nn, nm, Mtip, tip_index, tol, maxiter, Y)
            if stage == 2:
                acc += x[0]
                continue
            stab, _ = LK.stability(Y, s, present, comp, ustar, EI, GJ, beta[b], 1.0, nn, nm,
                                   Mtip, tip_index)
            acc += stab
        return acc

    return rows


def bench_profile(robot, loads, A, B, reps):
    """Per-row cost [s] of each stage of the loaded batch row (serial, one core)."""
    from solver.batch import BATCH_STEP_CAP
    from solver.loads import default_step

    rows = _profile_kernel()
    ucon = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
    weights = np.array([t.linear_density * np.array(loads.gravity) for t in robot.tubes])
    rest = (robot.lengths, robot.straight_lengths, ucon, robot.bending_stiffness,
            robot.torsional_stiffness,
            default_step(robot, loads, cap=BATCH_STEP_CAP, translations=B), 1e-10, 50,
            weights, np.array(loads.tip_force), np.array(loads.tip_moment))
    for st in range(len(PROFILE_STAGES)):
        rows(st, A[:4], B[:4], *rest)  # compile
    best = np.full(len(PROFILE_STAGES), np.inf)
    for _ in range(reps):
        for st in range(len(PROFILE_STAGES)):
            t0 = time.perf_counter()
            rows(st, A, B, *rest)
            best[st] = min(best[st], time.perf_counter() - t0)
    return np.diff(np.concatenate([[0.0], best])) / A.shape[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--single", type=int, default=400,
                    help="number of warm-started solves on the random walk (default 400)")
    ap.add_argument("--batch", type=int, default=10_000,
                    help="batch size B of the throughput runs (default 10000)")
    ap.add_argument("--force", type=float, default=0.05,
                    help="tip force [N] along +x, across the exit axis (default 0.05)")
    ap.add_argument("--gravity", type=float, default=9.81,
                    help="gravitational acceleration [m/s^2] along -y (default 9.81; 0: none)")
    ap.add_argument("--rot-step", type=float, default=0.02,
                    help="standard deviation of a rotation step on the walk [rad] (default 0.02)")
    ap.add_argument("--shift-step", type=float, default=5e-4,
                    help="standard deviation of a translation step on the walk [m] "
                    "(default 5e-4)")
    ap.add_argument("--profile", action=argparse.BooleanOptionalAction, default=True,
                    help="split a loaded batch row's cost into its stages (default on)")
    ap.add_argument("--profile-rows", type=int, default=1000,
                    help="rows of the serial stage profile (default 1000)")
    ap.add_argument("--profile-reps", type=int, default=3,
                    help="runs of each profile stage, the fastest counts (default 3)")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="another checkout (e.g. `git worktree add /tmp/base REV`): its loaded "
                    "solve_batch timed against this one's, alternating in this process")
    ap.add_argument("--pairs", type=int, default=5,
                    help="alternating runs of each with --baseline, the fastest counts "
                    "(default 5)")
    ap.add_argument("--seed", type=int, default=2010, help="random seed (default 2010)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output folder for loads.json / loads.md (default: a new temporary "
                    "folder; ignored with --update)")
    ap.add_argument("--update", action="store_true",
                    help="write the results to benchmarks/ (the committed numbers)")
    args = ap.parse_args(argv)
    robot = presets.get("three_tube").robot
    loads = Loads(tip_force=(args.force, 0.0, 0.0), gravity=(0.0, -args.gravity, 0.0))
    rng = np.random.default_rng(args.seed)
    load_before = load()
    path = walk(robot, rng, args.single + 1, args.rot_step, args.shift_step)
    bench_single(robot, loads, path[:5])  # warm-up (numba compile / cache load)
    tu, tl, fails = bench_single(robot, loads, path)
    A = rng.uniform(-np.pi, np.pi, (args.batch, robot.n))
    B = sample_translations(robot, rng, args.batch)
    batch = bench_batch(robot, loads, A, B)
    paired = None
    if args.baseline is not None:
        paired = bench_pairs(import_baseline(args.baseline), robot, loads, A, B, args.pairs,
                             (1, machine()["nproc"]))
    # the split times compiled code: without numba there is nothing to split
    split = (bench_profile(robot, loads, A[:args.profile_rows], B[:args.profile_rows],
                           args.profile_reps) if args.profile and HAVE_NUMBA else None)
    load_after = load()
    res = {
        "machine": machine(), "load_before": load_before, "load_after": load_after,
        "busy": other_busy_processes(),
        "loads": {"tip_force_N": args.force, "gravity_m_s2": args.gravity},
        "single": {"n": int(tu.size), "unloaded_median_s": float(np.median(tu)),
                   "unloaded_p90_s": float(np.quantile(tu, 0.9)),
                   "loaded_median_s": float(np.median(tl)),
                   "loaded_p90_s": float(np.quantile(tl, 0.9)),
                   "ratio_median": float(np.median(tl) / np.median(tu)), "loaded_failures": fails,
                   "target_ratio": TARGET_RATIO},
        "batch": {k: {"B": args.batch, "seconds": v[0], "cpu_seconds": v[1],
                      "per_s": args.batch / v[0], "fastest_per_s": args.batch / v[3],
                      "per_cpu_s_times_cores": args.batch / v[1] * machine()["nproc"],
                      "success": v[2]} for k, v in batch.items()},
        "target_batch_per_s": TARGET_BATCH,
        "baseline": None if paired is None else {"checkout": str(args.baseline),
                                                 "pairs": args.pairs, "by_threads": paired},
        "row_split_s": None if split is None else dict(zip(PROFILE_STAGES, split.tolist(),
                                                            strict=True)),
    }
    s = res["single"]
    bt = res["batch"]
    md = "\n".join([
        "# Loaded solver benchmark (scripts/bench_loads.py)",
        "",
        f"three_tube preset; tip force {args.force} N along +x, gravity {args.gravity} m/s^2 "
        f"along -y; {res['machine']['nproc']} cores ({res['machine']['cpu']}), numba threads "
        f"{res['machine']['numba_threads']}; load average {load_before} -> {load_after}.",
        "",
        "| quantity | unloaded | loaded | ratio / target |",
        "|---|---|---|---|",
        f"| warm-started `solve`, median [ms] (n = {s['n']}) | {1e3 * s['unloaded_median_s']:.3f} "
        f"| {1e3 * s['loaded_median_s']:.3f} | {s['ratio_median']:.2f} (<= {TARGET_RATIO}) |",
        f"| warm-started `solve`, p90 [ms] | {1e3 * s['unloaded_p90_s']:.3f} | "
        f"{1e3 * s['loaded_p90_s']:.3f} | |",
        f"| `solve_batch`, B = {args.batch}, default strategy, median of 5 [solves/s] | "
        f"{bt['unloaded']['per_s']:.0f} | {bt['loaded']['per_s']:.0f} | "
        f"loaded >= {TARGET_BATCH:.0f} |",
        f"| the same, fastest of 5 [solves/s] | {bt['unloaded']['fastest_per_s']:.0f} | "
        f"{bt['loaded']['fastest_per_s']:.0f} | |",
        f"| `solve_batch`, B = {args.batch}, per CPU second x {res['machine']['nproc']} cores "
        f"[solves/s] | {bt['unloaded']['per_cpu_s_times_cores']:.0f} | "
        f"{bt['loaded']['per_cpu_s_times_cores']:.0f} | (idle-machine rate) |",
        f"| `solve_batch` with loads, warm (guess = previous distal angles) [solves/s] | | "
        f"{bt['loaded, warm']['per_s']:.0f} | |",
        f"| batch success (unloaded / loaded / warm) | {bt['unloaded']['success']:.4f} | "
        f"{bt['loaded']['success']:.4f} / {bt['loaded, warm']['success']:.4f} | |",
        "",
        f"Other busy processes during the run: {', '.join(res['busy']) or 'none'}.",
        "",
    ])
    if paired is not None:
        md += "\n".join([
            "",
            f"Against the baseline checkout `{args.baseline}` (`solve_batch`, B = "
            f"{args.batch}, the two packages alternating in one process, fastest of "
            f"{args.pairs} runs each):",
            "",
            "| batch | numba threads | baseline [solves/s] | this [solves/s] | wall ratio | "
            "CPU ratio |",
            "|---|---|---|---|---|---|",
            *[f"| {kind} | {t} | {v['baseline_per_s']:.0f} | {v['this_per_s']:.0f} | "
              f"{v['wall_ratio']:.2f} | {v['cpu_ratio']:.2f} |"
              for kind in ("loaded", "unloaded") for t, byk in paired.items()
              for v in [byk[kind]]],
            "",
        ])
    if split is not None:
        total = float(split.sum())
        md += "\n".join([
            "",
            f"Cost of a loaded batch row by stage (`--profile`: {args.profile_rows} rows run "
            f"serially in one compiled loop up to each stage, best of {args.profile_reps}, "
            f"differenced): {1e6 * total:.0f} us per row on one core.",
            "",
            "| stage | us per row | share |",
            "|---|---|---|",
            *[f"| {name} | {1e6 * v:.1f} | {100 * v / total:.0f} % |"
              for name, v in zip(PROFILE_STAGES, split, strict=True)],
            "",
        ])
    out = ROOT / "benchmarks" if args.update else (args.out or Path(tempfile.mkdtemp(
        prefix="bench_loads_")))
    out.mkdir(parents=True, exist_ok=True)
    (out / "loads.json").write_text(json.dumps(res, indent=2) + "\n")
    (out / "loads.md").write_text(md)
    print(md)
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
