"""Obstacles of ``CannulaReachConstrained-v0`` and the clearance of a robot's backbone from them.

Every obstacle is a capsule: the points within ``radius`` of a core segment (a sphere is a
capsule whose segment has zero length). A channel is the opposite constraint: the points within
``radius`` of a centreline polyline, which the whole backbone must stay inside.

:func:`segment_distance` is the one exact segment-to-segment distance (closest points of two
segments with clamping, Ericson, *Real-Time Collision Detection*, 2005, sec. 5.1.9), vectorised
over leading axes; a point is a zero-length segment. :func:`clearances` measures a robot's
tubes (each a backbone polyline with its outer radius) against an :class:`Obstacles` set:
surface-to-surface distance, negative when they overlap. A step that keeps clear of the
obstacles to first order is :func:`cannula_env.safety.safe_step` on the model's clearances
(``CannulaReachConstrainedEnv.model_clearance``).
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
           "clearances", "resample_polyline"]



@njit
def _pair_distance(p0, p1, q0, q1):
    """:func:`segment_distance` of one pair of segments, ends (3,) each."""
    tiny = 1e-300
    a = e = f = b = c = 0.0
    for j in range(3):
        d1 = p1[j] - p0[j]
        d2 = q1[j] - q0[j]
        r = p0[j] - q0[j]
        a += d1 * d1
        e += d2 * d2
        f += d2 * r
        b += d1 * d2
        c += d1 * r
    a_ok, e_ok = a > tiny, e > tiny
    denom = a * e - b * b
    s = 0.0
    if a_ok and e_ok and denom > 1e-14 * a * e:  # lines not parallel (sine squared)
        s = min(1.0, max(0.0, (b * f - c * e) / denom))
    elif a_ok and not e_ok:  # q is a point
        s = min(1.0, max(0.0, -c / a))
    t = (b * s + f) / e if e_ok else 0.0
    # t outside [0, 1]: clamp it and re-project that end of q onto p
    if t < 0.0:
        t = 0.0
        if a_ok:
            s = min(1.0, max(0.0, -c / a))
    elif t > 1.0:
        t = 1.0
        if a_ok:
            s = min(1.0, max(0.0, (b - c) / a))
    g2 = 0.0
    for j in range(3):
        gap = (p0[j] + s * (p1[j] - p0[j])) - (q0[j] + t * (q1[j] - q0[j]))
        g2 += gap * gap
    return np.sqrt(g2)


@njit
def _segment_distances(p0, p1, q0, q1, out):
    """:func:`segment_distance` of rows (N, 3) into out (N,)."""
    for k in range(out.size):
        out[k] = _pair_distance(p0[k], p1[k], q0[k], q1[k])


@njit
def _polyline_capsule_gaps(points, q0, q1, radii, out):
    """min over the polyline's segments (points (m, 3); a single point is one) of the distance
    to each capsule core (k, 3) minus its radius, into out (k,) (minimum with what it holds)."""
    m = points.shape[0]
    for o in range(q0.shape[0]):
        for i in range(max(m - 1, 1)):
            d = _pair_distance(points[i], points[min(i + 1, m - 1)], q0[o], q1[o]) - radii[o]
            if d < out[o]:
                out[o] = d


def segment_distance(p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike
                     ) -> NDArray[np.float64]:
    """Exact distance [m] between segments [p0, p1] and [q0, q1] (..., 3), broadcast.

    Minimises |P(s) - Q(t)| over s, t in [0, 1] with P(s) = p0 + s (p1 - p0) and Q(t) = q0 +
    t (q1 - q0): the unconstrained minimum of the two lines, then clamped to the segments (a
    clamped t fixes s to the projection of that end, clamped again). Degenerate segments (points)
    and parallel segments are exact too: a parallel pair's distance is attained at an end of one
    of them, which the clamping finds from s = 0. One compiled loop over the broadcast pairs (the
    collision check of every constrained env step and the model's clearance differences call it
    with a few hundred pairs, where numpy's per-call overhead dominated).
    """
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (p0, p1, q0, q1)))
    shape = arrays[0].shape
    if shape[-1:] != (3,):
        raise ValueError(f"segment ends must have 3 coordinates in the last axis, got {shape}")
    rows = [np.ascontiguousarray(x.reshape(-1, 3)) for x in arrays]
    out = np.empty(rows[0].shape[0])
    _segment_distances(*rows, out)
    return out.reshape(shape[:-1])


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
        p = np.ascontiguousarray(np.asarray(pts, dtype=np.float64).reshape(-1, 3))
        if obstacles.kind == "channel":
            d = point_segment_distance(p[:, None, :], q0[None], q1[None]).min(axis=1)
            best[0] = min(best[0], float(np.min(obstacles.radii[0] - d - r)))
        else:
            gaps = np.full(len(obstacles), np.inf)
            _polyline_capsule_gaps(p, np.ascontiguousarray(q0), np.ascontiguousarray(q1),
                                   np.ascontiguousarray(obstacles.radii, dtype=np.float64), gaps)
            best = np.minimum(best, gaps - r)
    return best
