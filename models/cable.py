"""Cable-plugin backend (MuJoCo 3.x, ``mujoco.elasticity.cable``): each tube a chain of bodies.

Topology (per tube ``i``, 1-based names; N segments of length h on the grid of
:mod:`models.grid`, every tube spanning the whole grid as in the flex backend):

* bodies ``tube{i}_seg{k:03d}`` (k = 0..N), nested (each the child of the previous, consecutive
  ids as the plugin requires), all carrying the plugin instance ``tube{i}_cable``. The body frame's
  local x is the tangent (the plugin's twist axis), local y the solver's material x, local z its
  material y. Midpoint layout (models/README.md, "Cable backend"): ``seg000`` is the clamp, its
  frame at s = -h/2, centred on the exit; body k >= 1 has its frame and ball joint
  ``tube{i}_ball{k:03d}`` at s = (k - 1/2) h, spans one segment, and the last one only half a
  segment, ending on the grid end s_max = N h. Body k's orientation is the material frame at
  s = k h (the tip for k = N). Ball joint k carries the energy of the vertex cell
  [(k-1) h, k h] (stiffness (GJ, EI, EI)/h).
* ``seg000`` rotates about the exit axis on the hinge ``tube{i}_twist_0`` (= psi_i(0)): with
  beta_i < 0 a torsion spring GJ/(-beta_i) about alpha_i (the straight transmission, eq. 46); with
  beta_i = 0 the joint equality ``tube{i}_rot`` holds it at alpha_i.
* stiffness: plugin ``bend`` = E (1 - (ID/OD)^4), ``twist`` = G (1 - (ID/OD)^4) and capsule geoms
  ``tube{i}_geom{k:03d}`` of radius OD/2 give the annulus' EI and GJ exactly (I = pi r^4/4,
  J = 2 I; the plugin takes them from the first geom's radius). Cells cut by tube tips
  (telescoping) take the series-spring stiffness factors c and rest curvatures of
  :func:`models.grid.cell_fields` (as the flex backend; exact in bending, second order): the
  radius of geom k is scaled by c^(1/4), so the cell's torsion gets the same factor (the flex
  backend keeps 1 there; it changes tip angles by < 0.003 deg). A tube is given 1e-6 of its
  stiffness where it is absent (the plugin skips a body with zero stiffness, and with it the
  reaction of the next joint). Rest shape: ``body_quat`` of body k is the rest relative rotation
  exp(h (0, ux, uy)); u*_z is absorbed in the model material frame as in the flex backend.
* coupling: ``connect`` equalities ``tube{i}_tie{k:03d}`` (i >= 2, k = 2..N) hold joint k of tube i
  on joint k of tube 1 and ``tube{i}_tieend`` the chain ends; the compiled anchors are overwritten
  (MuJoCo keeps the starting offset otherwise, and ``mj_setConst`` re-derives it) and an integral
  correction of the first anchors (``tie_gain``) removes the soft constraints' steady-state gap.
  It acts only on ties that orient a segment next to a cell where tube i is present (the others
  keep the nominal anchors: corrected, the gaps between absent chains wound up to instability).
* tip markers: mocap bodies ``tube{i}_tipmark`` with sites ``tube{i}_tip``, moved after
  :meth:`step`.

Runtime changes. The plugin reads its rest rotations (from ``body_quat``) and stiffness (from the
geom radii) only when an MjData is made. A translation therefore writes the new rest rotations and
radii into the MjModel, makes a scratch MjData and exchanges the plugin instances' data pointers
(``mjData.plugin_data``) with it: the model's own MjData keeps its identity and state and now holds
the freshly initialised plugin objects (the cable plugin's object has no reference to its MjData;
verified against the 3.17.0 source, and by the tests). The ball ``qpos`` are rewritten so that the
bodies do not move. Cost: 3.7-5.5 ms per translation change at N = 40 (three tubes).

Torque correction: see :mod:`models.cable_correction` (``CableOptions.torque_correction``).

Dynamics (quasi-static mass scaling; the statics do not depend on it): every ball dof has armature
``inertia_time^2 k`` (k = GJ/h or EI/h of the tube, fixed) and damping ``damping k max(c, 0.2)``;
the base hinge armature ``inertia_time^2`` x its build-time stiffness (GJ/(-beta) or GJ/h) and the
same damping ratio at its current stiffness. The armature dominates the mass matrix (bodies of
``vertex_mass``), so M is nearly diagonal in joint coordinates, where the chain's own elasticity is
diagonal too: every joint relaxes on its own in a few steps. The armature is fixed because the
constraints' regularisation depends on it through ``dof_invweight0``, which only ``mj_setConst``
updates (13 ms at N = 40; done once at build, on a scratch MjData since it resets qpos). Euler
integrator (implicit in the damping), Newton solver, dense Jacobian (2x faster than sparse here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from solver import Robot
from solver.validation import check_number

from . import cable_correction as cc
from . import frames
from .base import TRANSMISSION_MIN, RodModel, TubeIndex
from .grid import Grid, cell_fields, presence, rest_curvature, twist_offset
from .options import ModelOptions, tube_density

__all__ = ["CableRodModel", "CableOptions", "plugin_available", "MAX_MUJOCO"]

PLUGIN = "mujoco.elasticity.cable"
#: first MuJoCo release without the cable plugin
MAX_MUJOCO = (4, 0, 0)
_SERIES_CELLS = True  # cut cells from grid.cell_fields (False: presence scaling, for comparison)
_DEAD = 1e-6  # stiffness factor where a tube is absent (the plugin skips zero-stiffness bodies)
_FLOOR = 0.2  # fraction of the full damping kept where a tube is absent (see _write_damping)
_START_LAG = 0.01  # relative twist lag of the starting shape (see _initial_shape)
# body frame of the clamp: local x -> world z (tangent), local y -> world x, local z -> world y
_CLAMP_QUAT = np.array([0.5, -0.5, -0.5, -0.5])


@lru_cache(maxsize=1)
def plugin_available() -> bool:
    """True if the installed MuJoCo has the cable plugin (3.x; removed in 4.0)."""
    try:
        spec = mujoco.MjSpec()
        spec.activate_plugin(PLUGIN)
        p = spec.add_plugin(name="probe", plugin_name=PLUGIN, active=True)
        p.config = {"twist": "1", "bend": "1", "vmax": "0"}
        b = spec.worldbody.add_body(name="probe")
        b.plugin = p
        b.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.1, 0.1, 0.0])
        spec.compile()
    except Exception:  # noqa: BLE001 - any failure means: not usable here
        return False
    return True


@dataclass(frozen=True, kw_only=True)
class CableOptions(ModelOptions):
    """Options of the cable backend: :class:`models.ModelOptions` plus the fields below.

    Of the inherited fields the cable backend uses ``timestep``, ``damping`` (Rayleigh time
    constant: every ball dof gets damping ``damping`` x its stiffness; default 6e-3),
    ``vertex_mass`` (mass of every chain body [kg]; default 1e-7, small against the armature),
    ``tie_gain`` (default 0.1), ``eq_solref``, ``gravity``, ``density``, ``gravity_vector`` and
    ``max_exposed_length``; ``twist_inertia`` is unused.

    Parameters
    ----------
    torque_correction : bool
        Add the exact-gradient correction of the plugin's torque frame
        (:mod:`models.cable_correction`). False: the plugin as shipped (first-order twist error
        for mutually stressed tubes). Also settable on the model (``model.torque_correction``).
        Default True.
    inertia_time : float
        Ball-joint armature = ``inertia_time**2`` x the dof's stiffness [s^2 N m], in (0, 1]:
        each joint alone oscillates with period 2 pi inertia_time; damping / (2 inertia_time) is
        its damping ratio (1 by default). Default 3e-3.
    eq_impedance : float
        solimp d0 = dwidth of the equality constraints, in (0, 1): closer to 1 is a harder
        constraint (at 0.99 the untied gap was ~0.5 mm, at 0.9999 ~16 um, before the tie
        correction removes it). Default 0.9999 (MuJoCo's largest).
    """

    timestep: float = 1e-3
    vertex_mass: float = 1e-7
    damping: float = 6e-3
    tie_gain: float = 0.1
    torque_correction: bool = True
    inertia_time: float = 3e-3
    eq_impedance: float = 0.9999

    def __post_init__(self) -> None:
        super().__post_init__()
        check_number("inertia_time", self.inertia_time, 0.0, 1.0, lo_open=True, unit=" [s]")
        check_number("eq_impedance", self.eq_impedance, 0.0, 1.0, lo_open=True, hi_open=True)
        if not isinstance(self.torque_correction, bool):
            raise ValueError(f"torque_correction must be a bool, got {self.torque_correction!r}")

    @classmethod
    def from_options(cls, options: ModelOptions | None) -> CableOptions:
        """CableOptions from a :class:`ModelOptions`: the shared fields that differ from
        ModelOptions' defaults are kept, the others take the cable defaults (the flex defaults
        of ``damping``, ``vertex_mass`` and ``tie_gain`` are tuned for the flex backend)."""
        if options is None:
            return cls()
        if isinstance(options, CableOptions):
            return options
        flex_defaults = ModelOptions()
        kept = {f.name: getattr(options, f.name) for f in fields(ModelOptions)
                if getattr(options, f.name) != getattr(flex_defaults, f.name)}
        return cls(**kept)


@dataclass
class _Tube(TubeIndex):
    """Index bookkeeping of one tube's chain (``k_bend`` = EI/h, ``k_twist`` = GJ/h; ``tie_eq``:
    the ties at joints 2..N, then the chain end)."""

    body: NDArray[np.int64]  # (N+1,) body ids seg000..segN
    geom: NDArray[np.int64]  # (N+1,)
    ball_qpos: NDArray[np.int64]  # (N,) qpos address of balls 1..N
    ball_dof: NDArray[np.int64]  # (N,)
    radius: float  # OD/2 [m]


class CableRodModel(RodModel):
    """Cable-plugin MuJoCo model of a concentric-tube robot (see module docstring).

    Parameters
    ----------
    robot : Robot
    grid : Grid
    options : ModelOptions or CableOptions
    rotations, translations : (n,) ndarray
        Build actuation [rad], [m] (already validated).
    """

    backend = "cable"
    _STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)
    _RUNTIME_MODEL_FIELDS = ("body_quat", "geom_size", "eq_data", "eq_active0", "jnt_stiffness",
                             "qpos_spring", "dof_damping")
    _RUNTIME_ATTRS = ("_frac", "_stiff", "_restq", "_phi", "_built_translations", "_tie_live")

    def __init__(self, robot: Robot, grid: Grid, options: ModelOptions | None,
                 rotations: NDArray[np.float64], translations: NDArray[np.float64]) -> None:
        opt = CableOptions.from_options(options)
        super().__init__(robot, grid, opt)
        self.options: CableOptions = opt
        n, nseg = robot.n, grid.segments
        self._frac = np.ones((n, nseg))  # presence fraction of each cell
        self._stiff = np.ones((n, nseg))  # stiffness factor of each cell (geom radius^4)
        self._restq = np.tile([1.0, 0.0, 0.0, 0.0], (n, nseg, 1))
        self._phi = np.zeros((n, nseg + 1))
        self._fields(translations)
        self._spec = self._make_spec()
        self._model = self._spec.compile()
        self._index()
        self._update_tie_mask()
        self._data = mujoco.MjData(self._model)
        self._hinge_k0 = np.array([self._hinge_stiffness(i, float(b))
                                   for i, b in enumerate(translations)])
        self._write_armature()
        self._write_damping(translations)
        self._corr = cc.TorqueCorrection(
            np.concatenate([t.ball_qpos for t in self._tubes]),
            np.concatenate([t.ball_dof for t in self._tubes]),
            np.concatenate([t.body[1:] for t in self._tubes]))
        self._corr.enabled = opt.torque_correction
        self._reinit_plugin(set_const=True)
        cc.register(self._model, self._corr)
        self._built_translations = translations.copy()
        self._apply_actuation(rotations, translations)
        self._rotations, self._translations = rotations.copy(), translations.copy()
        self._initial_shape(rotations, translations)

    # ---- per-tube fields on the grid ----------------------------------------------------
    def _fields(self, translations: NDArray[np.float64]) -> None:
        """Stiffness factors, presence fractions, rest relative rotations and twist offsets at
        ``translations`` (cells cut by tips: :func:`models.grid.cell_fields`, series averages)."""
        g = self.grid
        cf = cell_fields(g, self.robot, translations) if _SERIES_CELLS else None
        for i, tube in enumerate(self.robot.tubes):
            beta = float(translations[i])
            self._frac[i] = presence(g, beta + tube.length)
            if cf is not None:
                self._stiff[i] = np.maximum(cf.bend[i], _DEAD)
                u = cf.curvature[i]
            else:  # plain presence scaling (parallel average: O(h) in cut cells)
                self._stiff[i] = np.maximum(self._frac[i], _DEAD)
                u = rest_curvature(g, tube, beta)
            w = np.zeros((g.segments, 3))
            w[:, 1:] = g.h * u
            self._restq[i] = cc.quat_exp(w)
            self._phi[i] = twist_offset(tube, beta, g.s_edge)

    # ---- construction -------------------------------------------------------------------
    def _make_spec(self) -> mujoco.MjSpec:
        opt, g, robot = self.options, self.grid, self.robot
        h = g.h
        spec = self._new_spec("cable")
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER  # implicit in the damping
        spec.option.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
        spec.activate_plugin(PLUGIN)
        solref = [opt.eq_solref, 1.0]
        imp = opt.eq_impedance
        solimp = [imp, imp, 0.001, 0.5, 2.0]
        for i, tube in enumerate(robot.tubes, start=1):
            name = f"tube{i}"
            label = tube.name or name
            scale = 1.0 - (tube.inner_diameter / tube.outer_diameter) ** 4
            plug = spec.add_plugin(name=f"{name}_cable", plugin_name=PLUGIN, active=True)
            plug.config = {"twist": repr(float(tube.shear * scale)),
                           "bend": repr(float(tube.youngs_modulus * scale)), "vmax": "0"}
            plug.info = (f"{label}: E {tube.youngs_modulus:.6g} Pa, G {tube.shear:.6g} Pa scaled "
                         f"by 1-(ID/OD)^4 = {scale:.6g}")
            parent = spec.worldbody
            radius = tube.outer_diameter / 2.0
            for k in range(g.segments + 1):
                length = 0.5 * h if k == g.segments else h
                if k == 0:
                    b = parent.add_body(name=f"{name}_seg000", pos=[0.0, 0.0, -0.5 * h],
                                        quat=_CLAMP_QUAT.tolist())
                    jt = b.add_joint(name=f"{name}_twist_0", type=mujoco.mjtJoint.mjJNT_HINGE,
                                     axis=[1.0, 0.0, 0.0])
                    jt.info = f"{label}: psi(0); transmission spring GJ/(-beta) when beta < 0"
                    b.info = f"{label}: clamp segment centred on the exit s = 0"
                else:
                    b = parent.add_body(name=f"{name}_seg{k:03d}", pos=[h, 0.0, 0.0],
                                        quat=self._restq[i - 1, k - 1].tolist())
                    b.add_joint(name=f"{name}_ball{k:03d}", type=mujoco.mjtJoint.mjJNT_BALL)
                    b.info = (f"{label}: segment {k}, joint at s = {(k - 0.5) * h:.6g} m "
                              f"(cell [{(k - 1) * h:.6g}, {k * h:.6g}] m)")
                b.plugin = plug
                b.mass = opt.vertex_mass
                b.ipos = [0.5 * length, 0.0, 0.0]
                inert = opt.vertex_mass * (3.0 * radius ** 2 + length ** 2) / 12.0  # cylinder
                b.inertia = [opt.vertex_mass * radius ** 2 / 2.0, inert, inert]
                b.explicitinertial = True
                r = radius * (self._stiff[i - 1, k - 1] ** 0.25 if k >= 1 else 1.0)
                geom = b.add_geom(name=f"{name}_geom{k:03d}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                                  fromto=[0.0, 0.0, 0.0, length, 0.0, 0.0], size=[r, 0.0, 0.0])
                geom.contype = 0
                geom.conaffinity = 0
                geom.mass = 0.0
                geom.rgba = [0.6, 0.6, 0.65 + 0.1 * (i % 2), 1.0]
                parent = b
            self._add_base_rotation(spec, i, solref, solimp)
            if i >= 2:
                for k in range(2, g.segments + 2):  # joints 2..N, then the chain end
                    end = k == g.segments + 1
                    kk = g.segments if end else k
                    where = g.s_max if end else (k - 0.5) * h
                    self._add_equality(
                        spec, mujoco.mjtEq.mjEQ_CONNECT,
                        f"{label}: concentric with tube1 at s = {where:.6g} m", solref, solimp,
                        name=f"{name}_tieend" if end else f"{name}_tie{k:03d}",
                        name1=f"{name}_seg{kk:03d}", name2=f"tube1_seg{kk:03d}",
                        objtype=mujoco.mjtObj.mjOBJ_BODY)
            self._add_tip_marker(spec, i)
        return spec

    def _index(self) -> None:
        m, g = self._model, self.grid
        h = g.h
        self._tubes: list[_Tube] = []
        for i, tube in enumerate(self.robot.tubes, start=1):
            name = f"tube{i}"
            body = np.array([m.body(f"{name}_seg{k:03d}").id for k in range(g.segments + 1)])
            if np.any(np.diff(body) != 1):
                raise RuntimeError(f"{name}: chain body ids are not consecutive (plugin layout)")
            geom = np.array([m.geom(f"{name}_geom{k:03d}").id for k in range(g.segments + 1)])
            balls = [m.joint(f"{name}_ball{k:03d}") for k in range(1, g.segments + 1)]
            ties = np.array([m.equality(f"{name}_tie{k:03d}").id for k in range(2, g.segments + 1)]
                            + [m.equality(f"{name}_tieend").id] if i >= 2 else [], dtype=int)
            self._tubes.append(_Tube(
                **self._tube_ids(i), tie_eq=ties,
                k_bend=tube.bending_stiffness / h, k_twist=tube.torsional_stiffness / h,
                body=body, geom=geom,
                ball_qpos=np.array([int(j.qposadr[0]) for j in balls]),
                ball_dof=np.array([int(j.dofadr[0]) for j in balls]),
                radius=tube.outer_diameter / 2.0))
        # nominal anchors: body origins (joints), and the chain end for the last tie
        per = g.segments
        nom = np.zeros(((self.robot.n - 1) * per, 3))
        for t in range(self.robot.n - 1):
            nom[t * per + per - 1] = (0.5 * h, 0.0, 0.0)
        self._index_shared(nom)
        self._tie_live = np.ones(self._ties.size, dtype=bool)

    # ---- plugin (re)initialisation ------------------------------------------------------
    def _update_tie_mask(self) -> None:
        """Ties whose gap is corrected: those that orient a segment of tube i (>= 2) next to a
        cell where it is present; the others go back to the nominal anchors (they only keep
        absent chains in place)."""
        if not self._ties.size:
            return
        rows = []
        for i in range(1, self.robot.n):
            # joint j carries cell j-1 and turns body j-1 against body j, whose directions the
            # ties at joints j-1, j, j+1 fix: tie k is needed if cell k-1 or k-2 is present
            f = self._frac[i] > 0.0
            here = np.concatenate([f[1:], [False]])  # cell k-1 for ties k = 2..N, end tie
            prev = f.copy()  # cell k-2 for k = 2..N, and cell N-1 for the end tie
            rows.append(here | prev)
        live = np.concatenate(rows)  # ((n - 1) N,)
        dead = ~live
        m = self._model
        m.eq_data[self._ties[dead], 0:3] = self._tie_nominal[dead]
        self._tie_live = live

    def _write_plugin_fields(self) -> None:
        """Rest rotations and stiffness radii into the MjModel, keeping the bodies in place."""
        m, d = self._model, self._data
        for i, tb in enumerate(self._tubes):
            old = m.body_quat[tb.body[1:]].copy()
            new = self._restq[i]
            qa = tb.ball_qpos[:, None] + np.arange(4)
            # relative rotation old * q must be kept: q' = new^-1 old q
            d.qpos[qa] = cc.quat_mul(cc.quat_conj(new), cc.quat_mul(old, d.qpos[qa]))
            m.body_quat[tb.body[1:]] = new
            m.geom_size[tb.geom[1:], 0] = tb.radius * self._stiff[i] ** 0.25

    def _reinit_plugin(self, set_const: bool) -> None:
        """Make the plugin instances re-read rest rotations and stiffness (module docstring);
        with ``set_const`` also recompute the constant fields that depend on the armature."""
        m = self._model
        scratch = mujoco.MjData(m)  # its plugin objects are initialised from the current model
        if set_const:
            # the constraints' regularisation uses dof_invweight0, computed from the mass matrix
            # at compile time: recompute it with the armature (else the ties are far too soft).
            # mj_setConst resets the qpos of the MjData it is given (hence the scratch) and
            # re-derives the connect anchors from qpos0 (hence the restore).
            eq_data = m.eq_data.copy()
            mujoco.mj_setConst(m, scratch)
            m.eq_data[...] = eq_data
        mine = np.array(self._data.plugin_data, copy=True)
        self._data.plugin_data[:] = scratch.plugin_data
        scratch.plugin_data[:] = mine  # the scratch data now owns (and frees) the old objects
        del scratch
        self._update_correction()

    def _update_correction(self) -> None:
        """The correction's copy of the plugin parameters (same formulas as the plugin)."""
        m = self._model
        stiff, w0 = [], []
        for i, tube in enumerate(self.robot.tubes):
            tb = self._tubes[i]
            scale = 1.0 - (tube.inner_diameter / tube.outer_diameter) ** 4
        # the plugin: J = pi r^4 / 2, I = pi r^4 / 4 from the geom radius, times G and E
            r = m.geom_size[tb.geom[1:], 0]
            inertia = np.pi * r ** 4 / 4.0
            stiff.append(np.stack([2.0 * inertia * tube.shear * scale,
                                   inertia * tube.youngs_modulus * scale,
                                   inertia * tube.youngs_modulus * scale], axis=1))
            w0.append(cc.quat_log(m.body_quat[tb.body[1:]]))
        nj = sum(t.ball_qpos.size for t in self._tubes)
        self._corr.set_parameters(np.concatenate(stiff), np.concatenate(w0),
                                  np.full(nj, self.grid.h))

    def _hinge_stiffness(self, i: int, beta: float) -> float:
        """Stiffness of tube i's base hinge [N m/rad]: GJ/(-beta) of the transmission, or GJ/h
        (the scale of the chain's own twist) when an equality holds it (beta = 0)."""
        if -beta <= TRANSMISSION_MIN:
            return self._tubes[i].k_twist
        return float(self.robot.tubes[i].torsional_stiffness / -beta)

    def _write_armature(self) -> None:
        """Armature of the ball dofs (inertia_time^2 x the full stiffness, fixed) and of the base
        hinges (inertia_time^2 x the build-time hinge stiffness, fixed). Fixed, because the
        constraints' regularisation depends on it through mj_setConst (13 ms at N = 40)."""
        m, opt = self._model, self.options
        for i, tb in enumerate(self._tubes):
            dof = tb.ball_dof[:, None] + np.arange(3)
            m.dof_armature[dof] = opt.inertia_time ** 2 * np.array(
                [tb.k_twist, tb.k_bend, tb.k_bend])
            m.dof_armature[tb.hinge_dof] = opt.inertia_time ** 2 * self._hinge_k0[i]

    def _write_damping(self, translations: NDArray[np.float64]) -> None:
        """Damping: ball dofs ``damping`` x their stiffness at presence max(f, _FLOOR) (where a
        tube is absent its dofs are damped followers: velocity decay time
        inertia_time^2 / (_FLOOR damping)), base hinges for the damping ratio
        damping / (2 inertia_time) at the transmission's stiffness GJ/(-beta)."""
        m, opt = self._model, self.options
        ratio = opt.damping / opt.inertia_time
        for i, tb in enumerate(self._tubes):
            f = np.maximum(self._stiff[i], _FLOOR)[:, None]
            dof = tb.ball_dof[:, None] + np.arange(3)
            m.dof_damping[dof] = opt.damping * f * np.array([tb.k_twist, tb.k_bend, tb.k_bend])
            kh = self._hinge_stiffness(i, float(translations[i]))
            m.dof_damping[tb.hinge_dof] = ratio * np.sqrt(kh * m.dof_armature[tb.hinge_dof])

    @property
    def torque_correction(self) -> bool:
        """Whether the exact-gradient torque correction is applied (settable at runtime)."""
        return self._corr.enabled

    @torque_correction.setter
    def torque_correction(self, value: bool) -> None:
        self._corr.enabled = bool(value)

    # ---- actuation ----------------------------------------------------------------------
    def _apply_actuation(self, rotations: NDArray[np.float64],
                         translations: NDArray[np.float64]) -> None:
        if not np.array_equal(translations, self._built_translations):
            self._fields(translations)
            self._update_tie_mask()
            self._write_plugin_fields()
            self._write_damping(translations)
            self._reinit_plugin(set_const=False)
            self._built_translations = translations.copy()
        self._write_transmissions(rotations, translations)

    def _initial_shape(self, rotations: NDArray[np.float64],
                       translations: NDArray[np.float64]) -> None:
        """Start every tube on the torsion-free stiffness-weighted shape, twisted to alpha."""
        m, d, g = self._model, self._data, self.grid
        num = np.zeros((g.segments, 2))
        den = np.zeros(g.segments)
        for i, (tube, a) in enumerate(zip(self.robot.tubes, rotations, strict=True)):
            u = rest_curvature(g, tube, float(translations[i]))
            c, s = np.cos(a), np.sin(a)
            wgt = presence(g, float(translations[i]) + tube.length) * tube.bending_stiffness
            num[:, 0] += wgt * (c * u[:, 0] - s * u[:, 1])
            num[:, 1] += wgt * (s * u[:, 0] + c * u[:, 1])
            den += wgt
        mean = num / np.where(den > 0.0, den, 1.0)[:, None]
        for tb, a in zip(self._tubes, rotations, strict=True):
            # twist lag: tube i's twist relaxes linearly from alpha_i towards alpha_1 by
            # _START_LAG of the difference at the grid end, as rotating from the aligned state
            # would; this also breaks the symmetry of the torsion-free state (an unstable
            # equilibrium when the curvatures are opposed)
            lag = _START_LAG * (float(rotations[0]) - a) / g.segments
            psi = a + lag * np.arange(1, g.segments + 1)
            c, s = np.cos(psi), np.sin(psi)
            w = np.zeros((g.segments, 3))
            w[:, 0] = lag
            w[:, 1] = g.h * (c * mean[:, 0] + s * mean[:, 1])
            w[:, 2] = g.h * (-s * mean[:, 0] + c * mean[:, 1])
            rel = cc.quat_exp(w)
            qa = tb.ball_qpos[:, None] + np.arange(4)
            d.qpos[qa] = cc.quat_mul(cc.quat_conj(m.body_quat[tb.body[1:]]), rel)
            d.qpos[tb.hinge_qpos] = a
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self._update_markers()

    # ---- stepping hooks -----------------------------------------------------------------
    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` mj_steps with the torque correction's callback installed (see
        :mod:`models.cable_correction`); raises ModelInstabilityError like every backend."""
        with cc.installed():
            super().step(nstep)

    def _apply_tip_wrench(self) -> None:
        k, p = self._locate(self._tip1)
        mujoco.mj_applyFT(self._model, self._data, self._tip_force, self._tip_moment, p,
                          int(self._tubes[0].body[k]), self._data.qfrc_applied)

    def _correct_ties(self, gain: float) -> None:
        m, d = self._model, self._data
        p1 = self._anchor_world(self._tie_b1, self._tie_nominal)
        p2 = self._anchor_world(self._tie_b2, self._tie_nominal)
        r1 = d.xmat[self._tie_b1].reshape(-1, 3, 3)
        # body-frame gap; ties where tube i is absent are left at their nominal anchors
        local = np.einsum("kji,kj->ki", r1, p1 - p2)
        local[~self._tie_live] = 0.0
        m.eq_data[self._ties, 0:3] += gain * local

    def _anchor_world(self, bodies: NDArray[np.int64], local: NDArray[np.float64]
                      ) -> NDArray[np.float64]:
        """World positions of body-frame anchors on the local x axis (the only nominal ones)."""
        d = self._data
        return np.asarray(d.xpos[bodies] + local[:, :1] * d.xmat[bodies][:, 0::3])

    def _apply_gravity(self) -> None:
        d, g = self._data, self.grid
        gvec = np.asarray(self.options.gravity_vector)
        h = g.h
        lo = (np.arange(g.segments + 1) - 0.5) * h
        hi = np.minimum(lo + h, g.s_max)
        lo = np.maximum(lo, 0.0)  # the part behind the exit is carried by the guide
        for i, tube in enumerate(self.robot.tubes):
            area = np.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4.0
            tip = float(self._translations[i] + tube.length)
            length = np.clip(np.minimum(hi, tip) - lo, 0.0, None)
            w = tube_density(self.options, tube) * area * length  # (N+1,) kg per body
            d.xfrc_applied[self._tubes[i].body, 0:3] += w[:, None] * gvec[None, :]

    # ---- read-out -----------------------------------------------------------------------

    @property
    def correction(self) -> cc.TorqueCorrection:
        """This model's torque correction (registered with the global passive callback)."""
        return self._corr

    def _locate(self, s: float) -> tuple[int, NDArray[np.float64]]:
        """Body k of tube 1 whose segment contains arc length s, and the point [m]."""
        g, d = self.grid, self._data
        k = min(max(math.floor(s / g.h + 0.5), 0), g.segments)
        b = int(self._tubes[0].body[k])
        t = d.xmat[b, 0::3]
        return k, np.asarray(d.xpos[b] + (s - (k - 0.5) * g.h) * t, dtype=float)

    def _live(self) -> int:
        """Number of chain bodies up to the one holding the innermost tip."""
        k, _ = self._locate(self._tip1)
        return k + 1

    def _vertex_positions(self) -> NDArray[np.float64]:
        """(k, 3) joint positions and segment ends of every tube up to the innermost tip [m]."""
        d = self._data
        live = self._live()
        ids = np.concatenate([t.body[:live] for t in self._tubes])
        x = np.asarray(d.xpos[ids], dtype=float)
        ends = np.asarray(d.xpos[ids] + 0.5 * self.grid.h * d.xmat[ids][:, [0, 3, 6]])
        return np.vstack([x, ends])

    def tie_gap(self) -> float:
        if not self._ties.size:
            return 0.0
        gap = np.linalg.norm(self._anchor_world(self._tie_b1, self._tie_nominal)
                             - self._anchor_world(self._tie_b2, self._tie_nominal), axis=1)
        # ties where tube i is present, up to the innermost tip (the others hold absent chains)
        live = self._live() - 1  # ties start at joint 2 (body 2); the last one is the end
        per = self.grid.segments
        near = np.zeros(per, dtype=bool)
        near[:max(live, 1)] = True
        use = self._tie_live & np.tile(near, self.robot.n - 1)
        return float(np.max(gap[use])) if np.any(use) else 0.0

    def _point(self, s: float) -> NDArray[np.float64]:
        """Exact point on tube 1's polygon."""
        return self._locate(s)[1]

    def _edge_points(self) -> NDArray[np.float64]:
        """(N+1, 3) backbone points at s = k h (segment centres; the chain end for k = N)."""
        d, g = self._data, self.grid
        b = self._tubes[0].body
        x = np.asarray(d.xpos[b], dtype=float)
        t = np.asarray(d.xmat[b], dtype=float)[:, [0, 3, 6]]
        return x + 0.5 * g.h * t

    def _twist_rows(self) -> NDArray[np.float64]:
        """(n, N+1) psi_i at s = k h [rad] (solver convention, unwrapped)."""
        d, g = self._data, self.grid
        out = np.empty((self.robot.n, g.segments + 1))
        t1 = np.asarray(self._data.xmat[self._tubes[0].body], dtype=float)[:, [0, 3, 6]]
        ub = frames.bishop_directors(t1, np.array([1.0, 0.0, 0.0]))
        for i, tb in enumerate(self._tubes):
            xm = np.asarray(d.xmat[tb.body], dtype=float).reshape(-1, 3, 3)
            t, mx = xm[:, :, 0], xm[:, :, 1]
            # tube i's own tangents equal tube 1's up to the tie gap; project the transport
            u = ub - t * np.einsum("ij,ij->i", ub, t)[:, None]
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            raw = frames.signed_angle(u, mx, t)
            inc = np.angle(np.exp(1j * np.diff(raw)))
            psi = d.qpos[tb.hinge_qpos] + np.concatenate([[0.0], np.cumsum(inc)])
            out[i] = psi + self._phi[i]
        return out

    def energy(self) -> float:
        """Elastic energy of the chains as the plugin defines it [J] (transmissions excluded)."""
        qrel = self._corr.relative_quats(self._model, self._data)
        return cc.chain_energy(qrel, self._corr.stiffness, self._corr.w0, self._corr.length)

    def to_xml(self) -> str:
        """MJCF of the model with the current rest rotations and stiffness radii.

        Loading it gives a model at rest in the current rest shape; the runtime actuation
        (transmission springs, base equalities, tie anchors) is the build-time one.
        """
        m = self._model
        for i, tb in enumerate(self._tubes):
            for k in range(1, self.grid.segments + 1):
                self._spec.body(f"tube{i + 1}_seg{k:03d}").quat = m.body_quat[tb.body[k]].tolist()
                self._spec.geom(f"tube{i + 1}_geom{k:03d}").size = [
                    float(m.geom_size[tb.geom[k], 0]), 0.0, 0.0]
        return str(self._spec.to_xml())

    # ---- runtime state ------------------------------------------------------------------
    def _set_runtime(self, value: dict[str, Any]) -> None:
        super()._set_runtime(value)
        self._reinit_plugin(set_const=False)  # the plugin reads rest shape and stiffness at init
