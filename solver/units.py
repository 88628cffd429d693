"""Unit constants: the code is SI throughout (lengths [m], angles [rad]); these convert inputs
and printed values."""

from __future__ import annotations

import math

__all__ = ["DEG", "MM"]

#: One degree [rad].
DEG = math.pi / 180.0
#: One millimetre [m].
MM = 1e-3
