"""The loaded solver against the MuJoCo flex model (40 segments): tip forces up to a deflection
of 10 % of the exposed length, bending tip moments, gravity x1 and x20.

Tolerance 0.05 mm on the tip and along the backbone: the model is second order in the segment
length and its own error under load is what remains. Measured at N = 40 (tip = largest along
the backbone, mm): Table 1 at theta0 = 90 deg force 10 % 0.038 (0.151 / 0.038 / 0.0096 at
N = 20 / 40 / 80: order 2.0, the solver is the limit), moment 0.033, gravity x20 0.012
(unloaded there 0.004); Table 1 at 120 deg <= 0.032; three tubes <= 0.006; Table 2 <= 0.012.
Before the rods were tangent polygons (edges of h tau, models/README.md "Tangent polygon") the
Table 1 cases were 0.055 / 0.051 / 0.044 (unloaded 0.041): edges of length h with the turning
angle kappa h put the edge centres on a circle of radius (1 - (kappa h)^2 / 12) / kappa. Before
the edge-length correction under axial force the 10 % force cases were 0.20 mm (Table 1) and
0.35 mm (Table 2, full overlap), growing with N: the edges shortened by a fixed ~4 um each.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from _load_cases import ACTUATIONS, case

import models
from solver import Loads, Robot, Tube, solve

STRICT = models.SettleOptions(tip_speed_tol=1e-7, residual_tol=1e-10, max_steps=40000)
TOL = 0.05e-3


def _model_error(actuation: str, load: str, n: int = 40, backend: str = "flex",
                 options=None):
    robot, rot, b, loads, gravity, ref, defl = case(actuation, load)
    if options is None:
        options = models.ModelOptions() if gravity is None else models.ModelOptions(
            gravity=True, gravity_vector=gravity)
    m = models.build(robot, segments_per_tube=n, rotations=rot, translations=b, options=options,
                     backend=backend)
    m.set_tip_wrench(loads.tip_force, loads.tip_moment)
    assert m.settle(STRICT).converged
    assert all(w.number == 0 for w in m.data.warning)
    return models.compare(m.backbone(), ref), ref, defl


def test_three_tube_tip_force_matches_flex():
    cmp, ref, defl = _model_error("three_tube", "force_10")
    assert defl > 0.09 * ref.s[-1]
    assert cmp.tip_error < TOL and cmp.max_position_error < TOL


@pytest.mark.slow
@pytest.mark.parametrize("load", ["force_5", "force_10", "moment", "gravity_x1", "gravity_x20"])
@pytest.mark.parametrize("actuation", sorted(ACTUATIONS))
def test_loaded_solver_matches_flex(actuation, load):
    cmp, ref, defl = _model_error(actuation, load)
    assert cmp.tip_error < TOL, (cmp.tip_error, defl)
    assert cmp.max_position_error < TOL, (cmp.max_position_error, defl)
    # theta(L) within 0.2 deg: 0.16 deg measured for Table 2 partial under a bending moment (its
    # axial part along the straight wire section is what the flex model under-twists, below)
    assert cmp.theta_tip_error < math.radians(0.2)


def test_model_weight_follows_tube_density():
    """ModelOptions(density=None) (the default) weighs each tube with its Tube.density, like the
    solver; an explicit density overrides it for every tube."""
    tube = Tube(outer_diameter=1e-3, inner_diameter=0.5e-3, youngs_modulus=60e9,
                shear_modulus=22e9, straight_length=0.1, curved_length=0.0, precurvature=0.0,
                density=9000.0)
    robot = Robot((tube,))
    g = (-9.81, 0.0, 0.0)
    ref = solve(robot, [0.0], [0.0], loads=Loads(gravity=g))
    tips = {}
    for dens in (None, 6450.0):
        m = models.build(robot, segments_per_tube=20, options=models.ModelOptions(
            gravity=True, gravity_vector=g, density=dens))
        assert m.settle(STRICT).converged
        tips[dens] = m.backbone().tip_position
    # second order in h: -0.25 % at N = 20 (tests/test_models.py)
    assert abs(tips[None][0] - ref.tip_position[0]) < 0.005 * abs(ref.tip_position[0])
    assert abs(tips[6450.0][0] / tips[None][0] - 6450.0 / 9000.0) < 1e-3


@pytest.mark.xfail(strict=True, reason="the flex model's axial tip moment on a straight tube "
                   "twists it by 0.87 M L / GJ at any N (the solver: M L / GJ exactly)")
def test_axial_tip_moment_on_a_straight_tube_in_flex():
    tube = Tube(outer_diameter=1e-3, inner_diameter=0.5e-3, youngs_modulus=60e9,
                shear_modulus=22e9, straight_length=0.15, curved_length=0.0, precurvature=0.0)
    robot = Robot((tube,))
    mz = 2e-4
    m = models.build(robot, segments_per_tube=20)
    m.set_tip_wrench((0.0, 0.0, 0.0), (0.0, 0.0, mz))
    assert m.settle(STRICT).converged
    bb = m.backbone()
    twist = float(np.interp(tube.length, bb.s, bb.twist[0]))
    assert abs(twist / (mz * tube.length / tube.torsional_stiffness) - 1.0) < 0.01
