"""HER with the reaching envs: stored and relabelled rewards agree (ConsistentHerReplayBuffer)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3 import HerReplayBuffer  # noqa: E402

from cannula_env.sb3 import ConsistentHerReplayBuffer, SB3VecEnv, StoredInfo  # noqa: E402

GOAL = "cannula_env/CannulaReachGoal-v0"
N = 4
# goal-independent terms switched on (control cost, limit penalty) and a curriculum that
# tightens the success tolerance while the transitions are collected
KW = dict(dynamics="solver", max_episode_steps=8, reward_type="dense",
          reward_success_bonus=1.0, reward_ctrl_weight=0.5, limit_penalty=0.2,
          max_translation_step=0.01,
          tolerance_curriculum={"start": 0.05, "end": 0.001, "steps": 40, "schedule": "linear"})


def _collect(venv, buffers, steps, seed=0):
    """SB3's off-policy collection: next_obs of a finished env is its terminal observation.
    Returns the tolerance each step's reward was computed with."""
    rng = np.random.default_rng(seed)
    venv.seed(seed)
    obs = venv.reset()
    tols = []
    for _ in range(steps):
        act = rng.uniform(-1, 1, (N, venv.action_space.shape[0])).astype(np.float32)
        venv.step_async(act)
        new, rew, dones, infos = venv.step_wait()
        tols.append(np.array(venv.get_attr("tolerance")))
        nxt = {k: v.copy() for k, v in new.items()}
        for i in np.flatnonzero(dones):
            for k in nxt:
                nxt[k][i] = infos[i]["terminal_observation"][k]
        for b in buffers:
            b.add(obs, nxt, act, rew, dones, infos)
        obs = new
    return np.array(tols)


@pytest.fixture(scope="module")
def filled():
    venv = SB3VecEnv.make(GOAL, N, **KW)
    spaces = (venv.observation_space, venv.action_space)
    ours = ConsistentHerReplayBuffer(400, *spaces, env=venv, n_envs=N, n_sampled_goal=4)
    plain = HerReplayBuffer(400, *spaces, env=venv, n_envs=N, n_sampled_goal=4)
    tols = _collect(venv, (ours, plain), 40)
    yield venv, ours, plain, tols
    venv.close()


def _reward(venv, buf, bi, ei, infos):
    return np.asarray(venv.env_method(
        "compute_reward", buf.next_observations["achieved_goal"][bi, ei],
        buf.observations["desired_goal"][bi, ei], infos, indices=[0])[0])


def test_stored_rewards_are_compute_reward_with_the_stored_infos(filled):
    venv, ours, _, tols = filled
    now = venv.venv.tolerances[0]
    for t in range(tols.shape[0]):
        for e in range(N):
            venv.venv.tolerances[0] = tols[t, e]  # the tolerance of collection time
            r = _reward(venv, ours, np.array([t]), np.array([e]), ours.infos[[t], [e]])
            assert r[0] == pytest.approx(ours.rewards[t, e], abs=1e-5)
    venv.venv.tolerances[0] = now
    # and the goal-independent terms were there to be lost
    assert any(info["reward_ctrl"] < 0 for info in ours.infos[:40].ravel())


def test_real_samples_use_the_current_tolerance(filled):
    venv, ours, _, tols = filled
    bi, ei = np.repeat(np.arange(40), N), np.tile(np.arange(N), 40)
    data = ours._get_real_samples(bi, ei)
    now = _reward(venv, ours, bi, ei, ours.infos[bi, ei])
    np.testing.assert_allclose(data.rewards.numpy().ravel(), now, atol=1e-5)
    stored = ours.rewards[bi, ei]
    # the curriculum went from 5 cm to 1 mm: transitions that counted as successes when stored
    # do not now, which SB3's buffer would still reward
    assert np.any(np.abs(stored - now) > 0.5)


def test_relabelled_rewards_keep_the_goal_independent_terms(filled):
    venv, ours, plain, _ = filled
    bi, ei = np.repeat(np.arange(40), N), np.tile(np.arange(N), 40)
    np.random.seed(3)  # noqa: NPY002 - SB3 samples HER goals from the global stream
    a = ours._get_virtual_samples(bi, ei)
    np.random.seed(3)  # noqa: NPY002 - SB3 samples HER goals from the global stream
    b = plain._get_virtual_samples(bi, ei)  # the same relabelled goals
    np.testing.assert_array_equal(a.observations["desired_goal"].numpy(),
                                  b.observations["desired_goal"].numpy())
    terms = np.array([i["reward_ctrl"] + i["reward_limit"] + i["reward_snap"]
                      for i in ours.infos[bi, ei]])
    # SB3's default drops exactly these terms from every relabelled reward
    np.testing.assert_allclose(a.rewards.numpy().ravel() - b.rewards.numpy().ravel(), terms,
                               atol=1e-5)
    assert np.any(terms < 0)


