"""An independent scipy implementation of the concentric-tube equilibrium problem.

Written from Rucker, Webster and Chirikjian (IJRR 2010), Section 2.4 and 4-4.1 (eq. 6-29), and the
conventions of the README, *without* the solver's kernels: only the input objects
(``solver.Tube`` / ``solver.Robot``) are read, through their public fields (diameters, moduli,
lengths, the raw ``precurvature`` field). Stiffnesses, sections, precurvature evaluation, the
torsion equations, boundary conditions and the backbone are all re-derived here, so that a
mistake in the solver's formulation or numerics shows up as a disagreement.

Formulation (derived again, independently of solver/_kernels.py):

* Backbone frame ``R(s)`` is parallel transport (Bishop), ``R' = R [u_b]^``, ``u_b = (ux, uy, 0)``,
  ``p' = R e3``, ``R(0) = I``, ``p(0) = 0``. Tube i's material frame is ``R Rz(psi_i)``.
* Tube i's curvature in its material frame is ``Rz(-psi_i) u_b + psi_i' e3`` (eq. 7 with the
  Bishop frame as reference). The energy density (eq. 6) is
  ``sum_i EI_i/2 |u_b - w_i|^2 + GJ_i/2 (psi_i' - u*_iz)^2`` with ``w_i = Rz(psi_i) u*_i,xy``.
  Pointwise minimisation over ``u_b`` (eq. 18) gives ``u_b = sum EI_i w_i / sum EI_i`` over the
  tubes present at ``s``; Euler-Lagrange in ``psi_i`` (eq. 17, 23) gives, with the torsional
  strain ``tau_i = psi_i' - u*_iz``,
  ``(GJ_i tau_i)' = d/dpsi_i [EI_i/2 |u_b - w_i|^2] = EI_i (u_b x w_i)_z`` (envelope theorem: the
  u_b-derivative vanishes at the minimum). This is eq. 24-25 written in absolute angles.
* Natural boundary condition ``tau_i = 0`` at tube i's tip. Behind the exit the tubes are straight
  and coaxial, so tau_i is constant there and ``psi_i(0) = alpha_i - beta_i tau_i(0) +
  int_{beta_i}^{0} u*_iz`` (the transmission, eq. 46).
* The problem is piecewise: it is split at s = 0, at every tip and at every start of a curved
  part (Section 4.1: "integrating each continuous section one at a time ... enforcing continuity").

Two solution methods:

* ``method="bvp"``: ``scipy.integrate.solve_bvp`` on a multi-point formulation: every section is
  mapped to x in [0, 1] and the sections' states are stacked (2 n S unknown functions), with
  continuity conditions between consecutive sections and the proximal / distal conditions at the
  ends. The backbone is then integrated with ``solve_ivp`` (DOP853) using the collocation
  polynomial (C1 cubic) of the twist.
* ``method="shoot"``: forward shooting from s = 0 on the n unknowns tau_i(0) with ``solve_ivp``
  (DOP853, rtol 1e-12) section by section and ``scipy.optimize.root`` (hybr) on the residuals
  tau_i(tip_i) = 0; then one more pass integrating (psi, tau, R, p) together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import quad, solve_bvp, solve_ivp
from scipy.optimize import root

__all__ = ["RefResult", "reference_solve", "sample_translations", "tube_constants"]


# ----------------------------------------------------------------------------------------------
# inputs, read from the public fields only
# ----------------------------------------------------------------------------------------------
def tube_constants(tube) -> tuple[float, float]:
    """(EI, GJ) of an annulus from OD, ID, E and G (or nu): I = pi (OD^4 - ID^4) / 64, J = 2 I."""
    od, idia = float(tube.outer_diameter), float(tube.inner_diameter)
    inertia = math.pi * (od**4 - idia**4) / 64.0
    e = float(tube.youngs_modulus)
    if tube.shear_modulus is not None:
        g = float(tube.shear_modulus)
    else:
        g = e / (2.0 * (1.0 + float(tube.poisson_ratio)))
    return e * inertia, g * 2.0 * inertia


def _precurvature_fn(tube):
    """Vectorised t -> (k, 3) precurvature (material frame) of the curved part, from the field."""
    pc = tube.precurvature
    if callable(pc):
        def f(t):
            t = np.atleast_1d(np.asarray(t, dtype=float))
            out = np.zeros((t.size, 3))
            for k, tk in enumerate(t):
                v = np.asarray(pc(float(tk)), dtype=float).ravel()
                out[k, : v.size] = v
            return out
        return f, False
    v = np.atleast_1d(np.asarray(pc, dtype=float)).ravel()
    u = np.zeros(3)
    u[: v.size] = v

    def g(t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return np.broadcast_to(u, (t.size, 3)).copy()
    return g, True


def sample_translations(robot, rng: np.random.Generator, size: int) -> NDArray[np.float64]:
    """(size, n) translations uniform on the valid set (rejection from the box [-L_i, 0]^n).

    Valid: beta_1 <= ... <= beta_n <= 0, tips beta_i + L_i non-increasing outwards and >= 0.
    """
    L = np.array([float(t.straight_length + t.curved_length) for t in robot.tubes])
    n = L.size
    out = np.empty((0, n))
    while out.shape[0] < size:
        b = -rng.random((max(4 * size, 1024), n)) * L
        tips = b + L
        ok = np.all(tips >= 0.0, axis=1)
        if n > 1:
            ok &= np.all(b[:, :-1] <= b[:, 1:], axis=1)
            ok &= np.all(tips[:, :-1] >= tips[:, 1:], axis=1)
        out = np.vstack([out, b[ok]])
    return out[:size]


# ----------------------------------------------------------------------------------------------
@dataclass
class RefResult:
    """Result of :func:`reference_solve`."""

    success: bool
    message: str
    tip_position: NDArray[np.float64]
    s: NDArray[np.float64]
    positions: NDArray[np.float64]  # (m, 3) at s
    frames: NDArray[np.float64]  # (m, 3, 3) at s
    twist: NDArray[np.float64]  # (n, m) psi_i at s (NaN beyond tube i's tip)
    tau0: NDArray[np.float64]  # (n,) torsional strain at s = 0 [1/m]
    distal_angles: NDArray[np.float64]  # (n,) psi_i at tube i's tip
    bc_residual: float  # max |tau_i(tip_i)| [1/m] (shoot) or the bvp's boundary residual
    nfev: int


class _Problem:
    """Sections, coefficients and right-hand side of one actuation."""

    def __init__(self, robot, rotations, translations):
        n = len(robot.tubes)
        self.n = n
        a = np.asarray(rotations, dtype=float).reshape(n)
        b = np.zeros(n) if translations is None else np.asarray(translations, float).reshape(n)
        self.alpha, self.beta = a, np.minimum(b, 0.0)
        consts = [tube_constants(t) for t in robot.tubes]
        self.EI = np.array([c[0] for c in consts])
        self.GJ = np.array([c[1] for c in consts])
        self.length = np.array([float(t.straight_length + t.curved_length) for t in robot.tubes])
        self.lc = np.array([float(t.curved_length) for t in robot.tubes])
        self.tip = self.beta + self.length
        self.cst = self.beta + np.array([float(t.straight_length) for t in robot.tubes])
        fns = [_precurvature_fn(t) for t in robot.tubes]
        self.ufun = [f for f, _ in fns]
        self.s_end = float(self.tip.max())
        tol = 1e-12 * max(1.0, self.s_end)
        pts = [0.0, self.s_end]
        pts += [float(x) for x in self.tip if tol < x < self.s_end - tol]
        pts += [float(x) for x in self.cst if tol < x < self.s_end - tol]
        pts = sorted(pts)
        brk = [pts[0]]
        for x in pts[1:]:
            if x - brk[-1] > tol:
                brk.append(x)
        brk[-1] = self.s_end
        self.brk = np.array(brk)
        self.nsec = len(brk) - 1
        # per section: which tubes are present, and which are in their curved part
        self.present = np.zeros((self.nsec, n), dtype=bool)
        self.curved = np.zeros((self.nsec, n), dtype=bool)
        for j in range(self.nsec):
            mid = 0.5 * (brk[j] + brk[j + 1])
            self.present[j] = self.tip > mid
            self.curved[j] = self.present[j] & (self.cst < mid)
        # proximal offsets: alpha_i + built-in twist of the curved part held straight behind s = 0
        self.offset = self.alpha.copy()
        for i in range(n):
            lo, hi = self.cst[i], min(0.0, self.tip[i])
            if hi > lo:
                f = self.ufun[i]
                val, _ = quad(lambda s, f=f, c=self.cst[i]: f(s - c)[0, 2], lo, hi,
                              epsabs=1e-14, epsrel=1e-13, limit=200)
                self.offset[i] += val

    def ustar(self, sec: int, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 3, m) precurvature of each tube at s in section sec (0 where straight / absent)."""
        s = np.atleast_1d(s)
        u = np.zeros((self.n, 3, s.size))
        for i in range(self.n):
            if self.curved[sec, i]:
                t = np.clip(s - self.cst[i], 0.0, self.lc[i])
                u[i] = self.ufun[i](t).T
        return u

    def bending(self, sec, s, psi):
        """u_b (2, m) and w (2, n, m) at s (m,) with twist psi (n, m)."""
        u = self.ustar(sec, s)
        c, sn = np.cos(psi), np.sin(psi)
        wx = c * u[:, 0] - sn * u[:, 1]
        wy = sn * u[:, 0] + c * u[:, 1]
        pres = self.present[sec][:, None]
        EIp = np.where(pres, self.EI[:, None], 0.0)
        eis = EIp.sum(axis=0)
        ubx = (EIp * wx).sum(axis=0) / eis
        uby = (EIp * wy).sum(axis=0) / eis
        return ubx, uby, wx, wy, u

    def rhs(self, sec, s, y):
        """d/ds of (psi (n), tau (n)) [, R (9), p (3)], y (2n[+12],) or (2n[+12], m)."""
        vec = y.ndim == 2
        Y = y if vec else y[:, None]
        s = np.atleast_1d(s) if vec else np.array([s])
        n = self.n
        psi, tau = Y[:n], Y[n : 2 * n]
        ubx, uby, wx, wy, u = self.bending(sec, s, psi)
        pres = self.present[sec][:, None]
        dtau = np.where(pres, (self.EI / self.GJ)[:, None] * (ubx * wy - uby * wx), 0.0)
        dpsi = np.where(pres, tau + u[:, 2], 0.0)
        out = [dpsi, dtau]
        if Y.shape[0] > 2 * n:  # backbone: R' = R [u_b]^, p' = R e3
            R = Y[2 * n : 2 * n + 9].reshape(3, 3, -1)
            W = np.zeros((3, 3, s.size))
            W[0, 2], W[2, 0] = uby, -uby
            W[1, 2], W[2, 1] = -ubx, ubx
            dR = np.einsum("ijm,jkm->ikm", R, W)
            out += [dR.reshape(9, -1), R[:, 2]]
        d = np.concatenate(out, axis=0)
        return d if vec else d[:, 0]

    # ---- initial guesses -----------------------------------------------------------------
    def linear_guess(self, distal: ArrayLike | None) -> NDArray[np.float64]:
        """tau(0) of a linear twist reaching the relative distal angles ``distal`` (solver's
        convention for ``guess``; only differences matter). Torque-free common mode."""
        if distal is None:
            return np.zeros(self.n)
        d = np.asarray(distal, dtype=float).reshape(self.n)
        d = d - d[0]
        w = self.GJ / self.length
        c = float(np.sum(w * (self.offset - d)) / np.sum(w))
        return (c + d - self.offset) / self.length


