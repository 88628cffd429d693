"""The fixed (Eulerian) arc-length grid shared by every tube, and the per-tube fields on it.

Layout (second-order, see ``models/README.md``): ``N`` segments of length ``h`` cover the
exposed backbone ``[0, s_max]`` with ``s_max = N h``. Rod vertex ``j`` (``j = 0 .. N+1``) sits at
``s_j = (j - 1/2) h`` and edge ``e`` (``e = 0 .. N``) is centred at ``s = e h``: the first edge is
centred on the exit point ``s = 0`` (its two vertices are held on the ``z`` axis) and the last edge
on ``s_max``. Interior vertex ``j`` (``1 .. N``) owns the dual cell ``[(j-1) h, j h]``: its bending
and twisting energies discretise the integrals of eq. 6 over that cell. Every tube has a rod on the
whole grid; tube ``i`` is present on the part of a cell in front of its tip ``beta_i + L_i``, and
that fraction scales the tube's stiffness in the cell (0 beyond the tip). The grid never moves
when a tube is translated: the material slides through it, so translation changes each tube's
rest curvature per cell and its presence fractions (runtime edits, no recompilation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from solver import Robot, Tube

__all__ = ["Grid", "make_grid", "presence", "rest_curvature", "rest_polygon", "twist_offset"]

#: Gauss-Legendre points per sub-interval for the cell averages of the precurvature.
_NGAUSS = 4
_XG, _WG = np.polynomial.legendre.leggauss(_NGAUSS)


@dataclass(frozen=True)
class Grid:
    """Uniform backbone grid.

    Attributes
    ----------
    segments : int
        N, number of segment lengths between the exit and the grid end.
    h : float
        Segment length [m].
    s_vertex : (N+2,) ndarray
        Arc length of the rod vertices [m], ``(j - 1/2) h``.
    s_edge : (N+1,) ndarray
        Arc length of the edge centres [m], ``e h``.
    """

    segments: int
    h: float
    s_vertex: NDArray[np.float64]
    s_edge: NDArray[np.float64]

    @property
    def s_max(self) -> float:
        """Grid end = longest exposed backbone the model represents [m]."""
        return self.segments * self.h

    @property
    def cells(self) -> NDArray[np.float64]:
        """(N, 2) dual cells ``[(j-1) h, j h]`` of the interior vertices j = 1..N [m]."""
        j = np.arange(1, self.segments + 1, dtype=float)
        return np.stack([(j - 1.0) * self.h, j * self.h], axis=1)


def make_grid(s_max: float, segments: int) -> Grid:
    """Grid of ``segments`` segments covering ``[0, s_max]`` [m]."""
    h = float(s_max) / int(segments)
    j = np.arange(segments + 2, dtype=float)
    return Grid(segments=int(segments), h=h, s_vertex=(j - 0.5) * h,
                s_edge=np.arange(segments + 1, dtype=float) * h)


def presence(grid: Grid, tip: float) -> NDArray[np.float64]:
    """(N,) fraction of each vertex cell in front of a tube tip at arc length ``tip`` [m]."""
    c = grid.cells
    return np.clip((tip - c[:, 0]) / grid.h, 0.0, 1.0)


def _ustar_material(tube: Tube, sigma: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) precurvature (ux, uy, uz) [1/m] at material coordinate sigma from the base [m].

    Zero on the straight transmission ``sigma < straight_length`` and beyond the tube's end.
    """
    t = sigma - tube.straight_length
    out = np.zeros((sigma.size, 3))
    inside = (t >= 0.0) & (t <= tube.curved_length)
    if np.any(inside):
        out[inside] = tube.precurvature_at(t[inside])
    return out


