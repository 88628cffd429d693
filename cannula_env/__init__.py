"""Gymnasium environments for concentric-tube continuum robots.

Importing the package registers (``gym.make("cannula_env/<id>")``):

* ``cannula_env/CannulaReach-v0``: Box observation (:class:`CannulaReachEnv`).
* ``cannula_env/CannulaReachGoal-v0``: Dict observation for HER (:class:`CannulaReachGoalEnv`).
* ``cannula_env/CannulaPathFollow-v0``: track a reference moving along a path
  (:class:`CannulaPathFollowEnv`; options :class:`PathConfig`).
* ``cannula_env/CannulaReachPose-v0``: reach a tip position and direction, Dict observation for
  HER (:class:`CannulaReachPoseEnv`; options :class:`PoseConfig`).

For the two reach ids ``gym.make_vec(id, num_envs=N, **kwargs)`` returns the native vector env
(:class:`cannula_env.vector.CannulaReachVectorEnv`: all N envs advance together, the solver
dynamics in one compiled call); :class:`cannula_env.sb3.SB3VecEnv` adapts it to
stable-baselines3; for the task ids it returns Gymnasium's ``SyncVectorEnv``.

All take the keyword arguments of :class:`EnvConfig`; ``dynamics="solver"`` uses the
equilibrium solver with branch following, ``dynamics="mujoco"`` the MuJoCo rod model.
"""

from __future__ import annotations

import gymnasium as gym

from .actuation import ActuationLimits, LimitReport
from .config import Curriculum, EnvConfig, PathConfig, PoseConfig, split_config
from .dynamics import (
    Dynamics,
    DynamicsError,
    MujocoDynamics,
    MujocoOptions,
    SolverDynamics,
    StepResult,
    dynamics_options,
)
from .reach import CannulaReachEnv, CannulaReachGoalEnv
from .snaps import SnapOptions
from .tasks import CannulaPathFollowEnv, CannulaReachPoseEnv

__all__ = ["CannulaReachEnv", "CannulaReachGoalEnv", "CannulaPathFollowEnv",
           "CannulaReachPoseEnv", "EnvConfig", "PathConfig", "PoseConfig", "Curriculum",
           "ActuationLimits", "LimitReport", "Dynamics", "DynamicsError", "SolverDynamics",
           "MujocoDynamics", "StepResult", "MujocoOptions", "SnapOptions", "dynamics_options",
           "ENV_IDS", "MAX_EPISODE_STEPS", "validate_env_kwargs"]

#: Default time limit of the registered envs (``gym.make(..., max_episode_steps=...)``).
MAX_EPISODE_STEPS = 100
ENV_IDS = ("cannula_env/CannulaReach-v0", "cannula_env/CannulaReachGoal-v0",
           "cannula_env/CannulaPathFollow-v0", "cannula_env/CannulaReachPose-v0")

#: Task options of the ids beyond EnvConfig's.
_TASK_CONFIGS = {ENV_IDS[2]: PathConfig, ENV_IDS[3]: PoseConfig}


def validate_env_kwargs(env_id: str, kwargs: dict) -> None:
    """Validate an id's keyword arguments without building the env (errors name the field)."""
    task = _TASK_CONFIGS.get(env_id)
    if task is None:
        EnvConfig(**kwargs)
    elif env_id == ENV_IDS[2]:
        from .tasks import _PATH_UNUSED

        split_config(kwargs, task, env_id, _PATH_UNUSED)
    else:
        split_config(kwargs, task, env_id)


def _register() -> None:
    entries = {
        ENV_IDS[0]: ("cannula_env.reach:CannulaReachEnv",
                     "cannula_env.vector:CannulaReachBoxVectorEnv"),
        ENV_IDS[1]: ("cannula_env.reach:CannulaReachGoalEnv",
                     "cannula_env.vector:CannulaReachGoalVectorEnv"),
    }
    for env_id, (entry, vector_entry) in entries.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry,
                         max_episode_steps=MAX_EPISODE_STEPS)
    # no native vector envs: gym.make_vec falls back to Gymnasium's SyncVectorEnv
    if ENV_IDS[2] not in gym.registry:  # its own time limit: one traversal of the path
        gym.register(id=ENV_IDS[2], entry_point="cannula_env.tasks:CannulaPathFollowEnv")
    if ENV_IDS[3] not in gym.registry:
        gym.register(id=ENV_IDS[3], entry_point="cannula_env.tasks:CannulaReachPoseEnv",
                     max_episode_steps=MAX_EPISODE_STEPS)


_register()
