"""Gymnasium environments for concentric-tube continuum robots.

Importing the package registers (``gym.make("cannula_env/<id>")``):

* ``cannula_env/CannulaReach-v0``: Box observation (:class:`CannulaReachEnv`).
* ``cannula_env/CannulaReachGoal-v0``: Dict observation for HER (:class:`CannulaReachGoalEnv`).

``gym.make_vec(id, num_envs=N, **kwargs)`` returns the native vector env
(:class:`cannula_env.vector.CannulaReachVectorEnv`: all N envs advance together, the solver
dynamics in one compiled call); :class:`cannula_env.sb3.SB3VecEnv` adapts it to
stable-baselines3.

Both take the keyword arguments of :class:`EnvConfig`; ``dynamics="solver"`` uses the
equilibrium solver with branch following, ``dynamics="mujoco"`` the MuJoCo rod model.
"""

from __future__ import annotations

import gymnasium as gym

from .actuation import ActuationLimits, LimitReport
from .config import Curriculum, EnvConfig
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

__all__ = ["CannulaReachEnv", "CannulaReachGoalEnv", "EnvConfig", "Curriculum",
           "ActuationLimits", "LimitReport", "Dynamics", "DynamicsError", "SolverDynamics",
           "MujocoDynamics", "StepResult", "MujocoOptions", "SnapOptions", "dynamics_options",
           "ENV_IDS", "MAX_EPISODE_STEPS"]

#: Default time limit of the registered envs (``gym.make(..., max_episode_steps=...)``).
MAX_EPISODE_STEPS = 100
ENV_IDS = ("cannula_env/CannulaReach-v0", "cannula_env/CannulaReachGoal-v0")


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


_register()