def _shoot(prob: _Problem, tau0, rtol, atol, with_pose=False, s_eval=None):
    y = np.concatenate([prob.offset - prob.beta * tau0, tau0])
    if with_pose:
        y = np.concatenate([y, np.eye(3).ravel(), np.zeros(3)])
    nfev = 0
    ys, ss = [], []
    for j in range(prob.nsec):
        a, b = prob.brk[j], prob.brk[j + 1]
        te = None
        if s_eval is not None:  # always end on b: the state is handed on to the next section
            te = np.append(s_eval[(s_eval >= a) & (s_eval < b)], b)
        sol = solve_ivp(lambda s, yy, j=j: prob.rhs(j, s, yy), (a, b), y, method="DOP853",
                        rtol=rtol, atol=atol, t_eval=te)
        nfev += sol.nfev
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed in section {j}: {sol.message}")
        y = sol.y[:, -1].copy()
        if te is not None:
            ys.append(sol.y)
            ss.append(sol.t)
    return y, nfev, ss, ys


def reference_solve(robot, rotations, translations=None, *, method: str = "shoot",
                    guess: ArrayLike | None = None, tau0_guess: ArrayLike | None = None,
                    rtol: float = 1e-12, bvp_tol: float = 1e-9,
                    s_eval: ArrayLike | None = None) -> RefResult:
    """Equilibrium of the general torsion model by scipy (see the module docstring).

    guess : (n,) distal angles as for ``solver.solve`` (only differences are used) giving a
        linear-twist initial guess; or ``tau0_guess`` (n,) torsional strains at s = 0 [1/m].
    s_eval : output arc lengths in [0, s_end] (default 201 uniform points).
    """
    if method not in ("shoot", "bvp"):
        raise ValueError(f"method must be 'shoot' or 'bvp', got {method!r}")
    prob = _Problem(robot, rotations, translations)
    n = prob.n
    if s_eval is None:
        s_eval = np.linspace(0.0, prob.s_end, 201)
    s_eval = np.clip(np.asarray(s_eval, dtype=float), 0.0, prob.s_end)
    tau_init = (np.asarray(tau0_guess, float).reshape(n) if tau0_guess is not None
                else prob.linear_guess(guess))
    atol = 1e-13
    if method == "shoot":
        nf = [0]

        def resid(t0):
            y, k, _, _ = _shoot(prob, t0, rtol, atol)
            nf[0] += k
            return y[n : 2 * n]

        # residual and unknowns are both torsional strains [1/m]
        sol = root(resid, tau_init, method="hybr", options={"xtol": 1e-12})
        tau0 = sol.x
        bc = float(np.max(np.abs(sol.fun)))
        # judged by the residual itself: hybr reports "not making good progress" when it sits at
        # round-off (|tau(tip)| ~ 1e-15 1/m) without meeting xtol
        ok = bool(np.isfinite(bc) and bc < 1e-10)
        msg = f"{sol.message} (max |tau_i(tip_i)| = {bc:.1e} 1/m)"
        twist, pos, frames = _pose_from_shooting(prob, tau0, rtol, atol, s_eval)
        distal = _shoot(prob, tau0, rtol, atol)[0][:n]  # psi is frozen beyond each tip
        nfev = nf[0]
    else:
        twist, pos, frames, tau0, distal, ok, msg, bc, nfev = _bvp(prob, tau_init, bvp_tol, rtol,
                                                                   atol, s_eval)
    for i in range(n):  # NaN beyond each tube's tip (as the solver)
        twist[i, s_eval > prob.tip[i] + 1e-12] = np.nan
    return RefResult(success=ok, message=msg, tip_position=pos[-1].copy(), s=s_eval,
                     positions=pos, frames=frames, twist=twist, tau0=tau0,
                     distal_angles=distal, bc_residual=bc, nfev=nfev)


