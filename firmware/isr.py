"""The control ISR: one call = one 1 ms period, generic over the controller and the arithmetic.

Sequence per call: eQEP (QPOSCNT -> int32 counts -> joint angles) with the watchdog and range checks ->
on-chip trajectory reference at tick ``k`` and computed-torque feed-forward (both float32,
:mod:`firmware.trajectory`, :mod:`firmware.model`) and their finiteness check -> fault-clear request ->
conversion into the controller's arithmetic -> controller step -> output saturation and finiteness check ->
ePWM compare + direction.

Controller step signature (what a controller factory ``make_step(A)`` must return, e.g.
:func:`firmware.pid.make_pid_step`)::

    step(cs, gains, ref, qm, out) -> None

- ``cs``: the controller's own state, ``ctrl_state[N_ISR:]`` (``A.dtype``). Its reset/initial state is ALL
  ZEROS (the ISR zeroes it on a fault clear; use a "primed" flag that is 0 after reset if the first call
  must behave differently).
- ``gains``: the encoded gain array (``A.dtype``), from the controller's ``encode_gains``.
- ``ref``: ``ctrl_state[REF_Q1:REF_Q1 + N_REF]``, read-only: ``REF_Q1, REF_Q2`` desired joint angles (Q24),
  ``REF_QD1, REF_QD2`` rates (Q20), ``REF_QDD1, REF_QDD2`` accelerations (Q20), ``REF_FF1, REF_FF2``
  feed-forward voltages of eq. (6, 7) (Q20 V), ``REF_TAU1, REF_TAU2`` joint load torques of the nominal
  inverse dynamics on the desired motion (Q20 N m). Float32 in the float arithmetic.
  (``ref`` starts at index 0 of ``ctrl_state``, so ``ref[REF_*]`` is right.)
- ``qm``: ``ctrl_state[QM_Q1:QM_Q1 + 2]``: measured joint angles (Q24), as ``qm[0], qm[1]``.
- ``out``: ``ctrl_state[OUT_V1:OUT_V1 + 2]``: write the two motor voltages (Q20 V) to ``out[0], out[1]``; the
  ISR saturates them to +-24 V again and latches a fault if one is not finite. Numba does not check bounds:
  index the views only with 0 .. len - 1.

``sys_state`` (int64[N_SYS]): ``SYS_K`` tick, ``SYS_STATE`` (:data:`STATE_RUN` / :data:`STATE_FAULT`),
``SYS_FAULT`` latched fault bits (:data:`FAULT_WATCHDOG` = 1: no valid encoder sample for
:data:`WATCHDOG_TICKS` periods; :data:`FAULT_RANGE` = 2: a count beyond the angle limit;
:data:`FAULT_NONFINITE` = 4: a non-finite reference, feed-forward or controller output), ``SYS_MISS``
consecutive periods without a sample, ``SYS_OVERRUN`` (always 0: the twin has no timing model),
``SYS_CLEAR`` clear request for the next call, ``SYS_C1, SYS_C2`` last valid signed counts (held while
samples are missing), ``SYS_CLEAR_REFUSED`` clear requests refused since power-up, ``SYS_SAFE`` the driver
state of the safe state (a configuration register set at power-up by :func:`new_sys_state`:
:data:`hardware.driver.DRIVE_BRAKE` by default, or ``DRIVE_COAST``).

Outputs (their layouts: :data:`PWM`, :data:`DBG`). ``pwm_out`` (int64[:data:`N_PWM`]) = ``(cmp1, dir1,
cmp2, dir2, drive)``: the ePWM compare values,
the direction pins and the driver state lines (:mod:`hardware.driver`: ``DRIVE_ON`` while running, the
``SYS_SAFE`` state while latched). ``dbg`` (float32[:data:`N_DBG`]) = ``(q_des1, q_des2, q_meas1, q_meas2,
v1, v2, fault_flags, state)``.

Safe state. Latched, the ISR writes 0 V (cmp 0, dir 0) and puts the driver in ``SYS_SAFE``. Braking (both
low-side switches on) shorts the armatures, so the back-emf brakes each motor in proportion to its speed and
the arm, which moves in the vertical plane, sinks slowly instead of falling; coasting (bridge off) lets the
links fall freely under gravity.

Fault clear. The safe state holds until :func:`request_fault_clear`. The
next call consumes the request and applies it only if the inputs of that period are valid: an encoder
sample arrived (``rx_ok``), both counts are in range, and the reference and feed-forward are finite (no
fault of this period so far). Then the fault flags are reset, the controller state is zeroed and the
controller runs in that same call on the fresh sample (bumpless restart from the current tick). Otherwise
the request is refused: the state stays latched, the flags are kept, ``SYS_CLEAR_REFUSED`` counts it, and
the request is dropped, not kept pending, so that a clear cannot fire by itself later when the inputs come
back (as a drive's fault reset acts on the command, not on a remembered one); the operator sends a new one.
A request while running is consumed as a no-op (nothing to clear) and not counted.
"""

