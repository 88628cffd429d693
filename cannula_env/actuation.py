"""Actuation limits: the box limits of each tube and the nesting constraints between tubes.

Translations beta_i [m] (innermost first) must satisfy, besides the per-tube box
``low_i <= beta_i <= high_i`` (within the robot's own range ``-L_i <= beta_i <= 0``):

* ``beta_i <= beta_{i+1}``: an inner tube's base lies behind the next tube's base;
* ``beta_i + L_i >= beta_{i+1} + L_{i+1}``: an inner tube's tip lies beyond the next tube's tip.

(With these, ``beta_i + L_i >= 0`` for every tube follows from the outermost one.) Rotations are
unlimited unless a box is given.

A commanded move is enforced by stopping each tube at the first limit it would cross: tubes are
updated innermost first, each clipped to the interval its box and its (current) neighbours allow.
No tube moves that was not commanded to, the result is always valid, and every limit that stopped
a tube is reported (:class:`LimitReport`), never silently ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot

__all__ = ["ActuationLimits", "LimitReport"]


@dataclass(frozen=True, eq=False)
class LimitReport:
    """Which limits stopped a commanded move.

    Attributes
    ----------
    hit : (2n,) bool
        Per action component (rotations then translations, innermost first): the applied
        increment differs from the commanded one.
    messages : tuple of str
        One line per limited component, naming the tube and the limit.
    """

    hit: NDArray[np.bool_]
    messages: tuple[str, ...]

    @property
    def any(self) -> bool:
        return bool(self.hit.any())


class ActuationLimits:
    """Box and nesting limits of one robot's actuation.

    Parameters
    ----------
    robot : Robot
    rotation_limits : None, [low, high], or (n, 2) [rad]
    translation_limits : None or (n, 2) [m] (intersected with ``[-L_i, 0]``)
    min_extension : float
        Every tube's tip stays at least this far beyond the exit [m] (it suffices to impose it on
        the outermost tube; the nesting does the rest). The solver has no solution with a tip
        exactly at the exit.
    """

    #: Least share of valid candidates in the per-tube translation box for :meth:`sample` to
    #: draw from it (else from the nesting box).
    BOX_ACCEPTANCE = 0.05

    def __init__(self, robot: Robot, rotation_limits: ArrayLike | None = None,
                 translation_limits: ArrayLike | None = None, min_extension: float = 1e-3):
        n = robot.n
        self.n = n
        self.lengths = robot.lengths.astype(float)
        self._unlimited_rotation = rotation_limits is None
        if rotation_limits is None:
            self.rot_low = np.full(n, -np.inf)
            self.rot_high = np.full(n, np.inf)
        else:
            rl = np.asarray(rotation_limits, dtype=float)
            if rl.shape == (2,):
                rl = np.tile(rl, (n, 1))
            if rl.shape != (n, 2) or np.any(rl[:, 0] > rl[:, 1]):
                raise ValueError(f"rotation_limits must be [low, high] or {n} such pairs [rad], "
                                 f"got {rotation_limits!r}")
            self.rot_low, self.rot_high = rl[:, 0].copy(), rl[:, 1].copy()
        low, high = -self.lengths, np.zeros(n)
        low[-1] = min(0.0, -self.lengths[-1] + float(min_extension))
        self.min_extension = float(min_extension)
        if translation_limits is not None:
            tl = np.asarray(translation_limits, dtype=float)
            if tl.shape != (n, 2) or np.any(tl[:, 0] > tl[:, 1]):
                raise ValueError(f"translation_limits must be {n} [low, high] pairs [m] "
                                 f"(innermost first), got {translation_limits!r}")
            low, high = np.maximum(low, tl[:, 0]), np.minimum(high, tl[:, 1])
            if np.any(low > high):
                i = int(np.argmax(low > high))
                raise ValueError(f"translation_limits[{i}] = {tl[i].tolist()} m does not meet "
                                 f"tube {i}'s range [{low[i]!r}, 0] m")
        self._unlimited_rotation = bool(np.all(np.isinf(self.rot_low))
                                        and np.all(np.isinf(self.rot_high)))
        self.trans_low, self.trans_high = low, high
        # Commanded increments below these are round-off of the caller's arithmetic (a few ulps
        # of the actuation's scale: the longest tube, a full turn), not moves: treating them as
        # moves would report a limit hit for a tube that sits exactly on a limit.
        self.translation_tol = 16.0 * np.finfo(float).eps * float(self.lengths.max())
        self.rotation_tol = 16.0 * np.finfo(float).eps * 2.0 * np.pi

    # ------------------------------------------------------------------ checks
    def violations(self, rotations: ArrayLike, translations: ArrayLike, eps: float = 1e-12
                   ) -> list[str]:
        """Human-readable list of the limits an actuation breaks (empty if valid)."""
        a = np.asarray(rotations, float)
        b = np.asarray(translations, float)
        L = self.lengths
        out = []
        for i in range(self.n):
            if not self.rot_low[i] - eps <= a[i] <= self.rot_high[i] + eps:
                out.append(f"rotations[{i}] = {a[i]:.6g} rad outside "
                           f"[{self.rot_low[i]:.6g}, {self.rot_high[i]:.6g}]")
            if not self.trans_low[i] - eps <= b[i] <= self.trans_high[i] + eps:
                out.append(f"translations[{i}] = {b[i]:.6g} m outside "
                           f"[{self.trans_low[i]:.6g}, {self.trans_high[i]:.6g}]")
        for i in range(self.n - 1):
            if b[i] > b[i + 1] + eps:
                out.append(f"tube {i} base ahead of tube {i + 1} base")
            if b[i] + L[i] < b[i + 1] + L[i + 1] - eps:
                out.append(f"tube {i} tip behind tube {i + 1} tip")
        return out

    def _within_rows(self, a: NDArray, b: NDArray) -> NDArray[np.bool_]:
        """Per row of rotations and translations (k, n): whether it breaks no limit."""
        ok = np.all(b >= self.trans_low, axis=1) & np.all(b <= self.trans_high, axis=1)
        if not self._unlimited_rotation:
            ok &= np.all(a >= self.rot_low, axis=1) & np.all(a <= self.rot_high, axis=1)
        tips = b + self.lengths
        return ok & np.all(b[:, :-1] <= b[:, 1:], axis=1) & np.all(tips[:, :-1] >= tips[:, 1:],
                                                                   axis=1)

    def is_valid(self, rotations: ArrayLike, translations: ArrayLike) -> bool:
        return not self.violations(rotations, translations)

    # ------------------------------------------------------------------ moves
    def interval(self, i: int, b: NDArray[np.float64]) -> tuple[float, float, str, str]:
        """Allowed [low, high] for beta_i given the other tubes' current values, with the names
        of the binding lower and upper limits."""
        lo, hi, lo_code, hi_code = self._intervals(i, np.asarray(b, float)[None, :])
        return (float(lo[0]), float(hi[0]), self._limit_name(i, int(lo_code[0]), True),
                self._limit_name(i, int(hi_code[0]), False))

    # which constraint bounds a tube's translation (the codes of :meth:`_intervals`)
    _OWN, _INNER_BASE, _INNER_TIP, _OUTER_BASE, _OUTER_TIP = range(5)

    def _intervals(self, i: int, b: NDArray[np.float64]):
        """:meth:`interval` for rows of translations b (k, n): low, high (k,) [m] and the codes
        of the binding limits (k,)."""
        L = self.lengths
        k = b.shape[0]
        lo = np.full(k, self.trans_low[i])
        hi = np.full(k, self.trans_high[i])
        lo_code = np.zeros(k, dtype=np.int64)
        hi_code = np.zeros(k, dtype=np.int64)

        def tighten(bound, code, c, new_code, lower):
            m = c > bound if lower else c < bound
            bound[m] = c[m]
            code[m] = new_code

        if i > 0:
            # inner base must stay behind ours (beta_i >= beta_{i-1}), inner tip beyond ours
            tighten(lo, lo_code, b[:, i - 1], self._INNER_BASE, True)
            tighten(hi, hi_code, b[:, i - 1] + L[i - 1] - L[i], self._INNER_TIP, False)
        if i < self.n - 1:
            tighten(hi, hi_code, b[:, i + 1], self._OUTER_BASE, False)
            tighten(lo, lo_code, b[:, i + 1] + L[i + 1] - L[i], self._OUTER_TIP, True)
        return lo, hi, lo_code, hi_code

    def _limit_name(self, i: int, code: int, lower: bool) -> str:
        if code == self._OWN:
            v = self.trans_low[i] if lower else self.trans_high[i]
            return f"tube {i} translation limit {v:.6g} m"
        return {self._INNER_BASE: f"tube {i - 1} base (tube {i} base cannot pass behind it)",
                self._INNER_TIP: f"tube {i - 1} tip (tube {i} tip cannot pass beyond it)",
                self._OUTER_BASE: f"tube {i + 1} base (tube {i} base cannot pass ahead of it)",
                self._OUTER_TIP: f"tube {i + 1} tip (tube {i} tip cannot retract behind it)",
                }[code]

    def apply(self, rotations: ArrayLike, translations: ArrayLike, d_rotations: ArrayLike,
              d_translations: ArrayLike) -> tuple[NDArray, NDArray, LimitReport]:
        """Move from a valid actuation by the commanded increments, stopping at limits.

        Returns (rotations, translations, report); the result is valid. Increments smaller
        than ``translation_tol`` [m] / ``rotation_tol`` [rad] (round-off) are no moves.
        """
        n = self.n
        a, b, hit, want_a, codes = self._project(
            np.asarray(rotations, float)[None, :], np.asarray(translations, float)[None, :],
            np.asarray(d_rotations, float)[None, :], np.asarray(d_translations, float)[None, :])
        msgs: list[str] = []
        for i in np.flatnonzero(hit[0, :n]):
            side = "upper" if want_a[0, i] > a[0, i] else "lower"
            msgs.append(f"rotations[{i}] stopped at its {side} limit {a[0, i]:.6g} rad")
        for i in np.flatnonzero(hit[0, n:]):
            code, lower = codes[0, i]
            msgs.append(f"translations[{i}] stopped at {b[0, i]:.6g} m by "
                        f"{self._limit_name(int(i), int(code), bool(lower))}")
        return a[0], b[0], LimitReport(hit=hit[0], messages=tuple(msgs))

    def apply_many(self, rotations: NDArray, translations: NDArray, d_rotations: NDArray,
                   d_translations: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`apply` for k rows at once ((k, n) arrays), without the messages.

        Returns (rotations (k, n), translations (k, n), hit (k, 2n)): row by row the values
        :meth:`apply` returns (the same arithmetic, so bit for bit).
        """
        a, b, hit, _, _ = self._project(rotations, translations, d_rotations, d_translations)
        return a, b, hit

    def _project(self, rotations, translations, d_rotations, d_translations):
        """The projection of :meth:`apply_many`; also returns the unclipped rotations and, per
        row and tube, the binding translation limit (code of :meth:`_intervals`, lower?)
        (k, n, 2), for :meth:`apply`'s messages."""
        n = self.n
        da = np.where(np.abs(d_rotations) <= self.rotation_tol, 0.0, d_rotations)
        a = rotations + da
        b = np.array(translations, dtype=float)
        db = np.where(np.abs(d_translations) <= self.translation_tol, 0.0, d_translations)
        k = b.shape[0]
        hit = np.zeros((k, 2 * n), dtype=bool)
        codes = np.zeros((k, n, 2), dtype=np.int64)
        target = b + db
        # the common case, a move that breaks no limit, as it is; the others stop at the limits
        # tube by tube below (which may stop a tube whose target is valid only together with
        # the others' targets)
        free = self._within_rows(a, target)
        if free.all():
            return a, target, hit, a, codes
        ac = a if self._unlimited_rotation else np.clip(a, self.rot_low, self.rot_high)
        hit[:, :n] = ac != a
        for i in range(n):
            # the tubes in order, each against the others' values so far (inner ones moved)
            want = b[:, i] + db[:, i]
            lo, hi, lo_code, hi_code = self._intervals(i, b)
            # the current value is valid, so the interval contains it (up to rounding)
            lo, hi = np.minimum(lo, b[:, i]), np.maximum(hi, b[:, i])
            below = want < lo
            above = ~below & (want > hi)
            b[:, i] = np.where(below, lo, np.where(above, hi, want))
            hit[:, n + i] = below | above
            codes[:, i, 0] = np.where(below, lo_code, hi_code)
            codes[:, i, 1] = below
        ac[free], b[free], hit[free] = a[free], target[free], False
        return ac, b, hit, a, codes

    # ------------------------------------------------------------------ sampling
    def sample(self, rng: np.random.Generator, count: int | None = None,
               rotation_range: float = np.pi) -> tuple[NDArray, NDArray]:
        """Uniform random valid actuations.

        Rotations uniform in the rotation box (or [-rotation_range, rotation_range] where it is
        unlimited); translations uniform over the valid set, by rejection from one of two boxes
        of candidates: the per-tube translation box, or the nesting box (the outermost base in
        its box, each inner base behind the next one by up to the pair's length difference:
        a shear of unit Jacobian, so uniform candidates stay uniform, and without translation
        limits every candidate is valid). The per-tube box is used where it holds at least
        :data:`BOX_ACCEPTANCE` of valid candidates (the presets: their seeded streams), the
        nesting box where the valid set is a sliver of the per-tube box (four long tubes with
        short length differences).

        Returns (rotations, translations) of shape (n,) or (count, n).
        """
        k = 1 if count is None else int(count)
        lo = np.where(np.isfinite(self.rot_low), self.rot_low, -rotation_range)
        hi = np.where(np.isfinite(self.rot_high), self.rot_high, rotation_range)
        rot = rng.uniform(lo, hi, (k, self.n))
        out = np.empty((k, self.n))
        got = 0
        L = self.lengths
        gaps = L[:-1] - L[1:]
        box = np.prod(self.trans_high - self.trans_low)
        nested = np.all(gaps > 0) and (self.trans_high[-1] - self.trans_low[-1]) * np.prod(
            gaps) < self.BOX_ACCEPTANCE * box
        for _ in range(200):
            m = max(64, 4 * k)
            if nested:
                cand = np.empty((m, self.n))
                cand[:, -1] = rng.uniform(self.trans_low[-1], self.trans_high[-1], m)
                back = rng.uniform(0.0, 1.0, (m, self.n - 1)) * gaps
                for i in range(self.n - 2, -1, -1):
                    cand[:, i] = cand[:, i + 1] - back[:, i]
                ok = np.all((cand >= self.trans_low) & (cand <= self.trans_high), axis=1)
            else:
                cand = rng.uniform(self.trans_low, self.trans_high, (m, self.n))
                ok = np.ones(len(cand), dtype=bool)
            for i in range(self.n - 1):
                ok &= cand[:, i] <= cand[:, i + 1]
                ok &= cand[:, i] + L[i] >= cand[:, i + 1] + L[i + 1]
            good = cand[ok][: k - got]
            out[got:got + len(good)] = good
            got += len(good)
            if got == k:
                break
        else:
            raise ValueError("the translation limits leave (almost) no valid actuation: "
                             f"low {self.trans_low.tolist()} m, high {self.trans_high.tolist()} m")
        if count is None:
            return rot[0], out[0]
        return rot, out

    def steps_between(self, rotations: ArrayLike, translations: ArrayLike,
                      to_rotations: ArrayLike, to_translations: ArrayLike,
                      rotation_step: float, translation_step: float) -> float:
        """Fewest env steps from one valid actuation to another when each step moves every
        rotation by at most ``rotation_step`` [rad] and every translation by at most
        ``translation_step`` [m]: max over the joints of |change| / step, along the straight
        line between them. That line stays valid (the limits are linear inequalities, so the
        valid set is convex), so the count is reached by moving along it; an unlimited rotation
        takes the shorter way round, the mechanics being 2 pi-periodic in each base angle. No
        path to that actuation (mod 2 pi) is shorter; another actuation may put the tip at the
        same point sooner.
        """
        da = np.abs(np.asarray(to_rotations, float) - np.asarray(rotations, float))
        free = np.isinf(self.rot_low) & np.isinf(self.rot_high)
        turn = np.mod(da, 2.0 * np.pi)
        da = np.where(free, np.minimum(turn, 2.0 * np.pi - turn), da)
        db = np.abs(np.asarray(to_translations, float) - np.asarray(translations, float))
        return float(max(np.max(da, initial=0.0) / rotation_step,
                         np.max(db, initial=0.0) / translation_step))

    def translation_box(self) -> tuple[NDArray, NDArray]:
        """(low, high) per-tube translation box [m]."""
        return self.trans_low.copy(), self.trans_high.copy()
