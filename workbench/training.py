"""Training machinery shared by ``scripts/train.py``, ``scripts/sweep.py`` and
``scripts/evaluate.py``: configuration (``configs/<algo>.yml`` entries with overrides), vector
envs, callbacks, checkpoints, run folders, and :func:`train`, one training from parsed
``scripts/train.py`` options to its run folder (the layout is in ``scripts/train.py``'s
docstring).

Heavy libraries (gymnasium, stable-baselines3, torch) are imported on use, so that importing
this module for :func:`parse_literal` stays cheap.
"""

from __future__ import annotations

import argparse
import ast
import datetime as _dt
import json
import os
import platform
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ALGOS", "DEFAULT_ENV", "algo_class", "build_parser", "latest_checkpoint",
           "make_vec_env", "parse_literal", "resolve_config", "sb3_policy", "train",
           "training_args"]

ALGOS = ("sac", "ppo", "td3")
ROOT = Path(__file__).resolve().parents[1]
#: ``on_checkpoint(run, steps, metrics)``: called after each checkpoint is written.
CheckpointHook = Callable[[Path, int, dict[str, float]], None]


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


def sb3_policy(model):
    """The trained policy of ``model`` as a stable-baselines3 (torch) policy, the format of the
    shipped policies (:func:`cannula_env.pretrained.save_policy`).

    An SB3 model's ``model.policy`` is returned as it is. For sbx's SAC, whose networks are the
    same (ReLU MLPs of ``net_arch``; a Dict observation concatenated in the space's key order;
    the deterministic action tanh of the mean head), an SB3 SAC policy of the same spaces and
    ``net_arch`` is built and the JAX parameters are copied in: the actor, both critics and
    their targets (flax ``Dense`` kernels are (in, out), torch ``Linear`` weights (out, in)).
    """
    if not hasattr(model.policy, "actor_state"):  # torch parameters: SB3's own policy
        return model.policy
    import torch
    from gymnasium import spaces as gspaces
    from stable_baselines3.sac.policies import MlpPolicy, MultiInputPolicy

    pol = model.policy
    if type(model).__name__ != "SAC":
        raise ValueError(f"no SB3 policy for sbx's {type(model).__name__}: only SAC converts")
    if getattr(pol, "layer_norm", False) or getattr(pol, "dropout_rate", None):
        raise ValueError("sbx SAC with layer norm or dropout has no SB3 counterpart")
    cls = MultiInputPolicy if isinstance(pol.observation_space, gspaces.Dict) else MlpPolicy
    out = cls(pol.observation_space, pol.action_space, lambda _: 0.0,
              net_arch={"pi": list(pol.net_arch_pi), "qf": list(pol.net_arch_qf)},
              n_critics=pol.n_critics)

    def dense(layers, params, index=None):
        names = sorted((k for k in params if k.startswith("Dense_")),
                       key=lambda k: int(k.split("_")[1]))
        if len(names) != len(layers):
            raise ValueError(f"sbx network has {len(names)} layers, SB3's {len(layers)}")
        with torch.no_grad():
            for lin, name in zip(layers, names, strict=True):
                k = np.asarray(params[name]["kernel"])
                b = np.asarray(params[name]["bias"])
                if index is not None:
                    k, b = k[index], b[index]
                lin.weight.copy_(torch.as_tensor(k.T.copy()))
                lin.bias.copy_(torch.as_tensor(b.copy()))

    linear = torch.nn.Linear
    a = pol.actor_state.params["params"]
    dense([m for m in out.actor.latent_pi if isinstance(m, linear)]
          + [out.actor.mu, out.actor.log_std], a)
    for target, critic in ((pol.qf_state.params, out.critic),
                           (pol.qf_state.target_params, out.critic_target)):
        q = target["params"]["VmapContinuousCritic_0"]
        for i, net in enumerate(critic.q_networks):
            dense([m for m in net if isinstance(m, linear)], q, index=i)
    out.set_training_mode(False)
    return out


