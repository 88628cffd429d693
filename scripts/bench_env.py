"""Environment steps per second for both dynamics, two- and three-tube robots, on one core.

Steps ``cannula_env/CannulaReach-v0`` with seeded random actions (episodes of
``--episode-steps``; reset time is measured separately and excluded from steps/s) and writes
the results to ``--out`` (JSON, plus a Markdown table next to it), printing the table.

    python scripts/bench_env.py                       # default: solver 3000, mujoco 200 steps
    python scripts/bench_env.py --robots three_tube --dynamics solver --steps 10000
"""

from __future__ import annotations

import os

# one core: set before numpy/numba/mujoco start their thread pools
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import cannula_env  # noqa: E402

ROBOTS = {"table2": 2, "three_tube": 3}


def bench(robot: str, dynamics: str, steps: int, episode_steps: int, seed: int = 0,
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
        "robot": robot, "tubes": ROBOTS.get(robot, env.n), "dynamics": dynamics,
        "steps": steps, "steps_per_s": steps / t_step, "us_per_step": 1e6 * t_step / steps,
        "resets": resets, "ms_per_reset": 1e3 * t_reset / max(resets, 1),
        "steps_per_s_with_resets": steps / (t_step + t_reset),
        "first_reset_s": first_reset, "snaps": int(snaps), "fallbacks": int(fallbacks),
        "unsettled_steps": int(unsettled), "dynamics_failures": int(truncations),
        "env_kwargs": kw,
    }


def table(rows: list[dict]) -> str:
    out = ["| dynamics | robot | tubes | env steps/s | us/step | ms/reset | steps/s incl. resets "
           "| snaps | fallbacks | unsettled |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['dynamics']} | {r['robot']} | {r['tubes']} | {r['steps_per_s']:.0f} | "
                   f"{r['us_per_step']:.0f} | {r['ms_per_reset']:.1f} | "
                   f"{r['steps_per_s_with_resets']:.0f} | {r['snaps']} | {r['fallbacks']} | "
                   f"{r['unsettled_steps']} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS))
    ap.add_argument("--dynamics", nargs="+", default=["solver", "mujoco"],
                    choices=["solver", "mujoco"])
    ap.add_argument("--steps", type=int, default=3000, help="solver-dynamics steps per case")
    ap.add_argument("--mujoco-steps", type=int, default=200, help="mujoco-dynamics steps")
    ap.add_argument("--episode-steps", type=int, default=100)
    ap.add_argument("--segments", type=int, default=20, help="MuJoCo segments_per_tube")
    ap.add_argument("--pin", action="store_true", help="pin the process to one CPU")
    ap.add_argument("--out", default="bench_env.json")
    args = ap.parse_args(argv)
    if args.pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows = []
    for dyn in args.dynamics:
        for robot in args.robots:
            steps = args.steps if dyn == "solver" else args.mujoco_steps
            extra = {"segments_per_tube": args.segments} if dyn == "mujoco" else {}
            rows.append(bench(robot, dyn, steps, args.episode_steps, env_kwargs=extra))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    meta = {"python": sys.version.split()[0], "platform": platform.platform(),
            "cpu_count": os.cpu_count(), "load_average": os.getloadavg(),
            "numba_threads": os.environ.get("NUMBA_NUM_THREADS"), "command": sys.argv}
    out = Path(args.out)
    out.write_text(json.dumps({"meta": meta, "results": rows}, indent=2))
    out.with_suffix(".md").write_text(table(rows))
    print()
    print(table(rows))
    print(f"written: {out}, {out.with_suffix('.md')}")
    return rows


if __name__ == "__main__":
    main()
