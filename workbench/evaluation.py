"""Evaluation of trained policies and the tables of their results.

``rollouts`` runs seeded episodes of a policy (obs -> action): goals from ``reset(seed=SEED + k)``,
deterministic actions, the true final tip error (``info["tip_error"]``, without sensor noise) at
the end of each episode (the time limit, or termination on success), the env's own success
criterion at its end (``info["is_success"]``: for ``CannulaReachPose-v0`` position and direction;
on the measured tip, as the env rewards it, so sensor noise enters it), the steps of each episode
on which an actuation limit stopped a tube (``info["actuation_limited"]``), the steps in
collision in a constrained workspace (``info["episode_collisions"]``),
the final direction error where the env reports one (``info["angle_error"]``) and, for path
following, the tracking error of every step (``info["tracking_error"]``: the mean and maximum over
each episode). :func:`evaluate` does it for the model of a training run (its ``config.yml``
environment without the tolerance curriculum), :func:`evaluate_pretrained` for a shipped policy,
:func:`evaluate_conditions` for a set of policies under named conditions (env kwargs on top of the
training environment; ``configs/robustness.yml``). :func:`group_row` and :func:`markdown` summarise
the results of several training seeds with their intervals (rl-baselines3-zoo / rliable style: the
two-stage bootstrap over seeds and episodes, the Wilson interval of the pooled episodes, the IQM
over seeds). The entry points are ``scripts/evaluate.py``, ``scripts/evaluate_robustness.py`` and
``scripts/rl_results.py``.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import yaml
from tqdm.auto import tqdm

import cannula_env

from .stats import hierarchical_bootstrap_ci, iqm, wilson_interval

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONDITIONS = ROOT / "configs" / "robustness.yml"

__all__ = ["publish_table", "THRESHOLDS_MM", "rollouts", "evaluate", "evaluate_pretrained",
           "evaluate_baseline", "table",
           "write_video", "load_group", "group_row", "markdown", "MEASURES", "task_row",
           "task_markdown", "load_conditions", "slug",
           "evaluate_conditions", "DEFAULT_CONDITIONS"]

THRESHOLDS_MM = (0.5, 1.0, 2.0)


def rollouts(act, env_id: str, env_kwargs: dict, episodes: int = 100, seed: int = 1_000_000,
             max_episode_steps: int | None = None, video: Path | None = None,
             video_episodes: int = 1, desc: str = "evaluating", progress: bool = True,
             safety_filter: bool = False) -> dict:
    """Run ``episodes`` seeded episodes of ``act`` (obs -> action) and collect the statistics
    (see the module docstring); frames of the first ``video_episodes`` under ``"frames"``.
    ``safety_filter``: ``act`` acts through the env's safety filter (the env option
    ``safety_filter``), and the results count the steps it changed and those it held still."""
    # None: the registration's time limit (none for path following: one traversal)
    steps = max_episode_steps if max_episode_steps is not None else \
        gym.spec(env_id).max_episode_steps
    if safety_filter:
        env_kwargs = {**env_kwargs, "safety_filter": True}
    safety_filter = bool(env_kwargs.get("safety_filter", False))
    env = gym.make(env_id, max_episode_steps=steps,
                   render_mode="rgb_array" if video else None, **env_kwargs)
    filtered: list[int] = []
    held: list[int] = []
    errors, best, lengths, snaps, truncs, frames = [], [], [], [], [], []
    succ, angles, track_mean, track_max, limited, collisions = [], [], [], [], [], []
    t0 = time.perf_counter()
    nsteps = 0
    bar = tqdm(range(episodes), desc=f"{desc} ({env_kwargs.get('dynamics', 'mujoco')})",
               unit="episode", disable=not progress)
    for k in bar:
        obs, info = env.reset(seed=seed + k)
        if hasattr(act, "bind"):  # a controller that reads its env (cannula_env.baselines)
            act.bind(env)
        record = video is not None and k < video_episodes
        if record:
            frames.append(env.render())
        done, n, closest, nsnap, track, nlim = False, 0, info["tip_error"], 0, [], 0
        nfilt = nheld = 0
        while not done:
            obs, _, term, trunc, info = env.step(act(obs))
            n += 1
            if safety_filter:
                nfilt += int(info["safety_filter"]["change"] > 0.0)
                nheld += int(info["safety_filter"]["held"])
            nlim += int(bool(info.get("actuation_limited", False)))
            nsnap += int(info.get("snaps", 0))
            closest = min(closest, info["tip_error"])
            if "tracking_error" in info:
                track.append(info["tracking_error"])
            done = term or trunc
            if record:
                frames.append(env.render())
        filtered.append(nfilt)
        held.append(nheld)
        errors.append(info["tip_error"])
        succ.append(bool(info.get("is_success", False)))
        limited.append(nlim)
        if "episode_collisions" in info:  # constrained workspaces: steps in collision
            collisions.append(int(info["episode_collisions"]))
        if "angle_error" in info:
            angles.append(float(info["angle_error"]))
        if track:
            track_mean.append(float(np.mean(track)))
            track_max.append(float(np.max(track)))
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
        "is_success": float(np.mean(succ)), "successes": succ,
        "limited_steps_per_episode": limited, "safety_filter": safety_filter,
    }
    if safety_filter:
        res["filtered_steps_per_episode"] = filtered
        res["held_steps_per_episode"] = held
    if collisions:
        res["collision_steps_per_episode"] = collisions
        res["collision_episodes"] = float(np.mean(np.array(collisions) > 0))
    if angles:
        res["angle_errors_deg"] = [float(np.degrees(a)) for a in angles]
        res["mean_angle_error_deg"] = float(np.degrees(np.mean(angles)))
    if track_mean:
        res["tracking_error_mm"] = {  # per episode: the mean and the maximum over its steps
            "mean": float(1e3 * np.mean(track_mean)), "max": float(1e3 * np.max(track_max)),
            "episode_means": [float(1e3 * x) for x in track_mean],
            "episode_maxima": [float(1e3 * x) for x in track_max]}
    if video is not None and frames:
        res["video"] = str(write_video(video, frames, fps=fps))
    return res


def evaluate(run: Path, episodes: int = 100, seed: int = 1_000_000,
             env_kwargs: dict | None = None, video: Path | None = None, video_episodes: int = 1,
             max_episode_steps: int | None = None, model_path: Path | None = None,
             tag: str | None = None, progress: bool = True, safety_filter: bool = False
             ) -> dict:
    """Evaluate the policy of a run folder (see the module docstring); returns the results.
    ``safety_filter``: the policy acts through the env's safety filter (the env option
    ``safety_filter``); the files' default tag then ends in ``_filtered``."""
    from .training import load_normalizer, load_run_model

    with open(run / "config.yml") as f:
        cfg = yaml.safe_load(f)
    trained = dict(cfg.get("env_kwargs") or {})
    trained.pop("tolerance_curriculum", None)
    kw = {**trained, **(env_kwargs or {})}
    steps = max_episode_steps or cfg.get("max_episode_steps", cannula_env.MAX_EPISODE_STEPS)
    # loaded with the training env's spaces: SB3 refuses a model (and its statistics) whose
    # spaces differ, and an evaluation condition such as sensor noise widens the bounds
    model, used = load_run_model(run, cfg, trained, model_path)
    vn = load_normalizer(run, cfg, trained, model_path)

    def act(obs):
        o = vn.normalize_obs(obs) if vn is not None else obs
        return model.predict(o, deterministic=True)[0]

    res = {"run": str(run), "model": str(used),
           **rollouts(act, cfg["env_id"], kw, episodes, seed, steps, video, video_episodes,
                      f"evaluating {run.name}", progress, safety_filter)}
    save(res, run, tag or kw.get("dynamics", "mujoco") + ("_filtered" if res["safety_filter"]
                                                          else ""))
    return res


