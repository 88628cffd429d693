"""Training sweeps on Ray Tune (``scripts/sweep.py``): a grid and a sampled search space of
``scripts/train.py`` trainings, each trial one standard run folder, restored from its last
checkpoint when its worker dies, aggregated over seeds into a markdown table with bootstrap
intervals and IQMs (:mod:`workbench.stats`).

A sweep is a YAML file (``configs/sweeps/*.yml``, read by :func:`load_sweep`):

``name``            experiment name (its folder under the storage path)
``train_args``      ``scripts/train.py`` options shared by every trial (a list of strings)
``seeds``           training seeds; every configuration runs once per seed
``grid``            ``{key: [values]}``, the full factorial
``search``          ``{key: {loguniform|uniform: [low, high]} | {randint: [low, high]} |
                    {choice: [values]}}``, ``num_samples`` configurations drawn with
                    ``search_seed`` (before the run, so that the seeds of a configuration share
                    its values and a sweep is reproducible)
``scheduler``       ``none`` or ``{type: asha, grace_period, max_t, reduction_factor}``
                    (Ray Tune's ASHA over the reports, one per checkpoint)
``metric``, ``mode``  what the scheduler and the table rank by (default ``eval_success``, max)
``resources``       per trial: ``{cpu: 1, gpu: 0}``
``max_failures``    restarts of a trial whose worker died (from its last checkpoint)
``checkpoint_replay_buffer``  put the replay buffer into Ray's checkpoints (true: a trial
                    restarted on another node resumes exactly; false: smaller checkpoints, the
                    buffer is taken from the run folder if the node has it, else refilled)
``table_metrics``   the metrics of the table (reported names, :func:`trial_metric_names`)

Keys of ``grid`` and ``search``: a ``scripts/train.py`` option by its attribute name
(``algo``, ``env``, ``total_timesteps``, ``n_envs``, ...), ``hyperparams.NAME`` (a ``--hyperparams``
override) or ``env_kwargs.NAME`` (merged into ``--env-kwargs``).

Ray is imported on use: importing this module needs only numpy and PyYAML.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .stats import summarize
from .training import latest_checkpoint, parse_literal, train, training_args

__all__ = ["SweepSpec", "aggregate", "load_sweep", "ray_init", "results_table", "run_sweep",
           "sample_points", "sweep_trial", "trial_args", "trial_metric_names",
           "update_markdown_block"]

ROOT = Path(__file__).resolve().parents[1]
#: options a sweep sets itself for every trial
RESERVED = ("seed", "log_folder", "run_name", "overwrite", "resume", "progress_bar")
DISTRIBUTIONS = ("loguniform", "uniform", "randint", "choice")
SCHEDULERS = ("none", "asha")
#: metrics each trial reports at each checkpoint (workbench.training.progress_metrics)
REPORTED = ("timesteps", "rollout_tip_error_mm", "rollout_success_1mm", "eval_success",
            "eval_mean_reward")
TRIAL_FILE = "sweep_trial.yml"


def trial_metric_names() -> tuple[str, ...]:
    """Names of the numeric metrics a trial reports (the table and scheduler choose from)."""
    return REPORTED + ("resumed_from_steps", "cpu_s", "wall_s")


@dataclass(frozen=True, kw_only=True)
class SweepSpec:
    """A sweep of trainings (the YAML fields in the module docstring).

    Attributes
    ----------
    name : str
    train_args : tuple of str
    seeds : tuple of int
    grid : dict
        key -> tuple of values.
    search : dict
        key -> {distribution: arguments}.
    num_samples : int
        Configurations drawn from ``search`` (>= 1; 1 without a search space).
    search_seed : int
    scheduler : dict
        ``{"type": "none"}`` or ASHA's ``{"type": "asha", "grace_period", "max_t",
        "reduction_factor"}`` (reports, i.e. checkpoints).
    metric : str
    mode : str
        ``max`` or ``min``.
    resources : dict
        ``cpu`` (> 0) and ``gpu`` (>= 0) per trial.
    max_failures : int
        >= 0.
    checkpoint_replay_buffer : bool
    table_metrics : tuple of str
    """

    name: str
    train_args: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (0,)
    grid: dict[str, tuple] = field(default_factory=dict)
    search: dict[str, dict] = field(default_factory=dict)
    num_samples: int = 1
    search_seed: int = 0
    scheduler: dict[str, Any] = field(default_factory=lambda: {"type": "none"})
    metric: str = "eval_success"
    mode: str = "max"
    resources: dict[str, float] = field(default_factory=lambda: {"cpu": 1, "gpu": 0})
    max_failures: int = 2
    checkpoint_replay_buffer: bool = True
    table_metrics: tuple[str, ...] = ("eval_success", "rollout_success_1mm",
                                      "rollout_tip_error_mm")

    def __post_init__(self) -> None:
        if not self.name or not all(c.isalnum() or c in "-_." for c in self.name):
            raise ValueError(f"name must be a non-empty folder name (letters, digits, - _ .), "
                             f"got {self.name!r}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ValueError(f"seeds must be distinct integers, at least one, got {self.seeds}")
        args = training_args(self.train_args)  # unknown options fail here, with their name
        if args.checkpoint_freq <= 0:
            raise ValueError("train_args: --checkpoint-freq must be > 0 in a sweep (the trials "
                             f"report and restore at checkpoints), got {args.checkpoint_freq}")
        for key in ("--resume", "--seed", "--run-name", "--log-folder", "--overwrite"):
            if key in self.train_args:
                raise ValueError(f"train_args: {key} is set by the sweep per trial; remove it")
        for key, values in self.grid.items():
            _check_key(key, args, "grid")
            if not isinstance(values, tuple) or not values:
                raise ValueError(f"grid.{key} must be a non-empty list of values, got {values!r}")
        for key, dist in self.search.items():
            _check_key(key, args, "search")
            if key in self.grid:
                raise ValueError(f"search.{key} is also in grid; choose one")
            if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in \
                    DISTRIBUTIONS:
                raise ValueError(f"search.{key} must be one of {{{', '.join(DISTRIBUTIONS)}: "
                                 f"...}}, got {dist!r}")
            kind, arg = next(iter(dist.items()))
            if kind == "choice":
                if not isinstance(arg, list | tuple) or not arg:
                    raise ValueError(f"search.{key}.choice must be a non-empty list, got {arg!r}")
            elif not (isinstance(arg, list | tuple) and len(arg) == 2 and arg[0] < arg[1]):
                raise ValueError(f"search.{key}.{kind} must be [low, high] with low < high, "
                                 f"got {arg!r}")
            elif kind == "loguniform" and arg[0] <= 0:
                raise ValueError(f"search.{key}.loguniform needs low > 0, got {arg!r}")
        if self.num_samples < 1 or (not self.search and self.num_samples != 1):
            raise ValueError(f"num_samples must be >= 1, and 1 without a search space, got "
                             f"{self.num_samples}")
        kind = self.scheduler.get("type", "none")
        if kind not in SCHEDULERS:
            raise ValueError(f"scheduler.type must be one of {SCHEDULERS}, got {kind!r}")
        if kind == "asha":
            for k in ("grace_period", "max_t"):
                if int(self.scheduler.get(k, 1)) < 1:
                    raise ValueError(f"scheduler.{k} must be >= 1, got {self.scheduler[k]!r}")
            if float(self.scheduler.get("reduction_factor", 2)) <= 1:
                raise ValueError("scheduler.reduction_factor must be > 1, got "
                                 f"{self.scheduler['reduction_factor']!r}")
            if self.metric.startswith("eval_") and args.eval_freq != args.checkpoint_freq:
                raise ValueError(f"metric {self.metric!r} with ASHA needs --eval-freq equal to "
                                 f"--checkpoint-freq (an evaluation at every report), got "
                                 f"{args.eval_freq} and {args.checkpoint_freq}")
        names = trial_metric_names()
        for m in (self.metric, *self.table_metrics):
            if m not in names:
                raise ValueError(f"metric {m!r} is not reported; choose from {names}")
        if self.mode not in ("max", "min"):
            raise ValueError(f"mode must be 'max' or 'min', got {self.mode!r}")
        if float(self.resources.get("cpu", 1)) <= 0 or float(self.resources.get("gpu", 0)) < 0:
            raise ValueError(f"resources must have cpu > 0 and gpu >= 0, got {self.resources}")
        if set(self.resources) - {"cpu", "gpu"}:
            raise ValueError(f"resources takes cpu and gpu, got {sorted(self.resources)}")
        if self.max_failures < 0:
            raise ValueError(f"max_failures must be >= 0, got {self.max_failures}")

    @property
    def n_configurations(self) -> int:
        return int(np.prod([len(v) for v in self.grid.values()] or [1])) * self.num_samples

    @property
    def n_trials(self) -> int:
        return self.n_configurations * len(self.seeds)


def _check_key(key: str, args, where: str) -> None:
    head, _, tail = key.partition(".")
    if head in ("hyperparams", "env_kwargs"):
        if not tail:
            raise ValueError(f"{where}.{key}: name the {head} entry, e.g. {head}.learning_rate")
        return
    if key in RESERVED:
        raise ValueError(f"{where}.{key}: {key} is set by the sweep (seeds: use 'seeds')")
    if not hasattr(args, key):
        raise ValueError(f"{where}.{key} is not a scripts/train.py option, nor hyperparams.NAME "
                         f"or env_kwargs.NAME; options: {sorted(vars(args))}")


def load_sweep(path: str | Path) -> SweepSpec:
    """The :class:`SweepSpec` of a YAML file (``yaml.safe_load``); unknown fields are errors."""
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a sweep file is a mapping of fields, got {type(data).__name__}")
    known = set(SweepSpec.__dataclass_fields__)
    extra = set(data) - known
    if extra:
        raise ValueError(f"{path}: unknown fields {sorted(extra)}; fields: {sorted(known)}")
    data.setdefault("name", Path(path).stem)
    for k in ("train_args", "seeds", "table_metrics"):
        if k in data:
            data[k] = tuple(data[k])
    if "grid" in data:
        data["grid"] = {k: tuple(v) if isinstance(v, list) else v
                        for k, v in (data["grid"] or {}).items()}
    if isinstance(data.get("scheduler"), str):
        data["scheduler"] = {"type": data["scheduler"]}
    data["train_args"] = tuple(str(a) for a in data.get("train_args", ()))
    return SweepSpec(**data)


def sample_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The configurations of a sweep: the grid's product times ``num_samples`` draws from the
    search space (numpy, seeded by ``search_seed``), as ``{key: value}`` dicts, grid order."""
    import itertools

    rng = np.random.default_rng(spec.search_seed)
    keys = list(spec.grid)
    points = []
    draws = []
    for _ in range(spec.num_samples):
        d = {}
        for key, dist in spec.search.items():
            kind, arg = next(iter(dist.items()))
            if kind == "loguniform":
                d[key] = float(np.exp(rng.uniform(np.log(arg[0]), np.log(arg[1]))))
            elif kind == "uniform":
                d[key] = float(rng.uniform(arg[0], arg[1]))
            elif kind == "randint":
                d[key] = int(rng.integers(arg[0], arg[1]))
            else:
                d[key] = list(arg)[int(rng.integers(0, len(arg)))]
        draws.append(d)
    for combo in itertools.product(*(spec.grid[k] for k in keys)):
        for d in draws:
            points.append({**dict(zip(keys, combo, strict=True)), **d})
    return points


