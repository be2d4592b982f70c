"""Fixtures of the firmware tests: the C library built by cbuild (plain and with UBSan, for the study's board
or another firmware's), and the ISR trace runners of the C-exactness tests (``isr_traces``): an eQEP input
trace for any board and task, run through the Python ISR and through the C ``isr_run_trace_*``."""

from types import SimpleNamespace

import numpy as np
import pytest

from firmware import cbuild, isr
from firmware.cbuild import ptr


@pytest.fixture(scope="session", params=[False, True], ids=["gcc", "gcc-ubsan"])
def clib(request):
    """The firmware C library, built with and without -fsanitize=undefined."""
    return cbuild.load(sanitize=request.param)


@pytest.fixture(scope="session")
def clib_plain():
    """The firmware C library without sanitizer."""
    return cbuild.load(sanitize=False)


@pytest.fixture(scope="session", params=[False, True], ids=["gcc", "gcc-ubsan"])
def clib_for(request):
    """``clib_for(fw)``: the firmware C library built for the board and task of firmware ``fw``
    (:func:`firmware.cbuild.load_for`), with and without -fsanitize=undefined."""
    return lambda fw: cbuild.load_for(fw, sanitize=request.param)


def count_trace(fw, seed: int = 2024, n_ticks: int | None = None, outage_at: int = 10000,
                range_at: int = 20000):
    """Deterministic eQEP input trace of ``fw``'s board and task: per joint the counts of the task's
    reference angle (from the board's home) plus a random walk, 1 % dropped samples, a 30-period outage at
    ``outage_at`` (watchdog fault) and the last joint beyond its angle limit for 5 periods at ``range_at``.

    Returns ``(qposcnt int64[n_ticks, n], rx_ok int32[n_ticks])``. For the study's 2-DOF board and task over
    28 s it is the trace of ``fwhelpers.make_trace`` (the same draws).
    """
    n_ticks = fw.task.n_ticks if n_ticks is None else n_ticks
    n = fw.n_joints
    rng = np.random.default_rng(seed)
    r = np.zeros(5 * n, np.float32)
    ref = np.zeros((n_ticks, n))
    for k in range(n_ticks):
        fw.task.reference(fw.task.data, k, r)
        ref[k] = r[:n]
    rpc = np.array(fw.io.rad_per_count)
    walk = np.cumsum(rng.integers(-3, 4, (n_ticks, n)), 0)
    counts = np.round((ref - np.array(fw.io.board.home)) / rpc) + walk
    counts = counts.astype(np.int64)
    counts[range_at:range_at + 5, n - 1] = 10**7  # beyond the angle limit
    rx = rng.random(n_ticks) > 0.01
    rx[outage_at:outage_at + 30] = False
    return counts % 2**32, rx.astype(np.int32)


def python_trace(fw, gains, qposcnt, rx, clear_at=()):
    """The Python ISR over the trace: final (sys state, ctrl state), per-period PWM and debug words."""
    s, cs = fw.new_state()
    pwm, dbg = fw.new_outputs()
    n = len(rx)
    pwm_all, dbg_all = np.zeros((n, len(pwm)), np.int64), np.zeros((n, len(dbg)), np.float32)
    for k in range(n):
        if k in clear_at:
            isr.request_fault_clear(s)
        fw.isr(s, cs, gains, np.ascontiguousarray(qposcnt[k], np.int64), bool(rx[k]), pwm, dbg)
        pwm_all[k], dbg_all[k] = pwm, dbg
    return s, cs, pwm_all, dbg_all


def c_trace(lib, fw, ctrl, gains, qposcnt, rx, clear_at=()):
    """The C ISR (``isr_run_trace_*`` with the ``{ctrl}_run_*`` step, on ``fw``'s task data) over the trace
    (``qposcnt`` n_ticks x N, row-major), in pieces between the clear requests; the same outputs."""
    s, cs = fw.new_state()
    pwm, dbg = fw.new_outputs()
    n = len(rx)
    pwm_all, dbg_all = np.zeros((n, len(pwm)), np.int64), np.zeros((n, len(dbg)), np.float32)
    sfx = "iq" if fw.arith == "fixed" else "f32"
    run = getattr(lib, f"isr_run_trace_{sfx}")
    step = cbuild.fn_ptr(lib, f"{ctrl}_run_{sfx}")
    data = np.ascontiguousarray(fw.task.data, np.float32)
    qposcnt = np.ascontiguousarray(qposcnt, np.int64)
    rx = np.ascontiguousarray(rx, np.int32)
    assert qposcnt.shape == (n, fw.n_joints)
    bounds = [0, *sorted(c for c in clear_at if 0 < c < n), n]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        if a in clear_at:
            isr.request_fault_clear(s)
        run(ptr(s), ptr(cs), fw.n_ctrl, ptr(gains), b - a, ptr(qposcnt[a:]), ptr(rx[a:]), ptr(pwm_all[a:]),
            ptr(dbg_all[a:]), step, ptr(data))
    return s, cs, pwm_all, dbg_all


def assert_same_runs(py, c) -> None:
    """The Python and the C run are the same bits: final states, every period's PWM and debug words."""
    for what, a, b in zip(("sys_state", "ctrl_state", "pwm", "dbg"), py, c, strict=True):
        assert a.dtype == b.dtype and a.shape == b.shape, what
        if a.tobytes() != b.tobytes():
            bad = a.view(np.uint8).reshape(len(a), -1) != b.view(np.uint8).reshape(len(b), -1)
            rows = np.flatnonzero(np.any(bad, axis=1))
            raise AssertionError(f"{what} differs (first periods / entries {list(rows[:5])})")


def closed_loop_replay(lib, fw, gains_si, plant, seconds: float):
    """The counts the plant produced in a closed-loop run of ``fw`` (``hil.loop.simulate``), fed to the
    Python and the C ISR: every period's outputs the same bits, and the Python ISR's voltages those the
    closed loop commanded. Returns the closed loop's trace."""
    from hil.loop import simulate

    tr = simulate(fw, gains_si, plant, seconds=seconds)
    assert tr.stop_reason == "completed"
    gains = fw.encode_gains(gains_si)
    qposcnt = tr.counts.astype(np.int64) % 2**32
    rx = np.ones(len(tr.t), np.int32)
    py = python_trace(fw, gains, qposcnt, rx)
    v1 = fw.layout.dbg.index("v1")
    assert py[3][:, v1:v1 + fw.n_joints].tobytes() == tr.volts.astype(np.float32).tobytes()
    assert_same_runs(py, c_trace(lib, fw, fw.controller, gains, qposcnt, rx))
    return tr


@pytest.fixture(scope="session")
def isr_traces():
    """The trace helpers: ``count_trace``, ``python_trace``, ``c_trace``, ``assert_same_runs``,
    ``closed_loop_replay``."""
    return SimpleNamespace(count_trace=count_trace, python_trace=python_trace, c_trace=c_trace,
                           assert_same_runs=assert_same_runs, closed_loop_replay=closed_loop_replay)
