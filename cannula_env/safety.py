"""Linearised safety constraints on a step of the actions: obstacle clearances, elastic stability.

A constraint is a margin h of the model's equilibrium that must stay positive (the clearance of
the body from an obstacle [m]; the stability determinant of the equilibrium, 0 at a fold where
the robot snaps) with its gradient g per action unit. A step x keeps it to first order in the
velocity-damper form of resolved-rate collision avoidance (Faverjon and Tournassoud, ICRA
1987): where h < ``influence``, ``g . x >= -gain (h - margin)``, i.e. the step may close at most
the fraction ``gain`` of what is left above ``margin`` (and must open it below). The same
device keeps a concentric-tube robot away from elastic instability, the redundancy resolution
of Anderson et al. (IJRR 2024) on a stability measure of the equilibrium.

:func:`safe_step` projects a step onto the intersection of such constraints with the action
box (Dykstra's alternating projection), vectorised over leading batch axes, in float32 like
the observations it is computed from; HER relabelling recomputes it from them
(:func:`cannula_env.reach.model_step`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver.jit import njit

__all__ = ["Damper", "CLEARANCE", "STABILITY", "safe_step"]


@dataclass(frozen=True, kw_only=True)
class Damper:
    """The velocity damper of one kind of margin (units of the margin).

    Attributes
    ----------
    influence : float
        The margin beyond which it does not constrain a step.
    margin : float
        The margin the constrained step keeps, < influence.
    gain : float
        Fraction of the margin above ``margin`` one step may close, in (0, 1].
    min_gradient : float
        Gradient norm per action unit below which a row does not constrain, >= 0: a margin the
        actions cannot move (to the differences' resolution) gives no direction, and below its
        kept margin it would otherwise push a full step along rounding noise.
    """

    influence: float
    margin: float
    gain: float
    min_gradient: float

    def __post_init__(self) -> None:
        for name in ("influence", "margin", "gain", "min_gradient"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        if not self.margin < self.influence:
            raise ValueError(f"margin must be < influence, got margin={self.margin!r}, "
                             f"influence={self.influence!r}")
        if not (0.0 < self.gain <= 1.0):
            raise ValueError(f"gain must be in (0, 1], got {self.gain!r}")
        if self.min_gradient < 0.0:
            raise ValueError(f"min_gradient must be >= 0, got {self.min_gradient!r}")


#: Obstacle clearances [m]. A full action moves a body point by at most a few millimetres (0.1
#: rad about the axis at a few centimetres, or a 2 mm translation), so only obstacles nearer
#: than 5 mm can be reached within one step; the margin (0.7 mm) is below the scenes'
#: placement margin (1 mm from the start and goal backbones), so the goal's own configuration
#: keeps it; the gain 0.5 leaves half of the clearance for the curvature of the clearance along
#: a step (the constraints are linearised). Gradients below 0.1 um per action unit are below
#: the forward differences' resolution (the solver's tolerance over a 0.02 unit step).
CLEARANCE = Damper(influence=5e-3, margin=0.7e-3, gain=0.5, min_gradient=1e-7)
#: The stability determinant (``solver.SolveResult.stability_det``: 1 for uncoupled tubes, 0
#: at a fold). On the Table 1 pair, coupled past its bifurcation, it falls from 3.4 (aligned)
#: to 0 at the fold; near the fold it falls faster than its linearisation says (a square root
#: of the distance to the fold), hence the wide margin. Calibrated there with the Jacobian
#: baseline (``CannulaReachSnap-v0``, solver dynamics, 120 seeded episodes): snaps in 12 of
#: them without the damper and in none with it, at 82 % success against 87 %. It is not a
#: universal distance to a fold: the snap-free three_tube preset has determinants down to 0.56,
#: which is why stability is an option (``observe_stability``). Gradients below 1e-6 per action
#: unit are at the differences' resolution.
STABILITY = Damper(influence=2.0, margin=0.5, gain=0.5, min_gradient=1e-6)
#: Dykstra sweeps: with a few active half-spaces and the box the iteration converges to well
#: below the float32 resolution of an action (tests/test_safety.py).
ITERATIONS = 60


@njit
def _dykstra(x, G, lo, active, iters):
    """Dykstra's alternating projection (Boyle and Dykstra, 1986) of each row of x (B, m) onto
    {y : G_j y >= lo_j for the active j} with the box [-1, 1]^m, in place; G (B, k, m)."""
    B, k, m = G.shape
    p = np.zeros((k + 1, m))
    y = np.zeros(m)
    for b in range(B):
        anyk = False
        for j in range(k):
            if active[b, j]:
                anyk = True
        if not anyk:
            for i in range(m):
                x[b, i] = min(1.0, max(-1.0, x[b, i]))
            continue
        p[:, :] = 0.0
        for _ in range(iters):
            for j in range(k + 1):
                for i in range(m):
                    y[i] = x[b, i] + p[j, i]
                if j < k:
                    gg = 0.0
                    v = -lo[b, j]
                    for i in range(m):
                        gg += G[b, j, i] * G[b, j, i]
                        v += G[b, j, i] * y[i]
                    f = v / gg if (active[b, j] and gg > 0.0 and v < 0.0) else 0.0
                    for i in range(m):
                        z = y[i] - f * G[b, j, i]
                        p[j, i] = y[i] - z
                        x[b, i] = z
                else:
                    for i in range(m):
                        z = min(1.0, max(-1.0, y[i]))
                        p[j, i] = y[i] - z
                        x[b, i] = z


def safe_step(step: ArrayLike, *constraints: tuple[ArrayLike, Damper]) -> NDArray[np.float32]:
    """A step of the actions that keeps the given margins to first order.

    The Euclidean projection of ``step`` onto ``{x in [-1, 1]^m : g_j . x >= -gain (h_j -
    margin) for every constraint j with h_j < influence}`` (each constraint with its kind's
    :class:`Damper`). Where the constraints and the box have no common point the result is a
    point of the box between them (Dykstra's iteration ends on the box).

    Parameters
    ----------
    step : (..., m) array_like
        Actions (``Box(-1, 1)`` units), e.g. the resolved-rate step toward a goal.
    *constraints : (rows, damper) pairs
        ``rows`` (..., k * (1 + m)) or (..., k, 1 + m): per constraint its margin h and its
        gradient per action unit (the ``model_clearance`` and ``model_stability``
        observations); rows with h >= ``damper.influence`` (padding) do not constrain.

    Returns
    -------
    (..., m) float32 ndarray
    """
    x = np.asarray(step, dtype=np.float64)
    m = x.shape[-1]
    gs, los, acts = [], [], []
    for j, (rows, damper) in enumerate(constraints):
        r = np.asarray(rows, dtype=np.float64)
        lead = x.shape[:-1]
        flat_ok = r.ndim == len(lead) + 1 and r.shape[-1] % (1 + m) == 0
        rows_ok = r.ndim == len(lead) + 2 and r.shape[-1] == 1 + m
        if r.shape[:len(lead)] != lead or not (flat_ok or rows_ok):
            raise ValueError(f"constraint {j}: rows of shape {r.shape} do not fit a step of "
                             f"shape {x.shape}: expected {lead} + (k * {1 + m},) or {lead} + "
                             f"(k, {1 + m})")
        r = r.reshape(lead + (-1, 1 + m))
        h = r[..., 0].reshape(-1, r.shape[-2])
        g = r[..., 1:].reshape(-1, r.shape[-2], m)
        gs.append(g)
        los.append(-damper.gain * (h - damper.margin))
        acts.append((h < damper.influence)
                    & (np.linalg.norm(g, axis=-1) > damper.min_gradient))
    flat = np.ascontiguousarray(x.reshape(-1, m))
    if gs:
        _dykstra(flat, np.ascontiguousarray(np.concatenate(gs, axis=1)),
                 np.ascontiguousarray(np.concatenate(los, axis=1)),
                 np.ascontiguousarray(np.concatenate(acts, axis=1)), ITERATIONS)
    else:
        np.clip(flat, -1.0, 1.0, out=flat)
    return flat.reshape(x.shape).astype(np.float32)
