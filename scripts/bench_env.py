"""Environment steps per second: single envs and the native vector envs, as ratios in one run.

Steps ``cannula_env/CannulaReach-v0`` with seeded random actions: single envs (``gym.make``;
episodes of ``--episode-steps``, reset time measured separately and excluded from steps/s) and
the native vector env (``gym.make_vec``, N envs per call; its autoresets are included, as a
training loop sees them), alternating ``--repeats`` times; the summary gives the medians and the
median of the paired ratios (each vector run over the single run just before it). Every row
records the machine load (``uptime``'s 1-minute average) beside its figure. Results go to
``--out`` (JSON and a Markdown table; default a temporary folder), or to ``benchmarks/env.json``
and ``benchmarks/env.md`` with ``--update``.

    python scripts/bench_env.py                                  # both dynamics, three_tube
    python scripts/bench_env.py --dynamics solver --num-envs 256 --vector-steps 100
    python scripts/bench_env.py --update                         # rewrite benchmarks/env.*
"""

from __future__ import annotations

import argparse  # noqa: E402
import json  # noqa: E402
import os
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import cannula_env  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = {"table2": 2, "three_tube": 3}


def load() -> float:
    """1-minute load average (what ``uptime`` prints first)."""
    return float(os.getloadavg()[0])


def bench_single(robot: str, dynamics: str, steps: int, episode_steps: int, seed: int = 0,
                 env_kwargs: dict | None = None) -> dict:
    kw = {"robot": robot, "dynamics": dynamics, **(env_kwargs or {})}
    env = gym.make(cannula_env.ENV_IDS[0], max_episode_steps=episode_steps, **kw).unwrapped
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, env.action_space.shape[0])).astype(np.float32)
    t = time.perf_counter()
    env.reset(seed=seed)  # includes one-off costs (numba cache load, model build)
    first_reset = time.perf_counter() - t
    for a in actions[: min(10, steps)]:  # warm-up
        env.step(a)
    env.reset(seed=seed + 1)
    t_step = t_reset = 0.0
    resets = truncations = snaps = fallbacks = unsettled = 0
    k = 0
    load0 = load()
    for i, a in enumerate(actions):
        t0 = time.perf_counter()
        _, _, term, trunc, info = env.step(a)
        t_step += time.perf_counter() - t0
        k += 1
        snaps += info["snaps"]
        fallbacks += info["dynamics_fallback"]
        unsettled += not info["dynamics_settled"]
        truncations += bool(info.get("truncation_reason"))
        if term or trunc or k == episode_steps:
            t0 = time.perf_counter()
            env.reset(seed=seed + 2 + i)
            t_reset += time.perf_counter() - t0
            resets += 1
            k = 0
    env.close()
    return {
        "kind": "single", "num_envs": 1, "robot": robot, "tubes": ROBOTS.get(robot, env.n),
        "dynamics": dynamics, "steps": steps, "steps_per_s": steps / t_step,
        "us_per_step": 1e6 * t_step / steps, "resets": resets,
        "ms_per_reset": 1e3 * t_reset / max(resets, 1),
        "steps_per_s_with_resets": steps / (t_step + t_reset), "first_reset_s": first_reset,
        "snaps": int(snaps), "fallbacks": int(fallbacks), "unsettled_steps": int(unsettled),
        "dynamics_failures": int(truncations), "load_1min": 0.5 * (load0 + load()),
        "env_kwargs": kw,
    }


