"""Solver benchmark: single-solve latency, batch throughput, scipy baselines, tip convergence.

Robot: the ``three_tube`` preset, random valid actuations (rotations uniform in [-pi, pi), base
translations uniform on the valid set: beta_1 <= beta_2 <= beta_3 <= 0, tips non-increasing
outwards and >= 0, by rejection from the box).

Measures
  (i)   median / p90 wall time of one ``solver.solve`` (default guess), after numba warm-up;
  (ii)  ``solver.solve_batch`` throughput [actuations/s] for B = 10,000;
  (iii) the independent scipy implementations (workbench/scipy_reference.py): ``solve_bvp`` and
        ``solve_ivp`` + ``root`` shooting, median per solve on a smaller sample, their tip
        agreement with the solver, and the time ratios solver / scipy;
  (iv)  tip error vs ``max_step`` (and at the default, automatic step) against a fine reference
        (solver at max_step = 1.25e-4 m, and the DOP853 shooting reference at rtol = 1e-12).

Writes solver.json and solver.md to --out (a temporary folder unless --update: the tracked
benchmarks/) and prints the table.

    python scripts/bench_solver.py [--single 300] [--batch 10000] [--scipy 50] [--conv 6]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from solver import presets, solve, solve_batch
from solver.batch import BATCH_STEP_CAP  # (default steps, for the labels only)
from solver.problem import auto_step
from workbench.machine import load, machine, other_busy_processes
from workbench.scipy_reference import reference_solve, sample_translations

ROOT = Path(__file__).resolve().parents[1]
TARGET_SINGLE_S = 1e-3
TARGET_BATCH = 10_000.0
TIP_TARGET = 1e-6


def actuations(robot, rng, size):
    return rng.uniform(-np.pi, np.pi, (size, robot.n)), sample_translations(robot, rng, size)


def bench_single(robot, A, B, repeats=3):
    """Wall and CPU time per ``solve``: the first pass (raw) and the best of ``repeats`` passes per
    actuation (less sensitive to other processes on a shared machine)."""
    solve(robot, A[0], B[0])  # warm-up (numba compile / cache load)
    wall = np.empty((repeats, A.shape[0]))
    cpu = np.empty_like(wall)
    ok = 0
    for r_ in range(repeats):
        for k, (a, b) in enumerate(zip(A, B, strict=True)):
            c0, t0 = time.process_time(), time.perf_counter()
            r = solve(robot, a, b)
            wall[r_, k] = time.perf_counter() - t0
            cpu[r_, k] = time.process_time() - c0
            if r_ == 0:
                ok += bool(r.success)
    raw, best = wall[0], wall.min(axis=0)
    return {"n": int(A.shape[0]), "repeats": repeats,
            "median_s": float(np.median(raw)), "p90_s": float(np.quantile(raw, 0.9)),
            "mean_s": float(raw.mean()), "min_s": float(raw.min()), "max_s": float(raw.max()),
            "best_of_repeats_median_s": float(np.median(best)),
            "best_of_repeats_p90_s": float(np.quantile(best, 0.9)),
            "cpu_median_s": float(np.median(cpu[0])), "success_rate": ok / A.shape[0]}


def bench_batch(robot, A, B, repeats=2):
    solve_batch(robot, A[:8], B[:8])  # warm-up
    walls = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = solve_batch(robot, A, B)
        walls.append(time.perf_counter() - t)
    dt = walls[0]
    # for information: without the conjugate-point stability test (an option, not the default)
    t = time.perf_counter()
    solve_batch(robot, A, B, check_stability=False)
    dt_ns = time.perf_counter() - t
    return {"B": int(A.shape[0]), "wall_s": dt, "actuations_per_s": A.shape[0] / dt,
            "walls_s": walls, "best_actuations_per_s": A.shape[0] / min(walls),
            "no_stability_actuations_per_s": A.shape[0] / dt_ns,
            "success_rate": float(res.success.mean()), "stable_rate": float(res.stable.mean())}


def bench_scipy(robot, A, B, single_median):
    out = {}
    sols = [solve(robot, a, b) for a, b in zip(A, B, strict=True)]
    for method in ("bvp", "shoot"):
        times, errs, ok = [], [], 0
        for a, b, r in zip(A, B, sols, strict=True):
            t = time.perf_counter()
            ref = reference_solve(robot, a, b, method=method)  # torsion-free start
            times.append(time.perf_counter() - t)
            ok += bool(ref.success)
            if ref.success and r.success:
                errs.append(float(np.linalg.norm(ref.tip_position - r.tip_position)))
        t = np.array(times)
        med = float(np.median(t))
        out[method] = {"n": int(t.size), "median_s": med, "p90_s": float(np.quantile(t, 0.9)),
                       "success_rate": ok / t.size, "ratio_solver_over_scipy": single_median / med,
                       "speedup": med / single_median,
                       "tip_agreement_max_m": float(max(errs)) if errs else float("nan"),
                       "tip_agreement_median_m": float(np.median(errs)) if errs else float("nan")}
    return out


def bench_convergence(robot, A, B, steps):
    """Tip error vs max_step; ``None`` is the solver's default (automatic) step."""
    rows = {h: [] for h in steps}
    rows_scipy = {h: [] for h in steps}
    fine_gap = []
    for a, b in zip(A, B, strict=True):
        fine = solve(robot, a, b, max_step=1.25e-4)
        ref = reference_solve(robot, a, b, method="shoot", tau0_guess=fine.torsion[:, 0]
                              / robot.torsional_stiffness)
        fine_gap.append(float(np.linalg.norm(fine.tip_position - ref.tip_position)))
        for h in steps:
            r = solve(robot, a, b, max_step=h, guess=fine.distal_angles)
            rows[h].append(float(np.linalg.norm(r.tip_position - fine.tip_position)))
            rows_scipy[h].append(float(np.linalg.norm(r.tip_position - ref.tip_position)))
    table = []
    for h in steps:
        table.append({"max_step_m": h, "max_err_vs_fine_solver_m": max(rows[h]),
                      "median_err_vs_fine_solver_m": float(np.median(rows[h])),
                      "max_err_vs_scipy_m": max(rows_scipy[h])})
    errs = np.array([r["max_err_vs_fine_solver_m"] for r in table if r["max_step_m"] is not None])
    orders = np.log2(errs[:-1] / errs[1:]).tolist()
    # solve_batch at its own default step (tips only, may be coarser than solve's)
    fines = np.array([solve(robot, a, b, max_step=1.25e-4).tip_position
                      for a, b in zip(A, B, strict=True)])
    bt = solve_batch(robot, A, B).tip_positions
    return {"n_actuations": int(A.shape[0]), "table": table, "observed_orders": orders,
            "fine_solver_vs_scipy_max_m": max(fine_gap),
            "batch_default_max_err_m": float(np.linalg.norm(bt - fines, axis=1).max())}


