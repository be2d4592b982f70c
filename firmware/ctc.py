"""Computed-torque control (CTC) through the task's inverse dynamics, one source, two arithmetics.

The law of reference/peer-3dof-ctc-nn-gwo.md section 3, with gravity compensated (its [AMBIGUOUS] item:
"Include G"), per period ``dt`` (1 ms)::

    e     = q_d - q_m                                          (angle error, Q24)
    qd_m  = a qd_m + b (q_m,k - q_m,k-1)                       (rate estimate from the encoder angles, Q20)
    e_dot = qd_d - qd_m                                        (Q20 rad/s)
    v     = qdd_d + kd e_dot + kp e                            (outer-loop acceleration, saturating sums, Q20)
    tau   = inverse_dynamics(q_m, qd_m, v)                     (float32: M(q) v + C(q, qd) qd + G(q), N m)

- The inverse dynamics is the task's hook ``inverse_dynamics`` (:attr:`firmware.tasks.Task.hooks`; the
  ``setpoints`` task's is the chip's RNEA of its nominal model, :mod:`firmware.rnea`), called once per
  period for all joints. The model on the chip is the arm file's own (the reference's perfect-model
  assumption): then each joint's error obeys ``e'' + kd e' + kp e = 0`` up to the rate estimate, the ZOH and
  the quantisation of the torque command.
- The joint rate is estimated on the chip from the encoder angles: the backward difference through a
  first-order low pass of corner ``fc_hz`` (the option shared with PID, discretised by backward Euler:
  :func:`firmware.ctrlparts.filter_coefficients`), the error filter of :mod:`firmware.ctrlparts` run on the
  measured angle instead of the error. The first call after a reset takes the rate as 0 (no kick).
- IQ: the error, the rate and ``v`` are IQ (Q24, Q20, Q20; the gains Q16) and converted to float32 for the
  model; the torque comes back as Q20 N m. On the F28335 the FPU runs the model in float32, which is what
  the IQ build does too: only the controller's own arithmetic is fixed point. float32: every step in float32.
- The output is the joint torque, unsaturated: the ISR saturates each joint at its own full scale (a
  torque-driven joint's ``effort``), so the controller runs on boards whose joints' full scales differ.
- The law does not depend on the joint count; the gains are per joint (``kp1, kd1, kp2, ...``).

State per joint: ``X_QPREV`` (previous measured angle, Q24), ``X_QD`` (estimated rate, Q20), ``X_PRIMED``
(0/1). Gains per joint: ``G_KP`` (1/s^2, Q16), ``G_KD`` (1/s, Q16), ``G_FA`` (Q24), ``G_FB`` (1/s, Q16).
C twin: ``firmware/c/ctc_impl.h`` over ``ctc_law_impl.h`` (the law, shared with the NN-scheduled variant).
"""

from __future__ import annotations

import numpy as np

from firmware import qformats as Q
from firmware.arith import Arith
from firmware.ctrlparts import FC_HZ, FILTER_ENCODED, make_error_filter
from firmware.isr import RQ_Q, RQ_QD, RQ_QDD
from firmware.kernel import closure_kernel
from firmware.spec import ControllerSpec, Encoded, Gain, StateVar

#: The hook the law calls (the task's inverse dynamics).
HOOK = "inverse_dynamics"

# The reference's published CTC-PSO gains (its section 3 table) as the starting point on its 3-joint arm.
GAINS = (
    Gain("kp", "1/s^2", (14.87, 18.5, 9.90), 0.0, 100.0, "stiffness of the error dynamics"),
    Gain("kd", "1/s", (9.802, 12.205, 6.433), 0.0, 100.0, "damping of the error dynamics"),
)
#: The rate estimator's state per joint (the error filter of firmware.ctrlparts on the measured angle).
RATE_STATE = (
    StateVar("QPREV", Q.Q_ANGLE, "previous measured joint angle [rad]"),
    StateVar("QD", Q.Q_RATE, "estimated joint rate: filtered backward difference [rad/s]"),
    StateVar("PRIMED", 0, "0 after a reset, 1 once the first call has set QPREV"),
)
ENCODED = (
    Encoded("kp", "KP", Q.Q_GAIN, lambda c: c.gains["kp"], "kp [1/s^2]"),
    Encoded("kd", "KD", Q.Q_GAIN, lambda c: c.gains["kd"], "kd [1/s]"),
    *FILTER_ENCODED,
)
X_QPREV, X_QD, X_PRIMED = range(len(RATE_STATE))
G_KP, G_KD, G_FA, G_FB = range(len(ENCODED))
NPJ = len(RATE_STATE)
NGJ = len(ENCODED)

SH_P = Q.Q_ERR + Q.Q_GAIN - Q.Q_ACC  # e * kp -> rad/s^2
SH_D = Q.Q_RATE + Q.Q_GAIN - Q.Q_ACC  # e_dot * kd -> rad/s^2


