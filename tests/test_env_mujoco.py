"""The environments with the MuJoCo rod model as dynamics (``dynamics="mujoco"``)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import warnings  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import cannula_env  # noqa: E402
from solver import solve, track  # noqa: E402

pytest.importorskip("models")
BOX, GOAL = cannula_env.ENV_IDS
# a fixed start: the settled start state is cached, so resets after the first are instantaneous
FAST = {"dynamics": "mujoco", "initial_state": "fixed"}


def make(env_id=BOX, **kw):
    return gym.make(env_id, **{**FAST, **kw})


@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_gymnasium_and_sb3_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3.check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def test_mujoco_tip_follows_the_solver_branch():
    env = make(mujoco_settle=True)
    obs, info = env.reset(seed=0)
    robot = env.unwrapped.robot
    a0, b0 = info["rotations"], info["translations"]
    phi = solve(robot, a0, b0).distal_angles
    rng = np.random.default_rng(2)
    errors = []
    for _ in range(8):
        obs, _, _, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
        assert not trunc and info["dynamics_ok"]
        a1, b1 = info["rotations"], info["translations"]
        phi, _ = track(robot, phi, a1, b1, from_rotations=a0, from_translations=b0)
        ref = solve(robot, a1, b1, guess=phi)
        errors.append(np.linalg.norm(ref.tip_position - info["tip_position"]))
        a0, b0 = a1, b1
    # 20 segments over the 230 mm grid: ~0.5 mm discretisation error (models/README.md)
    assert max(errors) < 1.5e-3
    assert obs.dtype == np.float32


def test_observations_are_copies_not_views_of_mjdata():
    env = make(GOAL)
    obs, _ = env.reset(seed=0)
    data = env.unwrapped.dynamics.data
    for key, value in obs.items():
        for arr in (data.qpos, data.xpos, data.site_xpos, data.mocap_pos):
            assert not np.shares_memory(value, arr), key
    before = {k: v.copy() for k, v in obs.items()}
    data.xpos[:] += 1.0  # corrupting MjData later must not change an observation
    for k in obs:
        np.testing.assert_array_equal(obs[k], before[k])


@pytest.mark.parametrize("settle", [False, True])
def test_instability_truncates_restores_the_state_and_never_returns_nan(monkeypatch, settle):
    env = make(GOAL, mujoco_settle=settle)
    obs0, info0 = env.reset(seed=0)
    dyn = env.unwrapped.dynamics
    rod = dyn.rod
    real_step = rod.step

    def blow_up(nstep=1):
        rod.data.qvel[:] = np.inf  # the next mj_step produces NaN: check_health raises
        return real_step(nstep)

    monkeypatch.setattr(rod, "step", blow_up)
    obs, r, term, trunc, info = env.step(np.ones(6, np.float32))
    assert trunc and not term and info["truncation_reason"].startswith("dynamics failure: mujoco")
    assert np.isfinite(r) and all(np.all(np.isfinite(v)) for v in obs.values())
    np.testing.assert_array_equal(info["rotations"], info0["rotations"])
    # restored state (mj_forward after set_state: within the settling tolerance of the old read)
    np.testing.assert_allclose(info["tip_position"], info0["tip_position"], atol=1e-6)
    assert np.all(np.isfinite(rod.data.qpos)) and np.all(np.isfinite(rod.data.qvel))
    monkeypatch.setattr(rod, "step", real_step)
    _, _, _, trunc, info = env.step(np.ones(6, np.float32))  # the restored model runs on
    assert not trunc and info["dynamics_ok"]


def test_rgb_array_render_with_mujoco_dynamics():
    env = make(render_mode="rgb_array", render_width=96, render_height=96)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (96, 96, 3) and frame.std() > 5
    env.close()


def test_domain_randomisation_rebuilds_the_model():
    env = make(domain_randomization={"youngs_modulus": 0.2})
    _, i1 = env.reset(seed=0)
    rod1 = env.unwrapped.dynamics.rod
    _, i2 = env.reset(seed=1)
    assert env.unwrapped.dynamics.rod is not rod1
    assert env.unwrapped.dynamics.robot is env.unwrapped.robot
    assert not np.allclose(i1["tip_position"], i2["tip_position"], atol=1e-6)


def test_mujoco_rod_snaps_where_the_solver_branch_ends():
    # Table 1 pair: rotating the wire from theta0 = 0 the stable branch ends at 192.29 deg
    env = make(GOAL, robot="table1", initial_rotations=[0.0, 0.0],
               initial_translations=[0.0, 0.0], mujoco_settle=True, mujoco_max_substeps=200,
               snap_penalty=1.0)
    env.reset(seed=0)
    act = np.array([-1.0, 0.0, 0.0, 0.0], np.float32)  # theta0 grows by 0.1 rad per step
    snapped = []
    for _ in range(40):
        obs, r, _, trunc, info = env.step(act)
        assert not trunc
        if info["snapped"]:
            snapped.append(np.degrees(info["rotations"][1] - info["rotations"][0]))
            assert info["reward_snap"] == -1.0
    assert len(snapped) == 1
    assert 192.29 <= snapped[0] <= 192.29 + np.degrees(0.1) + 1e-9


def test_default_configuration_uses_mujoco_and_passes_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(GOAL)  # all defaults: MuJoCo dynamics, random starts, three_tube
    assert env.unwrapped.config.dynamics == "mujoco"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    assert env.unwrapped.dynamics.stats["failures"] == 0


def test_seeded_mujoco_rollouts_are_identical():
    actions = np.random.default_rng(0).uniform(-1, 1, (5, 6)).astype(np.float32)
    out = []
    for _ in range(2):
        env = make(GOAL, observation_noise_tip=1e-4)
        steps = [env.reset(seed=3)] + [env.step(a) for a in actions]
        out.append(steps)
    for a, b in zip(*out, strict=True):
        assert gym.utils.env_checker.data_equivalence(a, b)


def test_frame_skip_rod_lags_then_relaxes_to_the_quasi_static_state():
    """Default MuJoCo dynamics (6 mj_steps per env step) against the settled ones on the same
    actions. The damped rod removes ~75 % of its remaining tip error per mj_step (measured), so
    after a step of at most 0.1 rad / 2 mm per tube (~1.5 mm of tip motion) it lags by well under
    half a millimetre, and once the actions stop it converges to the same equilibrium: to within
    the settled run's own stopping tolerance (vertex motion 1e-6 m per mj_step)."""
    fs, qs = make(GOAL), make(GOAL, mujoco_settle=True)
    fs.reset(seed=0)
    qs.reset(seed=0)
    for a in np.random.default_rng(5).uniform(-1, 1, (5, 6)).astype(np.float32):
        _, _, _, _, i_fs = fs.step(a)
        _, _, _, _, i_qs = qs.step(a)
        assert not i_fs["dynamics_settled"] and i_qs["dynamics_settled"]
        assert np.linalg.norm(i_fs["tip_position"] - i_qs["tip_position"]) < 0.5e-3
    errors, settled = [], []
    for _ in range(10):
        _, _, _, _, i_fs = fs.step(np.zeros(6, np.float32))
        errors.append(np.linalg.norm(i_fs["tip_position"] - i_qs["tip_position"]))
        settled.append(i_fs["dynamics_settled"])
    assert errors[1] < errors[0] / 5  # relaxing: several-fold per env step
    assert errors[-1] < 1e-6
    assert all(settled[4:])


