"""Report section "workspace": the report robot's tip point cloud over random actuations.

Random rotations of every tube and random translations (between the preset's named
translation sets, or, with a single set, each tube retracted by up to a quarter of its curved
length), solved with :func:`solver.solve_batch` (its default strategy: a stable equilibrium,
tested for stability), in chunks until the sample or the time budget is used up. On a
subsample :func:`solver.equilibria` finds every equilibrium: where more than one is stable the
robot can snap between them (the snap region). The folds that :func:`solver.follow` meets
turning the inner tube once round and back at the default translations are marked too.
"""

from __future__ import annotations

import time

import numpy as np

from solver import equilibria, follow, solve, solve_batch
from solver.units import DEG

from . import _figs
from .core import Check, Figure, ReportContext, SectionResult, Table

KEY = "workspace"
TITLE = "Workspace"
PURPOSE = ("Shows where the report robot's tip can go (random actuations, stable and unstable "
           "equilibria) and where it can snap (more than one stable equilibrium, folds), and "
           "checks the batch solver against single solves and the full equilibrium search.")
SEED = 18
#: the batch solver's coarser step keeps the tip within a few 1e-8 m of solve's (both Newton to
#: 1e-10 rad; benchmarks/solver.md): 1 um is a generous bound for "the same equilibrium"
SAME_TIP_M = 1e-6


def sample_actuations(ctx: ReportContext, count: int, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """``count`` valid random actuations (rotations [rad], translations [m]) of the robot."""
    p = ctx.preset
    robot = p.robot
    sets = np.array([p.beta(k) for k in p.translations])
    lo, hi = sets.min(axis=0), sets.max(axis=0)
    single = np.allclose(lo, hi)
    if single:
        lo = hi - 0.25 * np.array([t.curved_length for t in robot.tubes])
    L = robot.lengths
    rot, tr = [], []
    while sum(len(r) for r in rot) < count:
        a = rng.uniform(-np.pi, np.pi, (4 * count, robot.n))
        b = lo + rng.random((4 * count, robot.n)) * (hi - lo)
        b = np.minimum(b, 0.0)
        ok = np.all(b + L > 1e-6, axis=1)
        if robot.n > 1:
            ok &= np.all(b[:, :-1] <= b[:, 1:] + 1e-12, axis=1)
            ok &= np.all((b + L)[:, :-1] >= (b + L)[:, 1:] - 1e-12, axis=1)
        rot.append(a[ok])
        tr.append(b[ok])
    return np.concatenate(rot)[:count], np.concatenate(tr)[:count]


def section(ctx: ReportContext) -> SectionResult:
    """The tip point cloud, stability and the snap region of ``ctx.preset``."""
    robot = ctx.preset.robot
    rng = np.random.default_rng(SEED)
    count = 300 if ctx.quick else 6000
    budget = 6.0 if ctx.quick else 40.0  # s of batch solving
    rot, tr = sample_actuations(ctx, count, rng)
    tips, stable, success, done = [], [], [], 0
    t0 = time.perf_counter()
    chunk = 150
    with _figs.timed(KEY, f"solve_batch over up to {count} random actuations"):
        while done < count and time.perf_counter() - t0 < budget:
            sl = slice(done, min(count, done + chunk))
            r = solve_batch(robot, rot[sl], tr[sl])
            tips.append(r.tip_positions)
            stable.append(r.stable)
            success.append(r.success)
            done = sl.stop
    wall = time.perf_counter() - t0
    tips_a, stable_a, ok = np.concatenate(tips), np.concatenate(stable), np.concatenate(success)
    rot, tr = rot[:done], tr[:done]

    # single solves (the same default strategy): the same equilibrium
    idx = np.nonzero(ok)[0][:8 if ctx.quick else 20]
    diff = 0.0
    for i in idx:
        r1 = solve(robot, rot[i], tr[i])
        diff = max(diff, float(np.linalg.norm(r1.tip_position - tips_a[i])))

    # the snap region on a subsample: every equilibrium, stable ones counted
    m = 6 if ctx.quick else 60
    sub = np.nonzero(ok)[0][:m]
    n_stable, worst, unstable_tips = [], 0.0, []
    with _figs.timed(KEY, f"equilibria on {len(sub)} of them"):
        for i in sub:
            eqs = equilibria(robot, rot[i], tr[i])
            st = [e.tip_position for e in eqs if e.stable]
            unstable_tips += [e.tip_position for e in eqs if not e.stable]
            n_stable.append(len(st))
            if stable_a[i]:
                worst = max(worst, min((float(np.linalg.norm(p - tips_a[i])) for p in st),
                                       default=np.inf))
    n_stable = np.array(n_stable)
    multi = sub[n_stable > 1]

    # folds met turning the inner tube once round and back at the default translations
    with _figs.timed(KEY, "follow: inner tube round and back"):
        beta = ctx.preset.beta()
        step = 30.0 if ctx.quick else 15.0
        ang = np.r_[np.arange(0.0, 360.0, step), np.arange(360.0, -1e-9, -step)]
        path = np.array(_figs.report_rotations(ctx, ang))
        fr = follow(robot, (path, np.tile(beta, (len(ang), 1))))
        folds = np.array([s.before.tip_position for s in fr.snaps]).reshape(-1, 3)
        fold_at = [float(-s.rotations[0] / DEG) % 360.0 for s in fr.snaps]

    fig = _figure(ctx, tips_a[ok], stable_a[ok], np.array(unstable_tips).reshape(-1, 3),
                  tips_a[multi], folds)
    n_ok = int(ok.sum())
    frac_unstable = float(np.mean(~stable_a[ok])) if n_ok else float("nan")
    frac_multi = float(np.mean(n_stable > 1)) if len(n_stable) else float("nan")
    span = np.ptp(tips_a[ok], axis=0) * 1e3 if n_ok else np.full(3, np.nan)
    table = Table(header=("quantity", "value"), rows=(
        ("random actuations solved (in the budget)", f"{n_ok} of {done} ({wall:.1f} s)"),
        ("unstable among them (the batch picks a stable one where it can) [%]",
         _figs.fmt(100 * frac_unstable, 1)),
        ("with more than one stable equilibrium (equilibria on a subsample)",
         f"{int(np.sum(n_stable > 1))} of {len(sub)} ({_figs.fmt(100 * frac_multi, 1)} %)"),
        ("unstable equilibria found on the subsample", str(len(unstable_tips))),
        ("tip cloud extent x, y, z [mm]", ", ".join(_figs.fmt(x, 1) for x in span)),
        ("folds of the inner-tube sweep at theta0 [deg]",
         ", ".join(f"{a:.1f}" for a in fold_at) or "none"),
    ), caption="Random actuations: rotations uniform in [-180, 180) deg per tube; "
       "translations as in the text.")
    checks = (
        Check(name="solve_batch vs solve, same actuation (largest tip difference)",
              value=diff * 1e6, tolerance=SAME_TIP_M * 1e6, unit="um",
              why="both pick the stable equilibrium by the same default strategy and converge "
                  "to 1e-10 rad; the batch's coarser step (10 mm cap against 4 mm) moves the "
                  "tip by a few 1e-8 m"),
        Check(name="each stable batch tip is a stable equilibrium found by equilibria "
                   "(largest distance)", value=worst * 1e6, tolerance=SAME_TIP_M * 1e6,
              unit="um", why="two independent searches (default strategy, full scan of the "
                             "relative angles) must agree on the equilibrium"),
    )
    sets = list(ctx.preset.translations)
    text = (f"Translations: between the preset's sets ({', '.join(sets)}) per tube"
            + (", and since there is only one, each tube retracted by up to a quarter of its "
               "curved length (valid actuations kept)" if len(sets) == 1 else "")
            + f". The sample is solved in chunks of {chunk} until {count} actuations or "
            f"{budget:.0f} s; seed {SEED}.")
    return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE, figures=(fig,), tables=(table,),
                         checks=checks, text=text, numbers={
                             "solved": n_ok, "sampled": done, "batch_wall_s": wall,
                             "unstable_fraction": frac_unstable,
                             "multistable_fraction": frac_multi, "subsample": len(sub),
                             "fold_theta0_deg": fold_at, "extent_mm": span.tolist(),
                             "batch_vs_solve_m": diff, "batch_vs_equilibria_m": worst})


