"""Calibrate a concentric-tube robot model to measured shapes and write a report (paper Section 5).

Calibrate (Tables 3-5 layout, a PNG of predicted vs measured shapes)::

    python scripts/calibrate.py --measurements examples/table2_synthetic.json \\
        --preset table2 --model all --out calib_report

Make a synthetic measurement file (solver or MuJoCo physics, paper noise level)::

    python scripts/calibrate.py --synthesize examples/table2_mujoco.json --source mujoco \\
        --gravity 0 -9.81 0

The measurement file format (JSON or CSV, units required) is documented in
``calibration/measurements.py``. Outputs in ``--out``: ``report.md``, ``report.html``,
``shapes.png``, ``tip_errors.png``, ``results.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from calibration import (
    MODELS,
    CalibrationError,
    CalibrationResult,
    PointsSource,
    SolverSource,
    calibrate,
    expected_bounds,
    paper_bounds,
    predict,
    report_markdown,
    synthetic_experiment,
    truth_from_metadata,
)
from calibration.measurements import (
    MeasurementError,
    MeasurementSet,
    load_measurements,
    save_measurements,
)
from solver import ActuationError, presets
from solver.units import DEG
from workbench.report.html import markdown_page

_T0 = time.perf_counter()


def say(msg: str) -> None:
    """Progress line with elapsed time."""
    print(f"[{time.perf_counter() - _T0:7.1f} s] {msg}", flush=True)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="calibrate.py",
        description="Calibrate the dimensionless stiffness parameters c1 = nu_1, c2 = nu_2, "
        "c3 = E1I1/(E1I1+E2I2) (n tubes: all Poisson ratios and n-1 stiffness fractions) and the "
        "six base-frame nuisance parameters of the bending-only, transmissional-torsion and/or "
        "full-torsion model to measured 3D points (paper Section 5), and write a report; or "
        "make a synthetic measurement file (--synthesize).",
        epilog="File format: see the docstring of calibration/measurements.py (JSON or CSV; every "
        "length/angle needs a unit). Rows of one configuration are followed from alpha = 0 in "
        "increasing rotation (--order file: in file order) so the physical equilibrium branch is "
        "used. Exit status: 0 success, 2 bad input (file, units, actuations, too few points).",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--measurements", metavar="FILE", type=Path,
                      help="measurement file (.json or .csv) to calibrate to")
    mode.add_argument("--synthesize", metavar="FILE", type=Path,
                      help="write a synthetic measurement file (.json or .csv) at the paper's "
                      "Section 5.2 actuations and exit")
    ap.add_argument("--preset", default="table2", help="nominal robot (solver preset name; "
                    "default table2, the paper's experimental pair)")
    ap.add_argument("--model", default="all", choices=(*MODELS, "all"),
                    help="model to calibrate (default all three, separately, as in Table 5)")
    ap.add_argument("--out", type=Path, default=Path("calibration_report"),
                    help="output directory of the report (default calibration_report)")
    ap.add_argument("--bounds", choices=("auto", "paper", "expected"), default="auto",
                    help="parameter bounds: the paper's expected ranges (table2 only), ranges "
                    "propagated from data-sheet tolerances, or auto (paper for table2, else "
                    "expected)")
    ap.add_argument("--initial-frame", choices=("auto", "registration", "nominal"),
                    default="auto", help="initial base frame: Arun registration of the file's "
                    "registration points, of the nominal model's predictions, or auto (the "
                    "former if present)")
    ap.add_argument("--no-frame", action="store_true",
                    help="keep the initial frame (do not fit the six nuisance parameters)")
    ap.add_argument("--loss", default="linear", choices=("linear", "soft_l1", "huber", "cauchy"),
                    help="least-squares loss (scipy); soft_l1 is close to the paper's sum of "
                    "Euclidean errors")
    ap.add_argument("--max-nfev", type=int, default=60, help="objective evaluation limit")
    ap.add_argument("--order", choices=("angle", "file"), default="angle",
                    help="order of a configuration's rows along its actuation path")
    ap.add_argument("--fit-gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                    help="model the tubes' weight in the fit: gravity in the robot frame "
                    "[m/s^2], e.g. 0 -9.81 0 (the torsion model only; with --model all the "
                    "bending and transmission models are fitted without it)")
    ap.add_argument("--quiet", action="store_true", help="no per-evaluation progress")
    syn = ap.add_argument_group("synthesis (--synthesize)")
    syn.add_argument("--source", choices=("solver", "mujoco"), default="solver",
                     help="physics generating the shapes: the torsion solver or the MuJoCo rod "
                     "model (slow: minutes)")
    syn.add_argument("--seed", type=int, default=0, help="random seed (truth, frame, noise)")
    syn.add_argument("--noise-mm", type=float, default=2.2,
                     help="worst-case measurement error [mm] (paper: 2.2); 0 for exact data")
    syn.add_argument("--gravity", type=float, nargs=3, metavar=("GX", "GY", "GZ"),
                     help="gravity in the robot frame [m/s^2] of the synthetic truth (either "
                     "source; the solver then uses the loaded statics)")
    syn.add_argument("--segment-mm", type=float, default=2.5,
                     help="MuJoCo rod segment length [mm]")
    return ap


def _bounds(args, robot):
    if args.bounds == "paper" or (args.bounds == "auto" and args.preset == "table2"):
        if robot.n != 2:
            raise CalibrationError("--bounds paper is for the two-tube table2 robot")
        return paper_bounds()
    return expected_bounds(robot)


def _source(args) -> PointsSource:
    """The physics of the synthetic truth."""
    if args.source == "mujoco":
        from calibration.mujoco_source import MujocoSource

        return MujocoSource(segment_length=args.segment_mm * 1e-3,
                            gravity=None if args.gravity is None else tuple(args.gravity))
    return SolverSource(gravity=None if args.gravity is None else tuple(args.gravity))


def synthesize(args) -> int:
    p = presets.get(args.preset)
    if args.preset != "table2":
        raise CalibrationError("--synthesize uses the paper's Section 5.2 actuations: needs "
                               "--preset table2")
    say(f"synthesizing with {args.source} physics, seed {args.seed}, worst-case noise "
        f"{args.noise_mm} mm")
    exp = synthetic_experiment(
        p.robot, bounds=_bounds(args, p.robot), seed=args.seed,
        worst_case_noise=args.noise_mm * 1e-3, noise_sigma=0.0 if args.noise_mm == 0 else None,
        source=_source(args), progress=say)
    save_measurements(exp.measurements, args.synthesize)
    say(f"wrote {args.synthesize}: {len(exp.measurements.rows)} rows, "
        f"{exp.measurements.n_points} points, sigma {exp.noise_sigma * 1e3:.3f} mm; true "
        f"parameters {exp.parameters.as_dict()}")
    return 0


def _plots(out: Path, mset: MeasurementSet, robot, results: dict[str, CalibrationResult],
           order: str, gravity: dict[str, tuple[float, float, float]]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = results.get("torsion") or next(iter(results.values()))
    to_robot = ref.frame.inverse()  # display frame: the reference model's robot frame
    styles = {"bending": ":", "transmission": "--", "torsion": "-"}
    colours = {"bending": "tab:orange", "transmission": "tab:green", "torsion": "tab:red"}
    preds = {}
    for m, res in results.items():
        say(f"plot: predicting calibrated {m} shapes")
        preds[m] = predict(mset, res.robot, model=m, frame=res.frame, order=order,
                           gravity=gravity.get(m))
    configs = mset.configs
    # worst case of each configuration: the largest rotation (paper Fig. 10/11)
    picks = []
    for c in configs:
        rows = [k for k, r in enumerate(mset.rows) if r.config == c]
        picks.append(max(rows, key=lambda k: float(np.max(np.abs(mset.rows[k].rotations)))))
    # the straight part behind the exit (robot frame (0, 0, s), s < 0) down to the last marker
    s_min = min([0.0] + [float(q.spec.s) for r in mset.rows for q in r.points
                         if q.spec.kind == "s"])

    def backbone(pr, k):
        bb = pr.backbones[k]
        if not bb.size:
            return bb
        b = to_robot.apply(bb)
        return np.vstack([[0.0, 0.0, s_min], b]) * 1e3 if s_min < 0 else b * 1e3

    fig = plt.figure(figsize=(5.5 * len(picks), 9.5))
    for j, k in enumerate(picks):
        meas = to_robot.apply(ref.measured[ref.point_rows == k]) * 1e3
        r = mset.rows[k]
        title = (f"{r.config or 'row ' + str(k)}: rotations "
                 f"{', '.join(f'{v / DEG:.0f}' for v in r.rotations)} deg")
        ax = fig.add_subplot(2, len(picks), j + 1, projection="3d")
        top = fig.add_subplot(2, len(picks), len(picks) + j + 1)
        for m, pr in preds.items():
            b = backbone(pr, k)
            if b.size:
                kw = {"color": colours.get(m), "label": f"{m} (calibrated)"}
                ax.plot(b[:, 0], b[:, 1], b[:, 2], styles.get(m, "-"), **kw)
                top.plot(b[:, 0], b[:, 1], styles.get(m, "-"), **kw)
        for a in (ax, top):
            kw = {"color": "tab:blue", "marker": "o", "s": 25, "label": "measured", "zorder": 5}
            if a is ax:
                a.scatter(meas[:, 0], meas[:, 1], meas[:, 2], **kw)
            else:
                a.scatter(meas[:, 0], meas[:, 1], **kw)
        ax.set_title(title)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
        pts = np.vstack([meas] + [backbone(pr, k) for pr in preds.values()
                                  if pr.backbones[k].size])
        c0, span = pts.mean(axis=0), max(np.ptp(pts, axis=0).max() / 2, 1.0)
        ax.set_xlim(c0[0] - span, c0[0] + span)
        ax.set_ylim(c0[1] - span, c0[1] + span)
        ax.set_zlim(c0[2] - span, c0[2] + span)
        ax.legend(fontsize=7)
        top.set_aspect("equal")
        top.set_title(f"{title}: view along the base axis (x-y)", fontsize=9)
        top.set_xlabel("x [mm]")
        top.set_ylabel("y [mm]")
        top.grid(alpha=0.3)
        top.legend(fontsize=7)
    fig.suptitle("Predicted (calibrated) vs measured shapes, robot frame of the "
                 f"{ref.model} fit (measured points mapped by its fitted base frame)")
    fig.tight_layout()
    fig.savefig(out / "shapes.png", dpi=100)
    plt.close(fig)
    # tip errors per row
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for m, res in results.items():
        e = res.errors[res.is_tip] * 1e3
        e0 = res.errors_before[res.is_tip] * 1e3
        ax.plot(e, styles.get(m, "-"), marker="o", ms=3, color=colours.get(m),
                label=f"{m} calibrated (mean {e.mean():.2f} mm)")
        ax.plot(e0, styles.get(m, "-"), marker="x", ms=3, color=colours.get(m), alpha=0.35,
                label=f"{m} nominal (mean {e0.mean():.2f} mm)")
    rows = ref.point_rows[ref.is_tip]
    ticks = [f"{mset.rows[k].config[:1]}{np.max(np.abs(mset.rows[k].rotations)) / DEG:.0f}"
             for k in rows]
    ax.set_xticks(range(len(rows)), ticks, rotation=90, fontsize=7)
    ax.set_ylabel("tip error [mm]")
    ax.set_xlabel("row (config initial, rotation [deg])")
    ax.set_yscale("log")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(out / "tip_errors.png", dpi=110)
    plt.close(fig)
    return ["shapes.png", "tip_errors.png"]


def run(args) -> int:
    p = presets.get(args.preset)
    robot = p.robot
    say(f"reading {args.measurements}")
    mset = load_measurements(args.measurements)
    nreg = 0 if mset.registration is None else len(mset.registration.reference)
    say(f"{len(mset.rows)} rows, {mset.n_points} points, configs {list(mset.configs)}, "
        f"registration points: {nreg}")
    bounds = _bounds(args, robot)
    models = MODELS if args.model == "all" else (args.model,)
    results: dict[str, CalibrationResult] = {}
    gravity = {} if args.fit_gravity is None else {"torsion": tuple(args.fit_gravity)}
    for m in models:
        say(f"calibrating the {m} model" + (f" with gravity {list(gravity[m])} m/s^2"
                                            if m in gravity else ""))
        results[m] = calibrate(mset, robot, model=m, bounds=bounds,
                               initial_frame=args.initial_frame, fit_frame=not args.no_frame,
                               loss=args.loss, max_nfev=args.max_nfev, order=args.order,
                               gravity=gravity.get(m),
                               progress=None if args.quiet else say)
        r = results[m]
        say(f"{m}: " + ", ".join(f"{q.name} = {q.value:.4f}" + (f" ({q.at_bound} bound)"
                                                               if q.at_bound else "")
                                 for q in r.parameters)
            + f"; tip error mean {r.tip_before.mean * 1e3:.2f} -> {r.tip_after.mean * 1e3:.2f} "
            f"mm, max {r.tip_before.max * 1e3:.2f} -> {r.tip_after.max * 1e3:.2f} mm")
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    images = _plots(out, mset, robot, results, args.order, gravity)
    truth = truth_from_metadata(mset)
    md = report_markdown(results, mset, title=f"Calibration report: {args.measurements.name}",
                         truth=truth, images=images, paper=args.preset == "table2",
                         extra=f"Preset `{args.preset}`; bounds: {bounds.source}. "
                         "Paper columns: the prototype's numbers (Tables 3-5), for the layout, "
                         "not for comparison with synthetic data."
                         + (f" The torsion model includes the tubes' weight (gravity "
                            f"{list(gravity['torsion'])} m/s^2 in the robot frame)."
                            if gravity else ""))
    (out / "report.md").write_text(md, encoding="utf-8")
    (out / "report.html").write_text(markdown_page(md, "Calibration report"), encoding="utf-8")
    numbers = {m: {"parameters": {q.name: {"value": q.value, "std": q.std, "nominal": q.nominal,
                                            "lower": q.lower, "upper": q.upper,
                                            "at_bound": q.at_bound, "fitted": q.fitted,
                                            "note": q.note} for q in r.parameters},
                   "tip_before_mm": {"mean": r.tip_before.mean * 1e3,
                                     "max": r.tip_before.max * 1e3},
                   "tip_after_mm": {"mean": r.tip_after.mean * 1e3, "max": r.tip_after.max * 1e3},
                   "frame_change": {"translation_mm": r.frame_change[0] * 1e3,
                                    "euler_xyz_deg": [float(v) / DEG for v in r.frame_change[1]]},
                   "sigma_mm": r.sigma * 1e3, "success": r.success, "message": r.message,
                   "nfev": r.nfev, "seconds": r.seconds, "warnings": list(r.warnings),
                   "residuals_mm": (r.residuals * 1e3).round(4).tolist(),
                   "labels": list(r.labels)}
               for m, r in results.items()}
    if truth is not None:
        numbers["truth"] = truth[0].as_dict()
    (out / "results.json").write_text(json.dumps(numbers, indent=1), encoding="utf-8")
    say(f"wrote {out / 'report.md'}, {out / 'report.html'}, {', '.join(images)}, results.json")
    print()
    print(md.split("## Fit details")[0])
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        return synthesize(args) if args.synthesize else run(args)
    except (MeasurementError, ActuationError, CalibrationError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
