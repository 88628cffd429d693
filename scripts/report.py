"""Main job: a headless report on the default robot (solver part; MuJoCo sections follow).

Usage: python scripts/report.py [--preset table1] [--out report] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from solver import presets  # noqa: E402
from solver.continuation import follow, rotation_sweep  # noqa: E402
from solver.equilibria import equilibria  # noqa: E402

DEG = np.pi / 180.0


def theta_tip(r) -> float:
    i = r.tip_index[1]
    return float((r.twist[1, i] - r.twist[0, i]) / DEG)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--preset", default=presets.DEFAULT, choices=presets.NAMES)
    ap.add_argument("--out", default="report", help="output folder")
    ap.add_argument("--quick", action="store_true", help="coarser sweeps (CI smoke run)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    preset = presets.get(args.preset)
    robot, beta = preset.robot, preset.beta()
    numbers: dict = {"preset": args.preset}
    t0 = time.perf_counter()

    # branches of theta_L vs theta0 (all equilibria) and the followed path with snaps
    nth = 37 if args.quick else 145
    th0 = np.linspace(0.0, 360.0, nth)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if robot.n == 2:
        for t in th0:
            for e in equilibria(robot, [-t * DEG, 0.0], beta):
                ax.plot(t, theta_tip(e) % 360, "o" if e.stable else "x",
                        color="C0" if e.stable else "C3", ms=2.5)
        ang = -np.r_[th0, th0[::-1][1:]] * DEG
        fr = follow(robot, rotation_sweep(robot, 0, ang, beta))
        thL = [theta_tip(s) for s in fr.states]
        ax.plot(-ang / DEG, np.mod(thL, 360), "-", color="k", lw=0.8, label="followed (solver)")
        numbers["snaps_deg"] = [float((s.rotations[1] - s.rotations[0]) / DEG) for s in fr.snaps]
        ax.set_xlabel("theta0 = alpha2 - alpha1 [deg]")
        ax.set_ylabel("theta(L) [deg]")
        ax.set_title(f"{args.preset}: equilibria (o stable, x unstable) and hysteresis")
        ax.legend(loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "branches.png", dpi=120)
    plt.close(fig)

    # shapes at a few inputs
    fig = plt.figure(figsize=(6, 6))
    ax3 = fig.add_subplot(projection="3d")
    for t in (0, 60, 120, 170):
        eq = [e for e in equilibria(robot, [-t * DEG] + [0.0] * (robot.n - 1), beta) if e.stable]
        if eq:
            p = eq[0].positions * 1e3
            ax3.plot(p[:, 0], p[:, 1], p[:, 2], label=f"theta0 = {t} deg")
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.legend()
    fig.savefig(out / "shapes.png", dpi=120)
    plt.close(fig)

    numbers["elapsed_s"] = time.perf_counter() - t0
    (out / "numbers.json").write_text(json.dumps(numbers, indent=2))
    (out / "index.html").write_text(
        "<html><body><h1>cannula_env report</h1>"
        f"<p>preset {args.preset}</p><img src='branches.png'><img src='shapes.png'>"
        f"<pre>{json.dumps(numbers, indent=2)}</pre></body></html>"
    )
    print(f"report written to {out.resolve()}/index.html")
    for k, v in numbers.items():
        print(f"  {k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
