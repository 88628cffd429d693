"""Calibration of the stiffness parameters and the base frame to measured shapes (paper Section
5.3-5.4, Tables 3-5).

The camera observes the robot through an unknown rigid transform ``x_cam = R x + t`` of the robot
frame (origin at the exit ``s = 0``, tangent ``+z``). Its six nuisance parameters are a
correction ``(dt, dw)`` of an initial estimate ``(R0, t0)``: ``R = R0 Exp(dw)``, ``t = t0 + dt``.
The initial estimate comes from point-set registration (Arun et al. 1987,
:func:`calibration.registration.register_points`) of checkerboard-like registration points with
known robot-frame positions, or, without them, of the measured points against the nominal model.

The fit is bounded nonlinear least squares (``scipy.optimize.least_squares``, method "trf") of
the camera-frame coordinate residuals of all measured points. (The paper minimised the sum of the
Euclidean errors with ``fmincon``; least squares is the maximum-likelihood fit for Gaussian
measurement noise and gives a covariance; ``loss="soft_l1"`` is closer to the paper's choice.)

The physical state has history: with several stable equilibria (Section 4.3), the robot is on the
branch it was brought to. Rows of one configuration (same ``config`` label, or same translations)
are visited from the aligned rotations ``alpha = 0`` in increasing ``max_i |alpha_i|`` (the
paper's sweeps 0, 20, ..., 280 deg) or in file order (``order="file"``) with
:func:`solver.follow`, inside the objective, so the same branch is used for every parameter
value. Jacobians are central differences for the stiffness parameters (warm-started solves from
the current states, re-followed where a warm start leaves the branch) and for the frame (pure
geometry).

Units: SI throughout (lengths [m], angles [rad]).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from solver import Loads, Robot, SolveResult, follow, solve

from .measurements import Measurement, MeasurementSet, check_measurements, resolve_tube
from .parameters import (
    MODELS,
    CalibrationError,
    ParameterBounds,
    StiffnessParameters,
    expected_bounds,
    parameter_descriptions,
    parameter_names,
)
from .registration import RigidTransform, euler_xyz, register_points

__all__ = ["FittedParameter", "ErrorStats", "CalibrationResult", "Prediction", "predict",
           "calibrate", "calibrate_models", "state_points"]

#: Residual [m] given to a coordinate whose prediction failed (no equilibrium followed).
_PENALTY = 1.0


# ---------------------------------------------------------------------------------------------
def _hermite(s: NDArray, pos: NDArray, tan: NDArray, sq: float) -> NDArray[np.float64]:
    """Backbone point at arc length sq by cubic Hermite interpolation (unit-speed tangents)."""
    if sq <= s[0]:
        return pos[0] + (sq - s[0]) * tan[0]
    j = int(np.searchsorted(s, sq, side="right")) - 1
    j = min(max(j, 0), s.size - 2)
    h = float(s[j + 1] - s[j])
    if h <= 0.0:
        return pos[j].copy()
    u = (sq - s[j]) / h
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    return h00 * pos[j] + h10 * h * tan[j] + h01 * pos[j + 1] + h11 * h * tan[j + 1]


def state_points(state: SolveResult | None, tubes: NDArray, arcs: NDArray) -> NDArray[np.float64]:
    """(k, 3) robot-frame positions [m] of measured points on a solved state.

    ``tubes[k] >= 0``: that tube's tip; otherwise the backbone at arc length ``arcs[k]`` [m]
    (straight and coaxial on the axis behind the exit). NaN rows without a successful state.
    """
    out = np.full((tubes.size, 3), np.nan)
    if state is None or not state.success:
        return out
    tan = state.frames[:, :, 2]
    for k, (tb, sq) in enumerate(zip(tubes, arcs, strict=True)):
        if tb >= 0:
            out[k] = state.tube_tips[tb]
        elif sq <= 0.0:
            out[k] = (0.0, 0.0, sq)  # straight and coaxial behind the exit
        else:
            out[k] = _hermite(state.s, state.positions, tan, float(sq))
    return out


def _gravity_loads(gravity: Any) -> Loads | None:
    """The tubes' weight as solver loads (None: no gravity)."""
    if gravity is None:
        return None
    try:
        ld = Loads(gravity=gravity)
    except ValueError as exc:
        raise CalibrationError(f"gravity: {exc}") from None
    return None if ld.is_zero else ld


