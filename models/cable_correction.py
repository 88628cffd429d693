"""Exact-gradient correction of the cable plugin's joint torques, and the process-wide passive
callback that applies it per model.

The plugin (``mujoco.elasticity.cable``, MuJoCo 3.x) gives joint k of a chain the energy

    E_k = 1/2 (w_k - w0_k)^T K_k (w_k - w0_k) / l,    w_k = log(R_k),  R_k = body_quat_k * qpos_k

(K = (GJ, EI, EI), w0 the rest rotation vector read when the MjData was made, l the distance of the
body frames), but applies the moment tau = -K (w - w0) / l as if it were expressed in the parent
body's frame: the generalised force at the ball joint is R^T tau. The exact gradient is
J_r^{-T}(w) tau (J_r the right Jacobian of SO(3); the ball joint's velocity is the child's angular
velocity in its own frame). The two differ at first order in |w| ~ kappa l, which for mutually
stressed precurved tubes is a first-order twist error (measured: models/README.md, "Accuracy
against the solver").
:class:`TorqueCorrection` adds ``(J_r^{-T}(w) - R^T) tau`` to ``qfrc_passive``; then the passive
force is the exact gradient of the plugin's own energy (checked by finite differences in the tests).

MuJoCo has a single, process-wide passive callback (``mujoco.set_mjcb_passive``), and with any
Python callback installed the 3.17 bindings cannot compile a model (``MjSpec.compile`` and
``MjModel.from_xml_string`` fail with "Python exception raised": the model being compiled has no
Python wrapper to pass). So the callback is never left installed:

* :func:`register` puts a model's correction in a registry keyed by the MjModel's address; the
  entry lives as long as the MjModel (a weak finalizer removes it).
* :func:`installed` is a re-entrant, thread-counted context in which one dispatcher is the passive
  callback; it looks the stepped model up in the registry (unregistered models, e.g. a renderer's
  own, pass through untouched) and chains whatever callback was installed before; on exit the
  previous callback is restored. ``CableRodModel.step`` (and so ``settle``) runs inside it.

Consequences (tested): any number of cable models coexist and step in any order, each with its own
correction; models can be compiled between steps; a raw ``mujoco.mj_step`` outside
:func:`installed` runs the plugin as shipped; a copy of the MjModel (``copy.copy``) is another
address and is not corrected; a thread that compiles a model while another is inside a step fails.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from solver.jit import HAVE_NUMBA, njit

__all__ = ["TorqueCorrection", "register", "installed", "registered_count",
           "quat_mul", "quat_conj", "quat_log", "quat_exp", "rotate", "chain_energy"]

# ---- quaternion helpers (w, x, y, z), vectorised over the leading axis -------------------------


def quat_mul(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 4) Hamilton products a b."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conj(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 4) conjugates (inverses of unit quaternions)."""
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_log(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) rotation vectors of unit quaternions, as ``mju_quat2Vel(., q, 1)`` computes them
    (angle 2 atan2(|v|, w) wrapped to (-pi, pi])."""
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, q[..., 0])
    ang = np.where(ang > np.pi, ang - 2.0 * np.pi, ang)
    safe = np.where(s > 1e-300, s, 1.0)
    return np.where((s > 1e-300)[..., None], v * (ang / safe)[..., None], 0.0)


def quat_exp(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 4) unit quaternions of rotation vectors ``w`` (k, 3)."""
    w = np.asarray(w, dtype=float)
    ang = np.linalg.norm(w, axis=-1)
    half = 0.5 * ang
    # sin(a/2)/a, with its series near 0
    sc = np.where(ang > 1e-8, np.sin(half) / np.where(ang > 1e-8, ang, 1.0),
                  0.5 - ang ** 2 / 48.0)
    return np.concatenate([np.cos(half)[..., None], w * sc[..., None]], axis=-1)


def rotate(q: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(k, 3) vectors ``v`` rotated by unit quaternions ``q``."""
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + q[..., :1] * t + np.cross(u, t)


def _coefficients(w: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Per joint: sin(t)/t, (1-cos t)/t^2 and c = 1/t^2 - (1+cos t)/(2 t sin t) of t = |w|,
    with series for small t (c is the w^2 coefficient of J_r^{-1})."""
    t = np.linalg.norm(w, axis=-1)
    small = t < 1e-3
    ts = np.where(small, 1.0, t)
    t2 = t * t
    sinc = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(ts) / ts)
    cosc = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(ts)) / ts ** 2)
    c = np.where(small, 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0,
                 1.0 / ts ** 2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)))
    return sinc, cosc, c


