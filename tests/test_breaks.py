"""Precurvature breakpoints (``Tube.precurvature_breaks``, ``solver.piecewise_precurvature``).

RK4 and the fourth-order Magnus method need the precurvature smooth on every step: a step that
straddles a jump has an O(h) local error, so a robot whose curvature stops inside a tube converges
at first order unless the jump is a grid node. The tests below use the ``s_curve`` preset (the
Nitinol wire's curvature stops 11.5 mm before its tip; Till et al., T-RO 2020) and measure the
order with and without the break node.
"""

from __future__ import annotations

import numpy as np
import pytest
from _breaks import without_breaks

from solver import (
    PiecewisePrecurvature,
    Tube,
    follow,
    piecewise_precurvature,
    presets,
    solve,
)
from solver.problem import build_problem
from solver.units import DEG


def _tube(**kw):
    base = dict(outer_diameter=1e-3, inner_diameter=0.0, youngs_modulus=60e9, poisson_ratio=0.3,
                straight_length=0.05, curved_length=0.1, precurvature=lambda t: (10.0, 0.0))
    base.update(kw)
    return Tube(**base)


# ---- validation ------------------------------------------------------------------------------
@pytest.mark.parametrize("breaks, match", [
    ((0.05, 0.02), "sorted"), ((0.02, 0.02), "distinct"), ((-0.01,), r"\[0, 0.1\]"),
    ((0.2,), r"\[0, 0.1\]"), ((float("nan"),), "finite"), ("0.1", "sequence"),
    ((None,), "numbers")])
def test_breaks_validated(breaks, match):
    with pytest.raises(ValueError, match=match):
        _tube(precurvature_breaks=breaks)


def test_breaks_need_a_callable_and_pieces_must_fill_the_curved_part():
    with pytest.raises(ValueError, match="only for a callable"):
        _tube(precurvature=10.0, precurvature_breaks=(0.05,))
    with pytest.raises(ValueError, match="add up to"):
        _tube(precurvature=piecewise_precurvature((0.04, 10.0), (0.05, 0.0)))
    for bad, match in [(((0.0, 1.0),), "length"), (((0.1, (1.0, 2.0, 3.0, 4.0)),), "2- or 3"),
                       (((0.1, float("inf")),), "finite"), (("x",), "pair"), ((), "at least")]:
        with pytest.raises(ValueError, match=match):
            piecewise_precurvature(*bad)
    with pytest.raises(ValueError, match="outside its pieces"):
        piecewise_precurvature((0.1, 1.0))(0.2)


def test_piecewise_values_breaks_and_merge():
    u = piecewise_precurvature((0.03, 10.0), (0.02, lambda t: (5.0 + 100.0 * t, 1.0)),
                               (0.05, (0.0, 0.0, 2.0)))
    assert isinstance(u, PiecewisePrecurvature)
    assert u.breaks == pytest.approx((0.03, 0.05)) and u.length == pytest.approx(0.1)
    np.testing.assert_allclose(u(0.01), (10.0, 0.0, 0.0))
    np.testing.assert_allclose(u(0.04), (6.0, 1.0, 0.0))  # local coordinate of the piece: 0.01
    np.testing.assert_allclose(u(0.07), (0.0, 0.0, 2.0))
    t = np.array([0.0, 0.01, 0.04, 0.07, 0.1])
    np.testing.assert_allclose(u.evaluate(t), [u(x) for x in t])
    tube = _tube(precurvature=u, precurvature_breaks=(0.01, 0.05))
    # the callable's own breaks are merged with the declared ones, and kept by with_()
    assert tube.precurvature_breaks == pytest.approx((0.01, 0.03, 0.05))
    assert tube.with_(youngs_modulus=50e9).precurvature_breaks == tube.precurvature_breaks
    scaled = tube.with_(precurvature=lambda x: [2 * v for v in u(x)])
    assert scaled.precurvature_breaks == tube.precurvature_breaks
    assert tube.with_(precurvature=3.0).precurvature_breaks == ()


def test_every_break_is_a_grid_node():
    p = presets.get("s_curve")
    prob = build_problem(p.robot, [0.3, 0.0], p.beta())
    wire = p.robot.tubes[0]
    s_break = p.beta()[0] + wire.straight_length + wire.precurvature_breaks[0]
    assert np.min(np.abs(prob.s - s_break)) < 1e-15
    plain = build_problem(without_breaks(p.robot), [0.3, 0.0], p.beta())
    assert np.min(np.abs(plain.s - s_break)) > 1e-5
    # the steps on either side see their own side of the jump (one-sided samples)
    k = int(np.argmin(np.abs(prob.s - s_break)))
    assert np.all(prob.ustar[k - 1, :, 0, 0] == 37.12) and np.all(prob.ustar[k, :, 0, 0] == 0.0)


# ---- convergence order -----------------------------------------------------------------------
def _tip_errors(robot, rot, beta, steps, ref):
    out = []
    for h in steps:
        r = solve(robot, rot, beta, max_step=h)
        assert r.success, r.message
        out.append(float(np.linalg.norm(r.tip_position - ref.tip_position)))
    return np.array(out)


def test_fourth_order_restored_by_the_break_node():
    """Tip error against a fine reference (h = 0.125 mm) on the S-curve robot at theta0 = 150 deg
    (mutually stressed, lower branch). With the break node: 2.0e-10, 1.2e-11, 8.7e-13 m at
    h = 4, 2, 1 mm, 16x per halving (order 4; >= 3.5 asserted). Without it the error depends on
    where the jump falls inside its step (2.2e-5, 3.8e-6, 8.3e-6 m; 1.6e-6 at 0.5 mm): an O(h)
    envelope, 1e4-1e7 times larger (>= 1e3 asserted, and no fourth-order fall over 4 -> 1 mm)."""
    p = presets.get("s_curve")
    rot, beta = [-150 * DEG, 0.0], p.beta()
    ref = solve(p.robot, rot, beta, max_step=1.25e-4)
    assert ref.success, ref.message
    steps = (4e-3, 2e-3, 1e-3)
    e_brk = _tip_errors(p.robot, rot, beta, steps, ref)
    e_old = _tip_errors(without_breaks(p.robot), rot, beta, steps, ref)
    order_brk = np.log2(e_brk[:-1] / e_brk[1:])
    assert np.all(order_brk > 3.5), (e_brk, order_brk)
    assert np.all(e_old > 1e3 * e_brk), (e_old, e_brk)
    assert e_old[-1] > e_old[0] / 16.0, e_old


def _fold_deg(robot, beta, **kw):
    rot = np.array([[-150 * DEG, 0.0], [-230 * DEG, 0.0]])
    res = follow(robot, (rot, np.tile(beta, (2, 1))), **kw)
    assert res.success and len(res.snaps) == 1, res.message
    sn = res.snaps[0]
    return (sn.rotations[1] - sn.rotations[0]) / DEG


def test_s_curve_fold_at_default_settings():
    """The fold of the S-curve robot at default settings lies within 0.05 deg (the accuracy
    target) of a fine-step reference, and the reference within 0.01 deg of the source's
    static model (204.708 deg, Till et al.'s code at fine steps)."""
    p = presets.get("s_curve")
    default = _fold_deg(p.robot, p.beta())
    fine = _fold_deg(p.robot, p.beta(), max_step=2.5e-4)
    assert abs(default - fine) < 0.05, (default, fine)
    assert abs(fine - 204.708) < 0.01, fine
