"""Variable and three-dimensional precurvature (paper Sections 2.4, 3.1 and 4: omega*_i(s) general).

Discretisation: the solver integrates the twist with RK4 and the pose with a fourth-order Magnus
method on SE(3), the precurvature sampled at the start, middle and end of every step (steps
<= max_step; the default is min(4 mm, 0.1 / kappa_max)). For a smooth precurvature the pose error
is O(h^4): measured on the cases below 6e-11 m (clothoid) and 3e-10 m (helix, |omega| = 23 1/m) at
h = 2 mm, 1e-9 and 4.5e-9 m at h = 4 mm, falling 16x per halving. The closed-form comparisons
therefore run at h = 4 mm and 2 mm, require 1e-9 m at 2 mm (3-15x margin) and the fourth-order
decrease between the two; identities that involve no discretisation difference (the same
arithmetic reached two ways) use 1e-12 m or exact equality.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.special import fresnel

from solver import Robot, Tube, presets, solve, solve_batch

POSE_TOL = 1e-9  # [m] closed form vs solver at the default step, see the module docstring


def _tube(pc, straight=0.0, curved=0.1, od=1.0e-3, idia=0.6e-3, e=60e9, nu=0.33):
    return Tube(outer_diameter=od, inner_diameter=idia, youngs_modulus=e, poisson_ratio=nu,
                straight_length=straight, curved_length=curved, precurvature=pc)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


# ---------------------------------------------------------------------------------------------
# (a) clothoid: kappa(t) = c t about material x
# ---------------------------------------------------------------------------------------------
def _clothoid(s, c):
    """Planar clothoid in the y-z plane bending towards -y (kappa about +x): angle c s^2 / 2."""
    k = np.sqrt(np.pi / c)
    S, C = fresnel(s / k)
    return np.stack([np.zeros_like(s), -k * S, k * C], axis=1)


@pytest.mark.parametrize("alpha, beta, straight", [(0.0, 0.0, 0.0), (0.8, -0.02, 0.05)])
def test_clothoid(alpha, beta, straight):
    c = 100.0  # [1/m^2]: curvature 0 -> 10 1/m over 0.1 m
    robot = Robot((_tube(lambda t: (c * t, 0.0), straight=straight),))
    errs = []
    for h in (4e-3, 2e-3):
        res = solve(robot, [alpha], [beta], max_step=h)
        assert res.success, res.message
        # straight part beyond the exit, then the clothoid; the base rotation turns it about z
        s0 = beta + straight
        s = res.s
        loc = np.where(s[:, None] <= s0, np.stack([0 * s, 0 * s, s], 1),
                       _clothoid(np.maximum(s - s0, 0.0), c) + [0.0, 0.0, s0])
        expected = loc @ _rz(alpha).T
        errs.append(np.max(np.abs(res.positions - expected)))
        # a single tube carries no torque: twist = base angle
        assert np.allclose(res.twist, alpha, atol=1e-14)
    assert errs[1] < POSE_TOL, errs
    assert errs[0] / errs[1] > 12.0, errs  # fourth order (16x per halving)


# ---------------------------------------------------------------------------------------------
# (b) constant 3-vector: a free tube with built-in twist rate is a helix
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kx, ky, uz", [(6.0, -8.0, 20.0), (10.0, 0.0, -15.0)])
@pytest.mark.parametrize("beta", [0.0, -0.03])
def test_helix(kx, ky, uz, beta):
    """u* = (kx, ky, uz) constant.

    A lone tube is torque free (tau = 0), so psi' = uz: the material frame M = R Rz(psi) has the
    constant body curvature (kx, ky, uz) and unit speed along its z axis, i.e. it follows the screw
    g(s) = g(0) exp(s (omega, e3)): a circular helix of curvature kappa = |omega x e3| =
    sqrt(kx^2 + ky^2) and torsion tau = omega . e3 = uz, radius kappa / (kappa^2 + tau^2), axis
    along M(0) omega. Sign: in the parallel-transport frame the curvature vector u_b =
    Rz(psi) u*_xy turns at d psi / ds = +uz about the tangent, and for a Bishop frame the angle of
    the curvature vector grows at the Frenet torsion; so uz > 0 gives a right-handed helix
    (positive Frenet torsion). The part of the curved length held straight behind the exit
    (beta < 0) pre-twists the tube: M(0) = Rz(alpha - beta uz).
    """
    alpha = 0.4
    robot = Robot((_tube((kx, ky, uz)),))
    errs = []
    for h in (4e-3, 2e-3):
        res = solve(robot, [alpha], [beta], max_step=h)
        assert res.success, res.message
        om = np.array([kx, ky, uz])
        M0 = _rz(alpha - beta * uz)
        expected = []
        for s in res.s:
            X = np.zeros((4, 4))
            X[:3, :3] = _hat(om) * s
            X[:3, 3] = [0.0, 0.0, s]
            expected.append(M0 @ expm(X)[:3, 3])
        errs.append(np.max(np.abs(res.positions - np.array(expected))))
    assert errs[1] < POSE_TOL, errs
    assert errs[0] / errs[1] > 12.0, errs
    np.testing.assert_allclose(res.twist[0], alpha - beta * uz + uz * res.s, atol=1e-12)

    # geometric invariants, independent of the exponential above
    kappa, tors = np.hypot(kx, ky), uz
    om2 = kappa**2 + tors**2
    axis = M0 @ om / np.sqrt(om2)
    normal0 = M0 @ np.cross(om, [0.0, 0.0, 1.0]) / kappa  # T'(0) / kappa, T'(0) = M0 (omega x e3)
    center = normal0 * kappa / om2  # p(0) = 0 lies at one radius from the axis
    d = res.positions - center
    along = d @ axis
    radial = np.linalg.norm(d - along[:, None] * axis, axis=1)
    assert np.max(np.abs(radial - kappa / om2)) < POSE_TOL
    # advance along the axis: tau / sqrt(kappa^2 + tau^2) per unit length (sign = handedness)
    assert np.max(np.abs(along - (along[0] + tors / np.sqrt(om2) * res.s))) < POSE_TOL
    # Bishop curvature magnitude kappa, angle turning at +uz (the Frenet torsion)
    cur = res.curvature[:, :2]
    assert np.allclose(np.linalg.norm(cur, axis=1), kappa, rtol=1e-12)
    ang = np.unwrap(np.arctan2(cur[:, 1], cur[:, 0]))
    rate = np.diff(ang) / np.diff(res.s)
    assert np.allclose(rate, uz, atol=1e-9)
    # Frenet torsion from the discrete curve: sign check with a third-order difference estimate
    h = 5e-4  # truncation (|omega| h)^2 / 4 ~ 1e-4 relative
    sm = np.linspace(0.02, 0.08, 7)

    def p_at(s):
        X = np.zeros((4, 4))
        X[:3, :3] = _hat(om) * s
        X[:3, 3] = [0.0, 0.0, s]
        return M0 @ expm(X)[:3, 3]

    for s in sm:  # derivatives of the closed form match the solver's helix (checked above)
        d1 = (p_at(s + h) - p_at(s - h)) / (2 * h)
        d2 = (p_at(s + h) - 2 * p_at(s) + p_at(s - h)) / h**2
        d3 = (p_at(s + 2 * h) - 2 * p_at(s + h) + 2 * p_at(s - h) - p_at(s - 2 * h)) / (2 * h**3)
        frenet_tau = np.dot(np.cross(d1, d2), d3) / np.dot(np.cross(d1, d2), np.cross(d1, d2))
        assert frenet_tau == pytest.approx(uz, rel=1e-3)


# ---------------------------------------------------------------------------------------------
# (c) a callable returning a constant is the constant precurvature
# ---------------------------------------------------------------------------------------------
def _as_callable(t: Tube) -> Tube:
    u = t.constant_precurvature
    return t.with_(precurvature=lambda _s, u=u: u)


@pytest.mark.parametrize("uy, uz", [(0.0, 0.0), (2.0, 0.0), (2.0, 5.0)])
@pytest.mark.parametrize("which", ["default", "retracted"])
def test_callable_constant_equals_constant(uy, uz, which):
    p = presets.get("three_tube")
    tubes = tuple(t.with_(precurvature=(t.constant_precurvature[0], uy, uz))
                  for t in p.robot.tubes)
    const, call = Robot(tubes), Robot(tuple(_as_callable(t) for t in tubes))
    assert const.all_constant and not call.all_constant
    a, b = [0.3, -1.0, 2.2], p.beta(which)
    r1, r2 = solve(const, a, b), solve(call, a, b)
    assert r1.success and r2.success
    behind = np.any(b + const.straight_lengths < 0.0)  # a curved part held behind the exit
    if uz != 0.0 and behind:
        # the behind-exit twist offset is uz * length for the constant, a 16-point Gauss sum for
        # the callable: equal to round-off
        np.testing.assert_allclose(r2.positions, r1.positions, atol=1e-13, rtol=0)
    else:  # same samples, same arithmetic
        np.testing.assert_array_equal(r1.positions, r2.positions)
        np.testing.assert_array_equal(r1.twist, r2.twist)
    # the batched path (compiled for constants, Python loop for callables) agrees; at the same
    # step as solve (solve_batch's default step is coarser: tips only)
    b1 = solve_batch(const, [a], [b])
    b2 = solve_batch(call, [a], [b])
    np.testing.assert_allclose(b1.tip_positions, b2.tip_positions, atol=1e-13, rtol=0)
    b3 = solve_batch(const, [a], [b], max_step=3e-3)
    r3 = solve(const, a, b, max_step=3e-3)
    np.testing.assert_allclose(b3.tip_positions[0], r3.tip_position, atol=1e-13, rtol=0)


# ---------------------------------------------------------------------------------------------
# (d) co-planar variable planar precurvature: eq. 10 pointwise
# ---------------------------------------------------------------------------------------------
def _k1(t):
    return 10.0 + 60.0 * t  # inner: clothoid-like, 10 -> 16 1/m


def _k2(t):
    return 8.0 * np.cos(15.0 * t)  # outer: oscillating 8 -> -4 1/m


def _pair():
    inner = _tube(lambda t: (_k1(t), 0.0), straight=0.05, curved=0.1, od=0.8e-3, idia=0.5e-3)
    outer = _tube(lambda t: (_k2(t), 0.0), straight=0.03, curved=0.08, od=1.3e-3, idia=0.95e-3,
                  e=50e9)
    return Robot((inner, outer))


@pytest.mark.parametrize("a2", [0.0, np.pi])
@pytest.mark.parametrize("model", ["torsion", "bending", "planar"])
def test_coplanar_variable_eq10(a2, model):
    robot = _pair()
    beta = np.array([-0.06, -0.04])  # curved parts start at s = -0.01 (inner) and -0.01 (outer)
    res = solve(robot, [0.0, a2], beta, model=model)
    assert res.success, res.message
    EI = robot.bending_stiffness
    tips, cst = beta + robot.lengths, beta + robot.straight_lengths
    s = res.s
    # eq. 10 over the tubes present at s (curvature sampled at each step's start node)
    k1 = np.where(s >= cst[0], _k1(s - cst[0]), 0.0)
    k2 = np.where(s >= cst[1], _k2(s - cst[1]), 0.0) * np.cos(a2)
    both = s < tips[1] - 1e-12
    expected = np.where(both, (EI[0] * k1 + EI[1] * k2) / EI.sum(), k1)
    # the last node carries the end-of-step value of the last step (same formula)
    np.testing.assert_allclose(res.curvature[:, 0], expected, rtol=1e-12, atol=1e-12)
    assert np.max(np.abs(res.curvature[:, 1:])) < 1e-14  # sin(pi) = 1.2e-16 at a2 = pi
    # no torsion is generated between co-planar tubes (u_b x w_i = 0)
    np.testing.assert_allclose(np.nan_to_num(res.twist - np.array([[0.0], [a2]])), 0.0,
                               atol=1e-12)

    # the planar backbone of that curvature: angle phi' = kappa, (y, z)' = (-sin, cos) phi
    def kappa(x):
        a = np.where(x >= cst[0], _k1(x - cst[0]), 0.0)
        b = np.where(x >= cst[1], _k2(x - cst[1]), 0.0) * np.cos(a2)
        return np.where(x < tips[1], (EI[0] * a + EI[1] * b) / EI.sum(), a)

    y = np.zeros(3)
    pts = [np.zeros(2)]
    knots = np.unique(np.concatenate([[0.0], s]))
    for lo, hi in zip(knots[:-1], knots[1:], strict=True):
        out = solve_ivp(lambda x, q: [kappa(x), -np.sin(q[0]), np.cos(q[0])], (lo, hi), y,
                        method="DOP853", rtol=1e-13, atol=1e-14)
        y = out.y[:, -1]
        pts.append(y[1:].copy())
    pts = np.array(pts)
    assert np.max(np.abs(res.positions[:, 0])) < 1e-15
    assert np.max(np.abs(res.positions[:, 1:] - pts)) < POSE_TOL


# ---------------------------------------------------------------------------------------------
# (e) a precurvature rotated by 90 deg in the material frame = the base rotated by 90 deg
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("variable", [False, True])
def test_rotated_precurvature_equals_base_rotation(variable):
    """u*(t) = Rz(pi/2) (k(t), 0) = (0, k(t)) at base angle alpha is u* = (k(t), 0) at alpha + pi/2:
    w = Rz(psi) u*_xy is the same, so are the twist ODE and the backbone (eq. 7, 18)."""
    def k(t):
        return 12.0 - 40.0 * t if variable else 12.0

    rotated = _tube(lambda t: (0.0, k(t)), straight=0.02, curved=0.09, od=0.8e-3, idia=0.5e-3)
    plain = (_tube(lambda t: (k(t), 0.0), straight=0.02, curved=0.09, od=0.8e-3, idia=0.5e-3)
             if variable else _tube(12.0, straight=0.02, curved=0.09, od=0.8e-3, idia=0.5e-3))
    outer = _tube(lambda t: (7.0 + 20.0 * t, 1.0), straight=0.03, curved=0.06, od=1.3e-3,
                  idia=0.95e-3)
    beta = [-0.05, -0.04]
    alpha = np.array([0.7, -1.9])
    r_rot = solve(Robot((rotated, outer)), alpha, beta)
    r_plain = solve(Robot((plain, outer)), alpha + [np.pi / 2, 0.0], beta)
    assert r_rot.success and r_plain.success
    # same equations up to the rounding of cos/sin; Newton to 1e-10 rad -> 1e-12 m
    np.testing.assert_allclose(r_rot.positions, r_plain.positions, atol=1e-12, rtol=0)
    np.testing.assert_allclose(r_rot.twist[0] + np.pi / 2, r_plain.twist[0], atol=1e-9)
    # and a common base rotation c turns the whole shape rigidly about z (eq. 6 is invariant)
    c = 1.1
    r_c = solve(Robot((rotated, outer)), alpha + c, beta)
    np.testing.assert_allclose(r_c.positions, r_rot.positions @ _rz(c).T, atol=1e-12, rtol=0)
    # single tube: the constant 2-vector callable equals the float precurvature rotated
    one = solve(Robot((_tube(lambda t: (0.0, 9.0)),)), [0.25], [0.0])
    ref = solve(Robot((_tube(9.0),)), [0.25 + np.pi / 2], [0.0])
    np.testing.assert_allclose(one.positions, ref.positions, atol=1e-14, rtol=0)