def chain_energy(qrel: NDArray[np.float64], stiffness: NDArray[np.float64],
                 w0: NDArray[np.float64], length: NDArray[np.float64]) -> float:
    """The plugin's elastic energy [J] of joints with relative rotations ``qrel`` (k, 4),
    stiffness (GJ, EI, EI) (k, 3) [N m^2], rest rotation vectors ``w0`` (k, 3) and lengths (k,) [m].
    """
    dw = quat_log(qrel) - w0
    return float(0.5 * np.sum(stiffness * dw * dw / length[:, None]))


@njit
def _correct_kernel(qpos: NDArray[np.float64], qadr: NDArray[np.int64],
                    body_quat: NDArray[np.float64], body: NDArray[np.int64],
                    stiffness: NDArray[np.float64], w0: NDArray[np.float64],
                    length: NDArray[np.float64], dadr: NDArray[np.int64],
                    qfrc: NDArray[np.float64]) -> None:  # pragma: no cover - compiled
    """Scalar loop of :meth:`TorqueCorrection.correction`, adding into ``qfrc`` in place."""
    for j in range(qadr.size):
        a = qadr[j]
        qw, qx, qy, qz = qpos[a], qpos[a + 1], qpos[a + 2], qpos[a + 3]
        nq = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        b = body[j]
        bw, bx, by, bz = body_quat[b, 0], body_quat[b, 1], body_quat[b, 2], body_quat[b, 3]
        rw = bw * qw - bx * qx - by * qy - bz * qz
        rx = bw * qx + bx * qw + by * qz - bz * qy
        ry = bw * qy - bx * qz + by * qw + bz * qx
        rz = bw * qz + bx * qy - by * qx + bz * qw
        sn = np.sqrt(rx * rx + ry * ry + rz * rz)
        ang = 2.0 * np.arctan2(sn, rw)
        if ang > np.pi:
            ang -= 2.0 * np.pi
        if sn > 1e-300:
            f = ang / sn
        else:
            f = 0.0
        wx, wy, wz = rx * f, ry * f, rz * f
        tx = -stiffness[j, 0] * (wx - w0[j, 0]) / length[j]
        ty = -stiffness[j, 1] * (wy - w0[j, 1]) / length[j]
        tz = -stiffness[j, 2] * (wz - w0[j, 2]) / length[j]
        t = abs(ang)
        t2 = t * t
        if t < 1e-3:
            sinc = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
            cosc = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
            c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0
        else:
            sinc = np.sin(t) / t
            cosc = (1.0 - np.cos(t)) / t2
            c = 1.0 / t2 - (1.0 + np.cos(t)) / (2.0 * t * np.sin(t))
        ax = wy * tz - wz * ty
        ay = wz * tx - wx * tz
        az = wx * ty - wy * tx
        bbx = wy * az - wz * ay
        bby = wz * ax - wx * az
        bbz = wx * ay - wy * ax
        k1 = sinc - 0.5
        k2 = c - cosc
        dd = dadr[j]
        qfrc[dd] += k1 * ax + k2 * bbx
        qfrc[dd + 1] += k1 * ay + k2 * bby
        qfrc[dd + 2] += k1 * az + k2 * bbz