def point_label(point: Mapping[str, Any]) -> str:
    """A configuration as ``key=value, ...`` (significant digits for floats)."""
    if not point:
        return "(base)"
    parts = []
    for k, v in point.items():
        short = k.split(".", 1)[-1]
        parts.append(f"{short}={v:.3g}" if isinstance(v, float) else f"{short}={v}")
    return ", ".join(parts)


def trial_args(train_args: Sequence[str], point: Mapping[str, Any], seed: int):
    """The parsed ``scripts/train.py`` options of one trial: ``train_args`` with the point's
    values applied and the seed set."""
    args = training_args(train_args, seed=int(seed), progress_bar=False)
    hyper = list(args.hyperparams or [])
    env_kw = parse_literal(args.env_kwargs) if args.env_kwargs else {}
    for key, value in point.items():
        head, _, tail = key.partition(".")
        if head == "hyperparams":
            hyper.append(f"{tail}={value!r}")
        elif head == "env_kwargs":
            env_kw[tail] = value
        else:
            setattr(args, key, value)
    args.hyperparams = hyper
    args.env_kwargs = repr(env_kw) if env_kw else None
    return args


# ---------------------------------------------------------------------- one trial (a Ray worker)
def _checkpoint_files(run: Path, steps: int, replay: bool) -> list[Path]:
    ck = run / "checkpoints"
    names = [f"model_{steps}_steps.zip", f"model_vecnormalize_{steps}_steps.pkl"]
    if replay:
        names.append(f"model_replay_buffer_{steps}_steps.pkl")
    return [ck / n for n in names if (ck / n).exists()]


