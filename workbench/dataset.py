"""Solver datasets in Parquet shards (``scripts/dataset.py``): uniform random valid actuations of
one robot, their equilibria, one :func:`solver.solve_batch` call per shard, as Ray tasks.

Each shard ``shards/shard-NNNNN.parquet`` holds ``shard_size`` rows (the last one the rest) with the
columns of :data:`COLUMNS`. Its actuations come from ``numpy.random.default_rng([seed, shard])``
(:meth:`cannula_env.actuation.ActuationLimits.sample`), so a shard depends on the seed and its
index only: the same seed gives identical files whichever worker, node or order produced them,
and a run that stops can continue by skipping the shards that are complete (a shard is written
to a temporary name and renamed, so an existing file is complete). ``dataset.json`` beside them
records the specification; a second run into the same folder with another specification is an
error.

Energy and backbone: ``solve_batch`` returns tips only, so each converged row is solved once
more with :func:`solver.solve` from the batch's distal angles (Newton starts at the solution and
stops after at most one iteration on the denser grid; the two tips agree to ~1e-8 m, the
discretisation error of either), which gives the elastic energy (eq. 6 plus the transmissions)
and the backbone, resampled at ``backbone_points`` equally spaced arc lengths from the exit to
the innermost tip by cubic Hermite interpolation with the backbone tangents (error at most
h^4 kappa^3 / 384 for a curve of curvature kappa and node spacing h: 4e-10 m at the solver's
4 mm spacing and kappa = 8.3 1/m, the three-tube preset's largest precurvature; 2e-9 m at
14 1/m, table2's).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["COLUMNS", "DatasetSpec", "build_dataset", "read_dataset", "resample_backbone",
           "shard_actuations", "shard_path", "solve_shard", "workspace_figure", "write_shard"]

MODELS = ("torsion", "transmission", "bending")
#: column -> meaning and unit (n tubes, innermost first; k backbone points)
COLUMNS = {
    "shard": "shard index",
    "row": "row index in the whole dataset (shard * shard_size + row in shard)",
    "alpha_i": "base rotation of tube i [rad], i = 1..n",
    "beta_i": "base translation of tube i [m] (<= 0), i = 1..n",
    "success": "the solve converged",
    "status": "solver status (0 converged, 1 max iterations, 2 stalled, 3 non-finite)",
    "residual": "proximal boundary residual [rad]",
    "stable": "no conjugate point: a local energy minimum (False where failed)",
    "tip_x, tip_y, tip_z": "innermost tip position [m] (NaN where failed)",
    "tip_frame": "backbone frame at the tip, 9 values row-major; column 3 is the tip tangent",
    "distal_i": "twist at tube i's distal end [rad] (the shooting unknowns)",
    "energy": "elastic energy [J] (eq. 6 plus transmissions; NaN where failed)",
    "tip_arclength": "arc length of the innermost tip from the exit [m]",
    "backbone": "k backbone points (x, y, z) [m] at s = tip_arclength * j / (k - 1), "
                "flattened to 3k values (only with backbone_points > 0)",
}


@dataclass(frozen=True, kw_only=True)
class DatasetSpec:
    """What a dataset holds.

    Attributes
    ----------
    robot : str
        A preset of :mod:`solver.presets` (e.g. ``three_tube``, ``table2``).
    samples : int
        Total rows (>= 1).
    shard_size : int
        Rows per shard (>= 1; one ``solve_batch`` call each).
    seed : int
        Seed of the actuations (>= 0).
    backbone_points : int
        Backbone points per row (0: no backbone column; else >= 2).
    model : str
        Solver model, one of ``torsion``, ``transmission``, ``bending``.
    rotation_range : float
        Rotations uniform in [-rotation_range, rotation_range] [rad], in (0, 2 pi].
    min_extension : float
        Every tube's tip at least this far beyond the exit [m] (>= 0).
    """

    robot: str = "three_tube"
    samples: int = 10_000
    shard_size: int = 1_000
    seed: int = 0
    backbone_points: int = 0
    model: str = "torsion"
    rotation_range: float = float(np.pi)
    min_extension: float = 1e-3

    def __post_init__(self) -> None:
        from solver import presets

        try:
            presets.get(self.robot)
        except (KeyError, ValueError) as exc:
            raise ValueError(f"robot must be a solver preset, got {self.robot!r}: {exc}") from None
        if int(self.samples) < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if int(self.shard_size) < 1:
            raise ValueError(f"shard_size must be >= 1, got {self.shard_size}")
        if int(self.seed) < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.backbone_points != 0 and self.backbone_points < 2:
            raise ValueError(f"backbone_points must be 0 or >= 2, got {self.backbone_points}")
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        if not 0.0 < self.rotation_range <= 2 * np.pi:
            raise ValueError(f"rotation_range must be in (0, 2 pi] rad, got {self.rotation_range}")
        if not self.min_extension >= 0.0:
            raise ValueError(f"min_extension must be >= 0 m, got {self.min_extension}")

    @property
    def n_shards(self) -> int:
        return -(-int(self.samples) // int(self.shard_size))

    def rows(self, shard: int) -> int:
        """Rows of shard ``shard`` (the last one holds the rest)."""
        if not 0 <= shard < self.n_shards:
            raise ValueError(f"shard must be in [0, {self.n_shards}), got {shard}")
        return min(int(self.shard_size), int(self.samples) - shard * int(self.shard_size))

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @property
    def digest(self) -> str:
        """Short hash of the specification (stored in every shard)."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()[:16]


