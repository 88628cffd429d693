"""Report sections: the MuJoCo rod model against the solver (shapes, the backends side by side,
telescoping, convergence, the slow snapping sweep, the Table 2 inputs) and the headless renders.

Each section is ``section(ctx) -> SectionResult``; tolerances are those of the project's tests
(tests/test_backends.py), scaled with the segment length h where the error is O(h^2).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

import models
from solver import ActuationError, follow, solve, validate_actuation
from solver.units import DEG
from workbench import machine, model_rows
from workbench.report import paper
from workbench.report.core import Check, Figure, ReportContext, SectionResult, Table
from workbench.report.sim import FINE, build, ctx_key, memo, move, progress, settle
from workbench.report.style import COLORS, SERIES, label_3d, log_ticks, plt, savefig, set_equal_3d

#: tests/test_backends.py at N = 40 segments: tip <= 0.1 mm, theta(L) <= 0.1 deg (measured flex
#: <= 0.047 mm / 0.016 deg, cable <= 0.05 mm / 0.03 deg); both layouts are second order.
TIP40_MM, THETA40_DEG = 0.1, 0.1
#: tests/test_backends.py at N = 20 (Table 1 pair): tip <= 0.3 mm (measured 0.18 mm).
TIP20_MM = 0.3
#: tests/test_backends.py: telescoping sweep tip error / exposed length (flex 0.25 %).
SWEEP_REL = {"flex": 0.25, "cable": 0.02}
#: tests/test_backends.py: fitted convergence order of the tip error over N = 10, 20, 40.
ORDER = {"flex": 1.5, "cable": 1.8}
#: Fold lag of the slow sweep [deg]: measured 1.2 deg at 0.25 deg and
#: 30 steps per increment, < 5 deg at 1 deg and 40 steps (``--quick``).
SNAP_LAG_DEG = 5.0


#: The three per-step costs a reader meets, and what each measures.
COSTS_NOTE = (
    "Three per-step costs appear in this project, and they measure different things: (1) the "
    "README's and benchmarks/models.md's \"us / mj_step (CPU)\" (e.g. 176 us for the Table 1 "
    "pair at 20 segments, flex) is the CPU time of one raw mujoco.mj_step, best of 5 "
    "(scripts/bench_models.py), unaffected by other jobs; (2) \"mj_step [us]\" in section "
    "\"Solver vs flex vs cable\" is the median wall time of one raw mj_step during this "
    "report, so on a shared machine it grows with the load; (3) \"RodModel.step\" in section "
    "\"MuJoCo convergence and cost\" is the wall time of the model's step as the "
    "environments call it: mj_step plus the Python around it (actuation targets, the tie "
    "correction, the warning check), the largest of the three. Load average at this section's "
    "end: {load}.")


def _h2(tol: float, n_ref: int, n: int) -> float:
    """A tolerance measured at ``n_ref`` segments carried to ``n`` (error ~ h^2)."""
    return tol * (n_ref / n) ** 2


def _backend(ctx: ReportContext) -> str:
    return ctx.backend or "flex"


def _input_angles(n: int) -> list[float]:
    return [0.0, 60.0, 120.0, 170.0] if n == 2 else [0.0, 90.0, 180.0, 270.0]


def _best_plane(pts: np.ndarray) -> tuple[int, int]:
    """The two coordinates with the largest spread: the projection that shows the shape."""
    spread = np.ptp(pts, axis=0)
    i, j = sorted(np.argsort(spread)[-2:])
    return int(i), int(j)


def shapes(ctx: ReportContext) -> SectionResult:
    """Solver and MuJoCo backbones overlaid, the error along s (paper Fig. 12 style)."""
    p, b = ctx.preset, _backend(ctx)
    robot, beta = p.robot, p.beta()
    angles = _input_angles(robot.n)
    rot = [np.r_[-a * DEG, np.zeros(robot.n - 1)] for a in angles]
    fr = follow(robot, (np.array(rot), np.tile(beta, (len(rot), 1))))
    m = build(ctx, robot, segments_per_tube=ctx.segments, rotations=rot[0], translations=beta)
    fig = plt.figure(figsize=(13.5, 4.4))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axp = fig.add_subplot(1, 3, 2)
    axe = fig.add_subplot(1, 3, 3)
    rows, tips, thetas, maxes, allp = [], [], [], [], []
    refs = []
    for k, st in enumerate(fr.states):
        move(m, rot[max(k - 1, 0)], beta, rot[k], beta)
        sr = settle(m, ctx.quick)
        bb = m.backbone()
        ref = solve(robot, rot[k], beta, guess=st.distal_angles, max_step=FINE)
        refs.append((ref, bb))
        err = np.linalg.norm(bb.positions - ref.positions_at(bb.s), axis=1)
        tip = float(np.linalg.norm(bb.tip_position - ref.tip_position)) * 1e3
        th = abs(bb.theta_tip - ref.theta_tip) / DEG if robot.n >= 2 else 0.0
        tips.append(tip)
        thetas.append(float(th))
        maxes.append(float(err.max() * 1e3))
        allp.append(ref.positions * 1e3)
        axe.semilogy(bb.s * 1e3, np.maximum(err * 1e3, 1e-7), color=SERIES[k],
                     label=f"theta0 = {angles[k]:.0f} deg")
        rows.append((f"{angles[k]:.0f}", f"{tip:.4f}", f"{th:.4f}", f"{maxes[-1]:.4f}",
                     str(sr.steps), "yes" if sr.converged else "NO"))
    pts = np.concatenate(allp)
    i, j = _best_plane(pts)
    xyz = "xyz"
    for k, (ref, bb) in enumerate(refs):
        P, Q = ref.positions * 1e3, bb.positions * 1e3
        ax3.plot(P[:, 0], P[:, 1], P[:, 2], "-", color=COLORS["solver"], lw=1.0)
        ax3.plot(Q[:, 0], Q[:, 1], Q[:, 2], "o", color=COLORS[b], ms=2)
        axp.plot(P[:, i], P[:, j], "-", color=COLORS["solver"], lw=1.0,
                 label="solver" if k == 0 else None)
        axp.plot(Q[:, i], Q[:, j], "o", color=COLORS[b], ms=2.2,
                 label=f"MuJoCo {b}" if k == 0 else None)
        axp.annotate(f"{angles[k]:.0f} deg", (P[-1, i], P[-1, j]), fontsize=7,
                     xytext=(4, 2), textcoords="offset points", color=SERIES[k])
    set_equal_3d(ax3, pts)
    label_3d(ax3)
    ax3.set_title("3D: solver (lines), MuJoCo (dots)")
    axp.set_aspect("equal", adjustable="datalim")
    axp.set_xlabel(f"{xyz[i]} [mm]")
    axp.set_ylabel(f"{xyz[j]} [mm]")
    axp.legend(loc="best")
    axp.set_title(f"projection on the {xyz[i]}-{xyz[j]} plane (tips labelled with theta0)")
    axe.set_xlabel("arc length s [mm]")
    axe.set_ylabel("|MuJoCo - solver| position error [mm]")
    log_ticks(axe, "y")
    axe.legend(loc="lower right")
    axe.set_title("error along the arc (cf. paper Fig. 12)")
    fig.tight_layout()
    name = "mujoco_shapes.png"
    savefig(fig, ctx.out / name)
    tol_tip, tol_th = _h2(TIP40_MM, 40, ctx.segments), _h2(THETA40_DEG, 40, ctx.segments)
    why = (f"tests/test_backends.py at 40 segments: {TIP40_MM} mm / {THETA40_DEG} deg (measured "
           "< half of it); the layout is second order, so the bound scales as (40 / N)^2")
    checks: tuple[Check, ...] = (
        Check(name=f"largest tip error over the inputs, {ctx.segments} segments",
              value=max(tips), tolerance=tol_tip, unit="mm", why=why),)
    if robot.n >= 2:
        checks += (Check(name=f"largest theta(L) error, {ctx.segments} segments",
                         value=max(thetas), tolerance=tol_th, unit="deg", why=why),)
    return SectionResult(
        key="shapes", title=f"MuJoCo ({b}, {ctx.segments} segments) vs solver: shapes",
        purpose="Checks that the settled MuJoCo rod reproduces the solver's backbone along the "
        "whole arc, for the inner tube rotated through several inputs in one simulation.",
        figures=(Figure(file=name, caption=f"{ctx.robot_name} at its default translations, "
                        f"inner tube rotated by theta0 = "
                        f"{', '.join(f'{a:.0f}' for a in angles)} deg. Black lines: solver "
                        f"(step {FINE * 1e3:.2f} mm); dots: MuJoCo {b} vertices "
                        f"({ctx.segments} segments per tube). Right: distance between them "
                        "along the arc."),),
        tables=(Table(header=("theta0 [deg]", "tip error [mm]", "theta(L) error [deg]",
                              "max error along s [mm]", "settle steps", "converged"),
                      rows=tuple(rows)),),
        checks=checks,
        text="The model is driven continuously through the inputs in one simulation and settled "
        "at each; the solver state is the branch followed from the first input.",
        numbers={"theta0_deg": angles, "tip_error_mm": tips, "theta_error_deg": thetas,
                 "max_error_mm": maxes})


# ---------------------------------------------------------------- solver vs flex vs cable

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
    with ``cable_python`` for the cable backend otherwise (in a second process, at the same
    time: the machine's second core); ``{"unavailable": why}`` or ``{"failed": message}``
    where there are none."""
    res: dict[str, dict] = {}
    with ThreadPoolExecutor(max_workers=1) as pool:
        fut = None
        if "cable" not in models.available_backends() and cable_python:
            fut = pool.submit(model_rows.rows_from_python, cable_python,
                              out / "model_rows_cable.json", "cable", preset, segments, quick)
        for b in SIDE_BACKENDS:
            if b in models.available_backends():
                res[b] = model_rows.compute_rows(b, preset, segments, quick)
        for b in SIDE_BACKENDS:
            if b in res:
                continue
            if b == "cable" and fut is not None:
                try:
                    res[b] = fut.result()
                except model_rows.RowsError as exc:
                    res[b] = {"failed": f"cable backend failed (--cable-python {cable_python}):"
                                        f" {exc}"}
            else:
                res[b] = {"unavailable": _unavailable(b)}
    return {b: res[b] for b in SIDE_BACKENDS}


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


