"""Tip-load disturbances in the environments (both dynamics, single and vector envs)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import cannula_env  # noqa: F401 - registers the envs
from cannula_env import EnvConfig
from solver import Loads, solve

BOX, GOAL = "cannula_env/CannulaReach-v0", "cannula_env/CannulaReachGoal-v0"
FORCE = [0.05, -0.03, 0.0]  # N: about 0.3-1 mm of tip deflection on three_tube


@pytest.mark.parametrize("bad, field", [
    ({"force": [1, 2]}, "tip_load.force"),
    ({"force": [20.0, 0, 0]}, "tip_load.force"),
    ({"moment": [0, 0, float("nan")]}, "tip_load.moment"),
    ({"random_force": -1.0}, "tip_load.random_force"),
    ({"random_moment": 5.0}, "tip_load.random_moment"),
    ({"wrench": 1.0}, "tip_load has unknown keys"),
    ("0.1 N", "tip_load must be None or a dict"),
])
def test_bad_tip_loads_name_the_field(bad, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        EnvConfig(tip_load=bad)


def test_solver_env_carries_a_fixed_tip_load():
    env = gym.make(BOX, dynamics="solver", tip_load={"force": FORCE})
    _, info = env.reset(seed=3)
    np.testing.assert_array_equal(info["tip_force"], FORCE)
    np.testing.assert_array_equal(info["tip_moment"], np.zeros(3))
    base = env.unwrapped
    robot, loads = base.robot, Loads(tip_force=FORCE)
    ref = solve(robot, info["rotations"], info["translations"], loads=loads)
    free = solve(robot, info["rotations"], info["translations"])
    # one equilibrium, each converged to the Newton tolerance
    np.testing.assert_allclose(info["tip_position"], ref.tip_position, atol=1e-8)
    assert np.linalg.norm(ref.tip_position - free.tip_position) > 3e-4  # it does deflect
    rng = np.random.default_rng(0)
    for _ in range(10):
        _, _, _, trunc, info = env.step(rng.uniform(-0.3, 0.3, env.action_space.shape))
        assert info["dynamics_ok"] and not trunc
        ref = solve(robot, info["rotations"], info["translations"], loads=loads, guess=ref)
        np.testing.assert_allclose(info["tip_position"], ref.tip_position, atol=1e-8)
        np.testing.assert_array_equal(info["tip_force"], FORCE)
    env.close()


def test_random_tip_load_is_drawn_per_episode_from_the_env_rng():
    kw = dict(dynamics="solver", tip_load={"random_force": 0.03, "random_moment": 1e-3})
    env, twin = gym.make(GOAL, **kw), gym.make(GOAL, **kw)
    forces = []
    for ep in range(4):
        _, info = env.reset(seed=100 + ep)
        _, info2 = twin.reset(seed=100 + ep)
        np.testing.assert_array_equal(info["tip_force"], info2["tip_force"])  # seeded
        assert np.linalg.norm(info["tip_force"]) <= 0.03
        assert np.linalg.norm(info["tip_moment"]) <= 1e-3
        _, _, _, _, info = env.step(env.action_space.sample() * 0)
        np.testing.assert_array_equal(info["tip_force"], info2["tip_force"])  # held
        forces.append(info["tip_force"])
    assert len({tuple(f) for f in forces}) == 4
    env.close()
    twin.close()


def test_no_tip_load_keeps_the_random_stream():
    # an absent disturbance draws nothing: seeded episodes are those of an env without it
    a, b = gym.make(BOX, dynamics="solver"), gym.make(BOX, dynamics="solver", tip_load=None)
    for seed in (1, 2):
        oa, _ = a.reset(seed=seed)
        ob, ib = b.reset(seed=seed)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ib["tip_force"], np.zeros(3))


def test_vector_env_with_random_tip_loads_matches_single_envs():
    from test_env_vector import compare, pair

    native, sync = pair(BOX, 3, dynamics="solver", max_episode_steps=12,
                        tip_load={"random_force": 0.03})
    infos = compare(native, sync, 30, seed=7)  # the same loads, or the tips would differ
    forces = np.array([i["tip_force"] for i in infos])  # (steps, envs, 3)
    assert np.all(np.linalg.norm(forces, axis=2) > 0)
    assert len({tuple(f) for f in forces[:, 0]}) >= 2  # redrawn at the autoresets
    native.close()
    sync.close()


def test_mujoco_env_under_a_tip_load_matches_the_loaded_solver():
    pytest.importorskip("mujoco")
    import models

    if not models.available_backends():
        pytest.skip("no MuJoCo backend")
    kw = dict(initial_state="fixed", goal_sampling="fixed", goal=[0.0, 0.0, 0.1],
              segments_per_tube=20, mujoco_settle=True, mujoco_max_substeps=4000)
    loaded = gym.make(BOX, dynamics="mujoco", tip_load={"force": FORCE}, **kw)
    _, info = loaded.reset(seed=0)
    base = loaded.unwrapped
    ref = solve(base.robot, info["rotations"], info["translations"],
                loads=Loads(tip_force=FORCE))
    free = solve(base.robot, info["rotations"], info["translations"])
    err = np.linalg.norm(info["tip_position"] - ref.tip_position)
    moved = np.linalg.norm(ref.tip_position - free.tip_position)
    # the 20-segment rod's own discretisation error, unloaded, measured in the same way
    plain = gym.make(BOX, dynamics="mujoco", **kw)
    _, info0 = plain.reset(seed=0)
    err0 = np.linalg.norm(info0["tip_position"] - free.tip_position)
    # the load moves the tip by ~1 mm; the rod follows it to its discretisation error (plus
    # the O(N^-2) error of the deflection itself: a few % of it at 20 segments)
    assert moved > 3e-4
    print(f"rod vs loaded solver {err * 1e6:.1f} um, unloaded {err0 * 1e6:.1f} um, load moves "
          f"the tip {moved * 1e6:.0f} um")
    assert err < err0 + 0.05 * moved, (err, err0, moved)
    loaded.close()
    plain.close()