def evaluate_pretrained(env_id: str, episodes: int = 100, seed: int = 1_000_000,
                        env_kwargs: dict | None = None, video: Path | None = None,
                        video_episodes: int = 1, max_episode_steps: int | None = None,
                        out: Path | None = None, progress: bool = True,
                        folder: Path | None = None, safety_filter: bool = False) -> dict:
    """Evaluate the shipped policy of ``env_id`` (:func:`cannula_env.pretrained.load_policy`;
    ``folder``: another policy folder; ``safety_filter``: through the env's safety filter);
    with ``out`` the results go to
    ``out/eval_<dynamics>.json`` and ``.md`` (``eval_<dynamics>_filtered`` filtered)."""
    from cannula_env.pretrained import load_policy

    policy = load_policy(env_id, folder=folder, **(env_kwargs or {}))
    res = {"pretrained": env_id,
           **rollouts(policy, env_id, policy.env_kwargs, episodes, seed,
                      max_episode_steps or policy.card.get("max_episode_steps"), video,
                      video_episodes, f"evaluating the shipped {env_id}", progress,
                      safety_filter)}
    if out is not None:
        save(res, out, policy.env_kwargs.get("dynamics", "mujoco")
             + ("_filtered" if res["safety_filter"] else ""))
    return res


def evaluate_baseline(env_id: str, episodes: int = 100, seed: int = 1_000_000,
                      env_kwargs: dict | None = None, refresh: int = 1,
                      max_episode_steps: int | None = None, out: Path | None = None,
                      video: Path | None = None, progress: bool = True,
                      avoid: bool = True) -> dict:
    """Evaluate the model-based baseline (:class:`cannula_env.baselines.JacobianTracker`) with
    the same protocol on the id's training environment (its ``configs/sac.yml`` entry without
    the curriculum) updated with ``env_kwargs``; with ``out`` the results go to
    ``out/eval_<dynamics>.json`` and ``.md``. ``avoid``: the tracker's defaults (it keeps clear
    of obstacles, and of folds where the env observes the stability); False: greedy, straight
    for the target."""
    from cannula_env.baselines import JacobianTracker

    from .training import load_config

    cfg = load_config(ROOT / "configs" / "sac.yml", env_id)
    kw = dict(cfg.get("env_kwargs") or {})
    kw.pop("tolerance_curriculum", None)
    kw.update(env_kwargs or {})
    steps = max_episode_steps or cfg.get("max_episode_steps")
    tracker = (JacobianTracker(refresh) if avoid else
               JacobianTracker(refresh, avoid_obstacles=False, avoid_snaps=False))
    avoids = [name for name, on in (("obstacles", avoid and env_id.endswith("Constrained-v0")),
                                    ("snaps", avoid and bool(kw.get("observe_stability"))))
              if on]
    label = f"jacobian (refresh {refresh}" + (f", avoiding {' and '.join(avoids)})" if avoids
                                               else ")")
    res = {"baseline": label,
           **rollouts(tracker, env_id, kw, episodes, seed, steps, video,
                      desc="evaluating the Jacobian baseline", progress=progress)}
    if out is not None:
        save(res, out, kw.get("dynamics", "mujoco"))
    return res


