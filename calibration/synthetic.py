"""Synthetic calibration experiments with known truth (paper Section 5.2-5.3 layout).

The truth comes from a *points source*: the solver (:class:`SolverSource`, any of its models) or
any other physics that maps a robot and its actuation paths to robot-frame points, such as the
MuJoCo rod model (:class:`calibration.mujoco_source.MujocoSource`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import chi

from solver import Loads, Robot, follow, presets
from solver.units import DEG

from .fit import state_points
from .measurements import (
    MeasuredPoint,
    Measurement,
    MeasurementSet,
    PointSpec,
    RegistrationPoints,
    parse_point,
    resolve_tube,
)
from .parameters import (
    PAPER_FRAME_CHANGE,
    PAPER_INPUT_ANGLES_DEG,
    CalibrationError,
    ParameterBounds,
    StiffnessParameters,
    expected_bounds,
    parameter_names,
)
from .registration import RigidTransform, euler_xyz


# ---------------------------------------------------------------------------------------------
def paper_configs(robot_translations: Mapping[str, ArrayLike] | None = None,
                  angles_deg: Mapping[str, Sequence[float]] | None = None
                  ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Section 5.2 actuations: ``{config: (translations (n,), rotations (K, n))}``.

    Default: the ``table2`` preset's "full" and "partial" translations with the input angles
    :data:`PAPER_INPUT_ANGLES_DEG` (rotations ``[-x, 0]``: the wire is rotated).
    """
    if robot_translations is None:
        p = presets.get("table2")
        robot_translations = {k: p.beta(k) for k in ("full", "partial")}
    angles_deg = angles_deg or PAPER_INPUT_ANGLES_DEG
    out = {}
    for name, beta in robot_translations.items():
        b = np.asarray(beta, dtype=float)
        ang = np.asarray(angles_deg[name], dtype=float) * DEG
        rot = np.zeros((ang.size, b.size))
        rot[:, 0] = -ang
        out[name] = (b, rot)
    return out


def noise_sigma_for_worst_case(worst_case: float, n_points: int, probability: float = 0.5
                               ) -> float:
    """Per-coordinate sigma [m] of isotropic Gaussian noise whose largest error over ``n_points``
    3D points stays below ``worst_case`` [m] with the given probability (default: the median of
    the largest error is ``worst_case``): ``sigma = worst / chi_3^-1(p^(1/n))``."""
    if not (worst_case >= 0 and n_points >= 1 and 0 < probability < 1):
        raise ValueError("need worst_case >= 0, n_points >= 1 and 0 < probability < 1")
    return float(worst_case / chi(3).ppf(probability ** (1.0 / n_points)))


#: Robot-frame points of every row: ``{config: [points (P, 3) [m], one per row]}``.
RowPoints = dict[str, list[NDArray[np.float64]]]
#: Actuation paths: ``{config: (translations (n,) [m], rotations (K, n) [rad])}``.
Configs = Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64]]]


class PointsSource(Protocol):
    """Physics that generates the exact points of a synthetic experiment.

    ``name`` goes into the experiment's metadata with :meth:`metadata`; calling it with the true
    robot, the configurations and the point specifications returns every row's robot-frame
    points, each configuration followed from the aligned rotations alpha = 0 (rows in increasing
    ``max |alpha|``), so that the truth is on the branch a physical robot would be on.
    """

    @property
    def name(self) -> str:
        """Short name of the physics ("solver", "mujoco")."""
        ...

    def metadata(self) -> dict[str, Any]:
        """JSON-serialisable description of the source (model, resolution, loads)."""
        ...

    def __call__(self, robot: Robot, configs: Configs, specs: Sequence[PointSpec],
                 progress: Callable[[str], None] | None) -> RowPoints:
        ...