class _Engine:
    """Measurements bound to a robot: point tables, paths, state evaluation."""

    def __init__(self, robot: Robot, mset: MeasurementSet, model: str, *, order: str,
                 tol: float, max_angle_step: float, gravity: Any = None):
        if model not in MODELS:
            raise CalibrationError(f"model must be one of {MODELS}, got {model!r}")
        self.loads = _gravity_loads(gravity)
        if self.loads is not None and model != "torsion":
            raise CalibrationError(f"gravity is modelled by the torsion model only (the loaded "
                                   f"Cosserat statics), got model={model!r}")
        if order not in ("angle", "file"):
            raise CalibrationError(f"order must be 'angle' or 'file', got {order!r}")
        check_measurements(mset, robot)
        self.model, self.tol, self.max_angle_step = model, tol, max_angle_step
        self.mset = mset
        self.rows: tuple[Measurement, ...] = mset.rows
        pr, tb, sa, meas, labels = [], [], [], [], []
        for r, row in enumerate(self.rows):
            for p in row.points:
                pr.append(r)
                if p.spec.kind == "tip":
                    tb.append(resolve_tube(robot, p.spec.tube, row.where))  # type: ignore[arg-type]
                    sa.append(np.nan)
                else:
                    tb.append(-1)
                    sa.append(float(p.spec.s))  # type: ignore[arg-type]
                meas.append(p.position)
                labels.append(f"{row.where} {p.spec.label}")
        self.point_row = np.array(pr, dtype=int)
        self.point_tube = np.array(tb, dtype=int)
        self.point_s = np.array(sa, dtype=float)
        self.measured = np.array(meas, dtype=float)
        self.labels = tuple(labels)
        self.row_points = [np.flatnonzero(self.point_row == r) for r in range(len(self.rows))]
        # paths: rows of one configuration, visited from alpha = 0
        groups: dict[Any, list[int]] = {}
        for r, row in enumerate(self.rows):
            key = row.config if row.config else tuple(np.round(row.translations, 12))
            groups.setdefault(key, []).append(r)
        self.paths: list[list[int]] = []
        for idx in groups.values():
            if order == "angle":
                idx = sorted(idx, key=lambda r: float(np.max(np.abs(self.rows[r].rotations))))
            self.paths.append(idx)
        # tip statistics: the innermost tip if measured, else every tip
        tip0 = self.point_tube == 0
        self.is_tip = tip0 if tip0.any() else self.point_tube >= 0

    def _follow_path(self, robot: Robot, idx: list[int], states: list) -> str:
        rows = [self.rows[r] for r in idx]
        rot = [np.zeros(robot.n)] + [r.rotations for r in rows]
        tr = [rows[0].translations] + [r.translations for r in rows]
        fr = follow(robot, (np.array(rot), np.array(tr)), model=self.model, tol=self.tol,
                    max_angle_step=self.max_angle_step, loads=self.loads)
        for k, r in enumerate(idx):
            st = fr.states[k + 1] if k + 1 < len(fr.states) else None
            states[r] = st if (st is not None and st.success) else None
        return "" if fr.success else fr.message

    def follow_states(self, robot: Robot) -> tuple[list[SolveResult | None], list[str]]:
        """The followed state of every row (None where it could not be followed)."""
        states: list[SolveResult | None] = [None] * len(self.rows)
        msgs = []
        for idx in self.paths:
            m = self._follow_path(robot, idx, states)
            if m:
                msgs.append(f"config {self.rows[idx[0]].config or idx[0]!r}: {m}")
        return states, msgs

    def warm_states(self, robot: Robot, ref: Sequence[SolveResult | None]
                    ) -> list[SolveResult | None]:
        """States of a nearby robot by Newton from ``ref``'s distal angles; a path where a warm
        start fails or jumps (> 0.3 rad: left the branch) is followed again from alpha = 0."""
        states: list[SolveResult | None] = [None] * len(self.rows)
        for idx in self.paths:
            ok = True
            for r in idx:
                prev = ref[r]
                if prev is None:
                    ok = False
                    break
                row = self.rows[r]
                st = solve(robot, row.rotations, row.translations, model=self.model,
                           guess=prev if self.loads is not None else prev.distal_angles,
                           tol=self.tol, loads=self.loads)
                if not st.success or np.max(np.abs(st.distal_angles - prev.distal_angles)) > 0.3:
                    ok = False
                    break
                states[r] = st
            if not ok:
                self._follow_path(robot, idx, states)
        return states

    def robot_points(self, states: Sequence[SolveResult | None]) -> NDArray[np.float64]:
        """(P, 3) robot-frame positions of all measured points (NaN where no state)."""
        out = np.full((self.point_row.size, 3), np.nan)
        for r, ix in enumerate(self.row_points):
            out[ix] = state_points(states[r], self.point_tube[ix], self.point_s[ix])
        return out


