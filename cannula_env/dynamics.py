"""Dynamics behind the environments: how the robot responds to a new actuation.

:class:`Dynamics` is the interface the environments use; two implementations:

* :class:`SolverDynamics`: quasi-static, the solver's branch tracker
  (:class:`solver.BranchTracker`): the robot stays on the equilibrium branch it is on, and
  where that branch ends at a fold it snaps to another stable equilibrium, releasing elastic
  energy. Options: :class:`solver.TrackerOptions`.
* :class:`MujocoDynamics`: the MuJoCo rod model of :mod:`models` (discrete elastic rods), a
  fixed number of mj_steps per env step (frame skip), or settled after each actuation change;
  snaps from a quasi-static shadow (:mod:`cannula_env.snaps`). Options: :class:`MujocoOptions`.

:func:`dynamics_options` is the one mapping from the env's flat :class:`EnvConfig` to these.
Both report failures (no stable equilibrium, solver divergence, MuJoCo instability) as a
:class:`StepResult` with ``ok=False`` and a message, never as NaN shapes.
"""

from __future__ import annotations

import abc
import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import BranchTracker, Loads, Robot, TrackerOptions, TrackStep, solve

from .snaps import SnapDetector, SnapOptions

if TYPE_CHECKING:  # pragma: no cover
    from .config import EnvConfig

__all__ = ["Dynamics", "DynamicsError", "end_tangent", "StepResult", "SolverDynamics",
           "MujocoDynamics", "MujocoOptions", "make_dynamics", "dynamics_options"]


class DynamicsError(RuntimeError):
    """The dynamics cannot place the robot at an actuation (e.g. no stable equilibrium)."""


@dataclass(frozen=True, eq=False)
class StepResult:
    """Outcome of one :meth:`Dynamics.step`.

    Attributes
    ----------
    ok : bool
        False if the dynamics failed; the state is then unchanged (the previous one).
    tip_position : (3,) ndarray
        Innermost tip position [m] after the step (before it if not ``ok``).
    snaps : int
        Snap events during the step (the followed branch vanished).
    energy_released : float
        Elastic energy released by those snaps [J].
    message : str
        Why the step failed ("" if ok).
    fallback : bool
        The fast path was rejected and the full branch tracker ran (fold search, snapping).
    """

    ok: bool
    tip_position: NDArray[np.float64]
    snaps: int = 0
    energy_released: float = 0.0
    message: str = ""
    fallback: bool = False
    details: dict = field(default_factory=dict)