def side_tables(res: dict[str, dict]) -> tuple[Table, Table]:
    """The per-configuration table and the per-backend summary table."""
    labels, rows = _by_case(res)
    head = ["configuration", "solver tip x, y, z [mm]"]
    head += [f"{b} tip error [mm]" for b in SIDE_BACKENDS]
    head += [f"{b} theta(L) error [deg]" for b in SIDE_BACKENDS]
    head += [f"{b} mj_step [us]" for b in SIDE_BACKENDS]
    body = []
    for lab in labels:
        got = [rows[b].get(lab) for b in SIDE_BACKENDS]
        ref = next((r for r in got if r is not None and "solver_tip_mm" in r), None)
        tip = ", ".join(f"{x:.2f}" for x in ref["solver_tip_mm"]) if ref else "-"
        body.append(tuple([lab, tip] + [_cell(r, "tip_error_mm", ".4f") for r in got]
                          + [_cell(r, "theta_error_deg", ".4f") for r in got]
                          + [_cell(r, "us_per_mj_step", ".0f") for r in got]))
    cost = []
    for b in SIDE_BACKENDS:
        r = res[b]
        ok = [row for row in r.get("rows", []) if "error" not in row]
        if not ok:
            status = ("every row failed" if "rows" in r else "failed" if "failed" in r
                      else "not run")
            cost.append((b, "-", "-", "-", "-", "-", "-", status))
            continue
        th = [row["theta_error_deg"] for row in ok if row["theta_error_deg"] is not None]
        failed = len(r["rows"]) - len(ok)
        cost.append((b, r["mujoco_version"], str(r["segments"]),
                     f"{max(row['tip_error_mm'] for row in ok):.4f}",
                     f"{max(th):.4f}" if th else "-",
                     f"{np.median([row['us_per_mj_step'] for row in ok]):.0f}",
                     f"{np.median([row['settle_steps'] for row in ok]):.0f}",
                     f"ok ({r['elapsed_s']:.1f} s)" + (f", {failed} rows failed" if failed
                                                       else "")))
    cost_head = ("backend", "MuJoCo", "segments", "max tip error [mm]",
                 "max theta(L) error [deg]", "median mj_step [us]", "median settle() steps",
                 "status")
    return (Table(header=tuple(head), rows=tuple(body)),
            Table(header=cost_head, rows=tuple(cost)))


