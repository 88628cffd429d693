"""Physical-time dynamics of the MuJoCo rod model: free vibration and the S-curve snap.

Data and a figure for the report's "Dynamics" section (``ModelOptions(dynamics="physical")``,
``models/dynamics.py``):

* :func:`free_vibration` — a clamped straight tube released from an initial velocity: the first
  two bending frequencies against Euler-Bernoulli (beta_n L = 1.8751, 4.6941), and a tube with a
  transmission given a base step: its first two torsional frequencies against the clamped-free
  shaft, (2n - 1) sqrt(G / rho) / (4 L).
* :func:`snap_run` — the S-curve robot of Till et al. (T-RO 2020; ``presets.get("s_curve")``)
  driven at 10 rad/s through its fold, with and without inter-tube friction: theta at the
  tube's tip against the base angle, the lag of the snap behind the static fold, the ringing
  after it.

``python scripts/dynamics_snap.py --out DIR`` writes ``DIR/dynamics.json`` and
``DIR/dynamics.png`` (about 5-10 minutes on 2 shared cores).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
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
from solver import Robot, Tube, follow, presets
from solver.units import DEG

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


# ---- free vibration --------------------------------------------------------------------------
def free_vibration(segments: int = 40) -> dict[str, Any]:
    """Bending and torsional frequencies of straight tubes against their closed forms."""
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
    ref_b = np.array([1.875104, 4.694091]) ** 2 * c / (2 * math.pi * length ** 2)

    shaft = tube.with_(straight_length=0.3, curved_length=0.0)
    dt_t = 1e-6
    opt_t = models.ModelOptions(dynamics="physical", timestep=dt_t,
                                physical=PhysicalOptions(densities=(rho,), kelvin_voigt=0.0))
    mt = models.build(Robot((shaft,)), segments_per_tube=segments // 2, translations=[-0.15],
                      options=opt_t)
    mt.set_actuation([0.01])  # base step
    psi = []
    for _ in range(int(4e-3 / dt_t) // 2):
        mt.step(2)
        psi.append(float(mt.psi_at_tips()[0]))
    f_t, z_t = modal_frequencies(np.array(psi), dt_t * 2, 2)
    ref_t = np.array([1.0, 3.0]) * math.sqrt(tube.shear / rho) / (4 * 0.3)
    return {"bending": {"segments": segments, "length_m": length, "timestep_s": dt,
                        "model_hz": f_b.tolist(), "euler_bernoulli_hz": ref_b.tolist(),
                        "rel_error": (f_b / ref_b - 1).tolist(), "damping_ratio": z_b.tolist(),
                        "t_s": (np.arange(1, len(tip) + 1) * dt * every).tolist(),
                        "tip_y_m": tip},
            "torsion": {"segments": segments // 2, "transmission_elements":
                        PhysicalOptions().transmission_elements, "length_m": 0.3,
                        "transmission_m": 0.15, "timestep_s": dt_t, "model_hz": f_t.tolist(),
                        "shaft_hz": ref_t.tolist(), "rel_error": (f_t / ref_t - 1).tolist(),
                        "damping_ratio": z_t.tolist()}}


# ---- the S-curve snap ------------------------------------------------------------------------
def till_friction_points(robot: Robot, beta: np.ndarray, fold_deg: float) -> tuple:
    """Till et al.'s friction points (every jump of a precurvature, the base and the tube's tip)
    with max torque mu' x the bending moment the tubes transfer there (from the solver's
    equilibrium at the static fold) and his smoothing eps."""
    from solver import solve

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


def static_fold() -> dict[str, Any]:
    """The solver's fold of the S-curve robot (default settings) and the states around it."""
    p = presets.get("s_curve")
    rot = np.array([[-150 * DEG, 0.0], [-230 * DEG, 0.0]])
    res = follow(p.robot, (rot, np.tile(p.beta(), (2, 1))))
    sn = res.snaps[0]
    th = (sn.rotations[1] - sn.rotations[0]) / DEG

    def theta_tip(r: Any) -> float:
        k = r.tip_index[1]
        return float((r.twist[1, k] - r.twist[0, k]) / DEG)

    return {"fold_deg": float(th), "theta_before_deg": theta_tip(sn.before),
            "theta_after_deg": theta_tip(sn.after)}


