"""The MuJoCo rod backends (models/, ``backend="flex"`` on MuJoCo >= 4, ``"cable"`` on MuJoCo 3.x)
against the solver and against closed forms: one suite, parametrised over the backends.

A case runs for every backend the installed MuJoCo has and is skipped, with the version it needs,
for the others: the default run (MuJoCo 4) runs the flex cases, ``make test`` runs this file a
second time under MuJoCo 3.17.0 for the cable cases.

Tolerances come from the discretisation and are per backend (:data:`TOL`). Both layouts are
second order in the segment length h (the tip error behaves like C h^2), with different C:

* flex (edge centred on the exit and on the innermost tip, cell-averaged rest curvature): Table 1
  pair 0.7 mm at N = 10 -> 0.18 mm at N = 20 -> 0.045 mm at N = 40, theta(L) <= 0.016 deg at N = 40.
* cable (midpoint layout, with the torque correction of models.cable_correction): tip 0.72 /
  0.18 / 0.045 / 0.011 mm at N = 10 / 20 / 40 / 80 (order 2.00); theta(L) 0.04-0.12 deg at
  N = 20 over theta0 = 60, 120, 170 deg.

Thresholds leave about a factor 2 over those measurements. Every model test fails on any MuJoCo
warning (``RodModel.step`` raises on them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import models  # noqa: E402
from models import frames  # noqa: E402
from solver import presets, solve  # noqa: E402
from solver.tubes import ActuationError, Robot, Tube  # noqa: E402
from solver.units import DEG  # noqa: E402

_NEEDS = {"flex": "MuJoCo >= 4.0 (1D flex rods)", "cable": "MuJoCo 3.x with the cable plugin"}

#: Per-backend tolerances (see the module docstring for the measurements behind them).
TOL = {
    "flex": {
        # Table 1 at N = 20: measured 0.18 mm, 0.01 deg
        "table1_20_tip": 0.3e-3, "table1_20_theta": 0.05 * DEG, "table1_20_angles": (0.0, 60.0),
        # convergence order of the tip over N = 10, 20, 40 (measured 2.0)
        "order": 1.5,
        # settle() steps after building at a Table 2 actuation (measured 17-100)
        "table2_steps": 300,
        # three-tube sweep: 0.25 % of the exposed length (measured <= 0.004 mm)
        "sweep_rel": 0.0025,
        # rest polygon of a single precurved tube (the flex vertices sit on it)
        "arc_rest": 1e-7, "arc_twist": 1e-6,
        # cantilevers: tip force (plain F L^3 / 3 EI within 2 %) and weight (measured -0.25 %)
        "force_ratio": 1.0, "force_rel": 0.02, "weight_rel": 5e-3,
    },
    "cable": {
        # Table 1 at N = 20, corrected plugin: measured <= 0.18 mm, <= 0.12 deg
        "table1_20_tip": 0.3e-3, "table1_20_theta": 0.3 * DEG,
        "table1_20_angles": (60.0, 120.0, 170.0),
        "order": 1.8,
        "table2_steps": None,
        # measured 0.0006-0.0026 mm (<= 0.004 % of the exposed length)
        "sweep_rel": 0.0002,
        "arc_rest": 1e-9, "arc_twist": 1e-9,
        # the midpoint layout's cantilever tip is F L^3 / 3 EI (1 - 1 / (4 N^2)); weight -0.13 %
        "force_ratio": None, "force_rel": 2e-3, "weight_rel": 5e-3,
    },
}


@pytest.fixture(params=models.BACKENDS)
def backend(request):
    if request.param not in models.available_backends():
        pytest.skip(f"the {request.param} backend needs {_NEEDS[request.param]} (installed "
                    f"MuJoCo {mujoco.__version__})")
    return request.param


def _params(cases, slow=()):
    """(backend, case) pairs; the backends in ``slow`` get the slow mark for these cases."""
    out = []
    for b, values in cases.items():
        for v in values:
            marks = [pytest.mark.slow] if b in slow else []
            out.append(pytest.param(b, v, marks=marks, id=f"{b}-{v}"))
    return out


def _available(b):
    if b not in models.available_backends():
        pytest.skip(f"the {b} backend needs {_NEEDS[b]} (installed MuJoCo {mujoco.__version__})")


def build(backend, robot, n, rotations=None, translations=None, **options):
    opts = models.ModelOptions(**options) if backend == "flex" else _cable().CableOptions(
        **options)
    return models.build(robot, segments_per_tube=n, backend=backend, rotations=rotations,
                        translations=translations, options=opts)


def _cable():
    from models import cable

    return cable


@pytest.fixture(scope="module")
def table1():
    return presets.get("table1")


def _no_warnings(model):
    assert all(w.number == 0 for w in model.data.warning)


def _straight_tube():
    return Tube(outer_diameter=1e-3, inner_diameter=0.5e-3, youngs_modulus=60e9,
                shear_modulus=22e9, straight_length=0.1, curved_length=0.0, precurvature=0.0)


# ---- backends, defaults, bad input -----------------------------------------------------------
def test_installed_backend_is_the_default_and_the_other_is_refused(backend, table1):
    other = "cable" if backend == "flex" else "flex"
    assert models.available_backends() == (backend,)
    assert models.default_backend() == backend
    m = models.build(table1.robot, segments_per_tube=10)
    assert m.backend == backend and isinstance(m, models.RodModel)
    with pytest.raises(models.BackendUnavailableError, match=other):
        models.build(table1.robot, segments_per_tube=10, backend=other)
    with pytest.raises(models.BackendUnavailableError):
        models.build(table1.robot, segments_per_tube=10, backend="nope")


def test_bad_input(backend, table1):
    robot = table1.robot
    with pytest.raises(models.DiscretisationError, match="segments_per_tube must be >= 4"):
        models.build(robot, segments_per_tube=2, backend=backend)
    with pytest.raises(models.DiscretisationError, match="exactly one"):
        models.build(robot, backend=backend)
    with pytest.raises(ActuationError):
        models.build(robot, segments_per_tube=10, backend=backend, translations=[0.01, 0.0])
    with pytest.raises(ValueError, match="timestep"):
        models.ModelOptions(timestep=-1.0)
    with pytest.raises(ValueError, match="damping"):
        models.ModelOptions(damping=2.0)
    m = build(backend, robot, 16, translations=[-0.05, 0.0])
    with pytest.raises(ActuationError, match="grid end"):
        m.set_actuation([0, 0], [0.0, 0.0])


def test_names_read_back(backend, table1):
    """The systematic names every backend has, and zero compiled tie anchors (MuJoCo would
    otherwise keep the starting offset silently)."""
    m = build(backend, table1.robot, 10)
    mj = m.model
    for i in (1, 2):
        assert mj.site(f"tube{i}_tip").id >= 0
        assert mj.joint(f"tube{i}_twist_0").id >= 0
        assert mj.equality(f"tube{i}_rot").id >= 0
    ties = [e for e in range(mj.neq) if mj.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT]
    assert len(ties) == 10
    np.testing.assert_allclose(mj.eq_data[ties[0], 0:6], 0.0, atol=0)
    xml = m.to_xml()
    assert "tube2_tie007" in xml and 'angle="radian"' in xml


# ---- statics against closed forms ------------------------------------------------------------
def test_single_tube_exact_arc_and_rotation(backend):
    """An unloaded precurved tube is at rest on its rest polygon; rotating the base rotates it
    rigidly and psi(s) = alpha everywhere (the twist read-out convention)."""
    kappa, length = 10.0, 0.1
    tube = Tube(outer_diameter=1e-3, inner_diameter=0.0, youngs_modulus=50e9,
                shear_modulus=20e9, straight_length=0.0, curved_length=length,
                precurvature=kappa)
    tol = TOL[backend]
    for alpha in (0.0, 0.7):
        m = build(backend, Robot((tube,)), 10, rotations=[alpha])
        assert m.settle().converged
        bb = m.backbone()
        h = m.grid.h
        rz = np.array([[np.cos(alpha), -np.sin(alpha), 0], [np.sin(alpha), np.cos(alpha), 0],
                       [0, 0, 1]])
        assert np.linalg.norm(bb.tip_position - rz @ _rest_tip(backend, m, tube)) < tol["arc_rest"]
        # ... and on the exact arc up to the polygon's O((kappa h)^2) chord error
        exact = rz @ np.array([0.0, -(1 - np.cos(kappa * length)) / kappa,
                               np.sin(kappa * length) / kappa])
        assert np.linalg.norm(bb.tip_position - exact) < length * (kappa * h) ** 2 / 8
        np.testing.assert_allclose(bb.twist[0], alpha, atol=tol["arc_twist"])
        assert m.tip_speed() < 1e-5
        _no_warnings(m)


def _rest_tip(backend, m, tube):
    """The unrotated rest tip of a single tube's discretised rod."""
    g = m.grid
    kappa = float(tube.precurvature)
    if backend == "flex":
        # the tangent polygon of the exact arc (edge-tangent points on it), except that the
        # clamped first edge keeps its length h: the arc starts h (tau - 1) / 2 behind the exit,
        # tau = tan(kappa h / 2) / (kappa h / 2)
        half = 0.5 * kappa * g.h
        length = g.s_max
        arc = np.array([0.0, -(1 - np.cos(kappa * length)) / kappa, np.sin(kappa * length) / kappa])
        return arc - np.array([0.0, 0.0, 0.5 * g.h * (np.tan(half) / half - 1.0)])
    # cable: joints at (k - 1/2) h turning by kappa h, the last body half a segment long
    t, x = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.5 * g.h])
    for k in range(g.segments):
        ang = kappa * g.h * (k + 1)
        t = np.array([0.0, -np.sin(ang), np.cos(ang)])
        x = x + (g.h if k < g.segments - 1 else 0.5 * g.h) * t
    return x


