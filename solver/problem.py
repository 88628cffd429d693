"""The discretised boundary-value problem of one actuation: grid, precurvature samples, offsets.

A :class:`Problem` is what the kernels consume. It is built once per actuation (and model) and
reused by Newton, the backbone integration, stability and energy evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _kernels as K
from .tubes import Robot, Tube, validate_actuation

MODELS = {"torsion": K.MODEL_TORSION, "transmission": K.MODEL_TRANSMISSION,
          "bending": K.MODEL_BENDING, "planar": K.MODEL_BENDING}

#: ``max_step=None`` picks the step from the robot: h = min(STEP_CAP, STEP_KAPPA / kappa_max).
#: RK4 (torsion) + 4th-order Magnus (pose) with h kappa = 0.1 leave a tip error of ~1e-8 m on the
#: presets (tests/test_solver_core.py::test_tip_converges_at_fourth_order), 100x below 1 um.
DEFAULT_MAX_STEP = None
STEP_CAP = 4e-3
STEP_KAPPA = 0.1


def auto_step(robot: Robot, cap: float = STEP_CAP) -> float:
    """Default largest integration step [m] for ``robot`` (see :data:`DEFAULT_MAX_STEP`)."""
    kmax = robot.max_precurvature
    return cap if kmax == 0.0 else min(cap, STEP_KAPPA / kmax)


def model_code(model: str) -> int:
    try:
        return MODELS[model]
    except KeyError:
        raise ValueError(f"model must be one of {sorted(MODELS)}, got {model!r}") from None


@dataclass(frozen=True, eq=False)
class Problem:
    """Grid and coefficients of one actuation of one robot.

    Attributes
    ----------
    s : (M+1,) grid nodes [m] from 0 to the innermost tip; every section boundary is a node.
    present, comp : (M, n) tube present in step k; torsional compliance flag (0 = rigid).
    ustar : (M, 3, n, 3) precurvature [1/m] of each tube at the start, middle, end of each step.
    offset : (n,) alpha_i + integral of u*_iz behind the exit [rad] (proximal condition).
    """

    robot: Robot
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    model: str
    s: NDArray[np.float64]
    present: NDArray[np.float64]
    comp: NDArray[np.float64]
    ustar: NDArray[np.float64]
    offset: NDArray[np.float64]
    EI: NDArray[np.float64]
    GJ: NDArray[np.float64]
    trans: float

    @property
    def tips(self) -> NDArray[np.float64]:
        """(n,) tip arc length of each tube [m]."""
        return self.translations + self.robot.lengths

    @property
    def tip_index(self) -> NDArray[np.int64]:
        """(n,) index of each tube's tip node in ``s``."""
        return np.searchsorted(self.s, self.tips - 1e-12 * max(1.0, self.s[-1]))

    def shoot(self, phi: NDArray[np.float64], sens: bool = True, store: bool = False):
        n, m1 = self.robot.n, self.s.size
        psi = np.empty((n, m1)) if store else np.zeros((1, 1))
        tau = np.empty((n, m1)) if store else np.zeros((1, 1))
        det = np.empty(m1) if store else np.zeros(1)
        r, J, Sp, St = K.shoot(np.asarray(phi, float), self.s, self.present, self.comp, self.ustar,
                               self.EI, self.GJ, self.translations, self.offset, self.trans, sens,
                               store, psi, tau, det)
        return r, J, Sp, St, psi, tau, det


def _validate_numerics(max_step: float, min_steps: int) -> None:
    if max_step is not None and np.isfinite(max_step) and 0 < max_step < 1e-6:
        raise ValueError(f"max_step must lie in [1e-6, inf) m (a finer grid only adds round-off), "
                         f"got {max_step!r}")
    if max_step is None or not np.isfinite(max_step) or max_step <= 0:
        raise ValueError(f"max_step must be a finite step > 0 [m], got {max_step!r}")
    if int(min_steps) < 1:
        raise ValueError(f"min_steps must be >= 1, got {min_steps!r}")


def step_fractions(tube: Tube) -> tuple[float, float, float]:
    """Where in each RK4 step (fractions of it) a tube's precurvature is sampled: start,
    middle, end; with breaks the ends just inside the step (a break is a node, and each step
    must see the precurvature of its own side of it: one-sided limits)."""
    return (1e-9, 0.5, 1.0 - 1e-9) if tube.precurvature_breaks else (0.0, 0.5, 1.0)


