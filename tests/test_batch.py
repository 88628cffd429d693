"""solve_batch: the batched path agrees with solve and validates every row."""

from __future__ import annotations

import numpy as np
import pytest

import solver
from solver import ActuationError, presets, solve, solve_batch


def test_batch_matches_single_solves():
    p = presets.get("three_tube")
    rng = np.random.default_rng(7)
    B = 40
    rot = rng.uniform(-np.pi, np.pi, (B, 3))
    tr = np.tile(p.beta(), (B, 1)) + rng.uniform(0.0, 0.02, (B, 3)) * [[1, 0.5, 0]]
    res = solver.solve_batch(p.robot, rot, tr)
    assert res.success.all() and res.stable.all()
    for k in range(0, B, 8):
        ref = solver.solve(p.robot, rot[k], tr[k], max_step=2.5e-4, guess=res.distal_angles[k])
        # batch default step h kappa = 0.1 (10 mm cap): 4th-order error ~1e-9 m on this robot
        assert np.linalg.norm(res.tip_positions[k] - ref.tip_position) < 1e-7
        assert np.allclose(res.tip_frames[k], ref.tip_frame, atol=1e-6)


def test_batch_warm_start_and_stability_flag():
    p = presets.get("table1")
    rot = np.array([[-np.pi, 0.0], [-np.pi, 0.0], [-np.pi, 0.0]])
    guess = np.array([[0.0, 1.4], [0.0, np.pi], [0.0, 4.8]])
    res = solver.solve_batch(p.robot, rot, None, guess=guess)
    assert res.success.all()
    # the twisted roots are stable, the untwisted one (distal angle pi) is the saddle
    assert res.stable.tolist() == [True, False, True]


def test_batch_rejects_bad_row_by_index():
    p = presets.get("three_tube")
    tr = np.tile(p.beta(), (3, 1))
    tr[2, 0] = 0.01  # a base ahead of the exit
    with pytest.raises(ActuationError, match="row 2"):
        solver.solve_batch(p.robot, np.zeros((3, 3)), tr)


def test_batch_follows_the_default_rule_on_a_coupled_robot():
    # The Table 1 pair is coupled past the bifurcation (chi = 1.21): for theta0 in the
    # multi-stable band the default rule returns the branch reached from the aligned
    # configuration, where a torsion-free start can land on the other stable one. The batch
    # must return what solve returns, row by row (found by `make fuzz` on a random robot).
    robot = presets.get("table1").robot
    th = np.radians(np.linspace(150.0, 215.0, 27))
    rots = np.stack([-th, np.zeros_like(th)], axis=1)
    batch = solve_batch(robot, rots, None, max_step=4e-3)
    for k in range(len(th)):
        one = solve(robot, rots[k], None, max_step=4e-3)
        assert bool(batch.success[k]) == one.success
        np.testing.assert_allclose(batch.tip_positions[k], one.tip_position, atol=1e-12, rtol=0)
        assert bool(batch.stable[k]) == one.stable
