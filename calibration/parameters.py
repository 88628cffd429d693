"""The dimensionless stiffness parameters of a calibration and their bounds (paper Section 5.3,
eq. 48, Tables 3-5).

The equilibrium shape of a concentric-tube robot without external load depends on the tubes'
stiffnesses only through ratios. Scaling every ``E_i I_i`` and ``G_i J_i`` by one factor scales the
elastic energy (eq. 6 and the transmission terms of eq. 46) by that factor and leaves its
minimisers, the shapes, unchanged. With ``J_i = 2 I_i`` and ``G_i = E_i / (2 (1 + nu_i))``,
``G_i J_i = E_i I_i / (1 + nu_i)``, so the shape is a function of

* the Poisson ratios ``nu_i`` (the paper's ``c1 = nu_1``, ``c2 = nu_2``), and
* the bending-stiffness fractions ``f_i = E_i I_i / sum_j E_j I_j`` (the paper's
  ``c3 = E_1 I_1 / (E_1 I_1 + E_2 I_2) = f_1``; ``n - 1`` of them are free, they sum to 1).

For ``n`` tubes the parameter vector is ``(c_1 .. c_n) = (nu_1 .. nu_n)`` followed by
``(c_{n+1} .. c_{2n-1}) = (f_1 .. f_{n-1})`` (paper numbering from 1; tube 1 = innermost = solver
tube 0). :meth:`StiffnessParameters.apply` turns them into a robot keeping the innermost tube's
``E`` nominal (any other choice gives the same shapes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot
from solver.units import DEG, MM

__all__ = ["MODELS", "PAPER_INPUT_ANGLES_DEG", "PAPER_TABLE3", "PAPER_TABLE4", "PAPER_TABLE5",
           "PAPER_FRAME_CHANGE", "CalibrationError", "parameter_names", "parameter_descriptions",
           "StiffnessParameters", "ParameterBounds", "paper_bounds", "expected_bounds"]

#: The three models of Section 5 (Tables 4-5): bending-only, transmissional torsion, torsion.
MODELS = ("bending", "transmission", "torsion")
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


class CalibrationError(ValueError):
    """A calibration that cannot be set up or run (too few points, bad bounds, no equilibrium at
    the initial parameters, ...)."""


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

