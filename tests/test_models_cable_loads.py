"""The loaded solver against the MuJoCo cable backend (MuJoCo 3.x; skipped elsewhere), 20
segments (Table 2 with full overlap needs >= 36: 40): tip forces up to 10 % deflection, bending
tip moments, gravity x1 and x20, within 0.3 mm. Measured at N = 20 (tip, mm): Table 1
0.16-0.21 (unloaded there 0.16-0.18: the backend's h^2 error), three tubes <= 0.016."""

from __future__ import annotations

import pytest

mujoco = pytest.importorskip("mujoco")

import models  # noqa: E402
from models import cable  # noqa: E402

if not cable.plugin_available():
    pytest.skip(f"the cable backend needs MuJoCo 3.x with {cable.PLUGIN} (installed "
                f"{mujoco.__version__})", allow_module_level=True)

from _load_cases import ACTUATIONS, case  # noqa: E402

STRICT = models.SettleOptions(tip_speed_tol=1e-7, residual_tol=1e-10, max_steps=40000)
TOL = 0.3e-3


@pytest.mark.slow
@pytest.mark.parametrize("load", ["force_10", "moment", "gravity_x1", "gravity_x20"])
@pytest.mark.parametrize("actuation", sorted(ACTUATIONS))
def test_loaded_solver_matches_cable(actuation, load):
    robot, rot, b, loads, gravity, ref, defl = case(actuation, load)
    n = 40 if actuation == "table2_full" else 20
    opts = cable.CableOptions() if gravity is None else cable.CableOptions(
        gravity=True, gravity_vector=gravity)
    m = models.build(robot, segments_per_tube=n, rotations=rot, translations=b, options=opts,
                     backend="cable")
    m.set_tip_wrench(loads.tip_force, loads.tip_moment)
    assert m.settle(STRICT).converged
    assert all(w.number == 0 for w in m.data.warning)
    cmp = models.compare(m.backbone(), ref)
    assert cmp.tip_error < TOL, (cmp.tip_error, defl)
