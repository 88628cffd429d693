"""Tubes, robots and actuations (paper Sections 2.2-2.4, Table 1-2).

Conventions (SI units throughout):

* Arc length ``s`` [m] is measured along the backbone from the exit point ``s = 0``, where the
  backbone passes the origin with tangent ``+z`` (world frame = backbone frame at ``s = 0``).
* Tube ``i`` (innermost first) has its base (actuator) at ``s = beta_i <= 0`` and spans
  ``[beta_i, beta_i + L_i]``: first its straight transmission, then its curved part.
* Behind the exit (``s < 0``) the tubes are held straight and coaxial (frictionless guide /
  actuation unit); there each tube only twists (its torsion is constant, eq. 46).
* ``alpha_i`` [rad] is the rotation of tube ``i``'s base about ``+z``: the angle of its material
  ``x`` axis, measured from the world ``x`` axis.
* Precurvature ``u*_i`` is expressed in the tube's material frame: a constant ``kappa`` [1/m]
  about the material ``x`` axis bends the unloaded tube towards material ``-y``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .precurvature import PiecewisePrecurvature
from .validation import check_number, check_positive

Precurvature = float | Sequence[float] | Callable[[float], Sequence[float]]

__all__ = ["Tube", "Robot", "validate_actuation", "ActuationError", "RotationUnitsWarning",
           "warn_if_degrees"]


class ActuationError(ValueError):
    """An actuation (rotations, translations) that the robot cannot take."""


class RotationUnitsWarning(UserWarning):
    """Base rotations so large that they were probably given in degrees."""


#: Rotations beyond this magnitude [rad] (two full turns) are reported as likely degrees.
DEGREES_THRESHOLD = 4.0 * math.pi


def warn_if_degrees(rotations: ArrayLike, where: str, stacklevel: int = 3) -> None:
    """Warn (:class:`RotationUnitsWarning`) when any ``|rotation| > 4 pi`` rad.

    The solver's entry points take radians; a value such as 60 or -170 converges to a valid but
    unintended equilibrium, so it is reported rather than rejected. Stepping APIs that follow an
    actuation through many turns (:func:`solver.track`, the environments) do not call this.
    """
    a = np.asarray(rotations, dtype=float)
    a = a[np.isfinite(a)]  # non-finite values are the validators' business
    if a.size and np.any(np.abs(a) > DEGREES_THRESHOLD):
        worst = float(a.flat[int(np.argmax(np.abs(a)))])
        warnings.warn(f"{where}: rotations up to {worst:.6g} rad (|alpha| > 4 pi = 720 deg) look "
                      "like degrees; rotations are in radians (use np.deg2rad)",
                      RotationUnitsWarning, stacklevel=stacklevel)


@dataclass(frozen=True, kw_only=True)
class Tube:
    """One superelastic tube (or wire, ``inner_diameter = 0``).

    Parameters
    ----------
    outer_diameter : float
        Outer diameter OD [m], > 0.
    inner_diameter : float
        Inner diameter ID [m], 0 <= ID < OD (0 for a solid wire).
    youngs_modulus : float
        Young's modulus E [Pa], > 0.
    shear_modulus : float, optional
        Shear modulus G [Pa], > 0. Give exactly one of ``shear_modulus`` and ``poisson_ratio``.
    poisson_ratio : float, optional
        Poisson ratio nu, -1 < nu <= 0.5; then G = E / (2 (1 + nu)).
    straight_length : float
        Length of the straight transmission [m], >= 0 (proximal part, from the base).
    curved_length : float
        Length of the precurved part [m], >= 0 (distal part). The total length must be > 0.
    precurvature : float, (2,) or (3,) sequence, or callable
        Precurvature of the curved part in the material frame [1/m]: a float ``kappa`` (about
        material x), a constant vector ``(ux, uy)`` or ``(ux, uy, uz)``, or a callable
        ``t -> (ux, uy)`` / ``(ux, uy, uz)`` with ``t`` [m] measured from the start of the
        curved part (``0 <= t <= curved_length``). ``uz`` is a built-in twist rate [rad/m].
        A :func:`solver.piecewise_precurvature` declares its own breakpoints (below).
    precurvature_breaks : tuple of float
        Arc lengths ``t`` [m] from the start of the curved part where a callable precurvature is
        not smooth (a jump or a kink), sorted, each in ``[0, curved_length]``. Every break is a
        grid node of the solver and a cell boundary of the MuJoCo models: a step that straddles
        a jump is first order. The breaks a callable declares itself (its ``breaks`` attribute,
        as :func:`solver.piecewise_precurvature` has) are merged in, so this field holds all of
        them. Only for a callable precurvature. Default none.
    name : str
        Optional label (used in model element names and reports).
    density : float
        Material density [kg/m^3], in (0, 1e5]; default 6450 (Nitinol). Only the weight under
        gravity (:class:`solver.Loads`) depends on it.
    """

    outer_diameter: float
    inner_diameter: float
    youngs_modulus: float
    shear_modulus: float | None = None
    poisson_ratio: float | None = None
    straight_length: float
    curved_length: float
    precurvature: Precurvature
    precurvature_breaks: tuple[float, ...] = ()
    name: str = ""
    density: float = 6450.0
    _const_u: tuple[float, float, float] | None = field(
        init=False, repr=False, compare=False, default=None
    )

    def __post_init__(self) -> None:
        od = check_number("outer_diameter", self.outer_diameter, 0.0, 1.0, lo_open=True,
                          unit=" [m]")
        idia = float(self.inner_diameter)
        if not math.isfinite(idia) or idia < 0.0 or idia >= od:
            raise ValueError(
                f"inner_diameter must satisfy 0 <= inner_diameter < outer_diameter ({od!r} m), "
                f"got {self.inner_diameter!r}"
            )
        check_positive("youngs_modulus", self.youngs_modulus, unit=" [Pa]")
        if (self.shear_modulus is None) == (self.poisson_ratio is None):
            raise ValueError("give exactly one of shear_modulus [Pa] and poisson_ratio")
        if self.shear_modulus is not None:
            check_positive("shear_modulus", self.shear_modulus, unit=" [Pa]")
        else:
            check_number("poisson_ratio", self.poisson_ratio, -1.0, 0.5, lo_open=True)
        for fname in ("straight_length", "curved_length"):
            check_number(fname, getattr(self, fname), 0.0, unit=" [m]")
        check_number("density", self.density, 0.0, 1e5, lo_open=True, unit=" [kg/m^3]")
        if self.straight_length + self.curved_length <= 0.0:
            raise ValueError("straight_length + curved_length must be > 0 [m]")
        object.__setattr__(self, "_const_u", self._constant_precurvature())
        object.__setattr__(self, "precurvature_breaks", self._breaks())

    def _breaks(self) -> tuple[float, ...]:
        given = self.precurvature_breaks
        if isinstance(given, str) or not isinstance(given, Sequence | np.ndarray):
            raise ValueError("precurvature_breaks must be a sequence of arc lengths [m], got "
                             f"{given!r}")
        try:
            declared = [float(x) for x in given]
        except (TypeError, ValueError):
            raise ValueError("precurvature_breaks must hold numbers (arc lengths [m] from the "
                             f"start of the curved part), got {given!r}") from None
        lc = float(self.curved_length)
        if any(not math.isfinite(x) for x in declared):
            raise ValueError(f"precurvature_breaks must be finite [m], got {declared!r}")
        if any(b <= a for a, b in zip(declared[:-1], declared[1:], strict=True)):
            raise ValueError(f"precurvature_breaks must be sorted and distinct [m], got "
                             f"{declared!r}")
        for x in declared:
            if x < 0.0 or x > lc:
                raise ValueError(f"precurvature_breaks must lie in [0, curved_length] = "
                                 f"[0, {lc!r}] m, got {x!r}")
        pc = self.precurvature
        if declared and not callable(pc):
            raise ValueError("precurvature_breaks are only for a callable precurvature (a "
                             f"constant one is smooth), got precurvature={pc!r}")
        if isinstance(pc, PiecewisePrecurvature) and abs(pc.length - lc) > 1e-9 * max(1.0, lc):
            raise ValueError(f"the pieces of precurvature add up to {pc.length!r} m but "
                             f"curved_length is {lc!r} m")
        own = [float(x) for x in getattr(pc, "breaks", ())] if callable(pc) else []
        for x in own:
            if not (math.isfinite(x) and 0.0 <= x <= lc):
                raise ValueError(f"precurvature.breaks must lie in [0, curved_length] = "
                                 f"[0, {lc!r}] m, got {x!r}")
        merged = sorted(set(declared) | set(own))
        return tuple(merged)

    def _constant_precurvature(self) -> tuple[float, float, float] | None:
        pc = self.precurvature
        if callable(pc):
            # Probe once so that a wrong signature fails here, naming the field.
            try:
                v = np.asarray(pc(0.0), dtype=float).ravel()
            except Exception as exc:  # noqa: BLE001 - re-raised with the field name
                raise ValueError(f"precurvature(t) failed at t=0: {exc}") from exc
            if v.shape not in ((2,), (3,)) or not np.all(np.isfinite(v)):
                raise ValueError(
                    "precurvature(t) must return 2 or 3 finite numbers [1/m], got "
                    f"{v.tolist()!r}"
                )
            return None
        v = np.atleast_1d(np.asarray(pc, dtype=float)).ravel()
        if v.shape == (1,):
            v = np.array([v[0], 0.0, 0.0])
        elif v.shape == (2,):
            v = np.array([v[0], v[1], 0.0])
        elif v.shape != (3,):
            raise ValueError(
                f"precurvature must be a float, a 2- or 3-vector [1/m] or a callable, got {pc!r}"
            )
        if not np.all(np.isfinite(v)):
            raise ValueError(f"precurvature must be finite [1/m], got {pc!r}")
        return (float(v[0]), float(v[1]), float(v[2]))

    # ---- derived quantities: the one place where EI and GJ of the annulus are computed ----
    @property
    def length(self) -> float:
        """Total length L = straight + curved [m]."""
        return float(self.straight_length + self.curved_length)

    @property
    def shear(self) -> float:
        """Shear modulus G [Pa] (given, or E / (2 (1 + nu)))."""
        if self.shear_modulus is not None:
            return float(self.shear_modulus)
        return float(self.youngs_modulus) / (2.0 * (1.0 + float(self.poisson_ratio)))  # type: ignore[arg-type]

    @property
    def poisson(self) -> float:
        """Poisson ratio nu = E / (2 G) - 1."""
        return float(self.youngs_modulus) / (2.0 * self.shear) - 1.0

    @property
    def second_moment(self) -> float:
        """Second moment of area of the annulus I = pi (OD^4 - ID^4) / 64 [m^4]."""
        return math.pi * (self.outer_diameter**4 - self.inner_diameter**4) / 64.0

    @property
    def polar_moment(self) -> float:
        """Polar moment of the annulus J = 2 I [m^4]."""
        return 2.0 * self.second_moment

    @property
    def bending_stiffness(self) -> float:
        """EI [N m^2]."""
        return float(self.youngs_modulus) * self.second_moment

    @property
    def torsional_stiffness(self) -> float:
        """GJ [N m^2]."""
        return self.shear * self.polar_moment

    @property
    def area(self) -> float:
        """Cross-section area of the annulus pi (OD^2 - ID^2) / 4 [m^2]."""
        return math.pi * (self.outer_diameter**2 - self.inner_diameter**2) / 4.0

    @property
    def linear_density(self) -> float:
        """Mass per length density x area [kg/m] (its weight per length is this times g)."""
        return float(self.density) * self.area

    @property
    def constant_precurvature(self) -> tuple[float, float, float] | None:
        """The precurvature (ux, uy, uz) [1/m] if it is constant, else None."""
        return self._const_u

    def precurvature_at(self, t: ArrayLike) -> NDArray[np.float64]:
        """Precurvature (ux, uy, uz) [1/m] at curved-part coordinates ``t`` [m].

        Parameters
        ----------
        t : (k,) array_like
            Arc length from the start of the curved part [m].

        Returns
        -------
        (k, 3) ndarray
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if self._const_u is not None:
            return np.broadcast_to(np.array(self._const_u), (t.size, 3)).copy()
        pc = self.precurvature
        assert callable(pc)
        if isinstance(pc, PiecewisePrecurvature):
            return pc.evaluate(t)
        out = np.zeros((t.size, 3))
        for k, tk in enumerate(t):
            v = np.asarray(pc(float(tk)), dtype=float).ravel()
            out[k, : v.size] = v
        if not np.all(np.isfinite(out)):
            raise ValueError(f"precurvature(t) of tube {self.name!r} returned non-finite values")
        return out

    def with_(self, **changes: Any) -> Tube:
        """A copy with some fields replaced (validated again)."""
        fields: dict[str, Any] = {
            "outer_diameter": self.outer_diameter,
            "inner_diameter": self.inner_diameter,
            "youngs_modulus": self.youngs_modulus,
            "shear_modulus": self.shear_modulus,
            "poisson_ratio": self.poisson_ratio,
            "straight_length": self.straight_length,
            "curved_length": self.curved_length,
            "precurvature": self.precurvature,
            "precurvature_breaks": self.precurvature_breaks,
            "name": self.name,
            "density": self.density,
        }
        if "precurvature" in changes and "precurvature_breaks" not in changes:
            # a new callable keeps the old breaks (a scaled or wrapped precurvature is not smooth
            # where the original was not; a spare node costs only a step) plus its own; a
            # constant one has none
            fields["precurvature_breaks"] = (
                self.precurvature_breaks if callable(changes["precurvature"]) else ())
        if "shear_modulus" in changes and changes["shear_modulus"] is not None:
            fields["poisson_ratio"] = None
        if "poisson_ratio" in changes and changes["poisson_ratio"] is not None:
            fields["shear_modulus"] = None
        fields.update(changes)
        return Tube(**fields)