def _resid(pred_cam: NDArray, measured: NDArray) -> NDArray[np.float64]:
    d = pred_cam - measured
    d[~np.isfinite(d)] = _PENALTY
    return d


# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class FittedParameter:
    """One calibrated parameter (a row of Table 3).

    Attributes
    ----------
    name : str
        ``c1``, ``c2``, ...
    description : str
    nominal, initial, value : float
        Data-sheet value, start of the fit, fitted value.
    lower, upper : float
        Bounds.
    std : float
        Standard error from the least-squares covariance (NaN if not fitted; approximate when
        the value sits on a bound).
    fitted : bool
    note : str
        Why it was not fitted ("fixed", "no effect in this model"), or "".
    """

    name: str
    description: str
    nominal: float
    initial: float
    value: float
    lower: float
    upper: float
    std: float
    fitted: bool
    note: str = ""

    @property
    def at_bound(self) -> str:
        """``"lower"``, ``"upper"`` or ``""``: whether the value sits on a bound (to 1e-6 of the
        range)."""
        tol = 1e-6 * (self.upper - self.lower)
        if not self.fitted:
            return ""
        if self.value <= self.lower + tol:
            return "lower"
        if self.value >= self.upper - tol:
            return "upper"
        return ""


@dataclass(frozen=True, kw_only=True)
class ErrorStats:
    """Statistics of Euclidean point errors [m]."""

    mean: float
    max: float
    rms: float
    count: int

    @classmethod
    def of(cls, errors: ArrayLike) -> ErrorStats:
        """From an array of errors [m]."""
        e = np.asarray(errors, dtype=float).reshape(-1)
        if e.size == 0:
            return cls(mean=float("nan"), max=float("nan"), rms=float("nan"), count=0)
        return cls(mean=float(e.mean()), max=float(e.max()), rms=float(np.sqrt(np.mean(e**2))),
                   count=int(e.size))