def config_backend(preferred: str) -> str:
    """The backend a config entry asks for, or sb3 when it asks for sbx and sbx is not
    installed, which is said on stderr: a config's backend is a preference (the same
    algorithm either way), ``--backend`` a demand."""
    if preferred == "sbx":
        import importlib.util

        if importlib.util.find_spec("sbx") is None:
            print("train: the config's backend sbx (JAX) is not installed "
                  "(pip install -e '.[train,jax]'); training with sb3 (torch) instead, the same "
                  "SAC at ~2.7x the wall time (benchmarks/learner.md)",
                  file=sys.stderr)
            return "sb3"
    return preferred


DEFAULT_ENV = "cannula_env/CannulaReachGoal-v0"
# keys of a config entry that are not algorithm constructor arguments
META_KEYS = ("n_timesteps", "policy", "n_envs", "vec_env", "normalize", "env_kwargs",
             "max_episode_steps", "backend")


# ---------------------------------------------------------------------- configuration
def parse_overrides(items: list[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--hyperparams expects key=value, got {item!r}")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_literal(v.strip())
    return out


def load_config(path: Path, env_id: str) -> dict[str, Any]:
    import yaml

    with open(path) as f:
        table = yaml.safe_load(f) or {}
    if env_id not in table:
        raise SystemExit(f"{path} has no entry for {env_id!r}; entries: {sorted(table)}")
    return dict(table[env_id])


def resolve_config(args: argparse.Namespace) -> dict[str, Any]:
    import cannula_env

    path = Path(args.config) if args.config else ROOT / "configs" / f"{args.algo}.yml"
    cfg = load_config(path, args.env)
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    if args.env_kwargs:
        extra = parse_literal(args.env_kwargs)
        if not isinstance(extra, dict):
            raise SystemExit("--env-kwargs must be a dict literal, e.g. "
                             "\"{'dynamics': 'solver'}\"")
        env_kwargs.update(extra)
    cfg["env_kwargs"] = env_kwargs
    cfg.update(parse_overrides(args.hyperparams or []))
    if args.total_timesteps is not None:
        cfg["n_timesteps"] = int(args.total_timesteps)
    if args.n_envs is not None:
        cfg["n_envs"] = int(args.n_envs)
    if args.vec_env is not None:
        cfg["vec_env"] = args.vec_env
    cfg.setdefault("n_envs", 1)
    cfg.setdefault("vec_env", "dummy")
    cfg.setdefault("max_episode_steps", cannula_env.MAX_EPISODE_STEPS)
    cfg["config_file"] = str(path)
    cannula_env.validate_env_kwargs(args.env, env_kwargs)  # early, naming the field
    return cfg


def versions() -> dict[str, Any]:
    import importlib.metadata as md

    out: dict[str, Any] = {"python": sys.version.split()[0], "platform": platform.platform()}
    for pkg in ("numpy", "scipy", "numba", "gymnasium", "mujoco", "stable-baselines3", "torch",
                "pyyaml", "tensorboard"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    try:  # read-only git queries
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT,
                                           capture_output=True, text=True,
                                           timeout=10).stdout.strip() or None
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True,
                               text=True, timeout=10).stdout
        out["git_dirty"] = bool(dirty.strip())
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


# ---------------------------------------------------------------------- environments
def _max_steps(cfg: dict) -> int | None:
    """The config's time limit; None: the env's own (CannulaPathFollow-v0: one traversal)."""
    v = cfg["max_episode_steps"]
    return None if v is None else int(v)


def make_env_fn(env_id: str, env_kwargs: dict, max_steps: int | None,
                monitor_dir: Path | None,
                rank: int, seed: int):
    def _init():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        import cannula_env  # noqa: F401  (subprocess workers register the ids)

        env = gym.make(env_id, max_episode_steps=max_steps, **env_kwargs)
        env = Monitor(env, None if monitor_dir is None else str(monitor_dir / f"env{rank}"),
                      info_keywords=("is_success", "tip_error"))
        env.action_space.seed(seed + rank)
        return env

    return _init


def make_vec_env(cfg: dict, seed: int, monitor_dir: Path | None, n_envs: int | None = None,
                 env_kwargs: dict | None = None, kind: str | None = None):
    """SB3 vector env: ``native`` (cannula_env's batched vector env: one compiled step for all
    envs, cannula_env.sb3), ``dummy`` or ``subproc`` (single envs)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    n = int(n_envs or cfg["n_envs"])
    kw = cfg["env_kwargs"] if env_kwargs is None else env_kwargs
    kind = kind or cfg.get("vec_env", "dummy")
    if kind == "native":
        from cannula_env.sb3 import SB3VecEnv

        venv = SB3VecEnv.make(cfg["env_id"], n, max_episode_steps=int(cfg["max_episode_steps"]),
                              **kw)
        venv = VecMonitor(venv, None if monitor_dir is None else str(monitor_dir / "native"),
                          info_keywords=("is_success", "tip_error"))
        venv.seed(seed)
        return venv
    fns = [make_env_fn(cfg["env_id"], kw, _max_steps(cfg), monitor_dir, i, seed)
           for i in range(n)]
    if kind == "subproc" and n > 1:
        venv = SubprocVecEnv(fns, start_method="spawn")
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return venv


def normalize_kwargs(cfg: dict) -> dict | None:
    norm = cfg.get("normalize", False)
    if not norm:
        return None
    kw = dict(norm) if isinstance(norm, dict) else {"norm_obs": True, "norm_reward": False}
    return kw


def wrap_normalize(venv, cfg: dict, path: Path | None = None, training: bool = True):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import VecNormalize

    kw = normalize_kwargs(cfg)
    if kw is None:
        return venv
    if path is not None and path.exists():
        venv = VecNormalize.load(str(path), venv)
        venv.training = training
        if not training:
            venv.norm_reward = False
        return venv
    if isinstance(venv.observation_space, gym.spaces.Dict):
        kw.setdefault("norm_obs_keys", list(venv.observation_space.spaces))
    return VecNormalize(venv, training=training, **kw)


# ---------------------------------------------------------------------- trained runs
def _spaces_env(cfg: dict, env_kwargs: dict):
    """A cheap env with the run's spaces (solver dynamics) for loading the model."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import cannula_env  # noqa: F401  (registers the ids)

    kw = {**env_kwargs, "dynamics": "solver"}
    return DummyVecEnv([lambda: gym.make(cfg["env_id"], **kw)])


def load_run_model(run: Path, cfg: dict, env_kwargs: dict, model_path: Path | None = None):
    """The trained model of a run folder (``model.zip``, else ``best/best_model.zip``, or
    ``model_path``) and the path it came from."""
    path = model_path or (run / "model.zip")
    if not path.exists():
        best = run / "best" / "best_model.zip"
        path = best if best.exists() else path
    # HER needs an env to load; a one-transition buffer avoids allocating the training one
    custom = {"buffer_size": 1} if cfg["algo"] != "ppo" else None
    algo = algo_class(cfg["algo"], cfg.get("backend", "sb3"))
    model = algo.load(str(path), env=_spaces_env(cfg, env_kwargs), device="cpu",
                      custom_objects=custom)
    return model, path


def normalizer_path(run: Path, model_path: Path | None = None) -> Path:
    """The observation statistics belonging to a model: a checkpoint ``model_<N>_steps.zip``
    has its own ``model_vecnormalize_<N>_steps.pkl`` (a run stopped before its end has no final
    ``vecnormalize.pkl``); otherwise the run's final one."""
    if model_path is not None:
        name = Path(model_path).name
        if name.startswith("model_") and name.endswith("_steps.zip"):
            ck = Path(model_path).with_name(name.replace("model_", "model_vecnormalize_", 1)
                                            .replace(".zip", ".pkl"))
            if ck.exists():
                return ck
    return run / "vecnormalize.pkl"


def load_normalizer(run: Path, cfg: dict, env_kwargs: dict, model_path: Path | None = None):
    """The run's frozen VecNormalize (observation statistics) for ``model_path``, or None."""
    from stable_baselines3.common.vec_env import VecNormalize

    path = normalizer_path(run, model_path)
    if not path.exists() and cfg.get("normalize"):
        raise SystemExit(f"{run}: the policy was trained on normalised observations but "
                         f"{path.name} is missing (a stopped run: pass a checkpoint with "
                         "--model RUN/checkpoints/model_<N>_steps.zip)")
    if not path.exists():
        return None
    vn = VecNormalize.load(str(path), _spaces_env(cfg, env_kwargs))
    vn.training = False
    vn.norm_reward = False
    return vn


# ---------------------------------------------------------------------- algorithm
#: Where a training step's wall time goes: (label, function whose cumulative time it is).
PROFILE_PARTS = (
    ("learn (all)", "off_policy_algorithm.py", "learn"),
    ("gradient updates (train)", None, "train"),
    ("  HER / replay sampling", "her_replay_buffer.py", "sample"),
    ("  relabelled rewards (compute_reward)", "reach.py", "compute_reward"),
    ("collect rollouts", "off_policy_algorithm.py", "collect_rollouts"),
    ("  env step (vec env)", "base_vec_env.py", "step"),
    ("  action selection", "off_policy_algorithm.py", "_sample_action"),
    ("  replay buffer add", "her_replay_buffer.py", "add"),
    ("  callbacks", "callbacks.py", "on_step"),
)


def profile_split(stats_path: Path) -> list[tuple[str, float]]:
    """Cumulative seconds of each :data:`PROFILE_PARTS` entry in a cProfile dump (the
    algorithm's ``train`` is matched in sac.py / td3.py of either backend)."""
    import pstats

    stats = pstats.Stats(str(stats_path)).stats  # type: ignore[attr-defined]
    out = []
    for label, file, fn in PROFILE_PARTS:
        total = 0.0
        for (f, _line, name), (_cc, _nc, _tt, ct, _callers) in stats.items():
            if name != fn:
                continue
            if file is None:
                if not (f.endswith("sac.py") or f.endswith("td3.py")):
                    continue
            elif not f.endswith(file):
                continue
            total = max(total, ct)  # nested calls of one function: the outermost
        out.append((label, total))
    return out


def algo_kwargs(cfg: dict) -> dict[str, Any]:
    kw = {k: v for k, v in cfg.items() if k not in META_KEYS and k not in (
        "config_file", "env_id", "algo")}
    if kw.get("replay_buffer_class") == "HerReplayBuffer":
        # every sampled reward from compute_reward now, with the stored infos
        from cannula_env.sb3 import ConsistentHerReplayBuffer

        kw["replay_buffer_class"] = ConsistentHerReplayBuffer
    if "policy_kwargs" in kw and isinstance(kw["policy_kwargs"], str):
        kw["policy_kwargs"] = parse_literal(kw["policy_kwargs"])
    return kw


def make_callbacks(run: Path, cfg: dict, args: argparse.Namespace, eval_env,
                   on_checkpoint: CheckpointHook | None = None, resume_steps: int = 0):
    """Curriculum sync and episode statistics, checkpoints every ``--checkpoint-freq`` steps,
    periodic evaluation, and ``on_checkpoint`` after each checkpoint (and its evaluation, when
    both fall on the same step). A run resumed at ``resume_steps`` keeps its evaluations up
    to that step (see :func:`_restore_evaluations`)."""
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CallbackList,
        CheckpointCallback,
        EvalCallback,
    )

    n_envs = int(cfg["n_envs"])

    class EnvStats(BaseCallback):
        """Curriculum sync at start (resume) and episode statistics to the logger."""

        def _on_training_start(self) -> None:
            steps = self.model.num_timesteps // n_envs
            self.training_env.env_method("set_curriculum_step", steps)

        def _on_step(self) -> bool:
            return True

        def _on_rollout_end(self) -> None:
            buf = [e for e in self.model.ep_info_buffer if "tip_error" in e]
            if buf:
                err = np.array([e["tip_error"] for e in buf])
                self.logger.record("rollout/final_tip_error_mm", float(1e3 * err.mean()))
                self.logger.record("rollout/success_1mm", float(np.mean(err <= 1e-3)))
            tol = self.training_env.get_attr("tolerance", indices=[0])[0]
            self.logger.record("env/tolerance_mm", 1e3 * float(tol))

    class Checkpoint(CheckpointCallback):
        """Checkpoints, keeping only the latest replay buffer (they are large)."""

        def _on_step(self) -> bool:
            ok = super()._on_step()
            if self.n_calls % self.save_freq == 0:
                keep = f"model_replay_buffer_{self.num_timesteps}_steps.pkl"
                for p in Path(self.save_path).glob("model_replay_buffer_*_steps.pkl"):
                    if p.name != keep:
                        p.unlink()
            return ok

    cbs = [EnvStats()]
    if args.checkpoint_freq > 0:
        cbs.append(Checkpoint(save_freq=max(1, args.checkpoint_freq // n_envs),
                              save_path=str(run / "checkpoints"), name_prefix="model",
                              save_replay_buffer=cfg["algo"] != "ppo", save_vecnormalize=True))
    if eval_env is not None and args.eval_freq > 0:
        evaluator = EvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                 eval_freq=max(1, args.eval_freq // n_envs),
                                 log_path=str(run), best_model_save_path=str(run / "best"),
                                 deterministic=True)
        if resume_steps:
            _restore_evaluations(evaluator, run / "evaluations.npz", resume_steps)
        cbs.append(evaluator)
    if on_checkpoint is not None and args.checkpoint_freq > 0:
        evaluator = cbs[-1] if isinstance(cbs[-1], EvalCallback) else None

        class Hook(BaseCallback):
            """Calls ``on_checkpoint`` after the checkpoint callback (and the evaluation)."""

            def _on_step(self) -> bool:
                if self.n_calls % max(1, args.checkpoint_freq // n_envs) == 0:
                    on_checkpoint(run, int(self.num_timesteps),
                                  progress_metrics(self.model, evaluator))
                return True

        cbs.append(Hook())
    return CallbackList(cbs)


def _restore_evaluations(evaluator, path: Path, steps: int) -> None:
    """Give a resumed run's ``EvalCallback`` the evaluations it made up to ``steps``.

    A fresh callback would overwrite ``evaluations.npz`` with the new attempt's evaluations
    only, call its first one a new best whatever the earlier ones were, and, when the run
    resumes at its last step (killed after its final checkpoint), report no evaluation at
    all. Evaluations after ``steps`` belong to the lost attempt and are dropped, as its
    checkpoints are."""
    if not path.exists():
        return
    with np.load(path) as data:
        keep = np.asarray(data["timesteps"]) <= steps
        evaluator.evaluations_timesteps = [int(t) for t in data["timesteps"][keep]]
        evaluator.evaluations_results = [list(r) for r in data["results"][keep]]
        evaluator.evaluations_length = [list(n) for n in data["ep_lengths"][keep]]
        if "successes" in data:
            evaluator.evaluations_successes = [list(x) for x in data["successes"][keep]]
    if evaluator.evaluations_results:
        means = [float(np.mean(r)) for r in evaluator.evaluations_results]
        evaluator.best_mean_reward = max(means)
        evaluator.last_mean_reward = means[-1]


def progress_metrics(model, evaluator=None) -> dict[str, float]:
    """Training progress for a sweep's scheduler: timesteps, the rollout episodes' final tip
    error and 1 mm success, and the latest periodic evaluation's success rate and mean reward
    (NaN before the first)."""
    out = {"timesteps": float(model.num_timesteps)}
    buf = [e for e in model.ep_info_buffer or [] if "tip_error" in e]
    err = np.array([e["tip_error"] for e in buf], dtype=float)
    out["rollout_tip_error_mm"] = float(1e3 * err.mean()) if err.size else float("nan")
    out["rollout_success_1mm"] = float(np.mean(err <= 1e-3)) if err.size else float("nan")
    succ = getattr(evaluator, "evaluations_successes", None) or []
    out["eval_success"] = float(np.mean(succ[-1])) if succ else float("nan")
    rew = getattr(evaluator, "evaluations_results", None) or []
    out["eval_mean_reward"] = float(np.mean(rew[-1])) if rew else float("nan")
    return out


def latest_checkpoint(run: Path) -> tuple[Path, int] | None:
    best = None
    for p in (run / "checkpoints").glob("model_*_steps.zip"):
        try:
            steps = int(p.stem.split("_")[-2])
        except ValueError:
            continue
        if best is None or steps > best[1]:
            best = (p, steps)
    return best

# ---------------------------------------------------------------------- main
def build_parser(description: str | None = None) -> argparse.ArgumentParser:
    """The options of ``scripts/train.py`` (and of each sweep trial)."""
    ap = argparse.ArgumentParser(description=description,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--env", default=DEFAULT_ENV, help="environment id")
    ap.add_argument("--algo", default="sac", choices=ALGOS, help="learning algorithm")
    ap.add_argument("--config", help="YAML hyperparameters (default configs/<algo>.yml)")
    ap.add_argument("--env-kwargs", help="dict literal merged into env_kwargs")
    ap.add_argument("--hyperparams", nargs="*", metavar="KEY=VALUE",
                    help="override hyperparameters (literal values)")
    ap.add_argument("-n", "--total-timesteps", type=int, help="override n_timesteps")
    ap.add_argument("--seed", type=int, default=0, help="random seed (envs, networks, goals)")
    ap.add_argument("--n-envs", type=int, help="parallel training envs (default from config)")
    ap.add_argument("--vec-env", choices=("dummy", "subproc", "native"),
                    help="native: cannula_env's batched vector env (all envs in one compiled "
                    "step); dummy/subproc: SB3's over single envs (default from config)")
    ap.add_argument("--log-folder", default="runs", help="parent folder of the run folders")
    ap.add_argument("--run-name", help="run folder name (default algo_env_sSEED_time)")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing run folder of the same name")
    ap.add_argument("--resume", help="run folder to continue from its latest checkpoint")
    ap.add_argument("--checkpoint-freq", type=int, default=50_000, help="steps; 0 disables")
    ap.add_argument("--eval-freq", type=int, default=25_000, help="steps; 0 disables")
    ap.add_argument("--eval-episodes", type=int, default=20,
                    help="episodes per periodic evaluation")
    ap.add_argument("--eval-env-kwargs", help="dict literal for the evaluation env "
                    "(e.g. \"{'dynamics': 'mujoco'}\"); the curriculum is always removed")
    ap.add_argument("--device", default="cpu", help="torch device")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--progress-bar", action="store_true",
                    help="tqdm/rich progress bar of the timesteps (extras 'train' or 'dev')")
    ap.add_argument("--verbose", type=int, default=1, help="SB3 verbosity (0, 1, 2)")
    ap.add_argument("--backend", choices=("sb3", "sbx"), default=None,
                    help="stable-baselines3 (torch) or sbx (JAX, optional: pip install sbx-rl); "
                    "default: the config's backend, else sb3")
    ap.add_argument("--profile", action="store_true",
                    help="run learn() under cProfile: profile.prof and profile.md (split of the "
                    "wall time: updates, HER sampling, env steps, ...) in the run folder")
    return ap



def training_args(argv: Sequence[str] = (), **overrides: Any) -> argparse.Namespace:
    """Parsed ``scripts/train.py`` options: ``argv`` as on the command line, then attribute
    ``overrides`` (e.g. ``seed=3``) set on the result; an unknown name is an error."""
    args = build_parser().parse_args(list(argv))
    for key, value in overrides.items():
        if not hasattr(args, key):
            raise ValueError(f"training_args: unknown option {key!r}; "
                             f"options: {sorted(vars(args))}")
        setattr(args, key, value)
    return args


def train(args: argparse.Namespace, *, on_checkpoint: CheckpointHook | None = None,
          command: Sequence[str] | None = None) -> Path:
    """One training from parsed options (:func:`build_parser`, :func:`training_args`) to its run
    folder, which it returns: a new run (``--run-name``, ``--overwrite``) or the continuation of
    ``--resume RUN_DIR`` from its latest checkpoint.

    Parameters
    ----------
    on_checkpoint : callable, optional
        ``on_checkpoint(run, steps, metrics)`` after each checkpoint is written (and once more
        after the final one), with :func:`progress_metrics`; a sweep reports from it.
    command : sequence of str, optional
        The command line appended to ``command.txt`` (default: this process's).
    """
    import gymnasium as gym  # noqa: F401  (the environments' dependency, imported early)
    import torch
    import yaml

    import cannula_env  # noqa: F401  (registers the environments)

    torch.set_num_threads(max(1, args.threads))
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.utils import set_random_seed

    resume_steps = 0
    if args.resume:
        run = Path(args.resume)
        with open(run / "config.yml") as f:
            cfg = yaml.safe_load(f)
        with open(run / "args.yml") as f:
            old = yaml.safe_load(f)
        for key in ("env", "algo", "seed"):
            setattr(args, key, old[key])
        if args.total_timesteps is not None:
            cfg["n_timesteps"] = int(args.total_timesteps)
        ck = latest_checkpoint(run)
        if ck is None:
            raise SystemExit(f"no checkpoint in {run / 'checkpoints'} to resume from")
        ckpt, resume_steps = ck
    else:
        cfg = resolve_config(args)
        cfg["env_id"], cfg["algo"] = args.env, args.algo
        cfg["backend"] = args.backend or config_backend(cfg.get("backend", "sb3"))
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        name = args.run_name or f"{args.algo}_{args.env.split('/')[-1]}_s{args.seed}_{stamp}"
        run = Path(args.log_folder) / name
        if run.exists():
            if not args.overwrite:
                raise SystemExit(f"run folder {run} exists: continue it with --resume {run}, "
                                 "replace it with --overwrite, or choose another --run-name")
            shutil.rmtree(run)
        run.mkdir(parents=True)
        with open(run / "config.yml", "w") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        with open(run / "args.yml", "w") as f:
            yaml.safe_dump(vars(args), f, sort_keys=False)
        with open(run / "versions.yml", "w") as f:
            yaml.safe_dump(versions(), f, sort_keys=False)
    with open(run / "command.txt", "a") as f:
        f.write(shlex.join(list(command) if command is not None
                           else [sys.executable] + sys.argv) + "\n")

    set_random_seed(args.seed)
    (run / "monitor").mkdir(exist_ok=True)
    venv = make_vec_env(cfg, args.seed + resume_steps, run / "monitor")
    eval_env = None
    if args.eval_freq > 0:
        ekw = dict(cfg["env_kwargs"])
        ekw.pop("tolerance_curriculum", None)
        if args.eval_env_kwargs:
            ekw.update(parse_literal(args.eval_env_kwargs))
        eval_env = make_vec_env(cfg, 10_000 + args.seed, None, n_envs=1, env_kwargs=ekw,
                                kind="dummy")
        if cfg.get("vec_env") == "native":  # the same wrapper layers as the training env
            from stable_baselines3.common.vec_env import VecMonitor

            eval_env = VecMonitor(eval_env)
        eval_env = wrap_normalize(eval_env, cfg, training=False)

    algo = algo_class(cfg["algo"], cfg.get("backend", "sb3"))
    if args.resume:
        vn_path = ckpt.with_name(f"model_vecnormalize_{resume_steps}_steps.pkl")
        venv = wrap_normalize(venv, cfg, vn_path if vn_path.exists() else None)
        model = algo.load(str(ckpt), env=venv, device=args.device)
        rb = ckpt.with_name(f"model_replay_buffer_{resume_steps}_steps.pkl")
        if rb.exists() and hasattr(model, "load_replay_buffer"):
            model.load_replay_buffer(str(rb))
        print(f"resuming {run} from {ckpt.name} ({resume_steps} steps)")
    else:
        venv = wrap_normalize(venv, cfg)
        model = algo(cfg["policy"], venv, seed=args.seed, device=args.device,
                     verbose=args.verbose, **algo_kwargs(cfg))
    if args.resume and (run / "progress.csv").exists():  # the CSV logger truncates its file
        (run / "progress.csv").rename(run / f"progress_until_{resume_steps}.csv")
    model.set_logger(configure(str(run), ["stdout", "csv", "tensorboard"] if args.verbose
                               else ["csv", "tensorboard"]))
    if eval_env is not None and hasattr(venv, "obs_rms"):
        eval_env.obs_rms = venv.obs_rms  # EvalCallback syncs it during training too
    callbacks = make_callbacks(run, cfg, args, eval_env, on_checkpoint, resume_steps)
    remaining = max(0, int(cfg["n_timesteps"]) - resume_steps)
    learn = dict(total_timesteps=remaining, callback=callbacks,
                 reset_num_timesteps=not args.resume, progress_bar=args.progress_bar)
    if args.profile:
        import cProfile
        import time

        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.runcall(model.learn, **learn)
        wall = time.perf_counter() - t0
        prof.dump_stats(str(run / "profile.prof"))
        rows = profile_split(run / "profile.prof")
        lines = [f"# Wall-time split of learn() ({model.num_timesteps} steps, {wall:.1f} s, "
                 f"{model.num_timesteps / wall:.1f} steps/s; load {os.getloadavg()[0]:.2f})", "",
                 "| part | s | % of learn |", "|---|---|---|"]
        total = rows[0][1] or 1.0
        lines += [f"| {k} | {v:.1f} | {100 * v / total:.0f} |" for k, v in rows]
        (run / "profile.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))
    else:
        model.learn(**learn)
    model.save(str(run / "model.zip"))
    if hasattr(venv, "obs_rms"):
        venv.save(str(run / "vecnormalize.pkl"))
    if args.checkpoint_freq > 0:  # a final checkpoint, so that --resume continues from here
        ck = run / "checkpoints"
        model.save(str(ck / f"model_{model.num_timesteps}_steps.zip"))
        if hasattr(venv, "obs_rms"):
            venv.save(str(ck / f"model_vecnormalize_{model.num_timesteps}_steps.pkl"))
        if hasattr(model, "save_replay_buffer"):
            for p in ck.glob("model_replay_buffer_*_steps.pkl"):
                p.unlink()
            name = f"model_replay_buffer_{model.num_timesteps}_steps.pkl"
            model.save_replay_buffer(str(ck / name))
        if on_checkpoint is not None:
            on_checkpoint(run, int(model.num_timesteps), progress_metrics(model, _evaluator(
                callbacks)))
    venv.close()
    if eval_env is not None:
        eval_env.close()
    print(f"run folder: {run}")
    return run


def _evaluator(callbacks):
    from stable_baselines3.common.callbacks import EvalCallback

    return next((c for c in callbacks.callbacks if isinstance(c, EvalCallback)), None)