def _robot(spec: DatasetSpec):
    from solver import presets

    return presets.get(spec.robot).robot


def shard_path(out: str | Path, shard: int) -> Path:
    """``out/shards/shard-NNNNN.parquet`` (the shards alone in their folder, so that Parquet
    readers take the folder as the dataset)."""
    return Path(out) / "shards" / f"shard-{shard:05d}.parquet"


def shard_actuations(spec: DatasetSpec, shard: int) -> tuple[NDArray, NDArray]:
    """(rotations, translations) of a shard, each (rows, n): uniform valid actuations from
    ``default_rng([seed, shard])``."""
    from cannula_env.actuation import ActuationLimits

    rng = np.random.default_rng([int(spec.seed), int(shard)])
    limits = ActuationLimits(_robot(spec), min_extension=spec.min_extension)
    return limits.sample(rng, spec.rows(shard), rotation_range=spec.rotation_range)


def resample_backbone(s: NDArray, positions: NDArray, tangents: NDArray, k: int) -> NDArray:
    """(k, 3) backbone points at k equally spaced arc lengths on [0, s[-1]]: cubic Hermite
    interpolation of the nodes with their unit tangents (arc length is the curve's parameter,
    so the tangent is the derivative)."""
    q = np.linspace(0.0, float(s[-1]), int(k))
    j = np.clip(np.searchsorted(s, q, side="right") - 1, 0, s.size - 2)
    h = s[j + 1] - s[j]
    ok = h > 0
    t = np.where(ok, (q - s[j]) / np.where(ok, h, 1.0), 0.0)[:, None]
    h = h[:, None]
    h00 = 2 * t**3 - 3 * t**2 + 1
    h10 = t**3 - 2 * t**2 + t
    h01 = -2 * t**3 + 3 * t**2
    h11 = t**3 - t**2
    return (h00 * positions[j] + h10 * h * tangents[j] + h01 * positions[j + 1]
            + h11 * h * tangents[j + 1])


def solve_shard(spec: DatasetSpec, shard: int) -> dict[str, NDArray]:
    """The columns of one shard (numpy arrays; :data:`COLUMNS`)."""
    from solver import solve, solve_batch

    robot = _robot(spec)
    rot, trans = shard_actuations(spec, shard)
    B, n = rot.shape
    res = solve_batch(robot, rot, trans, model=spec.model)
    energy = np.full(B, np.nan)
    arclength = np.full(B, np.nan)
    k = int(spec.backbone_points)
    backbone = np.full((B, 3 * k), np.nan)
    for row in np.flatnonzero(res.success):
        r = solve(robot, rot[row], trans[row], model=spec.model, guess=res.distal_angles[row])
        if not r.success:
            continue
        energy[row] = r.energy
        arclength[row] = r.s[-1]
        if k:
            backbone[row] = resample_backbone(r.s, r.positions, r.frames[:, :, 2], k).ravel()
    cols: dict[str, NDArray] = {
        "shard": np.full(B, shard, dtype=np.int32),
        "row": shard * int(spec.shard_size) + np.arange(B, dtype=np.int64)}
    for i in range(n):
        cols[f"alpha_{i + 1}"] = rot[:, i]
    for i in range(n):
        cols[f"beta_{i + 1}"] = trans[:, i]
    cols["success"] = res.success.astype(bool)
    cols["status"] = res.status.astype(np.int8)
    cols["residual"] = res.residual.astype(float)
    cols["stable"] = res.stable.astype(bool)
    for c, name in enumerate("xyz"):
        cols[f"tip_{name}"] = res.tip_positions[:, c]
    cols["tip_frame"] = res.tip_frames.reshape(B, 9)
    for i in range(n):
        cols[f"distal_{i + 1}"] = res.distal_angles[:, i]
    cols["energy"] = energy
    cols["tip_arclength"] = arclength
    if k:
        cols["backbone"] = backbone
    return cols


