"""cannula_env.safety: the projection of a step onto linearised margins (against SLSQP's
projection), the push-out below the margin, several kinds of margin at once, batching, and the
Damper's validation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from cannula_env.safety import CLEARANCE, ITERATIONS, STABILITY, Damper, safe_step


def _rows(h, g):
    """Constraint rows (margin, gradient...) flattened, as the observations hold them."""
    return np.concatenate([np.asarray(h, float)[:, None], np.asarray(g, float)], axis=1).ravel()


def _projection(x, g, lo):
    """min |y - x|^2 s.t. g y >= lo, |y_i| <= 1, by scipy's SLSQP (an independent solver)."""
    m = x.size
    return minimize(lambda v: np.sum((v - x) ** 2), np.zeros(m), jac=lambda v: 2 * (v - x),
                    bounds=[(-1, 1)] * m, method="SLSQP", options={"ftol": 1e-14},
                    constraints=[{"type": "ineq", "fun": lambda v: g @ v - lo,
                                  "jac": lambda v: g}]).x


def test_without_near_margins_the_step_is_only_clipped():
    x = np.array([0.3, -1.7, 2.0, 0.0])
    rows = _rows([CLEARANCE.influence, 1.0], np.ones((2, 4)))  # at or beyond the influence
    clipped = np.clip(x, -1, 1).astype(np.float32)
    np.testing.assert_array_equal(safe_step(x, (rows, CLEARANCE)), clipped)
    np.testing.assert_array_equal(safe_step(x), clipped)


def test_the_step_is_the_projection_onto_the_damped_constraints():
    # random instances whose constraints hold at 0 (margins above the kept margin: lo_j < 0),
    # so the set is not empty. Dykstra's iteration converges linearly; after ITERATIONS sweeps
    # the result matches SLSQP's projection to 2e-5 of an action unit (SLSQP's own tolerance
    # dominates) and satisfies every constraint to rounding
    assert ITERATIONS >= 30
    rng = np.random.default_rng(0)
    active = 0
    for _ in range(40):
        m, k = 6, 3
        x = rng.uniform(-1.5, 1.5, m)
        c = rng.uniform(CLEARANCE.margin + 1e-4, 4e-3, k)
        g = rng.normal(0, 1e-3, (k, m))
        y = safe_step(x, (_rows(c, g), CLEARANCE)).astype(float)
        lo = -CLEARANCE.gain * (c - CLEARANCE.margin)
        assert np.all(g @ y >= lo - 1e-9) and np.all(np.abs(y) <= 1.0)
        np.testing.assert_allclose(y, _projection(x, g, lo), atol=2e-5)
        active += bool(np.any(g @ np.clip(x, -1, 1) < lo))
    assert active >= 10  # most instances really needed the projection


def test_kinds_of_margin_combine_into_one_projection():
    # a clearance and a stability constraint at once: the projection onto both (not one after
    # the other), each with its own damper
    rng = np.random.default_rng(3)
    for _ in range(10):
        x = rng.uniform(-1, 1, 4)
        c, gc = rng.uniform(1e-3, 3e-3, 2), rng.normal(0, 1e-3, (2, 4))
        d, gd = rng.uniform(0.5, 1.2, 1), rng.normal(0, 0.5, (1, 4))
        y = safe_step(x, (_rows(c, gc), CLEARANCE), (_rows(d, gd), STABILITY)).astype(float)
        g = np.concatenate([gc, gd])
        lo = np.concatenate([-CLEARANCE.gain * (c - CLEARANCE.margin),
                             -STABILITY.gain * (d - STABILITY.margin)])
        np.testing.assert_allclose(y, _projection(x, g, lo), atol=2e-5)


def test_below_the_margin_the_step_opens_it_and_batches_are_row_by_row():
    g = np.zeros((1, 2))
    g[0, 0] = 1e-3  # +1 action unit opens the clearance by 1 mm
    c = CLEARANCE.margin - 2e-4  # too close: the step must open it by gain * 0.2 mm
    y = safe_step(np.zeros(2), (_rows([c], g), CLEARANCE))
    np.testing.assert_allclose(y, [CLEARANCE.gain * 0.2, 0.0], atol=1e-6)
    rng = np.random.default_rng(1)
    xs = rng.uniform(-1, 1, (3, 5, 2))
    rows = np.stack([[_rows(rng.uniform(0, 3e-3, 2), rng.normal(0, 1e-3, (2, 2)))
                      for _ in range(5)] for _ in range(3)])
    batched = safe_step(xs, (rows, CLEARANCE))
    assert batched.shape == (3, 5, 2) and batched.dtype == np.float32
    for i in range(3):
        for j in range(5):
            np.testing.assert_array_equal(batched[i, j], safe_step(xs[i, j], (rows[i, j],
                                                                              CLEARANCE)))


def test_damper_validation_names_the_field():
    with pytest.raises(ValueError, match="margin must be < influence"):
        Damper(influence=1.0, margin=1.0, gain=0.5, min_gradient=0.0)
    with pytest.raises(ValueError, match=r"gain must be in \(0, 1\]"):
        Damper(influence=1.0, margin=0.1, gain=0.0, min_gradient=0.0)
    with pytest.raises(ValueError, match="influence must be a finite number"):
        Damper(influence="a", margin=0.1, gain=0.5, min_gradient=0.0)
    with pytest.raises(ValueError, match="min_gradient must be >= 0"):
        Damper(influence=1.0, margin=0.1, gain=0.5, min_gradient=-1.0)


