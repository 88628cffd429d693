"""The cable backend's own parts (models/cable.py, models/cable_correction.py; MuJoCo 3.x with
the cable plugin, e.g. ``mujoco==3.17.0``): the plugin layout read back through MuJoCo, the
exact-gradient torque correction and its process-wide callback, telescoping by re-initialising
the plugin, and the environments on this backend. The cases both backends share are in
tests/test_backends.py.

Skipped on a MuJoCo without the cable plugin (4.0 removed it); ``make test`` runs this file in a
second environment with ``mujoco==3.17.0``.

Tolerances, from the discretisation (measured numbers in ``models/README.md``, "Cable backend"):
telescoping (tips anywhere inside cells; cut cells as series springs, models.grid.cell_fields) is
second order, measured tip error 0.43 / 0.074 / 0.020 / 0.0064 mm at N = 10 / 20 / 40 / 80
(fitted order 2.0, err <= 1.1 h^2 [m]); tolerance 2.5 h^2 and order >= 1.5 (plain presence
scaling is first order: 0.74 / 0.49 / 0.39 / 0.071 mm, order 1.05). Three tubes (N = 40):
0.0006-0.0026 mm (<= 0.004 % of the exposed length); tolerance 0.02 %.
"""

from __future__ import annotations

import copy
import gc
import math

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

import models  # noqa: E402
from models import cable, cable_correction, grid  # noqa: E402

if not cable.plugin_available():
    pytest.skip(f"the cable backend needs MuJoCo 3.x with {cable.PLUGIN} (installed "
                f"{mujoco.__version__})", allow_module_level=True)

from solver import presets, solve  # noqa: E402
from solver.units import DEG  # noqa: E402


def build(robot, n, rotations=None, translations=None, **options):
    return models.build(robot, segments_per_tube=n, backend="cable", rotations=rotations,
                        translations=translations, options=cable.CableOptions(**options))


@pytest.fixture(scope="module")
def table1():
    return presets.get("table1")


def test_stiffness_layout_and_names_read_back(table1):
    robot = table1.robot
    m = build(robot, 10)
    mj, h = m.model, m.grid.h
    assert isinstance(m, cable.CableRodModel) and m.backend == "cable"
    for i, tube in enumerate(robot.tubes, start=1):
        ids = [mj.body(f"tube{i}_seg{k:03d}").id for k in range(11)]
        assert np.all(np.diff(ids) == 1)  # one consecutive chain (the plugin's requirement)
        assert all(mj.body_parentid[b] == a for a, b in zip(ids[:-1], ids[1:], strict=True))
        assert mj.site(f"tube{i}_tip").id >= 0 and mj.joint(f"tube{i}_twist_0").id >= 0
        np.testing.assert_allclose(mj.body_pos[ids[1:]], [[h, 0, 0]] * 10, atol=1e-15)
        # plugin moduli x capsule radius give the annulus' EI and GJ (joint stiffness K / h)
        k = m.correction.stiffness[(i - 1) * 10:i * 10]
        frac = grid.presence(m.grid, tube.length)
        live = frac > 0.5
        np.testing.assert_allclose(k[live, 0], tube.torsional_stiffness, rtol=1e-12)
        np.testing.assert_allclose(k[live, 1:], tube.bending_stiffness, rtol=1e-12)
    # the plugin itself: from the rest shape, a small bend of tube 1's joint 3 gives EI w / h
    d = m.data
    d.qpos[m.correction.qidx] = [1.0, 0.0, 0.0, 0.0]
    adr = mj.joint("tube1_ball003").qposadr[0]
    dof = mj.joint("tube1_ball003").dofadr[0]
    w = np.array([0.0, 1e-4, 0.0])
    d.qpos[adr:adr + 4] = cable_correction.quat_mul(d.qpos[adr:adr + 4][None],
                                                    cable_correction.quat_exp(w[None]))[0]
    mujoco.mj_forward(mj, d)
    moment = d.qfrc_passive[dof + 1]
    assert moment == pytest.approx(-robot.tubes[0].bending_stiffness * 1e-4 / h, rel=1e-3)
    # ties: zero compiled anchor offsets (else MuJoCo keeps the starting offset silently)
    ties = [e for e in range(mj.neq) if mj.eq_type[e] == mujoco.mjtEq.mjEQ_CONNECT]
    assert len(ties) == 10
    np.testing.assert_allclose(mj.eq_data[ties[0], 0:6], 0.0, atol=0)
    np.testing.assert_allclose(mj.eq_data[mj.equality("tube2_tieend").id, 3:6], [h / 2, 0, 0])
    xml = m.to_xml()
    assert "tube2_tie007" in xml and 'angle="radian"' in xml and cable.PLUGIN in xml


