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

from ._kernels import cell_fields_constant_kernel, rest_polygon_kernel

__all__ = ["Grid", "make_grid", "presence", "rest_curvature", "rest_polygon", "twist_offset",
           "CellFields", "cell_fields"]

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
        knots = _smooth_pieces(tube, lo, b, 0.0)
        for p, q in zip(knots[:-1], knots[1:], strict=True):
            x = p + 0.5 * (q - p) * (_XG + 1.0)
            out[k] += 0.5 * (q - p) * float(_WG @ _ustar_material(tube, x)[:, 2])
    return out


def _smooth_pieces(tube: Tube, a: float, b: float, origin: float) -> list[float]:
    """Sorted knots ``[a, ..., b]`` splitting ``[a, b]`` at the tube's straight/curved transition
    and its precurvature breaks, in a coordinate whose tube base lies at ``origin`` [m]; empty if
    b <= a. Gauss-Legendre on each piece is then exact to its order (a step in the
    precurvature inside a cell would make the cell average first order)."""
    if b <= a:
        return []
    start = origin + tube.straight_length
    inner = [start] + [start + t for t in tube.precurvature_breaks]
    return [a, *sorted(x for x in set(inner) if a < x < b), b]


def _mean_curvature(tube: Tube, beta: float, a: float, b: float) -> NDArray[np.float64]:
    """(2,) mean bending precurvature over backbone arc lengths [a, b] (a < b) in the model
    material frame [1/m] (split at the straight/curved transition and the precurvature breaks,
    Gauss-Legendre on each piece, rotated by the built-in twist ``Phi``)."""
    trans = beta + tube.straight_length
    const = tube.constant_precurvature
    if const is not None and const[2] == 0.0:
        # constant, twist-free precurvature (the common case): the mean is the curved share
        curved = max(0.0, min(b, beta + tube.length) - max(a, trans))
        return np.array([const[0], const[1]]) * (curved / (b - a))
    knots = _smooth_pieces(tube, a, b, beta)
    acc = np.zeros(2)
    for lo, hi in zip(knots[:-1], knots[1:], strict=True):
        x = lo + 0.5 * (hi - lo) * (_XG + 1.0)
        u = _ustar_material(tube, x - beta)
        phi = twist_offset(tube, beta, x)
        c, sn = np.cos(phi), np.sin(phi)
        ux = c * u[:, 0] - sn * u[:, 1]
        uy = sn * u[:, 0] + c * u[:, 1]
        acc += 0.5 * (hi - lo) * np.array([_WG @ ux, _WG @ uy])
    return acc / (b - a)


