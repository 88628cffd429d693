"""Physical-time dynamics of the flex rod model (``ModelOptions(dynamics="physical")``).

The default model is quasi-static on purpose (mass-scaled vertices that relax to equilibrium in
a few steps, see ``models/README.md``). In physical mode the same grid, stiffness and coupling
carry the tubes' real inertia, so the model says what happens in time: when a snap happens while
a tube turns at a given rate, how far the tip flies and how long it rings.

Physics (per tube i, density rho_i, annulus area A_i, polar moment J_i = 2 I_i):

* mass: vertex j (owning the cell [(j-1) h, j h]) carries rho_i A_i x the present length of the
  cell (lumped mass, consistent to second order with the grid of :mod:`models.grid`);
* rotary inertia: the twist body of edge e carries rho_i J_i x the edge's length in front of the
  exit (the polar rotary inertia of eq. 6's torsion); the transverse rotary inertia rho I of
  Timoshenko/Rayleigh beams is neglected (Euler-Bernoulli; a relative frequency change of order
  (r / L)^2, 1e-4 here);
* transmissions: the straight part behind the exit is a chain of ``transmission_elements``
  torsion elements (world hinge bodies of inertia rho J l, fixed tendons of stiffness GJ / l
  between neighbours and onto the tube's ``twist_0``), so that its torsional waves and inertia
  are resolved; the first node is the actuator;
* gravity: MuJoCo's own, on the real masses (``ModelOptions.gravity``/``gravity_vector``);
* Kelvin-Voigt material damping: internal moment B u_t with B = ``kelvin_voigt`` x EI in bending
  and x GJ in torsion (MuJoCo's stiffness-proportional flex damping, the same coefficient on the
  transmission tendons); a mode of angular frequency omega gets the damping ratio
  zeta = kelvin_voigt x omega / 2;
* inter-tube friction (optional): viscous torsional friction per length, a torque
  ``friction`` x (omega_i+1 - omega_i) per unit overlap length between neighbouring tubes, as
  fixed tendons with damping on the twist joints of each edge (implicit in the integrator);
* actuators: each base angle follows the commanded alpha_i(t) exactly (joint equality on the
  actuator node, target rewritten by :meth:`PhysicalFlexRodModel.set_actuation`);
  :func:`drive` turns the bases at given rates.

Integration: MuJoCo's ``discrete`` integrator (implicit in position and velocity, first order:
its numerical damping removes about pi x omega x dt of a mode's amplitude per period, so the
time step must resolve the frequencies of interest: dt = 1e-6 s keeps it below 2 % per period
at 5 kHz).

Translations are fixed at the build actuation in physical mode (the Eulerian telescoping of the
quasi-static model rewrites masses and rest shapes, which is not a physical motion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from solver import Robot
from solver.tubes import ActuationError
from solver.validation import check_number

from .flex import FlexRodModel
from .grid import Grid
from .options import ModelOptions, SettleOptions

__all__ = ["PhysicalOptions", "PhysicalFlexRodModel", "TipMass", "FrictionPoint", "Trajectory",
           "drive",
           "start_from_static", "modal_frequencies"]


@dataclass(frozen=True, kw_only=True)
class TipMass:
    """A rigid body fixed at a tube's tip (a tracking marker, a tool).

    Parameters
    ----------
    mass : float
        [kg], >= 0 (added to the backbone at the tube's tip).
    polar_inertia : float
        Moment of inertia about the backbone tangent [kg m^2], >= 0 (added to the tube's twist
        at its tip).
    """

    mass: float
    polar_inertia: float = 0.0

    def __post_init__(self) -> None:
        check_number("mass", self.mass, 0.0, 1.0)
        check_number("polar_inertia", self.polar_inertia, 0.0, 1.0)

    @classmethod
    def ring(cls, mass: float, outer_radius: float, inner_radius: float) -> TipMass:
        """A ring of ``mass`` [kg] between ``inner_radius`` and ``outer_radius`` [m]."""
        return cls(mass=mass, polar_inertia=mass * (outer_radius ** 2 + inner_radius ** 2) / 2)


@dataclass(frozen=True, kw_only=True)
class FrictionPoint:
    """Regularised Coulomb friction between tube ``tube`` and tube ``tube - 1`` at arc length
    ``s``: a torque ``max_torque x gamma / sqrt(gamma^2 + regularisation^2)`` against their
    relative angular velocity gamma (Till et al.'s friction law at the points where a
    precurvature jumps and the tubes press on each other; ``regularisation`` -> 0 is Coulomb).

    Parameters
    ----------
    tube : int
        Outer tube of the pair (0-based, >= 1).
    s : float
        Arc length [m], >= 0 (the edge that holds it carries the torque).
    max_torque : float
        Sliding friction torque [N m], >= 0 (e.g. mu' x the moment the tubes transfer there).
    regularisation : float
        Relative angular velocity [rad/s] below which the torque is viscous, > 0. The damping
        coefficient is updated once per step from the start-of-step velocity, so the
        regularisation must exceed the velocity's step-to-step fluctuation: at 1 rad/s the
        tests' 10 rad/s sliding chattered by +-4 % of the torque, at 5 rad/s it was exact to
        1e-6.
    """

    tube: int
    s: float
    max_torque: float
    regularisation: float

    def __post_init__(self) -> None:
        if int(self.tube) != self.tube or self.tube < 1:
            raise ValueError(f"tube must be an integer >= 1 (the outer tube of the pair), got "
                             f"{self.tube!r}")
        check_number("s", self.s, 0.0, 100.0)
        check_number("max_torque", self.max_torque, 0.0, 1e3)
        check_number("regularisation", self.regularisation, 0.0, 1e9, lo_open=True)


@dataclass(frozen=True, kw_only=True)
class PhysicalOptions:
    """Physical parameters of ``ModelOptions(dynamics="physical")`` (module docstring).

    Parameters
    ----------
    densities : tuple of float or None
        Density of each tube [kg/m^3], innermost first, each in (0, 1e5]. None: every tube has
        ``ModelOptions.density``.
    kelvin_voigt : float
        Kelvin-Voigt retardation time tau [s], in [0, 1]: internal damping moment
        tau x EI x du/dt (bending), tau x GJ x du_z/dt (torsion). Default 1e-6 s (a damping
        ratio of 0.3 % at 1 kHz).
    friction : float
        Viscous torsional friction between neighbouring tubes [N m s / m per rad / s = N s]:
        torque per unit overlap length = friction x relative angular velocity, in [0, 1].
        Default 0 (frictionless, as the quasi-static model and the solver).
    transmission_elements : int
        Torsion elements of each straight transmission behind the exit, >= 1. Default 12.
    tip_masses : tuple of (TipMass or None) or None
        A rigid body at each tube's tip, innermost first. Default none.
    friction_points : tuple of FrictionPoint
        Regularised Coulomb friction at points (implicit tendon damping whose coefficient is
        updated before every step from the relative velocity). Default none.
    """

    densities: tuple[float, ...] | None = None
    kelvin_voigt: float = 1e-6
    friction: float = 0.0
    transmission_elements: int = 12
    tip_masses: tuple[TipMass | None, ...] | None = None
    friction_points: tuple[FrictionPoint, ...] = ()

    def __post_init__(self) -> None:
        if self.densities is not None:
            d = tuple(float(x) for x in self.densities)
            for k, x in enumerate(d):
                check_number(f"densities[{k}]", x, 0.0, 1e5, lo_open=True)
            object.__setattr__(self, "densities", d)
        check_number("kelvin_voigt", self.kelvin_voigt, 0.0, 1.0)
        check_number("friction", self.friction, 0.0, 1.0)
        if int(self.transmission_elements) != self.transmission_elements or \
                self.transmission_elements < 1:
            raise ValueError(f"transmission_elements must be an integer >= 1, got "
                             f"{self.transmission_elements!r}")
        if self.tip_masses is not None:
            tm = tuple(self.tip_masses)
            for k, body in enumerate(tm):
                if body is not None and not isinstance(body, TipMass):
                    raise ValueError(f"tip_masses[{k}] must be a TipMass or None, got {body!r}")
            object.__setattr__(self, "tip_masses", tm)
        fp = tuple(self.friction_points)
        for k, pt in enumerate(fp):
            if not isinstance(pt, FrictionPoint):
                raise ValueError(f"friction_points[{k}] must be a FrictionPoint, got {pt!r}")
        object.__setattr__(self, "friction_points", fp)

    def density(self, robot: Robot, default: float | None) -> NDArray[np.float64]:
        """(n,) densities [kg/m^3] for ``robot``: ``densities``, else ``default`` for every tube,
        else each tube's own ``Tube.density``."""
        if self.densities is None:
            if default is None:
                return np.array([t.density for t in robot.tubes], dtype=float)
            return np.full(robot.n, float(default))
        if len(self.densities) != robot.n:
            raise ValueError(f"densities must have {robot.n} entries (innermost first), got "
                             f"{len(self.densities)}")
        return np.array(self.densities)


#: inertia of an actuated dof relative to the tubes' total polar inertia (see
#: PhysicalFlexRodModel._set_physical_fields)
_ACTUATOR_INERTIA = 1e4

#: solimp d0 = dwidth of every equality in physical mode (MuJoCo's largest)
_EQ_IMPEDANCE = 0.9999

#: compiled inertia [kg m^2] of the twist and transmission bodies (their armature carries it)
_NULL_INERTIA = 1e-14


def _twist_name(tube: int, edge: int, segments: int) -> str:
    """Name of tube ``tube``'s (1-based) twist joint of edge ``edge`` (FlexRodModel's names)."""
    return f"tube{tube}_twist_{edge}" if edge < segments else f"tube{tube}_twist"


def _area(tube: Any) -> float:
    return math.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4.0


class PhysicalFlexRodModel(FlexRodModel):
    """Flex-rod model with real inertia, damping, friction and driven bases (module docstring).

    Built by :func:`models.build` with ``ModelOptions(dynamics="physical")``.
    """

    def __init__(self, robot: Robot, grid: Grid, options: ModelOptions,
                 rotations: NDArray[np.float64], translations: NDArray[np.float64]) -> None:
        phys = options.physical if options.physical is not None else PhysicalOptions()
        self.physical: PhysicalOptions = phys
        self._rho = phys.density(robot, options.density)
        tm = phys.tip_masses
        if tm is not None and len(tm) != robot.n:
            raise ValueError(f"tip_masses must have {robot.n} entries (innermost first), got "
                             f"{len(tm)}")
        self._tip_bodies: tuple[TipMass | None, ...] = tm if tm is not None else (None,) * robot.n
        self._build_translations = np.array(translations, dtype=float)
        self._chains: list[dict[str, Any]] = []
        super().__init__(robot, grid, options, rotations, translations)
        self._set_physical_fields()
        mujoco.mj_forward(self._model, self._data)

    # ---- construction -------------------------------------------------------------------
    def _make_spec(self) -> mujoco.MjSpec:
        spec = super()._make_spec()
        opt, phys, g, robot = self.options, self.physical, self.grid, self.robot
        spec.option.gravity = list(opt.gravity_vector) if opt.gravity else [0.0, 0.0, 0.0]
        hinge = mujoco.mjtJoint.mjJNT_HINGE
        solref = [opt.eq_solref, 1.0]
        for i, tube in enumerate(robot.tubes, start=1):
            name = f"tube{i}"
            spec.flex(name).damping = phys.kelvin_voigt
            # rotary inertia goes into the dof armature (written after compile): MuJoCo keeps the
            # compiled inertia of these single-hinge world bodies in its mass matrix
            for e in range(g.segments + 1):
                spec.body(f"{name}_seg{e:03d}").inertia = [_NULL_INERTIA] * 3
            length = -float(self._build_translations[i - 1])
            if length <= 1e-9:
                continue
            m = phys.transmission_elements
            el = length / m
            gj = tube.torsional_stiffness
            for k in range(m):
                b = spec.worldbody.add_body(name=f"{name}_tr{k:02d}")
                b.mass = 1e-6
                b.inertia = [_NULL_INERTIA] * 3  # the armature holds rho J l (after compile)
                b.explicitinertial = True
                b.info = (f"{tube.name or name}: transmission node {k} at "
                          f"s = {-length + k * el:.6g} m")
                b.add_joint(name=f"{name}_tr{k:02d}", type=hinge, axis=[1.0, 0.0, 0.0])
            for k in range(m):
                t = spec.add_tendon(name=f"{name}_trel{k:02d}")
                t.stiffness = [gj / el, 0.0, 0.0]
                t.damping = [phys.kelvin_voigt * gj / el, 0.0, 0.0]
                t.springlength = [0.0, 0.0]
                nxt = f"{name}_tr{k + 1:02d}" if k + 1 < m else f"{name}_twist_0"
                t.wrap_joint(nxt, 1.0)
                t.wrap_joint(f"{name}_tr{k:02d}", -1.0)
                t.info = f"{tube.name or name}: transmission element {k} (GJ / l)"
            eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_JOINT, name=f"{name}_base",
                                   name1=f"{name}_tr00", data=[0.0] * 12, solref=solref)
            eq.info = f"{tube.name or name}: actuator angle alpha(t)"
            self._chains.append({"tube": i - 1, "elements": m, "length": el})
        if phys.friction > 0.0:
            tips = self._build_translations + robot.lengths
            for i in range(1, robot.n):
                overlap = float(min(tips[i - 1], tips[i]))
                for e in range(g.segments + 1):
                    lo, hi = max(0.0, (e - 0.5) * g.h), min(overlap, (e + 0.5) * g.h)
                    if hi <= lo:
                        continue
                    t = spec.add_tendon(name=f"tube{i + 1}_fric{e:03d}")
                    t.damping = [phys.friction * (hi - lo), 0.0, 0.0]
                    t.wrap_joint(_twist_name(i + 1, e, g.segments), 1.0)
                    t.wrap_joint(_twist_name(i, e, g.segments), -1.0)
                    t.info = (f"viscous friction tube{i + 1}/tube{i} over "
                              f"[{lo:.6g}, {hi:.6g}] m")
        for k, fp in enumerate(phys.friction_points):
            if fp.tube >= robot.n:
                raise ValueError(f"friction_points[{k}].tube = {fp.tube} but the robot has "
                                 f"{robot.n} tubes")
            e = min(int(round(fp.s / g.h)), g.segments)
            t = spec.add_tendon(name=f"fricpoint{k:02d}")
            t.wrap_joint(_twist_name(fp.tube + 1, e, g.segments), 1.0)
            t.wrap_joint(_twist_name(fp.tube, e, g.segments), -1.0)
            t.info = f"friction point {k}: tube{fp.tube + 1}/tube{fp.tube} at s = {fp.s:.6g} m"
        return spec

    def _vertex_masses(self) -> NDArray[np.float64]:
        """(n, N+2) real vertex masses [kg] (lumped cell masses, tip bodies added)."""
        g, robot = self.grid, self.robot
        tips = self._build_translations + robot.lengths
        out = np.zeros((robot.n, g.segments + 2))
        cells = g.cells
        for i, tube in enumerate(robot.tubes):
            present = np.clip(np.minimum(cells[:, 1], tips[i]) - cells[:, 0], 0.0, None)
            out[i, 1:-1] = self._rho[i] * _area(tube) * present
        for i, body in enumerate(self._tip_bodies):
            if body is not None and body.mass > 0.0:
                k, w = self._tip_bracket(float(tips[i]))
                out[0, k] += (1.0 - w) * body.mass
                out[0, k + 1] += w * body.mass
        # the half edge beyond the innermost tip is not material: light, as in the quasi-static
        # model's tail (it only orients the last edge)
        light = 1e-3 * float(np.max(out[:, 1:-1]))
        out[:, -1] = np.maximum(out[:, -1], light)
        out[:, 1:-1] = np.maximum(out[:, 1:-1], light)
        return out

    def _set_physical_fields(self) -> None:
        m, g, robot = self._model, self.grid, self.robot
        tips = self._build_translations + robot.lengths
        masses = self._vertex_masses()
        dt = self.options.timestep
        for i, (tube, tb) in enumerate(zip(robot.tubes, self._tubes, strict=True)):
            m.body_mass[tb.vbody[2:]] = masses[i, 2:]
            # the ties' regulariser from the effective vertex inertia (FlexRodModel's reasoning)
            k_vertex = 6.0 * tube.bending_stiffness / g.h ** 3
            m.body_invweight0[tb.vbody[2:], 0] = 1.0 / (masses[i, 2:] + dt ** 2 * k_vertex)
            rj = self._rho[i] * tube.polar_moment
            e = np.arange(g.segments + 1)
            lo = np.maximum(0.0, (e - 0.5) * g.h)
            hi = np.minimum(tips[i], (e + 0.5) * g.h)
            inertia = rj * np.clip(hi - lo, 0.0, None)
            body = self._tip_bodies[i]
            if body is not None and body.polar_inertia > 0.0:
                inertia[min(int(round(tips[i] / g.h)), g.segments)] += body.polar_inertia
            inertia = np.maximum(inertia, 1e-3 * rj * g.h)  # absent edges: light, not massless
            m.dof_armature[tb.twist_dof] = inertia
        for ch in self._chains:
            i, el = ch["tube"], ch["length"]
            rj = self._rho[i] * robot.tubes[i].polar_moment
            for k in range(ch["elements"]):
                dof = m.joint(f"tube{i + 1}_tr{k:02d}").dofadr[0]
                m.dof_armature[dof] = rj * (el if k > 0 else 0.5 * el)
            # twist_0 also carries the half of the last transmission element next to it
            m.dof_armature[self._tubes[i].twist_dof[0]] += 0.5 * rj * el
        self._fric_ids = np.array([m.tendon(f"fricpoint{k:02d}").id for k in
                                   range(len(self.physical.friction_points))], dtype=int)
        self._base_eq = {ch["tube"]: m.equality(f"tube{ch['tube'] + 1}_base").id
                         for ch in self._chains}
        self._chain_qpos = {ch["tube"]: np.array(
            [m.joint(f"tube{ch['tube'] + 1}_tr{k:02d}").qposadr[0]
             for k in range(ch["elements"])]) for ch in self._chains}
        # the actuated dofs (transmission node 0, or twist_0 of a tube clamped at the exit) are
        # heavy: a joint equality's stiffness scales with the inertia it drives, and a light one
        # would be a soft base (-1.6 % on the torsional frequency of a transmission, measured)
        total = sum(self._rho[i] * t.polar_moment * t.length for i, t in enumerate(robot.tubes))
        self._actuator_dof = np.zeros(robot.n, dtype=int)
        for i, tb in enumerate(self._tubes):
            if i in {ch["tube"] for ch in self._chains}:
                dof = m.joint(f"tube{i + 1}_tr00").dofadr[0]
            else:
                dof = tb.twist_dof[0]
            m.dof_armature[dof] = _ACTUATOR_INERTIA * total
            self._actuator_dof[i] = dof
        self._actuator_qpos = np.array([m.jnt_qposadr[m.dof_jntid[d]]
                                        for d in self._actuator_dof])
        self._actuator_eq = np.array([self._base_eq[i] if i in self._base_eq else tb.rot_eq
                                      for i, tb in enumerate(self._tubes)])
        # MuJoCo takes the mass matrix of these single-hinge world bodies from dof_M0 (compiled:
        # measured, runtime inertia and armature edits do not reach it)
        hinge = np.array([*(d for tb in self._tubes for d in tb.twist_dof),
                          *(m.joint(f"tube{ch['tube'] + 1}_tr{k:02d}").dofadr[0]
                            for ch in self._chains for k in range(ch["elements"]))], dtype=int)
        m.dof_M0[hinge] = _NULL_INERTIA + m.dof_armature[hinge]
        # the joint equalities' regulariser from the physical inertia (MuJoCo computed it from
        # the compiled one)
        m.dof_invweight0[:] = np.where(m.dof_armature > 0.0, 1.0 / np.maximum(
            m.dof_armature, 1e-300), m.dof_invweight0)
        # hard equality rows: the regulariser R = (1 - d) / d x A sets the steady gap of a tie
        # under load, and with physical masses MuJoCo's default impedance left the tubes up to
        # 86 um apart during the S-curve snap (the quasi-static model stiffens its ties through
        # the h^2 K of its large time step instead)
        m.eq_solimp[:, 0:2] = _EQ_IMPEDANCE
        self._write_drive(self._rotations)

    # ---- actuation ----------------------------------------------------------------------
    def _check_range(self, translations: NDArray[np.float64]) -> None:
        super()._check_range(translations)
        if hasattr(self, "_build_translations") and hasattr(self, "_base_eq") and \
                np.max(np.abs(translations - self._build_translations)) > 1e-12:
            raise ActuationError(
                "translations are fixed at the build actuation in physical mode (got "
                f"{translations.tolist()}, built with {self._build_translations.tolist()}); "
                "build another model to change them")

    def _apply_actuation(self, rotations: NDArray[np.float64],
                         translations: NDArray[np.float64]) -> None:
        if hasattr(self, "_base_eq"):
            self._write_drive(rotations)  # translations never change here
            return
        super()._apply_actuation(rotations, translations)

    def _write_drive(self, rotations: NDArray[np.float64]) -> None:
        m, d = self._model, self._data
        for i, tb in enumerate(self._tubes):
            if i in self._base_eq:
                # the chain replaces the quasi-static model's lumped transmission spring
                m.jnt_stiffness[tb.hinge_jnt] = 0.0
                m.dof_damping[tb.hinge_dof] = 0.0
                m.eq_active0[tb.rot_eq] = 0
                d.eq_active[tb.rot_eq] = 0
                m.eq_data[self._base_eq[i], 0] = rotations[i]
            else:
                m.eq_data[tb.rot_eq, 0] = rotations[i]

    # ---- stepping -----------------------------------------------------------------------
    def _before_step(self) -> None:
        super()._before_step()
        pts = self.physical.friction_points
        if pts:
            # c(gamma) = T / sqrt(gamma^2 + eps^2): the implicit damping then gives the torque
            # T gamma / sqrt(gamma^2 + eps^2) at the start-of-step velocity
            m, d = self._model, self._data
            ids = self._fric_ids
            gamma = d.ten_velocity[ids]
            tmax = np.array([p.max_torque for p in pts])
            eps = np.array([p.regularisation for p in pts])
            m.tendon_damping[ids] = tmax / np.sqrt(gamma ** 2 + eps ** 2)

    def _apply_gravity(self) -> None:
        """MuJoCo's gravity acts on the real masses (nothing to add)."""

    def _after_step(self) -> None:
        """No integral corrections in physical time (they are a quasi-static device; the tie
        gap scales with dt^2 / m and is ~1e-10 m at the physical time steps); the edges follow
        the tangent polygon's lengths at the current turning angles (README, "Tangent
        polygon"), so that the arc stays inextensible as the rod bends."""
        m = self._model
        target = self._edge_targets()
        for tb in self._tubes:
            m.flexedge_length0[tb.edges] = target

    def settle(self, options: SettleOptions | None = None) -> Any:
        raise NotImplementedError(
            "a physical-mode model moves in time; start it from a quasi-static equilibrium "
            "with models.dynamics.start_from_static and advance it with step() or drive()")

    def reset(self) -> None:
        super().reset()
        self._set_physical_fields()

    def chain_angles(self, tube: int) -> NDArray[np.float64]:
        """Angles of tube ``tube``'s transmission nodes, actuator first [rad] (empty if it has
        no transmission)."""
        q = self._chain_qpos.get(int(tube))
        return np.zeros(0) if q is None else np.array(self._data.qpos[q])

    def twist_rates(self) -> NDArray[np.float64]:
        """(n, N+1) twist joint velocities of every edge [rad/s]."""
        return np.array([self._data.qvel[tb.twist_dof] for tb in self._tubes])


def start_from_static(model: PhysicalFlexRodModel, static: FlexRodModel) -> None:
    """Put ``model`` at rest in the settled state of a quasi-static model of the same robot,
    grid and actuation (built with the same ``segments_per_tube`` and translations).

    Copies the vertex and twist coordinates and the rods' reference frames, winds each
    transmission chain linearly between the actuator angle and psi(0) (the static torsion of a
    straight transmission is uniform), and zeroes the velocities.
    """
    if static.grid.segments != model.grid.segments or \
            abs(static.grid.h - model.grid.h) > 1e-15:
        raise ValueError("the static model must have the same grid (segments and length)")
    if np.max(np.abs(static.translations - model.translations)) > 1e-12:
        raise ValueError("the static model must have the same translations")
    model.set_actuation(static.rotations)
    ms, ds = static.model, static.data
    mp, dp = model.model, model.data
    for j in range(ms.njnt):
        name = ms.joint(j).name
        a, b = ms.jnt_qposadr[j], mp.joint(name).qposadr[0]
        dp.qpos[b] = ds.qpos[a]
    if dp.plastic.shape != ds.plastic.shape:
        raise ValueError("the static model's rods differ from this model's (plastic state "
                         f"{ds.plastic.shape} vs {dp.plastic.shape})")
    dp.plastic[:] = ds.plastic
    mp.flexedge_length0[:] = ms.flexedge_length0  # the settled tangent polygon's edges
    dp.qvel[:] = 0.0
    rot = static.rotations
    for i, q in model._chain_qpos.items():
        psi0 = dp.qpos[model._tubes[i].twist_qpos[0]]
        frac = np.arange(q.size) / q.size
        dp.qpos[q] = rot[i] + frac * (psi0 - rot[i])
    mujoco.mj_forward(mp, dp)
    model._update_markers()


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A recorded run of :func:`drive`.

    Attributes
    ----------
    t : (k,) times [s] from the start of the run.
    rotations : (k, n) commanded base angles alpha_i [rad].
    tip_positions : (k, n, 3) tube tips [m].
    psi_tips : (k, n) psi_i at each tube's own tip [rad].
    """

    t: NDArray[np.float64]
    rotations: NDArray[np.float64]
    tip_positions: NDArray[np.float64]
    psi_tips: NDArray[np.float64]
    extra: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    def theta_at(self, tube: int = 1) -> NDArray[np.float64]:
        """(k,) theta = psi_tube - psi_1 at tube ``tube``'s tip [rad]."""
        return self.psi_tips[:, tube] - self.psi_tips[:, 0]


def drive(model: PhysicalFlexRodModel, rates: ArrayLike, duration: float, *,
          record_every: int = 1) -> Trajectory:
    """Turn the bases at constant ``rates`` [rad/s] (innermost first) for ``duration`` [s].

    Each mj_step starts with the commanded angles alpha_i(t) = alpha_i(0) + rate_i t. Records
    every ``record_every`` steps.
    """
    if not isinstance(model, PhysicalFlexRodModel):
        raise TypeError("drive needs a physical-mode model (ModelOptions(dynamics='physical'))")
    w = np.asarray(rates, dtype=float).reshape(-1)
    if w.shape != (model.robot.n,) or not np.all(np.isfinite(w)):
        raise ValueError(f"rates must be {model.robot.n} finite numbers [rad/s], got {rates!r}")
    dt = float(model.model.opt.timestep)
    nsteps = int(round(float(duration) / dt))
    if nsteps < 1:
        raise ValueError(f"duration must be at least one time step ({dt} s), got {duration!r}")
    a0 = model.rotations
    ts, rots, tips, psis = [], [], [], []
    d = model.data
    act, act_q, act_eq = model._actuator_dof, model._actuator_qpos, model._actuator_eq
    # the actuators are prescribed: angle and rate written before every step (they are heavy,
    # so the tubes' reaction does not move them within a step); their joint equalities, which
    # would damp the rate towards zero and lag a ramp by ~2 timeconst x rate, are off meanwhile
    held = d.eq_active[act_eq].copy()
    d.eq_active[act_eq] = 0
    try:
        for k in range(1, nsteps + 1):
            d.qpos[act_q] = a0 + w * (k - 1) * dt
            d.qvel[act] = w
            a = a0 + w * k * dt
            model._rotations = a
            model.step(1)
            if k % record_every == 0 or k == nsteps:
                ts.append(k * dt)
                rots.append(a)
                tips.append(model.tip_positions())
                psis.append(model.psi_at_tips())
    finally:
        model._write_drive(model._rotations)
        d.eq_active[act_eq] = held
    return Trajectory(t=np.array(ts), rotations=np.array(rots), tip_positions=np.array(tips),
                      psi_tips=np.array(psis))


def modal_frequencies(signal: ArrayLike, dt: float, modes: int) -> tuple[NDArray[np.float64],
                                                                         NDArray[np.float64]]:
    """Frequencies [Hz] and damping ratios of the ``modes`` dominant damped sinusoids in a
    uniformly sampled free response (matrix pencil method, Hua and Sarkar 1990).

    Parameters
    ----------
    signal : (k,) array_like
        Samples of a free response (the mean is removed).
    dt : float
        Sample interval [s].
    modes : int
        Number of oscillatory modes to extract.

    Returns
    -------
    (modes,) frequencies [Hz], ascending, and (modes,) damping ratios.
    """
    y = np.asarray(signal, dtype=float).ravel()
    y = y - y.mean()
    k = y.size
    order = 2 * int(modes) + 4  # spare poles absorb drift and noise
    if k < 4 * order:
        raise ValueError(f"need at least {4 * order} samples for {modes} modes, got {k}")
    pencil = k // 3
    hank = np.lib.stride_tricks.sliding_window_view(y, pencil + 1)  # (k - pencil, pencil + 1)
    _, _, vh = np.linalg.svd(hank, full_matrices=False)
    v = vh[:order].T  # dominant right singular vectors
    z = np.linalg.eigvals(np.linalg.pinv(v[:-1]) @ v[1:]).astype(complex)
    # amplitudes by least squares; keep the strongest oscillatory poles
    basis = z[None, :] ** np.arange(k)[:, None]
    amp = np.abs(np.linalg.lstsq(basis, y.astype(complex), rcond=None)[0])
    lam = np.log(z) / dt
    osc = np.nonzero((lam.imag > 0.0) & (np.abs(z) <= 1.0 + 1e-6))[0]
    if osc.size < modes:
        raise ValueError(f"found {osc.size} oscillatory modes in the signal, asked for {modes}")
    best = osc[np.argsort(-amp[osc])[:int(modes)]]
    lam = lam[best[np.argsort(lam[best].imag)]]
    w = np.abs(lam)
    return lam.imag / (2 * np.pi), -lam.real / np.where(w > 0, w, 1.0)
