"""Rendering of the robot and the goal in a small MuJoCo scene (built with ``mujoco.MjSpec``).

The scene is independent of the dynamics: each tube's exposed backbone is drawn as a chain of
capsules (its outer diameter, one colour per tube) on mocap bodies, the goal as a translucent
sphere whose radius is the current tolerance, the tip as a small red sphere, and an optional
scale bar on the floor (:meth:`CannulaRenderer.show_scale_bar`). Frames come from
Gymnasium's :class:`~gymnasium.envs.mujoco.mujoco_rendering.MujocoRenderer` ("rgb_array"
off-screen, "human" in a window). On a headless machine the GL backend is chosen when
:mod:`models` is imported (EGL, else OSMesa; an explicit ``MUJOCO_GL`` always wins, see
:mod:`models.gl`); when none can work, the first frame raises a clear error naming the packages.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from models import gl

__all__ = ["CannulaRenderer"]

_COLOURS = ((0.85, 0.85, 0.9, 1.0), (0.35, 0.6, 0.95, 1.0), (0.95, 0.65, 0.25, 1.0),
            (0.6, 0.4, 0.85, 1.0), (0.4, 0.8, 0.7, 1.0))


class CannulaRenderer:
    """Draws tube polylines, a goal and the tip.

    Parameters
    ----------
    radii : (n,) tube outer radii [m], innermost first
    reach : largest tip distance from the exit [m] (sets the camera)
    width, height : image size [px]
    segments : capsules per tube (longer polylines are resampled)
    """

    def __init__(self, radii, reach: float, width: int = 480, height: int = 480,
                 segments: int = 48):
        import mujoco

        self._mj = mujoco
        self.n = len(radii)
        self.segments = int(segments)
        # draw the tubes thicker (same ratios) so they stay visible at workspace scale
        radii = np.asarray(radii, float)
        self.radii = radii * max(1.0, 0.012 * reach / float(radii.max()))
        self.width, self.height = int(width), int(height)
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        spec.modelname = "cannula_scene"
        spec.visual.global_.offwidth = max(640, self.width)
        spec.visual.global_.offheight = max(480, self.height)
        spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.95, 0.96, 1.0],
                         rgb2=[0.75, 0.78, 0.85], width=64, height=64)
        world = spec.worldbody
        key = world.add_light(name="key", pos=[0.5 * reach, -0.5 * reach, 2.0 * reach],
                              dir=[-0.3, 0.3, -1.0], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
        world.add_light(name="fill", pos=[-reach, reach, reach], dir=[1.0, -1.0, -0.5],
                        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.3, 0.3, 0.3],
                        castshadow=False)
        floor_z = -0.1 * reach
        key_shadow = True
        self._parking = np.array([0.0, 0.0, 10.0 * floor_z])
        floor = world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                               size=[1.2 * reach, 1.2 * reach, 0.01], pos=[0, 0, floor_z],
                               rgba=[0.92, 0.92, 0.95, 1.0], contype=0, conaffinity=0)
        # Shadow acne (the black speckled patch under the base): the floor was drawn into the
        # key light's shadow map and then tested against itself. The light is slanted, so the
        # floor's depth changes across a shadow-map texel, and MuJoCo's polygon offset does
        # not cover it away from the light's axis (measured: the speckles grow with the
        # distance from the axis, shrink with a finer map and vanish with the light straight
        # down). Nothing lies below the floor, so it only receives shadows. MuJoCo 3.x has no
        # per-geom switch: there the key light casts no shadow at all.
        if hasattr(floor, "castshadow"):
            floor.castshadow = False
        else:  # pragma: no cover - MuJoCo 3.x
            key_shadow = False
        world.add_geom(name="guide", type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                       size=[4 * self.radii[-1], 0.5 * abs(floor_z), 0],
                       pos=[0, 0, 0.5 * floor_z], rgba=[0.3, 0.3, 0.35, 1.0],
                       contype=0, conaffinity=0)
        key.castshadow = key_shadow
        for i in range(self.n):
            for k in range(self.segments):
                b = world.add_body(name=f"tube{i + 1}_seg{k:03d}", mocap=True)
                b.add_geom(name=f"tube{i + 1}_cap{k:03d}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                           size=[self.radii[i], 1e-4, 0], rgba=list(_COLOURS[i % len(_COLOURS)]),
                           contype=0, conaffinity=0)
        g = world.add_body(name="goal", mocap=True)
        g.add_geom(name="goal_zone", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[1e-3, 0, 0],
                   rgba=[0.1, 0.8, 0.25, 0.35], contype=0, conaffinity=0)
        g.add_geom(name="goal_point", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                   size=[0.01 * reach, 0, 0], rgba=[0.1, 0.6, 0.2, 1.0], contype=0,
                   conaffinity=0)
        t = world.add_body(name="tip", mocap=True)
        t.add_geom(name="tip_marker", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                   size=[0.015 * reach, 0, 0], rgba=[0.9, 0.1, 0.1, 1.0], contype=0,
                   conaffinity=0)
        # scale bar: a black bar lying on the floor, hidden until show_scale_bar places it
        self._bar_width = 0.008 * reach
        bar = world.add_body(name="scale_bar", mocap=True)
        bar.add_geom(name="scale_bar", type=mujoco.mjtGeom.mjGEOM_BOX,
                     size=[0.005, 0.5 * self._bar_width, 0.25 * self._bar_width],
                     rgba=[0.0, 0.0, 0.0, 0.0], contype=0, conaffinity=0)
        self._floor_z = floor_z
        target = np.array([0.0, 0.0, 0.45 * reach])
        zc = np.array([1.0, -1.2, 0.7])
        zc /= np.linalg.norm(zc)
        xc = np.cross([0.0, 0.0, 1.0], zc)
        xc /= np.linalg.norm(xc)
        yc = np.cross(zc, xc)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([xc, yc, zc]).ravel())
        world.add_camera(name="overview", pos=target + 1.7 * reach * zc, quat=quat, fovy=45.0)
        self._view_dir = zc
        self.model = spec.compile()
        # MuJoCo sizes a directional light's shadow map from stat.extent (an orthographic box
        # of half-width extent x visual.map.shadowclip around the light's axis), and the
        # compiler takes the extent from the geoms' compile-time poses: every capsule starts
        # at the origin, so it was 0.048 m for a 0.2 m robot, the acne above filled that
        # 10 cm square under the base and no shadow was drawn outside it. The extent is the
        # scene's size instead: the box covers the whole floor.
        self.model.stat.extent = 1.2 * reach
        self.model.stat.center = target
        self.data = mujoco.MjData(self.model)
        self._cap_geom = np.array([[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM,
                                                      f"tube{i + 1}_cap{k:03d}")
                                    for k in range(self.segments)] for i in range(self.n)])
        self._cap_mocap = np.array([[self.model.body_mocapid[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, f"tube{i + 1}_seg{k:03d}")]
            for k in range(self.segments)] for i in range(self.n)])
        self._goal_mocap = self.model.body_mocapid[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, "goal")]
        self._tip_mocap = self.model.body_mocapid[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, "tip")]
        self._goal_zone = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "goal_zone")
        self._bar_geom = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "scale_bar")
        self._bar_mocap = self.model.body_mocapid[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_BODY, "scale_bar")]
        self._camera = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "overview")
        self.data.mocap_pos[self._bar_mocap] = self._parking
        self._alpha = self.model.geom_rgba[self._cap_geom, 3].copy()
        self._renderer = None

    def _resample(self, pts: NDArray) -> NDArray:
        if len(pts) - 1 <= self.segments:
            return pts
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.linspace(0.0, s[-1], self.segments + 1)
        return np.stack([np.interp(q, s, pts[:, c]) for c in range(3)], axis=1)

    def update(self, polylines, goal, tolerance: float, tip) -> None:
        """Place the capsules on the tube polylines [m], the goal [m] and the tip [m]."""
        mj, m, d = self._mj, self.model, self.data
        quat = np.empty(4)
        for i in range(self.n):
            pts = self._resample(np.asarray(polylines[i], float)) if i < len(polylines) else \
                np.zeros((1, 3))
            nseg = len(pts) - 1
            for k in range(self.segments):
                gid, mid = self._cap_geom[i, k], self._cap_mocap[i, k]
                if k < nseg:
                    p0, p1 = pts[k], pts[k + 1]
                    v = p1 - p0
                    length = float(np.linalg.norm(v))
                    d.mocap_pos[mid] = 0.5 * (p0 + p1)
                    if length > 1e-12:
                        mj.mju_quatZ2Vec(quat, v / length)
                        d.mocap_quat[mid] = quat
                    m.geom_size[gid, 1] = max(0.5 * length, 1e-6)
                    m.geom_rgba[gid, 3] = self._alpha[i, k]
                else:  # unused: invisible and out of the way (no shadow)
                    m.geom_rgba[gid, 3] = 0.0
                    m.geom_size[gid, 1] = 1e-6
                    d.mocap_pos[mid] = self._parking
        d.mocap_pos[self._goal_mocap] = np.asarray(goal, float)
        m.geom_size[self._goal_zone, 0] = float(tolerance)
        d.mocap_pos[self._tip_mocap] = np.asarray(tip, float)
        mj.mj_kinematics(m, d)
        mj.mj_camlight(m, d)

    def frame(self, points, margin: float = 1.12) -> None:
        """Point the camera (same viewing direction) at the bounding box of ``points`` (N, 3)
        [m] and back it off until the box's bounding sphere, times ``margin``, fits the
        narrower of the two fields of view, so the whole robot is in the image."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = 0.5 * float(np.linalg.norm(hi - lo)) * float(margin)
        half_v = 0.5 * np.radians(float(self.model.cam_fovy[self._camera]))
        half_h = np.arctan(np.tan(half_v) * self.width / self.height)
        dist = max(radius, 1e-6) / np.sin(min(half_v, half_h))
        self.model.cam_pos[self._camera] = centre + dist * self._view_dir
        self._refresh()

    def _refresh(self) -> None:
        # body poses, then the camera and light poses derived from them
        self._mj.mj_kinematics(self.model, self.data)
        self._mj.mj_camlight(self.model, self.data)

    def show_scale_bar(self, start, direction, length: float = 0.01) -> np.ndarray:
        """Lay a black bar of ``length`` [m] on the floor from ``start`` (x, y [m]) along
        ``direction`` (x, y); returns its two end points [m] (2, 3)."""
        d = np.asarray(direction, dtype=float)[:2]
        d = d / np.linalg.norm(d)
        z = self._floor_z + 0.25 * self._bar_width
        p0 = np.r_[np.asarray(start, dtype=float)[:2], z]
        p1 = p0 + np.r_[d * length, 0.0]
        m, dat = self.model, self.data
        m.geom_size[self._bar_geom, 0] = 0.5 * length
        m.geom_rgba[self._bar_geom, 3] = 1.0
        dat.mocap_pos[self._bar_mocap] = 0.5 * (p0 + p1)
        angle = float(np.arctan2(d[1], d[0]))
        dat.mocap_quat[self._bar_mocap] = [np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)]
        self._refresh()
        return np.stack([p0, p1])

    @property
    def camera_right(self) -> np.ndarray:
        """The camera's image x axis in the world (3,) (e.g. to lay a scale bar across)."""
        self._refresh()
        return self.data.cam_xmat[self._camera].reshape(3, 3)[:, 0].copy()

    @property
    def view_direction(self) -> np.ndarray:
        """Unit vector (3,) from the camera's target towards the camera."""
        return self._view_dir.copy()

    @property
    def floor_z(self) -> float:
        """Height of the floor plane [m]."""
        return float(self._floor_z)

    def project(self, points) -> np.ndarray:
        """Pixel coordinates (N, 2) (column, row from the top left) of world points [m] in the
        "overview" camera's image (pinhole model of MuJoCo's camera: fovy vertical)."""
        self._refresh()
        pos = self.data.cam_xpos[self._camera]
        rot = self.data.cam_xmat[self._camera].reshape(3, 3)
        pc = (np.asarray(points, dtype=float).reshape(-1, 3) - pos) @ rot  # camera frame
        f = 0.5 * self.height / np.tan(0.5 * np.radians(float(self.model.cam_fovy[self._camera])))
        depth = -pc[:, 2]  # the camera looks along its -z
        u = 0.5 * self.width + f * pc[:, 0] / depth
        v = 0.5 * self.height - f * pc[:, 1] / depth
        return np.stack([u, v], axis=1)

    def render(self, render_mode: str):
        """A frame (H, W, 3) uint8 for "rgb_array"; None for "human" (window)."""
        if self._renderer is None:
            if render_mode == "human" and not gl.has_display():
                # GLFW aborts the process without a display; fail cleanly instead
                raise RuntimeError("render_mode='human' needs a display (DISPLAY is not set); "
                                   "use render_mode='rgb_array' (off-screen: EGL or OSMesa)")
            if render_mode == "rgb_array":
                gl.require_offscreen()
            from gymnasium.envs.mujoco.mujoco_rendering import MujocoRenderer

            self._renderer = MujocoRenderer(self.model, self.data, width=self.width,
                                            height=self.height, camera_name="overview")
        return self._renderer.render(render_mode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
