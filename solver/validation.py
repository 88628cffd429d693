"""Range checks for the validated parameter dataclasses of every layer.

Each check raises ``ValueError`` with a message that names the field, the allowed range (with its
unit) and the value it got, and returns the value converted (``float`` or ``int``), so a
``__post_init__`` can store the normalised value.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["check_number", "check_positive", "check_integer"]


def _interval(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool) -> str:
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    return (f"{left}{'-inf' if lo is None else repr(lo)}, "
            f"{'inf' if hi is None else repr(hi)}{right}")


def check_number(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """``float(value)``, which must be finite and within ``[lo, hi]`` (``lo_open`` / ``hi_open``
    exclude the bound; None: unbounded). ``unit`` is appended to the range in the message
    (e.g. ``" [m]"``)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number{unit}, got {value!r}") from None
    bad = not math.isfinite(x)
    if lo is not None:
        bad = bad or (x <= lo if lo_open else x < lo)
    if hi is not None:
        bad = bad or (x >= hi if hi_open else x > hi)
    if bad:
        raise ValueError(f"{name} must be a finite number in "
                         f"{_interval(lo, hi, lo_open, hi_open)}{unit}, got {value!r}")
    return x


def check_positive(name: str, value: Any, *, unit: str = "") -> float:
    """``float(value)``, which must be finite and > 0."""
    return check_number(name, value, 0.0, lo_open=True, unit=unit)


def check_integer(name: str, value: Any, lo: int | None = None, hi: int | None = None) -> int:
    """``int(value)``, which must be an integral number within ``[lo, hi]`` (None: unbounded)."""
    try:
        ok = int(value) == value and not isinstance(value, bool)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if ok and lo is not None:
        ok = int(value) >= lo
    if ok and hi is not None:
        ok = int(value) <= hi
    if not ok:
        raise ValueError(f"{name} must be an integer in {_interval(lo, hi, False, False)}, got "
                         f"{value!r}")
    return int(value)
