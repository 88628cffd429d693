"""Flex-rod backend (MuJoCo >= 4.0): one 1D ``flex`` discrete elastic rod per tube.

Topology (per tube ``i``, 1-based names; N segments, see :mod:`models.grid`):

* vertex bodies ``tube{i}_v{j:03d}`` (j = 0..N+1), world children. ``v000`` and ``v001`` (the
  first edge, centred on the exit s = 0, on the +z axis) have no joints: the exit clamps the
  backbone's position and tangent. The others carry three world-axis slide joints (MuJoCo's fast
  Newton path for flex elasticity).
* twist bodies ``tube{i}_seg{e:03d}`` with hinge joints ``tube{i}_twist_{e}`` (last edge:
  ``tube{i}_twist``), the rod's per-edge material angles. ``tube{i}_twist_0`` is psi_i(0), the
  tube's twist at the exit.
* flex ``tube{i}``: radius OD/2, ``young`` = E (1 - (ID/OD)^4) and ``shear`` = G (1 - (ID/OD)^4),
  so that with the circle section I = pi r^4/4, J = 2 I the rod has the annulus' EI and GJ exactly;
  ``equality tube{i}_inext`` keeps its edges inextensible.
* base rotation and straight transmission (behind the exit, solver eq. 46): with beta_i = 0 the
  joint equality ``tube{i}_rot`` holds ``tube{i}_twist_0 = alpha_i``; with beta_i < 0 it is off
  and ``tube{i}_twist_0`` gets a torsional spring of stiffness GJ_i / (-beta_i) about
  ``springref = alpha_i`` (exact: the transmission is straight with constant torsion).
* concentric coupling: ``connect`` equalities ``tube{i}_tie{j:03d}`` (i >= 2) hold vertex j of
  tube i on vertex j of tube 1; each tube keeps its own rest curvature, bending and twist. Their
  stiffness comes from ``body_invweight0``, which is set to the effective inverse inertia of each
  vertex (see :meth:`FlexRodModel._set_constraint_weights`).
* cells (:func:`models.grid.cell_fields`): a cell that a tube tip cuts gets series-averaged
  bending factors, exact in bending to O(h^2).
* tangent polygon: vertex j turns by the cell's angle phi_j = h u and edge e is
  h (tau_e + tau_{e+1}) / 2 long, tau = tan(phi / 2) / (phi / 2), so that the edges are the arc's
  tangents at s = e h and MuJoCo's curvature measure 2 tan(phi / 2) over the edge length is the
  arc's curvature. The lengths follow the current angles (an integral correction of
  ``flexedge_length0`` after every step, :meth:`FlexRodModel._correct_edges`); the backbone is
  read at the tangent points. With edges of length h the rod's arc was short by phi^2 / 12 per
  cell, the largest part of the model's h^2 error (models/README.md, "Tangent polygon").
* the tail: tube 1's rod beyond the innermost tip (and every tube's vertices there) is not part
  of the robot. It keeps tube 1's full stiffness with a straight rest shape and has 1e-3 of the
  vertex mass. A load-free tail can always take its zero-energy shape, whatever the live part
  does, so it does not change the statics; stiff and nearly massless it follows the tip
  quasi-statically (Newton regime, h^2 K >> m).

  Why stiff and light: Rayleigh damping is proportional to stiffness, so a soft tail with the
  full vertex mass (up to 20 vertices and their twist joints) is practically undamped; tied to
  the live rod at the tip it keeps pushing it (measured with 1e-6 of the stiffness: 4-60 um tip
  wander, settle() never converging in retracted three-tube settings). Joint damping on such a
  tail only turns the wander into a creep (time constant damping / stiffness ~ 1 s); full
  stiffness with the full mass still swings for ~150 steps after a retraction.
* tip markers: mocap bodies ``tube{i}_tipmark`` with sites ``tube{i}_tip``, moved to each tube's
  tip after every :meth:`step`.

Runtime edits (verified by the tests): vertex ``body_pos`` is the rod's rest shape (read every
step); ``flex_bending`` records ``[v0, v1, v2, -1, k1, k2-k1, |kb0|, jnt, kt, b]`` hold the bending
and torsion stiffness per vertex; ``eq_data``/``eq_active`` and ``jnt_stiffness``/``qpos_spring``
hold the actuation; vertex ``body_mass`` makes the tail light. A vertex that is straight at
compile time stays straight forever, so the model is compiled in a slightly bent shape (1e-3 rad
per vertex) and the true rest shapes are written right after.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from solver import Robot
from solver.jit import HAVE_NUMBA

from ._kernels import (
    arc_points_kernel,
    flex_substeps_kernel,
    mj_step_function,
    tangent_factors_kernel,
    tube_twist_kernel,
)
from .base import RodModel, TubeIndex
from .grid import Grid, bending_only_guess, cell_fields, rest_polygon, twist_offset
from .options import ModelOptions, tube_density

__all__ = ["FlexRodModel", "MIN_MUJOCO"]

MIN_MUJOCO = (4, 0, 0)
_COMPILE_BEND = 1e-3  # rad per vertex in the compile-time shape (MuJoCo's threshold is 1e-4)
_REC = 10  # values per 1D flex_bending record (MuJoCo 4)
_TAIL = 1.0  # relative stiffness of the innermost rod beyond its tip (module docstring)
_TAIL_MASS = 1e-3  # relative mass of the vertices beyond the innermost tip (module docstring)


@dataclass
class _Tube(TubeIndex):
    """Index bookkeeping of one tube's rod (``k_bend`` = EI / (2 h), ``k_twist`` = GJ / (2 h),
    MuJoCo's per-vertex record scale; ``tie_eq``: connect ids for vertices 2..N+1)."""

    vbody: NDArray[np.int64]  # (N+2,) vertex body ids
    vqpos: NDArray[np.int64]  # (N, 3) qpos addresses of the slides of vertices 2..N+1
    vdof: NDArray[np.int64]  # (N, 3)
    twist_qpos: NDArray[np.int64]  # (N+1,)
    twist_dof: NDArray[np.int64]  # (N+1,)
    flex: int
    records: slice  # slice of flex_bending holding the N records
    edges: slice  # flexedge addresses of edges 1..N (edge 0 is clamped)


