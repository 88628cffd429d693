"""Batched forward kinematics: many actuations at once (workspace sampling, calibration, sweeps)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from ._jit import parallel_chunksize
from .problem import DEFAULT_MAX_STEP, _validate_numerics, auto_step, build_problem, model_code
from .solve import solve
from .tubes import ActuationError, Robot, warn_if_degrees

if TYPE_CHECKING:
    from .loads import Loads

__all__ = ["BatchResult", "solve_batch", "validate_actuations"]

#: Largest default step [m] of :func:`solve_batch` (``solve`` caps at 4 mm for dense output).
BATCH_STEP_CAP = 1e-2
#: Rows a thread of the loaded batch takes at a time (dynamic scheduling: a loaded row costs
#: ~0.5 ms, so the hand-out costs nothing, and a thread slowed by a busy core takes fewer).
LOADED_CHUNK = 16


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Tip poses of B actuations.

    Attributes
    ----------
    tip_positions : (B, 3) ndarray
        Innermost tip positions [m] (NaN where the solve failed).
    tip_frames : (B, 3, 3) ndarray
        Backbone frames at the tip (NaN where the solve failed).
    distal_angles : (B, n) ndarray
        Shooting unknowns [rad] (warm starts for a next batch).
    success : (B,) bool
    status : (B,) int
        As :attr:`solver.SolveResult.status`.
    residual : (B,) float
        Proximal residual [rad].
    stable : (B,) bool
        Conjugate-point test (False where not checked or failed).
    """

    tip_positions: NDArray[np.float64]
    tip_frames: NDArray[np.float64]
    distal_angles: NDArray[np.float64]
    success: NDArray[np.bool_]
    status: NDArray[np.int64]
    residual: NDArray[np.float64]
    stable: NDArray[np.bool_]


