"""The computed-torque controller (firmware/ctc.py) on the CTC peer study's arm (arms/ctc3dof.toml): the IQ
step against an exact integer oracle, the closed loop against the linear error dynamics it promises with the
perfect model, its refusals, and the C twin bit for bit over a whole closed-loop run and through faults and
clears (plain and under UBSan)."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import arith, ctc, isr, make_firmware
from firmware import qformats as Q
from firmware.kernel import closure_kernel
from hil.loop import simulate
from hil.system import load_system

ROOT = Path(__file__).resolve().parents[2]
CTC = load_system(ROOT / "arms" / "ctc3dof.toml")
N = 3
I32_MIN, I32_MAX = -(2**31), 2**31 - 1


def _sat(x: int) -> int:
    return min(max(x, I32_MIN), I32_MAX)


def _rsmpy(a: int, b: int, q: int) -> int:
    return _sat((a * b + (1 << (q - 1))) >> q)


def _to_f32(a: int, q: int) -> np.float32:
    return np.float32(a) * np.float32(2.0**-q)  # exact power-of-two scaling of the rounded int


def _from_f32(x: np.float32, q: int) -> int:
    y = np.float32(x) * np.float32(2.0**q)
    return 0 if y != y else _sat(int(y)) if abs(y) < 2**31 else (I32_MAX if y > 0 else I32_MIN)


def _step(A):
    return closure_kernel(ctc.make_ctc_step(A, CTC.task))


STEP_IQ = _step(arith.IQ)
_ANGLE = st.floats(-3.2, 3.2)


@settings(max_examples=200, deadline=None)
@given(q0=st.lists(_ANGLE, min_size=N, max_size=N), q1=st.lists(_ANGLE, min_size=N, max_size=N),
       qd_ref=st.lists(_ANGLE, min_size=3 * N, max_size=3 * N),
       kp=st.lists(st.floats(0.0, 100.0), min_size=N, max_size=N),
       kd=st.lists(st.floats(0.0, 100.0), min_size=N, max_size=N), fc=st.floats(1.0, 500.0))
def test_iq_step_is_the_integer_law_through_the_model_hook(q0, q1, qd_ref, kp, kd, fc) -> None:
    """Two calls (the first primes the rate estimator): every Q shift, rounding and saturation of the IQ law
    as Python integers, the model hook on their float32 conversions, the torque back to Q20."""
    A = arith.IQ
    gains_si = np.ravel(np.column_stack([kp, kd]))
    g = ctc.SPEC.encode_gains(gains_si, A, fc_hz=fc)
    ref = np.zeros(5 * N, np.int32)
    ref[0:N] = A.encode(qd_ref[:N], Q.Q_ANGLE)
    ref[N:2 * N] = A.encode(qd_ref[N:2 * N], Q.Q_RATE)
    ref[2 * N:3 * N] = A.encode(np.array(qd_ref[2 * N:]) * 10.0, Q.Q_ACC)
    cs = np.zeros(ctc.SPEC.n_state, np.int32)
    out = np.zeros(N, np.int32)
    m0, m1 = A.encode(q0, Q.Q_ANGLE), A.encode(q1, Q.Q_ANGLE)
    STEP_IQ(cs, g, ref, m0, out)
    STEP_IQ(cs, g, ref, m1, out)

    hook = CTC.task.hook("inverse_dynamics")
    qf, qdf, vf = (np.zeros(N, np.float32) for _ in range(3))
    for j in range(N):
        gj = g[j * ctc.NGJ:(j + 1) * ctc.NGJ].astype(int)
        qm = int(m1[j])
        rate = _sat(_rsmpy(0, gj[ctc.G_FA], Q.Q_COEF)
                    + _rsmpy(_sat(qm - int(m0[j])), gj[ctc.G_FB], Q.Q_ERR + Q.Q_GAIN - Q.Q_RATE))
        e = _sat(int(ref[j]) - qm)
        e_dot = _sat(int(ref[N + j]) - rate)
        v = _sat(_sat(int(ref[2 * N + j]) + _rsmpy(e_dot, gj[ctc.G_KD], ctc.SH_D)) + _rsmpy(e, gj[ctc.G_KP],
                                                                                          ctc.SH_P))
        assert cs[j * ctc.NPJ + ctc.X_QD] == rate and cs[j * ctc.NPJ + ctc.X_QPREV] == qm
        qf[j], qdf[j], vf[j] = _to_f32(qm, Q.Q_ANGLE), _to_f32(rate, Q.Q_RATE), _to_f32(v, Q.Q_ACC)
    tau = np.zeros(N, np.float32)
    hook(CTC.task.data, qf, qdf, vf, tau)
    assert list(out) == [_from_f32(t, Q.Q_VOLT) for t in tau]


def test_the_first_call_after_a_reset_takes_the_rate_as_zero() -> None:
    A = arith.F32
    step = _step(A)
    cs = np.zeros(ctc.SPEC.n_state, np.float32)
    out = np.zeros(N, np.float32)
    step(cs, ctc.SPEC.encode_gains(ctc.SPEC.default_gains, A), np.zeros(5 * N, np.float32),
         np.full(N, 0.5, np.float32), out)
    assert list(cs[ctc.X_QD::ctc.NPJ]) == [0.0] * N and list(cs[ctc.X_PRIMED::ctc.NPJ]) == [1.0] * N


@pytest.mark.parametrize("arith_name", ["float", "fixed"])
def test_closed_loop_follows_the_linear_error_dynamics(arith_name) -> None:
    """With the perfect model each joint's error obeys e'' + kd e' + kp e = 0: the 180 deg base turn at
    5 s against its closed form, to 1 % of the step (the difference: the rate estimate's 50 Hz low pass,
    the ZOH of the torque, its duty steps); the torques stay below the joints' efforts."""
    fw = CTC.firmware("ctc", arith_name)
    kp, kd = 14.87, 9.802
    tr = simulate(fw, fw.default_gains, CTC.arm, seconds=10.0)
    assert tr.stop_reason == "completed"
    t = np.arange(0, 5000) * 1e-3
    lam = np.roots([1.0, kd, kp])
    e0 = np.pi - tr.q_true[5000, 0]
    c2 = -lam[0] * e0 / (lam[1] - lam[0])  # e(0) = e0, e'(0) = 0
    e_lin = np.real((e0 - c2) * np.exp(lam[0] * t) + c2 * np.exp(lam[1] * t))
    e_sim = tr.q_des[5000:10000, 0] - tr.q_true[5000:10000, 0]
    assert np.abs(e_sim - e_lin).max() < 0.01 * np.pi
    assert np.abs(e_sim[-1]) < 0.005
    effort = np.array([j.limits.effort for j in CTC.arm.joints])
    assert np.all(np.abs(tr.volts).max(axis=0) < effort)


