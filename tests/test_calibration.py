"""Calibration and validation against measured shapes (paper Section 5).

Registration, the stiffness-ratio invariance, file formats and their errors, and calibration on
synthetic experiments with known truth (solver- and MuJoCo-generated).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from calibration import (
    CalibrationError,
    ParameterBounds,
    StiffnessParameters,
    calibrate,
    calibrate_models,
    error_table,
    expected_bounds,
    noise_sigma_for_worst_case,
    paper_bounds,
    paper_configs,
    parameter_table,
    predict,
    report_markdown,
    synthetic_experiment,
    truth_from_metadata,
)
from calibration.measurements import (
    MeasurementError,
    PointSpec,
    check_measurements,
    load_measurements,
    measurement_set,
    parse_measurements,
    parse_point,
    save_measurements,
)
from calibration.registration import (
    RegistrationError,
    RigidTransform,
    euler_xyz,
    register_points,
    rotation_matrix,
)
from solver import ActuationError, Robot, equilibria, follow, presets, rotation_sweep, solve
from solver.units import DEG

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
#: the scripts run on this checkout's packages
SCRIPT_ENV = dict(os.environ, PYTHONPATH=os.pathsep.join(
    [str(ROOT)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])))


@pytest.fixture(scope="module")
def table2():
    return presets.get("table2")


def _random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q @ np.diag(np.sign(np.diag(r)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


# ---------------------------------------------------------------------------------------------
# Registration (Arun et al. 1987)
@pytest.mark.parametrize("planar", [False, True])
def test_registration_recovers_random_rigid_transform(planar):
    rng = np.random.default_rng(3)
    R = _random_rotation(rng)
    t = rng.normal(scale=0.3, size=3)
    p = rng.normal(scale=0.05, size=(16, 3))
    if planar:  # a checkerboard: H has a zero singular value, the reflection case of Arun
        p[:, 2] = 0.0
    T = register_points(p, p @ R.T + t)
    assert np.max(np.abs(T.rotation - R)) < 1e-12
    assert np.max(np.abs(T.translation - t)) < 1e-12
    assert T.rms < 1e-12
    assert np.linalg.det(T.rotation) == pytest.approx(1.0, abs=1e-12)


def test_registration_never_returns_a_reflection():
    rng = np.random.default_rng(4)
    p = rng.normal(size=(10, 3))
    mirrored = p * np.array([1.0, 1.0, -1.0])  # no proper rotation maps p onto it
    T = register_points(p, mirrored)
    assert np.linalg.det(T.rotation) == pytest.approx(1.0, abs=1e-12)
    # the best proper rotation of a point cloud onto its mirror image leaves a residual
    assert T.rms > 0.1


def test_registration_weights_and_noise():
    rng = np.random.default_rng(5)
    R, t = _random_rotation(rng), rng.normal(size=3)
    p = rng.normal(scale=0.05, size=(200, 3))
    q = p @ R.T + t + rng.normal(scale=1e-4, size=p.shape)
    T = register_points(p, q, weights=np.ones(200))
    assert np.linalg.norm(T.rotvec - RigidTransform(rotation=R, translation=t).rotvec) < 1e-3
    assert T.rms == pytest.approx(1e-4 * math.sqrt(3), rel=0.2)


@pytest.mark.parametrize("src, dst, match", [
    (np.zeros((2, 3)), np.zeros((2, 3)), "at least 3"),
    (np.zeros((4, 3)), np.zeros((5, 3)), "both be"),
    (np.outer(np.arange(5.0), [1.0, 2.0, 3.0]), np.zeros((5, 3)), "collinear"),
    (np.array([[0, 0, 0], [1, 0, 0], [0, 1, np.nan]]), np.zeros((3, 3)), "finite"),
])
def test_registration_errors(src, dst, match):
    with pytest.raises(RegistrationError, match=match):
        register_points(src, dst)


def test_rigid_transform_algebra():
    rng = np.random.default_rng(6)
    a = RigidTransform.from_rotvec(rng.normal(size=3), rng.normal(size=3))
    b = RigidTransform.from_rotvec(rng.normal(size=3), rng.normal(size=3))
    x = rng.normal(size=(5, 3))
    assert np.allclose(a.inverse().apply(a.apply(x)), x, atol=1e-13)
    assert np.allclose(a.compose(b).apply(x), a.apply(b.apply(x)), atol=1e-13)
    d = np.array([1e-3, -2e-3, 3e-3, 0.01, -0.02, 0.03])
    pert = a.perturbed(d)
    assert np.allclose(pert.rotation, a.rotation @ rotation_matrix(d[3:]), atol=1e-14)
    assert np.allclose(pert.translation, a.translation + d[:3], atol=1e-14)
    e = euler_xyz(rotation_matrix([0.0, 0.0, 0.3]))
    assert np.allclose(e, [0.0, 0.0, 0.3], atol=1e-14)
    with pytest.raises(ValueError, match="proper rotation"):
        RigidTransform(rotation=np.diag([1.0, 1.0, -1.0]), translation=np.zeros(3))


# ---------------------------------------------------------------------------------------------
# The shape depends on EI, GJ only through c = (nu_i, EI fractions)
def _tips(robot, beta, model="torsion"):
    out = []
    for x in (40.0, 160.0):
        r = solve(robot, [-x * DEG, 0.0], beta, model=model, guess=[0.0, 0.3 * x * DEG])
        assert r.success
        out.append(np.vstack([r.tube_tips, r.positions[len(r.s) // 2]]))
    return np.array(out)


@pytest.mark.parametrize("model", ["torsion", "transmission", "bending"])
def test_shape_depends_on_stiffness_only_through_the_dimensionless_parameters(table2, model):
    robot, beta = table2.robot, table2.beta("partial")
    ref = _tips(robot, beta, model)
    # (i) every E (hence every EI and GJ) scaled by one factor: same shapes
    scaled = Robot(tuple(t.with_(youngs_modulus=1.7 * t.youngs_modulus, poisson_ratio=t.poisson)
                         for t in robot.tubes))
    assert np.max(np.abs(_tips(scaled, beta, model) - ref)) < 1e-10
    # (ii) the same (c1, c2, c3) realised with other moduli: same shapes
    c = StiffnessParameters.from_robot(robot)
    other = Robot(tuple(t.with_(youngs_modulus=41e9 * (1 + 0.5 * i), poisson_ratio=t.poisson)
                        for i, t in enumerate(robot.tubes)))
    rebuilt = c.apply(other)
    assert np.allclose(rebuilt.bending_stiffness / rebuilt.bending_stiffness.sum(),
                       robot.bending_stiffness / robot.bending_stiffness.sum(), rtol=1e-14)
    assert np.max(np.abs(_tips(rebuilt, beta, model) - ref)) < 1e-10
    # (iii) and a change of c3 does change them
    c2 = StiffnessParameters.from_vector(c.vector() + [0.0, 0.0, 0.05], 2)
    assert np.max(np.abs(_tips(c2.apply(robot), beta, model) - ref)) > 1e-3


def test_parameters_roundtrip_and_validation(table2):
    robot = table2.robot
    c = StiffnessParameters.from_robot(robot)
    # Table 3 nominal values (the preset gives nu = 58 / (2 * 21.5) - 1 = 0.349)
    assert c.vector() == pytest.approx([0.349, 0.349, 0.287], abs=1e-3)
    v = np.array([0.45, 0.44, 0.34])
    p = StiffnessParameters.from_vector(v, 2)
    r2 = p.apply(robot)
    assert r2.tubes[0].youngs_modulus == robot.tubes[0].youngs_modulus  # E of tube 1 nominal
    assert StiffnessParameters.from_robot(r2).vector() == pytest.approx(v, abs=1e-14)
    three = presets.get("three_tube").robot
    c3 = StiffnessParameters.from_robot(three)
    assert StiffnessParameters.from_robot(c3.apply(three)).vector() == pytest.approx(
        c3.vector(), abs=1e-14)
    with pytest.raises(ValueError, match="sum to 1"):
        StiffnessParameters(poisson=(0.3, 0.3), fractions=(0.5, 0.6))
    with pytest.raises(ValueError, match="poisson"):
        StiffnessParameters(poisson=(0.3, 0.6), fractions=(0.5, 0.5))


def test_bounds(table2):
    b = expected_bounds(table2.robot)
    nominal = StiffnessParameters.from_robot(table2.robot).vector()
    assert b.contains(nominal)
    # worst-case propagation of E 41-75 GPa and +-0.001 inch: close to the paper's 0.143-0.431
    assert b.lower[2] == pytest.approx(0.126, abs=2e-3)
    assert b.upper[2] == pytest.approx(0.447, abs=2e-3)
    assert paper_bounds().lower == (0.30, 0.30, 0.143)
    assert expected_bounds(presets.get("three_tube").robot).n == 3
    with pytest.raises(CalibrationError, match="Poisson"):
        ParameterBounds(lower=(0.3, 0.3, 0.1), upper=(0.6, 0.5, 0.4))
    with pytest.raises(CalibrationError, match="lower < upper"):
        ParameterBounds(lower=(0.3, 0.3, 0.4), upper=(0.5, 0.5, 0.4))
    with pytest.raises(CalibrationError, match="sum"):
        ParameterBounds(lower=(0.3,) * 3 + (0.1, 0.1), upper=(0.5,) * 3 + (0.6, 0.5))


def test_noise_sigma_for_worst_case():
    s = noise_sigma_for_worst_case(2.2e-3, 78)
    assert 0.55e-3 < s < 0.75e-3
    rng = np.random.default_rng(0)
    worst = np.max(np.linalg.norm(rng.normal(scale=s, size=(4000, 78, 3)), axis=2), axis=1)
    assert np.median(worst) == pytest.approx(2.2e-3, rel=0.02)


# ---------------------------------------------------------------------------------------------
# Files
@pytest.fixture(scope="module")
def small_set(table2):
    cfg = paper_configs(angles_deg={"full": (0.0, 100.0, 200.0), "partial": (0.0, 120.0)})
    return synthetic_experiment(table2.robot, cfg, bounds=paper_bounds(), seed=7,
                                points=("tip:0", "tip:wire", "s:0.02", "s:-0.05"))


@pytest.mark.parametrize("suffix", [".json", ".csv"])
@pytest.mark.parametrize("units", [("mm", "deg"), ("m", "rad")])
def test_file_roundtrip(tmp_path, small_set, suffix, units):
    mset = small_set.measurements
    path = save_measurements(mset, tmp_path / f"m{suffix}", length_unit=units[0],
                             angle_unit=units[1])
    back = load_measurements(path)
    assert len(back.rows) == len(mset.rows)
    for a, b in zip(mset.rows, back.rows, strict=True):
        assert a.config == b.config
        assert np.allclose(a.rotations, b.rotations, atol=1e-12, rtol=0)
        assert np.allclose(a.translations, b.translations, atol=1e-12, rtol=0)
        for p, q in zip(a.points, b.points, strict=True):
            assert p.spec == q.spec
            assert np.allclose(p.position, q.position, atol=1e-10, rtol=0)
    assert np.allclose(back.registration.reference, mset.registration.reference, atol=1e-12)
    assert np.allclose(back.registration.camera, mset.registration.camera, atol=1e-10)
    if suffix == ".json":
        assert truth_from_metadata(back)[0].vector() == pytest.approx(
            small_set.parameters.vector(), abs=1e-12)


def test_example_files_parse(table2):
    for name in ("table2_synthetic.json", "table2_synthetic.csv", "table2_mujoco.json"):
        mset = load_measurements(EXAMPLES / name)
        check_measurements(mset, table2.robot)
        assert len(mset.rows) == 26 and mset.n_points == 78
        assert mset.registration is not None and len(mset.registration.reference) == 16
    a = load_measurements(EXAMPLES / "table2_synthetic.json")
    b = load_measurements(EXAMPLES / "table2_synthetic.csv")
    assert np.allclose([p.position for r in a.rows for p in r.points],
                       [p.position for r in b.rows for p in r.points], atol=1e-10)


def test_parse_point():
    assert parse_point("tip:1") == PointSpec(kind="tip", tube=1)
    assert parse_point("tip:wire") == PointSpec(kind="tip", tube="wire")
    assert parse_point("s:-0.05") == PointSpec(kind="s", s=-0.05)
    with pytest.raises(MeasurementError, match="tip:K"):
        parse_point("base")


_GOOD_ROW = {"config": "full", "rotations": [-20, 0], "translations": [-208.5, -93.5],
             "points": [{"tip": 0, "xyz": [1, 2, 3]}, {"s": -50, "xyz": [0, 0, -50]}]}


def _doc(**changes):
    d = {"format": "cannula-measurements/1", "units": {"length": "mm", "angle": "deg"},
         "rows": [_GOOD_ROW, json.loads(json.dumps(_GOOD_ROW))]}
    d.update(changes)
    return json.dumps(d)


def _row(**changes):
    r = json.loads(json.dumps(_GOOD_ROW))
    r.update(changes)
    return r


@pytest.mark.parametrize("text, match", [
    ("{", "not valid JSON"),
    (_doc(units=None) .replace('"units": null, ', ""), "rows\\[0\\]: no units"),
    (_doc(units={"length": "inch", "angle": "deg"}), "unknown length unit 'inch'"),
    (_doc(units={"angle": "deg"}), "missing length unit"),
    (_doc(format="other/2"), "format 'other/2' is not supported"),
    (_doc(rows=[]), "'rows' must be a non-empty list"),
    (_doc(rows=[_GOOD_ROW, _row(rotations=[-20, "x"])]), "rows\\[1\\].rotations\\[1\\]: expected "
     "a number"),
    (_doc(rows=[_row(points=[{"tip": 0, "xyz": [1, 2]}])]), "rows\\[0\\].points\\[0\\].xyz: "
     "expected 3 numbers"),
    (_doc(rows=[_row(points=[{"tip": 0, "s": 1, "xyz": [1, 2, 3]}])]), "exactly one of 'tip'"),
    (_doc(rows=[_row(points=[{"tip": 0}])]), "points\\[0\\]: missing field 'xyz'"),
    (_doc(rows=[_row(points=[])]), "rows\\[0\\].points: must be a non-empty list"),
    (_doc(rows=[_row(translations=None)]), "rows\\[0\\].translations: expected a list"),
    (_doc(rows=[_row(rotations=[0, 0, 0])]), "rows\\[0\\]: 3 rotations but 2 translations"),
    (_doc(rows=[_row(extra=1)]), "rows\\[0\\]: unknown field"),
    (_doc(rows=[_row(points=[{"tip": -1, "xyz": [1, 2, 3]}])]), "tube index must be >= 0"),
    (_doc(registration={"reference": [[0, 0, 0]], "camera": [[0, 0, 0], [1, 1, 1]]}),
     "1 reference but 2 camera"),
])
def test_json_errors(text, match):
    with pytest.raises(MeasurementError, match=match):
        parse_measurements(text, "json", "m.json")


_CSV_HEAD = ("row,config,rotation_0 [deg],rotation_1 [deg],translation_0 [mm],translation_1 [mm],"
             "point,tube,s [mm],x [mm],y [mm],z [mm]")
_CSV_LINE = "0,full,-20,0,-208.5,-93.5,tip,0,,1,2,3"


@pytest.mark.parametrize("text, match", [
    ("", "empty CSV"),
    (_CSV_HEAD.replace("x [mm]", "x") + "\n" + _CSV_LINE, "line 1 \\(header\\): column 'x' "
     "needs a length unit"),
    (_CSV_HEAD.replace("rotation_1 [deg]", "rotation_1") + "\n" + _CSV_LINE,
     "column 'rotation_1' needs a angle unit"),
    (_CSV_HEAD.replace("y [mm]", "y [furlong]") + "\n" + _CSV_LINE, "unknown length unit"),
    ("row,point,x [mm],y [mm],z [mm]\n0,tip,1,2,3", "need columns rotation_0"),
    (_CSV_HEAD.replace(",translation_1 [mm]", "") + "\n0,full,-20,0,-208.5,tip,0,,1,2,3",
     "missing column 'translation_1'"),
    (_CSV_HEAD.replace("config", "colour") + "\n" + _CSV_LINE, "unknown column 'colour'"),
    (_CSV_HEAD + "\n" + _CSV_LINE.replace(",2,3", ",two,3"), "line 2, column 'y': not a "
     "number: 'two'"),
    (_CSV_HEAD + "\n" + _CSV_LINE + "\n" + _CSV_LINE.replace("-20", "-40"),
     "line 3: row '0' was first given on line 2"),
    (_CSV_HEAD + "\n" + _CSV_LINE.replace("tip,0", "tip,"), "line 2, column 'tube'"),
    (_CSV_HEAD + "\n" + _CSV_LINE.replace("tip,0", "knee,0"), "line 2, column 'point': must be"),
    (_CSV_HEAD + "\n" + _CSV_LINE + ",99", "line 2: 13 fields, the header has 12"),
    (_CSV_HEAD + "\n" + _CSV_LINE.replace("-208.5", ""), "line 2, column 'translation_0': "
     "missing value"),
    (_CSV_HEAD + "\n,,,,,,reg,,,1,2,3", "'reg' point needs the column 'ref_x"),
    (_CSV_HEAD + "\n# only a comment\n", "no measurement lines"),
])
def test_csv_errors(text, match):
    with pytest.raises(MeasurementError, match=match):
        parse_measurements(text, "csv", "m.csv")


def test_load_errors(tmp_path):
    with pytest.raises(MeasurementError, match="no such measurement file"):
        load_measurements(tmp_path / "missing.json")
    (tmp_path / "m.txt").write_text("x")
    with pytest.raises(MeasurementError, match="unknown measurement file type"):
        load_measurements(tmp_path / "m.txt")


def _one_row_set(rot, tr, pts):
    return measurement_set([("a", rot, tr, pts)], source="m.json")


def test_actuation_and_point_checks(table2):
    robot = table2.robot
    beta = table2.beta("full")
    good = [(PointSpec(kind="tip", tube=0), [0, 0, 0])]
    check_measurements(_one_row_set([0, 0], beta, good), robot)
    with pytest.raises(ActuationError, match="m.json: rows\\[0\\]: translations\\[0\\]"):
        check_measurements(_one_row_set([0, 0], [0.01, -0.0935], good), robot)
    with pytest.raises(ActuationError, match="rows\\[0\\]: .*tube 0 tip"):
        check_measurements(_one_row_set([0, 0], [-0.25, -0.0935], good), robot)
    with pytest.raises(MeasurementError, match="rows\\[0\\], point 0 \\(tip:2\\): tip of tube 2"):
        check_measurements(_one_row_set([0, 0], beta, [(PointSpec(kind="tip", tube=2),
                                                        [0, 0, 0])]), robot)
    with pytest.raises(MeasurementError, match="no tube named 'needle'"):
        check_measurements(_one_row_set([0, 0], beta, [(PointSpec(kind="tip", tube="needle"),
                                                        [0, 0, 0])]), robot)
    with pytest.raises(MeasurementError, match="point 0 \\(s:120mm\\): arc length s = 120 mm "
                       "lies outside"):
        check_measurements(_one_row_set([0, 0], beta, [(PointSpec(kind="s", s=0.12),
                                                        [0, 0, 0])]), robot)
    with pytest.raises(MeasurementError, match="3 tubes but the robot has 2"):
        check_measurements(_one_row_set([0, 0, 0], [0, 0, 0], good), robot)
    # calibrate reports the same errors
    with pytest.raises(ActuationError, match="rows\\[0\\]"):
        calibrate(_one_row_set([0, 0], [0.01, -0.0935], good), robot)


def test_too_few_points_and_collinear(table2):
    robot, beta = table2.robot, table2.beta("full")
    rows = [("a", [-x * DEG, 0.0], beta, [(PointSpec(kind="tip", tube=0), [0.0, 0.0, 0.1 * k])])
            for k, x in enumerate((0.0, 40.0))]
    with pytest.raises(CalibrationError, match="too few measured points: 2 points give 6 "
                       "coordinates, fewer than the 9 free parameters"):
        calibrate(measurement_set(rows), robot, bounds=paper_bounds(), initial_frame=
                  RigidTransform.identity())
    rows = [("a", [-x * DEG, 0.0], beta, [(PointSpec(kind="tip", tube=0), [0.0, 0.0, 0.01 * k])])
            for k, x in enumerate(range(0, 100, 20))]
    with pytest.raises(CalibrationError, match="collinear"):
        calibrate(measurement_set(rows), robot, bounds=paper_bounds(),
                  initial_frame=RigidTransform.identity())
    with pytest.raises(CalibrationError, match="unknown parameter name"):
        calibrate(measurement_set(rows), robot, fixed=("c9",))
    with pytest.raises(CalibrationError, match="model must be one of"):
        calibrate(measurement_set(rows), robot, model="planar")


# ---------------------------------------------------------------------------------------------
# History: the followed branch, not whatever Newton finds
def test_prediction_follows_the_path_from_zero(table2):
    """Partial overlap, torsion model: at 200 deg two stable equilibria exist; the one reached
    from 0 deg is the untwisted-side branch (the fold is at ~206 deg). Visiting 240 deg first
    (order="file": the robot snaps on the way) and coming back to 200 deg lands on the other
    one. The prediction must reproduce each history, whatever the row order in the file."""
    robot, beta = table2.robot, table2.beta("partial")
    stable = [e for e in equilibria(robot, [-200 * DEG, 0.0], beta) if e.stable]
    assert len(stable) == 2
    fr = follow(robot, rotation_sweep(robot, 0, -np.array([0.0, 120.0, 200.0]) * DEG, beta))
    assert not fr.snaps
    tip = PointSpec(kind="tip", tube=0)
    rows = [("p", [-a * DEG, 0.0], beta, [(tip, [0.0, 0.0, 0.0])]) for a in (240.0, 200.0, 120.0)]
    mset = measurement_set(rows)
    by_angle = predict(mset, robot, order="angle")  # 0 -> 120 -> 200 -> 240
    assert np.allclose(by_angle.points[1], fr.states[2].tip_position, atol=1e-9)
    assert np.allclose(by_angle.points[2], fr.states[1].tip_position, atol=1e-9)
    by_file = predict(mset, robot, order="file")  # 0 -> 240 (snap) -> 200 -> 120
    other = max(stable, key=lambda e: np.linalg.norm(e.tip_position - fr.states[2].tip_position))
    assert np.allclose(by_file.points[1], other.tip_position, atol=1e-7)
    assert np.linalg.norm(by_file.points[1] - by_angle.points[1]) > 0.05


# ---------------------------------------------------------------------------------------------
# Calibration on synthetic experiments (truth from the torsion model, Section 5.2 actuations)
def test_noise_free_recovery(table2):
    """Exact data from the solver's own torsion model: the true parameters are a zero-residual
    minimiser. The data and the model are the same discretised function (the grid depends on
    the translations and precurvatures only), so the parameter error is the solve tolerance
    (1e-12 rad, ~1e-13 m in position) divided by the smallest Jacobian singular value (~1e-2
    m per unit of c2) plus the least-squares stopping tolerance: ~1e-10. 1e-7 leaves margin."""
    exp = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=11, noise_sigma=0.0,
                               points=("tip:0", "tip:1", "s:0.03", "s:-0.05"))
    res = calibrate(exp.measurements, table2.robot, model="torsion", bounds=paper_bounds())
    assert res.success
    assert np.max(np.abs(res.fitted.vector() - exp.parameters.vector())) < 1e-7
    assert np.max(np.abs(res.frame.translation - exp.frame.translation)) < 1e-9
    assert np.max(np.abs(res.frame.rotation - exp.frame.rotation)) < 1e-8
    assert res.tip_after.max < 1e-9
    # the registration error (0.5 mm, Euler (0.9, 0.3, 4.0) deg) is what the frame undoes
    dt, eul = res.frame_change
    assert dt == pytest.approx(0.5e-3, abs=1e-9)
    assert np.abs(eul) / DEG == pytest.approx([0.9, 0.3, 4.0], abs=0.1)
    assert res.tip_before.mean > 1e-3


@pytest.fixture(scope="module")
def noisy(table2):
    exp = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=1)
    res = calibrate_models(exp.measurements, table2.robot, bounds=paper_bounds())
    return exp, res


def test_noisy_recovery_within_covariance_tolerance(noisy):
    """2.2 mm worst-case noise (sigma = 0.65 mm per coordinate over the 78 points). Tolerance
    from the least-squares covariance: each parameter within 3 standard errors and the joint
    Mahalanobis distance of (c1, c2, c3) below the chi^2_3 99.9 % quantile (16.3); the slow
    test test_covariance_coverage checks that these standard errors are honest."""
    exp, results = noisy
    res = results["torsion"]
    assert res.success
    true = exp.parameters.vector()
    err = res.fitted.vector() - true
    std = np.array([p.std for p in res.parameters])
    assert np.all(np.abs(err) < 3 * std), (err, std)
    cov = res.covariance[:3, :3]
    assert float(err @ np.linalg.solve(cov, err)) < chi2(3).ppf(0.999)
    # the standard errors are informative: c3 to ~0.005, the Poisson ratios to ~0.03-0.06
    assert std[2] < 0.01 and std[0] < 0.05 and std[1] < 0.1
    # noise estimate from the residuals, and the base frame
    assert res.sigma == pytest.approx(exp.noise_sigma, rel=0.2)
    dframe = np.concatenate([res.frame.translation - exp.frame.translation,
                             (exp.frame.inverse().compose(res.frame)).rotvec])
    assert np.all(np.abs(dframe) < 4 * res.frame_std + 1e-12)
    # tip errors after calibration are at the noise level (mean of a chi_3 of sigma: 1.6 sigma)
    assert res.tip_after.mean < 2.0 * exp.noise_sigma
    assert res.tip_before.mean > 2 * res.tip_after.mean


def test_torsion_beats_transmission_beats_bending(noisy):
    """Table 5 on synthetic data: the model that generated the data wins after calibration."""
    _, r = noisy
    assert r["torsion"].tip_after.mean < r["transmission"].tip_after.mean
    assert r["transmission"].tip_after.mean < r["bending"].tip_after.mean
    assert r["torsion"].tip_after.max < r["transmission"].tip_after.max
    # and before calibration too (Table 4)
    assert r["torsion"].tip_before.mean < r["transmission"].tip_before.mean
    assert r["transmission"].tip_before.mean < r["bending"].tip_before.mean
    # the Poisson ratios have no effect without torsion: held, reported as such
    assert [p.fitted for p in r["bending"].parameters] == [False, False, True]
    assert r["bending"].parameter("c1").note == "no effect in this model"


def test_tables(noisy):
    exp, r = noisy
    t3 = parameter_table(r, exp.parameters, paper=True)
    assert "| c3 |" in t3 and "Paper (Table 3)" in t3 and "no effect in this model" in t3
    t5 = error_table(r, "after", paper=True)
    assert "Model of Section 4 (torsion)" in t5 and "2.5 / 7.1" in t5
    md = report_markdown(r, exp.measurements, truth=(exp.parameters, exp.frame))
    assert "(Table 4)" in md and "(Table 5)" in md and "Base frame" in md


def test_mujoco_example_file(table2):
    """The shipped example generated by the MuJoCo rod model (its own discretisation, h = 2.5
    mm, with gravity along -y; scripts/calibrate.py --synthesize ... --source mujoco), fitted
    with gravity modelled. Its noise-free bias is ~0.01 standard errors
    (test_mujoco_gravity_bias_is_below_one_standard_error); what remains is this file's one
    noise draw (c1 lands 1.8 standard errors off), so allow 3 standard errors plus 0.02."""
    mset = load_measurements(EXAMPLES / "table2_mujoco.json")
    true_c, true_frame = truth_from_metadata(mset)
    g = tuple(mset.metadata["synthetic"]["gravity_m_s2"])
    res = calibrate(mset, table2.robot, model="torsion", bounds=paper_bounds(), gravity=g)
    err = res.fitted.vector() - true_c.vector()
    std = np.array([p.std for p in res.parameters])
    assert np.all(np.abs(err) < 3 * std + 0.02), (err, std)
    assert abs(err[2]) < 0.01
    assert res.tip_after.mean < 1.5e-3
    assert np.linalg.norm(res.frame.translation - true_frame.translation) < 1e-3


def test_script_help_and_bad_input(tmp_path):
    script = ROOT / "scripts" / "calibrate.py"
    h = subprocess.run([sys.executable, str(script), "--help"], capture_output=True, text=True,
                       timeout=120, env=SCRIPT_ENV)
    assert h.returncode == 0 and "--measurements" in h.stdout and "--synthesize" in h.stdout
    bad = tmp_path / "bad.csv"
    bad.write_text(_CSV_HEAD.replace("z [mm]", "z") + "\n" + _CSV_LINE + "\n")
    r = subprocess.run([sys.executable, str(script), "--measurements", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120,
                       env=SCRIPT_ENV)
    assert r.returncode == 2
    assert "column 'z' needs a length unit" in r.stderr


# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_script_report(tmp_path):
    script = ROOT / "scripts" / "calibrate.py"
    out = tmp_path / "rep"
    r = subprocess.run([sys.executable, str(script), "--measurements",
                        str(EXAMPLES / "table2_synthetic.csv"), "--model", "all", "--out",
                        str(out)], capture_output=True, text=True, timeout=900, env=SCRIPT_ENV)
    assert r.returncode == 0, r.stderr
    assert "evaluation" in r.stdout  # progress output
    for f in ("report.md", "report.html", "shapes.png", "tip_errors.png", "results.json"):
        assert (out / f).is_file()
    nums = json.loads((out / "results.json").read_text())
    assert nums["torsion"]["tip_after_mm"]["mean"] < nums["transmission"]["tip_after_mm"]["mean"]


@pytest.mark.slow
def test_covariance_coverage(table2):
    """Monte Carlo over noise draws (same truth): the normalised errors (estimate - truth) /
    standard error have RMS ~1 if the covariance-based tolerances are honest."""
    z = []
    for seed in range(8):
        exp = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=1,
                                   parameters=StiffnessParameters.from_vector([0.42, 0.40, 0.30],
                                                                              2))
        # same truth and frame, new noise
        rng = np.random.default_rng(100 + seed)
        rows = []
        for row in exp.measurements.rows:
            rows.append((row.config, row.rotations, row.translations,
                         [(p.spec, p.position + rng.normal(scale=exp.noise_sigma, size=3))
                          for p in row.points]))
        mset = measurement_set(rows, registration=exp.measurements.registration)
        res = calibrate(mset, table2.robot, model="torsion", bounds=paper_bounds())
        std = np.array([p.std for p in res.parameters])
        z.append((res.fitted.vector() - exp.parameters.vector()) / std)
    rms = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all((rms > 0.4) & (rms < 1.8)), rms


@pytest.mark.slow
def test_mujoco_live_experiment(table2):
    """Generate the MuJoCo experiment now (models.build, no gravity) and calibrate all three
    models: recovery within the tolerance of test_mujoco_example_file and the Table 5
    ranking."""
    pytest.importorskip("mujoco")
    from calibration.mujoco_source import MujocoSource

    exp = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=5, source=MujocoSource())
    r = calibrate_models(exp.measurements, table2.robot, bounds=paper_bounds())
    t = r["torsion"]
    err = t.fitted.vector() - exp.parameters.vector()
    std = np.array([p.std for p in t.parameters])
    assert np.all(np.abs(err) < 3 * std + 0.02), (err, std)
    assert t.tip_after.mean < r["transmission"].tip_after.mean < r["bending"].tip_after.mean


@pytest.mark.slow
def test_initial_guess_robustness(noisy, table2):
    """Section 5.4: the fit converges to the same values from initial guesses within +-5 % of
    the optimum (here: of every parameter, all sign combinations of two extreme corners)."""
    exp, results = noisy
    best = results["torsion"].fitted.vector()
    for sign in (1.0, -1.0):
        start = StiffnessParameters.from_vector(best * (1 + sign * 0.05 * np.array([1, -1, 1])),
                                                2)
        res = calibrate(exp.measurements, table2.robot, model="torsion", bounds=paper_bounds(),
                        initial=start)
        std = np.array([p.std for p in res.parameters])
        assert np.all(np.abs(res.fitted.vector() - best) < 0.01 * std)


# ---------------------------------------------------------------------------------------------
G1 = (0.0, -9.81, 0.0)


def test_gravity_is_modelled_exactly(table2):
    """Exact data of the loaded solver (the tubes' weight, 1 g along -y): the fit with gravity
    modelled recovers the truth to the solver's tolerance; without, the weight biases it (the
    ~0.1-0.3 mm sag is absorbed by the stiffness parameters)."""
    from calibration.synthetic import SolverSource

    cfg = paper_configs(angles_deg={"full": (0.0, 80.0, 160.0, 240.0), "partial": (0.0, 120.0)})
    exp = synthetic_experiment(table2.robot, cfg, bounds=paper_bounds(), seed=3,
                               noise_sigma=0.0, source=SolverSource(gravity=G1))
    assert exp.measurements.metadata["synthetic"]["gravity_m_s2"] == list(G1)
    with_g = calibrate(exp.measurements, table2.robot, model="torsion", bounds=paper_bounds(),
                       gravity=G1)
    # Newton tolerance 1e-12 rad on the solves: parameters to ~1e-10, tips to ~1e-12 m
    np.testing.assert_allclose(with_g.fitted.vector(), exp.parameters.vector(), atol=1e-8)
    assert with_g.tip_after.mean < 1e-9
    without = calibrate(exp.measurements, table2.robot, model="torsion", bounds=paper_bounds())
    assert np.max(np.abs(without.fitted.vector() - exp.parameters.vector())) > 1e-3
    assert without.tip_after.mean > 5e-6
    pred = predict(exp.measurements, with_g.fitted.apply(table2.robot), frame=with_g.frame,
                   gravity=G1)
    np.testing.assert_allclose(pred.points, with_g.predicted, atol=1e-9)


def test_gravity_arguments_are_checked(small_set, table2):
    mset = small_set.measurements
    with pytest.raises(CalibrationError, match="gravity"):
        calibrate(mset, table2.robot, model="torsion", gravity=(0.0, 1.0))
    with pytest.raises(CalibrationError, match="torsion model only"):
        calibrate(mset, table2.robot, model="bending", gravity=G1)


@pytest.mark.slow
def test_mujoco_gravity_bias_is_below_one_standard_error(table2):
    """MuJoCo data with gravity (1 g along -y), exact (no noise): the bias of the fit with
    gravity modelled against the standard errors of the same experiment with the paper's noise
    (2.2 mm worst case). Measured: 0.01 standard errors with gravity modelled, up to 0.15
    without (the MuJoCo rod's own discretisation error is what remains)."""
    pytest.importorskip("mujoco")
    from calibration.mujoco_source import MujocoSource
    from calibration.synthetic import SolverSource

    noisy = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=5,
                                 source=SolverSource(gravity=G1))
    std = np.array([p.std for p in calibrate(noisy.measurements, table2.robot, model="torsion",
                                             bounds=paper_bounds(), gravity=G1).parameters])
    exact = synthetic_experiment(table2.robot, bounds=paper_bounds(), seed=5, noise_sigma=0.0,
                                 source=MujocoSource(gravity=G1))
    res = calibrate(exact.measurements, table2.robot, model="torsion", bounds=paper_bounds(),
                    gravity=G1)
    bias = res.fitted.vector() - exact.parameters.vector()
    assert np.all(np.abs(bias) < 0.2 * std), bias / std
