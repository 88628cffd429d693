"""Calibration of the dimensionless stiffness parameters and the base frame to measured shapes.

Paper Section 5.3-5.4 (eq. 48, Tables 3-5): the equilibrium shape of a concentric-tube robot
without external load depends on the tubes' stiffnesses only through ratios. Scaling every
``E_i I_i`` and ``G_i J_i`` by one factor scales the elastic energy (eq. 6 and the transmission
terms of eq. 46) by that factor and leaves its minimisers, the shapes, unchanged. With
``J_i = 2 I_i`` and ``G_i = E_i / (2 (1 + nu_i))``, ``G_i J_i = E_i I_i / (1 + nu_i)``, so the
shape is a function of

* the Poisson ratios ``nu_i`` (the paper's ``c1 = nu_1``, ``c2 = nu_2``), and
* the bending-stiffness fractions ``f_i = E_i I_i / sum_j E_j I_j`` (the paper's
  ``c3 = E_1 I_1 / (E_1 I_1 + E_2 I_2) = f_1``; ``n - 1`` of them are free, they sum to 1).

For ``n`` tubes the parameter vector is ``(c_1 .. c_n) = (nu_1 .. nu_n)`` followed by
``(c_{n+1} .. c_{2n-1}) = (f_1 .. f_{n-1})`` (paper numbering from 1; tube 1 = innermost = solver
tube 0). :meth:`StiffnessParameters.apply` turns them into a robot keeping the innermost tube's
``E`` nominal (any other choice gives the same shapes).

The camera observes the robot through an unknown rigid transform ``x_cam = R x + t`` of the robot
frame (origin at the exit ``s = 0``, tangent ``+z``). Its six nuisance parameters are a
correction ``(dt, dw)`` of an initial estimate ``(R0, t0)``: ``R = R0 Exp(dw)``, ``t = t0 + dt``.
The initial estimate comes from point-set registration (Arun et al. 1987,
:func:`solver.registration.register_points`) of checkerboard-like registration points with known
robot-frame positions, or, without them, of the measured points against the nominal model.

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

Units: SI throughout (lengths [m], angles [rad]); tables print mm and degrees.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.stats import chi

from .continuation import follow
from .measurements import (
    MeasuredPoint,
    Measurement,
    MeasurementSet,
    PointSpec,
    RegistrationPoints,
    check_measurements,
    parse_point,
    resolve_tube,
)
from .registration import RigidTransform, euler_xyz, register_points
from .solve import SolveResult, solve
from .tubes import Robot

__all__ = [
    "MODELS", "PAPER_INPUT_ANGLES_DEG", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_TABLE5",
    "PAPER_FRAME_CHANGE", "CalibrationError", "StiffnessParameters", "ParameterBounds",
    "paper_bounds", "expected_bounds", "FittedParameter", "ErrorStats", "CalibrationResult",
    "Prediction", "predict", "calibrate", "calibrate_models", "SyntheticExperiment",
    "paper_configs", "noise_sigma_for_worst_case", "synthetic_experiment", "truth_from_metadata",
    "parameter_table", "error_table", "frame_table", "report_markdown",
]

MODELS = ("bending", "transmission", "torsion")
DEG = math.pi / 180.0
MM = 1e-3

#: Section 5.2 input angles x [deg] (theta0 = x; rotations = [-x, 0]) of the two translations.
PAPER_INPUT_ANGLES_DEG: dict[str, tuple[float, ...]] = {
    "full": tuple(float(a) for a in range(0, 281, 20)),
    "partial": tuple(float(a) for a in range(0, 201, 20)),
}
#: Table 3: nominal and calibrated (c1, c2, c3) of the prototype (model of Section 4).
PAPER_TABLE3 = {"nominal": (0.350, 0.350, 0.287), "calibrated": (0.451, 0.449, 0.341)}
#: Table 4 / Table 5: (mean, max) tip error [mm] with nominal / calibrated parameters.
PAPER_TABLE4 = {"bending": (24.8, 54.3), "transmission": (10.1, 22.1), "torsion": (4.7, 12.7)}
PAPER_TABLE5 = {"bending": (13.6, 31.5), "transmission": (3.0, 8.8), "torsion": (2.5, 7.1)}
#: Section 5.3: base-frame change during calibration, (translation [m], X-Y-Z Euler [rad]).
PAPER_FRAME_CHANGE = (0.5 * MM, (0.9 * DEG, 0.3 * DEG, 4.0 * DEG))

#: Residual [m] given to a coordinate whose prediction failed (no equilibrium followed).
_PENALTY = 1.0


class CalibrationError(ValueError):
    """A calibration that cannot be set up or run (too few points, bad bounds, no equilibrium at
    the initial parameters, ...)."""


# ---------------------------------------------------------------------------------------------
def parameter_names(n: int) -> tuple[str, ...]:
    """``("c1", ..., "c{2n-1}")``: n Poisson ratios, then n - 1 stiffness fractions."""
    return tuple(f"c{k + 1}" for k in range(2 * n - 1))


def parameter_descriptions(robot: Robot) -> tuple[str, ...]:
    """Human-readable meaning of each parameter of ``robot``."""
    n = robot.n
    names = [t.name or f"tube {i}" for i, t in enumerate(robot.tubes)]
    out = [f"nu_{i + 1}: Poisson ratio of {names[i]}" for i in range(n)]
    if n == 2:
        out.append("E1I1 / (E1I1 + E2I2) (eq. 48)")
    else:
        out += [f"f_{i + 1} = E{i + 1}I{i + 1} / sum EjIj ({names[i]})" for i in range(n - 1)]
    return tuple(out)


@dataclass(frozen=True, kw_only=True)
class StiffnessParameters:
    """The dimensionless parameters the shape depends on (eq. 48 generalised to n tubes).

    Parameters
    ----------
    poisson : tuple of float
        Poisson ratio nu_i of each tube (innermost first), in (-1, 0.5].
    fractions : tuple of float
        Bending-stiffness fractions f_i = E_i I_i / sum_j E_j I_j, each in (0, 1), summing to 1.
    """

    poisson: tuple[float, ...]
    fractions: tuple[float, ...]

    def __post_init__(self) -> None:
        nu = tuple(float(v) for v in self.poisson)
        f = tuple(float(v) for v in self.fractions)
        if len(nu) != len(f) or not nu:
            raise ValueError(f"need one Poisson ratio and one stiffness fraction per tube, got "
                             f"{len(nu)} and {len(f)}")
        for i, v in enumerate(nu):
            if not (math.isfinite(v) and -1.0 < v <= 0.5):
                raise ValueError(f"poisson[{i}] must lie in (-1, 0.5], got {v!r}")
        for i, v in enumerate(f):
            if not (math.isfinite(v) and 0.0 < v < 1.0 + 1e-12) and len(f) > 1:
                raise ValueError(f"fractions[{i}] must lie in (0, 1), got {v!r}")
        if abs(sum(f) - 1.0) > 1e-9:
            raise ValueError(f"stiffness fractions must sum to 1, got {sum(f)!r}")
        object.__setattr__(self, "poisson", nu)
        object.__setattr__(self, "fractions", f)

    @property
    def n(self) -> int:
        """Number of tubes."""
        return len(self.poisson)

    def vector(self) -> NDArray[np.float64]:
        """(2n-1,) ``(nu_1 .. nu_n, f_1 .. f_{n-1})`` = ``(c1, c2, ...)``."""
        return np.array(self.poisson + self.fractions[:-1], dtype=float)

    @classmethod
    def from_vector(cls, v: ArrayLike, n: int) -> StiffnessParameters:
        """Inverse of :meth:`vector` for ``n`` tubes."""
        x = np.asarray(v, dtype=float).reshape(-1)
        if x.size != 2 * n - 1:
            raise ValueError(f"need {2 * n - 1} parameters for {n} tubes, got {x.size}")
        f = list(x[n:]) + [1.0 - float(np.sum(x[n:]))]
        if f[-1] <= 0.0:
            raise ValueError(f"stiffness fractions {list(x[n:])} sum to >= 1")
        return cls(poisson=tuple(x[:n]), fractions=tuple(f))

    @classmethod
    def from_robot(cls, robot: Robot) -> StiffnessParameters:
        """The nominal parameters of ``robot``: nu_i = E_i / (2 G_i) - 1, f_i from E_i I_i."""
        ei = robot.bending_stiffness
        return cls(poisson=tuple(t.poisson for t in robot.tubes),
                   fractions=tuple(ei / ei.sum()))

    def apply(self, robot: Robot) -> Robot:
        """``robot`` with these parameters (innermost tube's E kept; other E_i from f_i).

        ``E_i = f_i (E_1 I_1 / f_1) / I_i`` and ``G_i = E_i / (2 (1 + nu_i))``.
        """
        if self.n != robot.n:
            raise ValueError(f"{self.n} tube parameters for a robot with {robot.n} tubes")
        t0 = robot.tubes[0]
        total = t0.bending_stiffness / self.fractions[0]
        tubes = []
        for i, t in enumerate(robot.tubes):
            e = t0.youngs_modulus if i == 0 else self.fractions[i] * total / t.second_moment
            tubes.append(t.with_(youngs_modulus=float(e), poisson_ratio=self.poisson[i]))
        return Robot(tuple(tubes), name=robot.name)

    def as_dict(self) -> dict[str, float]:
        """``{"c1": ..., ...}``."""
        return dict(zip(parameter_names(self.n), (float(v) for v in self.vector()), strict=True))


@dataclass(frozen=True, kw_only=True)
class ParameterBounds:
    """Box bounds on ``(c1 .. c{2n-1})`` (Poisson ratios, then stiffness fractions).

    Parameters
    ----------
    lower, upper : tuple of float
        2n - 1 bounds each, ``lower < upper``; Poisson ratios within (-1, 0.5], fractions within
        (0, 1), and the free fractions' upper bounds summing to < 1 (so every point of the box is
        a valid robot).
    source : str
        Where the bounds come from (printed in reports).
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]
    source: str = ""

    def __post_init__(self) -> None:
        lo = tuple(float(v) for v in self.lower)
        hi = tuple(float(v) for v in self.upper)
        if len(lo) != len(hi) or len(lo) % 2 == 0:
            raise CalibrationError(f"bounds need 2n - 1 lower and upper values, got {len(lo)} and "
                                   f"{len(hi)}")
        n = (len(lo) + 1) // 2
        names = parameter_names(n)
        for k in range(len(lo)):
            if not (math.isfinite(lo[k]) and math.isfinite(hi[k]) and lo[k] < hi[k]):
                raise CalibrationError(f"bounds of {names[k]}: need finite lower < upper, got "
                                       f"[{lo[k]!r}, {hi[k]!r}]")
            if k < n and not (-1.0 < lo[k] and hi[k] <= 0.5):
                raise CalibrationError(f"bounds of {names[k]} (a Poisson ratio) must lie in "
                                       f"(-1, 0.5], got [{lo[k]!r}, {hi[k]!r}]")
            if k >= n and not (0.0 < lo[k] and hi[k] < 1.0):
                raise CalibrationError(f"bounds of {names[k]} (a stiffness fraction) must lie in "
                                       f"(0, 1), got [{lo[k]!r}, {hi[k]!r}]")
        if n > 2 and sum(hi[n:]) >= 1.0:
            raise CalibrationError(f"the upper bounds of the stiffness fractions {names[n:]} sum "
                                   f"to {sum(hi[n:]):.4g} >= 1: tighten them so that every "
                                   "point of the box is a valid robot")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    @property
    def n(self) -> int:
        """Number of tubes."""
        return (len(self.lower) + 1) // 2

    def contains(self, v: ArrayLike) -> bool:
        """Whether a parameter vector lies in the box."""
        x = np.asarray(v, float)
        return bool(np.all(x >= np.array(self.lower)) and np.all(x <= np.array(self.upper)))


