"""Named robots: the paper's Table 1 and Table 2 pairs and a three-tube Nitinol robot, and
robots read from JSON files.

Each preset is a :class:`Preset` (a robot plus named base translations). Get one with
``presets.get(name)``; ``presets.NAMES`` lists them. A robot file (:func:`load_file`) is JSON
with SI units, tubes innermost first::

    {"name": "my_robot",
     "tubes": [{"outer_diameter": 8e-4, "inner_diameter": 5e-4, "youngs_modulus": 6e10,
                "poisson_ratio": 0.33, "straight_length": 0.23, "curved_length": 0.09,
                "precurvature": 14.3, "name": "inner"}, ...],
     "translations": {"default": [-0.2, -0.13, -0.1]}}

``precurvature`` is a float (about the material x axis) or a constant vector ``[ux, uy]`` /
``[ux, uy, uz]`` [1/m]; give exactly one of ``poisson_ratio`` and ``shear_modulus`` [Pa].
``translations`` is optional (default: every tube's straight part just behind the exit,
beta_i = -straight_length_i); ``default_translation`` names the default set.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .precurvature import piecewise_precurvature
from .tubes import Robot, Tube
from .units import MM

__all__ = ["Preset", "get", "NAMES", "DEFAULT", "load_file", "from_dict", "TUBE_KEYS",
           "S_CURVE_DENSITIES", "S_CURVE_MARKERS"]

GPA = 1e9


@dataclass(frozen=True)
class Preset:
    """A robot with named translation sets [m] (innermost first)."""

    name: str
    robot: Robot
    description: str
    translations: dict[str, tuple[float, ...]] = field(default_factory=dict)
    default_translation: str = "default"

    def beta(self, which: str | None = None) -> NDArray[np.float64]:
        """(n,) base translations [m] of a named set (default set if None)."""
        key = self.default_translation if which is None else which
        if key not in self.translations:
            raise KeyError(
                f"preset {self.name!r} has no translation set {key!r}; "
                f"choose from {sorted(self.translations)}"
            )
        return np.array(self.translations[key], dtype=float)


def _table1() -> Preset:
    # Table 1 (Section 4.3): wire and tube fully precurved, no transmissions, overlap 140 mm.
    wire = Tube(
        outer_diameter=1.60 * MM, inner_diameter=0.0, youngs_modulus=58 * GPA,
        shear_modulus=21.5 * GPA, straight_length=0.0, curved_length=200 * MM,
        precurvature=0.0138 / MM, name="wire",
    )
    tube = Tube(
        outer_diameter=2.39 * MM, inner_diameter=2.01 * MM, youngs_modulus=58 * GPA,
        shear_modulus=21.5 * GPA, straight_length=0.0, curved_length=140 * MM,
        precurvature=0.0099 / MM, name="tube",
    )
    return Preset(
        name="table1",
        robot=Robot((wire, tube), name="table1"),
        description="Paper Table 1 wire and tube (Section 4.3): 140 mm curved overlap, "
        "L sqrt(a) = 1.90 > pi/2, so multiple equilibria and snapping exist",
        translations={"default": (0.0, 0.0)},
    )


def _table2() -> Preset:
    # Table 2 (Section 5): experimental tube and wire with straight transmissions. s = 0 is put
    # at the start of the outer tube's curved part; link lengths from Section 5.2.
    wire = Tube(
        outer_diameter=1.60 * MM, inner_diameter=0.0, youngs_modulus=58 * GPA,
        shear_modulus=21.5 * GPA, straight_length=218.5 * MM, curved_length=85.0 * MM,
        precurvature=0.0138 / MM, name="wire",
    )
    tube = Tube(
        outer_diameter=2.39 * MM, inner_diameter=2.01 * MM, youngs_modulus=58 * GPA,
        shear_modulus=21.5 * GPA, straight_length=93.5 * MM, curved_length=92.3 * MM,
        precurvature=0.0099 / MM, name="tube",
    )
    # Full overlap: l1 = 10 (tube curved, wire straight), l2 = 82.3 (both curved), l3 = 2.7 mm;
    # wire curved part starts at s = 10 mm -> beta_wire = 10 - 218.5 mm.
    # Partial overlap: l1 = 48, l2 = 44.3, l3 = 40.7 mm -> beta_wire = 48 - 218.5 mm.
    return Preset(
        name="table2",
        robot=Robot((wire, tube), name="table2"),
        description="Paper Table 2 experimental wire and tube with straight transmissions "
        "(Section 5.2 full- and partial-overlap translations)",
        translations={
            "full": ((10.0 - 218.5) * MM, -93.5 * MM),
            "partial": ((48.0 - 218.5) * MM, -93.5 * MM),
        },
        default_translation="full",
    )


def _three_tube() -> Preset:
    # A realistic three-tube superelastic Nitinol robot: stock tube sizes, E = 60 GPa, nu = 0.33,
    # stiffness rising outwards and curvatures falling, transmissions short enough that the
    # robot has a single stable equilibrium over its workspace (tests/test_presets.py samples it).
    e, nu = 60 * GPA, 0.33
    t1 = Tube(
        outer_diameter=0.80 * MM, inner_diameter=0.50 * MM, youngs_modulus=e, poisson_ratio=nu,
        straight_length=150 * MM, curved_length=80 * MM, precurvature=1 / (120 * MM),
        name="inner",
    )
    t2 = Tube(
        outer_diameter=1.30 * MM, inner_diameter=0.95 * MM, youngs_modulus=e, poisson_ratio=nu,
        straight_length=100 * MM, curved_length=60 * MM, precurvature=1 / (160 * MM),
        name="middle",
    )
    t3 = Tube(
        outer_diameter=1.90 * MM, inner_diameter=1.50 * MM, youngs_modulus=e, poisson_ratio=nu,
        straight_length=60 * MM, curved_length=40 * MM, precurvature=1 / (250 * MM),
        name="outer",
    )
    return Preset(
        name="three_tube",
        robot=Robot((t1, t2, t3), name="three_tube"),
        description="Three-tube Nitinol robot with straight transmissions (stock tube sizes), "
        "a single stable equilibrium over its workspace",
        translations={
            "default": (-160 * MM, -115 * MM, -75 * MM),
            "retracted": (-200 * MM, -150 * MM, -95 * MM),
        },
    )


#: Densities [kg/m^3] of the ``s_curve`` tubes (Nitinol wire, steel tube), innermost first,
#: and the masses [kg], outer radii [m] and thicknesses [m] of the tracking markers at the
#: wire's tip and at the tube's tip in the source's dynamic experiment.
S_CURVE_DENSITIES = (6493.0, 8000.0)
S_CURVE_MARKERS = ((0.0478e-3, 2.73 * MM, 1.13 * MM), (0.0914e-3, 4.46 * MM, 1.09 * MM))


def _s_curve() -> Preset:
    # J. Till et al., "A Dynamic Model for Concentric Tube Robots" (IEEE T-RO 2020; public code
    # JohnDTill/ConcentricTubeDynamics): a Nitinol wire in a steel tube that snaps. The wire is
    # rotated at its base 112 mm behind the exit (the baseplate, s = 0, where the steel tube is
    # clamped); its precurvature (37.12 1/m) starts at s = 7.97 mm and stops 11.5 mm before its
    # tip, which is 2 mm beyond the tube's tip at s = 53.1 mm. The tube is straight for 13.2 mm,
    # then curved at 8.72 1/m. G = E / (2 (1 + 0.3)) for both.
    l_tube, l_tip, beta_wire = 53.1 * MM, 2.0 * MM, -112.0 * MM
    wire_curved = 47.13 * MM
    wire_straight = -beta_wire + (l_tube + l_tip - wire_curved)
    wire = Tube(
        outer_diameter=2 * 0.508 * MM, inner_diameter=0.0, youngs_modulus=81.97 * GPA,
        poisson_ratio=0.3, straight_length=wire_straight, curved_length=wire_curved,
        precurvature=piecewise_precurvature((wire_curved - 11.5 * MM, 37.12), (11.5 * MM, 0.0)),
        name="wire",
    )
    tube = Tube(
        outer_diameter=2 * 1.055 * MM, inner_diameter=2 * 0.62 * MM, youngs_modulus=210 * GPA,
        poisson_ratio=0.3, straight_length=l_tube - 39.9 * MM, curved_length=39.9 * MM,
        precurvature=8.72, name="tube",
    )
    return Preset(
        name="s_curve",
        robot=Robot((wire, tube), name="s_curve"),
        description="Till et al. (T-RO 2020) Nitinol wire in a steel tube: the wire's "
        "precurvature stops 11.5 mm before its tip (a precurvature break), 2 mm tip piece, "
        "112 mm transmission; it snaps when the wire is turned past the fold",
        translations={"default": (beta_wire, 0.0)},
    )


_BUILDERS = {"table1": _table1, "table2": _table2, "three_tube": _three_tube,
             "s_curve": _s_curve}
NAMES: tuple[str, ...] = tuple(_BUILDERS)
DEFAULT = "table1"


def get(name: str) -> Preset:
    """The preset called ``name`` (one of :data:`NAMES`)."""
    try:
        return _BUILDERS[name]()
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; choose from {list(NAMES)}") from None


#: Keys a tube entry of a robot file may have (the :class:`solver.Tube` fields).
TUBE_KEYS = frozenset({"outer_diameter", "inner_diameter", "youngs_modulus", "shear_modulus",
                       "poisson_ratio", "straight_length", "curved_length", "precurvature",
                       "name", "density"})


def load_file(path: str | Path) -> Preset:
    """Read a JSON robot file (format in the module docstring); errors name the file and field."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"robot_file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"robot_file {str(path)!r} is not valid JSON: {exc}") from None
    return from_dict(data, source=str(path))