class FlexRodModel(RodModel):
    """Flex-rod MuJoCo model of a concentric-tube robot (see module docstring).

    Parameters
    ----------
    robot : Robot
    grid : Grid
    options : ModelOptions
    rotations, translations : (n,) ndarray
        Build actuation [rad], [m] (already validated).
    """

    backend = "flex"
    _RUNTIME_MODEL_FIELDS = ("body_pos", "body_mass", "flex_bending", "eq_data", "eq_active0",
                             "jnt_stiffness", "qpos_spring", "dof_damping", "flexedge_length0")
    _RUNTIME_ATTRS = ("_rest", "_frac", "_phi", "_coupled_edge")

    def __init__(self, robot: Robot, grid: Grid, options: ModelOptions,
                 rotations: NDArray[np.float64], translations: NDArray[np.float64]) -> None:
        super().__init__(robot, grid, options)
        self._spec = self._make_spec()
        self._model = self._spec.compile()
        self._data = mujoco.MjData(self._model)
        self._index()
        self._rest = np.zeros((robot.n, grid.segments + 2, 3))
        self._rest[:] = self._model.body_pos[self._tubes[0].vbody][None]
        self._frac = np.zeros((robot.n, grid.segments))
        self._phi = np.zeros((robot.n, grid.segments + 1))
        self._coupled_edge: dict[int, int] = {}  # last twist-coupled edge of each outer tube
        self._stepped = False  # whether step() ran once (through the bindings)
        # the C mj_step for the compiled substep loop, None where the loop stays in Python
        self._mj_step = (mj_step_function() if HAVE_NUMBA and self._compiled_hooks()
                         else None)
        self._apply_actuation(rotations, translations)
        self._rotations, self._translations = rotations.copy(), translations.copy()
        self._initial_shape(rotations, translations)

    # ---- construction -------------------------------------------------------------------
    def _make_spec(self) -> mujoco.MjSpec:
        opt, g, robot = self.options, self.grid, self.robot
        spec = self._new_spec("flex")
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
        bent = rest_polygon(g, np.tile([_COMPILE_BEND / g.h, 0.0], (g.segments, 1)))
        solref = [opt.eq_solref, 1.0]
        slide = mujoco.mjtJoint.mjJNT_SLIDE
        for i, tube in enumerate(robot.tubes, start=1):
            name = f"tube{i}"
            label = tube.name or name
            scale = 1.0 - (tube.inner_diameter / tube.outer_diameter) ** 4
            vnames = []
            for j, p in enumerate(bent):
                b = spec.worldbody.add_body(name=f"{name}_v{j:03d}", pos=p.tolist())
                b.mass = opt.vertex_mass
                b.inertia = [opt.vertex_mass * 1e-6] * 3
                b.explicitinertial = True
                b.info = f"{label}: rod vertex {j} at s = {g.s_vertex[j]:.6g} m"
                if j >= 2:
                    for axis, ax in zip("xyz", np.eye(3), strict=True):
                        b.add_joint(name=f"{name}_v{j:03d}_{axis}", type=slide, axis=ax.tolist())
                vnames.append(b.name)
            for e in range(g.segments + 1):
                jn = f"{name}_twist_{e}" if e < g.segments else f"{name}_twist"
                b = spec.worldbody.add_body(name=f"{name}_seg{e:03d}")
                b.mass = opt.vertex_mass
                b.inertia = [opt.twist_inertia] * 3
                b.explicitinertial = True
                b.info = f"{label}: twist of edge {e} centred at s = {g.s_edge[e]:.6g} m"
                jt = b.add_joint(name=jn, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1.0, 0.0, 0.0])
                if e == 0:
                    jt.info = f"{label}: psi(0); transmission spring GJ/(-beta) when beta < 0"
            f = spec.add_flex(name=name, dim=1, radius=tube.outer_diameter / 2)
            f.vertbody = vnames
            f.vert = [0.0] * (3 * len(vnames))
            f.elem = [v for e in range(g.segments + 1) for v in (e, e + 1)]
            f.young = tube.youngs_modulus * scale
            f.shear = tube.shear * scale
            f.damping = opt.damping
            f.contype = 0
            f.conaffinity = 0
            f.selfcollide = mujoco.mjtFlexSelf.mjFLEXSELF_NONE
            f.info = (f"{label}: OD {tube.outer_diameter:.6g} m, ID {tube.inner_diameter:.6g} m, "
                      f"EI {tube.bending_stiffness:.6g} N m^2, GJ {tube.torsional_stiffness:.6g}")
            eq = spec.add_equality(type=mujoco.mjtEq.mjEQ_FLEX, name=f"{name}_inext", name1=name,
                                   solref=solref)
            eq.info = f"{label}: inextensible edges"
            self._add_base_rotation(spec, i, solref)
            if i >= 2:
                for j in range(2, g.segments + 2):
                    self._add_equality(
                        spec, mujoco.mjtEq.mjEQ_CONNECT,
                        f"{label}: concentric with tube1 at s = {g.s_vertex[j]:.6g} m", solref,
                        name=f"{name}_tie{j:03d}", name1=f"{name}_v{j:03d}",
                        name2=f"tube1_v{j:03d}", objtype=mujoco.mjtObj.mjOBJ_BODY)
            self._add_tip_marker(spec, i)
        return spec

    def _index(self) -> None:
        m, g = self._model, self.grid
        jid = m.body_jntadr
        self._tubes: list[_Tube] = []
        for i, tube in enumerate(self.robot.tubes, start=1):
            name = f"tube{i}"
            vb = np.array([m.body(f"{name}_v{j:03d}").id for j in range(g.segments + 2)])
            vq = np.array([m.jnt_qposadr[jid[b]] + np.arange(3) for b in vb[2:]])
            vd = np.array([m.jnt_dofadr[jid[b]] + np.arange(3) for b in vb[2:]])
            tj = [m.joint(f"{name}_twist_{e}" if e < g.segments else f"{name}_twist")
                  for e in range(g.segments + 1)]
            tq = np.array([j.qposadr[0] for j in tj])
            td = np.array([j.dofadr[0] for j in tj])
            fid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, name)
            adr = int(m.flex_bendingadr[fid])
            if int(m.flex_bending[adr]) != g.segments:
                raise RuntimeError(f"{name}: expected {g.segments} bending records, MuJoCo made "
                                   f"{int(m.flex_bending[adr])} (layout changed?)")
            recs = slice(adr + 1, adr + 1 + _REC * g.segments)
            ties = np.array([m.equality(f"{name}_tie{j:03d}").id
                             for j in range(2, g.segments + 2)] if i >= 2 else [], dtype=int)
            self._tubes.append(_Tube(
                **self._tube_ids(i), tie_eq=ties,
                k_bend=tube.bending_stiffness / (2.0 * g.h),
                k_twist=tube.torsional_stiffness / (2.0 * g.h),
                vbody=vb, vqpos=vq, vdof=vd, twist_qpos=tq, twist_dof=td, flex=fid,
                records=recs, edges=slice(int(m.flex_edgeadr[fid]) + 1,
                                          int(m.flex_edgeadr[fid]) + 1 + g.segments)))
        rec = m.flex_bending[self._tubes[0].records].reshape(-1, _REC)
        if not np.allclose(rec[:, 4], self._tubes[0].k_bend, rtol=1e-6):
            raise RuntimeError("flex_bending k1 differs from EI/(l0+l1): MuJoCo's rod layout "
                               "changed; the stiffness mapping must be re-verified")
        self._set_constraint_weights()
        # the ties hold vertex centres on each other: zero anchors
        self._index_shared(np.zeros((sum(t.tie_eq.size for t in self._tubes), 3)))
        # compiled edge lengths (h), restored by reset(); _correct_edges moves them
        self._edge_nominal = self._model.flexedge_length0.copy()
        # what the compiled substep loop edits and reads: views of the model's and data's
        # fields (in place: set_state and reset write into the same buffers) and index arrays
        d = self._data
        as_index = np.ascontiguousarray
        self._substep_views = (
            m.eq_data, d.eq_active, d.xpos, d.qpos, as_index(self._ties, dtype=np.int64),
            as_index(self._tie_b1, dtype=np.int64), as_index(self._tie_b2, dtype=np.int64),
            as_index(self._rot_eqs, dtype=np.int64), as_index(self._hinge_qpos, dtype=np.int64))
        self._edge_views = (as_index(self._tubes[0].vbody, dtype=np.int64), float(g.h),
                            as_index([t.edges.start for t in self._tubes], dtype=np.int64),
                            m.flexedge_length0, d.flexedge_length)

    def _set_constraint_weights(self) -> None:
        """Give the tube-to-tube ties the stiffness they are specified with.

        MuJoCo's constraint regulariser is R = (1 - d) / d * A_hat, A_hat built from
        ``body_invweight0``, i.e. from the bare inverse vertex mass 1 / m. Under the discrete
        integrator the constraint acts in the effective metric M + h^2 K, where the bending
        stiffness of a rod vertex, K = 6 EI / l^3 (measured by finite differences), outweighs the
        scaled vertex mass by h^2 K / m ~ 1e5: R was ~1e4 times the true A and the ties were that
        much softer than specified. That left a gap of about (1 - d) / d * F dt^2 / m (0.1-0.3 mm,
        independent of solref and solimp) which the integral anchor correction (``tie_gain``)
        could only remove at ~0.5 % per step: the 1000-3000-step "sub-micron creep" of settle().
        With the effective inverse inertia 1 / (m + dt^2 6 EI / h^3) of each tube's vertices in
        ``body_invweight0`` the ties hold to ~1e-8 m without correction and settle() takes
        40-120 steps. (Edge inextensibility is not affected: the bending stiffness does not resist
        stretching, so there A_hat is right.) Uses the build timestep; not updated if
        ``model.opt.timestep`` is edited later.
        """
        m, g, opt = self._model, self.grid, self.options
        dt = opt.timestep
        for tube, tb in zip(self.robot.tubes, self._tubes, strict=True):
            k_vertex = 6.0 * tube.bending_stiffness / g.h ** 3
            m.body_invweight0[tb.vbody[2:], 0] = 1.0 / (opt.vertex_mass + dt ** 2 * k_vertex)

    # ---- actuation ----------------------------------------------------------------------
    def _apply_actuation(self, rotations: NDArray[np.float64],
                         translations: NDArray[np.float64]) -> None:
        m, d, g, opt = self._model, self._data, self.grid, self.options
        cf = cell_fields(g, self.robot, translations)
        for i, (tube, tb) in enumerate(zip(self.robot.tubes, self._tubes, strict=True)):
            beta = float(translations[i])
            new_rest = rest_polygon(g, cf.curvature[i])
            # keep the vertices where they are: qpos is measured from body_pos
            old = m.body_pos[tb.vbody[2:]].copy()
            m.body_pos[tb.vbody[2:]] = new_rest[2:]
            d.qpos[tb.vqpos] += old - new_rest[2:]
            rec = m.flex_bending[tb.records].reshape(-1, _REC)
            kb, kt = cf.bend[i], cf.twist[i]
            if i == 0:
                # stiff, damped, load-free tail beyond the innermost tip (module docstring)
                tail = cf.fraction[i] <= 0.0
                kb = np.where(tail, _TAIL, kb)
                kt = np.where(tail, _TAIL, kt)
            if i > 0:
                self._continue_free_twist(i, kt)
            rec[:, 4] = tb.k_bend * kb
            rec[:, 5] = 0.0
            rec[:, 8] = tb.k_twist * kt
            m.flex_bending[tb.records] = rec.ravel()
            self._rest[i] = new_rest
            self._frac[i] = cf.fraction[i]
            self._phi[i] = twist_offset(tube, beta, g.s_edge)
        self._write_transmissions(rotations, translations)
        for tb in self._tubes:  # Rayleigh damping of the transmission springs
            m.dof_damping[tb.hinge_dof] = opt.damping * m.jnt_stiffness[tb.hinge_jnt]
        # the tail beyond the innermost tip (every tube's vertices there) is nearly massless, so
        # that it follows the tip quasi-statically instead of swinging on it (module docstring)
        live = self._live()
        for tb in self._tubes:
            m.body_mass[tb.vbody[2:live]] = opt.vertex_mass
            m.body_mass[tb.vbody[max(live, 2):]] = opt.vertex_mass * _TAIL_MASS

    def _continue_free_twist(self, i: int, kt: NDArray[np.float64]) -> None:
        """Make the twist of tube ``i``'s edges beyond its tip continuous before new cells
        couple them.

        Beyond a tube's tip its edges' twist joints have no stiffness (cell factor 0) and drift
        freely while the rod moves; when the tube extends and a cell switches on, that drifted
        twist difference would act at once on a 1e-11 kg m^2 twist body (measured: velocities
        of 1e5 rad/s and a blown-up rod within one mj_step, frame-skip env dynamics). The free
        edges carry no load, so resetting them is not a physical change.
        """
        m, d, g, tb = self._model, self._data, self.grid, self._tubes[i]
        last = self._coupled_edge.get(i, g.segments)
        if last < g.segments:
            # equal material-frame twist psi (not equal joint angles: the edges' reference
            # frames differ once the rod has turned), i.e. no twist strain across the free edges
            adr = int(m.flex_plasticadr[tb.flex])
            pl = np.asarray(d.plastic[adr:adr + 6 * (g.segments + 1)]).reshape(-1, 6)
            theta = np.array(d.qpos[tb.twist_qpos])
            psi = tube_twist_kernel(np.ascontiguousarray(d.xpos[tb.vbody]),
                                    np.ascontiguousarray(pl), theta)
            if np.all(np.isfinite(psi)):
                d.qpos[tb.twist_qpos[last + 1:]] = theta[last + 1:] + (psi[last] - psi[last + 1:])
            else:  # no geometry yet (before the first mj_forward): equal joint angles
                d.qpos[tb.twist_qpos[last + 1:]] = theta[last]
            d.qvel[tb.twist_dof[last + 1:]] = 0.0
        # cell c couples edges c and c + 1: the first uncoupled cell ends the coupled chain
        free = np.nonzero(kt <= 0.0)[0]
        self._coupled_edge[i] = int(free[0]) if free.size else g.segments

    def _initial_shape(self, rotations: NDArray[np.float64],
                       translations: NDArray[np.float64]) -> None:
        """Start every tube on the torsion-free stiffness-weighted shape, twisted to alpha."""
        m, d = self._model, self._data
        guess = bending_only_guess(self.grid, self.robot, rotations, translations)
        for i, tb in enumerate(self._tubes):
            d.qpos[tb.vqpos] = guess[2:] - m.body_pos[tb.vbody[2:]]
            d.qpos[tb.twist_qpos[0]] = rotations[i]
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self._update_markers()

    def reset(self) -> None:
        self._model.flexedge_length0[:] = self._edge_nominal
        super().reset()

    # ---- stepping hooks -----------------------------------------------------------------
    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` mj_steps with the per-step corrections (:meth:`RodModel.step`).

        After the first call, the loop runs compiled, without the GIL
        (:func:`models._kernels.flex_substeps_kernel`: the same corrections in the same order;
        without numba, in Python), unless a tip moment is applied: its split into
        a force couple and a twist torque follows the tip edge, so it is recomputed before every
        mj_step in Python (as are subclasses with hooks of their own). The other loads do not
        change within the batch and are applied once.
        """
        fn = self._mj_step
        if fn is None or not self._stepped or self._tip_moment.any():
            super().step(nstep)
            # MuJoCo's fatal errors (mju_error) end the process when mj_step is called through
            # ctypes, where the bindings raise mujoco.FatalError; they come from the options and
            # sizes (integrator, arena), fixed once the model is compiled (no contacts: the
            # constraints are the same every step), so the first step takes the bindings
            self._stepped = True
            return
        self._before_step()
        flex_substeps_kernel(fn, self._model._address, self._data._address, int(nstep),
                             float(self.options.tie_gain), *self._substep_views,
                             self._rotations, self._rot_corr, *self._edge_views)
        self._after_steps()
        self.check_health()

    @classmethod
    def _compiled_hooks(cls) -> bool:
        """Whether the per-step hooks are this class's own, which the compiled loop replicates
        (a subclass with other hooks, e.g. the physical mode's, steps in Python)."""
        return (cls._before_step is RodModel._before_step
                and all(getattr(cls, h) is getattr(FlexRodModel, h) for h in (
                    "_after_step", "_correct_ties", "_correct_edges", "_edge_targets",
                    "_apply_gravity", "_apply_tip_wrench")))

    def _correct_ties(self, gain: float) -> None:
        # integral correction of the soft constraints' steady-state gap (models/README.md)
        m, d = self._model, self._data
        m.eq_data[self._ties, 0:3] += gain * (d.xpos[self._tie_b1] - d.xpos[self._tie_b2])

    def _after_step(self) -> None:
        super()._after_step()
        gain = self.options.tie_gain
        if gain > 0.0:
            self._correct_edges(gain)

    def _correct_edges(self, gain: float) -> None:
        """Integral correction of the edge lengths towards the tangent polygon's (README,
        "Tangent polygon"): edge e of length h (tau_e + tau_{e+1}) / 2 at the current turning
        angles, the same for every tube (their vertices are tied). It also removes the fixed
        yield of the soft inextensibility constraints under axial force (README, "Loads")."""
        m, d = self._model, self._data
        target = self._edge_targets()
        for tb in self._tubes:
            sl = tb.edges
            m.flexedge_length0[sl] += gain * (target - d.flexedge_length[sl])

    def _edge_targets(self) -> NDArray[np.float64]:
        """(N,) lengths [m] of edges 1..N of the tangent polygon at the current turning angles,
        h (tau_e + tau_{e+1}) / 2 (README, "Tangent polygon")."""
        # compiled (models._kernels): this runs after every step
        tau = tangent_factors_kernel(np.ascontiguousarray(self._data.xpos[self._tubes[0].vbody]))
        return np.asarray(0.5 * self.grid.h * (tau[1:-1] + tau[2:]), dtype=float)

    def _apply_gravity(self) -> None:
        d, g = self._data, self.grid
        gvec = np.asarray(self.options.gravity_vector)
        for i, tube in enumerate(self.robot.tubes):
            area = np.pi * (tube.outer_diameter ** 2 - tube.inner_diameter ** 2) / 4.0
            w = tube_density(self.options, tube) * area * g.h * self._frac[i]  # (N,) kg per cell
            d.xfrc_applied[self._tubes[i].vbody[1:-1], 0:3] += w[:, None] * gvec[None, :]
        # vertex 1 is static: its share is carried by the exit (reaction), as in a clamp

    def _apply_tip_wrench(self) -> None:
        d, g = self._data, self.grid
        vb = self._tubes[0].vbody
        x = d.xpos[vb]
        k, w = self._tip_bracket(self._tip1)
        d.xfrc_applied[vb[k], 0:3] += (1.0 - w) * self._tip_force
        d.xfrc_applied[vb[k + 1], 0:3] += w * self._tip_force
        # moment: bending part as a force couple on the tip edge, twist part on its twist joint
        e = min(int(round(self._tip1 / g.h)), g.segments)
        t = x[e + 1] - x[e]
        t /= np.linalg.norm(t)
        mt = float(self._tip_moment @ t)
        mperp = self._tip_moment - mt * t
        f = np.cross(mperp, t) / g.h
        d.xfrc_applied[vb[e + 1], 0:3] += f
        d.xfrc_applied[vb[e], 0:3] -= f
        dof = self._model.jnt_dofadr[self._model.body_jntadr[
            self._model.body(f"tube1_seg{e:03d}").id]]
        d.qfrc_applied[dof] += mt

    def _tip_bracket(self, s: float) -> tuple[int, float]:
        """Vertex k and weight w with s = (1-w) s_k + w s_{k+1}."""
        g = self.grid
        k = int(np.clip(np.floor(s / g.h + 0.5), 0, g.segments))
        w = (s - g.s_vertex[k]) / g.h
        return k, float(w)

    # ---- read-out -----------------------------------------------------------------------

    def _live(self) -> int:
        """Number of vertices up to the one just beyond the innermost tip."""
        k, _ = self._tip_bracket(self._tip1)
        return k + 2

    def _vertex_positions(self) -> NDArray[np.float64]:
        """(k, 3) positions of every tube's vertices up to the innermost tip [m] (the chain
        beyond a retracted tip carries no stiffness and is excluded from the residual)."""
        live = self._live()
        ids = np.concatenate([t.vbody[:live] for t in self._tubes])
        return np.asarray(self._data.xpos[ids], dtype=float).copy()

    def tie_gap(self) -> float:
        if not self._ties.size:
            return 0.0
        d = self._data
        gap = np.linalg.norm(d.xpos[self._tie_b1] - d.xpos[self._tie_b2], axis=1)
        live = self._live() - 2  # ties start at vertex 2
        if live <= 0:
            return 0.0  # the innermost tip lies in the first cell: no tie up to it
        per = self.grid.segments
        return float(max(np.max(gap[t * per:t * per + live]) for t in range(self.robot.n - 1)))

    def _point(self, s: float) -> NDArray[np.float64]:
        """Point at arc length s on the arc of its vertex cell [m] (:func:`_arc_point`)."""
        return self._points(np.array([s], dtype=float))[0]

    def _points(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """(k, 3) points at arc lengths s (k,) [m], compiled (:func:`_arc_point`'s formula)."""
        return arc_points_kernel(np.ascontiguousarray(self._data.xpos[self._tubes[0].vbody]),
                                 self.grid.h, s)

    def tip_positions(self) -> NDArray[np.float64]:
        """(n, 3) tube tip positions [m], innermost first (points on tube 1's rod)."""
        return self._points(np.asarray(self._translations + self.robot.lengths, dtype=float))

    def tip_speed(self) -> float:
        """Speed of the innermost tip [m/s]: the tip point on the rod moved by dt times the
        vertex velocities (what the next discrete step does), over dt."""
        d, dt = self._data, self._model.opt.timestep
        x = np.asarray(d.xpos[self._tubes[0].vbody], dtype=float)
        moved = x.copy()
        moved[2:] += dt * np.asarray(d.qvel[self._tubes[0].vdof])  # vertices 0, 1 are fixed
        s = np.array([self._translations[0] + self.robot.lengths[0]], dtype=float)
        h = self.grid.h
        return float(np.linalg.norm(arc_points_kernel(moved, h, s)[0]
                                    - arc_points_kernel(x, h, s)[0]) / dt)

    def _twist_rows(self) -> NDArray[np.float64]:
        """(n, N+1) psi_i at every edge centre [rad] (solver convention, unwrapped)."""
        m, d, g = self._model, self._data, self.grid
        out = np.empty((self.robot.n, g.segments + 1))
        for i, tb in enumerate(self._tubes):
            adr = int(m.flex_plasticadr[tb.flex])
            pl = np.asarray(d.plastic[adr:adr + 6 * (g.segments + 1)]).reshape(-1, 6)
            psi = tube_twist_kernel(np.ascontiguousarray(d.xpos[tb.vbody]),
                                    np.ascontiguousarray(pl),
                                    np.ascontiguousarray(d.qpos[tb.twist_qpos]))
            out[i] = psi + self._phi[i]
        return out

    def _edge_points(self) -> NDArray[np.float64]:
        """(N+1, 3) the tangent points of the edges, s = e h [m] (README, "Tangent polygon"):
        h tau_e / 2 beyond vertex e (edge 0: the exit)."""
        x = np.asarray(self._data.xpos[self._tubes[0].vbody], dtype=float)
        tau = _tangent_factors(x)
        t = np.diff(x, axis=0)
        t /= np.linalg.norm(t, axis=1)[:, None]
        return x[:-1] + 0.5 * self.grid.h * tau[:-1, None] * t

    def to_xml(self) -> str:
        """MJCF of the model, with the current rest shapes as vertex body positions.

        Note: re-loading it makes straight rest vertices straight forever (MuJoCo decides per
        vertex at compile time); use :func:`models.build` for a runnable model.
        """
        for i in range(self.robot.n):
            for j in range(2, self.grid.segments + 2):
                body = self._spec.body(f"tube{i + 1}_v{j:03d}")
                body.pos = self._rest[i, j].tolist()
        return str(self._spec.to_xml())


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(v / np.linalg.norm(v), dtype=float)


def _arc_point(x: NDArray[np.float64], h: float, s: float) -> NDArray[np.float64]:
    """Point at arc length s [m] of the rod with vertices x (N+2, 3) [m] and cell length h [m]:
    the quadratic Bezier of the cell's two tangent points and its vertex (the circular arc to
    O(h phi^4); models/README.md, "Tangent polygon")."""
    nseg = x.shape[0] - 2
    j = int(np.clip(np.floor(s / h) + 1, 1, nseg))
    sig = float(np.clip(s / h - (j - 1), 0.0, 1.0))
    t0, t1 = _unit(x[j] - x[j - 1]), _unit(x[j + 1] - x[j])
    half = 0.5 * h * float(_tau(np.arccos(np.clip(t0 @ t1, -1.0, 1.0))))
    p0, p1 = x[j] - half * t0, x[j] + half * t1
    return np.asarray((1.0 - sig) ** 2 * p0 + 2.0 * sig * (1.0 - sig) * x[j] + sig ** 2 * p1,
                      dtype=float)


def _tau(phi: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """tan(phi / 2) / (phi / 2): the tangent polygon's half-edge over the arc's half-length."""
    half = 0.5 * np.asarray(phi, dtype=float)
    small = np.abs(half) < 1e-4
    safe = np.where(small, 1.0, half)
    return np.asarray(np.where(small, 1.0 + half ** 2 / 3.0, np.tan(safe) / safe), dtype=float)


def _tangent_factors(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N+2,) tau of the turning angle at every vertex of the polygon x (N+2, 3); 1 at the two
    end vertices (no bending there)."""
    t = np.diff(x, axis=0)
    t /= np.linalg.norm(t, axis=1)[:, None]
    cross = np.linalg.norm(np.cross(t[:-1], t[1:]), axis=1)
    phi = np.arctan2(cross, np.einsum("ij,ij->i", t[:-1], t[1:]))
    out = np.ones(x.shape[0])
    out[1:-1] = _tau(phi)
    return out