def _side_figure(out: Path, res: dict[str, dict]) -> str | None:
    """Grouped bars per configuration: tip error, theta(L) error, cost per step."""
    labels, rows = _by_case(res)
    have = [b for b in SIDE_BACKENDS if rows.get(b)]
    if not have:
        return None
    x = np.arange(len(labels))
    width = 0.8 / len(have)
    fig, axs = plt.subplots(1, 3, figsize=(14, 4.6))
    # log axes: values below the floor (theta(L) is exactly 0 at theta0 = 0 by symmetry) are
    # drawn at the floor
    keys = (("tip_error_mm", "tip error [mm]", 1e-4),
            ("theta_error_deg", "theta(L) error [deg] (floor 1e-4)", 1e-4),
            ("us_per_mj_step", "wall time per mj_step [us]", None))
    for ax, (key, ylabel, floor) in zip(axs, keys, strict=True):
        for k, b in enumerate(have):
            vals = [rows[b].get(lab, {}).get(key) for lab in labels]
            y = np.array([np.nan if v is None else v for v in vals], dtype=float)
            if floor is not None:
                y = np.maximum(y, floor)
            ax.bar(x + (k - (len(have) - 1) / 2) * width, y, width, label=b, color=COLORS[b])
        if floor is not None:
            ax.set_yscale("log")
            ax.set_ylim(bottom=floor)
            log_ticks(ax, "y")
        ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=7)
        ax.set_ylabel(ylabel)
        ax.legend()
    fig.suptitle("MuJoCo backends against the solver (fresh model per configuration, settled)")
    fig.tight_layout()
    name = "mujoco_backends.png"
    savefig(fig, out / name)
    return name