def bench_vector(robot: str, dynamics: str, num_envs: int, vector_steps: int,
                 episode_steps: int, seed: int = 0, env_kwargs: dict | None = None,
                 threads: int | None = None) -> dict:
    kw = {"robot": robot, "dynamics": dynamics, **(env_kwargs or {})}
    extra = {"threads": threads} if (dynamics == "mujoco" and threads) else {}
    venv = gym.make_vec(cannula_env.ENV_IDS[0], num_envs=num_envs,
                        max_episode_steps=episode_steps, **kw, **extra)
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    venv.reset(seed=seed)
    first_reset = time.perf_counter() - t
    for _ in range(3):  # warm-up
        venv.step(rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32))
    actions = rng.uniform(-1, 1, (vector_steps,) + venv.action_space.shape).astype(np.float32)
    snaps = fallbacks = failures = 0
    load0 = load()
    t = time.perf_counter()
    for a in actions:
        _, _, _, _, info = venv.step(a)
        snaps += int(info["snaps"].sum())
        fallbacks += int(info["dynamics_fallback"].sum())
        failures += int((~info["dynamics_ok"]).sum())
    dt = time.perf_counter() - t
    venv.close()
    steps = vector_steps * num_envs
    return {
        "kind": "vector", "num_envs": num_envs, "robot": robot,
        "tubes": ROBOTS.get(robot, 0), "dynamics": dynamics, "steps": steps,
        "steps_per_s_with_resets": steps / dt, "us_per_step": 1e6 * dt / steps,
        "first_reset_s": first_reset, "snaps": snaps, "fallbacks": fallbacks,
        "dynamics_failures": failures, "load_1min": 0.5 * (load0 + load()), "env_kwargs": kw,
        "threads": threads,
    }


def table(rows: list[dict]) -> str:
    """One line per measurement; the ratio is to the single env of the same repeat."""
    out = ["| dynamics | robot | envs | repeat | env steps/s incl. resets "
           "| env steps/s (steps only) | us/step | ratio to single | load (1 min) |",
           "|---|---|---|---|---|---|---|---|---|"]
    single = {(r["dynamics"], r["robot"], r.get("repeat", 0)): r["steps_per_s_with_resets"]
              for r in rows if r["kind"] == "single"}
    for r in rows:
        base = single.get((r["dynamics"], r["robot"], r.get("repeat", 0)))
        ratio = f"{r['steps_per_s_with_resets'] / base:.1f}x" if base else "-"
        only = f"{r['steps_per_s']:.0f}" if "steps_per_s" in r else "-"
        out.append(f"| {r['dynamics']} | {r['robot']} | {r['num_envs']} | "
                   f"{r.get('repeat', 0) + 1} | {r['steps_per_s_with_resets']:.0f} | {only} | "
                   f"{r['us_per_step']:.0f} | {ratio} | {r['load_1min']:.2f} |")
    return "\n".join(out) + "\n"


def summary(rows: list[dict]) -> str:
    """Medians over the repeats (min-max beside them): steps/s and the paired ratios, each
    vector run over the single run just before it. On a shared 2-core machine one run's figures
    vary ~1.5x with the neighbours' load; alternating the two and pairing them lets drifts cancel
    in the ratio."""
    out = ["| dynamics | robot | envs | repeats | env steps/s incl. resets, median (min-max) "
           "| ratio to single, median of pairs (min-max) |", "|---|---|---|---|---|---|"]
    keys = sorted({(r["dynamics"], r["robot"], r["kind"] == "vector", r["num_envs"])
                   for r in rows})
    for dyn, robot, vector, n in keys:
        mine = [r for r in rows if (r["dynamics"], r["robot"], r["kind"] == "vector",
                                    r["num_envs"]) == (dyn, robot, vector, n)]
        rate = np.array([r["steps_per_s_with_resets"] for r in mine])
        cell = f"{np.median(rate):.0f} ({rate.min():.0f}-{rate.max():.0f})"
        ratio = "1.0x"
        if vector:
            base = {r.get("repeat", 0): r["steps_per_s_with_resets"] for r in rows
                    if r["kind"] == "single" and (r["dynamics"], r["robot"]) == (dyn, robot)}
            q = np.array([r["steps_per_s_with_resets"] / base[r.get("repeat", 0)] for r in mine
                          if r.get("repeat", 0) in base])
            ratio = f"{np.median(q):.2f}x ({q.min():.2f}-{q.max():.2f})" if q.size else "-"
        out.append(f"| {dyn} | {robot} | {n} | {len(mine)} | {cell} | {ratio} |")
    return "\n".join(out) + "\n"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", nargs="+", default=["three_tube"], choices=list(ROBOTS),
                    help="robot presets (default three_tube)")
    ap.add_argument("--dynamics", nargs="+", default=["solver", "mujoco"],
                    choices=["solver", "mujoco"], help="dynamics to measure (default both)")
    ap.add_argument("--steps", type=int, default=3000,
                    help="single-env steps with solver dynamics (default 3000)")
    ap.add_argument("--mujoco-steps", type=int, default=300,
                    help="single-env steps with MuJoCo dynamics (default 300)")
    ap.add_argument("--num-envs", type=int, default=256,
                    help="vector env size with solver dynamics (default 256)")
    ap.add_argument("--mujoco-num-envs", type=int, default=16,
                    help="vector env size with MuJoCo dynamics (default 16)")
    ap.add_argument("--vector-steps", type=int, default=120,
                    help="vector steps (each N env steps) with solver dynamics (default 120: "
                    "crosses one autoreset of 100-step episodes)")
    ap.add_argument("--mujoco-vector-steps", type=int, default=40,
                    help="vector steps with MuJoCo dynamics (default 40)")
    ap.add_argument("--episode-steps", type=int, default=100, help="time limit (default 100)")
    ap.add_argument("--segments", type=int, default=20,
                    help="MuJoCo segments_per_tube (default 20)")
    ap.add_argument("--threads", type=int, default=None,
                    help="numba threads and MuJoCo worker threads of the vector envs (default: "
                    "the usable CPUs)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="single and vector runs alternate this many times (default 3); the "
                    "summary gives medians and the median of the paired ratios")
    ap.add_argument("--no-vector", action="store_true", help="single envs only")
    ap.add_argument("--out", default=None,
                    help="output folder (default: a new temporary folder); ignored with --update")
    ap.add_argument("--update", action="store_true",
                    help="write benchmarks/env.json and benchmarks/env.md in the repository")
    return ap


