"""Cold start: how long a new user waits for the first solve and the first env steps.

Every measurement runs in a fresh process with ``NUMBA_CACHE_DIR`` pointing at a new, empty
directory, so nothing compiled earlier on this machine is reused. Two scenarios:

* ``install``: the install step's warm-up (``python -m cannula_env.warmup``, what ``make
  install`` runs) first, timed as part of the install, then each first use;
* ``empty``: each first use straight on the empty cache (what a user who skipped the warm-up,
  or edited a kernel, waits).

First uses, each in its own process: ``solver.solve`` on the three-tube preset; ``reset`` +
``step`` of ``CannulaReachGoal-v0`` with solver dynamics; the same with MuJoCo dynamics. Writes
a Markdown table (and JSON) to ``--out`` (a temporary folder by default; ``--update`` writes
``benchmarks/coldstart.*``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from workbench.machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]

FIRST_USES = {
    "solve": (
        "from solver import presets, solve\n"
        "p = presets.get('three_tube')\n"
        "r = solve(p.robot, [0.3, -0.4, 0.2], p.beta())\n"
        "assert r.success, r.message\n"),
    "env solver reset+step": (
        "import gymnasium as gym, cannula_env\n"
        "env = gym.make('cannula_env/CannulaReachGoal-v0', dynamics='solver')\n"
        "env.reset(seed=0); env.step(env.action_space.sample()); env.close()\n"),
    "env mujoco reset+step": (
        "import gymnasium as gym, cannula_env\n"
        "env = gym.make('cannula_env/CannulaReachGoal-v0', dynamics='mujoco')\n"
        "env.reset(seed=0); env.step(env.action_space.sample()); env.close()\n"),
}
TARGETS = {"solve": 10.0, "env solver reset+step": 15.0, "env mujoco reset+step": 20.0}


def _run(code: list[str], cache: str) -> tuple[float, float]:
    """Wall and CPU time [s] of a Python child process with the given numba cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *code], env=env, cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def scenario(name: str, warm: bool) -> dict[str, dict[str, float]]:
    rows: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        if warm:
            print(f"[{name}] install warm-up (python -m cannula_env.warmup) ...", flush=True)
            wall, cpu = _run(["-m", "cannula_env.warmup"], cache)
            rows["install warm-up"] = {"wall": wall, "cpu": cpu}
            print(f"[{name}] install warm-up: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
        for use, code in FIRST_USES.items():
            print(f"[{name}] first {use} ...", flush=True)
            wall, cpu = _run(["-c", code], cache)
            rows[use] = {"wall": wall, "cpu": cpu}
            print(f"[{name}] first {use}: {wall:.1f} s wall, {cpu:.1f} s CPU", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--scenario", choices=["install", "empty", "both"], default="both",
                    help="which scenario to measure (default: both)")
    ap.add_argument("--out", type=Path, default=None,
                    help="folder for coldstart.md / coldstart.json (default: a new temporary "
                    "folder, printed)")
    ap.add_argument("--update", action="store_true",
                    help="write benchmarks/coldstart.md and .json in the repository instead")
    args = ap.parse_args(argv)
    out = ROOT / "benchmarks" if args.update else (
        args.out or Path(tempfile.mkdtemp(prefix="bench_coldstart-")))
    out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()
    results = {}
    if args.scenario in ("install", "both"):
        results["install"] = scenario("install", warm=True)
    if args.scenario in ("empty", "both"):
        results["empty"] = scenario("empty", warm=False)
    meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpu": cpu_name(), "nproc": os.cpu_count(),
            "python": platform.python_version(),
            "load_before": load, "load_after": os.getloadavg(),
            "command": "python scripts/bench_coldstart.py " + " ".join(argv or sys.argv[1:])}
    lines = ["# Cold start", "",
             f"`{meta['command']}` on {meta['date']}, {meta['nproc']} CPUs, Python "
             f"{meta['python']}; load average {load[0]:.1f} before, "
             f"{meta['load_after'][0]:.1f} after. Each scenario starts from a new, empty numba "
             "cache (`NUMBA_CACHE_DIR`); its rows run in order, each in a fresh process, "
             "sharing that cache (so a later row compiles only what the earlier ones did not).",
             "",
             "| scenario | step | wall [s] | CPU [s] | target (wall) |", "|---|---|---|---|---|"]
    for sc, rows in results.items():
        for step, v in rows.items():
            tgt = TARGETS.get(step)
            mark = "" if tgt is None else (f"<= {tgt:g} s: " +
                                           ("met" if v["wall"] <= tgt else "missed"))
            lines.append(f"| {sc} | {step} | {v['wall']:.1f} | {v['cpu']:.1f} | {mark} |")
    (out / "coldstart.md").write_text("\n".join(lines) + "\n")
    (out / "coldstart.json").write_text(json.dumps({"meta": meta, "results": results},
                                                   indent=2))
    print("\n".join(lines))
    print(f"\nwritten to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
