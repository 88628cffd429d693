"""Optional numba acceleration (public home of the solver's jit helpers).

``njit`` compiles with numba when it is installed (cached on disk) and returns the plain Python
function otherwise, or with ``CANNULA_NO_NUMBA=1`` (identical results, about 100x slower);
``njit_nogil`` also releases the GIL while the kernel runs; ``njit_parallel`` adds
``parallel=True`` (``prange`` is numba's, else ``range``); ``njit_sig`` compiles once, at
import, for fixed signatures built from the argument types ``f8``, ``i8``, ``b1`` and ``f8_1``
... ``f8_4`` (C-contiguous float64 arrays); ``HAVE_NUMBA`` says which.
Packages above the solver (the MuJoCo models) compile their own kernels with these.
"""

from ._jit import (
    HAVE_NUMBA,
    b1,
    f8,
    f8_1,
    f8_2,
    f8_3,
    f8_4,
    i8,
    njit,
    njit_nogil,
    njit_parallel,
    njit_sig,
    prange,
)

__all__ = ["HAVE_NUMBA", "njit", "njit_nogil", "njit_parallel", "njit_sig", "prange", "f8", "i8",
           "b1", "f8_1", "f8_2", "f8_3", "f8_4"]