def make_ctc_law(A: Arith, task, npj: int, ngj: int, x_rate: int, g_filter: int):
    """Kernel ``law(cs, gains, ref, qm, out, kp, kd)`` of the computed-torque law in arithmetic ``A``.

    Parameters
    ----------
    A : Arith
        Target arithmetic.
    task : firmware.tasks.Task
        The task whose hook ``inverse_dynamics`` (and data) the law calls.
    npj, ngj : int
        Length of a joint's state and gain block; joint ``j``'s blocks start at ``j * npj``, ``j * ngj``.
    x_rate, g_filter : int
        Offsets of :data:`RATE_STATE` in a joint's state block and of the filter coefficients
        (:data:`firmware.ctrlparts.FILTER_ENCODED`) in its gain block.

    Returns
    -------
    kernel
        ``law(cs, gains, ref, qm, out, kp, kd)``: ``kp``, ``kd`` per joint as registers of ``A`` (Q16 in
        IQ); writes the joint torques (Q20 N m) to ``out``.
    """
    hook = task.hook(HOOK)
    data = np.ascontiguousarray(task.data, np.float32)
    load, store, adds, subs, rsmpy = A.load, A.store, A.adds, A.subs, A.rsmpy
    to_f32, from_f32 = A.to_f32, A.from_f32
    rate = make_error_filter(A, x_rate + X_QPREV, x_rate + X_QD, x_rate + X_PRIMED, g_filter,
                             g_filter + 1)

    def law(cs, gains, ref, qm, out, kp, kd):
        n = qm.shape[0]
        q_f = np.empty(n, np.float32)
        qd_f = np.empty(n, np.float32)
        v_f = np.empty(n, np.float32)
        tau = np.empty(n, np.float32)
        for j in range(n):
            q = load(qm, j)
            e = subs(load(ref, RQ_Q * n + j), q)
            qd, _ = rate(cs, j * npj, gains, j * ngj, q)
            e_dot = subs(load(ref, RQ_QD * n + j), qd)
            v = adds(adds(load(ref, RQ_QDD * n + j), rsmpy(e_dot, kd[j], SH_D)), rsmpy(e, kp[j], SH_P))
            q_f[j] = to_f32(q, Q.Q_ANGLE)
            qd_f[j] = to_f32(qd, Q.Q_RATE)
            v_f[j] = to_f32(v, Q.Q_ACC)
        hook(data, q_f, qd_f, v_f, tau)
        for j in range(n):
            store(out, j, from_f32(tau[j], Q.Q_VOLT))

    return closure_kernel(law)


def make_ctc_step(A: Arith, task=None):
    """CTC step in arithmetic ``A`` on ``task``'s inverse dynamics (step signature of :mod:`firmware.isr`).

    Raises
    ------
    ValueError
        For a task without the hook ``inverse_dynamics``.
    """
    if task is None:
        raise ValueError(f"controller 'ctc' needs a task with the hook {HOOK!r}")
    law = make_ctc_law(A, task, NPJ, NGJ, X_QPREV, G_FA)
    load = A.load
    reg = np.int64 if A.fixed else np.float32

    def step(cs, gains, ref, qm, out):
        n = qm.shape[0]
        kp = np.empty(n, reg)
        kd = np.empty(n, reg)
        for j in range(n):
            kp[j] = load(gains, j * NGJ + G_KP)
            kd[j] = load(gains, j * NGJ + G_KD)
        law(cs, gains, ref, qm, out, kp, kd)

    return step


LAW = """
Per joint j, every 1 ms period (reference/peer-3dof-ctc-nn-gwo.md section 3, gravity compensated):
`e = q_d - q_m`; the rate from the encoder angles, `qd_m = a qd_m + b (q_m[k] - q_m[k-1])` (backward
difference through the first-order low pass of corner `fc_hz`, as PID's derivative filter; 0 on the first
call after a reset); `e_dot = qd_d - qd_m`; `v = qdd_d + kd e_dot + kp e`; then for all joints at once
`tau = inverse_dynamics(q_m, qd_m, v) = M(q) v + C(q, qd) qd + G(q)`, the task's hook (the `setpoints`
task: the chip's float32 RNEA of its nominal model, firmware/rnea.py). With the perfect model each joint's
error obeys `e'' + kd e' + kp e = 0`. IQ: `e`, `qd_m`, `v` in Q24 / Q20 / Q20, converted to float32 for the
model, the torque back to Q20 N m; float32: all float32. The output is the joint torque; the ISR saturates
it at each joint's full scale (the controller runs on boards whose joints' full scales differ). It needs a
task with the hook `inverse_dynamics` (refused otherwise).
"""

SPEC = ControllerSpec(
    name="ctc", summary="computed-torque control through the task's inverse dynamics (peer study sec. 3)",
    gains=GAINS, encoded=ENCODED, state=RATE_STATE, options=(FC_HZ,), make_step=make_ctc_step,
    n_joints=3, task_hooks=(HOOK,), isr_saturates=True, commands_torque=True, law=LAW)
#: The encoder of the gain array (:meth:`firmware.spec.ControllerSpec.encode_gains`).
encode_gains = SPEC.encode_gains
