"""Physical-time dynamics of the MuJoCo rod model: free vibration and the S-curve snap.

The full-resolution data behind the report's "Dynamics" section (``ModelOptions(dynamics=
"physical")``, ``models/dynamics.py``; the computations live in :mod:`workbench.report.dynamics`,
which the report runs on a shorter budget):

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
from pathlib import Path
from typing import Any

import numpy as np

from workbench.report.dynamics import (  # noqa: F401 - re-exported for tests and users
    EPS,
    MU_PRIME,
    TILL,
    TILL_PUBLISHED,
    free_vibration,
    snap_metrics,
    snap_run,
    static_fold,
    till_friction_points,
    till_run,
)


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
