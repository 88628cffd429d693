"""Rigid point-set registration (Arun, Huang and Blostein 1987) and rotation helpers.

Used by :mod:`calibration.fit` for the initial estimate of the camera <- robot base frame (paper
Section 5.3: a checkerboard with corners at known positions in the robot frame, triangulated by
the stereo cameras), and for the six nuisance parameters of that frame.

Conventions: a :class:`RigidTransform` ``T = (R, t)`` maps robot-frame points ``x`` [m] to camera
points ``R x + t`` [m]. Rotation vectors are axis * angle [rad]. Euler angles are intrinsic X-Y-Z
(``R = Rx(a) Ry(b) Rz(c)``), the convention the paper quotes for the change of the base frame
during calibration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

__all__ = ["RigidTransform", "RegistrationError", "register_points", "rotation_matrix",
           "rotation_vector", "euler_xyz"]


class RegistrationError(ValueError):
    """Point sets that do not determine a rigid transform (shape mismatch, too few or collinear
    points, non-finite values)."""


def rotation_matrix(rotvec: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a rotation vector (axis * angle [rad]), by Rodrigues' formula."""
    v = np.asarray(rotvec, dtype=float).reshape(3)
    return Rotation.from_rotvec(v).as_matrix()


def rotation_vector(matrix: ArrayLike) -> NDArray[np.float64]:
    """Rotation vector (axis * angle [rad], angle in [0, pi]) of a rotation matrix."""
    return Rotation.from_matrix(np.asarray(matrix, dtype=float).reshape(3, 3)).as_rotvec()


def euler_xyz(matrix: ArrayLike) -> NDArray[np.float64]:
    """Intrinsic X-Y-Z Euler angles (a, b, c) [rad] with ``R = Rx(a) Ry(b) Rz(c)``."""
    return Rotation.from_matrix(np.asarray(matrix, dtype=float).reshape(3, 3)).as_euler("XYZ")


@dataclass(frozen=True, kw_only=True, eq=False)
class RigidTransform:
    """A rigid transform ``x -> R x + t`` (robot frame -> camera frame).

    Attributes
    ----------
    rotation : (3, 3) ndarray
        Proper rotation matrix R.
    translation : (3,) ndarray
        Translation t [m] (the robot-frame origin in camera coordinates).
    rms : float
        RMS registration residual [m] of the points it was fitted to (NaN if not fitted).
    """

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]
    rms: float = float("nan")

    def __post_init__(self) -> None:
        R = np.array(self.rotation, dtype=float).reshape(3, 3)
        t = np.array(self.translation, dtype=float).reshape(3)
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise ValueError("rotation and translation must be finite")
        if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-8 or np.linalg.det(R) < 0:
            raise ValueError("rotation must be a proper rotation matrix (R^T R = I, det R = +1)")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "rotation", R)
        object.__setattr__(self, "translation", t)

    @classmethod
    def identity(cls) -> RigidTransform:
        """The identity transform."""
        return cls(rotation=np.eye(3), translation=np.zeros(3))

    @classmethod
    def from_rotvec(cls, rotvec: ArrayLike, translation: ArrayLike) -> RigidTransform:
        """From a rotation vector [rad] and a translation [m]."""
        return cls(rotation=rotation_matrix(rotvec), translation=np.asarray(translation, float))

    @property
    def rotvec(self) -> NDArray[np.float64]:
        """(3,) rotation vector [rad]."""
        return rotation_vector(self.rotation)

    def apply(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map (k, 3) (or (3,)) robot-frame points [m] to the camera frame."""
        p = np.asarray(points, dtype=float)
        return p @ self.rotation.T + self.translation

    def inverse(self) -> RigidTransform:
        """The inverse transform (camera -> robot)."""
        return RigidTransform(rotation=self.rotation.T, translation=-self.rotation.T
                              @ self.translation)

    def compose(self, other: RigidTransform) -> RigidTransform:
        """``self o other``: x -> self(other(x))."""
        return RigidTransform(rotation=self.rotation @ other.rotation,
                              translation=self.rotation @ other.translation + self.translation)

    def perturbed(self, delta: ArrayLike) -> RigidTransform:
        """``(R Exp(dw), t + dt)`` for ``delta = (dt [m] (3), dw [rad] (3))``.

        The nuisance-parameter correction used by the calibration (rotation in the robot frame,
        translation in the camera frame).
        """
        d = np.asarray(delta, dtype=float).reshape(6)
        return RigidTransform(rotation=self.rotation @ rotation_matrix(d[3:]),
                              translation=self.translation + d[:3])


def register_points(source: ArrayLike, target: ArrayLike,
                    weights: ArrayLike | None = None) -> RigidTransform:
    """Least-squares rigid transform with ``target ~ R source + t`` (Arun et al. 1987).

    SVD of the cross-covariance ``H = sum w_k (p_k - p_bar)(q_k - q_bar)^T = U S V^T`` gives
    ``R = V diag(1, 1, det(V U^T)) U^T``; the ``det`` factor is the reflection fix (Arun's
    algorithm returns a reflection when ``det(V U^T) = -1``, e.g. for noisy planar data; flipping
    the axis of the smallest singular value gives the best proper rotation, Umeyama 1991).

    Parameters
    ----------
    source : (k, 3) array_like
        Points in the robot (reference) frame [m], k >= 3, not all collinear.
    target : (k, 3) array_like
        The same points measured in the camera frame [m].
    weights : (k,) array_like, optional
        Non-negative weights (default all 1).

    Returns
    -------
    RigidTransform
        With ``rms`` the weighted RMS distance [m] of the registered points.

    Raises
    ------
    RegistrationError
        Mismatched shapes, fewer than 3 points, non-finite values or collinear source points.
    """
    p = np.asarray(source, dtype=float)
    q = np.asarray(target, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or q.shape != p.shape:
        raise RegistrationError(f"source and target must both be (k, 3) arrays, got {p.shape} and "
                                f"{q.shape}")
    k = p.shape[0]
    if k < 3:
        raise RegistrationError(f"registration needs at least 3 point pairs, got {k}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise RegistrationError("registration points must be finite")
    w = np.ones(k) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if w.shape != (k,) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
        raise RegistrationError(f"weights must be {k} finite non-negative numbers, not all 0")
    w = w / w.sum()
    pc = w @ p
    qc = w @ q
    P = p - pc
    Q = q - qc
    sv = np.linalg.svd(P * np.sqrt(w)[:, None], compute_uv=False)
    scale = max(float(sv[0]), 1e-300)
    if sv[1] <= 1e-10 * scale:
        raise RegistrationError("registration source points are collinear (or coincident): the "
                                "rotation about their line is undetermined")
    H = (P * w[:, None]).T @ Q
    U, _S, Vt = np.linalg.svd(H)
    V = Vt.T
    d = np.sign(np.linalg.det(V @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])
    R = V @ D @ U.T
    t = qc - R @ pc
    res = q - (p @ R.T + t)
    rms = float(np.sqrt(w @ np.sum(res**2, axis=1)))
    return RigidTransform(rotation=R, translation=t, rms=rms)
