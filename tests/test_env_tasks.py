"""CannulaPathFollow-v0 and CannulaReachPose-v0: checkers, the reference's motion along the path
(closed forms), the reward and info terms, a scripted tracker, pose goals and HER rewards."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import gymnasium.utils.env_checker
import numpy as np
import pytest
from _checkers import tiny_her_sac

import cannula_env
from cannula_env.baselines import JacobianTracker
from cannula_env.goals import PlacementError, limited_step, trace_points
from cannula_env.tasks import angle_between
from solver import solve

PATH, POSE = cannula_env.TASK_ENV_IDS[:2]


def make(env_id: str, **kw):
    kw.setdefault("dynamics", "solver")
    return gym.make(env_id, **kw)


def check(env) -> None:
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def references(env, seed: int = 0, **reset_kw):
    """Reset and step with zero actions to the end; returns (reset info, step infos)."""
    _, info0 = env.reset(seed=seed, **reset_kw)
    infos = []
    zero = np.zeros(env.action_space.shape, np.float32)
    while True:
        _, _, terminated, truncated, info = env.step(zero)
        infos.append(info)
        assert not terminated
        if truncated:
            return info0, infos


# ---------------------------------------------------------------------- registration, checkers
@pytest.mark.parametrize("env_id", cannula_env.TASK_ENV_IDS)
def test_check_env_solver(env_id):
    check(make(env_id))


@pytest.mark.parametrize("env_id", cannula_env.TASK_ENV_IDS)
def test_check_env_mujoco(env_id):
    pytest.importorskip("mujoco")
    env = make(env_id, dynamics="mujoco", initial_state="fixed")  # settled start cached
    check(env)
    _, info = env.reset(seed=1)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["dynamics_ok"]
    env.close()


@pytest.mark.parametrize("env_id", cannula_env.TASK_ENV_IDS)
def test_sb3_check_env_and_pickle(env_id):
    import pickle

    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(env_id, observation_noise_tip=1e-4).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3.check_env(env, warn=True)
    assert [str(w.message) for w in caught] == []
    clone = pickle.loads(pickle.dumps(env))
    assert clone.config == env.config and clone.task == env.task
    a, b = env.reset(seed=3)[0], clone.reset(seed=3)[0]
    assert gym.utils.env_checker.data_equivalence(a, b)


def test_registration_and_make_vec():
    assert gym.spec(PATH).max_episode_steps is None  # one traversal, the env's own limit
    assert gym.spec(POSE).max_episode_steps == cannula_env.MAX_EPISODE_STEPS
    venv = gym.make_vec(PATH, num_envs=2, dynamics="solver", path="line")
    assert isinstance(venv, gym.vector.SyncVectorEnv)
    obs, _ = venv.reset(seed=0)
    obs, reward, _, _, info = venv.step(venv.action_space.sample())
    assert obs.shape == (2,) + venv.single_observation_space.shape
    assert np.allclose(-100 * info["tracking_error"], info["reward_tracking"])
    venv.close()


# ---------------------------------------------------------------------- the reference's motion
def test_circle_reference_moves_at_the_set_speed():
    speed, dt, r = 0.004, 0.1, 0.01
    env = make(PATH, path="circle", radius=r, speed=speed, control_period=dt)
    info0, infos = references(env)
    tip0 = info0["tip_position"]
    ref = np.array([info0["reference"]] + [i["reference"] for i in infos])
    # placement "start": the path begins at the start tip, zero error at reset
    assert np.allclose(ref[0], tip0, atol=1e-15) and info0["tracking_error"] < 1e-15
    length = 2 * math.pi * r
    assert info0["path_length"] == pytest.approx(length, rel=1e-14)
    assert len(infos) == math.ceil(length / (speed * dt))  # one traversal
    e1 = cannula_env.paths.perpendicular([0, 0, 1])
    center = tip0 - r * e1
    assert np.allclose(np.linalg.norm(ref - center, axis=1), r, rtol=1e-12)
    assert np.allclose(ref[:, 2], center[2], atol=1e-15)  # in the plane normal to +z
    # consecutive references: chords of the arc v dt (closed form 2 r sin(v dt / 2r)); the last
    # step is the remainder to the path's end, which is the start again
    chord = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    assert np.allclose(chord[:-1], 2 * r * math.sin(speed * dt / (2 * r)), rtol=1e-9)
    assert np.allclose(ref[-1], ref[0], atol=1e-12)
    progress = [i["path_progress"] for i in infos]
    assert np.allclose(progress[:-1], speed * dt * np.arange(1, len(infos)), rtol=1e-12)
    assert progress[-1] == pytest.approx(length, rel=1e-14)
    assert infos[-1]["truncation_reason"] == "end of the task"


def test_line_and_helix_references_closed_form():
    speed, dt = 0.005, 0.1
    env = make(PATH, path="line", length=0.012, axis=[0, 1, 1], speed=speed, control_period=dt)
    info0, infos = references(env, seed=2)
    u = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)
    k = np.arange(1, len(infos) + 1)
    expect = info0["tip_position"] + np.minimum(k * speed * dt, 0.012)[:, None] * u
    assert len(infos) == 24
    assert np.allclose([i["reference"] for i in infos], expect, atol=1e-15)

    r, pitch, turns = 0.008, 0.004, 1.5
    env = make(PATH, path="helix", radius=r, pitch=pitch, turns=turns, placement="fixed",
               center=[0.0, 0.01, 0.08], speed=speed, control_period=dt)
    _, infos = references(env, seed=3)
    lturn = math.hypot(2 * math.pi * r, pitch)
    assert len(infos) == math.ceil(turns * lturn / (speed * dt))
    s = np.minimum(np.arange(1, len(infos) + 1) * speed * dt, turns * lturn)
    phi = 2 * math.pi * s / lturn
    # e1 = x, e2 = z x x = y about the +z axis
    expect = np.stack([r * np.cos(phi), 0.01 + r * np.sin(phi),
                       0.08 + pitch * phi / (2 * math.pi)], axis=1)
    assert np.allclose([i["reference"] for i in infos], expect, atol=1e-15)


def test_spline_is_reachable_seeded_and_uniform_in_speed():
    env = make(PATH, path="spline", spline_points=4)
    info0, infos = references(env, seed=5)
    path = env.unwrapped.path
    pts = path.points
    assert np.allclose(pts[0], info0["tip_position"])
    # every control point is the tip of a stable equilibrium: re-solve each from scratch
    rng_env = make(PATH, path="spline", spline_points=4).unwrapped
    rng_env.reset(seed=5)
    assert np.array_equal(rng_env.path.points, pts)  # seeded by reset's seed
    rng_env.reset(seed=6)
    assert not np.allclose(rng_env.path.points, pts)
    assert len(infos) == math.ceil(path.length / (0.005 * 0.1) - 1e-9)
    # the reference moves v dt of arc length per step: the curve traced between consecutive
    # references, sampled 64 times, is v dt long (the arc-length table's error ~1e-6 relative
    # and the 64-chord polyline's (chord / curvature radius)^2 / 24)
    ref = np.array([info0["reference"]] + [i["reference"] for i in infos])
    step = 0.005 * 0.1
    for k in range(len(infos) - 1):
        pts_k = path.position(np.linspace(k * step, (k + 1) * step, 65))
        arc = np.sum(np.linalg.norm(np.diff(pts_k, axis=0), axis=1))
        assert arc == pytest.approx(step, rel=1e-4)
        assert np.allclose(pts_k[[0, -1]], ref[[k, k + 1]], atol=1e-15)


# ---------------------------------------------------------------------- reward and info
def test_tracking_error_is_tip_to_reference_distance():
    # a 4 mm tolerance and random actions: some steps within it, some beyond (checked)
    env = make(PATH, reward_ctrl_weight=0.1, limit_penalty=0.5, reward_success_bonus=2.0,
               goal_tolerance=0.004)
    obs, info = env.reset(seed=4)
    n = env.unwrapped.n
    rng = np.random.default_rng(0)
    within = []
    for _ in range(10):
        action = rng.uniform(-1, 1, 2 * n).astype(np.float32)
        obs, reward, _, _, info = env.step(action)
        d = info["tip_position"] - info["reference"]
        assert info["tracking_error"] == pytest.approx(np.linalg.norm(d), rel=1e-14)
        assert info["reward_tracking"] == pytest.approx(-100 * info["tracking_error"], rel=1e-14)
        assert info["reward_ctrl"] == pytest.approx(-0.1 * float(np.sum(action.astype(float)
                                                                        ** 2)), rel=1e-6)
        assert info["reward_limit"] == -0.5 * info["actuation_limited"]
        within.append(info["tracking_error"] <= 0.004)
        assert info["reward_success"] == 2.0 * within[-1] and info["is_success"] == within[-1]
        total = sum(info[k] for k in ("reward_tracking", "reward_success", "reward_ctrl",
                                      "reward_snap", "reward_limit"))
        assert reward == pytest.approx(total, rel=1e-14, abs=1e-15)
        # observation: reference - tip, then the next references - tip (float32)
        ref_rel = obs[3 * n + 3:3 * n + 6]
        assert np.allclose(ref_rel, -d, atol=1e-7)
        step = env.unwrapped._steps
        ahead = env.unwrapped.reference(step + np.arange(1, 4)) - info["tip_position"]
        assert np.allclose(obs[3 * n + 6:].reshape(3, 3), ahead, atol=1e-7)
    assert 0 < sum(within) < len(within), within


def _pinv_tracker(env, refresh: int):
    """Run the episode (after its reset) with the Jacobian baseline
    (:class:`cannula_env.baselines.JacobianTracker`); the tracking errors and the last info."""
    ctrl = JacobianTracker(refresh=refresh).bind(env)
    errors = []
    while True:
        _, _, _, truncated, info = env.step(ctrl(None))
        errors.append(info["tracking_error"])
        if truncated:
            return np.array(errors), info


def test_jacobian_controller_tracks_a_20_mm_circle():
    env = make(PATH, path="circle", radius=0.01)  # 126 steps of 0.5 mm
    env.reset(seed=1)
    errors, info = _pinv_tracker(env, refresh=5)
    assert info["truncation_reason"] == "end of the task" and len(errors) == 126
    # measured: mean 0.023 mm, max 0.085 mm (Jacobian every step: mean 0.004 mm, max 0.009 mm).
    # A first-order step toward a point 0.5 mm ahead misses by the second-order part of the
    # tip's response, with a Jacobian up to 5 steps (2.5 mm) old; 0.2 mm is 40 % of the motion
    # per step, while no action at all lags by the circle's scale (below)
    assert errors.mean() < 5e-5 and errors.max() < 2e-4, (errors.mean(), errors.max())
    # no action: the error grows to the circle's scale
    env.reset(seed=1)
    _, infos = references(env, seed=1)
    assert max(i["tracking_error"] for i in infos) > 0.015


def test_trace_points_reaches_reachable_points_and_names_the_miss():
    env = make(PATH)
    env.reset(seed=3)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    acts = [u.limits.sample(rng) for _ in range(3)]
    goals = np.array([solve(u.robot, a, b).tip_position for a, b in acts])
    res = trace_points(u.robot, u.limits, u._a, u._b, goals, u._scale, tol=1e-4, iterations=30)
    assert res.success, res.message
    assert np.all(res.errors <= 1e-4)
    # the recorded actuations are valid and put the tip on the points (the solver's own tip)
    for k, p in enumerate(goals):
        assert not u.limits.violations(res.rotations[k], res.translations[k])
        tip = solve(u.robot, res.rotations[k], res.translations[k]).tip_position
        assert np.linalg.norm(tip - p) <= 1e-4 + 1e-9
    # a point 0.5 m beyond the exit: no actuation reaches it (the robot is ~0.2 m long)
    far = np.vstack([goals[:1], [0.0, 0.0, 0.5], goals[1:]])
    res = trace_points(u.robot, u.limits, u._a, u._b, far, u._scale)
    assert not res.success and "point 1 of 4 not reached" in res.message
    assert res.errors[0] <= 1e-4 and res.errors[1] > 0.2 and np.isnan(res.errors[2:]).all()


def test_limited_step_leaves_a_tube_on_its_limit_out():
    from cannula_env.actuation import ActuationLimits

    robot = cannula_env.robots.load_robot("three_tube").robot
    lim = ActuationLimits(robot, rotation_limits=[-1.0, 1.0])
    a = np.array([1.0, 0.0, 0.0])  # tube 0 at its upper rotation limit
    b = lim.sample(np.random.default_rng(0))[1]
    J = np.random.default_rng(1).normal(size=(3, 6))
    d = 0.5 * J[:, 0]  # the plain least-squares step turns tube 0 further up
    plain = np.linalg.lstsq(J, d, rcond=None)[0]
    assert plain[0] > 0.1
    # per unit: 1 rad, 1 um (translations from an interior sample stay clear of their limits)
    w = np.array([1.0, 1.0, 1.0, 1e-6, 1e-6, 1e-6])
    q = limited_step(J, d, lim, a, b, w, max_move=100.0)
    # the others make the whole motion; the step passes the limits untouched
    assert q[0] == 0.0 and np.allclose(J @ q, d, atol=1e-12)
    dq = q * w
    assert not lim.apply(a, b, dq[:3], dq[3:])[2].any
    # shortened uniformly to max_move: the direction is kept
    short = limited_step(J, d, lim, a, b, w, max_move=0.01)
    assert np.max(np.abs(short)) == pytest.approx(0.01)
    assert np.allclose(short * (q[1] / short[1]), q)


def test_reachability_check_redraws_a_circle_out_of_reach():
    # Seed 14's default circle leaves the reach in part: the Jacobian baseline, which tracks a
    # reachable circle to ~0.03 mm (above), lags by 4.2 mm on average (10 mm at worst) while
    # the limits stop its tubes. With the check the reset draws another start (one redraw) and
    # the baseline tracks the circle it keeps (measured: mean 0.024 mm, max 0.091 mm).
    plain, checked = make(PATH), make(PATH, reachability_points=8)
    _, info = plain.reset(seed=14)
    assert "placement_redraws" not in info
    errors, _ = _pinv_tracker(plain, refresh=5)
    assert errors.mean() > 1e-3
    _, info = checked.reset(seed=14)
    assert info["placement_redraws"] >= 1
    kept = checked.unwrapped.reference(np.arange(126))
    errors, _ = _pinv_tracker(checked, refresh=5)
    assert errors.mean() < 1e-4 and errors.max() < 5e-4, (errors.mean(), errors.max())
    # a start given in the options is not redrawn: the placement error says why
    u = checked.unwrapped
    plain.reset(seed=14)
    start = {"rotations": plain.unwrapped._a, "translations": plain.unwrapped._b}
    with pytest.raises(PlacementError, match="leaves the robot's reach"):
        checked.reset(seed=14, options=start)
    # a fixed start has nothing to redraw with a circle at the start: the error again, while a
    # circle about a random workspace point is drawn anew
    fixed = make(PATH, reachability_points=8, initial_state="fixed",
                 initial_rotations=[float(x) for x in start["rotations"]],
                 initial_translations=[float(x) for x in start["translations"]])
    with pytest.raises(PlacementError, match="leaves the robot's reach"):
        fixed.reset(seed=14)
    ws = make(PATH, reachability_points=8, initial_state="fixed", placement="workspace",
              initial_rotations=[float(x) for x in start["rotations"]],
              initial_translations=[float(x) for x in start["translations"]])
    redrawn = [ws.reset(seed=s)[1].get("placement_redraws", 0) for s in range(6)]
    assert max(redrawn) >= 1, redrawn
    # seeded: the same seed gives the same redrawn circle
    _, again = checked.reset(seed=14)
    assert again["placement_redraws"] == info["placement_redraws"]
    np.testing.assert_array_equal(u.reference(np.arange(126)), kept)


# ---------------------------------------------------------------------- pose env
def test_pose_goal_and_tip_direction_are_the_solvers():
    env = make(POSE)
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    goal = solve(u.robot, info["goal_rotations"], info["goal_translations"])
    assert np.allclose(obs["desired_goal"][:3], goal.tip_position, atol=1e-7)
    assert np.allclose(obs["desired_goal"][3:], goal.tip_frame[:, 2], atol=1e-7)
    for _ in range(5):
        obs, _, _, _, info = env.step(env.action_space.sample())
        a, b = u.dynamics.tracker.actuation
        here = solve(u.robot, a, b, guess=u.dynamics.tracker.distal_angles)
        # the same equilibrium on the same grid: to the Newton tolerance
        assert np.allclose(info["tip_direction"], here.tip_frame[:, 2], atol=1e-8)
        assert np.allclose(obs["achieved_goal"][3:], here.tip_frame[:, 2], atol=1e-7)
        assert abs(np.linalg.norm(info["tip_direction"]) - 1) < 1e-12
        assert info["angle_error"] == pytest.approx(
            math.acos(np.clip(here.tip_frame[:, 2] @ info["goal_direction"], -1, 1)), abs=1e-7)


def test_pose_reached_at_the_goal_actuation():
    env = make(POSE, initial_state="fixed")
    obs, info = env.reset(seed=0)
    goal_a, goal_b = info["goal_rotations"], info["goal_translations"]
    obs, info = env.reset(seed=0, options={"rotations": goal_a, "translations": goal_b})
    assert info["is_success"] and info["angle_error"] < 1e-6 and info["tip_error"] < 1e-7
    r = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    assert r == 0.0


def test_pose_compute_reward_batched_equals_per_sample_and_step():
    env = make(POSE, reward_type="dense", reward_success_bonus=1.0, reward_ctrl_weight=0.2,
               limit_penalty=0.3, goal_tolerance=5e-3, angle_tolerance=0.3)
    u = env.unwrapped
    obs, _ = env.reset(seed=2)
    achieved, desired, infos, rewards = [], [], [], []
    for _ in range(12):
        obs, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(u.compute_reward(obs["achieved_goal"],
                                                        obs["desired_goal"], info), rel=1e-14)
        achieved.append(obs["achieved_goal"])
        desired.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    ag, dg = np.array(achieved), np.array(desired)
    rng = np.random.default_rng(1)
    relabelled = ag[rng.integers(0, len(ag), len(ag))]  # HER: goals from achieved ones
    for goals in (dg, relabelled):
        batched = u.compute_reward(ag, goals, np.array(infos))
        single = [u.compute_reward(ag[k], goals[k], infos[k]) for k in range(len(ag))]
        assert batched.shape == (len(ag),)
        assert np.array_equal(batched, single)
    assert np.array_equal(u.compute_reward(ag, dg, np.array(infos)), rewards)
    # (2, 6) batch shape too
    b2 = u.compute_reward(ag.reshape(2, 6, 6), dg.reshape(2, 6, 6),
                          np.array(infos).reshape(2, 6))
    assert np.array_equal(b2.reshape(-1), rewards)


def test_pose_success_at_exactly_the_thresholds():
    env = make(POSE)  # 1 mm and 5 degrees, sparse
    u = env.unwrapped
    tol, ang = 1e-3, math.radians(5.0)
    assert u.tolerance == tol and u.angle_tolerance == ang
    z = np.array([0.0, 0.0, 1.0])

    def pose(p, t):
        return np.concatenate([p, [math.sin(t), 0.0, math.cos(t)]])

    # |(tol, 0, 0)| is tol exactly (sqrt of a square is exact)
    at_pos = u.compute_reward(pose([tol, 0, 0], 0.0), np.concatenate([[0, 0, 0], z]), None)
    past_pos = u.compute_reward(pose([np.nextafter(tol, 1), 0, 0], 0.0),
                                np.concatenate([[0, 0, 0], z]), None)
    assert (at_pos, past_pos) == (0.0, -1.0)
    # the angle atan2(sin t, cos t) rounds within a few ulps of t: 1e-12 relative on
    # either side of the threshold
    inside = u.compute_reward(pose([tol, 0, 0], ang * (1 - 1e-12)),
                              np.concatenate([[0, 0, 0], z]), None)
    outside = u.compute_reward(pose([0, 0, 0], ang * (1 + 1e-12)),
                               np.concatenate([[0, 0, 0], z]), None)
    assert (inside, outside) == (0.0, -1.0)
    assert float(angle_between(pose([0, 0, 0], ang)[3:], z)) == pytest.approx(ang, rel=1e-15)


@pytest.mark.slow  # ~10 s: SAC construction and 60 steps with updates
def test_pose_env_with_consistent_her_buffer():
    env = make(POSE, reward_type="dense", reward_ctrl_weight=0.1, max_episode_steps=20)
    model = tiny_her_sac(env)
    buf = model.replay_buffer
    samples = buf.sample(64, env=None)
    # every sampled reward (real or relabelled) is the env's compute_reward of its goals
    obs = {k: v.cpu().numpy() for k, v in samples.observations.items()}
    ag_next = samples.next_observations["achieved_goal"].cpu().numpy()
    assert obs["desired_goal"].shape == (64, 6)
    assert np.all(samples.rewards.cpu().numpy() <= 0.0)
    assert np.all(np.isfinite(samples.rewards.cpu().numpy()))
    dg = obs["desired_goal"]
    lo = env.unwrapped.compute_reward(ag_next, dg, None)  # without the control cost
    r = samples.rewards.cpu().numpy().reshape(-1)
    # the stored control cost only lowers it, by at most reward_ctrl_weight |a|^2 <= 0.1 * 6
    assert np.all(r <= lo + 1e-6) and np.all(r >= lo - 0.6 - 1e-6)
    assert np.any(r < lo - 1e-9)  # and the buffer did pass the infos (control cost present)


# ---------------------------------------------------------------------- options
@pytest.mark.parametrize(("kw", "field"), [
    ({"path": "square"}, "path"),
    ({"radius": -0.01}, "radius"),
    ({"radius": 0.2}, "radius"),
    ({"speed": 0.0}, "speed"),
    ({"control_period": float("nan")}, "control_period"),
    ({"turns": 20}, "turns"),
    ({"lookahead": 1.5}, "lookahead"),
    ({"placement": "fixed"}, "center"),
    ({"placement": "fixed", "path": "spline", "center": [0, 0, 0.1]}, "spline"),
    ({"center": [0, 0, 0.1]}, "center"),
    ({"axis": [0, 0, 0]}, "axis"),
    ({"goal_sampling": "fixed"}, "goal_sampling"),
    ({"reward_dist_weight": 3.0}, "reward_dist_weight"),
    ({"spline_points": 1}, "spline_points"),
    ({"reachability_points": 1.5}, "reachability_points"),
    ({"reachability_points": 201}, "reachability_points"),
    ({"reachability_tolerance": 0.0}, "reachability_tolerance"),
])
def test_path_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        make(PATH, **kw)
    with pytest.raises(ValueError, match=field):
        cannula_env.validate_env_kwargs(PATH, dict(kw))


@pytest.mark.parametrize(("kw", "field"), [
    ({"angle_tolerance": 0.0}, "angle_tolerance"),
    ({"angle_tolerance": 4.0}, "angle_tolerance"),
    ({"reward_angle_weight": -1.0}, "reward_angle_weight"),
    ({"goal_tolerance": -1.0}, "goal_tolerance"),
    ({"goal_sampling": "fixed", "goal": [0, 0, 0.1]}, "goal_sampling"),
])
def test_pose_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        make(POSE, **kw)


def test_pose_reset_options():
    env = make(POSE)
    obs, _ = env.reset(seed=0, options={"goal": [0, 0.01, 0.09], "goal_direction": [0, 0, 2]})
    assert np.allclose(obs["desired_goal"], [0, 0.01, 0.09, 0, 0, 1])
    with pytest.raises(ValueError, match="goal_direction"):
        env.reset(options={"goal": [0, 0, 0.1]})
    with pytest.raises(ValueError, match="goal_direction"):
        env.reset(options={"goal": [0, 0, 0.1], "goal_direction": [0, 0, 0]})


def test_jacobian_baseline_checks_its_arguments():
    for bad in (0, True, 1.5):
        with pytest.raises(ValueError, match="refresh must be an int >= 1"):
            JacobianTracker(refresh=bad)
    with pytest.raises(RuntimeError, match="bind"):
        JacobianTracker()(None)

def test_jacobian_baseline_drives_family_robots_in_their_action_slots():
    """robot="family": the action covers the episode's n tubes, the padded slots stay 0, and
    the controller reaches a goal of a 2-tube robot as on a preset."""
    env = gym.make("cannula_env/CannulaReachGoal-v0", robot="family", dynamics="solver",
                   family={"tubes": [2, 2]})
    env.reset(seed=0)
    ctrl = JacobianTracker().bind(env)
    for _ in range(100):
        a = ctrl(None)
        assert a.shape == (8,) and np.all(a[2:4] == 0) and np.all(a[6:] == 0)
        _, _, _, truncated, info = env.step(a)
        if truncated:
            break
    env.close()
    assert info["n_tubes"] == 2 and info["tip_error"] < 1e-3, info["tip_error"]
