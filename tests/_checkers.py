"""Gymnasium's and stable-baselines3's env checkers, with no warning allowed."""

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
