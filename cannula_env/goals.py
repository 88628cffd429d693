"""Goals from the reachable workspace: solver forward kinematics of random valid actuations.

:func:`reachable_tips` is the one place that turns actuations into tip positions for goal
sampling; each actuation is solved from scratch (the solver's default start:
torsion-free Newton, then continuation, then the conjugate-point test), via the solver's batched
forward kinematics (a serial loop over :func:`solver.solve` for small batches).
:func:`trace_points` checks that a sequence of points (a path) can be reached in turn from a
start actuation within the actuation limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Loads, Robot, jacobian, solve, solve_batch

from .actuation import ActuationLimits

__all__ = ["PlacementError", "TraceResult", "limited_step", "reachable_poses", "reachable_tips",
           "sample_goal", "sample_pose", "trace_points", "WithinSteps", "MAX_DRAWS"]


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


@dataclass(frozen=True, kw_only=True)
class WithinSteps:
    """Goals a controller can reach from the episode's start within a number of env steps.

    Attributes
    ----------
    rotations, translations : (n,) ndarray
        The start actuation [rad], [m].
    rotation_step, translation_step : float
        The largest change of one rotation [rad] and one translation [m] per env step.
    steps : int
        Goal actuations more than this many steps from the start
        (:meth:`ActuationLimits.steps_between`) are redrawn.
    """

    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    rotation_step: float
    translation_step: float
    steps: int

    def holds(self, limits: ActuationLimits, rotations: NDArray, translations: NDArray) -> bool:
        return limits.steps_between(self.rotations, self.translations, rotations, translations,
                                    self.rotation_step, self.translation_step) <= self.steps


#: Actuation draws :func:`sample_pose` makes at most for a goal within reach of the start
#: (``within``) before it gives up.
MAX_DRAWS = 1000


def sample_goal(robot: Robot, limits: ActuationLimits, rng: np.random.Generator, *,
                max_step: float | None = None, tol: float = 1e-9, tries: int = 20,
                within: WithinSteps | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A goal [m] from the reachable workspace and the actuation that reaches it.

    Draws valid actuations uniformly (``limits.sample`` with ``rng``), those out of reach of
    the start (``within``, if given) drawn again, until one has a stable equilibrium (at most
    ``tries`` solves). Returns (goal (3,), rotations (n,), translations (n,)).
    """
    goal, _, a, b = sample_pose(robot, limits, rng, max_step=max_step, tol=tol, tries=tries,
                                within=within)
    return goal, a, b


def sample_pose(robot: Robot, limits: ActuationLimits, rng: np.random.Generator, *,
                max_step: float | None = None, tol: float = 1e-9, tries: int = 20,
                within: WithinSteps | None = None
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.float64]]:
    """A reachable tip pose and the actuation that reaches it, drawn as :func:`sample_goal`
    draws goals. Returns (tip (3,) [m], unit tip tangent (3,), rotations (n,) [rad],
    translations (n,) [m])."""
    solves = 0
    for _ in range(MAX_DRAWS if within is not None else tries):
        a, b = limits.sample(rng)
        if within is not None and not within.holds(limits, a, b):
            continue
        tips, tangents, ok = reachable_poses(robot, a, b, max_step=max_step, tol=tol)
        if ok[0]:
            return tips[0], tangents[0], a, b
        solves += 1
        if solves >= tries:
            break
    if solves < tries and within is not None:
        raise PlacementError(f"no goal actuation within goal_max_steps={within.steps} env steps "
                             f"of the start in {MAX_DRAWS} random actuations (raise "
                             "goal_max_steps, or set it to None)")
    raise PlacementError(f"no stable equilibrium found in {tries} random actuations")


@dataclass(frozen=True)
class TraceResult:
    """Result of :func:`trace_points`.

    Attributes
    ----------
    success : bool
        Every point was reached within the tolerance.
    errors : (K,) ndarray
        Tip distance [m] to each point after its iterations (NaN after the first miss).
    rotations, translations : (K, n) ndarray
        The actuation [rad], [m] that reached each point (NaN after the first miss).
    solves : int
        Solver calls made.
    message : str
    """

    success: bool
    errors: NDArray[np.float64]
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    solves: int
    message: str


