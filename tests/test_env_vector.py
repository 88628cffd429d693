"""Native vector envs against N single envs (Gymnasium's SyncVectorEnv of gym.make)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import cannula_env
from cannula_env.vector import CannulaReachVectorEnv

GOAL, BOX = cannula_env.ENV_IDS[1], cannula_env.ENV_IDS[0]


def pair(env_id, num_envs, **kw):
    native = gym.make_vec(env_id, num_envs=num_envs, **kw)
    sync = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="sync", **kw)
    return native, sync


def compare(native, sync, steps, seed, action_seed=0):
    """Step both with the same seeds and actions; observations, rewards and episode ends must be
    identical (the same kernels and the same arithmetic, so bit for bit). Returns the infos."""
    o1, _ = native.reset(seed=seed)
    o2, _ = sync.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    infos = []
    for k in range(steps):
        act = rng.uniform(-1, 1, native.action_space.shape).astype(np.float32)
        r1, r2 = native.step(act), sync.step(act)
        for x, y in ((r1[0], r2[0]), (o1, o2)):
            if isinstance(x, dict):
                for key in x:
                    np.testing.assert_array_equal(x[key], y[key], err_msg=f"step {k} {key}")
            else:
                np.testing.assert_array_equal(x, y, err_msg=f"step {k}")
        np.testing.assert_array_equal(r1[1], r2[1], err_msg=f"reward, step {k}")
        np.testing.assert_array_equal(r1[2], r2[2], err_msg=f"terminated, step {k}")
        np.testing.assert_array_equal(r1[3], r2[3], err_msg=f"truncated, step {k}")
        np.testing.assert_array_equal(r1[4]["is_success"], r2[4]["is_success"])
        infos.append(r1[4])
        o1, o2 = r1[0], r2[0]
    return infos


def test_make_vec_returns_the_native_vector_env():
    for env_id in (GOAL, BOX):
        v = gym.make_vec(env_id, num_envs=3, dynamics="solver")
        assert isinstance(v.unwrapped, CannulaReachVectorEnv)
        assert v.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
        obs, _ = v.reset(seed=0)
        assert v.observation_space.contains(obs)
        v.close()


def test_solver_vector_env_matches_single_envs_across_episodes():
    # 2.3 episodes of 30 steps: autoresets (NextStep) happen within the run
    native, sync = pair(GOAL, 4, dynamics="solver", max_episode_steps=30)
    compare(native, sync, 70, seed=11)


def test_vector_env_matches_single_envs_with_the_goal_error_observed():
    native, sync = pair(GOAL, 3, dynamics="solver", max_episode_steps=15,
                        observe_goal_delta=True, observation_noise_tip=1e-4)
    o, _ = native.reset(seed=2)
    np.testing.assert_array_equal(o["goal_delta"], o["desired_goal"] - o["achieved_goal"])
    compare(native, sync, 20, seed=2)


def test_vector_env_matches_with_snaps_noise_curriculum_and_limits():
    # Table 1 pair with large rotation steps: folds and snaps (the full tracker per env), sensor
    # and actuation noise (the envs' own random streams), a curriculum and the translation limits
    kw = dict(dynamics="solver", robot="table1", max_rotation_step=0.6, max_translation_step=0.01,
              observation_noise_tip=1e-4, actuation_noise_rotation=0.01,
              reward_type="dense", reward_ctrl_weight=0.1,
              tolerance_curriculum={"start": 0.02, "end": 0.001, "steps": 50},
              max_episode_steps=40)
    native, sync = pair(BOX, 3, **kw)
    infos = compare(native, sync, 90, seed=5)
    assert sum(int(i["dynamics_fallback"].sum()) for i in infos) > 0
    assert sum(int(i["actuation_limited"].sum()) for i in infos) > 0


def test_same_step_autoreset_puts_the_last_observation_in_the_info():
    v = gym.make_vec(GOAL, num_envs=2, dynamics="solver", max_episode_steps=3,
                     autoreset_mode="SameStep")
    v.reset(seed=0)
    for _ in range(3):
        obs, _, term, trunc, info = v.step(np.zeros((2, 6), np.float32))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all() and info["_final_info"].all()
    assert np.allclose(info["final_info"]["goal"][0], info["final_obs"][0]["desired_goal"])
    final = info["final_obs"][0]
    assert not np.array_equal(final["desired_goal"], obs["desired_goal"][0])  # a new goal
    np.testing.assert_array_equal(obs["desired_goal"][0], v.unwrapped.goal[0].astype(np.float32))
    # the next step continues the new episodes (no step is swallowed)
    _, _, term, trunc, _ = v.step(np.zeros((2, 6), np.float32))
    assert not (term | trunc).any()


def test_bad_vector_arguments_are_named():
    with pytest.raises(ValueError, match="num_envs"):
        CannulaReachVectorEnv(0)
    with pytest.raises(ValueError, match="autoreset_mode"):
        CannulaReachVectorEnv(2, autoreset_mode="Disabled", dynamics="solver")
    v = gym.make_vec(GOAL, num_envs=2, dynamics="solver")
    v.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        v.step(np.zeros((3, 6), np.float32))
    with pytest.raises(ValueError, match="finite"):
        v.step(np.full((2, 6), np.nan, np.float32))


def test_sb3_adapter_steps_and_relabels():
    pytest.importorskip("stable_baselines3")
    from cannula_env.sb3 import SB3VecEnv

    venv = SB3VecEnv.make(GOAL, 3, dynamics="solver", max_episode_steps=4,
                          reward_type="dense", reward_success_bonus=1.0)
    venv.seed(0)
    obs = venv.reset()
    assert obs["observation"].shape == (3, 12)
    for _ in range(4):
        venv.step_async(np.zeros((3, 6), np.float32))
        obs, rew, dones, infos = venv.step_wait()
    assert dones.all() and all(i["TimeLimit.truncated"] for i in infos)
    assert all("terminal_observation" in i for i in infos)
    term = infos[0]["terminal_observation"]
    # the episode's last step info (what VecMonitor logs), not the next episode's reset
    tip = np.asarray(term["achieved_goal"], np.float64)
    goal = np.asarray(term["desired_goal"], np.float64)
    assert infos[0]["is_success"] == bool(np.linalg.norm(tip - goal) <= 1e-3)
    assert infos[0]["tip_error"] == pytest.approx(np.linalg.norm(tip - goal), abs=1e-6)
    assert rew[0] == pytest.approx(-100 * np.linalg.norm(tip - goal)
                                   + float(infos[0]["is_success"]), abs=1e-4)
    # HER's relabelling call: the env's own reward for the stored goals
    r = venv.env_method("compute_reward", term["achieved_goal"], term["desired_goal"],
                        infos[0], indices=[0])[0]
    assert r == pytest.approx(rew[0], abs=1e-6)
    assert venv.get_attr("tolerance") == [1e-3] * 3


@pytest.mark.slow
def test_sac_her_runs_on_many_native_envs():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import VecMonitor

    from cannula_env.sb3 import ConsistentHerReplayBuffer, SB3VecEnv

    venv = VecMonitor(SB3VecEnv.make(GOAL, 8, dynamics="solver", max_episode_steps=20),
                      info_keywords=("is_success", "tip_error"))
    model = SAC("MultiInputPolicy", venv, replay_buffer_class=ConsistentHerReplayBuffer,
                replay_buffer_kwargs={"n_sampled_goal": 4}, learning_starts=200, batch_size=32,
                train_freq=1, gradient_steps=1, policy_kwargs={"net_arch": [32, 32]}, seed=0)
    model.learn(total_timesteps=400)
    assert model.num_timesteps >= 400
    assert model.replay_buffer.size() * 8 >= 400 - 8
    assert len(model.ep_info_buffer) >= 8 and "tip_error" in model.ep_info_buffer[0]


@pytest.mark.slow
def test_mujoco_vector_env_matches_single_envs():
    pytest.importorskip("mujoco")
    native, sync = pair(GOAL, 2, dynamics="mujoco", max_episode_steps=6)
    compare(native, sync, 8, seed=2)
