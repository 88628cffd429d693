"""Evaluate a trained policy: success at 0.5 / 1 / 2 mm and tip errors over seeded goals.

Runs ``--episodes`` (default 100) episodes with goals from ``reset(seed=SEED + k)``,
deterministic actions, and records the true tip error (``info["tip_error"]``, without sensor
noise) at the end of each episode (the time limit, or termination on success). The environment
is the run's (``config.yml``) without its tolerance curriculum; ``--env-kwargs`` overrides it,
e.g. ``"{'dynamics': 'mujoco'}"`` to evaluate a policy trained on solver dynamics on the MuJoCo
rod model (sim-to-sim). Writes ``eval_<tag>.json`` and ``eval_<tag>.md`` (the table) into the run
folder and optionally a rollout video (``--video``; MP4 with imageio-ffmpeg, else GIF) rendered
headless with ``rgb_array``.

Examples::

    python scripts/evaluate.py runs/sac_CannulaReachGoal-v0_s0_...            # solver dynamics
    python scripts/evaluate.py RUN --env-kwargs "{'dynamics': 'mujoco'}" --video rollout.gif
    python scripts/evaluate.py --pretrained cannula_env/CannulaReachGoal-v0   # shipped policy
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import yaml  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

import cannula_env  # noqa: E402,F401

THRESHOLDS_MM = (0.5, 1.0, 2.0)


def rollouts(act, env_id: str, env_kwargs: dict, episodes: int = 100, seed: int = 1_000_000,
             max_episode_steps: int | None = None, video: Path | None = None,
             video_episodes: int = 1, desc: str = "evaluating", progress: bool = True) -> dict:
    """Run ``episodes`` seeded episodes of ``act`` (obs -> action) and collect the statistics
    (see the module docstring); frames of the first ``video_episodes`` under ``"frames"``."""
    steps = int(max_episode_steps or cannula_env.MAX_EPISODE_STEPS)
    env = gym.make(env_id, max_episode_steps=steps,
                   render_mode="rgb_array" if video else None, **env_kwargs)
    errors, best, lengths, snaps, truncs, frames = [], [], [], [], [], []
    t0 = time.perf_counter()
    nsteps = 0
    bar = tqdm(range(episodes), desc=f"{desc} ({env_kwargs.get('dynamics', 'mujoco')})",
               unit="episode", disable=not progress)
    for k in bar:
        obs, info = env.reset(seed=seed + k)
        record = video is not None and k < video_episodes
        if record:
            frames.append(env.render())
        done, n, closest, nsnap = False, 0, info["tip_error"], 0
        while not done:
            obs, _, term, trunc, info = env.step(act(obs))
            n += 1
            nsnap += int(info.get("snaps", 0))
            closest = min(closest, info["tip_error"])
            done = term or trunc
            if record:
                frames.append(env.render())
        errors.append(info["tip_error"])
        best.append(closest)
        lengths.append(n)
        snaps.append(nsnap)
        truncs.append(info.get("truncation_reason", ""))
        nsteps += n
        bar.set_postfix(error_mm=f"{1e3 * errors[-1]:.2f}",
                        success_1mm=f"{np.mean(np.array(errors) <= 1e-3):.0%}")
    wall = time.perf_counter() - t0
    fps = env.metadata.get("render_fps", 20)
    env.close()
    e = np.array(errors)
    res = {
        "env_id": env_id, "env_kwargs": env_kwargs,
        "episodes": episodes, "seed": seed, "max_episode_steps": steps,
        "success": {f"{t} mm": float(np.mean(e <= t * 1e-3)) for t in THRESHOLDS_MM},
        "mean_error_mm": float(1e3 * e.mean()), "median_error_mm": float(1e3 * np.median(e)),
        "max_error_mm": float(1e3 * e.max()),
        "mean_closest_error_mm": float(1e3 * np.mean(best)),
        "mean_episode_length": float(np.mean(lengths)), "snaps": int(np.sum(snaps)),
        "errors_mm": [float(1e3 * x) for x in e], "snaps_per_episode": [int(x) for x in snaps],
        "dynamics_failures": int(sum(bool(t) and "dynamics" in t for t in truncs)),
        "wall_time_s": wall, "env_steps_per_s": nsteps / max(wall, 1e-9),
    }
    if video is not None and frames:
        res["video"] = str(write_video(video, frames, fps=fps))
    return res


def evaluate(run: Path, episodes: int = 100, seed: int = 1_000_000,
             env_kwargs: dict | None = None, video: Path | None = None, video_episodes: int = 1,
             max_episode_steps: int | None = None, model_path: Path | None = None,
             tag: str | None = None, progress: bool = True) -> dict:
    """Evaluate the policy of a run folder (see the module docstring); returns the results."""
    from workbench.training import load_normalizer, load_run_model

    with open(run / "config.yml") as f:
        cfg = yaml.safe_load(f)
    kw = dict(cfg.get("env_kwargs") or {})
    kw.pop("tolerance_curriculum", None)
    kw.update(env_kwargs or {})
    steps = int(max_episode_steps or cfg.get("max_episode_steps", cannula_env.MAX_EPISODE_STEPS))
    model, used = load_run_model(run, cfg, kw, model_path)
    vn = load_normalizer(run, cfg, kw, model_path)

    def act(obs):
        o = vn.normalize_obs(obs) if vn is not None else obs
        return model.predict(o, deterministic=True)[0]

    res = {"run": str(run), "model": str(used),
           **rollouts(act, cfg["env_id"], kw, episodes, seed, steps, video, video_episodes,
                      f"evaluating {run.name}", progress)}
    tag = tag or kw.get("dynamics", "mujoco")
    (run / f"eval_{tag}.json").write_text(json.dumps(res, indent=2))
    (run / f"eval_{tag}.md").write_text(table(res))
    return res


def evaluate_pretrained(env_id: str, episodes: int = 100, seed: int = 1_000_000,
                        env_kwargs: dict | None = None, video: Path | None = None,
                        video_episodes: int = 1, max_episode_steps: int | None = None,
                        out: Path | None = None, progress: bool = True,
                        folder: Path | None = None) -> dict:
    """Evaluate the shipped policy of ``env_id`` (:func:`cannula_env.pretrained.load_policy`;
    ``folder``: another policy folder); with ``out`` the results go to
    ``out/eval_<dynamics>.json`` and ``.md``."""
    from cannula_env.pretrained import load_policy

    policy = load_policy(env_id, folder=folder, **(env_kwargs or {}))
    res = {"pretrained": env_id,
           **rollouts(policy, env_id, policy.env_kwargs, episodes, seed,
                      max_episode_steps or policy.card.get("max_episode_steps"), video,
                      video_episodes, f"evaluating the shipped {env_id}", progress)}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        tag = policy.env_kwargs.get("dynamics", "mujoco")
        (out / f"eval_{tag}.json").write_text(json.dumps(res, indent=2))
        (out / f"eval_{tag}.md").write_text(table(res))
    return res


def table(res: dict) -> str:
    s = res["success"]
    head = "| dynamics | episodes | " + " | ".join(f"success @ {k}" for k in s) + \
        " | mean error [mm] | max error [mm] |\n"
    sep = "|---" * (4 + len(s)) + "|\n"
    row = (f"| {res['env_kwargs'].get('dynamics', 'mujoco')} | {res['episodes']} | "
           + " | ".join(f"{100 * v:.1f} %" for v in s.values())
           + f" | {res['mean_error_mm']:.3f} | {res['max_error_mm']:.3f} |\n")
    return head + sep + row


def write_video(path: Path, frames: list, fps: int = 20) -> Path:
    import imageio.v2 as imageio

    path = Path(path)
    if path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            path = path.with_suffix(".gif")
            print(f"imageio-ffmpeg is not installed: writing {path} instead")
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return path


def main(argv: list[str] | None = None) -> dict:
    from workbench.training import parse_literal

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", nargs="?", help="run folder written by scripts/train.py")
    ap.add_argument("--pretrained", metavar="ENV_ID",
                    help="evaluate the policy shipped for ENV_ID instead of a run folder "
                    "(cannula_env.pretrained)")
    ap.add_argument("--out", help="with --pretrained: folder for the result files")
    ap.add_argument("--model", help="model zip (default RUN/model.zip)")
    ap.add_argument("--episodes", type=int, default=100, help="evaluation episodes")
    ap.add_argument("--seed", type=int, default=1_000_000, help="first goal seed")
    ap.add_argument("--env-kwargs", help="dict literal overriding the run's env_kwargs")
    ap.add_argument("--max-episode-steps", type=int,
                    help="time limit per episode (default: the run's)")
    ap.add_argument("--video", help="rollout video path (.mp4 or .gif)")
    ap.add_argument("--video-episodes", type=int, default=1,
                    help="episodes recorded in the video")
    ap.add_argument("--tag", help="suffix of the result files (default: the dynamics)")
    args = ap.parse_args(argv)
    extra = parse_literal(args.env_kwargs) if args.env_kwargs else {}
    video = Path(args.video) if args.video else None
    if (args.run is None) == (args.pretrained is None):
        ap.error("give either a run folder or --pretrained ENV_ID")
    if args.pretrained:
        try:
            res = evaluate_pretrained(args.pretrained, args.episodes, args.seed, extra, video,
                                      args.video_episodes, args.max_episode_steps,
                                      Path(args.out) if args.out else None)
        except ValueError as exc:
            raise SystemExit(str(exc)) from exc
    else:
        res = evaluate(Path(args.run), args.episodes, args.seed, extra, video,
                       args.video_episodes, args.max_episode_steps,
                       Path(args.model) if args.model else None, args.tag)
    print(table(res))
    print(json.dumps({k: v for k, v in res.items() if k not in ("env_kwargs",)}, indent=2))
    return res


if __name__ == "__main__":
    main()