class TorqueCorrection:
    """The correction of one model's ball joints (see the module docstring).

    Parameters
    ----------
    qpos_adr : (k,) int array
        qpos address of each ball joint (4 values).
    dof_adr : (k,) int array
        dof address of each ball joint (3 values).
    body : (k,) int array
        The ball joint's body (its ``body_quat`` is the rest part of the relative rotation).
    """

    def __init__(self, qpos_adr: NDArray[np.int64], dof_adr: NDArray[np.int64],
                 body: NDArray[np.int64]) -> None:
        self.qadr = np.ascontiguousarray(qpos_adr, dtype=np.int64)
        self.dadr = np.ascontiguousarray(dof_adr, dtype=np.int64)
        self.qidx = self.qadr[:, None] + np.arange(4)
        self.didx = self.dadr[:, None] + np.arange(3)
        self.body = np.ascontiguousarray(body, dtype=np.int64)
        k = self.body.size
        self.stiffness = np.zeros((k, 3))
        self.w0 = np.zeros((k, 3))
        self.length = np.ones(k)
        #: apply the correction (False: the plugin as shipped)
        self.enabled = True
        self.calls = 0

    def set_parameters(self, stiffness: NDArray[np.float64], w0: NDArray[np.float64],
                       length: NDArray[np.float64]) -> None:
        """The plugin's per-joint stiffness (GJ, EI, EI) [N m^2], rest rotation vectors and
        lengths [m] (must be the values the plugin instances were initialised with)."""
        self.stiffness = np.ascontiguousarray(stiffness, dtype=np.float64)
        self.w0 = np.ascontiguousarray(w0, dtype=np.float64)
        self.length = np.ascontiguousarray(length, dtype=np.float64)

    def relative_quats(self, m: mujoco.MjModel, d: mujoco.MjData) -> NDArray[np.float64]:
        """(k, 4) relative rotations body_quat * qpos of the ball joints (as the plugin forms
        them)."""
        q = d.qpos[self.qidx]
        q = q / np.linalg.norm(q, axis=1, keepdims=True)
        return quat_mul(m.body_quat[self.body], q)

    def plugin_torque(self, m: mujoco.MjModel, d: mujoco.MjData
                      ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(w, tau, qrel): rotation vectors, the plugin's moments -K (w - w0)/l and the relative
        rotations, (k, 3), (k, 3), (k, 4)."""
        qrel = self.relative_quats(m, d)
        w = quat_log(qrel)
        tau = -self.stiffness * (w - self.w0) / self.length[:, None]
        return w, tau, qrel

    def correction(self, m: mujoco.MjModel, d: mujoco.MjData) -> NDArray[np.float64]:
        """(k, 3) generalised forces (J_r^{-T}(w) - R^T) tau to add at the ball dofs [N m]."""
        w, tau, _ = self.plugin_torque(m, d)
        sinc, cosc, c = _coefficients(w)
        wxt = np.cross(w, tau)
        wwxt = np.cross(w, wxt)
        # J_r^{-T} tau = tau - wxt / 2 + c wwxt;   R^T tau = tau - sinc wxt + cosc wwxt
        return (sinc - 0.5)[:, None] * wxt + (c - cosc)[:, None] * wwxt

    def __call__(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if not self.enabled:
            return
        self.calls += 1
        if HAVE_NUMBA:
            _correct_kernel(d.qpos, self.qadr, m.body_quat, self.body, self.stiffness, self.w0,
                            self.length, self.dadr, d.qfrc_passive)
        else:  # pragma: no cover - numba is a dependency; same numbers, vectorised
            d.qfrc_passive[self.didx] += self.correction(m, d)


# ---- the process-wide dispatcher ---------------------------------------------------------------

_LOCK = threading.Lock()
_REGISTRY: dict[int, TorqueCorrection] = {}
_PREVIOUS: Callable[[Any, Any], None] | None = None
_DEPTH = 0


def _dispatch(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    corr = _REGISTRY.get(m._address)
    if corr is not None:
        corr(m, d)
    if _PREVIOUS is not None:
        _PREVIOUS(m, d)


@contextmanager
def installed() -> Iterator[None]:
    """Context in which the dispatcher is MuJoCo's passive callback (re-entrant, thread-counted).

    :meth:`models.cable.CableRodModel.step` runs every mj_step inside it. Use it around direct
    ``mujoco.mj_step`` calls on a cable model to get the corrected forces; outside it the plugin
    acts as shipped. Compiling a model inside it fails (see the module docstring).
    """
    global _PREVIOUS, _DEPTH
    with _LOCK:
        if _DEPTH == 0:
            current = mujoco.get_mjcb_passive()
            _PREVIOUS = None if current is _dispatch else current
            mujoco.set_mjcb_passive(_dispatch)
        _DEPTH += 1
    try:
        yield
    finally:
        with _LOCK:
            _DEPTH -= 1
            if _DEPTH == 0:
                if mujoco.get_mjcb_passive() is _dispatch:
                    mujoco.set_mjcb_passive(_PREVIOUS)
                _PREVIOUS = None


def register(model: mujoco.MjModel, correction: TorqueCorrection) -> None:
    """Apply ``correction`` to ``model`` inside :func:`installed`, for the MjModel's lifetime."""
    address = model._address
    with _LOCK:
        _REGISTRY[address] = correction
    weakref.finalize(model, _REGISTRY.pop, address, None)


def registered_count() -> int:
    """Number of live models with a correction (for tests)."""
    return len(_REGISTRY)