def fmt_t(s):
    return f"{s * 1e3:.3f} ms" if s < 1 else f"{s:.2f} s"


def markdown(res) -> str:
    m, s, b, sc, cv = res["machine"], res["single"], res["batch"], res["scipy"], res["convergence"]
    lines = [
        "# Solver benchmark (`scripts/bench_solver.py`)",
        "",
        f"Machine: `nproc` = {m['nproc']}, CPU `{m['cpu']}`, numba threads {m['numba_threads']}, "
        f"Python {m['python']}, numpy {m['numpy']}.",
        f"Load average (1/5/15 min) before: {res['load_before']}, after: {res['load_after']}. "
        + (f"Other busy processes seen: {', '.join(res['busy'])}. " if res["busy"] else "")
        + ("**Measured under concurrent load** (the machine is shared; other jobs were "
           "running)." if res["under_load"] else "No significant concurrent load observed."),
        "",
        f"Robot `three_tube`, random valid actuations with translation (seed {res['seed']}).",
        "",
        "| quantity | value | target |",
        "|---|---|---|",
        f"| single `solve`, median (n = {s['n']}) | {fmt_t(s['median_s'])} | <= 1 ms "
        f"{'(met)' if s['median_s'] <= TARGET_SINGLE_S else '(NOT met)'} |",
        f"| single `solve`, p90 | {fmt_t(s['p90_s'])} | |",
        f"| single `solve`, best of {s['repeats']} per actuation: median / p90 | "
        f"{fmt_t(s['best_of_repeats_median_s'])} / {fmt_t(s['best_of_repeats_p90_s'])} | |",
        f"| single `solve`, CPU time median | {fmt_t(s['cpu_median_s'])} | |",
        f"| single `solve`, success rate | {s['success_rate']:.3f} | |",
        f"| `solve_batch` B = {b['B']}: wall | {b['wall_s']:.2f} s | |",
        f"| `solve_batch` throughput (first run) | {b['actuations_per_s']:,.0f} actuations/s | "
        f">= 10,000 {'(met)' if b['actuations_per_s'] >= TARGET_BATCH else '(NOT met)'} |",
        f"| `solve_batch` throughput, best of {len(b['walls_s'])} runs | "
        f"{b['best_actuations_per_s']:,.0f} actuations/s | |",
        f"| `solve_batch` throughput with `check_stability=False` (not the default) | "
        f"{b['no_stability_actuations_per_s']:,.0f} actuations/s | |",
        f"| `solve_batch` success / stable rate | {b['success_rate']:.4f} / "
        f"{b['stable_rate']:.4f} | |",
    ]
    for k, name in (("bvp", "scipy `solve_bvp`"), ("shoot", "scipy `solve_ivp` + `root`")):
        d = sc[k]
        lines += [
            f"| {name}, median per solve (n = {d['n']}) | {fmt_t(d['median_s'])} | |",
            f"| {name}, p90 | {fmt_t(d['p90_s'])} | |",
            f"| solver / {name} time ratio | {d['ratio_solver_over_scipy']:.2e} "
            f"(speedup {d['speedup']:.0f}x) | |",
            f"| {name}: tip agreement with solver, max / median | "
            f"{d['tip_agreement_max_m']:.1e} / {d['tip_agreement_median_m']:.1e} m | < 1e-6 m |",
        ]
    thr = m["numba_threads"] or m["nproc"] or 1
    per = min(b["walls_s"]) * thr / b["B"]
    lines += ["", f"Batch cost per actuation: {per * 1e3:.3f} ms of a core (best wall x {thr} "
              f"threads / B, an upper bound under load); 10,000 actuations/s at that cost needs "
              f"about {10_000 * per:.1f} cores free of other load (this machine: {m['nproc']})."]
    lines += ["", f"Tip convergence (max over {cv['n_actuations']} actuations; fine reference = "
              "solver at max_step = 1.25e-4 m; the fine solver and the DOP853 shooting reference "
              f"differ by {cv['fine_solver_vs_scipy_max_m']:.1e} m):", "",
              "| max_step [m] | tip error vs fine solver [m] | vs scipy shooting [m] | |",
              "|---|---|---|---|"]
    for row in cv["table"]:
        h = row["max_step_m"]
        label = (f"default (None -> {res['default_step_m'] * 1e3:.1f} mm)" if h is None
                 else f"{h:.2e}")
        lines.append(f"| {label} | {row['max_err_vs_fine_solver_m']:.2e} | "
                     f"{row['max_err_vs_scipy_m']:.2e} | |")
    lines.append(f"| `solve_batch` default (None -> {res['batch_default_step_m'] * 1e3:.1f} mm) | "
                 f"{cv['batch_default_max_err_m']:.2e} | | |")
    lines += ["", "Observed orders (log2 of successive error ratios): "
              + ", ".join(f"{o:.2f}" for o in cv["observed_orders"]),
              "Default steps (max_step=None, solve and solve_batch) meet the 1e-6 m tip target: "
              f"{'yes' if res['default_meets_tip_target'] else 'NO'}.", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--single", type=int, default=300,
                    help="random actuations timed with single solve() calls")
    ap.add_argument("--batch", type=int, default=10_000, help="actuations in the solve_batch run")
    ap.add_argument("--scipy", type=int, default=50,
                    help="actuations solved with the scipy baselines (slow)")
    ap.add_argument("--conv", type=int, default=6,
                    help="actuations in the step-size convergence study")
    ap.add_argument("--seed", type=int, default=2010, help="seed of the random actuations")
    ap.add_argument("--out", type=Path, default=None,
                    help="folder for solver.json / solver.md (default: a new temporary folder)")
    ap.add_argument("--update", action="store_true",
                    help="write the tracked benchmarks/solver.* instead")
    args = ap.parse_args(argv)
    if args.update:
        args.out = ROOT / "benchmarks"
    elif args.out is None:
        args.out = Path(tempfile.mkdtemp(prefix="bench_solver-"))

    robot = presets.get("three_tube").robot
    rng = np.random.default_rng(args.seed)
    res = {"machine": machine(), "load_before": load(), "busy": other_busy_processes(),
           "seed": args.seed}
    A, B = actuations(robot, rng, args.single)
    res["single"] = bench_single(robot, A, B)
    A, B = actuations(robot, rng, args.batch)
    res["batch"] = bench_batch(robot, A, B)
    A, B = actuations(robot, rng, args.scipy)
    res["scipy"] = bench_scipy(robot, A, B, res["single"]["median_s"])
    A, B = actuations(robot, rng, args.conv)
    steps = [None, 8e-3, 4e-3, 2e-3, 1e-3, 5e-4]
    res["default_step_m"] = float(auto_step(robot))
    res["batch_default_step_m"] = float(auto_step(robot, cap=BATCH_STEP_CAP))
    res["convergence"] = bench_convergence(robot, A, B, steps)
    default_row = [r for r in res["convergence"]["table"] if r["max_step_m"] is None][0]
    res["default_meets_tip_target"] = bool(default_row["max_err_vs_fine_solver_m"] < TIP_TARGET
                                           and default_row["max_err_vs_scipy_m"] < TIP_TARGET
                                           and res["convergence"]["batch_default_max_err_m"]
                                           < TIP_TARGET)
    res["load_after"] = load()
    busy_after = other_busy_processes()
    res["busy"] = sorted(set(res["busy"]) | set(busy_after))
    nproc = max(1, res["machine"]["nproc"])
    # this benchmark itself loads up to nproc cores during the batch; count the 1-min average
    # beyond ~1 core as other load, and any other process seen above 20 % CPU
    res["under_load"] = bool(res["busy"]) or res["load_before"][0] > 0.5 * nproc
    res["targets"] = {"single_median_s": TARGET_SINGLE_S, "batch_per_s": TARGET_BATCH,
                      "tip_m": TIP_TARGET}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "solver.json").write_text(json.dumps(res, indent=2) + "\n")
    md = markdown(res)
    (args.out / "solver.md").write_text(md)
    print(md)
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
