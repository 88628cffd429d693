"""Report sections from the solver alone: the hysteresis loop of the report's robot, and the
paper's Fig. 3-6, Section 5 (Tables 4-5 layout) and Fig. 13 on the paper's own robots.

Every number comes from this run. The paper-figure sections use the paper's robots (their
``robot_note`` says so): they reproduce published figures, which only have a meaning for the
robots the paper drew them for. A tube with precurvature breaks keeps them wherever a section
derives a robot from it (``Tube.with_`` copies ``precurvature_breaks``), so the solver's grid
has a node at every break.
"""

from __future__ import annotations

import numpy as np

from solver import Robot, follow, presets, rotation_sweep, solve
from solver import closed_form as cf
from solver.equilibria import equilibria
from solver.units import DEG
from workbench.report.core import Check, Figure, ReportContext, SectionResult, Table
from workbench.report.sim import ctx_key, memo, progress
from workbench.report.style import (
    COLORS,
    SERIES,
    STABLE,
    UNSTABLE,
    label_3d,
    plt,
    savefig,
    set_equal_3d,
)

#: Table 1 pair: the fold of the stable branch (README; closed form and shooting agree).
FOLD_TABLE1_DEG = 192.29
#: Paper Fig. 4 roots at theta0 = 180 deg from Table 1 as printed (the paper's 84.4 / 275.6
#: come from rounded inputs; README).
ROOTS_TABLE1_DEG = (84.07, 180.0, 275.93)


def theta_tip(r) -> float:
    """Relative twist theta = psi_2 - psi_1 at the outer tube's tip [deg]."""
    return float(r.theta_tip / DEG)


