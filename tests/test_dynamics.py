"""Physical-time mode of the flex model (``ModelOptions(dynamics="physical")``) against closed
forms.

Integrator: MuJoCo's ``discrete`` (backward-Euler-like, implicit in position and velocity). It
adds a numerical damping ratio of omega dt / 2 to a mode of angular frequency omega and shifts
its frequency by O((omega dt)^2) (1e-5 relative at the steps used here); the tests account for
the first and choose dt so that the second is negligible.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import models

pytest.importorskip("mujoco")
if "flex" not in models.available_backends():  # pragma: no cover - MuJoCo 3.x
    pytest.skip("the physical mode needs the flex backend (MuJoCo >= 4)", allow_module_level=True)

from models.dynamics import (  # noqa: E402
    FrictionPoint,
    PhysicalOptions,
    TipMass,
    drive,
    modal_frequencies,
)
from solver import Robot, Tube, presets  # noqa: E402
from solver.tubes import ActuationError  # noqa: E402

RHO = 6450.0


def _tube(straight, curved, od=2.39e-3, idia=2.01e-3, name="tube"):
    return Tube(outer_diameter=od, inner_diameter=idia, youngs_modulus=58e9,
                shear_modulus=21.5e9, straight_length=straight, curved_length=curved,
                precurvature=0.0, name=name)


def _opts(dt, **phys):
    phys.setdefault("kelvin_voigt", 0.0)
    return models.ModelOptions(dynamics="physical", timestep=dt, physical=PhysicalOptions(**phys))


def test_options_and_bad_input():
    with pytest.raises(ValueError, match="dynamics must be one of"):
        models.ModelOptions(dynamics="fast")
    with pytest.raises(ValueError, match="need dynamics='physical'"):
        models.ModelOptions(physical=PhysicalOptions())
    for kw, match in [({"kelvin_voigt": -1.0}, "kelvin_voigt"), ({"friction": 2.0}, "friction"),
                      ({"densities": (0.0,)}, r"densities\[0\]"),
                      ({"transmission_elements": 0}, "transmission_elements"),
                      ({"tip_masses": (1.0,)}, "TipMass"),
                      ({"friction_points": (1.0,)}, "FrictionPoint")]:
        with pytest.raises(ValueError, match=match):
            PhysicalOptions(**kw)
    with pytest.raises(ValueError, match="regularisation"):
        FrictionPoint(tube=1, s=0.0, max_torque=1e-3, regularisation=0.0)
    with pytest.raises(ValueError, match="tube must be"):
        FrictionPoint(tube=0, s=0.0, max_torque=1e-3, regularisation=1.0)
    robot = Robot((_tube(0.1, 0.0),))
    with pytest.raises(ValueError, match="densities must have 1"):
        models.build(robot, segments_per_tube=10, options=_opts(1e-5, densities=(1.0, 2.0)))
    m = models.build(robot, segments_per_tube=10, translations=[-0.05],
                     options=_opts(1e-5, densities=(RHO,)))
    with pytest.raises(ActuationError, match="fixed at the build actuation"):
        m.set_actuation([0.0], [-0.06])
    with pytest.raises(NotImplementedError, match="start_from_static"):
        m.settle()
    with pytest.raises(ValueError, match="rates must be"):
        drive(m, [1.0, 2.0], 1e-3)


def test_mass_inertia_and_gravity_read_back():
    """Total vertex mass = rho A (exposed length) + tip body; total twist and transmission
    inertia = rho J L; MuJoCo's gravity is on (read back through the compiled model)."""
    p = presets.get("table2")
    beta = p.beta("full")
    marker = TipMass(mass=2e-4, polar_inertia=3e-9)
    opt = models.ModelOptions(dynamics="physical", timestep=1e-5, gravity=True,
                              physical=PhysicalOptions(densities=(6450.0, 6500.0),
                                                       tip_masses=(None, marker)))
    m = models.build(p.robot, segments_per_tube=20, translations=beta, options=opt)
    mj, tips = m.model, beta + p.robot.lengths
    np.testing.assert_allclose(mj.opt.gravity, (0.0, 0.0, -9.81))
    for i, (tube, rho) in enumerate(zip(p.robot.tubes, (6450.0, 6500.0), strict=True)):
        tb = m._tubes[i]
        area = math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4
        light = mj.body_mass[tb.vbody[-1]]  # the half edge beyond the tip
        mass = float(np.sum(mj.body_mass[tb.vbody[2:-1]]))
        expect = rho * area * (tips[i] - m.grid.h) + (marker.mass if i == 0 else 0.0)
        # vertex 1 (the clamp's cell [0, h]) is static; vertices beyond a tube's tip are light
        assert abs(mass - expect) < 40 * light + 1e-12 * expect, (i, mass, expect)
        inertia = float(np.sum(mj.dof_M0[tb.twist_dof[1:]]))
        rj = rho * tube.polar_moment
        assert inertia == pytest.approx(rj * (tips[i] - 0.5 * m.grid.h) +
                                        (marker.polar_inertia if i == 1 else 0.0),
                                        rel=2e-3, abs=40 * 1e-3 * rj * m.grid.h)