def _mean_curvature_cells(tube: Tube, beta: float,
                          cells: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 2) :func:`_mean_curvature` of each cell ``[a, b]`` of ``cells`` (k, 2) [1/m]."""
    const = tube.constant_precurvature
    if const is not None and const[2] == 0.0:
        lo = np.maximum(cells[:, 0], beta + tube.straight_length)
        curved = np.maximum(0.0, np.minimum(cells[:, 1], beta + tube.length) - lo)
        return np.outer(curved / (cells[:, 1] - cells[:, 0]), [const[0], const[1]])
    return np.array([_mean_curvature(tube, beta, float(a), float(b)) for a, b in cells]
                    ).reshape(-1, 2)


def rest_curvature(grid: Grid, tube: Tube, beta: float) -> NDArray[np.float64]:
    """(N, 2) cell averages of the bending precurvature in the model material frame [1/m].

    Averages over the present part of each vertex cell (split at the straight/curved transition,
    the precurvature breaks and the tip, Gauss-Legendre on each piece), rotated by the built-in
    twist ``Phi``; zero where the tube is absent.

    Parameters
    ----------
    grid : Grid
    tube : Tube
    beta : float
        Base position beta [m] (solver convention, <= 0).
    """
    tip = beta + tube.length
    out = np.zeros((grid.segments, 2))
    for j, (a, b) in enumerate(grid.cells):
        b = min(b, tip)
        if b > a:
            out[j] = _mean_curvature(tube, beta, a, b)
    return out


#: Largest bending factor of the innermost tube's tip cell (1 / present fraction, see
#: :func:`cell_fields`). Exact for fractions >= 1/2; below, the tip lies on the previous edge and
#: the cell's rotation no longer moves it. Larger factors ill-condition MuJoCo's M + K solve.
_CMAX = 2.0


@dataclass(frozen=True)
class CellFields:
    """Per-tube stiffness factors and rest curvatures of the vertex cells (:func:`cell_fields`).

    Attributes
    ----------
    bend : (n, N) ndarray
        Factor c of each tube's bending stiffness EI / (2 h) in each cell (1 where the cell is
        full of all the tubes it holds, 0 where the tube is absent).
    twist : (n, N) ndarray
        Factor of each tube's torsional stiffness GJ / (2 h): the present fraction of the cell
        (1 where the tube fills it, 0 where it is absent).
    curvature : (n, N, 2) ndarray
        Rest curvature of each tube in each cell, model material frame [1/m].
    fraction : (n, N) ndarray
        Present fraction of each cell (mass, gravity).
    """

    bend: NDArray[np.float64]
    twist: NDArray[np.float64]
    curvature: NDArray[np.float64]
    fraction: NDArray[np.float64]


def cell_fields(grid: Grid, robot: Robot, translations: NDArray[np.float64]) -> CellFields:
    """Stiffness factors and rest curvatures that make every vertex cell exact in bending.

    A cell cut by tube tips into sub-intervals k (length l_k, present tubes P_k, stiffness
    K_k = sum of EI_i over P_k) is a series of bending springs: under a moment M its rotation is
    sum_k l_k (ueq_k + M / K_k), ueq_k = sum_{P_k} EI_i R_i u_ik / K_k. One DER vertex of
    per-tube stiffness c_i EI_i and rest curvature ub_i reproduces that for every moment M and
    every tube orientation R_i if

        K = sum_i c_i EI_i = 1 / sum_k (l_k / h) / K_k   (series compliance),
        c_i EI_i ub_i = K EI_i v_i,   v_i = sum_{k in i} (l_k / h) u_ik / K_k,

    solved by c_i = K w_i / F, ub_i = F v_i / w_i with w_i = sum_{k in i} (l_k / h) / K_k and
    F = sum_{k non-empty} l_k / h. Scaling the stiffness by the plain presence fraction instead
    (the previous scheme) makes the cell of an outer tube's tip too stiff (a parallel instead of a
    series average), a rotation error O(h |u|) that acts over the rest of the backbone: the O(h)
    tip errors once tips lie inside cells (0.1-0.13 mm at N = 40 for the three-tube preset).
    The mutual bending torques are then exact too when at most one of two tubes is partial in the
    cell and its partner's curvature is constant there.

    The empty part of the innermost tube's tip cell counts as rigid (F < 1): the cell then turns
    by the tip's own rotation; its factor is capped at :data:`_CMAX`.

    Torsion scales by the presence fraction f in a partial cell (1 where the tube fills it, 0
    where it is absent): the factor then grows continuously from 0 as a tip enters a cell. A
    factor that jumps from 0 to 1 there (the previous scheme) couples the tube's free edge
    beyond its tip at once to a 1e-11 kg m^2 twist body; on long four-tube rods that kick blew
    the model up within one env step whatever the time step, damping or masses. The price is
    small: the edge past a tip carries a bending-twist torque from the tip cell, so the
    statics move a little (263 settled cases of the three-tube, Table 2 and Table 1 presets
    with tips inside cells: the backbone by up to 1.1e-6 m at N = 20 and 1.3e-7 m at N = 40;
    the outer tubes' tip twist read-out, interpolated onto that edge, by up to 0.03 deg at
    N = 20 and 0.006 deg at N = 40, a bias of about f times the cell's twist increment).
    For tube 1 the flex model keeps the tail's full factor beyond the tip, so its tip cell's
    factor drops from 1 to f as the tip enters a cell: a spring removed, not added, which
    kicks nothing. The exact series value, 1 / f, changed the tube-tip angles by < 0.003 deg
    but factors above ~2 on the twist bodies made MuJoCo's iterative M + K solve run out of
    iterations (mjWARN_INERTIA) during a translation sweep.

    Parameters
    ----------
    grid : Grid
    robot : Robot
    translations : (n,) ndarray
        beta [m].
    """
    n, nc, h = robot.n, grid.segments, grid.h
    tips = np.asarray(translations, dtype=float) + robot.lengths
    consts = [t.constant_precurvature for t in robot.tubes]
    if all(c is not None and c[2] == 0.0 for c in consts):
        # the common robot (constant, twist-free precurvature): compiled, closed-form means
        out = cell_fields_constant_kernel(
            float(h), int(nc), tips, np.asarray(translations, dtype=float),
            robot.straight_lengths, robot.lengths,
            np.array([[c[0], c[1]] for c in consts if c is not None]),
            np.array([t.bending_stiffness for t in robot.tubes]), _CMAX)
        return CellFields(bend=out[0], twist=out[1], curvature=out[2], fraction=out[3])
    ei = [t.bending_stiffness for t in robot.tubes]
    bend = np.zeros((n, nc))
    twist = np.zeros((n, nc))
    curv = np.zeros((n, nc, 2))
    cells = grid.cells
    frac = np.clip((tips[:, None] - cells[None, :, 0]) / h, 0.0, 1.0)  # presence() per tube
    full = frac >= 1.0 - 1e-12
    # the common case: no tip inside the cell, every tube fills it or is absent (the series
    # average below then reduces to factor 1 and the plain mean curvature)
    simple = np.all(full | (frac <= 0.0), axis=0)
    for i, tube in enumerate(robot.tubes):
        on = simple & full[i]
        bend[i, on] = 1.0
        twist[i, on] = 1.0
        curv[i, on] = _mean_curvature_cells(tube, float(translations[i]), cells[on])
    tip_list = [float(t) for t in tips]
    for j in np.nonzero(~simple)[0]:
        a, b = float(cells[j, 0]), float(cells[j, 1])
        cuts = sorted({a, b, *(t for t in tip_list if a < t < b)})
        comp = 0.0  # sum_k (l_k / h) / K_k over non-empty sub-intervals
        filled = 0.0  # F
        w = np.zeros(n)
        v = np.zeros((n, 2))
        for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
            mid = 0.5 * (lo + hi)
            present = [k for k in range(n) if tip_list[k] > mid]
            if not present:
                continue
            lk = (hi - lo) / h
            kk = sum(ei[k] for k in present)
            comp += lk / kk
            filled += lk
            for k in present:
                w[k] += lk / kk
                v[k] += lk / kk * _mean_curvature(robot.tubes[k], float(translations[k]), lo, hi)
        if comp == 0.0:
            continue
        kbar = 1.0 / comp
        on = w > 0.0
        bend[on, j] = np.minimum(kbar * w[on] / filled, _CMAX)
        curv[on, j] = filled * v[on] / w[on, None]
        twist[on, j] = frac[on, j]
    return CellFields(bend=bend, twist=twist, curvature=curv, fraction=frac)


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
    # compiled (models._kernels): this runs for every tube at every set_actuation
    return np.asarray(rest_polygon_kernel(float(grid.h), np.ascontiguousarray(
        curvature[:grid.segments], dtype=float)))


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
