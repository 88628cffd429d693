"""The MuJoCo rod model as the truth of a synthetic calibration experiment (paper Section 5).

:class:`MujocoSource` is a :class:`calibration.synthetic.PointsSource`: the points come from the
model's own discretised physics (``models.build``), optionally with gravity, so a calibration of
the solver's models to them is tested against physics the solver does not share.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver import Robot
from solver.units import DEG
from solver.validation import check_number

from .measurements import PointSpec, resolve_tube
from .synthetic import Configs, RowPoints

__all__ = ["MujocoSource"]


@dataclass(frozen=True, kw_only=True)
class MujocoSource:
    """Points from the MuJoCo rod model, each configuration followed quasi-statically from
    alpha = 0 (``settle()`` after every rotation substep).

    Parameters
    ----------
    segment_length : float
        Rod segment length [m] (``models.build(segment_length=...)``; must resolve every section
        of the backbone), in (0, 0.1]. Default 2.5e-3.
    substep : float
        Largest rotation substep [rad] between settles, in (0, pi]. Default 5 deg.
    gravity : tuple of 3 floats or None
        Gravitational acceleration in the robot frame [m/s^2] (None: no gravity, like the solver).
    max_settle_steps : int
        mj_step budget of each settle. Default 20000.
    """

    segment_length: float = 2.5e-3
    substep: float = 5 * DEG
    gravity: tuple[float, float, float] | None = None
    max_settle_steps: int = 20000
    name: str = "mujoco"

    def __post_init__(self) -> None:
        check_number("segment_length", self.segment_length, 0.0, 0.1, lo_open=True, unit=" [m]")
        check_number("substep", self.substep, 0.0, math.pi, lo_open=True, unit=" [rad]")
        if self.gravity is not None:
            g = tuple(float(v) for v in np.asarray(self.gravity, float).reshape(-1))
            if len(g) != 3 or not all(math.isfinite(v) for v in g):
                raise ValueError(f"gravity must be 3 finite numbers [m/s^2] or None, got "
                                 f"{self.gravity!r}")
            object.__setattr__(self, "gravity", g)

    def metadata(self) -> dict[str, Any]:
        return {"model": "mujoco",
                "gravity_m_s2": None if self.gravity is None else list(self.gravity)}

    def __call__(self, robot: Robot, configs: Configs, specs: Sequence[PointSpec],
                 progress: Callable[[str], None] | None) -> RowPoints:
        import models

        opts = (models.ModelOptions() if self.gravity is None
                else models.ModelOptions(gravity=True, gravity_vector=self.gravity))
        settle = models.SettleOptions(max_steps=self.max_settle_steps)
        out: RowPoints = {}
        for name, (beta, rot) in configs.items():
            t0 = time.perf_counter()
            m = models.build(robot, segment_length=self.segment_length, translations=beta,
                             options=opts)
            prev = np.zeros(robot.n)
            m.set_actuation(prev, beta)
            res = m.settle(settle)
            order = np.argsort(np.max(np.abs(rot), axis=1), kind="stable")
            got: dict[int, NDArray[np.float64]] = {}
            for k in order:
                target = rot[k]
                nsub = max(1, int(math.ceil(np.max(np.abs(target - prev)) / self.substep)))
                for lam in np.linspace(0.0, 1.0, nsub + 1)[1:]:
                    m.set_actuation(prev + lam * (target - prev), beta)
                    res = m.settle(settle)
                if not res.converged:
                    raise RuntimeError(f"MuJoCo model did not settle at config {name!r}, "
                                       f"rotations {target.tolist()}: {res.message}")
                prev = target.copy()
                got[int(k)] = _points(m.backbone(), robot, specs, name)
                if progress is not None:
                    progress(f"[mujoco] {name}: rotations {np.round(target / DEG, 2).tolist()} "
                             f"deg settled ({res.steps} steps)")
            out[name] = [got[k] for k in range(len(rot))]
            if progress is not None:
                progress(f"[mujoco] {name}: {len(rot)} actuations in "
                         f"{time.perf_counter() - t0:.1f} s")
        return out


def _points(bb: Any, robot: Robot, specs: Sequence[PointSpec], where: str
            ) -> NDArray[np.float64]:
    """(P, 3) robot-frame points of the specs on a model backbone (tips, or linear along the
    backbone; straight on the axis behind the exit)."""
    p = np.empty((len(specs), 3))
    for j, sp in enumerate(specs):
        if sp.kind == "tip":
            p[j] = bb.tube_tips[resolve_tube(robot, sp.tube, where)]  # type: ignore[arg-type]
        elif float(sp.s) <= 0.0:  # type: ignore[arg-type]
            p[j] = (0.0, 0.0, float(sp.s))  # type: ignore[arg-type]
        else:
            p[j] = [np.interp(float(sp.s), bb.s, bb.positions[:, c])  # type: ignore[arg-type]
                    for c in range(3)]
    return p