def compare(ctx: ReportContext) -> SectionResult:
    """The solver, the flex and the cable backend on the same actuations (:mod:`model_rows`)."""
    from solver import presets

    n = ctx.compare_segments
    name, note = ctx.robot_name, ""
    if name not in presets.NAMES:
        name = presets.DEFAULT
        note = (f"the rows run in a second Python (MuJoCo 3.17) that reads a bundled preset by "
                f"name, so this section uses {name} rather than the robot file")
    res = backend_rows(ctx.out, name, n, ctx.quick, ctx.cable_python)
    notes = [r.get("unavailable") or r.get("failed") for r in res.values()]
    text = (f"{n} segments per tube. Each backend builds a fresh model at every configuration, "
            "settles it and is compared with the solver (fine step); theta(L) = psi_2 - psi_1 at "
            "the second tube's tip. \"mj_step [us]\" is the median wall time of one raw "
            f"`mujoco.mj_step` over {200 if ctx.quick else 500} steps (cable: with its torque "
            "correction's callback, i.e. its physics), measured during this run. ")
    text += " ".join(x for x in notes if x)
    text += "\n\n" + COSTS_NOTE.format(load=" / ".join(map(str, machine.load())))
    fig = _side_figure(ctx.out, res)
    checks = []
    for b in SIDE_BACKENDS:
        ok = [row for row in res[b].get("rows", []) if "error" not in row]
        if not ok:
            continue
        checks.append(Check(
            name=f"{b}: largest tip error over {len(ok)} configurations, {n} segments",
            value=max(row["tip_error_mm"] for row in ok), tolerance=_h2(TIP20_MM, 20, n),
            unit="mm", why=f"tests/test_backends.py: {TIP20_MM} mm at 20 segments on the Table 1 "
            "pair (measured 0.18 mm), scaled as (20 / N)^2"))
        th = [row["theta_error_deg"] for row in ok if row["theta_error_deg"] is not None]
        if th:
            checks.append(Check(
                name=f"{b}: largest theta(L) error, {n} segments", value=max(th),
                tolerance=_h2(THETA40_DEG, 40, n), unit="deg",
                why=f"tests/test_backends.py: {THETA40_DEG} deg at 40 segments over theta0 up "
                "to 170 deg, scaled as (40 / N)^2"))
    figs = (Figure(file=fig, caption=f"Tip and theta(L) errors of each backend against the "
                   f"solver, and the cost of one mj_step, per configuration ({n} segments). "
                   "Blue: flex (MuJoCo 4), red: cable (MuJoCo 3.17)."),) if fig else ()
    return SectionResult(
        key="compare", title="Solver vs flex vs cable",
        purpose="Checks both MuJoCo backends against the solver on the same actuations and "
        "measures the cost of one physics step of each.",
        figures=figs, tables=side_tables(res), checks=tuple(checks), text=text,
        robot_note=note, numbers=res)


# ---------------------------------------------------------------- telescoping

def _telescoping_waypoints(preset) -> list[tuple[np.ndarray, np.ndarray]]:
    """Rotations and translations visited in one simulation: from the most retracted
    translation set to the default one and beyond, each translation kept only if valid."""
    robot = preset.robot
    n = robot.n
    sets = [preset.beta(k) for k in sorted(preset.translations)]
    hi = preset.beta()
    lo = min(sets, key=lambda b: float(b[0]))
    if len(sets) == 1:  # no retracted set: pull the tubes back by 20 mm (innermost) to 10 mm
        lo = hi - np.linspace(0.02, 0.01, n)
    rots = [np.zeros(n), np.r_[0.0, 1.0, -1.0, 0.5][:n], np.r_[1.5, -0.5, 2.0, -1.0][:n],
            np.r_[-1.0, 2.5, 0.5, 1.0][:n]]
    extend = np.minimum(0.0, hi + np.array([0.03, 0.02, 0.0, 0.0])[:n])
    half = 0.5 * (lo + hi)
    betas = [lo, hi, extend, half + np.r_[0.01, np.zeros(n - 1)]]
    out = []
    for a, b in zip(rots, betas, strict=True):
        try:
            validate_actuation(robot, a, b)
        except ActuationError:
            b = hi
        out.append((a, b))
    return out