def test_tip_force_small_deflection(backend):
    """A straight cantilever under a small tip force deflects by F L^3 / (3 EI) (the cable
    backend's midpoint layout exactly by F L^3 / (3 EI) (1 - 1 / (4 N^2)))."""
    tube = _straight_tube()
    n = 20
    m = build(backend, Robot((tube,)), n)
    force = 1e-3
    m.set_tip_wrench(force=[force, 0.0, 0.0])
    assert m.settle().converged
    ratio = TOL[backend]["force_ratio"] or (1 - 1 / (4 * n ** 2))
    expect = force * 0.1 ** 3 / (3 * tube.bending_stiffness) * ratio
    assert m.backbone().tip_position[0] == pytest.approx(expect, rel=TOL[backend]["force_rel"])


def test_gravity_cantilever_and_default_off(backend):
    """A straight cantilever under its weight (gravity across the exit axis) deflects by
    w L^4 / (8 EI), w = rho A g (0.169 mm: geometric nonlinearity ~1e-6 relative). The weight
    comes from ``density``, not from the scaled body masses. Off by default."""
    tube = _straight_tube()
    rho, g = 6450.0, 9.81
    m = build(backend, Robot((tube,)), 20, gravity=True, gravity_vector=(g, 0.0, 0.0),
              density=rho)
    assert m.settle(models.SettleOptions(tip_speed_tol=1e-8, residual_tol=1e-11)).converged
    w = rho * math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4 * g
    expect = w * 0.1 ** 4 / (8 * tube.bending_stiffness)
    tip = m.backbone().tip_position
    assert tip[0] == pytest.approx(expect, rel=TOL[backend]["weight_rel"])
    assert abs(tip[1]) < 1e-12
    _no_warnings(m)
    assert models.ModelOptions().gravity is False
    m = build(backend, Robot((tube,)), 10)
    np.testing.assert_array_equal(m.model.opt.gravity, 0.0)
    m.step(20)
    np.testing.assert_array_equal(m.data.xfrc_applied, 0.0)
    assert np.linalg.norm(m.backbone().tip_position - [0.0, 0.0, 0.1]) < 1e-9