def _table(spec: DatasetSpec, shard: int, cols: dict[str, NDArray]):
    import pyarrow as pa

    arrays, names = [], []
    for name, v in cols.items():
        if v.ndim == 2:
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(v.ravel()), v.shape[1]))
        else:
            arrays.append(pa.array(v))
        names.append(name)
    meta = {"cannula_env.dataset": spec.to_json(), "cannula_env.digest": spec.digest,
            "cannula_env.shard": str(shard)}
    return pa.Table.from_arrays(arrays, names=names).replace_schema_metadata(meta)


def shard_complete(spec: DatasetSpec, out: str | Path, shard: int) -> bool:
    """The shard file exists and was written for this specification with all its rows."""
    import pyarrow.parquet as pq

    p = shard_path(out, shard)
    if not p.exists():
        return False
    try:
        md = pq.read_metadata(p)
    except (OSError, ValueError):
        return False
    kv = md.metadata or {}
    return (kv.get(b"cannula_env.digest") == spec.digest.encode()
            and kv.get(b"cannula_env.shard") == str(shard).encode()
            and md.num_rows == spec.rows(shard))


def write_shard(spec: DatasetSpec | dict, out: str | Path, shard: int,
                threads: int | None = None) -> dict[str, Any]:
    """Solve and write one shard (temporary file, then rename); returns its row count, wall
    time [s], host and pid. ``threads``: numba threads for ``solve_batch`` (default: numba's)."""
    import pyarrow.parquet as pq

    if isinstance(spec, dict):
        spec = DatasetSpec(**spec)
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    t0 = time.perf_counter()
    table = _table(spec, shard, solve_shard(spec, shard))
    p = shard_path(out, shard)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, p)
    import socket

    return {"shard": shard, "rows": table.num_rows, "seconds": time.perf_counter() - t0,
            "host": socket.gethostname(), "pid": os.getpid()}


def _check_folder(spec: DatasetSpec, out: Path, overwrite: bool) -> None:
    meta = out / "dataset.json"
    if meta.exists():
        old = json.loads(meta.read_text()).get("spec")
        if old != json.loads(spec.to_json()):
            if not overwrite:
                raise SystemExit(f"{out} holds a dataset of another specification ({old}); "
                                 "choose another --out or pass --overwrite")
            for p in (out / "shards").glob("shard-*.parquet"):
                p.unlink()
    (out / "shards").mkdir(parents=True, exist_ok=True)
    meta.write_text(json.dumps({"spec": json.loads(spec.to_json()), "digest": spec.digest,
                                "n_shards": spec.n_shards, "columns": COLUMNS}, indent=2) + "\n")


