"""Backend-independent parts of the rod models: results, actuation handling, settle loop, and the
comparison with the solver.

A backend subclasses :class:`RodModel` and implements the ``_``-prefixed hooks; everything a
caller uses (``set_actuation``, ``step``, ``settle``, ``backbone``, state save/restore) is defined
here once.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot, validate_actuation
from solver.tubes import ActuationError

from .options import ModelOptions, SettleOptions

__all__ = ["RodModel", "Backbone", "SettleResult", "ModelInstabilityError", "Comparison",
           "compare", "relative_twist_at_tip"]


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
        Backbone points [m] (midpoints of the rod edges; the last one is the innermost tip).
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


def relative_twist_at_tip(twist_s: NDArray[np.float64], twist: NDArray[np.float64],
                          s_tip: float) -> float:
    """theta = psi_2 - psi_1 at arc length ``s_tip`` [rad] from (n, m) twist rows on ``twist_s``."""
    a = np.interp(s_tip, twist_s, twist[1])
    b = np.interp(s_tip, twist_s, twist[0])
    return float(a - b)


def compare(backbone: Backbone, result: Any) -> Comparison:
    """Errors of a model backbone against a :class:`solver.SolveResult` (same actuation)."""
    s_ref = np.asarray(result.s)
    pos_ref = np.asarray(result.positions)
    tip_err = float(np.linalg.norm(backbone.tube_tips[0] - result.tip_position))
    tube_err = np.linalg.norm(backbone.tube_tips - result.tube_tips, axis=1)
    ref_at = np.stack([np.interp(backbone.s, s_ref, pos_ref[:, k]) for k in range(3)], axis=1)
    max_pos = float(np.max(np.linalg.norm(backbone.positions - ref_at, axis=1)))
    theta_err = 0.0
    if backbone.twist.shape[0] > 1:
        s2 = float(s_ref[result.tip_index[1]])
        ref_t = float(result.twist[1, result.tip_index[1]] - result.twist[0, result.tip_index[1]])
        ok = np.isfinite(backbone.twist[1])
        model_t = relative_twist_at_tip(backbone.s[ok], backbone.twist[:, ok], s2)
        theta_err = abs(model_t - ref_t)
    return Comparison(tip_error=tip_err, tube_tip_errors=tube_err, max_position_error=max_pos,
                      theta_tip_error=theta_err)


class RodModel(abc.ABC):
    """A compiled MuJoCo model of a concentric-tube robot (owns its MjModel and MjData).

    Not constructed directly: use :func:`models.build`.
    """

    backend: str = ""

    def __init__(self, robot: Robot, options: ModelOptions) -> None:
        self.robot = robot
        self.options = options
        self._rotations = np.zeros(robot.n)
        self._translations = np.zeros(robot.n)
        self._tip_force = np.zeros(3)
        self._tip_moment = np.zeros(3)

    # ---- owned MuJoCo objects (the backends set _spec, _model, _data, _tubes) ------------
    _spec: mujoco.MjSpec
    _model: mujoco.MjModel
    _data: mujoco.MjData
    _tubes: list[Any]  # per tube: the backend's index record, with ``tip_mocap``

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
        for _ in range(int(nstep)):
            self._before_step()
            mujoco.mj_step(self.model, self.data)
            self._after_step()
        self._after_steps()
        self.check_health()

    def check_health(self) -> None:
        """Raise :class:`ModelInstabilityError` on NaN/Inf state or any ``data.warning``."""
        d = self.data
        bad = [mujoco.mjtWarning(i).name for i in range(len(d.warning)) if d.warning[i].number]
        # an inextensible rod cannot reach beyond its arc length: a vertex 50 % farther out is a
        # blown-up state even when MuJoCo raised no warning and the numbers are finite
        grid = getattr(self, "grid", None)
        if grid is not None and not bad:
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

    # ---- backend hooks ------------------------------------------------------------------
    @abc.abstractmethod
    def _check_range(self, translations: NDArray[np.float64]) -> None:
        """Raise ActuationError if the model cannot represent these translations."""

    @abc.abstractmethod
    def _apply_actuation(self, rotations: NDArray[np.float64],
                         translations: NDArray[np.float64]) -> None:
        """Write an actuation into the model's runtime fields."""

    def _before_step(self) -> None:  # noqa: B027 - optional hook
        """Per-step work before mj_step (applied loads)."""

    def _after_step(self) -> None:  # noqa: B027 - optional hook
        """Per-step work after mj_step (tie correction)."""

    def _after_steps(self) -> None:  # noqa: B027 - optional hook
        """Work after a batch of steps (markers)."""

    @abc.abstractmethod
    def _vertex_positions(self) -> NDArray[np.float64]:
        """(k, 3) all rod vertex positions [m]."""

    def tie_gap(self) -> float:
        """Largest distance between tied vertices of different tubes [m]."""
        return 0.0

    @abc.abstractmethod
    def tip_positions(self) -> NDArray[np.float64]:
        """(n, 3) tube tip positions [m], innermost first."""

    @abc.abstractmethod
    def backbone(self) -> Backbone:
        """The backbone and each tube's twist (solver conventions)."""

    @abc.abstractmethod
    def to_xml(self) -> str:
        """MJCF of the generated model (for inspection)."""

    @abc.abstractmethod
    def _get_runtime(self) -> Any:
        """Copy of the runtime-edited model fields."""

    @abc.abstractmethod
    def _set_runtime(self, value: Any) -> None:
        """Restore the runtime-edited model fields."""


__all__ += ["ActuationError"]
