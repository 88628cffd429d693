"""Optional numba acceleration.

The kernels are written in the subset of Python that numba compiles. With numba installed they
are compiled (cached on disk); without it, or with ``CANNULA_NO_NUMBA=1``, the same functions run
as plain Python (identical results, about 100x slower).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

HAVE_NUMBA = False
if os.environ.get("CANNULA_NO_NUMBA", "") not in ("1", "true", "yes"):
    try:  # pragma: no cover - depends on the environment
        import numba

        HAVE_NUMBA = True
    except ImportError:  # pragma: no cover
        HAVE_NUMBA = False


def njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True)`` if available, else the function itself."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, fastmath=False)(fn)
    return fn


def njit_inline(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Like :func:`njit` but inlined into its callers (no per-call array reference counting)."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, inline="always")(fn)
    return fn


def njit_parallel(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(parallel=True, cache=True)`` if available, else the function itself."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, parallel=True)(fn)
    return fn


if HAVE_NUMBA:  # pragma: no cover
    from numba import prange
else:  # pragma: no cover
    prange = range  # type: ignore[misc]
