"""Two-tube closed form (paper eq. 30-47) and its agreement with the numeric shooting solver.

Reference numbers: README.md ("Solver numerics", Table 1 pair) and the paper's
Sections 4.2-4.3 and 5.1-5.2 (Table 2 pair, full and partial overlap).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from solver import presets, solve
from solver.closed_form import (
    a_parameter,
    bifurcation_number,
    eq44_integral,
    has_multiple_solutions,
    lhs_eq43,
    overlap_geometry,
    two_tube_closed_form,
)
from solver.tubes import Robot
from solver.units import DEG

L2 = 0.14  # Table 1: curved overlap = outer tube's curved length [m]

# Closed form vs numeric solver [rad]. The closed form is exact to ~1e-13 rad (brentq to machine
# precision, elliptic functions to ~1e-15); the solver integrates with RK4 at steps <= 2 mm, where
# sqrt(a) h = 0.027, so its global error is ~ (sqrt(a) h)^4 ~ 5e-7 rad at worst (measured 2e-8).
# A wrong model term, boundary condition or transmission length gives errors >= 1e-3 rad.
SOLVER_TOL = 1e-6


@pytest.fixture(scope="module")
def table1() -> Robot:
    return presets.get("table1").robot


@pytest.fixture(scope="module")
def table2():
    return presets.get("table2")


def _gauss(length: float, panels: int = 8, order: int = 24):
    """Gauss-Legendre nodes and weights on [0, length] (exact to ~1e-15 for these integrands)."""
    xg, wg = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, length, panels + 1)
    half = 0.5 * np.diff(edges)
    s = (edges[:-1, None] + half[:, None] * (xg + 1.0)).ravel()
    return s, (half[:, None] * wg).ravel()


# --------------------------------------------------------------------------------------------
# eq. 32, 45 and the Table 1 reference numbers
# --------------------------------------------------------------------------------------------
def test_a_parameter_table1(table1):
    a = a_parameter(table1)
    # README: a = 1.8428e-4 1/mm^2 to 4 significant figures -> half a unit in the 4th digit
    assert abs(a - 184.28) <= 0.005
    # eq. 31: with equal Poisson ratios (J = 2I, so EI / GJ = 1 + nu for both tubes)
    # a = kappa_1 kappa_2 (1 + nu): an independent route to eq. 32, equal to rounding (1e-12)
    nu = table1.tubes[0].poisson
    k1, k2 = (t.constant_precurvature[0] for t in table1.tubes)
    assert a == pytest.approx(k1 * k2 * (1.0 + nu), rel=1e-12)
    # README: L sqrt(a) = 1.9005 (4 decimals -> 5e-5)
    assert abs(bifurcation_number(table1, L2) - 1.9005) <= 5e-5
    assert has_multiple_solutions(table1, L2)


@pytest.mark.parametrize("theta0_deg, ref_deg", [(60.0, 18.129), (120.0, 40.628)])
def test_table1_single_roots(table1, theta0_deg, ref_deg):
    res = two_tube_closed_form(table1, theta0_deg * DEG)
    assert res.n_roots == 1  # below the fold region: a unique equilibrium
    # references printed to 3 decimals: rounding 5e-4 deg (plus 1e-4 deg margin)
    assert abs(res.theta_L[0] / DEG - ref_deg) <= 6e-4
    assert res.stable[0]
    assert res.overlap_length == L2  # default = the outer tube's curved length
    # boundary conditions: theta(0) = theta0 (eq. 43, to rounding) and theta'(L) = 0 (eq. 34)
    assert res.theta(0.0, 0) == pytest.approx(theta0_deg * DEG, abs=1e-12)
    assert res.theta_dot(L2, 0) == 0.0


def _continue(robot, theta0_path_deg):
    """Follow the equilibrium from theta0 = 0 (unique, theta = 0) by nearest-root continuation."""
    x = 0.0
    counts = []
    for t in theta0_path_deg:
        res = two_tube_closed_form(robot, t * DEG)
        x = float(res.theta_lifted[np.argmin(np.abs(res.theta_lifted - x))])
        counts.append(res.n_roots)
    return x, counts, res


def test_table1_170_by_continuation(table1):
    x, counts, res = _continue(table1, np.arange(0.0, 170.0 + 1e-9, 2.0))
    # README: 72.422 deg (3 decimals: 6e-4 deg as above)
    assert abs(x / DEG - 72.422) <= 6e-4
    # at 170 deg the other branch (reached by rotating the other way) also exists: 3 roots
    assert res.n_roots == 3
    assert counts[0] == 1
    assert res.stable[np.argmin(np.abs(res.theta_lifted - x))]


def test_table1_fold_and_snap(table1):
    # README: the branch followed from 0 ends at a fold at theta0 = 192.29 deg and the robot
    # snaps to theta(L) ~ 290.4 deg. 0.01 deg either side of the printed fold brackets it.
    below = two_tube_closed_form(table1, 192.28 * DEG)
    above = two_tube_closed_form(table1, 192.30 * DEG)
    assert below.n_roots == 3 and list(below.stable) == [True, False, True]
    assert above.n_roots == 1 and above.stable[0]
    # after the snap at 193 deg: README "about 290.4" (1 decimal -> 0.05 deg)
    after = two_tube_closed_form(table1, 193.0 * DEG)
    assert after.n_roots == 1
    assert abs(after.theta_L[0] / DEG - 290.4) <= 0.05


def test_table1_theta0_180(table1):
    res = two_tube_closed_form(table1, math.pi)
    # README: 84.07, 180, 275.93 deg (2 decimals -> 6e-3 deg). The paper's Fig. 4 prints 84.4 /
    # 275.6 from rounded inputs; we do not tune to it.
    assert res.n_roots == 3
    np.testing.assert_allclose(res.theta_L / DEG, [84.07, 180.0, 275.93], rtol=0, atol=6e-3)
    # the trivial root lies exactly on the scan grid and is returned exactly
    assert res.theta_L[1] == math.pi
    # symmetric about 180 deg (Section 4.3): exact up to brentq's tolerance (1e-13 rad)
    assert res.theta_L[0] + res.theta_L[2] == pytest.approx(2.0 * math.pi, abs=1e-12)
    assert list(res.stable) == [True, False, True]


def test_lifted_angles_and_trivial_roots(table1):
    # theta0 and theta0 + 2 pi are the same robot; theta(s) is returned unwrapped
    r1 = two_tube_closed_form(table1, -60.0 * DEG)
    r2 = two_tube_closed_form(table1, 300.0 * DEG)
    assert r1.theta_L[0] == pytest.approx(r2.theta_L[0], abs=1e-12)
    assert r1.theta_lifted[0] == pytest.approx(-18.129 * DEG, abs=6e-4 * DEG)  # 18.129 by symmetry
    assert r1.theta(0.0, 0) == pytest.approx(-60.0 * DEG, abs=1e-12)
    # theta0 = 0 (and 2 pi): the trivial untwisted root theta = 0, unique and stable
    for t0 in (0.0, 2.0 * math.pi):
        r = two_tube_closed_form(table1, t0)
        assert r.n_roots == 1 and r.theta_L[0] == 0.0 and r.stable[0]
        np.testing.assert_array_equal(r.theta_dot(np.linspace(0, L2, 5), 0), 0.0)
    # a tiny theta0 gives a tiny root (no spurious root at theta_L = 0)
    r = two_tube_closed_form(table1, 1e-9)
    assert r.n_roots == 1 and 0.0 < r.theta_L[0] < 1e-9


# --------------------------------------------------------------------------------------------
# the closed form solves the BVP; Jacobi field; stability against the energy
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("theta0_deg", [60.0, 170.0, 180.0])
def test_closed_form_satisfies_ode(table1, theta0_deg):
    res = two_tube_closed_form(table1, theta0_deg * DEG)
    a = res.a
    s = np.linspace(0.01, L2 - 0.01, 41)
    h = 1e-5  # central differences: truncation h^2 |theta'''| / 6 ~ 1e-10 * a^1.5 ~ 3e-7,
    # round-off 1e-16 * |theta'| / h ~ 1e-10: tolerances 1e-6 (theta') and 1e-6 * a (theta'')
    for i in range(res.n_roots):
        th = res.theta(s, i)
        dth = (res.theta(s + h, i) - res.theta(s - h, i)) / (2 * h)
        np.testing.assert_allclose(res.theta_dot(s, i), dth, rtol=0, atol=1e-6)
        ddth = (res.theta_dot(s + h, i) - res.theta_dot(s - h, i)) / (2 * h)
        np.testing.assert_allclose(ddth, a * np.sin(th), rtol=0, atol=1e-6 * a)  # eq. 33


def test_jacobi_field_matches_integrated_jacobi_equation(table1):
    res = two_tube_closed_form(table1, 170.0 * DEG)
    s_eval = np.linspace(0.0, L2, 29)
    for i in range(res.n_roots):

        def rhs(s, y, i=i):
            return [y[1], res.a * math.cos(float(res.theta(s, i))) * y[0]]

        sol = solve_ivp(rhs, (L2, 0.0), [1.0, 0.0], t_eval=s_eval[::-1], rtol=1e-12, atol=1e-13)
        eta, eta_dot = res.jacobi_field(s_eval, i)
        # finite-difference Jacobi field: error ~ h^2 = 1e-10 relative, |eta| <= cosh(1.9) ~ 3.4
        np.testing.assert_allclose(eta, sol.y[0][::-1], rtol=0, atol=1e-8)
        np.testing.assert_allclose(eta_dot, sol.y[1][::-1], rtol=0, atol=1e-8 * math.sqrt(res.a))


def _energy(a, s, w, th, thd):
    """theta-dependent energy / GJ_eff [1/m]: int theta'^2 / 2 + a (1 - cos theta) ds."""
    return float(w @ (0.5 * thd**2 + a * (1.0 - np.cos(th))))


