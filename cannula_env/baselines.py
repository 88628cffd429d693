"""Model-based baseline controllers: what a trained policy is measured against.

:class:`JacobianTracker` steps the measured tip toward its target with the least-squares
inverse of the solver's tip Jacobian (``solver.jacobian``: d tip / d actuation at the current
equilibrium, from the env's :meth:`~cannula_env.reach.CannulaReachBase.model_jacobian` with
``oracle=True``), the classic resolved-rate controller of continuum robots; the goal envs'
``observe_model_step`` observes the same kind of step from the observed state. Targets: the next
reference point for ``CannulaPathFollow-v0`` (the point the reward compares the tip with after
the step), the goal for the reach ids. With solver dynamics its Jacobian is that of the
equilibrium the dynamics follow (their branch, model and grid), so it knows the robot exactly;
on MuJoCo dynamics the solver is a model of the rod. It sees what a policy sees (the measured
tip) and reads the env's state directly (its actuation, target and action scale; with
``robot="family"`` the episode's robot).

In ``CannulaReachConstrained-v0`` it also keeps clear of the obstacles (``avoid_obstacles``):
its step is projected onto the linearised clearance constraints of the whole body
(:func:`cannula_env.safety.safe_step` on the env's ``model_clearance(oracle=True)``), the
velocity damper of resolved-rate collision avoidance. With ``avoid_snaps`` it keeps the
equilibrium's stability determinant away from 0, the fold where the robot snaps
(``model_stability(oracle=True)``).

Use it as a policy (``obs -> action``) bound to its env::

    env = gym.make("cannula_env/CannulaPathFollow-v0", dynamics="solver")
    ctrl = JacobianTracker()
    obs, info = env.reset(seed=0)
    ctrl.bind(env)                       # after every reset: a new episode
    obs, reward, terminated, truncated, info = env.step(ctrl(obs))
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .reach import least_squares_inverse
from .safety import CLEARANCE, STABILITY, safe_step

__all__ = ["JacobianTracker"]


class JacobianTracker:
    """Resolved-rate baseline (see the module docstring).

    Parameters
    ----------
    refresh : int
        The Jacobian is recomputed every ``refresh`` env steps (1: every step), >= 1.
    avoid_obstacles : bool
        In an env with obstacles (``model_clearance``), keep the step clear of them to first
        order (recomputed every step; 2n extra solves when an obstacle is within
        :data:`cannula_env.safety.CLEARANCE`'s influence). False: head straight for the target.
    avoid_snaps : bool or None
        Keep the step away from folds of the equilibrium (2n extra solves while the stability
        determinant is below :data:`cannula_env.safety.STABILITY`'s influence). None (default):
        when the env observes the stability (``observe_stability``), so that the baseline uses
        what its model step does.
    """

    def __init__(self, refresh: int = 1, avoid_obstacles: bool = True,
                 avoid_snaps: bool | None = None):
        if isinstance(refresh, bool) or not isinstance(refresh, int | np.integer) or refresh < 1:
            raise ValueError(f"refresh must be an int >= 1, got {refresh!r}")
        if not isinstance(avoid_obstacles, bool):
            raise ValueError(f"avoid_obstacles must be a bool, got {avoid_obstacles!r}")
        if avoid_snaps is not None and not isinstance(avoid_snaps, bool):
            raise ValueError(f"avoid_snaps must be a bool or None, got {avoid_snaps!r}")
        self.refresh = int(refresh)
        self.avoid_obstacles = avoid_obstacles
        self.avoid_snaps = avoid_snaps
        self._env: Any = None
        self._J: NDArray[np.float64] | None = None
        self._count = 0

    def bind(self, env) -> JacobianTracker:
        """Start an episode on ``env`` (call after each ``reset``)."""
        u = env.unwrapped
        self._env, self._J, self._count = u, None, 0
        return self

    def target(self) -> NDArray[np.float64]:
        """The point [m] the tip should reach by the end of this step."""
        u = self._env
        if hasattr(u, "reference"):  # path following: the reference after the step
            return np.asarray(u.reference(u._steps + 1), dtype=float)
        return np.asarray(u._goal, dtype=float)

    def __call__(self, obs: Any) -> NDArray[np.float32]:
        u = self._env
        if u is None:
            raise RuntimeError("call bind(env) after env.reset() first")
        if self._J is None or self._count % self.refresh == 0:
            # per action unit; None (no stable equilibrium found): keep the last one
            jac = u.model_jacobian(oracle=True)
            if jac is not None:
                self._J = jac
        self._count += 1
        if self._J is None:  # no equilibrium at the start (never seen): hold still
            return np.zeros(u.action_space.shape, dtype=np.float32)
        dp = self.target() - u._meas_tip
        act = np.clip(least_squares_inverse(self._J) @ dp, -1.0, 1.0)
        # robot="family": the episode's n tubes in the action slots of 4 (absent ones 0)
        act = u._pad_pairs(act)
        constraints = []
        if self.avoid_obstacles and hasattr(u, "model_clearance"):
            constraints.append((u.model_clearance(oracle=True), CLEARANCE))
        snaps = u.config.observe_stability if self.avoid_snaps is None else self.avoid_snaps
        if snaps:
            constraints.append((u.model_stability(oracle=True), STABILITY))
        return safe_step(act, *constraints)
