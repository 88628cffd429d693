"""sbx (JAX) SAC: its trained networks convert exactly to stable-baselines3's, the format of the
shipped policies (workbench.training.sb3_policy)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sbx")
torch = pytest.importorskip("torch")

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import sbx  # noqa: E402

import cannula_env  # noqa: E402,F401
from cannula_env.sb3 import ConsistentHerReplayBuffer  # noqa: E402
from workbench.training import sb3_policy  # noqa: E402


@pytest.fixture(scope="module")
def trained():
    env = gym.make("cannula_env/CannulaReachGoal-v0", dynamics="solver", max_episode_steps=20,
                   reward_type="dense")
    model = sbx.SAC("MultiInputPolicy", env, replay_buffer_class=ConsistentHerReplayBuffer,
                    learning_starts=40, batch_size=32, policy_kwargs={"net_arch": [32, 16]},
                    seed=0)
    model.learn(120)  # 80 updates: the parameters are no longer the initial ones
    return env, model


def _obs(env, n):
    rng = np.random.default_rng(1)
    batch = [env.observation_space.sample() for _ in range(n)]
    obs = {k: np.stack([b[k] for b in batch]).astype(np.float32) for k in batch[0]}
    # the sampled boxes are huge (unbounded spaces): bring them to the trained scale
    return {k: (v / np.maximum(1.0, np.abs(v).max(axis=0))) * rng.uniform(0.5, 2.0)
            for k, v in obs.items()}


def test_converted_actor_gives_the_same_actions(trained):
    env, model = trained
    pol = sb3_policy(model)
    obs = _obs(env, 64)
    ours, _ = pol.predict(obs, deterministic=True)
    theirs, _ = model.predict(obs, deterministic=True)
    # float32 networks evaluated by XLA and by torch: rounding of ~1e-7 relative per layer
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
    assert np.std(theirs) > 1e-3  # not a constant (saturated or untrained) actor


def test_converted_critics_give_the_same_values(trained):
    env, model = trained
    pol = sb3_policy(model)
    obs = _obs(env, 16)
    act = np.random.default_rng(2).uniform(-1, 1, (16, 6)).astype(np.float32)
    flat = np.concatenate([obs[k] for k in env.observation_space.keys()], axis=1)
    qs = model.policy.qf_state
    for params, critic in ((qs.params, pol.critic), (qs.target_params, pol.critic_target)):
        theirs = np.asarray(jax.jit(model.policy.qf.apply)(params, flat, act))[..., 0]
        with torch.no_grad():
            t_obs = {k: torch.as_tensor(v) for k, v in obs.items()}
            ours = np.stack([q.numpy()[:, 0] for q in critic(t_obs, torch.as_tensor(act))])
        np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)


def test_sb3_models_are_returned_as_they_are(trained):
    from stable_baselines3 import SAC

    env, _ = trained
    model = SAC("MultiInputPolicy", env, replay_buffer_class=ConsistentHerReplayBuffer,
                learning_starts=10, policy_kwargs={"net_arch": [8]})
    assert sb3_policy(model) is model.policy


def test_box_observation_policies_convert_too():
    """MlpPolicy (a Box observation: CannulaPathFollow-v0) converts as MultiInputPolicy does."""
    env = gym.make("cannula_env/CannulaPathFollow-v0", dynamics="solver")
    model = sbx.SAC("MlpPolicy", env, learning_starts=40, batch_size=32,
                    policy_kwargs={"net_arch": [32, 16]}, seed=0)
    model.learn(120)
    pol = sb3_policy(model)
    rng = np.random.default_rng(3)
    obs = rng.uniform(-1, 1, (64,) + env.observation_space.shape).astype(np.float32)
    ours, _ = pol.predict(obs, deterministic=True)
    theirs, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(ours, theirs, atol=1e-5)
    assert np.std(theirs) > 1e-3
