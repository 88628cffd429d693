"""The compiled bookkeeping kernels (models/_kernels.py) against the numpy formulas they replace.

Both sides evaluate the same closed-form expressions in a different order, so they agree to
rounding: tolerances are a few hundred ulps of the O(1) quantities (1e-12).
"""

from __future__ import annotations

import numpy as np
import pytest

import models
from models import frames, grid
from models._kernels import (
    arc_points_kernel,
    mj_step_function,
    rest_polygon_kernel,
    tangent_factors_kernel,
    tube_twist_kernel,
)
from models.base import RodModel
from models.flex import _arc_point, _tangent_factors
from solver import Tube, presets


def _rotvec(v):
    ang = float(np.linalg.norm(v))
    if ang == 0.0:
        return np.eye(3)
    k = v / ang
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(ang) * kx + (1.0 - np.cos(ang)) * (kx @ kx)


def _rest_polygon_reference(h, curvature):
    pts = np.zeros((curvature.shape[0] + 2, 3))
    pts[0] = (0.0, 0.0, -0.5 * h)
    pts[1] = (0.0, 0.0, 0.5 * h)
    rot = np.eye(3)
    for j in range(curvature.shape[0]):
        rot = rot @ _rotvec(h * np.array([curvature[j, 0], curvature[j, 1], 0.0]))
        pts[j + 2] = pts[j + 1] + h * rot[:, 2]
    return pts


def _twist_reference(x, pl, theta):
    t = frames.tangents(x)
    ub = frames.bishop_directors(t, np.array([1.0, 0.0, 0.0]))
    t_old, u_old = pl[:, 0:3], pl[:, 3:6]
    if not np.all(np.linalg.norm(t_old, axis=1) > 0.5):
        t_old, u_old = t, frames.bishop_directors(t, np.array([0.0, 1.0, 0.0]))
    m1 = frames.material_directors(t, t_old, u_old, theta)
    raw = frames.signed_angle(ub, m1, t) - np.pi / 2.0
    inc = np.angle(np.exp(1j * np.diff(raw)))
    return theta[0] + np.concatenate([[0.0], np.cumsum(inc)])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rest_polygon_kernel_matches_rodrigues(seed):
    rng = np.random.default_rng(seed)
    curv = rng.normal(scale=20.0, size=(25, 2))  # up to ~60 1/m: h kappa up to ~0.3 rad
    curv[3] = 0.0  # a straight vertex takes the ang == 0 branch
    h = 0.005
    np.testing.assert_allclose(rest_polygon_kernel(h, curv), _rest_polygon_reference(h, curv),
                               rtol=0, atol=1e-14)


@pytest.mark.parametrize("initialised", [True, False])
def test_twist_kernel_matches_frames(initialised):
    rng = np.random.default_rng(3)
    g = grid.make_grid(0.1, 20)
    x = grid.rest_polygon(g, rng.normal(scale=10.0, size=(20, 2)))
    t = frames.tangents(x)
    if initialised:
        # reference frames of a slightly earlier shape (time-parallel transport lags the rod)
        t_old = t + rng.normal(scale=0.05, size=t.shape)
        t_old /= np.linalg.norm(t_old, axis=1, keepdims=True)
        u_old = np.cross(t_old, rng.normal(size=t.shape))
        u_old /= np.linalg.norm(u_old, axis=1, keepdims=True)
        pl = np.hstack([t_old, u_old])
    else:
        pl = np.zeros((t.shape[0], 6))
    theta = np.cumsum(rng.normal(scale=0.4, size=t.shape[0]))  # several turns: unwrapping
    got = tube_twist_kernel(x, pl, theta)
    np.testing.assert_allclose(got, _twist_reference(x, pl, theta), rtol=0, atol=1e-12)


@pytest.mark.parametrize("cell", [(0.0, 0.01), (0.045, 0.055), (0.095, 0.105), (0.03, 0.08)])
def test_mean_curvature_fast_path_matches_quadrature(cell):
    """Constant precurvature takes a closed form; a callable of the same constant takes the
    Gauss-Legendre path split at the straight/curved transition (exact for a piecewise constant
    integrand), so both agree to rounding, across the transition too. (Callers split cells at tips:
    over a tip the quadrature would not be exact.)"""
    kw = dict(outer_diameter=1.3e-3, inner_diameter=1.0e-3, youngs_modulus=60e9,
              poisson_ratio=0.33, straight_length=0.05, curved_length=0.06)
    fast = Tube(precurvature=(8.0, -3.0), **kw)
    slow = Tube(precurvature=lambda s: np.array([8.0, -3.0]), **kw)
    assert fast.constant_precurvature is not None and slow.constant_precurvature is None
    beta = -0.005
    a, b = cell
    np.testing.assert_allclose(grid._mean_curvature(fast, beta, a, b),
                               grid._mean_curvature(slow, beta, a, b), rtol=0, atol=1e-12)


