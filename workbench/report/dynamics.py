"""Report section "dynamics": the physical-time MuJoCo model (``ModelOptions(dynamics=
"physical")``, :mod:`models.dynamics`) on the S-curve snap and on free vibration.

Also the computations behind ``scripts/dynamics_snap.py`` (which writes the full-resolution
data): numpy, ``solver`` and ``models`` only at import; matplotlib is imported by the figure
functions.

* :func:`free_vibration` — a clamped straight tube released from an initial velocity: the first
  two bending frequencies against Euler-Bernoulli (beta_n L = 1.8751, 4.6941), and a tube with a
  transmission given a base step: its first two torsional frequencies against the clamped-free
  shaft, (2n - 1) sqrt(G / rho) / (4 L).
* :func:`snap_run` — the S-curve robot of Till et al. (T-RO 2020; ``presets.get("s_curve")``)
  driven at 10 rad/s through its fold, with and without inter-tube friction: theta at the
  tube's tip against the base angle, the lag of the snap behind the static fold, the ringing
  after it (:func:`snap_metrics`), optionally the backbone at frame times for an animation.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

import models
from models.dynamics import (
    FrictionPoint,
    PhysicalOptions,
    TipMass,
    drive,
    modal_frequencies,
    start_from_static,
)
from solver import Robot, Tube, follow, presets, solve
from solver.units import DEG

from .core import Check, Figure, ReportContext, SectionResult, Table

__all__ = ["MU_PRIME", "EPS", "TILL", "TILL_PUBLISHED", "free_vibration", "till_friction_points",
           "static_fold", "static_branch", "snap_run", "snap_metrics", "till_run", "section"]

#: Till et al.'s friction law (dynamic friction coefficient mu', smoothing eps [rad/s])
MU_PRIME, EPS = 0.008, 300.0
#: Till et al.'s dynamic model at 10 rad/s, as measured with the public code (the project's
#: shared notes): lag of the snap behind the static fold (total, inertia only, friction share)
#: and the range theta at the tube's tip rings in after the snap [deg]
TILL = {"lag_deg": 3.06, "lag_inertia_deg": 0.8, "lag_friction_deg": 2.3,
        "ringing_deg": (297.4, 301.7)}
#: :func:`snap_metrics` of Till et al.'s published trajectory (``till_run``; his model with
#: friction, theta_f.dat / theta_b.dat of JohnDTill/ConcentricTubeDynamics, 02_Blender)
TILL_PUBLISHED = {"lag_deg": 3.110, "overshoot_deg": 355.27, "first_trough_deg": 237.91,
                  "ringing_hz": 1943.2, "ringing_damping_ratio": 0.111, "late_min_deg": 298.47,
                  "late_max_deg": 301.74}
#: Euler-Bernoulli clamped-free roots beta_n L
BETA_L = (1.875104, 4.694091)


# ---- free vibration --------------------------------------------------------------------------
def free_vibration(segments: int = 40, torsion_duration: float = 4e-3) -> dict[str, Any]:
    """Bending and torsional frequencies of straight tubes against their closed forms.

    Bending: a 0.2 m clamped tube (``segments``), dt = 2e-5 s over 0.06 s (two periods of the
    first mode). Torsion: a 0.3 m straight tube with a 0.15 m transmission, ``segments // 2``,
    dt = 1e-6 s over ``torsion_duration`` [s] after a 0.01 rad base step.
    """
    rho, length = 6450.0, 0.2
    tube = Tube(outer_diameter=2.39e-3, inner_diameter=2.01e-3, youngs_modulus=58e9,
                shear_modulus=21.5e9, straight_length=0.0, curved_length=length,
                precurvature=0.0, name="tube")
    area = math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4
    dt, every = 2e-5, 5
    opt = models.ModelOptions(dynamics="physical", timestep=dt,
                              physical=PhysicalOptions(densities=(rho,), kelvin_voigt=0.0))
    m = models.build(Robot((tube,)), segments_per_tube=segments, options=opt)
    s = m.grid.s_vertex[2:]
    vy = m._tubes[0].vdof[:, 1]
    m.data.qvel[vy] = 0.01 * np.sin(3.0 * s / length)  # holds the first two modes
    tip = []
    for _ in range(int(0.06 / dt) // every):
        m.step(every)
        tip.append(float(m.tip_positions()[0, 1]))
    f_b, z_b = modal_frequencies(np.array(tip), dt * every, 2)
    c = math.sqrt(tube.bending_stiffness / (rho * area))
    ref_b = np.array(BETA_L) ** 2 * c / (2 * math.pi * length ** 2)

    shaft = tube.with_(straight_length=0.3, curved_length=0.0)
    dt_t = 1e-6
    opt_t = models.ModelOptions(dynamics="physical", timestep=dt_t,
                                physical=PhysicalOptions(densities=(rho,), kelvin_voigt=0.0))
    mt = models.build(Robot((shaft,)), segments_per_tube=max(10, segments // 2),
                      translations=[-0.15], options=opt_t)
    mt.set_actuation([0.01])  # base step
    psi = []
    for _ in range(int(torsion_duration / dt_t) // 2):
        mt.step(2)
        psi.append(float(mt.psi_at_tips()[0]))
    f_t, z_t = modal_frequencies(np.array(psi), dt_t * 2, 2)
    ref_t = np.array([1.0, 3.0]) * math.sqrt(tube.shear / rho) / (4 * 0.3)
    return {"bending": {"segments": segments, "length_m": length, "timestep_s": dt,
                        "model_hz": f_b.tolist(), "euler_bernoulli_hz": ref_b.tolist(),
                        "rel_error": (f_b / ref_b - 1).tolist(), "damping_ratio": z_b.tolist(),
                        "t_s": (np.arange(1, len(tip) + 1) * dt * every).tolist(),
                        "tip_y_m": tip},
            "torsion": {"segments": max(10, segments // 2), "transmission_elements":
                        PhysicalOptions().transmission_elements, "length_m": 0.3,
                        "transmission_m": 0.15, "timestep_s": dt_t, "model_hz": f_t.tolist(),
                        "shaft_hz": ref_t.tolist(), "rel_error": (f_t / ref_t - 1).tolist(),
                        "damping_ratio": z_t.tolist(),
                        "t_s": (np.arange(1, len(psi) + 1) * dt_t * 2).tolist(),
                        "psi_rad": psi}}


# ---- the S-curve snap ------------------------------------------------------------------------
def till_friction_points(robot: Robot, beta: np.ndarray, fold_deg: float) -> tuple:
    """Till et al.'s friction points (every jump of a precurvature, the base and the tube's tip)
    with max torque mu' x the bending moment the tubes transfer there (from the solver's
    equilibrium at the static fold) and his smoothing eps."""
    wire, tube = robot.tubes
    ei0, ei1 = wire.bending_stiffness, tube.bending_stiffness
    series = ei0 * ei1 / (ei0 + ei1)
    s_wire = beta[0] + wire.straight_length
    k_wire = float(wire.precurvature_at([0.0])[0, 0])
    k_tube = float(tube.constant_precurvature[0])  # type: ignore[index]
    # a jump du* of one tube transfers series x du* (the moment balance of the two tubes)
    pts = [(s_wire, series * k_wire), (s_wire + wire.precurvature_breaks[0], series * k_wire),
           (beta[1] + tube.straight_length, series * k_tube),
           (beta[1] + tube.length, series * k_tube)]
    ref = solve(robot, [-fold_deg * DEG, 0.0], beta)
    m_base = ei0 * float(np.linalg.norm(ref.curvature[0, :2]))  # the wire's moment at the exit
    pts.append((0.0, m_base))
    return tuple(FrictionPoint(tube=1, s=float(s), max_torque=MU_PRIME * float(mt),
                               regularisation=EPS) for s, mt in pts)


def _theta_tip_deg(r: Any) -> float:
    """theta = psi_2 - psi_1 at the tube's tip [deg] of a two-tube SolveResult."""
    k = r.tip_index[1]
    return float((r.twist[1, k] - r.twist[0, k]) / DEG)


