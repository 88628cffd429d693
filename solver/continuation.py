"""Following equilibria along an actuation path; folds and snapping (Section 4.3).

The robot is quasi-static: along a path it stays on the equilibrium branch it is on (each solve
starts from the previous distal angles) until that branch ends at a fold, where the stable and an
unstable equilibrium merge and vanish. There the robot snaps: it releases elastic energy and
lands on another stable equilibrium. The fold is located by bisection; the landing state is the
stable equilibrium just past the fold whose twist is nearest to the pre-snap twist (the dynamic
snap itself is resolved by the MuJoCo model, not here).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from .equilibria import equilibria
from .problem import DEFAULT_MAX_STEP, Problem, build_problem
from .solve import SolveResult, solve_problem
from .tubes import Robot, warn_if_degrees

if TYPE_CHECKING:
    from .loads import Loads

__all__ = ["SnapEvent", "FollowResult", "follow", "track"]


@dataclass(frozen=True, eq=False)
class SnapEvent:
    """The followed branch ended at a fold and the robot snapped.

    Attributes
    ----------
    segment : int
        Path segment (between path points ``segment`` and ``segment + 1``).
    fraction : float
        Position of the fold within the segment, in [0, 1].
    rotations, translations : (n,) ndarray
        Actuation at the fold [rad], [m] (to ``fold_tol``).
    before, after : SolveResult
        Last stable state on the vanished branch and the state landed on.
    energy_released : float
        before.energy - after.energy [J].
    """

    segment: int
    fraction: float
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    before: SolveResult
    after: SolveResult
    energy_released: float


@dataclass(frozen=True, eq=False)
class FollowResult:
    """Equilibria along a path.

    Attributes
    ----------
    states : tuple of SolveResult
        The state at each path point (K of them).
    snaps : tuple of SnapEvent
    success : bool
        False if the branch could not be followed (no stable state to land on, solver failure).
    message : str
    start_unique : bool
        Whether the start actuation had a single stable equilibrium.
    """

    states: tuple[SolveResult, ...]
    snaps: tuple[SnapEvent, ...]
    success: bool
    message: str
    start_unique: bool

    @property
    def tip_positions(self) -> NDArray[np.float64]:
        """(K, 3) innermost tip positions [m]."""
        return np.array([s.tip_position for s in self.states])


def _normalise_path(robot: Robot, path) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if isinstance(path, tuple) and len(path) == 2 and np.ndim(path[0]) == 2:
        rot = np.asarray(path[0], dtype=float)
        tr = np.zeros_like(rot) if path[1] is None else np.asarray(path[1], dtype=float)
    else:
        pts = list(path)
        rot = np.array([np.asarray(p[0], dtype=float) for p in pts])
        tr = np.array([np.zeros(robot.n) if p[1] is None else np.asarray(p[1], float)
                       for p in pts])
    if rot.ndim != 2 or rot.shape[1] != robot.n or tr.shape != rot.shape or len(rot) < 1:
        raise ValueError(
            f"path must be (rotations (K, {robot.n}), translations (K, {robot.n}) or None) or a "
            f"sequence of (rotations, translations) pairs; got shapes {rot.shape}, {tr.shape}"
        )
    return rot, tr


class _Tracker:
    """Quasi-static branch tracking between actuations (lean: distal angles only)."""

    def __init__(self, robot: Robot, model: str, max_step: float | None, tol: float,
                 max_angle: float, max_shift: float, fold_tol: float):
        self.robot, self.model, self.max_step, self.tol = robot, model, max_step, tol
        self.max_angle, self.max_shift, self.fold_tol = max_angle, max_shift, fold_tol
        self.fold_scale = 0.0  # a lower bound of the fold-location scale (load-only segments)

    def problem(self, a, b) -> Problem:
        return build_problem(self.robot, a, b, self.model, self.max_step)

    def attempt(self, prob: Problem, phi: NDArray[np.float64]):
        """Newton from phi; accept only a stable solution close to phi (same branch)."""
        args = (prob.s, prob.present, prob.comp, prob.ustar, prob.EI, prob.GJ, prob.translations)
        new, st, _, _ = K.newton(phi, *args, prob.offset, prob.trans, self.tol, 50)
        if st != K.STATUS_SUCCESS:
            return None
        # about a radian of distal change per accepted step at most: a larger jump left the branch
        if np.max(np.abs(new - phi)) > 1.0:
            return None
        stable, _ = K.stability(new, *args, prob.offset, prob.trans)
        return new if stable else None

    def at(self, a0, b0, a1, b1, frac: float):
        """The problem at fraction ``frac`` of the current segment."""
        return self.problem(a0 + frac * (a1 - a0), b0 + frac * (b1 - b0))

    def solve(self, prob, state) -> SolveResult:
        return solve_problem(prob, state, tol=self.tol)

    def state_of(self, result: SolveResult):
        return result.distal_angles

    def substeps(self, a0, b0, a1, b1) -> int:
        span = max(np.max(np.abs(a1 - a0)) / self.max_angle,
                   np.max(np.abs(b1 - b0)) / self.max_shift, 1e-300)
        return max(1, int(np.ceil(span)))

    def advance(self, phi, a0, b0, a1, b1, segment: int, snaps: list[SnapEvent]):
        """Move from actuation (a0, b0) at state phi to (a1, b1); returns the final state."""
        nsub = self.substeps(a0, b0, a1, b1)
        lam = 0.0
        dl = 1.0 / nsub
        scale = max(np.max(np.abs(a1 - a0)), np.max(np.abs(b1 - b0)) / 0.01, 1e-300)
        scale = max(scale, self.fold_scale)
        while lam < 1.0 - 1e-15:
            nxt = min(1.0, lam + dl)
            prob = self.at(a0, b0, a1, b1, nxt)
            new = self.attempt(prob, phi)
            if new is not None:
                phi, lam = new, nxt
                continue
            # the branch ends in (lam, nxt): bisect to the fold
            good, bad = lam, nxt
            while (bad - good) * scale > self.fold_tol:
                mid = 0.5 * (good + bad)
                pm = self.at(a0, b0, a1, b1, mid)
                trial = self.attempt(pm, phi)
                if trial is None:
                    bad = mid
                else:
                    good, phi = mid, trial
            pg = self.at(a0, b0, a1, b1, good)
            before = self.solve(pg, phi)
            pb = self.at(a0, b0, a1, b1, bad)
            landing = self.land(pb, before)
            if landing is None:
                raise _Lost(f"branch ended at segment {segment} (fraction {good:.6f}) and no "
                            "stable equilibrium was found to land on")
            snaps.append(SnapEvent(
                segment=segment, fraction=float(good), rotations=before.rotations,
                translations=before.translations, before=before, after=landing,
                energy_released=float(before.energy - landing.energy)))
            phi, lam = self.state_of(landing), bad
        return phi

    def land(self, prob: Problem, before: SolveResult) -> SolveResult | None:
        cands = [e for e in equilibria(self.robot, prob.rotations, prob.translations,
                                       model=self.model, max_step=self.max_step, tol=self.tol)
                 if e.stable]
        if not cands:
            return None

        def distance(e: SolveResult) -> float:
            if e.twist.shape == before.twist.shape:
                return float(np.nanmax(np.abs(e.twist - before.twist)))
            return float(np.max(np.abs(e.distal_angles - before.distal_angles)))

        return min(cands, key=distance)


class _Lost(RuntimeError):
    pass


def _start_state(robot, a, b, model, max_step, tol, start):
    if start is not None:
        phi = start.distal_angles if isinstance(start, SolveResult) else np.asarray(start, float)
        res = solve_problem(build_problem(robot, a, b, model, max_step), phi, tol=tol)
        return res, True
    eqs = [e for e in equilibria(robot, a, b, model=model, max_step=max_step, tol=tol) if e.stable]
    if not eqs:
        return None, False
    return eqs[0], len(eqs) == 1


def follow(robot: Robot, path, *, model: str = "torsion",
           start: SolveResult | ArrayLike | None = None, max_angle_step: float = 0.05,
           max_shift_step: float = 2e-3, fold_tol: float = 1e-6,
           max_step: float | None = DEFAULT_MAX_STEP, tol: float = 1e-10,
           loads: Loads | Sequence[Loads] | None = None,
           max_load_step: float = 0.1) -> FollowResult:
    """Follow the robot's equilibrium quasi-statically along an actuation path (and a load path).

    Parameters
    ----------
    robot : Robot
    path : tuple (rotations (K, n), translations (K, n) or None), or sequence of pairs
        Path points [rad], [m]; the actuation moves linearly between consecutive points.
    model : str
        As in :func:`solver.solve`.
    start : SolveResult or (n,) distal angles, optional
        State at the first path point. Default: the stable equilibrium there (the lowest-energy
        one if several; ``start_unique`` says whether it was unique, as the paper recommends
        starting from such a configuration, e.g. theta0 = 0).
    max_angle_step, max_shift_step : float
        Largest substep of any rotation [rad] / translation [m].
    fold_tol : float
        Fold location tolerance, in rotation [rad] (translations count 1 cm as 1 rad).
    max_step, tol : float
        Integration step [m] and Newton tolerance [rad].
    loads : Loads or sequence of K Loads, optional
        External loads (:class:`solver.Loads`): the same at every path point, or one per path
        point, blended linearly between points together with the actuation. A path whose
        actuation stays put while the loads grow is a continuation in the load magnitude; folds
        under load snap as in actuation.
    max_load_step : float
        Largest substep of the load, as a fraction of the larger load magnitude of a segment.

    Returns
    -------
    FollowResult
    """
    for name, v in (("max_angle_step", max_angle_step), ("max_shift_step", max_shift_step),
                    ("fold_tol", fold_tol)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name} must be > 0, got {v!r}")
    rot, tr = _normalise_path(robot, path)
    warn_if_degrees(rot, "follow")
    if loads is not None:
        from .loads import follow_loaded

        return follow_loaded(robot, rot, tr, loads, model=model, start=start,
                             max_angle_step=max_angle_step, max_shift_step=max_shift_step,
                             fold_tol=fold_tol, max_step=max_step, tol=tol,
                             max_load_step=max_load_step)
    first, unique = _start_state(robot, rot[0], tr[0], model, max_step, tol, start)
    if first is None or not first.success:
        return FollowResult((), (), False, "no stable equilibrium at the start of the path",
                            False)
    tracker = _Tracker(robot, model, max_step, tol, max_angle_step, max_shift_step, fold_tol)
    states = [first]
    snaps: list[SnapEvent] = []
    phi = first.distal_angles
    try:
        for j in range(len(rot) - 1):
            phi = tracker.advance(phi, rot[j], tr[j], rot[j + 1], tr[j + 1], j, snaps)
            res = solve_problem(tracker.problem(rot[j + 1], tr[j + 1]), phi, tol=tol)
            states.append(res)
    except _Lost as exc:
        return FollowResult(tuple(states), tuple(snaps), False, str(exc), unique)
    msg = f"followed {len(rot)} points, {len(snaps)} snap(s)"
    if not unique:
        msg += "; the start had several stable equilibria (lowest energy taken)"
    return FollowResult(tuple(states), tuple(snaps), True, msg, unique)


def track(robot: Robot, state: SolveResult | ArrayLike, rotations: ArrayLike,
          translations: ArrayLike | None, *, from_rotations: ArrayLike | None = None,
          from_translations: ArrayLike | None = None, model: str = "torsion",
          max_angle_step: float = 0.1, max_shift_step: float = 5e-3, fold_tol: float = 1e-5,
          max_step: float | None = DEFAULT_MAX_STEP, tol: float = 1e-10
          ) -> tuple[NDArray[np.float64], list[SnapEvent]]:
    """One quasi-static move from ``state`` to a new actuation (lean: returns distal angles).

    ``state`` is a SolveResult (its actuation is the start) or distal angles with
    ``from_rotations``/``from_translations``. Returns (distal angles at the new actuation, snap
    events); build the full state with ``solve(..., guess=phi)`` when needed.
    """
    if isinstance(state, SolveResult):
        phi, a0, b0 = state.distal_angles, state.rotations, state.translations
    else:
        phi = np.asarray(state, dtype=float)
        if from_rotations is None:
            raise ValueError("from_rotations is required when state is given as distal angles")
        a0 = np.asarray(from_rotations, float)
        b0 = np.zeros(robot.n) if from_translations is None else np.asarray(from_translations,
                                                                            float)
    a1 = np.asarray(rotations, float)
    b1 = np.zeros(robot.n) if translations is None else np.asarray(translations, float)
    tracker = _Tracker(robot, model, max_step, tol, max_angle_step, max_shift_step, fold_tol)
    snaps: list[SnapEvent] = []
    try:
        phi = tracker.advance(np.asarray(phi, float), a0, b0, a1, b1, 0, snaps)
    except _Lost as exc:
        raise RuntimeError(str(exc)) from exc
    return phi, snaps


def rotation_sweep(robot: Robot, tube: int, angles: Sequence[float] | NDArray[np.float64],
                   translations: ArrayLike | None = None,
                   others: Iterable[float] | None = None) -> tuple[NDArray, NDArray]:
    """A path that rotates one tube through ``angles`` [rad] with the others fixed."""
    angles = np.asarray(angles, dtype=float)
    base = np.zeros(robot.n) if others is None else np.asarray(list(others), float)
    rot = np.tile(base, (angles.size, 1))
    rot[:, tube] = angles
    tr = np.tile(np.zeros(robot.n) if translations is None else np.asarray(translations, float),
                 (angles.size, 1))
    return rot, tr
