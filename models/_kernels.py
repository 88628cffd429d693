"""Compiled inner loops of the rod model's per-step bookkeeping (numba, via ``solver.jit``).

The environment calls ``set_actuation`` and reads the tube twists every step; in numpy these
short sequential loops (parallel transport along ~20 edges, the rest polygon) cost milliseconds
because every call handles arrays of three numbers. The kernels below are the same formulas as
:mod:`models.frames` and :func:`models.grid.rest_polygon` (tests/test_models_kernels.py compares
them).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from solver.jit import njit

__all__ = ["cell_fields_constant_kernel", "rest_polygon_kernel", "tangent_factors_kernel",
           "tube_twist_kernel"]


@njit
def _transport3(u: NDArray[np.float64], t0: NDArray[np.float64],
                t1: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimal rotation of ``u`` (3,) taking unit ``t0`` to unit ``t1`` (frames.transport)."""
    b0 = t0[1] * t1[2] - t0[2] * t1[1]
    b1 = t0[2] * t1[0] - t0[0] * t1[2]
    b2 = t0[0] * t1[1] - t0[1] * t1[0]
    c = t0[0] * t1[0] + t0[1] * t1[1] + t0[2] * t1[2]
    bu = b0 * u[0] + b1 * u[1] + b2 * u[2]
    f = bu / (1.0 + c)
    out = np.empty(3)
    out[0] = u[0] * c + (b1 * u[2] - b2 * u[1]) + b0 * f
    out[1] = u[1] * c + (b2 * u[0] - b0 * u[2]) + b1 * f
    out[2] = u[2] * c + (b0 * u[1] - b1 * u[0]) + b2 * f
    return out


@njit
def rest_polygon_kernel(h: float, curvature: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+2, 3) rest vertices of a rod with per-vertex material curvature ``curvature`` (N, 2)
    [1/m] and edge length ``h`` [m] (see :func:`models.grid.rest_polygon`)."""
    nseg = curvature.shape[0]
    pts = np.zeros((nseg + 2, 3))
    pts[0, 2] = -0.5 * h
    pts[1, 2] = 0.5 * h
    rot = np.eye(3)
    kx = np.zeros((3, 3))
    for j in range(nseg):
        vx, vy = h * curvature[j, 0], h * curvature[j, 1]
        ang = math.sqrt(vx * vx + vy * vy)
        if ang > 0.0:
            # Rodrigues: R = I + sin(a) K + (1 - cos(a)) K^2 about the unit axis (vx, vy, 0) / a
            ax, ay = vx / ang, vy / ang
            kx[0, 2], kx[1, 2], kx[2, 0], kx[2, 1] = ay, -ax, -ay, ax
            r = np.eye(3) + math.sin(ang) * kx + (1.0 - math.cos(ang)) * (kx @ kx)
            rot = rot @ r
        for k in range(3):
            pts[j + 2, k] = pts[j + 1, k] + h * rot[k, 2]
    return pts


@njit
def tube_twist_kernel(x: NDArray[np.float64], plastic: NDArray[np.float64],
                      theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+1,) twist psi of one rod at its edge centres [rad], unwrapped, without the built-in
    twist offset (:meth:`models.flex.FlexRodModel._twist_rows` adds it).

    Parameters
    ----------
    x : (N+2, 3) vertex positions [m].
    plastic : (N+1, 6) the rod's time-parallel reference frames (t_old, u_old) from
        ``mjData.plastic``; not yet initialised (before the first step) if any ``|t_old|`` <= 0.5,
        then MuJoCo's own start (twist-free from the first edge's reference +y) is used.
    theta : (N+1,) twist joint angles [rad].
    """
    ne = x.shape[0] - 1
    t = np.empty((ne, 3))
    for e in range(ne):
        d = x[e + 1] - x[e]
        t[e] = d / math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    init = True
    for e in range(ne):
        p = plastic[e]
        if math.sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) <= 0.5:
            init = False
    ub = np.empty(3)
    ub[0], ub[1], ub[2] = 1.0, 0.0, 0.0  # space-parallel frame: world x at the exit
    uref = np.empty(3)
    uref[0], uref[1], uref[2] = 0.0, 1.0, 0.0
    out = np.empty(ne)
    prev = 0.0
    acc = theta[0]
    for e in range(ne):
        if e > 0:
            ub = _transport3(ub, t[e - 1], t[e])
        if init:
            u = _transport3(plastic[e, 3:6].copy(), plastic[e, 0:3].copy(), t[e])
        else:
            if e > 0:
                uref = _transport3(uref, t[e - 1], t[e])
            u = uref.copy()
        te = t[e]
        dot = u[0] * te[0] + u[1] * te[1] + u[2] * te[2]
        u = u - dot * te
        u = u / math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        v0 = te[1] * u[2] - te[2] * u[1]
        v1 = te[2] * u[0] - te[0] * u[2]
        v2 = te[0] * u[1] - te[1] * u[0]
        c, sn = math.cos(theta[e]), math.sin(theta[e])
        m0, m1, m2 = c * u[0] + sn * v0, c * u[1] + sn * v1, c * u[2] + sn * v2
        # signed angle from ub to m about t
        cx = ub[1] * m2 - ub[2] * m1
        cy = ub[2] * m0 - ub[0] * m2
        cz = ub[0] * m1 - ub[1] * m0
        raw = math.atan2(cx * te[0] + cy * te[1] + cz * te[2],
                         ub[0] * m0 + ub[1] * m1 + ub[2] * m2) - 0.5 * math.pi
        if e > 0:
            inc = raw - prev
            inc = math.atan2(math.sin(inc), math.cos(inc))  # wrapped to (-pi, pi]
            acc += inc
        out[e] = acc
        prev = raw
    return out


