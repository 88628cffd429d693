"""``CannulaReachConstrained-v0``: reach a goal without touching obstacles, or inside a channel.

Built on :class:`cannula_env.reach.CannulaReachGoalEnv` (robot, actions, limits, dynamics,
noise, loads) with its task hooks: the goal and the obstacles drawn at reset (``_reset_task``),
the collision check after each step (``_advance_task``) and the goal-dependent reward terms;
the geometry is :mod:`cannula_env.obstacles`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from gymnasium import spaces, utils
from numpy.typing import NDArray

from solver import SolveResult, solve
from solver.designs import STOCK_TUBES

from .config import ConstrainedConfig, EnvConfig, split_config
from .goals import PlacementError, sample_goal
from .obstacles import Obstacles, clearances, resample_polyline
from .reach import (
    _GOAL_INDEPENDENT_TERMS,
    MODEL_CLEARANCE,
    CannulaReachBase,
    CannulaReachGoalEnv,
    Margin,
    _info_terms,
    distance,
)
from .safety import CLEARANCE

__all__ = ["CannulaReachConstrainedEnv"]

#: The goal-independent reward terms of this env (read from ``info`` by compute_reward).
_TERMS = _GOAL_INDEPENDENT_TERMS + ("reward_collision",)

#: Bound of a clearance gradient entry in the observation [m per action unit] (a full action
#: moves no body point by more than a few centimetres).
GRADIENT_BOUND = 0.05


def _unit_perpendicular(axis: NDArray, rng: np.random.Generator) -> NDArray[np.float64]:
    """A random unit vector perpendicular to the unit vector ``axis``."""
    while True:
        v = rng.normal(size=3)
        v -= (v @ axis) * axis
        n = float(np.linalg.norm(v))
        if n > 1e-6:
            return v / n


def backbones(result) -> list[NDArray[np.float64]]:
    """Per tube, the backbone points [m] of a :class:`solver.SolveResult` up to its tip."""
    return [result.positions[: int(k) + 1] for k in result.tip_index]


class CannulaReachConstrainedEnv(CannulaReachGoalEnv):
    r"""Bring the tip of a concentric-tube robot to a goal without any part of it colliding.

    ## Description
    As ``CannulaReachGoal-v0`` (robot, actions, limits, dynamics, starting state), with
    obstacles the whole robot must avoid, or a channel it must stay inside. The robot's body is
    its tubes: each tube's backbone polyline from the dynamics (the solver's equilibrium or the
    MuJoCo rod, :meth:`cannula_env.dynamics.Dynamics.tube_polylines`) swept by the tube's outer
    radius. Its clearance is the distance from that body to the obstacles' surfaces (exact for
    the polylines, :func:`cannula_env.obstacles.clearances`), checked at the end of every step
    (a snap between two steps is not swept). A collision is a clearance below 0.

    * ``obstacles="spheres"`` or ``"capsules"``: ``count`` obstacles beside the straight path
      from the start tip to the goal (at ``path_fraction`` along it, ``path_clearance`` from it
      sideways). The goal is the solver's tip at a random valid actuation; every obstacle keeps
      ``margin`` (1 mm) from the start backbone and from the goal's backbone, so the goal is
      reachable without a collision and the episode starts without one.
    * ``obstacles="channel"``: the points within ``channel_radius`` (5 mm) of a centreline
      through ``channel_points`` points along the goal's backbone (exit to goal tip). The goal
      actuation is the start's plus random offsets (``channel_rotation_offset``,
      ``channel_translation_offset``), redrawn until the start backbone lies inside with
      ``margin``.

    Success: the tip within ``goal_tolerance`` (1 mm, or its curriculum) of the goal and no
    collision in any step of the episode so far.

    ## Action Space
    As ``CannulaReach-v0``: ``Box(-1, 1, (2n,), float32)``, rotation increments (x
    ``max_rotation_step``) then translation increments (x ``max_translation_step``).

    ## Observation Space
    ``Dict`` of float32 Boxes (Gymnasium-Robotics' ``GoalEnv``), k = ``count[1]`` rows (the
    channel: ``channel_points - 1``):

    | Key / index       | Content                                                  | Unit |
    |-------------------|----------------------------------------------------------|------|
    | observation       | cos(alpha_i), sin(alpha_i), beta_i (3n)                  | -, m |
    |                   | measured tip (3)                                         | m    |
    |                   | min clearance (1), as ``info["min_clearance"]``          | m    |
    |                   | k rows of 8: capsule start (3), end (3), radius, mask    | m, - |
    | achieved_goal     | measured tip position (3)                                | m    |
    | desired_goal      | goal position (3)                                        | m    |

    With ``observe_model_step`` the keys of ``CannulaReachGoal-v0`` are added (``model_inverse``,
    ``model_step``); with ``observe_clearance`` also ``model_clearance``, k rows of 1 + 2 slots:
    the model's clearance from the obstacle [m] and its gradient per action unit [m]
    (:meth:`model_clearance`), and ``model_step`` is then projected onto those linearised
    constraints (:func:`cannula_env.safety.safe_step`), a step toward the goal that keeps
    clear of the obstacles to first order.

    A sphere's start and end are its centre; the channel's rows are its centreline's segments
    with its radius. Rows past the episode's obstacles are zeros (mask 0). The obstacles are
    placed around the goal (the channel ends at it), so they carry information about it; HER's
    relabelled goals keep the episode's obstacles, and the reward of a relabelled goal is
    still the env's (the collision terms do not depend on the goal).

    ## Rewards
    With ``d = |goal - measured tip|`` [m] and ``clean`` = no collision so far in the episode:
    ``reward = reward_dist + reward_success + reward_ctrl + reward_snap + reward_limit +
    reward_collision``. Sparse (default): ``reward_dist = -1[not (d <= tol and clean)]``;
    dense: ``-reward_dist_weight * d``; ``reward_success = reward_success_bonus * 1[d <= tol
    and clean]``; ``reward_collision = -collision_penalty * 1[collision in this step]`` (1); the
    rest as ``CannulaReach-v0``. :meth:`compute_reward` is vectorised over leading batch axes
    and equals :meth:`step`'s reward; ``clean`` and the goal-independent terms come from
    ``info`` (``episode_collisions``; without info: clean, no terms).

    ## Starting State
    As ``CannulaReach-v0``. ``reset(options=...)``: ``rotations``, ``translations`` (the start
    actuation), ``obstacles`` (an :class:`cannula_env.obstacles.Obstacles` or its
    :meth:`~cannula_env.obstacles.Obstacles.as_dict`: the goal is then drawn clear of them)
    and ``goal`` (3,) [m] (needs ``obstacles``; a given channel needs its ``goal``). Given
    obstacles must clear the start backbone.

    ## Episode End
    * Truncation: the time limit (``max_episode_steps``, 100), or a dynamics failure.
    * Termination: with ``collision="terminate"``, at the first collision; with
      ``terminate_on_success=True``, at success.

    ## Information
    As ``CannulaReachGoal-v0`` plus ``collision`` (this step), ``min_clearance`` [m],
    ``clearances`` (per obstacle, (k,); the channel (1,)) [m], ``episode_collisions`` (steps in
    collision so far), ``cost`` (1.0 for a step in collision, else 0.0: Safety-Gymnasium's
    convention; snaps stay in ``snaps``), ``reward_collision``; after ``reset`` also
    ``obstacles`` (the :class:`~cannula_env.obstacles.Obstacles`).

    ## Arguments
    ``gym.make("cannula_env/CannulaReachConstrained-v0", **kw)``: the keyword arguments of
    ``CannulaReachGoal-v0`` (``goal_sampling="workspace"`` only) and of
    :class:`cannula_env.config.ConstrainedConfig`: ``obstacles``, ``count``, ``radius``,
    ``capsule_length``, ``path_clearance``, ``path_fraction``, ``margin``, ``channel_radius``,
    ``channel_points``, ``channel_rotation_offset``, ``channel_translation_offset``,
    ``collision``, ``collision_penalty``, ``placement_tries``, ``observe_clearance``.

    ## Version History
    * v0: initial version.
    """

    _reset_options = ("goal", "obstacles", "rotations", "translations")

    @property
    def tube_radii(self) -> NDArray[np.float64]:
        """(n,) outer radii of the current robot's tubes [m] (the family draws new tubes)."""
        return np.array([0.5 * tube.outer_diameter for tube in self.robot.tubes])

    def __init__(self, render_mode: str | None = None, **kwargs: Any):
        kwargs.setdefault("reward_type", "sparse")
        utils.EzPickle.__init__(self, render_mode=render_mode, **kwargs)
        CannulaReachBase.__init__(self, render_mode=render_mode, **kwargs)
        t = self.task
        if self.config.goal_sampling != "workspace":
            raise ValueError("goal_sampling must be 'workspace' for CannulaReachConstrained-v0 "
                             "(fixed scenes: reset(options={'goal': ..., 'obstacles': ...}))")
        # with robot="family" every episode has other tubes: bound by the stock sizes
        rmax_tube = (0.5 * max(od for od, _ in STOCK_TUBES) if self.family is not None
                     else float(self.tube_radii.max()))
        if t.obstacles == "channel" and t.channel_radius <= rmax_tube + t.margin:
            raise ValueError(f"channel_radius must exceed the outermost tube's radius plus "
                             f"margin ({rmax_tube + t.margin:.6g} m), got "
                             f"{t.channel_radius!r}")
        self._rows = t.rows
        jlo, jhi = self._joint_bounds()
        p = np.full(3, self._pos_bound)
        # obstacles lie beside the path between two tips (or along a backbone): within the
        # tip bounds plus their size and offsets
        ob = self._pos_bound + 2 * (t.radius[1] + max(abs(x) for x in t.path_clearance)
                                    + t.capsule_length[1]) + rmax_tube
        self._ob_bound = ob
        # the largest radius the options allow (given obstacles may exceed it: clipped)
        rmax = self._radius_bound = 0.05
        row_lo = np.concatenate([np.full(6, -ob), [0.0, 0.0]])
        row_hi = np.concatenate([np.full(6, ob), [rmax, 1.0]])
        lo = np.concatenate([jlo, -p, [-ob], np.tile(row_lo, self._rows)])
        hi = np.concatenate([jhi, p, [ob], np.tile(row_hi, self._rows)])
        box = spaces.Box(-p.astype(np.float32), p.astype(np.float32), dtype=np.float32)
        space = self._goal_space(
            spaces.Box(lo.astype(np.float32), hi.astype(np.float32), dtype=np.float32), box)
        if t.observe_clearance:
            m = self.action_space.shape[0]
            c_lo = np.tile(np.concatenate([[-ob], np.full(m, -GRADIENT_BOUND)]), self._rows)
            c_hi = np.tile(np.concatenate([[ob], np.full(m, GRADIENT_BOUND)]), self._rows)
            space = spaces.Dict({**space.spaces, MODEL_CLEARANCE: spaces.Box(
                c_lo.astype(np.float32), c_hi.astype(np.float32), dtype=np.float32)})
        self.observation_space = space
        self._obstacles: Obstacles | None = None
        self._clearances = np.zeros(1)
        self._collided = False
        self._episode_collisions = 0

    def _make_config(self, kwargs: dict[str, Any]) -> EnvConfig:
        cfg, self.task = split_config(kwargs, ConstrainedConfig, "CannulaReachConstrained-v0")
        self.task.check_with(cfg)  # before the dynamics are built
        return cfg

    @property
    def obstacles(self) -> Obstacles:
        """The episode's obstacles (after reset)."""
        if self._obstacles is None:
            raise RuntimeError("call reset() first")
        return self._obstacles

    # ------------------------------------------------------------------ clearance
    def body_clearances(self, polylines: list[NDArray] | None = None) -> NDArray[np.float64]:
        """Clearances [m] of the robot (its current backbone, or ``polylines``) from the
        episode's obstacles (see :func:`cannula_env.obstacles.clearances`)."""
        if polylines is None:
            polylines = self.dynamics.tube_polylines()
        return clearances(self.obstacles, polylines, self.tube_radii)

    def model_clearance(self, oracle: bool = False) -> NDArray[np.float64]:
        """(rows, 1 + 2 slots) per observation row: the model's clearance c [m] from that
        obstacle (the channel: from its wall) and its gradient per action unit [m] in the
        action layout (:meth:`model_gradient`, clipped to :data:`GRADIENT_BOUND`): the
        linearised constraints of :func:`cannula_env.safety.safe_step`. The gradients are
        computed only while an obstacle is within :data:`cannula_env.safety.CLEARANCE`'s
        influence. Rows past the episode's obstacles, and every row when the model has no
        equilibrium, read c = the observation bound, g = 0 (no constraint).
        """
        m = self.action_space.shape[0]
        out = np.zeros((self._rows, 1 + m))
        out[:, 0] = self._ob_bound
        eq = self.model_equilibrium(oracle)
        if eq is None:
            return out
        margins = self._clearance_margins(eq.robot)
        c0 = margins(eq.result)
        k = c0.size
        out[:k, 0] = np.clip(c0, -self._ob_bound, self._ob_bound)
        if not np.any(c0 < CLEARANCE.influence):  # nothing near: no constraint, no solves
            return out
        got = self.model_gradient(oracle, margins)
        if got is not None:
            out[:k, 1:] = np.clip(np.stack([self._pad_pairs(g) for g in got[1]]),
                                  -GRADIENT_BOUND, GRADIENT_BOUND)
        return out

    def _clearance_margins(self, robot) -> Callable[[SolveResult], NDArray[np.float64]]:
        """The clearances [m] of a model equilibrium of ``robot`` from the episode's obstacles,
        (k,) per obstacle (the channel: (1,))."""
        radii = np.array([0.5 * tube.outer_diameter for tube in robot.tubes])
        return lambda result: clearances(self.obstacles, backbones(result), radii)

    def _safety_margins(self, clearance: bool, stability: bool, oracle: bool
                        ) -> list[Margin]:
        out = super()._safety_margins(clearance, stability, oracle)
        eq = self.model_equilibrium(oracle)
        if clearance and eq is not None:
            values = self._clearance_margins(eq.robot)
            bound, rows = self._ob_bound, self._rows

            def padded(result: SolveResult) -> NDArray[np.float64]:
                c = np.full(rows, bound)
                got = values(result)
                c[:got.size] = got
                return c

            out.append(Margin(rows=self.model_clearance(oracle), damper=CLEARANCE,
                              values=padded))
        return out

    def _model_observation(self) -> dict[str, NDArray[np.float32]]:
        keys = super()._model_observation()
        if self.task.observe_clearance:
            keys[MODEL_CLEARANCE] = self.model_clearance().ravel().astype(np.float32)
        return keys

    def _check(self) -> None:
        self._clearances = self.body_clearances()
        self._collided = bool(self._clearances.min() < 0.0)

    # ------------------------------------------------------------------ scenes
    def _goal_backbone(self, a: NDArray, b: NDArray) -> list[NDArray] | None:
        """The solver's backbones at a goal actuation (None without a stable equilibrium)."""
        cfg = self.config
        r = solve(self.robot, a, b, max_step=cfg.solver_max_step, tol=cfg.solver_tolerance)
        if not (r.success and r.stable and np.all(np.isfinite(r.positions))):
            return None
        return backbones(r)

    def _clear(self, obstacles: Obstacles, *backbone_sets: list[NDArray]) -> bool:
        m = self.task.margin
        return all(clearances(obstacles, pl, self.tube_radii).min() >= m for pl in backbone_sets)

    def _capsules(self, start_tip: NDArray, goal: NDArray, start: list[NDArray],
                  goal_bb: list[NDArray]) -> Obstacles | None:
        """Obstacles beside the straight tip path, each clear of both backbones (None if one
        cannot be placed in 20 draws)."""
        t, rng = self.task, self.np_random
        path = goal - start_tip
        length = float(np.linalg.norm(path))
        axis = path / length if length > 1e-9 else _unit_perpendicular(np.eye(3)[2], rng)
        count = int(rng.integers(t.count[0], t.count[1] + 1))
        starts, ends, radii = [], [], []
        for _ in range(count):
            for _attempt in range(20):
                x = start_tip + rng.uniform(*t.path_fraction) * path
                u = _unit_perpendicular(axis, rng)
                radius = rng.uniform(*t.radius)
                # the straight tip path passes path_clearance from the surface, counted with
                # the innermost tube's radius
                center = x + (radius + self.tube_radii[0] + rng.uniform(*t.path_clearance)) * u
                if t.obstacles == "capsules":
                    # the core's direction is perpendicular to u, so no point of it comes
                    # closer to the path's line than the centre
                    w = _unit_perpendicular(u, rng)
                    half = 0.5 * rng.uniform(*t.capsule_length) * w
                    p0, p1 = center - half, center + half
                else:
                    p0 = p1 = center
                one = Obstacles(t.obstacles, p0[None], p1[None], np.array([radius]))
                if self._clear(one, start, goal_bb):
                    starts.append(p0)
                    ends.append(p1)
                    radii.append(radius)
                    break
            else:
                return None
        return Obstacles(t.obstacles, np.array(starts), np.array(ends), np.array(radii))

    def _channel(self, start: list[NDArray]
                 ) -> tuple[Obstacles, NDArray, NDArray, NDArray] | None:
        """A channel around the backbone of an actuation near the start's that holds the
        start (None if this draw does not)."""
        t, rng, n = self.task, self.np_random, self.n
        da = rng.uniform(-t.channel_rotation_offset, t.channel_rotation_offset, n)
        db = rng.uniform(-t.channel_translation_offset, t.channel_translation_offset, n)
        a, b, _ = self.limits.apply(self._a, self._b, da, db)
        goal_bb = self._goal_backbone(a, b)
        if goal_bb is None:
            return None
        channel = Obstacles.channel(resample_polyline(goal_bb[0], t.channel_points),
                                    t.channel_radius)
        if not self._clear(channel, start, goal_bb):
            return None
        return channel, goal_bb[0][-1].copy(), a, b

    def _reset_task(self, options: Mapping[str, Any]) -> dict[str, Any]:
        t, cfg = self.task, self.config
        start = self.dynamics.tube_polylines()
        info: dict[str, Any] = {}
        given = None
        if "obstacles" in options:
            try:
                given = Obstacles.from_value(options["obstacles"])
            except (TypeError, ValueError) as exc:
                raise ValueError(f"reset option obstacles: {exc}") from None
            if len(given) > self._rows or (given.kind == "channel") != (t.obstacles == "channel"):
                raise ValueError(f"reset option obstacles: {len(given)} {given.kind} do not fit "
                                 f"this env's {self._rows} rows of {t.obstacles}")
            c = float(clearances(given, start, self.tube_radii).min())
            if c < 0.0:
                raise ValueError(f"reset option obstacles collide with the start backbone "
                                 f"(clearance {c:.6g} m); give a start (rotations, "
                                 f"translations) clear of them")
        if given is not None and given.kind == "channel" and "goal" not in options:
            raise ValueError("reset option obstacles: a given channel needs its goal too "
                             "(reset(options={'goal': ..., 'obstacles': ...}))")
        if "goal" in options:
            if given is None:
                raise ValueError("reset option goal needs obstacles (the scene of that goal)")
            goal = np.asarray(options["goal"], float).reshape(-1)
            if goal.shape != (3,) or not np.all(np.isfinite(goal)):
                raise ValueError(f"reset option goal must be 3 finite numbers [m], got "
                                 f"{options['goal']!r}")
            self._goal, self._obstacles = goal, given
        else:
            for _ in range(t.placement_tries):
                if t.obstacles == "channel" and given is None:
                    drawn = self._channel(start)
                    if drawn is None:
                        continue
                    obstacles, goal, ga, gb = drawn
                else:
                    goal, ga, gb = sample_goal(self.robot, self.limits, self.np_random,
                                               max_step=cfg.solver_max_step,
                                               tol=cfg.solver_tolerance,
                                               within=self.goal_reach())
                    goal_bb = self._goal_backbone(ga, gb)
                    if goal_bb is None:
                        continue
                    if given is not None:
                        if not self._clear(given, goal_bb):
                            continue
                        obstacles = given
                    else:
                        placed = self._capsules(self.dynamics.tip_position, goal, start, goal_bb)
                        if placed is None:
                            continue
                        obstacles = placed
                break
            else:
                raise PlacementError(f"no goal and obstacles placed in {t.placement_tries} draws "
                                   f"(obstacles={t.obstacles!r}); loosen margin, radius or "
                                   f"count, or widen the channel")
            self._goal, self._obstacles = np.asarray(goal, float), obstacles
            info["goal_rotations"], info["goal_translations"] = ga, gb
        self._episode_collisions = 0
        self._check()
        info["obstacles"] = self._obstacles
        return info

    def _advance_task(self) -> None:
        self._check()
        self._episode_collisions += int(self._collided)

    # ------------------------------------------------------------------ reward
    def _goal_terms_clean(self, d: NDArray, clean: NDArray) -> dict[str, NDArray]:
        cfg = self.config
        success = (d <= self._tolerance) & clean
        dist = (-cfg.reward_dist_weight * d if cfg.reward_type == "dense"
                else -(~success).astype(np.float64))
        return {"reward_dist": dist,
                "reward_success": cfg.reward_success_bonus * success.astype(np.float64)}

    def _goal_reward_terms(self, achieved: NDArray, desired: NDArray) -> dict[str, NDArray]:
        d = distance(achieved, desired)
        return self._goal_terms_clean(d, np.full(np.shape(d), self._episode_collisions == 0))

    def _get_rew(self, action: NDArray, snaps: int, limited: bool
                 ) -> tuple[float, dict[str, float]]:
        _, terms = super()._get_rew(action, snaps, limited)
        terms["reward_collision"] = -self.task.collision_penalty * float(self._collided)
        ag, dg = self._reward_points()
        reward = self.compute_reward(ag, dg, {**terms,
                                              "episode_collisions": self._episode_collisions})
        return float(reward), terms

    def compute_reward(self, achieved_goal, desired_goal, info) -> NDArray[np.float64] | float:
        """Reward for (batches of) achieved and desired goals [m].

        Parameters
        ----------
        achieved_goal, desired_goal : (..., 3) array_like
        info : dict, sequence/array of dicts (one per batch element), or None
            Supplies ``episode_collisions`` (missing: 0, clean) and the goal-independent terms
            ``reward_ctrl``, ``reward_snap``, ``reward_limit``, ``reward_collision`` (missing:
            0).

        Returns
        -------
        float for a single goal pair, else an ndarray of the batch shape.
        """
        ag = np.asarray(achieved_goal, dtype=np.float64)
        dg = np.asarray(desired_goal, dtype=np.float64)
        d = distance(ag, dg)
        shape = np.shape(d)
        clean = _info_terms(info, shape, ("episode_collisions",)) == 0
        reward = sum(self._goal_terms_clean(d, clean).values()) + _info_terms(info, shape,
                                                                              _TERMS)
        if reward.ndim == 0:
            return float(reward)
        return reward

    # ------------------------------------------------------------------ observation, info
    def _info(self, tip_meas: NDArray) -> dict[str, Any]:
        info = super()._info(tip_meas)
        ag, dg = self._reward_points()
        d = float(distance(np.asarray(ag, np.float64), np.asarray(dg, np.float64)))
        info["is_success"] = bool(d <= self._tolerance and self._episode_collisions == 0)
        info["collision"] = self._collided
        info["min_clearance"] = float(self._clearances.min())
        info["clearances"] = self._clearances.copy()
        info["episode_collisions"] = int(self._episode_collisions)
        return info

    def _reward_points(self) -> tuple[NDArray, NDArray]:
        # the float32 goals of the observation, without building its obstacle rows
        return self._meas_tip.astype(np.float32), self._goal.astype(np.float32)

    def _get_obs(self) -> dict[str, NDArray[np.float32]]:
        c = np.clip(self._clearances.min(), -self._ob_bound, self._ob_bound)
        rows = self.obstacles.features(self._rows)
        rows[:, :6] = np.clip(rows[:, :6], -self._ob_bound, self._ob_bound)
        rows[:, 6] = np.minimum(rows[:, 6], self._radius_bound)
        ag, dg = self._reward_points()
        return {
            "observation": np.concatenate([self._joint_obs(), self._meas_tip, [c],
                                           rows.reshape(-1)]).astype(np.float32),
            "achieved_goal": ag,
            "desired_goal": dg,
        }

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        info["cost"] = float(self._collided)
        if self._collided and self.task.collision == "terminate":
            terminated = True
        return obs, reward, terminated, truncated, info
