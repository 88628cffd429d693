"""Benchmark and accuracy table of the cable backend (MuJoCo 3.x); not imported by the package.

Same method as ``scripts/bench_models.py`` (flex): time per mj_step (best of 5 chunks of CPU
time), per :meth:`RodModel.step`, and the steps after a 30 deg base rotation of the innermost tube
until its tip stays within 0.01 mm of the settled position; plus, for the cable backend, the
mj_step time with the torque correction's callback installed. Machine-dependent. Usage::

    PYTHONPATH=. python -m models.cable_bench [--segments 20 40] [--settle-max 60]
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

import models
from solver import presets

from . import cable_correction as cc


def _cpu_per_step(fn: Callable[[], None], nstep: int) -> float:
    chunks = []
    per = max(nstep // 5, 1)
    for _ in range(5):
        c0 = time.process_time()
        for _ in range(per):
            fn()
        chunks.append((time.process_time() - c0) / per)
    return min(chunks)


def bench(preset: str, nseg: int, nstep: int = 200, settle_max: int = 60) -> dict[str, Any]:
    """One row: us per mj_step (plugin as shipped / with the correction), per model.step, and the
    settle after a 30 deg rotation (skipped when N > settle_max)."""
    p = presets.get(preset)
    beta = p.beta()
    m = models.build(p.robot, segments_per_tube=nseg, backend="cable", translations=beta)
    m.settle()
    raw = _cpu_per_step(lambda: mujoco.mj_step(m.model, m.data), nstep)

    def corrected() -> None:
        with cc.installed():
            mujoco.mj_step(m.model, m.data)

    corr = _cpu_per_step(corrected, nstep)
    full = _cpu_per_step(lambda: m.step(1), nstep)
    row: dict[str, Any] = {
        "preset": preset, "tubes": p.robot.n, "segments": nseg, "us_mj_step": raw * 1e6,
        "us_mj_step_corrected": corr * 1e6, "us_model_step": full * 1e6,
        "settle_steps": float("nan"), "settle_ms": float("nan")}
    if nseg <= settle_max:
        m.settle()
        state = m.get_state()
        rot = np.zeros(p.robot.n)
        rot[0] = math.radians(30.0)
        m.set_actuation(rot, beta)
        m.settle(models.SettleOptions(max_steps=20000, tip_speed_tol=1e-7))
        final = m.tip_positions()[0].copy()
        m.set_state(state)
        m.set_actuation(rot, beta)
        tips = []
        t0 = time.perf_counter()
        for _ in range(3000):
            m.step(1)
            tips.append(m.tip_positions()[0].copy())
        wall = (time.perf_counter() - t0) / 3000
        dev = np.linalg.norm(np.array(tips) - final, axis=1)
        out = np.nonzero(dev > 1e-5)[0]
        steps = int(out[-1] + 1) if out.size else 0
        row.update(settle_steps=steps, settle_ms=steps * wall * 1e3)
    row["load"] = os.getloadavg()[0]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--segments", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--presets", nargs="+", default=["table1", "three_tube"])
    ap.add_argument("--settle-max", type=int, default=60,
                    help="largest N whose settle is measured (larger: per-step times only)")
    args = ap.parse_args()
    print("| robot | tubes | N | us / mj_step (plugin) | us / mj_step (corrected) | "
          "us / model.step | steps to 0.01 mm | ms to 0.01 mm | load |")
    print("|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets:
        for nseg in args.segments:
            r = bench(preset, nseg, nstep=200 if nseg <= 50 else 20, settle_max=args.settle_max)
            print(f"| {r['preset']} | {r['tubes']} | {r['segments']} | {r['us_mj_step']:.0f} | "
                  f"{r['us_mj_step_corrected']:.0f} | {r['us_model_step']:.0f} | "
                  f"{r['settle_steps']:.0f} | {r['settle_ms']:.1f} | {r['load']:.1f} |",
                  flush=True)


if __name__ == "__main__":
    main()
