"""Compiled inner loops of the rod model's per-step bookkeeping (numba, via ``solver.jit``).

The environment calls ``set_actuation`` and reads the tube twists every step; in numpy these
short sequential loops (parallel transport along ~20 edges, the rest polygon) cost milliseconds
because every call handles arrays of three numbers. The kernels below are the same formulas as
:mod:`models.frames`, :func:`models.grid.rest_polygon` and the numpy references in
:mod:`models.flex` (tests/test_models_kernels.py compares them).

:func:`flex_substeps_kernel` runs a whole batch of mj_steps with the flex backend's corrections
between them, calling MuJoCo's C ``mj_step`` directly (:func:`mj_step_function`) without the
GIL: the rods of a vector env then step in parallel threads.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import math
import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from solver.jit import njit, njit_nogil

__all__ = ["arc_points_kernel", "cell_fields_constant_kernel", "flex_substeps_kernel",
           "mj_step_function", "rest_polygon_kernel", "tangent_factors_kernel",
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
                twist[k, j] = frac[k, j]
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


@njit
def arc_points_kernel(x: NDArray[np.float64], h: float,
                      s: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) points at arc lengths ``s`` (k,) [m] of the rod with vertices ``x`` (N+2, 3) [m] and
    cell length ``h`` [m] (see :func:`models.flex._arc_point`, the numpy reference)."""
    nseg = x.shape[0] - 2
    out = np.empty((s.shape[0], 3))
    for q in range(s.shape[0]):
        j = int(min(max(math.floor(s[q] / h) + 1.0, 1.0), float(nseg)))
        sig = min(max(s[q] / h - (j - 1), 0.0), 1.0)
        a0, a1, a2 = x[j, 0] - x[j - 1, 0], x[j, 1] - x[j - 1, 1], x[j, 2] - x[j - 1, 2]
        na = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / na, a1 / na, a2 / na
        b0, b1, b2 = x[j + 1, 0] - x[j, 0], x[j + 1, 1] - x[j, 1], x[j + 1, 2] - x[j, 2]
        nb = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        b0, b1, b2 = b0 / nb, b1 / nb, b2 / nb
        half_phi = 0.5 * math.acos(min(max(a0 * b0 + a1 * b1 + a2 * b2, -1.0), 1.0))
        tau = 1.0 + half_phi * half_phi / 3.0 if abs(half_phi) < 1e-4 else (
            math.tan(half_phi) / half_phi)
        half = 0.5 * h * tau
        w0, w1, w2 = (1.0 - sig) ** 2, 2.0 * sig * (1.0 - sig), sig ** 2
        out[q, 0] = w0 * (x[j, 0] - half * a0) + w1 * x[j, 0] + w2 * (x[j, 0] + half * b0)
        out[q, 1] = w0 * (x[j, 1] - half * a1) + w1 * x[j, 1] + w2 * (x[j, 1] + half * b1)
        out[q, 2] = w0 * (x[j, 2] - half * a2) + w1 * x[j, 2] + w2 * (x[j, 2] + half * b2)
    return out


@functools.cache
def mj_step_function() -> Any:
    """MuJoCo's C ``mj_step(const mjModel*, mjData*)`` from the library the ``mujoco`` package
    loaded (the same process-wide copy), as a ctypes function for compiled callers; None if it
    cannot be found (the caller then steps through the Python bindings)."""
    try:
        import mujoco
    except ImportError:  # pragma: no cover - depends on the installation
        return None
    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so*")))
    for path in libs:
        try:
            fn = ctypes.CDLL(path).mj_step
        except (OSError, AttributeError):  # pragma: no cover - other platforms' layouts
            continue
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        fn.restype = None
        return fn
    return None  # pragma: no cover


@njit_nogil
def flex_substeps_kernel(mj_step: Any, model: int, data: int, nstep: int, gain: float,
                         eq_data: NDArray[np.float64], eq_active: NDArray[np.bool_],
                         xpos: NDArray[np.float64], qpos: NDArray[np.float64],
                         ties: NDArray[np.int64], tie_b1: NDArray[np.int64],
                         tie_b2: NDArray[np.int64], rot_eqs: NDArray[np.int64],
                         hinge_qpos: NDArray[np.int64], rotations: NDArray[np.float64],
                         rot_corr: NDArray[np.float64], vbody: NDArray[np.int64], h: float,
                         edge_starts: NDArray[np.int64], length0: NDArray[np.float64],
                         length: NDArray[np.float64]) -> None:
    """``nstep`` mj_steps of a flex rod model, each followed by the integral corrections of
    :meth:`models.flex.FlexRodModel._after_step` with gain ``gain`` (the same operations in the
    same order: tie anchors, base-rotation equalities, edge lengths; tests compare the two
    paths).

    Parameters
    ----------
    mj_step : ctypes function
        :func:`mj_step_function`.
    model, data : int
        Addresses of the mjModel and mjData (``MjModel._address``); the arrays below are views of
        their fields, edited in place: ``eq_data`` (neq, 11), ``eq_active`` (neq,), ``xpos``
        (nbody, 3) [m], ``qpos`` (nq,), ``length0`` = ``flexedge_length0`` and ``length`` =
        ``flexedge_length`` (nflexedge,) [m].
    ties, tie_b1, tie_b2 : (k,) int
        Connect equalities of the ties and their two bodies.
    rot_eqs, hinge_qpos : (n,) int
        Base-rotation joint equalities and their hinges' qpos addresses.
    rotations, rot_corr : (n,) float
        Commanded base rotations [rad] and their integral corrections [rad] (edited in place).
    vbody : (N+2,) int
        Tube 1's vertex bodies; ``h`` [m] the cell length.
    edge_starts : (n,) int
        Each tube's flexedge address of its edge 1 (edges 1..N follow).
    """
    nseg = vbody.shape[0] - 2
    x = np.empty((vbody.shape[0], 3))
    for _ in range(nstep):
        mj_step(model, data)
        if gain <= 0.0:
            continue
        for t in range(ties.shape[0]):
            q, b1, b2 = ties[t], tie_b1[t], tie_b2[t]
            for c in range(3):
                eq_data[q, c] += gain * (xpos[b1, c] - xpos[b2, c])
        for i in range(rot_eqs.shape[0]):
            if eq_active[rot_eqs[i]]:
                rot_corr[i] += gain * (rotations[i] - qpos[hinge_qpos[i]])
                eq_data[rot_eqs[i], 0] = rotations[i] + rot_corr[i]
        for j in range(vbody.shape[0]):
            for c in range(3):
                x[j, c] = xpos[vbody[j], c]
        tau = tangent_factors_kernel(x)
        for start in edge_starts:
            for e in range(nseg):
                target = 0.5 * h * (tau[e + 1] + tau[e + 2])
                length0[start + e] += gain * (target - length[start + e])
