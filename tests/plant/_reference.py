"""Independent reference for the plant tests: the rigid motor+arm ODE integrated by scipy (Radau).

Written from the equations in the plant.robot and plant.drivetrain docstrings with plain numpy, not the plant
kernels. The gear losses are solved by fixed-point iteration on the transmitted torque (the plant solves them
in closed form).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from plant.drivetrain import LOSS_TIME
from plant.robot import PlantParams


def _arm_terms(q, qd, p):
    a = p.arm
    m2t = a.m2 + a.payload
    hx, hy = a.m2 * a.c2x + a.payload * a.l2, a.m2 * a.c2y
    i1 = a.Izz1 + a.m1 * (a.c1x**2 + a.c1y**2)
    i2 = a.Izz2 + a.m2 * (a.c2x**2 + a.c2y**2) + a.payload * a.l2**2
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    al = a.l1 * (hx * c2 - hy * s2)
    be = -a.l1 * (hx * s2 + hy * c2)
    m = np.array([[i1 + i2 + m2t * a.l1**2 + 2 * al, i2 + al], [i2 + al, i2]])
    cq = np.array([be * (2 * qd[0] * qd[1] + qd[1] ** 2), -be * qd[0] ** 2])
    q12 = q[0] + q[1]
    g2 = a.g * (hx * math.cos(q12) - hy * math.sin(q12))
    g1 = a.g * (a.m1 * (a.c1x * math.cos(q[0]) - a.c1y * math.sin(q[0])) + m2t * a.l1 * math.cos(q[0])) + g2
    return m, cq, np.array([g1, g2])


def _friction(v, f):
    return f.g1 * (math.tanh(f.g2 * v) - math.tanh(f.g3 * v)) + f.g4 * math.tanh(f.g5 * v) + f.g6 * v


def _gear_loss(tau, v, eta, b):
    """(1/eta - 1)|tau| driving, (1 - eta)|tau| back-driven, times the smooth sign v / sqrt(v^2 + b^2)."""
    k = 1.0 / eta - 1.0 if tau * v >= 0.0 else 1.0 - eta
    return k * abs(tau) * v / math.sqrt(v * v + b * b)


def rigid_rhs(_t, x, volts, p: PlantParams):
    """x = (q1, q2, qd1, qd2, i1, i2); rigid gears, enabled driver applying ``volts`` (no current limit)."""
    x = x.tolist()  # Python floats: numpy scalars would make the iteration below several times slower
    q, qd, cur = x[0:2], x[2:4], x[4:6]
    m, cq, g = (t.tolist() for t in _arm_terms(q, qd, p))
    u, fr, jr, di, band, eta = [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]
    for j in range(2):
        mot, n = p.motors[j], p.ratios[j]
        eta[j] = p.gears.efficiencies[j]
        jr[j] = n * n * mot.J_m
        u[j] = n * mot.K_m * cur[j] - n * n * mot.B_m * qd[j]
        fr[j] = _friction(qd[j], p.friction[j])
        di[j] = (volts[j] - mot.R_a * cur[j] - mot.K_b * n * qd[j]) / mot.L_a
        band[j] = (1.0 / eta[j] - 1.0) * LOSS_TIME / jr[j]  # the band widens with the torque
    # The 2x2 system (M + diag(jr)) qdd = rhs by Cramer's rule, in Python floats: the fixed-point iteration
    # below solves it some 60 times per call, and Radau calls this some 3,000 times per period.
    a11, a12, a21, a22 = m[0][0] + jr[0], m[0][1], m[1][0], m[1][1] + jr[1]
    det = a11 * a22 - a12 * a21
    base = [u[j] - fr[j] - cq[j] - g[j] for j in range(2)]

    def accel(loss: list[float]) -> tuple[float, float]:
        r1, r2 = base[0] - loss[0], base[1] - loss[1]
        return (r1 * a22 - a12 * r2) / det, (a11 * r2 - a21 * r1) / det

    loss = [0.0, 0.0]
    for _ in range(200):  # contraction factor <= 1 - eta: converges to rounding
        qdd = accel(loss)
        tau = [u[j] - loss[j] - jr[j] * qdd[j] for j in range(2)]  # the torque the gear transmits
        new = [_gear_loss(tau[j], qd[j], eta[j], max(p.gears.loss_speed, band[j] * abs(tau[j])))
               for j in range(2)]
        if abs(new[0] - loss[0]) <= 1e-15 * abs(new[0]) and abs(new[1] - loss[1]) <= 1e-15 * abs(new[1]):
            break  # to rounding: an exact fixed point may never come (its last bit can cycle)
        loss = new
    qdd = accel(loss)
    return np.array([qd[0], qd[1], qdd[0], qdd[1], di[0], di[1]])


def rigid_reference(p: PlantParams, q0, volts_per_period: np.ndarray) -> np.ndarray:
    """States (q1, q2, qd1, qd2, i1, i2) at the end of each period, voltages held per period (ZOH)."""
    x = np.array([q0[0], q0[1], 0.0, 0.0, 0.0, 0.0])
    out = np.empty((len(volts_per_period), 6))
    for k, v in enumerate(volts_per_period):
        sol = solve_ivp(rigid_rhs, (0.0, p.dt), x, method="Radau", rtol=1e-11, atol=1e-13, args=(v, p))
        x = sol.y[:, -1]
        out[k] = x
    return out
