"""Smoke tests of scripts/train.py, scripts/evaluate.py and scripts/bench_env.py (tiny runs)."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

pytest.importorskip("stable_baselines3")
SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path.insert(0, str(SCRIPTS))

import bench_env  # noqa: E402
import evaluate  # noqa: E402
import export_policy  # noqa: E402
import plot_training  # noqa: E402
import train  # noqa: E402

from cannula_env.pretrained import load_policy  # noqa: E402
from workbench import training  # noqa: E402

TINY = ["--hyperparams", "max_episode_steps=25", "learning_starts=60", "batch_size=32",
        "buffer_size=2000", "policy_kwargs={'net_arch': [32, 32]}", "--verbose", "0",
        "--eval-episodes", "1"]


def test_sac_her_train_resume_evaluate(tmp_path):
    # the default config on 2 native vector envs (checkpoints every 50 vector steps)
    run = train.main(["-n", "200", "--checkpoint-freq", "100", "--eval-freq", "100",
                      "--n-envs", "2", "--log-folder", str(tmp_path), "--run-name", "sac", *TINY])
    for name in ("config.yml", "args.yml", "command.txt", "versions.yml", "progress.csv",
                 "model.zip", "vecnormalize.pkl", "evaluations.npz"):
        assert (run / name).exists(), name
    cfg = yaml.safe_load((run / "config.yml").read_text())
    assert cfg["env_id"] == "cannula_env/CannulaReachGoal-v0" and cfg["algo"] == "sac"
    assert cfg["replay_buffer_class"] == "HerReplayBuffer"
    assert cfg["env_kwargs"]["dynamics"] == "solver"
    assert yaml.safe_load((run / "versions.yml").read_text())["stable-baselines3"]
    assert list(run.glob("events.out.tfevents.*")), "no TensorBoard log"
    ck = sorted((run / "checkpoints").glob("model_*_steps.zip"))
    assert [p.name for p in ck] == ["model_100_steps.zip", "model_200_steps.zip"]
    assert len(list((run / "checkpoints").glob("model_replay_buffer_*"))) == 1

    train.main(["--resume", str(run), "-n", "300", "--checkpoint-freq", "100",
                "--eval-freq", "0", "--verbose", "0"])
    assert (run / "checkpoints" / "model_300_steps.zip").exists()
    assert (run / "progress_until_200.csv").exists()
    assert len((run / "command.txt").read_text().splitlines()) == 2

    res = evaluate.evaluate(run, episodes=2, max_episode_steps=4, video=tmp_path / "roll.gif")
    assert set(res["success"]) == {"0.5 mm", "1.0 mm", "2.0 mm"}
    assert res["episodes"] == 2 and res["max_error_mm"] >= res["mean_error_mm"] > 0
    assert (tmp_path / "roll.gif").stat().st_size > 1000
    # an evaluation condition that widens the observation bounds (tip sensor noise)
    noisy = evaluate.evaluate(run, episodes=1, max_episode_steps=2,
                              env_kwargs={"observation_noise_tip": 5e-4}, tag="noisy")
    assert noisy["episodes"] == 1
    saved = json.loads((run / "eval_solver.json").read_text())
    assert saved["success"] == res["success"]
    # through the safety filter: no obstacle, a snap-free robot, so no action is changed
    filt = evaluate.main([str(run), "--episodes", "1", "--safety-filter",
                          "--max-episode-steps", "2"])
    assert filt["safety_filter"] and filt["filtered_steps_per_episode"] == [0]
    assert (run / "eval_solver_filtered.json").exists()
    assert "success @ 1.0 mm" in (run / "eval_solver.md").read_text()

    # exported as a shipped policy: the same actions as the run's model on normalised
    # observations, without SB3's algorithm, replay buffer or VecNormalize wrapper
    folder = export_policy.main([str(run), "--out", str(tmp_path / "policy")])
    policy = load_policy("cannula_env/CannulaReachGoal-v0", folder=folder)
    assert policy.card["evaluation"]["solver"]["success"] == res["success"]
    assert policy.card["fixed"]["robot"] == "three_tube" and policy.card["trained_steps"] == 300
    cfg = yaml.safe_load((run / "config.yml").read_text())
    model, _ = training.load_run_model(run, cfg, cfg["env_kwargs"])
    vn = training.load_normalizer(run, cfg, cfg["env_kwargs"])
    env = policy.make_env()
    for k in range(5):
        obs, _ = env.reset(seed=k)
        ref, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
        # float32 networks: the same in torch, to 1e-5 when trained in JAX (sbx)
        np.testing.assert_allclose(policy(obs), ref, rtol=0, atol=1e-5)
    env.close()
    with pytest.raises(SystemExit, match="overwrite"):
        export_policy.main([str(run), "--out", str(folder)])
    with pytest.raises(ValueError, match="robot='table1'.*three_tube"):
        load_policy("cannula_env/CannulaReachGoal-v0", folder=folder, robot="table1")
    out = evaluate.evaluate_pretrained("cannula_env/CannulaReachGoal-v0", episodes=2,
                                       max_episode_steps=3, folder=folder, out=tmp_path / "ev")
    assert out["episodes"] == 2 and (tmp_path / "ev" / "eval_solver.json").exists()

    steps, success = plot_training.read_evaluations(run)
    assert steps.tolist() == [100, 200] and np.all((success >= 0) & (success <= 1))
    plot_training.main([str(run), "--labels", "tiny", "--out", str(tmp_path / "lc.png")])
    assert (tmp_path / "lc.png").stat().st_size > 10_000
    with pytest.raises(SystemExit, match="labels"):
        plot_training.main([str(run), "--labels", "a", "b"])

    # killed after its final checkpoint and resumed there (no step left to train): the last
    # report still carries the run's evaluations, and evaluations.npz keeps them
    reports = []
    args = train.build_parser().parse_args(["--resume", str(run), "-n", "300",
                                            "--checkpoint-freq", "100", "--eval-freq", "100",
                                            "--verbose", "0"])
    training.train(args, on_checkpoint=lambda r, n, m: reports.append((n, m)))
    assert [n for n, _ in reports] == [300]
    assert reports[0][1]["eval_success"] == success[-1]
    assert plot_training.read_evaluations(run)[0].tolist() == [100, 200]


@pytest.mark.parametrize("env_id", ["cannula_env/CannulaReachPose-v0",
                                    "cannula_env/CannulaPathFollow-v0",
                                    "cannula_env/CannulaReachConstrained-v0"])
def test_task_runs_train_evaluate_and_export_their_own_metrics(tmp_path, env_id):
    """The task configs (single envs in one process) train; the evaluation reports the task's
    own measures: pose success (position and direction) and the final angle error, the
    tracking error of every step over one traversal of the path (the env's own time limit),
    or the episodes with a collision."""
    tiny = TINY
    if "Path" in env_id:  # its config's time limit is the env's own (null); keep it
        tiny = [a if a != "learning_starts=60" else "learning_starts=30" for a in TINY
                if not a.startswith("max_episode_steps")]
    run = train.main(["--env", env_id, "-n", "120", "--n-envs", "2", "--checkpoint-freq", "0",
                      "--eval-freq", "0", "--log-folder", str(tmp_path), "--run-name", "t",
                      "--backend", "sb3", *tiny])
    res = evaluate.evaluate(run, episodes=2)
    assert 0.0 <= res["is_success"] <= 1.0 and len(res["successes"]) == 2
    if "Path" in env_id:
        env = gym.make(env_id, **yaml.safe_load((run / "config.yml").read_text())["env_kwargs"])
        steps = env.reset(seed=0)[1]["path_steps"]  # one traversal of the 20 mm circle: 126
        env.close()
        assert res["mean_episode_length"] == steps > 100
        tr = res["tracking_error_mm"]
        assert len(tr["episode_means"]) == 2 and tr["max"] >= tr["mean"] > 0
        assert "mean tracking error [mm]" in (run / "eval_solver.md").read_text()
    elif "Constrained" in env_id:
        steps = res["collision_steps_per_episode"]
        assert len(steps) == 2 and res["collision_episodes"] == np.mean(np.array(steps) > 0)
        assert "episodes with a collision" in (run / "eval_solver.md").read_text()
    else:
        assert len(res["angle_errors_deg"]) == 2 and res["mean_angle_error_deg"] >= 0
        # success needs the direction too: never more often than the position alone
        assert res["is_success"] <= res["success"]["1.0 mm"]
    card = export_policy.card_of(run, yaml.safe_load((run / "config.yml").read_text()),
                                 None, run / "model.zip")
    assert card["evaluation"]["solver"]["is_success"] == res["is_success"]


def test_resumed_evaluator_keeps_the_evaluations_up_to_its_step(tmp_path):
    from stable_baselines3.common.callbacks import EvalCallback

    path = tmp_path / "evaluations.npz"
    np.savez(path, timesteps=[100, 200, 300], results=[[-5.0, -7.0], [-1.0, -3.0], [-9.0, -9.0]],
             ep_lengths=[[25, 25]] * 3, successes=[[0, 0], [1, 0], [1, 1]])
    ev = EvalCallback(gym.make("CartPole-v1"), log_path=str(tmp_path))
    training._restore_evaluations(ev, path, 200)  # 300 came after the checkpoint: dropped
    assert ev.evaluations_timesteps == [100, 200]
    assert ev.best_mean_reward == -2.0 and ev.last_mean_reward == -2.0
    assert training.progress_metrics(_Model(), ev)["eval_success"] == 0.5
    fresh = EvalCallback(gym.make("CartPole-v1"), log_path=str(tmp_path))
    training._restore_evaluations(fresh, tmp_path / "missing.npz", 200)
    assert fresh.evaluations_timesteps == [] and fresh.best_mean_reward == -np.inf


class _Model:
    num_timesteps = 200
    ep_info_buffer: list = []


def test_ppo_on_the_box_env(tmp_path):
    run = train.main(["--algo", "ppo", "--env", "cannula_env/CannulaReach-v0", "-n", "128",
                      "--n-envs", "1", "--hyperparams", "n_steps=64", "batch_size=32",
                      "n_epochs=1", "--checkpoint-freq", "0", "--eval-freq", "0",
                      "--log-folder", str(tmp_path), "--run-name", "ppo", "--verbose", "0"])
    assert (run / "model.zip").exists()
    res = evaluate.evaluate(run, episodes=2, max_episode_steps=3)
    assert res["mean_episode_length"] <= 3


def test_bench_env_writes_results(tmp_path):
    rows = bench_env.main(["--robots", "three_tube", "--dynamics", "solver", "--steps", "200",
                           "--episode-steps", "50", "--num-envs", "4", "--vector-steps", "60",
                           "--repeats", "2", "--out", str(tmp_path)])
    assert [(r["kind"], r["repeat"]) for r in rows] == [("single", 0), ("vector", 0),
                                                          ("single", 1), ("vector", 1)]
    single, vector = rows[:2]
    assert single["steps_per_s"] > 0 and single["resets"] == 4
    assert vector["kind"] == "vector" and vector["steps"] == 240 and vector["load_1min"] >= 0
    assert json.loads((tmp_path / "env.json").read_text())["results"][0]["tubes"] == 3
    md = (tmp_path / "env.md").read_text()
    # the summary's ratio is the median of the two pairs' ratios
    pairs = [rows[k + 1]["steps_per_s_with_resets"] / rows[k]["steps_per_s_with_resets"]
             for k in (0, 2)]
    assert "| solver | three_tube | 4 | 2 |" in md and f"{np.median(pairs):.2f}x" in md


def test_train_on_native_vector_envs(tmp_path):
    run = train.main(["-n", "400", "--n-envs", "4", "--vec-env", "native", "--log-folder",
                      str(tmp_path), "--run-name", "native", "--checkpoint-freq", "0",
                      "--eval-freq", "0", "--verbose", "0", "--hyperparams", "max_episode_steps=25",
                      "learning_starts=120", "batch_size=32", "buffer_size=2000",
                      "policy_kwargs={'net_arch': [32, 32]}"])
    assert (run / "model.zip").exists()
    assert (run / "monitor" / "native.monitor.csv").exists()


def test_checkpoint_uses_its_own_observation_statistics(tmp_path):
    ck = tmp_path / "checkpoints"
    ck.mkdir()
    (ck / "model_100_steps.zip").write_bytes(b"")
    assert training.normalizer_path(tmp_path, ck / "model_100_steps.zip") == \
        tmp_path / "vecnormalize.pkl"  # no checkpoint statistics: the run's final ones
    (ck / "model_vecnormalize_100_steps.pkl").write_bytes(b"")
    assert training.normalizer_path(tmp_path, ck / "model_100_steps.zip") == \
        ck / "model_vecnormalize_100_steps.pkl"
    assert training.normalizer_path(tmp_path) == tmp_path / "vecnormalize.pkl"
    with pytest.raises(SystemExit, match="missing"):
        training.load_normalizer(tmp_path, {"normalize": {"norm_obs": True}}, {})


def test_config_backend_falls_back_to_torch_and_says_so(monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "sbx" else real(name, *a))
    assert training.config_backend("sbx") == "sb3"
    assert "backend sbx (JAX) is not installed" in capsys.readouterr().err
    assert training.config_backend("sb3") == "sb3"
    # --backend sbx is a demand: without sbx it stops with the package to install
    monkeypatch.setitem(sys.modules, "sbx", None)
    with pytest.raises(SystemExit, match="sbx-rl"):
        training.algo_class("sac", "sbx")


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_every_config_entry_resolves_with_valid_env_kwargs(algo):
    """Each entry's env_kwargs pass the env's validation (errors name the field), only ids with
    a native vector env ask for one, and the time limit is the registration's (the entries
    share settings through YAML merge keys, which would carry a wrong one silently)."""
    import cannula_env

    table = yaml.safe_load((Path(training.ROOT) / "configs" / f"{algo}.yml").read_text())
    native = set(cannula_env.ENV_IDS) | {cannula_env.SNAP_ENV_ID}
    for env_id in table:
        cfg = training.resolve_config(train.build_parser().parse_args(
            ["--algo", algo, "--env", env_id]))
        assert cfg["vec_env"] != "native" or env_id in native, env_id
        assert cfg["max_episode_steps"] == gym.spec(env_id).max_episode_steps, env_id


def test_policy_card_commands_drop_this_machines_paths():
    root = Path(export_policy.ROOT)
    cmd = ("/opt/venv/bin/python3 scripts/train.py --seed 1 --log-folder /scratch/runs "
           "--hyperparams \"env_kwargs={'dynamics': 'solver'}\"")
    assert export_policy._portable(cmd) == ("python scripts/train.py --seed 1 --hyperparams "
                                            "'env_kwargs={'\"'\"'dynamics'\"'\"': "
                                            "'\"'\"'solver'\"'\"'}'")
    inside = f"python scripts/train.py --log-folder {root / 'runs'}"
    assert export_policy._portable(inside) == inside  # a folder in the repository is kept
    assert export_policy._portable("python scripts/train.py --log-folder=/scratch/r -n 5") == \
        "python scripts/train.py -n 5"
    # another checkout's script, a run folder resumed from outside the repository
    assert export_policy._portable("python /scratch/wt/scripts/train.py --resume /scratch/r "
                                   "-n 5") == "python scripts/train.py --resume RUN -n 5"


def test_baseline_evaluation_runs_the_jacobian_controller(tmp_path):
    """``evaluate.py --baseline``: the Jacobian controller on the config's path environment
    tracks a reachable circle far below a policy's millimetre (seed 1: 0.004 mm mean in
    tests/test_env_tasks.py), with the evaluation's own protocol and files."""
    res = evaluate.main(["--baseline", "cannula_env/CannulaPathFollow-v0", "--episodes", "1",
                         "--seed", "1", "--out", str(tmp_path)])
    assert res["baseline"] == "jacobian (refresh 1)" and res["mean_episode_length"] == 126
    assert res["tracking_error_mm"]["mean"] < 0.05
    assert (tmp_path / "eval_solver.json").exists()
    with pytest.raises(SystemExit):
        evaluate.main(["--baseline", "cannula_env/CannulaPathFollow-v0", "--pretrained",
                       "cannula_env/CannulaReachGoal-v0"])
    with pytest.raises(SystemExit):  # the baseline keeps its margins itself
        evaluate.main(["--baseline", "cannula_env/CannulaPathFollow-v0", "--safety-filter"])