def twist_offset(tube: Tube, beta: float, s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Built-in twist angle Phi(s) = integral of u*_z from the base to ``s`` [rad].

    The DER rods have no rest twist, so a tube's model material frame is its physical material
    frame rotated by ``-Phi(s)`` (then ``u*_z`` drops out of the torsion term of eq. 6, and the
    bending rest curvature is rotated by ``Phi``). Zero for tubes without ``u*_z``.

    Parameters
    ----------
    tube : Tube
    beta : float
        Base position [m].
    s : (k,) ndarray
        Backbone arc lengths [m].

    Returns
    -------
    (k,) ndarray
    """
    const = tube.constant_precurvature
    s = np.asarray(s, dtype=float)
    lo, hi = tube.straight_length, tube.length
    if const is not None:
        if const[2] == 0.0:
            return np.zeros_like(s)
        sig = np.clip(s - beta, lo, hi)
        return const[2] * (sig - lo)
    out = np.zeros_like(s)
    for k, sk in enumerate(s):
        b = float(np.clip(sk - beta, lo, hi))
        if b > lo:
            x = lo + 0.5 * (b - lo) * (_XG + 1.0)
            out[k] = 0.5 * (b - lo) * float(_WG @ _ustar_material(tube, x)[:, 2])
    return out


def rest_curvature(grid: Grid, tube: Tube, beta: float) -> NDArray[np.float64]:
    """(N, 2) cell averages of the bending precurvature in the model material frame [1/m].

    Averages over the present part of each vertex cell (split at the straight/curved transition
    and at the tip, Gauss-Legendre on each piece), rotated by the built-in twist ``Phi``.

    Parameters
    ----------
    grid : Grid
    tube : Tube
    beta : float
        Base position beta [m] (solver convention, <= 0).
    """
    cells = grid.cells
    tip = beta + tube.length
    trans = beta + tube.straight_length
    out = np.zeros((grid.segments, 2))
    for j, (a, b) in enumerate(cells):
        b = min(b, tip)
        if b <= a:
            continue
        knots = [a] + ([trans] if a < trans < b else []) + [b]
        acc = np.zeros(2)
        for lo, hi in zip(knots[:-1], knots[1:], strict=True):
            x = lo + 0.5 * (hi - lo) * (_XG + 1.0)
            u = _ustar_material(tube, x - beta)
            phi = twist_offset(tube, beta, x)
            c, sn = np.cos(phi), np.sin(phi)
            ux = c * u[:, 0] - sn * u[:, 1]
            uy = sn * u[:, 0] + c * u[:, 1]
            acc += 0.5 * (hi - lo) * np.array([_WG @ ux, _WG @ uy])
        out[j] = acc / (b - a)
    return out


def _rotvec(v: NDArray[np.float64]) -> NDArray[np.float64]:
    ang = float(np.linalg.norm(v))
    if ang == 0.0:
        return np.eye(3)
    k = v / ang
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(ang) * kx + (1.0 - np.cos(ang)) * (kx @ kx)


def rest_polygon(grid: Grid, curvature: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+2, 3) rest vertex positions [m] of a rod with per-vertex curvature ``curvature``.

    Discrete Bishop integration from the world frame at the exit (material x = world x, tangent
    +z): at vertex j the frame turns by ``h * (ux, uy, 0)`` about its own axes (so a curvature
    ``kappa`` about material x bends towards material -y, as in the solver), then the next edge of
    length h follows the new tangent.

    Parameters
    ----------
    grid : Grid
    curvature : (N, 2) ndarray
        Material-frame curvature (ux, uy) at vertices 1..N [1/m].
    """
    h = grid.h
    pts = np.zeros((grid.segments + 2, 3))
    pts[0] = (0.0, 0.0, -0.5 * h)
    pts[1] = (0.0, 0.0, 0.5 * h)
    rot = np.eye(3)
    for j in range(grid.segments):
        rot = rot @ _rotvec(h * np.array([curvature[j, 0], curvature[j, 1], 0.0]))
        pts[j + 2] = pts[j + 1] + h * rot[:, 2]
    return pts


def bending_only_guess(grid: Grid, robot: Robot, rotations: NDArray[np.float64],
                       translations: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+2, 3) torsion-free starting shape: stiffness-weighted mean curvature (eq. 9 with rigid
    torsion), each tube's rest curvature rotated by its base angle."""
    num = np.zeros((grid.segments, 2))
    den = np.zeros(grid.segments)
    for tube, a, b in zip(robot.tubes, rotations, translations, strict=True):
        frac = presence(grid, b + tube.length)
        u = rest_curvature(grid, tube, float(b))
        c, sn = np.cos(a), np.sin(a)
        w = frac * tube.bending_stiffness
        num[:, 0] += w * (c * u[:, 0] - sn * u[:, 1])
        num[:, 1] += w * (sn * u[:, 0] + c * u[:, 1])
        den += w
    den = np.where(den > 0.0, den, 1.0)
    return rest_polygon(grid, num / den[:, None])
