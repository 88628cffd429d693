"""The shipped policies (cannula_env.pretrained): loading errors, and each shipped policy's
success on fixed goals against the figure its card states.

Export and loading of a freshly trained policy (same actions as the run's model) are checked in
tests/test_env_scripts.py on a tiny training run."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cannula_env import pretrained  # noqa: E402

pytest.importorskip("stable_baselines3")


def test_missing_policy_names_the_env_and_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="env_id='cannula_env/Nope-v0'.*shipped policies"):
        pretrained.load_policy("cannula_env/Nope-v0")


@pytest.mark.parametrize("env_id", pretrained.available())
def test_shipped_policy_reaches_its_stated_success(env_id):
    """20 fixed goals (seeds 0..19) on solver dynamics. The card states the success over 100
    evaluation episodes; over 20 episodes a policy at that rate stays above it minus 0.2 with
    probability > 0.98 (binomial, p >= 0.8), so a lower figure means a broken export or a
    changed environment, not bad luck."""
    policy = pretrained.load_policy(env_id, dynamics="solver")
    stated = policy.card["evaluation"]["solver"]["success"]["1.0 mm"]
    env = policy.make_env()
    steps = policy.card.get("max_episode_steps") or 100
    hits = []
    for k in range(20):
        obs, info = env.reset(seed=k)
        for _ in range(steps):
            obs, _, term, trunc, info = env.step(policy(obs))
            if term or trunc:
                break
        hits.append(info["tip_error"] <= 1e-3)
    env.close()
    assert np.mean(hits) >= stated - 0.2, (np.mean(hits), stated)


def test_robustness_script_runs_paired_conditions_and_writes_the_table(tmp_path):
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
    import evaluate_robustness as rob

    env_id = pretrained.available()[0]
    conds = tmp_path / "conds.yml"
    conds.write_text("conditions:\n  nominal: {}\n  noisy tip:\n"
                     "    observation_noise_tip: 5.0e-4\n")
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- sweep:robustness -->\nold\n<!-- /sweep:robustness -->\n")
    text = rob.main(["--pretrained", env_id, "--conditions", str(conds), "--episodes", "2",
                     "--max-episode-steps", "3", "--out", str(tmp_path / "out"),
                     "--readme", str(readme)])
    rows = json.loads((tmp_path / "out" / "robustness.json").read_text())
    assert [r["condition"] for r in rows] == ["nominal", "noisy tip"]
    assert rows[1]["env_kwargs"] == {"observation_noise_tip": 5e-4}
    nominal, noisy = (json.loads((tmp_path / "out" / d / rob.slug(env_id) / "eval_solver.json")
                              .read_text()) for d in ("nominal", "noisy_tip"))
    assert nominal["episodes"] == noisy["episodes"] == 2
    # the same seeded episodes under both conditions; the noisy observations change the
    # actions, hence the final errors
    assert nominal["errors_mm"] != noisy["errors_mm"]
    assert "| nominal, solver | 1 x 2 |" in text and "old" not in readme.read_text()
    with pytest.raises(SystemExit, match="unknown condition"):
        rob.main(["--pretrained", env_id, "--conditions", str(conds), "--only", "nope"])
