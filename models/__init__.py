"""MuJoCo rod models of concentric-tube robots.

``models.build(robot, ...)`` generates and compiles a discretised MuJoCo model of any robot the
solver accepts and returns a :class:`RodModel` that owns the MjModel/MjData. Backends (one
template, :class:`RodModel` in :mod:`models.base`):

* ``"flex"`` (MuJoCo >= 4.0): one 1D flex discrete elastic rod per tube (:mod:`models.flex`).
* ``"cable"`` (MuJoCo 3.x, the cable plugin; ``mujoco==3.17.0`` is the last release with it):
  each tube a chain of bodies, with an exact correction of the plugin's torque frame
  (:mod:`models.cable`, :mod:`models.cable_correction`).

:func:`build` picks the backend the installed MuJoCo has and raises
:class:`BackendUnavailableError` for the other.

Layers: ``solver`` (numpy/scipy) <- ``models`` (MuJoCo) <- ``cannula_env``.
"""

from __future__ import annotations

import math

from . import gl

gl.select_backend()  # before MuJoCo's GL is first used: headless machines render without setup

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from solver import Robot
from solver.tubes import ActuationError

from .base import Backbone, Comparison, ModelInstabilityError, RodModel, SettleResult, compare
from .grid import Grid, make_grid
from .options import ModelOptions, SettleOptions

__all__ = ["build", "BACKENDS", "available_backends", "default_backend",
           "BackendUnavailableError",
           "DiscretisationError", "RodModel", "Backbone", "SettleResult", "Comparison",
           "compare", "ModelOptions", "SettleOptions", "ModelInstabilityError",
           "ActuationError", "Grid", "sections", "MIN_SEGMENTS", "DYNAMICS_OPTIONS",
           "dynamics_options"]

BACKENDS = ("flex", "cable")

#: Fewest segments a model may have over its exposed length.
MIN_SEGMENTS = 4


class BackendUnavailableError(RuntimeError):
    """The requested backend does not exist or needs another MuJoCo version."""


class DiscretisationError(ValueError):
    """A discretisation that cannot represent the robot (too few segments per section)."""


def _mujoco_version() -> tuple[int, int, int]:
    parts = (mujoco.__version__.split(".") + ["0", "0"])[:3]
    return tuple(int("".join(c for c in p if c.isdigit()) or 0) for p in parts)  # type: ignore[return-value]


def available_backends() -> tuple[str, ...]:
    """Backends usable with the installed MuJoCo."""
    out = []
    if _mujoco_version() >= (4, 0, 0):
        out.append("flex")
    else:
        from .cable import plugin_available

        if plugin_available():
            out.append("cable")
    return tuple(out)


def sections(robot: Robot, translations: np.ndarray) -> np.ndarray:
    """Sorted arc lengths [m] of the exposed backbone's section boundaries (0, tube tips and
    straight/curved transitions in front of the exit), up to the innermost tip."""
    tips = translations + robot.lengths
    cuts = [0.0, float(tips[0])]
    for i, tube in enumerate(robot.tubes):
        for s in (float(tips[i]), float(translations[i] + tube.straight_length)):
            if 0.0 < s < tips[0]:
                cuts.append(s)
    return np.unique(np.round(np.array(cuts), 12))


def default_backend() -> str:
    """The backend :func:`build` uses when none is named: the first of
    :func:`available_backends` (``"flex"`` on MuJoCo >= 4, ``"cable"`` on 3.x)."""
    have = available_backends()
    if not have:
        raise BackendUnavailableError(
            f"MuJoCo {mujoco.__version__} has no usable rod backend: flex rods need MuJoCo >= "
            "4.0, the cable plugin MuJoCo 3.x (mujoco==3.17.0 is the last release with it)")
    return have[0]


#: ``ModelOptions`` fields per backend for a rod driven as a fast-relaxing dynamic system (the
#: environments' MuJoCo dynamics): on flex rods, quasi-static mass scaling with lighter vertices
#: and less damping settles a 0.1 rad / 2 mm step in ~20 mj_steps instead of several hundred (the
#: statics do not depend on them); the cable plugin's bodies keep the backend's own mass and
#: inertia.
DYNAMICS_OPTIONS: dict[str, dict[str, float]] = {"flex": {"vertex_mass": 1e-8, "damping": 1e-3},
                                                 "cable": {}}


