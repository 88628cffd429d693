"""Gymnasium environments for concentric-tube continuum robots.

Importing the package registers (``gym.make("cannula_env/<id>")``):

* ``cannula_env/CannulaReach-v0``: Box observation (:class:`CannulaReachEnv`).
* ``cannula_env/CannulaReachGoal-v0``: Dict observation for HER (:class:`CannulaReachGoalEnv`).
* ``cannula_env/CannulaPathFollow-v0``: track a reference moving along a path
  (:class:`CannulaPathFollowEnv`; options :class:`PathConfig`).
* ``cannula_env/CannulaReachPose-v0``: reach a tip position and direction, Dict observation for
  HER (:class:`CannulaReachPoseEnv`; options :class:`PoseConfig`).
* ``cannula_env/CannulaReachConstrained-v0``: reach a goal with no part of the robot touching
  obstacles (spheres, capsules) or leaving a channel, Dict observation for HER
  (:class:`CannulaReachConstrainedEnv`; options :class:`ConstrainedConfig`).
* ``cannula_env/CannulaReachSnap-v0``: the snapping benchmark, ``CannulaReachGoal-v0`` on the
  Table 1 pair (coupled past its bifurcation) with the equilibrium branch observed and snaps
  as ``info["cost"]``.

For the reach ids and the snapping benchmark ``gym.make_vec(id, num_envs=N, **kwargs)``
returns the native vector env (:class:`cannula_env.vector.CannulaReachVectorEnv`: all N envs
advance together, the solver dynamics in one compiled call); :class:`cannula_env.sb3.SB3VecEnv`
adapts it to stable-baselines3; for the task ids it returns Gymnasium's ``SyncVectorEnv``.

All take the keyword arguments of :class:`EnvConfig`; ``dynamics="solver"`` uses the
equilibrium solver with branch following, ``dynamics="mujoco"`` the MuJoCo rod model.
"""

from __future__ import annotations

import gymnasium as gym

from .actuation import ActuationLimits, LimitReport
from .config import (
    ConstrainedConfig,
    Curriculum,
    EnvConfig,
    PathConfig,
    PoseConfig,
    split_config,
)
from .constrained import CannulaReachConstrainedEnv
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
           "CannulaReachPoseEnv", "CannulaReachConstrainedEnv", "EnvConfig", "PathConfig",
           "PoseConfig", "ConstrainedConfig", "Curriculum",
           "ActuationLimits", "LimitReport", "Dynamics", "DynamicsError", "SolverDynamics",
           "MujocoDynamics", "StepResult", "MujocoOptions", "SnapOptions", "dynamics_options",
           "ENV_IDS", "TASK_ENV_IDS", "SNAP_ENV_ID", "SNAP_KWARGS", "ALL_ENV_IDS",
           "MAX_EPISODE_STEPS", "validate_env_kwargs"]

#: Default time limit of the registered envs (``gym.make(..., max_episode_steps=...)``).
MAX_EPISODE_STEPS = 100
#: The reach ids (time limit ``MAX_EPISODE_STEPS``, native vector envs).
ENV_IDS = ("cannula_env/CannulaReach-v0", "cannula_env/CannulaReachGoal-v0")
#: The task ids built on the reach machinery (options beyond EnvConfig's; ``gym.make_vec``
#: gives Gymnasium's SyncVectorEnv).
TASK_ENV_IDS = ("cannula_env/CannulaPathFollow-v0", "cannula_env/CannulaReachPose-v0",
                "cannula_env/CannulaReachConstrained-v0")
#: The snapping benchmark: ``CannulaReachGoal-v0`` on the Table 1 pair, which is coupled past
#: its bifurcation (snaps where a branch ends), with the branch in the observation and snaps
#: as ``info["cost"]`` (:data:`SNAP_KWARGS`; native vector env).
SNAP_ENV_ID = "cannula_env/CannulaReachSnap-v0"
SNAP_KWARGS = {"robot": "table1", "observe_branch": True}
ALL_ENV_IDS = ENV_IDS + TASK_ENV_IDS + (SNAP_ENV_ID,)

_TASK_CONFIGS = {TASK_ENV_IDS[0]: PathConfig, TASK_ENV_IDS[1]: PoseConfig,
                 TASK_ENV_IDS[2]: ConstrainedConfig}


def validate_env_kwargs(env_id: str, kwargs: dict) -> None:
    """Validate an id's keyword arguments without building the env (errors name the field)."""
    if kwargs.get("observe_goal_delta") or kwargs.get("observe_model_step"):
        # the env class knows its observation's kind and its goal's
        import gymnasium as gym
        from gymnasium.envs.registration import load_env_creator

        load_env_creator(gym.spec(env_id).entry_point).check_observation_options(
            bool(kwargs.get("observe_goal_delta")), bool(kwargs.get("observe_model_step")))
    task = _TASK_CONFIGS.get(env_id)
    if task is None:
        EnvConfig(**kwargs)
    elif env_id == TASK_ENV_IDS[0]:
        from .tasks import _PATH_UNUSED

        split_config(kwargs, task, env_id, _PATH_UNUSED)
    else:
        cfg, options = split_config(kwargs, task, env_id)
        check = getattr(options, "check_with", None)
        if check is not None:
            check(cfg)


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
    if SNAP_ENV_ID not in gym.registry:
        gym.register(id=SNAP_ENV_ID, entry_point=entries[ENV_IDS[1]][0],
                     vector_entry_point=entries[ENV_IDS[1]][1],
                     max_episode_steps=MAX_EPISODE_STEPS, kwargs=dict(SNAP_KWARGS))
    # no native vector envs: gym.make_vec falls back to Gymnasium's SyncVectorEnv
    if TASK_ENV_IDS[0] not in gym.registry:  # its own time limit: one traversal of the path
        gym.register(id=TASK_ENV_IDS[0], entry_point="cannula_env.tasks:CannulaPathFollowEnv")
    if TASK_ENV_IDS[1] not in gym.registry:
        gym.register(id=TASK_ENV_IDS[1], entry_point="cannula_env.tasks:CannulaReachPoseEnv",
                     max_episode_steps=MAX_EPISODE_STEPS)
    if TASK_ENV_IDS[2] not in gym.registry:
        gym.register(id=TASK_ENV_IDS[2],
                     entry_point="cannula_env.constrained:CannulaReachConstrainedEnv",
                     max_episode_steps=MAX_EPISODE_STEPS)


_register()
