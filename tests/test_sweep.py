"""Sweeps on Ray Tune (workbench.distributed, scripts/sweep.py) and the statistics of their
tables (workbench.stats).

The Ray test runs a tiny sweep (2 seeds x 2000 SAC + HER steps) on a local Ray with 2 CPUs,
kills one trial's worker process after its first checkpoint, and checks that the trial was
restored from that checkpoint, that both trials finished and that both reach the table.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from _ray import local_ray  # noqa: F401  (the fixture)

from workbench import stats
from workbench.distributed import (
    SweepSpec,
    aggregate,
    load_sweep,
    point_label,
    results_table,
    sample_points,
    trial_args,
    update_markdown_block,
)

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------------- statistics
def test_iqm_trims_a_quarter_from_each_end():
    scipy_stats = pytest.importorskip("scipy.stats")
    assert stats.iqm([1, 2, 3, 4, 100]) == 3.0  # floor(5/4) = 1 cut from each end
    assert stats.iqm([0.9, 0.95, 1.0]) == pytest.approx(0.95)  # fewer than 4: the mean
    rng = np.random.default_rng(0)
    for n in (4, 7, 12, 33):
        x = rng.standard_normal(n)
        assert stats.iqm(x) == pytest.approx(scipy_stats.trim_mean(x, 0.25), rel=1e-12)


def test_bootstrap_interval_matches_the_normal_theory_for_many_seeds():
    # 400 normal scores: the mean's 95 % interval is mean +- 1.96 sigma / sqrt(n) (central
    # limit); the percentile bootstrap reproduces its half-width to its own Monte Carlo error
    # (~3 % at 4000 resamples) plus the sample sigma's (~4 % at n = 400): 10 % allowed
    x = np.random.default_rng(1).normal(3.0, 2.0, 400)
    lo, hi = stats.bootstrap_ci(x, n_resamples=4000, seed=0)
    half = 1.96 * x.std(ddof=1) / np.sqrt(x.size)
    assert lo < x.mean() < hi
    assert (hi - lo) / 2 == pytest.approx(half, rel=0.1)
    assert stats.bootstrap_ci([0.9, 0.9, 0.9]) == (0.9, 0.9)
    s = stats.summarize([0.9, 0.95, 1.0])
    assert s.n == 3 and s.mean_low <= s.mean <= s.mean_high and 0.9 <= s.mean_low
    assert s.format(100) == f"{100 * s.mean:.1f} [{100 * s.mean_low:.1f}, {100 * s.mean_high:.1f}]"


def test_statistics_reject_bad_input():
    with pytest.raises(ValueError, match="at least one"):
        stats.iqm([])
    with pytest.raises(ValueError, match="finite"):
        stats.summarize([1.0, float("nan")])
    with pytest.raises(ValueError, match="confidence"):
        stats.bootstrap_ci([1.0, 2.0], confidence=1.5)


# ---------------------------------------------------------------------- sweep files
def test_sweep_files_parse_and_expand():
    for path in sorted((ROOT / "configs" / "sweeps").glob("*.yml")):
        spec = load_sweep(path)
        assert len(sample_points(spec)) == spec.n_configurations, path
    spec = load_sweep(ROOT / "configs" / "sweeps" / "reach_asha.yml")
    points = sample_points(spec)
    assert points == sample_points(spec)  # drawn from search_seed: reproducible
    lr = [p["hyperparams.learning_rate"] for p in points]
    assert all(1e-4 <= v <= 3e-3 for v in lr) and len(set(lr)) == len(lr)
    assert {p["hyperparams.batch_size"] for p in points} <= {128, 256, 512}
    spec = load_sweep(ROOT / "configs" / "sweeps" / "reach_seeds.yml")
    assert spec.n_trials == 2 * 3
    args = trial_args(spec.train_args, {"env_kwargs.robot": "table2",
                                        "hyperparams.learning_rate": 0.002}, seed=2)
    assert args.seed == 2 and args.env_kwargs == "{'robot': 'table2'}"
    assert args.hyperparams[-1] == "learning_rate=0.002" and args.checkpoint_freq == 25000


@pytest.mark.parametrize("fields, match", [
    ({"seeds": ()}, "seeds"),
    ({"grid": {"nonsense": (1, 2)}}, "nonsense"),
    ({"grid": {"seed": (1, 2)}}, "set by the sweep"),
    ({"train_args": ("--checkpoint-freq", "0")}, "checkpoint-freq"),
    ({"train_args": ("--seed", "3")}, "--seed"),
    ({"search": {"hyperparams.learning_rate": {"loguniform": [0, 1]}}, "num_samples": 2},
     "low > 0"),
    ({"search": {"hyperparams.gamma": {"normal": [0, 1]}}, "num_samples": 2}, "one of"),
    ({"num_samples": 3}, "without a search space"),
    ({"scheduler": {"type": "pbt"}}, "scheduler.type"),
    ({"scheduler": {"type": "asha"}, "train_args": ("--eval-freq", "10")}, "eval-freq"),
    ({"metric": "accuracy"}, "not reported"),
    ({"resources": {"cpu": 0}}, "cpu > 0"),
])
def test_bad_sweep_fields_name_the_field(fields, match):
    with pytest.raises(ValueError, match=match):
        SweepSpec(name="bad", **fields)


def test_table_and_markdown_block(tmp_path):
    rows = [{"label": "lr=0.001", "seed": s, "error": None,
             "metrics": {"timesteps": 100.0, "eval_success": v, "rollout_tip_error_mm": 2.0}}
            for s, v in enumerate([0.5, 1.0, 0.75])]
    rows.append({"label": "lr=0.0003", "seed": 0, "error": "killed",
                 "metrics": {"timesteps": 50.0, "eval_success": float("nan")}})
    groups = aggregate(rows, ["eval_success", "rollout_tip_error_mm"])
    table = results_table(groups, ["eval_success", "rollout_tip_error_mm"])
    assert "| lr=0.001 | 3 | 100 | 75.0 [" in table
    assert "| lr=0.0003 | 1 (1 failed) | 50 | - | - | - | - |" in table
    readme = tmp_path / "README.md"
    readme.write_text("# results\n\n<!-- sweep:x -->\nold\n<!-- /sweep:x -->\n\ntail\n")
    assert update_markdown_block(readme, "x", table)
    text = readme.read_text()
    assert "old" not in text and table.strip() in text and text.endswith("tail\n")
    assert not update_markdown_block(readme, "y", "new")
    assert readme.read_text().rstrip().endswith("<!-- /sweep:y -->")


# ---------------------------------------------------------------------- on Ray
def _kill_after_first_checkpoint(storage: Path, killed: dict, stop: threading.Event) -> None:
    """Kill (SIGKILL) the worker of the first trial whose first report with a checkpoint the
    driver has recorded (a line of the trial's result.json: the checkpoint is stored)."""
    import json

    while not stop.is_set():
        for res in sorted(storage.rglob("result.json")):
            try:
                first = json.loads(res.read_text().splitlines()[0])
                run = Path(first["run"])
                log = yaml.safe_load((run / "sweep_trial.yml").read_text())
            except (OSError, ValueError, KeyError, IndexError, TypeError, yaml.YAMLError):
                continue  # not written yet
            if not first.get("checkpoint_dir_name"):
                continue
            pid = int(log["attempts"][-1]["pid"])
            os.kill(pid, signal.SIGKILL)
            killed.update(pid=pid, run=run, at=time.perf_counter())
            return
        time.sleep(0.2)


def test_tiny_sweep_kill_restore_and_table(local_ray, tmp_path):  # noqa: F811
    pytest.importorskip("stable_baselines3")
    from workbench.distributed import run_sweep

    # 2000 steps, a checkpoint every 400: the kill follows the first checkpoint's record in
    # the driver, which lags behind the trials when they take both cores; four more
    # checkpoints leave it time to land before the trial ends (any checkpoint will do)
    spec = SweepSpec(
        name="tiny", seeds=(0, 1), max_failures=2,
        train_args=("-n", "2000", "--n-envs", "2", "--checkpoint-freq", "400",
                    "--eval-freq", "400", "--eval-episodes", "1", "--threads", "1",
                    "--verbose", "0", "--hyperparams", "max_episode_steps=25",
                    "learning_starts=100", "batch_size=32", "buffer_size=4000",
                    "gradient_steps=1", "policy_kwargs={'net_arch': [32, 32]}"),
        grid={"hyperparams.learning_rate": (0.001,)})
    storage = tmp_path / "sweeps"
    killed: dict = {}
    stop = threading.Event()
    killer = threading.Thread(target=_kill_after_first_checkpoint,
                              args=(storage, killed, stop), daemon=True)
    killer.start()
    try:
        rows = run_sweep(spec, storage=storage)
    finally:
        stop.set()
        killer.join(timeout=5)
    assert killed, "no trial was killed (did the trials report a checkpoint?)"
    assert len(rows) == 2 and all(r["error"] is None for r in rows), rows
    assert all(r["metrics"]["timesteps"] == 2000 for r in rows), rows
    # the killed trial: a second attempt in another process, resumed from a reported checkpoint
    log = yaml.safe_load((killed["run"] / "sweep_trial.yml").read_text())
    assert len(log["attempts"]) == 2, log
    first, second = log["attempts"]
    assert second["pid"] != first["pid"] == killed["pid"]
    steps = second["resumed_from_steps"]
    assert steps > 0 and steps % 400 == 0, log
    assert (killed["run"] / f"progress_until_{steps}.csv").exists()  # train --resume's trace
    assert (killed["run"] / "checkpoints" / "model_2000_steps.zip").exists()
    assert (killed["run"] / "model.zip").exists()
    resumed = {r["run"]: r["metrics"]["resumed_from_steps"] for r in rows}
    assert resumed[str(killed["run"])] == steps and sorted(resumed.values())[0] == 0
    # both seeds reach the table of their configuration
    groups = aggregate(rows, spec.table_metrics)
    assert len(groups) == 1 and groups[0]["seeds"] == [0, 1]
    table = results_table(groups, spec.table_metrics)
    assert table.splitlines()[2].startswith(f"| {point_label(rows[0]['point'])} | 2 | 2000 |")
    ev = groups[0]["eval_success"]
    assert ev is not None and ev.n == 2 and 0.0 <= ev.mean_low <= ev.mean <= ev.mean_high <= 1.0


def test_sweep_script_dry_run_lists_every_trial(capsys, tmp_path):
    import importlib.util

    path = ROOT / "scripts" / "sweep.py"
    mod_spec = importlib.util.spec_from_file_location("sweep_script", path)
    sweep = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(sweep)
    out = sweep.main([str(ROOT / "configs" / "sweeps" / "reach_asha.yml"), "--dry-run"])
    lines = capsys.readouterr().out.splitlines()
    assert out == {"trials": 16} and len(lines) == 17 and lines[-1].startswith("16 trials")
    bad = tmp_path / "bad.yml"
    bad.write_text((ROOT / "configs" / "sweeps" / "reach_asha.yml").read_text()
                   + "\nlearning_rate: 0.1\n")
    with pytest.raises(SystemExit, match="unknown fields"):
        sweep.main([str(bad), "--dry-run"])


@pytest.mark.slow
def test_asha_search_on_ray(local_ray, tmp_path):  # noqa: F811
    """Two learning rates drawn from a search space, ASHA over the evaluation (a report per
    checkpoint): both trials report, the scheduler's table has both configurations."""
    pytest.importorskip("stable_baselines3")
    from workbench.distributed import run_sweep

    spec = SweepSpec(
        name="asha", seeds=(0,), num_samples=2, max_failures=0,
        search={"hyperparams.learning_rate": {"loguniform": [1e-4, 1e-3]}},
        scheduler={"type": "asha", "grace_period": 1, "max_t": 2, "reduction_factor": 2},
        train_args=("-n", "800", "--n-envs", "2", "--checkpoint-freq", "400",
                    "--eval-freq", "400", "--eval-episodes", "1", "--verbose", "0",
                    "--hyperparams", "max_episode_steps=25", "learning_starts=100",
                    "batch_size=32", "buffer_size=2000", "gradient_steps=1",
                    "policy_kwargs={'net_arch': [32, 32]}"))
    rows = run_sweep(spec, storage=tmp_path / "sweeps")
    assert len(rows) == 2 and all(r["error"] is None for r in rows), rows
    assert all(r["iterations"] >= 1 and "eval_success" in r["metrics"] for r in rows)
    groups = aggregate(rows, ["eval_success"])
    assert sorted(g["label"] for g in groups) == sorted(point_label(p)
                                                         for p in sample_points(spec))
