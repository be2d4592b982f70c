"""Bit-exactness of firmware/c against the Python firmware: constants, model, trajectory, eQEP/ePWM, PID, ISR.

Zero LSB difference for IQ values, identical float32 bit patterns, on hypothesis inputs and on a 28 s input
trace generated deterministically (random-walk encoder counts, dropped samples, a watchdog fault, a clear).
"""

import re

import numpy as np
import pytest
from fwhelpers import CLEAR_AT, make_ref, make_trace, run_c_trace, run_python_trace
from hypothesis import given
from hypothesis import strategies as st

from firmware import (
    arith,
    cbuild,
    isr,
    make_firmware,
    model,
    peripherals,
    pid,
    qformats,
    trajectory,
)
from firmware.cbuild import ptr
from firmware.kernel import kernel

C = cbuild.C_DIR


def _defines(header: str) -> dict[str, str]:
    return dict(re.findall(r"^#define (\w+) (\S+)", (C / header).read_text(), re.M))


@pytest.mark.parametrize(("header", "module"), [("model.h", model), ("isr.h", isr), ("qformats.h", qformats)])
def test_c_index_constants_match_python(header, module) -> None:
    """Hand-written C headers state Python constants (the controllers' layouts are generated: test_spec)."""
    defs = _defines(header)
    assert defs
    for name, val in defs.items():
        if name.startswith("DSPTWIN"):
            continue
        assert float(val) == float(getattr(module, name)), name


def test_c_peripheral_constants_match_python(clib_plain) -> None:
    out = np.zeros(8, np.int64)
    clib_plain.periph_constants(ptr(out))
    P = peripherals
    assert list(out) == [P.K_COUNT[0], P.S_COUNT[0], P.K_COUNT[1], P.S_COUNT[1], *P.COUNT_LIMIT, P.TBPRD,
                         P.K_PWM_Q16]
    f = np.zeros(3, np.float32)
    clib_plain.periph_constants_f32(ptr(f))
    assert f.tobytes() == np.array([*P.RPC_F32, P.K_PWM_F32], np.float32).tobytes()


def test_trajectory_bit_exact_over_the_whole_task(clib) -> None:
    out = np.zeros(6, np.float32)
    for k in range(-2, trajectory.N_TICKS + 500, 7):
        clib.traj_reference(ptr(model.MODEL), k, ptr(out))
        assert np.array(trajectory.reference(model.MODEL, k), np.float32).tobytes() == out.tobytes(), k


F32 = st.floats(-4.0, 4.0, width=32)


@given(q1=F32, q2=F32, qd1=F32, qd2=F32, qdd1=F32, qdd2=F32)
def test_feedforward_bit_exact(clib, q1, q2, qd1, qd2, qdd1, qdd2) -> None:
    args = [np.float32(v) for v in (q1, q2, qd1, qd2, qdd1, qdd2)]
    out = np.zeros(4, np.float32)
    clib.model_feedforward(ptr(model.MODEL), *args, ptr(out))
    assert np.array(model.feedforward(model.MODEL, *args), np.float32).tobytes() == out.tobytes()


COUNT = st.one_of(st.integers(0, 2**32 - 1), st.sampled_from([0, 1, 2**31 - 1, 2**31, 2**32 - 1]),
                  st.integers(-1300000, 1300000).map(lambda c: c % 2**32))


@given(c=COUNT, j=st.integers(0, 1))
def test_eqep_bit_exact(clib, c, j) -> None:
    counts = peripherals.qposcnt_to_counts(np.int64(c))
    assert counts == clib.qep_counts(c)
    assert bool(peripherals.counts_in_range(j, counts)) == bool(clib.qep_in_range(j, counts))
    if peripherals.counts_in_range(j, counts):
        assert peripherals.make_counts_to_angle(arith.IQ)(j, counts) == clib.qep_angle_iq(j, counts)
    f_py = np.float32(peripherals.make_counts_to_angle(arith.F32)(j, counts))
    assert f_py.tobytes() == np.float32(clib.qep_angle_f32(j, counts)).tobytes()


