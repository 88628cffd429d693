"""stable-baselines3 adapter of the native vector envs (:mod:`cannula_env.vector`).

:class:`SB3VecEnv` is an SB3 ``VecEnv`` over one :class:`CannulaReachVectorEnv` (created in
``SameStep`` autoreset mode, SB3's convention: a finished env is reset within the step and its
last observation is ``info["terminal_observation"]``). It works with SB3's ``VecNormalize``,
``VecMonitor`` and ``HerReplayBuffer`` (``env_method("compute_reward", ...)`` is the env's
vectorised reward). stable-baselines3 is imported only here.

    venv = VecMonitor(SB3VecEnv.make("cannula_env/CannulaReachGoal-v0", 64, dynamics="solver"))
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .reach import GOAL_DELTA, MODEL_STEP, goal_delta, model_step
from .vector import CannulaReachVectorEnv

__all__ = ["SB3VecEnv", "INFO_KEYS", "ConsistentHerReplayBuffer", "StoredInfo"]

#: Per-env info entries passed to SB3 (the goal-independent reward terms are what
#: ``compute_reward`` reads back when HER relabels).
INFO_KEYS = ("is_success", "tip_error", "reward_ctrl", "reward_snap", "reward_limit", "snaps",
             "dynamics_ok")


class SB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over a native vector env.

    Parameters
    ----------
    venv : CannulaReachVectorEnv
        In ``AutoresetMode.SAME_STEP``.
    """

    def __init__(self, venv: CannulaReachVectorEnv):
        if venv.metadata["autoreset_mode"] != AutoresetMode.SAME_STEP:
            raise ValueError("SB3VecEnv needs a vector env with autoreset_mode='SameStep'")
        self.venv = venv
        super().__init__(venv.num_envs, venv.single_observation_space, venv.single_action_space)
        self._actions: np.ndarray | None = None

    @classmethod
    def make(cls, env_id: str, num_envs: int, **kwargs: Any) -> SB3VecEnv:
        """``gym.make_vec(env_id, num_envs, vectorization_mode="vector_entry_point",
        autoreset_mode="SameStep", **kwargs)`` wrapped."""
        venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point",
                            autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
        return cls(venv.unwrapped)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ stepping
    def reset(self):
        seeds = self._seeds
        seed: list[int | None] | None = None if all(s is None for s in seeds) else list(seeds)
        opts = self._options[0] if self._options and self._options[0] else None
        obs, _ = self.venv.reset(seed=seed, options=opts)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        dones = terminated | truncated
        N = self.num_envs
        # the step's own entries: for the envs that ended (and were reset) its final info
        src = info["final_info"] if np.any(dones) else info
        cols = {k: np.where(dones, src[k], info[k]) if np.any(dones) else info[k]
                for k in INFO_KEYS}
        infos: list[dict[str, Any]] = [{k: v[i].item() for k, v in cols.items()}
                                       for i in range(N)]
        if np.any(dones):
            final = info["final_obs"]
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = final[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.venv.close()

    # ------------------------------------------------------------------ env access
    def _targets(self, indices) -> Sequence[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "tolerance":
            return [float(self.venv.tolerances[i]) for i in self._targets(indices)]
        return [getattr(self.venv.env(i), attr_name) for i in self._targets(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._targets(indices):
            setattr(self.venv.env(i), attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs
                   ) -> list[Any]:
        rows = self._targets(indices)
        if method_name == "compute_reward":  # the same for every env (shared config)
            r = self.venv.compute_reward(*method_args, **method_kwargs)
            return [r for _ in rows]
        if method_name == "set_curriculum_step" and len(rows) == self.num_envs:
            self.venv.set_curriculum_step(*method_args, **method_kwargs)
            return [None] * len(rows)
        return [getattr(self.venv.env(i), method_name)(*method_args, **method_kwargs)
                for i in rows]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._targets(indices)]

    def get_images(self):
        frames = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs


class StoredInfo(dict):
    """A transition's info as the replay buffer keeps it: read-only, so a deep copy of it is
    the same object. Writing raises ``TypeError``."""

    __slots__ = ()

    def __deepcopy__(self, memo: dict) -> StoredInfo:
        return self

    def __reduce__(self):
        # pickled with the replay buffer (checkpoints): rebuilt from its items in one call,
        # not item by item through the blocked __setitem__
        return (StoredInfo, (dict(self),))

    def _read_only(self, *args: Any, **kwargs: Any):
        raise TypeError("a stored transition's info is read-only")

    __setitem__ = __delitem__ = _read_only
    clear = pop = popitem = setdefault = update = __ior__ = _read_only


class ConsistentHerReplayBuffer(HerReplayBuffer):
    """SB3's ``HerReplayBuffer`` whose every sampled reward comes from the env's
    ``compute_reward`` now, real transitions included, with the stored infos.

    SB3's buffer keeps the reward of a real transition as collected, while it recomputes the
    relabelled ones: under a tolerance curriculum the real ones then carry the success term of
    the looser tolerance of their collection time and the relabelled ones that of today, so the
    same (achieved, desired) pair gets two rewards. And SB3 passes ``compute_reward`` empty infos
    unless ``copy_info_dict`` is set, which drops the goal-independent terms (control cost, snap
    and limit penalties) from every relabelled reward. Here ``copy_info_dict`` defaults to True
    and real samples are recomputed too. A ``goal_delta`` key (``observe_goal_delta``) and a
    ``model_step`` key (``observe_model_step``, from the stored ``model_inverse``) are
    recomputed from the sampled (relabelled) desired and achieved goals of the observation and
    the next observation.

    The infos are stored read-only (:class:`StoredInfo`): ``compute_reward`` only reads them,
    so SB3's deep copy of every relabelled sample's infos (a fifth of a 64-env SAC run's wall
    time, ``benchmarks/learner.md``) returns them as they are.
    """

    def __init__(self, *args: Any, copy_info_dict: bool = True, **kwargs: Any):
        super().__init__(*args, copy_info_dict=copy_info_dict, **kwargs)

    def add(self, obs, next_obs, action, reward, done, infos: list[dict[str, Any]]) -> None:
        super().add(obs, next_obs, action, reward, done, [StoredInfo(i) for i in infos])

    def _normalize_obs(self, obs, env=None):
        # SB3 relabels desired_goal in place of the stored one and normalises right after,
        # here: a goal error in the observation (observe_goal_delta) follows the new goal
        if isinstance(obs, dict) and GOAL_DELTA in obs:
            obs = {**obs, GOAL_DELTA: goal_delta(obs)}
        if isinstance(obs, dict) and MODEL_STEP in obs:  # observe_model_step: the same
            obs = {**obs, MODEL_STEP: model_step(obs)}
        return super()._normalize_obs(obs, env)

    def _get_real_samples(self, batch_indices: np.ndarray, env_indices: np.ndarray, env=None
                          ) -> DictReplayBufferSamples:
        data = super()._get_real_samples(batch_indices, env_indices, env)
        if self.env is None or batch_indices.size == 0:
            return data
        infos = (self.infos[batch_indices, env_indices] if self.copy_info_dict
                 else [{} for _ in range(len(batch_indices))])
        rewards = self.env.env_method(
            "compute_reward",
            self.next_observations["achieved_goal"][batch_indices, env_indices],
            self.observations["desired_goal"][batch_indices, env_indices],
            infos, indices=[0])[0]
        rewards = np.asarray(rewards, dtype=np.float32).reshape(-1, 1)
        return data._replace(rewards=self.to_torch(self._normalize_reward(rewards, env)))