def paper_bounds() -> ParameterBounds:
    """The paper's expected ranges for the Table 2 pair: nu in [0.30, 0.50], c3 in
    [0.143, 0.431] (Section 5.3)."""
    return ParameterBounds(lower=(0.30, 0.30, 0.143), upper=(0.50, 0.50, 0.431),
                           source="paper Section 5.3 expected ranges")


def expected_bounds(robot: Robot, *, poisson: tuple[float, float] = (0.30, 0.50),
                    youngs_modulus: tuple[float, float] = (41e9, 75e9),
                    diameter_tolerance: float = 0.0254e-3) -> ParameterBounds:
    """Expected ranges from data-sheet uncertainties (Section 5.3), for any number of tubes.

    Poisson ratios: ``poisson`` for every tube. Stiffness fractions: nominal f_i plus/minus the
    worst-case linear error propagation (sum of absolute first-order contributions) of a Young's
    modulus uncertainty of half the ``youngs_modulus`` range (independently per tube) and a
    diameter tolerance ``diameter_tolerance`` [m] on every nonzero diameter. For the Table 2 pair
    this gives c3 in [0.126, 0.447] (the paper quotes 0.143-0.431, see :func:`paper_bounds`).

    Parameters
    ----------
    robot : Robot
    poisson : (lo, hi)
    youngs_modulus : (lo, hi) [Pa]
    diameter_tolerance : float [m]
        Default 0.0010 inch (Nitinol Devices and Components).
    """
    n = robot.n
    ei = robot.bending_stiffness
    f = ei / ei.sum()
    half_e = 0.5 * (youngs_modulus[1] - youngs_modulus[0])
    # d ln(EI_j): from E and from the diameters
    dlog = np.zeros(n)
    for j, t in enumerate(robot.tubes):
        de = half_e / t.youngs_modulus
        di = math.pi / 16.0 * (t.outer_diameter**3 + (t.inner_diameter**3 if t.inner_diameter > 0
                                                      else 0.0)) * diameter_tolerance
        dlog[j] = de + di / t.second_moment
    lo, hi = [poisson[0]] * n, [poisson[1]] * n
    for i in range(n - 1):
        # d f_i / d ln(EI_j) = f_i (delta_ij - f_j)
        df = float(np.sum(np.abs(f[i] * ((np.arange(n) == i) - f)) * dlog))
        lo.append(max(1e-3, float(f[i]) - df))
        hi.append(min(1.0 - 1e-3, float(f[i]) + df))
    return ParameterBounds(lower=tuple(lo), upper=tuple(hi),
                           source=f"data-sheet ranges: nu {poisson}, E {youngs_modulus[0] / 1e9:g}-"
                           f"{youngs_modulus[1] / 1e9:g} GPa, diameters +-"
                           f"{diameter_tolerance * 1e3:g} mm (worst-case linear propagation)")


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


