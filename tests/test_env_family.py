"""robot="family": a new robot per episode from the seeded design family, padded spaces."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from _checkers import check_env_clean

import cannula_env
from cannula_env import EnvConfig
from cannula_env.actuation import ActuationLimits
from cannula_env.family import (
    MAX_TUBES,
    TUBE_FEATURES,
    FamilyConfig,
    RobotFamily,
    design_split,
    max_design_length,
    nesting_corners,
    tube_features,
)
from solver import designs, equilibria, solve

F = len(TUBE_FEATURES)
M = MAX_TUBES


def make(env_id="cannula_env/CannulaReachGoal-v0", **kw):
    kw.setdefault("dynamics", "solver")
    return gym.make(env_id, robot="family", **kw)


def keys_by_count(family: RobotFamily, count: int = 40) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for k in range(count):
        out.setdefault(family.design(k).n, []).append(k)
    return out


def joint_slices():
    """Slices of the padded observation's joint part (both envs; without observe_branch)."""
    return {"cos": slice(0, M), "sin": slice(M, 2 * M), "beta": slice(2 * M, 3 * M),
            "features": slice(3 * M, 3 * M + M * F), "mask": slice(3 * M + M * F, 4 * M + M * F)}


# ---------------------------------------------------------------------- configuration
@pytest.mark.parametrize("kw, field", [
    ({"family": {"tubes": [1, 3]}}, "family.tubes"),
    ({"family": {"tubes": [3, 2]}}, "family.tubes"),
    ({"family": {"split": "test"}}, "family.split"),
    ({"family": {"heldout_fraction": 0.0}}, "family.heldout_fraction"),
    ({"family": {"size": 0}}, "family.size"),
    ({"family": {"max_coupling": -1.0}}, "family.max_coupling"),
    ({"family": {"colour": 1}}, "unknown keys"),
    ({"initial_state": "fixed"}, "initial_state"),
    ({"translation_limits": [[-0.1, 0.0]] * 3}, "translation_limits"),
    ({"initial_rotations": [0.0, 0.0]}, "initial_rotations"),
    ({"rotation_limits": [[-1, 1], [-1, 1]]}, "rotation_limits"),
])
def test_bad_family_options_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        EnvConfig(robot="family", **kw)


def test_family_option_needs_robot_family():
    with pytest.raises(ValueError, match="family is only used with robot='family'"):
        EnvConfig(robot="three_tube", family={})
    cfg = EnvConfig(robot="family", family={"split": "heldout", "size": 5})
    assert cfg.family_config == FamilyConfig(split="heldout", size=5)
    assert EnvConfig(**cfg.to_dict()) == cfg  # JSON-style kwargs round trip


def test_native_vector_env_refuses_family_sync_works():
    with pytest.raises(ValueError, match="robot='family' is not supported by the native"):
        gym.make_vec("cannula_env/CannulaReachGoal-v0", num_envs=2, robot="family",
                     dynamics="solver")
    venv = gym.make_vec("cannula_env/CannulaReachGoal-v0", num_envs=2,
                        vectorization_mode="sync", robot="family", dynamics="solver")
    obs, info = venv.reset(seed=0)
    obs, *_ , info = venv.step(venv.action_space.sample())
    assert obs["observation"].shape == (2, 4 * M + M * F + 3)
    assert info["tube_mask"].shape == (2, M)  # infos stack: per-tube entries are padded
    venv.close()


# ---------------------------------------------------------------------- checkers
@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_check_env_solver(env_id):
    check_env_clean(make(env_id))


@pytest.mark.parametrize("env_id", ["cannula_env/CannulaPathFollow-v0",
                                    "cannula_env/CannulaReachPose-v0"])
def test_task_envs_take_the_family(env_id):
    env = make(env_id)
    check_env_clean(env, sb3=False)
    counts = {env.reset(seed=s)[1]["n_tubes"] for s in range(6)}
    assert len(counts) > 1


def test_check_env_mujoco():  # ~2 s on a quiet core, 7 s at load 7
    env = make(dynamics="mujoco", family={"size": 4})
    check_env_clean(env, sb3=False)
    u = env.unwrapped
    seen = set()
    for seed in range(4):  # the model is rebuilt for each new robot
        _, info = env.reset(seed=seed)
        seen.add(info["robot_name"])
        assert u.dynamics.robot is u.robot
        obs, *_, info = env.step(env.action_space.sample())
        assert info["dynamics_ok"] and env.observation_space.contains(obs)
    assert u.dynamics.stats["builds"] >= len(seen) > 1


