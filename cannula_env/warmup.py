"""Compile every numba kernel ahead of first use: ``python -m cannula_env.warmup``.

The solver, the rod model's bookkeeping and the environments' stepping are numba kernels,
compiled for this machine on first use and cached on disk (``__pycache__`` next to the sources,
or ``NUMBA_CACHE_DIR``). ``make install`` runs this module so that a user's first ``solve`` or
``env.step`` loads them from the cache instead of compiling. Each stage goes through the public
API, exactly as a user would, and prints its time; with a warm cache the whole run takes a few
seconds.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import numpy as np

__all__ = ["STAGES", "warm_up"]


def _solver() -> None:
    from solver import equilibria, follow, presets, solve

    p = presets.get("three_tube")
    r = solve(p.robot, [0.3, -0.4, 0.2], p.beta())
    solve(p.robot, [0.35, -0.4, 0.2], p.beta(), guess=r)
    t = presets.get("table1")
    equilibria(t.robot, [-np.pi, 0.0], t.beta(), resolution=36)
    follow(t.robot, (np.array([[0.0, 0.0], [-0.2, 0.0]]), None))


def _solver_loads() -> None:
    from solver import Loads, jacobian, presets, solve

    p = presets.get("three_tube")
    loads = Loads(tip_force=(0.05, 0.0, 0.0), gravity=(0.0, 0.0, -9.81))
    r = solve(p.robot, [0.3, -0.4, 0.2], p.beta(), loads=loads)
    solve(p.robot, [0.35, -0.4, 0.2], p.beta(), loads=loads, guess=r)
    jacobian(r)


def _solver_batch() -> None:
    from solver import presets, solve_batch

    p = presets.get("three_tube")
    a = np.tile([0.3, -0.4, 0.2], (4, 1))
    res = solve_batch(p.robot, a, np.tile(p.beta(), (4, 1)))
    solve_batch(p.robot, a, np.tile(p.beta(), (4, 1)), guess=res.distal_angles)


def _env(dynamics: str) -> Callable[[], None]:
    def run() -> None:
        import gymnasium as gym

        import cannula_env  # noqa: F401  (registers the ids)

        for env_id in cannula_env.ENV_IDS:
            env = gym.make(env_id, dynamics=dynamics)
            env.reset(seed=0)
            for _ in range(3):
                env.step(env.action_space.sample())
            env.close()

    return run


def _safety() -> None:
    from cannula_env.safety import CLEARANCE, safe_step

    safe_step(np.zeros(2), (np.array([0.0, 1.0, 0.0]), CLEARANCE))


#: (name, what it compiles, function) in the order they run.
STAGES: tuple[tuple[str, str, Callable[[], None]], ...] = (
    ("solver", "solve, equilibria, follow", _solver),
    ("solver under load", "loaded solve and its Jacobian", _solver_loads),
    ("solver batch", "solve_batch (parallel kernels)", _solver_batch),
    ("env solver dynamics", "reset and step of both envs", _env("solver")),
    ("env MuJoCo dynamics", "model build, reset and step of both envs", _env("mujoco")),
    ("safety", "the projection of a step onto linearised margins", _safety),
)


def warm_up(stages: tuple[str, ...] | None = None, out=sys.stderr) -> dict[str, float]:
    """Run the stages (all by default); returns the wall time of each [s]."""
    times: dict[str, float] = {}
    todo = [s for s in STAGES if stages is None or s[0] in stages]
    t_all = time.perf_counter()
    for k, (name, what, fn) in enumerate(todo, 1):
        print(f"[{k}/{len(todo)}] compiling {name}: {what} ...", file=out, flush=True)
        t0 = time.perf_counter()
        fn()
        times[name] = time.perf_counter() - t0
        print(f"[{k}/{len(todo)}] {name}: {times[name]:.1f} s", file=out, flush=True)
    print(f"numba kernels ready ({time.perf_counter() - t_all:.1f} s)", file=out, flush=True)
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=[s[0] for s in STAGES], metavar="STAGE",
                    help="run only these stages (default: all): "
                    + ", ".join(repr(s[0]) for s in STAGES))
    args = ap.parse_args(argv)
    warm_up(tuple(args.only) if args.only else None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
