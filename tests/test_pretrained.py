"""The shipped policies (cannula_env.pretrained): loading errors, and each shipped policy's
success on fixed goals against the figure its card states.

Export and loading of a freshly trained policy (same actions as the run's model) are checked in
tests/test_env_scripts.py on a tiny training run."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import cannula_env  # noqa: E402
from cannula_env import pretrained  # noqa: E402

pytest.importorskip("stable_baselines3")


def test_missing_policy_names_the_env_and_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="env_id='cannula_env/Nope-v0'.*shipped policies"):
        pretrained.load_policy("cannula_env/Nope-v0")


def test_policies_of_other_robots_have_their_own_folders():
    reach = "cannula_env/CannulaReachGoal-v0"
    assert pretrained.policy_folder(reach) == pretrained.policy_folder(reach, "three_tube")
    assert pretrained.policy_folder(reach, "family").name == "CannulaReachGoal-v0@family"
    # the snapping benchmark's registered robot is its default
    assert pretrained.policy_folder(cannula_env.SNAP_ENV_ID, "table1").name == \
        "CannulaReachSnap-v0"
    assert set(pretrained.available()) == {e for e, _ in pretrained.shipped()}
    if not pretrained.policy_folder(reach, "table1").exists():  # no variant: the card refuses
        with pytest.raises(ValueError, match="robot='table1'.*three_tube"):
            pretrained.load_policy(reach, robot="table1")


@pytest.mark.parametrize("env_id", [e for e, r in pretrained.shipped()
                                    if r == pretrained.default_robot(e)])
def test_a_policy_refuses_an_observation_layout_it_was_not_trained_on(env_id):
    # options that change the observation's layout are fixed, for cards written before they
    # were listed too (then the training's env_kwargs, else the default)
    card = json.loads((pretrained.policy_folder(env_id) / "card.json").read_text())
    trained = card["fixed"].get("observe_branch", card["env_kwargs"].get("observe_branch", False))
    with pytest.raises(ValueError, match="observe_branch"):
        pretrained.load_policy(env_id, observe_branch=not trained)


def _episode(env, policy, seed: int, cap: int = 1000):
    """One episode to its end (the registered time limit, or the env's own); the last info and
    the tracking errors of its steps (path following)."""
    obs, info = env.reset(seed=seed)
    track = []
    for _ in range(cap):
        obs, _, term, trunc, info = env.step(policy(obs))
        if "tracking_error" in info:
            track.append(info["tracking_error"])
        if term or trunc:
            break
    return info, track


@pytest.mark.parametrize(("env_id", "robot"), pretrained.shipped())
def test_shipped_policy_reaches_its_stated_success(env_id, robot):
    """Fixed seeds on solver dynamics against what the card states for 100 evaluation episodes.

    Goal envs: 20 episodes; the env's own success (``is_success``: pose policies need the
    direction too) where the card states it, else the tip within 1 mm. A policy at the stated
    rate p >= 0.8 stays above p - 0.2 over 20 episodes with probability > 0.98 (binomial), so a
    lower figure means a broken export or a changed environment, not bad luck.
    Path following: the card's first 5 evaluation traversals replayed (its seeds); each mean
    tracking error equals the stated one to 0.01 mm + 2 %. The card was measured with the
    training run's model, the shipped network is its copy (actions equal to ~1e-6, i.e. tip
    steps equal to ~1e-9 m), so only a broken export or a changed environment moves them."""
    policy = pretrained.load_policy(env_id, robot=robot, dynamics="solver")
    assert policy.card["fixed"]["robot"] == robot
    stated = policy.card["evaluation"]["solver"]
    env = policy.make_env()
    if "tracking_error_mm" in stated:
        want = np.asarray(stated["tracking_error_mm"]["episode_means"][:5])
        got = np.array([np.mean(_episode(env, policy, stated["seed"] + k)[1]) * 1e3
                        for k in range(5)])
        env.close()
        np.testing.assert_allclose(got, want, rtol=0.02, atol=0.01)
        return
    hits = []
    for k in range(20):
        info, _ = _episode(env, policy, k)
        hits.append(bool(info["is_success"]) if "is_success" in stated
                    else info["tip_error"] <= 1e-3)
    env.close()
    rate = stated.get("is_success", stated["success"]["1.0 mm"])
    assert np.mean(hits) >= rate - 0.2, (np.mean(hits), rate)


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
