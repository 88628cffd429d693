"""Evaluate policies in and out of distribution: sensor noise, actuation noise, unseen robots,
unmodelled tip loads.

Each condition of ``--conditions`` (default ``configs/robustness.yml``) is a set of env_kwargs
put on top of the policy's training environment; every policy runs the same seeded episodes
(``scripts/evaluate.py``'s protocol: goals from ``reset(seed=SEED + k)``, deterministic actions,
the true final tip error) under every condition and dynamics. The policies are training runs
(one per seed: the table's intervals then cover the spread between seeds, as in
``scripts/rl_results.py``) or a shipped policy (``--pretrained ENV_ID``: one seed, the interval
is over episodes only). Writes ``OUT/<condition>/<policy>/eval_<dynamics>.json`` per run,
``OUT/robustness.md`` / ``.json`` (the table), and with ``--readme FILE`` the table into FILE
between ``<!-- sweep:BLOCK -->`` markers.

Example::

    python scripts/evaluate_robustness.py --pretrained cannula_env/CannulaReachGoal-v0 \\
        --dynamics solver mujoco --episodes 100 --out runs/robustness \\
        --readme cannula_env/README.md --block robustness
    python scripts/evaluate_robustness.py runs/reach_s0 runs/reach_s1 runs/reach_s2
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import evaluate  # noqa: E402
import rl_results  # noqa: E402
import yaml  # noqa: E402

from workbench.distributed import update_markdown_block  # noqa: E402

DEFAULT_CONDITIONS = ROOT / "configs" / "robustness.yml"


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


def run_all(policies: list[str], conditions: dict[str, dict], dynamics: list[str], *,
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
                    res = evaluate.evaluate_pretrained(pol, episodes, seed, env_kwargs,
                                                       max_episode_steps=max_episode_steps,
                                                       out=folder)
                else:
                    res = evaluate.evaluate(Path(pol), episodes, seed, env_kwargs,
                                            max_episode_steps=max_episode_steps,
                                            tag=f"robustness_{slug(name)}_{dyn}")
                    folder.mkdir(parents=True, exist_ok=True)
                    (folder / f"eval_{dyn}.json").write_text(json.dumps(res, indent=2))
                results.append(res)
            label = f"{name}, {'MuJoCo' if dyn == 'mujoco' else 'solver'}"
            row = rl_results.group_row(label, results)
            row.update(condition=name, dynamics=dyn, env_kwargs=kw)
            rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", help="training run folders (one per seed)")
    ap.add_argument("--pretrained", metavar="ENV_ID",
                    help="evaluate the shipped policy of ENV_ID instead of run folders")
    ap.add_argument("--conditions", type=Path, default=DEFAULT_CONDITIONS,
                    help="YAML file of named conditions (default configs/robustness.yml)")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="run only these conditions")
    ap.add_argument("--dynamics", nargs="+", choices=("solver", "mujoco"), default=["solver"])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per condition")
    ap.add_argument("--seed", type=int, default=1_000_000, help="first goal seed")
    ap.add_argument("--max-episode-steps", type=int, help="time limit (default: the policy's)")
    ap.add_argument("--out", type=Path, default=Path("runs") / "robustness",
                    help="output folder (default runs/robustness)")
    ap.add_argument("--readme", help="markdown file to write the table into")
    ap.add_argument("--block", default="robustness", help="marker name of the table's block")
    args = ap.parse_args(argv)
    if bool(args.runs) == bool(args.pretrained):
        ap.error("give either run folders or --pretrained ENV_ID")
    if args.episodes < 1:
        ap.error(f"--episodes must be >= 1, got {args.episodes}")
    conditions = load_conditions(args.conditions, args.only)
    policies = [args.pretrained] if args.pretrained else list(args.runs)
    n = len(conditions) * len(args.dynamics) * len(policies)
    print(f"{len(conditions)} conditions x {len(args.dynamics)} dynamics x {len(policies)} "
          f"policies = {n} evaluations of {args.episodes} episodes; results in {args.out}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = run_all(policies, conditions, list(args.dynamics), pretrained=bool(args.pretrained),
                   episodes=args.episodes, seed=args.seed, out=args.out,
                   max_episode_steps=args.max_episode_steps)
    text = rl_results.markdown(rows)
    print(text)
    (args.out / "robustness.md").write_text(text)
    (args.out / "robustness.json").write_text(json.dumps(rows, indent=2))
    if args.readme:
        update_markdown_block(args.readme, args.block, text)
        print(f"wrote the table into {args.readme} (block {args.block!r})")
    return text


if __name__ == "__main__":
    main()
