"""Loaded cases shared by the MuJoCo-vs-solver load tests (flex and cable backends).

Each case is a preset actuation with a load sized from the solver's own compliance
(:func:`solver.jacobian`): a tip force across the tip tangent that deflects the tip by a given
fraction of the exposed length, a bending tip moment (about the tip's binormal, perpendicular
to the tangent) of the same deflection, or the tubes' weight (gravity x1 and x20 along -y).
"""

from __future__ import annotations

import math

import numpy as np

from solver import Loads, jacobian, presets, solve

#: (preset, translation set, rotations)
ACTUATIONS = {
    "table1_90": ("table1", None, (-math.pi / 2, 0.0)),
    "table1_120": ("table1", None, (-2 * math.pi / 3, 0.0)),
    "three_tube": ("three_tube", None, (0.3, 1.0, -0.5)),
    "table2_full": ("table2", "full", (0.0, 1.5)),
    "table2_partial": ("table2", "partial", (math.pi / 2, 0.0)),
}
G = 9.81


def case(actuation: str, load: str):
    """(robot, rotations, translations, Loads, model gravity vector or None, loaded
    SolveResult, tip deflection from the unloaded state [m])."""
    name, which, rot = ACTUATIONS[actuation]
    p = presets.get(name)
    b = p.beta(which)
    r0 = solve(p.robot, rot, b)
    exposed = float(r0.s[-1])
    t = r0.tip_frame[:, 2]
    d = np.cross(t, np.cross(t, [0.0, 0.0, 1.0]))
    d /= np.linalg.norm(d)  # across the tip tangent, in the plane of the tangent and +z
    C = jacobian(r0).compliance
    gravity = None
    if load.startswith("force"):
        frac = float(load.split("_")[1]) / 100.0
        F = frac * exposed / np.linalg.norm(C[:3, :3] @ d)
        loads = Loads(tip_force=tuple(F * d))
    elif load == "moment":
        mdir = np.cross(t, d)
        M = 0.1 * exposed / np.linalg.norm(C[:3, 3:] @ mdir)
        loads = Loads(tip_moment=tuple(M * mdir))
    else:
        scale = {"gravity_x1": 1.0, "gravity_x20": 20.0}[load]
        gravity = (0.0, -G * scale, 0.0)
        loads = Loads(gravity=gravity)
    r = solve(p.robot, rot, b, loads=loads)
    assert r.success, r.message
    return p.robot, rot, b, loads, gravity, r, float(np.linalg.norm(r.tip_position
                                                                      - r0.tip_position))