def telescoping(ctx: ReportContext) -> SectionResult:
    """A continuous sweep of rotations and translations in one simulation."""
    p, b = ctx.preset, _backend(ctx)
    robot = p.robot
    waypoints = _telescoping_waypoints(p)
    s_max = max(float(w[1][0] + robot.lengths[0]) for w in waypoints)
    m = build(ctx, robot, segments_per_tube=ctx.segments, rotations=waypoints[0][0],
              translations=waypoints[0][1],
              options=models.ModelOptions(max_exposed_length=s_max))
    rows, rel, allp, shapes_ = [], [], [], []
    prev = waypoints[0]
    for k, (a, bt) in enumerate(waypoints):
        if k:  # --quick: coarser increments between waypoints (each is settled anyway)
            move(m, prev[0], prev[1], a, bt, max_angle=(4.0 if ctx.quick else 2.0) * DEG)
        prev = (a, bt)
        sr = settle(m, ctx.quick)
        ref = solve(robot, a, bt, max_step=FINE)
        bb = m.backbone()
        err = float(np.linalg.norm(bb.tip_position - ref.tip_position))
        exposed = float(bt[0] + robot.lengths[0])
        rel.append(err / exposed * 100)
        shapes_.append((ref.positions * 1e3, bb.positions * 1e3))
        allp.append(ref.positions * 1e3)
        rows.append((str(k), ", ".join(f"{x / DEG:.0f}" for x in a),
                     ", ".join(f"{x * 1e3:.1f}" for x in bt), f"{exposed * 1e3:.1f}",
                     f"{err * 1e3:.4f}", f"{rel[-1]:.4f}", "yes" if sr.converged else "NO"))
    pts = np.concatenate(allp)
    i, j = _best_plane(pts)
    fig = plt.figure(figsize=(12, 5.0))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    axp = fig.add_subplot(1, 2, 2)
    xyz = "xyz"
    for k, (P, Q) in enumerate(shapes_):
        c = SERIES[k]
        ax3.plot(P[:, 0], P[:, 1], P[:, 2], "-", color=c, lw=1.2)
        ax3.plot(Q[:, 0], Q[:, 1], Q[:, 2], "o", color=c, ms=1.6)
        axp.plot(P[:, i], P[:, j], "-", color=c, lw=1.2, label=f"waypoint {k}: solver")
        axp.plot(Q[:, i], Q[:, j], "o", color=c, ms=2.0, mfc="none", mew=0.7)
    axp.plot([], [], "o", color="0.3", mfc="none", label=f"MuJoCo {b} vertices")
    set_equal_3d(ax3, pts)
    label_3d(ax3)
    ax3.set_title("3D, equal scales: solver (lines), MuJoCo (dots)")
    axp.set_aspect("equal", adjustable="datalim")
    axp.set_xlabel(f"{xyz[i]} [mm]")
    axp.set_ylabel(f"{xyz[j]} [mm]")
    axp.legend(loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    axp.set_title(f"projection on the {xyz[i]}-{xyz[j]} plane (equal scales)")
    fig.tight_layout()
    name = "mujoco_telescoping.png"
    savefig(fig, ctx.out / name)
    return SectionResult(
        key="telescoping", title=f"Telescoping sweep in one simulation ({ctx.segments} "
        "segments)",
        purpose="Checks that one MuJoCo model follows simultaneous rotations and translations "
        "(tubes extending and retracting through the exit) and stays on the solver's shape.",
        figures=(Figure(file=name, caption=f"{ctx.robot_name}: the model driven through "
                        f"{len(waypoints)} waypoints (table) in one simulation; lines: solver, "
                        f"dots: MuJoCo {b}, one colour per waypoint."),),
        tables=(Table(header=("waypoint", "rotations [deg]", "translations [mm]",
                              "exposed length [mm]", "tip error [mm]",
                              "tip error [% of exposed]", "converged"), rows=tuple(rows)),),
        checks=(Check(name="largest tip error / exposed length over the waypoints",
                      value=max(rel), tolerance=SWEEP_REL[b], unit="%",
                      why="tests/test_backends.py's telescoping sweep (flex 0.25 %, cable "
                      "0.02 %)"),),
        numbers={"tip_error_percent": rel})


# ---------------------------------------------------------------- convergence

def convergence(ctx: ReportContext) -> SectionResult:
    """MuJoCo error vs segment count (log-log, fitted order) and the cost per step."""
    p = ctx.preset
    robot, beta = p.robot, p.beta()
    rot = np.r_[-60 * DEG, np.zeros(robot.n - 1)]
    ref = solve(robot, rot, beta, max_step=FINE)
    segs = [10, 20, 40] if ctx.quick else [10, 20, 40, 80]
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.9))
    rows: list[tuple[str, ...]] = []
    numbers: dict[str, object] = {"segments": segs}
    checks = []
    for b in models.available_backends():
        errs, costs = [], []
        for n in segs:
            progress(f"convergence: {b}, {n} segments")
            m = models.build(robot, segments_per_tube=n, rotations=rot, translations=beta,
                             backend=b)
            settle(m, ctx.quick)
            errs.append(float(np.linalg.norm(m.backbone().tip_position - ref.tip_position)))
            t = time.perf_counter()
            m.step(200)
            costs.append((time.perf_counter() - t) / 200 * 1e6)
        fit = float(-np.polyfit(np.log(segs), np.log(errs), 1)[0])
        axs[0].loglog(segs, np.array(errs) * 1e3, "o-", color=COLORS[b],
                      label=f"{b}, fitted order {fit:.2f}")
        axs[1].loglog(segs, costs, "o-", color=COLORS[b], label=b)
        rows += [(b, str(n), f"{e * 1e3:.4f}", f"{c:.0f}")
                 for n, e, c in zip(segs, errs, costs, strict=True)]
        numbers[b] = {"tip_error_mm": [e * 1e3 for e in errs], "us_per_model_step": costs,
                      "order": fit}
        checks.append(Check(name=f"{b}: fitted order of the tip error over N = "
                            f"{', '.join(map(str, segs))}", value=fit, tolerance=ORDER[b],
                            unit="", at_least=True,
                            why="second-order layout (tests/test_backends.py asserts "
                            f">= {ORDER[b]}, measured 2.0)"))
        e0 = errs[0] * 1e3 * 1.6  # offset so that the guide does not hide the data
        axs[0].loglog(segs, e0 * (segs[0] / np.array(segs)) ** 2, ":", color="0.4",
                      label="guide: order 2")
    for ax in axs:
        ax.set_xlabel("segments per tube N")
        ax.set_xticks(segs, [str(s) for s in segs])
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
    axs[0].set_ylabel("tip error [mm]")
    log_ticks(axs[0], "y")
    axs[0].legend()
    axs[1].set_ylabel("wall time per RodModel.step [us]")
    log_ticks(axs[1], "y")
    axs[1].legend()
    fig.tight_layout()
    savefig(fig, ctx.out / "mujoco_convergence.png")
    backends = ", ".join(models.available_backends())
    return SectionResult(
        key="convergence", title="MuJoCo convergence and cost",
        purpose="Checks that the MuJoCo model converges to the solver at second order as the "
        "segments are refined, and shows what a step costs.",
        figures=(Figure(file="mujoco_convergence.png",
                        caption=f"{ctx.robot_name}, inner tube rotated by theta0 = 60 deg. Left: "
                        "tip error against the solver (fine step) vs segments per tube, with "
                        "a slope-2 guide. Right: wall time of one RodModel.step."),),
        tables=(Table(header=("backend", "segments", "tip error [mm]",
                              "RodModel.step [us]"), rows=tuple(rows)),),
        checks=tuple(checks),
        text=f"Backends available with this MuJoCo ({models.mujoco.__version__}): {backends} "
        "(flex needs MuJoCo >= 4, cable 3.x).\n\n"
        + COSTS_NOTE.format(load=" / ".join(map(str, machine.load()))),
        numbers=numbers)