def static_fold() -> dict[str, Any]:
    """The solver's fold of the S-curve robot (default settings) and the states around it."""
    p = presets.get("s_curve")
    rot = np.array([[-150 * DEG, 0.0], [-230 * DEG, 0.0]])
    res = follow(p.robot, (rot, np.tile(p.beta(), (2, 1))))
    sn = res.snaps[0]
    th = (sn.rotations[1] - sn.rotations[0]) / DEG
    return {"fold_deg": float(th), "theta_before_deg": _theta_tip_deg(sn.before),
            "theta_after_deg": _theta_tip_deg(sn.after)}


def static_branch(lo: float, hi: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Base angles [deg] and theta at the tube's tip [deg] of the quasi-static solver, followed
    from theta0 = 0 (the unique equilibrium) and reported from ``lo`` to ``hi`` every ``step``;
    it snaps at the fold (theta jumps there)."""
    p = presets.get("s_curve")
    angles = np.r_[0.0, np.arange(lo, hi + 1e-9, step)]
    rot = np.stack([-angles * DEG, np.zeros_like(angles)], axis=1)
    res = follow(p.robot, (rot, np.tile(p.beta(), (len(angles), 1))))
    theta = np.unwrap(np.array([_theta_tip_deg(s) for s in res.states]) * DEG) / DEG
    return angles[1:], theta[1:]


def snap_run(*, friction: bool, segments: int = 40, rate: float = 10.0, start_deg: float = 200.0,
             duration: float = 0.025, timestep: float = 1e-5, kelvin_voigt: float = 0.0,
             fold: dict[str, Any] | None = None, frames: int = 0,
             frame_window: tuple[float, float] | None = None) -> dict[str, Any]:
    """Drive the S-curve wire at ``rate`` [rad/s] from a static state at ``start_deg`` through
    the fold; returns the trajectory and the snap's numbers (lag, ringing).

    With ``frames`` > 0 the run also keeps the backbone (``frame_positions`` (frames, m, 3)
    [m], ``frame_t`` [s], ``frame_base_deg``) at ``frames`` equally spaced times of
    ``frame_window`` (start, end) [s] from the start (default the whole run).
    """
    p = presets.get("s_curve")
    robot, beta = p.robot, p.beta()
    fold = fold or static_fold()
    t0 = time.perf_counter()
    static = models.build(robot, segments_per_tube=segments, translations=beta)
    for x in np.arange(10.0, start_deg + 1e-9, 10.0):
        static.set_actuation([-x * DEG, 0.0])
        static.settle()
    static.set_actuation([-start_deg * DEG, 0.0])
    static.settle()
    markers = tuple(TipMass.ring(mass, ro, tube.outer_diameter / 2)
                    for (mass, ro, _), tube in zip(presets.S_CURVE_MARKERS, robot.tubes,
                                                   strict=True))
    phys = PhysicalOptions(densities=presets.S_CURVE_DENSITIES, kelvin_voigt=kelvin_voigt,
                           tip_masses=markers,
                           friction_points=till_friction_points(robot, beta, fold["fold_deg"])
                           if friction else ())
    opt = models.ModelOptions(dynamics="physical", timestep=timestep, gravity=True,
                              gravity_vector=(0.0, -9.81, 0.0), physical=phys)
    model = models.build(robot, segments_per_tube=segments, translations=beta,
                         rotations=[-start_deg * DEG, 0.0], options=opt)
    start_from_static(model, static)
    every = max(1, int(round(2e-5 / timestep)))
    rates = [-rate, 0.0]
    # the run in pieces of whole recording intervals (drive continues from the model's state
    # and commanded angles at every call): the backbone is kept after each frame's piece
    rec = every * timestep
    n_rec = int(round(duration / rec))
    w0, w1 = frame_window if frame_window is not None else (0.0, duration)
    shots = {int(round((w0 + j * (w1 - w0) / frames) / rec)) for j in range(1, frames + 1)} \
        if frames > 0 else set()
    shots = {min(max(c, 1), n_rec) for c in shots}
    cuts = sorted({0, n_rec} | shots)
    ts, rots, tips, psis, frame_pos, frame_t = [], [], [], [], [], []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        tr = drive(model, rates, (b - a) * rec, record_every=every)
        ts.append(tr.t + a * rec)
        rots.append(tr.rotations)
        tips.append(tr.tip_positions)
        psis.append(tr.psi_tips)
        if b in shots:
            frame_pos.append(model.backbone().positions.copy())
            frame_t.append(b * rec)
    wall = time.perf_counter() - t0
    t = np.concatenate(ts)
    rotations = np.concatenate(rots)
    psi = np.concatenate(psis)
    base = (rotations[:, 1] - rotations[:, 0]) / DEG
    theta = np.unwrap(psi[:, 1] - psi[:, 0]) / DEG
    tip = np.concatenate(tips)[:, 0]
    out = {"friction": friction, "segments": segments, "rate_rad_s": rate,
           "timestep_s": timestep, "kelvin_voigt_s": kelvin_voigt, "wall_s": wall,
           "static_fold_deg": fold["fold_deg"], "t_s": t.tolist(), "base_deg": base.tolist(),
           "theta_deg": theta.tolist(), "tip_m": tip.tolist()}
    if frames > 0:
        ft = np.array(frame_t)
        out.update(frame_positions=np.array(frame_pos), frame_t=ft,
                   frame_base_deg=start_deg + rate * ft / DEG)
    out.update(snap_metrics(t, base, theta, fold))
    return out


def snap_metrics(t: np.ndarray, base: np.ndarray, theta: np.ndarray,
                 fold: dict[str, Any]) -> dict[str, float]:
    """Numbers of one snap from theta at the tube's tip [deg] against time [s] and base angle
    [deg] (the same definitions for the model and for Till et al.'s published trajectory).

    * snap: theta crosses the middle of the static pre- and post-snap values at the fold; the
      lag is the base angle there minus the static fold;
    * first overshoot and first trough after the snap;
    * ringing: frequency and damping ratio of theta over [0.5, 5.5] ms after the snap (matrix
      pencil, one mode); late range: min / max of theta over [3.5, 5.5] ms after the snap.
    """
    mid = 0.5 * (fold["theta_before_deg"] + fold["theta_after_deg"])
    k = int(np.argmax(theta > mid))
    if theta[k] <= mid:
        raise RuntimeError(f"no snap in the run (theta reached {theta.max():.1f} deg)")
    w = (mid - theta[k - 1]) / (theta[k] - theta[k - 1])
    base_snap = float(base[k - 1] + w * (base[k] - base[k - 1]))
    t_snap = float(t[k - 1] + w * (t[k] - t[k - 1]))
    dt_rec = float(t[1] - t[0])
    after = t > t_snap
    peak = int(np.argmax(np.where(after, theta, -np.inf)))
    trough = peak + int(np.argmin(theta[peak:peak + int(round(1e-3 / dt_rec))]))
    win = (t > t_snap + 0.5e-3) & (t < t_snap + 5.5e-3)
    late = (t > t_snap + 3.5e-3) & (t < t_snap + 5.5e-3)
    try:
        f_ring, z_ring = modal_frequencies(theta[win], dt_rec, 1)
        ring_hz, ring_zeta = float(f_ring[0]), float(z_ring[0])
    except ValueError:
        ring_hz = ring_zeta = float("nan")
    return {"snap_base_deg": base_snap, "lag_deg": base_snap - fold["fold_deg"],
            "t_snap_s": t_snap, "overshoot_deg": float(theta[peak]),
            "first_trough_deg": float(theta[trough]),
            "ringing_min_deg": float(theta[win].min()), "ringing_max_deg": float(theta[win].max()),
            "ringing_hz": ring_hz, "ringing_damping_ratio": ring_zeta,
            "late_min_deg": float(theta[late].min()) if late.any() else float("nan"),
            "late_max_deg": float(theta[late].max()) if late.any() else float("nan")}


def till_run(directory: Any, fold: dict[str, Any]) -> dict[str, Any]:
    """Till et al.'s published snap (``theta_f.dat``, ``theta_b.dat`` of
    JohnDTill/ConcentricTubeDynamics, folder 02_Blender: his model with friction, dt = 1e-5 s;
    not shipped here) through :func:`snap_metrics`."""
    from pathlib import Path

    directory = Path(directory)
    theta = np.degrees(np.unwrap(np.loadtxt(directory / "theta_f.dat")))
    base = np.degrees(np.loadtxt(directory / "theta_b.dat"))
    t = np.arange(1, theta.size + 1) * 1e-5
    out = {"source": "Till et al., published trajectory (with friction)", "t_s": t.tolist(),
           "base_deg": base.tolist(), "theta_deg": theta.tolist()}
    out.update(snap_metrics(t, base, theta, fold))
    return out


# ---- the report section ----------------------------------------------------------------------
KEY = "dynamics"
TITLE = "Dynamics: the S-curve snap in time"
PURPOSE = ("Checks the physical-time MuJoCo model against closed-form vibration frequencies "
           "and against Till et al.'s dynamic snap of their S-curve robot, and shows the snap "
           "in time.")
ROBOT_NOTE = ("Uses the S-curve robot of Till et al. (T-RO 2020, preset s_curve: a Nitinol "
              "wire in a steel tube, precurvature break, 2 mm tip piece) whatever the report "
              "robot: its published dynamic snap is the reference this section checks against; "
              "the free-vibration checks use straight single tubes with closed forms.")
#: tolerances (as tests/test_dynamics.py): the integrator's first-order numerical damping and
#: the base friction point's moment frozen at the fold
LAG_TOL, ANGLE_TOL, FREQ_TOL, MODE_TOL = 0.3, 3.0, 0.05, 0.01
RATE = 10.0  # rad/s, Till et al.'s drive
START_DEG, DURATION = 203.0, 0.0145  # s: the snap (~5 ms in) and 9 ms of ringing


def _settings(ctx: ReportContext) -> dict[str, Any]:
    """Grid and step of the snap runs: quick 20 segments, 5 us, with friction only; default 20
    segments, 2.5 us, with and without friction (the full dynamics_snap: 40, 2 us)."""
    if ctx.quick:
        return {"segments": 20, "timestep": 5e-6, "runs": (True,), "frames": 10}
    return {"segments": 20, "timestep": 2.5e-6, "runs": (True, False), "frames": 36}


def overshoot_tolerance(timestep: float) -> float:
    """Tolerance [deg] on the first overshoot: :data:`ANGLE_TOL` (set at dt = 2 us) plus the
    extra numerical damping of a larger step over the half period from the snap to the
    overshoot: the implicit integrator's damping ratio is pi f dt, so the ~55 deg swing above
    the ringing's mean loses A (exp(-pi^2 f dt_ref) - exp(-pi^2 f dt)) more."""
    f, swing, ref = TILL_PUBLISHED["ringing_hz"], 55.0, 2e-6
    extra = swing * (math.exp(-math.pi ** 2 * f * ref) - math.exp(-math.pi ** 2 * f * timestep))
    return ANGLE_TOL + max(0.0, extra)


def section(ctx: ReportContext) -> SectionResult:
    """The S-curve snap at 10 rad/s, the static fold, free vibration and an animation."""
    from . import _figs

    if not ctx.use_mujoco:
        return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE, robot_note=ROBOT_NOTE,
                             text=_figs.no_mujoco_text("the physical-time MuJoCo model"))
    if "flex" not in models.available_backends():
        return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE, robot_note=ROBOT_NOTE,
                             text="The physical-time mode needs the flex backend (MuJoCo >= 4); "
                                  f"this run has MuJoCo {models.mujoco.__version__}.")
    cfg = _settings(ctx)
    with _figs.timed(KEY, "static fold and branch (solver)"):
        fold = static_fold()
        br_angles, br_theta = static_branch(195.0, 216.0, 0.5 if ctx.quick else 0.25)
    with _figs.timed(KEY, "free vibration (bending 40 segments, torsion)"):
        fv = free_vibration(40, torsion_duration=1.4e-3)
    # animation frames from 3.5 ms to 9.5 ms after the static fold: the snap (~5 ms after it
    # at 10 rad/s) and its first ringing
    t_fold = (fold["fold_deg"] - START_DEG) * DEG / RATE
    window = (max(0.0, t_fold + 3.5e-3), min(DURATION, t_fold + 9.5e-3))
    runs = {}
    for fric in cfg["runs"]:
        what = "with friction" if fric else "frictionless"
        with _figs.timed(KEY, f"snap {what}, {cfg['segments']} segments, dt "
                              f"{cfg['timestep'] * 1e6:.0f} us, {DURATION * 1e3:.1f} ms"):
            runs[fric] = snap_run(friction=fric, segments=cfg["segments"],
                                  timestep=cfg["timestep"], start_deg=START_DEG,
                                  duration=DURATION, fold=fold,
                                  frames=cfg["frames"] if fric else 0,
                                  frame_window=window)
    main = runs[True]
    with _figs.timed(KEY, "figures and animation"):
        figures = [_snap_figure(ctx, runs, fold, br_angles, br_theta, cfg),
                   _trajectory_figure(ctx, main, cfg),
                   _vibration_figure(ctx, fv),
                   _animation(ctx, main, fold, cfg)]
    b, tq = fv["bending"], fv["torsion"]
    checks = [Check(name=f"bending mode {k + 1} of a clamped tube vs Euler-Bernoulli "
                         f"(beta L = {BETA_L[k]:.3f}), 40 segments",
                    value=abs(b["rel_error"][k]) * 100, tolerance=MODE_TOL * 100, unit="%",
                    why="the issue's target; the lumped-mass grid is second order in h")
              for k in range(2)]
    checks.append(Check(name="first torsional mode of a tube with a transmission vs the "
                             "clamped-free shaft sqrt(G / rho) / 4L",
                        value=abs(tq["rel_error"][0]) * 100, tolerance=MODE_TOL * 100,
                        unit="%", why="the issue's target; 12 transmission elements"))
    checks += [
        Check(name="snap lag behind the static fold with friction vs Till et al. (published "
                   f"{TILL_PUBLISHED['lag_deg']:.2f} deg)",
              value=abs(main["lag_deg"] - TILL_PUBLISHED["lag_deg"]), tolerance=LAG_TOL,
              unit="deg", why="the integrator's numerical damping and the base friction "
                              "point's moment frozen at the fold (tests/test_dynamics.py)"),
        Check(name="first overshoot after the snap vs Till et al. "
                   f"({TILL_PUBLISHED['overshoot_deg']:.1f} deg)",
              value=abs(main["overshoot_deg"] - TILL_PUBLISHED["overshoot_deg"]),
              tolerance=overshoot_tolerance(cfg["timestep"]), unit="deg",
              why="3 deg at dt = 2 us (tests/test_dynamics.py) plus the extra first-order "
                  "numerical damping of this run's step over the half period to the overshoot "
                  "(damping ratio pi f dt)"),
        Check(name=f"ringing frequency vs Till et al. ({TILL_PUBLISHED['ringing_hz']:.0f} Hz)",
              value=abs(main["ringing_hz"] / TILL_PUBLISHED["ringing_hz"] - 1) * 100,
              tolerance=FREQ_TOL * 100, unit="%",
              why="the step shifts the frequency by O((omega dt)^2); grid and friction model"),
    ]
    if False in runs:
        checks.append(Check(
            name=f"snap lag without friction vs Till et al.'s inertia share "
                 f"({TILL['lag_inertia_deg']:.1f} deg)",
            value=abs(runs[False]["lag_deg"] - TILL["lag_inertia_deg"]), tolerance=LAG_TOL,
            unit="deg", why="as the lag with friction"))
    rows = []
    for fric, r in runs.items():
        rows.append(("MuJoCo " + ("with friction" if fric else "frictionless"),
                     f"{r['snap_base_deg']:.2f}", f"{r['lag_deg']:.2f}",
                     f"{r['overshoot_deg']:.1f}", f"{r['first_trough_deg']:.1f}",
                     f"{r['ringing_hz']:.0f}", f"{r['ringing_damping_ratio']:.3f}",
                     f"{r['late_min_deg']:.1f} - {r['late_max_deg']:.1f}",
                     f"{r['wall_s']:.1f}"))
    tp = TILL_PUBLISHED
    rows.append(("Till et al. (published, with friction)",
                 f"{fold['fold_deg'] + tp['lag_deg']:.2f}", f"{tp['lag_deg']:.2f}",
                 f"{tp['overshoot_deg']:.1f}", f"{tp['first_trough_deg']:.1f}",
                 f"{tp['ringing_hz']:.0f}", f"{tp['ringing_damping_ratio']:.3f}",
                 f"{tp['late_min_deg']:.1f} - {tp['late_max_deg']:.1f}", "-"))
    tables = [Table(header=("run", "snap at theta0 [deg]", "lag behind fold [deg]",
                            "first overshoot [deg]", "first trough [deg]", "ringing [Hz]",
                            "damping ratio", "late range [deg]", "wall [s]"),
                    rows=tuple(rows), caption=(
                        f"S-curve robot driven at {RATE:.0f} rad/s from {START_DEG:.0f} deg "
                        f"(static fold {fold['fold_deg']:.2f} deg, solver.follow); angles are "
                        "theta at the tube's tip. MuJoCo: "
                        f"{cfg['segments']} segments, dt = {cfg['timestep'] * 1e6:.0f} us.")),
              Table(header=("mode", "model [Hz]", "closed form [Hz]", "error [%]"),
                    rows=tuple([(f"bending {k + 1}", f"{b['model_hz'][k]:.2f}",
                                 f"{b['euler_bernoulli_hz'][k]:.2f}",
                                 f"{b['rel_error'][k] * 100:+.3f}") for k in range(2)]
                               + [(f"torsion {k + 1}", f"{tq['model_hz'][k]:.1f}",
                                   f"{tq['shaft_hz'][k]:.1f}", f"{tq['rel_error'][k] * 100:+.3f}")
                                  for k in range(2)]),
                    caption="Free vibration: a 0.2 m clamped straight tube (40 segments, "
                    "dt 20 us, no material damping) and a 0.3 m tube with a 0.15 m transmission "
                    "after a base step (20 segments, dt 1 us).")]
    text = (f"Budget: the full scripts/dynamics_snap.py (40 segments, dt = 2 us, 16 ms from "
            f"202 deg) takes about 6 minutes; this section runs {DURATION * 1e3:.1f} ms from "
            f"{START_DEG:.0f} deg at {cfg['segments']} segments and dt = "
            f"{cfg['timestep'] * 1e6:.0f} us ("
            + ("with friction only, --quick" if ctx.quick else "with and without friction")
            + "). The first-order implicit integrator gives a 2 kHz mode a numerical damping "
            "ratio of pi f dt (3 % at 5 us, 1.2 % at 2 us), which lowers the first overshoot "
            "by a few degrees (its tolerance says how much); the lag is set before the "
            "ringing and hardly moves. "
            "Tip marker masses, gravity along -y and Till et al.'s friction law (mu' = 0.008, "
            "eps = 300 rad/s at every precurvature jump, the tube's tip and the base) as in "
            "their model.")
    numbers = {"fold_deg": fold["fold_deg"], "settings": {k: v for k, v in cfg.items()
                                                            if k != "runs"},
               "free_vibration": {"bending_hz": b["model_hz"], "bending_ref_hz":
                                  b["euler_bernoulli_hz"], "torsion_hz": tq["model_hz"],
                                  "torsion_ref_hz": tq["shaft_hz"]},
               "snap": {("with_friction" if f else "frictionless"):
                        {k: v for k, v in r.items() if isinstance(v, float)}
                        for f, r in runs.items()}}
    return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE, figures=tuple(figures),
                         tables=tuple(tables), checks=tuple(checks), text=text,
                         robot_note=ROBOT_NOTE, numbers=numbers)