from __future__ import annotations

import numpy as np

from firmware import peripherals as P
from firmware import qformats as Q
from firmware.arith import Arith
from firmware.kernel import closure_kernel, kernel
from firmware.layout import Layout
from firmware.model import MODEL, feedforward
from firmware.trajectory import reference
from hardware.driver import DEFAULT_SAFE_STATE, DRIVE_BRAKE, DRIVE_COAST, DRIVE_ON, safe_drive

(REF_Q1, REF_Q2, REF_QD1, REF_QD2, REF_QDD1, REF_QDD2, REF_FF1, REF_FF2, REF_TAU1, REF_TAU2,
 QM_Q1, QM_Q2, OUT_V1, OUT_V2) = range(14)
N_REF = 10
N_ISR = 14
N_JOINTS = 2  # the joints this ISR serves (its eQEP, ePWM, reference and record layouts)

(SYS_K, SYS_STATE, SYS_FAULT, SYS_MISS, SYS_OVERRUN, SYS_CLEAR, SYS_C1, SYS_C2, SYS_CLEAR_REFUSED,
 SYS_SAFE) = range(10)
N_SYS = 10
STATE_RUN = 1
STATE_FAULT = 2
FAULT_WATCHDOG = 1
FAULT_RANGE = 2
FAULT_NONFINITE = 4
WATCHDOG_TICKS = 20
PWM = Layout("ISR pwm_out", ("cmp1", "dir1", "cmp2", "dir2", "drive"))
"""``pwm_out``: ePWM compare values, direction pins, driver state (:mod:`hardware.driver`)."""
DBG = Layout("ISR dbg", ("q_des1", "q_des2", "q_meas1", "q_meas2", "v1", "v2", "fault_flags", "state"))
"""``dbg``: desired and measured joint angles (rad), commanded voltages (V), fault flags, state (float32)."""
N_PWM = len(PWM)
PWM_CMP1, PWM_DIR1, PWM_CMP2, PWM_DIR2, PWM_DRIVE = (PWM.index(f) for f in PWM.fields)
N_DBG = len(DBG)
(DBG_Q_DES1, DBG_Q_DES2, DBG_Q_MEAS1, DBG_Q_MEAS2, DBG_V1, DBG_V2, DBG_FAULT, DBG_STATE) = (
    DBG.index(f) for f in DBG.fields)


def new_sys_state(safe_state: str = DEFAULT_SAFE_STATE) -> np.ndarray:
    """Power-up system state: tick 0, running, no fault, counts 0, the safe state's driver state.

    Parameters
    ----------
    safe_state : {"brake", "coast"}
        What the latched safe state does with the bridge (default brake: see the module docstring).
    """
    s = np.zeros(N_SYS, dtype=np.int64)
    s[SYS_STATE] = STATE_RUN
    s[SYS_SAFE] = safe_drive(safe_state)
    return s


