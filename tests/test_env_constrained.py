"""CannulaReachConstrained-v0: checkers on both dynamics, seeded scenes and their guarantees, the
reported clearance (closed form on a straight robot), collisions on and off the backbone, the
terminate option, and rewards (compute_reward batched, HER relabelling)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import gymnasium as gym
import gymnasium.utils.env_checker
import numpy as np
import pytest
from _checkers import tiny_her_sac
from test_env_tasks import check  # Gymnasium's check_env with no warnings allowed

import cannula_env
from cannula_env.constrained import backbones
from cannula_env.goals import PlacementError
from cannula_env.obstacles import Obstacles, clearances, point_segment_distance
from solver import solve

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from constrained_baseline import avoiding_action, greedy_action  # noqa: E402 - the scripted baseline

ENV = "cannula_env/CannulaReachConstrained-v0"
KINDS = ("spheres", "capsules", "channel")


def make(**kw):
    kw.setdefault("dynamics", "solver")
    return gym.make(ENV, **kw)


# ---------------------------------------------------------------------- registration, checkers
def test_registered_and_listed():
    assert ENV in cannula_env.TASK_ENV_IDS and ENV in cannula_env.ALL_ENV_IDS
    assert gym.spec(ENV).max_episode_steps == cannula_env.MAX_EPISODE_STEPS


@pytest.mark.parametrize("kind", KINDS)
def test_check_env_solver(kind):
    check(make(obstacles=kind))


def test_check_env_mujoco():
    pytest.importorskip("mujoco")
    env = make(dynamics="mujoco", initial_state="fixed")  # settled start cached
    check(env)
    obs, info = env.reset(seed=1)
    # the clearance is the rod's own backbone's
    rod = env.unwrapped.dynamics.tube_polylines()
    assert info["min_clearance"] == clearances(env.unwrapped.obstacles, rod,
                                               env.unwrapped.tube_radii).min()
    _, _, _, _, info = env.step(env.action_space.sample())
    assert info["dynamics_ok"] and "collision" in info
    env.close()


@pytest.mark.parametrize("kind", ("spheres", "channel"))
def test_family_robots_get_scenes_for_their_own_tubes(kind):
    env = make(robot="family", obstacles=kind)
    check(env)
    counts = set()
    for seed in range(6):
        _, info = env.reset(seed=seed)
        u = env.unwrapped
        counts.add(info["n_tubes"])
        radii = np.array([0.5 * t.outer_diameter for t in u.robot.tubes])
        np.testing.assert_array_equal(u.tube_radii, radii)  # this episode's tubes
        # the scene is clear of the start backbone with the margin, for these tubes
        start = u.dynamics.tube_polylines()
        assert len(start) == info["n_tubes"] == u.robot.n
        assert clearances(u.obstacles, start, radii).min() >= u.task.margin - 1e-12
    assert len(counts) >= 2


def test_a_family_design_without_a_scene_is_redrawn_not_raised():
    # Some random family designs (about one in 15 here) cannot hold a channel about their start
    # (strongly curved tubes: every nearby actuation's channel misses the start backbone). The
    # reset then takes another design and says so in info; the scene it returns is clear of
    # the start for the design it kept. Episodes that needed no redraw carry no such key.
    env = make(robot="family", obstacles="channel")
    _, info = env.reset(seed=1020)  # this seed's first design has no channel in 200 draws
    u = env.unwrapped
    assert info["placement_redraws"] >= 1
    radii = np.array([0.5 * t.outer_diameter for t in u.robot.tubes])
    start = u.dynamics.tube_polylines()
    assert clearances(u.obstacles, start, radii).min() >= u.task.margin - 1e-12
    _, info = env.reset(seed=0)
    assert "placement_redraws" not in info


def test_one_robot_without_a_scene_raises_and_is_not_redrawn():
    # only family designs are drawn again: with one robot the reset's scene comes from its
    # start and np_random, and a scene that cannot be placed is an error naming the options
    env = make(obstacles="channel", placement_tries=1)
    with pytest.raises(PlacementError, match="no goal and obstacles placed in 1 draws"):
        env.reset(seed=0)


# ---------------------------------------------------------------------- scenes
@pytest.mark.parametrize("kind", KINDS)
def test_seeded_reset_is_deterministic(kind):
    a, b = make(obstacles=kind), make(obstacles=kind)
    oa, ia = a.reset(seed=7)
    ob, ib = b.reset(seed=7)
    assert gym.utils.env_checker.data_equivalence(oa, ob)
    assert np.array_equal(ia["obstacles"].starts, ib["obstacles"].starts)
    act = a.action_space.sample()
    assert gym.utils.env_checker.data_equivalence(a.step(act), b.step(act))
    oc, _ = b.reset(seed=8)
    assert not np.array_equal(oc["observation"], oa["observation"])


@pytest.mark.parametrize("kind", ("spheres", "capsules"))
def test_obstacles_beside_the_path_and_clear_of_start_and_goal(kind):
    env = make(obstacles=kind, count=[2, 4], path_clearance=[0.001, 0.003])
    u = env.unwrapped
    r_in = u.tube_radii[0]
    for seed in range(6):
        obs, info = env.reset(seed=seed)
        obst = info["obstacles"]
        assert 2 <= len(obst) <= 4 and obst.kind == kind
        assert np.array_equal(obs["observation"][3 * u.n + 4:].reshape(4, 8)[:, 7],
                              np.arange(4) < len(obst))
        goal = solve(u.robot, info["goal_rotations"], info["goal_translations"])
        assert np.allclose(goal.tip_position, info["goal"], atol=1e-12)
        # the goal's backbone and the start's clear every obstacle by the 1 mm margin
        assert clearances(obst, backbones(goal), u.tube_radii).min() >= 1e-3
        assert info["min_clearance"] >= 1e-3 and not info["collision"]
        # the straight tip path passes within path_clearance of each surface (counted with
        # the innermost radius): exactly its offset for a sphere, at least it for a capsule
        d = point_segment_distance(obst.starts, info["tip_position"], info["goal"]) \
            if kind == "spheres" else np.array([
                point_segment_distance(np.linspace(obst.starts[k], obst.ends[k], 200),
                                       info["tip_position"], info["goal"]).min()
                for k in range(len(obst))])
        gap = d - obst.radii - r_in
        assert np.all(gap >= 0.001 - 1e-12)
        if kind == "spheres":
            assert np.all(gap <= 0.003 + 1e-12)


def test_channel_holds_start_and_goal():
    env = make(obstacles="channel", channel_points=12)
    u = env.unwrapped
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        ch = info["obstacles"]
        assert len(ch) == 11 and np.all(ch.radii == 0.005)
        goal = solve(u.robot, info["goal_rotations"], info["goal_translations"])
        # the centreline runs along the goal's backbone from the exit to the goal tip
        assert np.allclose(ch.starts[0], 0.0, atol=1e-15)
        assert np.allclose(ch.ends[-1], goal.tip_position, atol=1e-12)
        assert clearances(ch, backbones(goal), u.tube_radii)[0] >= 1e-3
        assert info["min_clearance"] >= 1e-3
        # the goal actuation is the start's within the offsets
        assert np.all(np.abs(info["goal_rotations"] - info["rotations"]) <= 0.6 + 1e-12)
        assert np.all(np.abs(info["goal_translations"] - info["translations"]) <= 0.01 + 1e-12)


def test_reported_clearance_straight_robot_closed_form(tmp_path):
    # two straight tubes along z: the outer (radius 0.95 mm) to 30 mm, the inner (0.4 mm) to
    # 50 mm; the solver's backbone is the z axis exactly (zero curvature)
    tube = {"youngs_modulus": 6e10, "poisson_ratio": 0.33, "curved_length": 0.0,
            "precurvature": 0.0}
    robot = {"name": "straight", "tubes": [
        {"outer_diameter": 0.8e-3, "inner_diameter": 0.5e-3, "straight_length": 0.2, **tube},
        {"outer_diameter": 1.9e-3, "inner_diameter": 1.5e-3, "straight_length": 0.15, **tube}],
        "translations": {"default": [-0.15, -0.12]}}
    path = tmp_path / "straight.json"
    path.write_text(json.dumps(robot))
    env = make(robot_file=str(path), initial_state="fixed")
    x0, rad, r_in, r_out = 0.006, 0.002, 0.4e-3, 0.95e-3
    # beside the outer tube, beside the inner tube only, and ahead of the tip (off the axis)
    sph = Obstacles.spheres([[x0, 0, 0.02], [0, x0, 0.04], [0.003, 0, 0.056]], [rad, rad, 0.001])
    obs, info = env.reset(seed=0, options={"obstacles": sph, "goal": [0, 0, 0.05]})
    cap = [np.hypot(0.003, 0.056 - z) - 0.001 - r_in for z in (0.05, 0.052, 0.054)]
    expect = [x0 - rad - r_out, x0 - rad - r_in, cap[0]]  # the tip's end cap for the third
    assert np.allclose(info["clearances"], expect, rtol=0, atol=1e-15)
    assert info["min_clearance"] == pytest.approx(expect[0], abs=1e-15)
    assert obs["observation"][6 + 3] == np.float32(info["min_clearance"])
    # extend the inner tube 2 mm per step: the third sphere's clearance follows the tip cap
    for k in (1, 2):
        _, _, _, _, info = env.step(np.array([0, 0, 1, 0], np.float32))
        assert info["tip_position"][2] == pytest.approx(0.05 + 0.002 * k, abs=1e-12)
        assert np.allclose(info["clearances"], expect[:2] + [cap[k]], rtol=0, atol=1e-12)


# ---------------------------------------------------------------------- collisions
def _replay(env, seed, actions, **reset_options):
    env.reset(seed=seed, options=reset_options or None)
    return [env.step(a) for a in actions]


def _on_later_backbone(env, seed, actions) -> np.ndarray:
    """The point of the inner backbone after ``actions`` farthest from the start body."""
    env.reset(seed=seed)
    u = env.unwrapped
    start = u.dynamics.tube_polylines()
    for a in actions:
        env.step(a)
    inner = u.dynamics.tube_polylines()[0]
    gap = clearances(Obstacles.spheres(inner, np.full(len(inner), 1e-9)), start, u.tube_radii)
    assert gap.max() > 2e-3  # the robot moved away from the start there
    return inner[int(np.argmax(gap))]


def test_collision_on_the_backbone_and_never_far():
    env = make()
    actions = [np.array([1, -1, 0.5, 1, 0.5, 0.2], np.float32)] * 12
    point = _on_later_backbone(env, 3, actions)
    on = Obstacles.spheres([point], [0.001])
    out = _replay(env, 3, actions, obstacles=on)
    last = out[-1][4]
    # the sphere's centre lies on the backbone: overlap by its radius plus a tube's radius
    assert last["collision"] and last["cost"] == 1.0
    assert last["min_clearance"] <= -0.001 - env.unwrapped.tube_radii[0] + 1e-12
    assert last["reward_collision"] == -1.0 and not last["is_success"]
    assert last["episode_collisions"] == sum(o[4]["collision"] for o in out) >= 1
    # far away (0.3 m off, beyond every tube's reach): never a collision
    far = Obstacles.spheres([[0.3, 0.3, 0.3]], [0.01])
    out = _replay(env, 3, actions, obstacles=far)
    assert not any(o[4]["collision"] for o in out)
    assert all(o[4]["cost"] == 0.0 and o[4]["min_clearance"] > 0.2 for o in out)


def test_terminate_option_ends_the_episode_at_the_first_collision():
    env = make(collision="terminate", collision_penalty=100.0)
    actions = [np.array([1, -1, 0.5, 1, 0.5, 0.2], np.float32)] * 12
    on = Obstacles.spheres([_on_later_backbone(env, 3, actions)], [0.001])
    env.reset(seed=3, options={"obstacles": on})
    steps = 0
    for a in actions:
        _, reward, terminated, truncated, info = env.step(a)
        steps += 1
        assert terminated == info["collision"]
        if terminated:
            break
    assert terminated and not truncated
    assert info["reward_collision"] == -100.0 and reward == -101.0  # sparse -1, not reached
    # penalty mode: the same steps go on through the collision (the first one at `steps`)
    out = _replay(make(), 3, actions, obstacles=on)
    assert not any(o[2] for o in out)
    assert [o[4]["collision"] for o in out[:steps]] == [False] * (steps - 1) + [True]


def _final_info(env, seed: int, action) -> dict:
    """The last info of an episode of ``env`` from ``seed`` under the controller ``action``."""
    env.reset(seed=seed)
    while True:
        _, _, terminated, truncated, info = env.step(action(env))
        if terminated or truncated:
            return info


def test_obstacles_blocking_the_path_stop_a_greedy_controller():
    # spheres on the straight tip path (negative path clearance): the scripted baseline's
    # Jacobian controller heads straight for the goal and runs into them; the goal itself
    # stays collision-free
    env = make(path_clearance=[-0.004, -0.002], count=[2, 2], radius=[0.004, 0.006],
               max_episode_steps=60)
    hits = 0
    for seed in range(6):
        info = _final_info(env, seed, greedy_action)
        hits += info["episode_collisions"] > 0
        if info["episode_collisions"]:
            assert not info["is_success"]
    # measured: 3 of these 6 episodes collide (the others skirt the spheres: the tip's path
    # under a clipped least-squares step is not the straight line)
    assert hits >= 2
    # the same step kept clear of the obstacles to first order (safe_step on the model's
    # clearances): measured 0 of 6. Not a guarantee: the constraints are linearised, and the
    # damper leaves half the clearance above the margin for their curvature within one step
    avoided = reached = 0
    for seed in range(6):
        info = _final_info(env, seed, avoiding_action)
        avoided += info["episode_collisions"] == 0
        reached += info["is_success"]
    assert avoided >= 5 and reached >= 3


def test_model_clearance_predicts_the_clearance_after_a_step():
    # the gradient rows of model_clearance (oracle: the solver dynamics' own equilibrium) are d
    # clearance / d action: the clearance after a real env step of a = 0.1 (a random direction)
    # matches c + g . a to within 5 % of the change. Forward differences of 0.02 action units
    # and the second-order term of a 0.1 step each leave about 1 %; measured 0.1-2.5 %.
    env = make(path_clearance=[-0.004, -0.002], count=[2, 2], radius=[0.004, 0.006])
    u = env.unwrapped
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(6):
        env.reset(seed=seed)
        actions = []
        for _ in range(40):  # approach until an obstacle is near
            rows = u.model_clearance(oracle=True)
            near = (rows[:2, 0] < 5e-3) & (rows[:2, 0] > 0)
            if near.any():
                break
            actions.append(greedy_action(env))
            env.step(actions[-1])
        else:
            continue
        c0, g = rows[:2, 0], rows[:2, 1:]
        assert rows.shape == (2, 1 + u.action_space.shape[0])
        d = rng.normal(size=g.shape[1])
        a = (0.1 * d / np.abs(d).max()).astype(np.float32)
        info = env.step(a)[-1]
        change = g @ a
        err = info["clearances"][:2] - (c0 + change)
        assert np.all(np.abs(err[near]) <= 0.05 * np.abs(change[near]) + 1e-7), (seed, err, change)
        checked += 1
    assert checked >= 5


# ---------------------------------------------------------------------- rewards
def test_success_needs_a_clean_episode():
    env = make()
    u = env.unwrapped
    g = np.array([0.0, 0.01, 0.07])
    assert u.compute_reward(g, g, {"episode_collisions": 0}) == 0.0
    assert u.compute_reward(g, g, {"episode_collisions": 2}) == -1.0
    assert u.compute_reward(g, g, None) == 0.0
    dense = make(reward_type="dense", reward_success_bonus=5.0).unwrapped
    assert dense.compute_reward(g, g, {"episode_collisions": 0}) == 5.0
    assert dense.compute_reward(g, g + [0.001, 0, 0], {"episode_collisions": 1,
                                                       "reward_collision": -1.0}) == \
        pytest.approx(-0.1 - 1.0, rel=1e-14)


def test_compute_reward_batched_and_her_relabelled_equal_the_envs():
    kw = dict(reward_ctrl_weight=0.1, collision_penalty=2.0, path_clearance=[-0.004, -0.002],
              count=[2, 2], radius=[0.004, 0.006], goal_tolerance=3e-3)
    env = make(**kw)
    u = env.unwrapped
    obs, info0 = env.reset(seed=3)  # collides (the greedy controller test above)
    start = {"rotations": info0["rotations"], "translations": info0["translations"]}
    actions, ag, dg, infos, rewards = [], [], [], [], []
    for _ in range(40):
        a = greedy_action(env)
        obs, reward, _, _, info = env.step(a)
        assert reward == u.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        actions.append(a)
        ag.append(obs["achieved_goal"])
        dg.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(reward)
    assert any(i["collision"] for i in infos)  # the relabelling meets the collision terms
    ag, dg, infos = np.array(ag), np.array(dg), np.array(infos)
    assert np.array_equal(u.compute_reward(ag, dg, infos), rewards)
    assert np.array_equal(u.compute_reward(ag.reshape(4, 10, 3), dg.reshape(4, 10, 3),
                                           infos.reshape(4, 10)).reshape(-1), rewards)
    # HER: relabel with achieved goals (a reached step among them), then replay the episode
    # with that goal in the same scene: the env's rewards are the relabelled ones
    for k in (5, 39):
        goal = ag[k].astype(np.float64)
        relabelled = u.compute_reward(ag, np.broadcast_to(ag[k], ag.shape), infos)
        replayed = _replay(make(**kw), 3, actions, obstacles=info0["obstacles"], goal=goal,
                           **start)
        assert np.array_equal([o[1] for o in replayed], relabelled)
        assert relabelled[k] == (0.0 if infos[k]["episode_collisions"] == 0 else -1.0) \
            - 0.1 * float(np.sum(actions[k].astype(float) ** 2)) - 2.0 * infos[k]["collision"]


# ---------------------------------------------------------------------- options
@pytest.mark.parametrize(("kw", "field"), [
    ({"obstacles": "boxes"}, "obstacles"),
    ({"count": [0, 2]}, "count"),
    ({"count": [3, 2]}, "count"),
    ({"count": [1, 9]}, "count"),
    ({"radius": [0.01, 0.001]}, "radius"),
    ({"radius": 0.01}, "radius"),
    ({"path_fraction": [0.5, 1.5]}, "path_fraction"),
    ({"margin": -1e-3}, "margin"),
    ({"channel_radius": 0.0}, "channel_radius"),
    ({"obstacles": "channel", "channel_radius": 0.0015}, "channel_radius"),
    ({"channel_points": 1}, "channel_points"),
    ({"collision": "stop"}, "collision"),
    ({"collision_penalty": -1.0}, "collision_penalty"),
    ({"goal_sampling": "fixed", "goal": [0, 0, 0.1]}, "goal_sampling"),
])
def test_bad_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        make(**kw)
    if "channel_radius" not in kw or kw["channel_radius"] == 0.0:
        if "goal_sampling" not in kw:
            with pytest.raises(ValueError, match=field):
                cannula_env.validate_env_kwargs(ENV, dict(kw))


def test_reset_options():
    env = make()
    with pytest.raises(ValueError, match="needs obstacles"):
        env.reset(seed=0, options={"goal": [0, 0, 0.1]})
    on_exit = Obstacles.spheres([[0, 0, 0.001]], [0.002])
    with pytest.raises(ValueError, match="collide with the start"):
        env.reset(seed=0, options={"obstacles": on_exit})
    with pytest.raises(ValueError, match="rows"):
        env.reset(seed=0, options={"obstacles": Obstacles.spheres(np.ones((4, 3)),
                                                                   np.ones(4))})
    channel = make(obstacles="channel")
    _, info = channel.reset(seed=0)
    with pytest.raises(ValueError, match="needs its goal"):
        channel.reset(seed=0, options={"obstacles": info["obstacles"]})
    with pytest.raises(ValueError, match="rows of channel"):
        channel.reset(seed=0, options={"obstacles": Obstacles.spheres([[0.3, 0, 0]], [0.01])})
    # the same channel and goal again: the same scene
    again, _ = channel.reset(seed=0, options={"obstacles": info["obstacles"].as_dict(),
                                              "goal": info["goal"]})
    assert np.array_equal(again["desired_goal"], info["goal"].astype(np.float32))
    far = Obstacles.spheres([[0.3, 0.3, 0.3]], [0.01])
    obs, info = env.reset(seed=0, options={"obstacles": far.as_dict()})
    assert np.array_equal(info["obstacles"].starts, far.starts)
    assert np.allclose(obs["observation"][3 * 3 + 4:3 * 3 + 12],
                       [0.3, 0.3, 0.3, 0.3, 0.3, 0.3, 0.01, 1.0])


@pytest.mark.slow  # ~10 s: SAC construction and 60 steps with updates
def test_consistent_her_buffer_rewards_are_compute_reward_of_stored_infos():
    env = make(collision_penalty=2.0, path_clearance=[-0.004, -0.002], count=[2, 2],
               radius=[0.004, 0.006], max_episode_steps=20)
    model = tiny_her_sac(env)
    buf = model.replay_buffer
    n = buf.pos if not buf.full else buf.buffer_size
    infos = buf.infos[:n, 0]
    # the stored step infos carry the terms compute_reward reads
    assert all("episode_collisions" in i and "reward_collision" in i for i in infos)
    samples = buf.sample(64, env=None)
    r = samples.rewards.cpu().numpy().reshape(-1)
    ag = samples.next_observations["achieved_goal"].cpu().numpy()
    dg = samples.observations["desired_goal"].cpu().numpy()
    # sparse goal term in {-1, 0} plus a collision term in {-2, 0}; every sample is one of
    # these sums, and it is 0 only when the relabelled goal is reached in a clean episode
    assert set(np.round(r, 6)) <= {0.0, -1.0, -2.0, -3.0}
    reached = np.linalg.norm(ag - dg, axis=1) <= env.unwrapped.tolerance
    assert np.all(r[~reached] <= -1.0)


def test_observed_clearance_keeps_the_model_step_clear():
    # observe_clearance: model_clearance holds the model's linearised constraints, and
    # model_step is the plain resolved-rate step projected onto them (safe_step), which changes
    # it near the obstacles; followed as a policy it collides less than the plain step does
    from cannula_env.reach import model_step
    from cannula_env.safety import CLEARANCE, safe_step

    kw = dict(path_clearance=[-0.004, -0.002], count=[2, 2], radius=[0.004, 0.006],
              observe_model_step=True, max_episode_steps=60)
    env = make(observe_clearance=True, **kw)
    check(env)
    plain_env = make(**kw)
    assert "model_clearance" not in plain_env.observation_space.spaces
    changed = 0
    hits = {True: 0, False: 0}
    for seed in range(4):
        for safe, e in ((True, env), (False, plain_env)):
            obs, _ = e.reset(seed=seed)
            while True:
                if safe:
                    plain = model_step({k: v for k, v in obs.items() if k != "model_clearance"})
                    kept = safe_step(plain, (obs["model_clearance"], CLEARANCE))
                    np.testing.assert_array_equal(obs["model_step"], kept)
                    changed += bool(np.abs(obs["model_step"] - plain).max() > 1e-3)
                obs, _, terminated, truncated, info = e.step(obs["model_step"])
                if terminated or truncated:
                    break
            hits[safe] += info["episode_collisions"] > 0
    assert changed > 0 and hits[True] < hits[False]
    with pytest.raises(ValueError, match="observe_clearance needs observe_model_step"):
        make(observe_clearance=True)
    with pytest.raises(ValueError, match="observe_clearance needs observe_model_step"):
        cannula_env.validate_env_kwargs(ENV, {"observe_clearance": True})
    with pytest.raises(ValueError, match="observe_clearance must be a bool"):
        make(observe_clearance=1, observe_model_step=True)