def save(res: dict, folder: Path, tag: str) -> None:
    """``folder/eval_<tag>.json`` (the results) and ``.md`` (:func:`table`)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"eval_{tag}.json").write_text(json.dumps(res, indent=2))
    (folder / f"eval_{tag}.md").write_text(table(res))


def table(res: dict) -> str:
    s = res["success"]
    cols = [f"success @ {k}" for k in s] + ["mean error [mm]", "max error [mm]"]
    cells = [f"{100 * v:.1f} %" for v in s.values()] + [f"{res['mean_error_mm']:.3f}",
                                                         f"{res['max_error_mm']:.3f}"]
    if "is_success" in res:  # the env's own criterion (pose: position and direction)
        cols.append("is_success")
        cells.append(f"{100 * res['is_success']:.1f} %")
    if "collision_episodes" in res:
        cols.append("episodes with a collision")
        cells.append(f"{100 * res['collision_episodes']:.1f} %")
    if "mean_angle_error_deg" in res:
        cols.append("mean final angle error [deg]")
        cells.append(f"{res['mean_angle_error_deg']:.2f}")
    if "tracking_error_mm" in res:
        cols += ["mean tracking error [mm]", "max tracking error [mm]"]
        cells += [f"{res['tracking_error_mm']['mean']:.3f}",
                  f"{res['tracking_error_mm']['max']:.3f}"]
    head = "| dynamics | episodes | " + " | ".join(cols) + " |\n"
    sep = "|---" * (2 + len(cols)) + "|\n"
    row = (f"| {res['env_kwargs'].get('dynamics', 'mujoco')} | {res['episodes']} | "
           + " | ".join(cells) + " |\n")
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


def load_group(files: list[str]) -> list[dict]:
    """The evaluation results of one group; each must carry per-episode final errors (every
    evaluation does; :func:`task_row` checks its own measure's fields)."""
    out = []
    for f in files:
        res = json.loads(Path(f).read_text())
        if "errors_mm" not in res:
            raise SystemExit(f"{f}: no per-episode errors ('errors_mm'); evaluate the run again "
                             "with the current scripts/evaluate.py")
        out.append(res)
    if not out:
        raise SystemExit("a --group needs at least one eval_*.json file")
    return out


def group_row(label: str, results: list[dict], seed: int = 0) -> dict:
    """Statistics of one group (fractions, not percentages)."""
    errs = [np.asarray(r["errors_mm"], dtype=float) for r in results]
    row: dict = {"label": label, "seeds": len(errs), "episodes": [int(e.size) for e in errs],
                 "mean_error_mm": float(np.mean([e.mean() for e in errs])),
                 "snaps_per_episode": float(np.mean([np.mean(r.get("snaps_per_episode", [0]))
                                                     for r in results]))}
    for tol in THRESHOLDS_MM:
        hits = [(e <= tol).astype(float) for e in errs]
        per_seed = np.array([h.mean() for h in hits])
        k, n = int(sum(h.sum() for h in hits)), int(sum(h.size for h in hits))
        row[f"{tol} mm"] = {
            "mean": float(per_seed.mean()), "per_seed": per_seed.tolist(),
            "bootstrap": hierarchical_bootstrap_ci(hits, seed=seed),
            "wilson": wilson_interval(k, n), "iqm": iqm(per_seed)}
    return row


#: What a group's table row measures: final tip errors (success at each tolerance), the env's
#: own ``is_success`` at the end (pose goals), or the mean tracking error of each traversal
MEASURES = ("final_error", "is_success", "tracking_error")


def task_row(label: str, results: list[dict], measure: str, seed: int = 0) -> dict:
    """Statistics of one group by ``measure`` (see :data:`MEASURES`): ``final_error`` is
    :func:`group_row`; ``is_success``: the success rate (fraction) over seeds with the
    two-stage bootstrap and the Wilson interval; ``tracking_error``: the mean over seeds of
    each seed's mean tracking error per traversal [mm], its two-stage bootstrap interval, and
    the IQM and the median over seeds and episodes."""
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
    if measure == "final_error":
        return group_row(label, results, seed)
    key = "successes" if measure == "is_success" else "tracking_error_mm"
    missing = [r.get("run", r.get("env_id", "?")) for r in results if key not in r]
    if missing:
        raise SystemExit(f"no {key!r} in the evaluation of {missing}; evaluate again with the "
                         f"current scripts/evaluate.py")
    if measure == "is_success":
        xs = [np.asarray(r["successes"], dtype=float) for r in results]
    else:
        xs = [np.asarray(r["tracking_error_mm"]["episode_means"], dtype=float) for r in results]
    per_seed = np.array([x.mean() for x in xs])
    row: dict = {"label": label, "measure": measure, "seeds": len(xs),
                 "episodes": [int(x.size) for x in xs], "mean": float(per_seed.mean()),
                 "per_seed": per_seed.tolist(),
                 "bootstrap": hierarchical_bootstrap_ci(xs, seed=seed), "iqm": iqm(per_seed)}
    if measure == "is_success":
        k, n = int(sum(x.sum() for x in xs)), int(sum(x.size for x in xs))
        row["wilson"] = wilson_interval(k, n)
    else:
        row["median"] = float(np.median(np.concatenate(xs)))
    return row


def task_markdown(rows: list[dict]) -> str:
    """Table of :func:`task_row` rows of one measure (``is_success`` or ``tracking_error``)."""
    measures = {r["measure"] for r in rows}
    if len(measures) != 1:
        raise ValueError(f"one measure per table, got {sorted(measures)}")
    if measures == {"is_success"}:
        out = ["| result | seeds x episodes | success [bootstrap] [Wilson] | per seed | IQM |\n",
               "|---|---|---|---|---|\n"]
        for r in rows:
            b, w = r["bootstrap"], r["wilson"]
            eps = "/".join(str(e) for e in sorted(set(r["episodes"])))
            seeds = " / ".join(f"{100 * x:.0f}" for x in r["per_seed"])
            out.append(f"| {r['label']} | {r['seeds']} x {eps} | {100 * r['mean']:.1f} % "
                       f"[{100 * b[0]:.1f}, {100 * b[1]:.1f}] [{100 * w[0]:.1f}, "
                       f"{100 * w[1]:.1f}] | {seeds} % | {100 * r['iqm']:.1f} % |\n")
        return "".join(out)
    out = ["| result | seeds x episodes | mean tracking error [mm] [bootstrap] | per seed [mm] "
           "| IQM [mm] | median traversal [mm] |\n", "|---|---|---|---|---|---|\n"]
    for r in rows:
        b = r["bootstrap"]
        eps = "/".join(str(e) for e in sorted(set(r["episodes"])))
        seeds = " / ".join(f"{x:.3f}" for x in r["per_seed"])
        out.append(f"| {r['label']} | {r['seeds']} x {eps} | {r['mean']:.3f} [{b[0]:.3f}, "
                   f"{b[1]:.3f}] | {seeds} | {r['iqm']:.3f} | {r['median']:.3f} |\n")
    return "".join(out)


def markdown(rows: list[dict]) -> str:
    head = ("| result | seeds x episodes | " + " | ".join(
        f"success @ {t} mm [bootstrap] [Wilson]" for t in THRESHOLDS_MM)
        + " | IQM @ 1 mm | mean error [mm] |\n")
    out = [head, "|---" * (4 + len(THRESHOLDS_MM)) + "|\n"]
    for r in rows:
        cells = []
        for t in THRESHOLDS_MM:
            c = r[f"{t} mm"]
            b, w = c["bootstrap"], c["wilson"]
            cells.append(f"{100 * c['mean']:.1f} % [{100 * b[0]:.1f}, {100 * b[1]:.1f}] "
                         f"[{100 * w[0]:.1f}, {100 * w[1]:.1f}]")
        eps = "/".join(str(e) for e in sorted(set(r["episodes"])))
        out.append(f"| {r['label']} | {r['seeds']} x {eps} | " + " | ".join(cells)
                   + f" | {100 * r['1.0 mm']['iqm']:.1f} % | {r['mean_error_mm']:.3f} |\n")
    return "".join(out)


def load_conditions(path: Path, only: list[str] | None = None) -> dict[str, dict]:
    """The named conditions of a YAML file (``conditions: {name: {env_kwarg: value}}``)."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    conds = data.get("conditions")
    if not isinstance(conds, dict) or not conds:
        raise SystemExit(f"{path}: expected a non-empty mapping 'conditions: {{name: kwargs}}'")
    for name, kw in conds.items():
        if kw is not None and not isinstance(kw, dict):
            raise SystemExit(f"{path}: condition {name!r} must map env_kwargs to values, "
                             f"got {kw!r}")
    conds = {str(k): dict(v or {}) for k, v in conds.items()}
    if only:
        missing = [k for k in only if k not in conds]
        if missing:
            raise SystemExit(f"unknown condition(s) {missing}; {path} has {list(conds)}")
        conds = {k: conds[k] for k in only}
    return conds


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.]+", "_", text).strip("_")


def evaluate_conditions(policies: list[str], conditions: dict[str, dict], dynamics: list[str], *,
            pretrained: bool, episodes: int, seed: int, out: Path,
            max_episode_steps: int | None = None) -> list[dict]:
    """Evaluate every policy under every condition and dynamics; one table row per
    (condition, dynamics) with the policies as seeds."""
    rows = []
    total = len(conditions) * len(dynamics) * len(policies)
    done, t0 = 0, time.perf_counter()
    for name, kw in conditions.items():
        for dyn in dynamics:
            results = []
            for pol in policies:
                done += 1
                env_kwargs = {**kw, "dynamics": dyn}
                folder = out / slug(name) / slug(Path(pol).name if not pretrained else pol)
                print(f"[{done}/{total}, {time.perf_counter() - t0:.0f} s] {name} / {dyn} / "
                      f"{pol}", flush=True)
                if pretrained:
                    res = evaluate_pretrained(pol, episodes, seed, env_kwargs,
                                              max_episode_steps=max_episode_steps, out=folder)
                else:
                    res = evaluate(Path(pol), episodes, seed, env_kwargs,
                                   max_episode_steps=max_episode_steps,
                                   tag=f"robustness_{slug(name)}_{dyn}")
                    folder.mkdir(parents=True, exist_ok=True)
                    (folder / f"eval_{dyn}.json").write_text(json.dumps(res, indent=2))
                results.append(res)
            label = f"{name}, {'MuJoCo' if dyn == 'mujoco' else 'solver'}"
            row = group_row(label, results)
            row.update(condition=name, dynamics=dyn, env_kwargs=kw)
            rows.append(row)
    return rows


def publish_table(text: str, readme: str | Path | None = None, block: str = "rl-results") -> None:
    """Print a result table and, with ``readme``, write it into that markdown file between
    its ``<!-- sweep:BLOCK -->`` markers."""
    from .distributed import update_markdown_block

    print(text)
    if readme:
        update_markdown_block(readme, block, text)
        print(f"wrote the table into {readme} (block {block!r})")