# ---------------------------------------------------------------- snapping sweep

def snap_increment(quick: bool) -> tuple[float, int]:
    """The slow sweep's increment [deg] and MuJoCo steps per increment."""
    return (1.0, 40) if quick else (0.25, 30)


#: Increment [deg] of the sweep away from the folds (one stable equilibrium there: the model
#: follows it at any small increment), default and ``--quick``.
COARSE_DEG = {False: 3.0, True: 6.0}
#: The sweep is fine (``snap_increment``) this far [deg] around the solver's folds.
FOLD_MARGIN_DEG = 12.0


def snap_window(folds: list[float]) -> tuple[float, float] | None:
    """theta0 range [deg] of the snap animation: around the first fold."""
    return None if not folds else (folds[0] - 6.0, folds[0] + 8.0)


def sweep_path(folds: list[float], inc: float, coarse: float) -> np.ndarray:
    """theta0 [deg] of the 0 -> 360 -> 0 deg sweep: ``inc`` within :data:`FOLD_MARGIN_DEG` of
    the folds, ``coarse`` elsewhere (everywhere ``inc`` without folds)."""
    if not folds:
        up = np.arange(0.0, 360.0 + 1e-9, inc)
    else:
        lo = max(0.0, min(folds) - FOLD_MARGIN_DEG)
        hi = min(360.0, max(folds) + FOLD_MARGIN_DEG)
        up = np.unique(np.r_[np.arange(0.0, lo, coarse), np.arange(lo, hi, inc),
                             np.arange(hi, 360.0, coarse), 360.0])
    return np.r_[up, up[::-1][1:]]


def snap_trace(ctx: ReportContext, folds: list[float]) -> dict:
    """Rotate the inner tube 0 -> 360 -> 0 deg slowly in MuJoCo (memoised per run; fine steps
    around the solver's ``folds`` [deg]): theta(L) trace, snaps, and frames of the model around
    the first fold."""
    window = snap_window(folds)

    def run() -> dict:
        from cannula_env.rendering import CannulaRenderer

        robot = ctx.preset.robot
        beta = ctx.preset.beta()
        inc, steps = snap_increment(ctx.quick)
        path = sweep_path(folds, inc, COARSE_DEG[ctx.quick])
        m = build(ctx, robot, segments_per_tube=ctx.snap_segments, rotations=np.zeros(robot.n),
                  translations=beta)
        settle(m, ctx.quick)
        th0, thl, frames, frame_th0 = [], [], [], []
        offset, prev = 0.0, None
        renderer = None
        t_last = time.perf_counter()
        for k, x in enumerate(path):
            m.set_actuation(np.r_[-x * DEG, np.zeros(robot.n - 1)], beta)
            m.step(steps)
            bb = m.backbone()
            t = bb.theta_tip / DEG
            if prev is not None:  # unwrap across the twist measurement's branch cut
                t += offset
                while t - prev > 180.0:
                    offset -= 360.0
                    t -= 360.0
                while t - prev < -180.0:
                    offset += 360.0
                    t += 360.0
            prev = t
            th0.append(x)
            thl.append(t)
            rising = k == 0 or path[k] > path[k - 1]
            if window is not None and rising and window[0] <= x <= window[1]:
                if renderer is None:
                    reach = float(np.max(np.linalg.norm(bb.positions, axis=1))) * 1.3
                    renderer = CannulaRenderer([tb.outer_diameter / 2 for tb in robot.tubes],
                                               reach, width=480, height=360)
                lines = [bb.positions[bb.s <= bb.tip_s[i] + 1e-12] for i in range(robot.n)]
                renderer.update(lines, goal=bb.tip_position, tolerance=1e-4,
                                tip=bb.tip_position)
                frames.append(renderer.render("rgb_array").copy())
                frame_th0.append(x)
            if time.perf_counter() - t_last > 10.0:
                progress(f"snapping sweep: theta0 = {x:.1f} deg ({k + 1}/{len(path)})")
                t_last = time.perf_counter()
        if renderer is not None:
            renderer.close()
        th0a, thla = np.array(th0), np.array(thl)
        # a snap is a fast change of theta_L; a dynamic snap may span several increments: merge
        jumps = np.nonzero(np.abs(np.diff(thla)) > 10.0)[0]
        snaps: list[float] = []
        last = -10
        for j in jumps:
            if j - last > 1:
                snaps.append(float(th0a[j + 1]))
            last = int(j)
        return {"theta0_deg": th0a, "theta_L_deg": thla, "snaps_deg": snaps, "frames": frames,
                "frame_theta0_deg": frame_th0, "increment_deg": inc, "steps": steps,
                "increments": len(path)}

    return memo(("snap_trace", *ctx_key(ctx), ctx.snap_segments), run)


