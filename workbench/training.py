"""Helpers shared by ``scripts/train.py`` and ``scripts/evaluate.py``."""

from __future__ import annotations

import ast
import json
from typing import Any

__all__ = ["ALGOS", "algo_class", "parse_literal"]

ALGOS = ("sac", "ppo", "td3")


def parse_literal(text: str) -> Any:
    """A Python/JSON literal (``ast.literal_eval``; JSON true/false/null accepted), else the
    bare string. Never ``eval``."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        try:
            return json.loads(text)
        except json.JSONDecodeError:
            return text  # a bare string


def algo_class(name: str, backend: str = "sb3"):
    """The algorithm class of ``name`` (one of :data:`ALGOS`): stable-baselines3's (torch) or
    sbx's (JAX; ``pip install sbx-rl``, the ``jax`` extra), which take the same arguments, HER
    included."""
    if backend == "sbx":
        try:
            import sbx
        except ImportError as exc:
            raise SystemExit(f"--backend sbx needs the sbx-rl package (JAX): {exc}") from exc
        if name not in ("sac", "ppo", "td3"):
            raise SystemExit(f"sbx has no {name!r}")
        return {"sac": sbx.SAC, "ppo": sbx.PPO, "td3": sbx.TD3}[name]
    from stable_baselines3 import PPO, SAC, TD3

    return {"sac": SAC, "ppo": PPO, "td3": TD3}[name]
