"""Robots for the environments: presets or JSON robot files (both :class:`solver.presets.Preset`,
format in :mod:`solver.presets`) and domain randomisation."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from solver import Robot, presets
from solver.presets import Preset

__all__ = ["load_robot", "load_robot_file", "randomize_robot"]

#: A JSON robot file (:func:`solver.presets.load_file`).
load_robot_file = presets.load_file


def load_robot(robot: str = "three_tube", robot_file: str | None = None) -> Preset:
    """A preset by name, or a robot file when ``robot_file`` is given."""
    if robot_file is not None:
        return presets.load_file(robot_file)
    return presets.get(robot)


def _scale_precurvature(pc: Any, f: float) -> Any:
    if callable(pc):
        return _ScaledCurvature(pc, f)
    if isinstance(pc, int | float):
        return float(pc) * f
    return tuple(float(x) * f for x in pc)


class _ScaledCurvature:
    """Picklable ``t -> f * u(t)`` for variable precurvature."""

    def __init__(self, fn, f: float):
        self.fn, self.f = fn, f

    def __call__(self, t):
        return [self.f * float(x) for x in self.fn(t)]


def randomize_robot(robot: Robot, widths: Mapping[str, float], rng: np.random.Generator
                    ) -> tuple[Robot, dict[str, np.ndarray]]:
    """Scale each tube's parameters by independent U(1 - w, 1 + w) factors.

    Parameters
    ----------
    robot : Robot
    widths : {"youngs_modulus" | "shear_modulus" | "precurvature": w}
        Relative half-widths (0 <= w < 1). Scaling the Young's modulus keeps the shear modulus
        (a preset given with a Poisson ratio is converted to its shear modulus first), so
        bending and torsional stiffness vary independently.
    rng : numpy Generator (the env's ``np_random``)

    Returns
    -------
    (Robot, factors) with factors[key] of shape (n,).
    """
    n = robot.n
    factors = {k: 1.0 + rng.uniform(-w, w, n) for k, w in sorted(widths.items()) if w > 0}
    if not factors:
        return robot, {}
    tubes = []
    for i, t in enumerate(robot.tubes):
        changes: dict[str, Any] = {"shear_modulus": t.shear * factors.get("shear_modulus",
                                                                          np.ones(n))[i]}
        if "youngs_modulus" in factors:
            changes["youngs_modulus"] = t.youngs_modulus * factors["youngs_modulus"][i]
        if "precurvature" in factors:
            changes["precurvature"] = _scale_precurvature(t.precurvature,
                                                          factors["precurvature"][i])
        tubes.append(t.with_(**changes))
    return Robot(tuple(tubes), name=robot.name), factors
