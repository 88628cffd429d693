"""The settled MuJoCo rod model under tip forces and gravity, as JSON (the "loads" section).

Needs only numpy, ``solver`` and ``models`` (no matplotlib), so it runs under either MuJoCo:
the flex backend in-process under MuJoCo >= 4, the cable backend in a Python with
``mujoco==3.17.0`` as a subprocess (:func:`rows_from_python`)::

    python -m workbench.report.load_rows < spec.json > rows.json

The spec (JSON on stdin): ``robot`` (``{"preset": name}`` or a robot-file dict with constant
precurvatures, :func:`robot_spec`), ``rotations`` [rad], ``translations`` [m], ``backend``,
``segments``, ``max_steps`` (settle budget per case) and ``cases``: each ``{"label",
"tip_force": [N x3], "gravity": [m/s^2 x3] or null}``. The force cases (no gravity) are settled
one after another in one model, in the given order (a continuation in the load); each gravity
case gets a model of its own. Output (JSON on stdout): ``backend``, ``mujoco_version``,
``segments``, ``elapsed_s`` and ``rows``: per case ``label``, ``tip_m`` (3,), ``s_m`` and
``positions_m`` (the backbone at every vertex), ``settled``, ``steps``; or ``label`` and
``error`` when the model failed.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

import numpy as np

import models
from solver import Robot
from solver.presets import NAMES, Preset, from_dict, get

#: settle criterion of the load cases (the loaded MuJoCo tests' STRICT, with a budget)
TIP_SPEED_TOL, RESIDUAL_TOL = 1e-7, 1e-10


class LoadRowsError(RuntimeError):
    """Rows from another Python could not be computed (the message says why)."""


def robot_spec(preset: Preset) -> dict[str, Any] | None:
    """The robot as a spec entry: a bundled preset by name, a robot with constant
    precurvatures as a robot-file dict; None when it cannot be passed (callable precurvature)."""
    if preset.name in NAMES and get(preset.name).robot == preset.robot:
        return {"preset": preset.name}
    tubes = []
    for t in preset.robot.tubes:
        if t.constant_precurvature is None:
            return None
        tubes.append({"outer_diameter": t.outer_diameter, "inner_diameter": t.inner_diameter,
                      "youngs_modulus": t.youngs_modulus, "shear_modulus": t.shear,
                      "straight_length": t.straight_length, "curved_length": t.curved_length,
                      "precurvature": [float(x) for x in t.constant_precurvature],
                      "name": t.name, "density": t.density})
    return {"tubes": tubes, "name": preset.robot.name or preset.name}


def _robot(spec: dict[str, Any]) -> Robot:
    if "preset" in spec:
        return get(spec["preset"]).robot
    return from_dict(spec, source="load_rows spec").robot


def _cable_options(gravity: tuple[float, ...]) -> Any:
    from models import cable

    return cable.CableOptions(gravity=True, gravity_vector=gravity)


def _row(label: str, m: models.RodModel, sr: models.SettleResult) -> dict[str, Any]:
    bb = m.backbone()
    return {"label": label, "tip_m": bb.tip_position.tolist(), "s_m": bb.s.tolist(),
            "positions_m": bb.positions.tolist(), "settled": bool(sr.converged),
            "steps": int(sr.steps)}


def compute(spec: dict[str, Any]) -> dict[str, Any]:
    """Settle the model at every case of ``spec`` (module docstring)."""
    import mujoco

    t0 = time.perf_counter()
    robot = _robot(spec["robot"])
    rot = np.asarray(spec["rotations"], dtype=float)
    beta = np.asarray(spec["translations"], dtype=float)
    backend, n = spec["backend"], int(spec["segments"])
    settle = models.SettleOptions(tip_speed_tol=TIP_SPEED_TOL, residual_tol=RESIDUAL_TOL,
                                  max_steps=int(spec["max_steps"]))
    rows: list[dict[str, Any]] = []
    forces = [c for c in spec["cases"] if c.get("gravity") is None]
    if forces:
        m = models.build(robot, segments_per_tube=n, rotations=rot, translations=beta,
                         backend=backend)
        for c in forces:
            try:
                m.set_tip_wrench(c["tip_force"], (0.0, 0.0, 0.0))
                rows.append(_row(c["label"], m, m.settle(settle)))
            except (models.ModelInstabilityError, models.DiscretisationError) as exc:
                rows.append({"label": c["label"], "error": str(exc)})
                break
    for c in spec["cases"]:
        if c.get("gravity") is None:
            continue
        g = tuple(float(x) for x in c["gravity"])
        opts = (models.ModelOptions(gravity=True, gravity_vector=g) if backend == "flex" else
                _cable_options(g))
        try:
            m = models.build(robot, segments_per_tube=n, rotations=rot, translations=beta,
                             backend=backend, options=opts)
            m.set_tip_wrench(c["tip_force"], (0.0, 0.0, 0.0))
            rows.append(_row(c["label"], m, m.settle(settle)))
        except (models.ModelInstabilityError, models.DiscretisationError) as exc:
            rows.append({"label": c["label"], "error": str(exc)})
    return {"backend": backend, "mujoco_version": mujoco.__version__, "segments": n,
            "elapsed_s": time.perf_counter() - t0, "rows": rows}


def rows_from_python(python: str, spec: dict[str, Any], timeout_s: float = 600.0
                     ) -> dict[str, Any]:
    """Run this module with another Python (e.g. the MuJoCo 3.17 one) and read its JSON.

    Raises
    ------
    LoadRowsError
        Missing interpreter, non-zero exit, timeout or unreadable output (with the last lines
        of its stderr).
    """
    from workbench.model_rows import run_module

    proc = run_module(python, "workbench.report.load_rows", [], error=LoadRowsError,
                      stdin=json.dumps(spec), timeout_s=timeout_s)
    try:
        return json.loads(proc.stdout)
    except ValueError as exc:
        raise LoadRowsError(f"unreadable JSON from {python}: {exc}") from exc


def main() -> int:
    try:
        spec = json.loads(sys.stdin.read())
        out = compute(spec)
    except (KeyError, ValueError, models.BackendUnavailableError) as exc:
        print(f"load_rows: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