def _snap_figure(ctx, runs, fold, br_angles, br_theta, cfg) -> Figure:
    from . import _figs

    plt = _figs.plt
    fig, (ax, axt) = plt.subplots(1, 2, figsize=(11, 4.0))
    jump = int(np.argmax(np.abs(np.diff(br_theta)) > 30.0)) + 1  # the static snap
    for k, (a, b) in enumerate(((0, jump), (jump, len(br_angles)))):
        ax.plot(br_angles[a:b], br_theta[a:b], "-", color=_figs.COLORS["solver"], lw=1.5,
                label="solver, quasi-static (follow)" if k == 0 else None)
    styles = {True: ("-", _figs.COLORS["flex"]), False: ("--", "#6baed6")}
    for fric, r in runs.items():
        ls, col = styles[fric]
        lab = "MuJoCo physical, " + ("with friction" if fric else "frictionless")
        ax.plot(r["base_deg"], r["theta_deg"], ls, color=col, lw=1.0, label=lab)
        axt.plot(np.asarray(r["t_s"]) * 1e3, r["theta_deg"], ls, color=col, lw=1.0, label=lab)
    ax.axvline(fold["fold_deg"], color="k", ls=":", lw=1.0,
               label=f"static fold {fold['fold_deg']:.2f} deg")
    lo, hi = TILL["ringing_deg"]
    for a in (ax, axt):
        a.axhspan(lo, hi, color="0.88", zorder=0, label="Till et al.: ringing range")
        a.set_ylabel("theta at the tube's tip [deg]")
    ax.set_xlabel("base angle theta0 [deg]")
    ax.set_xlim(br_angles[0], br_angles[-1])
    ax.legend(loc="lower right", fontsize=7)
    ax.set_title("theta at the tube's tip against the base angle")
    axt.set_xlabel("t [ms] from the start at 203 deg")
    axt.set_title("in time")
    return _figs.save(fig, ctx, "dynamics_snap.png", (
        f"S-curve robot (Till et al.), the wire turned at {RATE:.0f} rad/s: theta at the "
        "steel tube's tip against the base angle (left) and in time (right). Solver "
        "(quasi-static, followed until it snaps) black, MuJoCo physical-time flex model "
        f"blue ({cfg['segments']} segments, dt {cfg['timestep'] * 1e6:.0f} us); the static "
        "fold dotted, Till et al.'s ringing range grey."))