def restore_run_folder(checkpoint_dir: Path, run: Path) -> int:
    """Make ``run`` continuable from a Ray checkpoint written by :func:`sweep_trial`: the run's
    configuration files (if the folder is missing, e.g. on another node) and the SB3 checkpoint
    files; SB3 checkpoints newer than it (written after the last report, possibly incomplete)
    are removed, so that ``--resume`` continues from exactly this one. Returns its steps."""
    meta = json.loads((checkpoint_dir / "sweep_checkpoint.json").read_text())
    steps = int(meta["steps"])
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    for name in ("config.yml", "args.yml", "versions.yml"):
        if not (run / name).exists():
            shutil.copy2(checkpoint_dir / name, run / name)
    for p in (run / "checkpoints").glob("model_*_steps.*"):
        try:
            n = int(p.stem.split("_")[-2])
        except ValueError:
            continue
        if n > steps:
            p.unlink()
    for p in checkpoint_dir.glob("model_*_steps.*"):
        if not (run / "checkpoints" / p.name).exists():
            shutil.copy2(p, run / "checkpoints" / p.name)
    found = latest_checkpoint(run)
    if found is None or found[1] != steps:
        raise RuntimeError(f"restoring {run} from {checkpoint_dir}: expected the checkpoint at "
                           f"{steps} steps, found {found}")
    return steps


