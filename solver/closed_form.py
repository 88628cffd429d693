"""Closed-form torsional equilibria of two circularly precurved tubes (paper Sections 4.2-4.3, 5.1).

This module is the independent cross-check of the numeric shooting solver: it uses only the
analytical solution of the two-tube problem (Jacobi elliptic functions, scipy.special) and a
scalar root finder (scipy.optimize.brentq). It never calls :func:`solver.solve`.

Problem (eq. 30-33). Two tubes (1 = inner wire, 2 = outer tube) with constant precurvatures
``kappa_i`` about their material x axes overlap along a curved link ``s in [0, L]`` [m]. The
relative twist ``theta = psi_2 - psi_1`` [rad] obeys the pendulum equation::

    theta'' = a sin(theta),      a = kappa_1 kappa_2 EI_1 EI_2 (GJ_1 + GJ_2)
                                     / (GJ_1 GJ_2 (EI_1 + EI_2))            (eq. 32-33)

with ``theta'(L) = 0`` at the outer tube's tip (natural condition, eq. 34) and, at ``s = 0``,
either ``theta(0) = theta_0 = alpha_2 - alpha_1`` (no transmissions, eq. 43) or the transmission
condition of eq. 46 (straight transmissions of lengths D_1, D_2 [m] between the actuators and
``s = 0``).

Closed form used here (eq. 36-42 rewritten). With ``theta_L = theta(L)`` in ``[0, 2 pi]``,
``gamma_L = theta_L - pi`` (eq. 36 with n = -1, so that ``-pi <= gamma_L <= pi``),
``k = sin(gamma_L / 2)``, ``k' = cos(gamma_L / 2) = sin(theta_L / 2) >= 0``, parameter
``m = k^2`` and ``u = sqrt(a) (L - s)`` (the paper's ``sqrt(a) sigma``, eq. 42)::

    theta(s)  = 2 atan2(k', -k cn(u | m))                                    (eq. 42)
    theta'(s) = 2 sqrt(a) k k' sn(u | m) / dn(u | m)                         (eq. 41)

This is the paper's ``2 asin(k sn(F(Phi(L), k) +- sqrt(a) sigma, k)) - pi (1 + 2n)`` with
``Phi(L) = pi/2`` (``F(pi/2, k) = K(k)``) and the identities ``sn(K - u) = cd(u)``,
``dn(K - u) = k' / dn(u)`` (so the +- sign of eq. 41-42 drops out: cd is even). The atan2 form is
exact at the trivial solutions (``theta_L = 0``: ``k' = 0``, theta = 0; ``theta_L = pi``: ``k = 0``,
theta = pi) and keeps full relative precision near ``theta = 0``, where ``asin`` loses it.

The family is lifted to real ``x = theta_L + 2 pi j`` by ``theta(s; x + 2 pi) = theta(s; x) + 2 pi``
(the ODE is 2 pi periodic); the lifted map is smooth in x, so the returned ``theta(s)`` is the
physical (unwrapped) relative twist, with ``theta(0) = theta_0`` exactly for eq. 43.

Stability (second variation of the energy, Jacobi test). The elastic energy's theta-dependent
part is ``E = GJ_eff int_0^L (theta'^2 / 2 + a (1 - cos theta)) ds (+ transmissions)`` with
``GJ_eff = GJ_1 GJ_2 / (GJ_1 + GJ_2)``: its Euler-Lagrange equation is eq. 33, and its minimum is
at ``theta = 0`` (precurvatures aligned). The second variation is
``int (eta'^2 + a cos(theta) eta^2) ds`` with ``eta(0) = 0`` (eq. 43) or the transmission spring
at ``s = 0`` (eq. 46), free at ``s = L``. The Jacobi field that satisfies the free-end condition is
``eta(s) = d theta(s; theta_L) / d theta_L`` (``eta(L) = 1``, ``eta'(L) = 0``): the root is a strict
local energy minimum iff ``eta > 0`` on ``[0, L]`` (no conjugate point) and, with transmissions,
``eta(0) - eta'(0) / beta > 0`` (the transmissions act as a straight, torsion-only extension of
equivalent length ``1 / beta`` on which eta is linear). In particular a stable root has
``d theta(0) / d theta_L = eta(0) > 0``: the left-hand side of eq. 43, ``theta_0 - theta(0)``,
*decreases* through a stable root. At ``theta_0 = pi`` this classifies the trivial root
``theta_L = pi`` (``eta(0) = cos(L sqrt(a)) < 0`` when ``L sqrt(a) > pi / 2``) as unstable and the
two symmetric roots as stable, as the paper states (Section 4.3).

Sign of eq. 46. With ``theta = psi_2 - psi_1`` and ``theta_0 = alpha_2 - alpha_1`` (Section 4.3),
the linear twist of the transmissions and the torque balance give
``theta'(0) - (theta(0) - alpha_2 + alpha_1) (GJ_1 + GJ_2) / (GJ_1 D_2 + GJ_2 D_1) = 0``. The
paper prints ``(theta_0 - alpha_1 + alpha_2)``, which would not reduce to eq. 43 as ``D -> 0``
(it solves the problem for ``-theta_0``); we use the consistent sign (the coefficient is as
printed). The numeric solver, which models the transmissions directly, agrees with this sign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq, minimize_scalar
from scipy.special import ellipj, ellipkinc

from .tubes import Robot

__all__ = [
    "ClosedFormResult",
    "a_parameter",
    "bifurcation_number",
    "has_multiple_solutions",
    "overlap_geometry",
    "lhs_eq43",
    "eq44_integral",
    "two_tube_closed_form",
]

TWO_PI = 2.0 * math.pi
#: Step [rad] of the central difference in theta_L that gives the Jacobi field
#: eta = d theta / d theta_L (truncation ~ h^2 ~ 1e-10 relative, round-off ~ 1e-16 / h ~ 1e-11).
_JACOBI_STEP = 1e-5


# --------------------------------------------------------------------------------------------
# parameters (eq. 32, 45)
# --------------------------------------------------------------------------------------------
def _pair(robot: Robot) -> tuple[float, float]:
    """Validate a two-tube robot with constant precurvature about x; return (kappa_1, kappa_2)."""
    if not isinstance(robot, Robot):
        raise TypeError(f"robot must be a solver.Robot, got {type(robot).__name__}")
    if robot.n != 2:
        raise ValueError(
            f"the closed form (eq. 30-47) needs exactly 2 tubes, robot {robot.name!r} has {robot.n}"
        )
    kappas = []
    for i, tube in enumerate(robot.tubes):
        u = tube.constant_precurvature
        if u is None:
            raise ValueError(
                f"the closed form needs constant precurvature; tube {i} ({tube.name!r}) has a "
                "variable precurvature u*(t)"
            )
        ux, uy, uz = u
        scale = max(abs(ux), 1.0)
        if abs(uy) > 1e-12 * scale or abs(uz) > 1e-12 * scale:
            raise ValueError(
                f"the closed form needs precurvature about the material x axis only "
                f"(uy = uz = 0); tube {i} ({tube.name!r}) has (ux, uy, uz) = {u!r} 1/m"
            )
        kappas.append(ux)
    k1, k2 = kappas
    if not k1 * k2 > 0.0:
        raise ValueError(
            f"the closed form needs kappa_1 kappa_2 > 0 (both tubes curved, same sign), got "
            f"kappa = ({k1!r}, {k2!r}) 1/m; a straight tube decouples the twist, and opposite "
            "signs are the same problem with one tube's base angle shifted by pi"
        )
    return k1, k2


def a_parameter(robot: Robot) -> float:
    """Coefficient ``a`` of the pendulum equation ``theta'' = a sin(theta)`` (eq. 32).

    Parameters
    ----------
    robot : Robot
        Exactly two tubes (inner first) with constant precurvatures ``(kappa_i, 0, 0)`` [1/m],
        ``kappa_1 kappa_2 > 0``.

    Returns
    -------
    float
        ``a = kappa_1 kappa_2 EI_1 EI_2 (GJ_1 + GJ_2) / (GJ_1 GJ_2 (EI_1 + EI_2))`` [1/m^2].

    Raises
    ------
    ValueError
        Not two tubes, variable or out-of-plane precurvature, or ``kappa_1 kappa_2 <= 0``.
    """
    k1, k2 = _pair(robot)
    ei1, ei2 = (float(t.bending_stiffness) for t in robot.tubes)
    gj1, gj2 = (float(t.torsional_stiffness) for t in robot.tubes)
    # eq. 32
    return k1 * k2 * ei1 * ei2 * (gj1 + gj2) / (gj1 * gj2 * (ei1 + ei2))


def _length(overlap_length: float) -> float:
    length = float(overlap_length)
    if not math.isfinite(length) or length <= 0.0:
        raise ValueError(f"overlap_length must be a finite length > 0 [m], got {overlap_length!r}")
    return length


def bifurcation_number(robot: Robot, overlap_length: float) -> float:
    """Dimensionless ``L sqrt(a)`` of eq. 45.

    Parameters
    ----------
    robot : Robot
        See :func:`a_parameter`.
    overlap_length : float
        Length L [m] of the link where both tubes are curved.

    Returns
    -------
    float
        ``L sqrt(a)``; multiple equilibria (and snapping) exist iff it is ``>= pi / 2``.
    """
    return _length(overlap_length) * math.sqrt(a_parameter(robot))


def has_multiple_solutions(robot: Robot, overlap_length: float) -> bool:
    """True iff ``L sqrt(a) >= pi / 2`` (eq. 45): more than one equilibrium at theta_0 = pi."""
    return bifurcation_number(robot, overlap_length) >= 0.5 * math.pi


def overlap_geometry(
    robot: Robot, translations: ArrayLike
) -> tuple[float, tuple[float, float]]:
    """Overlapped curved length and transmission lengths (Section 5.1, Fig. 7) of an actuation.

    The both-curved link starts where the later of the two curved parts starts (at the exit
    ``s = 0`` at the earliest: behind it the tubes are held straight) and ends at the first tip.
    Proximal of it at least one tube is straight, so both twists are linear in s there (the trivial
    solution of eq. 24); hence ``D_i`` runs from tube i's actuator to the start of the link and
    includes any link in which only the other tube is curved.

    Parameters
    ----------
    robot : Robot
        Two tubes, innermost first.
    translations : (2,) array_like
        Base positions beta_i <= 0 [m] (innermost first), as for :func:`solver.solve`.

    Returns
    -------
    overlap_length : float
        Length [m] of the both-curved link.
    transmission_lengths : tuple of 2 floats
        ``(D_1, D_2)`` [m]: arc length from each actuator to the start of the link.

    Raises
    ------
    ValueError
        Not two tubes, or the curved parts do not overlap beyond the exit.
    """
    if robot.n != 2:
        raise ValueError(f"overlap_geometry needs exactly 2 tubes, robot has {robot.n}")
    beta = np.asarray(translations, dtype=float).reshape(-1)
    if beta.shape != (2,) or not np.all(np.isfinite(beta)):
        raise ValueError(f"translations must be 2 finite base positions [m], got {translations!r}")
    start = max(0.0, *(b + t.straight_length for b, t in zip(beta, robot.tubes, strict=True)))
    end = min(b + t.length for b, t in zip(beta, robot.tubes, strict=True))
    if not end > start:
        raise ValueError(
            f"the curved parts do not overlap beyond the exit (both-curved link would span "
            f"[{start!r}, {end!r}] m) for translations {beta.tolist()!r} m"
        )
    return end - start, (float(start - beta[0]), float(start - beta[1]))


# --------------------------------------------------------------------------------------------
# the analytical family of solutions (eq. 36-42), lifted to real theta_L
# --------------------------------------------------------------------------------------------
def _family(u: NDArray[np.float64], x: float | NDArray[np.float64], rs: float):
    """theta and d theta / ds of the solution with theta(L) = x, theta'(L) = 0.

    Parameters
    ----------
    u : array
        ``sqrt(a) (L - s)`` (the paper's ``sqrt(a) sigma``, eq. 42), >= 0; broadcast with x.
    x : array
        Lifted distal angle theta(L) [rad] (any real value).
    rs : float
        sqrt(a) [1/m].

    Returns
    -------
    theta, theta_dot : arrays
        theta(s) [rad] (lifted: ``theta(s; x + 2 pi) = theta(s; x) + 2 pi``) and theta'(s) [rad/m].
    """
    j = np.floor(x / TWO_PI)
    t = x - TWO_PI * j  # theta_L in [0, 2 pi]
    k = np.sin(0.5 * (t - math.pi))  # eq. 36 with n = -1: k = sin(gamma_L / 2), exact 0 at pi
    kp = np.sin(0.5 * t)  # k' = cos(gamma_L / 2) >= 0, exact 0 at theta_L = 0
    m = np.clip(k * k, 0.0, 1.0)
    sn, cn, dn, _ = ellipj(u, m)  # eq. 40
    theta = 2.0 * np.arctan2(kp, -k * cn) + TWO_PI * j  # eq. 42 (see module docstring)
    theta_dot = 2.0 * rs * k * kp * sn / dn  # eq. 41 (= 2 k sqrt(a) cn(K - u))
    return theta, theta_dot


def _check_theta0(theta0: float, name: str = "theta0") -> float:
    try:
        value = float(theta0)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite angle [rad], got {theta0!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite angle [rad], got {theta0!r}")
    return value


def lhs_eq43(
    robot: Robot, theta_L: ArrayLike, theta0: float, overlap_length: float | None = None
) -> NDArray[np.float64]:
    """Left-hand side of eq. 43, ``theta_0 - theta(0; theta_L)``, vectorised (paper Fig. 4).

    Parameters
    ----------
    robot : Robot
        See :func:`a_parameter`.
    theta_L : (k,) array_like
        Trial distal angles theta(L) [rad]; reduced modulo 2 pi to ``[0, 2 pi)``.
    theta0 : float
        Proximal angle ``alpha_2 - alpha_1`` [rad]; reduced modulo 2 pi to ``[0, 2 pi)``.
    overlap_length : float, optional
        L [m]; default: the outer tube's curved length.

    Returns
    -------
    (k,) ndarray
        ``theta_0 - theta(0)`` [rad] in ``(-2 pi, 2 pi)``; zero at the equilibria. Continuous on
        ``(0, 2 pi)``; it tends to ``theta_0 - 2 pi`` as ``theta_L -> 2 pi`` and equals
        ``theta_0`` at ``theta_L = 0``.
    """
    rs = math.sqrt(a_parameter(robot))
    length = _length(robot.tubes[1].curved_length if overlap_length is None else overlap_length)
    t0 = _check_theta0(theta0) % TWO_PI
    x = np.asarray(theta_L, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError("theta_L must be finite angles [rad]")
    x = np.mod(x, TWO_PI)
    x = np.where(x >= TWO_PI, 0.0, x)
    theta_0, _ = _family(np.full_like(x, rs * length), x, rs)
    return t0 - theta_0


def eq44_integral(theta_L: ArrayLike) -> NDArray[np.float64]:
    """``|int_0^Phi(L) dPhi / sqrt(1 - k^2 sin^2 Phi)|`` of eq. 44 for theta_0 = pi (Fig. 5).

    For theta_0 = pi, ``gamma(0) = 0`` so ``Phi(0) = 0``, and ``Phi(L) = pi / 2`` (eq. 37 with
    ``gamma = gamma_L``): the integral is the complete ``K(k) = F(pi/2, k)`` with
    ``k^2 = sin^2((theta_L - pi) / 2) = cos^2(theta_L / 2)``, hence ``>= pi / 2`` (eq. 44); by
    eq. 39 a non-trivial root of eq. 43 at theta_0 = pi satisfies ``L sqrt(a) = K(k)`` (or an odd
    multiple of it).

    Parameters
    ----------
    theta_L : (k,) array_like
        Distal angles [rad].

    Returns
    -------
    (k,) ndarray
        The integral (dimensionless); ``inf`` at ``theta_L = 0 (mod 2 pi)`` (separatrix) and,
        following the paper ("zero by definition"), exactly 0 at the trivial root
        ``theta_L = pi (mod 2 pi)`` (its limit as ``theta_L -> pi`` is ``pi / 2``).
    """
    x = np.mod(np.asarray(theta_L, dtype=float), TWO_PI)
    m = np.sin(0.5 * (x - math.pi)) ** 2
    out = ellipkinc(0.5 * math.pi, m)  # eq. 39/44: F(Phi(L) = pi/2, k) - F(Phi(0) = 0, k)
    return np.where(x == math.pi, 0.0, out)


# --------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False, kw_only=True)
class ClosedFormResult:
    """All closed-form equilibria of a two-tube robot at one input angle.

    Attributes
    ----------
    theta_L : (k,) ndarray
        Distal relative twist theta(L) [rad] of each equilibrium, in ``[0, 2 pi)``, sorted.
    stable : (k,) ndarray of bool
        True for strict local energy minima (Jacobi test, see the module docstring).
    a : float
        Eq. 32 [1/m^2].
    overlap_length : float
        L [m]: length of the both-curved link, ``s in [0, L]``.
    theta0 : float
        Input angle ``alpha_2 - alpha_1`` [rad] as given (with transmissions: at the actuators).
    transmission_lengths : tuple of 2 floats or None
        ``(D_1, D_2)`` [m] (eq. 46), or None for eq. 43.
    theta_lifted : (k,) ndarray
        The same roots as real (unwrapped) angles [rad]: ``theta_L + 2 pi j``, the physical
        theta(L) for which ``theta(s)`` below is continuous and consistent with ``theta0``.
    slope : (k,) ndarray
        Derivative of the root function (eq. 43: ``theta_0 - theta(0)``; eq. 46: its left-hand
        side) with respect to theta_L at each root (dimensionless for eq. 43, [1/m] for eq. 46);
        negative at stable roots.
    torsional_stiffness : (2,) ndarray
        GJ_1, GJ_2 [N m^2].
    """

    theta_L: NDArray[np.float64]
    stable: NDArray[np.bool_]
    a: float
    overlap_length: float
    theta0: float
    transmission_lengths: tuple[float, float] | None
    theta_lifted: NDArray[np.float64]
    slope: NDArray[np.float64]
    torsional_stiffness: NDArray[np.float64]

    @property
    def n_roots(self) -> int:
        """Number of equilibria k."""
        return int(self.theta_L.size)

    def _u(self, s: ArrayLike) -> NDArray[np.float64]:
        s_arr = np.asarray(s, dtype=float)
        length = self.overlap_length
        tol = 1e-12 * max(1.0, length)
        if not np.all(np.isfinite(s_arr)) or np.any(s_arr < -tol) or np.any(s_arr > length + tol):
            raise ValueError(f"s must lie in the overlap [0, {length!r}] m")
        return math.sqrt(self.a) * np.clip(length - s_arr, 0.0, length)

    def _x(self, root_index: int) -> float:
        idx = int(root_index)
        if not -self.n_roots <= idx < self.n_roots:
            raise IndexError(f"root_index {root_index!r} out of range for {self.n_roots} roots")
        return float(self.theta_lifted[idx])

    def theta(self, s: ArrayLike, root_index: int) -> NDArray[np.float64]:
        """Relative twist theta(s) = psi_2 - psi_1 [rad] of one equilibrium (eq. 41-42).

        Parameters
        ----------
        s : (m,) array_like
            Arc length from the start of the overlap [m], ``0 <= s <= L``.
        root_index : int
            Index into ``theta_L``.

        Returns
        -------
        (m,) ndarray
            Unwrapped theta(s) [rad]; ``theta(L) = theta_lifted[root_index]`` and, without
            transmissions, ``theta(0) = theta0``.
        """
        th, _ = _family(self._u(s), self._x(root_index), math.sqrt(self.a))
        return th

    def theta_dot(self, s: ArrayLike, root_index: int) -> NDArray[np.float64]:
        """d theta / ds [rad/m] of one equilibrium (eq. 41); zero at ``s = L``. Shapes as theta."""
        _, thd = _family(self._u(s), self._x(root_index), math.sqrt(self.a))
        return thd

    def jacobi_field(self, s: ArrayLike, root_index: int) -> tuple[NDArray, NDArray]:
        """Jacobi field eta(s) = d theta(s) / d theta_L and its s-derivative.

        Parameters
        ----------
        s : (m,) array_like
            Arc length [m] in ``[0, L]``.
        root_index : int

        Returns
        -------
        eta, eta_dot : (m,) ndarray
            eta [1] (``eta(L) = 1``) and d eta / ds [1/m] (``eta'(L) = 0``), by a central
            difference of the closed form in theta_L.
        """
        return _jacobi(self._u(s), self._x(root_index), math.sqrt(self.a))

    def twists(self, s: ArrayLike, root_index: int, rotations: ArrayLike) -> NDArray[np.float64]:
        """Absolute twist angles psi_1(s), psi_2(s) [rad] along the overlap.

        The common mode ``(GJ_1 psi_1 + GJ_2 psi_2) / (GJ_1 + GJ_2)`` carries no torque (the total
        axial torque vanishes: free tips), so it is constant; the transmissions (if any) are
        twisted linearly by the torque ``T = GJ_eff theta'(0)`` (eq. 46).

        Parameters
        ----------
        s : (m,) array_like
            Arc length [m] in ``[0, L]``.
        root_index : int
        rotations : (2,) array_like
            Base rotations alpha_1, alpha_2 [rad]; ``alpha_2 - alpha_1`` must equal ``theta0``.

        Returns
        -------
        (2, m) ndarray
            psi_1(s), psi_2(s) [rad].
        """
        alpha = np.asarray(rotations, dtype=float).reshape(-1)
        if alpha.shape != (2,) or not np.all(np.isfinite(alpha)):
            raise ValueError(f"rotations must be 2 finite angles [rad], got {rotations!r}")
        if abs((alpha[1] - alpha[0]) - self.theta0) > 1e-12 * max(1.0, abs(self.theta0)):
            raise ValueError(
                f"rotations give alpha_2 - alpha_1 = {alpha[1] - alpha[0]!r} rad, but this result "
                f"was computed for theta0 = {self.theta0!r} rad"
            )
        gj1, gj2 = self.torsional_stiffness
        th = np.atleast_1d(self.theta(s, root_index))
        thd0 = float(self.theta_dot(0.0, root_index))
        d1, d2 = (0.0, 0.0) if self.transmission_lengths is None else self.transmission_lengths
        torque = gj1 * gj2 / (gj1 + gj2) * thd0  # T = GJ_2 tau_2 = -GJ_1 tau_1
        psi1_0 = alpha[0] - d1 * torque / gj1
        psi2_0 = alpha[1] + d2 * torque / gj2
        common = (gj1 * psi1_0 + gj2 * psi2_0) / (gj1 + gj2)
        out = np.empty((2, th.size))
        out[0] = common - gj2 / (gj1 + gj2) * th
        out[1] = common + gj1 / (gj1 + gj2) * th
        return out

    def energy(self, root_index: int) -> float:
        """theta-dependent elastic energy [J] of one equilibrium.

        ``GJ_eff int_0^L (theta'^2 / 2 + a (1 - cos theta)) ds + (theta(0) - theta0)^2 K_t / 2``
        with ``GJ_eff = GJ_1 GJ_2 / (GJ_1 + GJ_2)`` and transmission stiffness
        ``K_t = GJ_1 GJ_2 / (GJ_1 D_2 + GJ_2 D_1)``. The full elastic energy (eq. 6 plus the
        transmissions) differs from it by a configuration-independent constant, e.g.
        ``EI_eff (kappa_1 - kappa_2)^2 L / 2`` for the overlap, so energy differences between
        roots are physical.
        """
        gj1, gj2 = self.torsional_stiffness
        gj_eff = gj1 * gj2 / (gj1 + gj2)
        length = self.overlap_length
        rs = math.sqrt(self.a)
        # Gauss-Legendre panels of length <= 1 / (4 sqrt(a)); the integrand is analytic
        npan = max(1, math.ceil(4.0 * rs * length))
        xg, wg = np.polynomial.legendre.leggauss(24)
        edges = np.linspace(0.0, length, npan + 1)
        half = 0.5 * np.diff(edges)
        s = (edges[:-1, None] + half[:, None] * (xg[None, :] + 1.0)).ravel()
        w = (half[:, None] * wg[None, :]).ravel()
        th = self.theta(s, root_index)
        thd = self.theta_dot(s, root_index)
        e = gj_eff * float(w @ (0.5 * thd**2 + self.a * (1.0 - np.cos(th))))
        if self.transmission_lengths is not None:
            d1, d2 = self.transmission_lengths
            k_t = gj1 * gj2 / (gj1 * d2 + gj2 * d1)
            e += 0.5 * k_t * (float(self.theta(0.0, root_index)) - self.theta0) ** 2
        return e


def _beta(gj: NDArray[np.float64], lengths: tuple[float, float] | None) -> float | None:
    if lengths is None:
        return None
    gj1, gj2 = gj
    d1, d2 = lengths
    return (gj1 + gj2) / (gj1 * d2 + gj2 * d1)  # eq. 46


def _jacobi(u, x: float, rs: float):
    """eta = d theta / d theta_L and d eta / ds by central differences of the lifted family."""
    h = _JACOBI_STEP
    tp, tdp = _family(u, x + h, rs)
    tm, tdm = _family(u, x - h, rs)
    return (tp - tm) / (2.0 * h), (tdp - tdm) / (2.0 * h)


# --------------------------------------------------------------------------------------------
# roots of eq. 43 / eq. 46-47
# --------------------------------------------------------------------------------------------
def _find_roots(func, grid: NDArray[np.float64]) -> list[float]:
    """All roots of a continuous scalar function sampled on an increasing grid.

    Exact zeros at grid points are kept as they are (the trivial roots lie on the grid); each sign
    change is refined with brentq; a sampled local extremum without a sign change is refined
    with a bounded minimisation, and if the true extremum reaches the axis the pair of close
    roots it hides (near a fold) is refined too.
    """
    f = func(grid)
    roots: list[float] = [float(v) for v in grid[f == 0.0]]

    def refine(lo: float, hi: float) -> float:
        return float(brentq(func, lo, hi, xtol=1e-15, rtol=4.0 * np.finfo(float).eps, maxiter=200))

    for i in range(grid.size - 1):
        if f[i] * f[i + 1] < 0.0:
            roots.append(refine(grid[i], grid[i + 1]))
    for i in range(1, grid.size - 1):
        if f[i] == 0.0 or f[i - 1] * f[i] <= 0.0 or f[i] * f[i + 1] <= 0.0:
            continue
        if (f[i] - f[i - 1]) * (f[i + 1] - f[i]) >= 0.0:
            continue  # not a sampled extremum
        sgn = math.copysign(1.0, f[i])
        res = minimize_scalar(lambda v, sg=sgn: sg * float(func(np.array([v]))[0]),
                              bounds=(grid[i - 1], grid[i + 1]), method="bounded",
                              options={"xatol": 1e-13})
        xm = float(res.x)
        fm = float(func(np.array([xm]))[0])
        if fm == 0.0:
            roots.append(xm)
        elif fm * f[i] < 0.0:
            roots.append(refine(grid[i - 1], xm))
            roots.append(refine(xm, grid[i + 1]))
    roots.sort()
    out: list[float] = []
    for r in roots:
        if not out or r - out[-1] > 1e-12:
            out.append(r)
    return out


def _grid(j_lo: int, j_hi: int, n_scan: int) -> NDArray[np.float64]:
    """Scan grid over periods j_lo..j_hi of theta_L, with 2 pi j and 2 pi j + pi exactly on it."""
    pieces = []
    for j in range(j_lo, j_hi + 1):
        base = TWO_PI * j
        pieces.append(base + np.linspace(0.0, TWO_PI, n_scan + 1))
        pieces.append(np.array([base, base + math.pi, base + TWO_PI]))
    return np.unique(np.concatenate(pieces))


def two_tube_closed_form(
    robot: Robot,
    theta0: float,
    *,
    overlap_length: float | None = None,
    transmission_lengths: ArrayLike | None = None,
    n_scan: int = 2000,
) -> ClosedFormResult:
    """All equilibria of the two-tube circular problem at one input angle (eq. 43 or 46-47).

    Parameters
    ----------
    robot : Robot
        Two tubes (inner wire first) with constant precurvature about x (see :func:`a_parameter`).
    theta0 : float
        ``alpha_2 - alpha_1`` [rad]: relative base rotation (at ``s = 0`` without transmissions,
        at the actuators with them). Any finite real value.
    overlap_length : float, optional
        Length L [m] of the both-curved link; default: the outer tube's curved length.
    transmission_lengths : (2,) array_like, optional
        ``(D_1, D_2)`` >= 0 [m]: arc length from each actuator to the start of the both-curved
        link (see :func:`overlap_geometry`). None (or both zero): no transmissions, eq. 43.
    n_scan : int
        Number of scan intervals per 2 pi of theta_L (sign changes are refined with brentq).

    Returns
    -------
    ClosedFormResult
        All roots (at least one).

    Notes
    -----
    Without transmissions, eq. 43 is solved for the lifted ``x = theta(L)`` in the period
    ``[2 pi j, 2 pi (j + 1)]`` containing ``theta0`` (``theta(0; x)`` maps that period onto itself).
    With transmissions, ``theta(0)`` is not reduced modulo 2 pi: each winding of the transmissions
    is a distinct equilibrium. Since ``|theta'| <= 2 sqrt(a)`` (eq. 34), eq. 46 needs
    ``|theta(0) - theta0| <= 2 sqrt(a) / beta``, which bounds the periods scanned.
    """
    a = a_parameter(robot)
    rs = math.sqrt(a)
    length = _length(robot.tubes[1].curved_length if overlap_length is None else overlap_length)
    th_in = _check_theta0(theta0)
    if isinstance(n_scan, bool) or int(n_scan) != n_scan or int(n_scan) < 16:
        raise ValueError(f"n_scan must be an integer >= 16, got {n_scan!r}")
    n_scan = int(n_scan)
    gj = np.array([float(t.torsional_stiffness) for t in robot.tubes])
    lengths: tuple[float, float] | None = None
    if transmission_lengths is not None:
        d = np.asarray(transmission_lengths, dtype=float).reshape(-1)
        if d.shape != (2,) or not np.all(np.isfinite(d)) or np.any(d < 0.0):
            raise ValueError(
                "transmission_lengths must be 2 finite lengths >= 0 [m] (D_1, D_2), got "
                f"{transmission_lengths!r}"
            )
        if d[0] > 0.0 or d[1] > 0.0:
            lengths = (float(d[0]), float(d[1]))
    beta = _beta(gj, lengths)
    u_len = rs * length

    if beta is None:
        def func(x):  # eq. 43: theta_0 - theta(0; theta_L)
            th, _ = _family(np.full_like(x, u_len), x, rs)
            return th_in - th

        j0 = math.floor(th_in / TWO_PI)
        j_lo, j_hi = j0, j0
    else:
        def func(x):  # eq. 46-47: theta'(0) - beta (theta(0) - theta0)
            th, thd = _family(np.full_like(x, u_len), x, rs)
            return thd - beta * (th - th_in)

        width = 2.0 * rs / beta
        j_lo = math.floor((th_in - width) / TWO_PI)
        j_hi = math.floor((th_in + width) / TWO_PI)

    grid = _grid(j_lo, j_hi, n_scan)
    roots = np.array(_find_roots(func, grid))
    if roots.size == 0:  # cannot happen for a continuous function with f(lo) >= 0 > f(hi)
        raise RuntimeError("no root of the boundary condition found; this is a bug")

    # stability: Jacobi field eta = d theta / d theta_L positive on [0, L] (no conjugate point)
    # on a grid fine enough that two zeros of eta never share a cell: zeros of eta'' = a cos(theta)
    # eta are at least pi / sqrt(a) apart (Sturm comparison with eta'' = -a eta).
    n_s = max(64, math.ceil(16.0 * u_len / math.pi))
    u_grid = np.linspace(0.0, u_len, n_s + 1)  # u = sqrt(a) (L - s): u_len is s = 0
    stable = np.empty(roots.size, dtype=bool)
    slope = np.empty(roots.size)
    for q, x in enumerate(roots):
        eta, eta_dot = _jacobi(u_grid, float(x), rs)
        if beta is None:
            slope[q] = -eta[-1]
            ok = bool(np.all(eta > 0.0))
        else:
            slope[q] = eta_dot[-1] - beta * eta[-1]
            # transmissions: straight extension of length 1/beta on which eta is linear
            ok = bool(np.all(eta > 0.0)) and (eta[-1] - eta_dot[-1] / beta) > 0.0
        stable[q] = ok

    theta_L = np.mod(roots, TWO_PI)
    theta_L = np.where(theta_L >= TWO_PI, 0.0, theta_L)
    order = np.argsort(theta_L, kind="stable")
    return ClosedFormResult(
        theta_L=theta_L[order],
        stable=stable[order],
        a=a,
        overlap_length=length,
        theta0=th_in,
        transmission_lengths=lengths,
        theta_lifted=roots[order],
        slope=slope[order],
        torsional_stiffness=gj,
    )
