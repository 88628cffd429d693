"""Stepping along an actuation path: warm starts, branch following, folds and snaps (Section 4.3).

A quasi-static robot stays on the equilibrium branch it is on. :class:`BranchTracker` holds one
robot's current state (its distal angles, the Jacobian there and the actuation) and moves it to
each new actuation:

1. The fast path (one compiled call, :func:`step_const`): Newton from the previous distal angles
   with a tangent predictor for the rotation part of the move, accepted when it converges, stays
   within ``max_jump`` of the previous angles (the same branch) and is stable.
2. Otherwise the full tracker (:func:`solver.track`): substeps, bisection to the fold where the
   followed branch ends, and the snap onto the nearest stable equilibrium past it, with the
   elastic energy released (:class:`solver.SnapEvent`).

:class:`BatchTracker` does the same for B independent robots (B environments, each possibly with
its own randomised robot): all fast paths in one parallel compiled call
(:func:`step_batch_const`, numba ``prange`` over the robots), the rejected ones through the full
tracker one by one. Both give bit-identical states for the same inputs: the batch kernel runs the
single one per robot.

Stability on the fast path: along a branch followed in small steps from a stable state, stability
can only be lost where the Jacobian of the proximal residual becomes singular (a fold), so its
determinant changes sign there. ``stability="det"`` accepts a state when that determinant (equal
to the determinant of the full Jacobi matrix, since a common rotation of all tubes is a symmetry)
is positive; ``stability="full"`` runs the conjugate-point test every step.

External loads (:class:`solver.Loads`, e.g. a tip-load disturbance): :meth:`BranchTracker.start`
takes ``loads`` that then stay on for every step. A loaded state is a loaded
:class:`solver.SolveResult`; its fast path is :func:`solver.solve` from the previous state
(accepted under the same branch conditions), its full tracker :func:`solver.follow` under the
loads (continuation, folds and snaps under load). Loaded rows of a :class:`BatchTracker` step one
by one outside the parallel kernel: loads cost about 10x an unloaded step.

Constant precurvature only (every preset and robot file); :func:`solver.follow` handles the rest.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from ._jit import njit, njit_parallel, prange
from .continuation import SnapEvent, follow, track
from .equilibria import equilibria
from .loads import Loads
from .problem import _validate_numerics, auto_step, build_problem, model_code
from .solve import SolveResult, solve
from .tubes import Robot

__all__ = ["TrackerOptions", "TrackStep", "BatchStep", "BranchTracker", "BatchTracker",
           "FAST_OK", "FAST_NOT_CONVERGED", "FAST_JUMPED", "FAST_UNSTABLE",
           "STATUS_FOLLOWED", "STATUS_TRACKED", "STATUS_LOST"]

#: Fast-path outcomes (:attr:`TrackStep.fast_status`).
FAST_OK = 0
FAST_NOT_CONVERGED = 1
FAST_JUMPED = 2
FAST_UNSTABLE = 3
FAST_SKIPPED = -1
_FAST_MESSAGES = {FAST_OK: "followed", FAST_NOT_CONVERGED: "Newton did not converge",
                  FAST_JUMPED: "Newton left the branch (jump beyond max_jump)",
                  FAST_UNSTABLE: "the state reached is unstable", FAST_SKIPPED: "not stepped"}

#: Step outcomes (:attr:`TrackStep.status`).
STATUS_FOLLOWED = 0  # fast path accepted
STATUS_TRACKED = 1  # full tracker (fold search; snaps possible)
STATUS_LOST = 2  # no stable state found: the state is unchanged

STABILITY_TESTS = ("det", "full")


@dataclass(frozen=True, kw_only=True)
class TrackerOptions:
    """Numerics of branch tracking.

    Parameters
    ----------
    model : str
        Solver model (as :func:`solver.solve`; ``"planar"`` is not supported here).
    max_step : float or None
        Integration step [m]; None: the solver's default for the robot
        (:func:`solver.problem.auto_step`, ~1e-8 m tip error). 0.01 m stays within 1 um of it.
    tol : float
        Newton tolerance on the proximal residual [rad], in (0, 1e-4].
    maxiter : int
        Newton iterations per attempt, >= 1.
    max_jump : float
        Largest change of any distal angle accepted on the fast path [rad], > 0; beyond it the
        full tracker searches for a fold.
    stability : {"det", "full"}
        Fast-path stability test (see the module docstring).
    min_steps : int
        Fewest integration steps per section, >= 1.
    max_angle_step, max_shift_step : float
        Largest substep of the full tracker in rotation [rad] / translation [m].
    fold_tol : float
        Fold location tolerance of the full tracker [rad] (translations count 1 cm as 1 rad).
    """

    model: str = "torsion"
    max_step: float | None = None
    tol: float = 1e-9
    maxiter: int = 50
    max_jump: float = 1.0
    stability: str = "det"
    min_steps: int = 2
    max_angle_step: float = 0.1
    max_shift_step: float = 5e-3
    fold_tol: float = 1e-5

    def __post_init__(self) -> None:
        model_code(self.model)
        if self.model == "planar":
            raise ValueError("model='planar' is not supported by the branch tracker; use "
                             "'bending' (its non-planar generalisation)")
        if self.max_step is not None:
            _validate_numerics(self.max_step, self.min_steps)
        elif int(self.min_steps) < 1:
            raise ValueError(f"min_steps must be >= 1, got {self.min_steps!r}")
        for name, hi in (("tol", 1e-4), ("max_jump", 2 * np.pi), ("max_angle_step", np.pi),
                         ("max_shift_step", 0.1), ("fold_tol", 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and np.isfinite(v) and 0 < v <= hi):
                raise ValueError(f"{name} must be a number in (0, {hi:g}], got {v!r}")
        if not isinstance(self.maxiter, int) or self.maxiter < 1:
            raise ValueError(f"maxiter must be an int >= 1, got {self.maxiter!r}")
        if self.stability not in STABILITY_TESTS:
            raise ValueError(f"stability must be one of {STABILITY_TESTS}, got "
                             f"{self.stability!r}")


@dataclass(frozen=True, eq=False)
class TrackStep:
    """Outcome of one :meth:`BranchTracker.step` (or a start).

    Attributes
    ----------
    success : bool
        A stable state was reached; False: the state is unchanged.
    status : int
        ``STATUS_FOLLOWED`` (fast path), ``STATUS_TRACKED`` (full tracker) or ``STATUS_LOST``.
    message : str
    residual : float
        Proximal residual of the state reached [rad] (NaN if not converged).
    tip_position : (3,) ndarray
        Innermost tip [m] of the current state (the previous one if not ``success``).
    snaps : tuple of SnapEvent
        Snaps during the move (the followed branch ended at a fold).
    energy_released : float
        Elastic energy released by those snaps [J].
    fast_status : int
        Fast-path outcome (``FAST_*``), the reason the full tracker ran when it did.
    """

    success: bool
    status: int
    message: str
    residual: float
    tip_position: NDArray[np.float64]
    snaps: tuple[SnapEvent, ...] = ()
    energy_released: float = 0.0
    fast_status: int = FAST_OK

    @property
    def fallback(self) -> bool:
        """The full tracker ran."""
        return self.status != STATUS_FOLLOWED


@dataclass(frozen=True, eq=False)
class BatchStep:
    """Outcome of one :meth:`BatchTracker.step` over B robots.

    Attributes
    ----------
    success : (B,) bool
        As :attr:`TrackStep.success` (True where not stepped).
    status : (B,) int
        As :attr:`TrackStep.status`.
    message : tuple of B str
        "" where the fast path was accepted.
    residual : (B,) float [rad]
    tip_positions : (B, 3) float [m]
    snaps : (B,) int
        Number of snaps.
    energy_released : (B,) float [J]
    fast_status : (B,) int
    events : dict {row: tuple of SnapEvent}
        The snap events of the rows that snapped.
    """

    success: NDArray[np.bool_]
    status: NDArray[np.int64]
    message: tuple[str, ...]
    residual: NDArray[np.float64]
    tip_positions: NDArray[np.float64]
    snaps: NDArray[np.int64]
    energy_released: NDArray[np.float64]
    fast_status: NDArray[np.int64]
    events: dict = field(default_factory=dict)

    @property
    def fallback(self) -> NDArray[np.bool_]:
        return self.status != STATUS_FOLLOWED


# ---------------------------------------------------------------------- compiled kernels
@njit
def _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans):
    n = phi.size
    M = s.size - 1
    psi = np.empty((n, M + 1))
    tau = np.empty((n, M + 1))
    dets = np.empty(M + 1)
    K.shoot(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans, False, True, psi, tau, dets)
    pos, _frames, _curv = K.backbone(s, psi, tau, present, comp, ustar, EI)
    return pos


@njit
def _broyden(guess, J0, s, present, comp, ustar, EI, GJ, beta, offset, trans, tol, maxiter):
    """Refine a predicted state with shots without sensitivities.

    Broyden's method on the n - 1 relative distal angles, started from ``J0``, the reduced
    Jacobian at the previous actuation: a shot without sensitivities costs about a quarter of
    one with them, and near the previous state the old Jacobian is a good one. Newton then
    confirms the root with a single shot with sensitivities, which gives the exact Jacobian for
    the stability sign and the next predictor. Stops, leaving the rest to Newton, as soon as an
    iteration fails to halve the residual.

    Returns (rel, norm, r0): distal angles (n,) with the first one zero (only the relative
    angles are refined), the residual there [rad] and the first tube's residual r_0 there (the
    common rotation: the state is rel - r0).
    """
    n = guess.size
    m = n - 1
    out = np.zeros(n)
    for j in range(m):
        out[j + 1] = guess[j + 1] - guess[0]
    if m == 0 or not abs(K.det_small(J0, m)) > 1e-12:
        return out, np.inf, 0.0
    J = J0[:m, :m].copy()
    d2 = np.zeros((1, 1))
    d1 = np.zeros(1)
    r, _J, _Sp, _St = K.shoot(out, s, present, comp, ustar, EI, GJ, beta, offset, trans, False,
                              False, d2, d2, d1)
    g = np.empty(m)
    for j in range(m):
        g[j] = r[j + 1] - r[0]
    norm = np.abs(g).max()
    r0 = r[0]
    step = np.empty(m)
    mg = np.empty(m)
    trial = out.copy()
    gt = np.empty(m)
    for _it in range(maxiter):
        if not norm >= tol:  # converged (or not finite: Newton reports it)
            break
        for j in range(m):
            mg[j] = -g[j]
        if abs(K.lu_solve(J, mg, step)) < 1e-300 or np.abs(step).max() > 0.5:
            break
        for j in range(m):
            trial[j + 1] = out[j + 1] + step[j]
        rt, _J, _Sp, _St = K.shoot(trial, s, present, comp, ustar, EI, GJ, beta, offset, trans,
                                   False, False, d2, d2, d1)
        for j in range(m):
            gt[j] = rt[j + 1] - rt[0]
        nt = np.abs(gt).max()
        if not nt <= 0.5 * norm:
            break
        K.broyden_update(J, step, g, gt, m)
        for j in range(m):
            out[j + 1] = trial[j + 1]
            g[j] = gt[j]
        norm = nt
        r0 = rt[0]
    return out, norm, r0


@njit
def step_const(phi_prev, Jg_prev, off_prev, alpha, beta, lengths, straight, ucon, EI, GJ, model,
               max_step, min_steps, tol, maxiter, max_jump, full_stability):
    """One fast-path step for constant-precurvature robots.

    Parameters
    ----------
    phi_prev : (n,) distal angles at the previous actuation [rad]
    Jg_prev : (max(n-1, 1), max(n-1, 1)) reduced Jacobian there (zeros: no predictor)
    off_prev : (n,) proximal offsets there [rad]
    alpha, beta : (n,) new actuation [rad], [m]
    lengths, straight : (n,) tube lengths, straight lengths [m]
    ucon : (n, 3) constant precurvatures [1/m]; EI, GJ : (n,) stiffnesses [N m^2]

    Returns
    -------
    code : int (FAST_OK, FAST_NOT_CONVERGED, FAST_JUMPED, FAST_UNSTABLE)
    phi : (n,), Jg, offset : (n,)
    positions : (M+1, 3) backbone [m] (zeros unless FAST_OK); s : (M+1,) nodes [m]
    residual : float [rad]
    """
    n = alpha.size
    s, present, comp, ustar, offset = K.grid_and_offset_const(alpha, beta, lengths, straight, ucon,
                                                              model, max_step, min_steps)
    trans = 0.0 if model == K.MODEL_BENDING else 1.0
    guess = phi_prev.copy()
    m = n - 1
    if m > 0:
        # tangent predictor: the rotations enter the residual only through the offsets
        dg = np.empty(m)
        use = False
        for j in range(m):
            dg[j] = (offset[j + 1] - off_prev[j + 1]) - (offset[0] - off_prev[0])
            if dg[j] != 0.0:
                use = True
        if use and abs(np.linalg.det(Jg_prev)) > 1e-12:
            dd = np.linalg.solve(Jg_prev, dg)
            big = np.abs(dd).max()
            if big < 0.5:
                for j in range(m):
                    guess[j + 1] += dd[j]
    M = s.size - 1
    pos = np.zeros((M + 1, 3))
    psi = np.empty((n, M + 1))
    tau = np.empty((n, M + 1))
    stored = False
    if m > 0:
        rel, norm, r0 = _broyden(guess, Jg_prev, s, present, comp, ustar, EI, GJ, beta, offset,
                                 trans, tol, maxiter)
        if norm < tol:
            # converged: one shot with sensitivities at the state itself gives the exact reduced
            # Jacobian (stability sign, next predictor) and the backbone's nodes; a shot at the
            # same angles computes psi and tau bit for bit as the shot without sensitivities
            # that a batch row's tracker later recomputes its backbone with
            phi = rel - r0
            r, J, _Sp, _St = K.shoot(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans,
                                     True, True, psi, tau, np.empty(M + 1))
            Jg = np.empty((m, m))
            g = np.empty(m)
            res, ok = K._reduced(r, J, g, Jg)
            stored = ok and res < tol
    if not stored:
        phi, st, res, _its, Jg = K.newton_jac(guess, s, present, comp, ustar, EI, GJ, beta,
                                              offset, trans, tol, maxiter)
    else:
        st = K.STATUS_SUCCESS
    if st != K.STATUS_SUCCESS:
        return FAST_NOT_CONVERGED, phi, Jg, offset, pos, s, res
    jump = 0.0
    for i in range(n):
        jump = max(jump, abs(phi[i] - phi_prev[i]))
    if jump > max_jump:
        return FAST_JUMPED, phi, Jg, offset, pos, s, res
    if full_stability:
        stable, _ = K.stability(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    else:
        stable = (np.linalg.det(Jg) if m > 0 else 1.0) > 0.0
    if not stable:
        return FAST_UNSTABLE, phi, Jg, offset, pos, s, res
    # the backbone from a shot at the converged angles, as every other path computes it (a
    # batch row's tracker recomputes it from its angles alone), so that all agree bit for bit
    if stored:
        pos, _frames, _curv = K.backbone(s, psi, tau, present, comp, ustar, EI)
    else:
        pos = _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    return FAST_OK, phi, Jg, offset, pos, s, res


@njit
def settle_const(phi0, alpha, beta, lengths, straight, ucon, EI, GJ, model, max_step, min_steps,
                 tol, maxiter, check_stability):
    """Converge at an actuation from phi0 (no branch tests) and return the backbone.

    Returns (converged, stable, phi, Jg, offset, positions, s, residual); ``stable`` is the
    conjugate-point test when ``check_stability``, else True.
    """
    s, present, comp, ustar, offset = K.grid_and_offset_const(alpha, beta, lengths, straight, ucon,
                                                              model, max_step, min_steps)
    trans = 0.0 if model == K.MODEL_BENDING else 1.0
    phi, st, res, _its, Jg = K.newton_jac(phi0, s, present, comp, ustar, EI, GJ, beta, offset,
                                          trans, tol, maxiter)
    if st != K.STATUS_SUCCESS:
        return False, False, phi, Jg, offset, np.zeros((s.size, 3)), s, res
    stable = True
    if check_stability:
        stable, _ = K.stability(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    pos = _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    return True, stable, phi, Jg, offset, pos, s, res


@njit
def backbone_const(phi, alpha, beta, lengths, straight, ucon, EI, GJ, model, max_step, min_steps):
    """Backbone positions (M+1, 3) [m] and nodes (M+1,) [m] of a converged state."""
    s, present, comp, ustar, offset = K.grid_and_offset_const(alpha, beta, lengths, straight, ucon,
                                                              model, max_step, min_steps)
    trans = 0.0 if model == K.MODEL_BENDING else 1.0
    return _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans), s


@njit_parallel
def step_batch_const(phi, Jg, off, alpha, beta, lengths, straight, ucon, EI, GJ, model, max_step,
                     min_steps, tol, maxiter, max_jump, full_stability, active, tips, residual):
    """:func:`step_const` for B robots at once (parallel over the rows).

    Per-row arrays carry a leading axis B (``max_step`` is (B,)). Rows with ``active`` False
    are skipped (code FAST_SKIPPED). Where the fast path is accepted, ``phi``, ``Jg``, ``off``
    and ``tips`` (B, 3) are updated in place; ``residual`` (B,) is written for every active row.
    Returns the codes (B,).
    """
    B = alpha.shape[0]
    codes = np.full(B, FAST_SKIPPED, dtype=np.int64)
    for e in prange(B):
        if not active[e]:
            continue
        code, p, J, o, pos, _s, res = step_const(phi[e], Jg[e], off[e], alpha[e], beta[e],
                                                  lengths[e], straight[e], ucon[e], EI[e], GJ[e],
                                                  model, max_step[e], min_steps, tol, maxiter,
                                                  max_jump, full_stability)
        codes[e] = code
        residual[e] = res
        if code == FAST_OK:
            M = pos.shape[0] - 1
            ok = True
            for c in range(3):
                ok = ok and np.isfinite(pos[M, c])
            if not ok:
                codes[e] = FAST_NOT_CONVERGED
                continue
            phi[e] = p
            Jg[e] = J
            off[e] = o
            for c in range(3):
                tips[e, c] = pos[M, c]
    return codes


# ---------------------------------------------------------------------- one robot
class _Params:
    """The per-robot arrays the kernels consume (constant precurvature)."""

    def __init__(self, robot: Robot, options: TrackerOptions):
        if not robot.all_constant:
            raise ValueError("the branch tracker needs constant precurvature (every preset and "
                             "robot file has it); use solver.follow for variable precurvature")
        self.robot = robot
        self.L = robot.lengths.astype(float)
        self.S = robot.straight_lengths.astype(float)
        self.U = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        self.EI = robot.bending_stiffness.astype(float)
        self.GJ = robot.torsional_stiffness.astype(float)
        self.max_step = float(auto_step(robot) if options.max_step is None else options.max_step)


def _lost(message: str, tip: NDArray[np.float64], fast: int = FAST_SKIPPED) -> TrackStep:
    return TrackStep(success=False, status=STATUS_LOST, message=message, residual=np.nan,
                     tip_position=tip, fast_status=fast)


class BranchTracker:
    """Follow one robot's stable equilibrium branch along an actuation path.

    Parameters
    ----------
    robot : Robot
        Constant precurvature.
    options : TrackerOptions, optional

    Call :meth:`start` first (the default stable equilibrium, or Newton from a guess such as a
    measured twist), then :meth:`step` to each next actuation. The state is the distal angles
    [rad], the actuation and the backbone of the last accepted state.
    """

    def __init__(self, robot: Robot, options: TrackerOptions | None = None):
        self.options = options or TrackerOptions()
        self._p = _Params(robot, self.options)
        self._code = model_code(self.options.model)
        self._full = self.options.stability == "full"
        self._phi: NDArray[np.float64] = np.zeros(0)  # not started
        self._loads: Loads | None = None
        self._loaded: SolveResult | None = None  # the state under self._loads

    @property
    def robot(self) -> Robot:
        return self._p.robot

    @property
    def loads(self) -> Loads | None:
        """The external loads of the current state (None: unloaded)."""
        return self._loads

    @property
    def max_step(self) -> float:
        """The integration step in use [m]."""
        return self._p.max_step

    # ------------------------------------------------------------------ start
    def start(self, rotations: ArrayLike, translations: ArrayLike,
              guess: ArrayLike | None = None, loads: Loads | None = None) -> TrackStep:
        """Place the robot at an actuation.

        Without ``guess``: the solver's default stable equilibrium there (:func:`solver.solve`,
        else the first stable one of :func:`solver.equilibria`). With ``guess`` (n,) distal
        angles [rad]: Newton from it, and the state must be stable (a branch to follow).
        With ``loads`` (:class:`solver.Loads`, kept for every later step until the next start):
        that unloaded state continued in the load magnitude from zero to ``loads``
        (:func:`solver.follow`; a fold on the way snaps, reported in ``snaps``).
        Returns a TrackStep (``success`` False, state unchanged, if no stable state).
        """
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        if loads is not None and not isinstance(loads, Loads):
            raise ValueError(f"loads must be a solver.Loads or None, got {loads!r}")
        tip = self.tip_position if self.started else np.full(3, np.nan)
        saved = self._save()
        out = self._start_unloaded(a, b, guess, tip)
        if not out.success or loads is None or loads.is_zero:
            if out.success:
                self._loads, self._loaded = None, None
            return out
        o = self.options
        unl = solve(self.robot, a, b, model=o.model, guess=self._phi, max_step=self.max_step,
                    tol=o.tol)
        fr = follow(self.robot, (np.array([a, a]), np.array([b, b])), start=unl,
                    model=o.model, max_step=o.max_step, tol=min(o.tol, 1e-10),
                    loads=[Loads(), loads], max_angle_step=o.max_angle_step,
                    max_shift_step=o.max_shift_step, fold_tol=o.fold_tol)
        if not (fr.success and fr.states[-1].stable):
            self._restore(saved)
            return _lost(f"no stable equilibrium under the loads at rotations {a.tolist()} rad, "
                         f"translations {b.tolist()} m: {fr.message}", tip)
        self._loads = loads
        self._store_loaded(fr.states[-1], a, b)
        return TrackStep(success=True, status=STATUS_TRACKED, message="started under load",
                         residual=float(fr.states[-1].residual), tip_position=self.tip_position,
                         snaps=tuple(fr.snaps),
                         energy_released=float(sum(e.energy_released for e in fr.snaps)))

    def _save(self) -> tuple:
        if not self.started:
            return ()
        return (self._phi, self._Jg, self._off, self._pos, self._s, self._a, self._b,
                self._loads, self._loaded)

    def _restore(self, saved: tuple) -> None:
        if not saved:
            self._phi = np.zeros(0)
            return
        (self._phi, self._Jg, self._off, self._pos, self._s, self._a, self._b, self._loads,
         self._loaded) = saved

    def _store_loaded(self, res: SolveResult, a, b) -> None:
        self._loaded = res
        self._phi = np.asarray(res.distal_angles, float).copy()
        self._pos, self._s = res.positions, res.s
        self._a, self._b = np.array(a, float), np.array(b, float)

    def _start_unloaded(self, a, b, guess, tip) -> TrackStep:
        if guess is None:
            o = self.options
            res = solve(self.robot, a, b, model=o.model, max_step=self.max_step, tol=o.tol)
            if not (res.success and res.stable):
                minima = [e for e in equilibria(self.robot, a, b, model=o.model,
                                                max_step=self.max_step) if e.stable]
                if not minima:
                    return _lost(f"no stable equilibrium at rotations {a.tolist()} rad, "
                                 f"translations {b.tolist()} m", tip)
                res = minima[0]
            phi0, check = res.distal_angles, False
        else:
            phi0, check = np.asarray(guess, float), True
            if phi0.shape != (self.robot.n,) or not np.all(np.isfinite(phi0)):
                raise ValueError(f"guess must be {self.robot.n} finite distal angles [rad], got "
                                 f"{guess!r}")
        ok, stable, res_norm = self._settle(phi0, a, b, check)
        if not ok:
            return _lost(f"Newton did not converge at rotations {a.tolist()} rad, translations "
                         f"{b.tolist()} m", tip)
        if not stable:
            return _lost("the state reached from the guess is unstable", tip)
        return TrackStep(success=True, status=STATUS_TRACKED, message="started",
                         residual=res_norm, tip_position=self.tip_position)

    def _settle(self, phi0, a, b, check_stability: bool) -> tuple[bool, bool, float]:
        p, o = self._p, self.options
        ok, stable, phi, Jg, off, pos, s, res = settle_const(
            np.asarray(phi0, float), a, b, p.L, p.S, p.U, p.EI, p.GJ, self._code, p.max_step,
            o.min_steps, o.tol, o.maxiter, bool(check_stability))
        if not ok or not np.all(np.isfinite(pos)):
            return False, False, float(res)
        if not stable:
            return True, False, float(res)
        self._store(phi, Jg, off, pos, s, a, b)
        return True, True, float(res)

    def _store(self, phi, Jg, off, pos, s, a, b) -> None:
        self._phi, self._Jg, self._off = phi, Jg, off
        self._pos, self._s = pos, s
        self._a, self._b = np.array(a, float), np.array(b, float)

    # ------------------------------------------------------------------ stepping
    def step(self, rotations: ArrayLike, translations: ArrayLike) -> TrackStep:
        """Move to a new (valid) actuation along the followed branch (snapping at folds)."""
        if not self.started:
            raise RuntimeError("call start() before step()")
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        if self._loaded is not None:
            return self._step_loaded(a, b)
        p, o = self._p, self.options
        code, phi, Jg, off, pos, s, res = step_const(
            self._phi, self._Jg, self._off, a, b, p.L, p.S, p.U, p.EI, p.GJ, self._code,
            p.max_step, o.min_steps, o.tol, o.maxiter, o.max_jump, self._full)
        if code == FAST_OK and np.all(np.isfinite(pos[-1])):
            self._store(phi, Jg, off, pos, s, a, b)
            return TrackStep(success=True, status=STATUS_FOLLOWED, message="",
                             residual=float(res), tip_position=pos[-1].copy())
        return self.track_to(a, b, int(code) if code != FAST_OK else FAST_NOT_CONVERGED)

    def _step_loaded(self, a: NDArray[np.float64], b: NDArray[np.float64]) -> TrackStep:
        """A step under ``self.loads``: Newton from the previous loaded state (accepted when it
        converges, stays within ``max_jump`` and is stable), else :func:`solver.follow` under
        the loads."""
        o, prev = self.options, self._loaded
        assert prev is not None  # only called on a loaded state
        res = solve(self.robot, a, b, model=o.model, guess=prev, max_step=o.max_step, tol=o.tol,
                    loads=self._loads)
        if not res.success:
            fast = FAST_NOT_CONVERGED
        elif float(np.max(np.abs(res.distal_angles - prev.distal_angles))) > o.max_jump:
            fast = FAST_JUMPED
        elif not res.stable:
            fast = FAST_UNSTABLE
        else:
            self._store_loaded(res, a, b)
            return TrackStep(success=True, status=STATUS_FOLLOWED, message="",
                             residual=float(res.residual), tip_position=self.tip_position)
        return self.track_to(a, b, fast)

    def track_to(self, a: NDArray[np.float64], b: NDArray[np.float64],
                 fast_status: int = FAST_SKIPPED) -> TrackStep:
        """The full tracker (:func:`solver.track`: substeps, fold location, snapping; under
        loads :func:`solver.follow` with them)."""
        o = self.options
        if self._loaded is not None:
            fr = follow(self.robot, (np.array([self._a, a]), np.array([self._b, b])),
                        start=self._loaded, model=o.model, max_step=o.max_step,
                        tol=min(o.tol, 1e-10), loads=self._loads,
                        max_angle_step=o.max_angle_step, max_shift_step=o.max_shift_step,
                        fold_tol=o.fold_tol)
            if not fr.success:
                return _lost(f"under load: {fr.message}", self.tip_position, fast_status)
            self._store_loaded(fr.states[-1], a, b)
            return TrackStep(success=True, status=STATUS_TRACKED,
                             message=f"full tracker under load ({_FAST_MESSAGES[fast_status]}),"
                                     f" {len(fr.snaps)} snap(s)",
                             residual=float(fr.states[-1].residual),
                             tip_position=self.tip_position, snaps=tuple(fr.snaps),
                             energy_released=float(sum(e.energy_released for e in fr.snaps)),
                             fast_status=fast_status)
        try:
            phi, snaps = track(self.robot, self._phi, a, b, from_rotations=self._a,
                               from_translations=self._b, model=o.model, max_step=self.max_step,
                               tol=min(o.tol, 1e-10), max_angle_step=o.max_angle_step,
                               max_shift_step=o.max_shift_step, fold_tol=o.fold_tol)
        except RuntimeError as exc:
            return _lost(str(exc), self.tip_position, fast_status)
        ok, _, res = self._settle(phi, a, b, False)
        if not ok:
            return _lost("Newton did not converge at the landing state", self.tip_position,
                         fast_status)
        energy = float(sum(e.energy_released for e in snaps))
        return TrackStep(success=True, status=STATUS_TRACKED,
                         message=f"full tracker ({_FAST_MESSAGES[fast_status]}), "
                                 f"{len(snaps)} snap(s)",
                         residual=res, tip_position=self.tip_position, snaps=tuple(snaps),
                         energy_released=energy, fast_status=fast_status)

    # ------------------------------------------------------------------ state
    @property
    def started(self) -> bool:
        return self._phi.size > 0

    @property
    def tip_position(self) -> NDArray[np.float64]:
        """(3,) innermost tip [m] (a copy)."""
        return self._pos[-1].copy()

    @property
    def distal_angles(self) -> NDArray[np.float64]:
        """(n,) distal twist angles of the current state [rad] (the branch being followed)."""
        return self._phi.copy()

    @property
    def actuation(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(rotations [rad], translations [m]) of the current state."""
        return self._a.copy(), self._b.copy()

    @property
    def nodes(self) -> NDArray[np.float64]:
        """(M+1,) arc length of the backbone nodes [m] (exit to innermost tip)."""
        return self._s

    @property
    def positions(self) -> NDArray[np.float64]:
        """(M+1, 3) backbone positions [m]."""
        return self._pos

    def stable(self) -> bool:
        """Conjugate-point test of the current state (a check; the fast path uses ``stability``)."""
        if self._loaded is not None:
            return bool(self._loaded.stable)
        prob = build_problem(self.robot, self._a, self._b, self.options.model, self.max_step)
        stab, _ = K.stability(self._phi, prob.s, prob.present, prob.comp, prob.ustar, prob.EI,
                              prob.GJ, prob.translations, prob.offset, prob.trans)
        return bool(stab)

    def _export(self) -> tuple:
        return self._phi, self._Jg, self._off, self._a, self._b

    def _adopt(self, phi, Jg, off, a, b) -> None:
        """Take over a state advanced elsewhere (the batch kernel), exactly; the backbone is
        recomputed from it."""
        p = self._p
        pos, s = backbone_const(phi, a, b, p.L, p.S, p.U, p.EI, p.GJ, self._code, p.max_step,
                                self.options.min_steps)
        self._store(phi.copy(), Jg.copy(), off.copy(), pos, s, a, b)


