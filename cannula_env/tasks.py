"""``CannulaPathFollow-v0`` (track a moving reference point) and ``CannulaReachPose-v0`` (reach a
tip position and direction, goal-conditioned).

Both reuse the reach envs' machinery (:class:`cannula_env.reach.CannulaReachBase`: robot,
limits, dynamics, actions, noise, loads, rendering) and replace its task hooks: the goal drawn at
reset (``_reset_task``), its motion per step (``_advance_task``), the task's own time limit
(``_task_truncated``) and the goal-dependent reward terms (``_goal_reward_terms``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces, utils
from numpy.typing import NDArray

from .config import EnvConfig, PathConfig, PoseConfig, split_config
from .goals import PlacementError, reachable_tips, sample_goal, sample_pose, trace_points
from .paths import Helix, Line, Path, Spline
from .reach import CannulaReachBase, CannulaReachGoalEnv, distance

__all__ = ["CannulaPathFollowEnv", "CannulaReachPoseEnv", "angle_between"]

#: EnvConfig fields without a meaning for path following (an error if given).
_PATH_UNUSED = ("goal_sampling", "goal", "goal_max_steps", "terminate_on_success",
                "reward_type", "reward_dist_weight")


def angle_between(u: NDArray, v: NDArray) -> NDArray:
    """Angle [rad] between vectors over the last axis, atan2(|u x v|, u . v): accurate at small
    angles and independent of the vectors' lengths."""
    c = np.cross(u, v)
    return np.arctan2(np.sqrt(np.sum(c * c, axis=-1)), np.sum(u * v, axis=-1))