def _points_of(state: SolveResult | None, tubes: NDArray, arcs: NDArray) -> NDArray[np.float64]:
    """(k, 3) robot-frame positions of a row's points (tube >= 0: tip; else arc length)."""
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


class _Engine:
    """Measurements bound to a robot: point tables, paths, state evaluation."""

    def __init__(self, robot: Robot, mset: MeasurementSet, model: str, *, order: str,
                 tol: float, max_angle_step: float):
        if model not in MODELS:
            raise CalibrationError(f"model must be one of {MODELS}, got {model!r}")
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
                    max_angle_step=self.max_angle_step)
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
                           guess=prev.distal_angles, tol=self.tol)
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
            out[ix] = _points_of(states[r], self.point_tube[ix], self.point_s[ix])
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
            max_angle_step: float = 0.05) -> Prediction:
    """Predicted camera-frame points and backbones of ``robot`` at the measured actuations.

    Each configuration is followed from alpha = 0 (see the module docstring); ``frame`` maps
    robot-frame points to the camera (default identity).
    """
    eng = _Engine(robot, measurements, model, order=order, tol=tol,
                  max_angle_step=max_angle_step)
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
              max_angle_step: float = 0.05,
              progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Calibrate the stiffness parameters (and base frame) of one model to measured points.

    Parameters
    ----------
    measurements : MeasurementSet
        Camera-frame points [m] at actuations (see :mod:`solver.measurements`).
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
    n = robot.n
    names = parameter_names(n)
    eng = _Engine(robot, measurements, model, order=order, tol=tol,
                  max_angle_step=max_angle_step)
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
    fixed = set(fixed)
    unknown = fixed - set(names)
    if unknown:
        raise CalibrationError(f"unknown parameter name(s) in fixed: {sorted(unknown)}; names "
                               f"are {list(names)}")
    # states and points with the initial parameters
    robot0 = StiffnessParameters.from_vector(phys0, n).apply(robot)
    states0, msgs = eng.follow_states(robot0)
    if msgs:
        raise CalibrationError(f"no equilibrium could be followed with the initial parameters "
                               f"({model} model): " + "; ".join(msgs))
    pts0 = eng.robot_points(states0)
    frame0, frame_how = _initial_frame(initial_frame, measurements, eng, pts0)
    # identifiability: a parameter that moves no point over its range is held
    free_phys = np.array([nm not in fixed for nm in names])
    probe = _Fit(eng, robot, phys0, np.ones(len(names), bool), lower, upper, frame0, False, None,
                 model)
    probe._store(phys0.tobytes(), (states0, pts0))
    J0 = probe.jac(phys0)
    effect = np.max(np.abs(J0), axis=0) * (upper - lower)  # [m] over the range
    notes = {nm: "fixed" for nm in fixed}
    for k, nm in enumerate(names):
        if free_phys[k] and effect[k] < 1e-9:
            free_phys[k] = False
            notes[nm] = "no effect in this model"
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
    fit = _Fit(eng, robot, phys0, free_phys, lower, upper, frame0, fit_frame, progress, model)
    fit._store(phys0.tobytes(), (states0, pts0))
    x0 = np.concatenate([phys0[free_phys], np.zeros(6 if fit_frame else 0)])
    lb = np.concatenate([lower[free_phys], np.full(6 if fit_frame else 0, -np.inf)])
    ub = np.concatenate([upper[free_phys], np.full(6 if fit_frame else 0, np.inf)])
    xs = np.concatenate([0.25 * (upper - lower)[free_phys],
                         np.array([1e-3] * 3 + [1e-2] * 3)[: 6 if fit_frame else 0]])
    before = _resid(frame0.apply(pts0), eng.measured) + eng.measured
    free_names = tuple([nm for k, nm in enumerate(names) if free_phys[k]]
                       + (list(_FRAME_NAMES) if fit_frame else []))
    if x0.size:
        if progress is not None:
            progress(f"[{model}] fitting {len(free_names)} parameters ({', '.join(free_names)}) "
                     f"to {eng.measured.shape[0]} points in {len(eng.rows)} rows; initial frame: "
                     f"{frame_how}")
        sol = least_squares(fit.fun, x0, jac=fit.jac, bounds=(lb, ub), method="trf",
                            x_scale=xs, loss=loss, f_scale=f_scale, max_nfev=max_nfev,
                            ftol=max(tol, 1e-15), xtol=max(tol, 1e-15), gtol=max(tol, 1e-15))
        x, status, message, success = sol.x, int(sol.status), str(sol.message), bool(sol.success)
        nfev, njev = int(sol.nfev), int(sol.njev or 0)
    else:
        x, status, message, success, nfev, njev = x0, 0, "nothing to fit", True, 0, 0
    phys, delta = fit.split(x)
    states, pts = fit.at(phys)
    frame = fit.frame(delta)
    pred = frame.apply(pts)
    r = _resid(pred, eng.measured)
    # covariance of the free parameters
    J = fit.jac(x) if x.size else np.zeros((n_res, 0))
    dof = max(n_res - x.size, 1)
    s2 = float(np.sum(r**2)) / dof
    cov = s2 * np.linalg.pinv(J.T @ J) if x.size else np.zeros((0, 0))
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None)) if x.size else np.zeros(0)
    std_phys = np.full(len(names), np.nan)
    std_phys[free_phys] = std[: int(free_phys.sum())]
    frame_std = std[int(free_phys.sum()):] if fit_frame else np.full(6, np.nan)
    if any(st is None for st in states):
        warnings.append("some rows could not be followed at the fitted parameters")
    descr = parameter_descriptions(robot)
    nom = nominal.vector()
    params = tuple(FittedParameter(
        name=nm, description=descr[k], nominal=float(nom[k]), initial=float(phys0[k]),
        value=float(phys[k]), lower=float(lower[k]), upper=float(upper[k]),
        std=float(std_phys[k]), fitted=bool(free_phys[k]), note=notes.get(nm, ""))
        for k, nm in enumerate(names))
    fitted = StiffnessParameters.from_vector(phys, n)
    e_before = np.linalg.norm(before - eng.measured, axis=1)
    e_after = np.linalg.norm(pred - eng.measured, axis=1)
    for p in params:
        if p.at_bound:
            warnings.append(f"{p.name} sits on its {p.at_bound} bound ({p.value:.4g})")
    if progress is not None:
        progress(f"[{model}] done: {message} ({nfev} evaluations); tip error mean "
                 f"{e_before[eng.is_tip].mean() * 1e3:.3f} -> "
                 f"{e_after[eng.is_tip].mean() * 1e3:.3f} mm")
    return CalibrationResult(
        model=model, parameters=params, fitted=fitted, nominal=nominal,
        robot=fitted.apply(robot), frame=frame, initial_frame=frame0, frame_fitted=fit_frame,
        frame_std=np.asarray(frame_std, float), labels=eng.labels, point_rows=eng.point_row,
        is_tip=eng.is_tip, measured=eng.measured, predicted_before=before, predicted=pred,
        tip_before=ErrorStats.of(e_before[eng.is_tip]),
        tip_after=ErrorStats.of(e_after[eng.is_tip]),
        points_before=ErrorStats.of(e_before), points_after=ErrorStats.of(e_after),
        covariance=cov, free=free_names, sigma=math.sqrt(s2), cost=0.5 * float(np.sum(r**2)),
        nfev=nfev, njev=njev, status=status, message=message, success=success,
        seconds=time.perf_counter() - t_start, warnings=tuple(warnings))


