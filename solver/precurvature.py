"""Precurvatures given piece by piece, which declare their own breakpoints.

A precurvature that is not smooth (a curved part whose curvature stops, a circle followed by a
clothoid) must have a grid node wherever it is not smooth: RK4 and the fourth-order Magnus method
lose their order on a step that straddles a jump (one step with an O(h) error gives a first-order
solution). :class:`solver.Tube` takes those arc lengths as ``precurvature_breaks``; a
:func:`piecewise_precurvature` declares them itself (its ``breaks`` attribute, which ``Tube``
picks up), so that they cannot be forgotten or mistyped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PiecewisePrecurvature", "piecewise_precurvature"]

PieceValue = float | Sequence[float] | Callable[[float], Sequence[float]]


def _as_vector(value: object, k: int) -> tuple[float, float, float] | None:
    """(ux, uy, uz) of a constant piece value, or None for a callable piece."""
    if callable(value):
        return None
    v = np.atleast_1d(np.asarray(value, dtype=float)).ravel()
    if v.shape == (1,):
        v = np.array([v[0], 0.0, 0.0])
    elif v.shape == (2,):
        v = np.array([v[0], v[1], 0.0])
    elif v.shape != (3,):
        raise ValueError(f"piece {k}: the precurvature must be a float, a 2- or 3-vector [1/m] "
                         f"or a callable, got {value!r}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"piece {k}: the precurvature must be finite [1/m], got {value!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True, eq=False)
class PiecewisePrecurvature:
    """``t -> (ux, uy, uz)`` [1/m] made of consecutive pieces (build with
    :func:`piecewise_precurvature`).

    Attributes
    ----------
    lengths : tuple of float
        Length of each piece [m], > 0, in order from the start of the curved part.
    values : tuple
        Each piece's precurvature: a constant (float about material x, or a 2-/3-vector) or a
        callable of the arc length *from the start of its piece* [m].
    """

    lengths: tuple[float, ...]
    values: tuple[PieceValue, ...]
    _starts: NDArray[np.float64] = field(init=False, repr=False)
    _consts: tuple[tuple[float, float, float] | None, ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lengths = tuple(float(x) for x in self.lengths)
        values = tuple(self.values)
        if len(lengths) == 0 or len(lengths) != len(values):
            raise ValueError("piecewise precurvature needs one value per piece and at least one "
                             f"piece, got {len(lengths)} lengths and {len(values)} values")
        for k, x in enumerate(lengths):
            if not math.isfinite(x) or x <= 0.0:
                raise ValueError(f"piece {k}: length must be a finite length > 0 [m], got {x!r}")
        consts = tuple(_as_vector(v, k) for k, v in enumerate(values))
        object.__setattr__(self, "lengths", lengths)
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "_starts", np.concatenate([[0.0], np.cumsum(lengths)]))
        object.__setattr__(self, "_consts", consts)

    @property
    def length(self) -> float:
        """Total length of the pieces [m] (the tube's curved length)."""
        return float(self._starts[-1])

    @property
    def breaks(self) -> tuple[float, ...]:
        """Arc lengths [m] where one piece ends and the next begins (interior boundaries)."""
        return tuple(float(x) for x in self._starts[1:-1])

    def _piece(self, t: float) -> int:
        # the piece a boundary point belongs to is the one that starts there; the solver samples
        # its steps strictly inside, so this choice never enters a result
        k = int(np.searchsorted(self._starts, t, side="right")) - 1
        return min(max(k, 0), len(self.lengths) - 1)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """Precurvature at ``t`` [m] from the start of the curved part, 0 <= t <= length."""
        t = float(t)
        tol = 1e-12 * max(1.0, self.length)
        if not (-tol <= t <= self.length + tol):
            raise ValueError(f"precurvature evaluated at t = {t!r} m, outside its pieces "
                             f"[0, {self.length!r}] m")
        k = self._piece(t)
        const = self._consts[k]
        if const is not None:
            return const
        fn = self.values[k]
        assert callable(fn)
        v = np.asarray(fn(t - float(self._starts[k])), dtype=float).ravel()
        if v.shape not in ((2,), (3,)):
            raise ValueError(f"piece {k}: precurvature(t) must return 2 or 3 numbers [1/m], got "
                             f"{v.tolist()!r}")
        return (float(v[0]), float(v[1]), float(v[2]) if v.size == 3 else 0.0)

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """(k, 3) precurvature at the arc lengths ``t`` (k,) [m] (vectorised over constant
        pieces)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        idx = np.clip(np.searchsorted(self._starts, t, side="right") - 1,
                      0, len(self.lengths) - 1)
        out = np.zeros((t.size, 3))
        for k, const in enumerate(self._consts):
            sel = idx == k
            if not np.any(sel):
                continue
            if const is not None:
                out[sel] = const
            else:
                out[sel] = [self(float(x)) for x in t[sel]]
        return out

    def __repr__(self) -> str:
        pieces = ", ".join(f"({x!r}, {v!r})" for x, v in zip(self.lengths, self.values,
                                                               strict=True))
        return f"piecewise_precurvature({pieces})"


def piecewise_precurvature(*pieces: tuple[float, PieceValue]) -> PiecewisePrecurvature:
    """A precurvature made of pieces ``(length [m], value)``, in order along the curved part.

    The result is a callable ``t -> (ux, uy, uz)`` for :class:`solver.Tube`'s ``precurvature``;
    its ``breaks`` (the arc lengths between pieces) become grid nodes of the solver and cell
    boundaries of the MuJoCo models without being listed again. The pieces' lengths must add up
    to the tube's ``curved_length`` (``Tube`` checks it).

    Parameters
    ----------
    *pieces : (float, value)
        ``value`` is a float ``kappa`` about material x, a constant ``(ux, uy)`` /
        ``(ux, uy, uz)`` [1/m], or a callable of the arc length from the start of the piece.

    Examples
    --------
    A wire curved at 37.12 1/m over 35.63 mm, then straight for its last 11.5 mm:

    >>> u = piecewise_precurvature((0.03563, 37.12), (0.0115, 0.0))
    >>> u.breaks
    (0.03563,)
    """
    if not pieces:
        raise ValueError("piecewise_precurvature needs at least one (length, value) piece")
    for k, p in enumerate(pieces):
        if not (isinstance(p, tuple | list) and len(p) == 2):
            raise ValueError(f"piece {k} must be a (length [m], precurvature) pair, got {p!r}")
    return PiecewisePrecurvature(lengths=tuple(float(p[0]) for p in pieces),
                                 values=tuple(p[1] for p in pieces))
