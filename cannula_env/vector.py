"""Native vector environments: N reaching envs advanced together.

``gym.make_vec("cannula_env/CannulaReachGoal-v0", num_envs=N, **kw)`` (and ``CannulaReach-v0``)
returns a :class:`CannulaReachVectorEnv` with the same keyword arguments as the single env
(:class:`cannula_env.EnvConfig`) plus ``max_episode_steps`` and ``autoreset_mode``.

* Solver dynamics: all N robots advance in one compiled call (:class:`solver.BatchTracker`:
  numba ``prange`` over the envs, each with its own warm start and followed branch; rejected
  fast paths go through the full tracker, snapping, per env).
* MuJoCo dynamics: each env keeps its own rod; the mj_steps of all rods run in a thread pool
  (MuJoCo releases the GIL in mj_step), snap detection follows per env.

The rest of a step (actions, actuation limits, rewards, observations, time limits) is vectorised
over the envs with the single env's arithmetic, and resets run the single env's own code, so N
envs seeded ``seed, seed + 1, ...`` give the observations and rewards of N single envs seeded
the same way (``tests/test_env_vector.py`` checks it against Gymnasium's ``SyncVectorEnv``).

Autoreset: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default: an env that ended is reset by the
next ``step``, whose action it ignores) or ``SAME_STEP`` (reset at once; the rows of the envs
that ended hold their reset's entries, the last observation and step info are in
``info["final_obs"]`` and ``info["final_info"]``, as Gymnasium's vector envs do; what
stable-baselines3 expects: :mod:`cannula_env.sb3`).

Infos are dicts of arrays (one row per env, with the ``_key`` masks of Gymnasium's vector envs):
``is_success``, ``tip_error``, ``measured_error``, ``tolerance``, ``tip_position``, ``goal``,
``rotations``, ``translations``, the reward terms, ``actuation_limited``, ``limit_hits``,
``action_out_of_bounds``, ``applied_action``, ``snapped``, ``snaps``, ``snap_energy``,
``episode_snaps``, ``dynamics_ok``, ``dynamics_fallback``, ``dynamics_settled``,
``curriculum_step`` (with a curriculum).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array
from numpy.typing import NDArray

from solver import BatchTracker, Robot

from .dynamics import Dynamics, DynamicsError, MujocoDynamics, polylines
from .family import FAMILY
from .reach import (
    _GOAL_INDEPENDENT_TERMS,
    GOAL_DELTA,
    CannulaReachBase,
    CannulaReachEnv,
    CannulaReachGoalEnv,
    distance,
    goal_delta,
)

__all__ = ["CannulaReachVectorEnv", "CannulaReachGoalVectorEnv", "CannulaReachBoxVectorEnv"]


class _Row(Dynamics):
    """One env's view of a :class:`solver.BatchTracker` (its resets; steps go batched)."""

    name = "solver"

    def __init__(self, batch: BatchTracker, row: int):
        self.batch, self.row = batch, row

    def reset(self, robot: Robot, rotations, translations, loads=None) -> None:
        out = self.batch.start(self.row, robot, rotations, translations, loads=loads)
        if not out.success:
            raise DynamicsError(out.message)

    def step(self, rotations, translations):  # pragma: no cover - the vector env steps rows
        raise RuntimeError("rows of a batch are stepped by the vector env")

    @property
    def tip_position(self) -> NDArray[np.float64]:
        return self.batch.tips[self.row].copy()

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        return self.batch.distal_angles(self.row)

    def tube_polylines(self) -> list[NDArray[np.float64]]:
        return polylines(self.batch.tracker(self.row))


class _Stepped:
    """What the batched dynamics return for one step of all envs."""

    def __init__(self, N: int):
        self.ok = np.ones(N, dtype=bool)
        self.snaps = np.zeros(N, dtype=np.int64)
        self.energy = np.zeros(N)
        self.fallback = np.zeros(N, dtype=bool)
        self.settled = np.ones(N, dtype=bool)
        self.messages = [""] * N