def test_pickle_round_trip():
    env = make(family={"size": 3})
    env.reset(seed=4)
    clone = pickle.loads(pickle.dumps(env))
    a, ia = env.reset(seed=9)
    b, ib = clone.reset(seed=9)
    assert ia["robot_name"] == ib["robot_name"]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


# ---------------------------------------------------------------------- episodes
def rollout(env, seed, steps=15, action_seed=0):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(info["robot_name"], obs)]
    for _ in range(steps):
        obs, r, *_ = env.step(rng.uniform(-1, 1, 2 * M).astype(np.float32))
        out.append((r, obs))
    return out


def test_seeded_rollouts_are_deterministic():
    e1, e2 = make(), make()
    for seed in (0, 5):
        r1, r2 = rollout(e1, seed), rollout(e2, seed)
        assert r1[0][0] == r2[0][0]
        for (x1, o1), (x2, o2) in zip(r1, r2, strict=True):
            assert x1 == x2
            for k in o1:
                np.testing.assert_array_equal(o1[k], o2[k])


def test_successive_resets_draw_new_robots_shape_fixed():
    env = make()
    names, counts, feats = [], set(), []
    obs, _ = env.reset(seed=1)
    shape = obs["observation"].shape
    for _ in range(8):
        obs, info = env.reset()
        names.append(info["robot_name"])
        counts.add(info["n_tubes"])
        feats.append(obs["observation"][joint_slices()["features"]].copy())
        assert obs["observation"].shape == shape and env.observation_space.contains(obs)
    assert len(set(names)) == 8  # 63-bit keys: a repeat would be a bug
    assert counts == {2, 3, 4}
    assert len({f.tobytes() for f in feats}) == 8  # the observation tells the robots apart


def test_finite_family_and_design_option():
    env = make(family={"size": 3})
    names = {env.reset(seed=s)[1]["robot_name"] for s in range(30)}
    assert len(names) == 3
    _, info = env.reset(options={"design": 2})
    assert info["design"] == 2 and info["robot_name"].endswith("_2")
    with pytest.raises(ValueError, match="reset option design"):
        env.reset(options={"design": 3})


# ---------------------------------------------------------------------- split
def test_heldout_disjoint_from_train_by_construction():
    params = {}
    for split in ("train", "heldout"):
        got = set()
        for seed in (0, 1):
            fam = RobotFamily(FamilyConfig(split=split, seed=seed, max_coupling=None))
            for k in range(60):
                r = fam.design(k)
                assert design_split(r) == split
                got.add(tuple((t.outer_diameter, t.inner_diameter, t.youngs_modulus,
                               t.straight_length, t.curved_length) for t in r.tubes))
        params[split] = got
    assert params["train"].isdisjoint(params["heldout"])
    # the split does not depend on the precurvature (the snap-free scaling keeps it)
    r = RobotFamily(FamilyConfig(split="heldout", max_coupling=None)).design(7)
    scaled = type(r)(tuple(t.with_(precurvature=0.3 * t.precurvature) for t in r.tubes))
    assert design_split(scaled) == "heldout"


def test_heldout_share_matches_fraction():
    # 2000 raw designs: the held-out share is binomial with p = 0.2, std 0.009; 4 std allowed
    rng = np.random.default_rng(11)
    split = [design_split(designs.random_design(rng, int(rng.integers(2, 5))))
             for _ in range(2000)]
    share = np.mean([s == "heldout" for s in split])
    assert abs(share - 0.2) < 4 * np.sqrt(0.2 * 0.8 / 2000)


def test_env_split_reaches_the_env():
    for split in ("train", "heldout"):
        env = make(family={"split": split})
        for s in range(4):
            env.reset(seed=s)
            assert design_split(env.unwrapped.robot) == split