# ---- against the solver ----------------------------------------------------------------------
@pytest.mark.parametrize(("backend_name", "theta0_deg"), _params(
    {b: TOL[b]["table1_20_angles"] for b in models.BACKENDS}))
def test_table1_accuracy_20(table1, backend_name, theta0_deg):
    """Table 1 pair at N = 20 (h = 10 mm); rotating the wire by -x gives theta0 = +x."""
    _available(backend_name)
    backend, tol = backend_name, TOL[backend_name]
    rot = [-theta0_deg * DEG, 0.0]
    m = build(backend, table1.robot, 20, rotations=rot)
    assert m.settle().converged
    c = models.compare(m.backbone(), solve(table1.robot, rot))
    assert c.tip_error <= tol["table1_20_tip"], c
    assert c.theta_tip_error <= tol["table1_20_theta"], c
    _no_warnings(m)


@pytest.mark.parametrize(("backend_name", "theta0_deg"), _params(
    {"flex": (0.0, 60.0, 120.0, 170.0), "cable": (0.0, 60.0, 120.0, 170.0)}, slow=("flex",)))
def test_table1_accuracy_40(table1, backend_name, theta0_deg):
    """N = 40: tip <= 0.1 mm and theta(L) <= 0.1 deg (measured flex <= 0.025 mm, <= 0.016 deg;
    cable <= 0.05 mm, <= 0.03 deg)."""
    _available(backend_name)
    rot = [-theta0_deg * DEG, 0.0]
    m = build(backend_name, table1.robot, 40, rotations=rot)
    assert m.settle().converged
    c = models.compare(m.backbone(), solve(table1.robot, rot))
    assert c.tip_error <= 0.1e-3 and c.theta_tip_error <= 0.1 * DEG, c


