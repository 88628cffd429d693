"""MuJoCo helpers the report's sections share: building a model for the context's backend,
driving it continuously, settling it, and the slow runs more than one section shows (computed
once per report run, :func:`memo`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from solver.units import DEG
from workbench import model_rows
from workbench.report.core import ReportContext

FINE = model_rows.FINE  # solver step [m] for reference shapes compared along the arc

_MEMO: dict[tuple, Any] = {}


def memo(key: tuple, fn: Callable[[], Any]) -> Any:
    """``fn()`` once per ``key`` in this process: sections that show the same slow run (the
    snapping sweep in "hysteresis" and "snapping", the Table 2 tips in "table2_inputs" and
    "paper_section5") share it."""
    if key not in _MEMO:
        _MEMO[key] = fn()
    return _MEMO[key]


def ctx_key(ctx: ReportContext) -> tuple:
    """What identifies a run's robot and MuJoCo settings in :func:`memo` keys."""
    return (str(ctx.out), ctx.robot_name, ctx.quick, ctx.backend)


def build(ctx: ReportContext, robot, **kw):
    """A rod model of ``robot`` for the context's backend."""
    import models

    return models.build(robot, backend=ctx.backend or "flex", **kw)


settle = model_rows.settle


def move(m, a0, b0, a1, b1, max_angle: float = 2.0 * DEG, max_shift: float = 1e-3,
         steps: int = 20) -> None:
    """Drive the model continuously (increments of at most ``max_angle`` [rad] and
    ``max_shift`` [m], ``steps`` steps each) from one actuation to another."""
    a0, a1, b0, b1 = map(np.asarray, (a0, a1, b0, b1))
    k = int(max(1, np.ceil(max(np.max(np.abs(a1 - a0)) / max_angle,
                               np.max(np.abs(b1 - b0)) / max_shift))))
    for j in range(1, k + 1):
        t = j / k
        m.set_actuation(a0 + t * (a1 - a0), b0 + t * (b1 - b0))
        m.step(steps)


def progress(msg: str) -> None:
    """A progress line of a long loop (the runner prints the section's start and end)."""
    print(f"[report]   {msg}", flush=True)
