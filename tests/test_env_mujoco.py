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
    env = make()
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


def test_instability_truncates_restores_the_state_and_never_returns_nan(monkeypatch):
    env = make(GOAL)
    obs0, info0 = env.reset(seed=0)
    dyn = env.unwrapped.dynamics
    rod = dyn.rod
    real_settle = rod.settle

    def blow_up(options=None):
        rod.data.qvel[:] = np.inf  # the next mj_step produces NaN: check_health raises
        return real_settle(options)

    monkeypatch.setattr(rod, "settle", blow_up)
    obs, r, term, trunc, info = env.step(np.ones(6, np.float32))
    assert trunc and not term and info["truncation_reason"].startswith("dynamics failure: mujoco")
    assert np.isfinite(r) and all(np.all(np.isfinite(v)) for v in obs.values())
    np.testing.assert_array_equal(info["rotations"], info0["rotations"])
    # restored state (mj_forward after set_state: within the settling tolerance of the old read)
    np.testing.assert_allclose(info["tip_position"], info0["tip_position"], atol=1e-6)
    assert np.all(np.isfinite(rod.data.qpos)) and np.all(np.isfinite(rod.data.qvel))
    monkeypatch.setattr(rod, "settle", real_settle)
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
               initial_translations=[0.0, 0.0], mujoco_max_substeps=200, snap_penalty=1.0)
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