@pytest.mark.parametrize(("backend_name", "quantity"), _params(
    {"flex": ("tip",), "cable": ("tip", "theta")}, slow=("flex",)))
def test_table1_convergence_order(table1, backend_name, quantity):
    """Errors over N = 10, 20, 40 fall at the backend's order (measured 2.0 for both)."""
    _available(backend_name)
    rot = [-60 * DEG, 0.0]
    ref = solve(table1.robot, rot)
    errs = []
    for n in (10, 20, 40):
        m = build(backend_name, table1.robot, n, rotations=rot)
        assert m.settle(models.SettleOptions(tip_speed_tol=1e-6)).converged
        c = models.compare(m.backbone(), ref)
        errs.append(c.tip_error if quantity == "tip" else c.theta_tip_error)
    order = -np.polyfit(np.log([10, 20, 40]), np.log(errs), 1)[0]
    assert order >= TOL[backend_name]["order"], (errs, order)


@pytest.mark.parametrize("which", ["full", "partial"])
def test_table2_transmissions(backend, which):
    """Straight transmissions active (torsion spring GJ/(-beta) on psi(0)), N = 40: tip <=
    0.05 mm (measured full 0.005 mm, partial 0.014-0.018 mm for both backends). Partial puts the
    tube-2 tip inside a cell (series-averaged stiffness, models.grid.cell_fields)."""
    p = presets.get("table2")
    beta = p.beta(which)
    angles = (0.0, 90.0) if which == "full" else (90.0, 180.0)
    steps = TOL[backend]["table2_steps"]
    for th in angles:
        rot = [th * DEG, 0.0]
        m = build(backend, p.robot, 40, rotations=rot, translations=beta)
        res = m.settle()
        assert res.converged and (steps is None or res.steps <= steps), res
        c = models.compare(m.backbone(), solve(p.robot, rot, beta))
        assert c.tip_error <= 0.05e-3, (which, th, c)
        _no_warnings(m)


@pytest.mark.slow
def test_three_tube_translation_sweep_continuous(backend):
    """A translation sweep done continuously in one simulation (retracted -> default, N = 40,
    200 set_actuation calls), compared with the solver at every quarter."""
    p = presets.get("three_tube")
    robot = p.robot
    b0, b1 = p.beta("retracted"), p.beta("default")
    rot = np.array([0.6, -0.4, 0.2])
    m = build(backend, robot, 40, rotations=rot, translations=b0,
              max_exposed_length=b1[0] + robot.lengths[0])
    assert m.settle().converged
    for t in np.linspace(0.0, 1.0, 201)[1:]:
        m.set_actuation(rot, b0 + t * (b1 - b0))
        m.step(5)
        if abs(t * 4 - round(t * 4)) < 1e-9:
            beta = b0 + t * (b1 - b0)
            assert m.settle().converged
            c = models.compare(m.backbone(), solve(robot, rot, beta))
            assert c.tip_error <= TOL[backend]["sweep_rel"] * (beta[0] + robot.lengths[0]), (t, c)


