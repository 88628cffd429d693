"""Gymnasium environments: API conformance, determinism, rewards, limits, noise, randomisation.

All tests use ``dynamics="solver"`` (the MuJoCo dynamics has its own tests in
tests/test_env_mujoco.py).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; set before mujoco is imported

import json  # noqa: E402
import pickle  # noqa: E402
import warnings  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from _fuzz import examples  # noqa: E402
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import cannula_env  # noqa: E402
from cannula_env import ActuationLimits, StepResult  # noqa: E402
from cannula_env.dynamics import Dynamics  # noqa: E402
from solver import presets, solve, validate_actuation  # noqa: E402

BOX, GOAL = cannula_env.ENV_IDS
SOLVER = {"dynamics": "solver"}


def make(env_id=BOX, **kw):
    return gym.make(env_id, **{**SOLVER, **kw})


def rollout(env, seed, actions):
    out = [env.reset(seed=seed)]
    for a in actions:
        out.append(env.step(a))
    return out


def flat(obs):
    if isinstance(obs, dict):
        return np.concatenate([obs[k] for k in sorted(obs)])
    return obs


# ---------------------------------------------------------------------- registration, checkers
def test_registered_with_time_limit():
    for env_id in cannula_env.ENV_IDS:
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == cannula_env.MAX_EPISODE_STEPS
        json.dumps(cannula_env.EnvConfig(dynamics="solver").to_dict())  # kwargs serialisable


@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_gymnasium_check_env(env_id):
    from gymnasium.utils.env_checker import check_env

    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # render modes are checked below ("human" needs a display)
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    env.close()


@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_sb3_check_env(env_id):
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3.check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def _passes_both_checkers(env) -> None:
    """Gymnasium's and SB3's env checkers, without a warning."""
    from gymnasium.utils.env_checker import check_env

    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        sb3.check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", [GOAL, *cannula_env.TASK_ENV_IDS[1:]])
def test_goal_error_observed_passes_the_checkers(env_id):
    env = make(env_id, observe_goal_delta=True)
    _passes_both_checkers(env)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        # measured (noisy) tip: the error is the float32 difference of the two observed goals
        np.testing.assert_array_equal(obs["goal_delta"], obs["desired_goal"] - obs["achieved_goal"])
        obs = env.step(env.action_space.sample())[0]


@pytest.mark.parametrize("env_id", [BOX, cannula_env.TASK_ENV_IDS[0]])
def test_goal_error_option_is_refused_by_flat_observations(env_id):
    with pytest.raises(ValueError, match="observe_goal_delta is only for the goal envs"):
        make(env_id, observe_goal_delta=True)
    with pytest.raises(ValueError, match="observe_goal_delta is only for the goal envs"):
        cannula_env.validate_env_kwargs(env_id, {"observe_goal_delta": True})
    with pytest.raises(ValueError, match="observe_goal_delta must be a bool"):
        make(GOAL, observe_goal_delta=1)


@pytest.mark.parametrize("env_id", [GOAL, cannula_env.TASK_ENV_IDS[2],
                                    cannula_env.TASK_ENV_IDS[2] + ":clearance"])
@pytest.mark.parametrize("robot", [None, "family"])
def test_model_step_observed_is_the_jacobian_baselines_step(env_id, robot):
    """observe_model_step: ``model_step`` is clip(P (desired - achieved)) with P the observed
    least-squares inverse of the solver's tip Jacobian; on solver dynamics it is exactly the
    resolved-rate action of JacobianTracker at the same state (both from the env's
    model_jacobian; float32 rounding of P and of the goals: 1e-5 of an action unit). Family
    robots: absent tubes' rows are zero. With the constrained env's observe_clearance both steps
    are kept clear of the obstacles (safe_step on the model's clearances). The env passes both
    checkers."""
    from cannula_env.baselines import JacobianTracker
    from cannula_env.reach import model_step

    kw = {} if robot is None else {"robot": robot}
    env_id, _, clearance = env_id.partition(":")
    if clearance:  # the constrained env's step kept clear of its obstacles, like the baseline's
        kw.update(observe_clearance=True, path_clearance=[-0.004, -0.002])
    env = make(env_id, observe_model_step=True, **kw)
    _passes_both_checkers(env)
    obs, _ = env.reset(seed=2)
    ctrl = JacobianTracker(avoid_obstacles=bool(clearance)).bind(env)
    u = env.unwrapped
    moved = False
    bound = 0  # steps where the clearance constraints changed the step
    for _ in range(40 if clearance else 4):
        k = u.action_space.shape[0]
        assert obs["model_inverse"].shape == (3 * k,) and obs["model_step"].shape == (k,)
        np.testing.assert_array_equal(obs["model_step"], model_step(obs))
        np.testing.assert_allclose(obs["model_step"], ctrl(obs), rtol=0, atol=1e-5)
        absent = np.concatenate([np.arange(u.n, u.slots), u.slots + np.arange(u.n, u.slots)])
        assert not obs["model_inverse"].reshape(k, 3)[absent].any()
        if clearance:
            rows = obs["model_clearance"].reshape(-1, 1 + k)
            assert not rows[:, 1 + absent].any()  # absent tubes move nothing
            plain = model_step({key: v for key, v in obs.items() if key != "model_clearance"})
            bound += bool(np.abs(obs["model_step"] - plain).max() > 1e-3)
        moved |= bool(np.abs(obs["model_step"]).max() > 0.1)
        obs, _, terminated, truncated, _ = env.step(obs["model_step"])
        if terminated or truncated:
            break
    assert moved  # the goal is far enough for a step that the test can tell from zero
    assert bound or not clearance  # the avoiding steps were compared where they avoid


def test_model_step_option_is_refused_where_the_goal_is_not_a_tip_position():
    for env_id in (BOX, *cannula_env.TASK_ENV_IDS[:2]):  # flat, path, pose
        with pytest.raises(ValueError, match="observe_model_step is only for the goal envs"):
            make(env_id, observe_model_step=True)
        with pytest.raises(ValueError, match="observe_model_step is only for the goal envs"):
            cannula_env.validate_env_kwargs(env_id, {"observe_model_step": True})
    with pytest.raises(ValueError, match="observe_model_step must be a bool"):
        make(GOAL, observe_model_step="yes")
    with pytest.raises(ValueError, match="observe_model_step is not supported by the native"):
        gym.make_vec(GOAL, num_envs=2, dynamics="solver", observe_model_step=True)


@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_rgb_array_render_draws_robot_and_goal(env_id):
    from gymnasium.utils.passive_env_checker import env_render_passive_checker

    env = make(env_id, render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=3)
    frame = env_render_passive_checker(env.unwrapped)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    green = (frame[..., 1] > 120) & (frame[..., 0] < 80) & (frame[..., 2] < 100)
    red = (frame[..., 0] > 150) & (frame[..., 1] < 60) & (frame[..., 2] < 60)
    assert green.sum() > 0, "goal not drawn"
    assert red.sum() > 0, "tip not drawn"
    for _ in range(5):
        env.step(np.ones(env.action_space.shape, np.float32))
    assert not np.array_equal(env.render(), frame)
    env.close()
    env.close()  # closing twice is allowed


def test_human_render_without_display_fails_cleanly(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = make(render_mode="human")
    with pytest.raises(RuntimeError, match="display"):
        env.reset(seed=0)
    env.close()


# ---------------------------------------------------------------------- determinism, pickling
NOISY = dict(observation_noise_tip=2e-4, observation_noise_rotation=0.01,
             observation_noise_translation=1e-4, actuation_noise_rotation=0.01,
             actuation_noise_translation=1e-4,
             domain_randomization={"youngs_modulus": 0.1, "precurvature": 0.1})


@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_seeded_rollouts_are_identical(env_id):
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 6)).astype(np.float32)
    r1 = rollout(make(env_id, **NOISY), 7, actions)
    r2 = rollout(make(env_id, **NOISY), 7, actions)
    r3 = rollout(make(env_id, **NOISY), 8, actions)
    for a, b in zip(r1, r2, strict=True):
        assert gym.utils.env_checker.data_equivalence(a, b)
    assert not np.array_equal(flat(r1[-1][0]), flat(r3[-1][0]))


def test_pickle_round_trip():
    env = make(GOAL, **NOISY, goal_tolerance=2e-3)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert clone.config == env.unwrapped.config
    o1, _ = env.unwrapped.reset(seed=11)
    o2, _ = clone.reset(seed=11)
    assert gym.utils.env_checker.data_equivalence(o1, o2)
    a = np.full(6, 0.3, np.float32)
    assert gym.utils.env_checker.data_equivalence(env.unwrapped.step(a), clone.step(a))


def test_vector_envs_sync_and_subprocess_agree():
    kw = dict(SOLVER, max_episode_steps=5)
    # "module:id" imports cannula_env in the spawned workers, which registers the ids
    fns = [lambda: gym.make(f"cannula_env:{GOAL}", **kw) for _ in range(2)]
    sync = gym.vector.SyncVectorEnv(fns)
    sub = gym.vector.AsyncVectorEnv(fns, context="spawn")
    try:
        o_sync, _ = sync.reset(seed=[1, 2])
        o_sub, _ = sub.reset(seed=[1, 2])
        assert gym.utils.env_checker.data_equivalence(o_sync, o_sub)
        rng = np.random.default_rng(0)
        for _ in range(7):  # crosses the time limit (autoreset)
            act = rng.uniform(-1, 1, (2, 6)).astype(np.float32)
            s = sync.step(act)
            a = sub.step(act)
            for x, y in zip(s[:4], a[:4], strict=True):
                assert gym.utils.env_checker.data_equivalence(x, y)
        assert sub.call("tolerance") == (1e-3, 1e-3)
    finally:
        sync.close()
        sub.close()


# ---------------------------------------------------------------------- observations
def test_box_observation_layout():
    env = make()
    obs, info = env.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, info = env.step(env.action_space.sample())
    n = 3
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    np.testing.assert_allclose(obs[:n] ** 2 + obs[n:2 * n] ** 2, 1.0, atol=1e-6)
    np.testing.assert_allclose(obs[:n], np.cos(info["rotations"]), atol=1e-6)
    np.testing.assert_allclose(obs[2 * n:3 * n], info["translations"], atol=1e-7)
    tip, goal, err = obs[3 * n:3 * n + 3], obs[3 * n + 3:3 * n + 6], obs[3 * n + 6:]
    np.testing.assert_allclose(tip, info["tip_position"], atol=1e-7)
    np.testing.assert_allclose(goal, info["goal"], atol=1e-7)
    np.testing.assert_allclose(err, goal - tip, atol=1e-7)
    assert info["tip_error"] == pytest.approx(np.linalg.norm(info["goal"] - info["tip_position"]))


def test_goal_observation_does_not_depend_on_desired_goal():
    env = make(GOAL)
    o1, _ = env.reset(seed=5, options={"goal": [0.01, 0.0, 0.1]})
    o2, _ = env.reset(seed=5, options={"goal": [-0.02, 0.01, 0.05]})
    np.testing.assert_array_equal(o1["observation"], o2["observation"])
    np.testing.assert_array_equal(o1["achieved_goal"], o2["achieved_goal"])
    assert not np.array_equal(o1["desired_goal"], o2["desired_goal"])
    for key, box in env.observation_space.spaces.items():
        assert o1[key].dtype == np.float32 and box.contains(o1[key])


def test_observations_are_fresh_copies():
    env = make(GOAL)
    o1, _ = env.reset(seed=0)
    o2, _, _, _, info = env.step(np.zeros(6, np.float32))
    for k in o1:
        assert not np.shares_memory(o1[k], o2[k])
    tip = info["tip_position"]
    tip[:] = 99.0
    assert not np.any(env.unwrapped.dynamics.tip_position == 99.0)


def test_goals_come_from_the_reachable_workspace():
    env = make()
    p = presets.get("three_tube")
    for seed in range(3):
        _, info = env.reset(seed=seed)
        res = solve(p.robot, info["goal_rotations"], info["goal_translations"])
        assert res.success and res.stable
        np.testing.assert_allclose(res.tip_position, info["goal"], atol=1e-6)
        validate_actuation(p.robot, info["goal_rotations"], info["goal_translations"])


# ---------------------------------------------------------------------- rewards
@pytest.mark.parametrize("reward_type", ["sparse", "dense"])
def test_compute_reward_matches_step_and_batches(reward_type):
    env = make(GOAL, reward_type=reward_type, goal_tolerance=0.02, reward_ctrl_weight=0.1,
               limit_penalty=0.5, reward_success_bonus=1.0)
    u = env.unwrapped
    env.reset(seed=1)
    ags, dgs, infos, rewards = [], [], [], []
    rng = np.random.default_rng(1)
    for _ in range(40):
        obs, r, _, _, info = env.step(rng.uniform(-1.5, 1.5, 6).astype(np.float32))
        assert u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == r
        ags.append(obs["achieved_goal"])
        dgs.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(r)
    ag, dg = np.array(ags), np.array(dgs)
    batch = u.compute_reward(ag, dg, np.array(infos, dtype=object))
    assert batch.shape == (40,)
    np.testing.assert_array_equal(batch, rewards)
    np.testing.assert_array_equal(u.compute_reward(ag, dg, infos), rewards)
    grid = u.compute_reward(ag.reshape(4, 10, 3), dg.reshape(4, 10, 3),
                            np.array(infos, dtype=object).reshape(4, 10))
    np.testing.assert_array_equal(grid, np.reshape(rewards, (4, 10)))
    # relabelled goals (HER): the achieved goal as desired goal gives success
    relabel = u.compute_reward(ag, ag, None)
    np.testing.assert_allclose(relabel, 1.0)  # distance term 0, success bonus 1
    terms = [k for k in infos[0] if k.startswith("reward_")]
    assert set(terms) == {"reward_dist", "reward_success", "reward_ctrl", "reward_snap",
                          "reward_limit"}
    for info, r in zip(infos, rewards, strict=True):
        assert sum(info[k] for k in terms) == pytest.approx(r)


def test_dense_reward_formula():
    env = make(reward_type="dense", reward_dist_weight=50.0)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(6, np.float32))
    assert r == pytest.approx(-50.0 * info["measured_error"])
    assert info["measured_error"] == info["tip_error"]  # no sensor noise configured


def test_terminate_on_success_and_truncation_are_separate():
    env = make(terminate_on_success=True, max_episode_steps=3)
    _, info = env.reset(seed=0)
    env.reset(seed=0, options={"goal": info["tip_position"]})
    _, _, term, trunc, info = env.step(np.zeros(6, np.float32))
    assert info["is_success"] and term and not trunc
    env = make(terminate_on_success=False, max_episode_steps=3)
    _, info = env.reset(seed=0)
    env.reset(seed=0, options={"goal": info["tip_position"] + 0.05})
    flags = [env.step(np.zeros(6, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]


# ---------------------------------------------------------------------- actions and limits
def test_limits_are_enforced_and_reported():
    env = make(initial_state="fixed")
    env.reset(seed=0)
    u = env.unwrapped
    push = np.zeros(6, np.float32)
    push[3:] = 1.0  # advance every tube: the bases reach 0 / the nesting limits
    hits = []
    for _ in range(120):
        _, _, _, _, info = env.step(push)
        a, b = info["rotations"], info["translations"]
        assert u.limits.violations(a, b) == []
        validate_actuation(u.robot, a, b)
        hits.append(info["limit_hits"].copy())
        if info["actuation_limited"]:
            assert info["limit_messages"] and all("translations" in m
                                                  for m in info["limit_messages"])
            np.testing.assert_array_less(info["applied_action"][3:][info["limit_hits"][3:]], 1.0)
    assert np.any(hits)
    assert np.all(info["translations"] <= 0.0)
    # out-of-range actions are clipped and reported; wrong shapes and NaN are errors
    _, _, _, _, info = env.step(np.full(6, 3.0, np.float32))
    assert info["action_out_of_bounds"]
    with pytest.raises(ValueError, match="6 entries"):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(6, np.nan, np.float32))


def test_rotation_limits():
    env = make(rotation_limits=[-0.3, 0.3], initial_state="fixed")
    env.reset(seed=0)
    for _ in range(10):
        _, _, _, _, info = env.step(np.array([1, -1, 1, 0, 0, 0], np.float32))
    np.testing.assert_allclose(info["rotations"], [0.3, -0.3, 0.3])
    assert info["limit_hits"][:3].all() and not info["limit_hits"][3:].any()


def _check_limit_projection(seed, deltas, moving):
    robot = presets.get("three_tube").robot
    lim = ActuationLimits(robot, None, None)
    a, b = lim.sample(np.random.default_rng(seed))
    db = np.where(moving, deltas, 0.0)
    a2, b2, rep = lim.apply(a, b, np.zeros(3), db)
    assert lim.violations(a2, b2) == []
    validate_actuation(robot, a2, b2)
    still = ~np.asarray(moving)
    np.testing.assert_array_equal(b2[still], b[still])  # uncommanded tubes never move
    # a move below the round-off tolerance is no move: it is neither made nor reported
    tiny = np.abs(db) <= lim.translation_tol
    np.testing.assert_array_equal(b2[tiny], b[tiny])
    limited = ~tiny & (b2 != b + db)
    np.testing.assert_array_equal(rep.hit[3:], limited)
    assert len(rep.messages) == int(limited.sum())
    # a stopped tube moved in the commanded direction (or not at all), never backwards
    assert np.all((b2 - b) * np.sign(db) >= 0.0)


@settings(max_examples=examples(60))
@given(st.integers(0, 2**31 - 1),
       st.lists(st.floats(-0.05, 0.05) | st.sampled_from([2.2e-16, -2.2e-16, 1e-15, -1e-15]),
                min_size=3, max_size=3),
       st.lists(st.booleans(), min_size=3, max_size=3))
def test_limit_projection_fuzz(seed, deltas, moving):
    _check_limit_projection(seed, deltas, moving)


def test_limit_projection_round_off_move_is_no_move():
    # tube 2 pushed onto tube 3's base while tube 3 "moves" by -1 ulp: the ulp is round-off,
    # neither a move nor a limit hit
    _check_limit_projection(0, [0.0, 0.046875, -2.220446049250313e-16], [False, True, True])


def test_limit_projection_of_many_rows_is_the_single_one_bit_for_bit():
    # the vector envs project all their rows at once; each row must be what apply() gives it
    robot = presets.get("three_tube").robot
    lim = ActuationLimits(robot, [-1.0, 1.0], None)
    rng = np.random.default_rng(3)
    a, b = lim.sample(rng, 400)
    da = rng.uniform(-0.3, 0.3, (400, 3))
    db = rng.uniform(-0.03, 0.03, (400, 3))
    db[::7] = np.array([2.2e-16, -1e-15, 0.0])  # round-off "moves"
    A, B, H = lim.apply_many(a, b, da, db)
    assert 0.2 < H.any(axis=1).mean() < 1.0  # both free moves and limit hits are exercised
    for i in range(400):
        ai, bi, rep = lim.apply(a[i], b[i], da[i], db[i])
        np.testing.assert_array_equal(A[i], ai)
        np.testing.assert_array_equal(B[i], bi)
        np.testing.assert_array_equal(H[i], rep.hit)
        assert len(rep.messages) == int(rep.hit.sum())


def test_uniform_sampling_respects_boxes():
    robot = presets.get("three_tube").robot
    box = [[-0.17, -0.15], [-0.12, -0.10], [-0.08, -0.07]]
    lim = ActuationLimits(robot, [-1.0, 1.0], box)
    a, b = lim.sample(np.random.default_rng(0), 500)
    assert a.shape == b.shape == (500, 3)
    assert all(lim.is_valid(x, y) for x, y in zip(a, b, strict=True))
    assert np.all(np.abs(a) <= 1.0)
    with pytest.raises(ValueError, match="translation_limits"):
        ActuationLimits(robot, None, [[0.1, 0.2]] * 3)


# ---------------------------------------------------------------------- noise, randomisation
def test_observation_noise_is_applied():
    env = make(observation_noise_tip=1e-3)
    env.reset(seed=0)
    d = []
    for _ in range(200):
        obs, _, _, _, info = env.step(np.zeros(6, np.float32))
        d.append(obs[9:12] - info["tip_position"])
        assert info["measured_error"] != info["tip_error"]
    assert np.std(d) == pytest.approx(1e-3, rel=0.15)


def test_actuation_noise_is_applied():
    env = make(actuation_noise_translation=1e-4, actuation_noise_rotation=0.01,
               initial_state="fixed")
    env.reset(seed=0)
    for _ in range(50):
        _, _, _, _, info = env.step(np.zeros(6, np.float32))
    p = presets.get("three_tube")
    drift_b = info["translations"] - p.beta()
    drift_a = info["rotations"]
    assert 1e-5 < np.abs(drift_b).max() < 5e-3 and 1e-3 < np.abs(drift_a).max() < 0.5
    quiet = make(initial_state="fixed")
    quiet.reset(seed=0)
    _, _, _, _, info = quiet.step(np.zeros(6, np.float32))
    np.testing.assert_array_equal(info["translations"], p.beta())


def test_robot_and_load_draws_leave_the_start_and_goal_of_a_seed_alone():
    # paired evaluations: one seed, the same episode under every condition
    # (a randomised robot's goal is its own tip at the same goal actuation: reachable)
    plain = make(GOAL)
    loaded = make(GOAL, tip_load={"random_force": 0.02})
    varied = make(GOAL, domain_randomization={"youngs_modulus": 0.1, "precurvature": 0.1},
                  tip_load={"random_force": 0.02})
    for seed in (0, 7):
        _, a = plain.reset(seed=seed)
        _, b = varied.reset(seed=seed)
        np.testing.assert_array_equal(a["goal"], loaded.reset(seed=seed)[1]["goal"])
        for key in ("goal_rotations", "goal_translations", "rotations"):
            np.testing.assert_array_equal(a[key], b[key])
        np.testing.assert_array_equal(a["translations"], b["translations"])
        assert np.linalg.norm(b["tip_force"]) > 0 and np.any(
            b["domain_randomization"]["precurvature"] != 1.0)
    # the draws themselves follow the seed
    _, c = varied.reset(seed=7)
    np.testing.assert_array_equal(c["tip_force"], b["tip_force"])
    _, d = varied.reset()  # the next episode of the same stream: new draws
    assert not np.array_equal(d["tip_force"], c["tip_force"])


def test_domain_randomisation_changes_the_simulated_robot():
    w = {"youngs_modulus": 0.2, "shear_modulus": 0.2, "precurvature": 0.2}
    env = make(domain_randomization=w, initial_state="fixed")
    nominal = presets.get("three_tube")
    tips, stiff = [], []
    for seed in range(3):
        _, info = env.reset(seed=seed)
        f = info["domain_randomization"]
        assert set(f) == set(w)
        for k in w:
            assert np.all(np.abs(f[k] - 1.0) <= 0.2) and np.any(f[k] != 1.0)
        robot = env.unwrapped.robot
        np.testing.assert_allclose(robot.bending_stiffness,
                                   nominal.robot.bending_stiffness * f["youngs_modulus"])
        np.testing.assert_allclose(robot.torsional_stiffness,
                                   nominal.robot.torsional_stiffness * f["shear_modulus"])
        assert env.unwrapped.dynamics.robot is robot
        res = solve(robot, np.zeros(3), nominal.beta())
        np.testing.assert_allclose(info["tip_position"], res.tip_position, atol=1e-6)
        tips.append(info["tip_position"])
        stiff.append(robot.bending_stiffness)
        # the goal is reachable by the randomised robot
        g = solve(robot, info["goal_rotations"], info["goal_translations"])
        np.testing.assert_allclose(g.tip_position, info["goal"], atol=1e-6)
    assert np.ptp(np.array(tips), axis=0).max() > 1e-4
    nominal_tip = solve(nominal.robot, np.zeros(3), nominal.beta()).tip_position
    assert not np.allclose(tips[0], nominal_tip, atol=1e-5)


def test_tolerance_curriculum():
    cur = {"start": 0.02, "end": 0.001, "steps": 10, "schedule": "linear"}
    env = make(GOAL, tolerance_curriculum=cur)
    u = env.unwrapped
    assert u.tolerance == 0.02
    env.reset(seed=0)
    tols = [env.step(np.zeros(6, np.float32))[4]["tolerance"] for _ in range(12)]
    np.testing.assert_allclose(tols[:10], 0.02 + (np.arange(1, 11) / 10) * (0.001 - 0.02))
    assert tols[-1] == pytest.approx(0.001)
    # the sparse reward and is_success use the current tolerance
    u.set_curriculum_step(0)
    assert u.compute_reward(np.zeros(3), np.array([0.015, 0, 0]), None) == 0.0
    u.set_curriculum_step(10)
    assert u.compute_reward(np.zeros(3), np.array([0.015, 0, 0]), None) == -1.0
    exp = cannula_env.Curriculum(start=0.02, end=0.001, steps=100, schedule="exponential")
    assert exp.tolerance(50) == pytest.approx(np.sqrt(0.02 * 0.001))


# ---------------------------------------------------------------------- failures, snapping
class _Failing(Dynamics):
    """Wraps a dynamics and fails every step from the k-th on (e.g. a MuJoCo blow-up)."""

    name = "failing"

    def __init__(self, inner, k):
        self.inner, self.k, self.count = inner, k, 0

    def reset(self, robot, rotations, translations):
        self.inner.reset(robot, rotations, translations)

    def step(self, rotations, translations):
        self.count += 1
        if self.count >= self.k:
            return StepResult(ok=False, tip_position=self.inner.tip_position,
                              message="mujoco: simulation unstable (NaN in qacc)")
        return self.inner.step(rotations, translations)

    @property
    def tip_position(self):
        return self.inner.tip_position

    def tube_polylines(self):
        return self.inner.tube_polylines()


def test_dynamics_failure_truncates_with_reason_and_no_nan():
    env = make(GOAL)
    u = env.unwrapped
    u.dynamics = _Failing(u.dynamics, 3)
    env.reset(seed=0)
    for _ in range(2):
        _, _, term, trunc, info = env.step(np.ones(6, np.float32))
        assert not trunc
    before = (info["rotations"], info["translations"], info["tip_position"])
    obs, r, term, trunc, info = env.step(np.ones(6, np.float32))
    assert trunc and not term
    assert "unstable" in info["truncation_reason"] and not info["dynamics_ok"]
    assert np.isfinite(r) and all(np.all(np.isfinite(v)) for v in obs.values())
    for x, y in zip(before, (info["rotations"], info["translations"], info["tip_position"]),
                    strict=True):
        np.testing.assert_array_equal(x, y)  # the state is left unchanged
    np.testing.assert_array_equal(info["applied_action"], 0.0)


def test_solver_failure_is_reported(monkeypatch):
    import solver.tracker as T

    env = make()
    env.reset(seed=0)

    def no_fast_path(*args, **kw):
        return (T.FAST_NOT_CONVERGED,) + (None,) * 6

    def lost(*args, **kw):
        raise RuntimeError("branch ended and no stable equilibrium was found to land on")

    monkeypatch.setattr(T, "step_const", no_fast_path)
    monkeypatch.setattr(T, "track", lost)
    _, r, term, trunc, info = env.step(np.zeros(6, np.float32))
    assert trunc and not term and "no stable equilibrium" in info["truncation_reason"]
    assert np.isfinite(r)


def test_snapping_is_reported_and_penalised():
    # Table 1 pair (L sqrt(a) = 1.9 > pi/2): rotating the wire from theta0 = 0, the stable branch
    # ends at theta0 = 192.29 deg and the robot snaps (solver tests; README reference numbers).
    env = make(GOAL, robot="table1", initial_state="fixed", initial_rotations=[0.0, 0.0],
               initial_translations=[0.0, 0.0], snap_penalty=5.0, max_rotation_step=0.1,
               max_episode_steps=60)
    env.reset(seed=0)
    act = np.array([-1.0, 0.0, 0.0, 0.0], np.float32)  # theta0 = alpha2 - alpha1 grows
    snaps = []
    for k in range(45):
        obs, r, _, trunc, info = env.step(act)
        assert not trunc
        if info["snapped"]:
            snaps.append((k, info))
            assert info["reward_snap"] == -5.0 * info["snaps"]
            assert env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"],
                                                info) == r
    assert len(snaps) == 1
    k, info = snaps[0]
    theta0 = info["rotations"][1] - info["rotations"][0]
    assert np.degrees(theta0) == pytest.approx(192.29, abs=6.0)  # within one 5.7 deg step
    assert info["snap_energy"] > 0 and info["dynamics_fallback"] and info["episode_snaps"] == 1


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize("kw, field", [
    ({"goal_tolerance": -1.0}, "goal_tolerance"),
    ({"reward_type": "shaped"}, "reward_type"),
    ({"dynamics": "pybullet"}, "dynamics"),
    ({"robot": "nope"}, "robot"),
    ({"max_translation_step": 0.0}, "max_translation_step"),
    ({"observation_noise_tip": -0.1}, "observation_noise_tip"),
    ({"domain_randomization": {"length": 0.1}}, "domain_randomization"),
    ({"domain_randomization": {"precurvature": 1.5}}, "domain_randomization"),
    ({"tolerance_curriculum": {"start": 0.001, "end": 0.02}}, "tolerance_curriculum.end"),
    ({"translation_limits": [-0.1, 0.0]}, "translation_limits"),
    ({"goal_sampling": "fixed"}, "goal"),
    ({"initial_state": "fixed", "initial_translations": [0.0, -0.1, 0.0]}, "initial_"),
    ({"segments_per_tube": 2}, "segments_per_tube"),
    ({"mujoco_substeps": 0}, "mujoco_substeps"),
    ({"mujoco_settle": "yes"}, "mujoco_settle"),
    ({"initial_translations": "nope"}, "initial_translations"),
])
def test_config_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        make(**kw)
    with pytest.raises(TypeError):
        cannula_env.EnvConfig(no_such_option=1)


def test_robot_file(tmp_path):
    p = presets.get("table2")
    data = {"name": "pair", "tubes": [
        {"outer_diameter": t.outer_diameter, "inner_diameter": t.inner_diameter,
         "youngs_modulus": t.youngs_modulus, "shear_modulus": t.shear,
         "straight_length": t.straight_length, "curved_length": t.curved_length,
         "precurvature": t.precurvature, "name": t.name} for t in p.robot.tubes],
        "translations": {"default": p.beta().tolist()}}
    path = tmp_path / "pair.json"
    path.write_text(json.dumps(data))
    env = make(GOAL, robot_file=str(path), initial_state="fixed")
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (4,) and obs["observation"].shape == (2 * 3 + 3,)
    ref = solve(p.robot, np.zeros(2), p.beta())
    np.testing.assert_allclose(info["tip_position"], ref.tip_position, atol=1e-6)
    with pytest.raises(ValueError, match="unknown keys"):
        bad = dict(data, tubes=[dict(data["tubes"][0], colour="red"), data["tubes"][1]])
        path.write_text(json.dumps(bad))
        make(robot_file=str(path))


def test_reset_options():
    env = make()
    p = presets.get("three_tube")
    _, info = env.reset(seed=0, options={"rotations": [0.1, 0.2, 0.3],
                                         "translations": p.beta().tolist(),
                                         "goal": [0.0, 0.01, 0.08]})
    np.testing.assert_allclose(info["rotations"], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(info["goal"], [0.0, 0.01, 0.08])
    with pytest.raises(ValueError, match="limits"):
        env.reset(options={"translations": [0.0, -0.1, 0.0]})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"start": 1})


def test_mujoco_dynamics_is_the_default():
    assert cannula_env.EnvConfig().dynamics == "mujoco"


def test_model_equilibrium_follows_the_state_between_resets():
    # model_equilibrium keeps one solve per state: with actuation noise a zero action still
    # moves the robot, and the observer's model must follow the measured actuation (a stale
    # cache would keep the first step's equilibrium); the oracle follows the true one
    env = make(GOAL, observe_model_step=True, actuation_noise_rotation=0.01,
               observation_noise_rotation=0.002)
    u = env.unwrapped
    env.reset(seed=0)
    seen = []
    for _ in range(3):
        eq, true = u.model_equilibrium(), u.model_equilibrium(oracle=True)
        assert eq is u.model_equilibrium()  # the same state: the cached result
        np.testing.assert_array_equal(eq.rotations, u._meas_a)
        np.testing.assert_array_equal(true.rotations, u._a)
        seen.append(eq.result.tip_position.copy())
        env.step(np.zeros(u.action_space.shape, np.float32))
    assert len({tuple(p) for p in seen}) == 3