def _caption_frames(frames: list, th0: list[float], caption: str, fold: float | None) -> list:
    """Frames with a caption bar: the theta0 readout and what is shown."""
    from PIL import Image, ImageDraw, ImageFont

    try:
        font = ImageFont.load_default(size=14)
    except TypeError:  # Pillow < 10.1: one bitmap size
        font = ImageFont.load_default()
    out = []
    for fr, t in zip(frames, th0, strict=True):
        img = Image.fromarray(np.asarray(fr))
        w, h = img.size
        canvas = Image.new("RGB", (w, h + 44), "white")
        canvas.paste(img, (0, 0))
        d = ImageDraw.Draw(canvas)
        status = "" if fold is None else (" (before the solver's fold)" if t < fold
                                          else " (past the solver's fold)")
        d.text((8, h + 4), f"theta0 = {t:6.2f} deg{status}", fill="black", font=font)
        d.text((8, h + 24), caption, fill="#444444", font=font)
        out.append(np.asarray(canvas))
    return out


def snapping(ctx: ReportContext) -> SectionResult:
    """The slow MuJoCo sweep's snaps against the solver's folds, and the snap animation."""
    robot = ctx.preset.robot
    b = _backend(ctx)
    if robot.n != 2:
        return SectionResult(key="snapping", title="Snapping in MuJoCo (slow sweep)",
                             purpose="Compares where MuJoCo snaps with the solver's folds.",
                             text=f"Shown for two-tube robots only; {ctx.robot_name} has "
                             f"{robot.n} tubes.")
    hyst = paper.hysteresis_run(ctx)
    folds = hyst["snaps_deg"]
    window = snap_window(folds)
    tr = snap_trace(ctx, folds)
    inc, steps = tr["increment_deg"], tr["steps"]
    msnaps = tr["snaps_deg"]
    figs = []
    if tr["frames"] and window is not None:
        import imageio.v2 as imageio

        frames = _caption_frames(tr["frames"], tr["frame_theta0_deg"],
                                 f"{ctx.robot_name}, MuJoCo {b}, inner tube turned "
                                 f"{inc:g} deg per {steps} steps", folds[0] if folds else None)
        imageio.mimsave(ctx.out / "snap.gif", frames, duration=0.08, loop=0)
        figs.append(Figure(file="snap.gif", caption=f"{ctx.robot_name}: the MuJoCo {b} model "
                           f"({ctx.snap_segments} segments) as the inner tube is turned through "
                           f"the first fold (theta0 = {window[0]:.0f}-{window[1]:.0f} deg, "
                           f"readout under each frame); the red sphere is the tip."))
    rows, checks, lags = [], [], []
    pairs = list(zip(folds, msnaps, strict=False))
    for k, (f, ms) in enumerate(pairs):
        up = k % 2 == 0
        lag = (ms - f) if up else (f - ms)
        lags.append(lag)
        rows.append(("increasing" if up else "decreasing", f"{f:.2f}", f"{ms:.2f}",
                     f"{lag:+.2f}"))
    if folds:
        checks.append(Check(name="|MuJoCo snaps - solver folds| on 0 -> 360 -> 0 deg",
                            value=float(abs(len(msnaps) - len(folds))), tolerance=0.0,
                            unit="snaps", why="the same hysteresis loop: one snap per fold"))
        worst = max((abs(x) for x in lags), default=float("nan"))
        checks.append(Check(name="largest |MuJoCo snap - solver fold|", value=worst,
                            tolerance=SNAP_LAG_DEG, unit="deg",
                            why="the model lags the quasi-static fold by a few increments "
                            "(see text); measured 1-3 deg"))
    text = (f"The sweep turns the inner tube in increments of {inc:g} deg within "
            f"{FOLD_MARGIN_DEG:g} deg of the solver's folds ({COARSE_DEG[ctx.quick]:g} deg "
            "elsewhere) and "
            f"runs {steps} MuJoCo steps per increment, so a snap is located to within one "
            "increment and is reported at the first increment after it. The model snaps after "
            "the solver's fold (on the way up; before it on the way down): near a fold the "
            "stable branch's stiffness against the snapping mode tends to zero, so the "
            "quasi-static relaxation of each increment slows down and the model trails the "
            "quasi-static equilibrium by a few increments until the branch is gone. A finer "
            "increment or more steps per increment shrink the lag (at 0.25 deg and 30 steps it "
            "is about 1 deg; README: a 40-segment model driven slowly enough snaps at 192.30 "
            "deg against the fold's 192.29).")
    if not folds:
        text = "The solver finds no fold on 0 -> 360 -> 0 deg for this robot. " + text
    return SectionResult(
        key="snapping", title=f"Snapping in MuJoCo (slow sweep, {ctx.snap_segments} segments)",
        purpose="Checks that the MuJoCo model snaps where the solver's stable branch ends "
        "(the folds), within the lag of a finite-rate sweep.",
        figures=tuple(figs),
        tables=(Table(header=("direction", "solver fold theta0 [deg]",
                              "MuJoCo snap theta0 [deg]", "lag [deg]"), rows=tuple(rows)),),
        checks=tuple(checks), text=text,
        numbers={"mujoco_snaps_deg": msnaps, "solver_folds_deg": folds, "lag_deg": lags,
                 "increment_deg": inc, "steps_per_increment": steps})