def from_dict(data: Mapping[str, Any], source: str = "robot dict") -> Preset:
    """A :class:`Preset` from the parsed contents of a robot file."""
    if not isinstance(data, Mapping) or "tubes" not in data:
        raise ValueError(f"{source}: expected an object with a 'tubes' list (innermost first)")
    tubes = []
    for k, td in enumerate(data["tubes"]):
        unknown = set(td) - TUBE_KEYS
        if unknown:
            raise ValueError(f"{source}: tubes[{k}] has unknown keys {sorted(unknown)}; "
                             f"allowed {sorted(TUBE_KEYS)}")
        td = dict(td)
        pc = td.get("precurvature")
        if isinstance(pc, list):
            td["precurvature"] = tuple(float(x) for x in pc)
        try:
            tubes.append(Tube(**td))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{source}: tubes[{k}]: {exc}") from None
    name = str(data.get("name", Path(source).stem))
    robot = Robot(tuple(tubes), name=name)
    trans = data.get("translations")
    if trans is None:
        trans = {"default": tuple(float(x) for x in -robot.straight_lengths)}
    else:
        trans = {str(k): tuple(float(x) for x in v) for k, v in trans.items()}
    default = str(data.get("default_translation", "default"))
    if default not in trans:
        default = sorted(trans)[0]
    return Preset(name=name, robot=robot, description=f"robot file {source}",
                  translations=trans, default_translation=default)