def validate_actuations(robot: Robot, rotations: ArrayLike, translations: ArrayLike | None
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Vectorised :func:`solver.validate_actuation` over rows; the error names the first bad row."""
    n = robot.n
    a = np.asarray(rotations, dtype=float)
    if a.ndim != 2 or a.shape[1] != n:
        raise ActuationError(f"rotations must have shape (B, {n}), got {a.shape}")
    b = np.zeros_like(a) if translations is None else np.asarray(translations, dtype=float)
    if b.shape != a.shape:
        raise ActuationError(f"translations must have shape {a.shape}, got {b.shape}")
    L = robot.lengths
    eps = 1e-12
    bad = ~np.all(np.isfinite(a), axis=1) | ~np.all(np.isfinite(b), axis=1)
    bad |= np.any(b > eps, axis=1) | np.any(b + L < -eps, axis=1)
    if n > 1:
        bad |= np.any(b[:, :-1] > b[:, 1:] + eps, axis=1)
        tips = b + L
        bad |= np.any(tips[:, :-1] < tips[:, 1:] - eps, axis=1)
    if np.any(bad):
        row = int(np.argmax(bad))
        from .tubes import validate_actuation

        try:
            validate_actuation(robot, a[row], b[row])
        except ActuationError as exc:
            raise ActuationError(f"row {row}: {exc}") from None
    return a, np.minimum(b, 0.0)


def solve_batch(robot: Robot, rotations: ArrayLike, translations: ArrayLike | None = None, *,
                model: str = "torsion", guess: ArrayLike | None = None,
                max_step: float | None = DEFAULT_MAX_STEP, tol: float = 1e-10, maxiter: int = 50,
                check_stability: bool = True, min_steps: int = 2,
                loads: Loads | None = None) -> BatchResult:
    """Solve B actuations (tips only), in parallel over the available cores.

    Parameters
    ----------
    robot : Robot
    rotations, translations : (B, n) array_like
        Actuations [rad], [m], innermost first (translations default to 0).
    guess : (B, n) array_like, optional
        Distal angles to start each Newton from (e.g. the previous batch on a path); default as
        :func:`solver.solve`.
    max_step : float, optional
        Largest integration step [m]; default min(10 mm, 0.1 / max precurvature), under
        ``loads`` each row's own loaded step (:func:`solver.loads.default_steps` with a 10 mm
        cap), so that a row's answer does not depend on the other rows of its batch.
    check_stability : bool
        Run the conjugate-point test on each solution started from ``guess`` (about 20 % of
        the cost; under ``loads`` a row whose full-load Newton is not kept is always tested,
        see below). Without a guess the default strategy always checks stability.
    loads : Loads, optional
        The same external loads on every row (:class:`solver.Loads`), solved as
        :func:`solver.solve` does: without ``guess``, a row whose coupling makes the stable
        equilibrium unique goes straight to full load from the torsion-free state (kept if
        stable); the other rows solve the unloaded equilibrium first (from ``guess`` or the
        default strategy), then the loaded one from it (Newton at full load, load continuation
        if needed; an unstable full-load answer is replaced by the load continuation's where that
        one is stable, whatever ``check_stability``). ``distal_angles`` are the loaded
        solutions' twist angles at the tubes' tips
        (as :attr:`SolveResult.distal_angles`; a row that failed keeps its unloaded start's), a
        warm start for the next ``guess``; ``stable`` is the loaded test (checked if
        ``check_stability`` or without a guess).

    Returns
    -------
    BatchResult
    """
    code = model_code(model)
    a, b = validate_actuations(robot, rotations, translations)
    steps = None  # per-row steps under loads (each row's own load bound)
    if max_step is None and loads is not None and not loads.is_zero:
        from .loads import default_steps

        steps = default_steps(robot, loads, b, cap=BATCH_STEP_CAP)
        max_step = float(np.min(steps))
    if max_step is None:
        # tips only: the node spacing does not matter for the output, so the step is set by
        # accuracy alone (h kappa = 0.1 keeps the tip within ~1e-9 m, benchmarks/solver.md)
        max_step = auto_step(robot, cap=BATCH_STEP_CAP)
    _validate_numerics(max_step, min_steps)
    if steps is None:
        steps = np.full(a.shape[0], float(max_step))
    warn_if_degrees(a, "solve_batch")
    B, n = a.shape
    if model == "planar":
        from .problem import _check_planar

        for row in range(B):
            _check_planar(robot, a[row])
    use_guess = guess is not None
    g = np.zeros((B, n)) if guess is None else np.asarray(guess, dtype=float)
    if g.shape != (B, n) or not np.all(np.isfinite(g)):
        raise ValueError(f"guess must be finite with shape {(B, n)}, got {g.shape}")
    loaded = loads is not None and not loads.is_zero
    if loaded and robot.all_constant and not callable(loads.distributed_force):  # type: ignore[union-attr]
        from . import _loaded_kernels as LK

        assert loads is not None
        ucon = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        weights = np.array([t.linear_density * np.array(loads.gravity) for t in robot.tubes])
        fdc = np.zeros(3) if loads.distributed_force is None else np.array(
            loads.distributed_force, dtype=float)
        with parallel_chunksize(LOADED_CHUNK):
            tips, frames, phis, status, resid, stable = LK.solve_batch_const(
                a, b, robot.lengths, robot.straight_lengths, ucon, robot.bending_stiffness,
                robot.torsional_stiffness, code, steps, int(min_steps),
                0.0 if code == K.MODEL_BENDING else 1.0, float(tol), int(maxiter), g, use_guess,
                bool(check_stability), weights, fdc, loads.distributed_force is not None,
                np.array(loads.tip_force), np.array(loads.tip_moment))
    elif robot.all_constant and not loaded:
        ucon = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        tips, frames, phis, status, resid, stable, rule = K.solve_batch_const(
            a, b, robot.lengths, robot.straight_lengths, ucon, robot.bending_stiffness,
            robot.torsional_stiffness, code, float(max_step), int(min_steps),
            0.0 if code == K.MODEL_BENDING else 1.0, float(tol), int(maxiter), g, use_guess,
            bool(check_stability))
        if not use_guess:
            _default_rule_rows(robot, a, b, model, float(max_step), int(min_steps), float(tol),
                               int(maxiter), np.flatnonzero(rule), tips, frames, phis, status,
                               resid, stable)
    else:  # callables (precurvature, distributed force) run in Python, one actuation at a time
        tips = np.full((B, 3), np.nan)
        frames = np.full((B, 3, 3), np.nan)
        phis = np.zeros((B, n))
        status = np.zeros(B, dtype=np.int64)
        resid = np.zeros(B)
        stable = np.zeros(B, dtype=bool)
        for row in range(B):
            r = solve(robot, a[row], b[row], model=model, guess=g[row] if use_guess else None,
                      max_step=float(steps[row]), tol=tol, maxiter=maxiter, min_steps=min_steps,
                      loads=loads)
            tips[row], frames[row], phis[row] = r.tip_position, r.tip_frame, r.distal_angles
            status[row], resid[row], stable[row] = r.status, r.residual, r.stable
    return BatchResult(tip_positions=tips, tip_frames=frames, distal_angles=phis,
                       success=status == K.STATUS_SUCCESS, status=status, residual=resid,
                       stable=stable & (status == K.STATUS_SUCCESS))


def _default_rule_rows(robot: Robot, a, b, model: str, max_step: float, min_steps: int,
                       tol: float, maxiter: int, rows, tips, frames, phis, status, resid, stable
                       ) -> None:
    """Rows where :func:`solver.solve`'s default rule may choose another equilibrium than the
    compiled batch, solved again with it, in place.

    The compiled batch starts a row from the torsion-free state only where the default rule
    keeps that start: in the full model with no tube pair coupled past the bifurcation (chi <
    1: the stable equilibrium is unique), and the state is stable. Elsewhere the rule follows
    the branch from the aligned configuration, which the batch does not, so those rows (coupled
    translations, other models, or a torsion-free start that failed or is unstable: the
    kernel's ``rule`` flags) run the rule itself, one by one.
    """
    from .solve import solve_problem

    for row in rows:
        r = solve_problem(build_problem(robot, a[row], b[row], model, max_step, min_steps),
                          tol=tol, maxiter=maxiter)
        tips[row], frames[row], phis[row] = r.tip_position, r.tip_frame, r.distal_angles
        status[row], resid[row], stable[row] = r.status, r.residual, r.stable
