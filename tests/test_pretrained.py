"""The shipped policies (cannula_env.pretrained): loading errors, and each shipped policy's
success on fixed goals against the figure its card states.

Export and loading of a freshly trained policy (same actions as the run's model) are checked in
tests/test_env_scripts.py on a tiny training run."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cannula_env import pretrained  # noqa: E402

pytest.importorskip("stable_baselines3")


def test_missing_policy_names_the_env_and_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="env_id='cannula_env/Nope-v0'.*shipped policies"):
        pretrained.load_policy("cannula_env/Nope-v0")


@pytest.mark.parametrize("env_id", pretrained.available())
def test_shipped_policy_reaches_its_stated_success(env_id):
    """20 fixed goals (seeds 0..19) on solver dynamics. The card states the success over 100
    evaluation episodes; over 20 episodes a policy at that rate stays above it minus 0.2 with
    probability > 0.98 (binomial, p >= 0.8), so a lower figure means a broken export or a
    changed environment, not bad luck."""
    policy = pretrained.load_policy(env_id, dynamics="solver")
    stated = policy.card["evaluation"]["solver"]["success"]["1.0 mm"]
    env = policy.make_env()
    steps = policy.card.get("max_episode_steps") or 100
    hits = []
    for k in range(20):
        obs, info = env.reset(seed=k)
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        hits.append(info["tip_error"] <= 1e-3)
    env.close()
    assert np.mean(hits) >= stated - 0.2, (np.mean(hits), stated)
