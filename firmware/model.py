"""The nominal model the chip carries: motor and arm parameters as data, inverse dynamics, feed-forward.

The values are a copy of the study's nominal parameters (reference/prm2dof.md, tables 2 and 3), stored as
float32 firmware data (:data:`MODEL`, index constants ``P_*``); the firmware never reads :mod:`plant`, whose
"true" parameters (payload, friction) may differ. ``I_zz = I_yy`` of each link (the study gives no I_zz; for a
link lying along x the bending inertia about the centre of mass is the one about z).

Arm (vertical plane, theta1 from the horizontal +x axis, theta2 relative to link 1, gravity along -y), from
the Lagrangian with the centre of mass ``(c_x, c_y)`` of each link in its own frame:

- ``M11 = I1 + m1 (c1x^2 + c1y^2) + I2 + m2 (l1^2 + c2x^2 + c2y^2 + 2 l1 (c2x cos q2 - c2y sin q2))``
- ``M12 = I2 + m2 (c2x^2 + c2y^2 + l1 (c2x cos q2 - c2y sin q2))``, ``M22 = I2 + m2 (c2x^2 + c2y^2)``
- ``h = -m2 l1 (c2x sin q2 + c2y cos q2)``; Coriolis/centrifugal ``(h (2 qd1 qd2 + qd2^2), -h qd1^2)``
- ``G1 = g m1 (c1x cos q1 - c1y sin q1) + g m2 (l1 cos q1 + c2x cos q12 - c2y sin q12)``,
  ``G2 = g m2 (c2x cos q12 - c2y sin q12)``

(The study's printed gravity terms differ in signs; these follow from the potential ``m g y`` with the
geometry above, and the plant derives them independently.)

Feed-forward voltage of eq. (6, 7) per joint, on the desired motor-side motion ``th = n q_d`` and the joint
load torque ``tau_L`` from the inverse dynamics on the desired motion:

``V = (R_a J_m / K_t) th'' + (R_a B_m / K_t) th' + R_a tau_L / (n K_t) + K_b th' + (L_a B_m / K_t) th''``

Kept: every term of eq. (7) except the two that need the third derivative, ``(L_a J_m / K_t) th'''`` and
``(L_a / (n K_t)) tau_L'``: on the study's task they are below 1e-3 V (bounded in the tests by finite
differences of the trajectory), i.e. below a sixth of one PWM step (24 V / 3750 = 6.4 mV), so the chip does
not spend cycles on a jerk computation.
"""

from __future__ import annotations

import numpy as np

from firmware.f32math import cosf, sinf
from firmware.kernel import kernel

N1 = 86.0
N2 = 86.0 * 44.0 / 13.0

(P_L1, P_L2, P_M1, P_M2, P_C1X, P_C1Y, P_C2X, P_C2Y, P_I1, P_I2, P_G,
 P_JM1, P_JM2, P_RA1, P_RA2, P_LA1, P_LA2, P_KM1, P_KM2, P_KB1, P_KB2, P_BM1, P_BM2, P_N1, P_N2) = range(25)
N_MODEL = 25

NOMINAL: dict[str, float] = {
    "l1": 0.23, "l2": 0.25, "m1": 0.91335, "m2": 0.36375,
    "c1x": 0.11950, "c1y": 0.0, "c2x": 0.11945, "c2y": -0.00110,
    "I1": 5.727e-3, "I2": 3.634e-3, "g": 9.81,
    "Jm1": 4.1e-6, "Jm2": 1.05e-6, "Ra1": 1.63, "Ra2": 7.31, "La1": 0.270e-3, "La2": 0.832e-3,
    "Km1": 0.0377, "Km2": 0.044, "Kb1": 0.0377, "Kb2": 0.044, "Bm1": 0.756e-6, "Bm2": 1.2e-6,
    "n1": N1, "n2": N2,
}

#: Firmware data: the nominal parameters in float32, in the order of the ``P_*`` constants.
MODEL: np.ndarray = np.array(list(NOMINAL.values()), dtype=np.float32)
MODEL.setflags(write=False)

F2 = np.float32(2.0)


@kernel
def inverse_dynamics(p, q1, q2, qd1, qd2, qdd1, qdd2):
    """Joint torques ``(tau1, tau2)`` [N m] of ``M(q) qdd + C(q, qd) qd + G(q)`` in float32.

    Parameters
    ----------
    p : np.ndarray[float32]
        Model data (:data:`MODEL` layout).
    q1, q2, qd1, qd2, qdd1, qdd2 : np.float32
        Joint angles [rad], rates [rad/s] and accelerations [rad/s^2].
    """
    l1 = p[P_L1]
    m1 = p[P_M1]
    m2 = p[P_M2]
    c1x = p[P_C1X]
    c1y = p[P_C1Y]
    c2x = p[P_C2X]
    c2y = p[P_C2Y]
    g = p[P_G]
    s1 = sinf(q1)
    c1 = cosf(q1)
    s2 = sinf(q2)
    c2 = cosf(q2)
    s12 = sinf(q1 + q2)
    c12 = cosf(q1 + q2)
    r2 = m2 * (c2x * c2x + c2y * c2y) + p[P_I2]
    k = m2 * l1 * (c2x * c2 - c2y * s2)
    m11 = p[P_I1] + m1 * (c1x * c1x + c1y * c1y) + r2 + m2 * l1 * l1 + F2 * k
    m12 = r2 + k
    m22 = r2
    h = -(m2 * l1 * (c2x * s2 + c2y * c2))
    g1 = g * m1 * (c1x * c1 - c1y * s1) + g * m2 * (l1 * c1 + c2x * c12 - c2y * s12)
    g2 = g * m2 * (c2x * c12 - c2y * s12)
    tau1 = m11 * qdd1 + m12 * qdd2 + h * (F2 * qd1 * qd2 + qd2 * qd2) + g1
    tau2 = m12 * qdd1 + m22 * qdd2 - h * qd1 * qd1 + g2
    return tau1, tau2


@kernel
def motor_voltage(p, j, qd, qdd, tau):
    """Feed-forward armature voltage [V] of joint ``j`` (0 or 1) for joint rate/acceleration and load torque.

    Terms as in the module docstring (eq. 7 without the jerk terms).
    """
    jm = p[P_JM1 + j]
    ra = p[P_RA1 + j]
    la = p[P_LA1 + j]
    km = p[P_KM1 + j]
    kb = p[P_KB1 + j]
    bm = p[P_BM1 + j]
    n = p[P_N1 + j]
    thd = n * qd
    thdd = n * qdd
    return ((ra * jm / km) * thdd + (ra * bm / km) * thd + (ra / (n * km)) * tau + kb * thd
            + (la * bm / km) * thdd)


@kernel
def feedforward(p, q1, q2, qd1, qd2, qdd1, qdd2):
    """``(v1, v2, tau1, tau2)``: computed-torque feed-forward voltages [V] and joint load torques [N m]."""
    tau1, tau2 = inverse_dynamics(p, q1, q2, qd1, qd2, qdd1, qdd2)
    v1 = motor_voltage(p, 0, qd1, qdd1, tau1)
    v2 = motor_voltage(p, 1, qd2, qdd2, tau2)
    return v1, v2, tau1, tau2
