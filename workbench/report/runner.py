"""Main job: a headless report on a robot (default: the paper's Table 1 pair).

Writes ``<out>/index.html`` (introduction, robot parameters, a summary of every check, the
sections with their figures, tables and PASS / FAIL badges, and a footer with versions, commit,
machine and load) and ``<out>/numbers.json`` (every number of the page, from this run), then
prints the time and result of every section.

Usage: python -m workbench.report [--preset table1 | --robot-file robot.json] [--out report]
    [--quick] [--only KEY[,KEY]] [--no-mujoco] [--cable-python .venv317/bin/python]

Sections (``--only``): see :mod:`workbench.report.sections`. The section "Solver vs flex vs
cable" runs the cable backend's rows with ``--cable-python`` (a Python with mujoco==3.17.0,
``make venv317``); without one it says so and the report still completes. The exit status is 1
if a section raised (the page shows its error), else 0; failed checks are reported, not fatal.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import threading
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from solver import presets
from workbench import machine
from workbench.report import html, overview
from workbench.report.core import Check, ReportContext, SectionResult, Table
from workbench.report.sections import KEYS, SECTIONS, Section, select

ROOT = Path(__file__).resolve().parents[2]
#: a progress line at least this often while a section runs [s]
HEARTBEAT_S = 10.0


def default_cable_python() -> str | None:
    """``<repo>/.venv317/bin/python`` if it exists (``make venv317``), else None."""
    py = ROOT / ".venv317" / "bin" / "python"
    return str(py) if py.exists() else None


def jsonable(x: Any) -> Any:
    """numpy scalars and arrays, tuples and non-string keys made JSON-able; NaN as None."""
    if isinstance(x, dict):
        return {str(k) if not isinstance(k, tuple) else " / ".join(map(str, k)): jsonable(v)
                for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.floating | np.integer | np.bool_):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


#: CPU time [s] of each section run in this process (its own and its child processes'): on a
#: shared machine the wall time grows with the load, the CPU time much less.
CPU_S: dict[str, float] = {}


def cpu_seconds() -> float:
    """CPU time [s] of this process and its finished children (user + system)."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


class _Heartbeat:
    """Prints "still running" every :data:`HEARTBEAT_S` seconds while a section runs."""

    def __init__(self, key: str) -> None:
        self.key, self.t0 = key, time.perf_counter()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(HEARTBEAT_S):
            print(f"[report]   ... {self.key} still running ({time.perf_counter() - self.t0:.0f}"
                  " s)", flush=True)

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run_section(sec: Section, ctx: ReportContext) -> tuple[SectionResult, bool]:
    """Run one section, timed; a section that raises becomes a failed result showing the error.
    Returns (result, raised)."""
    print(f"[report] {sec.key}: {sec.title} ...", flush=True)
    t0, c0 = time.perf_counter(), cpu_seconds()
    raised = False
    try:
        with _Heartbeat(sec.key):
            res = sec.fn(ctx)
    except Exception as exc:  # noqa: BLE001 - shown on the page, the run goes on
        raised = True
        tb = traceback.format_exc()
        print(tb, flush=True)
        res = SectionResult(key=sec.key, title=sec.title, purpose="(the section raised)",
                            checks=(Check(name="the section ran", value=math.nan, tolerance=0.0,
                                          unit="", why=f"{type(exc).__name__}: {exc}"),),
                            text=tb)
    dt = time.perf_counter() - t0
    CPU_S[sec.key] = cpu_seconds() - c0
    if res.key != sec.key:
        raise ValueError(f"section {sec.key!r} returned a result keyed {res.key!r}")
    res = SectionResult(**{**res.__dict__, "elapsed_s": dt})
    state = {True: "PASS", False: "FAIL", None: "no checks"}[res.passed]
    print(f"[report] {sec.key}: {state}, {dt:.1f} s (CPU {CPU_S[sec.key]:.1f} s)", flush=True)
    return res, raised


