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

import numpy as np  # noqa: E402

from solver.units import DEG  # noqa: E402

from .core import Figure, ReportContext  # noqa: E402
from .style import (  # noqa: E402,F401
    COLORS,
    SERIES,
    STABLE,
    UNSTABLE,
    label_3d,
    plt,  # noqa: E402 - the report's matplotlib (Agg backend, rcParams)
    savefig,
    set_equal_3d,
)

__all__ = ["COLORS", "STABLE", "UNSTABLE", "SNAP", "SERIES", "plt", "set_equal_3d", "label_3d",
           "savefig", "save", "progress", "timed", "fmt", "report_rotations", "theta0_label",
           "no_mujoco_text"]

#: The configurations with more than one stable equilibrium (the snap region).
SNAP = "#8e44ad"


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
