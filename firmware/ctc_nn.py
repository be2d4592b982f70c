"""Computed-torque control with a neural-network gain scheduler (CTC-NN), one source, two arithmetics.

Reference/peer-3dof-ctc-nn-gwo.md section 4 (its default implementation [ASSUMPTION]): every period a
feed-forward network maps the three joint errors to the six CTC gains, which then drive the law of
:mod:`firmware.ctc` (the same kernel, :func:`firmware.ctc.make_ctc_law`)::

    x = (e1, e2, e3)                                   (rad, no input normalisation [ASSUMPTION])
    h = tansig(W1 x + b1)      tansig(n) = 2 / (1 + exp(-2 n)) - 1,   W1: 10 x 3
    y = logsig(W2 h + b2)      logsig(n) = 1 / (1 + exp(-n)),         W2: 6 x 10,  y in (0, 1)
    (Kp1, Kp2, Kp3, Kd1, Kd2, Kd3) = s * y             (element-wise, s_j >= 0)

- The network's 112 parameters are gains once per controller, not per joint
  (:class:`firmware.spec.GainBlock`): ``w1`` (W1 row by row: ``w1_{3 i + j + 1}`` = W1[i, j]), ``b1``,
  ``w2`` (``w2_{10 k + i + 1}`` = W2[k, i]), ``b2``, ``s``: the reference's decision vector [vec(W1), b1,
  vec(W2), b2, s] in that order (vec read row by row [ASSUMPTION, ours]: GWO's draws and moves are per
  dimension, so the order changes nothing but which random number goes where). The weights are frozen once
  tuned (no online adaptation).
- The network runs in float32 (``firmware.f32math.expf``, bit-identical to its C twin) in both builds: on
  the F28335 the FPU would run it. The IQ build carries its parameters as IQ constants (weights and biases
  Q24, scales Q16, converted exactly to float32 at run time), takes the errors from its IQ law and hands the
  gains back as Q16 registers to the IQ law of :mod:`firmware.ctc`; only the network is float32.
- Default parameters: W1 = W2 = 0, b1 = b2 = 0 (so y = 1/2 exactly at every error) and s = 25 [1/s^2,
  1/s]: the network at the centre of the reference's search box, every gain 12.5 at every error (twice the
  printed NN row would put s2 = 25.37 outside the box the tuner starts in).
- Sized for 3 joints (3 inputs, 6 outputs).

State per joint: the rate estimator of :mod:`firmware.ctc` (``X_QPREV``, ``X_QD``, ``X_PRIMED``). Gains per
joint: the rate filter's ``G_FA``, ``G_FB``; then the blocks (``CTC_NN_B_W1`` ... in C). C twin:
``firmware/c/ctc_nn_impl.h``.
"""

from __future__ import annotations

import numpy as np

from firmware import qformats as Q
from firmware.arith import Arith
from firmware.ctc import HOOK, RATE_STATE, make_ctc_law
from firmware.ctrlparts import FC_HZ, FILTER_ENCODED
from firmware.f32math import expf
from firmware.isr import RQ_Q
from firmware.kernel import closure_kernel, kernel
from firmware.spec import ControllerSpec, GainBlock

N_JOINTS = 3
N_IN = N_JOINTS
N_HIDDEN = 10  # [ASSUMPTION, sec. 4]
N_OUT = 2 * N_JOINTS
#: Every output scale of the default network [1/s^2, 1/s]: the top of the reference's search range.
DEFAULT_SCALE = 25.0

BLOCKS = (
    GainBlock("w1", "1/rad", (0.0,) * (N_HIDDEN * N_IN), -10.0, 10.0, Q.Q_COEF,
              "hidden-layer weights W1 (10 x 3), row by row"),
    GainBlock("b1", "1", (0.0,) * N_HIDDEN, -10.0, 10.0, Q.Q_COEF, "hidden-layer biases b1"),
    GainBlock("w2", "1", (0.0,) * (N_OUT * N_HIDDEN), -10.0, 10.0, Q.Q_COEF,
              "output-layer weights W2 (6 x 10), row by row"),
    GainBlock("b2", "1", (0.0,) * N_OUT, -10.0, 10.0, Q.Q_COEF, "output-layer biases b2"),
    GainBlock("s", "1/s^2 (Kp), 1/s (Kd)", (DEFAULT_SCALE,) * N_OUT, 0.0, 100.0, Q.Q_GAIN,
              "output scales: (Kp1, Kp2, Kp3, Kd1, Kd2, Kd3) = s * y"),
)
ENCODED = FILTER_ENCODED
X_QPREV, X_QD, X_PRIMED = range(len(RATE_STATE))
G_FA, G_FB = range(len(ENCODED))
NPJ = len(RATE_STATE)
NGJ = len(ENCODED)
# where each block starts in the encoded gain array (after the joints' blocks)
O_W1 = N_JOINTS * NGJ
O_B1 = O_W1 + N_HIDDEN * N_IN
O_W2 = O_B1 + N_HIDDEN
O_B2 = O_W2 + N_OUT * N_HIDDEN
O_S = O_B2 + N_OUT
N_GAINS = O_S + N_OUT

