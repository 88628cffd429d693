"""Robots for the precurvature-break tests (solver and MuJoCo)."""

from __future__ import annotations

from solver import Robot


def without_breaks(robot: Robot) -> Robot:
    """The same robot with its callables wrapped so that no break is declared (the old grid)."""
    tubes = []
    for t in robot.tubes:
        if callable(t.precurvature):
            fn = t.precurvature
            t = t.with_(precurvature=lambda x, fn=fn: fn(x), precurvature_breaks=())
        tubes.append(t)
    return Robot(tuple(tubes), name=robot.name)
