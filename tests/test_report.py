"""The main job (scripts/report.py --quick) writes a complete report with finite numbers; its
"Solver vs flex vs cable" section runs the cable rows (workbench.model_rows) in the MuJoCo 3.17
venv: ``CANNULA_CABLE_PYTHON``, else ``<repo>/.venv317/bin/python`` (``make venv317``, CI)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SIDE = "Solver vs flex vs cable"
# tests/test_backends.py (cable): Table 1 pair at N = 20, tip <= 0.3 mm and theta(L) <= 0.3 deg
CABLE_TIP_MM, CABLE_THETA_DEG = 0.3, 0.3


def _cable_python() -> str | None:
    """The MuJoCo 3.17 Python, or None if it does not exist."""
    py = Path(os.environ.get("CANNULA_CABLE_PYTHON", ROOT / ".venv317" / "bin" / "python"))
    return str(py) if py.exists() else None


def _report_mujoco():
    import matplotlib

    matplotlib.use("Agg")
    from workbench import report_mujoco

    return report_mujoco


def _finite(x) -> bool:
    if isinstance(x, dict):
        return all(_finite(v) for v in x.values())
    if isinstance(x, list):
        return all(_finite(v) for v in x)
    if isinstance(x, float):
        return math.isfinite(x)
    return True


def test_quick_report(tmp_path):
    out = tmp_path / "report"
    cable_py = _cable_python()
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), "--quick",
                           "--out", str(out), "--cable-python", cable_py or "none"],
                          capture_output=True, text=True, timeout=900,
                          env={"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                               "PATH": "/usr/bin:/bin", "HOME": str(tmp_path),
                               "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "report written to" in proc.stdout
    index = (out / "index.html").read_text()
    numbers = json.loads((out / "numbers.json").read_text())
    for img in ("hysteresis.png", "paper_fig3_4_5.png", "paper_fig6.png", "table2_models.png",
                "paper_fig13.png", "mujoco_shapes_table1.png", "mujoco_convergence.png",
                "render_table1_0.png", "snap.gif", "mujoco_telescoping.png"):
        assert (out / img).stat().st_size > 10_000, img
        assert img in index
    assert _finite(numbers)
    secs = numbers["sections"]
    hyst = secs["Snapping and hysteresis (Section 4.3)"]
    # the default robot is the Table 1 pair: folds at 192.29 and 360 - 192.29 deg
    assert [round(v, 2) for v in hyst["snaps_deg"]] == [192.29, 167.71]
    sec5 = secs["Paper Section 5: the three models on the Table 2 experiment inputs"]
    assert sec5["failed"] == [] and sec5["reference"] == "MuJoCo"
    # the MuJoCo numbers of the run (targets at 40 segments: 0.1 mm, 0.1 deg)
    shapes = secs["MuJoCo (40 segments) vs solver: table1"]
    assert max(shapes["tip_error_mm"]) < 0.1 and max(shapes["theta_error_deg"]) < 0.1
    assert secs["MuJoCo convergence and cost (Table 1 pair, theta0 = 60 deg)"]["order"] > 1.5
    # --quick drives the wire in 1 deg increments of 40 steps: the model lags the quasi-static
    # fold by a few degrees, and snaps once on the way up and once on the way down
    msnaps = hyst["mujoco_snaps_deg"]
    assert len(msnaps) == 2
    assert abs(msnaps[0] - 192.29) < 5.0 and abs(msnaps[1] - 167.71) < 5.0
    # one side-by-side section; the cable column is filled when the MuJoCo 3.17 venv exists
    side = secs[SIDE]
    assert "rows" in side["flex"]
    assert ("rows" in side["cable"]) == (cable_py is not None), side["cable"]
    assert "mujoco_backends.png" in index and "cable tip error [mm]" in index


def test_cable_rows_side_by_side(tmp_path):
    """workbench.model_rows under the MuJoCo 3.17 Python (--quick, 20 segments): the cable rows
    meet tests/test_backends.py's cable tolerances and the section's table has solver, flex and
    cable columns, all filled."""
    py = _cable_python()
    if py is None:
        pytest.skip("no MuJoCo 3.17 Python for the cable backend: run `make venv317` or set "
                    "CANNULA_CABLE_PYTHON")
    rm = _report_mujoco()
    sec = rm.side_by_side_section(tmp_path, "table1", 20, True, py)
    cable = sec["numbers"]["cable"]
    assert "rows" in cable, cable
    assert cable["backend"] == "cable" and cable["mujoco_version"].startswith("3.")
    assert cable["segments"] == 20
    for row in cable["rows"]:
        assert "error" not in row and row["settled"], row
        assert math.isfinite(row["us_per_mj_step"]) and row["us_per_mj_step"] > 0.0
    table1 = [r for r in cable["rows"] if r["preset"] == "table1"]
    assert len(table1) == 4
    for row in table1:
        assert row["tip_error_mm"] <= CABLE_TIP_MM, row
        assert row["theta_error_deg"] <= CABLE_THETA_DEG, row
    head, body = sec["tables"][0]
    for col in ("solver tip x, y, z [mm]", "flex tip error [mm]", "cable tip error [mm]",
                "flex theta(L) error [deg]", "cable theta(L) error [deg]",
                "flex us / mj_step", "cable us / mj_step"):
        assert col in head
    assert len(body) == len(cable["rows"])
    assert all(c not in ("-", "failed") for row in body for c in row), body
    assert (tmp_path / sec["images"][0]).stat().st_size > 10_000
    assert _finite(sec["numbers"])


@pytest.mark.parametrize("python", [None, "/bin/false"])
def test_side_by_side_without_cable(tmp_path, python):
    """No cable Python: the section says how to get one; a failing one: it says so. Either way
    the flex column is there and nothing raises."""
    rm = _report_mujoco()
    sec = rm.side_by_side_section(tmp_path, "table1", 20, True, python)
    assert "rows" in sec["numbers"]["flex"]
    if python is None:
        assert "make venv317" in sec["text"] and "--cable-python" in sec["text"]
        assert sec["tables"][1][1][1][-1] == "not run"
    else:
        assert "cable backend failed" in sec["text"] and "/bin/false" in sec["text"]
        assert sec["tables"][1][1][1][-1] == "failed"
    assert all(row[3] == "-" for row in sec["tables"][0][1])  # the cable tip column
