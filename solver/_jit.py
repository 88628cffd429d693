"""Optional numba acceleration.

The kernels are written in the subset of Python that numba compiles. With numba installed they
are compiled (cached on disk); without it, or with ``CANNULA_NO_NUMBA=1``, the same functions run
as plain Python (identical results, about 100x slower).
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable
from typing import Any

HAVE_NUMBA = False
if os.environ.get("CANNULA_NO_NUMBA", "") not in ("1", "true", "yes"):
    try:  # pragma: no cover - depends on the environment
        import numba

        # numba's own switch (NUMBA_DISABLE_JIT=1, for debugging) runs the kernels as Python too
        HAVE_NUMBA = not numba.config.DISABLE_JIT  # type: ignore[attr-defined]
    except ImportError:  # pragma: no cover
        HAVE_NUMBA = False


def njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True)`` if available, else the function itself."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, fastmath=False)(fn)
    return fn


def njit_nogil(fn: Callable[..., Any]) -> Callable[..., Any]:
    """:func:`njit` that releases the GIL while it runs, for kernels that other Python threads
    run at the same time (the MuJoCo rods' substep loops of a vector env)."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, fastmath=False, nogil=True)(fn)
    return fn


def njit_inline(fn: Callable[..., Any]) -> Callable[..., Any]:
    """:func:`njit` inlined into its compiled callers (numba IR inlining).

    For the small helpers called in the integrators' inner loops: a call to a separately
    compiled kernel passes every array as a reference-counted structure, which in a loop of a few
    dozen floating-point operations costs more than the arithmetic.
    """
    if HAVE_NUMBA:
        return numba.njit(cache=True, inline="always")(fn)
    return fn


def njit_sig(*signatures: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """:func:`njit` compiled once, at import, for exactly the given signatures.

    Numba specialises a kernel for every distinct argument type it is called with, and inside
    compiled code a literal argument (``det_small(A, 0)``, ``newton(..., 30)``, ``sens=True``) is
    its own type: each specialisation is a full compilation of the kernel and of everything it
    calls. Fixed signatures make each kernel compile once; compilation is announced on stderr
    when the on-disk cache does not have the kernel yet. Without numba the function itself is
    returned and the signatures are ignored.
    """

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        if not HAVE_NUMBA:
            return fn
        dispatcher = numba.njit(cache=True)(fn)
        cached = _is_cached(dispatcher)
        t0 = time.perf_counter()
        if not cached:
            _announce(fn)
        for sig in signatures:
            dispatcher.compile(sig)
        dispatcher.disable_compile()
        if not cached:
            print(f"  {fn.__module__}.{fn.__name__}: {time.perf_counter() - t0:.1f} s",
                  file=sys.stderr, flush=True)
        return dispatcher

    return wrap


_announced: set[str] = set()


def _announce(fn: Callable[..., Any]) -> None:
    """One line per module the first time one of its kernels is compiled on this machine."""
    if fn.__module__ in _announced:
        return
    _announced.add(fn.__module__)
    print(f"cannula_env: compiling the numba kernels of {fn.__module__} for this machine (once; "
          "cached on disk afterwards; `make install` does it ahead)", file=sys.stderr, flush=True)


def _is_cached(dispatcher: Any) -> bool:
    """Whether numba's on-disk cache already holds this kernel (False when it cannot tell)."""
    try:
        return os.path.exists(dispatcher._cache._cache_file._index_path)
    except AttributeError:  # pragma: no cover - numba internals moved
        return False


def njit_parallel(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(parallel=True, cache=True)`` if available, else the function itself."""
    if HAVE_NUMBA:
        return numba.njit(cache=True, parallel=True)(fn)
    return fn


def parallel_chunksize(size: int) -> contextlib.AbstractContextManager[Any]:
    """Context in which the loops of :func:`njit_parallel` kernels hand out ``size`` iterations at
    a time to whichever thread is free (dynamic scheduling); numba's default gives each thread
    one equal share up front, so on shared cores the thread that loses its core sets the wall
    time. Without numba: no effect."""
    if HAVE_NUMBA:
        return numba.parallel_chunksize(size)  # type: ignore[attr-defined]
    return contextlib.nullcontext()


# Argument types for :func:`njit_sig` (C-contiguous float64 arrays of 1 to 4 dimensions); None
# without numba, where signatures are ignored.
f8: Any
i8: Any
b1: Any
f8_1: Any
f8_2: Any
f8_3: Any
f8_4: Any
if HAVE_NUMBA:  # pragma: no cover
    from numba import prange, types

    f8 = types.float64
    i8 = types.int64
    b1 = types.boolean
    f8_1 = types.float64[::1]
    f8_2 = types.float64[:, ::1]
    f8_3 = types.float64[:, :, ::1]
    f8_4 = types.float64[:, :, :, ::1]
else:  # pragma: no cover
    prange = range  # type: ignore[misc]
    f8 = i8 = b1 = f8_1 = f8_2 = f8_3 = f8_4 = None
