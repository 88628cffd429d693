"""The report's renders, loads, dynamics and workspace sections (workbench.report): each runs in
quick mode into a temporary folder, writes non-empty figures with captions, and its checks are
real comparisons (a wrong value injected into the computation makes the check fail).

The default run keeps one cheap real check per section (workspace on the three-tube robot,
loads solver-only, the renderer's acne and framing, the snap metrics on a synthetic signal);
the full quick sections with MuJoCo are marked slow.
"""

from __future__ import annotations

import math
import os
import types
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; set before mujoco is imported

from solver import presets  # noqa: E402
from workbench.report.core import ReportContext, SectionResult  # noqa: E402


def _ctx(tmp_path: Path, preset: str = "table1", backend: str | None = None,
         cable_python: str | None = None) -> ReportContext:
    return ReportContext(out=tmp_path, preset=presets.get(preset), robot_name=preset,
                         quick=True, backend=backend, cable_python=cable_python)


def _figures_written(res: SectionResult, out: Path) -> None:
    assert res.figures, res.key
    for f in res.figures:
        path = out / f.file
        assert path.exists() and path.stat().st_size > 1000, f.file
        assert f.caption.strip()
    for t in res.tables:
        for row in t.rows:
            assert len(row) == len(t.header)


def _check(res: SectionResult, words: str):
    hits = [c for c in res.checks if words in c.name]
    assert len(hits) == 1, [c.name for c in res.checks]
    return hits[0]


# ---- workspace -------------------------------------------------------------------------------
def test_workspace_section_three_tube(tmp_path):
    from workbench.report import workspace

    res = workspace.section(_ctx(tmp_path, "three_tube"))
    _figures_written(res, tmp_path)
    assert res.key == "workspace" and res.passed, [(c.name, c.value) for c in res.checks]
    assert res.numbers["solved"] >= 100
    # a tip cloud of a 3-tube robot spans tens of millimetres in every direction
    assert min(res.numbers["extent_mm"]) > 10.0


def test_workspace_samples_are_valid_actuations():
    from solver import validate_actuation
    from workbench.report import workspace

    ctx = _ctx(Path("."), "table1")
    rot, tr = workspace.sample_actuations(ctx, 50, np.random.default_rng(0))
    assert rot.shape == tr.shape == (50, 2)
    for a, b in zip(rot, tr, strict=True):
        validate_actuation(ctx.preset.robot, a, b)
    assert np.ptp(tr[:, 0]) > 0.01  # the single translation set is widened by retraction


def test_workspace_check_sees_a_wrong_single_solve(tmp_path, monkeypatch):
    """A single solve whose tip is 2 um off fails the batch-vs-solve check."""
    from workbench.report import workspace

    real = workspace.solve

    def shifted(*a, **k):
        r = real(*a, **k)
        return types.SimpleNamespace(tip_position=r.tip_position + np.array([2e-6, 0.0, 0.0]))

    monkeypatch.setattr(workspace, "solve", shifted)
    res = workspace.section(_ctx(tmp_path, "three_tube"))
    assert not _check(res, "solve_batch vs solve").passed


# ---- loads -----------------------------------------------------------------------------------
def test_loads_section_solver_only(tmp_path):
    from workbench.report import loads

    res = loads.section(_ctx(tmp_path, "table1", backend=None))
    _figures_written(res, tmp_path)
    assert "MuJoCo is off" in res.text
    assert [c.name for c in res.checks] == [_check(res, "symmetric").name]
    assert res.passed
    # the largest force deflects the tip by 10 % of the exposed length (secant-sized)
    defl = res.numbers["solver_deflection_mm"][-1]
    assert defl == pytest.approx(0.1 * res.numbers["exposed_length_mm"], rel=0.02)


def test_loads_symmetry_check_sees_a_wrong_compliance(tmp_path, monkeypatch):
    from workbench.report import loads

    real = loads.jacobian

    def skewed(r):
        j = real(r)
        C = j.compliance.copy()
        C[0, 1] += 1e-3 * np.abs(C).max()
        return types.SimpleNamespace(compliance=C, actuation=j.actuation)

    monkeypatch.setattr(loads, "jacobian", skewed)
    res = loads.section(_ctx(tmp_path, "table1", backend=None))
    assert not _check(res, "symmetric").passed


