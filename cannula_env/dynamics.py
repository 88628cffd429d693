"""Dynamics behind the environments: how the robot responds to a new actuation.

:class:`Dynamics` is the interface the environments use; two implementations:

* :class:`SolverDynamics`: quasi-static. The robot stays on the equilibrium branch it is on
  (Newton from the previous distal angles, as :func:`solver.track`), and where that branch ends at
  a fold it snaps to another stable equilibrium (:func:`solver.track` locates the fold and the
  landing state and reports the elastic energy released).
* :class:`MujocoDynamics`: the MuJoCo rod model of :mod:`models` (discrete elastic rods), a
  fixed number of mj_steps per env step (frame skip), or settled after each actuation change.

Both report failures (no stable equilibrium, solver divergence, MuJoCo instability) as a
:class:`StepResult` with ``ok=False`` and a message, never as NaN shapes.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot, equilibria, solve, track
from solver import _kernels as K
from solver.problem import auto_step, model_code

from . import _fast as F

__all__ = ["Dynamics", "DynamicsError", "StepResult", "SolverDynamics", "MujocoDynamics",
           "make_dynamics"]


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
    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike) -> None:
        """Place ``robot`` (it may differ from the last one: domain randomisation) at an
        actuation, in a stable state. Raises :class:`DynamicsError` if there is none."""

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

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources."""


