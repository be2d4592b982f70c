r"""Rigid-body dynamics of the 2-DOF revolute-revolute arm in the vertical plane.

Geometry (docs/contracts.md): ``q1`` is link 1's angle from the horizontal +x axis, ``q2`` link 2's angle
relative to link 1, both counter-clockwise; gravity acts along -y. Each link's centre of mass
``c_i = (c_ix, c_iy)`` is given in that link's own frame (x along the link, y 90 degrees counter-clockwise
from it). The payload is a point mass ``m_p`` at the tip of link 2, ``(l2, 0)`` in link 2's frame.

Derivation (Lagrangian)
-----------------------
Link 2 and the payload form one body hinged at joint 2, with mass ``m2' = m2 + m_p``, first moment about
joint 2 ``h = m2 c2 + m_p (l2, 0)`` and inertia about joint 2 ``I2 = I_zz2 + m2 |c2|^2 + m_p l2^2``; link 1
has ``I1 = I_zz1 + m1 |c1|^2`` about joint 1. With ``a(q2) = l1 (h_x cos q2 - h_y sin q2)`` the kinetic
energy is ``T = 1/2 qd^T M(q) qd`` with::

    M11 = I1 + I2 + m2' l1^2 + 2 a,   M12 = I2 + a,   M22 = I2

and the potential energy ``V = g [m1 (c1x sin q1 + c1y cos q1) + m2' l1 sin q1
+ h_x sin(q1+q2) + h_y cos(q1+q2)]``. Euler-Lagrange gives ``M qdd + C(q, qd) qd + G(q) = tau`` with
``b = da/dq2 = -l1 (h_x sin q2 + h_y cos q2)``::

    (C qd)_1 = b (2 qd1 qd2 + qd2^2),     (C qd)_2 = -b qd1^2
    G_1 = g [m1 (c1x cos q1 - c1y sin q1) + m2' l1 cos q1 + h_x cos(q1+q2) - h_y sin(q1+q2)]
    G_2 = g [h_x cos(q1+q2) - h_y sin(q1+q2)]

The tests re-derive all of this symbolically with sympy from the point-mass/inertia positions.

Relation to the study's eq. (1a, 1b)
------------------------------------
With ``m_p = 0`` (``h = m2 c2``) the inertia-matrix and Coriolis/centrifugal terms above are exactly the
printed ones (the printed ``th1'^2`` coefficient of tau2 lacks a '+' between its two terms: it is
``m2 l1 (c_m2y cos th2 + c_m2x sin th2) = -b``). The printed gravity terms are not; the typos are:

* tau1, link-2 term: printed ``- l1 cos th1``; the correct sign is ``+ m2 l1 g cos th1`` (link 2's mass is
  carried out along link 1, so it adds to joint 1's gravity torque).
* tau1, link-2 term: printed ``+ c_m2y sin(th1+th2)``; correct ``- c_m2y sin(th1+th2)`` for the y
  convention that the printed inertia terms use (their ``- 2 m2 l1 c_m2y sin th2`` fixes y as
  counter-clockwise from the link). The printed link-1 term ``+ c_m1y sin th1`` has the same sign slip
  (harmless: ``c_m1y = 0`` in Table 2).
* tau2: printed ``g m2 (c_m2y sin(th1+th2) - c_m2x cos(th1+th2))`` is the negative of the correct
  ``g m2 (c_m2x cos(th1+th2) - c_m2y sin(th1+th2))``: with link 2 horizontal (th1+th2 = 0) gravity must
  pull it down, i.e. a positive torque is needed to hold it, as tau1's own link-2 term says.

Kernels
-------
The numba kernels :func:`k_mass`, :func:`k_coriolis`, :func:`k_gravity` take scalars and the packed
coefficient vector from :func:`pack_arm` (indices ``ARM_*``); the plant step calls them directly and the
numpy functions below are thin wrappers, so there is one source of the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

__all__ = [
    "ArmParams",
    "pack_arm",
    "mass_matrix",
    "coriolis",
    "gravity",
    "inverse_dynamics",
    "forward_dynamics",
    "forward_kinematics",
    "potential_energy",
    "kinetic_energy",
    "k_mass",
    "k_coriolis",
    "k_gravity",
    "k_potential",
    "NARM",
]

# Indices into the packed arm coefficient vector (also the first NARM entries of the plant's pcoef).
ARM_I1 = 0  # I_zz1 + m1 |c1|^2, link 1 about joint 1
ARM_I2 = 1  # I_zz2 + m2 |c2|^2 + m_p l2^2, link 2 + payload about joint 2
ARM_M2L1SQ = 2  # (m2 + m_p) l1^2
ARM_L1HX = 3  # l1 h_x
ARM_L1HY = 4  # l1 h_y
ARM_G_M1CX = 5  # g m1 c1x
ARM_G_M1CY = 6  # g m1 c1y
ARM_G_M2L1 = 7  # g (m2 + m_p) l1
ARM_G_HX = 8  # g h_x
ARM_G_HY = 9  # g h_y
NARM = 10


@dataclass(frozen=True)
class ArmParams:
    """Arm parameters (SI). Defaults are the study's Table 2.

    Parameters
    ----------
    l1, l2 : float
        Link lengths [m] (joint to joint, joint 2 to tip).
    m1, m2 : float
        Link masses [kg].
    c1x, c1y, c2x, c2y : float
        Centres of mass in each link's own frame [m] (x along the link, y counter-clockwise normal).
    Izz1, Izz2 : float
        Inertia of each link about its centre of mass, about the joint axis [kg m^2]. The study tabulates
        only I_xx and I_yy; for a link lying along x the in-plane bending inertia is I_yy, so the defaults
        use ``I_zz = I_yy`` (5.727e-3 and 3.634e-3 kg m^2).
    payload : float
        Point mass at the tip of link 2 [kg] (the study's 0, 100, 200, 300 g experiments).
    g : float
        Gravitational acceleration [m/s^2], acting along -y. 0 is allowed (e.g. free-motor tests).
    """

    l1: float = 0.23
    l2: float = 0.25
    m1: float = 0.91335
    m2: float = 0.36375
    c1x: float = 0.11950
    c1y: float = 0.0
    c2x: float = 0.11945
    c2y: float = -0.00110
    Izz1: float = 5.727e-3
    Izz2: float = 3.634e-3
    payload: float = 0.0
    g: float = 9.81

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, int | float) and math.isfinite(v)):
                raise ValueError(f"ArmParams.{f.name} = {v!r} must be a finite number")
        for name in ("l1", "l2"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"ArmParams.{name} = {getattr(self, name)!r} is outside (0, inf) m")
        for name in ("m1", "m2", "Izz1", "Izz2", "payload", "g"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"ArmParams.{name} = {getattr(self, name)!r} is outside [0, inf)")
        for name in ("c1x", "c1y", "c2x", "c2y"):
            if abs(getattr(self, name)) > 10.0 * (self.l1 + self.l2):
                raise ValueError(
                    f"ArmParams.{name} = {getattr(self, name)!r} is outside [-10 (l1+l2), 10 (l1+l2)] m")


def pack_arm(p: ArmParams) -> np.ndarray:
    """Pack the arm into the coefficient vector the kernels read (indices ``ARM_*``)."""
    m2t = p.m2 + p.payload
    hx = p.m2 * p.c2x + p.payload * p.l2
    hy = p.m2 * p.c2y
    ac = np.empty(NARM)
    ac[ARM_I1] = p.Izz1 + p.m1 * (p.c1x**2 + p.c1y**2)
    ac[ARM_I2] = p.Izz2 + p.m2 * (p.c2x**2 + p.c2y**2) + p.payload * p.l2**2
    ac[ARM_M2L1SQ] = m2t * p.l1**2
    ac[ARM_L1HX] = p.l1 * hx
    ac[ARM_L1HY] = p.l1 * hy
    ac[ARM_G_M1CX] = p.g * p.m1 * p.c1x
    ac[ARM_G_M1CY] = p.g * p.m1 * p.c1y
    ac[ARM_G_M2L1] = p.g * m2t * p.l1
    ac[ARM_G_HX] = p.g * hx
    ac[ARM_G_HY] = p.g * hy
    return ac


@numba.njit(cache=True)
def k_mass(c2: float, s2: float, ac: np.ndarray) -> tuple[float, float, float]:
    """Mass matrix entries ``(M11, M12, M22)`` from ``cos q2, sin q2``."""
    a = ac[ARM_L1HX] * c2 - ac[ARM_L1HY] * s2
    m22 = ac[ARM_I2]
    m12 = m22 + a
    m11 = ac[ARM_I1] + ac[ARM_M2L1SQ] + m22 + 2.0 * a
    return m11, m12, m22


@numba.njit(cache=True)
def k_coriolis(c2: float, s2: float, qd1: float, qd2: float, ac: np.ndarray) -> tuple[float, float]:
    """Coriolis/centrifugal vector ``C(q, qd) qd`` from ``cos q2, sin q2`` and the joint rates."""
    b = -(ac[ARM_L1HX] * s2 + ac[ARM_L1HY] * c2)
    return b * (2.0 * qd1 * qd2 + qd2 * qd2), -b * qd1 * qd1


@numba.njit(cache=True)
def k_gravity(c1: float, s1: float, c12: float, s12: float, ac: np.ndarray) -> tuple[float, float]:
    """Gravity vector ``G(q)`` from the cosines/sines of ``q1`` and ``q1 + q2``."""
    g2 = ac[ARM_G_HX] * c12 - ac[ARM_G_HY] * s12
    g1 = ac[ARM_G_M1CX] * c1 - ac[ARM_G_M1CY] * s1 + ac[ARM_G_M2L1] * c1 + g2
    return g1, g2


@numba.njit(cache=True)
def k_potential(q1: float, q2: float, ac: np.ndarray) -> float:
    """Potential energy ``V(q)`` [J], zero with every mass on the x axis."""
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    return (ac[ARM_G_M1CX] * s1 + ac[ARM_G_M1CY] * c1 + ac[ARM_G_M2L1] * s1
            + ac[ARM_G_HX] * s12 + ac[ARM_G_HY] * c12)


def _q(q: np.ndarray | tuple[float, float], name: str = "q") -> np.ndarray:
    a = np.asarray(q, dtype=np.float64)
    if a.shape != (2,):
        raise ValueError(f"{name} must have shape (2,), got {a.shape}")
    return a


def mass_matrix(q: np.ndarray, p: ArmParams) -> np.ndarray:
    """Joint-space inertia matrix ``M(q)`` (2x2, symmetric positive definite) [kg m^2]."""
    q = _q(q)
    m11, m12, m22 = k_mass(math.cos(q[1]), math.sin(q[1]), pack_arm(p))
    return np.array([[m11, m12], [m12, m22]])


def coriolis(q: np.ndarray, qd: np.ndarray, p: ArmParams) -> np.ndarray:
    """Coriolis and centrifugal torque vector ``C(q, qd) qd`` [N m]."""
    q, qd = _q(q), _q(qd, "qd")
    return np.array(k_coriolis(math.cos(q[1]), math.sin(q[1]), qd[0], qd[1], pack_arm(p)))


def gravity(q: np.ndarray, p: ArmParams) -> np.ndarray:
    """Gravity torque vector ``G(q) = dV/dq`` [N m] (the torque needed to hold the arm still)."""
    q = _q(q)
    s = q[0] + q[1]
    return np.array(k_gravity(math.cos(q[0]), math.sin(q[0]), math.cos(s), math.sin(s), pack_arm(p)))


def inverse_dynamics(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p: ArmParams) -> np.ndarray:
    """Joint torques ``tau = M(q) qdd + C(q, qd) qd + G(q)`` [N m]."""
    return mass_matrix(q, p) @ _q(qdd, "qdd") + coriolis(q, qd, p) + gravity(q, p)


def forward_dynamics(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, p: ArmParams) -> np.ndarray:
    """Joint accelerations ``qdd = M(q)^-1 (tau - C(q, qd) qd - G(q))`` [rad/s^2]."""
    return np.linalg.solve(mass_matrix(q, p), _q(tau, "tau") - coriolis(q, qd, p) - gravity(q, p))


def forward_kinematics(q: np.ndarray, p: ArmParams) -> np.ndarray:
    """Tip position ``(x, y)`` [m] of link 2 in the base frame."""
    q = _q(q)
    s = q[0] + q[1]
    return np.array([p.l1 * math.cos(q[0]) + p.l2 * math.cos(s), p.l1 * math.sin(q[0]) + p.l2 * math.sin(s)])


def potential_energy(q: np.ndarray, p: ArmParams) -> float:
    """Gravitational potential energy ``V(q)`` [J] (zero with every mass on the x axis)."""
    q = _q(q)
    return float(k_potential(q[0], q[1], pack_arm(p)))


def kinetic_energy(q: np.ndarray, qd: np.ndarray, p: ArmParams) -> float:
    """Kinetic energy of the links and payload, ``qd^T M(q) qd / 2`` [J]."""
    qd = _q(qd, "qd")
    return float(0.5 * qd @ mass_matrix(q, p) @ qd)