def sweep_trial(config: dict[str, Any]) -> None:
    """Ray Tune's function trainable: one training (:func:`workbench.training.train`) in a
    run folder ``<runs_dir>/<algo>_<env>_s<seed>_<trial id>``, reporting
    :func:`~workbench.training.progress_metrics` with a checkpoint (the run's configuration and
    SB3 checkpoint files) at each SB3 checkpoint; on a restart (the trial's worker died) it
    continues from the last reported checkpoint."""
    import yaml
    from ray import tune

    ctx = tune.get_context()
    trial_id = ctx.get_trial_id()
    _limit_threads(float(config.get("cpus", 1)))
    point, seed = dict(config["point"]), int(config["seed"])
    runs_dir = Path(config["runs_dir"])
    args = trial_args(config["train_args"], point, seed)
    args.verbose = min(int(args.verbose), int(config.get("verbose", 0)))
    name = f"{args.algo}_{args.env.split('/')[-1]}_s{seed}_{trial_id}"
    run = runs_dir / name
    resumed = 0
    ray_ck = tune.get_checkpoint()
    if ray_ck is not None:
        with ray_ck.as_directory() as d:
            resumed = restore_run_folder(Path(d), run)
        args.resume = str(run)
    else:
        args.log_folder, args.run_name, args.overwrite = str(runs_dir), name, True
        run.mkdir(parents=True, exist_ok=True)
    host = socket.gethostname()
    trial_log = run / TRIAL_FILE
    log = yaml.safe_load(trial_log.read_text()) if trial_log.exists() and ray_ck else None
    log = log or {"trial_id": trial_id, "label": point_label(point), "point": point,
                  "seed": seed, "attempts": []}
    log["attempts"].append({"host": host, "pid": os.getpid(), "resumed_from_steps": resumed,
                            "started": time.strftime("%Y-%m-%d %H:%M:%S")})
    replay = bool(config.get("checkpoint_replay_buffer", True))
    t_start = time.perf_counter()

    def report(run_dir: Path, steps: int, metrics: dict[str, float]) -> None:
        # the trial log first: a test (or a user) reading it knows this attempt is reporting
        trial_log.write_text(yaml.safe_dump(log, sort_keys=False))
        # CPU seconds of this attempt's process (all its threads) and its wall time: the cost
        # of a trial, for projections to other machines
        out = {**metrics, "resumed_from_steps": float(resumed), "host": host,
               "run": str(run_dir), "cpu_s": time.process_time(),
               "wall_s": time.perf_counter() - t_start}
        with tempfile.TemporaryDirectory(prefix="sweep_ck_") as tmp:
            for p in _checkpoint_files(run_dir, steps, replay):
                if _same_fs(p, tmp):  # a hard link: the replay buffer can be large
                    os.link(p, Path(tmp) / p.name)
                else:
                    shutil.copy2(p, tmp)
            for n in ("config.yml", "args.yml", "versions.yml"):
                shutil.copy2(run_dir / n, Path(tmp) / n)
            (Path(tmp) / "sweep_checkpoint.json").write_text(json.dumps(
                {"steps": steps, "run": str(run_dir), "host": host}))
            tune.report(out, checkpoint=tune.Checkpoint.from_directory(tmp))

    trial_log.write_text(yaml.safe_dump(log, sort_keys=False))
    train(args, on_checkpoint=report,
          command=["scripts/sweep.py", f"trial {trial_id}", point_label(point), f"seed {seed}"])


