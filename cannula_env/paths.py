"""Reference paths of ``CannulaPathFollow-v0``, parametrised by arc length.

Every path has a ``length`` [m] and ``position(s)`` for arc lengths s (any shape, clipped to
[0, length]) returning (..., 3) points [m]; a reference point moving at speed v is at
``position(v t)``. Lines, circles and helices are closed forms; the spline is a cubic through
control points (chord-length parameter), re-parametrised by arc length from a dense table.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.interpolate import CubicSpline

__all__ = ["Path", "Line", "Helix", "Spline", "perpendicular"]


def perpendicular(axis: ArrayLike) -> NDArray[np.float64]:
    """A unit vector perpendicular to unit ``axis`` (x projected off it, or y if x is too close)."""
    n = np.asarray(axis, dtype=np.float64)
    ref = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e = ref - (ref @ n) * n
    return e / np.linalg.norm(e)


class Path:
    """An arc-length parametrised curve (subclasses set ``length`` and ``_at``)."""

    length: float

    def position(self, s: ArrayLike) -> NDArray[np.float64]:
        """Points [m] at arc lengths s [m] (any shape; clipped to [0, length]): (..., 3)."""
        s = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        return self._at(s)

    def _at(self, s: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover
        raise NotImplementedError


class Line(Path):
    """Segment from ``start`` along unit ``direction``, ``length`` [m] long."""

    def __init__(self, start: ArrayLike, direction: ArrayLike, length: float):
        self.start = np.asarray(start, dtype=np.float64)
        self.direction = np.asarray(direction, dtype=np.float64)
        self.length = float(length)

    def _at(self, s):
        return self.start + s[..., None] * self.direction


class Helix(Path):
    """Helix (a circle for ``pitch`` 0) about unit ``axis`` through ``center``.

    Starts at ``center + radius * e1`` (``e1`` a unit vector perpendicular to the axis) and turns
    positively about the axis, rising ``pitch`` [m] per turn: with phi = 2 pi s / l_turn,
    l_turn = sqrt((2 pi r)^2 + pitch^2) (the arc length of one turn),
    ``p(s) = c + r (cos phi e1 + sin phi e2) + pitch phi / (2 pi) axis``, e2 = axis x e1.
    """

    def __init__(self, center: ArrayLike, axis: ArrayLike, radius: float, turns: float,
                 pitch: float = 0.0, e1: ArrayLike | None = None):
        self.center = np.asarray(center, dtype=np.float64)
        self.axis = np.asarray(axis, dtype=np.float64)
        self.e1 = perpendicular(self.axis) if e1 is None else np.asarray(e1, dtype=np.float64)
        self.e2 = np.cross(self.axis, self.e1)
        self.radius, self.turns, self.pitch = float(radius), float(turns), float(pitch)
        self.turn_length = math.hypot(2 * math.pi * self.radius, self.pitch)
        self.length = self.turns * self.turn_length

    def _at(self, s):
        phi = (2 * math.pi / self.turn_length) * s
        return (self.center + self.radius * (np.cos(phi)[..., None] * self.e1
                                             + np.sin(phi)[..., None] * self.e2)
                + (self.pitch / (2 * math.pi)) * phi[..., None] * self.axis)


class Spline(Path):
    """Cubic spline through control points (K, 3) [m], K >= 2 (natural end conditions,
    parameter the cumulative chord length), re-parametrised by arc length.

    The arc length comes from ``samples`` chords of the spline (relative error in the length
    about (chord / curvature radius)^2 / 24, below 1e-6 for the env's paths) and is inverted
    by linear interpolation, so the reference speed is constant to that order.
    """

    def __init__(self, points: ArrayLike, samples: int = 4096):
        p = np.asarray(points, dtype=np.float64)
        chords = np.linalg.norm(np.diff(p, axis=0), axis=1)
        if len(p) < 2 or np.any(chords < 1e-9):
            raise ValueError("Spline needs >= 2 control points, consecutive ones distinct")
        self.points = p
        u = np.concatenate([[0.0], np.cumsum(chords)])
        self._curve = CubicSpline(u, p, bc_type="natural" if len(p) > 2 else "not-a-knot")
        self._u = np.linspace(0.0, u[-1], samples + 1)
        pts = self._curve(self._u)
        self._s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0),
                                                                  axis=1))])
        self.length = float(self._s[-1])

    def _at(self, s):
        return self._curve(np.interp(s, self._s, self._u))
