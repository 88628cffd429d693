"""Backend-independent parts of the rod models: results, the :class:`RodModel` template, and the
comparison with the solver.

A backend subclasses :class:`RodModel` and implements the abstract ``_``-prefixed hooks (spec,
per-tube fields, read-out of its bodies); everything a caller uses (``set_actuation``, ``step``,
``settle``, ``backbone``, ``psi_at_tips``, ``tip_speed``, ``reset``, state save/restore) and the
parts both backends share (transmissions, base-rotation equalities, tie anchors, tip markers,
loads bookkeeping, runtime snapshots) are defined here once.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot, validate_actuation
from solver.tubes import ActuationError

from .grid import Grid
from .options import ModelOptions, SettleOptions

__all__ = ["RodModel", "TubeIndex", "Backbone", "SettleResult", "ModelInstabilityError",
           "Comparison", "compare"]

#: [m] shorter transmissions are treated as rigid (base-rotation equality instead of a spring)
TRANSMISSION_MIN = 1e-9


class ModelInstabilityError(RuntimeError):
    """The simulation produced NaN/Inf or a MuJoCo warning (it is never returned as a shape)."""


@dataclass(frozen=True, eq=False)
class Backbone:
    """A model's backbone, in the solver's conventions.

    Attributes
    ----------
    s : (m,) ndarray
        Arc length [m] from the exit (0) to the innermost tip (the grid's edge centres up to it).
    positions : (m, 3) ndarray
        Backbone points [m] at ``s`` (the backend's points on its rod's arc; the last one is the
        innermost tip).
    twist : (n, m) ndarray
        psi_i(s) [rad]: angle of tube i's material x axis from the parallel-transport frame that
        is the world frame at s = 0; NaN beyond a tube's tip.
    tube_tips : (n, 3) ndarray
        Each tube's tip position [m] (interpolated along the backbone).
    tip_s : (n,) ndarray
        Each tube's tip arc length [m].
    """

    s: NDArray[np.float64]
    positions: NDArray[np.float64]
    twist: NDArray[np.float64]
    tube_tips: NDArray[np.float64]
    tip_s: NDArray[np.float64]

    @property
    def tip_position(self) -> NDArray[np.float64]:
        """(3,) innermost tip [m]."""
        return self.tube_tips[0]

    @property
    def theta_tip(self) -> float:
        """theta(L) = psi_2 - psi_1 at the second tube's tip [rad] (the outer tube's tip angle
        of a pair, paper Fig. 3-6): linear along s over the nodes where the second tube is
        present, held at the last one when its tip lies inside a cell; NaN for a single tube."""
        if self.twist.shape[0] < 2:
            return float("nan")
        return self.theta_at(float(self.tip_s[1]))

    def theta_at(self, s: float) -> float:
        """psi_2 - psi_1 at arc length s [m] (as :attr:`theta_tip`)."""
        ok = np.isfinite(self.twist[1])
        return float(np.interp(s, self.s[ok], self.twist[1, ok])
                     - np.interp(s, self.s[ok], self.twist[0, ok]))

    def twist_at(self, s: float) -> NDArray[np.float64]:
        """(n,) psi_i at arc length s [m] (linear interpolation; NaN where a tube is absent)."""
        out = np.empty(self.twist.shape[0])
        for i, row in enumerate(self.twist):
            ok = np.isfinite(row)
            if not ok.any() or s > self.s[ok][-1] + 1e-12:
                out[i] = np.nan
            else:
                out[i] = np.interp(s, self.s[ok], row[ok])
        return out


@dataclass(frozen=True)
class SettleResult:
    """Outcome of :meth:`RodModel.settle`.

    Attributes
    ----------
    converged : bool
    steps : int
        mj_step calls made.
    tip_speed : float
        Innermost tip speed at the last step [m/s].
    residual : float
        Largest vertex displacement in the last step or tie gap, whichever is larger [m].
    message : str
    """

    converged: bool
    steps: int
    tip_speed: float
    residual: float
    message: str


@dataclass(frozen=True)
class Comparison:
    """Model vs solver at one actuation (see :func:`compare`).

    Attributes
    ----------
    tip_error : float
        |model tip - solver tip| of the innermost tube [m].
    tube_tip_errors : (n,) ndarray
        Per-tube tip position errors [m].
    max_position_error : float
        Largest backbone position error over the model's nodes [m] (solver interpolated).
    theta_tip_error : float
        Error of theta_L = psi_2 - psi_1 at the second tube's tip [rad] (0 for one tube).
    """

    tip_error: float
    tube_tip_errors: NDArray[np.float64]
    max_position_error: float
    theta_tip_error: float


def compare(backbone: Backbone, result: Any) -> Comparison:
    """Errors of a model backbone against a :class:`solver.SolveResult` (same actuation)."""
    s_ref = np.asarray(result.s)
    pos_ref = np.asarray(result.positions)
    tip_err = float(np.linalg.norm(backbone.tube_tips[0] - result.tip_position))
    tube_err = np.linalg.norm(backbone.tube_tips - result.tube_tips, axis=1)
    at = getattr(result, "positions_at", None)
    if at is not None:  # the solver's own interpolant (linear between its nodes: h^2 kappa / 8)
        ref_at = np.asarray(at(np.clip(backbone.s, s_ref[0], s_ref[-1])))
    else:
        ref_at = np.stack([np.interp(backbone.s, s_ref, pos_ref[:, k]) for k in range(3)],
                          axis=1)
    max_pos = float(np.max(np.linalg.norm(backbone.positions - ref_at, axis=1)))
    theta_err = 0.0
    if backbone.twist.shape[0] > 1:  # at the solver's tip node
        theta_err = abs(backbone.theta_at(float(s_ref[result.tip_index[1]])) - result.theta_tip)
    return Comparison(tip_error=tip_err, tube_tip_errors=tube_err, max_position_error=max_pos,
                      theta_tip_error=float(theta_err))


@dataclass
class TubeIndex:
    """MuJoCo ids of one tube's parts that every backend has (a backend's record extends it).

    Attributes
    ----------
    hinge_qpos, hinge_dof, hinge_jnt : int
        The base hinge ``tube{i}_twist_0`` (psi_i(0)): qpos address, dof address, joint id.
    rot_eq : int
        The joint equality ``tube{i}_rot`` (psi_i(0) = alpha_i when beta_i = 0).
    tie_eq : (k,) ndarray of int
        The ``connect`` ties of tube i to tube 1 (empty for tube 1).
    tip_mocap : int
        Mocap index of the tip marker ``tube{i}_tipmark``.
    k_bend, k_twist : float
        The backend's bending / torsion stiffness scale per cell [N m] (EI and GJ over the
        backend's cell length).
    """

    hinge_qpos: int
    hinge_dof: int
    hinge_jnt: int
    rot_eq: int
    tie_eq: NDArray[np.int64]
    tip_mocap: int
    k_bend: float
    k_twist: float


def _copy(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.copy()
    if isinstance(value, dict):
        return dict(value)
    return value


class RodModel(abc.ABC):
    """A compiled MuJoCo model of a concentric-tube robot (owns its MjModel and MjData).

    Not constructed directly: use :func:`models.build`.

    Attributes
    ----------
    robot : solver.Robot
    grid : Grid
        The backbone grid every tube's rod lives on (segments, h, s_max).
    options : ModelOptions
        The backend's options.
    backend : str
        ``"flex"`` or ``"cable"``.
    """

    backend: str = ""
    #: mjModel fields that :meth:`set_actuation` edits (saved by :meth:`get_state`)
    _RUNTIME_MODEL_FIELDS: ClassVar[tuple[str, ...]] = ()
    #: attributes of the backend that :meth:`set_actuation` edits (saved by :meth:`get_state`)
    _RUNTIME_ATTRS: ClassVar[tuple[str, ...]] = ()

    def __init__(self, robot: Robot, grid: Grid, options: ModelOptions) -> None:
        self.robot = robot
        self.grid = grid
        self.options = options
        self._rotations = np.zeros(robot.n)
        self._translations = np.zeros(robot.n)
        self._tip_force = np.zeros(3)
        self._tip_moment = np.zeros(3)
        self._rot_corr = np.zeros(robot.n)  # integral correction of the base equalities [rad]
        self._tip1 = float(robot.lengths[0])  # innermost tip arc length [m] (set_actuation)
        self._loads_applied = False
        self._tip_before: NDArray[np.float64] | None = None  # innermost tip before the last step
        # the tip speed is a finite difference over the last step unless the backend reads it
        self._fd_tip_speed = type(self).tip_speed is RodModel.tip_speed

    # ---- owned MuJoCo objects (the backends set _spec, _model, _data, _tubes) ------------
    _spec: mujoco.MjSpec
    _model: mujoco.MjModel
    _data: mujoco.MjData
    _tubes: list[Any]  # per tube: the backend's TubeIndex record
    _tie_nominal: NDArray[np.float64]  # (k, 3) body-frame anchors of the ties

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled mjModel (its runtime fields are edited by set_actuation)."""
        return self._model

    @property
    def data(self) -> mujoco.MjData:
        """The mjData."""
        return self._data

    @property
    def spec(self) -> mujoco.MjSpec:
        """The MjSpec the model was compiled from (build-time shape)."""
        return self._spec

    # ---- spec parts every backend has ----------------------------------------------------
    def _new_spec(self, kind: str) -> mujoco.MjSpec:
        """An empty spec with the options both backends use (radians, Newton, no contacts, no
        MuJoCo gravity: the weight is applied as body forces, independent of the scaled
        masses)."""
        spec = mujoco.MjSpec()
        spec.modelname = f"ctr_{self.robot.name or 'robot'}_{kind}{self.grid.segments}"
        spec.compiler.degree = False  # every angle is in radians
        spec.option.timestep = self.options.timestep
        spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
        spec.option.gravity = [0.0, 0.0, 0.0]
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        return spec

    @staticmethod
    def _add_equality(spec: mujoco.MjSpec, kind: Any, info: str, solref: list[float],
                      solimp: list[float] | None = None, **names: Any) -> Any:
        """One equality constraint with zero data (anchors are written after compiling)."""
        extra = {} if solimp is None else {"solimp": solimp}
        eq = spec.add_equality(type=kind, data=[0.0] * mujoco.mjNEQDATA, solref=solref,
                               **extra, **names)
        eq.info = info
        return eq

    def _add_base_rotation(self, spec: mujoco.MjSpec, i: int, solref: list[float],
                           solimp: list[float] | None = None) -> None:
        """Tube i's (1-based) joint equality ``tube{i}_rot`` on its base hinge ``tube{i}_twist_0``
        (active when beta_i = 0, see :meth:`_write_transmissions`)."""
        name = f"tube{i}"
        label = self.robot.tubes[i - 1].name or name
        self._add_equality(spec, mujoco.mjtEq.mjEQ_JOINT,
                           f"{label}: base rotation psi(0) = alpha when there is no transmission",
                           solref, solimp, name=f"{name}_rot", name1=f"{name}_twist_0")

    def _add_tip_marker(self, spec: mujoco.MjSpec, i: int) -> None:
        """Tube i's (1-based) tip marker: mocap body ``tube{i}_tipmark`` with site ``tube{i}_tip``,
        moved to the tip by :meth:`step` (for viewers and renders; not part of the dynamics)."""
        tube = self.robot.tubes[i - 1]
        name = f"tube{i}"
        mk = spec.worldbody.add_body(name=f"{name}_tipmark", mocap=True)
        mk.info = f"{tube.name or name}: tip marker (moved by step())"
        mk.add_site(name=f"{name}_tip", size=[tube.outer_diameter] * 3,
                    rgba=[0.9, 0.2, 0.2, 0.5])

    def _tube_ids(self, i: int) -> dict[str, Any]:
        """The :class:`TubeIndex` fields of tube i (1-based) except ``tie_eq`` and the
        stiffness scales."""
        m = self._model
        hinge = m.joint(f"tube{i}_twist_0")
        return {"hinge_qpos": int(hinge.qposadr[0]), "hinge_dof": int(hinge.dofadr[0]),
                "hinge_jnt": int(hinge.id), "rot_eq": int(m.equality(f"tube{i}_rot").id),
                "tip_mocap": int(m.body_mocapid[m.body(f"tube{i}_tipmark").id])}

    def _index_shared(self, tie_nominal: NDArray[np.float64]) -> None:
        """Arrays over all tubes, once ``_tubes`` is filled; the ties' compiled anchors (MuJoCo
        keeps the starting offset otherwise) are replaced by ``tie_nominal`` (k, 3)."""
        m = self._model
        self._ties = np.concatenate([t.tie_eq for t in self._tubes]).astype(int)
        self._tie_nominal = np.asarray(tie_nominal, float).reshape(self._ties.size, 3)
        self._tie_b1 = m.eq_obj1id[self._ties].copy()
        self._tie_b2 = m.eq_obj2id[self._ties].copy()
        self._reset_tie_anchors()
        self._rot_eqs = np.array([t.rot_eq for t in self._tubes])
        self._hinge_qpos = np.array([t.hinge_qpos for t in self._tubes])

    def _reset_tie_anchors(self) -> None:
        if self._ties.size:
            self._model.eq_data[self._ties, 0:3] = self._tie_nominal
            self._model.eq_data[self._ties, 3:6] = self._tie_nominal

    def _update_markers(self) -> None:
        """Move the tip marker mocap bodies to the tube tips (viewer and renders)."""
        for tb, p in zip(self._tubes, self.tip_positions(), strict=True):
            self._data.mocap_pos[tb.tip_mocap] = p

    @property
    def rotations(self) -> NDArray[np.float64]:
        """(n,) current base rotations alpha_i [rad]."""
        return self._rotations.copy()

    @property
    def translations(self) -> NDArray[np.float64]:
        """(n,) current base translations beta_i [m]."""
        return self._translations.copy()

    # ---- actuation ----------------------------------------------------------------------
    def validate_actuation(self, rotations: ArrayLike, translations: ArrayLike | None
                           ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The solver's validation plus the model's own range (grid end). Raises ActuationError."""
        a, b = validate_actuation(self.robot, rotations, translations)
        self._check_range(b)
        return a, b

    def set_actuation(self, rotations: ArrayLike, translations: ArrayLike | None = None) -> None:
        """Command base rotations alpha_i [rad] and translations beta_i [m] (solver conventions).

        Takes effect at the next step; may be called between any two steps (continuous
        telescoping and rotation).

        Parameters
        ----------
        rotations : (n,) array_like
        translations : (n,) array_like or None
            None keeps the current translations.
        """
        if translations is None:
            translations = self._translations
        a, b = self.validate_actuation(rotations, translations)
        self._apply_actuation(a, b)
        self._rotations, self._translations = a, b

    def _check_range(self, translations: NDArray[np.float64]) -> None:
        """Raise ActuationError if the innermost tip would leave the grid."""
        tip = float(translations[0] + self.robot.tubes[0].length)
        if tip > self.grid.s_max * (1 + 1e-9) + 1e-12:
            raise ActuationError(
                f"translations[0] = {translations[0]!r} m puts the innermost tip at s = {tip!r} m, "
                f"beyond this model's grid end s_max = {self.grid.s_max!r} m; build the model "
                "with a larger max_exposed_length"
            )

    def _write_transmissions(self, rotations: NDArray[np.float64],
                             translations: NDArray[np.float64]) -> None:
        """Base rotation and straight transmission of every tube (eq. 46): behind the exit the
        tube only twists, so its base hinge gets the torsion spring GJ/(-beta) about alpha
        (exact for a straight transmission with constant torsion); with beta = 0 the joint
        equality holds psi(0) = alpha (plus its integral correction)."""
        m, d = self._model, self._data
        for i, (tube, tb) in enumerate(zip(self.robot.tubes, self._tubes, strict=True)):
            length = -float(translations[i])
            if length <= TRANSMISSION_MIN:
                m.eq_active0[tb.rot_eq] = 1
                d.eq_active[tb.rot_eq] = 1
                m.eq_data[tb.rot_eq, 0] = rotations[i] + self._rot_corr[i]
                m.jnt_stiffness[tb.hinge_jnt] = 0.0
            else:
                m.eq_active0[tb.rot_eq] = 0
                d.eq_active[tb.rot_eq] = 0
                self._rot_corr[i] = 0.0
                m.jnt_stiffness[tb.hinge_jnt] = tube.torsional_stiffness / length
                m.qpos_spring[tb.hinge_qpos] = rotations[i]
        self._tip1 = float(translations[0] + self.robot.tubes[0].length)

    def set_tip_wrench(self, force: ArrayLike = (0.0, 0.0, 0.0),
                       moment: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        """World-frame force [N] and moment [N m] applied at the innermost tip (default none)."""
        f = np.asarray(force, dtype=float).reshape(3)
        mo = np.asarray(moment, dtype=float).reshape(3)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(mo))):
            raise ValueError("tip force and moment must be finite [N], [N m]")
        self._tip_force, self._tip_moment = f, mo

    # ---- stepping -----------------------------------------------------------------------
    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` mj_steps (with the backend's per-step bookkeeping).

        Raises
        ------
        ModelInstabilityError
            On NaN/Inf or any MuJoCo warning.
        """
        n = int(nstep)
        for k in range(n):
            self._before_step()
            if k == n - 1 and self._fd_tip_speed:
                self._tip_before = self._point(self._tip1)
            mujoco.mj_step(self.model, self.data)
            self._after_step()
        self._after_steps()
        self.check_health()

    def check_health(self) -> None:
        """Raise :class:`ModelInstabilityError` on NaN/Inf state or any ``data.warning``."""
        d = self.data
        bad = [] if not d.warning.number.any() else [  # the counters as one array: cheap
            mujoco.mjtWarning(i).name for i in range(len(d.warning)) if d.warning[i].number]
        # an inextensible rod cannot reach beyond its arc length: a vertex 50 % farther out is a
        # blown-up state even when MuJoCo raised no warning and the numbers are finite
        grid = self.grid
        if not bad:
            reach = float(np.max(np.abs(d.xpos)))  # every body: vertices and tip markers
            if not reach <= 1.5 * (grid.s_max + grid.h):
                bad = [f"a body {reach:.3g} m from the exit along an axis (rod length "
                       f"{grid.s_max:.3g} m)"]
        if bad or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            raise ModelInstabilityError(
                f"simulation unstable at t = {d.time:.4g} s (warnings: {bad or 'none'}, "
                f"finite state: {bool(np.all(np.isfinite(d.qpos)))}); try a smaller timestep "
                "or more damping"
            )

    def settle(self, options: SettleOptions | None = None) -> SettleResult:
        """Step until static equilibrium (criterion: :class:`SettleOptions`).

        Returns
        -------
        SettleResult
            ``converged`` False if the step budget ran out.
        """
        opt = options or SettleOptions()
        dt = self.model.opt.timestep
        prev_tip = self.tip_positions()[0]
        prev_x = self._vertex_positions()
        calm = 0
        speed = res = float("inf")
        steps = 0
        while steps < opt.max_steps:
            self.step(1)
            steps += 1
            tip = self.tip_positions()[0]
            x = self._vertex_positions()
            speed = float(np.linalg.norm(tip - prev_tip)) / dt
            res = max(float(np.max(np.abs(x - prev_x))), self.tie_gap())
            prev_tip, prev_x = tip, x
            calm = calm + 1 if (speed < opt.tip_speed_tol and res < opt.residual_tol) else 0
            if calm >= opt.patience:
                return SettleResult(True, steps, speed, res,
                                    f"converged after {steps} steps")
        return SettleResult(False, steps, speed, res,
                            f"not converged after {steps} steps (tip speed {speed:.2e} m/s, "
                            f"residual {res:.2e} m)")

    def reset(self) -> None:
        """Reset MjData and restart from the torsion-free shape at the current actuation."""
        mujoco.mj_resetData(self._model, self._data)
        self._data.eq_active[:] = self._model.eq_active0
        self._reset_tie_anchors()
        self._rot_corr[:] = 0.0
        self._apply_actuation(self._rotations, self._translations)
        self._initial_shape(self._rotations, self._translations)
        self._tip_before = None

    # ---- per-step work ------------------------------------------------------------------
    def _before_step(self) -> None:
        """Applied loads (gravity, tip wrench), rewritten only while there are any."""
        loaded = self.options.gravity or bool(self._tip_force.any()) or bool(
            self._tip_moment.any())
        if not (loaded or self._loads_applied):
            return  # the common case, checked cheaply: this runs before every mj_step
        d = self._data
        d.xfrc_applied[:] = 0.0
        d.qfrc_applied[:] = 0.0
        self._loads_applied = loaded
        if self.options.gravity:
            self._apply_gravity()
        if self._tip_force.any() or self._tip_moment.any():
            self._apply_tip_wrench()

    def _after_step(self) -> None:
        """Integral correction of the soft constraints' steady-state error (``tie_gain``): the
        tie anchors (the backend's :meth:`_correct_ties`) and the base-rotation equalities."""
        gain = self.options.tie_gain
        if gain <= 0.0:
            return
        if self._ties.size:
            self._correct_ties(gain)
        m, d = self._model, self._data
        on = d.eq_active[self._rot_eqs] != 0
        if np.any(on):
            err = self._rotations - d.qpos[self._hinge_qpos]
            self._rot_corr[on] += gain * err[on]
            m.eq_data[self._rot_eqs[on], 0] = self._rotations[on] + self._rot_corr[on]

    def _after_steps(self) -> None:
        """Work after a batch of steps: the tip markers."""
        self._update_markers()

    # ---- read-out -----------------------------------------------------------------------
    def backbone(self) -> Backbone:
        """The backbone and each tube's twist (solver conventions), at the grid's edge centres
        up to the innermost tip (plus the tip itself when it lies inside a cell)."""
        g = self.grid
        pts = self._edge_points()
        psi = self._twist_rows()
        tips = self._translations + self.robot.lengths
        s_all = g.s_edge
        eps = 1e-12 * max(1.0, g.s_max)
        keep = s_all <= tips[0] + eps
        s = s_all[keep]
        pos = pts[keep]
        tw = psi[:, keep]
        if tips[0] - s[-1] > eps:
            s = np.append(s, tips[0])
            pos = np.vstack([pos, self._point(float(tips[0]))])
            col = np.array([np.interp(tips[0], s_all, row) for row in psi])
            tw = np.hstack([tw, col[:, None]])
        tw = tw.copy()
        for i in range(self.robot.n):
            tw[i, s > tips[i] + eps] = np.nan
        return Backbone(s=s, positions=pos, twist=tw, tube_tips=self.tip_positions(),
                        tip_s=tips.copy())

    def psi_at_tips(self) -> NDArray[np.float64]:
        """(n,) psi_i at each tube's own tip [rad] (the solver's distal angles)."""
        psi = self._twist_rows()
        tips = self._translations + self.robot.lengths
        return np.array([np.interp(t, self.grid.s_edge, row)
                         for t, row in zip(tips, psi, strict=True)])

    def tip_positions(self) -> NDArray[np.float64]:
        """(n, 3) tube tip positions [m], innermost first (points on tube 1's rod)."""
        tips = self._translations + self.robot.lengths
        return np.stack([self._point(float(t)) for t in tips])

    def tip_speed(self) -> float:
        """Speed of the innermost tip [m/s] over the last mj_step (finite difference of the tip
        positions; NaN before the first step). A backend whose tip is linear in joint velocities
        reads them instead."""
        if self._tip_before is None:
            return float("nan")
        moved = self._point(self._tip1) - self._tip_before
        return float(np.linalg.norm(moved)) / float(self._model.opt.timestep)

    def tie_gap(self) -> float:
        """Largest distance between tied points of different tubes up to the innermost tip
        [m]."""
        return 0.0

    # ---- state --------------------------------------------------------------------------
    #: everything mj_step depends on; mjSTATE_PLASTIC (the rods' time-parallel reference frames
    #: and reference twists) is named explicitly although INTEGRATION contains it.
    _STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION) | int(
        getattr(mujoco.mjtState, "mjSTATE_PLASTIC", 0))  # MuJoCo 3.x has no plastic state

    def get_state(self) -> dict[str, Any]:
        """Snapshot: the MuJoCo physics state *including* ``mjSTATE_PLASTIC`` (rod reference
        frames) plus the actuation and the backend's runtime model fields."""
        m, d = self.model, self.data
        spec = int(self._STATE_SPEC)
        buf = np.empty(mujoco.mj_stateSize(m, spec))
        mujoco.mj_getState(m, d, buf, spec)
        return {"mj": buf, "rotations": self.rotations, "translations": self.translations,
                "tip": (self._tip_force.copy(), self._tip_moment.copy()),
                "backend": self._get_runtime()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`get_state` snapshot exactly."""
        self._set_runtime(state["backend"])
        self._rotations = np.array(state["rotations"], dtype=float)
        self._translations = np.array(state["translations"], dtype=float)
        self._tip_force, self._tip_moment = (np.array(v) for v in state["tip"])
        mujoco.mj_setState(self.model, self.data, state["mj"], int(self._STATE_SPEC))
        mujoco.mj_forward(self.model, self.data)
        self._tip_before = None

    def _get_runtime(self) -> dict[str, Any]:
        """Copies of the runtime-edited model fields and backend attributes."""
        m = self._model
        out = {key: getattr(m, key).copy() for key in self._RUNTIME_MODEL_FIELDS}
        out.update({a: _copy(getattr(self, a)) for a in ("_rot_corr", "_tip1",
                                                          *self._RUNTIME_ATTRS)})
        return out

    def _set_runtime(self, value: dict[str, Any]) -> None:
        """Restore :meth:`_get_runtime`'s copies."""
        m = self._model
        for key in self._RUNTIME_MODEL_FIELDS:
            getattr(m, key)[...] = value[key]
        for a in ("_rot_corr", "_tip1", *self._RUNTIME_ATTRS):
            setattr(self, a, _copy(value[a]))

    # ---- backend hooks ------------------------------------------------------------------
    @abc.abstractmethod
    def _apply_actuation(self, rotations: NDArray[np.float64],
                         translations: NDArray[np.float64]) -> None:
        """Write an actuation into the model's runtime fields (with
        :meth:`_write_transmissions`)."""

    @abc.abstractmethod
    def _initial_shape(self, rotations: NDArray[np.float64],
                       translations: NDArray[np.float64]) -> None:
        """Put the rods on the torsion-free shape at this actuation (zero velocities)."""

    @abc.abstractmethod
    def _apply_gravity(self) -> None:
        """Add the tubes' weight to ``data.xfrc_applied``."""

    @abc.abstractmethod
    def _apply_tip_wrench(self) -> None:
        """Add the tip force and moment to ``data.xfrc_applied`` / ``qfrc_applied``."""

    @abc.abstractmethod
    def _correct_ties(self, gain: float) -> None:
        """Move the tie anchors by ``gain`` times their gap (integral correction)."""

    @abc.abstractmethod
    def _vertex_positions(self) -> NDArray[np.float64]:
        """(k, 3) all rod vertex positions up to the innermost tip [m] (the settle residual)."""

    @abc.abstractmethod
    def _edge_points(self) -> NDArray[np.float64]:
        """(N+1, 3) backbone points [m] at the grid's edge centres ``grid.s_edge``."""

    @abc.abstractmethod
    def _point(self, s: float) -> NDArray[np.float64]:
        """(3,) the backbone point at arc length s [m] (0 <= s <= s_max)."""

    @abc.abstractmethod
    def _twist_rows(self) -> NDArray[np.float64]:
        """(n, N+1) psi_i at every edge centre [rad] (solver convention, unwrapped)."""

    @abc.abstractmethod
    def to_xml(self) -> str:
        """MJCF of the generated model (for inspection)."""


__all__ += ["ActuationError"]
