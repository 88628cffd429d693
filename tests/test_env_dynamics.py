"""The environments' solver dynamics against the solver itself (the physics ground truth)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cannula_env import ActuationLimits, SolverDynamics
from cannula_env.dynamics import DynamicsError, make_dynamics
from solver import presets, solve, track


def random_path(robot, seed, steps, rot_step=0.1, trans_step=2e-3):
    """A random walk of valid actuations with the env's increments."""
    lim = ActuationLimits(robot)
    rng = np.random.default_rng(seed)
    a, b = lim.sample(rng)
    path = [(a, b)]
    for _ in range(steps):
        a, b, _ = lim.apply(a, b, rng.uniform(-rot_step, rot_step, robot.n),
                            rng.uniform(-trans_step, trans_step, robot.n))
        path.append((a, b))
    return path


@pytest.mark.parametrize("name", ["three_tube", "table1"])
def test_fast_path_follows_the_same_branch_as_track(name):
    robot = presets.get(name).robot
    path = random_path(robot, 0, 60)
    dyn = SolverDynamics()
    dyn.reset(robot, *path[0])
    state = solve(robot, *path[0], guess=dyn.distal_angles)
    phi = state.distal_angles
    for (a0, b0), (a1, b1) in zip(path[:-1], path[1:], strict=True):
        out = dyn.step(a1, b1)
        assert out.ok
        phi, snaps = track(robot, phi, a1, b1, from_rotations=a0, from_translations=b0,
                           max_step=dyn.max_step)
        assert out.snaps == len(snaps)
        ref = solve(robot, a1, b1, guess=phi, max_step=dyn.max_step)
        np.testing.assert_allclose(out.tip_position, ref.tip_position, atol=1e-9)
        np.testing.assert_allclose(dyn.distal_angles, ref.distal_angles, atol=1e-6)


def test_det_stability_test_agrees_with_the_conjugate_point_test():
    # Table 1 pair with large rotation steps: folds and snaps happen along the way
    robot = presets.get("table1").robot
    lim = ActuationLimits(robot)
    fast, full = SolverDynamics(stability="det"), SolverDynamics(stability="full")
    a, b = np.zeros(2), np.zeros(2)
    fast.reset(robot, a, b)
    full.reset(robot, a, b)
    rng = np.random.default_rng(4)
    snaps = 0
    for k in range(150):
        sweep = -0.1 if (k // 50) % 2 == 0 else 0.1  # wire back and forth past the folds
        da = np.array([sweep, 0.0]) + rng.uniform(-0.02, 0.02, 2)
        a, b, _ = lim.apply(a, b, da, rng.uniform(-1e-3, 1e-3, 2))
        r1, r2 = fast.step(a, b), full.step(a, b)
        assert r1.ok and r2.ok and r1.snaps == r2.snaps
        snaps += r1.snaps
        np.testing.assert_allclose(r1.tip_position, r2.tip_position, atol=1e-9)
        if k % 10 == 0:
            assert fast.stable_now()
    assert snaps >= 2


def test_coarse_step_stays_within_a_micrometre_of_the_solver_default():
    robot = presets.get("three_tube").robot
    for a, b in random_path(robot, 1, 15, rot_step=1.0, trans_step=0.02):
        ref = solve(robot, a, b)
        coarse = SolverDynamics(max_step=0.01)
        coarse.reset(robot, a, b)
        assert np.linalg.norm(coarse.tip_position - ref.tip_position) < 1e-6


def test_reset_places_a_stable_state_and_polylines_match_the_tubes():
    p = presets.get("three_tube")
    dyn = make_dynamics("solver")
    dyn.reset(p.robot, [0.3, -0.2, 1.0], p.beta())
    res = solve(p.robot, [0.3, -0.2, 1.0], p.beta(), guess=dyn.distal_angles)
    assert res.stable and dyn.stable_now()
    lines = dyn.tube_polylines()
    assert len(lines) == 3
    for i, line in enumerate(lines):
        np.testing.assert_allclose(line[0], 0.0, atol=1e-12)
        np.testing.assert_allclose(line[-1], res.tube_tips[i], atol=1e-9)


def test_reset_without_stable_state_raises(monkeypatch):
    import solver.tracker as T

    class Unstable:
        success, stable, distal_angles = True, False, np.zeros(3)

    monkeypatch.setattr(T, "solve", lambda *a, **k: Unstable())
    monkeypatch.setattr(T, "equilibria", lambda *a, **k: [])
    p = presets.get("three_tube")
    with pytest.raises(DynamicsError, match="no stable equilibrium"):
        SolverDynamics().reset(p.robot, np.zeros(3), p.beta())


def test_environment_layer_runs_without_mujoco():
    # solver dynamics need neither mujoco nor models (rendering imports mujoco lazily)
    code = ("import sys; sys.modules['mujoco'] = None; import gymnasium as gym, cannula_env; "
            "e = gym.make('cannula_env/CannulaReach-v0', dynamics='solver'); e.reset(seed=0); "
            "e.step(e.action_space.sample()); print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