@dataclass(frozen=True, kw_only=True, eq=False)
class CalibrationResult:
    """Outcome of :func:`calibrate` for one model.

    Attributes
    ----------
    model : str
    parameters : tuple of FittedParameter
        c1 .. c{2n-1} (Table 3).
    fitted, nominal : StiffnessParameters
    robot : Robot
        The calibrated robot (innermost tube's E nominal).
    frame, initial_frame : RigidTransform
        Fitted and initial camera <- robot transforms.
    frame_fitted : bool
    frame_std : (6,) ndarray
        Standard errors of the frame correction (dt [m], dw [rad]); NaN if not fitted.
    labels : tuple of str
        One per measured point (``rows[3] tip:0``).
    point_rows : (P,) int
        Row index of each point.
    is_tip : (P,) bool
        The points entering the tip statistics (innermost tips, else all tips).
    measured, predicted_before, predicted : (P, 3) ndarray
        Camera-frame points [m]: measured, with nominal parameters and the initial frame, and
        calibrated.
    tip_before, tip_after, points_before, points_after : ErrorStats
        Euclidean errors [m] of the tip points and of all points (Tables 4 and 5 are the tips).
    covariance : (p, p) ndarray
        Covariance of the free parameters (``free`` order), sigma^2 (J^T J)^+ with sigma^2 from
        the residuals.
    free : tuple of str
        Names of the free parameters (``c*`` then ``dt_x, dt_y, dt_z, dw_x, dw_y, dw_z``).
    sigma : float
        Estimated measurement noise per coordinate [m]: sqrt(sum r^2 / (3P - p)).
    cost : float
        0.5 sum r^2 [m^2] at the solution.
    nfev, njev, status : int
    message : str
    success : bool
    seconds : float
    warnings : tuple of str
    """

    model: str
    parameters: tuple[FittedParameter, ...]
    fitted: StiffnessParameters
    nominal: StiffnessParameters
    robot: Robot
    frame: RigidTransform
    initial_frame: RigidTransform
    frame_fitted: bool
    frame_std: NDArray[np.float64]
    labels: tuple[str, ...]
    point_rows: NDArray[np.int64]
    is_tip: NDArray[np.bool_]
    measured: NDArray[np.float64]
    predicted_before: NDArray[np.float64]
    predicted: NDArray[np.float64]
    tip_before: ErrorStats
    tip_after: ErrorStats
    points_before: ErrorStats
    points_after: ErrorStats
    covariance: NDArray[np.float64]
    free: tuple[str, ...]
    sigma: float
    cost: float
    nfev: int
    njev: int
    status: int
    message: str
    success: bool
    seconds: float
    warnings: tuple[str, ...] = ()

    @property
    def errors_before(self) -> NDArray[np.float64]:
        """(P,) point errors [m] before calibration."""
        return np.linalg.norm(self.predicted_before - self.measured, axis=1)

    @property
    def errors(self) -> NDArray[np.float64]:
        """(P,) point errors [m] after calibration."""
        return np.linalg.norm(self.predicted - self.measured, axis=1)

    @property
    def residuals(self) -> NDArray[np.float64]:
        """(P, 3) predicted - measured [m] after calibration."""
        return self.predicted - self.measured

    @property
    def frame_change(self) -> tuple[float, NDArray[np.float64]]:
        """(|t - t0| [m], X-Y-Z Euler angles of R0^T R [rad]): how far the calibration moved the
        base frame from its initial estimate (the paper: 0.5 mm, (0.9, 0.3, 4.0) deg)."""
        dt = float(np.linalg.norm(self.frame.translation - self.initial_frame.translation))
        return dt, euler_xyz(self.initial_frame.rotation.T @ self.frame.rotation)

    def parameter(self, name: str) -> FittedParameter:
        """The :class:`FittedParameter` called ``name``."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(f"no parameter {name!r}; have {[p.name for p in self.parameters]}")


@dataclass(frozen=True, kw_only=True, eq=False)
class Prediction:
    """Model predictions for a measurement set.

    Attributes
    ----------
    states : tuple of SolveResult or None
        Followed state of each row (None where it failed).
    points : (P, 3) ndarray
        Predicted camera-frame points [m] (same order as the measured points).
    backbones : tuple of (m, 3) ndarray
        Camera-frame backbone of each row [m] (empty where failed).
    messages : tuple of str
        Follow failures.
    """

    states: tuple[SolveResult | None, ...]
    points: NDArray[np.float64]
    backbones: tuple[NDArray[np.float64], ...]
    messages: tuple[str, ...] = ()


def predict(measurements: MeasurementSet, robot: Robot, *, model: str = "torsion",
            frame: RigidTransform | None = None, order: str = "angle", tol: float = 1e-12,
            max_angle_step: float = 0.05, gravity: ArrayLike | None = None) -> Prediction:
    """Predicted camera-frame points and backbones of ``robot`` at the measured actuations.

    Each configuration is followed from alpha = 0 (see the module docstring); ``frame`` maps
    robot-frame points to the camera (default identity); ``gravity`` as in :func:`calibrate`.
    """
    eng = _Engine(robot, measurements, model, order=order, tol=tol,
                  max_angle_step=max_angle_step, gravity=gravity)
    frame = frame or RigidTransform.identity()
    states, msgs = eng.follow_states(robot)
    pts = frame.apply(eng.robot_points(states))
    bbs = tuple(frame.apply(st.positions) if st is not None else np.zeros((0, 3))
                for st in states)
    return Prediction(states=tuple(states), points=pts, backbones=bbs, messages=tuple(msgs))


# ---------------------------------------------------------------------------------------------
_FRAME_NAMES = ("dt_x", "dt_y", "dt_z", "dw_x", "dw_y", "dw_z")


class _Fit:
    """Objective and Jacobian of one calibration (cached on the stiffness parameters)."""

    def __init__(self, eng: _Engine, robot: Robot, phys0: NDArray, free_phys: NDArray,
                 lower: NDArray, upper: NDArray, frame0: RigidTransform, fit_frame: bool,
                 progress: Callable[[str], None] | None, label: str):
        self.eng, self.robot, self.phys0 = eng, robot, phys0.copy()
        self.free_phys = free_phys
        self.lower, self.upper = lower, upper
        self.frame0, self.fit_frame = frame0, fit_frame
        self.progress, self.label = progress, label
        self.cache: dict[bytes, tuple[list, NDArray]] = {}
        self.order: list[bytes] = []
        self.nfev = 0
        self.best = math.inf

    def split(self, x: NDArray) -> tuple[NDArray, NDArray]:
        phys = self.phys0.copy()
        k = int(self.free_phys.sum())
        phys[self.free_phys] = x[:k]
        delta = x[k:] if self.fit_frame else np.zeros(6)
        return phys, delta

    def robot_at(self, phys: NDArray) -> Robot:
        return StiffnessParameters.from_vector(phys, self.robot.n).apply(self.robot)

    def _store(self, key: bytes, value: tuple[list, NDArray]) -> None:
        self.cache[key] = value
        self.order.append(key)
        while len(self.order) > 8:
            self.cache.pop(self.order.pop(0), None)

    def at(self, phys: NDArray) -> tuple[list, NDArray]:
        key = np.asarray(phys, float).tobytes()
        if key not in self.cache:
            try:
                states, _ = self.eng.follow_states(self.robot_at(phys))
            except ValueError:
                states = [None] * len(self.eng.rows)
            self._store(key, (states, self.eng.robot_points(states)))
        return self.cache[key]

    def frame(self, delta: NDArray) -> RigidTransform:
        return self.frame0.perturbed(delta)

    def fun(self, x: NDArray) -> NDArray[np.float64]:
        phys, delta = self.split(x)
        _, pts = self.at(phys)
        r = _resid(self.frame(delta).apply(pts), self.eng.measured).ravel()
        self.nfev += 1
        cost = 0.5 * float(r @ r)
        if self.progress is not None:
            mark = " *" if cost < self.best else ""
            rms = math.sqrt(2 * cost / r.size) * 1e3
            vals = ", ".join(f"{v:.4f}" for v in phys)
            self.progress(f"[{self.label}] evaluation {self.nfev}: rms residual {rms:.4f} mm, "
                          f"c = ({vals}){mark}")
        self.best = min(self.best, cost)
        return r

    def jac(self, x: NDArray) -> NDArray[np.float64]:
        phys, delta = self.split(x)
        states, pts = self.at(phys)
        frame = self.frame(delta)
        base = frame.apply(pts)
        cols = []
        for j in (int(v) for v in np.flatnonzero(self.free_phys)):
            h = 1e-5
            hp = min(h, self.upper[j] - phys[j])
            hm = min(h, phys[j] - self.lower[j])
            if hp < 0.5 * h:  # at/near the upper bound: one-sided inward
                hp, hm = 0.0, h
            elif hm < 0.5 * h:
                hp, hm = h, 0.0
            else:
                hp = hm = h
            sides = []
            for step in (hp, -hm):
                if step == 0.0:
                    sides.append(pts)
                    continue
                p2 = phys.copy()
                p2[j] += step
                try:
                    st = self.eng.warm_states(self.robot_at(p2), states)
                except ValueError:
                    st = [None] * len(self.eng.rows)
                sides.append(self.eng.robot_points(st))
            d = (frame.apply(sides[0]) - frame.apply(sides[1])) / (hp + hm)
            d[~np.isfinite(d)] = 0.0
            cols.append(d.ravel())
        if self.fit_frame:
            for j in range(6):
                h = 1e-6
                e = np.zeros(6)
                e[j] = h
                d = (self.frame(delta + e).apply(pts) - self.frame(delta - e).apply(pts)) / (2 * h)
                d[~np.isfinite(d)] = 0.0
                cols.append(d.ravel())
        J = np.stack(cols, axis=1) if cols else np.zeros((base.size, 0))
        return J


def _initial_frame(spec: Any, mset: MeasurementSet, eng: _Engine, pts_nominal: NDArray
                   ) -> tuple[RigidTransform, str]:
    if isinstance(spec, RigidTransform):
        return spec, "given"
    if spec == "auto":
        spec = "registration" if mset.registration is not None else "nominal"
    if spec == "registration":
        if mset.registration is None:
            raise CalibrationError("initial_frame='registration' needs registration points in the "
                                   "measurement set (reference and camera positions)")
        reg = mset.registration
        return (register_points(reg.reference, reg.camera),
                f"Arun registration of {len(reg.reference)} reference points")
    if spec == "nominal":
        ok = np.all(np.isfinite(pts_nominal), axis=1)
        return (register_points(pts_nominal[ok], eng.measured[ok]),
                f"Arun registration of the nominal model's {int(ok.sum())} predicted points to "
                "the measured ones")
    raise CalibrationError(f"initial_frame must be 'auto', 'registration', 'nominal' or a "
                           f"RigidTransform, got {spec!r}")


def calibrate(measurements: MeasurementSet, robot: Robot, *, model: str = "torsion",
              bounds: ParameterBounds | None = None,
              initial: StiffnessParameters | None = None,
              initial_frame: RigidTransform | str = "auto", fit_frame: bool = True,
              fixed: Iterable[str] = (), loss: str = "linear", f_scale: float = 1e-3,
              max_nfev: int = 60, tol: float = 1e-12, order: str = "angle",
              max_angle_step: float = 0.05, gravity: ArrayLike | None = None,
              progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Calibrate the stiffness parameters (and base frame) of one model to measured points.

    Parameters
    ----------
    measurements : MeasurementSet
        Camera-frame points [m] at actuations (see :mod:`calibration.measurements`).
    robot : Robot
        Nominal robot (geometry, precurvatures and nominal stiffnesses).
    model : {"bending", "transmission", "torsion"}
        Bending-only (Sears and Dupont 2006), transmissional torsion (Webster et al. 2009) or the
        full torsion model of Section 4; each is calibrated separately (Table 5).
    bounds : ParameterBounds, optional
        Default :func:`expected_bounds` of ``robot``.
    initial : StiffnessParameters, optional
        Start of the fit (default the nominal parameters, clipped into the bounds); also the
        "before" parameters of the error statistics.
    initial_frame : "auto", "registration", "nominal" or RigidTransform
        Initial camera <- robot frame: Arun registration of the set's registration points
        ("registration"), of the nominal predictions to the measured points ("nominal"), a given
        transform, or "auto" (registration points if present, else nominal).
    fit_frame : bool
        Fit the six nuisance parameters of the frame (default True).
    fixed : iterable of str
        Parameter names (``c1`` ...) held at their initial value. Parameters without any effect
        on the predictions (the Poisson ratios in the bending-only model) are held automatically.
    loss, f_scale : str, float
        Passed to ``scipy.optimize.least_squares`` (``f_scale`` [m]).
    max_nfev : int
        Objective evaluation limit.
    tol : float
        Newton tolerance of the solves [rad]; also sets the least-squares tolerances.
    order : {"angle", "file"}
        Order of the rows of a configuration along its actuation path.
    max_angle_step : float
        Largest rotation substep [rad] when following a path.
    gravity : (3,) array_like, optional
        Gravitational acceleration in the robot (base) frame [m/s^2], e.g. (0, -9.81, 0): the
        tubes' weight (``Tube.density``) is modelled (torsion model only; :class:`solver.Loads`).
        The shape then depends on the absolute stiffness, not only on the dimensionless
        parameters: the innermost tube's ``E`` stays nominal (:meth:`StiffnessParameters.apply`),
        so its error becomes a bias of the fit. Default None: no gravity.
    progress : callable, optional
        Called with a one-line message at every objective evaluation.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    solver.ActuationError
        An actuation outside the robot's limits (naming the row).
    MeasurementError
        Points that do not match the robot (tube index, arc length; naming the row).
    CalibrationError
        Too few points for the free parameters, collinear points, bad bounds, or no followed
        equilibrium at the initial parameters.
    """
    t_start = time.perf_counter()
    eng = _Engine(robot, measurements, model, order=order, tol=tol,
                  max_angle_step=max_angle_step, gravity=gravity)
    setup = _setup(robot, bounds, initial, fixed)
    states0, pts0 = _initial_states(eng, robot, setup, model)
    frame0, frame_how = _initial_frame(initial_frame, measurements, eng, pts0)
    free_phys, notes = _identifiable(eng, robot, setup, frame0, states0, pts0, model)
    _check_determined(eng, setup.names, free_phys, fit_frame)
    fit = _Fit(eng, robot, setup.phys0, free_phys, setup.lower, setup.upper, frame0, fit_frame,
               progress, model)
    fit._store(setup.phys0.tobytes(), (states0, pts0))
    free_names = tuple([nm for k, nm in enumerate(setup.names) if free_phys[k]]
                       + (list(_FRAME_NAMES) if fit_frame else []))
    if progress is not None and free_names:
        progress(f"[{model}] fitting {len(free_names)} parameters ({', '.join(free_names)}) "
                 f"to {eng.measured.shape[0]} points in {len(eng.rows)} rows; initial frame: "
                 f"{frame_how}")
    ls = _least_squares(fit, setup, free_phys, fit_frame, loss=loss, f_scale=f_scale,
                        max_nfev=max_nfev, tol=tol)
    before = _resid(frame0.apply(pts0), eng.measured) + eng.measured
    return _result(eng, robot, setup, fit, ls, free_phys, free_names, notes, before, model,
                   progress, time.perf_counter() - t_start)


