"""Gymnasium's and stable-baselines3's env checkers, with no warning allowed; a tiny SAC + HER
run for the tests of what the replay buffer stores."""

from __future__ import annotations

import warnings

import pytest


def check_env_clean(env, sb3: bool = True) -> None:
    """Run Gymnasium's ``check_env`` (render checks aside: the render tests draw frames) and,
    with ``sb3`` and stable-baselines3 installed, SB3's; each must pass without a warning."""
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    if not sb3:
        return
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env.unwrapped, warn=True)
    assert [str(w.message) for w in caught] == []


def tiny_her_sac(env, steps: int = 60):
    """SAC with :class:`cannula_env.sb3.ConsistentHerReplayBuffer` on ``env``, trained for
    ``steps`` steps with a few updates (a 16-unit network): its replay buffer holds real and
    relabelled transitions to check rewards on."""
    sb3 = pytest.importorskip("stable_baselines3")
    from cannula_env.sb3 import ConsistentHerReplayBuffer

    model = sb3.SAC("MultiInputPolicy", env, replay_buffer_class=ConsistentHerReplayBuffer,
                    replay_buffer_kwargs={"n_sampled_goal": 4,
                                          "goal_selection_strategy": "future"},
                    learning_starts=40, batch_size=16, train_freq=20, gradient_steps=1,
                    policy_kwargs={"net_arch": [16]}, seed=0, device="cpu")
    model.learn(steps)
    return model