def test_stability_against_energy(table1):
    """Stable roots are energy minima among admissible perturbations (v(0) = 0), the unstable
    trivial root is not, and the stability flag matches the sign of d theta(0) / d theta_L."""
    res = two_tube_closed_form(table1, math.pi)
    s, w = _gauss(L2)
    rng = np.random.default_rng(0)
    modes = [np.sin((2 * j - 1) * math.pi * s / (2 * L2)) for j in range(1, 5)]
    dmodes = [(2 * j - 1) * math.pi / (2 * L2) * np.cos((2 * j - 1) * math.pi * s / (2 * L2))
              for j in range(1, 5)]
    eps = 1e-3
    gj = table1.torsional_stiffness
    gj_eff = gj[0] * gj[1] / (gj[0] + gj[1])
    for i in range(res.n_roots):
        th, thd = res.theta(s, i), res.theta_dot(s, i)
        e0 = _energy(res.a, s, w, th, thd)
        # the result's energy [J] is GJ_eff times this functional (both quadratures ~1e-15)
        assert res.energy(i) == pytest.approx(gj_eff * e0, rel=1e-12)
        for _ in range(6):
            c = rng.normal(size=4)
            v = sum(ci * m for ci, m in zip(c, modes, strict=True))
            dv = sum(ci * m for ci, m in zip(c, dmodes, strict=True))
            # stationary: first variation int theta' v' + a sin(theta) v ds = [theta' v]_0^L = 0;
            # the integrand is O(a |v|) ~ 1e3, the quadrature exact to ~1e-13 of that
            first = float(w @ (thd * dv + res.a * np.sin(th) * v))
            assert abs(first) < 1e-9
            if res.stable[i]:  # a strict minimum: the energy rises both ways
                ep = _energy(res.a, s, w, th + eps * v, thd + eps * dv)
                em = _energy(res.a, s, w, th - eps * v, thd - eps * dv)
                assert ep > e0 and em > e0
        # the lowest mode of the trivial root: second variation (pi/2L)^2 - a < 0 (L sqrt a > pi/2)
        if not res.stable[i]:
            v, dv = modes[0], dmodes[0]
            ep = _energy(res.a, s, w, th + eps * v, thd + eps * dv)
            assert ep < e0
    # stable roots have the lower energy, and their lhs of eq. 43 decreases through the root
    # (d theta(0) / d theta_L > 0; sufficient alone here because L sqrt(a) < 3 pi / 2)
    e = np.array([res.energy(i) for i in range(3)])
    assert e[0] < e[1] and e[2] < e[1] and e[0] == pytest.approx(e[2], rel=1e-12)
    np.testing.assert_array_equal(res.slope < 0.0, res.stable)


