"""Solver datasets in Parquet shards (workbench.dataset, scripts/dataset.py): a 2-shard dataset
built by Ray tasks on a local Ray with 2 CPUs, read back and checked against single
``solver.solve`` calls; resumable and deterministic shards; the workspace map."""

from __future__ import annotations

import numpy as np
import pytest
from _ray import local_ray  # noqa: F401  (the fixture)

from workbench.dataset import DatasetSpec, resample_backbone, shard_actuations

SPEC = DatasetSpec(robot="three_tube", samples=24, shard_size=12, seed=7, backbone_points=6)


def test_backbone_resampling_is_fourth_order_on_a_circle():
    # a circle of curvature kappa sampled every h: the cubic Hermite error bound is
    # max|p''''| h^4 / 384 = kappa^3 h^4 / 384; halving h divides the error by ~16
    kappa, length = 14.0, 0.2
    errs = []
    for h in (4e-3, 2e-3):
        s = np.linspace(0.0, length, int(round(length / h)) + 1)
        pos = np.stack([(1 - np.cos(kappa * s)) / kappa, 0 * s, np.sin(kappa * s) / kappa], 1)
        tan = np.stack([np.sin(kappa * s), 0 * s, np.cos(kappa * s)], 1)
        q = np.linspace(0.0, length, 37)
        exact = np.stack([(1 - np.cos(kappa * q)) / kappa, 0 * q, np.sin(kappa * q) / kappa], 1)
        err = np.abs(resample_backbone(s, pos, tan, 37) - exact).max()
        assert err <= kappa**3 * h**4 / 384
        errs.append(err)
    assert 10 < errs[0] / errs[1] < 20


def test_shard_actuations_are_valid_and_seeded():
    from solver import presets, validate_actuation

    rot, trans = shard_actuations(SPEC, 1)
    assert rot.shape == trans.shape == (12, 3)
    robot = presets.get("three_tube").robot
    for a, b in zip(rot, trans, strict=True):
        validate_actuation(robot, a, b)
    again, _ = shard_actuations(SPEC, 1)
    other, _ = shard_actuations(SPEC, 0)
    assert np.array_equal(rot, again) and not np.allclose(rot, other)
    assert np.all(np.abs(rot) <= np.pi)


@pytest.mark.parametrize("fields, match", [
    ({"robot": "nonsense"}, "robot"), ({"samples": 0}, "samples"),
    ({"shard_size": 0}, "shard_size"), ({"backbone_points": 1}, "backbone_points"),
    ({"model": "planar"}, "model"), ({"rotation_range": 7.0}, "rotation_range"),
    ({"seed": -1}, "seed"),
])
def test_bad_dataset_fields_name_the_field(fields, match):
    with pytest.raises(ValueError, match=match):
        DatasetSpec(**fields)


def test_two_shards_on_ray_match_single_solves_resume_and_repeat(local_ray, tmp_path):  # noqa: F811
    import pyarrow.parquet as pq

    from solver import presets, solve
    from workbench.dataset import build_dataset, read_dataset, shard_path, workspace_figure

    out = tmp_path / "a"
    res = build_dataset(SPEC, out, progress=False)
    assert [w["shard"] for w in res["written"]] == [0, 1] and res["skipped"] == []
    table = read_dataset(out)
    assert table.num_rows == 24 and pq.read_table(out / "shards").num_rows == 24
    d = {c: table.column(c).to_numpy(zero_copy_only=False) for c in table.column_names}
    assert d["row"].tolist() == list(range(24)) and d["shard"].tolist() == [0] * 12 + [1] * 12
    robot = presets.get("three_tube").robot
    for i in range(24):
        a = [d[f"alpha_{j}"][i] for j in (1, 2, 3)]
        b = [d[f"beta_{j}"][i] for j in (1, 2, 3)]
        r = solve(robot, a, b)  # the default strategy, independent of the batch
        assert bool(d["success"][i]) == r.success and bool(d["stable"][i]) == r.stable
        if not r.success:
            continue
        tip = np.array([d["tip_x"][i], d["tip_y"][i], d["tip_z"][i]])
        # solve_batch's step (h kappa <= 0.1, 10 mm cap) keeps the tip within ~1e-9 m of the
        # converged value and solve's (4 mm cap) within ~1e-8 m: 2e-8 m between them
        assert np.linalg.norm(tip - r.tip_position) < 2e-8, i
        assert np.abs(np.array(d["tip_frame"][i]).reshape(3, 3) - r.tip_frame).max() < 1e-6
        # the energy is solve's on its own grid, at the same equilibrium: to Newton's tolerance
        assert d["energy"][i] == pytest.approx(r.energy, rel=1e-8)
        assert d["tip_arclength"][i] == pytest.approx(r.s[-1], abs=1e-12)
        bb = np.array(d["backbone"][i]).reshape(6, 3)
        assert np.abs(bb[0]).max() < 1e-15 and np.linalg.norm(bb[-1] - r.tip_position) < 2e-8
        # interior points against a fine solve (0.5 mm steps) interpolated linearly, whose
        # error is h^2 kappa / 8 = 2.6e-7 m at kappa = 8.3 1/m: 1e-6 m
        fine = solve(robot, a, b, guess=r.distal_angles, max_step=5e-4)
        q = np.linspace(0.0, fine.s[-1], 6)
        ref = np.stack([np.interp(q, fine.s, fine.positions[:, c]) for c in range(3)], 1)
        assert np.abs(bb - ref).max() < 1e-6, i
    assert d["success"].sum() >= 22  # the snap-free preset: (almost) every solve converges

    before = {p.name: p.read_bytes() for p in (out / "shards").glob("*.parquet")}
    again = build_dataset(SPEC, out, progress=False)  # complete shards are skipped
    assert again["written"] == [] and again["skipped"] == [0, 1]
    shard_path(out, 1).unlink()
    redo = build_dataset(SPEC, out, progress=False)
    assert [w["shard"] for w in redo["written"]] == [1] and redo["skipped"] == [0]
    assert {p.name: p.read_bytes() for p in (out / "shards").glob("*.parquet")} == before
    other = tmp_path / "b"  # the same seed elsewhere: identical files
    build_dataset(SPEC, other, progress=False)
    assert {p.name: p.read_bytes() for p in (other / "shards").glob("*.parquet")} == before
    local = tmp_path / "c"  # and without Ray, with numba's threads in this process
    build_dataset(SPEC, local, workers=0, progress=False)
    assert {p.name: p.read_bytes() for p in (local / "shards").glob("*.parquet")} == before
    with pytest.raises(SystemExit, match="another specification"):
        build_dataset(DatasetSpec(robot="three_tube", samples=24, shard_size=12, seed=8),
                      out, progress=False)
    png = workspace_figure(out)
    assert png == out / "workspace.png" and png.stat().st_size > 20_000
