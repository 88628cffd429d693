"""What the renders, loads, dynamics and workspace sections share: the palette, axis helpers,
progress lines and the report robot's actuations.

The palette is the report's: the solver (the reference) near-black, the flex backend blue, the
cable backend red, in every figure of these sections; stable / unstable equilibria and the snap
region in their own colours, none of which is a backend's.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from solver.units import DEG  # noqa: E402

from .core import Figure, ReportContext  # noqa: E402

__all__ = ["COLORS", "STABLE", "UNSTABLE", "SNAP", "SERIES", "plt", "set_equal_3d", "label_3d",
           "savefig", "save", "progress", "timed", "fmt", "report_rotations", "theta0_label",
           "no_mujoco_text"]

#: The solver (reference) and the two MuJoCo backends.
COLORS = {"solver": "#222222", "flex": "#1f77b4", "cable": "#d62728"}
#: Stable and unstable equilibria; configurations with more than one stable equilibrium.
STABLE, UNSTABLE, SNAP = "#2a7ab9", "#e07b39", "#8e44ad"
#: A series of configurations (forces, angles); none is one of COLORS.
SERIES = ("#4c9a2a", "#e69f00", "#17becf", "#7f7f7f", "#bcbd22", "#8c564b")


def set_equal_3d(ax: Any, pts: Any) -> None:
    """Equal scales on the three axes of a 3D plot around the points (N, 3)."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    c = 0.5 * (pts.max(0) + pts.min(0))
    r = 0.5 * float(np.max(pts.max(0) - pts.min(0))) or 1.0
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def label_3d(ax: Any, unit: str = "mm") -> None:
    """x / y / z labels with the unit on a 3D axis, four ticks so they do not collide."""
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_tick_params(labelsize=7, pad=0)
    ax.set_xlabel(f"x [{unit}]", labelpad=2)
    ax.set_ylabel(f"y [{unit}]", labelpad=2)
    ax.set_zlabel(f"z [{unit}]", labelpad=2)


def savefig(fig: Any, path: Any) -> None:
    """Write and close a figure."""
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def save(fig: Any, ctx: ReportContext, name: str, caption: str) -> Figure:
    """Write and close a figure into the report's folder; the page's Figure for it."""
    savefig(fig, ctx.out / name)
    return Figure(file=name, caption=caption)


def progress(key: str, msg: str) -> None:
    """A progress line on stderr (the page is on stdout's side of the runner)."""
    print(f"  [{key}] {msg}", file=sys.stderr, flush=True)


@contextmanager
def timed(key: str, what: str) -> Iterator[None]:
    """Print ``what`` and, when it is done, how long it took."""
    progress(key, f"{what} ...")
    t = time.perf_counter()
    yield
    progress(key, f"{what}: {time.perf_counter() - t:.1f} s")


def fmt(x: float, nd: int = 3) -> str:
    """A rounded cell; '-' for a missing or non-finite value."""
    if x is None or not np.isfinite(x):
        return "-"
    return f"{x:.{nd}f}"


def report_rotations(ctx: ReportContext, angles_deg: Any) -> list[np.ndarray]:
    """Rotations [rad] of the report robot: the inner tube turned by -angle relative to the
    others (theta0 = angle for two tubes); with three or more tubes the middle tube also turns
    by half the angle, so every pair changes."""
    n = ctx.preset.robot.n
    out = []
    for a in angles_deg:
        rot = np.zeros(n)
        rot[0] = -a * DEG
        if n >= 3:
            rot[1] = 0.5 * a * DEG
        out.append(rot)
    return out


def theta0_label(ctx: ReportContext, rot: np.ndarray) -> str:
    """The actuation in words: theta0 for two tubes, every alpha otherwise [deg]."""
    if ctx.preset.robot.n == 2:
        return f"theta0 = {(rot[1] - rot[0]) / DEG:.0f} deg"
    return "alpha = (" + ", ".join(f"{a / DEG:.0f}" for a in rot) + ") deg"


def no_mujoco_text(what: str) -> str:
    """The page's sentence when a section's MuJoCo part is off (``--no-mujoco``)."""
    return (f"MuJoCo is off in this run (--no-mujoco), so {what} is not shown; run the report "
            "with a MuJoCo backend to get it.")
