"""numba, when it is installed: the one place that imports it for the compiled kernels.

The models' sequential recursions (RK4 of the nonlinear model, the linear filters, the
one-sample frame conversion) are compiled with :func:`njit` when numba is importable;
without it ``njit`` returns the plain Python function and the callers take their numpy paths
(tested equal).  ``KINETOSIS_NO_NUMBA=1`` makes :func:`numba_wanted` false, to test those
paths on a machine that has numba.
"""
import os

try:  # numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised by KINETOSIS_NO_NUMBA in the tests instead
    numba = None

if numba is not None:
    njit, prange = numba.njit, numba.prange
else:  # pragma: no cover
    def njit(*args, **kwargs):
        """Stand-in for numba.njit: the function itself."""
        return lambda f: f

    prange = range


def numba_wanted():
    """True when numba is installed and not switched off by ``KINETOSIS_NO_NUMBA``."""
    return numba is not None and os.environ.get("KINETOSIS_NO_NUMBA", "") in ("", "0")