def _break_wraps(x: np.ndarray, y: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """NaN between samples where ``y`` jumps by more than ``jump`` (a wrap or a pole): no
    spurious vertical line joins the two sides."""
    cut = np.nonzero(np.abs(np.diff(y)) > jump)[0]
    return np.insert(x, cut + 1, np.nan), np.insert(y, cut + 1, np.nan)


# ---------------------------------------------------------------- hysteresis

def hysteresis_run(ctx: ReportContext) -> dict:
    """The solver's equilibrium branches and the followed 0 -> 360 -> 0 deg path of the inner
    tube (two-tube robots), memoised per run."""
    def run() -> dict:
        robot, beta = ctx.preset.robot, ctx.preset.beta()
        # the continuation locates folds by bisection, so its step only sets the plot's detail
        up = np.arange(0.0, 360.0 + 1e-9, 3.0 if ctx.quick else 2.0)
        ang = -np.r_[up, up[::-1][1:]] * DEG
        fr = follow(robot, rotation_sweep(robot, 0, ang, beta))
        folds = [float((s.rotations[1] - s.rotations[0]) / DEG) for s in fr.snaps]
        # every equilibrium: coarse where there is one, dense between the folds (where the
        # unstable branch lives)
        coarse, dense = (30.0, 4.0) if ctx.quick else (10.0, 1.0)
        th0 = np.arange(0.0, 360.0 + 1e-9, coarse)
        if folds:
            lo, hi = min(folds) - 2 * dense, max(folds) + 2 * dense
            th0 = np.unique(np.r_[th0, np.arange(lo, hi + 1e-9, dense)])
        pts = []
        for k, t in enumerate(th0):
            if k % 15 == 0:
                progress(f"equilibria: theta0 = {t:.0f} deg ({k + 1}/{len(th0)})")
            for e in equilibria(robot, [-t * DEG, 0.0], beta):
                pts.append((t, theta_tip(e), bool(e.stable)))
        return {"branches": pts, "path_deg": -ang / DEG, "follow": fr,
                "theta_L_deg": np.array([theta_tip(s) for s in fr.states]),
                "snaps_deg": [float((s.rotations[1] - s.rotations[0]) / DEG) for s in fr.snaps]}

    return memo(("hysteresis", *ctx_key(ctx)), run)


def hysteresis(ctx: ReportContext) -> SectionResult:
    """theta(L) vs theta0: all equilibrium branches, the followed path, MuJoCo on top."""
    robot = ctx.preset.robot
    title = "Snapping and hysteresis (paper Section 4.3)"
    purpose = ("Shows every equilibrium branch of the robot (stable and unstable), where the "
               "followed stable branch ends in a fold and snaps, and the MuJoCo model driven "
               "along the same path.")
    if robot.n != 2:
        return SectionResult(key="hysteresis", title=title, purpose=purpose,
                             text=f"Shown for two-tube robots only; {ctx.robot_name} has "
                             f"{robot.n} tubes.")
    h = hysteresis_run(ctx)
    fr = h["follow"]
    pts = h["branches"]
    fig, ax = plt.subplots(figsize=(8, 5.2))
    st = np.array([p[2] for p in pts], dtype=bool)
    x = np.array([p[0] for p in pts])
    y = np.array([p[1] for p in pts])
    ax.plot(x[st], y[st], ".", color=STABLE, ms=4, label="stable equilibria (solver)")
    ax.plot(x[~st], y[~st], "x", color=UNSTABLE, ms=3, label="unstable equilibria (solver)")
    path, thl = h["path_deg"], h["theta_L_deg"]
    k = int(np.argmax(path))
    ax.plot(path[:k + 1], thl[:k + 1], "-", color=COLORS["solver"], lw=1.0,
            label="solver, followed: increasing")
    ax.plot(path[k:], thl[k:], "--", color=COLORS["solver"], lw=1.0,
            label="solver, followed: decreasing")
    for s in fr.snaps:
        t = float((s.rotations[1] - s.rotations[0]) / DEG)
        ax.annotate("", xy=(t, theta_tip(s.after)), xytext=(t, theta_tip(s.before)),
                    arrowprops={"arrowstyle": "->", "color": "k", "lw": 1.2})
    # solve() without a guess at rotations of the increasing path: its documented choice is
    # the state reached from the aligned configuration along the straight path, snapping at
    # folds (arc-length continuation through them), which is the increasing branch here
    picks = np.unique(np.linspace(0, k, 13 if ctx.quick else 37).astype(int))
    agree, strategies, d_x, d_y = 0, {}, [], []
    for i in picks:
        st_i = fr.states[i]
        r = solve(robot, st_i.rotations, st_i.translations)
        strategies[r.strategy] = strategies.get(r.strategy, 0) + 1
        same = r.success and float(np.max(np.abs(r.tip_position - st_i.tip_position))) < 1e-6
        agree += int(same)
        y0 = theta_tip(r)
        d_x.append(path[i])
        d_y.append(y0 + 360.0 * np.round((thl[i] - y0) / 360.0))
    ax.plot(d_x, d_y, "o", mfc="none", color="k", ms=6, lw=0,
            label="solve() without a guess (default rule)")
    numbers: dict = {"snaps_deg": h["snaps_deg"],
                     "energy_released_mJ": [s.energy_released * 1e3 for s in fr.snaps],
                     "default_solve_strategies": strategies,
                     "default_solve_agrees": agree, "default_solve_points": int(picks.size)}
    text = (f"Solver continuation ({3 if ctx.quick else 2} deg steps, folds located by "
            f"bisection): {fr.message}. solve() without a guess at {picks.size} rotations of "
            f"the increasing path returns its state at {agree} "
            f"(strategies: {', '.join(f'{k_} {v}' for k_, v in sorted(strategies.items()))}).")
    if ctx.use_mujoco:
        from workbench.report import mujoco

        tr = mujoco.snap_trace(ctx, h["snaps_deg"])
        b = ctx.backend or "flex"
        mth, mthl = tr["theta0_deg"], tr["theta_L_deg"]
        # theta(L) is an angle: shift the MuJoCo trace by whole turns onto the solver's branch
        shift = 360.0 * np.round((thl[0] - mthl[0]) / 360.0)
        ax.plot(mth, mthl + shift, "-", color=COLORS[b], lw=2.0, alpha=0.45,
                label=f"MuJoCo {b}, driven slowly")
        for t in tr["snaps_deg"]:
            ax.axvline(t, color=COLORS[b], lw=0.7, ls=":")
        numbers["mujoco_snaps_deg"] = tr["snaps_deg"]
        text += (" Dotted lines: where the MuJoCo model snapped (section \"Snapping in MuJoCo\" "
                 "explains the lag).")
    ax.set_xlabel("theta0 = alpha_2 - alpha_1 at the base [deg]")
    ax.set_ylabel("theta(L) at the outer tube's tip [deg]")
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 60))
    ax.set_title(f"{ctx.robot_name}: equilibrium branches, snaps (arrows), hysteresis")
    ax.legend(loc="upper left")
    fig.tight_layout()
    savefig(fig, ctx.out / "hysteresis.png")
    rows = tuple((f"snap {i + 1}", f"{t:.2f}", f"{theta_tip(s.before):.2f}",
                  f"{theta_tip(s.after):.2f}", f"{s.energy_released * 1e3:.3f}")
                 for i, (t, s) in enumerate(zip(h["snaps_deg"], fr.snaps, strict=True)))
    checks: tuple[Check, ...] = (
        Check(name="the followed 0 -> 360 -> 0 deg path completes (1 = yes)",
              value=float(fr.success), tolerance=1.0, unit="", at_least=True,
              why="continuation must not fail"),
        Check(name="solve() without a guess returns the increasing path's state (fraction of "
              f"{picks.size} rotations)", value=agree / picks.size, tolerance=1.0, unit="",
              at_least=True, why="the documented default: the state reached from the aligned "
              "configuration, snapping at folds (the same tip to 1 um; both are Newton to "
              "1e-10 rad on the same grid)"),
    )
    if ctx.robot_name == "table1" and h["snaps_deg"]:
        checks += (Check(name="first fold against the README's 192.29 deg",
                         value=abs(h["snaps_deg"][0] - FOLD_TABLE1_DEG), tolerance=0.01,
                         unit="deg", why="closed form and shooting agree to 0.01 deg (README, "
                         "tests/test_closed_form.py)"),)
    return SectionResult(
        key="hysteresis", title=title, purpose=purpose,
        figures=(Figure(file="hysteresis.png",
                        caption=f"{ctx.robot_name}: theta(L) against theta0 for the inner tube "
                        "turned 0 -> 360 -> 0 deg. Dots: every equilibrium at each theta0 "
                        "(green stable, orange unstable); black: the branch followed "
                        "quasi-statically; arrows: snaps; circles: solve() without a guess "
                        "at rotations of the increasing path."),),
        tables=(Table(header=("event", "theta0 at the fold [deg]", "theta(L) before [deg]",
                              "theta(L) after [deg]", "energy released [mJ]"), rows=rows),),
        checks=checks, text=text, numbers=numbers)