def test_stored_infos_are_read_only_and_not_copied_when_sampled(filled):
    import copy

    _, ours, _, _ = filled
    bi, ei = np.repeat(np.arange(40), N), np.tile(np.arange(N), 40)
    sampled = ours.infos[bi, ei]
    # HER deep-copies the sampled infos before compute_reward; stored read-only, the copy is
    # the stored objects themselves (the copy was a fifth of a 64-env training's wall time)
    assert all(a is b for a, b in zip(copy.deepcopy(sampled), sampled, strict=True))
    assert all(type(i) is StoredInfo and "reward_ctrl" in i for i in sampled)
    with pytest.raises(TypeError, match="read-only"):
        sampled[0]["reward_ctrl"] = 0.0
    with pytest.raises(TypeError, match="read-only"):
        sampled[0].update(reward_ctrl=0.0)
    # checkpoints pickle the buffer: the infos come back equal and still read-only
    import pickle

    back = pickle.loads(pickle.dumps(ours.infos[:2]))
    assert type(back[0, 0]) is StoredInfo and back[0, 0] == ours.infos[0, 0]


@pytest.mark.parametrize("key", ["goal_delta", "model_step", "model_step_constrained",
                                 "model_step_stability"])
def test_relabelled_goal_terms_follow_the_new_goal(key):
    # observe_goal_delta: the observation's goal error is desired - achieved; observe_model_step:
    # the model's step toward the goal is P (desired - achieved) from the stored Jacobian
    # inverse P (in the constrained env projected onto the stored, goal-independent clearance
    # constraints). HER replaces the desired goal of a sample, so the buffer recomputes both from
    # the new goal (else the policy would learn from values for a goal the sample no longer has)
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cannula_env.reach import goal_delta, model_step

    env_id = GOAL
    if key == "goal_delta":
        venv = SB3VecEnv.make(GOAL, N, observe_goal_delta=True, **KW)
        recompute, tol = goal_delta, 1e-4
    else:  # single envs (the native vector env does not take the option)
        env_id, extra = {"model_step": (GOAL, {}),
                         "model_step_constrained": ("cannula_env/CannulaReachConstrained-v0",
                                                    {"observe_clearance": True}),
                         "model_step_stability": ("cannula_env/CannulaReachSnap-v0",
                                                  {"observe_stability": True})}[key]
        key = "model_step"
        venv = DummyVecEnv([lambda: gym.make(env_id, observe_model_step=True, **extra, **KW)]
                           * N)
        recompute, tol = model_step, 1e-3
    spaces = (venv.observation_space, venv.action_space)
    buf = ConsistentHerReplayBuffer(400, *spaces, env=venv, n_envs=N, n_sampled_goal=4)
    _collect(venv, (buf,), 20)
    # the first 16 steps: two finished episodes of 8 steps in each env (HER samples future
    # goals within finished episodes)
    bi, ei = np.repeat(np.arange(16), N), np.tile(np.arange(N), 16)
    np.random.seed(5)  # noqa: NPY002 - SB3 samples HER goals from the global stream
    data = buf._get_virtual_samples(bi, ei)
    stale = buf.observations[key][bi, ei]
    for obs in (data.observations, data.next_observations):
        got = {k: v.numpy() for k, v in obs.items()}
        np.testing.assert_array_equal(got[key], recompute(got))
    assert np.any(np.abs(data.observations[key].numpy() - stale) > tol)
    # some samples have a margin near enough to constrain the step
    from cannula_env.safety import CLEARANCE, STABILITY

    for name, damper in (("model_clearance", CLEARANCE), ("model_stability", STABILITY)):
        if name in data.observations:
            rows = data.observations[name].numpy().reshape(len(bi), -1, 5 if damper is STABILITY
                                                           else 7)
            assert np.any((rows[..., 0] < damper.influence) & np.any(rows[..., 1:] != 0, -1))
    # real samples keep the stored value (the same float32 arithmetic the env observed)
    real = buf._get_real_samples(bi, ei)
    np.testing.assert_array_equal(real.observations[key].numpy(), stale)
    venv.close()