def test_correction_makes_the_force_the_energy_gradient(table1):
    """Finite differences of the plugin's energy: with the correction the passive force at every
    ball dof is -dE/dq to 1e-9 relative; the plugin as shipped is off by > 1 %."""
    m = build(table1.robot, 8, rotations=[-2.0, 0.0])
    m.step(20)
    mj, d = m.model, m.data
    d.qvel[:] = 0.0

    def passive(corrected):
        m.torque_correction = corrected
        with cable_correction.installed():
            mujoco.mj_forward(mj, d)
        return d.qfrc_passive.copy()

    f_corr, f_plugin = passive(True), passive(False)
    eps, err_c, err_p, scale = 1e-6, 0.0, 0.0, 0.0
    corr = m.correction
    for qa, da in zip(corr.qadr, corr.dadr, strict=True):
        q0 = d.qpos[qa:qa + 4].copy()
        for k in range(3):
            e = []
            for sgn in (1.0, -1.0):
                dv = np.zeros((1, 3))
                dv[0, k] = sgn * eps
                d.qpos[qa:qa + 4] = cable_correction.quat_mul(
                    q0[None], cable_correction.quat_exp(dv))[0]
                mujoco.mj_kinematics(mj, d)
                e.append(m.energy())
            d.qpos[qa:qa + 4] = q0
            grad = -(e[0] - e[1]) / (2 * eps)
            err_c = max(err_c, abs(f_corr[da + k] - grad))
            err_p = max(err_p, abs(f_plugin[da + k] - grad))
            scale = max(scale, abs(grad))
    assert err_c < 1e-9 * scale + 1e-10
    assert err_p > 1e-2 * scale


@pytest.mark.parametrize("theta0_deg", [60.0, 120.0, 170.0])
def test_plugin_as_shipped_misses_theta(table1, theta0_deg):
    """Without the torque correction the plugin's first-order twist error shows: theta(L) more
    than 1 deg off at N = 20 (measured 2.1-3.8 deg; corrected <= 0.12 deg,
    tests/test_backends.py)."""
    rot = [-theta0_deg * DEG, 0.0]
    shipped = build(table1.robot, 20, rotations=rot, torque_correction=False)
    assert shipped.settle().converged
    cs = models.compare(shipped.backbone(), solve(table1.robot, rot))
    assert cs.theta_tip_error > 1.0 * DEG, cs


def test_models_coexist_and_the_callback_is_scoped(table1):
    """Two cable models alive at once, stepped interleaved, each equal to a solo run; the global
    passive callback is installed only inside steps (models compile between steps); a raw
    mj_step outside it is the plugin as shipped; dead models leave the registry."""
    rot_a, rot_b = [-2.0, 0.0], [1.0, -0.5]
    solo = build(table1.robot, 10, rotations=rot_a)
    solo.step(40)
    ref_a = solo.data.qpos.copy()
    a = build(table1.robot, 10, rotations=rot_a)
    b = build(table1.robot, 12, rotations=rot_b, torque_correction=False)
    c = build(table1.robot, 12, rotations=rot_b)
    for _ in range(20):
        a.step(2)
        b.step(1)
        c.step(1)
        assert mujoco.get_mjcb_passive() is None
    np.testing.assert_array_equal(a.data.qpos, ref_a)
    assert b.correction.calls == 0 and c.correction.calls > 0
    assert not np.allclose(b.data.qpos, c.data.qpos, atol=1e-6)  # corrected differs
    other = models.build(table1.robot, segments_per_tube=10, backend="cable")  # compiles fine
    # outside installed(): the plugin as shipped
    c.step(1)
    with cable_correction.installed():
        mujoco.mj_forward(c.model, c.data)
    corrected = c.data.qfrc_passive.copy()
    mujoco.mj_forward(c.model, c.data)
    assert np.max(np.abs(corrected - c.data.qfrc_passive)) > 1e-6
    # a copied MjModel has another address: never corrected
    m2 = copy.copy(c.model)
    assert m2._address != c.model._address
    n = cable_correction.registered_count()
    del other, m2
    gc.collect()
    assert cable_correction.registered_count() == n - 1
    # a callback installed by someone else is chained inside steps and restored after
    seen = []
    mujoco.set_mjcb_passive(lambda m, d: seen.append(m._address))
    try:
        a.step(1)
        assert a.model._address in seen
        assert mujoco.get_mjcb_passive() is not cable_correction._dispatch
    finally:
        mujoco.set_mjcb_passive(None)


