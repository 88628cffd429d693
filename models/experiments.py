"""Synthetic experiments from the MuJoCo rod model for calibration (paper Section 5).

The calibration lives in :mod:`solver.calibration`; this module supplies it with measured points
from the model's own discretised physics (optionally with gravity), one layer up.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot
from solver.calibration import DEG, SyntheticExperiment, synthetic_experiment
from solver.measurements import PointSpec, resolve_tube

__all__ = ["mujoco_rows", "mujoco_synthetic_experiment"]


def mujoco_rows(robot: Robot, configs: Mapping[str, tuple[NDArray, NDArray]],
                 specs: Sequence[PointSpec], *, segment_length: float, substep: float,
                 gravity: ArrayLike | None, progress: Callable[[str], None] | None
                 ) -> dict[str, list[NDArray]]:
    """Robot-frame points from the MuJoCo rod model (models.build), each configuration followed
    quasi-statically from alpha = 0 in rotation substeps <= ``substep`` [rad]."""
    import models
    g = np.asarray(gravity if gravity is not None else (0.0, 0.0, 0.0), float).reshape(3)
    opts = models.ModelOptions() if gravity is None else models.ModelOptions(
        gravity=True, gravity_vector=(float(g[0]), float(g[1]), float(g[2])))
    out: dict[str, list[NDArray]] = {}
    for name, (beta, rot) in configs.items():
        t0 = time.perf_counter()
        m = models.build(robot, segment_length=segment_length, translations=beta, options=opts)
        settle = models.SettleOptions(max_steps=20000)
        prev = np.zeros(robot.n)
        m.set_actuation(prev, beta)
        res = m.settle(settle)
        pts = []
        order = np.argsort(np.max(np.abs(rot), axis=1), kind="stable")
        got: dict[int, NDArray] = {}
        for k in order:
            target = rot[k]
            nsub = max(1, int(math.ceil(np.max(np.abs(target - prev)) / substep)))
            for lam in np.linspace(0.0, 1.0, nsub + 1)[1:]:
                m.set_actuation(prev + lam * (target - prev), beta)
                res = m.settle(settle)
            if not res.converged:
                raise RuntimeError(f"MuJoCo model did not settle at config {name!r}, rotations "
                                   f"{target.tolist()}: {res.message}")
            prev = target.copy()
            bb = m.backbone()
            p = np.empty((len(specs), 3))
            for j, sp in enumerate(specs):
                if sp.kind == "tip":
                    p[j] = bb.tube_tips[resolve_tube(robot, sp.tube, name)]  # type: ignore[arg-type]
                elif float(sp.s) <= 0.0:  # type: ignore[arg-type]
                    p[j] = (0.0, 0.0, float(sp.s))  # type: ignore[arg-type]
                else:
                    p[j] = [np.interp(float(sp.s), bb.s, bb.positions[:, c])  # type: ignore[arg-type]
                            for c in range(3)]
            got[int(k)] = p
            if progress is not None:
                progress(f"[mujoco] {name}: rotations {np.round(target / DEG, 2).tolist()} deg "
                         f"settled ({res.steps} steps)")
        pts = [got[k] for k in range(len(rot))]
        out[name] = pts
        if progress is not None:
            progress(f"[mujoco] {name}: {len(rot)} actuations in {time.perf_counter() - t0:.1f} s")
    return out


def mujoco_synthetic_experiment(robot: Robot, **kwargs: Any) -> SyntheticExperiment:
    """:func:`solver.calibration.synthetic_experiment` with MuJoCo physics (same arguments)."""
    return synthetic_experiment(robot, source="mujoco", points_source=mujoco_rows, **kwargs)