# --------------------------------------------------------------------------------------------
# closed form vs the numeric shooting solver
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("theta0_deg", [60.0, 120.0, 170.0, 180.0])
def test_table1_against_numeric_solver(table1, theta0_deg):
    t0 = theta0_deg * DEG
    cf = two_tube_closed_form(table1, t0)
    rot = [-t0, 0.0]
    for i in range(cf.n_roots):  # every root, stable or not (Newton converges from a close guess)
        num = solve(table1, rot, [0.0, 0.0], guess=[0.0, cf.theta_L[i]])
        assert num.success, num.message
        nodes = num.s <= L2 + 1e-12
        th_num = num.twist[1, nodes] - num.twist[0, nodes]
        assert np.max(np.abs(th_num - cf.theta(num.s[nodes], i))) <= SOLVER_TOL
        assert num.s[num.tip_index[1]] == pytest.approx(L2, abs=1e-12)
        # absolute twists too (the torque-free common mode, psi_i(0) = alpha_i)
        psi = cf.twists(num.s[nodes], i, rot)
        assert np.max(np.abs(num.twist[:, nodes] - psi)) <= SOLVER_TOL
        assert num.stable == bool(cf.stable[i])


def test_overlap_geometry_table2(table2):
    # Section 5.2 full overlap: l1 = 10 mm (tube curved, wire straight), l2 = 82.3 mm; the
    # wire is straight up to s = 10 mm (D_1 = 218.5 mm, its straight length), the tube's twist is
    # linear over its 93.5 mm transmission plus l1 (D_2 = 103.5 mm). Lengths to 1e-12 m.
    L, (d1, d2) = overlap_geometry(table2.robot, table2.beta("full"))
    assert L == pytest.approx(0.0823, abs=1e-12)
    assert d1 == pytest.approx(0.010 + 0.2085, abs=1e-12)
    assert d2 == pytest.approx(0.010 + 0.0935, abs=1e-12)
    # partial overlap: l1 = 48 mm, l2 = 44.3 mm
    L, (d1, d2) = overlap_geometry(table2.robot, table2.beta("partial"))
    assert L == pytest.approx(0.0443, abs=1e-12)
    assert d1 == pytest.approx(0.2185, abs=1e-12)
    assert d2 == pytest.approx(0.048 + 0.0935, abs=1e-12)