class CannulaPathFollowEnv(CannulaReachBase, utils.EzPickle):
    r"""Make the tip of a concentric-tube robot follow a reference point moving along a path.

    ## Description
    The robot, its actuation, limits and dynamics are those of ``CannulaReach-v0``
    (``dynamics="solver"``: quasi-static equilibria with branch following and snapping;
    ``dynamics="mujoco"``: the MuJoCo rod model). A reference point moves along a path at
    ``speed`` [m/s], ``speed * control_period`` per env step; the tip must stay on it. Paths:
    ``"line"``, ``"circle"`` (default: radius 10 mm, i.e. 20 mm diameter), ``"helix"`` and
    ``"spline"``, a cubic through the tips of a random walk of valid actuations (so its control
    points are reachable; drawn from ``np_random``). By default the path starts at the start
    tip; a line, circle or helix placed elsewhere may leave the reachable workspace in part.

    ## Action Space
    As ``CannulaReach-v0``: ``Box(-1, 1, (2n,), float32)``, rotation increments (x
    ``max_rotation_step``) then translation increments (x ``max_translation_step``), innermost
    tube first, stopped at the actuation limits (``info["limit_hits"]``).

    ## Observation Space
    ``Box((3n + 6 + 3 k,), float32)``, k = ``lookahead`` (3):

    | Index             | Observation                                         | Unit |
    |-------------------|-----------------------------------------------------|------|
    | 0 .. 3n-1         | cos(alpha_i), sin(alpha_i), beta_i                  | -, m |
    | 3n .. 3n+2        | tip position (exit at the origin, +z its tangent)   | m    |
    | 3n+3 .. 3n+5      | reference point - tip                               | m    |
    | 3n+6+3j .. +2     | reference point j + 1 steps ahead - tip, j < k      | m    |

    Measured values (``observation_noise_*``), clipped to the bounds; fresh float32 arrays.

    ## Rewards
    With ``e = |reference - measured tip|`` [m]:
    ``reward = reward_tracking + reward_success + reward_ctrl + reward_snap + reward_limit``,
    ``reward_tracking = -reward_tracking_weight * e`` (100 /m: -1 per cm),
    ``reward_success = reward_success_bonus * 1[e <= goal_tolerance]`` (a bonus for every step
    tracked within the tolerance, 1 mm or its curriculum; default 0), the other terms as in
    ``CannulaReach-v0`` (``reward_ctrl_weight``, ``snap_penalty``, ``limit_penalty``; default
    0). Each term is in ``info``, with ``tracking_error`` (e without sensor noise) [m].

    ## Starting State
    As ``CannulaReach-v0`` (``initial_state``; ``reset(options={"rotations": ...,
    "translations": ...})``); the reference starts at the path's start (arc length 0).

    ## Episode End
    * Truncation: after one traversal, ``ceil(length / (speed * control_period))`` steps
      (``info["truncation_reason"] = "end of the task"``; registered without a
      ``max_episode_steps``), or a dynamics failure (``info["truncation_reason"]``).
    * No termination.

    ## Information
    ``tracking_error`` [m] (= ``tip_error``), ``reference`` (= ``goal``), ``path_progress``
    (arc length of the reference [m]), ``path_length`` [m], ``is_success`` (``tracking_error
    <= goal_tolerance``), the reward terms and the step information of ``CannulaReach-v0``;
    at reset ``path_steps`` and, when a path was drawn again (``reachability_points``),
    ``placement_redraws``.

    ## Arguments
    ``gym.make("cannula_env/CannulaPathFollow-v0", **kw)``: the robot's keyword arguments of
    :class:`cannula_env.config.EnvConfig` (except the goal and reach-reward ones) and the task's
    of :class:`cannula_env.config.PathConfig`: ``path``, ``radius`` (0.01 m), ``length`` (0.02
    m), ``pitch`` (0.005 m per turn), ``turns`` (1), ``speed`` (0.005 m/s),
    ``control_period`` (0.1 s), ``placement`` (``"start"``/``"workspace"``/``"fixed"`` with
    ``center``), ``axis``, ``spline_points``, ``spline_rotation_step``,
    ``spline_translation_step``, ``lookahead`` (3), ``reward_tracking_weight`` (100 /m),
    ``reachability_points`` (0: unchecked; the training config checks 8) and
    ``reachability_tolerance`` (0.1 mm); of the reach rewards ``reward_success_bonus`` (0).

    ## Version History
    * v0: initial version.
    """

    _reset_options = ("rotations", "translations")

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        utils.EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        CannulaReachBase.__init__(self, render_mode=render_mode, **kwargs)
        t = self.task
        self.step_length = t.speed * t.control_period
        self._path: Path | None = None
        self._steps = 0
        self._max_steps = 0
        jlo, jhi = self._joint_bounds()
        p = np.full(3, self._pos_bound)
        # reference points lie within the path's extent of its centre, which lies in the
        # tip bounds (or at ``center``)
        extent = {"line": t.length, "circle": t.radius, "helix": t.radius + t.pitch * t.turns,
                  "spline": 2 * self._pos_bound}[t.path]
        c = self._pos_bound if t.center is None else float(np.linalg.norm(t.center))
        self._rel_bound = self._pos_bound + c + 2 * extent
        e = np.full(3 * (1 + t.lookahead), self._rel_bound)
        self.observation_space = spaces.Box(np.concatenate([jlo, -p, -e]).astype(np.float32),
                                            np.concatenate([jhi, p, e]).astype(np.float32),
                                            dtype=np.float32)

    def _make_config(self, kwargs: dict[str, Any]) -> EnvConfig:
        cfg, self.task = split_config(kwargs, PathConfig, "CannulaPathFollow-v0", _PATH_UNUSED)
        return cfg

    # ------------------------------------------------------------------ path
    @property
    def path(self) -> Path:
        """The episode's path (after reset)."""
        if self._path is None:
            raise RuntimeError("call reset() first")
        return self._path

    def _make_path(self) -> Path:
        t, rng = self.task, self.np_random
        axis = (np.array([1.0, 0.0, 0.0]) if t.path == "line" else np.array([0.0, 0.0, 1.0])) \
            if t.axis is None else np.asarray(t.axis, float) / np.linalg.norm(t.axis)
        a0, b0 = self._a, self._b
        if t.placement == "start":
            anchor = self.dynamics.tip_position
        elif t.placement == "workspace":
            anchor, a0, b0 = sample_goal(self.robot, self.limits, rng,
                                         max_step=self.config.solver_max_step,
                                         tol=self.config.solver_tolerance)
        else:
            anchor = np.asarray(t.center, float)
        if t.path == "line":
            start = anchor if t.placement == "start" else anchor - 0.5 * t.length * axis
            return Line(start, axis, t.length)
        if t.path in ("circle", "helix"):
            pitch = t.pitch if t.path == "helix" else 0.0
            helix = Helix(np.zeros(3), axis, t.radius, t.turns, pitch)
            # "start": the start tip is the path's first point; otherwise the anchor its centre
            center = anchor - helix.radius * helix.e1 if t.placement == "start" else anchor
            return Helix(center, axis, t.radius, t.turns, pitch)
        return Spline(self._spline_points(anchor, a0, b0))

    def _spline_points(self, first: NDArray, a: NDArray, b: NDArray) -> NDArray:
        """Control points: ``first`` then the tips of a random walk of valid actuations from
        (a, b); a step whose equilibrium is not stable (or that the limits stop) is redrawn."""
        t, rng, n = self.task, self.np_random, self.n
        pts = [np.asarray(first, float)]
        for _ in range(t.spline_points - 1):
            for _attempt in range(50):
                da = rng.uniform(-t.spline_rotation_step, t.spline_rotation_step, n)
                db = rng.uniform(-t.spline_translation_step, t.spline_translation_step, n)
                a1, b1, _ = self.limits.apply(a, b, da, db)
                tips, ok = reachable_tips(self.robot, a1, b1,
                                          max_step=self.config.solver_max_step,
                                          tol=self.config.solver_tolerance)
                if ok[0] and np.linalg.norm(tips[0] - pts[-1]) > 1e-4:
                    a, b = a1, b1
                    pts.append(tips[0])
                    break
            else:
                raise RuntimeError("no stable spline control point in 50 random steps")
        return np.array(pts)

    def _can_redraw(self, options: Mapping[str, Any]) -> bool:
        """A path out of reach is drawn again with a new family design, a new random start
        (not given in ``options``), or a new path where the path itself is random (placement
        ``"workspace"``, splines)."""
        t = self.task
        new_start = (self.config.initial_state == "random"
                     and "rotations" not in options and "translations" not in options)
        return (super()._can_redraw(options) or new_start or t.placement == "workspace"
                or t.path == "spline")

    def _check_reach(self, path: Path) -> None:
        """Raise :class:`PlacementError` if ``reachability_points`` points of ``path`` cannot
        be reached in turn from the start actuation (the reset then draws a new start)."""
        k = self.task.reachability_points
        if not k:
            return
        # its start (where the reference begins; the start tip itself with placement "start")
        # and k points up to its end
        pts = path.position(np.linspace(0.0, path.length, k + 1))
        res = trace_points(self.robot, self.limits, self._a, self._b, pts, self._scale,
                           tol=self.task.reachability_tolerance, loads=self._loads,
                           max_step=self.config.solver_max_step,
                           solver_tol=self.config.solver_tolerance)
        if not res.success:
            raise PlacementError(f"the path leaves the robot's reach from its start: "
                                 f"{res.message}")

    def reference(self, step: int | NDArray) -> NDArray[np.float64]:
        """Reference point(s) [m] ``step`` env steps into the episode (arc length ``step *
        speed * control_period``, held at the path's end)."""
        return self.path.position(np.asarray(step, float) * self.step_length)

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: Mapping[str, Any]) -> dict[str, Any]:
        self._path = self._make_path()
        self._check_reach(self._path)
        self._steps = 0
        # one traversal; the 1e-9 keeps an exact multiple of the step from adding a step
        self._max_steps = max(1, math.ceil(self._path.length / self.step_length - 1e-9))
        self._goal = self.reference(0)
        return {"path_length": self._path.length, "path_steps": self._max_steps}

    def _advance_task(self) -> None:
        self._steps += 1
        self._goal = self.reference(self._steps)

    def _task_truncated(self) -> bool:
        return self._steps >= self._max_steps

    def _goal_reward_terms(self, achieved: NDArray, desired: NDArray) -> dict[str, NDArray]:
        e = distance(achieved, desired)
        _, success = self._goal_terms(e)
        return {"reward_tracking": -self.task.reward_tracking_weight * e,
                "reward_success": success}

    def _info(self, tip_meas: NDArray) -> dict[str, Any]:
        info = super()._info(tip_meas)
        info["tracking_error"] = info["tip_error"]
        info["reference"] = info["goal"]
        info["path_progress"] = min(self._steps * self.step_length, self.path.length)
        return info

    def _get_obs(self) -> NDArray[np.float32]:
        tip = self._meas_tip
        ahead = self.reference(self._steps + np.arange(1, self.task.lookahead + 1))
        rel = np.concatenate([self._goal - tip, (ahead - tip).reshape(-1)])
        rel = np.clip(rel, -self._rel_bound, self._rel_bound)
        return np.concatenate([self._joint_obs(), tip, rel]).astype(np.float32)