# ---------------------------------------------------------------------- padding
@pytest.mark.parametrize("env_id", cannula_env.ENV_IDS)
def test_masks_and_padding_for_2_3_4_tubes(env_id):
    goal_env = env_id.endswith("Goal-v0")
    env = make(env_id, family={"size": 40})
    u = env.unwrapped
    sl = joint_slices()
    by_n = keys_by_count(u.family)
    assert set(by_n) == {2, 3, 4}
    for n, keys in sorted(by_n.items()):
        obs, info = env.reset(seed=0, options={"design": keys[0]})
        o = obs["observation"] if goal_env else obs
        mask = np.r_[np.ones(n), np.zeros(M - n)]
        np.testing.assert_array_equal(o[sl["mask"]], mask)
        np.testing.assert_array_equal(info["tube_mask"], mask)
        assert info["n_tubes"] == n == u.robot.n
        np.testing.assert_allclose(o[sl["cos"]][:n], np.cos(u._a), atol=1e-6)  # float32
        np.testing.assert_allclose(o[sl["beta"]][:n], u._b, atol=1e-7)
        for part in ("cos", "sin", "beta"):
            assert np.all(o[sl[part]][n:] == 0.0)
        feats = o[sl["features"]].reshape(M, F)
        assert np.all(feats[n:] == 0.0) and np.all(feats[:n] > 0) and np.all(feats <= 1.0)
        r = u.robot
        ei = r.bending_stiffness
        np.testing.assert_allclose(feats[:n, 0], [t.curved_length / 0.15 for t in r.tubes],
                                   rtol=1e-6)
        np.testing.assert_allclose(feats[:n, 1], r.straight_lengths / max_design_length(),
                                   rtol=1e-6)
        np.testing.assert_allclose(feats[:n, 2], [t.precurvature / 25.0 for t in r.tubes],
                                   rtol=1e-6)
        np.testing.assert_allclose(feats[:n, 3], ei / ei.sum(), rtol=1e-6)
        np.testing.assert_allclose(feats[:n, 4], [t.outer_diameter / 3e-3 for t in r.tubes],
                                   rtol=1e-6)
        for k in ("rotations", "translations", "goal_rotations", "goal_translations"):
            assert info[k].shape == (M,) and np.all(info[k][n:] == 0.0)
        obs, *_, info = env.step(np.ones(2 * M, np.float32))
        for k in ("applied_action", "limit_hits"):
            assert info[k].shape == (2 * M,)
            assert not np.any(info[k][n:M]) and not np.any(info[k][M + n:])
        assert np.all(info["applied_action"][:n] != 0)


def test_branch_observation_padded():
    env = make(observe_branch=True, family={"size": 40})
    by_n = keys_by_count(env.unwrapped.family)
    for n, keys in by_n.items():
        obs, _ = env.reset(seed=0, options={"design": keys[0]})
        br = obs["observation"][3 * M:3 * M + 2 * (M - 1)].reshape(2, M - 1)
        assert np.all(br[:, n - 1:] == 0.0)
        np.testing.assert_allclose(br[0, :n - 1] ** 2 + br[1, :n - 1] ** 2, 1.0, rtol=1e-6)


def test_absent_tube_actions_have_no_effect():
    e1, e2 = make(family={"size": 40}), make(family={"size": 40})
    key = keys_by_count(e1.unwrapped.family)[2][0]
    o1, _ = e1.reset(seed=3, options={"design": key})
    o2, _ = e2.reset(seed=3, options={"design": key})
    rng = np.random.default_rng(0)
    for _ in range(10):
        a = rng.uniform(-1, 1, 2 * M)
        b = a.copy()
        b[[2, 3, M + 2, M + 3]] = rng.uniform(-5, 5, 4)  # absent slots, even out of bounds
        o1, r1, _, _, i1 = e1.step(a.astype(np.float32))
        o2, r2, _, _, i2 = e2.step(b.astype(np.float32))
        assert r1 == r2 and i1["action_out_of_bounds"] == i2["action_out_of_bounds"] is False
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])
        np.testing.assert_array_equal(i1["applied_action"], i2["applied_action"])


# ---------------------------------------------------------------------- robots and goals
def test_goals_are_tips_of_sampled_valid_actuations():
    env = make(family={"size": 40})
    u = env.unwrapped
    for n, keys in sorted(keys_by_count(u.family).items()):
        _, info = env.reset(seed=n, options={"design": keys[0]})
        a, b = info["goal_rotations"][:n], info["goal_translations"][:n]
        assert u.limits.violations(a, b) == []
        r = solve(u.robot, a, b)
        assert r.success and r.stable
        # the sampler's own solve at that actuation: the same tip up to the Newton tolerance
        np.testing.assert_allclose(r.tip_position, info["goal"], atol=1e-9)


