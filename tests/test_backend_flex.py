"""The flex backend's own parts (models/flex.py, MuJoCo >= 4): what it writes into MuJoCo (bending
records, cut-cell factors, the tail, constraint weights), its snap near the fold, telescoping
three-tube sequences and the free twist beyond an outer tube's tip. The cases both backends share
are in tests/test_backends.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import models  # noqa: E402
from models import grid  # noqa: E402
from solver import presets, solve  # noqa: E402
from solver.tubes import Robot, Tube  # noqa: E402
from solver.units import DEG  # noqa: E402

if "flex" not in models.available_backends():
    pytest.skip(f"the flex backend needs MuJoCo >= 4.0 (installed {mujoco.__version__})",
                allow_module_level=True)


@pytest.fixture(scope="module")
def table1():
    return presets.get("table1")


def _no_warnings(model: models.RodModel) -> None:
    assert all(w.number == 0 for w in model.data.warning)


def test_stiffness_read_back(table1):
    robot = table1.robot
    m = models.build(robot, segments_per_tube=10)
    mj = m.model
    h = m.grid.h
    for i, tube in enumerate(robot.tubes, start=1):
        fid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_FLEX, f"tube{i}")
        adr = mj.flex_bendingadr[fid]
        rec = mj.flex_bending[adr + 1: adr + 1 + 10 * 10].reshape(10, 10)
        # k = EI / (l0 + l1), kt = GJ / (l0 + l1) where the tube is (tube 2 ends on a cell
        # boundary here); beyond its tip tube 1 keeps its stiffness (the tail), tube 2 has none
        frac = grid.presence(m.grid, tube.length)
        full = np.where(frac > 0, frac, 1.0 if i == 1 else 0.0)
        assert set(np.unique(full)) <= {0.0, 1.0}
        np.testing.assert_allclose(rec[:, 4], tube.bending_stiffness / (2 * h) * full, rtol=1e-9)
        np.testing.assert_allclose(rec[:, 8], tube.torsional_stiffness / (2 * h) * full,
                                   rtol=1e-9)
        assert mj.body(f"tube{i}_v007").id >= 0


def test_partial_cells_tail_and_weights_read_back():
    """Read back through MuJoCo what set_actuation writes when tips lie inside cells: the series
    factors of models.grid.cell_fields, the stiff tail of tube 1 beyond its tip, the light tail
    masses and the effective inverse vertex inertias of the ties."""
    p = presets.get("three_tube")
    robot = p.robot
    m = models.build(robot, segments_per_tube=20, translations=p.beta("default"))
    beta = np.array([-0.1825, -0.14441, -0.08722])  # tips 47.5, 15.6, 12.8 mm: inside cells
    m.set_actuation([0.3, -0.2, 0.1], beta)
    mj, g = m.model, m.grid
    cf = grid.cell_fields(g, robot, beta)
    tips = beta + robot.lengths
    ei = np.array([t.bending_stiffness for t in robot.tubes])
    for i, tube in enumerate(robot.tubes):
        fid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_FLEX, f"tube{i + 1}")
        adr = mj.flex_bendingadr[fid]
        rec = mj.flex_bending[adr + 1: adr + 1 + 10 * g.segments].reshape(g.segments, 10)
        factor = rec[:, 4] / (tube.bending_stiffness / (2 * g.h))
        present = cf.fraction[i] > 0
        np.testing.assert_allclose(factor[present], cf.bend[i, present], rtol=1e-9)
        if i == 0:
            np.testing.assert_allclose(factor[~present], 1.0)  # the stiff tail
        else:
            np.testing.assert_array_equal(factor[~present], 0.0)
        # an outer tube's tip cell: series average, c = f K_B / (f K_B + (1 - f) K_A)
        if i > 0:
            j = int(np.floor(tips[i] / g.h))
            f = cf.fraction[i, j]
            assert 0.0 < f < 1.0
            k_a = ei[tips > g.cells[j, 0] + f * g.h - 1e-12].sum()
            k_b = k_a - ei[i]
            np.testing.assert_allclose(factor[j], f * k_b / (f * k_b + (1 - f) * k_a),
                                       rtol=1e-9)
    # the innermost tip cell turns by the tip's own rotation: factor 1/f, curvature f u
    j = int(np.floor(tips[0] / g.h))
    f = cf.fraction[0, j]
    assert 0.5 <= f < 1.0
    np.testing.assert_allclose(cf.bend[0, j], 1.0 / f, rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(cf.curvature[0, j]),
                               f * robot.tubes[0].precurvature, rtol=1e-9)
    live = m._live()
    for i, tb in enumerate(m._tubes):
        np.testing.assert_allclose(mj.body_mass[tb.vbody[2:live]], m.options.vertex_mass)
        np.testing.assert_allclose(mj.body_mass[tb.vbody[live:]], 1e-3 * m.options.vertex_mass)
        k_vertex = 6 * robot.tubes[i].bending_stiffness / g.h ** 3
        np.testing.assert_allclose(
            mj.body_invweight0[tb.vbody[2:], 0],
            1 / (m.options.vertex_mass + m.options.timestep ** 2 * k_vertex), rtol=1e-12)


def test_gravity_second_order_and_independent_of_the_vertex_mass():
    """Gravity along -x on the straight cantilever: tip deflection w = q L^4 / (8 EI). The weight
    is lumped on the vertices (cell centres) and the rod is second order: measured error -1.0 %
    at N = 10 and -0.25 % at N = 20, hence a ratio >= 3 between them; the statics do not depend
    on ``vertex_mass``."""
    tube = Tube(outer_diameter=1e-3, inner_diameter=0.5e-3, youngs_modulus=60e9,
                shear_modulus=22e9, straight_length=0.1, curved_length=0.0, precurvature=0.0)
    robot = Robot((tube,))
    rho, g = 6450.0, 9.81
    area = math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4
    expect = rho * area * g * 0.1 ** 4 / (8 * tube.bending_stiffness)
    errs = {}
    strict = models.SettleOptions(tip_speed_tol=1e-8, residual_tol=1e-11)
    for n, mass in ((10, 1e-5), (20, 1e-5), (20, 1e-6)):
        opt = models.ModelOptions(gravity=True, gravity_vector=(-g, 0.0, 0.0), density=rho,
                                  vertex_mass=mass)
        m = models.build(robot, segments_per_tube=n, options=opt)
        assert m.settle(strict).converged
        tip = m.backbone().tip_position
        assert abs(tip[1]) < 1e-12
        errs[n, mass] = (-tip[0] - expect) / expect
        _no_warnings(m)
    assert abs(errs[20, 1e-5]) <= 0.005, errs
    assert abs(errs[10, 1e-5]) >= 3 * abs(errs[20, 1e-5]), errs
    assert abs(errs[20, 1e-6] - errs[20, 1e-5]) < 1e-5, errs


def test_variable_3d_precurvature_converges_to_the_solver():
    """Callable precurvature (a clothoid-like ux(t) with an out-of-plane uy(t) on the wire, a
    linearly fading ux(t) on the tube), with translations and transmissions: the model's rest
    shape is the cell average of u*, so the tip error is second order in h. Measured: 0.0155 mm
    at N = 20, 0.0039 mm at N = 40 (100 mm exposed)."""
    mm = 1e-3
    wire = Tube(outer_diameter=1.0 * mm, inner_diameter=0.0, youngs_modulus=60e9,
                poisson_ratio=0.33, straight_length=0.02, curved_length=0.1,
                precurvature=lambda t: (5.0 + 100.0 * t, 3.0 * math.sin(30.0 * t)))
    tube = Tube(outer_diameter=2.0 * mm, inner_diameter=1.5 * mm, youngs_modulus=60e9,
                poisson_ratio=0.33, straight_length=0.03, curved_length=0.06,
                precurvature=lambda t: (8.0 * (1.0 - t / 0.06), 0.0))
    robot = Robot((wire, tube))
    rot, beta = [0.8, -0.5], [-0.02, -0.01]
    ref = solve(robot, rot, beta, max_step=2.5e-4)
    errs = []
    for n in (20, 40):
        m = models.build(robot, segments_per_tube=n, rotations=rot, translations=beta)
        assert m.settle().converged
        errs.append(float(np.linalg.norm(m.backbone().tip_position - ref.tip_position)))
        _no_warnings(m)
    assert errs[1] < 0.05e-3
    assert errs[0] / errs[1] > 3.0  # second order: ratio 4, margin for the cell boundaries


@pytest.mark.slow
@pytest.mark.parametrize("nseg", [20, 40])
def test_table1_snap_near_fold(table1, nseg):
    """Rotating the wire quasi-statically past 180 deg (settle() after every 0.05 deg) the model
    snaps at the solver's fold (192.29 deg) and lands on the other branch (theta(L) ~290.2 deg).

    Measured: N = 20 last stable at 192.30, snaps at 192.35 deg (theta(L) 122.6 -> 290.23, solver
    290.17); N = 40 last stable at 192.25, snaps at 192.30 deg (120.9 -> 290.19). Near the fold
    settle() needs 1000-2900 steps: the soft mode's stiffness goes to zero there. Rotating
    instead at 0.05 deg per 40 steps (1.25 deg/s of model time) the model lags and snaps at
    192.75 deg for both N = 20 and N = 40."""
    m = models.build(table1.robot, segments_per_tube=nseg, rotations=[-170 * DEG, 0.0])
    assert m.settle().converged
    for x in np.arange(172.0, 191.0, 2.0):
        m.set_actuation([-x * DEG, 0.0])
        assert m.settle().converged
    prev = math.degrees(m.backbone().theta_tip)
    snap = None
    for x in np.arange(191.8, 194.0, 0.05):
        m.set_actuation([-x * DEG, 0.0])
        m.settle(models.SettleOptions(max_steps=6000))
        th = math.degrees(m.backbone().theta_tip)
        if abs(th - prev) > 30.0:
            snap = x
            break
        prev = th
    assert snap is not None
    assert abs(snap - 192.29) <= 0.2, snap
    assert m.settle().converged
    after = math.degrees(m.backbone().theta_tip) % 360.0
    ref = solve(table1.robot, [-snap * DEG, 0.0], guess=[0.0, 4.82 + (snap - 180) * DEG])
    assert ref.success
    ref_t = math.degrees(ref.theta_tip) % 360
    assert abs(after - ref_t) < 0.3, (after, ref_t)


def _sample_translations(robot, rng, lo, hi):
    """Uniform valid translations between two valid sets (innermost sampled first)."""
    lengths = robot.lengths
    for _ in range(100):
        b = np.empty(robot.n)
        ok = True
        for i in range(robot.n):
            a = lo[i] if i == 0 else max(lo[i], b[i - 1])
            c = hi[i] if i == 0 else min(hi[i], b[i - 1] + lengths[i - 1] - lengths[i])
            if c < a:
                ok = False
                break
            b[i] = rng.uniform(a, c)
        if ok:
            return b
    raise AssertionError("could not sample translations")


def _random_three_tube(nseg: int, count: int, seed: int = 3):
    """Random valid actuations including translation, set one after the other on one running
    model (continuous telescoping through set_actuation). Yields (settle result, comparison,
    exposed length)."""
    p = presets.get("three_tube")
    robot = p.robot
    rng = np.random.default_rng(seed)
    m = models.build(robot, segments_per_tube=nseg, translations=p.beta("default"))
    for _ in range(count):
        beta = _sample_translations(robot, rng, p.beta("retracted"), p.beta("default"))
        rot = rng.uniform(-math.pi, math.pi, 3)
        m.set_actuation(rot, beta)
        res = m.settle()
        ref = solve(robot, rot, beta)
        assert ref.success
        yield res, models.compare(m.backbone(), ref), beta[0] + robot.lengths[0]
    _no_warnings(m)


def test_three_tube_random_actuations_fast():
    """N = 20 (h = 3.5 mm), tips inside cells, sections down to 2.8 mm < h: tip error <= 0.04 mm
    (measured <= 0.016 mm; plain presence-fraction stiffness gives 0.49 mm, see
    models.grid.cell_fields) and settle() in <= 300 steps (measured 47-60)."""
    for res, c, exposed in _random_three_tube(20, 3):
        assert res.converged and res.steps <= 300, res
        assert c.tip_error <= min(0.04e-3, 0.0025 * exposed), c


@pytest.mark.slow
def test_three_tube_random_actuations_one_model():
    """N = 40: tip error <= 0.25 % of the exposed length (0.08-0.17 mm here;
    measured <= 0.004 mm over 27 actuations of 7 seeds), settle() converging (39-110 steps),
    retracted settings included (the stiff, light tail of the models.flex module docstring)."""
    for res, c, exposed in _random_three_tube(40, 6):
        assert res.converged and res.steps <= 300, res
        assert c.tip_error <= 0.0025 * exposed, c


def test_settled_model_stays_at_rest():
    """After settle() the model does not move on (a retracted three-tube setting, N = 40): over
    the next 100 steps the tip moves < 0.1 um (the twists still relax by ~2e-6 rad), and then
    nothing moves any more, the tail's twists included (measured 4e-16; a soft, heavy tail
    would spin by ~0.1 rad per step)."""
    p = presets.get("three_tube")
    m = models.build(p.robot, segments_per_tube=40, translations=p.beta("default"))
    m.set_actuation([-2.43, -0.68, 0.11], [-0.18084, -0.14441, -0.08722])  # tip 49 of 70 mm
    assert m.settle().converged
    tip = m.tip_positions()[0]
    m.step(100)
    assert np.linalg.norm(m.tip_positions()[0] - tip) < 1e-7
    q = m.data.qpos.copy()
    m.step(200)
    assert np.max(np.abs(m.data.qpos - q)) < 1e-9


def test_ties_hold_without_correction():
    """The ties are stiff by themselves (effective vertex inertia in body_invweight0): with the
    anchor correction off the tube-to-tube gap stays < 1 um (measured 3e-8 m; with the bare
    vertex masses in body_invweight0: 80 um)."""
    p = presets.get("three_tube")
    m = models.build(p.robot, segments_per_tube=20, rotations=[0.5, -0.3, 0.2],
                     translations=p.beta("default"), options=models.ModelOptions(tie_gain=0.0))
    assert m.settle().converged
    assert m.tie_gap() < 1e-6


def test_blown_up_but_finite_state_is_reported(table1):
    """A finite state with a vertex far beyond the rod's length (MuJoCo raises no warning for
    it) is an error; a settled rod is far inside the bound (1.5 x its length)."""
    m = models.build(table1.robot, segments_per_tube=10)
    m.step(5)
    m.check_health()
    m.data.qpos[m._tubes[0].vqpos[3, 0]] += 10.0  # 10 m: unphysical for a 0.1 m rod
    mujoco.mj_forward(m.model, m.data)
    with pytest.raises(models.ModelInstabilityError, match="from the exit"):
        m.check_health()


def test_drifted_free_twist_beyond_a_tip_does_not_kick_when_the_tube_extends():
    """The twist joints of an outer tube's edges beyond its tip are free and drift; extending the
    tube into the next cell couples them again. Drift them by hand by 2 rad and extend: the
    twist velocities stay those of the ordinary actuation response (< 100 rad/s; coupling the
    drifted twist difference to a 1e-11 kg m^2 body at once gives ~1000 rad/s in the first
    mj_step here, and blow-ups in frame-skip dynamics)."""
    p = presets.get("three_tube")
    m = models.build(p.robot, segments_per_tube=20, translations=p.beta(),
                     options=models.ModelOptions(vertex_mass=1e-8, damping=1e-3,
                                                 max_exposed_length=0.23))
    m.step(50)
    tb, h = m._tubes[2], m.grid.h
    last = m._coupled_edge[2]
    assert last < m.grid.segments - 1
    m.data.qpos[tb.twist_qpos[last + 1:]] += 2.0  # drift of the free edges
    tip3 = p.beta()[2] + p.robot.lengths[2]
    # every tube out by the same amount (nesting kept): tube 3's tip into its next cell
    b = p.beta() + (np.ceil(tip3 / h) * h - tip3) + 0.3 * h
    m.set_actuation(np.zeros(3), b)
    assert m._coupled_edge[2] == last + 1
    for _ in range(6):
        m.step(1)
        assert np.max(np.abs(m.data.qvel[tb.twist_dof])) < 100.0
    m.check_health()


def test_tip_speed_reads_the_vertex_velocities(table1):
    """The flex tip speed comes from the slide-joint velocities: the tip point of the rod moved by
    dt times them; under the discrete integrator the vertices move in the next mj_step by dt
    times the velocities read now, so it equals the finite-difference speed over that step."""
    m = models.build(table1.robot, segments_per_tube=10, rotations=[1.0, 0.0])
    m.step(3)
    speed = m.tip_speed()
    before = m.tip_positions()[0]
    m.step(1)
    fd = float(np.linalg.norm(m.tip_positions()[0] - before)) / m.model.opt.timestep
    assert speed > 1e-2
    assert speed == pytest.approx(fd, rel=1e-9)


def test_tips_in_the_first_cell_settle():
    """Both tubes retracted to 1.0 / 1.5 mm beyond the exit (the env's smallest extension)
    with cells of 20 mm: no tie lies up to the innermost tip, so the tie gap is 0 and settling
    works (it took the maximum over an empty set of ties)."""
    p = presets.get("table1")
    L = np.asarray(p.robot.lengths)
    m = models.build(p.robot, segments_per_tube=10,
                     options=models.ModelOptions(max_exposed_length=float(L.max())))
    assert m.grid.h > 3e-3
    m.set_actuation([0.3, -0.2], -L + np.array([1.5e-3, 1.0e-3]))
    assert m.settle().converged
    assert m.tie_gap() == 0.0
    assert np.all(np.isfinite(m.tip_positions()))


def _long_four_tube_robot() -> Robot:
    """A held-out design of the robot family (seed 1,000,018) whose frame-skip MuJoCo dynamics
    blew up when the torsion factor of a cell jumped from 0 to 1 at a tip."""
    rows = ((1.78e-3, 1.50e-3, 63.18e9, 0.16979, 0.12967, 6.1015),
            (2.16e-3, 1.88e-3, 67.03e9, 0.15524, 0.02801, 15.729),
            (2.54e-3, 2.29e-3, 64.29e9, 0.00659, 0.13943, 4.8675),
            (3.00e-3, 2.67e-3, 61.85e9, 0.08038, 0.03583, 5.0944))
    return Robot(tubes=tuple(
        Tube(outer_diameter=od, inner_diameter=idd, youngs_modulus=e, straight_length=ls,
             curved_length=lc, precurvature=k, poisson_ratio=0.33, name=f"tube{i + 1}")
        for i, (od, idd, e, ls, lc, k) in enumerate(rows)))


def test_torsion_factor_grows_continuously_as_a_tip_enters_a_cell():
    """The torsion factor of a tip cell is the present fraction: just past a cell boundary it
    is ~0, not 1 (a jump couples the drifted free twist beyond the tip at once)."""
    robot = _long_four_tube_robot()
    g = grid.make_grid(float(robot.lengths[0]), 20)
    beta = np.array([-0.1869202, -0.1339263, -0.0983647, -0.0716014])
    tip4 = beta[3] + robot.lengths[3]
    j = int(np.ceil(tip4 / g.h))  # the next cell boundary ahead of tube 4's tip
    for eps in (1e-6 * g.h, 0.3 * g.h):
        b = beta.copy()
        b[3] += j * g.h + eps - tip4  # tube 4's tip eps into cell j (its neighbours stay ahead)
        cf = grid.cell_fields(g, robot, b)
        np.testing.assert_allclose(cf.twist[3, j], eps / g.h, rtol=1e-6)
        assert cf.twist[3, j + 1] == 0.0 and cf.twist[3, j - 1] == 1.0


def test_long_four_tube_rod_survives_its_outer_tip_entering_a_cell_with_two_tips():
    """Frame-skip dynamics (6 mj_steps per command, the env's MuJoCo dynamics) along the
    commands a policy gave on this design: at the last one the outer tube's tip enters the
    cell where two other tips lie. With a torsion factor jumping from 0 to 1 the rod blew up
    there (a vertex 2 m out, at any time step, damping or vertex mass); it now follows, its
    tip within the model's discretisation error (~1 mm at this coarse N = 20 on a 0.3 m grid)
    of the solver's."""
    robot = _long_four_tube_robot()
    alpha = np.array([[-2.06104, -2.66768, 2.77737, 3.14149],
                      [-1.96119, -2.57946, 2.68797, 3.05746],
                      [-1.86144, -2.48531, 2.59964, 2.96551],
                      [-1.76178, -2.38802, 2.51351, 2.87052],
                      [-1.66221, -2.28979, 2.42564, 2.77460],
                      [-1.56277, -2.19119, 2.33371, 2.67892]])
    beta = np.array([[-0.1789784, -0.1263847, -0.0997391, -0.0795719],
                     [-0.1809677, -0.1282970, -0.0993697, -0.0775809],
                     [-0.1829547, -0.1301940, -0.0990229, -0.0755883],
                     [-0.1849383, -0.1320829, -0.0986963, -0.0735947],
                     [-0.1869202, -0.1339263, -0.0983647, -0.0716014],
                     [-0.1889022, -0.1355885, -0.0983647, -0.0696101]])
    m = models.build(robot, segments_per_tube=20, rotations=alpha[0], translations=beta[0],
                     options=models.dynamics_options(
                         max_exposed_length=float(robot.lengths[0])))
    m.settle(models.SettleOptions(max_steps=3000))
    for a, b in zip(alpha[1:], beta[1:], strict=True):
        m.set_actuation(a, b)
        m.step(6)  # raises ModelInstabilityError on a blow-up
    m.settle(models.SettleOptions(max_steps=3000))
    ref = solve(robot, alpha[-1], beta[-1])
    assert ref.success and ref.stable
    assert np.linalg.norm(m.tip_positions()[0] - ref.tip_position) < 2e-3