def test_unmovable_margins_and_rows_at_the_influence_do_not_constrain():
    # a margin below its kept value whose gradient is at the differences' resolution gives no
    # direction: it must not push a full step along rounding noise; rows at the influence
    # distance mixed with active ones in a batch constrain only where active
    x = np.array([0.5, -0.5])
    noise = _rows([CLEARANCE.margin - 1e-4], [[1e-9, -1e-9]])
    np.testing.assert_array_equal(safe_step(x, (noise, CLEARANCE)), x.astype(np.float32))
    g = np.array([[1e-3, 0.0]])
    rows = np.stack([_rows([CLEARANCE.influence], g), _rows([CLEARANCE.margin + 1e-4], g)])
    y = safe_step(np.tile([-1.0, 0.0], (2, 1)), (rows, CLEARANCE))
    np.testing.assert_array_equal(y[0], [-1.0, 0.0])  # at the influence: free
    lo = -CLEARANCE.gain * 1e-4
    np.testing.assert_allclose(y[1], [lo / 1e-3, 0.0], atol=1e-6)  # active: stops at the damper


def test_infeasible_margins_end_in_the_box():
    # two opposite constraints, each below its margin, cannot both open: the result is still a
    # point of the action box (Dykstra ends on it), finite, not a blow-up
    g = np.array([[1e-3, 0.0], [-1e-3, 0.0]])
    y = safe_step(np.zeros(2), (_rows([0.0, 0.0], g), CLEARANCE))
    assert np.all(np.isfinite(y)) and np.all(np.abs(y) <= 1.0)


def test_rows_that_do_not_fit_the_step_are_refused():
    with pytest.raises(ValueError, match="constraint 0: rows of shape"):
        safe_step(np.zeros(4), (np.zeros(36), CLEARANCE))  # not whole rows of 1 + 4
    with pytest.raises(ValueError, match="constraint 1: rows of shape"):
        safe_step(np.zeros((2, 2)), (np.zeros((2, 3)), CLEARANCE), (np.zeros((3, 3)), STABILITY))


def _greedy_episodes(env_id, seeds, filtered, **kw):
    """Collision episodes, snaps and successes of the greedy Jacobian baseline (straight for
    the goal, no margin of its own) on solver dynamics, with or without the safety filter."""
    import gymnasium as gym

    import cannula_env  # noqa: F401
    from cannula_env.baselines import JacobianTracker

    env = gym.make(env_id, dynamics="solver", safety_filter=filtered, **kw)
    ctl = JacobianTracker(avoid_obstacles=False, avoid_snaps=False)
    collide = snaps = success = 0
    steps = []  # (min clearance before, after, the filter's report, applied action)
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        ctl.bind(env)
        before = info.get("min_clearance", np.inf)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(ctl(obs))
            snaps += int(info.get("snaps", 0))
            after = info.get("min_clearance", np.inf)
            if filtered:
                steps.append((before, after, info["safety_filter"], info["applied_action"]))
            before = after
            done = term or trunc
        collide += int(info.get("episode_collisions", 0) > 0)
        success += int(info["is_success"])
    env.close()
    return collide, snaps, success, steps


def test_the_safety_filter_keeps_a_greedy_controller_off_the_obstacles():
    """On solver dynamics without noise the filter's model is the dynamics, and its check of
    every step on the model leaves at least half of each clearance above the kept 0.7 mm, so
    no step may end in a collision. The greedy baseline collides in 7 of these 20 scenes on its
    own; filtered, in none, and it reaches more goals (a collision ends the success)."""
    seeds = range(20)
    alone = _greedy_episodes("cannula_env/CannulaReachConstrained-v0", seeds, False)
    kept = _greedy_episodes("cannula_env/CannulaReachConstrained-v0", seeds, True)
    assert alone[0] >= 4  # the scenes do make the greedy controller collide
    assert kept[0] == 0
    assert kept[2] > alone[2]
    # every step the filter checked keeps what the damper allows on the true body (the model
    # is the dynamics here, up to the solvers' tolerances: 1e-6 m covers their tips' spread):
    # at least the kept margin, or, below it, no less than before
    checked = [(c0, c1) for c0, c1, rep, _ in kept[3] if rep["active"] and not rep["held"]]
    assert len(checked) > 50
    for c0, c1 in checked:
        assert c1 >= min(CLEARANCE.margin, c0) - 1e-6, (c0, c1)
    # a held step does not move the robot, and the filter changed some actions
    held = [a for _, _, rep, a in kept[3] if rep["held"]]
    assert held and all(np.all(a == 0.0) for a in held)
    assert any(rep["change"] > 0 for _, _, rep, _ in kept[3])


def test_the_safety_filter_keeps_a_greedy_controller_off_the_fold():
    """The snapping benchmark's robot is coupled past its bifurcation, so the filter keeps the
    stability determinant by default (stability=None); checked on the model, a step cannot
    cross the fold, where the equilibrium snaps. The greedy baseline snaps twice in these 20
    episodes; filtered, never."""
    seeds = range(20)
    alone = _greedy_episodes("cannula_env/CannulaReachSnap-v0", seeds, False)
    kept = _greedy_episodes("cannula_env/CannulaReachSnap-v0", seeds, True)
    assert alone[1] >= 1
    assert kept[1] == 0


def test_the_safety_filter_checks_its_arguments():
    import gymnasium as gym

    with pytest.raises(ValueError, match="safety_filter must be a bool"):
        gym.make("cannula_env/CannulaReachConstrained-v0", dynamics="solver",
                 safety_filter="yes")
    with pytest.raises(ValueError, match="safety_filter is not supported by the native"):
        gym.make_vec("cannula_env/CannulaReachGoal-v0", num_envs=2, dynamics="solver",
                     safety_filter=True)
    env = gym.make("cannula_env/CannulaReachConstrained-v0", dynamics="solver")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must have 6 entries"):
        env.unwrapped.safe_action(np.zeros(4))