def _bending(tau, dt=2e-5, n=40):
    length = 0.2
    tube = _tube(0.0, length)
    m = models.build(Robot((tube,)), segments_per_tube=n,
                     options=_opts(dt, densities=(RHO,), kelvin_voigt=tau))
    s = m.grid.s_vertex[2:]
    m.data.qvel[m._tubes[0].vdof[:, 1]] = 0.01 * np.sin(3.0 * s / length)
    every, tip = 5, []
    for _ in range(int(0.06 / dt) // every):
        m.step(every)
        tip.append(m.tip_positions()[0, 1])
    f, zeta = modal_frequencies(np.array(tip), dt * every, 2)
    area = math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4
    c = math.sqrt(tube.bending_stiffness / (RHO * area))
    ref = np.array([1.875104, 4.694091]) ** 2 * c / (2 * math.pi * length ** 2)
    return f, zeta, ref


@pytest.mark.slow
def test_clamped_tube_bending_frequencies_and_kelvin_voigt_damping():
    """First two bending frequencies of a clamped straight tube (0.2 m, N = 40) within 1 % of
    Euler-Bernoulli (beta_n L = 1.8751, 4.6941; measured +0.03 % / +0.002 % without damping), and
    the damping ratio of each mode = (kelvin_voigt + dt) omega / 2 (Kelvin-Voigt plus the
    integrator's own) within 15 %."""
    tau, dt = 5e-5, 2e-5
    f, zeta, ref = _bending(tau, dt)
    wd = 2 * math.pi * ref
    assert np.all(np.abs(f / ref - 1) < 0.01), (f, ref)
    np.testing.assert_allclose(zeta, (tau + dt) * wd / 2, rtol=0.15)


def test_torsional_frequency_with_transmission():
    """A straight tube with a 0.15 m transmission and 0.15 m in front (clamped at its actuator,
    free tip) after a base step: the first two torsional frequencies of the clamped-free shaft,
    (2k - 1) sqrt(G / rho) / (4 L) = 1521.5 / 4564.4 Hz, within 1 % (measured -0.02 % / -0.14 %
    with 12 transmission elements and 20 segments)."""
    dt = 1e-6
    shaft = _tube(0.3, 0.0)
    m = models.build(Robot((shaft,)), segments_per_tube=20, translations=[-0.15],
                     options=_opts(dt, densities=(RHO,)))
    m.set_actuation([0.01])
    psi = []
    for _ in range(int(1.4e-3 / dt) // 2):
        m.step(2)
        psi.append(m.psi_at_tips()[0])
    f, _ = modal_frequencies(np.array(psi), 2 * dt, 2)
    ref = np.array([1.0, 3.0]) * math.sqrt(shaft.shear / RHO) / 1.2
    assert np.all(np.abs(f / ref - 1) < 0.01), (f, ref)
    # the actuator holds the commanded angle and the mean twist is the step
    assert abs(m.chain_angles(0)[0] - 0.01) < 1e-6
    assert abs(np.mean(psi) - 0.01) < 1e-3


def _coaxial(opts):
    wire = _tube(0.15, 0.0, od=1.6e-3, idia=0.0, name="wire")
    outer = _tube(0.1, 0.0, name="tube")
    robot = Robot((wire, outer))
    return models.build(robot, segments_per_tube=20, translations=[-0.05, 0.0], options=opts)


@pytest.mark.parametrize("kind", ["viscous", "coulomb"])
def test_friction_torque_twists_the_driven_wire(kind):
    """A straight wire turned at 10 rad/s inside a clamped straight tube (overlap L = 0.1 m,
    transmission Lt = 0.05 m). Viscous friction per length c: the wire carries the torque
    q = c omega per length, so in steady state its tip lags its actuator by
    q L (Lt + L / 2) / GJ. A regularised Coulomb point T at the tube's tip: the lag is
    T_eff (Lt + L) / GJ, T_eff = T omega / sqrt(omega^2 + eps^2). The reaction twists the tube
    (clamped at the exit) by q L^2 / (2 GJ_2), resp. T_eff L / GJ_2. Within 1 %
    (measured: 1e-6 relative for the point; the uniform torque is lumped per edge)."""
    omega, length, lt = 10.0, 0.1, 0.05
    if kind == "viscous":
        c = 1e-3
        m = _coaxial(_opts(1e-5, densities=(RHO, RHO), friction=c))
        q = c * omega
        expect = q * length * (lt + length / 2)
        dragged = q * length ** 2 / 2  # the reaction twists the tube clamped at the exit
    else:
        tmax, eps = 1e-3, 5.0
        pt = FrictionPoint(tube=1, s=length, max_torque=tmax, regularisation=eps)
        m = _coaxial(_opts(1e-5, densities=(RHO, RHO), friction_points=(pt,)))
        t_eff = tmax * omega / math.hypot(omega, eps)
        expect = t_eff * (lt + length)
        dragged = t_eff * length
    gj = m.robot.torsional_stiffness
    traj = drive(m, [omega, 0.0], 5e-3, record_every=10)
    lag = traj.rotations[-1, 0] - traj.psi_tips[-1, 0]
    assert lag == pytest.approx(expect / gj[0], rel=0.01), (lag, expect / gj[0])
    assert traj.psi_tips[-1, 1] == pytest.approx(dragged / gj[1], rel=0.01)


@pytest.mark.slow
def test_s_curve_dynamic_snap_against_till():
    """The S-curve robot driven at 10 rad/s through its fold (N = 40, dt = 2e-6 s, Till et al.'s
    densities, tip markers, gravity and friction law), against his published trajectory put
    through the same definitions (scripts/dynamics_snap.py::TILL_PUBLISHED). Measured (start at
    202 deg): lag 0.84 deg frictionless / 3.20 deg with friction (Till: ~0.8 / 3.11), first
    overshoot 355.4 (355.3) deg, ringing 1950 (1943) Hz, late ringing 298.8-301.4
    (298.5-301.7) deg. Tolerances:
    0.3 deg on the lags and 3 deg on the angles (the integrator's first-order numerical damping
    and the base friction point's moment frozen at the fold), 5 % on the frequency."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import dynamics_snap as ds

    fold = ds.static_fold()
    free = ds.snap_run(friction=False, timestep=2e-6, start_deg=203.0, duration=0.0145,
                       fold=fold)
    fric = ds.snap_run(friction=True, timestep=2e-6, start_deg=203.0, duration=0.0145,
                       fold=fold)
    till = ds.TILL_PUBLISHED
    assert abs(free["lag_deg"] - ds.TILL["lag_inertia_deg"]) < 0.3, free["lag_deg"]
    assert abs(fric["lag_deg"] - till["lag_deg"]) < 0.3, fric["lag_deg"]
    assert abs(fric["overshoot_deg"] - till["overshoot_deg"]) < 3.0, fric["overshoot_deg"]
    assert fric["ringing_hz"] == pytest.approx(till["ringing_hz"], rel=0.05)
    assert abs(fric["late_min_deg"] - till["late_min_deg"]) < 3.0
    assert abs(fric["late_max_deg"] - till["late_max_deg"]) < 3.0
    # friction is what damps the ringing: nearly undamped without it
    assert free["ringing_damping_ratio"] < 0.3 * fric["ringing_damping_ratio"]


def test_physical_model_shares_the_static_equilibrium():
    """Started from a settled quasi-static model (S-curve robot, theta0 = 120 deg, N = 12), the
    physical model is at rest: the statics do not depend on the time model (gravity off). Over
    2 ms (a period of the first bending mode) the tip stays within 0.5 um and theta within
    0.002 deg (the quasi-static settle's own tolerance is ~0.1-0.2 um; theta measured 0.0002 deg
    with hard ties, 0.035 deg with MuJoCo's default equality impedance)."""
    from models.dynamics import start_from_static

    p = presets.get("s_curve")
    static = models.build(p.robot, segments_per_tube=12, translations=p.beta())
    for a in (40.0, 80.0, 120.0):
        static.set_actuation([-a * math.pi / 180, 0.0])
        assert static.settle(models.SettleOptions(tip_speed_tol=1e-7, residual_tol=1e-10,
                                                  patience=20)).converged
    opt = models.ModelOptions(dynamics="physical", timestep=1e-5, physical=PhysicalOptions(
        densities=presets.S_CURVE_DENSITIES))
    m = models.build(p.robot, segments_per_tube=12, translations=p.beta(),
                     rotations=static.rotations, options=opt)
    start_from_static(m, static)
    tip0, psi0 = m.tip_positions()[0], m.psi_at_tips()
    # (the static model's xpos is one settle step behind its qpos: ~1 nm)
    np.testing.assert_allclose(tip0, static.tip_positions()[0], rtol=0, atol=1e-8)
    traj = drive(m, [0.0, 0.0], 2e-3, record_every=20)
    drift = np.max(np.linalg.norm(traj.tip_positions[:, 0] - tip0, axis=1))
    assert drift < 5e-7, drift
    theta = traj.theta_at(1) - (psi0[1] - psi0[0])
    assert np.max(np.abs(theta)) < 0.002 * math.pi / 180, np.max(np.abs(theta))