def test_theta_tip_is_the_solver_convention(backend, table1):
    """Backbone.theta_tip and SolveResult.theta_tip are the same quantity (psi_2 - psi_1 at the
    second tube's tip), and psi_at_tips holds the distal angles whose difference it is."""
    rot = [-120 * DEG, 0.0]
    m = build(backend, table1.robot, 20, rotations=rot)
    assert m.settle().converged
    ref = solve(table1.robot, rot)
    bb = m.backbone()
    assert bb.theta_tip == pytest.approx(ref.theta_tip, abs=TOL[backend]["table1_20_theta"])
    psi = m.psi_at_tips()
    np.testing.assert_allclose(psi - psi[0], ref.distal_angles - ref.distal_angles[0],
                               atol=TOL[backend]["table1_20_theta"])
    # the second tube's tip inside a cell (Table 2, partial overlap): held at the last node
    # where the tube is present, within the cell's twist change of the solver's value
    p = presets.get("table2")
    beta, rot = p.beta("partial"), [90 * DEG, 0.0]
    m = build(backend, p.robot, 40, rotations=rot, translations=beta)
    assert m.settle().converged
    bb, ref = m.backbone(), solve(p.robot, rot, beta)
    assert bb.tip_s[1] not in bb.s
    assert bb.theta_tip == pytest.approx(ref.theta_tip, abs=0.1 * DEG)


# ---- state, reset, failures ------------------------------------------------------------------
def test_state_roundtrip_across_a_translation(backend, table1):
    """get_state / set_state restore the physics, the actuation and the runtime model fields
    exactly, across a translation that rewrites them."""
    m = build(backend, table1.robot, 10, rotations=[1.0, 0.0], max_exposed_length=0.2)
    m.step(30)
    st = m.get_state()
    assert st["mj"].size == mujoco.mj_stateSize(
        m.model, int(mujoco.mjtState.mjSTATE_INTEGRATION))
    m.step(20)
    ref = m.data.qpos.copy()
    m.set_actuation([1.0, 0.0], [-0.02, -0.01])
    m.step(20)
    m.set_state(st)
    m.step(20)
    np.testing.assert_array_equal(m.data.qpos, ref)


def test_reset_restarts(backend, table1):
    m = build(backend, table1.robot, 10, rotations=[1.0, 0.0])
    assert m.settle().converged
    tip = m.backbone().tip_position
    m.step(5)
    m.reset()
    assert m.settle().converged
    np.testing.assert_allclose(m.backbone().tip_position, tip, atol=1e-7)


def test_tip_speed_while_moving_and_at_rest(backend, table1):
    """tip_speed() is the tip's speed: of the order of the tip's finite-difference speed right
    after a 1 rad step of the wire (within a factor 2: the velocity changes within a step), and
    below the settle tolerance once settled."""
    m = build(backend, table1.robot, 10, rotations=[1.0, 0.0])
    m.step(6)
    before = m.tip_positions()[0]
    m.step(1)
    fd = float(np.linalg.norm(m.tip_positions()[0] - before)) / m.model.opt.timestep
    assert fd > 1e-2  # moving
    assert 0.5 * fd <= m.tip_speed() <= 2.0 * fd
    assert m.settle().converged
    assert m.tip_speed() < models.SettleOptions().tip_speed_tol


def test_instability_is_reported(backend, table1):
    m = build(backend, table1.robot, 10)
    m.data.qpos[m.model.nq // 2] = np.nan
    with pytest.raises(models.ModelInstabilityError):
        m.step(1)


# ---- backend-independent helpers -------------------------------------------------------------
def test_frames_transport_is_rotation():
    rng = np.random.default_rng(0)
    t0 = rng.normal(size=(5, 3))
    t0 /= np.linalg.norm(t0, axis=1, keepdims=True)
    t1 = rng.normal(size=(5, 3))
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    u = np.cross(t0, rng.normal(size=(5, 3)))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = frames.transport(u, t0, t1)
    np.testing.assert_allclose(np.einsum("ij,ij->i", v, t1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
