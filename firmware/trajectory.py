"""On-chip trajectory generator of the study's 28 s circle task, in float32, as a function of the tick index.

Task (reference/prm2dof.md section 6): both links start on the horizontal line (``q = (0, 0)``, end effector
at ``(l1 + l2, 0) = (0.48, 0)`` m). In the first :data:`T_APPROACH` = 4 s the arm moves in joint space along a
quintic (``10 x^3 - 15 x^4 + 6 x^5``: zero velocity and acceleration at both ends) from ``q = 0`` to the
inverse kinematics of the circle's start point at angle :data:`PHI0` = -pi/2 on the circle, i.e.
(0.30, 0.25) m. Then three laps of the circle (centre (0.30, 0.30) m, radius 0.05 m) in the next 24 s. So that
position, velocity and acceleration are continuous at 4 s and at 28 s, the circle's angular speed is blended:
it rises from 0 to ``w_c`` along the same quintic smoothstep over :data:`T_BLEND` = 1 s, stays at ``w_c``, and
falls back to 0 over the last second; ``w_c = 6 pi / (24 - T_BLEND)`` makes the three laps exact. After 28 s
the reference holds the end point (= the start point) at rest.

Inverse kinematics with a fixed elbow choice: ``q2 = atan2(+sqrt(1 - c2^2), c2)`` (``q2 >= 0``, elbow below
the line from the shoulder to the target); rates and accelerations from the Jacobian:
``qd = J^-1 v``, ``qdd = J^-1 (a - Jdot qd)``. Everything is float32 using :mod:`firmware.f32math` so that the
C (``firmware/c/trajectory.c``) computes the same bits.
"""

from __future__ import annotations

import numpy as np

from firmware.f32math import atan2f, cosf, sinf, sqrtf
from firmware.kernel import kernel
from firmware.model import P_L1, P_L2

DT = np.float32(1e-3)
T_APPROACH = np.float32(4.0)
T_CIRCLE = np.float32(24.0)
T_TOTAL = np.float32(28.0)
T_BLEND = np.float32(1.0)
LAPS = 3
CX = np.float32(0.30)
CY = np.float32(0.30)
RADIUS = np.float32(0.05)
PHI0 = np.float32(-np.pi / 2.0)
PHI_TOTAL = np.float32(2.0 * np.pi * LAPS)
W_C = np.float32(PHI_TOTAL / (T_CIRCLE - T_BLEND))
N_TICKS = 28000

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_F3 = np.float32(3.0)
_F6 = np.float32(6.0)
_F10 = np.float32(10.0)
_F15 = np.float32(15.0)
_F30 = np.float32(30.0)
_F60 = np.float32(60.0)
_F2_5 = np.float32(2.5)
_HALF = np.float32(0.5)


@kernel
def smoothstep5(u):
    """Quintic smoothstep and derivatives w.r.t. ``u``: ``(s, s', s'')`` for ``u`` in [0, 1]."""
    v = _F1 - u
    s = u * u * u * (_F10 - _F15 * u + _F6 * u * u)
    ds = _F30 * u * u * v * v
    dds = _F60 * u * v * (_F1 - _F2 * u)
    return s, ds, dds


@kernel
def circle_phase(tau):
    """``(phi, phid, phidd)``: circle angle relative to :data:`PHI0`, ``tau`` s into the circle."""
    if tau <= _F0:
        return _F0, _F0, _F0
    if tau >= T_CIRCLE:
        return PHI_TOTAL, _F0, _F0
    if tau < T_BLEND:
        u = tau / T_BLEND
        h, dh, _ = smoothstep5(u)
        u4 = u * u * u * u
        phi = W_C * T_BLEND * (u4 * (_F2_5 - _F3 * u + u * u))
        return phi, W_C * h, W_C * dh / T_BLEND
    if tau <= T_CIRCLE - T_BLEND:
        return W_C * (_HALF * T_BLEND + (tau - T_BLEND)), W_C, _F0
    u = (T_CIRCLE - tau) / T_BLEND
    h, dh, _ = smoothstep5(u)
    u4 = u * u * u * u
    phi = PHI_TOTAL - W_C * T_BLEND * (u4 * (_F2_5 - _F3 * u + u * u))
    return phi, W_C * h, -(W_C * dh / T_BLEND)


