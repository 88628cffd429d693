"""The page's frame: the introduction, the robot-parameter table, the summary of the checks and
the footer (versions, commit, machine, load)."""

from __future__ import annotations

import platform
import subprocess
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path

import numpy as np

from workbench import machine
from workbench.report.core import ReportContext, SectionResult, Table

ROOT = Path(__file__).resolve().parents[2]

INTRO = (
    "This report checks the project's two models of a concentric-tube robot against each other, "
    "against closed forms and against the seed paper (Cosserat-rod mechanics with torsion: "
    "multiple equilibria and snapping). The solver integrates the paper's boundary-value "
    "problem by shooting; the MuJoCo model (backend \"flex\" on MuJoCo 4, \"cable\" on MuJoCo "
    "3.17) is a discretised rod that the environments simulate.\n\n"
    "Each section states in one sentence what it checks and carries a PASS / FAIL badge: every "
    "check compares a number measured in this run with a stated tolerance, and says where the "
    "tolerance comes from (the discretisation order, the project's tests, or the paper). "
    "Sections that reproduce the paper's figures use the paper's robots and say so; the others "
    "use the robot of this report (below). Every number on the page is from this run "
    "(numbers.json); the time each section took is printed under its title.")


def _num(x: float, digits: int = 4) -> str:
    return f"{x:.{digits}g}"


def _precurvature(t) -> str:
    """The precurvature as text [1/m] (constant, or the pieces of a piecewise one)."""
    pc = t.precurvature
    if not callable(pc):
        v = np.atleast_1d(np.asarray(pc, dtype=float))
        return (f"{_num(float(v[0]))}" if v.size == 1 else
                "(" + ", ".join(_num(float(x)) for x in v) + ")")
    lengths, values = getattr(pc, "lengths", None), getattr(pc, "values", None)
    if lengths is not None and values is not None:
        return "piecewise: " + "; ".join(
            f"{_num(float(np.atleast_1d(np.asarray(v, dtype=float))[0]))} for "
            f"{length * 1e3:.2f} mm" for length, v in zip(lengths, values, strict=True))
    return f"callable {getattr(pc, '__name__', type(pc).__name__)}"


def robot_table(ctx: ReportContext) -> Table:
    """Tube sizes, moduli, precurvature with its breaks, lengths and transmissions."""
    robot, beta = ctx.preset.robot, ctx.preset.beta()
    rows = []
    for i, t in enumerate(robot.tubes):
        g = t.shear_modulus if t.shear_modulus is not None else (
            t.youngs_modulus / (2 * (1 + float(t.poisson_ratio or 0.0))))
        breaks = ", ".join(f"{b * 1e3:.2f}" for b in t.precurvature_breaks) or "-"
        rows.append((f"{i + 1} ({t.name or '-'})", f"{t.outer_diameter * 1e3:.3f}",
                     f"{t.inner_diameter * 1e3:.3f}", f"{t.youngs_modulus / 1e9:.2f}",
                     f"{g / 1e9:.2f}", f"{t.straight_length * 1e3:.1f}",
                     f"{t.curved_length * 1e3:.1f}", _precurvature(t), breaks,
                     f"{beta[i] * 1e3:.1f}", f"{max(0.0, -float(beta[i])) * 1e3:.1f}"))
    return Table(
        header=("tube (innermost first)", "OD [mm]", "ID [mm]", "E [GPa]", "G [GPa]",
                "straight length [mm]", "curved length [mm]", "precurvature [1/m]",
                "precurvature breaks [mm from curved start]", "default translation beta [mm]",
                "transmission behind the exit [mm]"),
        rows=tuple(rows),
        caption=f"{ctx.robot_name}: {ctx.preset.description}")


def summary_table(sections: Sequence[SectionResult]) -> Table:
    """One row per check of the run, with its section, value, target and result."""
    rows = []
    for s in sections:
        for c in s.checks:
            rel = ">=" if c.at_least else "<="
            rows.append((s.title, c.name, f"{c.value:.3g} {c.unit}".strip(),
                         f"{rel} {c.tolerance:.3g} {c.unit}".strip(),
                         "PASS" if c.passed else "FAIL"))
    return Table(header=("section", "check", "measured", "target", "result"),
                 rows=tuple(rows))


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def git_commit() -> str:
    """The checkout's commit (with "+changes" if the work tree differs), or "unknown"."""
    try:
        sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return (sha + (" +changes" if dirty else "")) if sha else "unknown"


def environment(load_start: Sequence[float]) -> dict:
    """Versions, commit, machine and load (start and end of the run) for the footer."""
    mach = machine.machine()
    return {"python": platform.python_version(),
            "packages": {n: _version(n) for n in ("numpy", "scipy", "numba", "mujoco",
                                                  "matplotlib")},
            "commit": git_commit(), "cpu": mach["cpu"], "nproc": mach["nproc"],
            "platform": mach["platform"], "load_start": list(load_start),
            "load_end": machine.load()}


def footer_text(env: dict, elapsed_s: float) -> str:
    pk = ", ".join(f"{k} {v}" for k, v in env["packages"].items())
    return (f"Python {env['python']}, {pk}. Commit {env['commit']}. {env['cpu']}, "
            f"{env['nproc']} cores, {env['platform']}. Load average (1 / 5 / 15 min) "
            f"{' / '.join(map(str, env['load_start']))} at the start, "
            f"{' / '.join(map(str, env['load_end']))} at the end. The whole report took "
            f"{elapsed_s:.0f} s wall"
            + (f", {env['cpu_s']:.0f} s CPU." if "cpu_s" in env else "."))


__all__ = ["INTRO", "environment", "footer_text", "git_commit", "robot_table",
           "summary_table"]