# ---------------------------------------------------------------- paper Fig. 3-5

def _note_table1(what: str) -> str:
    return (f"the paper's Table 1 wire and tube (fixed: {what} reproduces a published figure "
            "drawn for this robot)")


def fig3_4_5(ctx: ReportContext) -> SectionResult:
    """Fig. 3 (three equilibria at theta0 = 180 deg), Fig. 4 (eq. 43), Fig. 5 (eq. 44)."""
    robot = presets.get("table1").robot
    eqs = sorted(equilibria(robot, [-np.pi, 0.0]), key=theta_tip)
    closed = cf.two_tube_closed_form(robot, np.pi)
    fig = plt.figure(figsize=(14, 4.4))
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    allp = []
    for k, e in enumerate(eqs):
        p = e.positions * 1e3
        allp.append(p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], "-" if e.stable else "--", color=SERIES[k],
                label=f"theta(L) = {theta_tip(e):.2f} deg, {'stable' if e.stable else 'unstable'}")
    set_equal_3d(ax, np.concatenate(allp))
    label_3d(ax)
    ax.set_title("Fig. 3: equilibria at theta0 = 180 deg")
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.14), fontsize=7, ncol=1)
    ax = fig.add_subplot(1, 3, 2)
    th = np.linspace(0.0, 2 * np.pi, 721)
    xs, ys = _break_wraps(th / DEG, cf.lhs_eq43(robot, th, np.pi) / DEG, 180.0)
    ax.plot(xs, ys, color=COLORS["solver"])
    for r, s in zip(closed.theta_L, closed.stable, strict=True):
        ax.plot(r / DEG, 0.0, "o" if s else "x", color=STABLE if s else UNSTABLE, ms=7,
                label="stable root" if s else "unstable root")
    h, lab = ax.get_legend_handles_labels()
    keep = dict(zip(lab, h, strict=True))
    ax.legend(keep.values(), keep.keys(), loc="upper right")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 90))
    ax.set_xlabel("theta(L) [deg]")
    ax.set_ylabel("theta0 - theta(0; theta(L)), left side of eq. 43 [deg]")
    ax.set_title("Fig. 4: roots of eq. 43 at theta0 = 180 deg")
    ax = fig.add_subplot(1, 3, 3)
    thl = np.linspace(0.0, 2 * np.pi, 721)
    thl = thl[np.abs(thl - np.pi) > 1e-3]
    xs, ys = _break_wraps(thl / DEG, cf.eq44_integral(thl), 1.0)
    ax.plot(xs, ys, color=COLORS["solver"], label="K(k) = |integral of eq. 44|")
    ax.axhline(np.pi / 2, color=UNSTABLE, ls="--", label="pi / 2 (its minimum)")
    lsa = cf.bifurcation_number(robot, 0.14)
    ax.axhline(lsa, color=STABLE, ls=":", label=f"L sqrt(a) = {lsa:.3f} (eq. 45)")
    ax.set_ylim(0, 6)
    ax.set_xlim(0, 360)
    ax.set_xticks(np.arange(0, 361, 90))
    ax.set_xlabel("theta(L) [deg]")
    ax.set_ylabel("K(k), dimensionless")
    ax.set_title("Fig. 5: eq. 44 at theta0 = 180 deg")
    ax.legend(loc="upper center")
    fig.tight_layout(w_pad=2.5)
    savefig(fig, ctx.out / "paper_fig3_4_5.png")
    num = [theta_tip(e) for e in eqs]
    rows = (("theta(L) roots at theta0 = 180 deg, shooting [deg]",
             ", ".join(f"{v:.2f}" for v in num), "84.4, 180, 275.6"),
            ("theta(L) roots, closed form eq. 43 [deg]",
             ", ".join(f"{r / DEG:.2f}" for r in closed.theta_L), "84.4, 180, 275.6"),
            ("stability (shooting)", ", ".join("stable" if e.stable else "unstable"
                                               for e in eqs), "stable, unstable, stable"),
            ("a (eq. 32) [1/mm^2]", f"{cf.a_parameter(robot) * 1e-6:.4e}", "-"),
            ("L sqrt(a) (eq. 45)", f"{lsa:.4f}", "> pi / 2 = 1.5708"))
    closed_deg = [float(r / DEG) for r in closed.theta_L]
    diff = (max(abs(a - b) for a, b in zip(num, closed_deg, strict=True))
            if len(num) == len(closed_deg) else float("nan"))
    return SectionResult(
        key="paper_fig3_5", title="Paper Fig. 3-5: multiple equilibria of the Table 1 pair",
        purpose="Checks that the shooting solver finds the same three equilibria at theta0 = "
        "180 deg as the paper's closed form (eq. 43) and that the pair is past the "
        "bifurcation (eq. 45).",
        robot_note=_note_table1("Fig. 3-5"),
        figures=(Figure(file="paper_fig3_4_5.png",
                        caption="Table 1 pair, theta0 = 180 deg. Left: the three equilibrium "
                        "shapes (equal scales). Middle: left side of eq. 43, zero at the "
                        "equilibria. Right: eq. 44's integral, with L sqrt(a) above its "
                        "minimum pi / 2."),),
        tables=(Table(header=("quantity", "this run", "paper"), rows=rows),),
        checks=(Check(name="shooting vs closed-form roots", value=diff, tolerance=0.01,
                      unit="deg", why="two independent methods on the same equations; 0.01 "
                      "deg is the printed precision"),
                Check(name="L sqrt(a) beyond pi / 2 (multiple equilibria, eq. 45)",
                      value=lsa, tolerance=np.pi / 2, unit="", at_least=True,
                      why="the paper's existence condition")),
        text="The paper's 84.4 / 275.6 deg come from rounded inputs; with Table 1 exactly as "
        "printed, both our shooting solver and the independent closed form give 84.07 / 275.93.",
        numbers={"roots_deg": num, "closed_form_roots_deg": closed_deg, "L_sqrt_a": lsa})