@kernel
def ik(p, x, y):
    """Inverse kinematics ``(q1, q2)`` [rad] of the end-effector position ``(x, y)`` [m], elbow ``q2 >= 0``.

    Unreachable targets are clamped to the workspace boundary (``|cos q2| <= 1``).
    """
    l1 = p[P_L1]
    l2 = p[P_L2]
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (_F2 * l1 * l2)
    if c2 > _F1:
        c2 = _F1
    if c2 < -_F1:
        c2 = -_F1
    s2 = sqrtf(_F1 - c2 * c2)
    q2 = atan2f(s2, c2)
    q1 = atan2f(y, x) - atan2f(l2 * s2, l1 + l2 * c2)
    return q1, q2


@kernel
def fk(p, q1, q2):
    """Forward kinematics: end-effector position ``(x, y)`` [m]."""
    l1 = p[P_L1]
    l2 = p[P_L2]
    return l1 * cosf(q1) + l2 * cosf(q1 + q2), l1 * sinf(q1) + l2 * sinf(q1 + q2)


@kernel
def ik_rates(p, q1, q2, vx, vy, ax, ay):
    """Joint rates and accelerations ``(qd1, qd2, qdd1, qdd2)`` from Cartesian velocity and acceleration."""
    l1 = p[P_L1]
    l2 = p[P_L2]
    s1 = sinf(q1)
    c1 = cosf(q1)
    s12 = sinf(q1 + q2)
    c12 = cosf(q1 + q2)
    j11 = -(l1 * s1) - l2 * s12
    j12 = -(l2 * s12)
    j21 = l1 * c1 + l2 * c12
    j22 = l2 * c12
    det = j11 * j22 - j12 * j21
    qd1 = (j22 * vx - j12 * vy) / det
    qd2 = (j11 * vy - j21 * vx) / det
    w = qd1 + qd2
    bx = ax - (-(l1 * c1 * qd1 * qd1) - l2 * c12 * w * w)
    by = ay - (-(l1 * s1 * qd1 * qd1) - l2 * s12 * w * w)
    qdd1 = (j22 * bx - j12 * by) / det
    qdd2 = (j11 * by - j21 * bx) / det
    return qd1, qd2, qdd1, qdd2


@kernel
def start_point():
    """Circle start point ``(x, y)`` [m]."""
    return CX + RADIUS * cosf(PHI0), CY + RADIUS * sinf(PHI0)


@kernel
def reference(p, k):
    """Reference at tick ``k`` (t = k dt): ``(q1, q2, qd1, qd2, qdd1, qdd2)``, float32 (rad, rad/s, rad/s^2).

    ``k <= 0`` gives the initial rest pose.
    """
    if k <= 0:
        return _F0, _F0, _F0, _F0, _F0, _F0
    t = np.float32(k) * DT
    if t < T_APPROACH:
        xs, ys = start_point()
        qs1, qs2 = ik(p, xs, ys)
        s, ds, dds = smoothstep5(t / T_APPROACH)
        ds = ds / T_APPROACH
        dds = dds / (T_APPROACH * T_APPROACH)
        return qs1 * s, qs2 * s, qs1 * ds, qs2 * ds, qs1 * dds, qs2 * dds
    phi, phid, phidd = circle_phase(t - T_APPROACH)
    ang = PHI0 + phi
    ca = cosf(ang)
    sa = sinf(ang)
    x = CX + RADIUS * ca
    y = CY + RADIUS * sa
    vx = -(RADIUS * sa * phid)
    vy = RADIUS * ca * phid
    ax = -(RADIUS * ca * phid * phid) - RADIUS * sa * phidd
    ay = -(RADIUS * sa * phid * phid) + RADIUS * ca * phidd
    q1, q2 = ik(p, x, y)
    qd1, qd2, qdd1, qdd2 = ik_rates(p, q1, q2, vx, vy, ax, ay)
    return q1, q2, qd1, qd2, qdd1, qdd2