def _limit_threads(cpus: float) -> None:
    """numba's parallel kernels (the native vector env) on the trial's CPUs, not the node's."""
    try:
        import numba
    except ImportError:
        return
    numba.set_num_threads(max(1, min(int(cpus), numba.config.NUMBA_NUM_THREADS)))


def _same_fs(a: Path, b: str) -> bool:
    try:
        return os.stat(a).st_dev == os.stat(b).st_dev
    except OSError:
        return False


# ---------------------------------------------------------------------- the driver
def ray_init(address: str | None = None, num_cpus: int | None = None) -> None:
    """Connect to Ray unless this process already is: a cluster at ``address``, else a new
    local Ray with ``num_cpus`` CPUs (default all), without the dashboard. The workers get this
    checkout on their path and numba's workqueue threading layer (as ``scripts/train.py``)."""
    import ray

    if ray.is_initialized():
        return
    env = {"NUMBA_THREADING_LAYER": "workqueue",
           "PYTHONPATH": os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", ""))
                                         if p)}
    ray.init(address=address, num_cpus=None if address else num_cpus, include_dashboard=False,
             runtime_env={"env_vars": env})


def _progress_callback(spec: SweepSpec, state: dict[str, Any]):
    """A Tune callback printing one line per trial event; it keeps the time of its last line
    and the trials' status in ``state`` for :func:`_heartbeat` (plain values: Tune pickles its
    callbacks with the experiment)."""
    from ray.tune import Callback

    class Progress(Callback):
        def on_step_end(self, iteration, trials, **info):
            states: dict[str, int] = {}
            for t in trials:
                states[t.status] = states.get(t.status, 0) + 1
            s = ", ".join(f"{v} {k.lower()}" for k, v in sorted(states.items()))
            state["status"] = f"{len(trials)}/{spec.n_trials} trials: {s}"

        def line(self, text: str) -> None:
            state["last"] = time.perf_counter()
            print(text, flush=True)

        def on_trial_result(self, iteration, trials, trial, result, **info):
            m = result.get(spec.metric, float("nan"))
            self.line(f"[sweep {spec.name}] {trial.trial_id} {point_label(trial.config['point'])} "
                      f"seed {trial.config['seed']}: {int(result.get('timesteps', 0))} steps, "
                      f"{spec.metric} {m:.3g} ({result.get('host', '?')})")

        def on_trial_error(self, iteration, trials, trial, **info):
            self.line(f"[sweep {spec.name}] {trial.trial_id} failed (restarts from its last "
                      f"checkpoint while failures <= {spec.max_failures})")

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.line(f"[sweep {spec.name}] {trial.trial_id} done")

    return Progress()


