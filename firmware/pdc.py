"""Position-domain PID (reference/peer-3r-position-domain.md section 2.4): joint 1 (the master) runs a PID
in time, the other joints (the slaves) a PID in the master's position, one source, two arithmetics.

Per call (one period ``dt`` = 1 ms), with ``M`` = the option ``rate_ticks`` and increments of the measured
(eQEP) angles over ``M`` periods (``dq``) and over one period (``dq1``), from a ring of the last ``M``
angles::

    master  e   = q1_d(t) - q1                      (the task's time reference)
            e'  = qd1_d(t) - dq_1 / (M dt)          derivative on the error, no filter [ASSUMPTION, sec. 2.4]
            u1  = kp1 e + kd1 e' + I1,  I1 += ki1 dt e
    slave i e   = q_id(q1) - q_i                    (the task's hook "position_reference" at the measured q1)
            q'_i = dq_i / reg(dq_1),  reg(x) = sign(x) max(|x|, epsilon M dt),  sign(0) = +1
            e'  = q'_id(q1) - q'_i
            u_i = kp_i e + kd_i e' + I_i,  I_i += ki_i e dq1_1      (the integral over master position)

- The master-rate regularisation (section 2.5 item 3) clamps the master's increment away from zero by
  ``epsilon`` [rad/s] (the option), keeping its sign; the alternative the reference names (a time-domain
  slave PD while the master is slow) is not implemented.
- ``rate_ticks`` = 1 by default: the rates are backward differences over one period (no filter, as the
  reference assumes); 10 differences over 10 ms, the paper's 100 Hz master sampling (Table 4), at the cost
  of a 5 ms delay in the derivative, which with the published gains destabilises the circle
  (docs/studies.md says how much). One quantisation step of a 3600-line encoder over one period is 0.44 rad/s.
- Integrators store torque (N m, Q20): forward Euler (the torque of period k uses ``I_{k-1}``), clamped to the
  output limit and held while the output is saturated in the direction of ``e`` (as :mod:`firmware.pid`).
- Bumpless start (the option ``bumpless``, section 2.5 item 4): the first call after a reset loads each
  integrator with the torque that holds the arm at the home pose, ``G_i(q0)`` from the task data
  (``z_i(0) = G_i(q0) / K_Ii``), on the joints with ``ki > 0`` (with ``ki = 0`` the integrator is off and
  stays 0); off, the integrators start at 0 and the arm sags at t = 0. The first call also fills the ring
  with the current angles (zero rates).
- The torques are in N m (the joints are torque-driven; the ISR clips them to the board's full scale,
  15 N m on ``arms/planar3r.toml``).

Q formats: angles and increments Q24, rates and ``q'`` Q20, torques Q20, ``kp``, ``kd``, ``ki`` (slaves) and
``1/(M dt)`` Q16, ``ki dt`` (master) Q24, the product ``e dq1`` Q30 (|e dq1| < 2 rad^2, saturating beyond).
"""

from __future__ import annotations

import numpy as np

from firmware import qformats as Q
from firmware.arith import Arith
from firmware.contour import C_HOLD
from firmware.isr import RQ_Q, RQ_QD
from firmware.kernel import closure_kernel, kernel
from firmware.spec import ControllerSpec, Encoded, Gain, Option, StateVar

#: Longest rate window (periods): the ring of past angles per joint.
N_HIST = 10

EPSILON = Option("epsilon", 0.01, "master-rate regularisation: |dq1/dt| is taken as at least this [rad/s] "
                 "in q'_i = dq_i / dq_1 (reference section 2.5 item 3)", "(0, 10]", lambda x: 0.0 < x <= 10.0)
BUMPLESS = Option("bumpless", True, "pre-load the integrators with the torques that hold the arm at the home "
                  "pose, G(q0) (reference section 2.5 item 4)")
RATE_TICKS = Option("rate_ticks", 1.0, "periods the rates are differenced over (1: one period, the "
                    "plain backward difference; 10: the paper's 100 Hz master sampling)",
                    f"1 .. {N_HIST} (an integer)", lambda x: x == int(x) and 1 <= x <= N_HIST)

_HI = 1.0e4  # Table 4: every gain in [0, 1e4] [PAPER]
GAINS = (
    Gain("kp", "N m/rad", (1000.0, 1000.0, 500.0), 0.0, _HI, "proportional gain (master and slaves)"),
    Gain("kd", "N m s/rad (master), N m per rad/rad (slaves)", (50.0, 20.0, 10.0), 0.0, _HI,
         "derivative gain: on de/dt for the master, on e' = de/dq1 for the slaves"),
    Gain("ki", "N m/(rad s) (master), N m/rad^2 (slaves)", (1000.0, 1000.0, 1000.0), 0.0, _HI,
         "integral gain: over time for the master, over the master's angle for the slaves"),
)
STATE = (
    StateVar("I", Q.Q_VOLT, "integrator [N m]"),
    StateVar("PRIMED", 0, "0 after a reset, 1 once the first call has filled the ring"),
    StateVar("PTR", 0, "ring index of the oldest angle"),
    *(StateVar(f"H{h}", Q.Q_ANGLE, f"ring of past measured angles [rad], entry {h}") for h in range(N_HIST)),
)