def _trajectory_figure(ctx, run, cfg) -> Figure:
    from . import _figs

    plt = _figs.plt
    tip = np.asarray(run["tip_m"]) * 1e3
    t = np.asarray(run["t_s"]) * 1e3
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.0))
    sc = ax.scatter(tip[:, 0], tip[:, 1], c=t, s=2, cmap="viridis")
    ax.plot(tip[0, 0], tip[0, 1], "o", color=_figs.COLORS["solver"], ms=5, label="start")
    fig.colorbar(sc, ax=ax, label="t [ms]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.legend(loc="best", fontsize=7)
    ax.set_title("wire tip seen along the exit axis (x-y)")
    for c, lab in enumerate("xyz"):
        ax2.plot(t, tip[:, c] - tip[0, c], lw=1.0, color=_figs.SERIES[c], label=lab)
    ax2.axvline(run["t_snap_s"] * 1e3, color="k", ls=":", lw=1.0, label="snap")
    ax2.set_xlabel("t [ms]")
    ax2.set_ylabel("wire tip displacement from the start [mm]")
    ax2.legend(loc="best", fontsize=7)
    ax2.set_title("wire tip coordinates in time")
    return _figs.save(fig, ctx, "dynamics_tip.png", (
        "S-curve robot, MuJoCo physical-time flex model with friction "
        f"({cfg['segments']} segments, dt {cfg['timestep'] * 1e6:.0f} us), wire turned at "
        f"{RATE:.0f} rad/s from {START_DEG:.0f} deg: the wire tip's path in the x-y plane "
        "coloured by time (left) and its coordinates in time (right); the snap (theta halfway "
        "between the static states at the fold) dotted."))


def _vibration_figure(ctx, fv) -> Figure:
    from . import _figs

    plt = _figs.plt
    b, tq = fv["bending"], fv["torsion"]
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 3.6))
    ax.plot(np.asarray(b["t_s"]) * 1e3, np.asarray(b["tip_y_m"]) * 1e3,
            color=_figs.COLORS["flex"], lw=1.0)
    ax.set_xlabel("t [ms]")
    ax.set_ylabel("tip deflection [mm]")
    ax.set_title("clamped tube: " + ", ".join(f"{f:.2f}" for f in b["model_hz"]) + " Hz (E-B "
                 + ", ".join(f"{f:.2f}" for f in b["euler_bernoulli_hz"]) + ")")
    ax2.plot(np.asarray(tq["t_s"]) * 1e3, np.asarray(tq["psi_rad"]) * 1e3,
             color=_figs.COLORS["flex"], lw=1.0)
    ax2.set_xlabel("t [ms]")
    ax2.set_ylabel("twist at the tip [mrad]")
    ax2.set_title("tube with transmission, base step: " + ", ".join(
        f"{f:.0f}" for f in tq["model_hz"]) + " Hz (shaft " + ", ".join(
        f"{f:.0f}" for f in tq["shaft_hz"]) + ")")
    return _figs.save(fig, ctx, "dynamics_vibration.png", (
        "Free vibration of the MuJoCo physical-time flex model: a clamped straight tube "
        "(0.2 m, 40 segments) released with an initial velocity (left) and a tube with a "
        "0.15 m transmission after a 10 mrad base step (right); their first two frequencies "
        "against Euler-Bernoulli and the clamped-free shaft in the titles."))