def main(argv: list[str] | None = None) -> list[dict]:
    args = build_parser().parse_args(argv)
    if args.threads:
        try:
            import numba

            numba.set_num_threads(args.threads)
        except ImportError:  # pragma: no cover
            pass
    if args.repeats < 1:
        raise SystemExit(f"--repeats must be >= 1, got {args.repeats}")
    rows = []
    print(table([]).splitlines()[0], flush=True)
    for dyn in args.dynamics:
        extra = {"segments_per_tube": args.segments} if dyn == "mujoco" else {}
        for robot in args.robots:
            for rep in range(args.repeats):
                steps = args.steps if dyn == "solver" else args.mujoco_steps
                rows.append({**bench_single(robot, dyn, steps, args.episode_steps,
                                            env_kwargs=extra), "repeat": rep})
                print(table(rows).splitlines()[-1], flush=True)
                if args.no_vector:
                    continue
                N = args.num_envs if dyn == "solver" else args.mujoco_num_envs
                vs = args.vector_steps if dyn == "solver" else args.mujoco_vector_steps
                rows.append({**bench_vector(robot, dyn, N, vs, args.episode_steps,
                                            env_kwargs=extra, threads=args.threads),
                             "repeat": rep})
                print(table(rows).splitlines()[-1], flush=True)
    meta = {"python": sys.version.split()[0], "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "usable_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
            else os.cpu_count(), "load_average_end": os.getloadavg(),
            "threads": args.threads, "command": sys.argv,
            "date": time.strftime("%Y-%m-%d %H:%M", time.gmtime())}
    if args.update:
        out = ROOT / "benchmarks" / "env.json"
    else:
        folder = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_env_"))
        folder.mkdir(parents=True, exist_ok=True)
        out = folder / "env.json"
    out.write_text(json.dumps({"meta": meta, "results": rows}, indent=2))
    md = (summary(rows) + "\n" + table(rows)
          + (f"\nLoad average at the end: {meta['load_average_end']}; "
             f"{meta['usable_cpus']} usable CPUs; {meta['date']} UTC.\n"))
    out.with_suffix(".md").write_text(md)
    print()
    print(md)
    print(f"written: {out}, {out.with_suffix('.md')}")
    return rows


if __name__ == "__main__":
    main()
