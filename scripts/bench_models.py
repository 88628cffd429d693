"""Benchmark the MuJoCo rod models (flex or cable backend): time per mj_step and time to settle.

Writes ``models.json`` and ``models.md`` to ``--out`` (a temporary folder unless ``--update``:
the tracked ``benchmarks/``), a markdown table per backend,
and prints the table. A run replaces the rows of its own backend and keeps the other backend's,
so the flex (MuJoCo 4) and cable (MuJoCo 3.17) numbers sit side by side. Machine-dependent; not
a test. Usage::

    python scripts/bench_models.py [--backend flex] [--out DIR | --update] [--segments 20 50 100]
        [--note "shared with two training jobs"]
    PYTHONPATH=. .venv317/bin/python scripts/bench_models.py --backend cable

Needs numpy, ``solver`` and ``models`` only (runs in the MuJoCo 3.17 venv, which has no
matplotlib).

"Settle" = wall time of the steps after a 30 deg base rotation of the innermost tube from a
settled state until the innermost tip stays within 0.01 mm of its final position (final = after
a strict settle()). "settle() steps" = steps the default settle() criterion takes after the
same rotation (from the same settled state). The machine may be shared: "us / mj_step" is the
best of 5 chunks of CPU time (the wall-clock mean is in the JSON; cable: with the torque
correction's callback installed, i.e. the model's physics) and the 1-minute load average at the
end of each row is recorded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

import models
from solver import presets
from workbench import model_rows
from workbench.machine import cpu_name

COLUMNS = ("| robot | tubes | segments | us / mj_step (CPU, best of 5) | us / model.step (wall) "
           "| steps to 0.01 mm | ms to 0.01 mm | settle() steps | load |")


def _bench(preset: str, which: str | None, nseg: int, backend: str,
           nstep: int = 300) -> dict[str, float]:
    p = presets.get(preset)
    beta = p.beta(which)
    m = models.build(p.robot, segments_per_tube=nseg, backend=backend, translations=beta)
    m.settle()
    rot = np.zeros(p.robot.n)
    # time per mj_step (raw MuJoCo) and per model.step() (with the tie correction). The machine
    # is shared: the mj_step figure is the best of 5 chunks of CPU time (process_time), the
    # wall-clock mean is kept in the JSON
    import mujoco

    chunks = []
    t0 = time.perf_counter()
    with model_rows.physics(m):
        for _ in range(5):
            c0 = time.process_time()
            for _ in range(nstep // 5):
                mujoco.mj_step(m.model, m.data)
            chunks.append((time.process_time() - c0) / (nstep // 5))
    raw_wall = (time.perf_counter() - t0) / (5 * (nstep // 5))
    raw = min(chunks)
    m.settle()
    state = m.get_state()
    rot[0] = math.radians(30.0)
    m.set_actuation(rot, beta)
    strict = m.settle(models.SettleOptions(max_steps=20000))
    m.set_state(state)
    m.set_actuation(rot, beta)
    tips = []
    t0 = time.perf_counter()
    for _ in range(2000):
        m.step(1)
        tips.append(m.tip_positions()[0].copy())
    per_step = (time.perf_counter() - t0) / 2000
    res = m.settle()
    final = m.tip_positions()[0]
    dev = np.linalg.norm(np.array(tips) - final, axis=1)
    outside = np.nonzero(dev > 1e-5)[0]
    steps_to = int(outside[-1] + 1) if outside.size else 0
    m.set_state(state)
    return {"backend": backend, "preset": preset, "tubes": p.robot.n, "segments": nseg,
            "us_per_mj_step": raw * 1e6, "us_per_mj_step_wall": raw_wall * 1e6,
            "us_per_model_step": per_step * 1e6,
            "settle_steps": steps_to, "settle_ms": steps_to * per_step * 1e3,
            "strict_settle_steps": int(strict.steps),
            "strict_settle_converged": bool(strict.converged and res.converged),
            "load_avg_1min": os.getloadavg()[0]}


def _meta(note: str) -> dict[str, object]:
    import mujoco

    return {"machine": platform.platform(), "cpu": cpu_name(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "mujoco": mujoco.__version__,
            "date": time.strftime("%Y-%m-%d"), "note": note}


def _load(path: Path) -> dict[str, dict]:
    """Per-backend ``{"meta", "rows"}`` from an existing models.json (a file without backends
    is the flex-only format: its rows are flex rows)."""
    if not path.exists():
        return {}
    old = json.loads(path.read_text())
    if "backends" in old:
        return old["backends"]
    return {"flex": {"meta": old.get("meta", {}),
                     "rows": [dict(r, backend="flex") for r in old.get("rows", [])]}}


def _table(rows: list[dict]) -> list[str]:
    lines = [COLUMNS, "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        conv = "" if r["strict_settle_converged"] else " (not converged)"
        lines.append(f"| {r['preset']} | {r['tubes']} | {r['segments']} | "
                     f"{r['us_per_mj_step']:.0f} | {r['us_per_model_step']:.0f} | "
                     f"{r['settle_steps']} | {r['settle_ms']:.1f} | "
                     f"{r['strict_settle_steps']}{conv} | {r['load_avg_1min']:.1f} |")
    return lines


def _side_by_side(backends: dict[str, dict]) -> list[str]:
    """flex and cable on the same robots and segment counts: cost per step and settle steps."""
    key = {b: {(r["preset"], r["segments"]): r for r in backends[b]["rows"]} for b in backends}
    both = [k for k in key.get("flex", {}) if k in key.get("cable", {})]
    if not both:
        return []
    out = ["## flex and cable side by side", "",
           "| robot | segments | us / mj_step flex | us / mj_step cable | cable / flex "
           "| settle() steps flex | settle() steps cable |", "|---|---|---|---|---|---|---|"]
    for k in both:
        f, c = key["flex"][k], key["cable"][k]
        out.append(f"| {k[0]} | {k[1]} | {f['us_per_mj_step']:.0f} | {c['us_per_mj_step']:.0f} "
                   f"| {c['us_per_mj_step'] / f['us_per_mj_step']:.1f} | "
                   f"{f['strict_settle_steps']} | {c['strict_settle_steps']} |")
    return out + [""]


def markdown(backends: dict[str, dict]) -> str:
    """One table per backend (flex first) with the machine and conditions it was measured on,
    then both side by side."""
    out = ["# MuJoCo rod models: cost per step and settle (scripts/bench_models.py)", ""]
    for name in sorted(backends, key=lambda b: models.BACKENDS.index(b)):
        meta = backends[name]["meta"]
        loads = [r["load_avg_1min"] for r in backends[name]["rows"]]
        out += [f"## {name} (MuJoCo {meta.get('mujoco', '?')})", "",
                f"{meta.get('cpus', '?')}-core {meta.get('cpu', 'CPU')}, CPU only, "
                f"{meta.get('machine', '')}, Python {meta.get('python', '?')}"
                + (f", {meta['date']}" if meta.get("date") else "")
                + (f"; {meta['note']}" if meta.get("note") else "")
                + (f"; 1-minute load average {min(loads):.1f}-{max(loads):.1f} during the run."
                   if loads else "."), ""]
        out += _table(backends[name]["rows"]) + [""]
    return "\n".join(out + _side_by_side(backends))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=models.BACKENDS, default=models.default_backend(),
                    help="rod backend (default: the installed MuJoCo's, %(default)s)")
    ap.add_argument("--out", default=None,
                    help="folder for models.json / models.md (default: a new temporary folder)")
    ap.add_argument("--update", action="store_true",
                    help="update the tracked benchmarks/models.* (other backends' rows kept)")
    ap.add_argument("--segments", type=int, nargs="+", default=[20, 50, 100],
                    help="segments per tube to time")
    ap.add_argument("--note", default="",
                    help="conditions to record with the numbers (e.g. other jobs running)")
    args = ap.parse_args()
    if args.update:
        args.out = str(Path(__file__).resolve().parents[1] / "benchmarks")
    elif args.out is None:
        args.out = tempfile.mkdtemp(prefix="bench_models-")
    rows = []
    for preset, which in (("table1", None), ("three_tube", "default")):
        for n in args.segments:
            rows.append(_bench(preset, which, n, args.backend))
            print(rows[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    backends = _load(out / "models.json")
    backends[args.backend] = {"meta": _meta(args.note), "rows": rows}
    (out / "models.json").write_text(json.dumps({"backends": backends}, indent=2))
    (out / "models.md").write_text(markdown(backends))
    print("\n".join(_table(rows)))
    print(f"written to {out}")


if __name__ == "__main__":
    main()