@pytest.mark.parametrize(
    "which, theta_in_deg",
    [("full", 0.0), ("full", 100.0), ("full", 200.0), ("full", 280.0), ("partial", 200.0)],
)
def test_table2_transmissions_against_numeric_solver(table2, which, theta_in_deg):
    robot, beta = table2.robot, table2.beta(which)
    L, D = overlap_geometry(robot, beta)
    t0 = theta_in_deg * DEG
    rot = [-t0, 0.0]
    cf = two_tube_closed_form(robot, t0, overlap_length=L, transmission_lengths=D)
    assert cf.n_roots >= 1
    for i in range(cf.n_roots):
        guess = cf.twists(L, i, rot)[:, 0]  # distal angles (the wire beyond is torque-free)
        num = solve(robot, rot, beta, guess=guess)
        assert num.success, num.message
        s_c = num.s[num.tip_index[1]] - L  # start of the both-curved link in solver coordinates
        assert s_c == pytest.approx(D[0] + beta[0], abs=1e-12)
        assert abs(num.theta_tip - cf.theta(L, i)) <= SOLVER_TOL
        nodes = (num.s >= s_c - 1e-12) & (num.s <= num.s[num.tip_index[1]] + 1e-12)
        th_num = num.twist[1, nodes] - num.twist[0, nodes]
        assert np.max(np.abs(th_num - cf.theta(num.s[nodes] - s_c, i))) <= SOLVER_TOL
        assert num.stable == bool(cf.stable[i])


