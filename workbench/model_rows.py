"""The settled MuJoCo rod model against the solver on a fixed list of actuations, as JSON rows.

Needs only numpy, ``solver`` and ``models`` (no matplotlib), so it runs in either environment:
the flex backend under MuJoCo >= 4, the cable backend under ``mujoco==3.17.0`` (``make venv317``).
``scripts/report.py`` runs it in-process for its own backend and with the other Python for the
cable backend (section "Solver vs flex vs cable").

Per actuation (a fresh model built there, settled with ``RodModel.settle``, compared with
``models.compare`` to ``solver.solve`` on a fine step): tip error [mm], largest error along the
arc [mm], theta(L) error [deg] (two or more tubes), the error of the tubes' distal angles
relative to tube 1 [deg], steps to settle, and the median wall time of one ``mj_step`` [us]
(cable: with the torque correction's callback installed, i.e. the model's physics).

Actuations: the preset at its default translations with the inner tube rotated to theta0 = 0 /
60 / 120 / 170 deg (two tubes; 0 / 90 / 180 / 270 deg otherwise), plus :data:`N_RANDOM` random
``three_tube`` actuations (rotations and translations, seed :data:`SEED`).

Usage::

    PYTHONPATH=. python -m workbench.model_rows [--backend cable] [--preset table1]
        [--segments 20] [--quick] --out rows.json
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import models
from solver import ActuationError, presets, solve, validate_actuation
from solver.units import DEG

FINE = 2.5e-4  # solver step [m] for reference shapes compared along the arc
SEED = 5  # random three_tube actuations
N_RANDOM = 3
MIN_SEGMENTS_RANDOM = 10  # fewest segments the random actuations are built with


@dataclass(frozen=True)
class Case:
    """One test actuation.

    Attributes
    ----------
    label : str
    preset : str
    rotations : (n,) ndarray
        alpha_i [rad].
    translations : (n,) ndarray
        beta_i [m].
    """

    label: str
    preset: str
    rotations: np.ndarray
    translations: np.ndarray


class RowsError(RuntimeError):
    """Rows from another Python could not be computed (the message says why)."""


def settle(m: models.RodModel, quick: bool) -> models.SettleResult:
    """Settle a model with the report's step budget (1500 steps with ``quick``, else 4000)."""
    return m.settle(models.SettleOptions(max_steps=1500 if quick else 4000))


def rotation_cases(preset_name: str) -> list[Case]:
    """The preset at its default translations, inner tube rotated relative to the others."""
    p = presets.get(preset_name)
    n = p.robot.n
    angles = (0.0, 60.0, 120.0, 170.0) if n == 2 else (0.0, 90.0, 180.0, 270.0)
    return [Case(f"{preset_name} theta0 = {a:.0f} deg", preset_name,
                 np.r_[-a * DEG, np.zeros(n - 1)], p.beta()) for a in angles]


def _representable(robot, beta: np.ndarray, segments: int) -> bool:
    """True if the actuation is valid and the models can be built for it with ``segments``
    segments per tube (>= 10). A section shorter than one segment is fine: the models split
    cells at every section boundary (tests/test_models_geometry.py)."""
    try:
        validate_actuation(robot, np.zeros(robot.n), beta)
    except ActuationError:
        return False
    return segments >= 10


def random_cases(count: int = N_RANDOM, seed: int = SEED) -> list[Case]:
    """``count`` random three_tube actuations: rotations uniform in [-pi, pi), translations
    uniform per tube between the preset's retracted and default sets (rejected unless valid)."""
    p = presets.get("three_tube")
    lo, hi = p.beta("retracted"), p.beta("default")
    rng = np.random.default_rng(seed)
    out: list[Case] = []
    while len(out) < count:
        rot = rng.uniform(-np.pi, np.pi, p.robot.n)
        beta = lo + rng.random(p.robot.n) * (hi - lo)
        if _representable(p.robot, beta, MIN_SEGMENTS_RANDOM):
            out.append(Case(f"three_tube random {len(out) + 1}", "three_tube", rot, beta))
    return out


def actuation_cases(preset_name: str) -> list[Case]:
    """The fixed list: :func:`rotation_cases` of the preset, then :func:`random_cases`."""
    return rotation_cases(preset_name) + random_cases()


def physics(m: models.RodModel) -> contextlib.AbstractContextManager:
    """Context in which a raw ``mujoco.mj_step`` is the model's physics (cable: the torque
    correction's passive callback installed; flex: nothing to do)."""
    if m.backend == "cable":
        from models import cable_correction

        return cable_correction.installed()
    return contextlib.nullcontext()


def mj_step_cost(m: models.RodModel, nstep: int) -> float:
    """Median wall time of one ``mujoco.mj_step`` [us] over ``nstep`` steps (the model's state
    advances without the per-step tie correction: measure after using the model)."""
    import mujoco

    times = np.empty(nstep)
    with physics(m):
        for k in range(nstep):
            t = time.perf_counter()
            mujoco.mj_step(m.model, m.data)
            times[k] = time.perf_counter() - t
    return float(np.median(times) * 1e6)