@dataclass(frozen=True)
class Robot:
    """A set of concentric tubes, innermost first.

    Parameters
    ----------
    tubes : sequence of Tube
        Innermost first. Each tube's outer diameter must be below the next tube's inner diameter.
    name : str
        Optional label.
    """

    tubes: tuple[Tube, ...]
    name: str = ""

    def __post_init__(self) -> None:
        tubes = tuple(self.tubes)
        object.__setattr__(self, "tubes", tubes)
        if len(tubes) == 0:
            raise ValueError("tubes must hold at least one Tube")
        for k, t in enumerate(tubes):
            if not isinstance(t, Tube):
                raise TypeError(f"tubes[{k}] must be a Tube, got {type(t).__name__}")
        for k in range(len(tubes) - 1):
            if not tubes[k].outer_diameter < tubes[k + 1].inner_diameter:
                raise ValueError(
                    f"tubes[{k}].outer_diameter ({tubes[k].outer_diameter!r} m) must be below "
                    f"tubes[{k + 1}].inner_diameter ({tubes[k + 1].inner_diameter!r} m): tubes "
                    "are listed innermost first and must nest"
                )

    @property
    def n(self) -> int:
        """Number of tubes."""
        return len(self.tubes)

    @property
    def lengths(self) -> NDArray[np.float64]:
        """(n,) total tube lengths [m]."""
        return np.array([t.length for t in self.tubes])

    @property
    def straight_lengths(self) -> NDArray[np.float64]:
        """(n,) straight transmission lengths [m]."""
        return np.array([t.straight_length for t in self.tubes])

    @property
    def bending_stiffness(self) -> NDArray[np.float64]:
        """(n,) EI [N m^2]."""
        return np.array([t.bending_stiffness for t in self.tubes])

    @property
    def torsional_stiffness(self) -> NDArray[np.float64]:
        """(n,) GJ [N m^2]."""
        return np.array([t.torsional_stiffness for t in self.tubes])

    @cached_property
    def max_precurvature(self) -> float:
        """Largest precurvature magnitude of any tube component [1/m] (0 for straight tubes),
        sampled at 65 points of each curved part where it varies; sets the default step."""
        kmax = 0.0
        for t in self.tubes:
            if t.constant_precurvature is not None:
                u = np.array([t.constant_precurvature])
            else:
                u = t.precurvature_at(np.linspace(0.0, t.curved_length, 65))
            kmax = max(kmax, float(np.max(np.abs(u))))
        return kmax

    @property
    def all_constant(self) -> bool:
        """True if every tube has constant precurvature (fast batched path)."""
        return all(t.constant_precurvature is not None for t in self.tubes)

    def translation_bounds(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-tube box bounds on beta [m] ignoring the coupling: ``-L_i <= beta_i <= 0``."""
        return -self.lengths, np.zeros(self.n)


def validate_actuation(
    robot: Robot, rotations: ArrayLike, translations: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Check an actuation and return it as float arrays.

    Parameters
    ----------
    robot : Robot
    rotations : (n,) array_like
        Base rotations alpha_i [rad], innermost first, any real value (windings count).
    translations : (n,) array_like or None
        Base positions beta_i [m] relative to the exit, innermost first; None means all zero.
        Requires ``beta_i <= 0`` (bases behind the exit), ``beta_i + L_i >= 0`` (no tube entirely
        behind the exit), ``beta_1 <= beta_2 <= ...`` (inner bases behind outer bases) and
        ``beta_1 + L_1 >= beta_2 + L_2 >= ...`` (inner tips beyond outer tips).

    Raises
    ------
    ActuationError
        Naming the field, the tube and the allowed range.
    """
    n = robot.n
    a = np.asarray(rotations, dtype=float).reshape(-1)
    if a.shape != (n,):
        raise ActuationError(f"rotations must have {n} entries (innermost first), got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ActuationError(f"rotations must be finite [rad], got {a.tolist()}")
    if translations is None:
        b = np.zeros(n)
    else:
        b = np.asarray(translations, dtype=float).reshape(-1)
    if b.shape != (n,):
        raise ActuationError(f"translations must have {n} entries (innermost first), got {b.size}")
    if not np.all(np.isfinite(b)):
        raise ActuationError(f"translations must be finite [m], got {b.tolist()}")
    lengths = robot.lengths
    eps = 1e-12
    for i in range(n):
        if b[i] > eps:
            raise ActuationError(
                f"translations[{i}] = {b[i]!r} m: a tube base must lie behind the exit, "
                f"allowed range [{-lengths[i]!r}, 0] m"
            )
        if b[i] + lengths[i] < -eps:
            raise ActuationError(
                f"translations[{i}] = {b[i]!r} m leaves tube {i} entirely behind the exit; "
                f"allowed range [{-lengths[i]!r}, 0] m"
            )
    for i in range(n - 1):
        if b[i] > b[i + 1] + eps:
            raise ActuationError(
                f"translations[{i}] = {b[i]!r} m must be <= translations[{i + 1}] = "
                f"{b[i + 1]!r} m: an inner tube's base cannot lie ahead of the next tube's base"
            )
        tip_i, tip_o = b[i] + lengths[i], b[i + 1] + lengths[i + 1]
        if tip_i < tip_o - eps:
            raise ActuationError(
                f"tube {i} tip at s = {tip_i!r} m must not lie behind tube {i + 1} tip at "
                f"s = {tip_o!r} m: translations[{i}] must be >= "
                f"{b[i + 1] + lengths[i + 1] - lengths[i]!r} m"
            )
    return a, np.minimum(b, 0.0)