# ---------------------------------------------------------------- Table 2 inputs

def table2_tips(ctx: ReportContext) -> dict:
    """MuJoCo tips at the Section 5.2 inputs (followed from 0 deg in one simulation each),
    memoised per run."""
    def run() -> dict:
        p, configs = paper.table2_configs(ctx.quick)
        tips = {}
        for name, angles in configs.items():
            progress(f"Table 2 inputs: {name} overlap, {len(angles)} inputs")
            beta = p.beta(name)
            m = build(ctx, p.robot, segments_per_tube=ctx.segments, rotations=[0.0, 0.0],
                      translations=beta)
            prev = np.zeros(2)
            for a in angles:
                rot = np.array([-a * DEG, 0.0])
                move(m, prev, beta, rot, beta)
                prev = rot
                settle(m, ctx.quick)
                tips[(name, float(a))] = m.backbone().tip_position.copy()
        return tips

    return memo(("table2_tips", *ctx_key(ctx), ctx.segments), run)


#: tests/test_backends.py::test_table2_transmissions: N = 40, tip <= 0.05 mm (measured
#: 0.005-0.018 mm).
TABLE2_TIP_MM = 0.05


def table2_inputs(ctx: ReportContext) -> SectionResult:
    """The MuJoCo model at the Section 5.2 inputs against the solver's torsion model."""
    tips = table2_tips(ctx)
    runs = paper.table2_runs(ctx.quick)
    rows, errs = [], []
    for (name, a), tip in tips.items():
        st = runs.get((name, a, "torsion"))
        if st is None:
            continue
        e = float(np.linalg.norm(tip - st.tip_position) * 1e3)
        errs.append(e)
        rows.append((name, f"{a:.0f}", ", ".join(f"{x:.2f}" for x in st.tip_position * 1e3),
                     f"{e:.4f}"))
    return SectionResult(
        key="table2_inputs", title=f"MuJoCo on the Table 2 experiment inputs ({ctx.segments} "
        "segments)",
        purpose="Checks the MuJoCo physics with straight transmissions (torsion springs) against "
        "the solver's torsion model on the paper's Section 5.2 inputs; these tips are the "
        "reference of the next section.",
        robot_note="the paper's Table 2 wire and tube with its full- and partial-overlap "
        "translations (fixed: these are the paper's experiment inputs)",
        tables=(Table(header=("overlap", "input [deg]", "solver tip x, y, z [mm]",
                              "MuJoCo - solver [mm]"), rows=tuple(rows)),),
        checks=(Check(name=f"largest MuJoCo - torsion model tip difference, {ctx.segments} "
                      "segments", value=max(errs, default=float("nan")),
                      tolerance=_h2(TABLE2_TIP_MM, 40, ctx.segments), unit="mm",
                      why="tests/test_backends.py (Table 2 transmissions, 40 segments: "
                      "0.05 mm, measured <= 0.018 mm), scaled as (40 / N)^2"),),
        text="Each overlap's inputs are visited in order in one simulation (driven in 2 deg "
        "increments, settled at each input); the solver follows the same path.",
        numbers={"tip_diff_mm": errs})


# ---------------------------------------------------------------- renders (until the new
# renders section replaces it)
