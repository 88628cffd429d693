"""Benchmark the flex-rod MuJoCo models: time per mj_step and time to settle.

Writes ``benchmarks/models.json`` and ``benchmarks/models.md`` (a markdown table) and prints the
table. Machine-dependent; not a test. Usage::

    python scripts/bench_models.py [--out benchmarks] [--segments 20 50 100]

"Settle" = wall time of the steps after a 30 deg base rotation of the innermost tube from a
settled state until the innermost tip stays within 0.01 mm of its final position (final = after
a strict settle()).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

import models
from solver import presets


def _bench(preset: str, which: str | None, nseg: int, nstep: int = 300) -> dict[str, float]:
    p = presets.get(preset)
    beta = p.beta(which)
    m = models.build(p.robot, segments_per_tube=nseg, translations=beta)
    m.settle()
    rot = np.zeros(p.robot.n)
    # time per mj_step (raw MuJoCo) and per model.step() (with the tie correction)
    t0 = time.perf_counter()
    import mujoco

    for _ in range(nstep):
        mujoco.mj_step(m.model, m.data)
    raw = (time.perf_counter() - t0) / nstep
    m.settle()
    state = m.get_state()
    rot[0] = math.radians(30.0)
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
    return {"preset": preset, "tubes": p.robot.n, "segments": nseg,
            "us_per_mj_step": raw * 1e6, "us_per_model_step": per_step * 1e6,
            "settle_steps": steps_to, "settle_ms": steps_to * per_step * 1e3,
            "strict_settle_converged": bool(res.converged)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="benchmarks")
    ap.add_argument("--segments", type=int, nargs="+", default=[20, 50, 100])
    args = ap.parse_args()
    rows = []
    for preset, which in (("table1", None), ("three_tube", "default")):
        for n in args.segments:
            rows.append(_bench(preset, which, n))
            print(rows[-1], flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.platform(), "cpus": os.cpu_count(),
            "python": platform.python_version()}
    import mujoco

    meta["mujoco"] = mujoco.__version__
    (out / "models.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=2))
    lines = ["| robot | tubes | segments | us / mj_step | us / model.step | steps to 0.01 mm "
             "| ms to 0.01 mm |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['preset']} | {r['tubes']} | {r['segments']} | "
                     f"{r['us_per_mj_step']:.0f} | {r['us_per_model_step']:.0f} | "
                     f"{r['settle_steps']} | {r['settle_ms']:.1f} |")
    table = "\n".join(lines)
    (out / "models.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