# ---------------------------------------------------------------- paper Fig. 6

def fig6(ctx: ReportContext) -> SectionResult:
    """Fig. 6: 636.5 mm of fully overlapped curved tubes, wire rotated to 90/225/315/350 deg."""
    base = presets.get("table1").robot
    long = Robot(tuple(t.with_(curved_length=0.6365) for t in base.tubes), name="fig6")
    targets = [90.0, 225.0, 315.0, 350.0]
    ang = np.linspace(0.0, 350.0, 36 if ctx.quick else 71)
    ang = np.unique(np.concatenate([ang, targets]))
    # paper: "the inner wire is rotated in the positive direction"; theta0 = alpha2 - alpha1
    fr = follow(long, rotation_sweep(long, 0, ang * DEG), max_angle_step=0.02)
    fig = plt.figure(figsize=(14, 4.2))
    snaps = [float(s.rotations[0] / DEG) for s in fr.snaps]
    numbers: dict = {"snaps_deg": snaps, "success": fr.success}
    rows = []
    for k, t in enumerate(targets):
        ax = fig.add_subplot(1, 4, k + 1, projection="3d")
        idx = int(np.argmin(np.abs(ang - t)))
        if idx < len(fr.states):
            r = fr.states[idx]
            p = r.positions * 1e3
            ax.plot(p[:, 0], p[:, 1], p[:, 2], color=COLORS["solver"])
            ax.plot(*p[-1:].T, "o", color=UNSTABLE, ms=4)
            set_equal_3d(ax, p)
            numbers[f"tip_mm_{int(t)}"] = (r.tip_position * 1e3).tolist()
            rows.append((f"{t:.0f}", ", ".join(f"{v:.1f}" for v in r.tip_position * 1e3)))
        label_3d(ax)
        ax.set_title(f"wire rotated alpha_1 = {t:.0f} deg")
    fig.suptitle("Fig. 6: two circular tubes, 636.5 mm overlap (followed from 0 deg)")
    fig.tight_layout()
    savefig(fig, ctx.out / "paper_fig6.png")
    snap_txt = (f"It snaps at alpha_1 = {', '.join(f'{v:.2f}' for v in snaps)} deg."
                if snaps else "It does not snap on this path.")
    return SectionResult(
        key="paper_fig6", title="Paper Fig. 6: highly non-circular shapes from circular tubes",
        purpose="Shows that two circular tubes overlapped over 636.5 mm take strongly "
        "non-planar, non-circular shapes as the wire turns (the paper's Fig. 6).",
        robot_note=_note_table1("Fig. 6") + ", both curved parts lengthened to 636.5 mm as in "
        "the paper",
        figures=(Figure(file="paper_fig6.png",
                        caption="Backbone of the long pair with the wire rotated to 90, 225, 315 "
                        "and 350 deg (followed quasi-statically from 0 deg; equal scales; dot: "
                        "tip)."),),
        tables=(Table(header=("alpha_1 [deg]", "tip x, y, z [mm]"), rows=tuple(rows)),),
        checks=(Check(name="the followed path completes (1 = yes)", value=float(fr.success),
                      tolerance=1.0, unit="", at_least=True, why="continuation must not fail"),),
        text=f"Followed quasi-statically from 0 deg: {fr.message}. {snap_txt}",
        numbers=numbers)