def _master(c) -> bool:
    return c.joint == 0


ENCODED = (
    Encoded("kp", "KP", Q.Q_GAIN, lambda c: c.gains["kp"], "kp [N m/rad]"),
    Encoded("kd", "KD", Q.Q_GAIN, lambda c: c.gains["kd"], "kd [N m s/rad master, N m slaves]"),
    Encoded("ki_dt", "KIDT", Q.Q_COEF, lambda c: c.gains["ki"] * c.dt if _master(c) else 0.0,
            "master: ki dt [N m/rad per tick]; slaves 0"),
    Encoded("ki_q", "KIQ", Q.Q_GAIN, lambda c: 0.0 if _master(c) else c.gains["ki"],
            "slaves: ki [N m/rad^2]; master 0"),
    Encoded("hold", "HOLD", 0, lambda c: float(c.options["bumpless"] and c.gains["ki"] > 0.0),
            "bumpless-start flag 0/1: pre-load the integrator with G(q0) (option bumpless, ki > 0)"),
    Encoded("rate_ticks", "M", 0, lambda c: c.options["rate_ticks"], "rate window M [periods]"),
    Encoded("inv_mdt", "INVMDT", Q.Q_GAIN, lambda c: 1.0 / (c.options["rate_ticks"] * c.dt),
            "1 / (M dt) [1/s]"),
    Encoded("eps_dq", "EPSDQ", Q.Q_ANGLE, lambda c: c.options["epsilon"] * c.options["rate_ticks"] * c.dt,
            "epsilon M dt: the smallest master increment over M periods [rad]"),
)
X_I, X_PRIMED, X_PTR, X_H = range(4)
G_KP, G_KD, G_KIDT, G_KIQ, G_HOLD, G_M, G_INVMDT, G_EPSDQ = range(len(ENCODED))
NPJ = len(STATE)
NGJ = len(ENCODED)

SH_P = Q.Q_ERR + Q.Q_GAIN - Q.Q_VOLT  # e(Q24) kp(Q16) -> N m (Q20)
SH_D = Q.Q_RATE + Q.Q_GAIN - Q.Q_VOLT  # e'(Q20) kd(Q16) -> N m
SH_I = Q.Q_ERR + Q.Q_COEF - Q.Q_VOLT  # e(Q24) ki dt(Q24) -> N m
Q_EDQ = 30  # e dq1 [rad^2]
SH_EDQ = Q.Q_ERR + Q.Q_ANGLE - Q_EDQ  # e(Q24) dq1(Q24) -> Q30
SH_IQ = Q_EDQ + Q.Q_GAIN - Q.Q_VOLT  # e dq1(Q30) ki(Q16) -> N m
SH_R = Q.Q_ANGLE + Q.Q_GAIN - Q.Q_RATE  # dq(Q24) / (M dt)(Q16) -> rad/s (Q20)


@kernel
def _as_index(x):
    return np.int64(x)


@kernel
def _int_reg_iq(i):
    return np.int64(i)


@kernel
def _int_reg_f32(i):
    return np.float32(i)


