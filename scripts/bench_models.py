"""Benchmark the flex-rod MuJoCo models: time per mj_step and time to settle.

Writes ``benchmarks/models.json`` and ``benchmarks/models.md`` (a markdown table) and prints the
table. Machine-dependent; not a test. Usage::

    python scripts/bench_models.py [--out benchmarks] [--segments 20 50 100]

"Settle" = wall time of the steps after a 30 deg base rotation of the innermost tube from a
settled state until the innermost tip stays within 0.01 mm of its final position (final = after
a strict settle()). "settle() steps" = steps the default settle() criterion takes after the
same rotation (from the same settled state). The machine may be shared: "us / mj_step" is the
best of 5 chunks of CPU time (the wall-clock mean is in the JSON) and the 1-minute load average
at the end of each row is recorded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import models  # noqa: E402
from solver import presets  # noqa: E402


def _bench(preset: str, which: str | None, nseg: int, nstep: int = 300) -> dict[str, float]:
    p = presets.get(preset)
    beta = p.beta(which)
    m = models.build(p.robot, segments_per_tube=nseg, translations=beta)
    m.settle()
    rot = np.zeros(p.robot.n)
    # time per mj_step (raw MuJoCo) and per model.step() (with the tie correction). The machine
    # is shared: the mj_step figure is the best of 5 chunks of CPU time (process_time), the
    # wall-clock mean is kept in the JSON
    import mujoco

    chunks = []
    t0 = time.perf_counter()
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
    return {"preset": preset, "tubes": p.robot.n, "segments": nseg,
            "us_per_mj_step": raw * 1e6, "us_per_mj_step_wall": raw_wall * 1e6,
            "us_per_model_step": per_step * 1e6,
            "settle_steps": steps_to, "settle_ms": steps_to * per_step * 1e3,
            "strict_settle_steps": int(strict.steps),
            "strict_settle_converged": bool(strict.converged and res.converged),
            "load_avg_1min": os.getloadavg()[0]}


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
    lines = ["| robot | tubes | segments | us / mj_step (CPU, best of 5) | us / model.step (wall) "
             "| steps to 0.01 mm "
             "| ms to 0.01 mm | settle() steps | load |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        conv = "" if r["strict_settle_converged"] else " (not converged)"
        lines.append(f"| {r['preset']} | {r['tubes']} | {r['segments']} | "
                     f"{r['us_per_mj_step']:.0f} | {r['us_per_model_step']:.0f} | "
                     f"{r['settle_steps']} | {r['settle_ms']:.1f} | "
                     f"{r['strict_settle_steps']}{conv} | {r['load_avg_1min']:.1f} |")
    table = "\n".join(lines)
    (out / "models.md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