@dataclass(frozen=True, eq=False)
class _Setup:
    """Parameter names, bounds, nominal and (clipped) initial parameters of one calibration."""

    names: tuple[str, ...]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    nominal: StiffnessParameters
    phys0: NDArray[np.float64]
    fixed: frozenset[str]
    warnings: tuple[str, ...]


def _setup(robot: Robot, bounds: ParameterBounds | None, initial: StiffnessParameters | None,
           fixed: Iterable[str]) -> _Setup:
    """Check bounds, initial parameters and fixed names against the robot."""
    n = robot.n
    names = parameter_names(n)
    bounds = bounds or expected_bounds(robot)
    if bounds.n != n:
        raise CalibrationError(f"bounds are for {bounds.n} tubes, the robot has {n}")
    lower, upper = np.array(bounds.lower), np.array(bounds.upper)
    nominal = StiffnessParameters.from_robot(robot)
    start = initial or nominal
    if start.n != n:
        raise CalibrationError(f"initial parameters are for {start.n} tubes, the robot has {n}")
    phys0 = np.clip(start.vector(), lower, upper)
    warnings = []
    if not np.allclose(phys0, start.vector()):
        warnings.append("initial parameters clipped into the bounds: " + ", ".join(
            f"{names[k]} {start.vector()[k]:.4g} -> {phys0[k]:.4g}"
            for k in np.flatnonzero(~np.isclose(phys0, start.vector()))))
    fixed_set = frozenset(fixed)
    unknown = fixed_set - set(names)
    if unknown:
        raise CalibrationError(f"unknown parameter name(s) in fixed: {sorted(unknown)}; names "
                               f"are {list(names)}")
    return _Setup(names=names, lower=lower, upper=upper, nominal=nominal, phys0=phys0,
                  fixed=fixed_set, warnings=tuple(warnings))