def test_load_rows_robot_spec_round_trip():
    """A bundled preset goes by name, a constant-curvature robot file as a dict, a callable
    precurvature not at all."""
    from solver.presets import from_dict
    from workbench.report import load_rows

    assert load_rows.robot_spec(presets.get("table2")) == {"preset": "table2"}
    p = presets.get("three_tube")
    other = presets.Preset(name="mine", robot=p.robot, description="",
                           translations=p.translations)
    spec = load_rows.robot_spec(other)
    back = from_dict(spec).robot
    for a, b in zip(back.tubes, p.robot.tubes, strict=True):  # the same mechanics
        assert (a.bending_stiffness, a.torsional_stiffness, a.length, a.density) == \
            pytest.approx((b.bending_stiffness, b.torsional_stiffness, b.length, b.density),
                          rel=1e-12)
        np.testing.assert_allclose(a.constant_precurvature, b.constant_precurvature, rtol=1e-12)
    assert load_rows.robot_spec(presets.get("s_curve")) is None


@pytest.mark.slow
def test_loads_section_with_mujoco(tmp_path, monkeypatch):
    """Quick section with the flex model (and the cable model when .venv317 exists); a model
    tip 0.1 mm off fails the flex check."""
    import models
    from workbench.report import load_rows, loads

    if "flex" not in models.available_backends():
        pytest.skip("needs MuJoCo >= 4")
    venv317 = Path(__file__).resolve().parents[1] / ".venv317" / "bin" / "python"
    cable = str(venv317) if venv317.exists() else None  # the section says so without it
    res = loads.section(_ctx(tmp_path, "three_tube", backend="flex", cable_python=cable))
    _figures_written(res, tmp_path)
    flex = _check(res, "flex vs loaded solver")
    assert flex.passed, flex.value
    real = load_rows.compute

    def shifted(spec):
        out = real(spec)
        for r in out["rows"]:
            r["tip_m"] = (np.asarray(r["tip_m"]) + [1e-4, 0.0, 0.0]).tolist()
        return out

    monkeypatch.setattr(load_rows, "compute", shifted)
    bad = loads.section(_ctx(tmp_path, "three_tube", backend="flex"))
    assert not _check(bad, "flex vs loaded solver").passed


# ---- renders ---------------------------------------------------------------------------------
def _scene(reach=0.2):
    from cannula_env.rendering import CannulaRenderer

    s = np.linspace(0.0, reach, 60)
    k = 10.0
    pts = np.stack([np.zeros_like(s), -(1 - np.cos(k * s)) / k, np.sin(k * s) / k], axis=1)
    return CannulaRenderer([0.8e-3, 1.2e-3], reach, width=400, height=300), pts