def test_goals_within_reach_of_the_start_in_the_episode():
    """Every sampled goal is reachable within goal_max_steps steps of the largest action: a
    straight-line walk in actuation space from the start, each increment inside the step
    bounds and never stopped by a limit, arrives in ceil(steps_between) steps. Without the
    bound some family goals need more than the episode's 100 steps (the translation ranges of
    long designs exceed 100 x 2 mm)."""
    bounded, free = make(family={"size": 40}), make(family={"size": 40}, goal_max_steps=None)
    far = 0
    for seed in range(40):
        _, info = bounded.reset(seed=seed)
        u = bounded.unwrapped
        n, cfg = u.n, u.config
        a0, b0 = u._a.copy(), u._b.copy()
        a1, b1 = info["goal_rotations"][:n], info["goal_translations"][:n]
        k = u.limits.steps_between(a0, b0, a1, b1, cfg.max_rotation_step,
                                   cfg.max_translation_step)
        assert k <= cfg.goal_max_steps == 80
        # the shorter way round for the unlimited rotations
        da = np.mod(a1 - a0 + np.pi, 2 * np.pi) - np.pi
        steps = int(np.ceil(k - 1e-9))
        a, b = a0, b0
        for _ in range(steps):
            d_a, d_b = da / max(steps, 1), (b1 - b0) / max(steps, 1)
            assert np.all(np.abs(d_a) <= cfg.max_rotation_step * (1 + 1e-9))
            assert np.all(np.abs(d_b) <= cfg.max_translation_step * (1 + 1e-9))
            a, b, rep = u.limits.apply(a, b, d_a, d_b)
            assert not rep.hit.any(), rep.messages
        np.testing.assert_allclose(b, b1, atol=1e-12)
        np.testing.assert_allclose(np.mod(a - a1 + np.pi, 2 * np.pi) - np.pi, 0.0, atol=1e-9)
        _, info = free.reset(seed=seed)
        v = free.unwrapped
        far += v.limits.steps_between(v._a, v._b, info["goal_rotations"][:v.n],
                                      info["goal_translations"][:v.n], cfg.max_rotation_step,
                                      cfg.max_translation_step) > 80
    assert far > 0  # the bound does something on these designs


@pytest.mark.parametrize("value", [0, 2.5, "80", True])
def test_goal_max_steps_checked(value):
    with pytest.raises(ValueError, match="goal_max_steps"):
        make(goal_max_steps=value)


def test_goal_bound_only_redraws():
    """The bound acts by drawing again and by nothing else: a bound no draw exceeds gives the
    same goals as none (the same stream of draws), on a robot where the default redraws."""
    free = gym.make("cannula_env/CannulaReachGoal-v0", robot="table2", dynamics="solver",
                    goal_max_steps=None)
    loose = gym.make("cannula_env/CannulaReachGoal-v0", robot="table2", dynamics="solver",
                     goal_max_steps=1_000_000)
    for seed in range(10):
        np.testing.assert_array_equal(free.reset(seed=seed)[1]["goal"],
                                      loose.reset(seed=seed)[1]["goal"])


@pytest.mark.parametrize("env_id", ["cannula_env/CannulaReachConstrained-v0",
                                    "cannula_env/CannulaReachPose-v0"])
def test_goal_bound_in_the_task_envs(env_id):
    env = gym.make(env_id, dynamics="solver", goal_max_steps=30)
    for seed in range(5):
        _, info = env.reset(seed=seed)
        u = env.unwrapped
        k = u.limits.steps_between(u._a, u._b, info["goal_rotations"], info["goal_translations"],
                                   u.config.max_rotation_step, u.config.max_translation_step)
        assert k <= 30


def test_goal_bound_that_no_draw_meets_names_the_option():
    from cannula_env.goals import PlacementError

    env = gym.make("cannula_env/CannulaReachGoal-v0", dynamics="solver", goal_max_steps=1)
    with pytest.raises(PlacementError, match="goal_max_steps=1"):
        env.reset(seed=0)
    with pytest.raises(ValueError, match="goal_max_steps"):  # path following draws no goal
        gym.make("cannula_env/CannulaPathFollow-v0", dynamics="solver", goal_max_steps=50)