# ---------------------------------------------------------------- paper Section 5

def table2_configs(quick: bool):
    """The Table 2 preset and the Section 5.2 input angles [deg] per overlap."""
    p = presets.get("table2")
    configs = {"full": np.arange(0.0, 281.0, 20.0), "partial": np.arange(0.0, 201.0, 20.0)}
    if quick:
        configs = {k: v[::3] for k, v in configs.items()}
    return p, configs


def table2_runs(quick: bool) -> dict:
    """{(overlap, angle, model): state} of the three models followed along the inputs
    (memoised)."""
    def run() -> dict:
        p, configs = table2_configs(quick)
        results: dict = {}
        for name, angles in configs.items():
            beta = p.beta(name)
            path = rotation_sweep(p.robot, 0, -angles * DEG, beta)
            for model in ("bending", "transmission", "torsion"):
                fr = follow(p.robot, path, model=model)
                results[(name, "success", model)] = (fr.success, fr.message)
                for a, st in zip(angles, fr.states, strict=False):
                    results[(name, float(a), model)] = st
        return results

    return memo(("table2_runs", quick), run)


#: Paper Tables 4-5, mean / max tip error against the measurements [mm], nominal parameters.
PAPER_T45 = {"bending": (24.8, 54.3), "transmission": (10.1, 22.1), "torsion": (4.7, 12.7)}