def snap_run(*, friction: bool, segments: int = 40, rate: float = 10.0, start_deg: float = 200.0,
             duration: float = 0.025, timestep: float = 1e-5, kelvin_voigt: float = 0.0,
             fold: dict[str, Any] | None = None) -> dict[str, Any]:
    """Drive the S-curve wire at ``rate`` [rad/s] from a static state at ``start_deg`` through
    the fold; returns the trajectory and the snap's numbers (lag, ringing)."""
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
    traj = drive(model, [-rate, 0.0], duration, record_every=every)
    wall = time.perf_counter() - t0
    base = (traj.rotations[:, 1] - traj.rotations[:, 0]) / DEG
    theta = np.unwrap(traj.theta_at(1)) / DEG
    out = {"friction": friction, "segments": segments, "rate_rad_s": rate,
           "timestep_s": timestep, "kelvin_voigt_s": kelvin_voigt, "wall_s": wall,
           "static_fold_deg": fold["fold_deg"], "t_s": traj.t.tolist(), "base_deg": base.tolist(),
           "theta_deg": theta.tolist(), "tip_m": traj.tip_positions[:, 0].tolist()}
    out.update(snap_metrics(traj.t, base, theta, fold))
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


def till_run(directory: Path, fold: dict[str, Any]) -> dict[str, Any]:
    """Till et al.'s published snap (``theta_f.dat``, ``theta_b.dat`` of
    JohnDTill/ConcentricTubeDynamics, folder 02_Blender: his model with friction, dt = 1e-5 s;
    not shipped here) through :func:`snap_metrics`."""
    theta = np.degrees(np.unwrap(np.loadtxt(directory / "theta_f.dat")))
    base = np.degrees(np.loadtxt(directory / "theta_b.dat"))
    t = np.arange(1, theta.size + 1) * 1e-5
    out = {"source": "Till et al., published trajectory (with friction)", "t_s": t.tolist(),
           "base_deg": base.tolist(), "theta_deg": theta.tolist()}
    out.update(snap_metrics(t, base, theta, fold))
    return out


def figure(data: dict[str, Any], path: Path) -> None:
    """theta at the tube's tip against the base angle (both runs, static fold marked) and the
    free-vibration response."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for run in data["snap"]:
        label = "with friction" if run["friction"] else "frictionless"
        ax[0].plot(run["base_deg"], run["theta_deg"], label=f"MuJoCo, {label}")
    if data.get("till_run"):
        ax[0].plot(data["till_run"]["base_deg"], data["till_run"]["theta_deg"], "k:",
                   lw=1.0, label="Till et al. (published, with friction)")
    fold = data["snap"][0]["static_fold_deg"]
    ax[0].axvline(fold, color="k", ls="--", lw=0.8, label=f"static fold {fold:.2f} deg")
    lo, hi = TILL["ringing_deg"]
    ax[0].axhspan(lo, hi, color="0.85", label="Till et al.: ringing range")
    ax[0].set_xlabel("base angle theta_0 [deg]")
    ax[0].set_ylabel("theta at the tube's tip [deg]")
    ax[0].legend(fontsize=8)
    fv = data["free_vibration"]["bending"]
    ax[1].plot(np.array(fv["t_s"]) * 1e3, np.array(fv["tip_y_m"]) * 1e3)
    ax[1].set_xlabel("t [ms]")
    ax[1].set_ylabel("tip deflection [mm]")
    ax[1].set_title("clamped tube: f = " + ", ".join(f"{f:.2f}" for f in fv["model_hz"])
                    + " Hz (E-B " + ", ".join(f"{f:.2f}" for f in fv["euler_bernoulli_hz"])
                    + ")", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--segments", type=int, default=40)
    ap.add_argument("--timestep", type=float, default=2e-6, help="snap runs' time step [s]")
    ap.add_argument("--till", type=Path, default=None,
                    help="folder with Till et al.'s theta_f.dat and theta_b.dat (optional)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    fold = static_fold()
    data = {"till": TILL, "fold": fold, "free_vibration": free_vibration(args.segments),
            "snap": [snap_run(friction=f, segments=args.segments, timestep=args.timestep,
                              start_deg=202.0, duration=0.016, fold=fold)
                     for f in (False, True)]}
    if args.till is not None:
        data["till_run"] = till_run(args.till, fold)
    (args.out / "dynamics.json").write_text(json.dumps(data))
    figure(data, args.out / "dynamics.png")
    for run in data["snap"]:
        print(f"friction={run['friction']}: snap at {run['snap_base_deg']:.2f} deg, lag "
              f"{run['lag_deg']:.2f} deg, overshoot {run['overshoot_deg']:.1f} / trough "
              f"{run['first_trough_deg']:.1f} deg, ringing {run['ringing_min_deg']:.1f}-"
              f"{run['ringing_max_deg']:.1f} deg at {run['ringing_hz']:.0f} Hz (zeta "
              f"{run['ringing_damping_ratio']:.3f}), late {run['late_min_deg']:.1f}-"
              f"{run['late_max_deg']:.1f} deg ({run['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
