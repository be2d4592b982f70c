"""Compilation of firmware and plant routines: one source, interpreted or compiled.

Every fixed-step routine of the twin is a plain Python function over numpy scalars and arrays, decorated
with :func:`kernel`. Numba compiles it to machine code (``cache=True``); setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the very same source interpreted, which is how the tests prove that the
compiled and the interpreted routine agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba

F = TypeVar("F", bound=Callable)


def kernel(fn: F) -> F:
    """Compile ``fn`` with numba in nopython mode, cached on disk.

    Parameters
    ----------
    fn : callable
        A function written in the numba-compatible subset of Python (scalars, numpy arrays, calls to
        other kernels).

    Returns
    -------
    callable
        The numba dispatcher; ``.py_func`` is the interpreted original.
    """
    return numba.njit(cache=True, nogil=True)(fn)


def parallel_kernel(fn: F) -> F:
    """Compile ``fn`` like :func:`kernel`, with ``numba.prange`` loops run on all cores."""
    return numba.njit(cache=True, nogil=True, parallel=True)(fn)
