"""Stability screening of gain sets: the discrete analogue of the peer study's Routh-Hurwitz test.

A gain set is accepted only if the linearised discrete closed loop of every joint has all its poles strictly
inside the unit circle, for every inertia the joint sees along the task.

How the linearisation is made
-----------------------------
Per joint ``j`` the loop is cut into a single-input single-output system, which the coupled arm is not: the
coupling, gravity, friction, backlash and quantisation are dropped, and the link inertia is frozen at a
pose. What remains is the motor with its reflected load (states ``q, qd, i``)::

    J qdd = n K_m i - n^2 B_m qd,     J = M_jj(q) + n^2 J_m
    L_a di/dt = V - R_a i - K_b n qd

discretised by zero-order hold at the control period with python-control (``control.c2d``), from the
armature voltage to the joint angle. Joint 1's inertia ``M_11`` depends on the elbow angle, so joint 1 is
checked at ``q2 = 0, pi/2, pi`` (its extremes and middle); ``M_22`` is constant. The controller is the
firmware's discrete law, linearised where it is non-linear, as its spec says (``ControllerSpec.linearise``,
:mod:`firmware.spec`: the PID exactly, FLIC at zero error, SMC inside its boundary layer); the ISR
applies its output in the period it samples (no extra delay), as the loop does. The closed loop is
``C(z) G(z) / (1 + C(z) G(z))``; its poles are the roots of ``den_C den_G + num_C num_G`` (the same as
``control.feedback`` gives, tested). Feed-forward does not change them, so the PID and FLIC screen is the
same with the option ``feedforward`` on or off.

What is not screened
--------------------
SMC with its default ``phi = 0`` (the sign law of eq. 26) has no linearisation: ``u_c = k sign(sigma)`` is
discontinuous at the surface, where the sampled loop chatters instead of settling onto a pole. Such a gain
set passes the screen (:func:`is_stable` is True, :func:`closed_loop_poles` gives no poles for it) and the
simulation alone judges it: a diverging run stops early with the loop's penalty cost, so PSO tuning of the
sign law runs as it does for the others. With a boundary layer (``phi > 0``) the SMC is screened as the PD
law it is inside the layer (``firmware.smc``'s linearisation). A controller whose spec has no linearisation
is not screened either.
"""

from __future__ import annotations

import math
from functools import lru_cache

import control
import numpy as np

from firmware.registry import Firmware
from plant.arm import mass_matrix
from plant.robot import PlantParams

#: Elbow angles at which joint 1's inertia is frozen.
ELBOW_POSES = (0.0, math.pi / 2, math.pi)

#: A pole counts as unstable from this radius on (a hair inside 1 to reject marginal integrators).
MAX_POLE_RADIUS = 1.0 - 1e-9


@lru_cache(maxsize=64)
def joint_plant(plant_params: PlantParams, joint: int, q2: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH-discretised voltage -> joint angle transfer function of one joint with frozen inertia.

    Parameters
    ----------
    plant_params : PlantParams
        The plant (motors, gears, arm with payload, control period).
    joint : {0, 1}
        Joint index.
    q2 : float
        Elbow angle (rad) at which the inertia is frozen.

    Returns
    -------
    num, den : ndarray
        Polynomial coefficients in z (highest power first) of the discrete transfer function, sampling
        time ``plant_params.dt``, from python-control's ``c2d(..., method="zoh")``.
    """
    m = plant_params.motors[joint]
    n = plant_params.ratios[joint]
    inertia = mass_matrix(np.array([0.0, q2]), plant_params.arm)[joint, joint] + n * n * m.J_m
    a = np.array([[0.0, 1.0, 0.0],
                  [0.0, -n * n * m.B_m / inertia, n * m.K_m / inertia],
                  [0.0, -m.K_b * n / m.L_a, -m.R_a / m.L_a]])
    b = np.array([[0.0], [0.0], [1.0 / m.L_a]])
    c = np.array([[1.0, 0.0, 0.0]])
    sys_c = control.ss(a, b, c, np.zeros((1, 1)))
    tf = control.ss2tf(control.c2d(sys_c, plant_params.dt, method="zoh"))
    return np.asarray(tf.num[0][0], dtype=np.float64), np.asarray(tf.den[0][0], dtype=np.float64)


def closed_loop_poles(fw: Firmware, gains: np.ndarray, plant_params: PlantParams) -> list[np.ndarray]:
    """Poles of every linearised joint loop (one array per joint and frozen pose).

    The poles are the roots of ``den_C den_G + num_C num_G``, the denominator of
    ``C G / (1 + C G)``, with ``C`` the controller's linearisation (its spec's ``linearise``). Joints whose
    law has no linearisation at these options give no poles.
    """
    spec = fw.spec
    gains = np.asarray(gains, dtype=np.float64)
    poles = []
    if spec.linearise is None:
        return poles
    for joint in range(spec.n_joints):
        tf = spec.linearise(spec.joint_gains(gains, joint), fw.options, joint, plant_params.dt)
        if tf is None:
            continue
        num_c, den_c = tf
        for q2 in ELBOW_POSES if joint == 0 else ELBOW_POSES[:1]:
            num_g, den_g = joint_plant(plant_params, joint, q2)
            poles.append(np.roots(np.polyadd(np.polymul(den_c, den_g), np.polymul(num_c, num_g))))
    return poles


def is_stable(fw: Firmware, gains: np.ndarray, plant_params: PlantParams) -> bool:
    """True when all linearised closed-loop poles lie strictly inside the unit circle.

    Laws without a linearisation (SMC with the sign switching term, ``phi = 0``, its default, or a
    controller whose spec has none) are not screened: always True.
    """
    return all(np.all(np.abs(p) < MAX_POLE_RADIUS) for p in closed_loop_poles(fw, gains, plant_params))
