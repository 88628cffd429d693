"""Frames on a polygonal backbone: parallel transport and the twist angle of a rod's material frame.

The solver reports a tube's twist psi_i(s) as the angle of its material x axis from the
parallel-transport (Bishop) frame that equals the world frame at the exit ``s = 0``. A MuJoCo 4
rod stores, per edge, a time-parallel reference frame ``(t_old, u_old)`` in ``mjData.plastic`` and
the material angle ``theta_e`` (the edge's twist joint) relative to it; the material director is
``m1 = cos(theta) u + sin(theta) (t x u)``. Measured on this build: a rod whose first edge lies on
+z has reference ``u = +y`` there, so the model offset is pi/2 (checked in the tests).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["tangents", "transport", "bishop_directors", "material_directors", "signed_angle"]


def tangents(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k-1, 3) unit edge tangents of a polygon ``points`` (k, 3)."""
    e = np.diff(points, axis=0)
    return e / np.linalg.norm(e, axis=1, keepdims=True)


def transport(u: NDArray[np.float64], t0: NDArray[np.float64],
              t1: NDArray[np.float64]) -> NDArray[np.float64]:
    """Parallel transport of vectors ``u`` (k, 3) from unit tangents ``t0`` to ``t1`` (k, 3).

    Minimal rotation taking t0 to t1 (Rodrigues with the half-angle formula, exact for any angle
    below pi).
    """
    b = np.cross(t0, t1)
    c = np.einsum("ij,ij->i", t0, t1)[:, None]
    # R u = u c + (b x u) + b (b.u) / (1 + c)
    bu = np.einsum("ij,ij->i", b, u)[:, None]
    return u * c + np.cross(b, u) + b * bu / (1.0 + c)


def bishop_directors(t: NDArray[np.float64], u0: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) first directors of the space-parallel (Bishop) frames along edge tangents ``t``.

    ``u0`` (3,) is the director on the first edge.
    """
    out = np.empty_like(t)
    out[0] = u0
    for e in range(1, t.shape[0]):
        out[e] = transport(out[e - 1:e], t[e - 1:e], t[e:e + 1])[0]
    return out


def material_directors(t: NDArray[np.float64], t_old: NDArray[np.float64],
                       u_old: NDArray[np.float64],
                       theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) material directors m1 of a MuJoCo rod.

    Parameters
    ----------
    t : (k, 3) current edge tangents.
    t_old, u_old : (k, 3) time-parallel reference frames from ``mjData.plastic``.
    theta : (k,) twist joint angles [rad].
    """
    u = transport(u_old, t_old, t)
    u -= t * np.einsum("ij,ij->i", u, t)[:, None]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(t, u)
    return np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * v


def signed_angle(a: NDArray[np.float64], b: NDArray[np.float64],
                 axis: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k,) angle from ``a`` to ``b`` about ``axis`` [rad], in (-pi, pi]."""
    return np.arctan2(np.einsum("ij,ij->i", np.cross(a, b), axis), np.einsum("ij,ij->i", a, b))
