"""Scripted baselines for ``CannulaReachConstrained-v0``: the Jacobian controller, greedy and
obstacle-avoiding.

Each step solves the least-squares tip step toward the goal on the solver's tip Jacobian
(:func:`solver.jacobian` at the current actuation, position rows, per action unit), clipped to
the action box. The greedy controller heads straight for the goal and knows nothing of the
obstacles, so its collisions measure how often the scene's obstacles stand in the way of the
straight approach. The avoiding one projects that step onto the linearised clearance
constraints of the whole body (:func:`cannula_env.safety.safe_step`, the velocity damper).

``python scripts/constrained_baseline.py --episodes 50 --out DIR`` runs seeds 0..N-1 for each
obstacle kind and controller (solver dynamics, the env's defaults) and prints (and writes
``DIR/baseline.json``) the success rate (reached within 1 mm with no collision), the collision
rate (episodes with a collision), the rate of episodes that reached the goal at all, and the
mean steps.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import cannula_env
from cannula_env.baselines import JacobianTracker

ENV = "cannula_env/CannulaReachConstrained-v0"


def greedy_action(env: gym.Env) -> np.ndarray:
    """The Jacobian controller's action straight toward the goal
    (:class:`cannula_env.baselines.JacobianTracker`, its Jacobian at the current state)."""
    return JacobianTracker(avoid_obstacles=False).bind(env)(None)


def avoiding_action(env: gym.Env) -> np.ndarray:
    """The same step kept clear of the obstacles to first order."""
    return JacobianTracker(avoid_obstacles=True).bind(env)(None)


CONTROLLERS = {"greedy": greedy_action, "avoiding": avoiding_action}


def run(kind: str, episodes: int, controller: str = "greedy", **kwargs: Any) -> dict[str, Any]:
    """Success, collision and reach rates of a controller over seeds 0..episodes-1."""
    action = CONTROLLERS[controller]
    env = gym.make(ENV, obstacles=kind, **kwargs)
    success = collided = reached = steps = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        hit_goal = False
        while True:
            _, _, terminated, truncated, info = env.step(action(env))
            steps += 1
            hit_goal = hit_goal or info["tip_error"] <= info["tolerance"]
            if info["is_success"] or terminated or truncated:
                break
        success += info["is_success"]
        collided += info["episode_collisions"] > 0
        reached += hit_goal
    env.close()
    return {"obstacles": kind, "controller": controller, "episodes": episodes,
            "success": success / episodes,
            "collision": collided / episodes, "reached": reached / episodes,
            "mean_steps": steps / episodes, "kwargs": kwargs}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--dynamics", default="solver", choices=cannula_env.config.DYNAMICS)
    p.add_argument("--kinds", nargs="+", default=list(cannula_env.config.OBSTACLE_KINDS))
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    rows = []
    for kind in args.kinds:
        for ctrl in args.controllers:
            row = run(kind, args.episodes, ctrl, dynamics=args.dynamics)
            rows.append(row)
            print(f"{kind:9s} {ctrl:9s} success {row['success']:.0%}  collision "
                  f"{row['collision']:.0%}  reached {row['reached']:.0%}  mean steps "
                  f"{row['mean_steps']:.1f}", flush=True)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "baseline.json").write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