# ---------------------------------------------------------------------- many robots
class BatchTracker:
    """B independent branch trackers advanced together (one parallel compiled call per step).

    Parameters
    ----------
    count : int
        Number of robots B.
    options : TrackerOptions, optional
        Shared by all rows.

    Each row gets its robot (all with the same number of tubes) at :meth:`start`; rows may be
    restarted with another robot at any time (domain randomisation). :meth:`step` moves every
    active row; :meth:`tracker` gives a row's :class:`BranchTracker` (its backbone, stability).
    """

    def __init__(self, count: int, options: TrackerOptions | None = None):
        if not isinstance(count, int | np.integer) or count < 1:
            raise ValueError(f"count must be an int >= 1, got {count!r}")
        self.count = int(count)
        self.options = options or TrackerOptions()
        self._code = model_code(self.options.model)
        self._full = self.options.stability == "full"
        self._trackers: list[BranchTracker | None] = [None] * self.count
        self._n: int | None = None
        self._fresh = np.zeros(self.count, dtype=bool)  # row tracker holds the latest state

    def _alloc(self, n: int) -> None:
        B, m = self.count, max(n - 1, 1)
        self._n = n
        self.phi = np.zeros((B, n))
        self.Jg = np.zeros((B, m, m))
        self.off = np.zeros((B, n))
        self.a = np.zeros((B, n))
        self.b = np.zeros((B, n))
        self.tips = np.full((B, 3), np.nan)
        self.L = np.zeros((B, n))
        self.S = np.zeros((B, n))
        self.U = np.zeros((B, n, 3))
        self.EI = np.ones((B, n))
        self.GJ = np.ones((B, n))
        self.h = np.full(B, 1e-2)

    def start(self, row: int, robot: Robot, rotations: ArrayLike, translations: ArrayLike,
              guess: ArrayLike | None = None, loads: Loads | None = None) -> TrackStep:
        """(Re)start one row, as :meth:`BranchTracker.start` (a loaded row then steps outside
        the parallel kernel)."""
        if self._n is None:
            self._alloc(robot.n)
        elif robot.n != self._n:
            raise ValueError(f"every row needs a robot with {self._n} tubes, got {robot.n}")
        tr = self._trackers[row]
        if tr is None or tr.robot is not robot:
            tr = BranchTracker(robot, self.options)
            self._trackers[row] = tr
            p = tr._p
            self.L[row], self.S[row], self.U[row] = p.L, p.S, p.U
            self.EI[row], self.GJ[row], self.h[row] = p.EI, p.GJ, p.max_step
        out = tr.start(rotations, translations, guess, loads)
        if out.success:
            self._pull(row)
        return out

    def _pull(self, row: int) -> None:
        """Copy a row tracker's state into the batch arrays."""
        tr = self.tracker_raw(row)
        phi, Jg, off, a, b = tr._export()
        self.phi[row], self.off[row], self.a[row], self.b[row] = phi, off, a, b
        self.Jg[row] = Jg
        self.tips[row] = tr.tip_position
        self._fresh[row] = True

    def tracker_raw(self, row: int) -> BranchTracker:
        tr = self._trackers[row]
        if tr is None:
            raise RuntimeError(f"row {row} has not been started")
        return tr

    def tracker(self, row: int) -> BranchTracker:
        """The row's tracker, brought up to date (its backbone recomputed when stale)."""
        tr = self.tracker_raw(row)
        if not self._fresh[row]:
            tr._adopt(self.phi[row], self.Jg[row], self.off[row], self.a[row], self.b[row])
            self._fresh[row] = True
        return tr

    def step(self, rotations: ArrayLike, translations: ArrayLike,
             active: ArrayLike | None = None) -> BatchStep:
        """Move every active row to its new actuation ((B, n) each); rows whose fast path is
        rejected go through the full tracker."""
        if self._n is None or any(t is None for t in self._trackers):
            raise RuntimeError("start() every row before step()")
        A = np.ascontiguousarray(rotations, dtype=float)
        Bt = np.ascontiguousarray(translations, dtype=float)
        if A.shape != self.a.shape or Bt.shape != self.a.shape:
            raise ValueError(f"rotations and translations must have shape {self.a.shape}, got "
                             f"{A.shape}, {Bt.shape}")
        act = np.ones(self.count, dtype=bool) if active is None else np.asarray(active, bool)
        loaded = np.array([t is not None and t.loads is not None for t in self._trackers])
        o = self.options
        resid = np.full(self.count, np.nan)
        codes = step_batch_const(self.phi, self.Jg, self.off, A, Bt, self.L, self.S, self.U,
                                 self.EI, self.GJ, self._code, self.h, o.min_steps, o.tol,
                                 o.maxiter, o.max_jump, self._full, act & ~loaded, self.tips,
                                 resid)
        loaded_out = {}
        for row in (int(r) for r in np.flatnonzero(act & loaded)):
            out = self.tracker_raw(row).step(A[row], Bt[row])
            loaded_out[row] = out
            codes[row] = FAST_OK if out.status == STATUS_FOLLOWED else out.fast_status
        ok_rows = codes == FAST_OK
        kernel_ok = ok_rows & ~loaded
        self.a[kernel_ok] = A[kernel_ok]
        self.b[kernel_ok] = Bt[kernel_ok]
        self._fresh[kernel_ok] = False
        for row, out in loaded_out.items():
            if out.success:
                self._pull(row)  # the row's own tracker holds the loaded state
            if out.status == STATUS_FOLLOWED:
                resid[row] = out.residual
        status = np.where(ok_rows | ~act, STATUS_FOLLOWED, STATUS_TRACKED).astype(np.int64)
        success = np.ones(self.count, dtype=bool)
        snaps = np.zeros(self.count, dtype=np.int64)
        energy = np.zeros(self.count)
        messages = [""] * self.count
        events: dict[int, tuple[SnapEvent, ...]] = {}
        for row in (int(r) for r in np.flatnonzero(act & ~ok_rows)):
            if row in loaded_out:
                out = loaded_out[row]
            else:
                out = self.tracker(row).track_to(A[row], Bt[row], int(codes[row]))
            messages[row] = out.message
            resid[row] = out.residual
            if out.success:
                self._pull(row)
                snaps[row] = len(out.snaps)
                energy[row] = out.energy_released
                if out.snaps:
                    events[row] = out.snaps
            else:
                success[row] = False
                status[row] = STATUS_LOST
        return BatchStep(success=success, status=status, message=tuple(messages),
                         residual=resid, tip_positions=self.tips.copy(), snaps=snaps,
                         energy_released=energy, fast_status=codes, events=events)

    def distal_angles(self, row: int) -> NDArray[np.float64]:
        return self.phi[row].copy()

