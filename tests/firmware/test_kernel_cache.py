"""The on-disk cache of factory-built kernels (:func:`firmware.kernel.closure_kernel`).

A closure kernel whose captures cannot be keyed compiles in every process (the CTC loop took 30 s per
process that way), so every kernel the loop reaches must have its cache, and a second process must load
the machine code the first one compiled.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numba.core.caching import NullCache
from numba.core.registry import CPUDispatcher

from firmware.kernel import _closure_digest, closure_kernel
from firmware.registry import BUILTIN_CONTROLLERS
from hil import loop
from hil.system import default_system, load_system

ROOT = Path(__file__).resolve().parents[2]


def _reachable(fn, out: list, seen: set[int]) -> list:
    """Every numba dispatcher ``fn`` reaches through its closure cells, ``fn`` included."""
    if id(fn) in seen:
        return out
    seen.add(id(fn))
    if isinstance(fn, CPUDispatcher):
        out.append(fn)
        fn = fn.py_func
    for cell in getattr(fn, "__closure__", None) or ():
        value = cell.cell_contents
        if isinstance(value, CPUDispatcher) or (callable(value) and hasattr(value, "__code__")):
            _reachable(value, out, seen)
    return out


def _systems():
    yield "prm2dof", default_system()
    for path in sorted((ROOT / "arms").glob("*.toml")):
        yield path.stem, load_system(path)


def test_every_kernel_the_loop_reaches_is_cached_on_disk() -> None:
    """Every built-in controller in both arithmetics, on every arm file that gives it gains: no kernel of
    its ISR, loop tick, single run or batch is left to compile per process."""
    uncached, built = [], 0
    for name, system in _systems():
        for controller in BUILTIN_CONTROLLERS:
            for arith in ("fixed", "float"):
                try:
                    fw = system.firmware(controller, arith)
                except ValueError:  # no starting gains for it in this arm file, or refused on its joints
                    continue
                built += 1
                plant = loop.loop_plant(system.arm, fw.io.board)
                run_one, run_batch = loop._make_run(fw.isr, plant.step, fw.n_joints)
                seen: set[int] = set()
                for d in _reachable(run_batch, [], seen) + _reachable(run_one, [], seen):
                    if isinstance(d._cache, NullCache):
                        uncached.append(f"{name} {controller} {arith}: {d.py_func.__qualname__}")
    assert built >= 20 and not uncached


def _digest(fn) -> str:
    h = hashlib.sha256()
    _closure_digest(fn, h, set())
    return h.hexdigest()


def _factory(reg):
    def fill(out):
        x = np.empty(1, reg)
        x[0] = 1
        out[0] = x[0]

    return fill


def test_a_captured_register_type_keys_the_entry_by_its_dtype() -> None:
    assert _digest(_factory(np.int64)) == _digest(_factory(np.int64))
    assert len({_digest(_factory(t)) for t in (np.int64, np.int32, np.float32, np.float64)}) == 4


def _table_factory(table):
    def first(out):
        out[0] = table.ravel()[0]

    return first


def test_a_captured_array_keys_the_entry_by_its_dtype_shape_and_values() -> None:
    """Numba freezes a captured array as a constant, shape included: the same bytes in another shape are
    another variant."""
    a = np.arange(4.0)
    keys = {_digest(_table_factory(x)) for x in (a, a.reshape(2, 2), a.reshape(1, 4), a.astype(np.float32),
                                                   a + 1.0)}
    assert len(keys) == 5 and _digest(_table_factory(a.copy())) == _digest(_table_factory(a))


MODULE = textwrap.dedent('''
    import numpy as np

    from firmware.kernel import closure_kernel


    def make(fixed):
        reg = np.int64 if fixed else np.float32

        def half(x, out):
            y = np.empty(1, reg)
            y[0] = x // 2 if fixed else x / 2
            out[0] = y[0]

        return closure_kernel(half)
''')

SCRIPT = textwrap.dedent('''
    import numpy as np

    import closure_demo

    out = np.zeros(2)
    closure_demo.make(True)(7, out[:1])
    closure_demo.make(False)(7.0, out[1:])
    print(*out)
''')


def test_a_second_process_loads_a_closure_kernel_that_captures_a_type(tmp_path: Path) -> None:
    """The first process compiles and saves both variants (int64 and float32 registers), the second loads
    them and computes the same."""
    (tmp_path / "closure_demo.py").write_text(MODULE)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT)]), "NUMBA_DEBUG_CACHE": "1"}
    first, second = (subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env, text=True,
                                    capture_output=True, check=True).stdout for _ in range(2))
    assert first.count("data saved") == 2 and "data loaded" not in first
    assert second.count("data loaded") == 2 and "data saved" not in second
    assert first.splitlines()[-1] == second.splitlines()[-1] == "3.0 3.5"


def test_a_capture_that_cannot_key_an_entry_is_compiled_per_process_with_a_warning() -> None:
    table = {"gain": 2.0}

    def scaled(x):
        return x * 2.0 if table else x

    with pytest.warns(RuntimeWarning, match=r"scaled: cannot key a cache entry on a captured dict; it is "
                                            r"compiled in every process"):
        kernel = closure_kernel(scaled)
    assert isinstance(kernel._cache, NullCache)
