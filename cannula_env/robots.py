"""Robots for the environments: presets, JSON robot files and domain randomisation.

A robot file is JSON with SI units, tubes innermost first::

    {"name": "my_robot",
     "tubes": [{"outer_diameter": 8e-4, "inner_diameter": 5e-4, "youngs_modulus": 6e10,
                "poisson_ratio": 0.33, "straight_length": 0.23, "curved_length": 0.09,
                "precurvature": 14.3, "name": "inner"}, ...],
     "translations": {"default": [-0.2, -0.13, -0.1]}}

``precurvature`` is a float (about the material x axis) or a constant vector ``[ux, uy]`` /
``[ux, uy, uz]`` [1/m]; give exactly one of ``poisson_ratio`` and ``shear_modulus`` [Pa].
``translations`` is optional (default: every tube's tip at the exit plane plus its curved length,
i.e. the straight parts just behind the exit).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver import Robot, Tube, presets

__all__ = ["RobotSpec", "load_robot", "load_robot_file", "randomize_robot"]

_TUBE_KEYS = {"outer_diameter", "inner_diameter", "youngs_modulus", "shear_modulus",
              "poisson_ratio", "straight_length", "curved_length", "precurvature", "name"}


@dataclass(frozen=True)
class RobotSpec:
    """A robot with its named translation sets [m] (innermost first)."""

    robot: Robot
    translations: dict[str, tuple[float, ...]]
    default_translation: str = "default"

    def beta(self, which: str | None = None) -> np.ndarray:
        key = self.default_translation if which is None else which
        if key not in self.translations:
            raise ValueError(f"robot {self.robot.name!r} has no translation set {key!r}; "
                             f"choose from {sorted(self.translations)}")
        return np.array(self.translations[key], dtype=float)


def load_robot_file(path: str | Path) -> RobotSpec:
    """Read a JSON robot file (format in the module docstring)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"robot_file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"robot_file {str(path)!r} is not valid JSON: {exc}") from None
    return robot_from_dict(data, source=str(path))


def robot_from_dict(data: Mapping[str, Any], source: str = "robot dict") -> RobotSpec:
    if not isinstance(data, Mapping) or "tubes" not in data:
        raise ValueError(f"{source}: expected an object with a 'tubes' list (innermost first)")
    tubes = []
    for k, td in enumerate(data["tubes"]):
        unknown = set(td) - _TUBE_KEYS
        if unknown:
            raise ValueError(f"{source}: tubes[{k}] has unknown keys {sorted(unknown)}; "
                             f"allowed {sorted(_TUBE_KEYS)}")
        td = dict(td)
        pc = td.get("precurvature")
        if isinstance(pc, list):
            td["precurvature"] = tuple(float(x) for x in pc)
        try:
            tubes.append(Tube(**td))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: tubes[{k}]: {exc}") from None
    robot = Robot(tuple(tubes), name=str(data.get("name", Path(source).stem)))
    trans = data.get("translations")
    if trans is None:
        # straight parts just behind the exit: beta_i = -straight_i, made valid by nesting
        beta = -robot.straight_lengths
        trans = {"default": tuple(float(x) for x in beta)}
    else:
        trans = {str(k): tuple(float(x) for x in v) for k, v in trans.items()}
    default = str(data.get("default_translation", "default"))
    if default not in trans:
        default = sorted(trans)[0]
    return RobotSpec(robot=robot, translations=trans, default_translation=default)


def load_robot(robot: str = "three_tube", robot_file: str | None = None) -> RobotSpec:
    """A preset by name, or a robot file when ``robot_file`` is given."""
    if robot_file is not None:
        return load_robot_file(robot_file)
    p = presets.get(robot)
    return RobotSpec(robot=p.robot, translations=dict(p.translations),
                     default_translation=p.default_translation)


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