def make_pdc_step(A: Arith, v_limit: float = Q.V_LIMIT, task=None):
    """Position-domain PID step in arithmetic ``A`` (step signature of :mod:`firmware.isr`) for ``task``
    (its hook ``"position_reference"`` and, for the bumpless start, its holding torques), output and
    integrators limited to +-``v_limit`` (the board's full scale, N m)."""
    if task is None:
        raise ValueError("controller 'pdc' needs its task (the hook 'position_reference'): make_firmware "
                         "passes it")
    posref = task.hook("position_reference")
    tdata = np.ascontiguousarray(task.data, np.float32)
    load, store = A.load, A.store
    adds, subs, rsmpy, sat, div = A.adds, A.subs, A.rsmpy, A.sat, A.div
    from_f32, to_f32 = A.from_f32, A.to_f32
    int_reg = _int_reg_iq if A.fixed else _int_reg_f32
    vmax = A.const(v_limit, Q.Q_VOLT)
    vmin = A.const(-v_limit, Q.Q_VOLT)
    zero = A.const(0.0, 0)
    one = A.const(1.0, 0)

    def increments(cs, x, gains, g, q, j):
        """``(dq over M periods, dq over one period)`` of joint j's angle ``q``; pushes ``q`` on the ring
        (filled with ``q`` and the integrator pre-loaded on the first call after a reset)."""
        m = _as_index(load(gains, g + G_M))
        if load(cs, x + X_PRIMED) == zero:
            for h in range(m):
                store(cs, x + X_H + h, q)
            store(cs, x + X_PTR, zero)
            store(cs, x + X_PRIMED, one)
            hold = from_f32(tdata[C_HOLD + j], Q.Q_VOLT)
            store(cs, x + X_I, sat(hold, vmin, vmax) if load(gains, g + G_HOLD) != zero else zero)
        ptr = _as_index(load(cs, x + X_PTR))
        last = (ptr + m - 1) % m
        dq = subs(q, load(cs, x + X_H + ptr))
        dq1 = subs(q, load(cs, x + X_H + last))
        store(cs, x + X_H + ptr, q)
        store(cs, x + X_PTR, int_reg((ptr + 1) % m))
        return dq, dq1

    def integrate(cs, x, integ, inc, e, u):
        if not ((u >= vmax and e > zero) or (u <= vmin and e < zero)):
            integ = sat(adds(integ, inc), vmin, vmax)
        store(cs, x + X_I, integ)

    inc_k = closure_kernel(increments)
    integ_k = closure_kernel(integrate)

    def step(cs, gains, ref, qm, out):
        n = qm.shape[0]
        q1 = load(qm, 0)
        dqm, dqm1 = inc_k(cs, 0, gains, 0, q1, 0)
        # master: time-domain PID
        e = subs(load(ref, RQ_Q * n), q1)
        ed = subs(load(ref, RQ_QD * n), rsmpy(dqm, load(gains, G_INVMDT), SH_R))
        integ = load(cs, X_I)
        u = adds(adds(rsmpy(e, load(gains, G_KP), SH_P), rsmpy(ed, load(gains, G_KD), SH_D)), integ)
        integ_k(cs, 0, integ, rsmpy(e, load(gains, G_KIDT), SH_I), e, u)
        store(out, 0, sat(u, vmin, vmax))
        # slaves: position-domain PID at the measured master angle
        pr = np.empty(4, np.float32)
        posref(tdata, to_f32(q1, Q.Q_ANGLE), pr)
        eps = load(gains, G_EPSDQ)
        den = dqm
        if den >= zero:
            if den < eps:
                den = eps
        elif den > -eps:
            den = -eps
        for j in range(1, n):
            x = j * NPJ
            g = j * NGJ
            qj = load(qm, j)
            dqj, _ = inc_k(cs, x, gains, g, qj, j)
            e = subs(from_f32(pr[j - 1], Q.Q_ANGLE), qj)
            ep = subs(from_f32(pr[1 + j], Q.Q_RATE), div(dqj, den, Q.Q_RATE))
            integ = load(cs, x + X_I)
            u = adds(adds(rsmpy(e, load(gains, g + G_KP), SH_P), rsmpy(ep, load(gains, g + G_KD), SH_D)),
                     integ)
            inc = rsmpy(rsmpy(e, dqm1, SH_EDQ), load(gains, g + G_KIQ), SH_IQ)
            integ_k(cs, x, integ, inc, e, u)
            store(out, j, sat(u, vmin, vmax))

    return step


DOC = """
Per 1 ms period, from the measured (eQEP) angles, with increments over `rate_ticks` = M periods (`dq`) and
over one period (`dq1`):

- master (joint 1), in time: `e = q1_d(t) - q1`, `e' = qd1_d(t) - dq_1 / (M dt)` (derivative on the error,
  no filter), `tau_1 = kp1 e + kd1 e' + I_1`, `I_1 += ki1 dt e`;
- slaves (joints 2, 3), in the master's position: `q_id(q1)` and `q'_id(q1)` from the task's hook
  `position_reference` at the measured `q1`, `e = q_id - q_i`, `q'_i = dq_i / reg(dq_1)` with
  `reg(x) = sign(x) max(|x|, epsilon M dt)`, `e' = q'_id - q'_i`, `tau_i = kp_i e + kd_i e' + I_i`,
  `I_i += ki_i e dq1_1` (the integral over the master's angle);
- integrators in N m, clamped to the output limit, held while the output is saturated in the direction of
  `e`; with `bumpless` the first call after a reset loads each one (where `ki > 0`) with `G_i(q0)`, the
  torque that holds the arm at the home pose (the task data carries it); torques clipped to the board's full
  scale (15 N m on `arms/planar3r.toml`).

Units differ: `kd` is N m s/rad on the master, N m per rad/rad on the slaves; `ki` N m/(rad s) on the
master, N m/rad^2 on the slaves. Reference: reference/peer-3r-position-domain.md sections 2.4, 2.5.
"""

SPEC = ControllerSpec(
    name="pdc", summary="position-domain PID: master joint 1 PID in time, slaves PID in the master's angle "
    "(reference/peer-3r-position-domain.md section 2.4)",
    gains=GAINS, encoded=ENCODED, state=STATE, options=(EPSILON, BUMPLESS, RATE_TICKS),
    make_step=make_pdc_step, linearise=None, n_joints=3, uses_model=lambda options: False,
    task_hooks=("position_reference",), law=DOC, commands_torque=True)
#: The encoder of the gain array (:meth:`firmware.spec.ControllerSpec.encode_gains`).
encode_gains = SPEC.encode_gains
