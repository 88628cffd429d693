"""MuJoCo rod models (both backends): precurvature breaks and pieces shorter than one segment.

The S-curve preset (Till et al., T-RO 2020) has both: the wire's precurvature stops 11.5 mm
before its tip (a break inside the curved part) and the wire's tip piece beyond the steel tube
is 2 mm long (shorter than one segment below N = 28). Runs under whichever backend the installed
MuJoCo has (flex on MuJoCo 4 in ``.venv``, cable on 3.17 in ``.venv317``).

Tolerances: the layout is second order, errors ~ C h^2. Measured on the S-curve at
theta0 = 120 deg (flex / cable): max backbone error 33.5 / 32.7 um at N = 10 (h = 5.5 mm),
2.1 / 2.0 um at N = 40, i.e. C = 1.1 m^-1 at every N from 10 to 40 (2.0 asserted); theta at the
tube's tip 0.150 / 0.047 deg at N = 10, 0.0121 / 0.0044 deg at N = 40 (C <= 6400 deg m^-2;
1e4 asserted). Table 2, full overlap (2.7 mm tip piece): 95 / 94 um at N = 10, 5.4 / 5.3 um at
N = 40 (C = 1.05-1.12 m^-1; 2.0 asserted).
"""

from __future__ import annotations

import numpy as np
import pytest
from _breaks import without_breaks

import models
from models import grid
from solver import presets, solve
from solver.units import DEG

BACKENDS = models.available_backends()
pytestmark = pytest.mark.skipif(not BACKENDS, reason="no MuJoCo rod backend installed")


def _settled(robot, beta, n, theta0, step=30.0, backend=None):
    m = models.build(robot, segments_per_tube=n, translations=beta, backend=backend)
    for x in np.arange(step, theta0 + 1e-9, step):
        m.set_actuation([-x * DEG, 0.0], beta)
        res = m.settle()
    assert res.converged, res.message
    return m


def test_cell_average_is_exact_across_a_break():
    """A cell that holds the wire's break gets the exact mean of the step in its precurvature
    (split at the break, Gauss on each piece), not a 4-point Gauss value across the jump."""
    p = presets.get("s_curve")
    wire, beta = p.robot.tubes[0], float(p.beta()[0])
    g = grid.make_grid(float(beta + wire.length), 40)
    s_break = beta + wire.straight_length + wire.precurvature_breaks[0]
    j = int(s_break // g.h)  # the cell [j h, (j + 1) h] holds the break
    assert j * g.h < s_break < (j + 1) * g.h
    u = grid.rest_curvature(g, wire, beta)
    exact = 37.12 * (s_break - j * g.h) / g.h
    assert abs(u[j, 0] - exact) < 1e-12 * 37.12
    plain = grid.rest_curvature(g, without_breaks(p.robot).tubes[0], beta)
    assert abs(plain[j, 0] - exact) > 1e-2 * 37.12  # what the unsplit average gets wrong


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("n", [10, 13])
def test_short_tip_piece_at_ten_segments(backend, n):
    """The S-curve robot builds and is second order at any N >= 10 although its 2 mm tip piece
    (and the 5.2 mm section between the two straight/curved transitions) is shorter than one
    segment (models.build used to refuse N < 28)."""
    p = presets.get("s_curve")
    m = _settled(p.robot, p.beta(), n, 120.0, backend=backend)
    h = m.grid.h
    c = models.compare(m.backbone(), solve(p.robot, [-120 * DEG, 0.0], p.beta(), max_step=5e-4))
    assert c.max_position_error <= 2.0 * h ** 2, (c, h)
    assert c.theta_tip_error / DEG <= 1e4 * h ** 2, (c, h)


@pytest.mark.parametrize("backend", BACKENDS)
def test_table2_full_overlap_at_ten_segments(backend):
    p = presets.get("table2")
    beta = p.beta("full")
    m = _settled(p.robot, beta, 10, 90.0, backend=backend)
    c = models.compare(m.backbone(), solve(p.robot, [-90 * DEG, 0.0], beta))
    assert c.tip_error <= 2.0 * m.grid.h ** 2, (c, m.grid.h)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_second_order_restored_by_splitting_at_breaks(backend):
    """theta at the tube's tip, S-curve at theta0 = 120 deg, N = 20 / 40: with the cells split at
    the break the error falls 3.6x (flex: 0.043 -> 0.0121 deg, order 1.83) / 3.8x (cable:
    0.0167 -> 0.0044 deg, order 1.93) per halving (order >= 1.7 asserted); without the split it
    is first order and at N = 40 still 0.26 deg (flex), > 5x the split error."""
    p = presets.get("s_curve")
    ref = solve(p.robot, [-120 * DEG, 0.0], p.beta(), max_step=5e-4)
    errs = []
    for n in (20, 40):
        m = _settled(p.robot, p.beta(), n, 120.0, step=20.0, backend=backend)
        errs.append(models.compare(m.backbone(), ref).theta_tip_error)
    errs = np.array(errs)
    order = np.log2(errs[:-1] / errs[1:])
    assert np.all(order >= 1.7), (errs / DEG, order)
    old = _settled(without_breaks(p.robot), p.beta(), 40, 120.0, step=20.0, backend=backend)
    e_old = models.compare(old.backbone(), ref).theta_tip_error
    assert e_old > 5 * errs[-1], (e_old / DEG, errs / DEG)


def _model_fold_deg(robot, beta, n, backend):
    """theta0 at which the quasi-static model snaps (bisection on settled states; 0.002 deg)."""
    m = models.build(robot, segments_per_tube=n, translations=beta, backend=backend)
    for x in np.arange(10.0, 200.0 + 1e-9, 10.0):
        m.set_actuation([-x * DEG, 0.0])
        m.settle()
    lo, hi = 200.0, 209.0
    state = m.get_state()
    while hi - lo > 2e-3:
        mid = 0.5 * (lo + hi)
        m.set_state(state)
        m.set_actuation([-mid * DEG, 0.0])
        m.settle(models.SettleOptions(max_steps=6000))
        psi = m.psi_at_tips()
        if psi[1] - psi[0] > 210 * DEG:  # landed on the upper branch (theta ~ 297 deg): snapped
            hi = mid
        else:
            lo, state = mid, m.get_state()
    return 0.5 * (lo + hi)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_s_curve_model_fold_with_breaks(backend):
    """Driven quasi-statically, the 40-segment model snaps within 0.05 deg of the solver's fold
    (204.708 deg; flex measured 204.716) with the cells split at the break, and > 0.3 deg early
    without (flex: 204.14)."""
    p = presets.get("s_curve")
    fold = _model_fold_deg(p.robot, p.beta(), 40, backend)
    assert abs(fold - 204.708) < 0.05, fold
    old = _model_fold_deg(without_breaks(p.robot), p.beta(), 40, backend)
    assert old < 204.708 - 0.3, old