def _pose_from_shooting(prob, tau0, rtol, atol, s_eval):
    n = prob.n
    _, _, ss, ys = _shoot(prob, tau0, rtol, atol, with_pose=True, s_eval=s_eval)
    s_all = np.concatenate(ss)
    y_all = np.concatenate(ys, axis=1)
    # a node on a section boundary appears twice (end of one, start of the next): same values
    idx = np.searchsorted(s_all, s_eval, side="left")
    y = y_all[:, idx]
    twist = y[:n].copy()
    frames = y[2 * n : 2 * n + 9].T.reshape(-1, 3, 3)
    pos = y[2 * n + 9 :].T.copy()
    return twist, pos, frames


def _bvp(prob: _Problem, tau_init, tol, rtol, atol, s_eval):
    n, S = prob.n, prob.nsec
    m2 = 2 * n
    lens = np.diff(prob.brk)

    def fun(x, Y):
        out = np.empty_like(Y)
        for j in range(S):
            s = prob.brk[j] + lens[j] * x
            out[j * m2 : (j + 1) * m2] = lens[j] * prob.rhs(j, s, Y[j * m2 : (j + 1) * m2])
        return out

    def bc(ya, yb):
        r = []
        y0 = ya[:m2]
        r.append(y0[:n] + prob.beta * y0[n:] - prob.offset)  # psi(0) + beta tau(0) = offset
        for j in range(S - 1):
            r.append(yb[j * m2 : (j + 1) * m2] - ya[(j + 1) * m2 : (j + 2) * m2])
        r.append(yb[(S - 1) * m2 + n : S * m2])  # tau = 0 at the end (tau frozen past a tip)
        return np.concatenate(r)

    # initial guess: the linear twist of tau_init, tau decaying linearly to 0 at each tip
    x = np.linspace(0.0, 1.0, 41)
    Y0 = np.zeros((m2 * S, x.size))
    psi0 = prob.offset - prob.beta * tau_init
    for j in range(S):
        s = prob.brk[j] + lens[j] * x
        for i in range(n):
            tip = max(prob.tip[i], 1e-300)
            sc = np.minimum(s, prob.tip[i])
            Y0[j * m2 + i] = psi0[i] + tau_init[i] * (sc - 0.5 * sc**2 / tip)
            Y0[j * m2 + n + i] = tau_init[i] * np.clip(1.0 - s / tip, 0.0, None)
    sol = solve_bvp(fun, bc, x, Y0, tol=tol, max_nodes=200000, bc_tol=1e-11)
    ok = bool(sol.success)
    msg = str(sol.message)
    bcres = float(np.max(np.abs(bc(sol.sol(0.0), sol.sol(1.0)))))
    tau0 = sol.sol(0.0)[n:m2].copy()

    def twist_at(j, s):
        return sol.sol((s - prob.brk[j]) / lens[j])[j * m2 : j * m2 + n]

    # backbone with solve_ivp on (R, p), the twist from the collocation interpolant
    y = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    Rs, ps, ts, tw = [], [], [], []
    nfev = 0
    for j in range(S):
        a, b = prob.brk[j], prob.brk[j + 1]

        def f(s, yy, j=j):
            psi = twist_at(j, np.atleast_1d(s))
            ubx, uby, _, _, _ = prob.bending(j, np.atleast_1d(s), psi)
            R = yy[:9].reshape(3, 3)
            W = np.array([[0.0, 0.0, uby[0]], [0.0, 0.0, -ubx[0]], [-uby[0], ubx[0], 0.0]])
            return np.concatenate([(R @ W).ravel(), R[:, 2]])

        te = np.append(s_eval[(s_eval >= a) & (s_eval < b)], b)  # end on b (handed on)
        out = solve_ivp(f, (a, b), y, method="DOP853", rtol=rtol, atol=atol, t_eval=te)
        nfev += out.nfev
        y = out.y[:, -1].copy()
        ts.append(out.t)
        Rs.append(out.y[:9])
        ps.append(out.y[9:])
        tw.append(twist_at(j, out.t))
    s_all = np.concatenate(ts)
    idx = np.searchsorted(s_all, s_eval, side="left")
    frames = np.concatenate(Rs, axis=1)[:, idx].T.reshape(-1, 3, 3)
    pos = np.concatenate(ps, axis=1)[:, idx].T.copy()
    twist = np.concatenate(tw, axis=1)[:, idx].copy()
    distal = sol.sol(1.0)[(S - 1) * m2 : (S - 1) * m2 + n].copy()  # psi frozen beyond each tip
    return (twist, pos, frames, tau0, distal, ok and bcres < 1e-8, msg, bcres,
            nfev + sol.niter)


def reference_continuation(robot, rotations, translations=None, *, method: str = "shoot",
                           steps: int = 12, **kw) -> RefResult:
    """Follow the equilibrium from the aligned configuration (all base angles equal to alpha_1,
    a single torsion-free equilibrium) along the straight path to ``rotations`` (the paper's
    Section 4.3 recipe for picking the physically reached branch), warm-starting each step
    from the previous tau(0)."""
    a = np.asarray(rotations, dtype=float).ravel()
    start = np.full_like(a, a[0])
    tau0 = np.zeros(a.size)
    res = None
    for lam in np.linspace(0.0, 1.0, steps + 1)[1:]:
        res = reference_solve(robot, start + lam * (a - start), translations, method=method,
                              tau0_guess=tau0, **kw)
        if not res.success:
            return res
        tau0 = res.tau0
    assert res is not None
    return res
