"""Externally loaded robots: tip force and moment, gravity, distributed force; Jacobians.

Rucker, Jones and Webster, "A geometrically exact model for externally loaded concentric-tube
continuum robots", IEEE T-RO 26(5), 2010: every tube bends with the backbone (shared bending from
the total internal moment) and twists on its own; the internal force and moment obey the
Cosserat equilibrium ``n' = -f``, ``m' = -p' x n`` (no distributed moment) along s >= 0. Behind
the exit the tubes are held straight in their transmissions (eq. 46 of the unloaded model) and
carry no load. The equations and their discretisation are in :mod:`solver._loaded_kernels`.

All loads are given in the base (exit) frame: origin at the exit, +z the backbone tangent there
(the world frame of :class:`solver.SolveResult`). They are dead loads: fixed in that frame
whatever the robot's shape.

Stability under load: the Jacobi (conjugate-point) test of the second variation, integrated
backwards from the tips with the linearised distal conditions (:func:`_loaded_kernels.stability`).
It is the energy criterion for conservative loads (tip force, weight, distributed force); a tip
moment fixed in space is not conservative in 3D, so with a tip moment ``stable`` is the same
test of the linearised equilibrium equations (it still changes sign at every fold) but carries no
energy statement.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from . import _loaded_kernels as LK
from .problem import Problem, auto_step, step_fractions
from .solve import _MESSAGES, SolveResult
from .tubes import Robot

__all__ = ["Loads", "LoadedProblem", "TipJacobian", "jacobian", "loaded_problem",
           "solve_loaded_problem"]

DistributedForce = ArrayLike | Callable[[float], ArrayLike] | None


def _vector(name: str, value: ArrayLike, unit: str) -> tuple[float, float, float]:
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = np.full(1, np.nan)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be 3 finite numbers [{unit}] in the base frame, "
                         f"got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True, kw_only=True)
class Loads:
    """External loads on the robot, in the base (exit) frame.

    Parameters
    ----------
    tip_force : (3,) array_like
        Force at the robot's distal end (the innermost tube's tip) [N].
    tip_moment : (3,) array_like
        Moment at the distal end [N m]; its axial part twists the innermost tube.
    gravity : (3,) array_like
        Gravitational acceleration [m/s^2] (e.g. (0, -9.81, 0)); each tube's weight
        ``density x area x g`` [N/m] acts where the tube is beyond the exit.
    distributed_force : None, (3,) array_like or callable
        Extra force per length along the backbone [N/m]: a constant vector or a callable
        ``s -> (3,)`` of the arc length s [m] (0 <= s <= the robot's length), on the whole
        exposed backbone.
    """

    tip_force: ArrayLike = (0.0, 0.0, 0.0)  # stored as a tuple of 3 floats
    tip_moment: ArrayLike = (0.0, 0.0, 0.0)
    gravity: ArrayLike = (0.0, 0.0, 0.0)
    distributed_force: DistributedForce = None
    _fd_const: tuple[float, float, float] | None = field(init=False, repr=False, compare=False,
                                                         default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tip_force", _vector("tip_force", self.tip_force, "N"))
        object.__setattr__(self, "tip_moment", _vector("tip_moment", self.tip_moment, "N m"))
        object.__setattr__(self, "gravity", _vector("gravity", self.gravity, "m/s^2"))
        fd = self.distributed_force
        if fd is None:
            return
        if callable(fd):
            try:
                v = np.asarray(fd(0.0), dtype=float).reshape(-1)
            except Exception as exc:  # noqa: BLE001 - re-raised with the field name
                raise ValueError(f"distributed_force(s) failed at s=0: {exc}") from exc
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise ValueError("distributed_force(s) must return 3 finite numbers [N/m], got "
                                 f"{v.tolist()!r}")
            return
        const = _vector("distributed_force", fd, "N/m")
        object.__setattr__(self, "distributed_force", const)
        object.__setattr__(self, "_fd_const", const)

    @property
    def is_zero(self) -> bool:
        """True if no load acts (a callable distributed force always counts as a load)."""
        fd = self.distributed_force
        parts = np.concatenate([np.ravel(self.tip_force), np.ravel(self.tip_moment),
                                np.ravel(self.gravity)])
        return (not np.any(parts)
                and (fd is None or (self._fd_const is not None and not any(self._fd_const))))

    def distributed_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """(k, 3) distributed force [N/m] at arc lengths s (k,) [m] (zeros if none)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        fd = self.distributed_force
        if fd is None:
            return np.zeros((s.size, 3))
        if self._fd_const is not None:
            return np.broadcast_to(np.array(self._fd_const), (s.size, 3)).copy()
        assert callable(fd)
        out = np.array([np.asarray(fd(float(q)), dtype=float).reshape(3) for q in s])
        if not np.all(np.isfinite(out)):
            raise ValueError("distributed_force(s) returned non-finite values")
        return out

    def scaled(self, factor: float) -> Loads:
        """All loads times ``factor``."""
        return self.blend(Loads(), 1.0 - float(factor)) if factor != 1.0 else self

    def blend(self, other: Loads, t: float) -> Loads:
        """(1 - t) self + t other, field by field (distributed forces too)."""
        t = float(t)
        lin = {k: tuple((1 - t) * a + t * b for a, b in zip(getattr(self, k), getattr(other, k),
                                                              strict=True))
               for k in ("tip_force", "tip_moment", "gravity")}
        fa, fb = self.distributed_force, other.distributed_force
        fd: DistributedForce
        if fa is None and fb is None:
            fd = None
        elif not callable(fa) and not callable(fb):
            va = np.zeros(3) if fa is None else np.asarray(fa, float)
            vb = np.zeros(3) if fb is None else np.asarray(fb, float)
            fd = tuple((1 - t) * va + t * vb)
        else:
            def fd(s: float, _a=self, _b=other, _t=t) -> NDArray[np.float64]:
                return (1 - _t) * _a.distributed_at(s)[0] + _t * _b.distributed_at(s)[0]
        return Loads(distributed_force=fd, **lin)


@dataclass(frozen=True, eq=False)
class LoadedProblem:
    """A :class:`~solver.problem.Problem` with its loads sampled on the grid.

    Attributes
    ----------
    base : Problem
    loads : Loads
    weights : (n, 3) weight per length of each tube [N/m]
    fd : (M, 3, 3) distributed force at each step's start, middle and end [N/m]
    nn, nm : (M+1, 3), (M, 3) internal force at the nodes and step midpoints [N]
    tip_index : (n,) node of each tube's tip
    """

    base: Problem
    loads: Loads
    weights: NDArray[np.float64]
    fd: NDArray[np.float64]
    has_fd: bool
    F: NDArray[np.float64]
    Mtip: NDArray[np.float64]
    nn: NDArray[np.float64]
    nm: NDArray[np.float64]
    tip_index: NDArray[np.int64]

    def args(self) -> tuple[Any, ...]:
        p = self.base
        return (p.s, p.present, p.comp, p.ustar, p.EI, p.GJ, p.translations, p.offset, p.trans,
                self.nn, self.nm, self.Mtip, self.tip_index)

    def weighted(self, r: NDArray[np.float64]) -> float:
        wr, _ = LK.weights_of(self.base.s, self.base.EI, self.base.GJ, self.base.present)
        v = np.abs(wr * r)
        return float(np.max(v)) if np.all(np.isfinite(v)) else float("inf")


def loaded_problem(prob: Problem, loads: Loads, max_step: float | None = None) -> LoadedProblem:
    """Sample ``loads`` on the grid of ``prob``.

    With ``max_step`` [m] the single steps the unloaded grid gives all-straight sections (exact
    there without loads) are first split into steps of at most ``max_step`` (None: ``prob`` is
    used as it is, e.g. one that is already refined).
    """
    if max_step is not None:
        s2, p2, c2, u2 = LK.refine_grid(prob.s, prob.present, prob.comp, prob.ustar,
                                        float(max_step))
        if s2.size != prob.s.size:
            prob = replace(prob, s=s2, present=p2, comp=c2, ustar=u2)
    robot = prob.robot
    g = np.array(loads.gravity)
    weights = np.array([t.linear_density * g for t in robot.tubes]).reshape(robot.n, 3)
    s = prob.s
    M = s.size - 1
    has_fd = loads.distributed_force is not None
    if has_fd:
        frac = np.array([0.0, 0.5, 1.0])
        pts = (s[:-1, None] + np.diff(s)[:, None] * frac[None, :]).ravel()
        fd = loads.distributed_at(pts).reshape(M, 3, 3)
    else:
        fd = np.zeros((M, 3, 3))
    F = np.array(loads.tip_force)
    nn, nm = LK.internal_force(s, prob.present, weights, fd, has_fd, F)
    return LoadedProblem(base=prob, loads=loads, weights=weights, fd=fd, has_fd=has_fd, F=F,
                         Mtip=np.array(loads.tip_moment), nn=nn, nm=nm,
                         tip_index=prob.tip_index.astype(np.int64))


def default_step(robot: Robot, loads: Loads, cap: float | None = None,
                 translations: ArrayLike | None = None) -> float:
    """Default largest step [m] under ``loads``: at most the unloaded default's cap
    (:func:`auto_step`) and STEP_KAPPA / (kappa_max + kappa_load), kappa_max the largest
    precurvature and kappa_load a bound of the curvature the loads add, so that h kappa <= 0.1
    for the loaded shape as without loads.

    The bending moment the loads cause at arc length s is at most M(s) = |F| (l - s) + |M| +
    f (l - s)^2 / 2 (l the innermost tip's arc length, F and M the tip force and moment, f the
    total weight and constant distributed force per length), carried by the tubes present
    there, so kappa_load = max_s M(s) / EI(s). Every tube starts at the exit (s = 0) and ends at
    its tip, so EI(s) is the sum over the tubes whose tip lies beyond s, and the maximum is at
    the exit or at a tube's tip. The innermost tube alone carries the tip moment's axial part
    along its whole length, which twists it at up to |M| / GJ_1: |M| / min(EI_1, GJ_1) is always
    included. With ``translations`` (n,) [m] the tips are those of that actuation (for (B, n)
    rows, the smallest of :func:`default_steps`); without, the bound holds for every actuation
    (all tubes but the innermost retracted: l = its length, EI = EI_1).
    """
    rows = None if translations is None else np.asarray(translations, dtype=float)
    if rows is not None and (rows.shape[-1:] != (robot.n,) or not np.all(np.isfinite(rows))):
        rows = None  # malformed: the caller's validation reports it; the bound for any actuation
    return float(np.min(_steps(robot, loads, cap, rows)))


def default_steps(robot: Robot, loads: Loads, translations: ArrayLike,
                  cap: float | None = None) -> NDArray[np.float64]:
    """:func:`default_step` of each row of ``translations`` (B, n) [m]: (B,) steps [m]."""
    rows = np.atleast_2d(np.asarray(translations, dtype=float))
    if rows.shape[-1] != robot.n or rows.ndim != 2 or not np.all(np.isfinite(rows)):
        raise ValueError(f"translations must be finite with shape (B, {robot.n}) [m], got "
                         f"shape {rows.shape}")
    return _steps(robot, loads, cap, rows)


def _steps(robot: Robot, loads: Loads, cap: float | None,
           rows: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """The steps of :func:`default_step`, one per row of ``rows`` (B, n) (one for None)."""
    from .problem import STEP_CAP, STEP_KAPPA

    h = auto_step(robot, cap=STEP_CAP if cap is None else cap)
    h_free = auto_step(robot, cap=np.inf)
    kmax = 0.0 if not np.isfinite(h_free) else STEP_KAPPA / h_free
    lengths = np.asarray(robot.lengths, dtype=float)
    EI = np.array([t.bending_stiffness for t in robot.tubes])
    if rows is None:
        # any actuation: the worst is the innermost tube out alone, the others at the exit
        tips = np.zeros((1, robot.n))
        tips[0, 0] = lengths[0]
    else:
        tips = np.maximum(np.atleast_2d(rows) + lengths, 0.0)
    ell_max = float(np.max(tips))
    g = float(np.linalg.norm(loads.gravity))
    f = g * sum(t.linear_density for t in robot.tubes)
    if loads._fd_const is not None:
        f += float(np.linalg.norm(loads._fd_const))
    elif loads.distributed_force is not None:
        q = np.linspace(0.0, ell_max, 65)
        f += float(np.max(np.linalg.norm(loads.distributed_at(q), axis=1)))
    force = float(np.linalg.norm(loads.tip_force))
    tip_moment = float(np.linalg.norm(loads.tip_moment))
    # candidate maxima at the exit and at every tip short of the innermost one, per row
    ell = tips.max(axis=1, keepdims=True)
    starts = np.concatenate([np.zeros((tips.shape[0], 1)), tips], axis=1)
    beyond = tips[:, None, :] > starts[:, :, None]  # (B, n + 1, n): tube beyond the start
    stiff = (beyond * EI).sum(axis=2)
    keep = (starts < ell) & (stiff > 0.0)
    arm = ell - starts
    moment = force * arm + tip_moment + 0.5 * f * arm**2
    ratio = np.where(keep, moment / np.where(keep, stiff, 1.0), 0.0)
    kappa = ratio.max(axis=1)
    inner = robot.tubes[0]
    kappa = np.maximum(kappa, tip_moment / min(inner.bending_stiffness,
                                               inner.torsional_stiffness))
    with np.errstate(divide="ignore"):
        return np.where(kappa == 0.0, h, np.minimum(h, STEP_KAPPA / (kmax + kappa)))


def unknowns_of(result: SolveResult) -> NDArray[np.float64]:
    """Base unknowns (m_x(0), m_y(0), tau_1(0), ..., tau_n(0)) of a solved state."""
    prob = result.problem
    GJ = prob.GJ if prob is not None else np.ones(result.torsion.shape[0])
    return np.concatenate([result.moment[0, :2], result.torsion[:, 0] / GJ])


def _unloaded_start(prob: Problem, phi: NDArray[np.float64] | None, tol: float, maxiter: int
                    ) -> tuple[NDArray[np.float64], int, int]:
    """Base unknowns of the unloaded equilibrium (from distal angles phi, or the default rule)."""
    a = (prob.s, prob.present, prob.comp, prob.ustar, prob.EI, prob.GJ, prob.translations)
    if phi is None:
        phi, st, _, its, *_ = K.solve_default(*a, prob.rotations, prob.offset, prob.trans,
                                              float(tol), int(maxiter))
    else:
        phi, st, _, its = K.newton(np.asarray(phi, float), *a, prob.offset, prob.trans,
                                   float(tol), int(maxiter))
    if st != K.STATUS_SUCCESS:
        return np.zeros(prob.robot.n + 2), int(st), int(its)
    return LK.base_unknowns(phi, *a, prob.offset, prob.trans), int(st), int(its)


def solve_loaded_problem(prob: Problem, loads: Loads, guess: Any = None, *, tol: float = 1e-10,
                         maxiter: int = 50, check_stability: bool = True,
                         max_step: float | None = None) -> SolveResult:
    """Solve a prepared problem under ``loads`` (see :func:`solver.solve`); ``max_step`` [m]
    refines the all-straight sections (default: the robot's default step)."""
    lp = loaded_problem(prob, loads, default_step(prob.robot, loads,
                                                  translations=prob.translations)
                        if max_step is None else max_step)
    prob = lp.base
    n = prob.robot.n
    args = lp.args()
    x: NDArray[np.float64] | None = None
    status, iters = K.STATUS_MAXITER, 0
    # the Newton's shots store the node states: the answer's last shot leaves them in Y
    Y = np.empty((prob.s.size, 15 + 2 * n))
    have = False
    known: tuple[bool, float] | None = None
    if isinstance(guess, SolveResult) and guess.success and guess.loads is not None:
        x0 = unknowns_of(guess)
        if x0.shape == (n + 2,) and np.all(np.isfinite(x0)):
            xn, status, _, iters, _ = LK.newton_core(x0, 1.0, *args, float(tol), int(maxiter),
                                                     1.0, True, True, Y)
            if status == K.STATUS_SUCCESS:
                x = xn
                have = True
    if x is None:
        if isinstance(guess, SolveResult):
            phi = guess.distal_angles if guess.success else None
        elif guess is None:
            phi = None
        else:
            phi = np.asarray(guess, dtype=float).reshape(-1)
            if phi.shape != (n,) or not np.all(np.isfinite(phi)):
                raise ValueError(f"guess must be {n} finite distal angles [rad], got {guess!r}")
        x0, st0, its0 = _unloaded_start(prob, phi, tol, maxiter)
        iters += its0
        if st0 == K.STATUS_SUCCESS:
            # an unstable full-load answer is replaced inside the kernel whatever
            # check_stability, which only says what is reported
            x, status, _, its1, have, stab, sdet = LK.solve_from_stored(
                x0, *args, float(tol), int(maxiter), Y)
            iters += its1
            if have:
                known = (bool(stab), float(sdet))
        else:
            x, status = x0, st0
    return loaded_result(lp, x, status, iters, tol=tol, check_stability=check_stability,
                         states=Y if have else None, stability=known)


def solve_loaded_direct(prob: Problem, loads: Loads, *, tol: float = 1e-10, maxiter: int = 50,
                        max_step: float | None = None) -> SolveResult:
    """The loaded equilibrium reached from the torsion-free state (:func:`LK.direct_solve`),
    without solving the unloaded one first; stability is always checked (the default rule keeps
    the answer only if stable)."""
    lp = loaded_problem(prob, loads, default_step(prob.robot, loads,
                                                  translations=prob.translations)
                        if max_step is None else max_step)
    Y = np.empty((lp.base.s.size, 15 + 2 * lp.base.robot.n))
    x, status, _, iters = LK.direct_solve(*lp.args(), float(tol), int(maxiter), Y)
    return loaded_result(lp, x, int(status), int(iters), tol=tol, check_stability=True,
                         states=Y if status == K.STATUS_SUCCESS else None)


def loaded_result(lp: LoadedProblem, x: NDArray[np.float64], status: int, iters: int, *,
                  tol: float = 1e-10, check_stability: bool = True,
                  states: NDArray[np.float64] | None = None,
                  stability: tuple[bool, float] | None = None) -> SolveResult:
    """The :class:`SolveResult` of base unknowns x on a loaded problem; ``states`` (M+1, ny):
    the node states of x if a shot already gave them (else one pass without sensitivities);
    ``stability``: (stable, det) of x if already tested (with ``check_stability``)."""
    prob = lp.base
    n = prob.robot.n
    m = prob.s.size
    if states is None:
        Y = np.empty((m, 15 + 2 * n))
        LK.node_states(np.asarray(x, float), *lp.args(), Y)
    else:
        Y = states
    r = LK.residual_of(Y, prob.GJ, lp.Mtip, lp.tip_index)
    residual = lp.weighted(r)
    if status == K.STATUS_SUCCESS and not residual <= 10 * tol + 1e-13:
        status = K.STATUS_MAXITER
    success = status == K.STATUS_SUCCESS and bool(np.all(np.isfinite(Y)))
    if not success and status == K.STATUS_SUCCESS:
        status = K.STATUS_NONFINITE
    tip_index = lp.tip_index
    if success:
        pos = Y[:, LK.IP:LK.IP + 3].copy()
        frames = Y[:, 0:9].reshape(m, 3, 3).copy()
        moment = Y[:, LK.IM:LK.IM + 3].copy()
        psi = Y[:, LK.IPSI:LK.IPSI + n].T.copy()
        tau = Y[:, LK.IPSI + n:LK.IPSI + 2 * n].T.copy()
        beyond = np.arange(m)[None, :] > tip_index[:, None]
        psi[beyond] = np.nan
        tau[beyond] = np.nan
        torsion = prob.GJ[:, None] * tau
        curv = LK.curvature_at_nodes(Y, prob.s, prob.present, prob.ustar, prob.EI)
        force = lp.nn.copy()
        if check_stability and stability is not None:
            stable, sdet = stability
        elif check_stability:
            stable, sdet = LK.stability(Y, prob.s, prob.present, prob.comp, prob.ustar, prob.EI,
                                        prob.GJ, prob.translations, prob.trans, lp.nn, lp.nm,
                                        lp.Mtip, tip_index)
        else:
            stable, sdet = False, float("nan")
        energy = float(LK.energy(Y, prob.s, prob.present, prob.comp, prob.ustar, prob.EI, prob.GJ,
                                 prob.translations, prob.trans, lp.nn, lp.nm, lp.weights, lp.fd,
                                 lp.has_fd, lp.F))
        distal = np.array([psi[i, tip_index[i]] for i in range(n)])
        msg = (f"converged under load: residual {residual:.1e} rad after {iters} Newton "
               "iterations")
    else:
        pos = np.full((m, 3), np.nan)
        frames = np.full((m, 3, 3), np.nan)
        moment = np.full((m, 3), np.nan)
        force = np.full((m, 3), np.nan)
        curv = np.full((m, 3), np.nan)
        psi = np.full((n, m), np.nan)
        torsion = np.full((n, m), np.nan)
        distal = np.full(n, np.nan)
        stable, sdet, energy = False, float("nan"), float("nan")
        msg = f"under load: {_MESSAGES[int(status)]} (residual {residual:.1e} rad, {iters} " \
              "iterations)"
    return SolveResult(
        s=prob.s, positions=pos, frames=frames, twist=psi, torsion=torsion, curvature=curv,
        tip_position=pos[-1].copy(), tip_frame=frames[-1].copy(), tube_tips=pos[tip_index].copy(),
        distal_angles=distal, success=success, status=int(status), message=msg,
        residual=residual, iterations=int(iters), stable=bool(stable), stability_det=float(sdet),
        energy=energy, model=prob.model, rotations=prob.rotations,
        translations=prob.translations, tip_index=tip_index, force=force, moment=moment,
        loads=lp.loads, problem=prob)


# ---- Jacobians --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class TipJacobian:
    """First-order response of the tip pose of one equilibrium.

    The tip pose is the position of the innermost tube's tip and the orientation of that tube's
    material frame there (``frames[-1] @ Rz(twist[0, -1])``); a change of it is the twist
    (dp, dtheta): dp [m] the position change, dtheta [rad] the rotation vector in the base frame
    (dR = [dtheta]^ R).

    Attributes
    ----------
    actuation : (6, 2n) ndarray
        d(dp, dtheta) / d(alpha_1..alpha_n, beta_1..beta_n): rows [m], [rad]; columns per rad,
        per m.
    compliance : (6, 6) ndarray
        d(dp, dtheta) / d(tip force, tip moment): tip twist per tip wrench, [m/N], [m/(N m)],
        [rad/N], [rad/(N m)], at the result's loads.
    success : bool
    message : str
    """

    actuation: NDArray[np.float64]
    compliance: NDArray[np.float64]
    success: bool
    message: str


def _tip_twist(y: NDArray[np.float64], dY: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """(6, k) tip twists (dp, dtheta) of state derivatives dY (ny, k) at the end state y."""
    R = y[0:9].reshape(3, 3)
    out = np.empty((6, dY.shape[1]))
    out[:3] = dY[LK.IP:LK.IP + 3]
    for q in range(dY.shape[1]):
        dR = dY[0:9, q].reshape(3, 3)
        W = dR @ R.T
        out[3:, q] = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        out[3:, q] += R[:, 2] * dY[LK.IPSI, q]
    return out


def jacobian(result: SolveResult) -> TipJacobian:
    """Actuation Jacobian (6 x 2n) and tip compliance (6 x 6) of a solved equilibrium.

    From the shooting sensitivities: the variational equations are integrated with the same RK4
    steps as the state (derivatives of the discrete map), with columns for the base unknowns,
    each rotation (through the proximal condition), each translation (the transmission length,
    the held precurvature, the moved section boundaries as jumps of the right-hand side and the
    weight of the added length) and the tip force (the internal force n everywhere); the tip
    moment enters the distal conditions only. At the solution the implicit-function theorem
    gives d(unknowns) = -J^{-1} dr, and the tip twist follows. A variable precurvature moves
    with its tube: the translation columns then also get the source d f / d u* * d u*/d beta
    along the curved part and the jumps at its breaks. Works for unloaded results too (at zero
    load).

    Parameters
    ----------
    result : SolveResult
        A successful result of :func:`solver.solve` (any loads).

    Returns
    -------
    TipJacobian
    """
    prob: Problem | None = result.problem
    if prob is None or not result.success:
        raise ValueError("jacobian needs a successful SolveResult from solver.solve")
    robot: Robot = prob.robot
    n = robot.n
    loads = result.loads if result.loads is not None else Loads()
    unloaded = result.loads is None or result.loads.is_zero
    # an unloaded result's grid has single steps in all-straight sections: refine them
    lp = loaded_problem(prob, loads, auto_step(robot) if unloaded else None)
    prob = lp.base
    args = lp.args()
    x = unknowns_of(result)
    if unloaded:
        # the unloaded path is a different discretisation: polish on the loaded one
        x, st, _, _, _ = LK.newton(x, 1.0, *args, 1e-13, 20, 1.0)
        if st != K.STATUS_SUCCESS:
            return TipJacobian(np.full((6, 2 * n), np.nan), np.full((6, 6), np.nan), False,
                               "the zero-load shooting did not converge from the result")
    nx = n + 2
    ncol = nx + 2 * n + 3
    ny = 15 + 2 * n
    s = prob.s
    M = s.size - 1
    S0 = np.zeros((ny, ncol))
    dn = np.zeros((M, ncol, 3))
    jumps = np.zeros((M + 1, ncol))
    beta = prob.translations
    tips = beta + robot.lengths
    cst = beta + robot.straight_lengths
    tau0 = x[2:]
    const = robot.all_constant
    for i, tube in enumerate(robot.tubes):
        ca, cb = nx + i, nx + n + i
        S0[LK.IPSI + i, ca] = 1.0
        held = max(0.0, min(0.0, float(tips[i])) - float(cst[i]))
        doff = 0.0
        if held > 0.0 and tips[i] > 0.0:
            uz = (tube.constant_precurvature[2] if tube.constant_precurvature is not None
                  else float(tube.precurvature_at([held])[0, 2]))
            doff = -uz
        S0[LK.IPSI + i, cb] = -prob.trans * tau0[i] + doff
        jumps[lp.tip_index[i], cb] = 1.0
        # the curved part's start and its precurvature breaks move with the tube
        for b in (0.0, *tube.precurvature_breaks):
            if 0.0 < cst[i] + b < tips[i]:
                jumps[int(np.argmin(np.abs(s - (cst[i] + b)))), cb] = 1.0
        dn[: lp.tip_index[i], cb, :] = lp.weights[i]
        if i == 0 and lp.has_fd:
            dn[:, cb, :] += lp.fd[-1, 2]
    for j in range(3):
        dn[:, nx + 2 * n + j, j] = 1.0
    if const:
        dustar, ducol = prob.ustar, -1
    else:
        dustar, ducol = _precurvature_rate(robot, s, cst, tips), nx + n
    r, Jr, y, S = LK.shoot(x, 1.0, prob.s, prob.present, prob.comp, prob.ustar, prob.EI, prob.GJ,
                           beta, prob.offset, prob.trans, lp.nn, lp.nm, lp.Mtip, lp.tip_index,
                           ncol, S0, dn, True, jumps, True, True, False, np.zeros((1, ny)),
                           dustar, ducol)
    Jx = Jr[:, :nx]
    R = y[0:9].reshape(3, 3)
    drM = np.zeros((nx, 3))
    drM[0] = -R[:, 0]
    drM[1] = -R[:, 1]
    drM[2] = -R[:, 2]
    dr = np.concatenate([Jr[:, nx:], drM], axis=1)  # (nx, 2n + 6)
    try:
        dx = -np.linalg.solve(Jx, dr)
    except np.linalg.LinAlgError:
        return TipJacobian(np.full((6, 2 * n), np.nan), np.full((6, 6), np.nan), False,
                           "singular shooting Jacobian (a fold)")
    dY = np.concatenate([S[:, nx:], np.zeros((ny, 3))], axis=1) + S[:, :nx] @ dx
    tw = _tip_twist(y, dY, n)
    cond = float(np.linalg.cond(Jx))
    ok = math.isfinite(cond) and bool(np.all(np.isfinite(tw)))
    return TipJacobian(actuation=tw[:, :2 * n], compliance=tw[:, 2 * n:], success=ok,
                       message=(f"ok (shooting Jacobian condition {cond:.1e})" if ok else
                                "non-finite sensitivities (a singular shooting Jacobian)"))


def _precurvature_rate(robot: Robot, s: NDArray[np.float64], cst: NDArray[np.float64],
                       tips: NDArray[np.float64]) -> NDArray[np.float64]:
    """(M, 3, n, 3) derivative of each tube's precurvature at the grid's RK4 points with
    respect to its own translation [1/m^2].

    Tube i's precurvature at s is u*_i(s - cst_i) (cst_i = beta_i + its straight length), so
    d u*_i / d beta_i = -u*_i'(t). The derivative of the given u*(t) is taken by second-order
    differences that stay on the sampled point's side of the step (forward at a step's start,
    backward at its end, central in the middle): a break is a node, and each step sees its own
    piece (the jump at the break itself is a boundary term, not this). With e <= 1 um the
    truncation (e^2 times the third derivative) and the rounding (eps u / e) are both below
    1e-8 of u' for precurvatures varying over millimetres.
    """
    n = robot.n
    M = s.size - 1
    out = np.zeros((M, 3, n, 3))
    h = np.diff(s)
    mid = 0.5 * (s[:-1] + s[1:])
    e = np.minimum(1e-6, 0.125 * h)
    for i, tube in enumerate(robot.tubes):
        if tube.constant_precurvature is not None:
            continue
        rows = (mid >= cst[i]) & (mid < tips[i])
        if not np.any(rows):
            continue
        lc = tube.curved_length
        er = e[rows]
        # at the points build_problem samples
        for st, (frac, side) in enumerate(zip(step_fractions(tube), (1.0, 0.0, -1.0),
                                              strict=True)):
            t = np.clip(s[:-1][rows] + frac * h[rows] - cst[i], 0.0, lc)
            if side == 0.0:
                d = ((tube.precurvature_at(t + er) - tube.precurvature_at(t - er))
                     / (2 * er[:, None]))
            else:
                u0 = tube.precurvature_at(t)
                u1 = tube.precurvature_at(t + side * er)
                u2 = tube.precurvature_at(t + 2 * side * er)
                d = side * (-3.0 * u0 + 4.0 * u1 - u2) / (2 * er[:, None])
            out[rows, st, i, :] = -d
    return out


def continue_in_load(prob: Problem, loads: Loads, unloaded: tuple[SolveResult, ...], *,
                     tol: float = 1e-10, max_step: float | None = None
                     ) -> tuple[SolveResult, ...]:
    """Continue unloaded equilibria of ``prob`` to ``loads``; distinct results, lowest energy
    first (see :func:`solver.equilibria`)."""
    lp = loaded_problem(prob, loads, default_step(prob.robot, loads,
                                                  translations=prob.translations)
                        if max_step is None else max_step)
    prob = lp.base
    args = lp.args()
    found: list[SolveResult] = []
    for e in unloaded:
        if not e.success:
            continue
        x0 = LK.base_unknowns(e.distal_angles, prob.s, prob.present, prob.comp, prob.ustar,
                              prob.EI, prob.GJ, prob.translations, prob.offset, prob.trans)
        x, st, _, its = LK.continuation(x0, *args, float(tol), 50, 0.0)
        if st != K.STATUS_SUCCESS:
            continue
        res = loaded_result(lp, x, st, its, tol=tol)
        if res.success and all(np.nanmax(np.abs(res.twist - f.twist)) > 1e-6 for f in found):
            found.append(res)
    return tuple(sorted(found, key=lambda r: r.energy))


# ---- quasi-static paths under load -------------------------------------------------------------

def _magnitude(ld: Loads) -> float:
    """Largest norm of the load's parts (only ever compared with itself: ratios for step
    control)."""
    v = [float(np.linalg.norm(ld.tip_force)), float(np.linalg.norm(ld.tip_moment)),
         float(np.linalg.norm(ld.gravity))]
    if ld._fd_const is not None:
        v.append(float(np.linalg.norm(ld._fd_const)))
    elif ld.distributed_force is not None:
        v.append(1.0)
    return float(max(v))


class _LoadedTracker:
    """Hooks of :class:`solver.continuation._Tracker` for loaded states (base unknowns x)."""

    def __init__(self, base, robot: Robot, model: str, max_step, tol: float,
                 max_load_step: float):
        self.base, self.robot, self.model, self.max_step, self.tol = base, robot, model, \
            max_step, tol
        self.max_load_step = max_load_step
        self.seg: tuple[Loads, Loads] = (Loads(), Loads())

    def loads_at(self, frac: float) -> Loads:
        la, lb = self.seg
        return la if la is lb else la.blend(lb, frac)

    def problem(self, a, b, frac: float = 1.0) -> LoadedProblem:
        from .problem import build_problem

        ld = self.loads_at(frac)
        h = (default_step(self.robot, ld, translations=b) if self.max_step is None
             else self.max_step)
        return loaded_problem(build_problem(self.robot, a, b, self.model, h), ld, h)

    def at(self, a0, b0, a1, b1, frac: float) -> LoadedProblem:
        return self.problem(a0 + frac * (a1 - a0), b0 + frac * (b1 - b0), frac)

    def attempt(self, lp: LoadedProblem, x):
        """Newton from x; accept only a stable solution within about a radian (same branch)."""
        new, st, _, _, _ = LK.newton(np.asarray(x, float), 1.0, *lp.args(), self.tol, 50, 1.0)
        if st != K.STATUS_SUCCESS:
            return None
        p = lp.base
        Y = np.empty((p.s.size, 15 + 2 * p.robot.n))
        LK.node_states(new, *lp.args(), Y)
        stable, _ = LK.stability(Y, p.s, p.present, p.comp, p.ustar, p.EI, p.GJ, p.translations,
                                 p.trans, lp.nn, lp.nm, lp.Mtip, lp.tip_index)
        return new if stable else None

    def solve(self, lp: LoadedProblem, x) -> SolveResult:
        xn, st, _, its, _ = LK.newton(np.asarray(x, float), 1.0, *lp.args(), self.tol, 50, 1.0)
        return loaded_result(lp, xn, st, its, tol=self.tol)

    def state_of(self, result: SolveResult):
        return unknowns_of(result)

    def substeps(self, a0, b0, a1, b1) -> int:
        la, lb = self.seg
        nload = 1
        if la is not lb:
            big = max(_magnitude(la), _magnitude(lb), 1e-300)
            fa, fb = la.distributed_force, lb.distributed_force
            fd = None
            if callable(fa) or callable(fb):
                diff = big
            else:
                if fa is not None or fb is not None:
                    fd = np.subtract(fb if fb is not None else 0.0, fa if fa is not None else 0.0)
                diff = _magnitude(Loads(tip_force=np.subtract(lb.tip_force, la.tip_force),
                                        tip_moment=np.subtract(lb.tip_moment, la.tip_moment),
                                        gravity=np.subtract(lb.gravity, la.gravity),
                                        distributed_force=fd))
            nload = max(1, int(np.ceil(diff / big / self.max_load_step - 1e-9)))
        from .continuation import _Tracker

        return max(_Tracker.substeps(self.base, a0, b0, a1, b1), nload)

    def land(self, lp: LoadedProblem, before: SolveResult) -> SolveResult | None:
        from .equilibria import equilibria

        p = lp.base
        cands = [e for e in equilibria(self.robot, p.rotations, p.translations, model=self.model,
                                       max_step=self.max_step, tol=self.tol, loads=lp.loads)
                 if e.stable]
        if not cands:
            return None
        return min(cands, key=lambda e: float(np.nanmax(np.abs(e.twist - before.twist)))
                   if e.twist.shape == before.twist.shape else 0.0)


def follow_loaded(robot: Robot, rot: NDArray[np.float64], tr: NDArray[np.float64], loads: Any, *,
                  model: str, start: Any, max_angle_step: float, max_shift_step: float,
                  fold_tol: float, max_step: Any, tol: float, max_load_step: float):
    """:func:`solver.follow` with loads (see there)."""
    from . import continuation as C
    from .equilibria import equilibria
    from .problem import build_problem

    if not (math.isfinite(max_load_step) and 0 < max_load_step <= 1):
        raise ValueError(f"max_load_step must lie in (0, 1], got {max_load_step!r}")
    K_ = len(rot)
    if isinstance(loads, Loads):
        seq = [loads] * K_
    else:
        seq = list(loads)
        if len(seq) != K_ or not all(isinstance(q, Loads) for q in seq):
            raise ValueError(f"loads must be a Loads or a sequence of {K_} Loads (one per path "
                             "point)")
    base = C._Tracker(robot, model, max_step, tol, max_angle_step, max_shift_step, fold_tol)
    hooks = _LoadedTracker(base, robot, model, max_step, tol, max_load_step)
    # the generic stepping and fold bisection of _Tracker.advance with the loaded hooks
    for name in ("at", "attempt", "solve", "state_of", "substeps", "land"):
        setattr(base, name, getattr(hooks, name))
    base.fold_scale = 1.0  # a load-only segment: fold located to fold_tol in the load fraction
    hooks.seg = (seq[0], seq[0])
    if start is not None:
        guess = start
        h = default_step(robot, seq[0], translations=tr[0]) if max_step is None else max_step
        first = solve_loaded_problem(build_problem(robot, rot[0], tr[0], model, h),
                                     seq[0], guess, tol=tol, max_step=h)
        unique = True
    else:
        eqs = [e for e in equilibria(robot, rot[0], tr[0], model=model, max_step=max_step,
                                     tol=tol, loads=seq[0]) if e.stable]
        if not eqs:
            return C.FollowResult((), (), False, "no stable equilibrium at the start of the path",
                                  False)
        first = eqs[0]
        unique = len(eqs) == 1
    if not first.success:
        return C.FollowResult((), (), False, "no stable equilibrium at the start of the path",
                              False)
    states = [first]
    snaps: list = []
    x = unknowns_of(first)
    try:
        for j in range(K_ - 1):
            hooks.seg = (seq[j], seq[j + 1])
            x = base.advance(x, rot[j], tr[j], rot[j + 1], tr[j + 1], j, snaps)
            states.append(hooks.solve(hooks.at(rot[j], tr[j], rot[j + 1], tr[j + 1], 1.0), x))
    except C._Lost as exc:
        return C.FollowResult(tuple(states), tuple(snaps), False, str(exc), unique)
    msg = f"followed {K_} points under load, {len(snaps)} snap(s)"
    if not unique:
        msg += "; the start had several stable equilibria (lowest energy taken)"
    return C.FollowResult(tuple(states), tuple(snaps), True, msg, unique)