def write_page(out: Path, ctx: ReportContext, results: list[SectionResult],
               skipped: list[Section], env: dict, elapsed_s: float) -> None:
    """index.html: introduction, robot, summary, sections, footer."""
    body = [f"<h1>cannula_env report: {html.esc(ctx.robot_name)}"
            f"{' (quick)' if ctx.quick else ''}</h1>",
            "<section id='introduction'><h2>Introduction</h2>", html.paragraphs(overview.INTRO),
            "</section>",
            "<section id='robot'><h2>The robot of this report</h2>",
            html.table_html(overview.robot_table(ctx)),
            html.paragraphs(f"MuJoCo backend: {ctx.backend or 'none (--no-mujoco)'}; "
                            f"segments per tube: {ctx.segments} (shapes), "
                            f"{ctx.compare_segments} (backend comparison), "
                            f"{ctx.snap_segments} (snapping sweep)."),
            "</section>", "<section id='summary'><h2>Summary</h2>"]
    n_chk = sum(len(r.checks) for r in results)
    n_ok = sum(c.passed for r in results for c in r.checks)
    body.append(html.paragraphs(f"{n_ok} of {n_chk} checks passed in {len(results)} sections "
                                f"({elapsed_s:.0f} s)."))
    timing = Table(header=("section", "key", "result", "wall time [s]", "CPU time [s]"),
                   rows=tuple((r.title, r.key, {True: "PASS", False: "FAIL",
                                                None: "no checks"}[r.passed],
                               f"{r.elapsed_s:.1f}", f"{CPU_S.get(r.key, math.nan):.1f}")
                              for r in results)
                   + tuple((s.title, s.key, "skipped (--no-mujoco)", "-", "-")
                           for s in skipped))
    body.append(html.table_html(timing))
    body.append(html.table_html(overview.summary_table(results)))
    body.append("</section>")
    body += [html.section_html(r) for r in results]
    body.append(f"<footer id='footer'>{html.esc(overview.footer_text(env, elapsed_s))}</footer>")
    title = f"cannula_env report: {ctx.robot_name}"
    (out / "index.html").write_text(html.document(title, body), encoding="utf-8")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m workbench.report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default=presets.DEFAULT, choices=presets.NAMES,
                    help="robot preset (default %(default)s)")
    ap.add_argument("--robot-file", default=None,
                    help="JSON robot file instead of a preset (format: solver/presets.py)")
    ap.add_argument("--out", default="report", help="output folder (default %(default)s)")
    ap.add_argument("--quick", action="store_true", help="coarser sweeps (under 2 minutes)")
    ap.add_argument("--only", default=None,
                    help=f"comma-separated section keys to run: {', '.join(KEYS)}")
    ap.add_argument("--segments", type=int, default=None,
                    help="MuJoCo segments per tube for the shape comparisons (default 40, 20 "
                    "with --quick; the checks' tolerances scale as (40 / N)^2)")
    ap.add_argument("--snap-segments", type=int, default=20,
                    help="MuJoCo segments per tube for the slow snapping sweep (default 20)")
    ap.add_argument("--compare-segments", type=int, default=20,
                    help="segments per tube of the solver vs flex vs cable section (default 20;"
                    " the cable backend's cost grows ~N^3)")
    ap.add_argument("--backend", default=None, choices=("flex", "cable"),
                    help="MuJoCo backend for the comparisons (default: flex on MuJoCo 4, "
                    "cable on MuJoCo 3)")
    ap.add_argument("--cable-python", default=default_cable_python(),
                    help="Python with mujoco==3.17.0 for the cable backend's rows (default: "
                    ".venv317/bin/python in the repo root if it exists, from `make venv317`; "
                    "'none' skips it)")
    ap.add_argument("--no-mujoco", action="store_true", help="solver sections only")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    t0 = time.perf_counter()
    load_start = machine.load()
    try:
        chosen = select(args.only)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    if args.robot_file:
        preset = presets.load_file(args.robot_file)
        name = preset.name or Path(args.robot_file).stem
    else:
        preset, name = presets.get(args.preset), args.preset
    backend = None
    if not args.no_mujoco:
        import models

        avail = models.available_backends()
        if not avail:
            raise SystemExit("no MuJoCo backend is available with this MuJoCo; use --no-mujoco")
        backend = args.backend or avail[0]
        if backend not in avail:
            raise SystemExit(f"--backend {backend} needs another MuJoCo (available here: "
                             f"{', '.join(avail)})")
    cable_py = (None if str(args.cable_python).lower() in ("", "none") else args.cable_python)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = ReportContext(out=out, preset=preset, robot_name=name, quick=args.quick,
                        backend=backend,
                        segments=args.segments or (20 if args.quick else 40),
                        compare_segments=args.compare_segments,
                        snap_segments=args.snap_segments, cable_python=cable_py)
    results, skipped, raised = [], [], False
    for sec in chosen:
        if sec.needs_mujoco and backend is None:
            skipped.append(sec)
            print(f"[report] {sec.key}: skipped (--no-mujoco)", flush=True)
            continue
        res, bad = run_section(sec, ctx)
        results.append(res)
        raised |= bad
    elapsed = time.perf_counter() - t0
    env = overview.environment(load_start)
    env["cpu_s"] = cpu_seconds()
    numbers = {"robot": name, "quick": args.quick, "backend": backend, "elapsed_s": elapsed,
               "environment": env, "skipped": [s.key for s in skipped],
               "cpu_s": cpu_seconds(),
               "sections": {r.key: {"title": r.title, "elapsed_s": r.elapsed_s,
                                    "cpu_s": CPU_S.get(r.key),
                                    "passed": r.passed,
                                    "checks": [{"name": c.name, "value": c.value,
                                                "tolerance": c.tolerance, "unit": c.unit,
                                                "at_least": c.at_least, "passed": c.passed}
                                               for c in r.checks],
                                    "numbers": r.numbers} for r in results}}
    (out / "numbers.json").write_text(json.dumps(jsonable(numbers), indent=1))
    write_page(out, ctx, results, skipped, env, elapsed)
    print(f"\nreport written to {out.resolve() / 'index.html'} ({elapsed:.0f} s wall, "
          f"{cpu_seconds():.0f} s CPU; load {' / '.join(map(str, load_start))} at the start, "
          f"{' / '.join(map(str, env['load_end']))} at the end)")
    width = max((len(r.key) for r in results), default=4)
    for r in results:
        state = {True: "PASS", False: "FAIL", None: "-"}[r.passed]
        print(f"  {r.key:<{width}}  {r.elapsed_s:7.1f} s  (CPU {CPU_S.get(r.key, 0.0):6.1f} s)"
              f"  {state}")
        for c in r.checks:
            rel = ">=" if c.at_least else "<="
            print(f"  {'':<{width}}    {'ok  ' if c.passed else 'FAIL'} {c.name}: "
                  f"{c.value:.3g} {rel} {c.tolerance:.3g} {c.unit}")
    return 1 if raised else 0


__all__ = ["SECTIONS", "default_cable_python", "jsonable", "main", "run_section"]
