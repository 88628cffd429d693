"""The main job (scripts/report.py --quick) writes a complete report with finite numbers."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "report.py"), "--quick",
                           "--out", str(out)], capture_output=True, text=True, timeout=900,
                          env={"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
                               "PATH": "/usr/bin:/bin", "HOME": str(tmp_path)})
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
    # the MuJoCo numbers of the run (issue #3 targets at 40 segments: 0.1 mm, 0.1 deg)
    shapes = secs["MuJoCo (40 segments) vs solver: table1"]
    assert max(shapes["tip_error_mm"]) < 0.1 and max(shapes["theta_error_deg"]) < 0.1
    assert secs["MuJoCo convergence and cost (Table 1 pair, theta0 = 60 deg)"]["order"] > 1.5
    # --quick drives the wire in 1 deg increments of 40 steps: the model lags the quasi-static
    # fold by a few degrees, and snaps once on the way up and once on the way down
    msnaps = hyst["mujoco_snaps_deg"]
    assert len(msnaps) == 2
    assert abs(msnaps[0] - 192.29) < 5.0 and abs(msnaps[1] - 167.71) < 5.0