def test_frame_skip_rod_snaps_once_at_the_fold_with_its_energy():
    """Rotating the Table 1 wire at 0.03 rad per env step: one snap, reported by the
    quasi-static shadow in the step that passes the fold at 192.29 deg (1.7 deg per step), with
    the solver's released energy; the damped rod then unwinds over the next steps (no second
    event)."""
    env = make(GOAL, robot="table1", initial_rotations=[0.0, 0.0],
               initial_translations=[0.0, 0.0], snap_penalty=1.0, max_episode_steps=200)
    env.reset(seed=0)
    snapped = []
    for _ in range(140):
        _, _, _, trunc, info = env.step(np.array([-0.3, 0.0, 0.0, 0.0], np.float32))
        assert not trunc
        if info["snapped"]:
            snapped.append((np.degrees(info["rotations"][1] - info["rotations"][0]),
                            info["snap_energy"]))
    assert len(snapped) == 1
    assert 192.29 <= snapped[0][0] <= 192.29 + np.degrees(0.03) + 1e-9
    assert snapped[0][1] > 0.0


def test_counter_rotation_is_not_a_snap():
    """Counter-rotating both tubes (0.2 rad of relative rotation per step) changes the distal
    twists by much less than the commanded rotation (dtheta(L)/dtheta0 ~ 0.3 here): no snap
    before the fold, exactly one after it (a review found the earlier twist-sum detector
    reporting one at 92 deg)."""
    env = make(GOAL, robot="table1", initial_rotations=[0.0, 0.0],
               initial_translations=[0.0, 0.0])
    env.reset(seed=0)
    at = []
    for _ in range(25):  # to 286 deg
        _, _, _, _, info = env.step(np.array([-1.0, 1.0, 0.0, 0.0], np.float32))
        if info["snapped"]:
            at.append(np.degrees(info["rotations"][1] - info["rotations"][0]))
    assert len(at) == 1 and 192.29 <= at[0] <= 192.29 + np.degrees(0.2) + 1e-9


def test_no_snaps_on_the_snap_free_three_tube_preset():
    """The three_tube preset has one stable equilibrium everywhere (solver/presets.py): random
    full-size actions in frame-skip MuJoCo dynamics must not report snaps."""
    env = make(GOAL, initial_state="random")
    rng = np.random.default_rng(0)
    for ep in range(2):
        env.reset(seed=ep)
        for _ in range(100):
            _, _, _, _, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            assert info["dynamics_ok"] and not info["snapped"], info
    assert env.unwrapped.dynamics.snap_detector.resyncs == 0