def test_eq46_printed_sign_disagrees_with_solver(table2):
    """The paper prints eq. 46 with (theta_0 - alpha_1 + alpha_2); with theta_0 = alpha_2 - alpha_1
    that is the problem for -theta_in. Its equilibria differ from the solver's by > 0.1 rad,
    while the consistent sign (used by two_tube_closed_form) agrees to 1e-6 rad (test above)."""
    robot, beta = table2.robot, table2.beta("full")
    L, D = overlap_geometry(robot, beta)
    t0 = 100.0 * DEG
    printed = two_tube_closed_form(robot, -t0, overlap_length=L, transmission_lengths=D)
    good = two_tube_closed_form(robot, t0, overlap_length=L, transmission_lengths=D)
    num = solve(robot, [-t0, 0.0], beta, guess=good.twists(L, 0, [-t0, 0.0])[:, 0])
    th_tip = num.theta_tip
    assert abs(th_tip - good.theta(L, 0)) <= SOLVER_TOL
    assert np.min(np.abs(printed.theta_lifted - th_tip)) > 0.1


def test_solver_energy_matches_closed_form(table1):
    # E_solver = E_closed + EI_eff (kappa_1 - kappa_2)^2 L / 2 (configuration independent; the
    # wire-only part is stress-free). Energy differences between roots must then agree; with
    # a fourth-order quadrature at h = 2 mm the error would be ~1e-9 J, so 1e-7 J.
    res = two_tube_closed_form(table1, math.pi)
    diffs = []
    for i in range(res.n_roots):
        num = solve(table1, [-math.pi, 0.0], [0.0, 0.0], guess=[0.0, res.theta_L[i]])
        diffs.append(num.energy - res.energy(i))
    assert np.ptp(diffs) <= 1e-7


# --------------------------------------------------------------------------------------------
# eq. 44-45: bifurcation criterion, Fig. 4 and Fig. 5
# --------------------------------------------------------------------------------------------
def test_bifurcation_criterion(table1):
    rs = math.sqrt(a_parameter(table1))
    grid = np.concatenate([np.arange(0.0, 360.0, 7.5), [179.9, 180.0, 180.1, -90.0, 450.0]])
    for factor in (0.5, 0.99):  # L sqrt(a) < pi / 2: exactly one (stable) root for every theta0
        L = factor * 0.5 * math.pi / rs
        assert not has_multiple_solutions(table1, L)
        for t in grid:
            res = two_tube_closed_form(table1, t * DEG, overlap_length=L)
            assert res.n_roots == 1, (factor, t)
            assert res.stable[0]
    for L in (1.01 * 0.5 * math.pi / rs, L2):  # L sqrt(a) > pi / 2: three roots at 180 deg
        assert has_multiple_solutions(table1, L)
        res = two_tube_closed_form(table1, math.pi, overlap_length=L)
        assert res.n_roots == 3
        assert list(res.stable) == [True, False, True]
        # eq. 39 / 44: the non-trivial roots satisfy L sqrt(a) = K(k) (to brentq accuracy)
        for i in (0, 2):
            assert eq44_integral(res.theta_L[i]) == pytest.approx(L * rs, rel=1e-10)


