"""Model-based baseline controllers: what a trained policy is measured against.

:class:`JacobianTracker` steps the measured tip toward its target with the least-squares
inverse of the solver's tip Jacobian (``solver.jacobian``: d tip / d actuation at the current
equilibrium), the classic resolved-rate controller of continuum robots. Targets: the next
reference point for ``CannulaPathFollow-v0`` (the point the reward compares the tip with after
the step), the goal for the reach ids. It knows the robot exactly (the solver is the model the
solver dynamics use; on MuJoCo dynamics the solver is a model of the rod), so where it fails the
target is out of reach within the actuation limits and step sizes, not a matter of learning.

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

from solver import jacobian, solve

__all__ = ["JacobianTracker"]


class JacobianTracker:
    """Resolved-rate baseline (see the module docstring).

    Parameters
    ----------
    refresh : int
        The Jacobian is recomputed every ``refresh`` env steps (1: every step), >= 1.
    """

    def __init__(self, refresh: int = 1):
        if not isinstance(refresh, int | np.integer) or refresh < 1:
            raise ValueError(f"refresh must be an int >= 1, got {refresh!r}")
        self.refresh = int(refresh)
        self._env: Any = None
        self._J: NDArray[np.float64] | None = None
        self._guess: NDArray[np.float64] | None = None
        self._count = 0

    def bind(self, env) -> JacobianTracker:
        """Start an episode on ``env`` (call after each ``reset``)."""
        u = env.unwrapped
        if getattr(u, "family", None) is not None:
            raise ValueError("JacobianTracker does not support robot='family' (the action "
                             "layout is padded to 4 tubes)")
        self._env, self._J, self._guess, self._count = u, None, None, 0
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
            res = solve(u.robot, u._a, u._b, guess=self._guess)
            if res.success:
                self._guess = res.distal_angles
                # per action unit: an action of 1 moves by the env's largest step
                self._J = jacobian(res).actuation[:3] * u._scale
        self._count += 1
        if self._J is None:  # no equilibrium at the start (never seen): hold still
            return np.zeros(2 * u.n, dtype=np.float32)
        dp = self.target() - u._meas_tip
        act = np.linalg.lstsq(self._J, dp, rcond=None)[0]
        return np.clip(act, -1.0, 1.0).astype(np.float32)
