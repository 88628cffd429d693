"""Report section "renders": MuJoCo renders of the report robot at a few actuations.

The MuJoCo rod model of ``ctx.preset`` is driven continuously from theta0 = 0 through the
shown actuations in one simulation (so it stays on the branch a real robot would follow) and
settled at each; its backbone is drawn by the environments' renderer
(:class:`cannula_env.rendering.CannulaRenderer`) with the camera fitted to the backbone's
bounding box and a 10 mm bar on the floor. Two checks: every backbone point is inside the image,
and an empty-floor frame has no shadow-acne speckles (the black patch under the base that
earlier frames had, fixed in the renderer).
"""

from __future__ import annotations

import numpy as np

import models
from cannula_env.rendering import CannulaRenderer

from . import _figs
from .core import Check, Figure, ReportContext, SectionResult, Table

KEY = "renders"
TITLE = "MuJoCo renders"
PURPOSE = ("Shows the report robot as the MuJoCo model holds it at a few actuations, framed "
           "whole, with a 10 mm scale bar, and checks the frames are free of rendering "
           "artefacts.")
WIDTH, HEIGHT = 800, 600
#: an isolated dark pixel is this much darker [grey levels] than the median of its 3 x 3
#: neighbourhood; an anti-aliased edge never is (its neighbours are half dark themselves)
SPECKLE_STEP = 40.0
#: isolated dark pixels allowed on the empty floor: the acne patch had hundreds to thousands
SPECKLE_TOL = 10