def test_eq44_lower_bound():
    th = np.linspace(0.0, 2.0 * math.pi, 721)
    th = th[np.abs(th - math.pi) > 1e-9]
    val = eq44_integral(th)
    assert np.all(val > 0.5 * math.pi)  # eq. 44 (strict for theta_L != pi; inf at 0 and 2 pi)
    assert np.isinf(val[0]) and np.isinf(val[-1])
    assert eq44_integral(math.pi) == 0.0  # "zero by definition" (Section 4.3)
    # ... although its limit is pi / 2: K(k) = pi/2 (1 + k^2/4 + ...), k = 1e-4 -> 4e-9 rad
    assert eq44_integral(math.pi + 2e-4) == pytest.approx(0.5 * math.pi, abs=1e-8)


def test_lhs_eq43_fig4(table1):
    res = two_tube_closed_form(table1, math.pi)
    x = np.linspace(0.0, 2.0 * math.pi, 1001)[:-1]
    lhs = lhs_eq43(table1, x, math.pi)
    assert lhs.shape == x.shape
    assert lhs[0] == pytest.approx(math.pi, abs=1e-12)  # theta_L = 0: theta = 0 everywhere
    # zero at the roots (the closed form maps the roots back to theta0 to rounding, 1e-12)
    np.testing.assert_allclose(lhs_eq43(table1, res.theta_L, math.pi), 0.0, atol=1e-12)
    # Fig. 4: three sign changes, +,-,+,- between them (a stable root is a downward crossing)
    sign_changes = np.nonzero(np.diff(np.sign(lhs)))[0]
    assert sign_changes.size == 3 or (sign_changes.size == 4 and np.any(lhs == 0.0))
    assert lhs[x < res.theta_L[0]].min() > 0 and lhs[(x > res.theta_L[0]) & (x < math.pi)].max() < 0
    assert lhs[(x > math.pi) & (x < res.theta_L[2])].min() > 0 and lhs[x > res.theta_L[2]].max() < 0


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------
def test_bad_input(table1):
    three = presets.get("three_tube").robot
    with pytest.raises(ValueError, match="exactly 2 tubes"):
        a_parameter(three)
    with pytest.raises(ValueError, match="exactly 2 tubes"):
        two_tube_closed_form(three, 1.0)
    wire, tube = table1.tubes
    variable = Robot((wire.with_(precurvature=lambda t: (13.8 + t, 0.0)), tube))
    with pytest.raises(ValueError, match="variable precurvature"):
        a_parameter(variable)
    skew = Robot((wire.with_(precurvature=(13.8, 1.0)), tube))
    with pytest.raises(ValueError, match=r"uy = uz = 0"):
        two_tube_closed_form(skew, 1.0)
    straight = Robot((wire.with_(precurvature=0.0), tube))
    with pytest.raises(ValueError, match="kappa_1 kappa_2 > 0"):
        a_parameter(straight)
    for bad in (math.nan, math.inf, -math.inf, "x", None):
        with pytest.raises(ValueError, match="theta0 must be a finite angle"):
            two_tube_closed_form(table1, bad)
    for bad_len in (0.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="overlap_length"):
            two_tube_closed_form(table1, 1.0, overlap_length=bad_len)
        with pytest.raises(ValueError, match="overlap_length"):
            bifurcation_number(table1, bad_len)
    for bad_d in ((-0.1, 0.1), (0.1,), (0.1, math.nan)):
        with pytest.raises(ValueError, match="transmission_lengths"):
            two_tube_closed_form(table1, 1.0, transmission_lengths=bad_d)
    with pytest.raises(ValueError, match="n_scan"):
        two_tube_closed_form(table1, 1.0, n_scan=3)
    with pytest.raises(ValueError, match="finite"):
        lhs_eq43(table1, [0.0, math.nan], 1.0)
    res = two_tube_closed_form(table1, 1.0)
    with pytest.raises(ValueError, match="overlap"):
        res.theta(L2 + 1e-3, 0)
    with pytest.raises(IndexError):
        res.theta(0.0, res.n_roots)
    with pytest.raises(ValueError, match="theta0"):
        res.twists(0.0, 0, [0.0, 2.0])
    with pytest.raises(ValueError, match="do not overlap"):
        overlap_geometry(table1, [0.0, -0.14])
