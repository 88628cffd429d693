"""Optional numba acceleration (public home of the solver's jit helpers).

``njit`` compiles with numba when it is installed (cached on disk) and returns the plain Python
function otherwise, or with ``CANNULA_NO_NUMBA=1`` (identical results, about 100x slower);
``njit_parallel`` adds ``parallel=True`` (``prange`` is numba's, else ``range``);
``HAVE_NUMBA`` says which. Packages above the solver (the MuJoCo models) compile their own
kernels with these.
"""

from ._jit import HAVE_NUMBA, njit, njit_inline, njit_parallel, prange

__all__ = ["HAVE_NUMBA", "njit", "njit_inline", "njit_parallel", "prange"]
