"""Design space: the torsional coupling of a configuration, and a seeded family of random robots.

Coupling (paper Section 4.3, eq. 32 and 45). For two circularly precurved tubes overlapping
over a length L, the relative twist obeys theta'' = a sin theta (eq. 33) with
a = kappa_1 kappa_2 EI_1 EI_2 (GJ_1 + GJ_2) / (GJ_1 GJ_2 (EI_1 + EI_2)) (eq. 32), and
lambda = L sqrt(a) < pi/2 means a single equilibrium at every rotation (eq. 45).

n tubes. Eliminating bending (eq. 18) shares the curvature among all tubes present,
u = sum_k EI_k w_k / sum_k EI_k, so the torsion equation of tube i reads
GJ_i psi_i'' = (EI_i kappa_i / sum_k EI_k) sum_j EI_j kappa_j sin(psi_i - psi_j). The pair (i, j)
couples with

    a_ij = kappa_i kappa_j EI_i EI_j (1 / GJ_i + 1 / GJ_j) / sum_{k present} EI_k,

which is eq. 32 for n = 2; a third tube's stiffness in the denominator dilutes the pair's
coupling moment, and where the set of tubes present changes along s so does a_ij, so the pair's
lambda_ij is the integral of sqrt(a_ij(s)) over the arc length where both tubes are curved
(beyond the exit). Variable precurvature enters through |u*_xy(s)|.

Transmissions. Linearised about the anti-aligned state (theta = pi, where the solution first
multiplies), delta'' = -a delta with delta'(L) = 0 gives delta = cos(sqrt(a) (L - s)). A
torsionally compliant length l_i between tube i's base and the coupled section (its
transmission behind the exit and any uncoupled part in front of it) turns the fixed proximal
angle into delta(0) = l_eff delta'(0), with l_eff = (l_i GJ_j + l_j GJ_i) / (GJ_i + GJ_j) (the
torques GJ_i tau_i + GJ_j tau_j = 0 balance). A nontrivial solution, i.e. the bifurcation, then
sets in at tan(lambda) = 1 / (sqrt(a) l_eff): lambda* = arctan(1 / (sqrt(a) l_eff)), pi/2
without transmissions and lower with them. The coupling ratio of the pair is
chi_ij = lambda_ij / lambda*_ij (1 at the bifurcation); a configuration's coupling is the
largest over its pairs. For two constant-curvature tubes sharing one coupled section this is the
exact threshold; for more tubes and sections it is the pairwise estimate (the other tubes'
torsion is ignored), which ``scripts/bench_designs.py`` compares with :func:`solver.equilibria`.

Random family (:func:`random_design`): 2-4 nested stock Nitinol tubes (:data:`STOCK_TUBES`,
diametral clearance 0.05-0.30 mm), E 50-70 GPa, nu 0.33, precurvature 2-25 1/m, curved lengths
20-150 mm, straight transmissions, each inner tube 20-120 mm longer than the next; random valid
translations (:func:`random_translations`) and rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _coupling as C
from .problem import Problem, build_problem
from .tubes import Robot, Tube, validate_actuation
from .units import MM

__all__ = ["Coupling", "coupling", "pair_coupling", "max_coupling_ratio", "STOCK_TUBES",
           "random_design", "random_translations", "random_configuration", "Design"]

#: Stock superelastic Nitinol wire and tube sizes (outer, inner diameter) [m], as sold by the
#: common tubing suppliers (inner diameter 0: a solid wire).
STOCK_TUBES: tuple[tuple[float, float], ...] = tuple((od * MM, idm * MM) for od, idm in (
    (0.30, 0.0), (0.40, 0.0), (0.50, 0.0), (0.41, 0.29), (0.51, 0.38), (0.64, 0.51),
    (0.80, 0.50), (0.89, 0.71), (1.02, 0.84), (1.14, 0.94), (1.30, 0.95), (1.40, 1.20),
    (1.60, 1.37), (1.78, 1.50), (1.90, 1.50), (2.16, 1.88), (2.39, 2.01), (2.54, 2.29),
    (3.00, 2.67),
))

#: Diametral clearance between a tube and the next one out [m] (inner diameter of the outer
#: minus outer diameter of the inner).
CLEARANCE = (0.05 * MM, 0.30 * MM)
PRECURVATURE = (2.0, 25.0)
CURVED_LENGTH = (20 * MM, 150 * MM)
STRAIGHT_OUTER = (20 * MM, 150 * MM)
EXTRA_LENGTH = (20 * MM, 120 * MM)
YOUNGS = (50e9, 70e9)
POISSON = 0.33


@dataclass(frozen=True, kw_only=True)
class Coupling:
    """Torsional coupling of every tube pair in one configuration (module docstring).

    Attributes
    ----------
    lam : (n, n) ndarray
        lambda_ij = integral of sqrt(a_ij) over the coupled length (the paper's L sqrt(a)) [-];
        symmetric, zero diagonal and for pairs that never are curved together beyond the exit.
    critical : (n, n) ndarray
        lambda*_ij = arctan(1 / (sqrt(a_ij) l_eff)) [-], the bifurcation value with the pair's
        proximal torsional compliance (pi / 2 without; NaN where lam is 0).
    ratio : (n, n) ndarray
        chi_ij = lam / critical [-] (0 where uncoupled); 1 at the bifurcation.
    """

    lam: NDArray[np.float64]
    critical: NDArray[np.float64]
    ratio: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("lam", "critical", "ratio"):
            v = np.asarray(getattr(self, name), dtype=float)
            if v.ndim != 2 or v.shape[0] != v.shape[1]:
                raise ValueError(f"{name} must be a square (n, n) array, got shape {v.shape}")

    @property
    def max_ratio(self) -> float:
        """Largest chi_ij [-]: < 1 predicts a single equilibrium at every rotation."""
        return float(np.max(self.ratio)) if self.ratio.size else 0.0

    @property
    def max_lam(self) -> float:
        """Largest lambda_ij [-] (pi / 2 is the bifurcation without transmissions)."""
        return float(np.max(self.lam)) if self.lam.size else 0.0


def coupling(robot: Robot, translations: ArrayLike | None = None) -> Coupling:
    """Pairwise torsional coupling of ``robot`` at base translations ``translations`` [m].

    Independent of the rotations. See the module docstring for the definitions.
    """
    lam, crit = pair_coupling(build_problem(robot, np.zeros(robot.n), translations))
    ratio = np.where(lam > 0, lam / np.where(np.isfinite(crit), crit, 1.0), 0.0)
    return Coupling(lam=lam, critical=crit, ratio=ratio)


def pair_coupling(prob: Problem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lambda_ij, lambda*_ij), each (n, n), of a discretised problem (:func:`coupling`)."""
    return C.pair_coupling(prob.s, prob.present, prob.ustar, prob.EI, prob.GJ,
                           prob.translations)


def max_coupling_ratio(prob: Problem) -> float:
    """Largest chi_ij = lambda_ij / lambda*_ij of a discretised problem (0 if uncoupled)."""
    return float(C.max_ratio(prob.s, prob.present, prob.ustar, prob.EI, prob.GJ,
                             prob.translations))


@dataclass(frozen=True, kw_only=True)
class Design:
    """A robot with one actuation: ``rotations`` [rad], ``translations`` [m] (innermost first)
    and its :class:`Coupling`."""

    robot: Robot
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    coupling: Coupling

    def __post_init__(self) -> None:
        validate_actuation(self.robot, self.rotations, self.translations)


def _nested_sizes(rng: np.random.Generator, n: int) -> list[tuple[float, float]] | None:
    """n stock sizes, innermost first, each fitting in the next with the clearance window."""
    chain = [STOCK_TUBES[int(rng.integers(len(STOCK_TUBES)))]]
    for _ in range(n - 1):
        od_in = chain[-1][0]
        fits = [t for t in STOCK_TUBES
                if CLEARANCE[0] - 1e-12 <= t[1] - od_in <= CLEARANCE[1] + 1e-12]
        if not fits:
            return None
        chain.append(fits[int(rng.integers(len(fits)))])
    return chain


def random_design(rng: np.random.Generator, n: int) -> Robot:
    """A random robot of ``n`` (2-4) nested stock Nitinol tubes (module docstring ranges)."""
    if n not in (2, 3, 4):
        raise ValueError(f"n must be 2, 3 or 4 tubes, got {n!r}")
    sizes = None
    while sizes is None:
        sizes = _nested_sizes(rng, n)
    lengths = np.empty(n)
    curved = rng.uniform(*CURVED_LENGTH, n)
    lengths[-1] = curved[-1] + rng.uniform(*STRAIGHT_OUTER)
    for i in range(n - 2, -1, -1):
        lengths[i] = lengths[i + 1] + rng.uniform(*EXTRA_LENGTH)
    curved = np.minimum(curved, lengths)
    kappa = rng.uniform(*PRECURVATURE, n)
    tubes = tuple(
        Tube(outer_diameter=od, inner_diameter=idm, youngs_modulus=float(rng.uniform(*YOUNGS)),
             poisson_ratio=POISSON, straight_length=float(lengths[i] - curved[i]),
             curved_length=float(curved[i]), precurvature=float(kappa[i]), name=f"tube{i + 1}")
        for i, (od, idm) in enumerate(sizes))
    return Robot(tubes, name=f"random{n}")


def random_translations(robot: Robot, rng: np.random.Generator) -> NDArray[np.float64]:
    """Random valid base translations [m]: the outermost tube's base in
    [-(straight + 0.7 curved), 0], each inner base uniform between the lowest value that keeps
    its tip beyond the next tube's tip and the next tube's base."""
    n = robot.n
    L = robot.lengths
    ls = robot.straight_lengths
    beta = np.empty(n)
    beta[-1] = -rng.uniform(0.0, ls[-1] + 0.7 * (L[-1] - ls[-1]))
    for i in range(n - 2, -1, -1):
        lo = beta[i + 1] + L[i + 1] - L[i]
        beta[i] = rng.uniform(lo, beta[i + 1])
    return beta


def random_configuration(rng: np.random.Generator, n: int) -> Design:
    """A random robot of ``n`` tubes with random valid translations and rotations in
    [-pi, pi)."""
    robot = random_design(rng, n)
    beta = random_translations(robot, rng)
    alpha = rng.uniform(-np.pi, np.pi, n)
    return Design(robot=robot, rotations=alpha, translations=beta,
                  coupling=coupling(robot, beta))