class CannulaReachVectorEnv(VectorEnv):
    """N reaching envs in one (see the module docstring).

    Parameters
    ----------
    num_envs : int
    goal_conditioned : bool
        ``CannulaReachGoal-v0`` (Dict observation, for HER) or ``CannulaReach-v0`` (Box).
    max_episode_steps : int
        Time limit (truncation), as the registration's.
    autoreset_mode : AutoresetMode or str
        ``"NextStep"`` (default) or ``"SameStep"``.
    threads : int, optional
        MuJoCo dynamics: worker threads (default: the usable CPUs).
    render_mode : None or "rgb_array"
        ``render()`` returns one frame per env.
    **kwargs
        :class:`cannula_env.EnvConfig` fields, shared by all envs.
    """

    def __init__(self, num_envs: int = 1, *, goal_conditioned: bool = True,
                 max_episode_steps: int | None = 100,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                 threads: int | None = None, render_mode: str | None = None, **kwargs: Any):
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NextStep or SameStep")
        if max_episode_steps is not None and (not isinstance(max_episode_steps, int)
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps must be None or an int >= 1, got "
                             f"{max_episode_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.num_envs = N = int(num_envs)
        self.metadata = {"autoreset_mode": mode, "render_modes": ["rgb_array"],
                         "render_fps": CannulaReachBase.metadata["render_fps"]}
        self.render_mode = render_mode
        self.max_episode_steps = max_episode_steps
        if kwargs.get("robot") == FAMILY:
            raise ValueError(
                f"robot={FAMILY!r} is not supported by the native vector env (its rows share "
                "one tube count and one set of actuation limits; family robots have 2-4 tubes, "
                "a new robot per episode): use gym.make_vec(id, num_envs, "
                "vectorization_mode='sync') or 'async', or scripts/train.py --vec-env dummy / "
                "subproc")
        if kwargs.get("observe_model_step"):
            raise ValueError(
                "observe_model_step is not supported by the native vector env (it solves for "
                "each env's Jacobian in Python, one env at a time): use gym.make_vec(id, "
                "num_envs, vectorization_mode='sync') or scripts/train.py --vec-env dummy")
        if kwargs.get("safety_filter"):
            raise ValueError(
                "safety_filter is not supported by the native vector env (it checks each env's "
                "step on the model in Python, one env at a time): use gym.make_vec(id, "
                "num_envs, vectorization_mode='sync') or scripts/train.py --vec-env dummy")
        cls = CannulaReachGoalEnv if goal_conditioned else CannulaReachEnv
        self.goal_conditioned = bool(goal_conditioned)
        self.envs: list[CannulaReachBase] = [cls(render_mode=render_mode, **kwargs)
                                             for _ in range(N)]
        e0 = self.envs[0]
        self.config, self.n = e0.config, e0.n
        self._dyn = self.config.dynamics
        if self._dyn == "solver":
            self.batch = BatchTracker(N, e0.dynamics.options)
            for i, env in enumerate(self.envs):
                env.dynamics = _Row(self.batch, i)
        else:
            self._pool = ThreadPoolExecutor(max_workers=threads or max(
                1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                else (os.cpu_count() or 1)))
        self.single_observation_space = e0.observation_space
        self.single_action_space = e0.action_space
        self.observation_space = batch_space(self.single_observation_space, N)
        self.action_space = batch_space(self.single_action_space, N)
        n = self.n
        self._scale, self._act_noise = e0._scale, e0._act_noise
        self._limits = e0.limits
        self.a = np.zeros((N, n))
        self.b = np.zeros((N, n))
        self.goal = np.zeros((N, 3))
        self.meas_tip = np.zeros((N, 3))
        self.meas_a = np.zeros((N, n))
        self.meas_b = np.zeros((N, n))
        self.meas_branch = np.zeros((N, n - 1))  # relative distal twists (observe_branch)
        self.tolerances = np.full(N, e0.tolerance)
        self.curriculum_steps = np.zeros(N, dtype=np.int64)
        self.episode_snaps = np.zeros(N, dtype=np.int64)
        self.tip_forces = np.zeros((N, 3))  # each env's tip-load disturbance [N], [N m]
        self.tip_moments = np.zeros((N, 3))
        self.elapsed = np.zeros(N, dtype=np.int64)
        self._autoreset = np.zeros(N, dtype=bool)
        self._started = False

    # ------------------------------------------------------------------ per-env state
    def _pull(self, i: int) -> None:
        """Copy env i's state after its own reset into the arrays."""
        e = self.envs[i]
        self.a[i], self.b[i], self.goal[i] = e._a, e._b, e._goal
        self.meas_tip[i], self.meas_a[i], self.meas_b[i] = e._meas_tip, e._meas_a, e._meas_b
        if self.config.observe_branch:
            self.meas_branch[i] = e._meas_branch
        self.tolerances[i] = e.tolerance
        self.curriculum_steps[i] = e._curriculum_step
        self.episode_snaps[i] = 0
        self.elapsed[i] = 0
        self.tip_forces[i], self.tip_moments[i] = e.tip_wrench()

    def _push(self, i: int) -> CannulaReachBase:
        """Env i brought up to date from the arrays (for rendering and per-env queries)."""
        e = self.envs[i]
        e._a, e._b, e._goal = self.a[i].copy(), self.b[i].copy(), self.goal[i].copy()
        e._meas_tip, e._meas_a, e._meas_b = (self.meas_tip[i].copy(), self.meas_a[i].copy(),
                                             self.meas_b[i].copy())
        if self.config.observe_branch:
            e._meas_branch = self.meas_branch[i].copy()
        e._tolerance = float(self.tolerances[i])
        e._curriculum_step = int(self.curriculum_steps[i])
        e._episode_snaps = int(self.episode_snaps[i])
        return e

    def _reset_env(self, i: int, seed: int | None, options: dict | None):
        if self._started:  # the env's curriculum progress lives in the arrays
            self._push(i)
        obs, info = self.envs[i].reset(seed=seed, options=options)
        self._pull(i)
        return obs, info

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        """Reset every env (``seed``: int for envs seeded seed, seed + 1, ..., or one per env)."""
        N = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * N
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(N)]
        else:
            seeds = list(seed)
            if len(seeds) != N:
                raise ValueError(f"seed must be an int or {N} seeds, got {len(seeds)}")
        obs_list, infos = [], {}
        for i in range(N):
            obs, info = self._reset_env(i, seeds[i], options)
            obs_list.append(obs)
            infos = self._add_info(infos, info, i)
        self._autoreset[:] = False
        self._started = True
        return self._stack(obs_list), infos

    def _stack(self, obs_list):
        return concatenate(self.single_observation_space, obs_list,
                           create_empty_array(self.single_observation_space, len(obs_list)))

    def step(self, actions):
        if not self._started:
            raise gym.error.ResetNeeded("call reset() before step()")
        N, n = self.num_envs, self.n
        act = np.asarray(actions, dtype=np.float64).reshape(N, -1)
        if act.shape != (N, 2 * n):
            raise ValueError(f"actions must have shape ({N}, {2 * n}), got {np.shape(actions)}")
        if not np.all(np.isfinite(act)):
            raise ValueError(f"actions must be finite; row(s) "
                             f"{np.flatnonzero(~np.all(np.isfinite(act), axis=1)).tolist()}")
        stepping = ~self._autoreset
        cmd = np.clip(act, -1.0, 1.0)
        outside = np.any(cmd != act, axis=1)
        delta = cmd * self._scale
        if np.any(self._act_noise > 0):
            for i in np.flatnonzero(stepping):
                delta[i] = delta[i] + self.envs[i].np_random.normal(0.0, 1.0, 2 * n) \
                    * self._act_noise
        a_new, b_new, hits = self._apply_limits(delta, stepping)
        limited = hits.any(axis=1)
        res = self._dynamics_step(a_new, b_new, stepping)
        ok = res.ok & stepping
        applied = np.concatenate([a_new - self.a, b_new - self.b], axis=1) / self._scale
        applied[~ok] = 0.0
        self.a[ok], self.b[ok] = a_new[ok], b_new[ok]
        fail = stepping & ~res.ok
        cur = self.envs[0]._curriculum
        self.curriculum_steps[stepping] += 1
        if cur is not None:
            for i in np.flatnonzero(stepping):
                self.tolerances[i] = cur.tolerance(int(self.curriculum_steps[i]))
        self.episode_snaps[stepping] += res.snaps[stepping]
        self._measure(stepping)
        reward, terms = self._rewards(cmd, res.snaps, limited)
        true_tip = self._true_tips()
        d = distance(self.meas_tip, self.goal)
        success = d <= self.tolerances
        terminated = success & self.config.terminate_on_success & stepping
        self.elapsed[stepping] += 1
        truncated = fail.copy()
        if self.max_episode_steps is not None:
            truncated |= stepping & (self.elapsed >= self.max_episode_steps)
        obs = self._observations()
        info: dict[str, Any] = {
            "is_success": success, "tip_error": distance(true_tip, self.goal),
            "measured_error": d, "tolerance": self.tolerances.copy(),
            "tip_position": true_tip, "goal": self.goal.copy(),
            "rotations": self.a.copy(), "translations": self.b.copy(),
            **terms,
            "action_out_of_bounds": outside, "applied_action": applied,
            "actuation_limited": limited, "limit_hits": hits,
            "snapped": res.snaps > 0, "snaps": res.snaps, "cost": res.snaps.astype(float),
            "snap_energy": res.energy,
            "episode_snaps": self.episode_snaps.copy(), "dynamics_ok": res.ok,
            "dynamics_fallback": res.fallback, "dynamics_settled": res.settled,
        }
        info["tip_force"], info["tip_moment"] = self.tip_forces.copy(), self.tip_moments.copy()
        if cur is not None:
            info["curriculum_step"] = self.curriculum_steps.copy()
        if np.any(fail):
            info["truncation_reason"] = np.array(
                [f"dynamics failure: {m}" if f else "" for m, f in zip(res.messages, fail,
                                                                       strict=True)],
                dtype=object)
        infos = dict(info)
        for k in info:
            infos["_" + k] = np.ones(N, dtype=bool)
        done = terminated | truncated
        reward[~stepping] = 0.0
        mode = self.metadata["autoreset_mode"]
        if mode == AutoresetMode.NEXT_STEP:
            for i in np.flatnonzero(~stepping):
                self._reset_into(i, obs, infos)
            self._autoreset = done
        elif np.any(done):  # SAME_STEP: reset now, the final observation and info in the info
            final = np.empty(N, dtype=object)
            final_info = {k: v.copy() for k, v in info.items()}
            for k in info:
                final_info["_" + k] = done.copy()
            for i in np.flatnonzero(done):
                final[i] = self._row_obs(obs, i)
                self._reset_into(i, obs, infos)
            infos["final_obs"] = final
            infos["_final_obs"] = done.copy()
            infos["final_info"] = final_info
            infos["_final_info"] = done.copy()
        return obs, reward, terminated, truncated, infos

    def _reset_into(self, i: int, obs, infos: dict) -> None:
        """Autoreset env i and write its first observation into row i of ``obs``."""
        o, info = self._reset_env(i, None, None)
        if isinstance(obs, dict):
            for k in obs:
                obs[k][i] = o[k]
        else:
            obs[i] = o
        for key, value in info.items():  # the reset's own entries for this row
            if key in infos and isinstance(infos[key], np.ndarray) and infos[key].dtype != object:
                infos[key][i] = value

    @staticmethod
    def _row_obs(obs, i: int):
        if isinstance(obs, dict):
            return {k: v[i].copy() for k, v in obs.items()}
        return obs[i].copy()

    # ------------------------------------------------------------------ vectorised pieces
    def _apply_limits(self, delta: NDArray, stepping: NDArray):
        """The single env's ``limits.apply`` for all rows (:meth:`ActuationLimits.apply_many`:
        the same arithmetic, vectorised over the rows)."""
        n = self.n
        a_new, b_new, hits = self._limits.apply_many(self.a, self.b, delta[:, :n], delta[:, n:])
        # rows not stepped keep their actuation
        a_new[~stepping], b_new[~stepping] = self.a[~stepping], self.b[~stepping]
        hits[~stepping] = False
        return a_new, b_new, hits

    def _dynamics_step(self, a_new: NDArray, b_new: NDArray, stepping: NDArray) -> _Stepped:
        out = _Stepped(self.num_envs)
        if self._dyn == "solver":
            r = self.batch.step(a_new, b_new, stepping)
            out.ok, out.snaps, out.energy = r.success, r.snaps, r.energy_released
            out.fallback = r.fallback & stepping
            out.messages = [f"solver: {m}" if not s else "" for m, s in zip(r.message, r.success,
                                                                            strict=True)]
            return out
        rows = np.flatnonzero(stepping)
        dyns: list[MujocoDynamics] = [self.envs[i].dynamics for i in rows]  # type: ignore[misc]
        moved = list(self._pool.map(lambda k: dyns[k].move(a_new[rows[k]], b_new[rows[k]]),
                                    range(len(rows))))
        # the snap shadows step here, one at a time: their slow path (a full solve at a fold)
        # launches numba's parallel kernels, which not every threading layer may run from
        # several threads at once
        for k, i in enumerate(rows):
            failed, mv = moved[k]
            dyn = dyns[k]
            if failed is not None:
                out.ok[i], out.messages[i] = False, failed.message
                continue
            rep = dyn.snap_detector.update(dyn.robot, mv[3], dyn.rod.rotations,
                                           dyn.rod.translations)
            r = dyn.finish(mv, rep)
            out.snaps[i], out.energy[i] = r.snaps, r.energy_released
            out.settled[i] = r.details["settled"]
        return out

    def _true_tips(self) -> NDArray[np.float64]:
        if self._dyn == "solver":
            return self.batch.tips.copy()
        return np.array([e.dynamics.tip_position for e in self.envs])

    def _measure(self, rows: NDArray) -> None:
        """The single env's ``_measure`` for the stepped rows (the same draws, env by env)."""
        cfg, n = self.config, self.n
        tip = self._true_tips()
        a, b = self.a.copy(), self.b.copy()
        if (cfg.observation_noise_tip > 0 or cfg.observation_noise_rotation > 0
                or cfg.observation_noise_translation > 0):
            for i in np.flatnonzero(rows):
                rng = self.envs[i].np_random
                if cfg.observation_noise_tip > 0:
                    tip[i] = tip[i] + rng.normal(0.0, cfg.observation_noise_tip, 3)
                if cfg.observation_noise_rotation > 0:
                    a[i] = a[i] + rng.normal(0.0, cfg.observation_noise_rotation, n)
                if cfg.observation_noise_translation > 0:
                    b[i] = b[i] + rng.normal(0.0, cfg.observation_noise_translation, n)
        e0 = self.envs[0]
        self.meas_tip[rows] = np.clip(tip[rows], -e0._pos_bound, e0._pos_bound)
        self.meas_a[rows] = a[rows]
        if cfg.observe_branch:
            phi = (self.batch.phi if self._dyn == "solver"
                   else np.array([e.dynamics.distal_angles for e in self.envs]))
            self.meas_branch[rows] = (phi[:, 1:] - phi[:, :1])[rows]
        self.meas_b[rows] = np.clip(b[rows], e0._trans_lo, e0._trans_hi)

    def _rewards(self, cmd: NDArray, snaps: NDArray, limited: NDArray
                 ) -> tuple[NDArray, dict[str, NDArray]]:
        cfg = self.config
        if self.goal_conditioned:  # the float32 goals HER sees
            ach = self.meas_tip.astype(np.float32).astype(np.float64)
            des = self.goal.astype(np.float32).astype(np.float64)
        else:
            ach, des = self.meas_tip, self.goal
        d = distance(ach, des)
        success = d <= self.tolerances
        if cfg.reward_type == "dense":
            dist = -cfg.reward_dist_weight * d
        else:
            dist = -(~success).astype(np.float64)
        succ = cfg.reward_success_bonus * success.astype(np.float64)
        terms = {
            "reward_dist": dist, "reward_success": succ,
            "reward_ctrl": -cfg.reward_ctrl_weight * np.sum(cmd * cmd, axis=-1),
            "reward_snap": -cfg.snap_penalty * snaps.astype(np.float64),
            "reward_limit": -cfg.limit_penalty * limited.astype(np.float64),
        }
        extra = np.zeros(self.num_envs)
        for k in _GOAL_INDEPENDENT_TERMS:  # the single env's order of additions
            extra = extra + terms[k]
        return dist + succ + extra, terms

    def _observations(self):
        ca, sa = np.cos(self.meas_a), np.sin(self.meas_a)
        parts = [ca, sa, self.meas_b]
        if self.config.observe_branch:
            parts += [np.cos(self.meas_branch), np.sin(self.meas_branch)]
        joint = np.concatenate(parts, axis=1)
        tip, goal = self.meas_tip, self.goal
        if self.goal_conditioned:
            obs = {"observation": np.concatenate([joint, tip], axis=1).astype(np.float32),
                   "achieved_goal": tip.astype(np.float32),
                   "desired_goal": goal.astype(np.float32)}
            if self.config.observe_goal_delta:
                obs[GOAL_DELTA] = goal_delta(obs)
            return obs
        return np.concatenate([joint, tip, goal, goal - tip], axis=1).astype(np.float32)

    # ------------------------------------------------------------------ extras
    def compute_reward(self, achieved_goal, desired_goal, info):
        """As :meth:`CannulaReachGoalEnv.compute_reward` (the tolerance of env 0)."""
        return self._push(0).compute_reward(achieved_goal, desired_goal, info)

    def set_curriculum_step(self, step: int) -> None:
        """Set every env's curriculum step count."""
        for i, e in enumerate(self.envs):
            e.set_curriculum_step(step)
            self.curriculum_steps[i] = e._curriculum_step
            self.tolerances[i] = e.tolerance

    @property
    def tolerance(self) -> float:
        """Env 0's current tolerance [m]."""
        return float(self.tolerances[0])

    def env(self, i: int) -> CannulaReachBase:
        """Env i as a single env, brought up to date (for queries and rendering)."""
        return self._push(i)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode")
            return None
        return tuple(self._push(i).render() for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        for e in self.envs:
            e.close()
        if self._dyn != "solver":
            self._pool.shutdown(wait=True)


def CannulaReachGoalVectorEnv(num_envs: int = 1, **kwargs: Any) -> CannulaReachVectorEnv:
    """Vector entry point of ``cannula_env/CannulaReachGoal-v0`` (sparse reward by default)."""
    return CannulaReachVectorEnv(num_envs, goal_conditioned=True, **kwargs)


def CannulaReachBoxVectorEnv(num_envs: int = 1, **kwargs: Any) -> CannulaReachVectorEnv:
    """Vector entry point of ``cannula_env/CannulaReach-v0``."""
    return CannulaReachVectorEnv(num_envs, goal_conditioned=False, **kwargs)