def limited_step(J: NDArray, d: NDArray, limits: ActuationLimits, rotations: NDArray,
                 translations: NDArray, scale: NDArray, max_move: float) -> NDArray[np.float64]:
    """The resolved-rate step (2n,) in units of ``scale`` that moves the tip by ``d`` (3,) [m]
    to first order, with ``J`` (3, 2n) the tip Jacobian per unit.

    The minimum-norm least-squares solution, shortened uniformly (its direction kept) to at
    most ``max_move`` per component. A component that the actuation limits would stop at
    (``rotations``, ``translations``) is taken out and the step recomputed over the others (an
    active set), so that a tube resting on a limit does not divert the step of the rest.
    """
    n2 = J.shape[1]
    n = n2 // 2
    free = np.ones(n2, dtype=bool)
    for _ in range(n2):
        q = np.zeros(n2)
        q[free] = np.linalg.lstsq(J[:, free], d, rcond=None)[0]
        q *= min(1.0, max_move / max(float(np.max(np.abs(q))), 1e-300))
        dq = q * scale
        _, _, rep = limits.apply(rotations, translations, dq[:n], dq[n:])
        stopped = rep.hit & free
        if not stopped.any():
            break
        free &= ~stopped
        if not free.any():
            return np.zeros(n2)
    return q


def trace_points(robot: Robot, limits: ActuationLimits, rotations: ArrayLike,
                 translations: ArrayLike, points: ArrayLike, scale: ArrayLike, *,
                 tol: float = 1e-4, iterations: int = 10, max_move: float = 5.0,
                 max_step: float | None = None, solver_tol: float = 1e-9,
                 loads: Loads | None = None) -> TraceResult:
    """Bring the tip to each of ``points`` (K, 3) [m] in turn, from a valid actuation, by
    damped least-squares steps on the solver's tip Jacobian within ``limits``.

    Each iteration solves the equilibrium (warm-started from the previous one), takes the
    minimum-norm actuation change that removes the tip error to first order (in units of
    ``scale`` (2n,): rotations [rad], then translations [m] per unit, so that rotations and
    translations weigh alike), shortened to at most ``max_move`` units per component (the
    linearisation holds only nearby) with the limits' active set (:func:`limited_step`), and
    applies it through :meth:`ActuationLimits.apply`. A point counts as
    reached within ``tol`` [m] after at most ``iterations`` iterations; the next point starts
    from its actuation. ``loads`` (tip wrench, gravity) are those of every equilibrium. Success
    is a sufficient condition for the points to be reachable along
    one continuous motion of stable equilibria; a failure can be a local minimum of the
    least-squares descent rather than a point out of reach.
    """
    pts = np.atleast_2d(np.asarray(points, float))
    w = np.asarray(scale, float)
    a = np.array(rotations, float)
    b = np.array(translations, float)
    n = a.size
    k_pts = len(pts)
    errors = np.full(k_pts, np.nan)
    rots = np.full((k_pts, n), np.nan)
    trans = np.full((k_pts, n), np.nan)
    guess = None
    solves = 0
    for k, p in enumerate(pts):
        err = np.inf
        for it in range(iterations + 1):
            res = solve(robot, a, b, guess=guess, max_step=max_step, tol=solver_tol,
                        loads=loads)
            solves += 1
            if not (res.success and res.stable):
                return TraceResult(False, errors, rots, trans, solves,
                                   f"no stable equilibrium on the way to point {k}: "
                                   f"{res.message}")
            guess = res.distal_angles
            d = p - res.tip_position
            err = float(np.linalg.norm(d))
            if err <= tol or it == iterations:
                break
            q = limited_step(jacobian(res).actuation[:3] * w, d, limits, a, b, w, max_move)
            a, b, _ = limits.apply(a, b, q[:n] * w[:n], q[n:] * w[n:])
        errors[k] = err
        if err > tol:
            return TraceResult(False, errors, rots, trans, solves,
                               f"point {k} of {k_pts} not reached: {err * 1e3:.3g} mm after "
                               f"{iterations} iterations")
        rots[k], trans[k] = a, b
    return TraceResult(True, errors, rots, trans, solves, f"{k_pts} points reached")