def test_family_designs_snap_free():
    """The pairwise estimate with margin 0.9 holds at 40 fresh random translations per design,
    and anti-aligned rotations (tubes alternately at 0 and pi, where extra equilibria appear
    first) have exactly one stable equilibrium (solver.equilibria). Without the scaling
    (max_coupling=None) 33 of 48 such actuations of 16 designs have two or more."""
    fam = RobotFamily(FamilyConfig(size=10))
    rng = np.random.default_rng(2)
    for k in range(8):
        robot = fam.design(k)
        lim = ActuationLimits(robot)
        _, betas = lim.sample(rng, count=40)
        chi = max(designs.coupling(robot, b).max_ratio for b in betas)
        assert chi < 0.9
        for b in nesting_corners(lim):
            assert designs.coupling(robot, b).max_ratio < 0.9
        a = np.pi * (np.arange(robot.n) % 2)
        for b in betas[:2]:
            stable = [e for e in equilibria(robot, a, b) if e.stable]
            assert len(stable) == 1, (robot.name, b)


def test_without_max_coupling_precurvatures_are_the_family_s():
    raw = RobotFamily(FamilyConfig(max_coupling=None)).design(3)
    scaled = RobotFamily(FamilyConfig()).design(3)
    assert [t.curved_length for t in raw.tubes] == [t.curved_length for t in scaled.tubes]
    ratio = [s.precurvature / r.precurvature for r, s in zip(raw.tubes, scaled.tubes,
                                                              strict=True)]
    np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)  # one common factor f <= 1
    assert 0 < ratio[0] <= 1


def test_solver_kernels_do_not_recompile_per_robot():
    import numba

    from solver import _kernels as K

    def signatures():
        return sum(len(v.signatures) for v in vars(K).values()
                   if isinstance(v, numba.core.registry.CPUDispatcher))

    env = make(family={"size": 40})
    by_n = keys_by_count(env.unwrapped.family)
    env.reset(seed=0, options={"design": by_n[3][0]})
    env.step(env.action_space.sample())
    before = signatures()
    for n in (2, 3, 4):
        for key in by_n[n][:2]:
            env.reset(seed=key, options={"design": key})
            for _ in range(3):
                env.step(env.action_space.sample())
    assert signatures() == before


# ---------------------------------------------------------------------- sampler
def test_nesting_box_sampler_uniform_and_valid(monkeypatch):
    """Both candidate boxes give the same uniform distribution (three_tube, where both work):
    means and standard deviations of 4000 samples agree to 5 standard errors."""
    from solver import presets

    lim = ActuationLimits(presets.get("three_tube").robot)
    draws = {}
    for name, acc in (("box", 0.0), ("nested", 1.0)):
        monkeypatch.setattr(ActuationLimits, "BOX_ACCEPTANCE", acc)
        _, b = lim.sample(np.random.default_rng(0), count=4000)
        assert all(lim.is_valid(np.zeros(3), x) for x in b[:200])
        draws[name] = b
    se = draws["box"].std(axis=0) / np.sqrt(4000)
    assert np.all(np.abs(draws["box"].mean(0) - draws["nested"].mean(0)) < 5 * np.sqrt(2) * se)
    np.testing.assert_allclose(draws["box"].std(0), draws["nested"].std(0), rtol=0.06)


def test_four_tube_sampler_valid():
    robot = RobotFamily(FamilyConfig(tubes=[4, 4], max_coupling=None)).design(0)
    lim = ActuationLimits(robot)
    _, b = lim.sample(np.random.default_rng(1), count=500)
    assert all(lim.is_valid(np.zeros(4), x) for x in b)


def test_tube_features_pad_and_scale():
    robot = RobotFamily(FamilyConfig(tubes=[2, 2])).design(0)
    feats, mask = tube_features(robot)
    assert feats.shape == (M, F) and mask.tolist() == [1, 1, 0, 0]
    assert np.all(feats[2:] == 0.0)


def test_render_follows_the_robot():
    env = make("cannula_env/CannulaReach-v0", render_mode="rgb_array", render_width=64,
               render_height=64, family={"size": 40})
    u = env.unwrapped
    for n, keys in sorted(keys_by_count(u.family).items()):
        env.reset(seed=0, options={"design": keys[0]})
        frame = env.render()
        assert frame.shape == (64, 64, 3) and u._renderer.n == n  # one tube drawn per tube
    env.close()