def dynamics_options(backend: str | None = None, **overrides) -> ModelOptions:
    """``ModelOptions`` for driving a rod of ``backend`` (default :func:`default_backend`) as a
    dynamic system: :data:`DYNAMICS_OPTIONS` with ``overrides`` (ModelOptions fields) on top."""
    name = default_backend() if backend is None else backend
    if name not in DYNAMICS_OPTIONS:
        raise BackendUnavailableError(f"backend must be one of {BACKENDS}, got {backend!r}")
    return ModelOptions(**{**DYNAMICS_OPTIONS[name], **overrides})


def build(robot: Robot, *, segments_per_tube: int | None = None,
          segment_length: float | None = None, backend: str | None = None,
          rotations: ArrayLike | None = None, translations: ArrayLike | None = None,
          options: ModelOptions | None = None) -> RodModel:
    """Generate and compile a MuJoCo model of ``robot``.

    Parameters
    ----------
    robot : solver.Robot
    segments_per_tube : int, optional
        N: every tube's rod has N segments of length h = s_max / N on the shared backbone grid
        (plus a half edge behind the exit and one beyond s_max), s_max being
        ``options.max_exposed_length`` or the innermost tip at the build actuation. Give exactly
        one of ``segments_per_tube`` and ``segment_length``.
    segment_length : float, optional
        Largest segment length [m]; N = ceil(s_max / segment_length).
    backend : {"flex", "cable"}, optional
        Default: the one the installed MuJoCo has (:func:`default_backend`: flex rods on
        MuJoCo >= 4, the cable plugin on 3.x).
    rotations, translations : (n,) array_like, optional
        Build actuation alpha [rad], beta [m] (solver conventions; default zeros).
    options : ModelOptions, optional

    Returns
    -------
    RodModel

    Raises
    ------
    BackendUnavailableError
        Unknown backend, or not usable with the installed MuJoCo.
    ActuationError
        Invalid actuation (the solver's validation).
    DiscretisationError
        Fewer than :data:`MIN_SEGMENTS` segments. Sections shorter than one segment (a short tip
        piece, close transitions) are fine: a cell holding several of them is a series of
        bending springs (:func:`models.grid.cell_fields`).
    """
    from solver import validate_actuation

    if backend is None:
        backend = default_backend()
    if backend not in BACKENDS:
        raise BackendUnavailableError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend not in available_backends():
        need = ">= 4.0 (1D flex rods)" if backend == "flex" else "3.x (cable plugin)"
        extra = "" if backend == "flex" else " (mujoco==3.17.0 is the last release with it)"
        raise BackendUnavailableError(
            f"backend {backend!r} needs MuJoCo {need}, installed {mujoco.__version__}{extra}")
    opt = options or ModelOptions()
    n = robot.n
    a, b = validate_actuation(robot, np.zeros(n) if rotations is None else rotations,
                              translations)
    tip1 = float(b[0] + robot.lengths[0])
    s_max = tip1 if opt.max_exposed_length is None else float(opt.max_exposed_length)
    if s_max < tip1 - 1e-12:
        raise ActuationError(f"the innermost tip at the build actuation (s = {tip1!r} m) lies "
                             f"beyond max_exposed_length = {s_max!r} m")
    if s_max <= 0.0:
        raise DiscretisationError("the innermost tube is entirely behind the exit at the build "
                                  "actuation: give options.max_exposed_length > 0")
    if (segments_per_tube is None) == (segment_length is None):
        raise DiscretisationError("give exactly one of segments_per_tube and segment_length")
    if segments_per_tube is not None:
        if int(segments_per_tube) != segments_per_tube:
            raise DiscretisationError(f"segments_per_tube must be an integer, got "
                                      f"{segments_per_tube!r}")
        nseg = int(segments_per_tube)
    else:
        h = float(segment_length)  # type: ignore[arg-type]
        if not math.isfinite(h) or h <= 0.0:
            raise DiscretisationError(f"segment_length must be a finite length > 0 [m], got "
                                      f"{segment_length!r}")
        nseg = int(math.ceil(s_max / h - 1e-9))
    if nseg < MIN_SEGMENTS:
        raise DiscretisationError(f"segments_per_tube must be >= {MIN_SEGMENTS}, got {nseg}")
    grid = make_grid(s_max, nseg)
    if opt.dynamics == "physical":
        if backend != "flex":
            raise BackendUnavailableError("dynamics='physical' is implemented for the flex "
                                          f"backend (MuJoCo >= 4), not {backend!r}")
        from .dynamics import PhysicalFlexRodModel

        return PhysicalFlexRodModel(robot, grid, opt, a, b)
    if backend == "cable":
        from .cable import CableRodModel

        return CableRodModel(robot, grid, opt, a, b)
    from .flex import FlexRodModel

    return FlexRodModel(robot, grid, opt, a, b)