def section5(ctx: ReportContext) -> SectionResult:
    """Section 5 configurations: bending-only / transmissional / torsion model predictions,
    against the MuJoCo physics when MuJoCo runs (like Tables 4-5 against the measurements)."""
    p, configs = table2_configs(ctx.quick)
    results = table2_runs(ctx.quick)
    mujoco_tips = None
    if ctx.use_mujoco:
        from workbench.report import mujoco

        mujoco_tips = mujoco.table2_tips(ctx)
    failed = [f"{name}/{model}: {results[(name, 'success', model)][1]}"
              for name in configs for model in ("bending", "transmission", "torsion")
              if not results[(name, "success", model)][0]]
    ref_name = "MuJoCo" if mujoco_tips else "torsion model"
    rows, stats = [], {}
    for model in ("bending", "transmission", "torsion"):
        errs = []
        for name, angles in configs.items():
            for a in angles:
                st = results.get((name, float(a), model))
                ref = (mujoco_tips or {}).get((name, float(a)))
                if ref is None:
                    ref_st = results.get((name, float(a), "torsion"))
                    ref = None if ref_st is None else ref_st.tip_position
                if st is None or ref is None or not st.success:
                    continue
                errs.append(float(np.linalg.norm(st.tip_position - np.asarray(ref)) * 1e3))
        if errs:
            stats[model] = {"mean_mm": float(np.mean(errs)), "max_mm": float(np.max(errs)),
                            "n": len(errs)}
            pm, px = PAPER_T45[model]
            rows.append((model, f"{np.mean(errs):.3f}", f"{np.max(errs):.3f}", str(len(errs)),
                         f"{pm:.1f}", f"{px:.1f}"))
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.8))
    styles = (("bending", ":", SERIES[0]), ("transmission", "--", SERIES[1]),
              ("torsion", "-", COLORS["solver"]))
    for ax, (name, angles) in zip(axs, configs.items(), strict=True):
        for model, ls, c in styles:
            tips = np.array([results[(name, float(a), model)].tip_position
                             for a in angles if (name, float(a), model) in results]) * 1e3
            if tips.size:
                ax.plot(tips[:, 0], tips[:, 1], ls, marker=".", color=c, label=f"{model} model")
        if mujoco_tips:
            mt = np.array([mujoco_tips[(name, float(a))] for a in angles
                           if (name, float(a)) in mujoco_tips]) * 1e3
            if mt.size:
                b = ctx.backend or "flex"
                ax.plot(mt[:, 0], mt[:, 1], "+", color=COLORS[b], ms=9, mew=1.5,
                        label=f"MuJoCo {b}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("tip x [mm]")
        ax.set_ylabel("tip y [mm]")
        ax.set_title(f"{name} overlap, inputs {angles[0]:.0f}-{angles[-1]:.0f} deg")
        ax.legend(loc="best")
    fig.tight_layout()
    savefig(fig, ctx.out / "table2_models.png")
    text = (f"Tip difference of each model from the {ref_name}, over the Section 5.2 inputs "
            "(each path followed from 0 deg). The paper's columns are against its measurements "
            "(Tables 4-5, nominal parameters), so they include model and measurement error; "
            "ours isolate the model error against the full physics.")
    if failed:
        text += " FAILED: " + "; ".join(failed)
    checks = []
    if "torsion" in stats and mujoco_tips:
        checks.append(Check(name=f"torsion model vs MuJoCo ({ctx.segments} segments), "
                            "largest tip difference", value=stats["torsion"]["max_mm"],
                            tolerance=0.05 * (40 / ctx.segments) ** 2, unit="mm",
                            why="the same physics; tests/test_backends.py's Table 2 bound, "
                            "0.05 mm at 40 segments, scaled as (40 / N)^2"))
    if "bending" in stats and "transmission" in stats:
        checks.append(Check(name="bending-only mean error / transmissional mean error",
                            value=stats["bending"]["mean_mm"]
                            / max(stats["transmission"]["mean_mm"], 1e-12),
                            tolerance=1.0, unit="", at_least=True,
                            why="paper Tables 4-5: the bending-only model is the worst "
                            "(24.8 vs 10.1 mm)"))
    return SectionResult(
        key="paper_section5",
        title="Paper Section 5: the three models on the Table 2 experiment inputs",
        purpose="Shows how much the bending-only and transmissional models miss by neglecting "
        "torsion, on the paper's experiment inputs (Tables 4-5 layout).",
        robot_note="the paper's Table 2 wire and tube with straight transmissions (fixed: the "
        "paper's experiment)",
        figures=(Figure(file="table2_models.png",
                        caption="Tip positions of the three models along the Section 5.2 inputs "
                        f"(followed from 0 deg), full and partial overlap; crosses: {ref_name}."),),
        tables=(Table(header=("model", "mean tip diff [mm]", "max tip diff [mm]", "inputs",
                              "paper mean [mm]", "paper max [mm]"), rows=tuple(rows)),),
        checks=tuple(checks), text=text,
        numbers={"stats": stats, "failed": failed, "reference": ref_name})


# ---------------------------------------------------------------- paper Fig. 13

def fig13(ctx: ReportContext) -> SectionResult:
    """Fig. 13: angle of the plane of curvature along s (Table 2, worst inputs)."""
    p = presets.get("table2")
    fig, axs = plt.subplots(1, 2, figsize=(11, 3.9))
    numbers = {}
    rows = []
    for ax, (name, ang) in zip(axs, (("partial", 200.0), ("full", 280.0)), strict=True):
        beta = p.beta(name)
        fr = follow(p.robot, rotation_sweep(p.robot, 0, -np.linspace(0, ang, 15) * DEG, beta))
        r = fr.states[-1]
        r = solve(p.robot, r.rotations, r.translations, guess=r.distal_angles, max_step=5e-4)
        k = np.linalg.norm(r.curvature[:, :2], axis=1)
        phi = np.where(k > 1e-9, np.arctan2(r.curvature[:, 1], r.curvature[:, 0]), np.nan)
        ax.plot(r.s * 1e3, np.unwrap(np.nan_to_num(phi)) / DEG, color=COLORS["solver"])
        ax.set_xlabel("arc length s [mm]")
        ax.set_ylabel("plane-of-curvature angle phi [deg]")
        ax.set_title(f"{name} overlap, {ang:.0f} deg input")
        rng = float(np.nanmax(phi) / DEG - np.nanmin(phi) / DEG)
        numbers[name] = {"phi_range_deg": rng}
        rows.append((name, f"{ang:.0f}", f"{rng:.1f}"))
    fig.tight_layout()
    savefig(fig, ctx.out / "paper_fig13.png")
    return SectionResult(
        key="paper_fig13", title="Paper Fig. 13: plane-of-curvature angle along s",
        purpose="Shows that the plane of curvature is nearly piecewise constant along the "
        "backbone, as the paper observes (Fig. 13).",
        robot_note="the paper's Table 2 wire and tube at its worst Section 5.2 inputs (fixed: "
        "a published figure)",
        figures=(Figure(file="paper_fig13.png",
                        caption="phi = atan2(u_y, u_x) of the backbone curvature in the "
                        "parallel-transport frame along s, partial overlap at 200 deg and full "
                        "overlap at 280 deg."),),
        tables=(Table(header=("overlap", "input [deg]", "phi range along s [deg]"),
                      rows=tuple(rows)),),
        numbers=numbers)