@njit
def cell_fields_constant_kernel(h: float, nc: int, tips: NDArray[np.float64],
                                betas: NDArray[np.float64], straight: NDArray[np.float64],
                                lengths: NDArray[np.float64], kxy: NDArray[np.float64],
                                ei: NDArray[np.float64], cmax: float):
    """:func:`models.grid.cell_fields` for tubes of constant, twist-free precurvature ``kxy``
    (n, 2) [1/m]: the same series averages, with the cell means in closed form.

    Returns (bend, twist, curvature, fraction) with shapes (n, nc), (n, nc), (n, nc, 2),
    (n, nc).
    """
    n = tips.shape[0]
    bend = np.zeros((n, nc))
    twist = np.zeros((n, nc))
    curv = np.zeros((n, nc, 2))
    frac = np.zeros((n, nc))
    cuts = np.empty(n + 2)
    w = np.zeros(n)
    v = np.zeros((n, 2))
    for j in range(nc):
        a, b = j * h, (j + 1) * h
        m = 0
        cuts[m] = a
        m += 1
        for k in range(n):
            frac[k, j] = min(1.0, max(0.0, (tips[k] - a) / h))
            if a < tips[k] < b:
                cuts[m] = tips[k]
                m += 1
        cuts[m] = b
        m += 1
        cs = np.sort(cuts[:m])
        comp = 0.0
        filled = 0.0
        w[:] = 0.0
        v[:] = 0.0
        for q in range(m - 1):
            lo, hi = cs[q], cs[q + 1]
            if hi <= lo:
                continue
            mid = 0.5 * (lo + hi)
            kk = 0.0
            for k in range(n):
                if tips[k] > mid:
                    kk += ei[k]
            if kk == 0.0:
                continue
            lk = (hi - lo) / h
            comp += lk / kk
            filled += lk
            for k in range(n):
                if tips[k] > mid:
                    w[k] += lk / kk
                    # closed-form mean of the constant precurvature over [lo, hi]
                    cur = max(0.0, min(hi, betas[k] + lengths[k]) - max(lo, betas[k] + straight[k]))
                    f = lk / kk * cur / (hi - lo)
                    v[k, 0] += f * kxy[k, 0]
                    v[k, 1] += f * kxy[k, 1]
        if comp == 0.0:
            continue
        kbar = 1.0 / comp
        for k in range(n):
            if w[k] > 0.0:
                bend[k, j] = min(kbar * w[k] / filled, cmax)
                curv[k, j, 0] = filled * v[k, 0] / w[k]
                curv[k, j, 1] = filled * v[k, 1] / w[k]
                twist[k, j] = 1.0
    return bend, twist, curv, frac


@njit
def tangent_factors_kernel(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+2,) tau = tan(phi / 2) / (phi / 2) of the turning angle phi at every vertex of the
    polygon ``x`` (N+2, 3) [m]; 1 at the two end vertices (see
    :func:`models.flex._tangent_factors`, the numpy reference)."""
    nv = x.shape[0]
    out = np.ones(nv)
    t = np.empty((nv - 1, 3))
    for e in range(nv - 1):
        d0, d1, d2 = x[e + 1, 0] - x[e, 0], x[e + 1, 1] - x[e, 1], x[e + 1, 2] - x[e, 2]
        n = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        t[e, 0], t[e, 1], t[e, 2] = d0 / n, d1 / n, d2 / n
    for j in range(1, nv - 1):
        a, b = t[j - 1], t[j]
        c0 = a[1] * b[2] - a[2] * b[1]
        c1 = a[2] * b[0] - a[0] * b[2]
        c2 = a[0] * b[1] - a[1] * b[0]
        half = 0.5 * math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2),
                                a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
        out[j] = 1.0 + half * half / 3.0 if half < 1e-4 else math.tan(half) / half
    return out