def _heartbeat(spec: SweepSpec, state: dict[str, Any], stop, every_s: float = 10.0) -> None:
    """A status line whenever ``every_s`` seconds passed without a line (Tune's loop can wait
    longer than that, e.g. while the trials' workers start)."""
    while not stop.wait(1.0):
        now = time.perf_counter()
        if now - state["last"] >= every_s:
            state["last"] = now
            print(f"[sweep {spec.name}] {now - state['t0']:6.0f} s: {state['status']}",
                  flush=True)


def run_sweep(spec: SweepSpec, *, storage: str | Path = "sweeps", address: str | None = None,
              num_cpus: int | None = None, resume: bool = False, verbose: int = 0,
              max_concurrent: int | None = None, runs: str | Path | None = None
              ) -> list[dict[str, Any]]:
    """Run a sweep on Ray Tune and return one row per trial (:func:`aggregate` tabulates them).

    Parameters
    ----------
    storage : path or URI
        Ray Tune's storage: its results and checkpoints under ``<storage>/<name>``; on a
        multi-node cluster a folder every node sees (NFS) or a ``s3://``-style URI.
    runs : path, optional
        Parent of the trials' run folders, on the node that runs each trial (default
        ``<storage>/<name>/runs`` for a local storage path, else ``runs/<name>``).
    address : str, optional
        An existing Ray cluster (``ray start --head`` prints it; ``"auto"`` finds a local one).
        Default: the running Ray of this process if initialised, else a new local Ray.
    num_cpus : int, optional
        CPUs of a new local Ray (default: all).
    resume : bool
        Continue an interrupted sweep of the same name (``Tuner.restore``): finished trials are
        kept, unfinished and errored ones continue from their last checkpoints.
    verbose : int
        SB3 verbosity inside the trials (0: only the sweep's lines).
    max_concurrent : int, optional
        Trials running at once (default: as many as the resources allow).
    """
    import ray
    from ray import tune

    storage = Path(storage).resolve() if "://" not in str(storage) else storage
    ray_init(address=address, num_cpus=num_cpus)
    if runs is None:
        runs = Path(storage) / spec.name / "runs" if isinstance(storage, Path) else \
            Path("runs") / spec.name
    runs_dir = Path(runs).resolve()
    points = sample_points(spec)
    param_space = {"point": tune.grid_search(points), "seed": tune.grid_search(list(spec.seeds)),
                   "train_args": list(spec.train_args), "runs_dir": str(runs_dir),
                   "checkpoint_replay_buffer": spec.checkpoint_replay_buffer,
                   "verbose": int(verbose), "cpus": float(spec.resources.get("cpu", 1))}
    trainable = tune.with_resources(sweep_trial, {"cpu": float(spec.resources.get("cpu", 1)),
                                                  "gpu": float(spec.resources.get("gpu", 0))})
    scheduler = None
    if spec.scheduler.get("type") == "asha":
        from ray.tune.schedulers import ASHAScheduler

        scheduler = ASHAScheduler(time_attr="training_iteration",
                                  max_t=int(spec.scheduler.get("max_t", 100)),
                                  grace_period=int(spec.scheduler.get("grace_period", 1)),
                                  reduction_factor=float(spec.scheduler.get("reduction_factor",
                                                                            2)))
    exp = str(storage if isinstance(storage, str) else storage / spec.name)
    print(f"[sweep {spec.name}] {spec.n_configurations} configurations x {len(spec.seeds)} seeds "
          f"= {spec.n_trials} trials on Ray ({ray.cluster_resources().get('CPU', 0):.0f} CPUs); "
          f"results in {exp}", flush=True)
    if resume and not tune.Tuner.can_restore(exp):
        raise SystemExit(f"--resume: no sweep to continue in {exp}")
    import threading

    state: dict[str, Any] = {"t0": time.perf_counter(), "last": time.perf_counter(),
                             "status": "starting"}
    progress = _progress_callback(spec, state)
    stop = threading.Event()
    threading.Thread(target=_heartbeat, args=(spec, state, stop), daemon=True).start()
    if resume:
        tuner = tune.Tuner.restore(exp, trainable, resume_errored=True)
    else:
        tuner = tune.Tuner(
            trainable, param_space=param_space,
            tune_config=tune.TuneConfig(metric=spec.metric, mode=spec.mode, scheduler=scheduler,
                                        max_concurrent_trials=max_concurrent),
            run_config=tune.RunConfig(
                name=spec.name, storage_path=str(storage), verbose=0,
                failure_config=tune.FailureConfig(max_failures=spec.max_failures),
                checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
                callbacks=[progress]))
    try:
        grid = tuner.fit()
    finally:
        stop.set()
    rows = []
    for res in grid:
        cfg = res.config or {}
        m = dict(res.metrics or {})
        rows.append({"label": point_label(cfg.get("point", {})), "point": cfg.get("point", {}),
                     "seed": cfg.get("seed"), "trial_id": m.get("trial_id"),
                     "host": m.get("host"), "run": m.get("run"),
                     "iterations": m.get("training_iteration"),
                     "error": None if res.error is None else str(res.error).splitlines()[0],
                     "metrics": {k: m[k] for k in trial_metric_names() if k in m}})
    rows.sort(key=lambda r: (r["label"], r["seed"] if r["seed"] is not None else -1))
    return rows