def test_cell_fields_fast_paths_match_general_quadrature():
    """cell_fields with constant precurvature (closed-form cell means) equals the same robot
    with the precurvature as callables (Gauss-Legendre quadrature), tips inside cells included."""
    from solver import Robot, presets

    pre = presets.get("three_tube")
    robot = pre.robot
    slow = Robot(tubes=tuple(
        Tube(precurvature=(lambda s, u=t.constant_precurvature: np.array(u[:2])),
             outer_diameter=t.outer_diameter, inner_diameter=t.inner_diameter,
             youngs_modulus=t.youngs_modulus, poisson_ratio=t.poisson_ratio,
             straight_length=t.straight_length, curved_length=t.curved_length)
        for t in robot.tubes))
    g = grid.make_grid(0.12, 20)
    rng = np.random.default_rng(4)
    tips0 = pre.beta() + robot.lengths
    same_cell = pre.beta() + (tips0[1] + 0.3 * g.h - tips0) * np.array([0, 0, 1])  # 2 tips, 1 cell
    exact = pre.beta() + (np.round(tips0 / g.h) * g.h - tips0)  # every tip on a cell boundary
    for beta in [same_cell, exact, *(pre.beta() + rng.uniform(-0.01, 0.01, 3) for _ in range(5))]:
        a, b = grid.cell_fields(g, robot, beta), grid.cell_fields(g, slow, beta)
        for name in ("bend", "twist", "curvature", "fraction"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-12,
                                       err_msg=name)


@pytest.mark.parametrize("seed", [0, 1])
def test_tangent_factors_kernel_matches_numpy(seed):
    """tau = tan(phi / 2) / (phi / 2) per vertex, on a random polygon (turning angles up to
    ~0.6 rad, against the numpy formula and the closed form at one vertex) and on a straight one
    (the series branch below 1e-4 rad)."""
    rng = np.random.default_rng(seed)
    h = 0.01
    x = rest_polygon_kernel(h, rng.normal(scale=30.0, size=(15, 2)))
    tau = tangent_factors_kernel(x)
    np.testing.assert_allclose(tau, _tangent_factors(x), rtol=0, atol=1e-12)
    a, b = x[2] - x[1], x[3] - x[2]
    phi = np.arccos(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    assert abs(tau[2] - np.tan(phi / 2) / (phi / 2)) < 1e-12
    assert tau[0] == 1.0 and tau[-1] == 1.0
    straight = np.stack([np.zeros(12), np.zeros(12), h * np.arange(12.0)], axis=1)
    np.testing.assert_allclose(tangent_factors_kernel(straight), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_arc_points_kernel_matches_numpy(seed):
    """Points on the tangent polygon's arcs, on a random polygon and a straight one (the series
    branch of tau), at cell boundaries, inside cells and beyond both ends (clamped to the first
    and last cell, as the numpy reference does)."""
    rng = np.random.default_rng(seed)
    h = 0.01
    for x in (rest_polygon_kernel(h, rng.normal(scale=30.0, size=(15, 2))),
              np.stack([np.zeros(17), np.zeros(17), h * (np.arange(17.0) - 0.5)], axis=1)):
        s = np.concatenate([h * np.arange(16.0), rng.uniform(-0.01, 0.17, 20)])
        ref = np.stack([_arc_point(x, h, float(q)) for q in s])
        np.testing.assert_allclose(arc_points_kernel(x, h, s), ref, rtol=0, atol=1e-15)


def _rod_pair(**options):
    robot = presets.get("three_tube").robot
    opts = models.dynamics_options(**options)
    return robot, [models.build(robot, segments_per_tube=8, options=opts) for _ in range(2)]


@pytest.mark.parametrize("loads", ["none", "gravity and tip force", "tip moment"])
def test_compiled_substeps_match_the_python_loop(loads):
    """The flex model's compiled substep loop (mj_step through the C library, then the tie,
    base-rotation and edge-length corrections) leaves exactly the state of RodModel.step's
    Python loop, bit for bit (the same operations in the same order), over commands that
    rotate and translate the tubes. With a tip moment the flex model takes the Python loop
    itself (the moment's split follows the tip edge before every mj_step)."""
    assert mj_step_function() is not None  # else both sides would be the Python loop
    robot, (fast, ref) = _rod_pair(gravity=loads == "gravity and tip force")
    if loads != "none":
        for rod in (fast, ref):
            if loads == "tip moment":
                rod.set_tip_wrench((0.0, 0.0, 0.0), (0.0, 2e-4, 0.0))
            else:
                rod.set_tip_wrench((0.02, 0.0, -0.01))
    rng = np.random.default_rng(3)
    b0 = np.array(fast.translations)
    for k in range(12):
        a = rng.uniform(-1.0, 1.0, robot.n)
        b = b0 + rng.uniform(-0.004, 0.0)  # all tubes drawn back together: order kept
        for rod in (fast, ref):
            rod.set_actuation(a, b)
            if k == 6:  # a snapshot restored and a reset between compiled batches
                rod.set_state(rod.get_state())
            if k == 9:
                rod.reset()
        fast.step(6)  # the first call goes through the bindings, the others compiled
        RodModel.step(ref, 6)
    for name in ("qpos", "qvel", "xpos", "mocap_pos"):
        np.testing.assert_array_equal(getattr(fast.data, name), getattr(ref.data, name), name)
    for name in ("eq_data", "flexedge_length0"):
        np.testing.assert_array_equal(getattr(fast.model, name), getattr(ref.model, name), name)
    np.testing.assert_array_equal(fast._rot_corr, ref._rot_corr)
    assert fast.data.time == ref.data.time > 0.0