def test_refusals() -> None:
    dh3 = load_system(ROOT / "arms" / "dh3dof.toml")
    with pytest.raises(ValueError, match=r"controller 'ctc' commands joint torques; board 'dh3dof' drives "
                                         r"joints \[1, 2, 3\] by motor voltage"):
        dh3.firmware("ctc", "fixed")
    planar = load_system(ROOT / "arms" / "planar3r.toml")  # torque-driven, its task carries no model
    with pytest.raises(ValueError, match=r"controller 'ctc' needs the task hooks \['inverse_dynamics'\]; "
                                         r"task 'planar3r-contour' has \['position_reference'\]"):
        make_firmware("ctc", "fixed", task=planar.task, board=planar.board,
                      gains={"kp": [10.0] * 3, "kd": [5.0] * 3})
    with pytest.raises(ValueError, match="needs a task with the hook 'inverse_dynamics'"):
        ctc.make_ctc_step(arith.F32)
    with pytest.raises(ValueError, match="gain kp1 = 101.0 is outside the allowed range"):
        CTC.firmware("ctc", "float").encode_gains([101.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    # the PID needs one full scale for its limits: refused on this board (4, 4, 2 N m)
    with pytest.raises(ValueError, match="joints with different full scales"):
        make_firmware("pid", "fixed", task=CTC.task, board=CTC.board, feedforward=False,
                      gains={"kp": [1.0] * 3, "ki": [0.0] * 3, "kd": [0.1] * 3})


@pytest.mark.parametrize("arith_name", ["fixed", "float"])
def test_c_twin_bit_exact_over_a_closed_loop_run(clib_for, isr_traces, arith_name) -> None:
    """The counts the plant produced in a whole 22 s closed-loop run, fed to the Python and the C ISR: every
    period's PWM and debug words equal, and equal to what the closed loop commanded."""
    fw = CTC.firmware("ctc", arith_name)
    tr = isr_traces.closed_loop_replay(clib_for(fw), fw, fw.default_gains, CTC.arm, CTC.task.seconds)
    assert len(tr.t) == CTC.task.n_ticks  # the whole task


@pytest.mark.parametrize("arith_name", ["fixed", "float"])
def test_c_twin_bit_exact_through_faults_and_clears(clib_for, isr_traces, arith_name) -> None:
    fw = CTC.firmware("ctc", arith_name)
    lib = clib_for(fw)
    lo, hi = fw.gain_bounds
    gains = fw.encode_gains(np.clip(fw.default_gains * np.linspace(1.3, 0.7, 6), lo, hi))
    qposcnt, rx = isr_traces.count_trace(fw, seed=11, n_ticks=8000, outage_at=3000, range_at=6000)
    rx[[3100, 6100]] = 1
    clears = (3025, 3100, 6002, 6100)  # refused (no sample), accepted, refused (out of range), accepted
    py = isr_traces.python_trace(fw, gains, qposcnt, rx, clear_at=clears)
    isr_traces.assert_same_runs(py, isr_traces.c_trace(lib, fw, "ctc", gains, qposcnt, rx, clear_at=clears))
    s, _, pwm, dbg = py
    fault = dbg[:, fw.layout.dbg.index("fault_flags")]
    assert fault[3050] == isr.FAULT_WATCHDOG and fault[6050] == isr.FAULT_RANGE and fault[-1] == 0
    assert s[isr.SYS_CLEAR_REFUSED] == 2 and all(np.any(pwm[:, 2 * j] > 0) for j in range(N))
    v = np.abs(dbg[:, fw.layout.dbg.index("v1"):fw.layout.dbg.index("v1") + N]).max(axis=0)
    assert np.all(v == np.array(fw.io.v_limit, np.float32))  # the random walk drives every joint to its limit