class CannulaReachPoseEnv(CannulaReachGoalEnv):
    r"""Bring the tip of a concentric-tube robot to a position with a direction (goal-conditioned).

    ## Description
    As ``CannulaReachGoal-v0`` (robot, actions, limits, dynamics, starting state, episode end),
    with a pose goal: a tip position and a tip direction (the unit backbone tangent at the tip),
    both of the solver's equilibrium at a random valid actuation, so every goal is reachable.
    Success: the tip within ``goal_tolerance`` (1 mm, or its curriculum) of the goal position
    and its tangent within ``angle_tolerance`` (5 degrees) of the goal direction.

    ## Observation Space
    ``Dict`` of float32 Boxes (Gymnasium-Robotics' ``GoalEnv``):

    | Key           | Content                                                        | Unit  |
    |---------------|----------------------------------------------------------------|-------|
    | observation   | cos(alpha_i), sin(alpha_i), beta_i, tip (3), tip direction (3)  | -, m  |
    | achieved_goal | measured tip position (3), tip direction (3)                   | m, -  |
    | desired_goal  | goal position (3), goal direction (3)                          | m, -  |

    The tip direction is the solver's tip tangent (solver dynamics) or the rod's (MuJoCo
    dynamics, :func:`cannula_env.dynamics.end_tangent` of its backbone); it carries no sensor
    noise. Nothing in ``observation`` depends on the desired goal (HER may relabel it).

    ## Rewards
    With ``d = |goal position - tip|`` [m] and ``theta`` the angle between the directions
    [rad]: ``reward = reward_dist + reward_angle + reward_success + reward_ctrl + reward_snap +
    reward_limit``. Sparse (default, as HER): ``reward_dist = -1[not success]``,
    ``reward_angle = 0``; dense: ``reward_dist = -reward_dist_weight * d`` (100 /m),
    ``reward_angle = -reward_angle_weight * theta`` (1 /rad);
    ``reward_success = reward_success_bonus * 1[success]``; the rest as ``CannulaReach-v0``.
    :meth:`compute_reward` is vectorised over leading batch axes and equals :meth:`step`'s
    reward (the goal-independent terms come from ``info``).

    ## Information
    As ``CannulaReachGoal-v0`` plus ``angle_error`` [rad], ``tip_direction``,
    ``goal_direction``; ``is_success`` needs both tolerances.

    ## Arguments
    The keyword arguments of ``CannulaReachGoal-v0`` (``goal_sampling="workspace"`` only) and of
    :class:`cannula_env.config.PoseConfig`: ``angle_tolerance`` (5 degrees in rad),
    ``reward_angle_weight`` (1 /rad). ``reset(options={"goal": (3,), "goal_direction": (3,),
    ...})`` sets the goal pose.

    ## Version History
    * v0: initial version.
    """

    _reset_options = ("goal", "goal_direction", "rotations", "translations")
    point_goal = False  # the goal holds a direction too

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        kwargs.setdefault("reward_type", "sparse")
        utils.EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        CannulaReachBase.__init__(self, render_mode=render_mode, **kwargs)
        if self.config.goal_sampling != "workspace":
            raise ValueError("goal_sampling must be 'workspace' for CannulaReachPose-v0 (fixed "
                             "goals: reset(options={'goal': ..., 'goal_direction': ...}))")
        jlo, jhi = self._joint_bounds()
        lo = np.concatenate([np.full(3, -self._pos_bound), -np.ones(3)]).astype(np.float32)
        hi = -lo
        self.observation_space = self._goal_space(
            spaces.Box(np.concatenate([jlo, lo]).astype(np.float32),
                       np.concatenate([jhi, hi]).astype(np.float32), dtype=np.float32),
            spaces.Box(lo, hi, dtype=np.float32))
        self._goal_dir = np.array([0.0, 0.0, 1.0])
        self._meas_dir = np.array([0.0, 0.0, 1.0])

    def _make_config(self, kwargs: dict[str, Any]) -> EnvConfig:
        cfg, self.task = split_config(kwargs, PoseConfig, "CannulaReachPose-v0")
        return cfg

    @property
    def angle_tolerance(self) -> float:
        """Success angle [rad]."""
        return float(self.task.angle_tolerance)

    # ------------------------------------------------------------------ hooks
    def _reset_task(self, options: Mapping[str, Any]) -> dict[str, Any]:
        if ("goal" in options) != ("goal_direction" in options):
            raise ValueError("reset options goal and goal_direction go together")
        if "goal" in options:
            goal = np.asarray(options["goal"], float).reshape(-1)
            direction = np.asarray(options["goal_direction"], float).reshape(-1)
            if goal.shape != (3,) or not np.all(np.isfinite(goal)):
                raise ValueError(f"reset option goal must be 3 finite numbers [m], got "
                                 f"{options['goal']!r}")
            norm = float(np.linalg.norm(direction)) if direction.shape == (3,) else 0.0
            if not np.isfinite(norm) or norm < 1e-9:
                raise ValueError(f"reset option goal_direction must be a non-zero 3-vector, "
                                 f"got {options['goal_direction']!r}")
            self._goal, self._goal_dir = goal, direction / norm
            return {}
        cfg = self.config
        goal, direction, ga, gb = sample_pose(self.robot, self.limits, self.np_random,
                                              max_step=cfg.solver_max_step,
                                              tol=cfg.solver_tolerance,
                                              within=self.goal_reach())
        self._goal, self._goal_dir = np.asarray(goal, float), np.asarray(direction, float)
        return {"goal_rotations": ga, "goal_translations": gb}

    def _measure(self) -> None:
        super()._measure()
        self._meas_dir = self.dynamics.tip_direction  # not noisy: the true direction

    def _goal_reward_terms(self, achieved: NDArray, desired: NDArray) -> dict[str, NDArray]:
        cfg = self.config
        d = distance(achieved[..., :3], desired[..., :3])
        theta = angle_between(achieved[..., 3:], desired[..., 3:])
        success = (d <= self._tolerance) & (theta <= self.task.angle_tolerance)
        if cfg.reward_type == "dense":
            dist = -cfg.reward_dist_weight * d
            ang = -self.task.reward_angle_weight * theta
        else:
            dist = -(~success).astype(np.float64)
            ang = np.zeros(np.shape(theta))
        return {"reward_dist": dist, "reward_angle": ang,
                "reward_success": cfg.reward_success_bonus * success.astype(np.float64)}

    def _info(self, tip_meas: NDArray) -> dict[str, Any]:
        info = super()._info(tip_meas)
        obs = self._get_obs()
        ag, dg = (obs["achieved_goal"].astype(np.float64), obs["desired_goal"].astype(np.float64))
        theta = float(angle_between(ag[3:], dg[3:]))
        info["angle_error"] = float(angle_between(self._meas_dir, self._goal_dir))
        info["is_success"] = bool(distance(ag[:3], dg[:3]) <= self._tolerance
                                  and theta <= self.task.angle_tolerance)
        info["tip_direction"] = self._meas_dir.copy()
        info["goal_direction"] = self._goal_dir.copy()
        return info

    def _get_obs(self) -> dict[str, NDArray[np.float32]]:
        achieved = np.concatenate([self._meas_tip, self._meas_dir])
        return {
            "observation": np.concatenate([self._joint_obs(), achieved]).astype(np.float32),
            "achieved_goal": achieved.astype(np.float32),
            "desired_goal": np.concatenate([self._goal, self._goal_dir]).astype(np.float32),
        }
