"""Options of the MuJoCo rod models (frozen, keyword-only, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from solver.tubes import Tube
from solver.validation import check_integer, check_number

__all__ = ["ModelOptions", "SettleOptions", "DYNAMICS"]

#: Time models of the rod model (``ModelOptions.dynamics``).
DYNAMICS = ("quasi-static", "physical")


@dataclass(frozen=True, kw_only=True)
class ModelOptions:
    """Numerical and physical options of a rod model.

    The defaults are the quasi-static settings the accuracy tests use; the statics (equilibria)
    do not depend on ``vertex_mass``, ``damping`` or ``timestep``, only how fast they are reached.

    Parameters
    ----------
    timestep : float
        mj_step time step [s], in (0, 0.1]. Default 1e-3.
    vertex_mass : float
        Mass of every rod vertex body [kg] (quasi-static mass scaling: not the tubes' real mass),
        in (0, 1]. Small masses make each discrete step close to a Newton step on the elastic
        energy. Default 1e-5.
    twist_inertia : float
        Polar moment of inertia of each edge's twist body [kg m^2], in (0, 1]. Default 1e-11.
    damping : float
        Rayleigh (stiffness-proportional) damping time of the rod elasticity [s] (flex
        ``elasticity/damping``), also used for the transmission springs, in [0, 1]. Every mode
        stiff enough to be overdamped then relaxes with this time constant. Default 2e-3.
    tie_gain : float
        Gain in [0, 1] of the per-step correction of the tube-to-tube ``connect`` anchors that
        removes the steady-state gap of MuJoCo's soft equality constraints (see README; with the
        flex backend's effective constraint weights that gap is ~1e-8 m without correction). 0
        disables it. Default 0.5.
    gravity : bool
        Apply the tubes' weight (``density`` x annulus area x g) as vertex forces. Off by
        default, to match the solver.
    density : float or None
        Tube material density [kg/m^3] used only for gravity, in (0, 1e5], for every tube.
        Default None: each tube's own ``Tube.density`` (the solver's weight under
        ``solver.Loads(gravity=...)``).
    gravity_vector : tuple of 3 floats
        Gravitational acceleration in the world frame [m/s^2]. Default (0, 0, -9.81).
    eq_solref : float
        Time constant [s] of the equality constraints (inextensibility, ties, base rotation),
        in (0, 1]. Default 1e-5.
    max_exposed_length : float or None
        Grid end s_max [m]: the longest exposed innermost tube the model can represent while it
        runs. None: the innermost tip at the build actuation.
    dynamics : {"quasi-static", "physical"}
        "quasi-static" (default, the environments' model): mass-scaled vertices that relax to
        equilibrium in a few steps. "physical" (flex backend): real mass and rotary inertia,
        transmissions as torsion chains, Kelvin-Voigt damping, optional inter-tube friction,
        MuJoCo gravity, driven bases (:mod:`models.dynamics`); ``vertex_mass``,
        ``twist_inertia``, ``damping`` and ``tie_gain`` are then unused and ``timestep`` must
        resolve the motion (1e-6..1e-5 s).
    physical : models.dynamics.PhysicalOptions or None
        Parameters of the physical mode (None: its defaults). Only with dynamics="physical".
    """

    timestep: float = 1e-3
    vertex_mass: float = 1e-5
    twist_inertia: float = 1e-11
    damping: float = 2e-3
    tie_gain: float = 0.5
    gravity: bool = False
    density: float | None = None
    gravity_vector: tuple[float, float, float] = (0.0, 0.0, -9.81)
    eq_solref: float = 1e-5
    max_exposed_length: float | None = None
    dynamics: str = "quasi-static"
    physical: Any = None

    def __post_init__(self) -> None:
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if self.physical is not None:
            from .dynamics import PhysicalOptions

            if self.dynamics != "physical":
                raise ValueError("physical options need dynamics='physical'")
            if not isinstance(self.physical, PhysicalOptions):
                raise ValueError(f"physical must be a models.dynamics.PhysicalOptions, got "
                                 f"{self.physical!r}")
        check_number("timestep", self.timestep, 0.0, 0.1, lo_open=True, unit=" [s]")
        check_number("vertex_mass", self.vertex_mass, 0.0, 1.0, lo_open=True, unit=" [kg]")
        check_number("twist_inertia", self.twist_inertia, 0.0, 1.0, lo_open=True,
                     unit=" [kg m^2]")
        check_number("damping", self.damping, 0.0, 1.0, unit=" [s]")
        check_number("tie_gain", self.tie_gain, 0.0, 1.0)
        if self.density is not None:
            check_number("density", self.density, 0.0, 1e5, lo_open=True, unit=" [kg/m^3]")
        check_number("eq_solref", self.eq_solref, 0.0, 1.0, lo_open=True, unit=" [s]")
        g = tuple(float(x) for x in self.gravity_vector)
        if len(g) != 3 or not all(math.isfinite(x) for x in g):
            raise ValueError(f"gravity_vector must be 3 finite numbers [m/s^2], got "
                             f"{self.gravity_vector!r}")
        object.__setattr__(self, "gravity_vector", g)
        if self.max_exposed_length is not None:
            check_number("max_exposed_length", self.max_exposed_length, 0.0, 100.0, lo_open=True,
                         unit=" [m]")


@dataclass(frozen=True, kw_only=True)
class SettleOptions:
    """Convergence criterion of :meth:`RodModel.settle`.

    Converged when, for ``patience`` consecutive steps, the innermost tip speed is below
    ``tip_speed_tol`` and the residual (largest vertex displacement in one step, or largest
    tube-to-tube tie gap, whichever is larger) is below ``residual_tol``.

    Parameters
    ----------
    tip_speed_tol : float
        [m/s], > 0. Default 1e-5 (10 nm per 1 ms step).
    residual_tol : float
        [m], > 0. Default 1e-8.
    patience : int
        Consecutive steps, >= 1. Default 5.
    max_steps : int
        Step budget, >= 1. Default 20000.
    """

    tip_speed_tol: float = 1e-5
    residual_tol: float = 1e-8
    patience: int = 5
    max_steps: int = 20000

    def __post_init__(self) -> None:
        check_number("tip_speed_tol", self.tip_speed_tol, 0.0, lo_open=True, unit=" [m/s]")
        check_number("residual_tol", self.residual_tol, 0.0, lo_open=True, unit=" [m]")
        check_integer("patience", self.patience, 1)
        check_integer("max_steps", self.max_steps, 1)


def tube_density(options: ModelOptions, tube: Tube) -> float:
    """Density [kg/m^3] the weight of ``tube`` uses: ``options.density`` or the tube's own."""
    return float(tube.density if options.density is None else options.density)
