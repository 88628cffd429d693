"""Main job: a headless report on a robot (default: the paper's Table 1 pair).

Writes ``<out>/index.html`` with PNG figures and ``<out>/numbers.json`` (every number of the
page, from this run), then prints a summary table.

Usage: python scripts/report.py [--preset table1] [--out report] [--quick]
    [--cable-python .venv317/bin/python]

The section "Solver vs flex vs cable" runs workbench.model_rows in-process for this MuJoCo's
backend and with ``--cable-python`` (a Python with mujoco==3.17.0, ``make venv317``) for the
cable backend; without one it says so and the report still completes.
"""

from __future__ import annotations

import argparse
import html
import json
import time
from pathlib import Path

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from solver import equilibria, follow, presets, rotation_sweep  # noqa: E402
from solver.units import DEG  # noqa: E402
from workbench import report_paper  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def default_cable_python() -> str | None:
    """``<repo>/.venv317/bin/python`` if it exists (``make venv317``), else None."""
    py = ROOT / ".venv317" / "bin" / "python"
    return str(py) if py.exists() else None


def _progress(it, desc: str):
    try:
        from tqdm import tqdm

        return tqdm(it, desc=desc, leave=False)
    except ImportError:  # pragma: no cover
        return it


def hysteresis_section(out: Path, preset_name: str, quick: bool, mujoco_trace=None) -> dict:
    """theta(L) vs theta0: all equilibrium branches, the followed 0 -> 360 -> 0 deg path, and
    the MuJoCo model driven along the same path (``mujoco_trace`` = (theta0, theta_L, snaps))."""
    preset = presets.get(preset_name) if isinstance(preset_name, str) else preset_name
    preset_name = preset_name if isinstance(preset_name, str) else preset.robot.name
    robot, beta = preset.robot, preset.beta()
    if robot.n != 2:
        return {"title": "Snapping and hysteresis", "images": [], "tables": [],
                "text": "shown for two-tube robots only", "numbers": {}}
    nth = 73 if quick else 241
    th0 = np.linspace(0.0, 360.0, nth)
    branch_pts = []
    for t in _progress(th0, "equilibria"):
        for e in equilibria(robot, [-t * DEG, 0.0], beta):
            branch_pts.append((t, report_paper.theta_tip(e), e.stable))
    ang = -np.r_[th0, th0[::-1][1:]] * DEG
    fr = follow(robot, rotation_sweep(robot, 0, ang, beta))
    thl = np.array([report_paper.theta_tip(s) for s in fr.states])
    fig, ax = plt.subplots(figsize=(7, 5))
    pts = np.array(branch_pts, dtype=object)
    st = pts[:, 2].astype(bool)
    ax.plot(pts[st, 0].astype(float), pts[st, 1].astype(float), ".", color="C0", ms=3,
            label="stable equilibria")
    ax.plot(pts[~st, 0].astype(float), pts[~st, 1].astype(float), ".", color="C3", ms=2,
            label="unstable equilibria")
    k = len(th0)
    ax.plot(-ang[:k] / DEG, thl[:k], "-", color="k", lw=1.0, label="followed, increasing")
    ax.plot(-ang[k - 1:] / DEG, thl[k - 1:], "--", color="0.4", lw=1.0,
            label="followed, decreasing")
    snaps = [float((s.rotations[1] - s.rotations[0]) / DEG) for s in fr.snaps]
    for s in fr.snaps:
        t = float((s.rotations[1] - s.rotations[0]) / DEG)
        ax.annotate("", xy=(t, report_paper.theta_tip(s.after)),
                    xytext=(t, report_paper.theta_tip(s.before)),
                    arrowprops={"arrowstyle": "->", "color": "C1"})
    numbers_extra = {}
    if mujoco_trace is not None:
        mth0, mthl, msnaps = mujoco_trace
        ax.plot(mth0, mthl, "-", color="C2", lw=2.0, alpha=0.5, label="MuJoCo, driven slowly")
        for t in msnaps:
            ax.axvline(t, color="C2", lw=0.6, ls=":")
        numbers_extra = {"mujoco_snaps_deg": msnaps}
    ax.set_xlabel("theta0 = alpha_2 - alpha_1 [deg]")
    ax.set_ylabel("theta(L) at the outer tube's tip [deg]")
    ax.set_title(f"{preset_name}: equilibrium branches, snapping (arrows) and hysteresis")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "hysteresis.png", dpi=120)
    plt.close(fig)
    rows = [[f"snap {i + 1}", f"{t:.3f} deg", f"{report_paper.theta_tip(s.before):.2f}",
             f"{report_paper.theta_tip(s.after):.2f}", f"{s.energy_released * 1e3:.3f}"]
            for i, (t, s) in enumerate(zip(snaps, fr.snaps, strict=True))]
    return {"title": "Snapping and hysteresis (Section 4.3)", "images": ["hysteresis.png"],
            "tables": [(["event", "theta0 at fold", "theta_L before [deg]",
                         "theta_L after [deg]", "energy released [mJ]"], rows)],
            "text": f"Solver continuation: {fr.message}. MuJoCo snaps (dotted green lines): "
            f"{', '.join(f'{t:.2f}' for t in numbers_extra.get('mujoco_snaps_deg', [])) or '-'}"
            " deg.",
            "numbers": {"snaps_deg": snaps,
                        "energy_released_J": [s.energy_released for s in fr.snaps],
                        **numbers_extra}}


