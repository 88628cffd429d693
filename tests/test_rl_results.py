"""Result statistics over training seeds: workbench.stats' two-stage bootstrap and Wilson
interval, and scripts/rl_results.py's table."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from workbench.stats import bootstrap_ci, hierarchical_bootstrap_ci, wilson_interval

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import rl_results  # noqa: E402


def test_wilson_interval_closed_form():
    # 98 / 100 at 95 %: the textbook Wilson interval [0.9300, 0.9945]; 0 / 10 -> [0, 0.2775]
    lo, hi = wilson_interval(98, 100)
    assert lo == pytest.approx(0.92999, abs=1e-4) and hi == pytest.approx(0.99450, abs=1e-4)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    with pytest.raises(ValueError, match="successes"):
        wilson_interval(11, 10)


def test_two_stage_bootstrap_reduces_to_its_levels():
    rng = np.random.default_rng(1)
    x = (rng.random(200) < 0.7).astype(float)
    # one seed: the ordinary bootstrap over episodes (same resample count: Monte Carlo noise
    # of the 2.5 % quantile with 20k resamples is ~0.005 here)
    a = hierarchical_bootstrap_ci([x], n_resamples=20_000)
    b = bootstrap_ci(x, n_resamples=20_000)
    assert np.allclose(a, b, atol=0.01), (a, b)
    # seeds that differ but are constant within: only the seed level varies
    groups = [np.ones(50), np.zeros(50), np.ones(50)]
    a = hierarchical_bootstrap_ci(groups, n_resamples=20_000)
    b = bootstrap_ci([1.0, 0.0, 1.0], n_resamples=20_000)
    assert np.allclose(a, b, atol=1e-12), (a, b)
    # identical seeds: no wider than one seed's episode bootstrap with 3x the episodes
    same = hierarchical_bootstrap_ci([x, x, x], n_resamples=20_000)
    one = hierarchical_bootstrap_ci([x], n_resamples=20_000)
    assert same[1] - same[0] < one[1] - one[0]
    with pytest.raises(ValueError, match="groups"):
        hierarchical_bootstrap_ci([])


def test_rl_results_table(tmp_path):
    files = []
    for k, errs in enumerate([[0.2, 0.8, 1.5, 0.4], [0.9, 0.3, 0.6, 2.5], [0.1, 0.2, 0.3, 0.4]]):
        f = tmp_path / f"eval_{k}.json"
        f.write_text(json.dumps({"errors_mm": errs, "snaps_per_episode": [0, 1, 0, 0]}))
        files.append(str(f))
    readme = tmp_path / "README.md"
    readme.write_text("# results\n<!-- sweep:reach -->\nold\n<!-- /sweep:reach -->\ntail\n")
    text = rl_results.main(["--group", "reach", *files, "--readme", str(readme),
                            "--block", "reach", "--json", str(tmp_path / "s.json")])
    rows = json.loads((tmp_path / "s.json").read_text())
    # per-seed success at 1 mm: 3/4, 3/4, 4/4 -> mean 0.8333
    assert rows[0]["1.0 mm"]["per_seed"] == [0.75, 0.75, 1.0]
    assert rows[0]["1.0 mm"]["mean"] == pytest.approx(5 / 6)
    assert rows[0]["seeds"] == 3 and "83.3 %" in text
    body = readme.read_text()
    assert "old" not in body and "| reach | 3 x 4 |" in body and body.endswith("tail\n")
    (tmp_path / "bad.json").write_text(json.dumps({"success": {}}))
    with pytest.raises(SystemExit, match="errors_mm"):
        rl_results.main(["--group", "x", str(tmp_path / "bad.json")])


def test_rl_results_task_measures(tmp_path):
    # pose: the env's own success per episode; path: each traversal's mean tracking error
    files = []
    for k, (succ, track) in enumerate([([1, 1, 0, 1], [0.2, 0.4, 3.0, 0.2]),
                                       ([1, 0, 0, 1], [0.3, 0.5, 0.7, 0.1])]):
        f = tmp_path / f"eval_{k}.json"
        f.write_text(json.dumps({"errors_mm": [0.1] * 4, "successes": succ,
                                 "tracking_error_mm": {"episode_means": track}}))
        files.append(str(f))
    out = tmp_path / "s.json"
    text = rl_results.main(["--measure", "is_success", "--group", "pose", *files,
                            "--json", str(out)])
    row = json.loads(out.read_text())[0]
    assert row["per_seed"] == [0.75, 0.5] and row["mean"] == pytest.approx(0.625)
    assert row["wilson"] == pytest.approx(list(wilson_interval(5, 8)))
    assert "62.5 %" in text and "75 / 50 %" in text
    text = rl_results.main(["--measure", "tracking_error", "--group", "path", *files,
                            "--json", str(out)])
    row = json.loads(out.read_text())[0]
    # per-seed means 0.95 and 0.4 mm; the median of the 8 traversals 0.35 mm
    assert row["per_seed"] == pytest.approx([0.95, 0.4]) and row["mean"] == pytest.approx(0.675)
    assert row["median"] == pytest.approx(0.35)
    lo, hi = row["bootstrap"]
    assert 0.1 <= lo < 0.675 < hi <= 3.0
    assert "| path | 2 x 4 | 0.675 [" in text
    # an evaluation without the measure's field names it
    (tmp_path / "old.json").write_text(json.dumps({"errors_mm": [0.1]}))
    with pytest.raises(SystemExit, match="successes"):
        rl_results.main(["--measure", "is_success", "--group", "x", str(tmp_path / "old.json")])