# ---------------------------------------------------------------------- the table
def aggregate(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str], *,
              confidence: float = 0.95) -> list[dict[str, Any]]:
    """Per configuration (the seeds of one label): the final value of each metric over the
    seeds that reported it, summarised with :func:`workbench.stats.summarize`."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(str(r["label"]), []).append(r)
    out = []
    for label, rs in groups.items():
        entry: dict[str, Any] = {"label": label, "trials": len(rs),
                                 "seeds": sorted(r["seed"] for r in rs),
                                 "failed": sum(r.get("error") is not None for r in rs),
                                 "timesteps": [r["metrics"].get("timesteps") for r in rs]}
        for m in metrics:
            vals = [float(r["metrics"][m]) for r in rs
                    if m in r["metrics"] and np.isfinite(float(r["metrics"][m]))]
            entry[m] = summarize(vals, confidence=confidence) if vals else None
        out.append(entry)
    return out


def results_table(groups: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> str:
    """Markdown: one row per configuration, each metric as mean [95 % CI] and IQM over seeds."""
    head = ["configuration", "seeds", "steps"]
    for m in metrics:
        head += [f"{m}: mean [95 % CI]", f"{m}: IQM"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        steps = [int(s) for s in g["timesteps"] if s is not None]
        cells = [g["label"], f"{len(g['seeds'])}" + (f" ({g['failed']} failed)" if g["failed"]
                                                     else ""),
                 f"{min(steps)}-{max(steps)}" if steps and min(steps) != max(steps) else
                 (str(steps[0]) if steps else "-")]
        for m in metrics:
            s = g[m]
            if s is None:
                cells += ["-", "-"]
                continue
            pct = m.endswith("success") or m.endswith("success_1mm")
            scale, digits = (100.0, 1) if pct else (1.0, 3)
            unit = " %" if pct else ""
            cells += [s.format(scale, digits) + unit, f"{scale * s.iqm:.{digits}f}{unit}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def update_markdown_block(path: str | Path, name: str, text: str) -> bool:
    """Replace the block between ``<!-- sweep:NAME -->`` and ``<!-- /sweep:NAME -->`` in a
    markdown file (e.g. a README's results table) with ``text``; append the block if the file
    has none. Returns True if a block was replaced."""
    path = Path(path)
    begin, end = f"<!-- sweep:{name} -->", f"<!-- /sweep:{name} -->"
    old = path.read_text() if path.exists() else ""
    block = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in old and end in old:
        a, rest = old.split(begin, 1)
        _, b = rest.split(end, 1)
        path.write_text(a + block + b)
        return True
    path.write_text(old + ("\n" if old and not old.endswith("\n") else "") + block + "\n")
    return False