def calibrate_models(measurements: MeasurementSet, robot: Robot, *,
                     models: Sequence[str] = MODELS, **kwargs: Any) -> dict[str, CalibrationResult]:
    """:func:`calibrate` each model separately (Table 5); keyword arguments are passed on."""
    return {m: calibrate(measurements, robot, model=m, **kwargs) for m in models}


# ---------------------------------------------------------------------------------------------
def paper_configs(robot_translations: Mapping[str, ArrayLike] | None = None,
                  angles_deg: Mapping[str, Sequence[float]] | None = None
                  ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Section 5.2 actuations: ``{config: (translations (n,), rotations (K, n))}``.

    Default: the ``table2`` preset's "full" and "partial" translations with the input angles
    :data:`PAPER_INPUT_ANGLES_DEG` (rotations ``[-x, 0]``: the wire is rotated).
    """
    if robot_translations is None:
        from . import presets

        p = presets.get("table2")
        robot_translations = {k: p.beta(k) for k in ("full", "partial")}
    angles_deg = angles_deg or PAPER_INPUT_ANGLES_DEG
    out = {}
    for name, beta in robot_translations.items():
        b = np.asarray(beta, dtype=float)
        ang = np.asarray(angles_deg[name], dtype=float) * DEG
        rot = np.zeros((ang.size, b.size))
        rot[:, 0] = -ang
        out[name] = (b, rot)
    return out


def noise_sigma_for_worst_case(worst_case: float, n_points: int, probability: float = 0.5
                               ) -> float:
    """Per-coordinate sigma [m] of isotropic Gaussian noise whose largest error over ``n_points``
    3D points stays below ``worst_case`` [m] with the given probability (default: the median of
    the largest error is ``worst_case``): ``sigma = worst / chi_3^-1(p^(1/n))``."""
    if not (worst_case >= 0 and n_points >= 1 and 0 < probability < 1):
        raise ValueError("need worst_case >= 0, n_points >= 1 and 0 < probability < 1")
    return float(worst_case / chi(3).ppf(probability ** (1.0 / n_points)))


@dataclass(frozen=True, kw_only=True, eq=False)
class SyntheticExperiment:
    """A synthetic measurement set and its truth.

    Attributes
    ----------
    measurements : MeasurementSet
    parameters : StiffnessParameters
        True parameters.
    frame : RigidTransform
        True camera <- robot transform.
    registration_error : RigidTransform
        Error of the registration target's assumed placement (actual = error o assumed).
    noise_sigma : float
        Per-coordinate measurement noise [m].
    exact : (P, 3) ndarray
        Noise-free camera-frame points [m].
    source : str
        "solver" or "mujoco".
    """

    measurements: MeasurementSet
    parameters: StiffnessParameters
    frame: RigidTransform
    registration_error: RigidTransform
    noise_sigma: float
    exact: NDArray[np.float64]
    source: str


def synthetic_experiment(robot: Robot, configs: Mapping[str, tuple[ArrayLike, ArrayLike]]
                         | None = None, *, parameters: StiffnessParameters | None = None,
                         bounds: ParameterBounds | None = None, frame: RigidTransform | None = None,
                         registration_error: RigidTransform | None = None,
                         worst_case_noise: float = 2.2e-3, noise_sigma: float | None = None,
                         points: Sequence[str | PointSpec] = ("tip:0", "tip:1", "s:-0.05"),
                         registration_points: int = 16, seed: int = 0, source: str = "solver",
                         model: str = "torsion", mujoco_segment_length: float = 2.5e-3,
                         mujoco_substep: float = 5 * DEG, gravity: ArrayLike | None = None,
                         progress: Callable[[str], None] | None = None,
                         points_source: Callable[..., dict[str, list[NDArray]]] | None = None
                         ) -> SyntheticExperiment:
    """A synthetic stereo-camera experiment with known truth (paper Section 5.2-5.3 layout).

    The true robot is ``parameters.apply(robot)``; each configuration is followed from alpha = 0
    by the solver (``source="solver"``, model ``model``) or by the MuJoCo rod model
    (``source="mujoco"``: its own discretised physics, optionally with gravity). Points are mapped
    to the camera by ``frame`` and get isotropic Gaussian noise. Registration points: a 4 x 4
    checkerboard of 15 mm squares 30 mm behind the exit, whose actual placement differs from the
    assumed one by ``registration_error`` (default the paper's frame change, 0.5 mm and X-Y-Z
    Euler angles (0.9, 0.3, 4.0) deg), measured with the same noise.

    Parameters
    ----------
    robot : Robot
        Nominal robot.
    configs : mapping, optional
        ``{name: (translations (n,) [m], rotations (K, n) [rad])}``; default
        :func:`paper_configs` (needs the Table 2 pair).
    parameters : StiffnessParameters, optional
        True parameters; default drawn uniformly from the middle 60 % of each range of
        ``bounds`` (default :func:`expected_bounds`).
    frame : RigidTransform, optional
        True camera <- robot transform; default a seeded random rotation with the robot about
        0.4 m in front of the camera.
    worst_case_noise : float
        Worst-case measurement error [m] (the paper's 2.2 mm); the per-coordinate sigma is
        :func:`noise_sigma_for_worst_case` over all measured points, unless ``noise_sigma`` [m]
        is given (0 gives exact data).
    points : sequence of str or PointSpec
        Points measured in every row (``"tip:K"``, ``"s:VALUE"`` [m]); default both tips and a
        marker on the straight part 50 mm behind the exit (the point nearest the base).
    registration_points : int
        Checkerboard corners (0: no registration points); a square grid of this many.
    seed : int
    source : {"solver", "mujoco"}
    model : str
        Solver model of the truth for ``source="solver"``.
    mujoco_segment_length : float
        Rod segment length [m] of the MuJoCo model (must resolve every section).
    mujoco_substep : float
        Largest rotation substep [rad] between MuJoCo settles.
    gravity : (3,) array_like, optional
        Gravitational acceleration in the robot frame [m/s^2] for the MuJoCo model (None: off).
    progress : callable, optional
    points_source : callable, optional
        For ``source="mujoco"``: ``f(robot, configs, specs, segment_length=, substep=, gravity=,
        progress=) -> {config: [points (P, 3)]}``, i.e. :func:`models.experiments.mujoco_rows`
        (solver/ cannot import models/, the layer above it).

    Returns
    -------
    SyntheticExperiment
    """
    rng = np.random.default_rng(seed)
    if configs is None:
        configs = paper_configs()
    cfgs = {k: (np.asarray(b, float).reshape(-1), np.atleast_2d(np.asarray(r, float)))
            for k, (b, r) in configs.items()}
    specs = [parse_point(p) if isinstance(p, str) else p for p in points]
    if parameters is None:
        bnd = bounds or expected_bounds(robot)
        lo, hi = np.array(bnd.lower), np.array(bnd.upper)
        v = lo + (0.2 + 0.6 * rng.random(lo.size)) * (hi - lo)
        parameters = StiffnessParameters.from_vector(v, robot.n)
    true_robot = parameters.apply(robot)
    if frame is None:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        frame = RigidTransform.from_rotvec(axis * rng.uniform(0.5, 2.5),
                                           rng.normal(scale=0.05, size=3) + (0.0, 0.0, 0.4))
    if registration_error is None:
        tdir = rng.normal(size=3)
        tdir /= np.linalg.norm(tdir)
        from scipy.spatial.transform import Rotation

        registration_error = RigidTransform(
            rotation=Rotation.from_euler("XYZ", PAPER_FRAME_CHANGE[1]).as_matrix(),
            translation=PAPER_FRAME_CHANGE[0] * tdir)
    # exact robot-frame points per row
    rows_robot: dict[str, list[NDArray]] = {}
    if source == "solver":
        for name, (beta, rot) in cfgs.items():
            order = np.argsort(np.max(np.abs(rot), axis=1), kind="stable")
            path_rot = np.vstack([np.zeros(robot.n), rot[order]])
            fr = follow(true_robot, (path_rot, np.tile(beta, (len(path_rot), 1))), model=model,
                        tol=1e-12)
            if not fr.success:
                raise CalibrationError(f"synthetic truth: {name}: {fr.message}")
            tubes = np.array([resolve_tube(robot, s.tube, name)  # type: ignore[arg-type]
                              if s.kind == "tip" else -1 for s in specs])
            arcs = np.array([np.nan if s.kind == "tip" else float(s.s) for s in specs])  # type: ignore[arg-type]
            got = {int(k): _points_of(fr.states[j + 1], tubes, arcs) for j, k in enumerate(order)}
            rows_robot[name] = [got[k] for k in range(len(rot))]
            if progress is not None:
                progress(f"[solver] {name}: {len(rot)} actuations followed")
    elif source == "mujoco":
        if points_source is None:
            raise ValueError("source='mujoco' needs points_source=models.experiments.mujoco_rows "
                             "(or use models.experiments.mujoco_synthetic_experiment)")
        rows_robot = points_source(true_robot, cfgs, specs, segment_length=mujoco_segment_length,
                                   substep=mujoco_substep, gravity=gravity, progress=progress)
    else:
        raise ValueError(f"source must be 'solver' or 'mujoco', got {source!r}")
    n_pts = sum(len(v) * len(specs) for v in rows_robot.values())
    sigma = (noise_sigma_for_worst_case(worst_case_noise, n_pts) if noise_sigma is None
             else float(noise_sigma))
    rows: list[Measurement] = []
    exact = []
    for name, (beta, rot) in cfgs.items():
        for k in range(len(rot)):
            cam = frame.apply(rows_robot[name][k])
            exact.append(cam)
            meas = cam + rng.normal(scale=sigma, size=cam.shape) if sigma > 0 else cam
            rows.append(Measurement(
                rotations=rot[k], translations=beta, config=name, where=f"rows[{len(rows)}]",
                points=tuple(MeasuredPoint(spec=s, position=meas[j])
                             for j, s in enumerate(specs))))
    reg = None
    if registration_points:
        m = int(round(math.sqrt(registration_points)))
        g = (np.arange(m) - 0.5 * (m - 1)) * 15e-3
        gx, gy = np.meshgrid(g, g)
        ref = np.column_stack([gx.ravel(), gy.ravel(), np.full(m * m, -0.03)])
        cam = frame.apply(registration_error.apply(ref))
        if sigma > 0:
            cam = cam + rng.normal(scale=sigma, size=cam.shape)
        reg = RegistrationPoints(reference=ref, camera=cam)
    meta = {
        "synthetic": {
            "source": source, "model": model if source == "solver" else "mujoco",
            "seed": seed, "noise_sigma_mm": sigma * 1e3,
            "worst_case_noise_mm": worst_case_noise * 1e3,
            "gravity_m_s2": None if gravity is None else [float(v) for v in np.asarray(gravity)],
            "true_parameters": parameters.as_dict(),
            "true_frame": {"rotvec_rad": [float(v) for v in frame.rotvec],
                           "translation_mm": [float(v) * 1e3 for v in frame.translation]},
            "registration_error": {
                "translation_mm": [float(v) * 1e3 for v in registration_error.translation],
                "euler_xyz_deg": [float(v) / DEG for v in euler_xyz(registration_error.rotation)]},
        }
    }
    mset = MeasurementSet(
        rows=tuple(rows), registration=reg, source="synthetic",
        description=f"synthetic experiment ({source}), noise sigma {sigma * 1e3:.3f} mm per "
        "coordinate", metadata=meta)
    return SyntheticExperiment(measurements=mset, parameters=parameters, frame=frame,
                               registration_error=registration_error, noise_sigma=sigma,
                               exact=np.vstack(exact), source=source)


def truth_from_metadata(mset: MeasurementSet) -> tuple[StiffnessParameters, RigidTransform] | None:
    """The true parameters and frame recorded by :func:`synthetic_experiment` (or None)."""
    syn = mset.metadata.get("synthetic") if isinstance(mset.metadata, Mapping) else None
    if not isinstance(syn, Mapping):
        return None
    try:
        tp = syn["true_parameters"]
        n = mset.n_tubes
        v = [float(tp[nm]) for nm in parameter_names(n)]
        fr = syn["true_frame"]
        frame = RigidTransform.from_rotvec(fr["rotvec_rad"],
                                           np.asarray(fr["translation_mm"], float) * 1e-3)
        return StiffnessParameters.from_vector(v, n), frame
    except (KeyError, TypeError, ValueError):
        return None


# ---------------------------------------------------------------------------------------------
def _md(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def parameter_table(results: Mapping[str, CalibrationResult],
                    truth: StiffnessParameters | None = None, paper: bool = False) -> str:
    """Markdown Table 3: nominal, bounds and calibrated value (+- standard error, bound flag) of
    each parameter per model (and the truth of a synthetic experiment)."""
    first = next(iter(results.values()))
    header = ["Parameter", "Meaning", "Nominal", "Bounds"] + [f"Calibrated ({m})"
                                                              for m in results]
    if truth is not None:
        header.append("True")
    if paper and len(first.parameters) == 3:
        header.append("Paper (Table 3)")
    tv = truth.vector() if truth is not None else None
    rows = []
    for k, p in enumerate(first.parameters):
        row = [p.name, p.description, f"{p.nominal:.3f}", f"[{p.lower:.3f}, {p.upper:.3f}]"]
        for res in results.values():
            q = res.parameters[k]
            if not q.fitted:
                row.append(f"{q.value:.3f} ({q.note})")
                continue
            cell = f"{q.value:.3f} ± {q.std:.3f}"
            if q.at_bound:
                cell += f" (on {q.at_bound} bound)"
            row.append(cell)
        if tv is not None:
            row.append(f"{tv[k]:.3f}")
        if paper and len(first.parameters) == 3:
            row.append(f"{PAPER_TABLE3['calibrated'][k]:.3f}")
        rows.append(row)
    return _md(header, rows)


def error_table(results: Mapping[str, CalibrationResult], which: str = "after",
                paper: bool = False) -> str:
    """Markdown Table 4 (``which="before"``: nominal parameters, initial frame) or Table 5
    (``"after"``: calibrated): mean and maximum tip error [mm] per model."""
    if which not in ("before", "after"):
        raise ValueError("which must be 'before' or 'after'")
    ref = PAPER_TABLE4 if which == "before" else PAPER_TABLE5
    names = {"bending": "Bending only model", "transmission": "Transmissional torsion model",
             "torsion": "Model of Section 4 (torsion)"}
    header = ["Model", "Mean tip error (mm)", "Maximum tip error (mm)", "Mean all points (mm)",
              "n tips"]
    if paper:
        header.append("Paper mean / max (mm)")
    rows = []
    for m, res in results.items():
        st = res.tip_before if which == "before" else res.tip_after
        allp = res.points_before if which == "before" else res.points_after
        row = [names.get(m, m), f"{st.mean * 1e3:.2f}", f"{st.max * 1e3:.2f}",
               f"{allp.mean * 1e3:.2f}", str(st.count)]
        if paper:
            row.append("{:.1f} / {:.1f}".format(*ref[m]) if m in ref else "")
        rows.append(row)
    return _md(header, rows)


def frame_table(results: Mapping[str, CalibrationResult],
                truth: RigidTransform | None = None) -> str:
    """Markdown table of the base-frame change during calibration (and its error from the
    truth of a synthetic experiment)."""
    header = ["Model", "Frame moved (mm)", "Euler X-Y-Z change (deg)"]
    if truth is not None:
        header += ["Position error vs truth (mm)", "Rotation error vs truth (deg)"]
    rows = []
    for m, res in results.items():
        dt, eul = res.frame_change
        row = [m, f"{dt * 1e3:.2f}", ", ".join(f"{v / DEG:.2f}" for v in eul)]
        if truth is not None:
            dp = np.linalg.norm(res.frame.translation - truth.translation) * 1e3
            ang = np.linalg.norm(RigidTransform(rotation=truth.rotation.T @ res.frame.rotation,
                                                translation=np.zeros(3)).rotvec) / DEG
            row += [f"{dp:.3f}", f"{ang:.3f}"]
        rows.append(row)
    return _md(header, rows)


def report_markdown(results: Mapping[str, CalibrationResult], measurements: MeasurementSet,
                    *, title: str = "Calibration report",
                    truth: tuple[StiffnessParameters, RigidTransform] | None = None,
                    images: Sequence[str] = (), paper: bool = False,
                    extra: str = "") -> str:
    """A markdown report: data summary, Tables 3-5 and the frame change."""
    first = next(iter(results.values()))
    lines = [f"# {title}", ""]
    lines.append(f"Measurements: `{measurements.source}`: {len(measurements.rows)} actuations in "
                 f"{len(measurements.configs)} configuration(s) ({', '.join(measurements.configs)}"
                 f"), {measurements.n_points} points"
                 + (f", {len(measurements.registration.reference)} registration points"
                    if measurements.registration is not None else "") + ".")
    if measurements.description:
        lines.append(f"Description: {measurements.description}.")
    lines += ["", f"Bounds: {first.parameters[0].lower:.3f}..{first.parameters[0].upper:.3f} "
              "for the Poisson ratios; see the table for the others. Fit: bounded least squares "
              "(scipy trf) of the camera-frame point residuals, six nuisance parameters of the "
              "base frame initialised by Arun registration.", ""]
    lines += ["## Calibrated parameters (Table 3)", "",
              parameter_table(results, truth[0] if truth else None, paper=paper), ""]
    lines += ["## Tip errors with nominal parameters and the initial frame (Table 4)", "",
              error_table(results, "before", paper=paper), ""]
    lines += ["## Tip errors after calibration (Table 5)", "",
              error_table(results, "after", paper=paper), ""]
    lines += ["## Base frame", "", frame_table(results, truth[1] if truth else None), ""]
    lines += ["## Fit details", ""]
    det = [[m, str(r.success), r.message, str(r.nfev), f"{r.sigma * 1e3:.3f}",
            f"{r.seconds:.1f}", "; ".join(r.warnings) or "-"] for m, r in results.items()]
    lines += [_md(["Model", "Converged", "Message", "Evaluations", "Noise estimate (mm)",
                   "Time (s)", "Warnings"], det), ""]
    for img in images:
        lines += [f"![{img}]({img})", ""]
    if extra:
        lines += [extra, ""]
    return "\n".join(lines)