def _initial_states(eng: _Engine, robot: Robot, setup: _Setup, model: str
                    ) -> tuple[list[SolveResult | None], NDArray[np.float64]]:
    """Followed states and robot-frame points with the initial parameters."""
    robot0 = StiffnessParameters.from_vector(setup.phys0, robot.n).apply(robot)
    states0, msgs = eng.follow_states(robot0)
    if msgs:
        raise CalibrationError(f"no equilibrium could be followed with the initial parameters "
                               f"({model} model): " + "; ".join(msgs))
    return states0, eng.robot_points(states0)


def _identifiable(eng: _Engine, robot: Robot, setup: _Setup, frame0: RigidTransform,
                  states0: list[SolveResult | None], pts0: NDArray, model: str
                  ) -> tuple[NDArray[np.bool_], dict[str, str]]:
    """The free parameters: not fixed, and moving some point by >= 1 nm over their range (the
    Poisson ratios have no effect in the bending-only model). Returns the mask and the reason
    each held parameter is held."""
    names = setup.names
    free_phys = np.array([nm not in setup.fixed for nm in names])
    probe = _Fit(eng, robot, setup.phys0, np.ones(len(names), bool), setup.lower, setup.upper,
                 frame0, False, None, model)
    probe._store(setup.phys0.tobytes(), (states0, pts0))
    J0 = probe.jac(setup.phys0)
    effect = np.max(np.abs(J0), axis=0) * (setup.upper - setup.lower)  # [m] over the range
    notes = {nm: "fixed" for nm in setup.fixed}
    for k, nm in enumerate(names):
        if free_phys[k] and effect[k] < 1e-9:
            free_phys[k] = False
            notes[nm] = "no effect in this model"
    return free_phys, notes


