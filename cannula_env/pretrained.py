"""Trained policies shipped with the package, as plain callables ``obs -> action``.

A shipped policy is a folder ``cannula_env/policies/<EnvName>/`` (``<EnvName>`` the registered
id without its namespace, e.g. ``CannulaReachGoal-v0``) holding

* ``policy.zip``: the stable-baselines3 policy network alone (``policy.save``), which loads
  without an environment, a replay buffer or the training algorithm's state;
* ``normalizer.npz``: the observation statistics the policy was trained with (SB3's
  ``VecNormalize``: per observation key ``mean/<key>`` and ``var/<key>``, ``epsilon``,
  ``clip_obs``), applied by the callable itself;
* ``card.json``: what the policy is: ``env_id``, the ``policy_class`` to load ``policy.zip``
  with, the training ``env_kwargs``, the ``fixed``
  keyword arguments the policy cannot do without (the robot, the observation layout), the
  algorithm, the training steps, seed and command, and its measured ``evaluation``.

:func:`load_policy` returns a :class:`PretrainedPolicy`; :func:`save_policy` writes the folder
(``scripts/export_policy.py`` calls it on a training run). Loading needs the ``train`` extra
(stable-baselines3 and torch).

Example::

    import gymnasium as gym
    import cannula_env
    from cannula_env.pretrained import load_policy

    policy = load_policy("cannula_env/CannulaReachGoal-v0", dynamics="mujoco")
    env = policy.make_env()
    obs, info = env.reset(seed=0)
    for _ in range(100):
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        if terminated or truncated:
            break
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PretrainedPolicy", "load_policy", "save_policy", "available", "shipped",
           "policy_folder", "default_robot", "fixed_values", "FIXED_KEYS", "POLICY_DIR"]

#: Folder of the shipped policies.
POLICY_DIR = Path(__file__).resolve().parent / "policies"
_FILES = ("policy.zip", "normalizer.npz", "card.json")
_BOX = "__box__"  # the statistics key of a non-dict observation


def _name(env_id: str) -> str:
    return env_id.split("/")[-1]


def default_robot(env_id: str) -> str:
    """The robot ``env_id`` builds without a ``robot`` argument (its registration's, else
    :class:`cannula_env.EnvConfig`'s default)."""
    import gymnasium as gym  # the ids are registered: the package imported this module

    from .config import EnvConfig

    return str(gym.spec(env_id).kwargs.get("robot", EnvConfig().robot))


def policy_folder(env_id: str, robot: str | None = None) -> Path:
    """Where the policy of ``env_id`` on ``robot`` is shipped: ``policies/<EnvName>`` for the
    id's default robot, ``policies/<EnvName>@<robot>`` for another one (e.g. ``"family"``)."""
    if robot is None or robot == default_robot(env_id):
        return POLICY_DIR / _name(env_id)
    return POLICY_DIR / f"{_name(env_id)}@{robot}"


def shipped() -> tuple[tuple[str, str], ...]:
    """(env id, robot) of every shipped policy."""
    out = []
    if POLICY_DIR.is_dir():
        for d in sorted(POLICY_DIR.iterdir()):
            card = d / "card.json"
            if card.is_file() and all((d / f).is_file() for f in _FILES):
                c = json.loads(card.read_text())
                out.append((c["env_id"], str((c.get("fixed") or {}).get(
                    "robot", default_robot(c["env_id"])))))
    return tuple(out)


def available() -> tuple[str, ...]:
    """Env ids that have a shipped policy (on any robot: :func:`shipped`)."""
    return tuple(dict.fromkeys(env_id for env_id, _ in shipped()))


@dataclass(frozen=True, eq=False)
class PretrainedPolicy:
    """A trained policy with its own observation normalisation.

    Call it with one observation (the env's own: an array, or a dict for goal envs) to get
    the deterministic action in ``Box(-1, 1)``; a batch (leading axis) gives a batch.

    Attributes
    ----------
    env_id : str
        The registered environment the policy was trained on.
    env_kwargs : dict
        Keyword arguments of :func:`make_env`: the training ones, without its curriculum,
        updated with those given to :func:`load_policy`.
    card : dict
        The policy card (see the module docstring).
    """

    env_id: str
    env_kwargs: dict[str, Any]
    card: dict[str, Any]
    _policy: Any = field(repr=False)
    _stats: dict[str, tuple[np.ndarray, np.ndarray]] = field(repr=False)
    _epsilon: float = field(repr=False, default=1e-8)
    _clip: float = field(repr=False, default=10.0)

    def normalize(self, obs: Any) -> Any:
        """The observation as the network saw it in training (VecNormalize's transform)."""
        def one(x: np.ndarray, key: str) -> np.ndarray:
            if key not in self._stats:
                return np.asarray(x, dtype=np.float32)
            mean, var = self._stats[key]
            z = (np.asarray(x, dtype=np.float64) - mean) / np.sqrt(var + self._epsilon)
            return np.clip(z, -self._clip, self._clip).astype(np.float32)

        if isinstance(obs, Mapping):
            return {k: one(v, k) for k, v in obs.items()}
        return one(obs, _BOX)

    def __call__(self, obs: Any) -> np.ndarray:
        action, _ = self._policy.predict(self.normalize(obs), deterministic=True)
        return np.asarray(action, dtype=np.float32)

    def make_env(self, **overrides: Any) -> Any:
        """``gym.make(env_id, **env_kwargs, **overrides)`` (registered time limit)."""
        import gymnasium as gym

        import cannula_env  # noqa: F401  (registers the ids)

        return gym.make(self.env_id, **{**self.env_kwargs, **overrides})


#: Environment arguments a policy cannot do without: the robot it has learnt, the action scale
#: (a Box(-1, 1) action is a fraction of the largest step per control period) and the options
#: that change the observation's layout.
FIXED_KEYS = ("robot", "robot_file", "max_rotation_step", "max_translation_step",
              "observe_branch", "observe_goal_delta", "observe_model_step", "observe_stability",
              "observe_clearance")


def fixed_values(env_id: str, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`FIXED_KEYS` values of ``env_id`` made with ``env_kwargs``: the given ones
    over the id's registered keyword arguments (e.g. the snapping benchmark's robot) over
    :class:`cannula_env.EnvConfig`'s defaults (the constrained env's ``observe_clearance``:
    :class:`cannula_env.config.ConstrainedConfig`'s)."""
    import dataclasses

    import gymnasium as gym

    from .config import ConstrainedConfig, EnvConfig

    given = {**dict(gym.spec(env_id).kwargs), **env_kwargs}
    env_defaults = EnvConfig()
    defaults = {f.name: f.default for f in dataclasses.fields(ConstrainedConfig)}
    return {k: given.get(k, getattr(env_defaults, k) if hasattr(env_defaults, k) else defaults[k])
            for k in FIXED_KEYS}


def _check_fixed(card: Mapping[str, Any], env_kwargs: Mapping[str, Any]) -> None:
    # cards written before a key was fixed: the value of its training's env_kwargs
    fixed = {**fixed_values(card["env_id"], card.get("env_kwargs") or {}),
             **(card.get("fixed") or {})}
    for key, value in fixed.items():
        if key in env_kwargs and env_kwargs[key] != value:
            raise ValueError(f"{key}={env_kwargs[key]!r}: the shipped policy for "
                             f"{card['env_id']} was trained with {key}={value!r} and works only "
                             f"with it (allowed: {value!r})")


def load_policy(env_id: str, *, folder: str | Path | None = None,
                **env_kwargs: Any) -> PretrainedPolicy:
    """The shipped policy for ``env_id`` as a callable ``obs -> action``.

    Parameters
    ----------
    env_id : str
        Registered id, e.g. ``"cannula_env/CannulaReachGoal-v0"``.
    folder : path, optional
        A policy folder written by :func:`save_policy` (default: the shipped one for the
        ``robot`` in ``env_kwargs``, :func:`policy_folder`).
    **env_kwargs
        Environment keyword arguments to evaluate under (e.g. ``dynamics="mujoco"``,
        ``tolerance=5e-4``); those the card lists as ``fixed`` (the robot, the observation
        layout) must keep the training value. ``robot="family"`` selects the multi-robot
        policy where one is shipped.

    Raises
    ------
    ValueError
        No shipped policy for ``env_id`` (the message lists those there are), or an
        ``env_kwargs`` entry the policy cannot work with.
    """
    d = Path(folder) if folder is not None else policy_folder(env_id, env_kwargs.get("robot"))
    if folder is None and not (d / "card.json").is_file():  # no variant: the card says why
        d = policy_folder(env_id)
    missing = [f for f in _FILES if not (d / f).is_file()]
    if missing:
        listed = ", ".join(f"{e} (robot={r!r})" for e, r in shipped()) or "none"
        raise ValueError(f"env_id={env_id!r}: no policy in {d} (missing {', '.join(missing)}); "
                         f"shipped policies: {listed}")
    card = json.loads((d / "card.json").read_text())
    if card["env_id"] != env_id:
        raise ValueError(f"env_id={env_id!r}: the policy in {d} is for {card['env_id']!r}")
    _check_fixed(card, env_kwargs)
    import importlib

    module, _, cls = card["policy_class"].rpartition(".")
    try:
        policy_cls = getattr(importlib.import_module(module), cls)
    except ImportError as exc:  # pragma: no cover - depends on the extras
        raise ImportError(f"loading the shipped policy needs {module.split('.')[0]} (and "
                          "torch): pip install -e '.[train]'") from exc
    policy = policy_cls.load(str(d / "policy.zip"), device="cpu")
    policy.set_training_mode(False)
    with np.load(d / "normalizer.npz") as z:
        keys = sorted(k[len("mean/"):] for k in z.files if k.startswith("mean/"))
        stats = {k: (z[f"mean/{k}"].astype(np.float64), z[f"var/{k}"].astype(np.float64))
                 for k in keys}
        epsilon, clip = float(z["epsilon"]), float(z["clip_obs"])
    kw = {k: v for k, v in (card.get("env_kwargs") or {}).items()
          if k != "tolerance_curriculum"}
    kw.update(env_kwargs)
    return PretrainedPolicy(env_id=env_id, env_kwargs=kw, card=card, _policy=policy,
                            _stats=stats, _epsilon=epsilon, _clip=clip)


def save_policy(folder: str | Path, *, policy: Any, normalizer: Any | None,
                card: Mapping[str, Any]) -> Path:
    """Write a policy folder (see the module docstring).

    Parameters
    ----------
    folder : path
        Created if needed; existing files are replaced.
    policy : stable_baselines3 BasePolicy
        ``model.policy`` of a trained model.
    normalizer : VecNormalize or None
        The training observation statistics (None: the policy saw raw observations).
    card : mapping
        Must hold ``env_id``; ``env_kwargs``, ``fixed``, the training facts and the
        ``evaluation`` are recommended.
    """
    if "env_id" not in card:
        raise ValueError("card must hold 'env_id' (the registered environment id)")
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    policy.save(str(d / "policy.zip"))
    card = {**card, "policy_class": f"{type(policy).__module__}.{type(policy).__qualname__}"}
    arrays: dict[str, np.ndarray] = {}
    if normalizer is not None and getattr(normalizer, "norm_obs", False):
        rms = normalizer.obs_rms
        items = rms.items() if isinstance(rms, Mapping) else [(_BOX, rms)]
        for k, r in items:
            arrays[f"mean/{k}"] = np.asarray(r.mean, dtype=np.float64)
            arrays[f"var/{k}"] = np.asarray(r.var, dtype=np.float64)
        arrays["epsilon"] = np.asarray(float(normalizer.epsilon))
        arrays["clip_obs"] = np.asarray(float(normalizer.clip_obs))
    else:
        arrays["epsilon"] = np.asarray(1e-8)
        arrays["clip_obs"] = np.asarray(np.inf)
    np.savez(d / "normalizer.npz", **arrays)
    (d / "card.json").write_text(json.dumps(dict(card), indent=2, default=str) + "\n")
    return d
