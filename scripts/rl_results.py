"""Tables of RL results over training seeds, with intervals (rl-baselines3-zoo / rliable style).

Each ``--group LABEL FILE [FILE ...]`` is one result: the ``eval_*.json`` files that
``scripts/evaluate.py`` wrote for the training seeds of one configuration (one file per seed,
each with its per-episode final tip errors). Per group and tolerance the table gives the success
rate averaged over seeds with two 95 % intervals: the two-stage bootstrap (seeds, then episodes
within each seed: the spread between seeds and the finite number of episodes) and the Wilson
interval of all episodes pooled (which does not collapse onto 100 % as a bootstrap does when
nearly every episode succeeds); then the IQM over seeds of the per-seed success and the mean
final error. ``--readme FILE --block NAME`` writes the table between
``<!-- sweep:NAME -->`` markers (e.g. into ``cannula_env/README.md``).

Example::

    python scripts/rl_results.py \\
        --group "reach, solver-trained, MuJoCo eval" runs/reach_s*/eval_mujoco.json \\
        --readme cannula_env/README.md --block reach
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from workbench.distributed import update_markdown_block
from workbench.stats import hierarchical_bootstrap_ci, iqm, wilson_interval

TOLERANCES_MM = (0.5, 1.0, 2.0)


def load_group(files: list[str]) -> list[dict]:
    """The evaluation results of one group; each must carry per-episode errors."""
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
    for tol in TOLERANCES_MM:
        hits = [(e <= tol).astype(float) for e in errs]
        per_seed = np.array([h.mean() for h in hits])
        k, n = int(sum(h.sum() for h in hits)), int(sum(h.size for h in hits))
        row[f"{tol} mm"] = {
            "mean": float(per_seed.mean()), "per_seed": per_seed.tolist(),
            "bootstrap": hierarchical_bootstrap_ci(hits, seed=seed),
            "wilson": wilson_interval(k, n), "iqm": iqm(per_seed)}
    return row


def markdown(rows: list[dict]) -> str:
    head = ("| result | seeds x episodes | " + " | ".join(
        f"success @ {t} mm [bootstrap] [Wilson]" for t in TOLERANCES_MM)
        + " | IQM @ 1 mm | mean error [mm] |\n")
    out = [head, "|---" * (4 + len(TOLERANCES_MM)) + "|\n"]
    for r in rows:
        cells = []
        for t in TOLERANCES_MM:
            c = r[f"{t} mm"]
            b, w = c["bootstrap"], c["wilson"]
            cells.append(f"{100 * c['mean']:.1f} % [{100 * b[0]:.1f}, {100 * b[1]:.1f}] "
                         f"[{100 * w[0]:.1f}, {100 * w[1]:.1f}]")
        eps = "/".join(str(e) for e in sorted(set(r["episodes"])))
        out.append(f"| {r['label']} | {r['seeds']} x {eps} | " + " | ".join(cells)
                   + f" | {100 * r['1.0 mm']['iqm']:.1f} % | {r['mean_error_mm']:.3f} |\n")
    return "".join(out)


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--group", nargs="+", action="append", metavar=("LABEL", "FILE"),
                    required=True, help="a label and the eval_*.json files of its seeds")
    ap.add_argument("--readme", help="markdown file to write the table into")
    ap.add_argument("--block", default="rl-results",
                    help="marker name of the table's block in --readme")
    ap.add_argument("--json", help="also write the statistics to this JSON file")
    args = ap.parse_args(argv)
    rows = []
    for g in args.group:
        if len(g) < 2:
            ap.error(f"--group {g[0]!r}: give a label and at least one eval_*.json file")
        rows.append(group_row(g[0], load_group(g[1:])))
    text = markdown(rows)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))
    if args.readme:
        update_markdown_block(args.readme, args.block, text)
        print(f"wrote the table into {args.readme} (block {args.block!r})")
    return text


if __name__ == "__main__":
    main()
