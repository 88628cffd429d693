"""One look for every figure of the report: the colours of the solver and the two MuJoCo
backends, and the axis helpers (labels with units, equal aspect in 3D).

Every section draws the solver, the flex and the cable backend in :data:`COLORS`, so a reader
who learned them in one figure reads them in every other.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import LogLocator, NullFormatter  # noqa: E402

__all__ = ["COLORS", "SERIES", "STABLE", "UNSTABLE", "label_3d", "log_ticks", "plt",
           "set_equal_3d", "savefig"]

#: The solver (reference) and the two MuJoCo backends, in every figure.
COLORS = {"solver": "#222222", "flex": "#1f77b4", "cable": "#d62728"}
#: Stable / unstable equilibrium branches.
STABLE, UNSTABLE = "#2ca02c", "#e07b39"
#: Colours of a series of configurations (waypoints, input angles); none of them is one of
#: :data:`COLORS`, so a configuration colour never reads as a backend.
SERIES = ("#4c9a2a", "#8e44ad", "#e69f00", "#17becf", "#7f7f7f", "#bcbd22")

plt.rcParams.update({"font.size": 9, "axes.titlesize": 10, "legend.fontsize": 8,
                     "legend.framealpha": 0.85, "figure.dpi": 110})


def set_equal_3d(ax, pts) -> None:
    """Equal scales on the three axes of a 3D plot around the points (N, 3): a circle stays a
    circle, so a shape is read correctly."""
    pts = np.asarray(pts, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    c = 0.5 * (pts.max(0) + pts.min(0))
    r = 0.5 * float(np.max(pts.max(0) - pts.min(0))) or 1.0
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1.0, 1.0, 1.0))


def label_3d(ax, unit: str = "mm") -> None:
    """x / y / z labels with the unit on a 3D axis, few ticks so they do not collide."""
    from matplotlib.ticker import MaxNLocator

    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))
        axis.set_tick_params(labelsize=7, pad=0)
    ax.set_xlabel(f"x [{unit}]", labelpad=2)
    ax.set_ylabel(f"y [{unit}]", labelpad=2)
    ax.set_zlabel(f"z [{unit}]", labelpad=2)


def log_ticks(ax, axis: str = "both") -> None:
    """Readable ticks on a log axis: 1-2-5 steps labelled with plain numbers when the range
    spans few decades, decades only otherwise, minor ticks unlabelled (no overlapping labels).
    Call after plotting (uses the current limits)."""
    import math

    for name in ("x", "y") if axis == "both" else (axis,):
        a = ax.xaxis if name == "x" else ax.yaxis
        lo, hi = ax.get_xlim() if name == "x" else ax.get_ylim()
        if lo <= 0 or hi <= lo:
            continue
        k0, k1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
        ticks = [m * 10.0 ** k for k in range(k0, k1 + 1) for m in (1, 2, 5)]
        ticks = [t for t in ticks if lo <= t <= hi]
        if len(ticks) > 7 or len(ticks) < 2:
            ticks = [10.0 ** k for k in range(k0, k1 + 1) if lo <= 10.0 ** k <= hi]
        if len(ticks) < 2:
            a.set_major_locator(LogLocator(base=10.0, numticks=6))
            a.set_minor_formatter(NullFormatter())
            continue
        a.set_ticks(ticks, [f"{t:g}" for t in ticks])
        a.set_minor_formatter(NullFormatter())
        (ax.set_xlim if name == "x" else ax.set_ylim)(lo, hi)


def savefig(fig, path) -> None:
    """Write and close a figure (tight layout first)."""
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