def build_problem(robot: Robot, rotations: ArrayLike, translations: ArrayLike | None,
                  model: str = "torsion", max_step: float | None = DEFAULT_MAX_STEP,
                  min_steps: int = 2) -> Problem:
    """Validate an actuation and discretise its boundary-value problem."""
    code = model_code(model)
    if max_step is None:
        max_step = auto_step(robot)
    _validate_numerics(max_step, min_steps)
    alpha, beta = validate_actuation(robot, rotations, translations)
    if model == "planar":
        _check_planar(robot, alpha)
    tips = beta + robot.lengths
    cst = beta + robot.straight_lengths
    s, present, comp, ustar = _discretise(robot, tips, cst, code, float(max_step),
                                          int(min_steps))
    if robot.all_constant:
        ucon = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        behind = np.maximum(0.0, np.minimum(0.0, tips) - cst)
        offset = alpha + ucon[:, 2] * behind
    else:
        offset = alpha.copy()
        for i, tube in enumerate(robot.tubes):
            held = float(np.clip(min(0.0, float(tips[i])) - float(cst[i]), 0.0, None))
            if held > 0.0:
                # built-in twist rate of the curved part held straight behind the exit
                # (Gauss-Legendre on each smooth piece)
                xg, wg = np.polynomial.legendre.leggauss(16)
                knots = [0.0, *(b for b in tube.precurvature_breaks if 0.0 < b < held), held]
                for lo, hi in zip(knots[:-1], knots[1:], strict=True):
                    tq = lo + 0.5 * (hi - lo) * (xg + 1.0)
                    offset[i] += 0.5 * (hi - lo) * float(wg @ tube.precurvature_at(tq)[:, 2])
    return Problem(
        robot=robot, rotations=alpha, translations=beta, model=model, s=s, present=present,
        comp=comp, ustar=ustar, offset=offset, EI=robot.bending_stiffness,
        GJ=robot.torsional_stiffness, trans=0.0 if code == K.MODEL_BENDING else 1.0,
    )


def regrid(prob: Problem, max_step: float, min_steps: int = 1) -> Problem:
    """The same (already validated) actuation discretised on another grid: only the grid and
    the samples on it change (the proximal offsets do not depend on the grid). For the default
    rule's coarse continuation, which would otherwise validate and integrate the offsets
    again."""
    _validate_numerics(max_step, min_steps)
    s, present, comp, ustar = _discretise(prob.robot, prob.tips,
                                          prob.translations + prob.robot.straight_lengths,
                                          model_code(prob.model), float(max_step),
                                          int(min_steps))
    return replace(prob, s=s, present=present, comp=comp, ustar=ustar)


def _discretise(robot: Robot, tips: NDArray[np.float64], cst: NDArray[np.float64], code: int,
                max_step: float, min_steps: int
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.float64]]:
    """Grid (:func:`_grid`), presence, torsional compliance and precurvature samples of one
    translation, given its tips and curved starts (beta + L, beta + straight lengths [m]):
    (s (M+1,), present (M, n), comp (M, n), ustar (M, 3, n, 3))."""
    n = robot.n
    s, present, curved = _grid(robot, tips, cst, max_step, min_steps)
    if robot.all_constant:
        ucon = np.array([t.constant_precurvature for t in robot.tubes], dtype=float)
        ustar = K.constant_ustar(curved, ucon)
    else:
        ustar = np.zeros((s.size - 1, 3, n, 3))
        for i, tube in enumerate(robot.tubes):
            rows = curved[:, i] > 0.5
            if np.any(rows):
                frac = np.array(step_fractions(tube))
                pts = s[:-1, None] + np.diff(s)[:, None] * frac[None, :]  # (M, 3)
                t = (pts[rows] - cst[i]).ravel()
                u = tube.precurvature_at(np.clip(t, 0.0, tube.curved_length))
                ustar[rows, :, i, :] = u.reshape(-1, 3, 3)
    M = s.size - 1
    if code == K.MODEL_TORSION:
        comp = np.ones((M, n))
    elif code == K.MODEL_TRANSMISSION:
        comp = 1.0 - curved
    else:
        comp = np.zeros((M, n))
    return s, present, comp, ustar


def _grid(robot: Robot, tips: NDArray[np.float64], cst: NDArray[np.float64], max_step: float,
          min_steps: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Grid nodes and per-step flags (``K.build_grid``), with every precurvature break a node.

    A break at backbone arc length s_b enters ``K.build_grid`` as an extra zero-length "tube"
    (tip = curved start = s_b): the kernel makes every tip a node, and such a tube is never
    present in front of its tip nor curved, so it changes nothing else; its columns are dropped.
    """
    extra = []
    s_end = float(np.max(tips))
    for i, tube in enumerate(robot.tubes):
        for b in tube.precurvature_breaks:
            sb = float(cst[i]) + b
            if 0.0 < sb < min(float(tips[i]), s_end):
                extra.append(sb)
    if not extra:
        return K.build_grid(tips, cst, max_step, min_steps)
    pts = np.array(extra)
    s, present, curved = K.build_grid(np.concatenate([tips, pts]), np.concatenate([cst, pts]),
                                      max_step, min_steps)
    n = robot.n
    return s, np.ascontiguousarray(present[:, :n]), np.ascontiguousarray(curved[:, :n])


def _check_planar(robot: Robot, alpha: NDArray[np.float64]) -> None:
    """The planar model (eq. 9-10) needs co-planar precurvatures: base angles 0 or pi mod 2pi."""
    for i, tube in enumerate(robot.tubes):
        if tube.constant_precurvature is None:
            t = np.linspace(0.0, tube.curved_length, 33)
            u = tube.precurvature_at(t)
        else:
            u = np.array([tube.constant_precurvature])
        if np.any(np.abs(u[:, 1:]) > 1e-12 * max(1.0, np.abs(u).max())):
            raise ValueError(
                f"model='planar' needs planar precurvature (uy = uz = 0); tube {i} has "
                "out-of-plane components: use model='bending' or 'torsion'"
            )
        c = np.cos(alpha[i])
        if abs(abs(c) - 1.0) > 1e-9:
            raise ValueError(
                f"model='planar' needs co-planar tubes: rotations[{i}] = {alpha[i]!r} rad must be "
                "0 or pi (mod 2 pi); use model='bending' or 'torsion'"
            )
