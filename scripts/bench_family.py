"""What ``robot="family"`` costs per episode: drawing a design, resetting onto it, stepping.

For each dynamics: ``--episodes`` resets of ``cannula_env/CannulaReachGoal-v0`` with
``robot="family"`` (a new design every reset: the design itself, with its snap-free
precurvature scaling, plus the dynamics' reset, which for MuJoCo builds and settles a new rod
model, plus the goal), then ``--steps`` seeded random steps each. Also the design draw alone
(:meth:`cannula_env.family.RobotFamily.design`, uncached) per tube count, the share of raw
designs that are snap-free at the family's bound before the scaling, and the one-robot env
(``three_tube``) beside each dynamics for scale. Every figure records the
machine load (1-minute average) beside it. Output: a Markdown table on stdout (``--out FILE``
also writes it there).

    python scripts/bench_family.py                      # solver and MuJoCo, 10 episodes each
    python scripts/bench_family.py --dynamics solver --episodes 50
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import cannula_env  # noqa: F401 - registers the ids
from cannula_env.family import FamilyConfig, RobotFamily
from solver import designs


def load() -> float:
    return float(os.getloadavg()[0])


def bench_designs(count: int) -> list[str]:
    fam = RobotFamily(FamilyConfig())
    raw = RobotFamily(FamilyConfig(max_coupling=None))
    times: dict[int, list[float]] = {}
    scale: dict[int, list[float]] = {}
    for k in range(count):
        t = time.perf_counter()
        r = fam.design(k)
        times.setdefault(r.n, []).append(time.perf_counter() - t)
        scale.setdefault(r.n, []).append(r.tubes[0].precurvature / raw.design(k).tubes[0]
                                         .precurvature)
    rng = np.random.default_rng(1)
    rows = ["| tubes | design draw [ms] (mean, uncached) | precurvature factor f (median, "
            "min) | raw designs already snap-free (f = 1) | load |",
            "|---|---|---|---|---|"]
    for n in sorted(times):
        free = 0
        for _ in range(50):
            robot = designs.random_design(rng, n)
            free += fam.curvature_scale(robot, rng) == 1.0
        rows.append(f"| {n} | {1e3 * np.mean(times[n]):.0f} | {np.median(scale[n]):.2f}, "
                    f"{np.min(scale[n]):.2f} | {free} of 50 | {load():.1f} |")
    return rows


def bench_env(dynamics: str, episodes: int, steps: int, robot: str = "family") -> str:
    env = gym.make("cannula_env/CannulaReachGoal-v0", robot=robot, dynamics=dynamics)
    env.reset(seed=10_000)  # loads the compiled kernels
    env.step(env.action_space.sample())
    rng = np.random.default_rng(0)
    resets, step_times, counts = [], [], []
    for ep in range(episodes):
        t = time.perf_counter()
        _, info = env.reset(seed=ep)
        resets.append(time.perf_counter() - t)
        counts.append(info.get("n_tubes", env.unwrapped.n))
        t = time.perf_counter()
        for _ in range(steps):
            env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
        step_times.append((time.perf_counter() - t) / steps)
    env.close()
    tally = ", ".join(f"{counts.count(n)}x{n}" for n in (2, 3, 4))
    return (f"| {dynamics} | {robot} | {episodes} ({tally} tubes) | "
            f"{1e3 * np.mean(resets):.0f} | {1e3 * np.max(resets):.0f} | "
            f"{1e6 * np.mean(step_times):.0f} | {load():.1f} |")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dynamics", choices=("solver", "mujoco", "both"), default="both")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--designs", type=int, default=30)
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    lines = bench_designs(args.designs) + [
        "", "| dynamics | robot | episodes | reset [ms] (mean) | max [ms] | us/step | load |",
        "|---|---|---|---|---|---|---|"]
    for dyn in (("solver", "mujoco") if args.dynamics == "both" else (args.dynamics,)):
        for robot in ("family", "three_tube"):  # the one-robot env beside it, same load
            lines.append(bench_env(dyn, args.episodes, args.steps, robot))
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
