"""Q formats of every fixed-point signal of the firmware, with range and resolution.

A Q``n`` value is an int32 ``a`` meaning ``a / 2**n``: range ``[-2**(31-n), 2**(31-n) - 2**-n]``,
resolution ``2**-n``. The controllers work on JOINT angles: the motor angle is 86 or 291 times larger, so
in Q24 (+-128 rad) it would overflow after 0.44 rad of joint 2 travel; it never appears in the controller.
Limits below are the documented operating domain: the property tests draw inputs over it and assert that
no intermediate leaves int32 unless a saturating operation is documented at that point.

=============  =====  ==================  ===================  ===========================================
signal         Q      representable       resolution           operating domain / note
=============  =====  ==================  ===================  ===========================================
joint angle    Q24    +-128 rad           5.96e-8 rad          |q| <= 2 pi (watchdog limit ANGLE_LIMIT);
                                                               encoder LSB 5.1e-6 rad (j1), 1.1e-5 rad (j2)
angle error    Q24    +-128 rad           5.96e-8 rad          |e| <= 4 pi (difference of two angles)
joint rate     Q20    +-2048 rad/s        9.54e-7 rad/s        |qd| <= 64 rad/s; filtered de/dt saturates
joint accel    Q20    +-2048 rad/s^2      9.54e-7 rad/s^2      |qdd| <= 1000 (the task's reference: < 10)
voltage        Q20    +-2048 V            9.54e-7 V            every voltage sum saturates, output +-24 V
load torque    Q20    +-2048 N m          9.54e-7 N m          |tau| <= 50 N m (the task's nominal: < 5)
gain (V/rad)   Q16    +-32768             1.53e-5              kp <= 2000 V/rad, kd <= 50 V s/rad,
                                                               filter coefficient b = (1-a)/dt <= 1000 1/s
coefficient    Q24    +-128               5.96e-8              ki*dt (<= 20 V/rad), filter pole a in [0, 1)
counts -> rad  Q(24+s) per joint          see peripherals      rad-per-count constant, shift s maximal
=============  =====  ==================  ===================  ===========================================

Mixed products use an explicit shift: ``e(Q24) * kp(Q16) >> 20 -> Q20 V``,
``e(Q24) * ki_dt(Q24) >> 28 -> Q20 V``, ``de(Q20) * kd(Q16) >> 16 -> Q20 V``,
``d(Q20) * a(Q24) >> 24 -> Q20``, ``delta_e(Q24) * b(Q16) >> 20 -> Q20 rad/s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Q_ANGLE = 24
Q_ERR = 24
Q_RATE = 20
Q_ACC = 20
Q_VOLT = 20
Q_TORQUE = 20
Q_GAIN = 16
Q_COEF = 24

V_LIMIT = 24.0
ANGLE_LIMIT = float(2.0 * np.pi)


@dataclass(frozen=True)
class Signal:
    """One documented fixed-point signal: Q format, unit and operating domain."""

    name: str
    q: int
    unit: str
    domain: float

    @property
    def resolution(self) -> float:
        """Value of one LSB."""
        return 2.0 ** -self.q

    @property
    def representable(self) -> float:
        """Largest magnitude representable (``2**(31-q)``)."""
        return 2.0 ** (31 - self.q)


SIGNALS: tuple[Signal, ...] = (
    Signal("joint angle", Q_ANGLE, "rad", ANGLE_LIMIT),
    Signal("angle error", Q_ERR, "rad", 2.0 * ANGLE_LIMIT),
    Signal("joint rate", Q_RATE, "rad/s", 64.0),
    Signal("joint accel", Q_ACC, "rad/s^2", 1000.0),
    Signal("voltage", Q_VOLT, "V", V_LIMIT),
    Signal("load torque", Q_TORQUE, "N m", 50.0),
    Signal("gain", Q_GAIN, "V/rad, V s/rad, 1/s", 2000.0),
    Signal("coefficient", Q_COEF, "1", 20.0),
)


def qrange(q: int) -> tuple[float, float]:
    """Representable range ``(lo, hi)`` of Q ``q``."""
    return -(2.0 ** (31 - q)), (2.0**31 - 1) / 2.0**q
