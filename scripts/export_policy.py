"""Export a training run's policy as a shipped policy (``cannula_env.pretrained``).

Writes ``policy.zip`` (the policy network alone), ``normalizer.npz`` (the observation
statistics) and ``card.json`` (environment, training facts, and every ``eval_*.json`` the run
folder holds from ``scripts/evaluate.py``) into ``cannula_env/policies/<EnvName>/`` or
``--out``. Evaluate the run first so that the card carries its measured success.

Example::

    python scripts/evaluate.py runs/reach_s0 --env-kwargs "{'dynamics': 'mujoco'}"
    python scripts/export_policy.py runs/reach_s0
    python scripts/evaluate.py --pretrained cannula_env/CannulaReachGoal-v0
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

import yaml

import cannula_env  # noqa: F401  (registers the ids)
from cannula_env.pretrained import fixed_values, policy_folder, save_policy

ROOT = Path(__file__).resolve().parents[1]



def _portable(command: str) -> str:
    """A recorded command line without this machine's paths: the interpreter's, the script's
    (run from another checkout of this repository: ``scripts/NAME.py``), a ``--resume`` run
    folder outside the repository (``RUN``), and a ``--log-folder`` outside it (where the run
    was written changes nothing)."""
    words = shlex.split(command.strip())
    if words and Path(words[0]).name.startswith("python"):
        words[0] = "python"
    if len(words) > 1 and Path(words[1]).is_absolute() and Path(words[1]).parent.name == "scripts":
        words[1] = f"scripts/{Path(words[1]).name}"
    for k in range(len(words) - 1):
        if words[k] == "--resume" and Path(words[k + 1]).is_absolute() \
                and ROOT not in Path(words[k + 1]).parents:
            words[k + 1] = "RUN"
    out: list[str] = []
    k = 0
    while k < len(words):
        w = words[k]
        if w == "--log-folder" and k + 1 < len(words):
            value, width = words[k + 1], 2
        elif w.startswith("--log-folder="):
            value, width = w.split("=", 1)[1], 1
        else:
            value, width = None, 1
        folder = None if value is None else Path(value)
        if folder is None or not folder.is_absolute() or ROOT in folder.parents:
            out.extend(words[k:k + width])
        k += width
    return shlex.join(out)


def card_of(run: Path, cfg: dict, model, model_path: Path) -> dict:
    """The policy card of a run (see :mod:`cannula_env.pretrained`)."""
    kw = {k: v for k, v in (cfg.get("env_kwargs") or {}).items() if k != "tolerance_curriculum"}
    fixed = fixed_values(cfg["env_id"], kw)
    args = yaml.safe_load((run / "args.yml").read_text()) if (run / "args.yml").exists() else {}
    evaluation = {p.stem.removeprefix("eval_"): json.loads(p.read_text())
                  for p in sorted(run.glob("eval_*.json"))}
    return {
        "env_id": cfg["env_id"], "env_kwargs": kw, "fixed": fixed,
        "max_episode_steps": cfg.get("max_episode_steps"),
        "algo": cfg["algo"], "backend": cfg.get("backend", "sb3"),
        "trained_steps": int(getattr(model, "num_timesteps", 0)),
        "seed": (args or {}).get("seed"), "run": run.name, "model": model_path.name,
        "command": [_portable(c) for c in ((run / "command.txt").read_text().splitlines()
                                           if (run / "command.txt").exists() else []) if c],
        "versions": (yaml.safe_load((run / "versions.yml").read_text())
                     if (run / "versions.yml").exists() else {}),
        "evaluation": {k: {f: v[f] for f in ("episodes", "seed", "success", "mean_error_mm",
                                             "max_error_mm", "snaps", "is_success",
                                             "mean_angle_error_deg", "tracking_error_mm",
                                             "collision_episodes", "env_kwargs") if f in v}
                       for k, v in evaluation.items()},
    }


def main(argv: list[str] | None = None) -> Path:
    from workbench.training import load_normalizer, load_run_model, sb3_policy

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", help="run folder written by scripts/train.py")
    ap.add_argument("--model", help="model zip (default RUN/model.zip)")
    ap.add_argument("--out", help="policy folder (default cannula_env/policies/<EnvName>, "
                    "<EnvName>@<robot> for a robot other than the id's default)")
    ap.add_argument("--overwrite", action="store_true",
                    help="replace an existing policy folder")
    args = ap.parse_args(argv)
    run = Path(args.run)
    if not (run / "config.yml").exists():
        raise SystemExit(f"{run}: not a run folder (no config.yml)")
    cfg = yaml.safe_load((run / "config.yml").read_text())
    robot = (cfg.get("env_kwargs") or {}).get("robot")
    out = Path(args.out) if args.out else policy_folder(cfg["env_id"], robot)
    if (out / "card.json").exists() and not args.overwrite:
        raise SystemExit(f"{out} holds a policy already: pass --overwrite to replace it")
    kw = dict(cfg.get("env_kwargs") or {})
    model_path = Path(args.model) if args.model else None
    model, used = load_run_model(run, cfg, kw, model_path)
    vn = load_normalizer(run, cfg, kw, model_path)
    card = card_of(run, cfg, model, used)
    if not card["evaluation"]:
        print(f"note: {run} has no eval_*.json: the card will state no measured success "
              "(run scripts/evaluate.py first)", file=sys.stderr)
    save_policy(out, policy=sb3_policy(model), normalizer=vn, card=card)
    size = sum(p.stat().st_size for p in out.iterdir()) / 1e6
    print(f"wrote {out} ({size:.1f} MB): {cfg['env_id']}, {card['trained_steps']} steps")
    return out


if __name__ == "__main__":
    main()
