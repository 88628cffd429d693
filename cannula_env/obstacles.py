"""Obstacles of ``CannulaReachConstrained-v0`` and the clearance of a robot's backbone from them.

Every obstacle is a capsule: the points within ``radius`` of a core segment (a sphere is a
capsule whose segment has zero length). A channel is the opposite constraint: the points within
``radius`` of a centreline polyline, which the whole backbone must stay inside.

:func:`segment_distance` is the one exact segment-to-segment distance (closest points of two
segments with clamping, Ericson, *Real-Time Collision Detection*, 2005, sec. 5.1.9), vectorised
over leading axes; a point is a zero-length segment. :func:`clearances` measures a robot's
tubes (each a backbone polyline with its outer radius) against an :class:`Obstacles` set:
surface-to-surface distance, negative when they overlap.

:func:`safe_step` keeps a step of the actions clear of them to first order: the projection of
the step onto the linearised clearance constraints (the model's clearances and their gradients
per action unit, :meth:`cannula_env.constrained.CannulaReachConstrainedEnv.model_clearance`),
the velocity-damper form of collision avoidance in resolved-rate control (Faverjon and
Tournassoud, ICRA 1987), applied to the whole body.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.jit import njit

from .config import OBSTACLE_KINDS

__all__ = ["OBSTACLE_KINDS", "Obstacles", "segment_distance", "point_segment_distance",
           "clearances", "resample_polyline", "safe_step", "SAFE_INFLUENCE", "SAFE_MARGIN",
           "SAFE_GAIN"]

#: Clearance [m] beyond which an obstacle does not constrain a step. A full action moves a
#: body point by at most a few millimetres (0.1 rad about the axis at a few centimetres, or a
#: 2 mm translation), so only obstacles nearer than this can be reached within one step.
SAFE_INFLUENCE = 5e-3
#: Clearance [m] the constrained step keeps: below the scenes' placement margin (1 mm from the
#: start and goal backbones), so the goal's own configuration satisfies it.
SAFE_MARGIN = 0.7e-3
#: Fraction of the clearance above :data:`SAFE_MARGIN` one step may close (the velocity damper):
#: the constraints are linearised, so a step that closed all of it would overshoot by the
#: curvature of the clearance along the step.
SAFE_GAIN = 0.5
#: Dykstra iterations of :func:`safe_step`. With at most a few active half-spaces and the box it
#: converges to well below the float32 resolution of an action (tests/test_env_constrained.py).
SAFE_ITERATIONS = 60



def _dot(x: NDArray, y: NDArray) -> NDArray:
    return np.sum(x * y, axis=-1)


def segment_distance(p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
                     ) -> NDArray[np.float64]:
    """Exact distance [m] between segments [p0, p1] and [q0, q1] (..., 3), broadcast.

    Minimises |P(s) - Q(t)| over s, t in [0, 1] with P(s) = p0 + s (p1 - p0) and Q(t) = q0 +
    t (q1 - q0): the unconstrained minimum of the two lines, then clamped to the segments (a
    clamped t fixes s to the projection of that end, clamped again). Degenerate segments (points)
    and parallel segments are exact too: a parallel pair's distance is attained at an end of one
    of them, which the clamping finds from s = 0.
    """
    p0, p1, q0, q1 = (np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1))
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = _dot(d1, d1), _dot(d2, d2), _dot(d2, r)
    b, c = _dot(d1, d2), _dot(d1, r)
    tiny = 1e-300
    a_ok, e_ok = a > tiny, e > tiny
    sa, se = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # lines not parallel (relative test: the sine of the angle squared above 1e-14)
    skew = a_ok & e_ok & (denom > 1e-14 * a * e)
    s = np.where(skew, np.clip((b * f - c * e) / np.where(skew, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(a_ok & ~e_ok, np.clip(-c / sa, 0.0, 1.0), s)  # q is a point
    t = np.where(e_ok, (b * s + f) / se, 0.0)
    # t outside [0, 1]: clamp it and re-project that end of q onto p
    lo, hi = t < 0.0, t > 1.0
    s = np.where(a_ok & lo, np.clip(-c / sa, 0.0, 1.0), s)
    s = np.where(a_ok & hi, np.clip((b - c) / sa, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    gap = (p0 + s[..., None] * d1) - (q0 + t[..., None] * d2)
    return np.sqrt(_dot(gap, gap))


def point_segment_distance(x: ArrayLike, q0: ArrayLike, q1: ArrayLike) -> NDArray[np.float64]:
    """Exact distance [m] from points x to segments [q0, q1] (..., 3), broadcast."""
    return segment_distance(x, x, q0, q1)


def resample_polyline(points: ArrayLike, count: int) -> NDArray[np.float64]:
    """``count`` points (count, 3) equally spaced in arc length along a polyline (m, 3), m >= 2,
    its first and last points included."""
    p = np.asarray(points, dtype=np.float64)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    q = np.linspace(0.0, s[-1], count)
    return np.stack([np.interp(q, s, p[:, j]) for j in range(3)], axis=1)


@dataclass(frozen=True, eq=False)
class Obstacles:
    """An episode's obstacles (or channel), all capsules.

    Attributes
    ----------
    kind : {"spheres", "capsules", "channel"}
    starts, ends : (k, 3) ndarray
        Ends of each capsule's core segment [m] (equal for spheres). For the channel: its
        centreline's consecutive segments.
    radii : (k,) ndarray
        Capsule radii [m] (for the channel, its radius, the same for every segment).
    """

    kind: str
    starts: NDArray[np.float64]
    ends: NDArray[np.float64]
    radii: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_KINDS:
            raise ValueError(f"obstacles kind must be one of {OBSTACLE_KINDS}, got "
                             f"{self.kind!r}")
        starts = np.array(self.starts, dtype=np.float64).reshape(-1, 3)
        ends = np.array(self.ends, dtype=np.float64).reshape(-1, 3)
        radii = np.array(self.radii, dtype=np.float64).reshape(-1)
        if not (len(starts) == len(ends) == len(radii)) or len(radii) == 0:
            raise ValueError(f"obstacles starts, ends and radii must have the same k >= 1 "
                             f"entries, got {len(starts)}, {len(ends)}, {len(radii)}")
        if not (np.all(np.isfinite(starts)) and np.all(np.isfinite(ends))):
            raise ValueError("obstacles starts and ends must be finite [m]")
        if not np.all(np.isfinite(radii) & (radii > 0)):
            raise ValueError(f"obstacles radii must be > 0 [m], got {radii.tolist()}")
        if self.kind == "spheres" and not np.array_equal(starts, ends):
            raise ValueError("spheres have equal starts and ends (their centres)")
        if self.kind == "channel" and not (np.all(radii == radii[0])
                                           and np.array_equal(starts[1:], ends[:-1])):
            raise ValueError("a channel is a connected centreline (each segment starts where "
                             "the last ends) with one radius")
        for name, v in (("starts", starts), ("ends", ends), ("radii", radii)):
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @classmethod
    def spheres(cls, centers: ArrayLike, radii: ArrayLike) -> Obstacles:
        """Spheres with centres (k, 3) [m] and radii (k,) [m]."""
        c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
        return cls("spheres", c, c, np.asarray(radii, dtype=np.float64))

    @classmethod
    def channel(cls, centerline: ArrayLike, radius: float) -> Obstacles:
        """The points within ``radius`` [m] of a centreline polyline (m, 3) [m], m >= 2."""
        p = np.asarray(centerline, dtype=np.float64).reshape(-1, 3)
        return cls("channel", p[:-1], p[1:], np.full(len(p) - 1, float(radius)))

    @classmethod
    def from_value(cls, value: Any) -> Obstacles:
        """An :class:`Obstacles`, or a mapping of its fields (``kind``, ``starts``, ``ends``,
        ``radii``: JSON-serialisable, as :meth:`as_dict` writes)."""
        if isinstance(value, cls):
            return value
        if not isinstance(value, Mapping) or set(value) != {"kind", "starts", "ends", "radii"}:
            raise ValueError("obstacles must be an Obstacles or a dict with keys kind, starts, "
                             f"ends, radii; got {value!r}")
        return cls(**value)

    def as_dict(self) -> dict[str, Any]:
        """JSON-serialisable fields (lists)."""
        return {"kind": self.kind, "starts": self.starts.tolist(), "ends": self.ends.tolist(),
                "radii": self.radii.tolist()}

    def __len__(self) -> int:
        return len(self.radii)

    def features(self, rows: int) -> NDArray[np.float64]:
        """(rows, 8) observation rows: start (3), end (3), radius, 1 per obstacle; zeros below
        (the mask column 0 marks padding)."""
        if len(self) > rows:
            raise ValueError(f"{len(self)} obstacles do not fit {rows} observation rows")
        out = np.zeros((rows, 8))
        k = len(self)
        out[:k, :3], out[:k, 3:6], out[:k, 6], out[:k, 7] = (self.starts, self.ends,
                                                             self.radii, 1.0)
        return out


def clearances(obstacles: Obstacles, polylines: Sequence[ArrayLike], tube_radii: ArrayLike
               ) -> NDArray[np.float64]:
    """Surface clearance [m] of a robot from each obstacle, (k,), or from a channel's wall, (1,).

    Parameters
    ----------
    obstacles : Obstacles
    polylines : sequence of (m_i, 3) arrays
        Each tube's backbone points beyond the exit [m] (``Dynamics.tube_polylines``; the
        tubes overlap, so an outer tube's points repeat part of an inner one's).
    tube_radii : (n,) array_like
        Outer radius of each tube [m].

    Returns
    -------
    For capsules: min over tubes and backbone segments of (segment-to-core distance - capsule
    radius - tube radius), exact for the polyline (each tube a chain of capsules). For the
    channel: min over tubes and backbone points of (channel radius - distance from the point to
    the centreline - tube radius), which is >= 0 when every backbone point's tube cross-section
    lies inside the channel. Negative: overlap (a collision) by that depth.
    """
    radii = np.asarray(tube_radii, dtype=np.float64)
    if len(polylines) != len(radii):
        raise ValueError(f"{len(polylines)} polylines but {len(radii)} tube radii")
    best = np.full(1 if obstacles.kind == "channel" else len(obstacles), np.inf)
    q0, q1 = obstacles.starts, obstacles.ends
    for pts, r in zip(polylines, radii, strict=True):
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        if obstacles.kind == "channel":
            d = point_segment_distance(p[:, None, :], q0[None], q1[None]).min(axis=1)
            best[0] = min(best[0], float(np.min(obstacles.radii[0] - d - r)))
        else:
            a, b = (p[:-1], p[1:]) if len(p) > 1 else (p, p)
            d = segment_distance(a[:, None, :], b[:, None, :], q0[None], q1[None]).min(axis=0)
            best = np.minimum(best, d - obstacles.radii - r)
    return best


@njit
def _dykstra(x, G, lo, active, iters):
    """Dykstra's alternating projection (Boyle and Dykstra, 1986) of each row of x (B, m) onto
    {y : G_j y >= lo_j for the active j} with the box [-1, 1]^m, in place; G (B, k, m)."""
    B, k, m = G.shape
    p = np.zeros((k + 1, m))
    y = np.zeros(m)
    for b in range(B):
        anyk = False
        for j in range(k):
            if active[b, j]:
                anyk = True
        if not anyk:
            for i in range(m):
                x[b, i] = min(1.0, max(-1.0, x[b, i]))
            continue
        p[:, :] = 0.0
        for _ in range(iters):
            for j in range(k + 1):
                for i in range(m):
                    y[i] = x[b, i] + p[j, i]
                if j < k:
                    gg = 0.0
                    v = -lo[b, j]
                    for i in range(m):
                        gg += G[b, j, i] * G[b, j, i]
                        v += G[b, j, i] * y[i]
                    f = v / gg if (active[b, j] and gg > 0.0 and v < 0.0) else 0.0
                    for i in range(m):
                        z = y[i] - f * G[b, j, i]
                        p[j, i] = y[i] - z
                        x[b, i] = z
                else:
                    for i in range(m):
                        z = min(1.0, max(-1.0, y[i]))
                        p[j, i] = y[i] - z
                        x[b, i] = z


def safe_step(step: ArrayLike, clearance: ArrayLike) -> NDArray[np.float32]:
    """A step of the actions kept clear of the obstacles to first order.

    The Euclidean projection of ``step`` onto ``{x in [-1, 1]^m : g_j . x >= -SAFE_GAIN (c_j -
    SAFE_MARGIN) for every j with c_j < SAFE_INFLUENCE}``: each near obstacle's linearised
    clearance after the step, ``c_j + g_j . x``, may close at most :data:`SAFE_GAIN` of what is
    left above :data:`SAFE_MARGIN` (and must open when below it). Where the constraints and the
    box have no common point the result is a point of the box between them (Dykstra's iteration
    ends on the box).

    Parameters
    ----------
    step : (..., m) array_like
        Actions (``Box(-1, 1)`` units), e.g. the resolved-rate step toward a goal.
    clearance : (..., k * (1 + m)) or (..., k, 1 + m) array_like
        Per obstacle: its clearance c_j [m] and the gradient g_j of it per action unit [m]
        (the ``model_clearance`` observation; padding rows have c_j >= SAFE_INFLUENCE).

    Returns
    -------
    (..., m) float32 ndarray
    """
    x = np.asarray(step, dtype=np.float64)
    m = x.shape[-1]
    rows = np.asarray(clearance, dtype=np.float64)
    rows = rows.reshape(x.shape[:-1] + (-1, 1 + m))
    c, g = rows[..., 0], rows[..., 1:]
    flat = np.ascontiguousarray(x.reshape(-1, m))
    k = c.shape[-1]
    _dykstra(flat, np.ascontiguousarray(g.reshape(-1, k, m)),
             np.ascontiguousarray((-SAFE_GAIN * (c - SAFE_MARGIN)).reshape(-1, k)),
             np.ascontiguousarray((c < SAFE_INFLUENCE).reshape(-1, k)), SAFE_ITERATIONS)
    return flat.reshape(x.shape).astype(np.float32)
