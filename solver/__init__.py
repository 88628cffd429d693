"""Equilibrium mechanics of concentric-tube continuum robots.

Rucker, Webster and Chirikjian, "Equilibrium Conformations of Concentric-tube Continuum Robots",
IJRR 29(10), 2010. numpy/scipy (and optionally numba) only; SI units throughout.
"""

from . import presets
from .batch import BatchResult, solve_batch
from .closed_form import two_tube_closed_form
from .continuation import FollowResult, SnapEvent, follow, rotation_sweep, track
from .equilibria import equilibria
from .loads import Loads, TipJacobian, jacobian
from .precurvature import PiecewisePrecurvature, piecewise_precurvature
from .solve import SolveResult, solve
from .tracker import BatchStep, BatchTracker, BranchTracker, TrackerOptions, TrackStep
from .tubes import ActuationError, Robot, RotationUnitsWarning, Tube, validate_actuation

__all__ = ["Tube", "Robot", "ActuationError", "validate_actuation", "presets", "solve",
           "SolveResult", "equilibria", "follow", "track", "rotation_sweep", "FollowResult",
           "SnapEvent", "solve_batch", "BatchResult", "two_tube_closed_form",
           "RotationUnitsWarning", "BranchTracker", "BatchTracker", "TrackerOptions", "TrackStep",
           "BatchStep", "Loads", "jacobian", "TipJacobian", "piecewise_precurvature",
           "PiecewisePrecurvature"]