def _animation(ctx, run, fold, cfg) -> Figure:
    """A GIF of the snap: the backbone seen along the exit axis and from the side, with the
    base angle and time readout."""
    import imageio.v2 as imageio

    from . import _figs

    plt = _figs.plt
    pos = run["frame_positions"] * 1e3
    lim_xy = float(np.max(np.abs(pos[:, :, :2]))) * 1.1
    zmax = float(np.max(pos[:, :, 2])) * 1.05
    t_all = np.asarray(run["t_s"])
    th_all = np.asarray(run["theta_deg"])
    fig, (ax, ax2, ax3) = plt.subplots(1, 3, figsize=(9.6, 3.4), dpi=80,
                                       gridspec_kw={"width_ratios": (1.0, 0.55, 1.3)})
    top, = ax.plot([], [], "-", color=_figs.COLORS["flex"], lw=2)
    top_tip, = ax.plot([], [], "o", color="#d62728", ms=4)
    side, = ax2.plot([], [], "-", color=_figs.COLORS["flex"], lw=2)
    side_tip, = ax2.plot([], [], "o", color="#d62728", ms=4)
    ax3.plot(t_all * 1e3, th_all, "-", color="0.85", lw=1.0)
    so_far, = ax3.plot([], [], "-", color=_figs.COLORS["flex"], lw=1.2)
    for a, ylab, ylim in ((ax, "y [mm]", (-lim_xy, lim_xy)), (ax2, "z [mm]", (0.0, zmax))):
        a.set_xlim(-lim_xy, lim_xy)
        a.set_ylim(*ylim)
        a.set_aspect("equal")
        a.set_xlabel("x [mm]")
        a.set_ylabel(ylab)
    ax.set_title("along the exit axis", fontsize=9)
    ax2.set_title("side view", fontsize=9)
    ax3.set_xlabel("t [ms]")
    ax3.set_ylabel("theta at tube tip [deg]")
    ax3.set_title("theta at the tube's tip", fontsize=9)
    title = fig.suptitle("", fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.92))
    frames = []
    for k in range(len(pos)):
        P = pos[k]
        top.set_data(P[:, 0], P[:, 1])
        top_tip.set_data(P[-1:, 0], P[-1:, 1])
        side.set_data(P[:, 0], P[:, 2])
        side_tip.set_data(P[-1:, 0], P[-1:, 2])
        now = t_all <= run["frame_t"][k] + 1e-12
        so_far.set_data(t_all[now] * 1e3, th_all[now])
        title.set_text(f"S-curve robot, wire at {RATE:.0f} rad/s:  theta0 = "
                       f"{run['frame_base_deg'][k]:.2f} deg  (static fold "
                       f"{fold['fold_deg']:.2f})   t = {run['frame_t'][k] * 1e3:.2f} ms")
        fig.canvas.draw()
        frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    name = "dynamics_snap.gif"
    imageio.mimsave(ctx.out / name, frames, duration=0.15, loop=0)
    return Figure(file=name, caption=(
        f"Animation of the snap: S-curve robot (Till et al.), MuJoCo physical-time flex model "
        f"with friction ({cfg['segments']} segments, dt {cfg['timestep'] * 1e6:.0f} us), the "
        f"wire turned at {RATE:.0f} rad/s from {START_DEG:.0f} deg; {len(frames)} frames "
        f"{(run['frame_t'][1] - run['frame_t'][0]) * 1e3:.2f} ms apart with the base angle "
        "theta0 and the time in the title (from 3.5 ms after the static fold); the backbone "
        "along the exit axis and from the side (red: wire tip), equal scales [mm], and theta "
        "at the tube's tip so far."))