def test_renderer_floor_has_no_shadow_acne_and_the_old_scene_had():
    """The renderer's floor frame is free of isolated dark pixels; with the floor back in the
    shadow map and the compile-time extent (the scene before the fix) it shows acne."""
    pytest.importorskip("mujoco")
    import mujoco

    from workbench.report import renders

    counts = []
    for old in (False, True):
        r, pts = _scene()
        try:
            if old:
                floor = mujoco.mj_name2id(r.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
                r.model.geom_castshadow[floor] = 1
                r.model.stat.extent = 0.048
            r.frame(np.vstack([pts, [[0.0, 0.0, r.floor_z]]]))
            counts.append(renders.speckle_count(renders._floor_only(r, 0.2)))
        finally:
            r.close()
    assert counts[0] <= renders.SPECKLE_TOL < counts[1], counts


def test_renderer_frame_keeps_the_backbone_in_view():
    """After frame(), every backbone point projects inside the image; the projection matches
    MuJoCo's camera (the tip sphere is drawn where project() says)."""
    pytest.importorskip("mujoco")
    r, pts = _scene()
    try:
        r.update([pts, pts[:40]], goal=pts[-1], tolerance=1e-4, tip=pts[-1])
        r.frame(pts)
        px = r.project(pts)
        assert px[:, 0].min() > 0 and px[:, 0].max() < r.width
        assert px[:, 1].min() > 0 and px[:, 1].max() < r.height
        img = np.asarray(r.render("rgb_array")).astype(float)
        u, v = np.round(r.project(pts[-1:])[0]).astype(int)
        patch = img[v - 2:v + 3, u - 2:u + 3]
        # the tip marker is red: red channel well above green there
        assert np.mean(patch[..., 0] - patch[..., 1]) > 60, patch.mean(axis=(0, 1))
    finally:
        r.close()


def test_sections_without_mujoco_say_so(tmp_path):
    from workbench.report import dynamics, renders

    for mod in (renders, dynamics):
        res = mod.section(_ctx(tmp_path, backend=None))
        assert not res.figures and "MuJoCo is off" in res.text
    assert "s_curve" in dynamics.section(_ctx(tmp_path, backend=None)).robot_note


@pytest.mark.slow
def test_renders_section(tmp_path):
    import models
    from workbench.report import renders

    if "flex" not in models.available_backends():
        pytest.skip("needs MuJoCo >= 4")
    res = renders.section(_ctx(tmp_path, "table1", backend="flex"))
    _figures_written(res, tmp_path)
    assert res.passed, [(c.name, c.value) for c in res.checks]


# ---- dynamics --------------------------------------------------------------------------------
def test_snap_metrics_of_a_synthetic_snap():
    """A theta(t) that jumps at a known time and rings at a known frequency: the lag, the
    ringing frequency and the damping ratio come back."""
    from workbench.report import dynamics

    dt, rate = 2e-5, 10.0 / math.pi * 180.0  # deg/s
    t = np.arange(1, 1001) * dt
    base = 203.0 + rate * t
    t_snap, f, zeta = 5e-3, 1900.0, 0.1
    w = 2 * math.pi * f
    after = np.clip(t - t_snap, 0.0, None)
    theta = np.where(t < t_snap, 120.0, 300.0 + 50.0 * np.exp(-zeta * w * after)
                     * np.cos(w * np.sqrt(1 - zeta ** 2) * after))
    fold = {"fold_deg": 204.7, "theta_before_deg": 123.0, "theta_after_deg": 297.0}
    m = dynamics.snap_metrics(t, base, theta, fold)
    assert m["lag_deg"] == pytest.approx(203.0 + rate * t_snap - 204.7, abs=rate * dt)
    assert m["ringing_hz"] == pytest.approx(f, rel=0.01)
    assert m["ringing_damping_ratio"] == pytest.approx(zeta, rel=0.05)
    assert m["overshoot_deg"] == pytest.approx(350.0, abs=1.0)


def test_overshoot_tolerance_grows_with_the_step():
    from workbench.report import dynamics

    assert dynamics.overshoot_tolerance(2e-6) == pytest.approx(dynamics.ANGLE_TOL)
    assert dynamics.overshoot_tolerance(5e-6) > dynamics.overshoot_tolerance(2.5e-6) > 3.0


@pytest.mark.slow
def test_dynamics_section(tmp_path, monkeypatch):
    """Quick section (about 30-60 s): every check passes; an injected 1 % frequency error in the
    free-vibration data fails the bending check."""
    import models
    from workbench.report import dynamics

    if "flex" not in models.available_backends():
        pytest.skip("the physical mode needs MuJoCo >= 4")
    runs = {}
    real_snap = dynamics.snap_run

    def memo(**kw):  # the second section below reuses the snap runs of the first
        if kw["friction"] not in runs:
            runs[kw["friction"]] = real_snap(**kw)
        return runs[kw["friction"]]

    monkeypatch.setattr(dynamics, "snap_run", memo)
    res = dynamics.section(_ctx(tmp_path, backend="flex"))
    _figures_written(res, tmp_path)
    assert res.passed, [(c.name, c.value, c.tolerance) for c in res.checks]
    assert any(f.file.endswith(".gif") for f in res.figures)
    real = dynamics.free_vibration

    def off(*a, **k):
        fv = real(*a, **k)
        fv["bending"]["rel_error"] = [e + 0.011 for e in fv["bending"]["rel_error"]]
        return fv

    monkeypatch.setattr(dynamics, "free_vibration", off)
    bad = dynamics.section(_ctx(tmp_path, backend="flex"))
    assert not _check(bad, "bending mode 1").passed