def test_telescoping_second_order_and_equal_to_a_fresh_build(table1):
    """Translating tubes on a running model (rest rotations and cut-cell stiffness re-read by the
    plugin) ends where a model built at that actuation ends and keeps the MjData object; with
    both tips inside cells the error is second order (<= 2.5 h^2, order >= 1.5 over N = 10..40).
    """
    robot = table1.robot
    rot = [-60 * DEG, 0.0]
    x = 0.0229  # tips at 0.885 and 0.585 of s_max: inside cells for every N below
    beta = np.array([-x, -x])
    opts = {"max_exposed_length": 0.2}
    ref = solve(robot, rot, beta)
    m = build(robot, 20, rotations=rot, **opts)
    data = m.data
    assert m.settle().converged
    for t in np.linspace(0.0, 1.0, 11)[1:]:
        m.set_actuation(rot, t * beta)
        m.step(10)
    assert m.data is data
    assert m.settle(models.SettleOptions(tip_speed_tol=1e-6)).converged
    fresh = build(robot, 20, rotations=rot, translations=beta, **opts)
    assert fresh.settle(models.SettleOptions(tip_speed_tol=1e-6)).converged
    assert np.linalg.norm(m.backbone().tip_position - fresh.backbone().tip_position) < 2e-6
    errs = []
    for n in (10, 20, 40):
        mm = build(robot, n, rotations=rot, translations=beta, **opts) if n != 20 else fresh
        if n != 20:
            assert mm.settle(models.SettleOptions(tip_speed_tol=1e-6)).converged
        c = models.compare(mm.backbone(), ref)
        assert c.tip_error <= 2.5 * mm.grid.h ** 2, (n, c)
        errs.append(c.tip_error)
    order = -np.polyfit(np.log([10, 20, 40]), np.log(errs), 1)[0]
    assert order >= 1.5, (errs, order)


def test_three_tube_static():
    """Three tubes with transmissions, N = 40: tip <= 0.02 % of the exposed length (measured
    0.0018 mm = 0.003 %)."""
    p = presets.get("three_tube")
    beta, rot = p.beta("default"), [0.6, -0.4, 0.2]
    m = build(p.robot, 40, rotations=rot, translations=beta)
    assert m.settle().converged
    c = models.compare(m.backbone(), solve(p.robot, rot, beta))
    assert c.tip_error <= 0.0002 * (beta[0] + p.robot.lengths[0]), c


@pytest.mark.slow
def test_table1_snap_near_fold(table1):
    """Rotating the wire slowly past 180 deg the model snaps within 1.5 deg of the solver's fold
    (192.29 deg)."""
    m = build(table1.robot, 20, rotations=[-170 * DEG, 0.0])
    assert m.settle().converged

    def theta():
        return math.degrees(m.backbone().theta_tip)

    prev, snap = theta(), None
    for x in np.arange(170.0, 200.0, 0.05):
        m.set_actuation([-x * DEG, 0.0])
        m.step(40)
        th = theta()
        if abs(th - prev) > 30.0:
            snap = x
            break
        prev = th
    assert snap is not None and abs(snap - 192.29) <= 1.5, snap


def test_cable_options(table1):
    robot = table1.robot
    with pytest.raises(ValueError, match="inertia_time"):
        cable.CableOptions(inertia_time=0.0)
    with pytest.raises(ValueError, match="eq_impedance"):
        cable.CableOptions(eq_impedance=1.0)
    with pytest.raises(ValueError, match="torque_correction"):
        cable.CableOptions(torque_correction="yes")
    # a plain ModelOptions carries over the shared fields it changed; the rest are cable defaults
    m = models.build(robot, segments_per_tube=10, backend="cable",
                     options=models.ModelOptions(timestep=5e-4))
    assert m.model.opt.timestep == 5e-4 and m.options.torque_correction
    assert m.options.tie_gain == cable.CableOptions().tie_gain


def test_environment_runs_on_the_cable_backend():
    """On MuJoCo 3.x the environments' MuJoCo dynamics use the cable backend (with its own
    body masses: the flex rods' quasi-static mass scaling is below MuJoCo's minimum for cable
    bodies). Random actions run without failures, and once the actions stop the tip settles to
    the solver's equilibrium within the 20-segment discretisation error (0.1-0.2 mm for these
    tubes, as the accuracy tests above)."""
    gym = pytest.importorskip("gymnasium")
    import cannula_env

    env = gym.make(cannula_env.ENV_IDS[1], dynamics="mujoco", max_episode_steps=200)
    env.reset(seed=0)
    assert isinstance(env.unwrapped.dynamics.rod, cable.CableRodModel)
    rng = np.random.default_rng(0)
    for _ in range(30):
        _, _, _, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert not trunc and info["dynamics_ok"]
    for _ in range(40):
        _, _, _, _, info = env.step(np.zeros(6, np.float32))
    ref = solve(env.unwrapped.robot, info["rotations"], info["translations"])
    assert np.linalg.norm(ref.tip_position - info["tip_position"]) < 0.3e-3