def _wrap(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def case_row(case: Case, backend: str, segments: int, quick: bool) -> dict[str, Any]:
    """Build, settle and compare one actuation; errors in mm / deg, cost in us."""
    robot = presets.get(case.preset).robot
    row: dict[str, Any] = {"case": case.label, "preset": case.preset,
                           "rotations_rad": case.rotations.tolist(),
                           "translations_m": case.translations.tolist()}
    ref = solve(robot, case.rotations, case.translations, max_step=FINE)
    row["solver_success"] = bool(ref.success)
    row["solver_tip_mm"] = (ref.tip_position * 1e3).tolist()
    m = models.build(robot, segments_per_tube=segments, backend=backend,
                     rotations=case.rotations, translations=case.translations)
    sr = settle(m, quick)
    c = models.compare(m.backbone(), ref)
    psi = m.psi_at_tips()
    rel_model = psi - psi[0]
    rel_solver = ref.distal_angles - ref.distal_angles[0]
    row.update(settled=bool(sr.converged), settle_steps=int(sr.steps),
               tip_error_mm=c.tip_error * 1e3, max_error_mm=c.max_position_error * 1e3,
               theta_error_deg=c.theta_tip_error / DEG if robot.n >= 2 else None,
               distal_angle_error_deg=float(np.max(np.abs(_wrap(rel_model - rel_solver))))
               / DEG if robot.n >= 2 else None)
    nstep = 200 if quick else 500
    row.update(us_per_mj_step=mj_step_cost(m, nstep), steps_timed=nstep)
    return row


def compute_rows(backend: str | None = None, preset: str = presets.DEFAULT, segments: int = 20,
                 quick: bool = False) -> dict[str, Any]:
    """All rows for one backend plus the environment they were measured in.

    Returns
    -------
    dict
        ``backend``, ``mujoco_version``, ``python``, ``segments``, ``preset``, ``quick``,
        ``seed``, ``elapsed_s``, ``load_avg_1min`` and ``rows`` (one dict per actuation; a row
        whose model failed carries ``error`` instead of the numbers).
    """
    import mujoco

    backend = backend or models.default_backend()
    t0 = time.perf_counter()
    rows = []
    for case in actuation_cases(preset):
        try:
            rows.append(case_row(case, backend, segments, quick))
        except (models.ModelInstabilityError, models.DiscretisationError) as exc:
            rows.append({"case": case.label, "preset": case.preset, "error": str(exc)})
    return {"backend": backend, "mujoco_version": mujoco.__version__,
            "python": f"{platform.python_version()} ({sys.executable})", "segments": segments,
            "preset": preset, "quick": quick, "seed": SEED,
            "elapsed_s": time.perf_counter() - t0, "load_avg_1min": os.getloadavg()[0],
            "rows": rows}


def run_module(python: str, module: str, args: list[str], *, error: type[Exception],
               stdin: str | None = None, timeout_s: float = 900.0
               ) -> subprocess.CompletedProcess:
    """``python -m module *args`` with this checkout on its path (another Python: e.g. the
    MuJoCo 3.17 venv of the cable backend).

    Raises
    ------
    error
        Missing interpreter, timeout or non-zero exit (with the last lines of its stderr).
    """
    if not Path(python).exists():
        raise error(f"{python} does not exist")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    try:
        proc = subprocess.run([python, "-m", module, *args], input=stdin, capture_output=True,
                              text=True, timeout=timeout_s, env=env)
    except subprocess.TimeoutExpired as exc:
        raise error(f"{python} -m {module} timed out after {timeout_s:.0f} s") from exc
    if proc.returncode != 0:
        tail = " | ".join(proc.stderr.strip().splitlines()[-3:]) or "(no stderr)"
        raise error(f"{python} -m {module} {' '.join(args)} exited with {proc.returncode}: "
                    f"{tail}")
    return proc


def rows_from_python(python: str, out: Path, backend: str, preset: str = presets.DEFAULT,
                     segments: int = 20, quick: bool = False,
                     timeout_s: float = 900.0) -> dict[str, Any]:
    """Run this script with another Python (e.g. the MuJoCo 3.17 venv) and read its rows.

    Raises
    ------
    RowsError
        Missing interpreter, non-zero exit, timeout or unreadable output (with the last lines
        of its stderr).
    """
    run_module(python, "workbench.model_rows",
               ["--backend", backend, "--preset", preset, "--segments", str(segments),
                "--out", str(out)] + (["--quick"] if quick else []),
               error=RowsError, timeout_s=timeout_s)
    try:
        return json.loads(out.read_text())
    except (OSError, ValueError) as exc:
        raise RowsError(f"unreadable rows from {python}: {exc}") from exc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=models.BACKENDS, default=None,
                    help="rod backend (default: the installed MuJoCo's)")
    ap.add_argument("--preset", default=presets.DEFAULT, choices=presets.NAMES,
                    help="robot of the rotation cases (default %(default)s)")
    ap.add_argument("--segments", type=int, default=20, help="segments per tube (default 20)")
    ap.add_argument("--quick", action="store_true",
                    help="smaller step budgets (settle 1500, timing 200 steps)")
    ap.add_argument("--out", required=True, help="JSON file to write")
    args = ap.parse_args(argv)
    try:
        res = compute_rows(args.backend, args.preset, args.segments, args.quick)
    except models.BackendUnavailableError as exc:
        print(f"model_rows.py: {exc}", file=sys.stderr)
        return 2
    Path(args.out).write_text(json.dumps(res, indent=2))
    for r in res["rows"]:
        if "error" in r:
            print(f"{r['case']:<28} ERROR {r['error']}")
        else:
            th = "-" if r["theta_error_deg"] is None else f"{r['theta_error_deg']:.4f}"
            print(f"{r['case']:<28} tip {r['tip_error_mm']:.4f} mm  theta(L) {th} deg  "
                  f"{r['settle_steps']} steps  {r['us_per_mj_step']:.0f} us/mj_step")
    print(f"{res['backend']} (MuJoCo {res['mujoco_version']}), {res['elapsed_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
