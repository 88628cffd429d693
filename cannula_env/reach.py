"""``CannulaReach-v0`` (Box observation) and ``CannulaReachGoal-v0`` (goal-conditioned, for HER).

Both share :class:`CannulaReachBase`; they differ only in the observation and in
:meth:`CannulaReachGoalEnv.compute_reward`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces, utils
from numpy.typing import ArrayLike, NDArray

from solver import (
    ActuationError,
    Loads,
    Robot,
    RotationUnitsWarning,
    SolveResult,
    TrackerOptions,
    jacobian,
    solve,
)
from solver.designs import max_coupling_ratio

from .actuation import ActuationLimits
from .config import EnvConfig
from .dynamics import Dynamics, DynamicsError, dynamics_options, make_dynamics
from .family import MAX_TUBES, RobotFamily, max_design_length, tube_features
from .goals import PlacementError, WithinSteps, sample_goal
from .robots import load_robot, randomize_robot
from .safety import CLEARANCE, STABILITY, Damper, safe_step

__all__ = ["CannulaReachBase", "CannulaReachEnv", "CannulaReachGoalEnv"]

_GOAL_INDEPENDENT_TERMS = ("reward_ctrl", "reward_snap", "reward_limit")


def distance(x: NDArray, y: NDArray) -> NDArray:
    """|x - y| over the last axis, with the same rounding for one point and for a batch (the
    vector envs' rewards equal the single envs' bit for bit)."""
    d = x - y
    return np.sqrt(np.sum(d * d, axis=-1))


#: Observation key of the goal error (``observe_goal_delta``)
GOAL_DELTA = "goal_delta"


def goal_delta(obs: Mapping[str, NDArray]) -> NDArray[np.float32]:
    """desired_goal - achieved_goal of a goal env's observation (or a batch of them), in
    float32: the value the env observes and the one HER relabelling recomputes."""
    return (np.asarray(obs["desired_goal"], np.float32)
            - np.asarray(obs["achieved_goal"], np.float32))


#: Observation keys of the model's step toward the goal (``observe_model_step``)
MODEL_INVERSE = "model_inverse"
MODEL_STEP = "model_step"
#: The constrained env's model clearances and their gradients (``observe_clearance`` there)
MODEL_CLEARANCE = "model_clearance"
#: The model's stability determinant and its gradient (``observe_stability``)
MODEL_STABILITY = "model_stability"
#: Bound of the ``model_stability`` entries (the determinant; its gradient per action unit,
#: which grows without bound at a fold)
STABILITY_BOUND = 1e3
#: Forward-difference step of the model's margin gradients [action units]: 2 mrad or 40 um,
#: where the margins' curvature along a full action leaves a relative error of about the step
#: itself, and the solver's tolerance (1e-9 rad) stays far below the differences.
GRADIENT_STEP = 0.02


def model_step(obs: Mapping[str, NDArray]) -> NDArray[np.float32]:
    """clip(P (desired_goal - achieved_goal), -1, 1) of a goal env's observation (or a batch),
    P being its ``model_inverse`` ((..., 2 slots * 3), rows of 3): the resolved-rate action
    toward the goal, in float32; the value the env observes and the one HER relabelling
    recomputes. With ``model_clearance`` (the constrained env's ``observe_clearance``) or
    ``model_stability`` (``observe_stability``) keys that step is projected onto the model's
    linearised margins (:func:`cannula_env.safety.safe_step`); they do not depend on the goal,
    so a relabelled goal's step is recomputed the same way."""
    inv = np.asarray(obs[MODEL_INVERSE], np.float32)
    inv = inv.reshape(inv.shape[:-1] + (-1, 3))
    step = np.clip(np.einsum("...ij,...j->...i", inv, goal_delta(obs)), -1.0, 1.0)
    constraints = margin_constraints(obs)
    if constraints:
        return safe_step(step, *constraints)
    return step.astype(np.float32)


def margin_constraints(obs: Mapping[str, NDArray]) -> list[tuple[NDArray, Damper]]:
    """The model's linearised margins a goal env observes (``model_clearance``,
    ``model_stability``) as :func:`cannula_env.safety.safe_step`'s (rows, damper) pairs; empty
    without those keys."""
    return [(np.asarray(obs[key]), damper) for key, damper in ((MODEL_CLEARANCE, CLEARANCE),
                                                               (MODEL_STABILITY, STABILITY))
            if key in obs]


#: Tip motion [m per action unit] below which a direction of the tip Jacobian counts as lost
#: (a full action moves the tip less than a micrometre that way): the least-squares inverse
#: leaves it out, which also bounds every entry of the inverse by 1 / MODEL_MIN_SINGULAR.
MODEL_MIN_SINGULAR = 1e-6


def least_squares_inverse(jac: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) the minimum-norm least-squares inverse of a tip Jacobian ``jac`` (3, k) [m per
    action unit], without the directions whose singular value is below
    :data:`MODEL_MIN_SINGULAR` (the resolved-rate step of a robot that cannot move that way)."""
    u, sv, vt = np.linalg.svd(jac, full_matrices=False)
    keep = sv >= MODEL_MIN_SINGULAR
    return np.asarray((vt[keep].T / sv[keep]) @ u[:, keep].T, dtype=float)


#: observe_model_step on an env whose goal is not a tip position
MODEL_STEP_ERROR = ("observe_model_step is only for the goal envs whose goal is a tip position "
                    "(CannulaReachGoal-v0, CannulaReachConstrained-v0, CannulaReachSnap-v0)")


#: Draws a reset may make in turn when the task cannot place its goal, scene or path (family
#: designs; for the path env also start states and paths; ``info["placement_redraws"]``
#: counts them).
PLACEMENT_REDRAWS = 20


#: observe_goal_delta on an env without a Dict observation (one message for the env and the
#: validation without an env)
BOX_GOAL_DELTA_ERROR = ("observe_goal_delta is only for the goal envs (Dict observations); "
                        "this env's observation holds the goal error already")


@dataclass(frozen=True, kw_only=True)
class ModelEquilibrium:
    """An equilibrium of the env's model (:meth:`CannulaReachBase.model_equilibrium`).

    Attributes
    ----------
    result : SolveResult
        The solver's stable equilibrium.
    robot : Robot
        The robot it was solved for.
    rotations, translations : (n,) ndarray
        Its actuation [rad], [m].
    solve_options : dict
        The :func:`solver.solve` keyword arguments it was solved with (grid, model), for
        neighbouring solves on the same discretisation.
    """

    result: SolveResult
    robot: Robot
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    solve_options: dict[str, Any]

    def neighbour(self, rotations: NDArray[np.float64], translations: NDArray[np.float64]
                  ) -> SolveResult | None:
        """The model's equilibrium at a nearby actuation [rad], [m]: Newton from this one's
        distal angles on the same grid and model; None where the actuation is not valid."""
        with warnings.catch_warnings():
            # the env's rotations may pass 4 pi: they are radians, not degrees
            warnings.simplefilter("ignore", RotationUnitsWarning)
            try:
                return solve(self.robot, rotations, translations,
                             guess=self.result.distal_angles, **self.solve_options)
            except ActuationError:
                return None


class Margin(NamedTuple):
    """One kind of the model's margins that :meth:`CannulaReachBase.safe_action` keeps.

    Attributes
    ----------
    rows : (k, 1 + 2 slots) ndarray
        Per margin its value at the current state and its gradient per action unit (rows
        beyond the damper's influence do not constrain).
    damper : Damper
        The kind's velocity damper (:mod:`cannula_env.safety`).
    values : callable
        ``values(result) -> (k,)``: the margins of another equilibrium of the model (a
        :class:`solver.SolveResult`), to check a step exactly.
    """

    rows: NDArray[np.float64]
    damper: Damper
    values: Callable[[SolveResult], NDArray[np.float64]]


#: :meth:`CannulaReachBase.safe_action`: projections with the dampers' gains halved, then
#: halvings of the last step, that it checks before it holds still.
SAFE_TIGHTENINGS = 2
SAFE_HALVINGS = 4
#: Largest change of a distal angle [rad] over one checked step that still counts as the same
#: equilibrium branch (the solver dynamics' ``solver.TrackerOptions.max_jump``).
SAME_BRANCH_JUMP = TrackerOptions().max_jump
#: Relative round-off a margin below the kept one may lose over a checked step.
FLOOR_SLACK = 1e-9


class CannulaReachBase(gym.Env):
    """Shared machinery (see :class:`CannulaReachEnv` for the documentation)."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}
    #: ``"box"`` (a flat observation) or ``"goal"`` (Gymnasium-Robotics' Dict observation)
    observation_space_kind = "box"
    #: whether the goal is a tip position (3,) [m] (``observe_model_step`` needs one)
    point_goal = False

    @classmethod
    def check_observation_options(cls, observe_goal_delta: bool, observe_model_step: bool
                                  ) -> None:
        """Raise ValueError for an observation option this env class cannot have."""
        if observe_goal_delta and cls.observation_space_kind != "goal":
            raise ValueError(BOX_GOAL_DELTA_ERROR)
        if observe_model_step and not (cls.observation_space_kind == "goal" and cls.point_goal):
            raise ValueError(MODEL_STEP_ERROR)

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.render_mode = render_mode
        self.config = cfg = self._make_config(kwargs)
        self.check_observation_options(cfg.observe_goal_delta, cfg.observe_model_step)
        # model_jacobian's warm starts (the observer's and the oracle's own branches)
        self._model_guess: dict[bool, NDArray[np.float64] | None] = {False: None, True: None}
        # model_equilibrium's last result per oracle flag, with the state it belongs to
        self._model_cache: dict[bool, tuple[Any, ModelEquilibrium | None]] = {}
        # model_gradient's neighbouring solves, with the state they belong to
        self._model_perturbed: dict[bool, tuple[Any, list]] = {}
        self._renderer = None
        fam = cfg.family_config
        #: The robot family of ``robot="family"`` (None for one robot).
        self.family = None if fam is None else RobotFamily(fam, cfg.min_tube_extension)
        if self.family is None:
            self.robot_spec = load_robot(cfg.robot, cfg.robot_file)
            self._use_robot(self.robot_spec.robot)
        else:  # the spaces do not depend on the robot; every reset draws one
            self.robot_spec = None
            self._use_robot(self.family.design(0))
        n = self.n
        #: Tube slots of the action and observation spaces (the robot's tubes, or MAX_TUBES).
        self.slots = n if self.family is None else MAX_TUBES
        self._design_key: int | None = None
        self._init_rot = (np.zeros(n) if cfg.initial_rotations is None
                          else np.asarray(cfg.initial_rotations, float))
        if self.robot_spec is None:  # random starts only (EnvConfig checks it)
            self._init_trans = np.zeros(n)
        elif isinstance(cfg.initial_translations, str):
            try:
                self._init_trans = self.robot_spec.beta(
                    None if cfg.initial_translations == "default" else cfg.initial_translations)
            except KeyError as exc:
                raise ValueError(f"initial_translations: {exc.args[0]}") from None
        else:
            self._init_trans = np.asarray(cfg.initial_translations, float)
        if self._init_rot.shape != (n,) or self._init_trans.shape != (n,):
            raise ValueError(f"initial_rotations and initial_translations must have {n} entries")
        if cfg.initial_state == "fixed":
            bad = self.limits.violations(self._init_rot, self._init_trans)
            if bad:
                raise ValueError("initial_rotations/initial_translations break the actuation "
                                 "limits: " + "; ".join(bad))
        if self.robot_spec is None:  # the MuJoCo model is rebuilt for each robot at its start
            options = dynamics_options(cfg)
        else:
            options = dynamics_options(
                cfg, max_exposed_length=float(self.limits.trans_high[0] + self.robot.lengths[0]),
                build_translations=self.robot_spec.beta())
        self.dynamics: Dynamics = make_dynamics(cfg.dynamics, options)
        self._curriculum = cfg.curriculum
        self._curriculum_step = 0
        self._tolerance = (cfg.goal_tolerance if self._curriculum is None
                           else self._curriculum.tolerance(0))
        self.action_space = spaces.Box(-1.0, 1.0, (2 * self.slots,), dtype=np.float32)
        # observation bounds: tips lie within the longest tube's length of the exit
        self._reach = (float(self.robot.lengths.max()) if self.family is None
                       else max_design_length())
        self._pos_bound = self._reach + 10 * cfg.observation_noise_tip + 1e-2
        self._a = self._init_rot.copy()
        self._b = self._init_trans.copy()
        self._goal: NDArray[np.float64] | None = None
        self._episode_snaps = 0
        self._tip_load = cfg.load
        self._loads: Loads | None = None
        if self._tip_load is not None and not self._tip_load.random:
            self._loads = Loads(tip_force=self._tip_load.force, tip_moment=self._tip_load.moment)

    def _make_config(self, kwargs: dict[str, Any]) -> EnvConfig:
        """The robot's options from the keyword arguments (task envs split off their own)."""
        return EnvConfig(**kwargs)

    def _use_robot(self, robot) -> None:
        """Make ``robot`` the nominal robot: its tube count, actuation limits and the per-tube
        action scales (at construction, and at each reset that draws a family robot)."""
        cfg = self.config
        self.nominal_robot = self.robot = robot
        n = self.n = robot.n
        self.limits = ActuationLimits(robot, cfg.rotation_limits, cfg.translation_limits,
                                      cfg.min_tube_extension)
        self._scale = np.concatenate([np.full(n, cfg.max_rotation_step),
                                      np.full(n, cfg.max_translation_step)])
        self._act_noise = np.concatenate([np.full(n, cfg.actuation_noise_rotation),
                                          np.full(n, cfg.actuation_noise_translation)])
        if self.family is not None:  # (MAX_TUBES, features) and (MAX_TUBES,) mask
            self._tube_features, self._tube_mask = tube_features(robot)
        margin_t = 10 * cfg.observation_noise_translation + 1e-3
        self._trans_lo = self.limits.trans_low - margin_t
        self._trans_hi = self.limits.trans_high + margin_t
        if self._renderer is not None:  # drawn with the previous robot's tube radii
            self._renderer.close()
            self._renderer = None

    def _pad(self, x: NDArray, fill: float = 0.0, slots: int | None = None) -> NDArray:
        """Per-tube values (n,) in the spaces' tube slots (``slots``, default :attr:`slots`),
        absent tubes ``fill``."""
        slots = self.slots if slots is None else slots
        x = np.asarray(x)
        if x.shape[0] == slots:
            return x.copy()
        out = np.full(slots, fill, dtype=x.dtype)
        out[: x.shape[0]] = x
        return out

    def _pad_pairs(self, x: NDArray) -> NDArray:
        """(2n,) rotation and translation entries in the (2 slots,) action layout."""
        n = self.n
        return np.concatenate([self._pad(x[:n]), self._pad(x[n:])])

    # ------------------------------------------------------------------ the model
    def model_equilibrium(self, oracle: bool = False) -> ModelEquilibrium | None:
        """The solver's equilibrium at the current state, as the model of the ``model_*``
        observations and the baselines see it; None when it finds no stable one there.

        Parameters
        ----------
        oracle : bool
            False (the ``model_step`` observation): the model a controller has, built from what
            the policy observes: the nominal robot (no domain randomisation), the measured
            actuation (with its noise), no loads (they are not observed), following its own
            equilibrium (Newton from the previous step's, from the default start when that
            fails). True (:class:`cannula_env.baselines.JacobianTracker`): the equilibrium the
            solver dynamics follow (their branch, model and grid: the robot known exactly);
            other dynamics (MuJoCo, where the solver is a model of the rod): the episode's
            robot at its actuation.

        One solve per state: the result is kept until the actuation or the robot changes.
        """
        tr = getattr(self.dynamics, "tracker", None) if oracle else None
        if tr is not None:  # solver dynamics, exactly
            (a, b), robot = tr.actuation, tr.robot
            kw: dict[str, Any] = {"model": self.dynamics.options.model, "max_step": tr.max_step,
                                  "tol": tr.options.tol}
            if tr.loads is not None:  # the loaded equilibrium the dynamics follow
                kw["loads"] = tr.loads
            guess: NDArray[np.float64] | None = tr.distal_angles
        else:
            robot = self.robot if oracle else self.nominal_robot
            a, b = (self._a, self._b) if oracle else (self._meas_a, self._meas_b)
            kw = {"max_step": self.config.solver_max_step}
            guess = self._model_guess[oracle]
        key = (oracle, id(robot), np.asarray(a, float).tobytes(), np.asarray(b, float).tobytes(),
               None if guess is None else np.asarray(guess, float).tobytes())
        cached = self._model_cache.get(oracle)
        if cached is not None and cached[0] == key:
            return cached[1]
        res = None
        with warnings.catch_warnings():
            # the env's rotations may pass 4 pi: they are radians, not degrees
            warnings.simplefilter("ignore", RotationUnitsWarning)
            for start in ([guess] if guess is not None else []) + [None]:
                try:
                    res = solve(robot, a, b, guess=start, **kw)
                except ActuationError:  # a measured actuation outside the valid set (noise)
                    res = None
                    break
                if res.success and res.stable:
                    break
            else:
                res = None
        out = None if res is None else ModelEquilibrium(result=res, robot=robot,
                                                        rotations=np.array(a, float),
                                                        translations=np.array(b, float),
                                                        solve_options=kw)
        if tr is None and res is not None:
            self._model_guess[oracle] = res.distal_angles
            key = key[:-1] + (np.asarray(res.distal_angles, float).tobytes(),)
        self._model_cache[oracle] = (key, out)
        return out

    def model_jacobian(self, oracle: bool = False) -> NDArray[np.float64] | None:
        """(3, 2n) d tip / d action [m per action unit] at the current state, from the solver
        (:meth:`model_equilibrium`, whose ``oracle`` it takes); None when it finds no stable
        equilibrium there. An action of 1 moves by the env's largest step per control period.
        """
        eq = self.model_equilibrium(oracle)
        if eq is None:
            return None
        return np.asarray(jacobian(eq.result).actuation[:3] * self._scale, dtype=float)

    def model_gradient(self, oracle: bool, margins: Callable[[SolveResult], NDArray]
                       ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Margins of the model's equilibrium and their gradients per action unit.

        Parameters
        ----------
        oracle : bool
            The model (:meth:`model_equilibrium`).
        margins : callable
            ``margins(result) -> (k,)`` values of a :class:`solver.SolveResult` (clearances [m],
            the stability determinant).

        Returns
        -------
        (h (k,), g (k, 2n)) or None without a stable equilibrium. g comes from forward
        differences of :data:`GRADIENT_STEP` per action entry (backward where the step would
        leave the valid actuations), each a solve warm-started from the model's equilibrium on
        its grid; the solves are shared by every caller at the same state.
        """
        eq = self.model_equilibrium(oracle)
        if eq is None:
            return None
        key = self._model_cache[oracle][0]
        cached = self._model_perturbed.get(oracle)
        if cached is None or cached[0] != key:
            n = eq.robot.n
            moved: list[tuple[float, SolveResult] | None] = []
            for j in range(2 * n):
                found = None
                for sign in (1.0, -1.0):
                    d = np.zeros(2 * n)
                    d[j] = sign * GRADIENT_STEP * self._scale[j]
                    r = eq.neighbour(eq.rotations + d[:n], eq.translations + d[n:])
                    if r is not None and r.success and r.stable:  # else at a limit: the other side
                        found = (sign * GRADIENT_STEP, r)
                        break
                moved.append(found)
            cached = self._model_perturbed[oracle] = (key, moved)
        h0 = np.asarray(margins(eq.result), dtype=float)
        grad = np.zeros((h0.size, len(cached[1])))
        for j, found in enumerate(cached[1]):
            if found is not None:  # no stable neighbour either way: no gradient that way
                grad[:, j] = (np.asarray(margins(found[1]), dtype=float) - h0) / found[0]
        return h0, grad

    def model_stability(self, oracle: bool = False) -> NDArray[np.float64]:
        """(1 + 2 slots,) the model's stability determinant (``SolveResult.stability_det``: 1
        for uncoupled tubes, 0 at a fold) and its gradient per action unit in the action
        layout, clipped to :data:`STABILITY_BOUND`: the constraint of
        :func:`cannula_env.safety.safe_step` that keeps a step away from a snap. The gradient
        is computed only below :data:`cannula_env.safety.STABILITY`'s influence (else zero);
        without an equilibrium: the bound and zeros (no constraint)."""
        out = np.zeros(1 + self.action_space.shape[0])
        out[0] = STABILITY_BOUND
        eq = self.model_equilibrium(oracle)
        if eq is None:
            return out
        det = float(eq.result.stability_det)
        out[0] = det
        if det < STABILITY.influence:
            got = self.model_gradient(oracle, lambda r: np.array([r.stability_det]))
            if got is not None:
                out[1:] = self._pad_pairs(got[1][0])
        return np.clip(out, -STABILITY_BOUND, STABILITY_BOUND)

    def _safety_margins(self, clearance: bool, stability: bool, oracle: bool
                        ) -> list[Margin]:
        """The model margins :meth:`safe_action` keeps (tasks add theirs: obstacles)."""
        if not stability:
            return []
        return [Margin(rows=self.model_stability(oracle)[None, :], damper=STABILITY,
                       values=lambda r: np.array([r.stability_det]))]

    def safe_action(self, action: ArrayLike, *, clearance: bool = True,
                    stability: bool | None = None, oracle: bool = False
                    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """An action made to keep the model's margins: a safety filter on an agent's output.

        The action (clipped to the box) is projected onto the model's linearised margins
        within their dampers' influence (:func:`cannula_env.safety.safe_step`: the step may
        close at most the fraction ``gain`` of a margin above the kept one). The linearisation
        is then checked on the model itself: the model's equilibrium at the actuation the step
        leads to (the env's limits applied, Newton from the current one) must be stable, on
        the same branch (no distal angle moved more than :data:`SAME_BRANCH_JUMP`), and keep
        every margin above what the damper allows (h - gain (h - margin), or h where h is
        already below the margin; the rows beyond the influence above the kept margin). If it
        does not, the projection is made again with the dampers' gains halved (up to
        :data:`SAFE_TIGHTENINGS` times: less approach, the motion along the margins kept), then
        the last step is halved (up to :data:`SAFE_HALVINGS` times), and else the robot holds
        still. Where no margin is within its influence the action passes unchanged, unchecked.
        On solver dynamics without noise, domain randomisation or loads, the model is the
        dynamics (to the solvers' tolerance), so a filtered step keeps the margins; elsewhere
        to the model's accuracy. Without a model equilibrium (a measured actuation outside the
        valid set, say) the action passes, reported as ``model`` False.

        Parameters
        ----------
        action : (2 slots,) array_like
            The agent's action (``Box(-1, 1)`` units).
        clearance : bool
            Keep the obstacle clearances (envs with obstacles; :data:`CLEARANCE`).
        stability : bool or None
            Keep off the folds of the equilibrium (:data:`STABILITY`). None: where the model's
            robot is coupled past its bifurcation at the current translations (chi >= 1,
            :func:`solver.designs.coupling`), the only robots whose equilibrium can snap.
        oracle : bool
            The model (:meth:`model_equilibrium`; False: what a controller knows).

        Returns
        -------
        (action (2 slots,) float32, report) where report holds ``model`` (the model had an
        equilibrium to check with), ``active`` (a margin was within its influence), ``held``
        (no candidate passed: the robot holds still), ``tries`` (the candidate steps checked
        on the model, one solve each) and ``change`` (the largest change of the robot's action
        entries, in float32).
        """
        act = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), -1.0, 1.0)
        if act.shape != self.action_space.shape:
            raise ValueError(f"action must have {self.action_space.shape[0]} entries, got "
                             f"shape {np.shape(action)}")
        if not np.all(np.isfinite(act)):
            raise ValueError(f"action must be finite, got {act.tolist()}")
        report: dict[str, Any] = {"model": True, "active": False, "held": False, "tries": 0,
                                  "change": 0.0}
        eq = self.model_equilibrium(oracle)
        if eq is None:  # no model to keep margins with (reported): the action passes
            report["model"] = False
            return act.astype(np.float32), report
        if stability is None:  # chi of the model's own discretised problem (no rebuild)
            stability = bool(eq.robot.n > 1
                             and max_coupling_ratio(eq.result.problem) >= 1.0)
        near = [mg for mg in self._safety_margins(clearance, stability, oracle)
                if np.any(mg.rows[:, 0] < mg.damper.influence)]
        if not near:
            return act.astype(np.float32), report
        floors = []
        for mg in near:
            h, d = mg.rows[:, 0], mg.damper
            # a margin below the kept one may not shrink, up to the solver's round-off (else a
            # margin no step can move would hold the robot for good)
            floors.append(np.where(h >= d.influence, d.margin,
                                   np.where(h > d.margin, h - d.gain * (h - d.margin),
                                            h - FLOOR_SLACK * np.maximum(1.0, np.abs(h)))))

        def projected(k: int) -> NDArray[np.float64]:
            # the dampers' gains divided by 2^k: the approach along the margins' gradients
            # shrinks, the motion along them stays
            return safe_step(act, *[(mg.rows, replace(mg.damper, gain=mg.damper.gain / 2 ** k))
                                    for mg in near]).astype(np.float64)

        def candidates():
            last = projected(0)
            yield last
            for k in range(1, SAFE_TIGHTENINGS + 1):
                tighter = projected(k)
                if np.array_equal(tighter, last):  # the projection did not bind: no new step
                    continue
                last = tighter
                yield last
            for _ in range(SAFE_HALVINGS):
                last = 0.5 * last
                yield last

        n, m = eq.robot.n, self.slots
        taken = np.zeros_like(act)
        tries = 0
        held = True
        for cand in candidates():
            tries += 1
            d = np.concatenate([cand[:n], cand[m:m + n]]) * self._scale
            try:
                a2, b2, _ = self.limits.apply(eq.rotations, eq.translations, d[:n], d[n:])
            except ValueError:  # a measured actuation outside the valid set
                continue
            r = eq.neighbour(a2, b2)
            if r is None:
                continue
            # the same branch (as the solver dynamics' tracker requires: Newton may also
            # converge across a fold to another stable branch), stable, every margin kept
            same = float(np.max(np.abs(r.distal_angles - eq.result.distal_angles))
                         ) <= SAME_BRANCH_JUMP
            if r.success and r.stable and same and all(
                    np.all(np.asarray(mg.values(r), float) >= f)
                    for mg, f in zip(near, floors, strict=True)):
                taken, held = cand, False
                break
        joints = np.r_[0:n, m:m + n]  # the absent tubes' slots are ignored
        report.update(active=True, held=held, tries=tries, change=float(np.max(np.abs(
            taken[joints].astype(np.float32) - act[joints].astype(np.float32)))))
        return taken.astype(np.float32), report

    def _model_observation(self) -> dict[str, NDArray[np.float32]]:
        """The ``model_*`` keys that :func:`model_step` projects on (``observe_stability``;
        tasks add their own)."""
        if not self.config.observe_stability:
            return {}
        return {MODEL_STABILITY: self.model_stability().astype(np.float32)}

    def _model_inverse(self) -> NDArray[np.float32]:
        """(2 slots * 3,) the least-squares inverse of :meth:`model_jacobian` in the action
        layout, rows of 3 [action units per m] (absent tubes' rows zero; all zero without an
        equilibrium): the ``model_inverse`` observation."""
        jac = self.model_jacobian()
        rows = np.zeros((self.action_space.shape[0], 3))
        if jac is not None:
            inv = least_squares_inverse(jac)  # (2n, 3)
            rows = np.stack([self._pad_pairs(inv[:, c]) for c in range(3)], axis=1)
        return rows.ravel().astype(np.float32)

    # ------------------------------------------------------------------ tolerance
    @property
    def tolerance(self) -> float:
        """Current success tolerance [m] (the curriculum's value, or ``goal_tolerance``)."""
        return self._tolerance

    def set_curriculum_step(self, step: int) -> None:
        """Set the curriculum's step count (e.g. from a training callback via ``env_method``)."""
        self._curriculum_step = int(step)
        if self._curriculum is not None:
            self._tolerance = self._curriculum.tolerance(self._curriculum_step)

    def set_tolerance(self, tolerance: float) -> None:
        """Override the tolerance [m] (disables the curriculum)."""
        if not np.isfinite(tolerance) or tolerance <= 0:
            raise ValueError(f"tolerance must be > 0 [m], got {tolerance!r}")
        self._curriculum = None
        self._tolerance = float(tolerance)

    # ------------------------------------------------------------------ reward
    def _goal_terms(self, d: NDArray | float) -> tuple[NDArray, NDArray]:
        """(distance term, success term) of the reward for tip errors d [m] (any shape)."""
        cfg = self.config
        d = np.asarray(d, dtype=np.float64)
        success = d <= self._tolerance
        if cfg.reward_type == "dense":
            dist = -cfg.reward_dist_weight * d
        else:
            dist = -(~success).astype(np.float64)
        return dist, cfg.reward_success_bonus * success.astype(np.float64)

    def _reward_points(self) -> tuple[NDArray, NDArray]:
        """(achieved, desired) positions [m] the reward is computed from."""
        return self._meas_tip, self._goal

    def _goal_reward_terms(self, achieved: NDArray, desired: NDArray
                           ) -> dict[str, NDArray]:
        """The goal-dependent reward terms (over leading batch axes) of achieved and desired
        goals; the reward adds them in this order."""
        dist, succ = self._goal_terms(distance(achieved, desired))
        return {"reward_dist": dist, "reward_success": succ}

    def _get_rew(self, action: NDArray, snaps: int, limited: bool
                 ) -> tuple[float, dict[str, float]]:
        cfg = self.config
        achieved, desired = self._reward_points()
        goal_terms = self._goal_reward_terms(np.asarray(achieved, np.float64),
                                             np.asarray(desired, np.float64))
        terms = {k: float(v) for k, v in goal_terms.items()}
        terms.update({
            "reward_ctrl": -cfg.reward_ctrl_weight * float(np.sum(action * action)),
            "reward_snap": -cfg.snap_penalty * snaps,
            "reward_limit": -cfg.limit_penalty * float(limited),
        })
        # same arithmetic as CannulaReachGoalEnv.compute_reward (bit-identical rewards)
        extra = float(sum(terms[k] for k in _GOAL_INDEPENDENT_TERMS))
        return float(sum(goal_terms.values()) + extra), terms

    # ------------------------------------------------------------------ observation
    def _measure(self) -> None:
        """Draw the sensor noise of this step (stored, so observations are reproducible)."""
        cfg, rng = self.config, self.np_random
        tip = self.dynamics.tip_position
        a, b = self._a, self._b
        if cfg.observation_noise_tip > 0:
            tip = tip + rng.normal(0.0, cfg.observation_noise_tip, 3)
        if cfg.observation_noise_rotation > 0:
            a = a + rng.normal(0.0, cfg.observation_noise_rotation, self.n)
        if cfg.observation_noise_translation > 0:
            b = b + rng.normal(0.0, cfg.observation_noise_translation, self.n)
        self._meas_tip = np.clip(tip, -self._pos_bound, self._pos_bound)
        self._meas_a = a
        self._meas_b = np.clip(b, self._trans_lo, self._trans_hi)
        if cfg.observe_branch:
            phi = self.dynamics.distal_angles
            self._meas_branch = phi[1:] - phi[0]

    def _joint_obs(self) -> NDArray[np.float64]:
        # per-tube entries in the spaces' tube slots (for one robot: its own tubes, no padding)
        parts = [self._pad(np.cos(self._meas_a)), self._pad(np.sin(self._meas_a)),
                 self._pad(self._meas_b)]
        if self.config.observe_branch:
            k = self.slots - 1
            parts += [self._pad(np.cos(self._meas_branch), slots=k),
                      self._pad(np.sin(self._meas_branch), slots=k)]
        if self.family is not None:
            parts += [self._tube_features.ravel(), self._tube_mask]
        return np.concatenate(parts)

    def _joint_bounds(self) -> tuple[NDArray, NDArray]:
        m = self.slots
        k = 2 * (m - 1) if self.config.observe_branch else 0
        if self.family is None:
            t_lo, t_hi, f = self._trans_lo, self._trans_hi, 0
        else:  # any family robot: bases within the longest tube's length behind the exit
            margin_t = 10 * self.config.observation_noise_translation + 1e-3
            t_lo, t_hi = np.full(m, -max_design_length() - margin_t), np.full(m, margin_t)
            f = self._tube_features.size + m  # tube parameters and mask, in [0, 1]
        lo = np.concatenate([-np.ones(2 * m), t_lo, -np.ones(k), np.zeros(f)])
        hi = np.concatenate([np.ones(2 * m), t_hi, np.ones(k), np.ones(f)])
        return lo, hi

    def _get_obs(self):  # pragma: no cover - defined by subclasses
        raise NotImplementedError

    # ------------------------------------------------------------------ info
    def _info(self, tip_meas: NDArray) -> dict[str, Any]:
        true_tip = self.dynamics.tip_position
        err = float(distance(true_tip, self._goal))
        d = float(distance(tip_meas, self._goal))
        return {
            "is_success": bool(d <= self._tolerance),
            "tip_error": err,
            "measured_error": d,
            "tolerance": float(self._tolerance),
            "tip_position": true_tip,
            "goal": self._goal.copy(),
            "rotations": self._pad(self._a),
            "translations": self._pad(self._b),
            **dict(zip(("tip_force", "tip_moment"), self.tip_wrench(), strict=True)),
        }

    def tip_wrench(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(tip force [N], tip moment [N m]) of the episode's tip-load disturbance, base frame
        (zeros without ``tip_load``)."""
        if self._loads is None:
            return np.zeros(3), np.zeros(3)
        return (np.array(self._loads.tip_force, dtype=float),
                np.array(self._loads.tip_moment, dtype=float))

    # ------------------------------------------------------------------ API
    #: keys ``reset(options=...)`` accepts
    _reset_options: tuple[str, ...] = ("goal", "rotations", "translations")

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        """Start an episode.

        ``options`` may hold ``goal`` (3,) [m], ``rotations`` (n,) [rad] and ``translations``
        (n,) [m] (a valid start actuation), overriding the configured sampling; with
        ``robot="family"`` also ``design`` (the key of the family design to use; n is then its
        tube count).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        allowed = self._reset_options + (("design",) if self.family is not None else ())
        unknown = set(options) - set(allowed)
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; allowed: "
                             + ", ".join(allowed))
        redraws = 0
        self._model_guess = {False: None, True: None}
        self._model_cache = {}
        self._model_perturbed = {}
        while True:
            if self.family is not None:
                self._draw_family_robot(options)
            factors = self._reset_robot(options)
            try:
                task_info = self._reset_task(options)
                break
            except PlacementError:
                # a family design drawn at random may not fit the task's scene (a channel about
                # a strongly curved robot's start), a path may leave the robot's reach: the
                # episode draws again where something new can be drawn, and says so
                if not self._can_redraw(options) or redraws >= PLACEMENT_REDRAWS:
                    raise
                redraws += 1
        if redraws:
            task_info["placement_redraws"] = redraws
        self._episode_snaps = 0
        self._measure()
        info = self._info(self._meas_tip)
        info.update(task_info)
        if factors:
            info["domain_randomization"] = {k: self._pad(v, 1.0) for k, v in factors.items()}
        if self.family is not None:
            for k in ("goal_rotations", "goal_translations"):
                if k in info:
                    info[k] = self._pad(info[k])
            info.update(self.family_info())
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def _observation(self) -> Any:
        """The observation step and reset return (goal envs may add derived keys)."""
        return self._get_obs()

    def _can_redraw(self, options: Mapping[str, Any]) -> bool:
        """Whether a reset that could not place its task tries again: with a family design
        drawn at random (not given in ``options``). Tasks that place from the start state
        extend it (the path env)."""
        return self.family is not None and "design" not in options

    def _draw_family_robot(self, options: Mapping[str, Any]) -> None:
        """The episode's family robot: design ``options["design"]`` or a key from
        ``np_random``."""
        fam = self.family
        assert fam is not None
        if "design" in options:
            from solver.validation import check_integer

            size = fam.config.size
            key = check_integer("reset option design", options["design"], 0,
                                (size - 1) if size is not None else 2**63 - 2)
        else:
            key = fam.sample_key(self.np_random)
        robot = fam.design(key)
        if robot is not self.nominal_robot:
            self._use_robot(robot)
        self._design_key = key

    def family_info(self) -> dict[str, Any]:
        """The episode's family robot (``robot="family"``): ``design`` (its key), ``n_tubes``,
        ``tube_mask`` (MAX_TUBES,), ``robot_name``; empty for one robot."""
        if self.family is None:
            return {}
        return {"design": self._design_key, "n_tubes": self.n,
                "tube_mask": self._tube_mask.copy(),
                "robot_name": self.nominal_robot.name}

    def _reset_robot(self, options: Mapping[str, Any]) -> dict[str, NDArray]:
        """Draw the episode's robot (domain randomisation), tip load and start actuation, and
        place the dynamics on it. Returns the domain-randomisation factors."""
        cfg, rng = self.config, self.np_random
        factors: dict[str, NDArray] = {}
        nuisance = self._nuisance_rng() if cfg.domain_randomization or (
            self._tip_load is not None and self._tip_load.random) else None
        if cfg.domain_randomization:
            self.robot, factors = randomize_robot(self.nominal_robot, cfg.domain_randomization,
                                                  nuisance)
        else:
            self.robot = self.nominal_robot
        if self._tip_load is not None and self._tip_load.random:
            f, m = self._tip_load.sample(nuisance)
            self._loads = Loads(tip_force=f, tip_moment=m)
        given = "rotations" in options or "translations" in options
        for attempt in range(20):
            if given:
                a = np.asarray(options.get("rotations", self._init_rot), float).reshape(-1)
                b = np.asarray(options.get("translations", self._init_trans), float).reshape(-1)
                bad = self.limits.violations(a, b) if a.shape == b.shape == (self.n,) else [
                    f"rotations and translations must have {self.n} entries"]
                if bad:
                    raise ValueError("reset options break the actuation limits: "
                                     + "; ".join(bad))
            elif cfg.initial_state == "random":
                a, b = self.limits.sample(rng)
            else:
                a, b = self._init_rot.copy(), self._init_trans.copy()
            try:
                if self._loads is None:  # dynamics written without loads keep working
                    self.dynamics.reset(self.robot, a, b)
                else:
                    self.dynamics.reset(self.robot, a, b, self._loads)
                break
            except DynamicsError:
                if given or cfg.initial_state == "fixed" or attempt == 19:
                    raise
        self._a, self._b = np.array(a, float), np.array(b, float)
        return factors

    def _nuisance_rng(self) -> np.random.Generator:
        """The generator of the episode's robot and tip-load draws: a child of the env's seed
        sequence, so that these draws leave ``np_random``'s stream alone and one seed gives
        the same start and goal with or without domain randomisation and loads (evaluations
        of one policy under several conditions are then paired)."""
        seq = getattr(self.np_random.bit_generator, "seed_seq", None)
        if isinstance(seq, np.random.SeedSequence):
            return np.random.default_rng(seq.spawn(1)[0])
        return np.random.default_rng(self.np_random.integers(2**63))  # a generator set by hand

    def _reset_task(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """Draw the episode's goal (after :meth:`_reset_robot`); returns extra reset info."""
        cfg, rng = self.config, self.np_random
        info: dict[str, Any] = {}
        if "goal" in options:
            goal = np.asarray(options["goal"], float).reshape(-1)
            if goal.shape != (3,) or not np.all(np.isfinite(goal)):
                raise ValueError(f"reset option goal must be 3 finite numbers [m], got "
                                 f"{options['goal']!r}")
        elif cfg.goal_sampling == "fixed":
            goal = np.asarray(cfg.goal, float)
        else:
            goal, ga, gb = sample_goal(self.robot, self.limits, rng,
                                       max_step=cfg.solver_max_step, tol=cfg.solver_tolerance,
                                       within=self.goal_reach())
            info["goal_rotations"], info["goal_translations"] = ga, gb
        self._goal = np.asarray(goal, float)
        return info

    def goal_reach(self) -> WithinSteps | None:
        """The bound on a sampled goal's actuation (``goal_max_steps`` env steps from this
        episode's start actuation), or None without one."""
        cfg = self.config
        if cfg.goal_max_steps is None:
            return None
        return WithinSteps(rotations=self._a.copy(), translations=self._b.copy(),
                           rotation_step=cfg.max_rotation_step,
                           translation_step=cfg.max_translation_step, steps=cfg.goal_max_steps)

    def _advance_task(self) -> None:
        """Move the task on by one control period (after the dynamics step, before the reward);
        the reach goals stay put."""

    def _task_truncated(self) -> bool:
        """Whether the task's own time is up (the reach envs use ``max_episode_steps``)."""
        return False

    def step(self, action):
        if self._goal is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        n, m = self.n, self.slots
        if act.shape != (2 * m,):
            raise ValueError(f"action must have {2 * m} entries (rotations then translations, "
                             f"innermost first), got shape {np.shape(action)}")
        if not np.all(np.isfinite(act)):
            raise ValueError(f"action must be finite, got {act.tolist()}")
        filtered = None
        if self.config.safety_filter:
            safe, filtered = self.safe_action(act)
            # out of the box is reported for the agent's own action on the robot's joints (the
            # absent tubes' slots are ignored); the filter's change is in its report
            outside = bool(np.any(np.abs(np.concatenate([act[:n], act[m:m + n]])) > 1.0))
            act = safe.astype(np.float64)
        if m != n:  # the absent tubes' slots are ignored
            act = np.concatenate([act[:n], act[m:m + n]])
        cmd = np.clip(act, -1.0, 1.0)
        if filtered is None:
            outside = bool(np.any(cmd != act))
        delta = cmd * self._scale
        if np.any(self._act_noise > 0):
            delta = delta + self.np_random.normal(0.0, 1.0, 2 * n) * self._act_noise
        a_new, b_new, report = self.limits.apply(self._a, self._b, delta[:n], delta[n:])
        result = self.dynamics.step(a_new, b_new)
        truncated = False
        info_extra: dict[str, Any] = {} if filtered is None else {"safety_filter": filtered}
        applied = np.concatenate([a_new - self._a, b_new - self._b]) / self._scale
        if result.ok:
            self._a, self._b = a_new, b_new
        else:
            truncated = True
            applied[:] = 0.0
            info_extra["truncation_reason"] = f"dynamics failure: {result.message}"
        self._curriculum_step += 1
        if self._curriculum is not None:
            self._tolerance = self._curriculum.tolerance(self._curriculum_step)
        self._episode_snaps += result.snaps
        self._advance_task()
        self._measure()
        reward, terms = self._get_rew(cmd, result.snaps, report.any)
        info = self._info(self._meas_tip)
        terminated = bool(info["is_success"] and self.config.terminate_on_success)
        info.update(terms)
        info.update({
            "action_out_of_bounds": outside,
            "applied_action": self._pad_pairs(applied),
            "actuation_limited": report.any,
            "limit_hits": self._pad_pairs(report.hit),
            "limit_messages": report.messages,
            "snapped": result.snaps > 0,
            "snaps": int(result.snaps),
            "cost": float(result.snaps),  # safety cost (Safety-Gymnasium convention)
            "snap_energy": float(result.energy_released),
            "episode_snaps": int(self._episode_snaps),
            "dynamics_ok": bool(result.ok),
            "dynamics_fallback": bool(result.fallback),
            "dynamics_settled": bool(result.details.get("settled", True)),
        })
        if self._curriculum is not None:  # training progress, not episode state
            info["curriculum_step"] = int(self._curriculum_step)
        info.update(info_extra)
        info.update(self.family_info())
        if self._task_truncated() and not truncated:
            truncated = True
            info["truncation_reason"] = "end of the task"
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; create the env with "
                            "render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from .rendering import CannulaRenderer

            radii = [0.5 * t.outer_diameter for t in self.nominal_robot.tubes]
            reach = float(np.max(self.limits.trans_high + self.robot.lengths))
            self._renderer = CannulaRenderer(radii, reach, self.config.render_width,
                                             self.config.render_height)
        goal = self._goal if self._goal is not None else np.full(3, np.nan)
        self._renderer.update(self.dynamics.tube_polylines(), goal, self._tolerance,
                              self.dynamics.tip_position)
        return self._renderer.render(self.render_mode)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.dynamics.close()
        super().close()


class CannulaReachEnv(CannulaReachBase, utils.EzPickle):
    r"""Steer the tip of a concentric-tube robot to a goal (Box observation).

    ## Description
    A concentric-tube continuum robot: ``n`` nested precurved superelastic tubes (default the
    solver's ``"three_tube"`` preset), each rotated and translated at its base. The tip must be
    brought within ``goal_tolerance`` (default 1 mm) of a goal drawn from the reachable workspace
    (the solver's tip position of a random valid actuation). The mechanics are the
    torsionally compliant model of Rucker, Webster and Chirikjian (IJRR 2010), with its
    multiple equilibria: with ``dynamics="solver"`` the robot follows its equilibrium branch
    quasi-statically and snaps where the branch ends (a fold), releasing elastic energy; with
    ``dynamics="mujoco"`` a MuJoCo rod model (discrete elastic rods) moves.

    ## Action Space
    ``Box(-1, 1, (2n,), float32)``: increments, innermost tube first.

    | Index      | Action                                   | Scale (action 1)               |
    |------------|------------------------------------------|--------------------------------|
    | 0 .. n-1   | rotation increment of tube i [rad]       | ``max_rotation_step`` (0.1)    |
    | n .. 2n-1  | translation increment of tube i [m]      | ``max_translation_step`` (2e-3)|

    Actions outside [-1, 1] are clipped (``info["action_out_of_bounds"]``). The actuation limits
    (per-tube boxes and the nesting constraints: inner bases behind outer bases, inner tips
    beyond outer tips) stop a tube at the first limit it would cross; every such event is in
    ``info["limit_hits"]`` ((2n,) bool) and ``info["limit_messages"]``.

    ## Observation Space
    ``Box((3n + 9,), float32)``:

    | Index         | Observation                                  | Unit |
    |---------------|----------------------------------------------|------|
    | 0 .. n-1      | cos(alpha_i), rotation of tube i             | -    |
    | n .. 2n-1     | sin(alpha_i)                                 | -    |
    | 2n .. 3n-1    | beta_i, translation of tube i's base (<= 0)  | m    |
    | 3n .. 3n+2    | tip position (x, y, z), exit at the origin   | m    |
    | 3n+3 .. 3n+5  | goal position                                | m    |
    | 3n+6 .. 3n+8  | error vector goal - tip                      | m    |

    The exit point is the origin with the backbone tangent +z there. The tip and the actuation
    are the measured values (with ``observation_noise_*``; clipped to the bounds). Observations
    are fresh float32 arrays.

    ## Rewards
    With tip error ``d = |goal - measured tip|`` [m] and ``tol`` the current tolerance:

    ``reward = reward_dist + reward_success + reward_ctrl + reward_snap + reward_limit``

    * ``reward_dist = -reward_dist_weight * d`` (dense; weight 100 /m, i.e. -1 per cm), or
      ``-1[d > tol]`` (sparse);
    * ``reward_success = reward_success_bonus * 1[d <= tol]`` (default 0);
    * ``reward_ctrl = -reward_ctrl_weight * |action|^2`` (default 0);
    * ``reward_snap = -snap_penalty * snaps`` (snap events in this step; default 0);
    * ``reward_limit = -limit_penalty * 1[an actuation limit stopped a tube]`` (default 0).

    Each term is in ``info``.

    ## Starting State
    ``initial_state="random"`` (default): a uniformly random valid actuation (rotations in
    [-pi, pi] or the rotation limits), placed on its default stable equilibrium;
    ``"fixed"``: ``initial_rotations`` (zeros) and ``initial_translations`` (the preset's
    default set). ``reset(options={"goal": ..., "rotations": ..., "translations": ...})``
    overrides both. All randomness comes from ``self.np_random`` (seed with ``reset(seed=)``).

    ## Episode End
    * Truncation: the time limit (``max_episode_steps``, 100 by default in the registration),
      or a dynamics failure (no stable state to land on after a snap, solver divergence, MuJoCo
      instability) with ``info["truncation_reason"]``; the state is then left unchanged, never
      NaN.
    * Termination: only with ``terminate_on_success=True``, when ``d <= tol``.

    ## Information
    ``is_success``, ``tip_error`` (true error [m], without sensor noise), ``measured_error``,
    ``tolerance``, ``tip_position``, ``goal``, ``rotations``, ``translations``, the reward
    terms, ``actuation_limited``, ``limit_hits``, ``limit_messages``, ``action_out_of_bounds``,
    ``snapped``, ``snaps``, ``snap_energy`` [J], ``episode_snaps``, ``dynamics_ok``,
    ``dynamics_fallback`` (the full branch tracker ran), ``curriculum_step``; after ``reset``
    also ``goal_rotations``/``goal_translations`` (an actuation reaching the goal) and the
    ``domain_randomization`` factors. ``tip_force`` [N] and ``tip_moment`` [N m]: the tip-load
    disturbance of the episode (zeros without ``tip_load``).

    ## Arguments
    ``gym.make("cannula_env/CannulaReach-v0", render_mode=None, max_episode_steps=100, **kw)``
    with the keyword arguments of :class:`cannula_env.config.EnvConfig` (all JSON-serialisable):
    ``robot`` (preset, default ``"three_tube"``), ``robot_file`` (JSON robot), ``dynamics``
    (``"mujoco"`` or ``"solver"``), ``segments_per_tube``, ``goal_tolerance`` (1e-3 m),
    ``reward_type`` (``"dense"``/``"sparse"``), ``max_rotation_step``, ``max_translation_step``,
    ``rotation_limits``, ``translation_limits``, ``min_tube_extension`` (1 mm),
    ``initial_state``, ``initial_rotations``, ``initial_translations``, ``goal_sampling``
    (``"workspace"``/``"fixed"`` with ``goal``), ``tolerance_curriculum`` (e.g.
    ``{"start": 0.02, "end": 0.001, "steps": 200000, "schedule": "exponential"}``; the
    tolerance follows each env's own step count; ``set_curriculum_step`` sets it),
    ``terminate_on_success``, the reward weights, ``observation_noise_tip``/``_rotation``/
    ``_translation``, ``actuation_noise_rotation``/``_translation``, ``domain_randomization``
    (e.g. ``{"youngs_modulus": 0.1, "precurvature": 0.05}``: each tube scaled by
    U(1 - w, 1 + w) at each reset), ``tip_load`` (a tip-load disturbance in the base frame,
    fixed and/or drawn per episode: e.g. ``{"random_force": 0.05}``, a force uniform in the
    0.05 N ball; :class:`cannula_env.config.TipLoad`; goals stay those of the unloaded robot),
    ``solver_max_step``, ``solver_tolerance``,
    ``solver_stability``, ``mujoco_substeps`` (mj_steps per env step, default 6),
    ``mujoco_settle`` (quasi-static: step until static), ``mujoco_max_substeps``,
    ``mujoco_options`` (``models.ModelOptions``
    fields), ``render_width``, ``render_height``.

    ## Robot family
    ``robot="family"`` (options ``family``, :class:`cannula_env.family.FamilyConfig`) draws a
    new robot at every reset from the seeded random design family (2-4 nested stock Nitinol
    tubes; a finite set with ``family={"size": K}``, ``reset(options={"design": k})`` picks
    one); ``family={"split": "heldout"}`` draws from tube sets disjoint from the training ones
    (:func:`cannula_env.family.design_split`). Precurvatures are scaled so that every design is
    snap-free over its actuation range (``max_coupling``). The spaces are those of four tubes
    whatever the robot (tube slot i = tube i, innermost first): actions ``Box(-1, 1, (8,))``,
    of which the absent tubes' slots are ignored (no effect on the robot or the reward; 0 in
    ``info["applied_action"]``); in the observation the actuation block holds 4 slots each (0
    for absent tubes), followed by the normalised tube parameters (4 x 5:
    :data:`cannula_env.family.TUBE_FEATURES`) and the tube mask (4), before the tip, goal and
    error. Per-tube ``info`` entries are padded to 4 (8 for the action-shaped ones), and
    ``info`` holds ``design`` (the key), ``n_tubes``, ``tube_mask`` and ``robot_name``. Not with
    the native vector env (use ``vectorization_mode="sync"``).

    ## Version History
    * v0: initial version.
    """

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        utils.EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        CannulaReachBase.__init__(self, render_mode=render_mode, **kwargs)
        jlo, jhi = self._joint_bounds()
        p = np.full(3, self._pos_bound)
        e = np.full(3, 2 * self._pos_bound)
        self.observation_space = spaces.Box(
            np.concatenate([jlo, -p, -p, -e]).astype(np.float32),
            np.concatenate([jhi, p, p, e]).astype(np.float32), dtype=np.float32)

    def _get_obs(self) -> NDArray[np.float32]:
        tip, goal = self._meas_tip, self._goal
        return np.concatenate([self._joint_obs(), tip, goal, goal - tip]).astype(np.float32)


class CannulaReachGoalEnv(CannulaReachBase, utils.EzPickle):
    r"""Goal-conditioned version of :class:`CannulaReachEnv`, for hindsight experience replay.

    ## Description
    As ``CannulaReach-v0`` (dynamics, actions, limits, starting state, episode end, arguments);
    the observation follows Gymnasium-Robotics' ``GoalEnv``.

    ## Observation Space
    ``Dict`` of float32 Boxes:

    | Key             | Content                                                | Unit  |
    |-----------------|--------------------------------------------------------|-------|
    | observation     | cos(alpha_i) (n), sin(alpha_i) (n), beta_i (n), tip (3) | -, m |
    | achieved_goal   | measured tip position (3)                              | m     |
    | desired_goal    | goal position (3)                                      | m     |

    Nothing in ``observation`` depends on the desired goal, so HER may relabel it. With
    ``robot="family"`` the padded actuation block, the tube parameters and the tube mask are
    in ``observation`` (see ``CannulaReach-v0``); the goals stay tip positions.

    ## Rewards
    As ``CannulaReach-v0``, computed from ``achieved_goal`` and ``desired_goal`` by
    :meth:`compute_reward`, which is vectorised over leading batch axes and returns exactly the
    reward of :meth:`step` (the goal-independent terms ``reward_ctrl``, ``reward_snap`` and
    ``reward_limit`` are read from ``info``). The default for this env is the sparse reward
    (``reward_type="sparse"``: 0 on success, -1 otherwise) as in HER.

    ## Version History
    * v0: initial version.
    """

    observation_space_kind = "goal"
    point_goal = True

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        kwargs.setdefault("reward_type", "sparse")
        utils.EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        CannulaReachBase.__init__(self, render_mode=render_mode, **kwargs)
        jlo, jhi = self._joint_bounds()
        p = np.full(3, self._pos_bound)
        box = spaces.Box(-p.astype(np.float32), p.astype(np.float32), dtype=np.float32)
        self.observation_space = self._goal_space(
            spaces.Box(np.concatenate([jlo, -p]).astype(np.float32),
                       np.concatenate([jhi, p]).astype(np.float32), dtype=np.float32), box)

    def _goal_space(self, observation: spaces.Box, goal: spaces.Box) -> spaces.Dict:
        """The Dict observation space of a goal env: ``observation``, ``achieved_goal`` and
        ``desired_goal`` (both ``goal``), and with ``observe_goal_delta`` ``goal_delta``."""
        keys = {"observation": observation, "achieved_goal": goal, "desired_goal": goal}
        if self.config.observe_goal_delta:
            span = (goal.high - goal.low).astype(np.float32)
            keys[GOAL_DELTA] = spaces.Box(-span, span, dtype=np.float32)
        if self.config.observe_model_step:
            k = self.action_space.shape[0]
            bound = np.float32(1.0 / MODEL_MIN_SINGULAR)  # |entries| <= 1 / sigma_min
            keys[MODEL_INVERSE] = spaces.Box(-bound, bound, (3 * k,), dtype=np.float32)
            keys[MODEL_STEP] = spaces.Box(-1.0, 1.0, (k,), dtype=np.float32)
        if self.config.observe_stability:
            keys[MODEL_STABILITY] = spaces.Box(-STABILITY_BOUND, STABILITY_BOUND,
                                               (1 + self.action_space.shape[0],),
                                               dtype=np.float32)
        return spaces.Dict(keys)

    def _observation(self) -> dict[str, NDArray[np.float32]]:
        obs = self._get_obs()
        if self.config.observe_goal_delta:
            obs[GOAL_DELTA] = goal_delta(obs)
        if self.config.observe_model_step:
            obs[MODEL_INVERSE] = self._model_inverse()
            obs.update(self._model_observation())
            obs[MODEL_STEP] = model_step(obs)
        return obs

    def _get_obs(self) -> dict[str, NDArray[np.float32]]:
        return {
            "observation": np.concatenate([self._joint_obs(), self._meas_tip]).astype(np.float32),
            "achieved_goal": self._meas_tip.astype(np.float32),
            "desired_goal": self._goal.astype(np.float32),
        }

    def _reward_points(self) -> tuple[NDArray, NDArray]:
        obs = self._get_obs()  # the float32 goals HER will see
        return obs["achieved_goal"], obs["desired_goal"]

    def compute_reward(self, achieved_goal, desired_goal, info) -> NDArray[np.float64] | float:
        """Reward for (batches of) achieved and desired goals [m].

        Parameters
        ----------
        achieved_goal, desired_goal : (..., 3) array_like
        info : dict, sequence/array of dicts (one per batch element), or None
            Supplies the goal-independent terms (missing terms count 0).

        Returns
        -------
        float for a single goal pair, else an ndarray of the batch shape.
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        goal = sum(self._goal_reward_terms(ag, dg).values())
        shape = np.shape(goal)
        cfg = self.config
        if cfg.reward_ctrl_weight or cfg.snap_penalty or cfg.limit_penalty:
            reward = goal + _info_terms(info, shape)
        else:  # every goal-independent term is zero: no need to read the infos (HER batches)
            reward = goal + np.zeros(shape)
        if reward.ndim == 0:
            return float(reward)
        return reward


def _info_terms(info: Any, shape: tuple[int, ...],
                keys: Sequence[str] = _GOAL_INDEPENDENT_TERMS) -> NDArray[np.float64]:
    """Sum of the info entries ``keys`` (default the goal-independent reward terms; missing
    ones count 0) of info (dict, or array/sequence of dicts), broadcast to ``shape``."""
    if info is None:
        return np.zeros(shape)
    if isinstance(info, Mapping):
        return np.full(shape, float(sum(float(info.get(k, 0.0)) for k in keys)))
    if isinstance(info, np.ndarray | Sequence):
        flat = np.asarray(info, dtype=object).reshape(-1)
        vals = np.array([sum(float(i.get(k, 0.0)) for k in keys)
                         if isinstance(i, Mapping) else 0.0 for i in flat])
        return vals.reshape(shape) if vals.size == int(np.prod(shape)) else \
            np.broadcast_to(vals, shape).copy()
    raise TypeError(f"info must be a dict, a sequence of dicts or None, got {type(info)}")