def build_dataset(spec: DatasetSpec, out: str | Path, *, workers: int | None = None,
                  address: str | None = None, overwrite: bool = False,
                  progress: bool = True) -> dict[str, Any]:
    """Write the dataset's shards into ``out``, skipping complete ones.

    Parameters
    ----------
    workers : int, optional
        Ray CPUs (one shard task per CPU at a time, each with one numba thread) of a new local
        Ray; 0 runs the shards in this process without Ray (numba's threads). Default: all
        CPUs of the running Ray, or of a new local one.
    address : str, optional
        An existing Ray cluster (every node needs this package installed and the same
        ``out`` folder mounted).

    Returns
    -------
    dict
        ``written`` (one entry per shard solved: rows, seconds, host), ``skipped`` (indices),
        ``seconds`` (wall time) and ``out``.
    """
    from tqdm.auto import tqdm

    out = Path(out).resolve()
    _check_folder(spec, out, overwrite)
    todo = [i for i in range(spec.n_shards) if not shard_complete(spec, out, i)]
    skipped = sorted(set(range(spec.n_shards)) - set(todo))
    t0 = time.perf_counter()
    written: list[dict[str, Any]] = []
    bar = tqdm(total=len(todo), desc=f"dataset {spec.robot} ({len(skipped)} shards complete)",
               unit="shard", disable=not progress)
    if todo and workers == 0:
        for i in todo:
            written.append(write_shard(spec, out, i))
            bar.update()
    elif todo:
        import ray

        # the first solve_batch compiles (or loads) the kernels here, once, so that the workers
        # load them from numba's on-disk cache instead of compiling them side by side
        from solver import solve_batch

        if progress:
            print("loading the solver kernels (compiled once per checkout: ~2 min of CPU the "
                  "first time)", flush=True)
        rot, trans = shard_actuations(DatasetSpec(**{**asdict(spec), "samples": 1,
                                                     "shard_size": 1}), 0)
        solve_batch(_robot(spec), rot, trans, model=spec.model)
        from .distributed import ray_init

        ray_init(address=address, num_cpus=workers)
        task = ray.remote(num_cpus=1, max_retries=3)(write_shard)
        spec_d = asdict(spec)
        pending = [task.remote(spec_d, str(out), i, 1) for i in todo]
        while pending:
            done, pending = ray.wait(pending, num_returns=1, timeout=10.0)
            for ref in done:
                written.append(ray.get(ref))
                bar.update()
            if not done:
                bar.refresh()  # a shard longer than 10 s: the bar's clock still moves
    bar.close()
    written.sort(key=lambda w: w["shard"])
    return {"written": written, "skipped": skipped, "seconds": time.perf_counter() - t0,
            "out": str(out)}


def read_dataset(out: str | Path):
    """All shards of a dataset folder as one ``pyarrow.Table``, in row order."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    files = sorted((Path(out) / "shards").glob("shard-*.parquet"))
    if not files:
        raise FileNotFoundError(f"no shards/shard-*.parquet in {out}")
    return pa.concat_tables([pq.read_table(f) for f in files])


def workspace_figure(out: str | Path, path: str | Path | None = None) -> Path:
    """The workspace map of a dataset: the tip cloud in a side (x-z) and a top (x-y) view,
    coloured by stability (stable, unstable, failed), and the top view by elastic energy;
    written to ``out/workspace.png`` unless ``path`` is given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = read_dataset(out).select(["tip_x", "tip_y", "tip_z", "success", "stable", "energy"])
    d = {c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names}
    x, y, z = (1e3 * d[c] for c in ("tip_x", "tip_y", "tip_z"))
    ok, stable = d["success"].astype(bool), d["stable"].astype(bool)
    meta = json.loads((Path(out) / "dataset.json").read_text())["spec"]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8))
    groups = (("stable", ok & stable, "tab:blue"), ("unstable", ok & ~stable, "tab:red"))
    size = max(0.5, min(6.0, 3e4 / max(1, x.size)))
    for ax, (u, v, lu, lv) in zip(axes[:2], ((x, z, "x", "z"), (x, y, "x", "y")), strict=True):
        for label, m, colour in groups:
            ax.scatter(u[m], v[m], s=size, c=colour, label=f"{label} ({int(m.sum())})",
                       rasterized=True, linewidths=0)
        ax.set_xlabel(f"{lu} [mm]")
        ax.set_ylabel(f"{lv} [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(loc="best", markerscale=4, fontsize=8)
    axes[0].set_title(f"side view; {int((~ok).sum())} failed solves not shown")
    axes[1].set_title("top view")
    sc = axes[2].scatter(x[ok], y[ok], s=size, c=1e3 * d["energy"][ok], cmap="viridis",
                         rasterized=True, linewidths=0)
    axes[2].set_aspect("equal", adjustable="datalim")
    axes[2].set_xlabel("x [mm]")
    axes[2].set_ylabel("y [mm]")
    axes[2].set_title("top view, elastic energy")
    fig.colorbar(sc, ax=axes[2], label="energy [mJ]")
    fig.suptitle(f"workspace of {meta['robot']}: {x.size} uniform random actuations "
                 f"(seed {meta['seed']}, model {meta['model']})")
    fig.tight_layout()
    path = Path(path) if path is not None else Path(out) / "workspace.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
