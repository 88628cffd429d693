"""Learning curves of training runs (scripts/train.py run folders) as one PNG.

Left: evaluation success at the final tolerance (``evaluations.npz``: deterministic policy,
curriculum removed) and the training rollouts' final-step success at 1 mm (``progress.csv``,
stochastic policy), against environment steps. Right: the training rollouts' final tip error
[mm] and the curriculum tolerance [mm], against wall-clock hours.

    python scripts/plot_training.py runs/sac_her_dense runs/sac_her_dense_mujoco \
        --labels "solver dynamics" "MuJoCo dynamics" --out docs/learning_curve.png
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read_progress(run: Path) -> dict[str, np.ndarray]:
    """Columns of ``progress.csv`` as float arrays (missing entries NaN)."""
    with open(run / "progress.csv") as fh:
        rows = list(csv.DictReader(fh))
    keys = rows[0].keys() if rows else []
    return {k: np.array([float(r[k]) if r.get(k) not in ("", None) else np.nan for r in rows])
            for k in keys}


def read_evaluations(run: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(timesteps, success rate) of the periodic evaluations, or None."""
    path = run / "evaluations.npz"
    if not path.exists():
        return None
    d = np.load(path)
    if "successes" not in d.files or len(d["timesteps"]) == 0:
        return None
    return d["timesteps"], d["successes"].mean(axis=1)


def plot(runs: list[Path], labels: list[str], out: Path) -> None:
    fig, (ax_s, ax_e) = plt.subplots(1, 2, figsize=(11, 4))
    for k, (run, label) in enumerate(zip(runs, labels, strict=True)):
        color = f"C{k}"
        prog = read_progress(run)
        steps = prog.get("time/total_timesteps")
        ev = read_evaluations(run)
        if ev is not None:
            ax_s.plot(ev[0], 100 * ev[1], "o-", color=color, label=f"{label}: evaluation")
        if steps is not None and "rollout/success_1mm" in prog:
            ax_s.plot(steps, 100 * prog["rollout/success_1mm"], color=color, alpha=0.35,
                      label=f"{label}: training rollouts")
        hours = prog.get("time/time_elapsed")
        if hours is not None and "rollout/final_tip_error_mm" in prog:
            ax_e.semilogy(hours / 3600, prog["rollout/final_tip_error_mm"], color=color,
                          label=f"{label}: final tip error")
            if "env/tolerance_mm" in prog:
                ax_e.semilogy(hours / 3600, prog["env/tolerance_mm"], "--", color=color,
                              alpha=0.6, label=f"{label}: curriculum tolerance")
    ax_s.set(xlabel="environment steps", ylabel="success at 1 mm [%]", ylim=(0, 100))
    ax_s.axhline(90, color="0.5", lw=0.8, ls=":")
    ax_s.grid(alpha=0.3)
    ax_s.legend(fontsize=7)
    ax_e.set(xlabel="wall-clock time [h]", ylabel="[mm]")
    ax_e.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax_e.grid(alpha=0.3, which="both")
    ax_e.legend(fontsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders")
    ap.add_argument("--labels", nargs="+", help="one label per run (default: folder names)")
    ap.add_argument("--out", type=Path, default=Path("learning_curve.png"),
                    help="figure path (PNG; default %(default)s)")
    args = ap.parse_args(argv)
    labels = args.labels or [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        raise SystemExit(f"--labels: {len(labels)} labels for {len(args.runs)} runs")
    for r in args.runs:
        if not (r / "progress.csv").exists():
            raise SystemExit(f"{r}: no progress.csv (not a scripts/train.py run folder?)")
    plot(args.runs, labels, args.out)
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