_F1 = np.float32(1.0)
_F2 = np.float32(2.0)


@kernel
def logsig(x):
    """``1 / (1 + exp(-x))`` in float32 (MATLAB's logsig)."""
    return _F1 / (_F1 + expf(-x))


@kernel
def tansig(x):
    """``2 / (1 + exp(-2 x)) - 1`` in float32 (MATLAB's tansig, as the reference writes it)."""
    return _F2 / (_F1 + expf(-_F2 * x)) - _F1


def make_gain_scheduler(A: Arith):
    """Kernel ``schedule(gains, x, kp, kd)``: the network on the errors ``x`` (float32[3], rad), its gains
    written to ``kp``, ``kd`` (per joint, registers of ``A``: Q16 in IQ) from the blocks of ``gains``."""
    load, to_f32, from_f32 = A.load, A.to_f32, A.from_f32
    qc, qg = Q.Q_COEF, Q.Q_GAIN

    def schedule(gains, x, kp, kd):
        h = np.empty(N_HIDDEN, np.float32)
        for i in range(N_HIDDEN):
            acc = to_f32(load(gains, O_B1 + i), qc)
            for j in range(N_IN):
                acc = acc + to_f32(load(gains, O_W1 + N_IN * i + j), qc) * x[j]
            h[i] = tansig(acc)
        for k in range(N_OUT):
            acc = to_f32(load(gains, O_B2 + k), qc)
            for i in range(N_HIDDEN):
                acc = acc + to_f32(load(gains, O_W2 + N_HIDDEN * k + i), qc) * h[i]
            gain = from_f32(to_f32(load(gains, O_S + k), qg) * logsig(acc), qg)
            if k < N_JOINTS:
                kp[k] = gain
            else:
                kd[k - N_JOINTS] = gain

    return closure_kernel(schedule)


def make_ctc_nn_step(A: Arith, task=None):
    """CTC-NN step in arithmetic ``A`` on ``task``'s inverse dynamics (step signature of
    :mod:`firmware.isr`).

    Raises
    ------
    ValueError
        For a task without the hook ``inverse_dynamics``.
    """
    if task is None:
        raise ValueError(f"controller 'ctc_nn' needs a task with the hook {HOOK!r}")
    law = make_ctc_law(A, task, NPJ, NGJ, X_QPREV, G_FA)
    schedule = make_gain_scheduler(A)
    load, subs, to_f32 = A.load, A.subs, A.to_f32
    reg = np.int64 if A.fixed else np.float32

    def step(cs, gains, ref, qm, out):
        n = qm.shape[0]
        x = np.empty(N_IN, np.float32)
        for j in range(N_IN):
            x[j] = to_f32(subs(load(ref, RQ_Q * n + j), load(qm, j)), Q.Q_ERR)
        kp = np.empty(n, reg)
        kd = np.empty(n, reg)
        schedule(gains, x, kp, kd)
        law(cs, gains, ref, qm, out, kp, kd)

    return step


LAW = """
The law of `ctc` with its six gains from a feed-forward network of the joint errors, every period
(reference/peer-3dof-ctc-nn-gwo.md section 4): `h = tansig(W1 e + b1)` (10 neurons), `y = logsig(W2 h + b2)`
(6 outputs in (0, 1)), `(Kp1, Kp2, Kp3, Kd1, Kd2, Kd3) = s * y`; `tansig(n) = 2 / (1 + exp(-2 n)) - 1`,
`logsig(n) = 1 / (1 + exp(-n))`. The 112 parameters are gain blocks once per controller (`w1` and `w2` row
by row); the network runs in float32 in both builds (the F28335's FPU), its IQ build carries the parameters
as Q24 / Q16 constants and hands Q16 gains to the IQ law. Default: the network at the centre of the
reference's box (W = 0, b = 0, s = 25: every gain 12.5).
"""

SPEC = ControllerSpec(
    name="ctc_nn",
    summary="computed-torque control, gains from a 3-10-6 network of the errors (peer study sec. 4)",
    gains=(), encoded=ENCODED, state=RATE_STATE, options=(FC_HZ,), make_step=make_ctc_nn_step,
    n_joints=N_JOINTS, task_hooks=(HOOK,), isr_saturates=True, commands_torque=True, blocks=BLOCKS,
    law=LAW)
#: The encoder of the gain array (:meth:`firmware.spec.ControllerSpec.encode_gains`).
encode_gains = SPEC.encode_gains
