"""Snap events of a simulated rod, detected with a quasi-static shadow.

A simulated rod (the MuJoCo model) does not say when it snaps. A :class:`solver.BranchTracker`
shadow follows the equilibrium branch the rod is on (synchronised to the rod's distal twists).
When that branch ends at a fold the shadow snaps and lands on another stable equilibrium: a snap
event, with the elastic energy the solver computes (``measured``). The driven, damped rod follows
physically over the next few env steps (it unwinds after the fold, a few degrees of rotation
later). If the rod's relative distal twists leave the shadow's by more than ``twist`` [rad] for
``window`` consecutive updates without a shadow snap just before (a dynamic jump to another
branch), that counts as a snap too (energy not measured) and the shadow re-synchronises to the
rod's state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from solver import BranchTracker, Loads, Robot, TrackerOptions

__all__ = ["SnapOptions", "SnapReport", "SnapDetector"]

#: Updates after a shadow snap during which the rod is still unwinding, per ``window``.
_UNWIND = 4


@dataclass(frozen=True, kw_only=True)
class SnapOptions:
    """Options of :class:`SnapDetector`.

    Parameters
    ----------
    twist : float
        Departure of the rod's relative distal twists from the shadow's that counts as a jump to
        another branch [rad], > 0.
    window : int or None
        Updates the departure must persist, >= 1 (None: the dynamics' default: 1 when each
        update is a settled state, 8 with frame skip, where the rod's own snap takes several
        env steps to unwind); ``4 * window`` updates after a shadow snap the shadow
        re-synchronises silently.
    shadow : TrackerOptions
        Numerics of the shadow (default ``max_step=0.01``: within 1 um of the solver's default
        step and ~2x faster).
    """

    twist: float = 1.0
    window: int | None = None
    shadow: TrackerOptions = field(default_factory=lambda: TrackerOptions(max_step=0.01))

    def __post_init__(self) -> None:
        if not (isinstance(self.twist, int | float) and np.isfinite(self.twist)
                and self.twist > 0):
            raise ValueError(f"snap twist must be a number > 0 [rad], got {self.twist!r}")
        if self.window is not None and (not isinstance(self.window, int) or self.window < 1):
            raise ValueError(f"snap window must be None or an int >= 1, got {self.window!r}")
        if not isinstance(self.shadow, TrackerOptions):
            raise ValueError(f"shadow must be a solver.TrackerOptions, got {self.shadow!r}")


@dataclass(frozen=True)
class SnapReport:
    """Outcome of one :meth:`SnapDetector.update`.

    Attributes
    ----------
    snaps : int
    energy_released : float
        Released energy of the shadow's snaps [J] (0 when not measured).
    measured : bool
        The energy comes from the shadow's fold (not a dynamic jump).
    off_branch : float
        Largest departure of the rod's relative distal twists from the shadow's [rad].
    """

    snaps: int = 0
    energy_released: float = 0.0
    measured: bool = False
    off_branch: float = 0.0


class SnapDetector:
    """Snap events of a rod from its distal twists (see the module docstring).

    Parameters
    ----------
    options : SnapOptions
    window : int
        The persistence window (``options.window`` resolved by the dynamics).
    """

    def __init__(self, options: SnapOptions, window: int):
        self.options = options
        self.window = int(window)
        self.tracker: BranchTracker | None = None
        self.loads: Loads | None = None  # the rod's external loads (the shadow carries them)
        self.ok = False
        self.resyncs = 0
        self._off_branch = 0  # consecutive updates the rod is away from the shadow's branch
        self._since_snap = 10 ** 9

    def sync(self, robot: Robot, rotations, translations, psi: NDArray[np.float64] | None
             ) -> bool:
        """Put the shadow on the stable equilibrium nearest the rod's twists ``psi`` (Newton from
        them). Returns whether there is one (else the detector waits for the next update)."""
        self.ok = False
        if psi is None or not np.all(np.isfinite(psi)) or not robot.all_constant:
            return False
        if self.tracker is None or self.tracker.robot is not robot:
            self.tracker = BranchTracker(robot, self.options.shadow)
        try:
            out = self.tracker.start(rotations, translations, guess=psi, loads=self.loads)
        except (ValueError, FloatingPointError, RuntimeError):
            return False
        self.ok = bool(out.success)
        return self.ok

    def restart(self, robot: Robot, rotations, translations, psi, loads: Loads | None = None
                ) -> bool:
        """A new episode (the rod under ``loads``): forget the history and synchronise."""
        self.loads = loads
        self._off_branch, self._since_snap = 0, 10 ** 9
        return self.sync(robot, rotations, translations, psi)

    def off_branch(self, psi: NDArray[np.float64]) -> float:
        """Largest difference of relative distal twists, rod vs shadow [rad]."""
        ref = self.tracker.distal_angles
        return float(np.max(np.abs((psi - psi[0]) - (ref - ref[0])), initial=0.0))

    def update(self, robot: Robot, psi: NDArray[np.float64] | None, rotations, translations
               ) -> SnapReport:
        """Advance the shadow to the rod's new actuation and compare with its twists ``psi``."""
        if psi is None:  # pragma: no cover - backends without the twist read-out
            return SnapReport()
        if not self.ok:
            self.sync(robot, rotations, translations, psi)
            return SnapReport()
        res = self.tracker.step(rotations, translations)
        if not res.success:  # no stable landing state: start again from the rod's state
            self.resyncs += 1
            self.sync(robot, rotations, translations, psi)
            return SnapReport()
        return self.compare(robot, psi, rotations, translations, len(res.snaps),
                            res.energy_released)

    def compare(self, robot: Robot, psi, rotations, translations, snaps: int, energy: float
                ) -> SnapReport:
        """The update after the shadow moved (``snaps`` of its own, ``energy`` [J])."""
        measured = snaps > 0
        self._since_snap = 0 if snaps else self._since_snap + 1
        off = self.off_branch(psi)
        if self._since_snap <= _UNWIND * self.window:
            # after a shadow snap the rod is still unwinding towards the landing state
            self._off_branch = 0
            return SnapReport(snaps, energy, measured, off)
        self._off_branch = self._off_branch + 1 if off > self.options.twist else 0
        if self._off_branch >= self.window:
            # the rod jumped to another branch on its own (dynamically): an event, and the
            # shadow follows it there
            snaps += 1
            self.resyncs += 1
            self.sync(robot, rotations, translations, psi)
            self._off_branch = 0
        return SnapReport(snaps, energy, measured, off)