def request_fault_clear(sys_state: np.ndarray) -> None:
    """Ask the ISR to leave the latched safe state at its next call; refused and dropped (counted in
    ``SYS_CLEAR_REFUSED``) unless that call's inputs are valid (see the module docstring)."""
    sys_state[SYS_CLEAR] = 1


def status(sys_state: np.ndarray) -> tuple[int, int, int]:
    """``(state, fault_flags, overruns)`` for the CAN status frame."""
    return int(sys_state[SYS_STATE]), int(sys_state[SYS_FAULT]), int(sys_state[SYS_OVERRUN])


@kernel
def _finite(x):
    """False for NaN and +-inf (always True for integer registers)."""
    return (x - x) == 0


def make_isr(make_step, A: Arith, n_ctrl: int, model: np.ndarray = MODEL):
    """Compile the ISR for controller factory ``make_step`` in arithmetic ``A``.

    Parameters
    ----------
    make_step : callable
        ``make_step(A) -> step`` with the step signature of the module docstring.
    A : Arith
        :data:`firmware.arith.IQ` or :data:`firmware.arith.F32`.
    n_ctrl : int
        Length of the controller's own state; ``ctrl_state`` has ``N_ISR + n_ctrl`` elements.
    model : np.ndarray[float32]
        Firmware model data (captured as a constant).

    Returns
    -------
    kernel ``isr(sys_state, ctrl_state, gains, qposcnt1, qposcnt2, rx_ok, pwm_out, dbg)``
    """
    step = closure_kernel(make_step(A))
    counts_to_angle = P.make_counts_to_angle(A)
    volts_to_pwm = P.make_volts_to_pwm(A)
    load, store, from_f32, to_f32, sat = A.load, A.store, A.from_f32, A.to_f32, A.sat
    vmax = A.const(Q.V_LIMIT, Q.Q_VOLT)
    vmin = A.const(-Q.V_LIMIT, Q.Q_VOLT)
    zero = A.const(0.0, 0)
    n_total = N_ISR + int(n_ctrl)
    mdl = np.ascontiguousarray(model, dtype=np.float32)
    rpc1, rpc2 = P.RPC_F32

    def isr(sys_state, ctrl_state, gains, qposcnt1, qposcnt2, rx_ok, pwm_out, dbg):
        k = sys_state[SYS_K]
        new_fault = 0
        if rx_ok:
            c1 = P.qposcnt_to_counts(qposcnt1)
            c2 = P.qposcnt_to_counts(qposcnt2)
            sys_state[SYS_MISS] = 0
            sys_state[SYS_C1] = c1
            sys_state[SYS_C2] = c2
        else:
            c1 = sys_state[SYS_C1]
            c2 = sys_state[SYS_C2]
            sys_state[SYS_MISS] = sys_state[SYS_MISS] + 1
            if sys_state[SYS_MISS] >= WATCHDOG_TICKS:
                new_fault |= FAULT_WATCHDOG
        in_range = P.counts_in_range(0, c1) and P.counts_in_range(1, c2)
        if not in_range:
            new_fault |= FAULT_RANGE
        rq1, rq2, rqd1, rqd2, rqdd1, rqdd2 = reference(mdl, k)
        ff1, ff2, tau1, tau2 = feedforward(mdl, rq1, rq2, rqd1, rqd2, rqdd1, rqdd2)
        if not (_finite(rq1) and _finite(rq2) and _finite(rqd1) and _finite(rqd2) and _finite(rqdd1)
                and _finite(rqdd2) and _finite(ff1) and _finite(ff2) and _finite(tau1) and _finite(tau2)):
            new_fault |= FAULT_NONFINITE
        if sys_state[SYS_CLEAR] != 0:  # new_fault holds this period's input faults: range, reference
            sys_state[SYS_CLEAR] = 0
            if sys_state[SYS_STATE] == STATE_FAULT:
                if rx_ok and new_fault == 0:
                    sys_state[SYS_STATE] = STATE_RUN
                    sys_state[SYS_FAULT] = 0
                    for i in range(N_ISR, n_total):
                        store(ctrl_state, i, zero)
                else:
                    sys_state[SYS_CLEAR_REFUSED] = sys_state[SYS_CLEAR_REFUSED] + 1
        v1 = zero
        v2 = zero
        if in_range:
            qm1 = to_f32(counts_to_angle(0, c1), Q.Q_ANGLE)
            qm2 = to_f32(counts_to_angle(1, c2), Q.Q_ANGLE)
        else:
            qm1 = np.float32(c1) * rpc1
            qm2 = np.float32(c2) * rpc2
        if new_fault == 0 and sys_state[SYS_STATE] == STATE_RUN:
            store(ctrl_state, QM_Q1, counts_to_angle(0, c1))
            store(ctrl_state, QM_Q2, counts_to_angle(1, c2))
            store(ctrl_state, REF_Q1, from_f32(rq1, Q.Q_ANGLE))
            store(ctrl_state, REF_Q2, from_f32(rq2, Q.Q_ANGLE))
            store(ctrl_state, REF_QD1, from_f32(rqd1, Q.Q_RATE))
            store(ctrl_state, REF_QD2, from_f32(rqd2, Q.Q_RATE))
            store(ctrl_state, REF_QDD1, from_f32(rqdd1, Q.Q_ACC))
            store(ctrl_state, REF_QDD2, from_f32(rqdd2, Q.Q_ACC))
            store(ctrl_state, REF_FF1, from_f32(ff1, Q.Q_VOLT))
            store(ctrl_state, REF_FF2, from_f32(ff2, Q.Q_VOLT))
            store(ctrl_state, REF_TAU1, from_f32(tau1, Q.Q_TORQUE))
            store(ctrl_state, REF_TAU2, from_f32(tau2, Q.Q_TORQUE))
            step(ctrl_state[N_ISR:], gains, ctrl_state[REF_Q1:REF_Q1 + N_REF], ctrl_state[QM_Q1:QM_Q1 + 2],
                 ctrl_state[OUT_V1:OUT_V1 + 2])
            v1 = load(ctrl_state, OUT_V1)
            v2 = load(ctrl_state, OUT_V2)
            if not (_finite(v1) and _finite(v2)):
                new_fault |= FAULT_NONFINITE
                v1 = zero
                v2 = zero
            v1 = sat(v1, vmin, vmax)
            v2 = sat(v2, vmin, vmax)
        if new_fault != 0:
            sys_state[SYS_STATE] = STATE_FAULT
            sys_state[SYS_FAULT] = sys_state[SYS_FAULT] | new_fault
        drive = DRIVE_ON
        if sys_state[SYS_STATE] == STATE_FAULT:
            v1 = zero
            v2 = zero
            drive = DRIVE_BRAKE if sys_state[SYS_SAFE] != DRIVE_COAST else DRIVE_COAST
        cmp1, dir1 = volts_to_pwm(v1)
        cmp2, dir2 = volts_to_pwm(v2)
        pwm_out[PWM_CMP1] = cmp1
        pwm_out[PWM_DIR1] = dir1
        pwm_out[PWM_CMP2] = cmp2
        pwm_out[PWM_DIR2] = dir2
        pwm_out[PWM_DRIVE] = drive
        dbg[DBG_Q_DES1] = rq1
        dbg[DBG_Q_DES2] = rq2
        dbg[DBG_Q_MEAS1] = qm1
        dbg[DBG_Q_MEAS2] = qm2
        dbg[DBG_V1] = to_f32(v1, Q.Q_VOLT)
        dbg[DBG_V2] = to_f32(v2, Q.Q_VOLT)
        dbg[DBG_FAULT] = np.float32(sys_state[SYS_FAULT])
        dbg[DBG_STATE] = np.float32(sys_state[SYS_STATE])
        sys_state[SYS_K] = k + 1

    return closure_kernel(isr)
