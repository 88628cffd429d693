"""Goals from the reachable workspace: solver forward kinematics of random valid actuations.

:func:`reachable_tips` is the one place that turns actuations into tip positions for goal
sampling; each actuation is solved from scratch (the solver's default start:
torsion-free Newton, then continuation, then the conjugate-point test), via the solver's batched
forward kinematics (a serial loop over :func:`solver.solve` for small batches).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot, solve, solve_batch

from .actuation import ActuationLimits

__all__ = ["PlacementError", "reachable_tips", "reachable_poses", "sample_goal", "sample_pose"]


class PlacementError(RuntimeError):
    """No goal (or scene) could be placed for an episode's robot and start."""


def reachable_tips(robot: Robot, rotations: ArrayLike, translations: ArrayLike, *,
                   model: str = "torsion", max_step: float | None = None, tol: float = 1e-9
                   ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Tip positions of stable equilibria at actuations (B, n) (:func:`solver.solve_batch`).

    Returns tips (B, 3) [m] (NaN where ``ok`` is False) and ok (B,): converged and stable.
    """
    tips, _, ok = reachable_poses(robot, rotations, translations, model=model,
                                  max_step=max_step, tol=tol)
    return tips, ok


def reachable_poses(robot: Robot, rotations: ArrayLike, translations: ArrayLike, *,
                    model: str = "torsion", max_step: float | None = None, tol: float = 1e-9
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Tip poses of stable equilibria at actuations (B, n): tips (B, 3) [m], unit tip tangents
    (B, 3) (the third column of the solver's ``tip_frame``), both NaN where ``ok`` (B,) is
    False (not converged or not stable)."""
    rot = np.atleast_2d(np.asarray(rotations, float))
    tr = np.atleast_2d(np.asarray(translations, float))
    if len(rot) < 8:  # a parallel batch costs ~10 ms to start; a serial solve ~3 ms
        tips = np.full((len(rot), 3), np.nan)
        tangents = np.full((len(rot), 3), np.nan)
        ok = np.zeros(len(rot), dtype=bool)
        for k in range(len(rot)):
            r = solve(robot, rot[k], tr[k], model=model, max_step=max_step, tol=tol)
            if r.success and r.stable and np.all(np.isfinite(r.tip_position)):
                tips[k], tangents[k], ok[k] = r.tip_position, r.tip_frame[:, 2], True
        return tips, tangents, ok
    res = solve_batch(robot, rot, tr, model=model, max_step=max_step, tol=tol,
                      check_stability=True)
    ok = res.success & res.stable & np.all(np.isfinite(res.tip_positions), axis=1)
    tips = np.where(ok[:, None], res.tip_positions, np.nan)
    tangents = np.where(ok[:, None], res.tip_frames[:, :, 2], np.nan)
    return tips, tangents, ok


def sample_goal(robot: Robot, limits: ActuationLimits, rng: np.random.Generator, *,
                max_step: float | None = None, tol: float = 1e-9, tries: int = 20
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A goal [m] from the reachable workspace and the actuation that reaches it.

    Draws valid actuations uniformly (``limits.sample`` with ``rng``) until one has a stable
    equilibrium. Returns (goal (3,), rotations (n,), translations (n,)).
    """
    goal, _, a, b = sample_pose(robot, limits, rng, max_step=max_step, tol=tol, tries=tries)
    return goal, a, b


def sample_pose(robot: Robot, limits: ActuationLimits, rng: np.random.Generator, *,
                max_step: float | None = None, tol: float = 1e-9, tries: int = 20
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.float64]]:
    """A reachable tip pose and the actuation that reaches it, drawn as :func:`sample_goal`
    draws goals. Returns (tip (3,) [m], unit tip tangent (3,), rotations (n,) [rad],
    translations (n,) [m])."""
    for _ in range(tries):
        a, b = limits.sample(rng)
        tips, tangents, ok = reachable_poses(robot, a, b, max_step=max_step, tol=tol)
        if ok[0]:
            return tips[0], tangents[0], a, b
    raise PlacementError(f"no stable equilibrium found in {tries} random actuations")