@dataclass(frozen=True, kw_only=True)
class SolverSource:
    """The solver as the truth: :func:`solver.follow` with ``model`` at tolerance ``tol`` [rad].

    Parameters
    ----------
    model : {"bending", "transmission", "torsion"}
        Default "torsion" (the model of Section 4).
    tol : float
        Newton tolerance [rad], > 0. Default 1e-12.
    gravity : tuple of 3 floats or None
        Gravitational acceleration in the robot frame [m/s^2]: the tubes' weight, with the
        loaded statics of :class:`solver.Loads` (torsion model only). None: no gravity.
    """

    model: str = "torsion"
    tol: float = 1e-12
    gravity: tuple[float, float, float] | None = None
    name: str = "solver"

    def __post_init__(self) -> None:
        if self.gravity is not None:
            object.__setattr__(self, "gravity", Loads(gravity=self.gravity).gravity)
            if self.model != "torsion":
                raise ValueError(f"gravity needs model='torsion', got {self.model!r}")

    def metadata(self) -> dict[str, Any]:
        return {"model": self.model,
                "gravity_m_s2": None if self.gravity is None else list(self.gravity)}

    def __call__(self, robot: Robot, configs: Configs, specs: Sequence[PointSpec],
                 progress: Callable[[str], None] | None) -> RowPoints:
        out: RowPoints = {}
        for name, (beta, rot) in configs.items():
            order = np.argsort(np.max(np.abs(rot), axis=1), kind="stable")
            path_rot = np.vstack([np.zeros(robot.n), rot[order]])
            fr = follow(robot, (path_rot, np.tile(beta, (len(path_rot), 1))), model=self.model,
                        tol=self.tol, loads=None if self.gravity is None
                        else Loads(gravity=self.gravity))
            if not fr.success:
                raise CalibrationError(f"synthetic truth: {name}: {fr.message}")
            tubes = np.array([resolve_tube(robot, s.tube, name)  # type: ignore[arg-type]
                              if s.kind == "tip" else -1 for s in specs])
            arcs = np.array([np.nan if s.kind == "tip" else float(s.s) for s in specs])  # type: ignore[arg-type]
            got = {int(k): state_points(fr.states[j + 1], tubes, arcs)
                   for j, k in enumerate(order)}
            out[name] = [got[k] for k in range(len(rot))]
            if progress is not None:
                progress(f"[solver] {name}: {len(rot)} actuations followed")
        return out


@dataclass(frozen=True, kw_only=True, eq=False)
class SyntheticExperiment:
    """A synthetic measurement set and its truth.

    Attributes
    ----------
    measurements : MeasurementSet
    parameters : StiffnessParameters
        True parameters.
    frame : RigidTransform
        True camera <- robot transform.
    registration_error : RigidTransform
        Error of the registration target's assumed placement (actual = error o assumed).
    noise_sigma : float
        Per-coordinate measurement noise [m].
    exact : (P, 3) ndarray
        Noise-free camera-frame points [m].
    source : str
        The points source's name ("solver", "mujoco").
    """

    measurements: MeasurementSet
    parameters: StiffnessParameters
    frame: RigidTransform
    registration_error: RigidTransform
    noise_sigma: float
    exact: NDArray[np.float64]
    source: str