def _figure(ctx, tips, stable, unstable_eq, multi, folds) -> Figure:
    plt = _figs.plt
    P = tips * 1e3
    fig = plt.figure(figsize=(14, 4.4))
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    axes = (fig.add_subplot(1, 3, 2), fig.add_subplot(1, 3, 3))
    groups = ((P[stable], _figs.STABLE, "stable (solve_batch)", 2.0),
              (np.vstack([P[~stable], unstable_eq * 1e3]), _figs.UNSTABLE,
               "unstable (equilibria subsample)", 6.0),
              (multi * 1e3, _figs.SNAP, "more than one stable equilibrium", 18.0),
              (folds * 1e3, _figs.COLORS["solver"], "fold (follow)", 30.0))
    for pts, col, lab, size in groups:
        if len(pts) == 0:
            continue
        mk = "x" if lab.startswith("fold") else "o"
        ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=size, c=col, marker=mk, alpha=0.6,
                    label=lab, depthshade=False, linewidths=1.0 if mk == "x" else 0.0)
        for ax, (i, j) in zip(axes, ((0, 1), (0, 2)), strict=True):
            ax.scatter(pts[:, i], pts[:, j], s=size, c=col, marker=mk, alpha=0.6, label=lab,
                       linewidths=1.0 if mk == "x" else 0.0)
    allp = np.vstack([P, [[0.0, 0.0, 0.0]]])
    _figs.set_equal_3d(ax3, allp)
    _figs.label_3d(ax3)
    ax3.set_title("tip cloud (3D)")
    for ax, (xl, yl), title in zip(axes, (("x", "y"), ("x", "z")),
                                   ("top view (x-y)", "side view (x-z)"), strict=True):
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{xl} [mm]")
        ax.set_ylabel(f"{yl} [mm]")
        ax.set_title(title)
    axes[1].legend(loc="lower left", fontsize=7, markerscale=1.5)
    fig.subplots_adjust(wspace=0.45)
    return _figs.save(fig, ctx, "workspace.png", (
        f"{ctx.robot_name}: tip positions at random actuations (solver.solve_batch, its "
        "default strategy: a stable equilibrium) in blue; orange: unstable equilibria (those "
        "the batch returned and every unstable one solver.equilibria finds on a subsample); "
        "purple: actuations of the "
        "equilibria subsample with more than one stable equilibrium (the robot can snap "
        "between them); black crosses: the tip just before each fold that solver.follow meets "
        "turning the inner tube once round and back. Equal axis scales [mm]."))
