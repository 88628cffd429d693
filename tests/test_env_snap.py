"""The snapping benchmark (cannula_env/CannulaReachSnap-v0): the Table 1 pair, coupled past its
bifurcation, with the equilibrium branch observed and snaps as a safety cost."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

import cannula_env  # noqa: E402

ID = cannula_env.SNAP_ENV_ID
TWIST = np.array([1.0, -1.0, 0.0, 0.0], dtype=np.float32)  # turn the tubes against each other


def _branch(obs) -> float:
    o = obs["observation"]
    return float(np.arctan2(o[7], o[6]))  # after cos(alpha) (2), sin(alpha) (2), beta (2)


@pytest.mark.parametrize("dynamics", ["solver", "mujoco"])
def test_check_env(dynamics):
    env = gym.make(ID, dynamics=dynamics)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (2 * 2 + 2 + 2 + 3,)
    d = env.unwrapped.dynamics.distal_angles
    assert _branch(obs) == pytest.approx(np.angle(np.exp(1j * (d[1] - d[0]))), abs=1e-6)
    env.close()


def test_turning_past_the_fold_snaps_once_and_jumps_the_branch():
    """Seed 1 starts 2.56 rad apart on the full overlap; turning the tubes against each other at
    0.2 rad per step crosses the fold (about 3.6 rad apart): one snap, where the observed branch
    jumps (by ~3 rad: to the other stable state); elsewhere it moves continuously (faster next
    to the fold, where d theta(L) / d theta(0) grows without bound: 0.41 rad in the last step
    before it)."""
    env = gym.make(ID, dynamics="solver")
    obs, _ = env.reset(seed=1)
    prev, costs, jumps = _branch(obs), [], []
    for _ in range(40):
        obs, _, _, _, info = env.step(TWIST)
        b = _branch(obs)
        costs.append(info["cost"])
        jumps.append(abs(np.angle(np.exp(1j * (b - prev)))))
        prev = b
        assert info["cost"] == info["snaps"]
    env.close()
    k = int(np.argmax(costs))
    assert sum(costs) == 1.0 and costs[k] == 1.0
    assert jumps[k] > 2.0 and jumps[k] > 5 * max(jumps[:k] + jumps[k + 1:])


def test_native_vector_env_matches_single_envs():
    venv = gym.make_vec(ID, num_envs=2, dynamics="solver")
    assert type(venv).__name__ == "CannulaReachVectorEnv"
    obs, _ = venv.reset(seed=[1, 2])
    singles = [gym.make(ID, dynamics="solver") for _ in range(2)]
    sobs = [e.reset(seed=s)[0] for e, s in zip(singles, (1, 2), strict=True)]
    for i, o in enumerate(sobs):
        np.testing.assert_allclose(obs["observation"][i], o["observation"], atol=1e-6)
    for _ in range(35):
        obs, _, _, _, info = venv.step(np.tile(TWIST, (2, 1)))
        steps = [e.step(TWIST) for e in singles]
        for i, (o, _, _, _, inf) in enumerate(steps):
            np.testing.assert_allclose(obs["observation"][i], o["observation"], atol=1e-6)
            assert info["cost"][i] == inf["cost"]
    venv.close()
    for e in singles:
        e.close()


def test_observe_branch_is_validated():
    with pytest.raises(ValueError, match="observe_branch"):
        cannula_env.EnvConfig(observe_branch="yes")


def _episode(env, seed, ctrl):
    """Last info of an episode from ``seed`` under the JacobianTracker ``ctrl``."""
    obs, _ = env.reset(seed=seed)
    ctrl.bind(env)
    while True:
        obs, _, terminated, truncated, info = env.step(ctrl(obs))
        if terminated or truncated:
            return info


def test_observed_stability_keeps_the_model_step_off_the_fold():
    # observe_stability: model_stability is the model's stability determinant (0 at the fold)
    # with its gradient, and model_step is the plain resolved-rate step projected onto the
    # damped constraint (safe_step). The Jacobian baseline with the same constraint
    # (avoid_snaps, the default when the env observes stability) does not snap on these seeded
    # goals, where without it it snaps once in each (seeds of a scan of 0..29 where it snapped)
    from cannula_env.baselines import JacobianTracker
    from cannula_env.reach import model_step
    from cannula_env.safety import STABILITY, safe_step

    env = gym.make(ID, dynamics="solver", observe_model_step=True, observe_stability=True)
    check_env(env.unwrapped, skip_render_check=True)
    u = env.unwrapped
    obs, _ = env.reset(seed=9)
    rows = obs["model_stability"]
    assert rows.shape == (1 + 4,)
    assert rows[0] == pytest.approx(u.model_equilibrium().result.stability_det, rel=1e-6)
    assert rows[0] < STABILITY.influence and np.any(rows[1:] != 0)  # near the fold: constrained
    plain = model_step({k: v for k, v in obs.items() if k != "model_stability"})
    np.testing.assert_array_equal(obs["model_step"], safe_step(plain, (rows, STABILITY)))
    for seed in (9, 13):
        assert _episode(env, seed, JacobianTracker(avoid_snaps=False))["episode_snaps"] >= 1
        assert _episode(env, seed, JacobianTracker())["episode_snaps"] == 0
    with pytest.raises(ValueError, match="observe_stability needs observe_model_step"):
        gym.make(ID, observe_stability=True)
    with pytest.raises(ValueError, match="observe_stability must be a bool"):
        gym.make(ID, observe_model_step=True, observe_stability="yes")
    with pytest.raises(ValueError, match="avoid_snaps must be a bool or None"):
        JacobianTracker(avoid_snaps=1)


def test_model_stability_predicts_the_determinant_after_a_small_step():
    # the gradient is d det / d action: a real env step of 0.05 action units (a random
    # direction) changes the determinant as predicted to within 3 % (the forward difference of
    # 0.02 units and the step's second-order term; measured 0.1-0.6 %)
    from cannula_env.safety import STABILITY

    env = gym.make(ID, dynamics="solver", observe_model_step=True, observe_stability=True)
    u = env.unwrapped
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(20):
        env.reset(seed=seed)
        rows = u.model_stability(oracle=True)
        if rows[0] >= STABILITY.influence:  # far from the fold: no gradient computed
            assert not np.any(rows[1:])
            continue
        checked += 1
        d = rng.normal(size=4)
        a = (0.05 * d / np.abs(d).max()).astype(np.float32)
        env.step(a)
        change = rows[1:] @ a
        after = u.model_stability(oracle=True)[0]
        assert abs(after - (rows[0] + change)) <= 0.03 * abs(change) + 1e-4, (seed, after, change)
    assert checked >= 3
