"""Compilation of firmware and plant routines: one source, interpreted or compiled.

Every fixed-step routine of the twin is a plain Python function over numpy scalars and arrays, decorated
with :func:`kernel`. Numba compiles it to machine code (``cache=True``); setting the environment variable
``NUMBA_DISABLE_JIT=1`` runs the very same source interpreted, which is how the tests prove that the
compiled and the interpreted routine agree bit for bit.
"""

from __future__ import annotations

import warnings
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


# ------------------------------------------------------------------------------------------------------
# On-disk caching of kernels built by factories (closures over other kernels).
#
# Numba keys a closure's cache entry on a pickle of its cell contents; a captured dispatcher pickles with a
# per-process UUID, so every new process misses the cache and recompiles (seconds per firmware variant).
# _ClosureCache keys the entry instead on the code of the closure, the values it captures (kernels by their
# own code, recursively; numbers and arrays by value; numpy scalar types by dtype) and the source text of
# every package those kernels come from, so any edit of firmware/ or plant/ sources invalidates it.


def _package_digest(module_name: str) -> bytes:
    import hashlib
    import importlib.util
    from pathlib import Path

    top = module_name.split(".")[0]
    if top in _PACKAGE_DIGESTS:
        return _PACKAGE_DIGESTS[top]
    spec = importlib.util.find_spec(top)
    h = hashlib.sha256(top.encode())
    if spec is not None and spec.origin is not None:
        for path in sorted(Path(spec.origin).parent.rglob("*.py")):
            h.update(str(path.name).encode())
            h.update(path.read_bytes())
    _PACKAGE_DIGESTS[top] = h.digest()
    return _PACKAGE_DIGESTS[top]


_PACKAGE_DIGESTS: dict[str, bytes] = {}
# Hash the sources now, while they are the ones being imported: a digest taken later, at the first build,
# would key an entry compiled from the imported code on sources edited since (seen as another variant's
# machine code loaded by the next process, when files changed while a test run was going).
_HOUSE = ("firmware", "hardware", "plant", "hil")
for _top in _HOUSE:
    _package_digest(_top)


def _code_digest(code, h) -> None:
    h.update(code.co_code)
    for const in code.co_consts:
        if hasattr(const, "co_code"):
            _code_digest(const, h)
        else:
            h.update(repr(const).encode())
    h.update(repr(code.co_names).encode())


def _closure_digest(fn, h, seen: set[int]) -> None:
    import numpy as np
    from numba.core.registry import CPUDispatcher

    if id(fn) in seen:
        return
    seen.add(id(fn))
    h.update(fn.__module__.encode())
    # A kernel reaches kernels of other packages through its globals too (the loop's plant adapters call
    # plant.robot / plant.chain), which the cells do not show: every package of the house keys the entry.
    for top in sorted({fn.__module__.split(".")[0], *_HOUSE}):
        h.update(_package_digest(top))
    _code_digest(fn.__code__, h)
    for cell in fn.__closure__ or ():
        value = cell.cell_contents
        if isinstance(value, CPUDispatcher):
            _closure_digest(value.py_func, h, seen)
        elif isinstance(value, np.ndarray):
            h.update(repr((value.dtype.str, value.shape)).encode() + value.tobytes())  # numba freezes both
        elif isinstance(value, int | float | bool | str | np.generic | type(None)):
            h.update(repr((type(value).__name__, value)).encode())
        elif isinstance(value, type) and issubclass(value, np.generic):  # a register type, np.int64 say
            h.update(repr(("dtype", np.dtype(value).str)).encode())
        elif callable(value) and hasattr(value, "__code__"):
            _closure_digest(value, h, seen)
        else:
            raise TypeError(f"cannot key a cache entry on a captured {type(value).__name__}")


def _make_closure_cache():
    import hashlib

    from numba.core.caching import FunctionCache, IndexDataCacheFile

    class ClosureCache(FunctionCache):
        """One index and data-file set per closure variant (its digest in the file names).

        Numba names a cache entry's data file by its position in the function's index; every variant of a
        factory-built kernel (one per controller x arithmetic) shares that index, so two processes adding
        entries at once could each write ``<name>.<n>.nbc`` for different variants, and one would later load
        the other's machine code (seen as wrong traces and heap corruption when test runs overlapped).
        Apart, a variant's entries are only ever its own.
        """

        def __init__(self, py_func):
            super().__init__(py_func)
            h = hashlib.sha256()
            _closure_digest(py_func, h, set())
            self._digest = h.hexdigest()
            self._cache_file = IndexDataCacheFile(
                cache_path=self._cache_path, filename_base=f"{self._impl.filename_base}-{self._digest[:16]}",
                source_stamp=self._impl.locator.get_source_stamp())

        def _index_key(self, sig, codegen):
            return (sig, codegen.magic_tuple(), ("closure", self._digest))

    return ClosureCache


def closure_kernel(fn: F, parallel: bool = False) -> F:
    """Compile a kernel built by a factory (a closure over other kernels), cached on disk.

    Parameters
    ----------
    fn : callable
        The closure; it may capture kernels, closures, numbers, strings, numpy arrays and numpy scalar
        types. Any other capture cannot key a cache entry: the kernel is then compiled in every process
        that uses it, with a ``RuntimeWarning`` that names the capture.
    parallel : bool
        Run its ``numba.prange`` loops on all cores.

    Returns
    -------
    callable
        The numba dispatcher (without an on-disk cache if numba's cache internals are not as expected).
    """
    import hashlib

    h = hashlib.sha256()
    try:
        _closure_digest(fn, h, set())
    except TypeError as exc:  # a capture it cannot key: compile per process, still correct, but say so
        warnings.warn(f"closure kernel {fn.__qualname__}: {exc}; it is compiled in every process that uses "
                      "it, not cached on disk", RuntimeWarning, stacklevel=2)
        return numba.njit(nogil=True, parallel=parallel)(fn)
    # Numba names a compiled function's symbols by its qualified name and a per-process counter: two
    # variants compiled in different processes can get the same symbol, and a process that loads both from
    # the cache then runs the first one's machine code for the second (seen as a 3-joint run recording with
    # the 2-joint layout). The digest in the name keeps every variant's symbols apart.
    fn.__qualname__ = f"{fn.__qualname__}_{h.hexdigest()[:16]}"
    disp = numba.njit(nogil=True, parallel=parallel)(fn)
    try:
        disp._cache = _make_closure_cache()(disp.py_func)
    except (ImportError, AttributeError, TypeError):
        pass  # numba internals changed: compile per process, still correct
    return disp
