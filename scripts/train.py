"""Train a stable-baselines3 agent on a cannula_env environment.

Default: SAC + HER on ``cannula_env/CannulaReachGoal-v0``; PPO (and TD3) supported. Hyper-
parameters come from ``configs/<algo>.yml`` (one entry per env id, loaded with
``yaml.safe_load``); ``--env-kwargs`` and ``--hyperparams`` override them (values parsed with
``ast.literal_eval``, never ``eval``).

Every run gets a folder (``--log-folder``/<algo>_<env>_s<seed>_<time>) holding
``config.yml`` (resolved hyperparameters), ``args.yml``, ``command.txt``, ``versions.yml``,
``progress.csv`` and the TensorBoard event file, ``monitor/`` episode logs, ``checkpoints/``
(model, replay buffer, VecNormalize statistics every ``--checkpoint-freq`` steps),
``evaluations.npz`` (``--eval-freq``), the final ``model.zip`` and ``vecnormalize.pkl``.
``--resume RUN_DIR`` continues the latest checkpoint of a run in the same folder.

Examples::

    python scripts/train.py                                   # SAC + HER, solver dynamics
    python scripts/train.py --algo ppo --env cannula_env/CannulaReach-v0
    python scripts/train.py -n 2000 --hyperparams learning_starts=200  # smoke run
    python scripts/train.py --resume runs/sac_CannulaReachGoal-v0_s0_20261214-031500
    tensorboard --logdir runs
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

# numba's OpenMP threading layer shares libgomp with torch: after the vector env's parallel
# step its worker threads slowed every SAC update ~8x (50 -> 420 ms CPU, benchmarks/learner.md);
# numba's own workqueue layer does not interfere
os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
ROOT = Path(__file__).resolve().parents[1]

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402

import cannula_env  # noqa: E402,F401  (registers the environments)
from workbench.training import ALGOS, algo_class, parse_literal  # noqa: E402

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
    with open(path) as f:
        table = yaml.safe_load(f) or {}
    if env_id not in table:
        raise SystemExit(f"{path} has no entry for {env_id!r}; entries: {sorted(table)}")
    return dict(table[env_id])


def resolve_config(args: argparse.Namespace) -> dict[str, Any]:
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
    cannula_env.EnvConfig(**env_kwargs)  # validate early, with the field names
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
def make_env_fn(env_id: str, env_kwargs: dict, max_steps: int, monitor_dir: Path | None,
                rank: int, seed: int):
    def _init():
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
    fns = [make_env_fn(cfg["env_id"], kw, int(cfg["max_episode_steps"]), monitor_dir, i, seed)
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


def make_callbacks(run: Path, cfg: dict, args: argparse.Namespace, eval_env):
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
        cbs.append(EvalCallback(eval_env, n_eval_episodes=args.eval_episodes,
                                eval_freq=max(1, args.eval_freq // n_envs),
                                log_path=str(run), best_model_save_path=str(run / "best"),
                                deterministic=True))
    return CallbackList(cbs)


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
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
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


def main(argv: list[str] | None = None) -> Path:
    args = build_parser().parse_args(argv)
    import torch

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
        cfg["backend"] = args.backend or cfg.get("backend", "sb3")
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
        f.write(shlex.join([sys.executable] + sys.argv) + "\n")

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
    callbacks = make_callbacks(run, cfg, args, eval_env)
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
    venv.close()
    if eval_env is not None:
        eval_env.close()
    print(f"run folder: {run}")
    return run


if __name__ == "__main__":
    main()
