"""Cross-check of the solver against an independent scipy implementation of the same BVP.

workbench/scipy_reference.py re-derives the torsion model from the paper (eq. 6, 7, 18, 23-29, 46)
and solves it two ways -- ``scipy.integrate.solve_bvp`` on a multi-point (section-by-section)
formulation, and forward shooting with ``solve_ivp`` (DOP853) + ``scipy.optimize.root`` on
tau_i(0) -- without importing solver._kernels (only the Tube / Robot inputs are read).

Tolerance on the tip (and on the whole backbone): 1e-6 m. Error budget:

* the solver integrates with RK4 + 4th-order Magnus at its default step min(4 mm, 0.1 /
  kappa_max) = 4 mm for these robots: its tip error is at most 6e-9 m here (Table 1 at 170 deg,
  against the solver at max_step = 1.25e-4 m; below 1e-7 m in general, see
  tests/test_solver_core.py::test_tip_converges_at_fourth_order and benchmarks/solver.md);
* the references integrate with DOP853 at rtol = 1e-12 (shooting) or collocation at tol = 1e-9
  (solve_bvp): < 1e-9 m (both references agree with each other to < 1e-8 m, checked below);
* Newton (1e-10 rad) and hybr (|tau(tip)| < 1e-10 1/m) residuals: < 1e-10 m.

So 1e-6 m is a 10x margin over the sum, while any error in the formulation (a sign in the torque
equation, a wrong transmission length or offset, a misplaced section boundary) moves the tip by
>= 1e-4 m on these robots (e.g. the printed sign of eq. 46 changes theta by > 0.1 rad). The
measured agreement is 3e-12 to 6e-9 m, and it is the solver's own discretisation error (the two
references agree with each other to ~1e-14 m on Table 1).

Branches: where several stable equilibria exist (Table 1 near 180 deg, Table 2 full overlap at 200
and 280 deg) the reference follows the equilibrium from the aligned configuration by continuation
(the paper's recipe, Section 4.3) and the solver is started from the reference's distal angles;
the solver's default choice is also checked by starting the reference from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from solver import presets, solve
from solver.units import DEG
from workbench.scipy_reference import (
    reference_continuation,
    reference_solve,
    sample_translations,
    tube_constants,
)

TIP_TOL = 1e-6  # [m], see the module docstring
REF_REF_TOL = 1e-8  # [m] between the two scipy methods
METHODS = ("bvp", "shoot")


def _compare(res, ref, tol=TIP_TOL):
    assert res.success, res.message
    assert ref.success, ref.message
    err_tip = float(np.linalg.norm(res.tip_position - ref.tip_position))
    err_shape = float(np.max(np.abs(res.positions - ref.positions)))
    assert err_tip < tol, (err_tip, res.tip_position, ref.tip_position)
    assert err_shape < tol, err_shape
    return err_tip


def test_stiffness_from_inputs():
    # the reference computes EI, GJ itself; the solver's values must be the same annulus formulas
    for name in presets.NAMES:
        robot = presets.get(name).robot
        ei, gj = np.array([tube_constants(t) for t in robot.tubes]).T
        np.testing.assert_allclose(robot.bending_stiffness, ei, rtol=1e-14)
        np.testing.assert_allclose(robot.torsional_stiffness, gj, rtol=1e-14)


@pytest.mark.parametrize("theta0, theta_L", [(60, 18.129), (120, 40.628), (170, 72.422)])
def test_table1(theta0, theta_L):
    robot = presets.get("table1").robot
    rot = [-theta0 * DEG, 0.0]
    # the solver with the stable-branch guess of tests/test_solver_core.py; the references pick
    # the branch on their own, by continuation from theta0 = 0
    res = solve(robot, rot, guess=[0.0, 0.5 * theta0 * DEG])
    refs = {m: reference_continuation(robot, rot, method=m, steps=6 if m == "bvp" else 4,
                                      s_eval=res.s) for m in METHODS}
    for ref in refs.values():
        _compare(res, ref)
        i = res.tip_index[1]
        assert abs((ref.twist[1, i] - ref.twist[0, i]) / DEG - theta_L) < 1e-3
    d = np.linalg.norm(refs["bvp"].tip_position - refs["shoot"].tip_position)
    assert d < REF_REF_TOL


# (overlap, input angle theta_in = alpha_2 - alpha_1 [deg], branch selection)
TABLE2 = [("full", 0, "cont"), ("full", 100, "cont"), ("full", 200, "cont"),
          ("full", 280, "cont"), ("partial", 100, "cont"), ("partial", 200, "cont"),
          # beyond the fold of the continued branch: the single equilibrium, torsion-free start
          ("partial", 280, "free")]


@pytest.mark.parametrize("which, theta_in, how", TABLE2)
def test_table2(which, theta_in, how):
    p = presets.get("table2")
    robot, beta = p.robot, p.beta(which)
    rot = [-theta_in * DEG, 0.0]
    for m in METHODS:
        if how == "cont":
            ref = reference_continuation(robot, rot, beta, method=m, steps=8)
        else:
            ref = reference_solve(robot, rot, beta, method=m)
        assert ref.success, ref.message
        res = solve(robot, rot, beta, guess=ref.distal_angles)
        _compare(res, reference_solve(robot, rot, beta, method=m, tau0_guess=ref.tau0,
                                      s_eval=res.s))
        assert np.max(np.abs(res.distal_angles - ref.distal_angles)) < 1e-6


@pytest.mark.parametrize("which, theta_in", [("full", 280), ("partial", 200)])
def test_table2_solver_default_is_an_equilibrium(which, theta_in):
    """With two stable equilibria, the solver's default pick must be one of the reference's."""
    p = presets.get("table2")
    robot, beta = p.robot, p.beta(which)
    rot = [-theta_in * DEG, 0.0]
    res = solve(robot, rot, beta)
    assert res.success and res.stable
    tau0 = res.torsion[:, 0] / robot.torsional_stiffness  # start the references from it
    for m in METHODS:
        _compare(res, reference_solve(robot, rot, beta, method=m, tau0_guess=tau0, s_eval=res.s))


def test_three_tube_random_actuations():
    p = presets.get("three_tube")
    rng = np.random.default_rng(20100)
    betas = sample_translations(p.robot, rng, 4)
    alphas = rng.uniform(-np.pi, np.pi, (4, 3))
    for a, b in zip(alphas, betas, strict=True):
        res = solve(p.robot, a, b)
        tips = []
        for m in METHODS:
            ref = reference_solve(p.robot, a, b, method=m, s_eval=res.s)  # torsion-free start
            _compare(res, ref)
            np.testing.assert_allclose(res.twist, ref.twist, atol=1e-6, rtol=0)
            tips.append(ref.tip_position)
        assert np.linalg.norm(tips[0] - tips[1]) < REF_REF_TOL


def test_sampled_translations_are_valid():
    from solver import validate_actuation

    p = presets.get("three_tube")
    b = sample_translations(p.robot, np.random.default_rng(0), 200)
    for row in b:
        validate_actuation(p.robot, np.zeros(3), row)
    # the sample covers the set: every tube both deep and shallow
    L = p.robot.lengths
    assert np.all(b.min(axis=0) < -0.5 * np.minimum(L, 0.1))
    assert np.all(b.max(axis=0) > -0.03)


def test_variable_3d_precurvature_with_translation():
    """Callable 3D precurvatures (with built-in twist uz, curved parts partly held behind the
    exit, so the proximal offsets include the integral of u*_z) on three tubes."""
    from solver import Robot, Tube

    def tube(pc, straight, curved, od, idia, e=60e9):
        return Tube(outer_diameter=od, inner_diameter=idia, youngs_modulus=e, poisson_ratio=0.33,
                    straight_length=straight, curved_length=curved, precurvature=pc)

    robot = Robot((
        tube(lambda t: (10.0 + 60.0 * t, 3.0 * np.sin(40.0 * t), 4.0), 0.05, 0.1, 0.8e-3, 0.5e-3),
        tube(lambda t: (8.0 * np.cos(15.0 * t), 1.0), 0.03, 0.08, 1.3e-3, 0.95e-3, 50e9),
        tube((4.0, 0.0, -2.0), 0.02, 0.04, 1.9e-3, 1.5e-3),
    ))
    for a, b in (([0.3, 2.0, -1.0], [-0.06, -0.04, -0.03]),
                 ([1.0, -2.0, 0.5], [-0.03, -0.025, -0.02])):
        res = solve(robot, a, b)
        tips = [_compare(res, reference_solve(robot, a, b, method=m, s_eval=res.s))
                for m in METHODS]
        assert max(tips) < TIP_TOL