def synthetic_experiment(robot: Robot, configs: Mapping[str, tuple[ArrayLike, ArrayLike]]
                         | None = None, *, parameters: StiffnessParameters | None = None,
                         bounds: ParameterBounds | None = None, frame: RigidTransform | None = None,
                         registration_error: RigidTransform | None = None,
                         worst_case_noise: float = 2.2e-3, noise_sigma: float | None = None,
                         points: Sequence[str | PointSpec] = ("tip:0", "tip:1", "s:-0.05"),
                         registration_points: int = 16, seed: int = 0,
                         source: PointsSource | None = None,
                         progress: Callable[[str], None] | None = None) -> SyntheticExperiment:
    """A synthetic stereo-camera experiment with known truth (paper Section 5.2-5.3 layout).

    The true robot is ``parameters.apply(robot)``; ``source`` computes its exact points, each
    configuration followed from alpha = 0. Points are mapped to the camera by ``frame`` and get
    isotropic Gaussian noise. Registration points: a 4 x 4 checkerboard of 15 mm squares 30 mm
    behind the exit, whose actual placement differs from the assumed one by
    ``registration_error`` (default the paper's frame change, 0.5 mm and X-Y-Z Euler angles
    (0.9, 0.3, 4.0) deg), measured with the same noise.

    Parameters
    ----------
    robot : Robot
        Nominal robot.
    configs : mapping, optional
        ``{name: (translations (n,) [m], rotations (K, n) [rad])}``; default
        :func:`paper_configs` (needs the Table 2 pair).
    parameters : StiffnessParameters, optional
        True parameters; default drawn uniformly from the middle 60 % of each range of
        ``bounds`` (default :func:`calibration.expected_bounds`).
    frame : RigidTransform, optional
        True camera <- robot transform; default a seeded random rotation with the robot about
        0.4 m in front of the camera.
    worst_case_noise : float
        Worst-case measurement error [m] (the paper's 2.2 mm); the per-coordinate sigma is
        :func:`noise_sigma_for_worst_case` over all measured points, unless ``noise_sigma`` [m]
        is given (0 gives exact data).
    points : sequence of str or PointSpec
        Points measured in every row (``"tip:K"``, ``"s:VALUE"`` [m]); default both tips and a
        marker on the straight part 50 mm behind the exit (the point nearest the base).
    registration_points : int
        Checkerboard corners (0: no registration points); a square grid of this many.
    seed : int
    source : PointsSource, optional
        The physics of the truth: default :class:`SolverSource` (torsion model);
        :class:`calibration.mujoco_source.MujocoSource` for the MuJoCo rod model.
    progress : callable, optional

    Returns
    -------
    SyntheticExperiment
    """
    src: PointsSource = source if source is not None else SolverSource()
    rng = np.random.default_rng(seed)
    if configs is None:
        configs = paper_configs()
    cfgs = {k: (np.asarray(b, float).reshape(-1), np.atleast_2d(np.asarray(r, float)))
            for k, (b, r) in configs.items()}
    specs = [parse_point(p) if isinstance(p, str) else p for p in points]
    if parameters is None:
        bnd = bounds or expected_bounds(robot)
        lo, hi = np.array(bnd.lower), np.array(bnd.upper)
        v = lo + (0.2 + 0.6 * rng.random(lo.size)) * (hi - lo)
        parameters = StiffnessParameters.from_vector(v, robot.n)
    true_robot = parameters.apply(robot)
    if frame is None:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        frame = RigidTransform.from_rotvec(axis * rng.uniform(0.5, 2.5),
                                           rng.normal(scale=0.05, size=3) + (0.0, 0.0, 0.4))
    if registration_error is None:
        tdir = rng.normal(size=3)
        tdir /= np.linalg.norm(tdir)
        registration_error = RigidTransform(
            rotation=Rotation.from_euler("XYZ", PAPER_FRAME_CHANGE[1]).as_matrix(),
            translation=PAPER_FRAME_CHANGE[0] * tdir)
    rows_robot = src(true_robot, cfgs, specs, progress)
    n_pts = sum(len(v) * len(specs) for v in rows_robot.values())
    sigma = (noise_sigma_for_worst_case(worst_case_noise, n_pts) if noise_sigma is None
             else float(noise_sigma))
    rows: list[Measurement] = []
    exact = []
    for name, (beta, rot) in cfgs.items():
        for k in range(len(rot)):
            cam = frame.apply(rows_robot[name][k])
            exact.append(cam)
            meas = cam + rng.normal(scale=sigma, size=cam.shape) if sigma > 0 else cam
            rows.append(Measurement(
                rotations=rot[k], translations=beta, config=name, where=f"rows[{len(rows)}]",
                points=tuple(MeasuredPoint(spec=s, position=meas[j])
                             for j, s in enumerate(specs))))
    reg = None
    if registration_points:
        m = int(round(math.sqrt(registration_points)))
        g = (np.arange(m) - 0.5 * (m - 1)) * 15e-3
        gx, gy = np.meshgrid(g, g)
        ref = np.column_stack([gx.ravel(), gy.ravel(), np.full(m * m, -0.03)])
        cam = frame.apply(registration_error.apply(ref))
        if sigma > 0:
            cam = cam + rng.normal(scale=sigma, size=cam.shape)
        reg = RegistrationPoints(reference=ref, camera=cam)
    described = dict(src.metadata())
    meta = {
        "synthetic": {
            "source": src.name, "model": described.pop("model", src.name),
            "seed": seed, "noise_sigma_mm": sigma * 1e3,
            "worst_case_noise_mm": worst_case_noise * 1e3, **described,
            "true_parameters": parameters.as_dict(),
            "true_frame": {"rotvec_rad": [float(v) for v in frame.rotvec],
                           "translation_mm": [float(v) * 1e3 for v in frame.translation]},
            "registration_error": {
                "translation_mm": [float(v) * 1e3 for v in registration_error.translation],
                "euler_xyz_deg": [float(v) / DEG for v in euler_xyz(registration_error.rotation)]},
        }
    }
    mset = MeasurementSet(
        rows=tuple(rows), registration=reg, source="synthetic",
        description=f"synthetic experiment ({src.name}), noise sigma {sigma * 1e3:.3f} mm per "
        "coordinate", metadata=meta)
    return SyntheticExperiment(measurements=mset, parameters=parameters, frame=frame,
                               registration_error=registration_error, noise_sigma=sigma,
                               exact=np.vstack(exact), source=src.name)


def truth_from_metadata(mset: MeasurementSet) -> tuple[StiffnessParameters, RigidTransform] | None:
    """The true parameters and frame recorded by :func:`synthetic_experiment` (or None)."""
    syn = mset.metadata.get("synthetic") if isinstance(mset.metadata, Mapping) else None
    if not isinstance(syn, Mapping):
        return None
    try:
        tp = syn["true_parameters"]
        n = mset.n_tubes
        v = [float(tp[nm]) for nm in parameter_names(n)]
        fr = syn["true_frame"]
        frame = RigidTransform.from_rotvec(fr["rotvec_rad"],
                                           np.asarray(fr["translation_mm"], float) * 1e-3)
        return StiffnessParameters.from_vector(v, n), frame
    except (KeyError, TypeError, ValueError):
        return None