class SolverDynamics(Dynamics):
    """Quasi-static equilibria from the solver, with branch following and snapping.

    Parameters
    ----------
    max_step : float, optional
        Solver integration step [m]; None: the solver's default for the robot
        (:func:`solver.problem.auto_step`).
    tol : float
        Newton tolerance [rad].
    stability : {"det", "full"}
        Stability test of the fast path (see :mod:`cannula_env._fast`).
    model : str
        Solver model (``"torsion"``: the full torsion model).
    max_jump : float
        Largest change of the distal angles accepted by the fast path [rad] (as
        :func:`solver.track`); beyond it the tracker searches for a fold.
    """

    name = "solver"

    def __init__(self, *, max_step: float | None = None, tol: float = 1e-9,
                 stability: str = "det", model: str = "torsion", max_jump: float = 1.0):
        if stability not in ("det", "full"):
            raise ValueError(f"stability must be 'det' or 'full', got {stability!r}")
        self._max_step_option = None if max_step is None else float(max_step)
        self.max_step = self._max_step_option
        self.tol, self.model = float(tol), model
        self.full_stability = stability == "full"
        self.max_jump = float(max_jump)
        self._code = model_code(model)
        self.robot: Robot | None = None
        self.stats = {"steps": 0, "fallbacks": 0, "snaps": 0, "failures": 0}

    # ------------------------------------------------------------------ setup
    def _set_robot(self, robot: Robot) -> None:
        if not robot.all_constant:
            raise ValueError("SolverDynamics needs constant precurvature (every preset and robot "
                             "file has it)")
        self.robot = robot
        self.max_step = (auto_step(robot) if self._max_step_option is None
                         else self._max_step_option)
        self._L = robot.lengths.astype(float)
        self._S = robot.straight_lengths.astype(float)
        self._U = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        self._EI = robot.bending_stiffness.astype(float)
        self._GJ = robot.torsional_stiffness.astype(float)

    def _settle(self, phi, a, b) -> bool:
        ok, phi, Jg, off, pos, s, present, _det = F.settle_const(
            np.asarray(phi, float), a, b, self._L, self._S, self._U, self._EI, self._GJ,
            self._code, self.max_step, 2, self.tol, 50)
        if not ok or not np.all(np.isfinite(pos)):
            return False
        self._store(phi, Jg, off, pos, s, a, b)
        return True

    def _store(self, phi, Jg, off, pos, s, a, b) -> None:
        self._phi, self._Jg, self._off = phi, Jg, off
        self._pos, self._s = pos, s
        self._a, self._b = np.array(a, float), np.array(b, float)

    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike) -> None:
        self._set_robot(robot)
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        res = solve(robot, a, b, model=self.model, max_step=self.max_step, tol=self.tol)
        if not (res.success and res.stable):
            stable = [e for e in equilibria(robot, a, b, model=self.model, max_step=self.max_step)
                      if e.stable]
            if not stable:
                raise DynamicsError(f"no stable equilibrium at rotations {a.tolist()} rad, "
                                    f"translations {b.tolist()} m")
            res = stable[0]
        if not self._settle(res.distal_angles, a, b):
            raise DynamicsError(f"could not converge at rotations {a.tolist()} rad, "
                                f"translations {b.tolist()} m")

    # ------------------------------------------------------------------ stepping
    def step(self, rotations: ArrayLike, translations: ArrayLike) -> StepResult:
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        self.stats["steps"] += 1
        code, phi, Jg, off, pos, s, _present, _det, _its = F.step_const(
            self._phi, self._Jg, self._off, a, b, self._L, self._S, self._U, self._EI, self._GJ,
            self._code, self.max_step, 2, self.tol, 50, self.max_jump, self.full_stability)
        if code == F.STEP_OK and np.all(np.isfinite(pos[-1])):
            self._store(phi, Jg, off, pos, s, a, b)
            return StepResult(ok=True, tip_position=pos[-1].copy())
        return self._slow_step(a, b, code)

    def _slow_step(self, a, b, code) -> StepResult:
        """Full branch tracking (fold location, snapping) when the fast path was rejected."""
        self.stats["fallbacks"] += 1
        try:
            phi, snaps = track(self.robot, self._phi, a, b, from_rotations=self._a,
                               from_translations=self._b, model=self.model,
                               max_step=self.max_step, tol=min(self.tol, 1e-10))
        except RuntimeError as exc:
            self.stats["failures"] += 1
            return StepResult(ok=False, tip_position=self.tip_position,
                              message=f"solver: {exc}", fallback=True)
        if not self._settle(phi, a, b):
            self.stats["failures"] += 1
            return StepResult(ok=False, tip_position=self.tip_position, fallback=True,
                              message="solver: Newton did not converge at the landing state")
        self.stats["snaps"] += len(snaps)
        energy = float(sum(e.energy_released for e in snaps))
        details = {"fast_path_code": int(code)}
        if snaps:
            details["snap_rotations"] = [e.rotations.tolist() for e in snaps]
            details["snap_translations"] = [e.translations.tolist() for e in snaps]
        return StepResult(ok=True, tip_position=self._pos[-1].copy(), snaps=len(snaps),
                          energy_released=energy, fallback=True, details=details)

    # ------------------------------------------------------------------ state
    @property
    def tip_position(self) -> NDArray[np.float64]:
        return self._pos[-1].copy()

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        """(n,) distal twist angles of the current state [rad] (the branch being followed)."""
        return self._phi.copy()

    @property
    def actuation(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self._a.copy(), self._b.copy()

    def stable_now(self) -> bool:
        """Full conjugate-point test of the current state (for checks; not used per step)."""
        from solver.problem import build_problem

        prob = build_problem(self.robot, self._a, self._b, self.model, self.max_step)
        stable, _ = K.stability(self._phi, prob.s, prob.present, prob.comp, prob.ustar, prob.EI,
                                prob.GJ, prob.translations, prob.offset, prob.trans)
        return bool(stable)

    def tube_polylines(self) -> list[NDArray[np.float64]]:
        tips = np.maximum(self._b + self._L, 0.0)
        out = []
        for t in tips:
            k = int(np.searchsorted(self._s, t - 1e-12, side="left"))
            k = min(max(k, 0), self._s.size - 1)
            out.append(self._pos[: k + 1].copy())
        return out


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

    Snaps are detected with a quasi-static shadow: a :class:`SolverDynamics` follows the
    equilibrium branch the rod is on (synchronised to the rod's distal twists at reset). When
    that branch ends at a fold the shadow snaps and lands on another stable equilibrium: a snap
    event, with the elastic energy the solver computes (``details["energy_measured"] = True``).
    The driven, damped rod follows physically over the next few env steps (it unwinds after the
    fold, a few degrees of rotation later). If the rod's relative distal twists leave the
    shadow's by more than ``snap_twist`` [rad] for ``snap_window`` consecutive env steps
    without a shadow snap just before (a dynamic jump to another branch), that counts as a snap
    too (energy not measured) and the shadow re-synchronises to the rod's state. On NaN/Inf or a
    MuJoCo warning the step fails and the state before it is restored.

    Parameters
    ----------
    segments_per_tube : int
        Rod segments over the longest exposed length (``models.build``).
    max_exposed_length : float, optional
        Grid end [m]: the longest innermost exposed length the episode may reach (the env sets
        it from the translation limits). Default: the whole innermost tube.
    substeps : int
        mj_steps per env step in frame-skip mode.
    settle : bool
        Quasi-static mode (see above).
    max_substeps : int
        mj_step budget per env step in quasi-static mode.
    tip_speed_tol, residual_tol : float
        Settling tolerances [m/s], [m].
    patience : int
        Consecutive calm steps needed (quasi-static mode and reset).
    reset_substeps : int
        mj_step budget to settle at reset (both modes start from rest).
    snap_twist : float
        Departure of the rod's relative distal twists from the shadow's that counts as a jump to
        another branch [rad].
    snap_window : int, optional
        Env steps it must persist (default 1 in quasi-static mode, 8 with frame skip: the rod's
        own snap takes several env steps to unwind), and the steps after a shadow snap during
        which the shadow re-synchronises silently.
    shadow_options : dict, optional
        :class:`SolverDynamics` options of the shadow (default ``max_step=0.01``: within 1 um
        of the solver's default step and ~2x faster).
    model_options : dict, optional
        Extra :class:`models.ModelOptions` fields (timestep, damping, ...).
    build_translations : (n,) array_like, optional
        Translations [m] to compile the model at (every section must be at least one segment
        long there; the env passes the preset's default set); then it moves to each start.
    """

    name = "mujoco"

    def __init__(self, *, segments_per_tube: int = 20, max_exposed_length: float | None = None,
                 substeps: int = 6, settle: bool = False, max_substeps: int = 60,
                 tip_speed_tol: float = 1e-4, residual_tol: float = 1e-6, patience: int = 2,
                 reset_substeps: int = 3000, snap_twist: float = 1.0,
                 snap_window: int | None = None, model_options: dict | None = None,
                 build_translations: ArrayLike | None = None,
                 shadow_options: dict | None = None):
        try:
            import models
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise NotImplementedError(
                "dynamics='mujoco' needs the MuJoCo rod model package `models` and mujoco>=4; "
                f"import failed ({exc}); use dynamics='solver'") from exc
        self._models = models
        self.segments = int(segments_per_tube)
        self.max_exposed_length = max_exposed_length
        self.substeps, self.settle_mode = int(substeps), bool(settle)
        self.max_substeps, self.reset_substeps = int(max_substeps), int(reset_substeps)
        self.tip_speed_tol = float(tip_speed_tol)
        self.snap_twist = float(snap_twist)
        self.snap_window = int(snap_window if snap_window is not None
                               else (1 if self.settle_mode else 8))
        self._settle = models.SettleOptions(tip_speed_tol=tip_speed_tol,
                                            residual_tol=residual_tol, patience=int(patience),
                                            max_steps=int(max_substeps))
        self._model_options = dict(model_options or {})
        self.build_translations = (None if build_translations is None
                                   else np.asarray(build_translations, float))
        self.robot: Robot | None = None
        self.rod = None
        self._cache: dict = {}
        self._shadow = SolverDynamics(**{"max_step": 0.01, **(shadow_options or {})})
        self._shadow_ok = False
        self._off_branch = 0  # consecutive steps the rod is away from the shadow's branch
        self._since_shadow_snap = 10 ** 9
        self.stats = {"steps": 0, "substeps": 0, "unsettled": 0, "snaps": 0, "failures": 0,
                      "builds": 0, "shadow_resyncs": 0}

    # ------------------------------------------------------------------ setup
    def _build(self, robot: Robot, a, b) -> None:
        """Compile the model at the build translations (every section at least one segment
        long; the preset's default set), else at the start; it then moves anywhere."""
        models = self._models
        smax = self.max_exposed_length
        if smax is None:
            smax = float(robot.lengths[0])
        opts = models.ModelOptions(max_exposed_length=float(smax), **self._model_options)
        starts = [b] if self.build_translations is None else [self.build_translations, b]
        rod, err = None, None
        for bb in starts:
            try:
                rod = models.build(robot, segments_per_tube=self.segments,
                                   rotations=np.zeros(robot.n), translations=bb, options=opts)
                break
            except (models.DiscretisationError, ValueError) as exc:
                err = exc
        if rod is None:
            raise DynamicsError(f"mujoco: cannot build a {self.segments}-segment model at "
                                f"translations {[np.asarray(x).tolist() for x in starts]} m: "
                                f"{err}") from err
        self.close()
        self.rod = rod
        self.robot = robot
        self.stats["builds"] += 1

    def reset(self, robot: Robot, rotations: ArrayLike, translations: ArrayLike) -> None:
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        key = (a.tobytes(), b.tobytes())
        self._off_branch, self._since_shadow_snap = 0, 10 ** 9
        if self.rod is None or robot is not self.robot:
            self._build(robot, a, b)
        elif key in self._cache:  # same robot and start: restore the settled state
            self.rod.set_state(self._cache[key])
            self._sync_shadow(robot, a, b)
            return
        try:
            self.rod.set_actuation(a, b)
            self.rod.reset()  # restart from the torsion-free shape at this actuation
        except ValueError as exc:  # ActuationError: outside the model's range
            raise DynamicsError(f"mujoco: cannot place the model at rotations {a.tolist()} "
                                f"rad, translations {b.tolist()} m: {exc}") from exc
        try:
            res = self.rod.settle(self._models.SettleOptions(
                tip_speed_tol=self._settle.tip_speed_tol, residual_tol=self._settle.residual_tol,
                patience=self._settle.patience, max_steps=self.reset_substeps))
        except self._models.ModelInstabilityError as exc:
            raise DynamicsError(f"mujoco: unstable while settling at reset: {exc}") from exc
        self._last_settle = res
        if len(self._cache) >= 16:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = self.rod.get_state()
        # restore it at once (mj_forward): a fresh start and a cached one are then bit-identical
        self.rod.set_state(self._cache[key])
        self._sync_shadow(robot, a, b)

    def _distal(self) -> NDArray[np.float64] | None:
        """(n,) the rod's distal twists psi_i(L_i) [rad] (solver convention)."""
        return np.asarray(self.rod.psi_at_tips(), float)

    def _sync_shadow(self, robot: Robot, a, b) -> bool:
        """Put the shadow on the equilibrium nearest the rod's state (Newton from its twists)."""
        psi = self._distal()
        self._shadow_ok = False
        if psi is None or not np.all(np.isfinite(psi)) or not robot.all_constant:
            return False
        try:
            if self._shadow.robot is not robot:
                self._shadow._set_robot(robot)
            # Newton from the rod's twists; only a stable equilibrium is a branch to follow
            self._shadow_ok = bool(self._shadow._settle(psi, np.asarray(a, float),
                                                        np.asarray(b, float))
                                   and self._shadow.stable_now())
        except (DynamicsError, ValueError, FloatingPointError, RuntimeError):
            self._shadow_ok = False
        return self._shadow_ok

    def _off_shadow(self, psi: NDArray[np.float64]) -> float:
        """Largest difference of relative distal twists, rod vs shadow [rad]."""
        ref = self._shadow.distal_angles
        return float(np.max(np.abs((psi - psi[0]) - (ref - ref[0])), initial=0.0))

    # ------------------------------------------------------------------ stepping
    def _advance(self) -> tuple[bool, int, NDArray[np.float64]]:
        """Run the mode's mj_steps; returns (settled, mj_steps run, innermost tip)."""
        rod = self.rod
        if self.settle_mode:
            res = rod.settle(self._settle)
            return bool(res.converged), int(res.steps), rod.tip_positions()[0]
        rod.step(self.substeps)
        speed = float(rod.tip_speed())
        tip = rod.tip_positions()[0]
        return speed < self.tip_speed_tol, self.substeps, tip

    def step(self, rotations: ArrayLike, translations: ArrayLike) -> StepResult:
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
                              message=f"mujoco: {exc}")
        self.stats["substeps"] += nsub
        if not settled:
            self.stats["unsettled"] += 1
        snaps, energy, measured, off = self._detect_snaps(psi, rod.rotations, rod.translations)
        self.stats["snaps"] += snaps
        return StepResult(ok=True, tip_position=np.array(tip, dtype=float), snaps=snaps,
                          energy_released=energy,
                          details={"settled": settled, "substeps": nsub,
                                   "off_branch_twist": off, "energy_measured": measured,
                                   "shadow_ok": self._shadow_ok})

    def _detect_snaps(self, psi, a, b) -> tuple[int, float, bool, float]:
        """Advance the shadow to the new actuation and compare with the rod's distal twists
        ``psi``; returns (snaps, energy [J], energy measured, departure from the shadow's branch
        [rad])."""
        if psi is None:  # pragma: no cover - backends without the twist read-out
            return 0, 0.0, False, 0.0
        if not self._shadow_ok:
            self._sync_shadow(self.robot, a, b)
            return 0, 0.0, False, 0.0
        res = self._shadow.step(a, b)
        if not res.ok:  # no stable landing state found: start again from the rod's state
            self.stats["shadow_resyncs"] += 1
            self._sync_shadow(self.robot, a, b)
            return 0, 0.0, False, 0.0
        snaps, energy, measured = int(res.snaps), float(res.energy_released), res.snaps > 0
        self._since_shadow_snap = 0 if snaps else self._since_shadow_snap + 1
        off = self._off_shadow(psi)
        if self._since_shadow_snap <= 4 * self.snap_window:
            # after a shadow snap the rod is still unwinding towards the landing state
            self._off_branch = 0
            return snaps, energy, measured, off
        self._off_branch = self._off_branch + 1 if off > self.snap_twist else 0
        if self._off_branch >= self.snap_window:
            # the rod jumped to another branch on its own (dynamically): an event, and the
            # shadow follows it there
            snaps += 1
            self.stats["shadow_resyncs"] += 1
            self._sync_shadow(self.robot, a, b)
            self._off_branch = 0
        return snaps, energy, measured, off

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


def make_dynamics(name: str, **options) -> Dynamics:
    """``"solver"`` or ``"mujoco"`` with their options (unknown options are errors)."""
    if name == "solver":
        return SolverDynamics(**options)
    if name == "mujoco":
        return MujocoDynamics(**options)
    raise ValueError(f"dynamics must be 'solver' or 'mujoco', got {name!r}")