def write_html(out: Path, title: str, sections: list[dict], summary: list[list[str]]) -> None:
    parts = [f"<html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
             "<style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
             "table{border-collapse:collapse}td,th{border:1px solid #aaa;padding:3px 8px}"
             "img{max-width:100%}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>"]
    parts.append("<h2>Summary</h2><table>")
    parts += [f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td></tr>" for a, b in summary]
    parts.append("</table>")
    for sec in sections:
        parts.append(f"<h2>{html.escape(sec['title'])}</h2>")
        if sec.get("text"):
            parts.append(f"<p>{html.escape(sec['text'])}</p>")
        for header, rows in sec.get("tables", []):
            parts.append("<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header)
                         + "</tr>")
            for row in rows:
                parts.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row)
                             + "</tr>")
            parts.append("</table>")
        for img in sec.get("images", []):
            parts.append(f"<p><img src='{html.escape(img)}'></p>")
    parts.append("</body></html>")
    (out / "index.html").write_text("\n".join(parts))


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.floating | np.integer | np.bool_):
        return x.item()
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=presets.DEFAULT, choices=presets.NAMES,
                    help="robot preset (default %(default)s)")
    ap.add_argument("--robot-file", default=None,
                    help="JSON robot file instead of a preset (format: cannula_env/robots.py)")
    ap.add_argument("--out", default="report", help="output folder (default %(default)s)")
    ap.add_argument("--quick", action="store_true", help="coarser sweeps (about 2 minutes)")
    ap.add_argument("--segments", type=int, default=40,
                    help="MuJoCo segments per tube for the shape comparisons (default 40)")
    ap.add_argument("--snap-segments", type=int, default=20,
                    help="MuJoCo segments per tube for the slow snapping sweep (default 20)")
    ap.add_argument("--backend", default=None,
                    help="MuJoCo backend for the comparisons (default: flex on MuJoCo 4, "
                    "cable on MuJoCo 3)")
    ap.add_argument("--cable-python", default=default_cable_python(),
                    help="Python with mujoco==3.17.0 for the cable backend's rows (default: "
                    ".venv317/bin/python in the repo root if it exists, from `make venv317`; "
                    "'none' skips it)")
    ap.add_argument("--compare-segments", type=int, default=20,
                    help="segments per tube of the solver vs flex vs cable section (default 20;"
                    " the cable backend's cost grows ~N^3)")
    ap.add_argument("--no-mujoco", action="store_true", help="solver sections only")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    sections: list[dict] = []
    timings: dict[str, float] = {}

    def run(name, fn, *a):
        t = time.perf_counter()
        print(f"[report] {name} ...", flush=True)
        sec = fn(*a)
        timings[name] = time.perf_counter() - t
        sections.append(sec)
        return sec

    target = args.preset
    if args.robot_file:
        from cannula_env.robots import load_robot_file

        target = load_robot_file(args.robot_file)
        args.preset = target.robot.name or Path(args.robot_file).stem
    use_mj = not args.no_mujoco
    if use_mj and args.backend is None:
        import models

        avail = models.available_backends()
        if not avail:
            raise SystemExit("no MuJoCo backend is available with this MuJoCo; use --no-mujoco")
        args.backend = avail[0]
    trace = None
    mj_tips = None
    robot = presets.get(target).robot if isinstance(target, str) else target.robot
    if use_mj:
        from workbench import report_mujoco

        report_mujoco.BACKEND = args.backend

        run("mujoco shapes", report_mujoco.shapes_section, out, target, args.segments,
            args.quick)
        cable_py = None if str(args.cable_python).lower() in ("", "none") else args.cable_python
        run("solver vs flex vs cable", report_mujoco.side_by_side_section, out,
            args.preset if isinstance(target, str) else presets.DEFAULT,
            args.compare_segments, args.quick, cable_py)
        if args.preset != "three_tube":
            run("mujoco telescoping", report_mujoco.telescoping_section, out, args.segments,
                args.quick)
        run("mujoco convergence", report_mujoco.convergence_section, out, args.quick)
        if robot.n == 2:
            t = time.perf_counter()
            print("[report] mujoco snapping sweep ...", flush=True)
            frames: list = []
            trace = report_mujoco.snap_trace(robot, args.snap_segments, args.quick,
                                             renderer=report_mujoco.frame_grabber(robot),
                                             frames=frames)
            report_mujoco.write_gif(out / "snap.gif", frames)
            timings["mujoco snapping sweep"] = time.perf_counter() - t
        t = time.perf_counter()
        print("[report] mujoco table 2 inputs ...", flush=True)
        mj_tips = report_mujoco.table2_tips(args.quick, args.segments)
        timings["mujoco table 2 inputs"] = time.perf_counter() - t
    hyst = run("hysteresis", hysteresis_section, out, target, args.quick, trace)
    if trace is not None:
        hyst["images"].append("snap.gif")
    run("paper fig 3-5", report_paper.fig3_fig4_fig5, out)
    run("paper fig 6", report_paper.fig6, out, args.quick)
    run("paper section 5", report_paper.table2_models, out, args.quick, mj_tips)
    run("paper fig 13", report_paper.fig13, out)
    if use_mj:
        run("renders", report_mujoco.renders_section, out, args.segments, args.quick)

    numbers = {"preset": args.preset, "quick": args.quick, "timings_s": timings,
               "sections": {s["title"]: s.get("numbers", {}) for s in sections}}
    numbers["elapsed_s"] = time.perf_counter() - t0
    (out / "numbers.json").write_text(json.dumps(_jsonable(numbers), indent=2))
    summary = [["preset", args.preset], ["elapsed", f"{numbers['elapsed_s']:.1f} s"]]
    for sec in sections:
        for k, v in sec.get("numbers", {}).items():
            if isinstance(v, float | int | list) and len(str(v)) < 120:
                summary.append([f"{sec['title'][:40]}: {k}", str(_jsonable(v))])
    write_html(out, f"cannula_env report: {args.preset}", sections, summary)
    print(f"\nreport written to {out.resolve() / 'index.html'}")
    width = max(len(a) for a, _ in summary)
    for a, b in summary:
        print(f"  {a:<{width}}  {b}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
