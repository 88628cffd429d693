"""Fused numba kernel of one solver-dynamics step (quasi-static branch following).

One call does what :func:`solver.track` does on its first attempt, without leaving compiled
code: the grid of the new actuation, Newton from the previous distal angles (with a tangent
predictor for the rotation part of the move), the acceptance test of ``track`` (converged, at
most ``max_jump`` rad from the previous state, stable) and the backbone of the accepted state.
The solver's own kernels (:mod:`solver._kernels`) do the mechanics, including the Newton solve
(``newton_jac``, which also returns the Jacobian at the solution for the stability test and the
next predictor); this module only chains them without Python round trips.

Stability: along a branch followed in small steps from a stable state, stability can only be lost
where the Jacobian of the proximal residual becomes singular (a fold), so its determinant changes
sign there. ``stability="det"`` accepts a state when that determinant (which equals the
determinant of the full Jacobi matrix, since a common rotation of all tubes is a symmetry) is
positive; ``stability="full"`` runs the solver's conjugate-point test (``solver._kernels
.stability``). tests/test_env_dynamics.py checks that both agree along random rollouts.
"""

from __future__ import annotations

import numpy as np

from solver import _kernels as K
from solver._jit import njit

STEP_OK = 0
STEP_NOT_CONVERGED = 1
STEP_JUMPED = 2
STEP_UNSTABLE = 3


@njit
def step_const(phi_prev, Jg_prev, off_prev, alpha, beta, lengths, straight, ucon, EI, GJ, model,
               max_step, min_steps, tol, maxiter, max_jump, full_stability):
    """One branch-following step for constant-precurvature robots.

    Parameters
    ----------
    phi_prev : (n,) distal angles at the previous actuation [rad]
    Jg_prev : (n-1, n-1) reduced Jacobian there (zeros: no predictor)
    off_prev : (n,) proximal offsets there [rad]
    alpha, beta : (n,) new actuation [rad], [m]
    lengths, straight : (n,) tube lengths, straight lengths [m]
    ucon : (n, 3) constant precurvatures [1/m]; EI, GJ : (n,) stiffnesses [N m^2]

    Returns
    -------
    code : int (STEP_OK, STEP_NOT_CONVERGED, STEP_JUMPED, STEP_UNSTABLE)
    phi : (n,), Jg : (n-1, n-1), offset : (n,)
    positions : (M+1, 3) backbone [m]; s : (M+1,) nodes [m]; present : (M, n)
    det : float, determinant of the Jacobian at the solution
    iterations : int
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
    phi, st, _res, its, Jg = K.newton_jac(guess, s, present, comp, ustar, EI, GJ, beta, offset,
                                          trans, tol, maxiter)
    M = s.size - 1
    pos = np.zeros((M + 1, 3))
    det = np.linalg.det(Jg) if m > 0 else 1.0
    if st != K.STATUS_SUCCESS:
        return STEP_NOT_CONVERGED, phi, Jg, offset, pos, s, present, det, its
    jump = 0.0
    for i in range(n):
        jump = max(jump, abs(phi[i] - phi_prev[i]))
    if jump > max_jump:
        return STEP_JUMPED, phi, Jg, offset, pos, s, present, det, its
    if full_stability:
        stable, _ = K.stability(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    else:
        stable = det > 0.0
    if not stable:
        return STEP_UNSTABLE, phi, Jg, offset, pos, s, present, det, its
    pos = _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    return STEP_OK, phi, Jg, offset, pos, s, present, det, its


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
def settle_const(phi0, alpha, beta, lengths, straight, ucon, EI, GJ, model, max_step, min_steps,
                 tol, maxiter):
    """Converge at an actuation from phi0 (no acceptance tests) and return the backbone.

    Returns (converged, phi, Jg, offset, positions, s, present, det).
    """
    s, present, comp, ustar, offset = K.grid_and_offset_const(alpha, beta, lengths, straight, ucon,
                                                              model, max_step, min_steps)
    trans = 0.0 if model == K.MODEL_BENDING else 1.0
    phi, st, _res, _its, Jg = K.newton_jac(phi0, s, present, comp, ustar, EI, GJ, beta, offset,
                                           trans, tol, maxiter)
    det = np.linalg.det(Jg) if phi0.size > 1 else 1.0
    if st != K.STATUS_SUCCESS:
        return False, phi, Jg, offset, np.zeros((s.size, 3)), s, present, det
    pos = _positions(phi, s, present, comp, ustar, EI, GJ, beta, offset, trans)
    return True, phi, Jg, offset, pos, s, present, det