def _check_determined(eng: _Engine, names: Sequence[str], free_phys: NDArray[np.bool_],
                      fit_frame: bool) -> None:
    """Enough coordinates for the free parameters, and points that fix a frame."""
    n_free = int(free_phys.sum()) + (6 if fit_frame else 0)
    n_res = 3 * eng.measured.shape[0]
    free_list = [nm for k, nm in enumerate(names) if free_phys[k]] + (["6 frame"] if fit_frame
                                                                       else [])
    if n_res < n_free:
        raise CalibrationError(
            f"too few measured points: {eng.measured.shape[0]} points give {n_res} coordinates, "
            f"fewer than the {n_free} free parameters "
            f"({', '.join(free_list)})")
    if fit_frame:
        c = eng.measured - eng.measured.mean(axis=0)
        sv = np.linalg.svd(c, compute_uv=False)
        if sv.size < 2 or sv[1] <= 1e-9 * max(sv[0], 1e-300):
            raise CalibrationError("the measured points are collinear: they cannot determine the "
                                   "base frame (fit_frame=False, or measure more points)")


@dataclass(frozen=True, eq=False)
class _Solution:
    """What ``scipy.optimize.least_squares`` returned (or the start, with nothing to fit)."""

    x: NDArray[np.float64]
    status: int
    message: str
    success: bool
    nfev: int
    njev: int


