"""Report sections: the MuJoCo rod model against the solver (shapes, convergence, snapping).

Every section returns ``{"title", "images", "tables", "text", "numbers"}`` like report_paper.
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import models
from solver import follow, presets, solve
from solver.units import DEG

from . import model_rows

FINE = model_rows.FINE  # solver step [m] for reference shapes compared along the arc
BACKEND = "flex"  # set by report.py --backend


def _build(robot, **kw):
    return models.build(robot, backend=BACKEND, **kw)


_settle = model_rows.settle


def _move(m, a0, b0, a1, b1, max_angle: float = 1.0 * DEG, max_shift: float = 1e-3,
          steps: int = 20) -> None:
    """Drive the model continuously (small increments) from one actuation to another."""
    a0, a1, b0, b1 = map(np.asarray, (a0, a1, b0, b1))
    k = int(max(1, np.ceil(max(np.max(np.abs(a1 - a0)) / max_angle,
                               np.max(np.abs(b1 - b0)) / max_shift))))
    for j in range(1, k + 1):
        t = j / k
        m.set_actuation(a0 + t * (a1 - a0), b0 + t * (b1 - b0))
        m.step(steps)


def shapes_section(out: Path, preset_name: str, segments: int, quick: bool) -> dict:
    """Solver and MuJoCo backbones overlaid, error along s (paper Fig. 12 style), tables."""
    p = presets.get(preset_name) if isinstance(preset_name, str) else preset_name
    preset_name = preset_name if isinstance(preset_name, str) else (p.robot.name or "robot")
    robot, beta = p.robot, p.beta()
    angles = [0.0, 60.0, 120.0, 170.0] if robot.n == 2 else [0.0, 90.0, 180.0, 270.0]
    rot = [np.r_[-a * DEG, np.zeros(robot.n - 1)] for a in angles]
    fr = follow(robot, (np.array(rot), np.tile(beta, (len(rot), 1))))
    m = _build(robot, segments_per_tube=segments, rotations=rot[0], translations=beta)
    fig = plt.figure(figsize=(13, 4.2))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axp = fig.add_subplot(1, 3, 2)
    axe = fig.add_subplot(1, 3, 3)
    rows, numbers = [], {"tip_error_mm": [], "theta_error_deg": [], "max_error_mm": []}
    prev = rot[0]
    for k, (a, st) in enumerate(zip(angles, fr.states, strict=True)):
        _move(m, prev, beta, rot[k], beta)
        prev = rot[k]
        sr = _settle(m, quick)
        bb = m.backbone()
        ref = solve(robot, rot[k], beta, guess=st.distal_angles, max_step=FINE)
        err = np.linalg.norm(bb.positions - ref.positions_at(bb.s), axis=1)
        tip = float(np.linalg.norm(bb.tip_position - ref.tip_position))
        th = abs(bb.theta_tip - ref.theta_tip) / DEG if robot.n >= 2 else 0.0
        c = f"C{k}"
        P, Q = ref.positions * 1e3, bb.positions * 1e3
        ax3.plot(P[:, 0], P[:, 1], P[:, 2], "-", color=c, lw=1.2)
        ax3.plot(Q[:, 0], Q[:, 1], Q[:, 2], "o", color=c, ms=2)
        axp.plot(P[:, 1], P[:, 2], "-", color=c, lw=1.2, label=f"{a:.0f} deg")
        axp.plot(Q[:, 1], Q[:, 2], "o", color=c, ms=2)
        axe.semilogy(bb.s * 1e3, np.maximum(err, 1e-9) * 1e3, color=c, label=f"{a:.0f} deg")
        rows.append([f"{a:.0f}", f"{tip * 1e3:.4f}", f"{th:.4f}", f"{err.max() * 1e3:.4f}",
                     str(sr.steps), "yes" if sr.converged else "NO"])
        numbers["tip_error_mm"].append(tip * 1e3)
        numbers["theta_error_deg"].append(th)
        numbers["max_error_mm"].append(float(err.max() * 1e3))
    ax3.set_title("3D: solver (lines), MuJoCo (dots) [mm]", fontsize=9)
    axp.set_aspect("equal")
    axp.set_xlabel("y [mm]")
    axp.set_ylabel("z [mm]")
    axp.legend(fontsize=7)
    axp.set_title("projection on the y-z plane", fontsize=9)
    axe.set_xlabel("s [mm]")
    axe.set_ylabel("|MuJoCo - solver| [mm]")
    axe.set_title("error along the arc (cf. paper Fig. 12)", fontsize=9)
    fig.tight_layout()
    name = f"mujoco_shapes_{preset_name}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return {"title": f"MuJoCo ({segments} segments) vs solver: {preset_name}",
            "images": [name],
            "tables": [(["input [deg]", "tip error [mm]", "theta(L) error [deg]",
                         "max error along s [mm]", "settle steps", "converged"], rows)],
            "text": "The model is driven continuously through the inputs in one simulation "
            "and settled at each; the solver state is the branch followed from the first input.",
            "numbers": numbers}


def telescoping_section(out: Path, segments: int, quick: bool) -> dict:
    """Three-tube preset: a continuous sweep of rotations and translations in one simulation."""
    p = presets.get("three_tube")
    robot = p.robot
    waypoints = [
        (np.zeros(3), p.beta("retracted")),
        (np.array([0.0, 1.0, -1.0]), p.beta("default")),
        (np.array([1.5, -0.5, 2.0]), p.beta("default") + np.array([0.03, 0.02, 0.0])),
        (np.array([-1.0, 2.5, 0.5]), p.beta("retracted") + np.array([0.02, 0.0, 0.0])),
    ]
    s_max = max(float(b[0] + robot.lengths[0]) for _, b in waypoints)
    m = _build(robot, segments_per_tube=segments, rotations=waypoints[0][0],
                     translations=waypoints[0][1],
                     options=models.ModelOptions(max_exposed_length=s_max))
    rows, rel = [], []
    fig = plt.figure(figsize=(11, 4.2))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    axp = fig.add_subplot(1, 2, 2)
    prev = waypoints[0]
    for k, (a, b) in enumerate(waypoints):
        if k:
            _move(m, prev[0], prev[1], a, b)
        prev = (a, b)
        sr = _settle(m, quick)
        ref = solve(robot, a, b, max_step=FINE)
        err = float(np.linalg.norm(m.backbone().tip_position - ref.tip_position))
        exposed = float(b[0] + robot.lengths[0])
        rel.append(err / exposed * 100)
        P, Q = ref.positions * 1e3, m.backbone().positions * 1e3
        c = f"C{k}"
        ax3.plot(P[:, 0], P[:, 1], P[:, 2], "-", color=c)
        ax3.plot(Q[:, 0], Q[:, 1], Q[:, 2], "o", color=c, ms=2)
        axp.plot(P[:, 0], P[:, 2], "-", color=c, label=f"waypoint {k}")
        axp.plot(Q[:, 0], Q[:, 2], "o", color=c, ms=2)
        rows.append([str(k), ", ".join(f"{x:.2f}" for x in a),
                     ", ".join(f"{x * 1e3:.1f}" for x in b), f"{err * 1e3:.3f}",
                     f"{rel[-1]:.3f}", "yes" if sr.converged else "NO"])
    ax3.set_title("solver (lines), MuJoCo (dots) [mm]", fontsize=9)
    axp.set_aspect("equal")
    axp.set_xlabel("x [mm]")
    axp.set_ylabel("z [mm]")
    axp.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "mujoco_telescoping.png", dpi=110)
    plt.close(fig)
    return {"title": f"Three-tube telescoping sweep in one simulation ({segments} segments)",
            "images": ["mujoco_telescoping.png"],
            "tables": [(["waypoint", "rotations [rad]", "translations [mm]", "tip error [mm]",
                         "% of exposed length", "converged"], rows)],
            "text": "Target: tip error <= 0.25 % of the exposed length.",
            "numbers": {"tip_error_percent": rel}}


def convergence_section(out: Path, quick: bool) -> dict:
    """MuJoCo error vs segment count (log-log, fitted order) and cost per step."""
    robot = presets.get("table1").robot
    rot = [-60 * DEG, 0.0]
    ref = solve(robot, rot, max_step=FINE)
    segs = [10, 20, 40] if quick else [10, 20, 40, 80]
    fig, axs = plt.subplots(1, 2, figsize=(9, 3.6))
    rows, numbers = [], {"segments": segs}
    order = float("nan")
    for backend in models.available_backends():
        errs, costs = [], []
        for n in segs:
            m = models.build(robot, segments_per_tube=n, rotations=rot, backend=backend)
            _settle(m, quick)
            errs.append(float(np.linalg.norm(m.backbone().tip_position - ref.tip_position)))
            t = time.perf_counter()
            m.step(200)
            costs.append((time.perf_counter() - t) / 200 * 1e6)
        fit = float(-np.polyfit(np.log(segs), np.log(errs), 1)[0])
        if backend == BACKEND:
            order = fit
        axs[0].loglog(segs, np.array(errs) * 1e3, "o-", label=f"{backend}, fitted order {fit:.2f}")
        axs[1].plot(segs, costs, "o-", label=backend)
        rows += [[backend, str(n), f"{e * 1e3:.4f}", f"{c:.0f}"]
                 for n, e, c in zip(segs, errs, costs, strict=True)]
        numbers[backend] = {"tip_error_mm": [e * 1e3 for e in errs], "us_per_step": costs,
                            "order": fit}
    e0 = float(rows[0][2]) if rows else 1.0
    axs[0].loglog(segs, e0 * (segs[0] / np.array(segs)) ** 2, "k:", label="order 2")
    axs[0].set_xlabel("segments per tube")
    axs[0].set_ylabel("tip error [mm]")
    axs[0].legend(fontsize=8)
    axs[1].set_xlabel("segments per tube")
    axs[1].set_ylabel("time per model.step [us]")
    axs[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "mujoco_convergence.png", dpi=110)
    plt.close(fig)
    numbers["order"] = order
    backends = ", ".join(models.available_backends())
    return {"title": "MuJoCo convergence and cost (Table 1 pair, theta0 = 60 deg)",
            "images": ["mujoco_convergence.png"],
            "tables": [(["backend", "segments", "tip error [mm]", "us per step"], rows)],
            "text": f"Backends available with this MuJoCo ({models.mujoco.__version__}): "
            f"{backends} (flex needs MuJoCo >= 4, cable 3.x). Fitted order {order:.2f} "
            "(target >= 1.5). Costs measured on this machine during this run.",
            "numbers": numbers}


SIDE_TITLE = "Solver vs flex vs cable"
SIDE_BACKENDS = ("flex", "cable")


def _unavailable(backend: str) -> str:
    """Why ``backend`` has no rows in this run and how to get them."""
    if backend == "cable":
        return ("cable backend not run: it needs a Python with mujoco==3.17.0 (MuJoCo 4 removed "
                "the cable plugin). Create it with `make venv317` (.venv317 in the repo root, "
                "used by default) or pass --cable-python PATH.")
    return (f"flex backend not run: it needs MuJoCo >= 4 (this report runs MuJoCo "
            f"{models.mujoco.__version__}).")


def backend_rows(out: Path, preset: str, segments: int, quick: bool,
                 cable_python: str | None) -> dict[str, dict]:
    """:mod:`model_rows` results per backend: in-process for the installed MuJoCo's backend,
    with ``cable_python`` for the cable backend otherwise; ``{"unavailable": why}`` or
    ``{"failed": message}`` where there are none."""
    res: dict[str, dict] = {}
    for b in SIDE_BACKENDS:
        if b in models.available_backends():
            res[b] = model_rows.compute_rows(b, preset, segments, quick)
        elif b == "cable" and cable_python:
            try:
                res[b] = model_rows.rows_from_python(cable_python, out / "model_rows_cable.json",
                                                     b, preset, segments, quick)
            except model_rows.RowsError as exc:
                res[b] = {"failed": f"cable backend failed (--cable-python {cable_python}): "
                                    f"{exc}"}
        else:
            res[b] = {"unavailable": _unavailable(b)}
    return res


def _cell(row: dict | None, key: str, fmt: str) -> str:
    if row is None:
        return "-"
    if "error" in row:
        return "failed"
    v = row.get(key)
    return "-" if v is None else format(v, fmt)


def _by_case(res: dict[str, dict]) -> tuple[list[str], dict[str, dict[str, dict]]]:
    """Configuration labels (in order) and rows[backend][label]."""
    labels: list[str] = []
    rows: dict[str, dict[str, dict]] = {}
    for b, r in res.items():
        rows[b] = {row["case"]: row for row in r.get("rows", [])}
        labels += [k for k in rows[b] if k not in labels]
    return labels, rows


def _side_tables(res: dict[str, dict]) -> list[tuple[list[str], list[list[str]]]]:
    """The per-configuration table and the per-backend cost table."""
    labels, rows = _by_case(res)
    head = ["configuration", "solver tip x, y, z [mm]"]
    head += [f"{b} tip error [mm]" for b in SIDE_BACKENDS]
    head += [f"{b} theta(L) error [deg]" for b in SIDE_BACKENDS]
    head += [f"{b} us / mj_step" for b in SIDE_BACKENDS]
    body = []
    for lab in labels:
        got = [rows[b].get(lab) for b in SIDE_BACKENDS]
        ref = next((r for r in got if r is not None and "solver_tip_mm" in r), None)
        tip = ", ".join(f"{x:.2f}" for x in ref["solver_tip_mm"]) if ref else "-"
        body.append([lab, tip] + [_cell(r, "tip_error_mm", ".4f") for r in got]
                    + [_cell(r, "theta_error_deg", ".4f") for r in got]
                    + [_cell(r, "us_per_mj_step", ".0f") for r in got])
    cost = []
    for b in SIDE_BACKENDS:
        r = res[b]
        ok = [row for row in r.get("rows", []) if "error" not in row]
        if not ok:
            status = ("every row failed" if "rows" in r else "failed" if "failed" in r
                      else "not run")
            cost.append([b, "-", "-", "-", "-", "-", "-", status])
            continue
        th = [row["theta_error_deg"] for row in ok if row["theta_error_deg"] is not None]
        failed = len(r["rows"]) - len(ok)
        cost.append([b, r["mujoco_version"], str(r["segments"]),
                     f"{max(row['tip_error_mm'] for row in ok):.4f}",
                     f"{max(th):.4f}" if th else "-",
                     f"{np.median([row['us_per_mj_step'] for row in ok]):.0f}",
                     f"{np.median([row['settle_steps'] for row in ok]):.0f}",
                     f"ok ({r['elapsed_s']:.1f} s)" + (f", {failed} rows failed" if failed
                                                       else "")])
    cost_head = ["backend", "MuJoCo", "segments", "max tip error [mm]",
                 "max theta(L) error [deg]", "median us / mj_step", "median settle() steps",
                 "status"]
    return [(head, body), (cost_head, cost)]


def _side_figure(out: Path, res: dict[str, dict]) -> str | None:
    """Grouped bars per configuration: tip error, theta(L) error, cost per step."""
    labels, rows = _by_case(res)
    have = [b for b in SIDE_BACKENDS if rows.get(b)]
    if not have:
        return None
    x = np.arange(len(labels))
    width = 0.8 / len(have)
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.2))
    keys = (("tip_error_mm", "tip error [mm]", True),
            ("theta_error_deg", "theta(L) error [deg]", False),
            ("us_per_mj_step", "wall time per mj_step [us]", False))
    for ax, (key, ylabel, log) in zip(axs, keys, strict=True):
        for k, b in enumerate(have):
            vals = [rows[b].get(lab, {}).get(key) for lab in labels]
            y = np.array([np.nan if v is None else v for v in vals], dtype=float)
            ax.bar(x + (k - (len(have) - 1) / 2) * width, y, width, label=b, color=f"C{k}")
        if log:
            ax.set_yscale("log")
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=7)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
    fig.suptitle("MuJoCo backends against the solver (fresh model per configuration, settled)",
                 fontsize=10)
    fig.tight_layout()
    name = "mujoco_backends.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def side_by_side_section(out: Path, preset: str, segments: int, quick: bool,
                         cable_python: str | None) -> dict:
    """One section: the solver, the flex and the cable backend on the same actuations
    (:mod:`model_rows`), errors per configuration and the cost per step of each backend."""
    res = backend_rows(out, preset, segments, quick, cable_python)
    notes = [r.get("unavailable") or r.get("failed") for r in res.values()]
    text = (f"{segments} segments per tube. Each backend builds a fresh model at every "
            "configuration, settles it and is compared with the solver (fine step); tip errors "
            "in mm, theta(L) = psi_2 - psi_1 at the second tube's tip in deg, us / mj_step = "
            "median wall time of one mj_step over "
            f"{200 if quick else 500} steps (cable: with its torque correction), measured "
            "during this run on this machine. ")
    text += " ".join(n for n in notes if n)
    fig = _side_figure(out, res)
    return {"title": SIDE_TITLE, "images": [fig] if fig else [], "tables": _side_tables(res),
            "text": text, "numbers": res}


def snap_trace(robot, segments: int, quick: bool, renderer=None, frames: list | None = None):
    """Rotate the inner tube 0 -> 360 -> 0 deg slowly in MuJoCo; theta(L) trace and snaps."""
    inc = 1.0 if quick else 0.25
    up = np.arange(0.0, 360.0 + 1e-9, inc)
    path = np.r_[up, up[::-1][1:]]
    m = _build(robot, segments_per_tube=segments, rotations=[0.0, 0.0])
    _settle(m, quick)
    th0, thl = [], []
    offset = 0.0
    prev = None
    steps = 40 if quick else 30
    for x in path:
        m.set_actuation([-x * DEG, 0.0])
        m.step(steps)
        t = m.backbone().theta_tip / DEG
        if prev is not None:  # unwrap across the twist measurement's branch cut
            while t + offset - prev > 180.0:
                offset -= 360.0
            while t + offset - prev < -180.0:
                offset += 360.0
        prev = t + offset
        th0.append(x)
        thl.append(prev)
        if renderer is not None and frames is not None and 185.0 <= x <= 200.0 and len(
                thl) > 1 and path[len(thl) - 1] > path[len(thl) - 2]:
            bb = m.backbone()
            renderer(bb, frames)
    th0, thl = np.array(th0), np.array(thl)
    # a snap is a fast change of theta_L; a dynamic snap may span several increments: merge
    jumps = np.nonzero(np.abs(np.diff(thl)) > 10.0)[0]
    snaps: list[float] = []
    last = -10
    for j in jumps:
        if j - last > 1:
            snaps.append(float(th0[j + 1]))
        last = j
    return th0, thl, snaps


def table2_tips(quick: bool, segments: int):
    """MuJoCo tips at the Section 5.2 inputs (followed from 0 deg in one simulation each)."""
    p = presets.get("table2")
    configs = {"full": np.arange(0.0, 281.0, 20.0), "partial": np.arange(0.0, 201.0, 20.0)}
    if quick:
        configs = {k: v[::3] for k, v in configs.items()}
    tips = {}
    for name, angles in configs.items():
        beta = p.beta(name)
        m = _build(p.robot, segments_per_tube=segments, rotations=[0.0, 0.0],
                   translations=beta)
        prev = np.zeros(2)
        for a in angles:
            rot = np.array([-a * DEG, 0.0])
            _move(m, prev, beta, rot, beta)
            prev = rot
            _settle(m, quick)
            tips[(name, float(a))] = m.backbone().tip_position.copy()
    return tips


def renders_section(out: Path, segments: int, quick: bool) -> dict:
    """Headless MuJoCo renders of representative configurations."""
    import imageio.v2 as imageio

    from cannula_env.rendering import CannulaRenderer

    images = []
    for name, rot, beta in (("table1", [-60 * DEG, 0.0], None),
                            ("table1", [-170 * DEG, 0.0], None),
                            ("three_tube", [0.0, 1.2, -0.8], "default")):
        p = presets.get(name)
        b = p.beta(beta)
        m = _build(p.robot, segments_per_tube=segments, rotations=[0.0] * p.robot.n,
                   translations=b)
        _move(m, np.zeros(p.robot.n), b, np.asarray(rot), b)
        _settle(m, quick)
        bb = m.backbone()
        reach = float(np.max(np.linalg.norm(bb.positions, axis=1)))
        radii = [t.outer_diameter / 2 for t in p.robot.tubes] + [0.3e-3]
        r = CannulaRenderer(radii, reach, width=640, height=480)
        lines = [bb.positions[bb.s <= bb.tip_s[i] + 1e-12] for i in range(p.robot.n)]
        # a 10 mm scale bar on the floor plane's level
        z0 = -0.1 * reach
        lines.append(np.array([[0.0, 0.02 * reach, z0], [0.01, 0.02 * reach, z0]]))
        r.update(lines, goal=bb.tip_position, tolerance=1e-4, tip=bb.tip_position)
        img = r.render("rgb_array")
        r.close()
        fname = f"render_{name}_{len(images)}.png"
        imageio.imwrite(out / fname, img)
        images.append(fname)
    return {"title": "MuJoCo renders (headless)", "images": images, "tables": [],
            "text": "Tubes drawn with their outer radii (scaled up together for visibility); "
            "the bar on the floor is 10 mm long; the red sphere marks the tip.", "numbers": {}}


def frame_grabber(robot, width: int = 480, height: int = 360):
    """A callback (backbone, frames) that renders the model's backbone into ``frames``."""
    from cannula_env.rendering import CannulaRenderer

    radii = [t.outer_diameter / 2 for t in robot.tubes]
    state: dict = {}

    def grab(bb, frames: list) -> None:
        if "r" not in state:
            reach = float(np.max(np.linalg.norm(bb.positions, axis=1))) * 1.3
            state["r"] = CannulaRenderer(radii, reach, width=width, height=height)
        lines = [bb.positions[bb.s <= bb.tip_s[i] + 1e-12] for i in range(robot.n)]
        state["r"].update(lines, goal=bb.tip_position, tolerance=1e-4, tip=bb.tip_position)
        frames.append(state["r"].render("rgb_array").copy())

    return grab


def write_gif(path: Path, frames: list) -> None:
    import imageio.v2 as imageio

    if frames:
        imageio.mimsave(path, frames, duration=0.08, loop=0)
