"""The position-domain PID (firmware/pdc.py) and its C twin (firmware/c/pdc_impl.h) on the planar 3R arm's
contour tasks: the C ISR built for arms/planar3r.toml is the Python ISR bit for bit over a whole task and
beyond (IQ and float32, faults and clears), the contour task and its hook too; the law's parts: the bumpless
start, the master-rate regularisation, the integral over the master's position; refusals."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import arith, isr, pdc
from firmware import qformats as Q
from firmware.cbuild import ptr
from firmware.contour import C_HOLD
from firmware.kernel import closure_kernel
from firmware.registry import make_firmware
from firmware.tasks import make_task
from hil.system import load_system

ROOT = Path(__file__).resolve().parents[2]
ARM = ROOT / "arms" / "planar3r.toml"
CIRCLE = {"contour": "circle", "center": [0.0, 0.0], "radius": 0.6, "phi": math.pi / 3, "seconds": 8.0,
          "links": [0.5, 0.5, 0.3]}
SYSTEMS = {"line": load_system(ARM), "circle": load_system(ARM, CIRCLE)}


@pytest.mark.parametrize("contour", list(SYSTEMS))
def test_contour_task_and_hook_bit_exact(clib_for, contour) -> None:
    fw = SYSTEMS[contour].firmware("pdc", "float")
    lib = clib_for(fw)
    task = fw.task
    data = np.ascontiguousarray(task.data)
    r_py, r_c = np.zeros(15, np.float32), np.zeros(15, np.float32)
    for k in range(-2, task.n_ticks + 50, 1 if contour == "line" else 3):
        task.reference(task.data, k, r_py)
        lib.task_contour_reference(ptr(data), k, 3, ptr(r_c))
        assert r_py[:9].tobytes() == r_c[:9].tobytes(), k
    hook = task.hook("position_reference")
    o_py, o_c = np.zeros(4, np.float32), np.zeros(4, np.float32)
    for qm in np.linspace(task.home[0] - 0.5, task.home[0] + 7.0, 2001, dtype=np.float32):
        hook(task.data, qm, o_py)
        lib.task_contour_position_reference(ptr(data), qm, ptr(o_c))
        assert o_py.tobytes() == o_c.tobytes(), qm


CASES = [("line", "fixed"), ("line", "float"), ("circle", "fixed"), ("circle", "float")]


@pytest.mark.parametrize(("contour", "arith_name"), CASES, ids=["-".join(c) for c in CASES])
def test_isr_with_pdc_bit_exact_over_the_whole_task(clib_for, isr_traces, contour, arith_name) -> None:
    """The whole task and 300 ticks beyond, through a watchdog outage, a range fault and fault clears, with
    the gains of the published DE-ISE line set and the option defaults: the C ISR is the Python ISR."""
    fw = SYSTEMS[contour].firmware("pdc", arith_name, rate_ticks=4.0 if arith_name == "fixed" else 1.0)
    lib = clib_for(fw)
    gains = fw.encode_gains(np.array([100.0, 100.0, 100.0, 4885.0, 10000.0, 10000.0, 155.0, 385.0, 9783.0]))
    qposcnt, rx = isr_traces.count_trace(fw, seed=5, n_ticks=fw.task.n_ticks + 300, outage_at=200,
                                         range_at=500)
    rx[[300, 600]] = 1
    clears = (225, 300, 502, 600)
    py = isr_traces.python_trace(fw, gains, qposcnt, rx, clear_at=clears)
    c = isr_traces.c_trace(lib, fw, "pdc", gains, qposcnt, rx, clear_at=clears)
    isr_traces.assert_same_runs(py, c)
    fault = py[3][:, fw.layout.dbg.index("fault_flags")]
    assert fault[250] == isr.FAULT_WATCHDOG and fault[550] == isr.FAULT_RANGE and fault[-1] == 0
    v = py[3][:, fw.layout.dbg.index("v1"):fw.layout.dbg.index("v1") + 3]
    assert np.all(np.abs(v) <= 15.0) and np.all(np.any(v != 0, axis=0))


def _step(contour: str, A, **options):
    fw = SYSTEMS[contour].firmware("pdc", A.name, **options)
    step = closure_kernel(pdc.make_pdc_step(A, v_limit=15.0, task=fw.task))
    return fw, step


def _run(fw, step, A, gains_si, q_rows, ref_rows):
    """Outputs (N m) of the step over rows of measured angles and (q_d, qd_d) references."""
    cs = np.zeros(fw.n_ctrl, A.dtype)
    g = fw.encode_gains(np.asarray(gains_si, float))
    outs = []
    for q, (qd_ref, qdd_ref) in zip(q_rows, ref_rows, strict=True):
        ref = np.zeros(15, A.dtype)
        ref[0:3] = A.encode(qd_ref, Q.Q_ANGLE)
        ref[3:6] = A.encode(qdd_ref, Q.Q_RATE)
        out = np.zeros(3, A.dtype)
        step(cs, g, ref, A.encode(q, Q.Q_ANGLE), out)
        outs.append(A.decode(out, Q.Q_VOLT))
    return np.array(outs), cs


def _gains(kp, kd, ki):
    return [v for j in range(3) for v in (kp[j], kd[j], ki[j])]


@pytest.mark.parametrize("A", [arith.IQ, arith.F32], ids=["fixed", "float"])
@pytest.mark.parametrize("bumpless", [True, False])
def test_bumpless_start_holds_the_arm_at_home(A, bumpless) -> None:
    """At rest on the home pose with kd = 0 the torques are the task's holding torques G(q0) (bumpless) or 0,
    and stay so while nothing moves; ki = 0 on a joint leaves its integrator off (no pre-load)."""
    fw, step = _step("line", A, bumpless=bumpless)
    home = list(fw.task.home)
    hold = A.decode(A.encode(fw.task.data[C_HOLD:C_HOLD + 3], Q.Q_VOLT), Q.Q_VOLT)
    n = 30
    out, _ = _run(fw, step, A, _gains([500.0] * 3, [0.0] * 3, [300.0, 300.0, 0.0]), [home] * n,
                  [(home, [0.0] * 3)] * n)
    want = np.array([hold[0], hold[1], 0.0]) if bumpless else np.zeros(3)
    lsb = 2.0**-Q.Q_VOLT if A.fixed else 1e-5
    # the table's q_d at home differs from the float32 home pose by its rounding (an ulp, 2.4e-7 rad, at q2)
    assert np.max(np.abs(out - want)) < 500.0 * 5e-7 + 2 * lsb


@pytest.mark.parametrize("A", [arith.IQ, arith.F32], ids=["fixed", "float"])
def test_regularised_master_rate_in_the_slaves_derivative(A) -> None:
    """Master at rest, slave 2 moving by delta per period: e'_2 = q'_2d - delta M / (epsilon M dt), so the
    slave's torque is kd (q'_2d - delta / (epsilon dt)); over one period (M = 1) and ten."""
    for m in (1, 10):
        eps = 0.5
        fw, step = _step("line", A, epsilon=eps, rate_ticks=float(m), bumpless=False)
        home = np.array(fw.task.home)
        delta = 1e-5
        rows = [home + np.array([0.0, delta * k, 0.0]) for k in range(m + 3)]
        kd = 2.0
        out, _ = _run(fw, step, A, _gains([0.0] * 3, [0.0, kd, 0.0], [0.0] * 3), rows,
                      [(list(home), [0.0] * 3)] * len(rows))
        hook = np.zeros(4, np.float32)
        fw.task.hook("position_reference")(fw.task.data, np.float32(home[0]), hook)
        want = kd * (hook[2] - m * delta / (eps * m * 1e-3))
        assert abs(out[-1, 1] - want) < 2e-3 * abs(want), (m, out[-1, 1], want)
        assert out[0, 1] == pytest.approx(kd * hook[2], abs=1e-4)  # the first call: zero rates


@pytest.mark.parametrize("A", [arith.IQ, arith.F32], ids=["fixed", "float"])
def test_slave_integral_is_over_the_master_position(A) -> None:
    """A constant slave error: its integrator does not move while the master stands still and grows by
    ki e dq1 per period while the master moves by dq1 (the integral over master position)."""
    fw, step = _step("line", A, bumpless=False)
    home = np.array(fw.task.home)
    ki, e = 2000.0, 0.01
    rows = [home - np.array([0.0, e, 0.0])] * 5
    dq1 = 2e-4
    rows += [home + np.array([dq1 * k, -e, 0.0]) for k in range(1, 6)]
    hook = np.zeros(4, np.float32)
    want = []
    for r in rows:
        fw.task.hook("position_reference")(fw.task.data, np.float32(r[0]), hook)
        want.append(hook[0] - r[1])
    _, cs = _run(fw, step, A, _gains([0.0] * 3, [0.0] * 3, [0.0, ki, 0.0]), rows[:5],
                 [(list(home), [0.0] * 3)] * 5)
    assert A.decode(cs[pdc.NPJ + pdc.X_I: pdc.NPJ + pdc.X_I + 1], Q.Q_VOLT)[0] == 0.0
    g = fw.encode_gains(np.array(_gains([0.0] * 3, [0.0] * 3, [0.0, ki, 0.0])))
    integ = []
    cs = np.zeros(fw.n_ctrl, A.dtype)
    for r in rows:
        ref = np.zeros(15, A.dtype)
        ref[0:3] = A.encode(list(home), Q.Q_ANGLE)
        step(cs, g, ref, A.encode(list(r), Q.Q_ANGLE), np.zeros(3, A.dtype))
        integ.append(A.decode(cs[pdc.NPJ + pdc.X_I:pdc.NPJ + pdc.X_I + 1], Q.Q_VOLT)[0])
    expect = np.cumsum([0.0] * 5 + [ki * want[k] * dq1 for k in range(5, 10)])
    assert np.allclose(integ, expect, rtol=1e-3, atol=1e-5)
    assert np.all(np.diff(integ[5:]) > 0)


@given(qm=st.floats(-3.0, 6.5, width=32))
@settings(max_examples=200, deadline=None)
def test_position_hook_bit_exact_on_any_master_angle(clib_plain_for_circle, qm) -> None:
    lib, task = clib_plain_for_circle
    o_py, o_c = np.zeros(4, np.float32), np.zeros(4, np.float32)
    task.hook("position_reference")(task.data, np.float32(qm), o_py)
    lib.task_contour_position_reference(ptr(np.ascontiguousarray(task.data)), np.float32(qm), ptr(o_c))
    assert o_py.tobytes() == o_c.tobytes()


@pytest.fixture(scope="module")
def clib_plain_for_circle():
    from firmware import cbuild

    fw = SYSTEMS["circle"].firmware("pdc", "float")
    return cbuild.load_for(fw), fw.task


@pytest.mark.parametrize(("options", "message"), [
    ({"rate_ticks": 0.0}, "rate_ticks = 0.0"), ({"rate_ticks": 2.5}, "rate_ticks = 2.5"),
    ({"rate_ticks": 11.0}, "rate_ticks = 11.0"), ({"epsilon": 0.0}, "epsilon = 0.0"),
    ({"bumpless": 1}, "bumpless = 1"),
])
def test_bad_options_are_refused(options, message) -> None:
    with pytest.raises(ValueError, match=message):
        SYSTEMS["line"].firmware("pdc", "fixed", **options)


def test_a_task_without_the_hook_is_refused() -> None:
    planar = load_system(ROOT / "arms" / "planar3r.toml")
    quintic = make_task("joint-quintic", {"home": list(planar.task.home), "goal": list(planar.task.home),
                                          "seconds": 1.0})
    with pytest.raises(ValueError, match=r"needs the task hooks \['position_reference'\]"):
        make_firmware("pdc", "fixed", task=quintic, board=planar.board)
    dh3 = load_system(ROOT / "arms" / "dh3dof.toml")  # torques are not volts: refused on motor drives
    with pytest.raises(ValueError, match="controller 'pdc' commands joint torques; board 'dh3dof' drives"):
        make_firmware("pdc", "fixed", task=dh3.task, board=dh3.board)


def test_gains_outside_the_published_box_are_refused() -> None:
    fw = SYSTEMS["line"].firmware("pdc", "fixed")
    assert fw.gain_names == ("kp1", "kd1", "ki1", "kp2", "kd2", "ki2", "kp3", "kd3", "ki3")
    assert list(fw.gain_bounds[0]) == [0.0] * 9 and list(fw.gain_bounds[1]) == [1e4] * 9
    with pytest.raises(ValueError, match=r"gain kd2 = 10001.0 is outside the allowed range \[0.0, 10000.0\]"):
        fw.encode_gains(np.array([1.0, 1.0, 1.0, 1.0, 10001.0, 1.0, 1.0, 1.0, 1.0]))