class Dynamics(abc.ABC):
    """Interface between the environments and a robot simulation."""

    name: str = "abstract"

    @abc.abstractmethod
    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike,
              loads: Loads | None = None) -> None:
        """Place ``robot`` (it may differ from the last one: domain randomisation) at an
        actuation, in a stable state, under ``loads`` (tip force and moment in the base frame,
        kept until the next reset; None: unloaded). Raises :class:`DynamicsError` if there is
        none."""

    @abc.abstractmethod
    def step(self, rotations: ArrayLike, translations: ArrayLike) -> StepResult:
        """Move to a new (valid) actuation."""

    @property
    @abc.abstractmethod
    def tip_position(self) -> NDArray[np.float64]:
        """(3,) innermost tip [m] (a copy)."""

    @abc.abstractmethod
    def tube_polylines(self) -> list[NDArray[np.float64]]:
        """Per tube (innermost first), the backbone points [m] of its part beyond the exit."""

    @property
    def tip_direction(self) -> NDArray[np.float64]:
        """(3,) unit backbone tangent at the innermost tip (:func:`end_tangent` of the
        innermost tube's backbone points)."""
        return end_tangent(self.tube_polylines()[0])

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        """(n,) each tube's twist angle psi_i at its own tip [rad] (solver convention): which
        equilibrium branch the robot is on (``observe_branch`` needs it)."""
        raise NotImplementedError(f"{type(self).__name__} does not report distal angles "
                                  "(needed by observe_branch=True)")

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources."""


def end_tangent(points: ArrayLike) -> NDArray[np.float64]:
    """Unit tangent at the last of a curve's points (m, 3), m >= 2.

    Derivative of the quadratic through the last three points in chord length (one-sided
    second-order difference): for a smooth backbone sampled every h with curvature kappa the
    error is about (kappa h)^2 / 3 rad (on the solver tracker's backbone of the three-tube
    preset, 1e-5 rad from the solver's tip frame over 30 random states); with two points,
    the direction of the last chord. Points closer than 1e-12 m to their successor are dropped.
    """
    p = np.asarray(points, dtype=np.float64)
    keep = np.ones(len(p), dtype=bool)
    keep[:-1] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-12
    p = p[keep]
    if len(p) < 2:
        raise ValueError("end_tangent needs at least two distinct points")
    if len(p) == 2:
        t = p[1] - p[0]
    else:
        h1 = float(np.linalg.norm(p[-2] - p[-3]))
        h2 = float(np.linalg.norm(p[-1] - p[-2]))
        # Lagrange quadratic through s = -h1 - h2, -h2, 0, differentiated at 0
        t = (h2 / (h1 * (h1 + h2))) * p[-3] - ((h1 + h2) / (h1 * h2)) * p[-2] \
            + ((h1 + 2 * h2) / (h2 * (h1 + h2))) * p[-1]
    return t / np.linalg.norm(t)


def _with(options, overrides: dict[str, Any]):
    return dataclasses.replace(options, **overrides) if overrides else options


def polylines(tracker: BranchTracker) -> list[NDArray[np.float64]]:
    """Per tube, the backbone points [m] of a tracker's state up to that tube's tip."""
    a, b = tracker.actuation
    tips = np.maximum(b + tracker.robot.lengths, 0.0)
    s, pos = tracker.nodes, tracker.positions
    out = []
    for t in tips:
        k = int(np.searchsorted(s, t - 1e-12, side="left"))
        k = min(max(k, 0), s.size - 1)
        out.append(pos[: k + 1].copy())
    return out


def step_result(out: TrackStep) -> StepResult:
    """A tracker step as the environments' StepResult."""
    if not out.success:
        return StepResult(ok=False, tip_position=out.tip_position, fallback=out.fallback,
                          message=f"solver: {out.message}")
    details: dict[str, Any] = {}
    if out.fallback:
        details["fast_path_code"] = int(out.fast_status)
    if out.snaps:
        details["snap_rotations"] = [e.rotations.tolist() for e in out.snaps]
        details["snap_translations"] = [e.translations.tolist() for e in out.snaps]
    return StepResult(ok=True, tip_position=out.tip_position, snaps=len(out.snaps),
                      energy_released=float(out.energy_released), fallback=out.fallback,
                      details=details)


class SolverDynamics(Dynamics):
    """Quasi-static equilibria from the solver's branch tracker, with snapping.

    Parameters
    ----------
    options : solver.TrackerOptions, optional
        Its fields may also be given as keywords (``SolverDynamics(stability="full")``).
    """

    name = "solver"

    def __init__(self, options: TrackerOptions | None = None, **overrides: Any):
        self.options = _with(options or TrackerOptions(), overrides)
        self.tracker: BranchTracker | None = None
        self.stats = {"steps": 0, "fallbacks": 0, "snaps": 0, "failures": 0}

    @property
    def robot(self) -> Robot | None:
        return None if self.tracker is None else self.tracker.robot

    @property
    def max_step(self) -> float | None:
        """Integration step in use [m] (None before the first reset)."""
        return None if self.tracker is None else self.tracker.max_step

    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike,
              loads: Loads | None = None) -> None:
        if self.tracker is None or self.tracker.robot is not robot:
            try:
                self.tracker = BranchTracker(robot, self.options)
            except ValueError as exc:
                raise ValueError(f"SolverDynamics: {exc}") from exc
        out = self.tracker.start(rotations, translations, loads=loads)
        if not out.success:
            raise DynamicsError(out.message)

    def step(self, rotations: ArrayLike, translations: ArrayLike) -> StepResult:
        self.stats["steps"] += 1
        out = self.tracker.step(rotations, translations)
        self.stats["fallbacks"] += out.fallback
        self.stats["snaps"] += len(out.snaps)
        self.stats["failures"] += not out.success
        return step_result(out)

    @property
    def tip_position(self) -> NDArray[np.float64]:
        return self.tracker.tip_position

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        """(n,) distal twist angles of the current state [rad] (the branch being followed)."""
        return self.tracker.distal_angles

    @property
    def actuation(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.tracker.actuation

    @property
    def tip_direction(self) -> NDArray[np.float64]:
        """(3,) unit tip tangent: the third column of the solver's tip frame
        (:func:`solver.solve` from the tracked state, one Newton iteration on the tracker's
        grid); under loads, :func:`end_tangent` of the tracked backbone."""
        tr = self.tracker
        if tr.loads is None:
            a, b = tr.actuation
            r = solve(tr.robot, a, b, model=self.options.model, guess=tr.distal_angles,
                      max_step=tr.max_step)
            if r.success:
                return r.tip_frame[:, 2].copy()
        return end_tangent(self.tube_polylines()[0])

    def stable_now(self) -> bool:
        """Full conjugate-point test of the current state (for checks; not used per step)."""
        return self.tracker.stable()

    def tube_polylines(self) -> list[NDArray[np.float64]]:
        return polylines(self.tracker)


@dataclass(frozen=True, kw_only=True)
class MujocoOptions:
    """Options of :class:`MujocoDynamics`.

    Parameters
    ----------
    segments_per_tube : int
        Rod segments over the longest exposed length (``models.build``), >= 4.
    max_exposed_length : float, optional
        Grid end [m]: the longest innermost exposed length the episode may reach (the env sets
        it from the translation limits). Default: the whole innermost tube.
    substeps : int
        mj_steps per env step in frame-skip mode, >= 1.
    settle : bool
        Quasi-static mode (see :class:`MujocoDynamics`).
    max_substeps : int
        mj_step budget per env step in quasi-static mode, >= 1.
    tip_speed_tol, residual_tol : float
        Settling tolerances [m/s], [m].
    patience : int
        Consecutive calm steps needed (quasi-static mode and reset).
    reset_substeps : int
        mj_step budget to settle at reset (both modes start from rest).
    model_options : dict, optional
        ``models.ModelOptions`` fields on top of the backend's dynamics defaults
        (:func:`models.dynamics_options`).
    build_translations : tuple of float, optional
        Translations [m] to compile the model at (every section must be at least one segment
        long there; the env passes the preset's default set); then it moves to each start.
    snaps : SnapOptions
        Snap detection (:mod:`cannula_env.snaps`).
    """

    segments_per_tube: int = 20
    max_exposed_length: float | None = None
    substeps: int = 6
    settle: bool = False
    max_substeps: int = 60
    tip_speed_tol: float = 1e-4
    residual_tol: float = 1e-6
    patience: int = 2
    reset_substeps: int = 3000
    model_options: dict | None = None
    build_translations: tuple[float, ...] | None = None
    snaps: SnapOptions = field(default_factory=SnapOptions)

    def __post_init__(self) -> None:
        for name, low in (("segments_per_tube", 4), ("substeps", 1), ("max_substeps", 1),
                          ("patience", 1), ("reset_substeps", 1)):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < low:
                raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
        for name in ("tip_speed_tol", "residual_tol"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a number > 0, got {v!r}")
        if self.max_exposed_length is not None and not self.max_exposed_length > 0:
            raise ValueError(f"max_exposed_length must be > 0 [m], got "
                             f"{self.max_exposed_length!r}")
        if self.build_translations is not None:
            object.__setattr__(self, "build_translations",
                               tuple(float(x) for x in self.build_translations))
        if self.model_options is not None and not isinstance(self.model_options, dict):
            raise ValueError(f"model_options must be a dict of models.ModelOptions fields, got "
                             f"{self.model_options!r}")
        if not isinstance(self.snaps, SnapOptions):
            raise ValueError(f"snaps must be a SnapOptions, got {self.snaps!r}")

    @property
    def snap_window(self) -> int:
        """The snap persistence window in env steps."""
        if self.snaps.window is not None:
            return self.snaps.window
        return 1 if self.settle else 8


class MujocoDynamics(Dynamics):
    """The MuJoCo rod model of :mod:`models` (flex discrete elastic rods) as the robot's dynamics.

    Two modes:

    * frame skip (default, ``settle=False``): each env step commands the new actuation
      (``RodModel.set_actuation``) and runs ``substeps`` mj_steps, as Gymnasium's MuJoCo envs do.
      The rod is a real (mass-scaled, heavily damped) dynamic system: after a command it relaxes
      towards the new equilibrium over a few env steps (the env's default options remove ~75 %
      of the remaining tip error per mj_step), so a moving robot lags its quasi-static shape and
      a held one converges to it. ``details["settled"]`` reports whether the tip speed is below
      ``tip_speed_tol`` at the end of the step.
    * quasi-static (``settle=True``): mj_step until the rod is static (tip speed and vertex
      motion below the tolerances for ``patience`` consecutive steps) or ``max_substeps`` have
      run (then ``details["settled"]`` is False).

    Snaps come from :class:`cannula_env.snaps.SnapDetector`: a quasi-static shadow of the
    solver follows the branch the rod is on and snaps at its folds (energy measured,
    ``details["energy_measured"]``); a persistent departure of the rod's twists from the shadow's
    counts as a dynamic jump. On NaN/Inf or a
    MuJoCo warning the step fails and the state before it is restored.

    Parameters
    ----------
    options : MujocoOptions, optional
        Its fields may also be given as keywords (``MujocoDynamics(settle=True)``).
    """

    name = "mujoco"

    def __init__(self, options: MujocoOptions | None = None, **overrides: Any):
        try:
            import models
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise NotImplementedError(
                "dynamics='mujoco' needs the MuJoCo rod model package `models` and mujoco>=4; "
                f"import failed ({exc}); use dynamics='solver'") from exc
        self._models = models
        self.options = o = _with(options or MujocoOptions(), overrides)
        self._settle = models.SettleOptions(tip_speed_tol=o.tip_speed_tol,
                                            residual_tol=o.residual_tol, patience=o.patience,
                                            max_steps=o.max_substeps)
        self._reset_settle = dataclasses.replace(self._settle, max_steps=o.reset_substeps)
        self.robot: Robot | None = None
        self.rod = None
        self._cache: dict = {}
        self.snap_detector = SnapDetector(o.snaps, o.snap_window)
        self.stats = {"steps": 0, "substeps": 0, "unsettled": 0, "snaps": 0, "failures": 0,
                      "builds": 0}

    # ------------------------------------------------------------------ setup
    def _build(self, robot: Robot, a, b) -> None:
        """Compile the model at the build translations (every section at least one segment
        long; the preset's default set), else at the start; it then moves anywhere."""
        models = self._models
        o = self.options
        smax = float(robot.lengths[0]) if o.max_exposed_length is None else o.max_exposed_length
        opts = models.dynamics_options(**{**(o.model_options or {}),
                                          "max_exposed_length": float(smax)})
        starts = [b] if o.build_translations is None else [np.array(o.build_translations), b]
        rod, err = None, None
        for bb in starts:
            try:
                rod = models.build(robot, segments_per_tube=o.segments_per_tube,
                                   rotations=np.zeros(robot.n), translations=bb, options=opts)
                break
            except (models.DiscretisationError, ValueError) as exc:
                err = exc
        if rod is None:
            raise DynamicsError(f"mujoco: cannot build a {o.segments_per_tube}-segment model at "
                                f"translations {[np.asarray(x).tolist() for x in starts]} m: "
                                f"{err}") from err
        self.close()
        self.rod = rod
        self.robot = robot
        self.stats["builds"] += 1

    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike,
              loads: Loads | None = None) -> None:
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        if loads is not None and loads.is_zero:
            loads = None
        if loads is not None and not (loads.gravity == (0.0, 0.0, 0.0)
                                      and loads.distributed_force is None):
            raise ValueError("MujocoDynamics takes tip loads only (gravity is a model option: "
                             "mujoco_options={'gravity': True})")
        f = np.zeros(3) if loads is None else np.asarray(loads.tip_force, float)
        m = np.zeros(3) if loads is None else np.asarray(loads.tip_moment, float)
        key = (a.tobytes(), b.tobytes(), f.tobytes(), m.tobytes())
        if self.rod is None or robot is not self.robot:
            self._build(robot, a, b)
        self.rod.set_tip_wrench(f, m)  # the solver's base frame is the model's world frame
        if key in self._cache:  # same robot, start and load: restore the settled state
            self.rod.set_state(self._cache[key])
            self.snap_detector.restart(robot, a, b, self._distal(), loads)
            return
        try:
            self.rod.set_actuation(a, b)
            self.rod.reset()  # restart from the torsion-free shape at this actuation
        except ValueError as exc:  # ActuationError: outside the model's range
            raise DynamicsError(f"mujoco: cannot place the model at rotations {a.tolist()} "
                                f"rad, translations {b.tolist()} m: {exc}") from exc
        try:
            res = self.rod.settle(self._reset_settle)
        except self._models.ModelInstabilityError as exc:
            raise DynamicsError(f"mujoco: unstable while settling at reset: {exc}") from exc
        self._last_settle = res
        if len(self._cache) >= 16:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = self.rod.get_state()
        # restore it at once (mj_forward): a fresh start and a cached one are then bit-identical
        self.rod.set_state(self._cache[key])
        self.snap_detector.restart(robot, a, b, self._distal(), loads)

    def _distal(self) -> NDArray[np.float64] | None:
        """(n,) the rod's distal twists psi_i(L_i) [rad] (solver convention)."""
        return np.asarray(self.rod.psi_at_tips(), float)

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        d = self._distal()
        assert d is not None
        return d

    # ------------------------------------------------------------------ stepping
    def _advance(self) -> tuple[bool, int, NDArray[np.float64]]:
        """Run the mode's mj_steps; returns (settled, mj_steps run, innermost tip)."""
        rod, o = self.rod, self.options
        if o.settle:
            res = rod.settle(self._settle)
            return bool(res.converged), int(res.steps), rod.tip_positions()[0]
        rod.step(o.substeps)
        speed = float(rod.tip_speed())
        tip = rod.tip_positions()[0]
        return speed < o.tip_speed_tol, o.substeps, tip

    def move(self, rotations: ArrayLike, translations: ArrayLike):
        """The rod part of :meth:`step` (no snap detection): command and advance.

        Returns (StepResult of a failure, None) or (None, (settled, substeps, tip, psi)).
        Vector envs run it for many rods in threads (mj_step releases the GIL).
        """
        rod = self.rod
        self.stats["steps"] += 1
        saved = rod.get_state()
        try:
            rod.set_actuation(np.asarray(rotations, float), np.asarray(translations, float))
            settled, nsub, tip = self._advance()
            if not np.all(np.isfinite(tip)):
                raise self._models.ModelInstabilityError("non-finite tip position")
            psi = self._distal()
            if psi is not None and not np.all(np.isfinite(psi)):
                raise self._models.ModelInstabilityError("non-finite twist read-out")
        except (self._models.ModelInstabilityError, ValueError) as exc:
            self.stats["failures"] += 1
            rod.set_state(saved)
            for w in rod.data.warning:  # the model's health check counts past warnings too
                w.number = 0
                w.lastinfo = 0
            return StepResult(ok=False, tip_position=rod.tip_positions()[0].copy(),
                              message=f"mujoco: {exc}"), None
        self.stats["substeps"] += nsub
        if not settled:
            self.stats["unsettled"] += 1
        return None, (settled, nsub, np.array(tip, dtype=float), psi)

    def finish(self, moved, report) -> StepResult:
        """The StepResult of a :meth:`move` and its :class:`SnapReport`."""
        settled, nsub, tip, _psi = moved
        self.stats["snaps"] += report.snaps
        return StepResult(ok=True, tip_position=tip, snaps=report.snaps,
                          energy_released=report.energy_released,
                          details={"settled": settled, "substeps": nsub,
                                   "off_branch_twist": report.off_branch,
                                   "energy_measured": report.measured,
                                   "shadow_ok": self.snap_detector.ok})

    def step(self, rotations: ArrayLike, translations: ArrayLike) -> StepResult:
        failed, moved = self.move(rotations, translations)
        if failed is not None:
            return failed
        report = self.snap_detector.update(self.robot, moved[3], self.rod.rotations,
                                           self.rod.translations)
        return self.finish(moved, report)

    # ------------------------------------------------------------------ state
    @property
    def tip_position(self) -> NDArray[np.float64]:
        return np.array(self.rod.tip_positions()[0], dtype=float)

    def tube_polylines(self) -> list[NDArray[np.float64]]:
        bb = self.rod.backbone()
        out = []
        for i in range(self.robot.n):
            keep = bb.s < bb.tip_s[i] - 1e-12
            out.append(np.vstack([bb.positions[keep], bb.tube_tips[i][None, :]]))
        return out

    def close(self) -> None:
        self.rod = None
        self._cache = {}

    @property
    def model(self):
        """The rod's MjModel (for inspection; the env renders its own scene)."""
        return self.rod.model

    @property
    def data(self):
        return self.rod.data


def dynamics_options(cfg: EnvConfig, *, max_exposed_length: float | None = None,
                     build_translations: ArrayLike | None = None
                     ) -> TrackerOptions | MujocoOptions:
    """The dynamics options of an env config (the one place its flat fields are mapped).

    ``max_exposed_length`` [m] and ``build_translations`` [m] come from the env (its translation
    limits and the robot's default translations) and only matter for the MuJoCo dynamics.
    """
    if cfg.dynamics == "solver":
        return TrackerOptions(max_step=cfg.solver_max_step, tol=cfg.solver_tolerance,
                              stability=cfg.solver_stability)
    return MujocoOptions(
        segments_per_tube=cfg.segments_per_tube, substeps=cfg.mujoco_substeps,
        settle=cfg.mujoco_settle, max_substeps=cfg.mujoco_max_substeps,
        model_options=None if cfg.mujoco_options is None else dict(cfg.mujoco_options),
        max_exposed_length=max_exposed_length,
        build_translations=None if build_translations is None else tuple(
            np.asarray(build_translations, float).tolist()))


def make_dynamics(name: str, options: TrackerOptions | MujocoOptions | None = None,
                  **overrides: Any) -> Dynamics:
    """``"solver"`` (:class:`solver.TrackerOptions`) or ``"mujoco"`` (:class:`MujocoOptions`),
    with field overrides as keywords (unknown ones are errors)."""
    if name == "solver":
        return SolverDynamics(options, **overrides)  # type: ignore[arg-type]
    if name == "mujoco":
        return MujocoDynamics(options, **overrides)  # type: ignore[arg-type]
    raise ValueError(f"dynamics must be 'solver' or 'mujoco', got {name!r}")