@given(v=st.integers(-(24 << 20), 24 << 20), vf=st.floats(-24.0, 24.0, width=32))
def test_epwm_bit_exact(clib, v, vf) -> None:
    c, d = np.zeros(1, np.int64), np.zeros(1, np.int64)
    clib.pwm_from_volts_iq(v, ptr(c), ptr(d))
    assert peripherals.make_volts_to_pwm(arith.IQ)(np.int64(v)) == (c[0], d[0])
    clib.pwm_from_volts_f32(np.float32(vf), ptr(c), ptr(d))
    assert peripherals.make_volts_to_pwm(arith.F32)(np.float32(vf)) == (c[0], d[0])


def _pid_inputs(A, draw_vals):
    ref, qm, ff = draw_vals
    return make_ref(A, ref, ff=ff), A.encode(qm, qformats.Q_ANGLE)


_PID_STEPS = {A.name: kernel(pid.make_pid_step(A)) for A in (arith.IQ, arith.F32)}
ANG = st.floats(-2 * np.pi, 2 * np.pi)
GAINS = st.tuples(*[st.floats(float(lo), float(hi))
                    for lo, hi in zip(pid.SPEC.gain_lo, pid.SPEC.gain_hi, strict=True)])


@pytest.mark.parametrize("A", [arith.IQ, arith.F32], ids=["fixed", "float"])
@given(gains=GAINS, fc=st.floats(1.0, 500.0), feedforward=st.booleans(),
       seq=st.lists(st.tuples(st.tuples(ANG, ANG), st.tuples(ANG, ANG), st.tuples(st.floats(-30, 30),
                                                                                  st.floats(-30, 30))),
                    min_size=1, max_size=12))
def test_pid_step_bit_exact(clib, A, gains, fc, feedforward, seq) -> None:
    py_step = _PID_STEPS[A.name]
    g = pid.encode_gains(np.array(gains), A, fc_hz=fc, feedforward=feedforward)
    cs_py = np.zeros(pid.SPEC.n_state, A.dtype)
    cs_c = cs_py.copy()
    sfx = "iq" if A.fixed else "f32"
    for vals in seq:
        r, qm = _pid_inputs(A, vals)
        out_py, out_c = np.zeros(2, A.dtype), np.zeros(2, A.dtype)
        py_step(cs_py, g, r, qm, out_py)
        getattr(clib, f"pid_run_{sfx}")(ptr(cs_c), ptr(g), ptr(r), ptr(qm), ptr(out_c))
        assert out_py.tobytes() == out_c.tobytes()
        assert cs_py.tobytes() == cs_c.tobytes()


@pytest.mark.parametrize("feedforward", [True, False], ids=["ff-on", "ff-off"])
@pytest.mark.parametrize("arith_name", ["fixed", "float"])
def test_isr_bit_exact_on_28s_trace(clib, arith_name, feedforward) -> None:
    fw = make_firmware("pid", arith_name, feedforward=feedforward)
    g = fw.encode_gains(fw.default_gains)
    c1, c2, rx = make_trace()
    clears = tuple(sorted((*CLEAR_AT, 10025, 20002)))  # + two refused: in the outage, out of range
    py = run_python_trace(fw, g, c1, c2, rx, clear_at=clears)
    c = run_c_trace(clib, fw, "pid", g, c1, c2, rx, clear_at=clears)
    for a, b in zip(py, c, strict=True):
        assert a.tobytes() == b.tobytes()
    faults = py[3][:, 6]
    assert faults[10050] == isr.FAULT_WATCHDOG and faults[20050] == isr.FAULT_RANGE and faults[-1] == 0
    assert py[0][isr.SYS_CLEAR_REFUSED] == 2 and np.all(py[2][10025:10100, :isr.PWM_DRIVE] == 0)
    assert np.all(py[2][10025:10100, isr.PWM_DRIVE] == isr.DRIVE_BRAKE)  # the safe state brakes
    assert np.any(py[2][:, 0] > 0) and np.any(py[2][:, 0] == 0)  # the trace drives the PWM, not just zeros