def speckle_count(img: np.ndarray) -> int:
    """Isolated dark pixels in an RGB frame: darker than their 3 x 3 median by
    :data:`SPECKLE_STEP` grey levels (shadow acne on a smooth floor)."""
    lum = np.asarray(img, dtype=float)[..., :3].mean(axis=2)
    pad = np.pad(lum, 1, mode="edge")
    h, w = lum.shape
    stack = np.stack([pad[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    med = np.median(stack, axis=0)
    return int(np.count_nonzero(med - lum > SPECKLE_STEP))


def _floor_only(r: CannulaRenderer, reach: float) -> np.ndarray:
    """The renderer's current view with nothing but the lit floor (robot, goal, tip, guide
    and scale bar hidden; they still cast their shadows, which are solid, not speckled)."""
    import mujoco

    far = np.array([0.0, 0.0, -10.0 * reach])
    r.update([], goal=far, tolerance=1e-6, tip=far)
    for name in ("guide", "scale_bar"):
        r.model.geom_rgba[mujoco.mj_name2id(r.model, mujoco.mjtObj.mjOBJ_GEOM, name), 3] = 0.0
    return np.array(r.render("rgb_array"))


def _drive(m, a0, a1, beta, max_angle: float = 1.0 * np.pi / 180, steps: int = 20) -> None:
    """Turn the model's bases from ``a0`` to ``a1`` [rad] in small increments."""
    a0, a1 = np.asarray(a0, float), np.asarray(a1, float)
    k = int(max(1, np.ceil(np.max(np.abs(a1 - a0)) / max_angle)))
    for j in range(1, k + 1):
        m.set_actuation(a0 + j / k * (a1 - a0), beta)
        m.step(steps)


def _compose(img: np.ndarray, bar_px: np.ndarray, title: str, path) -> None:
    """The frame with a title line and the scale bar's "10 mm" label."""
    plt = _figs.plt
    fig = plt.figure(figsize=(WIDTH / 100, HEIGHT / 100 + 0.35), dpi=100)
    ax = fig.add_axes((0.0, 0.0, 1.0, HEIGHT / (HEIGHT + 35)))
    ax.imshow(img)
    ax.set_axis_off()
    mid = bar_px.mean(axis=0)
    ax.annotate("10 mm", xy=(mid[0], mid[1] + 4), xytext=(mid[0], mid[1] + 26), ha="center",
                va="top", fontsize=11, fontweight="bold",
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "0.3", "alpha": 0.9})
    fig.text(0.01, 1.0 - 0.3 / (HEIGHT / 100 + 0.35), title, fontsize=10, va="center")
    fig.savefig(path, dpi=100)
    plt.close(fig)


def section(ctx: ReportContext) -> SectionResult:
    """Renders of ``ctx.preset`` at a few actuations (MuJoCo model, ``ctx.segments``)."""
    robot = ctx.preset.robot
    beta = ctx.preset.beta()
    if not ctx.use_mujoco:
        return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE,
                             text=_figs.no_mujoco_text("the renders of the MuJoCo model"))
    angles = (0.0, 90.0, 170.0) if robot.n == 2 else (0.0, 120.0, 240.0)
    if ctx.quick:
        angles = angles[::2]
    rots = _figs.report_rotations(ctx, angles)
    radii = [t.outer_diameter / 2 for t in robot.tubes]
    m = models.build(robot, segments_per_tube=ctx.segments, backend=ctx.backend,
                     rotations=rots[0], translations=beta)
    settle = models.SettleOptions(max_steps=1500 if ctx.quick else 4000)
    figures, rows, margins, speckles = [], [], [], []
    prev = rots[0]
    step_deg, steps = (3.0, 15) if ctx.quick else (1.0, 20)
    for k, rot in enumerate(rots):
        _figs.progress(KEY, f"driving to {_figs.theta0_label(ctx, rot)}")
        _drive(m, prev, rot, beta, max_angle=step_deg * np.pi / 180, steps=steps)
        prev = rot
        sr = m.settle(settle)
        bb = m.backbone()
        pts = bb.positions
        reach = float(np.max(np.linalg.norm(pts, axis=1)))
        r = CannulaRenderer(radii, reach, width=WIDTH, height=HEIGHT)
        try:
            lines = [pts[bb.s <= bb.tip_s[i] + 1e-12] for i in range(robot.n)]
            r.update(lines, goal=bb.tip_position, tolerance=1e-4, tip=bb.tip_position)
            # the bar lies across the image in front of the base, 15 % of the reach away
            right = r.camera_right[:2]
            view = r.view_direction[:2]
            toward = view / np.linalg.norm(view)
            start = 0.15 * reach * toward - 0.005 * right / np.linalg.norm(right)
            ends = r.show_scale_bar(start, right, 0.01)
            r.frame(np.vstack([pts, ends, [[0.0, 0.0, r.floor_z]]]))
            img = np.array(r.render("rgb_array"))
            px = r.project(pts)
            bar_px = r.project(ends)
            speckles.append(speckle_count(_floor_only(r, reach)))
        finally:
            r.close()
        margin = float(min(px[:, 0].min(), px[:, 1].min(), WIDTH - px[:, 0].max(),
                           HEIGHT - px[:, 1].max()))
        margins.append(margin)
        label = _figs.theta0_label(ctx, rot)
        name = f"render_{k}.png"
        _compose(img, bar_px, f"{ctx.robot_name}, {label} (MuJoCo {m.backend}, "
                 f"{ctx.segments} segments)", ctx.out / name)
        figures.append(Figure(file=name, caption=(
            f"{ctx.robot_name} at {label}, translations "
            + ", ".join(f"{b * 1e3:.1f}" for b in beta) + " mm: the settled MuJoCo "
            f"{m.backend} model ({ctx.segments} segments per tube), driven there from "
            f"{_figs.theta0_label(ctx, rots[0])}. Tubes in their own colours (radii scaled up "
            "together for visibility), red sphere: tip; the black bar on the floor is 10 mm.")))
        rows.append((label, f"{bb.tip_position[0] * 1e3:.1f}, {bb.tip_position[1] * 1e3:.1f}, "
                     f"{bb.tip_position[2] * 1e3:.1f}", "yes" if sr.converged else "no",
                     f"{margin:.0f}"))
    checks = (
        Check(name="whole backbone inside the image (smallest margin)", value=min(margins),
              tolerance=5.0, unit="px", at_least=True,
              why="the camera is fitted to the backbone's bounding sphere; 5 px keeps the tip "
                  "marker inside"),
        Check(name="isolated dark pixels on the empty floor (shadow acne), worst view",
              value=float(max(speckles)),
              tolerance=SPECKLE_TOL, unit="px",
              why="a smooth lit floor has none; the acne patch under the base had hundreds"),
    )
    table = Table(header=("actuation", "tip x, y, z [mm]", "settled", "frame margin [px]"),
                  rows=tuple(rows), caption=f"The rendered states ({WIDTH} x {HEIGHT} px).")
    text = ("The camera keeps one viewing direction and is moved to the centre of the "
            "backbone's bounding box, backed off until the box's bounding sphere (x 1.12) fits "
            "the image. The black speckled patch under the base in earlier frames (report and "
            "environments) was shadow acne: the floor was drawn into the slanted key light's "
            "shadow map and shadowed itself where MuJoCo's depth offset falls short, inside a "
            "shadow box only 10 cm wide because MuJoCo sizes it from the model's compile-time "
            "extent (all capsules at the origin). The renderer now keeps the floor out of the "
            "shadow map (it only receives shadows) and sets the extent to the scene's size, "
            "so every shadow is drawn (cannula_env/rendering.py). The acne check renders each "
            "view again without the robot and counts isolated dark pixels.")
    return SectionResult(key=KEY, title=TITLE, purpose=PURPOSE, figures=tuple(figures),
                         tables=(table,), checks=checks, text=text,
                         numbers={"frame_margin_px": margins, "floor_speckles_px": speckles,
                                  "angles_deg": list(angles), "segments": ctx.segments})