def _least_squares(fit: _Fit, setup: _Setup, free_phys: NDArray[np.bool_], fit_frame: bool, *,
                   loss: str, f_scale: float, max_nfev: int, tol: float) -> _Solution:
    """Bounded trust-region least squares from the initial parameters and a zero frame
    correction; scales: a quarter of each parameter range, 1 mm and 0.01 rad for the frame."""
    nf = 6 if fit_frame else 0
    lower, upper = setup.lower, setup.upper
    x0 = np.concatenate([setup.phys0[free_phys], np.zeros(nf)])
    if not x0.size:
        return _Solution(x=x0, status=0, message="nothing to fit", success=True, nfev=0, njev=0)
    lb = np.concatenate([lower[free_phys], np.full(nf, -np.inf)])
    ub = np.concatenate([upper[free_phys], np.full(nf, np.inf)])
    xs = np.concatenate([0.25 * (upper - lower)[free_phys], np.array([1e-3] * 3 + [1e-2] * 3)[:nf]])
    sol = least_squares(fit.fun, x0, jac=fit.jac, bounds=(lb, ub), method="trf",
                        x_scale=xs, loss=loss, f_scale=f_scale, max_nfev=max_nfev,
                        ftol=max(tol, 1e-15), xtol=max(tol, 1e-15), gtol=max(tol, 1e-15))
    return _Solution(x=sol.x, status=int(sol.status), message=str(sol.message),
                     success=bool(sol.success), nfev=int(sol.nfev), njev=int(sol.njev or 0))


def _result(eng: _Engine, robot: Robot, setup: _Setup, fit: _Fit, ls: _Solution,
            free_phys: NDArray[np.bool_], free_names: tuple[str, ...], notes: dict[str, str],
            before: NDArray, model: str, progress: Callable[[str], None] | None,
            seconds: float) -> CalibrationResult:
    """Errors, covariance (sigma^2 (J^T J)^+, sigma^2 from the residuals) and the result."""
    names, x = setup.names, ls.x
    phys, delta = fit.split(x)
    states, pts = fit.at(phys)
    frame = fit.frame(delta)
    pred = frame.apply(pts)
    r = _resid(pred, eng.measured)
    n_res = 3 * eng.measured.shape[0]
    J = fit.jac(x) if x.size else np.zeros((n_res, 0))
    s2 = float(np.sum(r**2)) / max(n_res - x.size, 1)
    cov = s2 * np.linalg.pinv(J.T @ J) if x.size else np.zeros((0, 0))
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if x.size else np.zeros(0)
    std_phys = np.full(len(names), np.nan)
    std_phys[free_phys] = std[: int(free_phys.sum())]
    frame_std = std[int(free_phys.sum()):] if fit.fit_frame else np.full(6, np.nan)
    warnings = list(setup.warnings)
    if any(st is None for st in states):
        warnings.append("some rows could not be followed at the fitted parameters")
    descr = parameter_descriptions(robot)
    nom = setup.nominal.vector()
    params = tuple(FittedParameter(
        name=nm, description=descr[k], nominal=float(nom[k]), initial=float(setup.phys0[k]),
        value=float(phys[k]), lower=float(setup.lower[k]), upper=float(setup.upper[k]),
        std=float(std_phys[k]), fitted=bool(free_phys[k]), note=notes.get(nm, ""))
        for k, nm in enumerate(names))
    fitted = StiffnessParameters.from_vector(phys, robot.n)
    e_before = np.linalg.norm(before - eng.measured, axis=1)
    e_after = np.linalg.norm(pred - eng.measured, axis=1)
    for p in params:
        if p.at_bound:
            warnings.append(f"{p.name} sits on its {p.at_bound} bound ({p.value:.4g})")
    if progress is not None:
        progress(f"[{model}] done: {ls.message} ({ls.nfev} evaluations); tip error mean "
                 f"{e_before[eng.is_tip].mean() * 1e3:.3f} -> "
                 f"{e_after[eng.is_tip].mean() * 1e3:.3f} mm")
    return CalibrationResult(
        model=model, parameters=params, fitted=fitted, nominal=setup.nominal,
        robot=fitted.apply(robot), frame=frame, initial_frame=fit.frame0,
        frame_fitted=fit.fit_frame, frame_std=np.asarray(frame_std, float), labels=eng.labels,
        point_rows=eng.point_row, is_tip=eng.is_tip, measured=eng.measured,
        predicted_before=before, predicted=pred,
        tip_before=ErrorStats.of(e_before[eng.is_tip]),
        tip_after=ErrorStats.of(e_after[eng.is_tip]),
        points_before=ErrorStats.of(e_before), points_after=ErrorStats.of(e_after),
        covariance=cov, free=free_names, sigma=math.sqrt(s2), cost=0.5 * float(np.sum(r**2)),
        nfev=ls.nfev, njev=ls.njev, status=ls.status, message=ls.message, success=ls.success,
        seconds=seconds, warnings=tuple(warnings))


def calibrate_models(measurements: MeasurementSet, robot: Robot, *,
                     models: Sequence[str] = MODELS, **kwargs: Any) -> dict[str, CalibrationResult]:
    """:func:`calibrate` each model separately (Table 5); keyword arguments are passed on."""
    return {m: calibrate(measurements, robot, model=m, **kwargs) for m in models}


