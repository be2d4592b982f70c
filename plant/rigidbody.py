r"""Rigid-body dynamics of any serial chain of revolute joints, compiled: RNEA, CRBA, forward dynamics.

The chain is an :class:`plant.armfile.ArmModel` packed by :func:`pack_chain` into one flat float64 vector
that the numba kernels read (layout ``C_*`` / ``B_*`` below). The kernels write into work arrays passed in
(:func:`work_array`), so the hot ones allocate nothing; the numpy functions below are thin wrappers over the
same kernels (one source of the physics).

Model
-----
Body ``i`` is fixed to joint ``i``'s frame after its rotation ``q_i`` about the local z axis
(:mod:`plant.armfile`, "Frames"). A body position in its parent's frame is ``x_parent = R_i x_i + p_i``
with ``R_i = P_i Rz(q_i)``: ``(P_i, p_i)`` is the fixed placement of joint ``i`` in body ``i - 1`` (the
previous link's distal frame, then the joint's ``theta_offset``). Each body carries its inertia about its
frame origin ``O_i`` (not its COM, so a massless body or a payload needs no special case): mass ``m``,
first moment ``h = m c`` and rotational inertia ``I_O = I_c + m (|c|^2 E - c c^T)``. The tip payload is a
point mass added to the last body: ``m += m_p``, ``h += m_p t``, ``I_O += m_p (|t|^2 E - t t^T)``.

Recursive Newton-Euler (inverse dynamics, ``tau = M(q) qdd + C(q, qd) qd + G(q)``), in body coordinates::

    w_i = R_i^T w_{i-1} + qd_i z,    dw_i = R_i^T dw_{i-1} + (R_i^T w_{i-1}) x qd_i z + qdd_i z
    a_i = R_i^T (a_{i-1} + dw_{i-1} x p_i + w_{i-1} x (w_{i-1} x p_i)),   a_0 = -gravity
    f_i = m a_i + dw_i x h + w_i x (w_i x h),    n_i = I_O dw_i + w_i x (I_O w_i) + h x a_i
    F_i = f_i + R_{i+1} F_{i+1},   N_i = n_i + R_{i+1} N_{i+1} + p_{i+1} x (R_{i+1} F_{i+1})
    tau_i = N_i . z

(the Newton-Euler equations of a body about a moving point of it, Featherstone, "Rigid Body Dynamics
Algorithms", 2008, sec. 2.13 and 5.3). So ``C qd + G = rnea(q, qd, 0)`` and ``G = rnea(q, 0, 0)``; the
kernel's ``gscale`` (0 or 1) switches gravity off to give ``C qd`` alone.

Composite rigid bodies (the mass matrix, Featherstone sec. 6.2): body ``i``'s composite (itself and all
bodies beyond it, moved into its frame with ``h' = R h + m p``,
``I' = R I R^T + (2 (R h).p + m |p|^2) E - (R h) p^T - p (R h)^T - m p p^T``) turning at unit rate about
``z_i`` carries the momentum ``(f, n) = (z x h_c, I_c z)``; ``M_ii = n . z`` and, carried inwards like the
forces above, ``M_ji = n_j . z`` for every joint ``j < i``.

One kernel computes both (:func:`k_dynamics`): each joint's cos/sin once, the forward pass of RNEA, then
one backward pass that carries the forces and the composite bodies together, then ``M``'s off-diagonal
column sums. When every joint axis is parallel (every placement ``P_i`` a rotation about z: the planar arms,
a D-H arm with every ``alpha = 0``), :func:`pack_chain` sets the flag ``C_PLANAR`` and the kernel runs the
same recursions in 2-D: rates and moments along z, forces, first moments and accelerations in the plane,
``I_zz`` alone; this is exact (a z offset, the other inertia entries and gravity along z do not reach the
joint torques) and agrees with the 3-D recursions to rounding (tests/plant).

Forward dynamics solves ``M qdd = tau - rnea(q, qd, 0)`` by ``L D L^T``. Energies: kinetic from the body
velocities, ``sum(m v^2 / 2 + v . (w x h) + w . I_O w / 2)``; potential ``-sum(gravity . (m p_O + R h))``
in the base frame (zero with every mass at the height of the base origin).

Checked against :mod:`plant.arm`'s closed form (2-link planar) and pinocchio (every shipped arm) in
tests/plant.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from plant.armfile import ArmModel

__all__ = [
    "pack_chain",
    "chain_joints",
    "work_array",
    "inverse_dynamics",
    "bias_forces",
    "coriolis",
    "gravity",
    "mass_matrix",
    "forward_dynamics",
    "forward_kinematics",
    "kinetic_energy",
    "potential_energy",
    "k_dynamics",
    "k_forward_dynamics",
    "k_spd_solve",
]

# ---- packed chain: a header, then one block per body -----------------------------------------------------
C_N = 0  # number of joints
C_GRAV = 1  # gravity vector in the base frame (3)
C_TIP = 4  # tip point in the last body's frame (3)
C_PAYLOAD = 7  # tip point mass [kg] (already added to the last body; kept for reference)
C_PLANAR = 8  # 1: every placement P_i is a rotation about z (all joint axes parallel): the 2-D recursions
C_BODY = 9  # first body block
# offsets inside a body block
B_R = 0  # placement rotation P_i, row-major (9)
B_P = 9  # placement origin p_i (3)
B_M = 12  # mass
B_H = 13  # first moment about the body origin, m c (3)
B_I = 16  # rotational inertia about the body origin, row-major (9)
NBODY = 25
# work, per joint: rotation R_i (9, row-major), body force f_i and moment n_i (3 each), the composite's
# first moment h_c (3) and inertia times z, I_c z (3). The planar recursions fill R_i's first column
# (cos, sin), f's x and y, n's z, h_c's x and y and I_c z's z only.
W_R, W_F, W_N, W_CH, W_CIZ = 0, 9, 12, 15, 18
NWORK = 21


def _frame(rot: np.ndarray, origin: np.ndarray, r2: np.ndarray,
           p2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The composition of two frames: ``(rot, origin) * (r2, p2)``."""
    return rot @ r2, origin + rot @ p2


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _about_z(rot: np.ndarray) -> bool:
    """Whether ``rot`` is exactly a rotation about z (its z axis and z row are exactly (0, 0, 1))."""
    return bool(rot[2, 2] == 1.0 and not rot[2, :2].any() and not rot[:2, 2].any())


def pack_chain(model: ArmModel, planar: bool | None = None) -> np.ndarray:
    """Pack an arm into the flat coefficient vector the kernels read.

    Parameters
    ----------
    model : ArmModel
        From :func:`plant.armfile.load_arm`.
    planar : bool, optional
        Select the 2-D recursions (``C_PLANAR``). Default: whenever every joint placement is exactly a
        rotation about z (all joint axes parallel, as in a planar arm or a D-H arm with every ``alpha = 0``),
        where they are exact. ``False`` forces the general 3-D recursions (tests compare the two).

    Returns
    -------
    ndarray of float64
        Header (``C_*``) and one block of ``NBODY`` values per body (``B_*``), the payload in the last body.

    Raises
    ------
    ValueError
        For ``planar=True`` on a chain whose joint axes are not all parallel.
    """
    n = model.n_joints
    pc = np.zeros(C_BODY + n * NBODY)
    pc[C_N] = n
    pc[C_GRAV:C_GRAV + 3] = model.gravity
    prev = (np.eye(3), np.zeros(3))  # the base frame, where joint 1 sits
    parallel = True
    for i, joint in enumerate(model.joints):
        link = joint.link
        rot, origin = _frame(*prev, _rz(link.theta_offset), np.zeros(3))
        parallel = parallel and _about_z(rot)
        c = link.com_in_joint_frame()
        m = link.mass
        inertia = link.inertia_in_joint_frame() + m * (c @ c * np.eye(3) - np.outer(c, c))
        h = m * c
        if i == n - 1:
            tip = link.distal()[1]
            mp = model.payload
            m, h = m + mp, h + mp * tip
            inertia = inertia + mp * (tip @ tip * np.eye(3) - np.outer(tip, tip))
            pc[C_TIP:C_TIP + 3] = tip
            pc[C_PAYLOAD] = mp
        o = C_BODY + i * NBODY
        pc[o + B_R:o + B_R + 9] = rot.ravel()
        pc[o + B_P:o + B_P + 3] = origin
        pc[o + B_M] = m
        pc[o + B_H:o + B_H + 3] = h
        pc[o + B_I:o + B_I + 9] = inertia.ravel()
        prev = link.distal()
    if planar and not parallel:
        raise ValueError(f"{model.source or model.name}: planar=True, but the joint axes are not all "
                         "parallel")
    pc[C_PLANAR] = 1.0 if (parallel if planar is None else planar) else 0.0
    return pc


def chain_joints(chain: np.ndarray) -> int:
    """Number of joints of a packed chain."""
    return int(chain[C_N])


def work_array(chain: np.ndarray) -> np.ndarray:
    """A work array for the kernels of ``chain``: ``NWORK`` values per joint, ``M``, then four vectors
    (``q``, ``qd``, ``qdd`` or ``tau``, and the result)."""
    n = chain_joints(chain)
    return np.zeros(n * NWORK + n * n + 4 * n)


# ---- kernels ---------------------------------------------------------------------------------------------
# The hot kernels address every array as (base array, offset): a numba view costs a reference count (~20 ns)
# to make and to drop, more than the arithmetic of a 2-joint stage.

_FAST = {"cache": True, "error_model": "numpy"}  # no ZeroDivisionError checks; results unchanged
# inlined in numba IR where they are called: an array argument passed to a compiled call costs an atomic
# reference count each way, a stage's worth of arithmetic over a 2-joint step
_HOT = {"cache": True, "error_model": "numpy", "inline": "always"}


@numba.njit(cache=True, inline="always")
def _cross(ax: float, ay: float, az: float, bx: float, by: float,
           bz: float) -> tuple[float, float, float]:
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@numba.njit(cache=True, inline="always")
def _mul_t(work: np.ndarray, w: int, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``R^T v`` for the rotation at ``work[w:w+9]``."""
    return (work[w] * x + work[w + 3] * y + work[w + 6] * z,
            work[w + 1] * x + work[w + 4] * y + work[w + 7] * z,
            work[w + 2] * x + work[w + 5] * y + work[w + 8] * z)


@numba.njit(cache=True, inline="always")
def _mul(work: np.ndarray, w: int, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``R v`` for the rotation at ``work[w:w+9]``."""
    return (work[w] * x + work[w + 1] * y + work[w + 2] * z,
            work[w + 3] * x + work[w + 4] * y + work[w + 5] * z,
            work[w + 6] * x + work[w + 7] * y + work[w + 8] * z)


@numba.njit(cache=True, inline="always")
def _imul(chain: np.ndarray, o: int, x: float, y: float, z: float) -> tuple[float, float, float]:
    """``I_O v`` for the body block at ``chain[o:]``."""
    b = o + B_I
    return (chain[b] * x + chain[b + 1] * y + chain[b + 2] * z,
            chain[b + 3] * x + chain[b + 4] * y + chain[b + 5] * z,
            chain[b + 6] * x + chain[b + 7] * y + chain[b + 8] * z)


@numba.njit(cache=True, inline="always")
def _smul(xx: float, xy: float, xz: float, yy: float, yz: float, zz: float, x: float, y: float,
          z: float) -> tuple[float, float, float]:
    """``S v`` for the symmetric ``S`` given by its upper triangle."""
    return xx * x + xy * y + xz * z, xy * x + yy * y + yz * z, xz * x + yz * y + zz * z


@numba.njit(**_FAST)
def _rotation(chain: np.ndarray, o: int, q: float, work: np.ndarray, w: int) -> None:
    """``R_i = P_i Rz(q_i)`` of the body block at ``chain[o:]`` into ``work[w:w+9]``."""
    c, s = math.cos(q), math.sin(q)
    for r in range(3):
        p0 = chain[o + B_R + 3 * r]
        p1 = chain[o + B_R + 3 * r + 1]
        work[w + 3 * r] = p0 * c + p1 * s
        work[w + 3 * r + 1] = -p0 * s + p1 * c
        work[w + 3 * r + 2] = chain[o + B_R + 3 * r + 2]


@numba.njit(**_FAST)
def _rotations(chain: np.ndarray, q: np.ndarray, work: np.ndarray) -> None:
    """Every joint's ``R_i`` into the work array (the kinematics and velocity kernels)."""
    for i in range(int(chain[C_N])):
        _rotation(chain, C_BODY + i * NBODY, q[i], work, i * NWORK + W_R)


@numba.njit(**_HOT)
def _spatial(chain: np.ndarray, c0: int, n: int, work: np.ndarray, oq: int, oqd: int, oqdd: int,
             gscale: float, ow: int, om: int, ob: int) -> None:
    """:func:`k_dynamics` by the 3-D recursions (module notes)."""
    # forward: body velocities and accelerations, each body's force and moment (RNEA)
    wx = wy = wz = 0.0
    dwx = dwy = dwz = 0.0
    ax = -gscale * chain[c0 + C_GRAV]  # the base accelerates upwards against gravity
    ay = -gscale * chain[c0 + C_GRAV + 1]
    az = -gscale * chain[c0 + C_GRAV + 2]
    for i in range(n):
        o = c0 + C_BODY + i * NBODY
        w = ow + i * NWORK
        _rotation(chain, o, work[oq + i], work, w + W_R)
        px, py, pz = chain[o + B_P], chain[o + B_P + 1], chain[o + B_P + 2]
        # acceleration of this body's origin, in the parent's frame, then in its own
        t1x, t1y, t1z = _cross(dwx, dwy, dwz, px, py, pz)
        t2x, t2y, t2z = _cross(wx, wy, wz, px, py, pz)
        t3x, t3y, t3z = _cross(wx, wy, wz, t2x, t2y, t2z)
        ax, ay, az = _mul_t(work, w + W_R, ax + t1x + t3x, ay + t1y + t3y, az + t1z + t3z)
        wx, wy, wz = _mul_t(work, w + W_R, wx, wy, wz)
        dwx, dwy, dwz = _mul_t(work, w + W_R, dwx, dwy, dwz)
        # (R^T w_{i-1}) x (qd_i z) = qd_i (w_y, -w_x, 0)
        qdi = work[oqd + i]
        dwx += qdi * wy
        dwy -= qdi * wx
        if oqdd >= 0:
            dwz += work[oqdd + i]
        wz += qdi
        m = chain[o + B_M]
        hx, hy, hz = chain[o + B_H], chain[o + B_H + 1], chain[o + B_H + 2]
        c1x, c1y, c1z = _cross(dwx, dwy, dwz, hx, hy, hz)
        c2x, c2y, c2z = _cross(wx, wy, wz, hx, hy, hz)
        c3x, c3y, c3z = _cross(wx, wy, wz, c2x, c2y, c2z)
        work[w + W_F] = m * ax + c1x + c3x
        work[w + W_F + 1] = m * ay + c1y + c3y
        work[w + W_F + 2] = m * az + c1z + c3z
        iwx, iwy, iwz = _imul(chain, o, wx, wy, wz)
        idx, idy, idz = _imul(chain, o, dwx, dwy, dwz)
        g1x, g1y, g1z = _cross(wx, wy, wz, iwx, iwy, iwz)
        g2x, g2y, g2z = _cross(hx, hy, hz, ax, ay, az)
        work[w + W_N] = idx + g1x + g2x
        work[w + W_N + 1] = idy + g1y + g2y
        work[w + W_N + 2] = idz + g1z + g2z
    # backward, one pass for both: the forces and moments (RNEA) and the composite bodies (CRBA), each
    # carried from the child's frame into this one; the running totals are the child's
    fx = fy = fz = nx = ny = nz = 0.0
    cm = chx = chy = chz = 0.0
    cxx = cxy = cxz = cyy = cyz = czz = 0.0  # composite inertia, upper triangle (it is symmetric)
    for i in range(n - 1, -1, -1):
        o = c0 + C_BODY + i * NBODY
        w = ow + i * NWORK
        m = chain[o + B_M]
        bx, by, bz = chain[o + B_H], chain[o + B_H + 1], chain[o + B_H + 2]
        ib = o + B_I
        if i == n - 1:
            fx, fy, fz = work[w + W_F], work[w + W_F + 1], work[w + W_F + 2]
            nx, ny, nz = work[w + W_N], work[w + W_N + 1], work[w + W_N + 2]
            cm, chx, chy, chz = m, bx, by, bz
            cxx, cxy, cxz = chain[ib], chain[ib + 1], chain[ib + 2]
            cyy, cyz, czz = chain[ib + 4], chain[ib + 5], chain[ib + 8]
        else:
            r = w + NWORK + W_R  # the child's rotation and origin
            r00, r01, r02, r10, r11, r12 = work[r], work[r + 1], work[r + 2], work[r + 3], work[r + 4], \
                work[r + 5]
            r20, r21, r22 = work[r + 6], work[r + 7], work[r + 8]
            px, py, pz = chain[o + NBODY + B_P], chain[o + NBODY + B_P + 1], chain[o + NBODY + B_P + 2]
            fx, fy, fz = _mul(work, r, fx, fy, fz)
            nx, ny, nz = _mul(work, r, nx, ny, nz)
            mx, my, mz = _cross(px, py, pz, fx, fy, fz)
            fx = work[w + W_F] + fx
            fy = work[w + W_F + 1] + fy
            fz = work[w + W_F + 2] + fz
            nx = work[w + W_N] + (nx + mx)
            ny = work[w + W_N + 1] + (ny + my)
            nz = work[w + W_N + 2] + (nz + mz)
            if om >= 0:
                # the child's composite in this frame, h' = R h + m p and
                # I' = R I R^T + (2 (R h).p + m |p|^2) E - (R h) p^T - p (R h)^T - m p p^T
                hx, hy, hz = _mul(work, r, chx, chy, chz)
                # (R I R^T)_ab = r_a . (I r_b), r_a the rows of R
                v0x, v0y, v0z = _smul(cxx, cxy, cxz, cyy, cyz, czz, r00, r01, r02)
                v1x, v1y, v1z = _smul(cxx, cxy, cxz, cyy, cyz, czz, r10, r11, r12)
                v2x, v2y, v2z = _smul(cxx, cxy, cxz, cyy, cyz, czz, r20, r21, r22)
                e00, e01, e02 = r00 * v0x + r01 * v0y + r02 * v0z, r00 * v1x + r01 * v1y + r02 * v1z, \
                    r00 * v2x + r01 * v2y + r02 * v2z
                e11, e12 = r10 * v1x + r11 * v1y + r12 * v1z, r10 * v2x + r11 * v2y + r12 * v2z
                e22 = r20 * v2x + r21 * v2y + r22 * v2z
                diag = 2.0 * (hx * px + hy * py + hz * pz) + cm * (px * px + py * py + pz * pz)
                cxx = chain[ib] + (e00 + diag - (2.0 * hx * px + cm * px * px))
                cxy = chain[ib + 1] + (e01 - (hx * py + px * hy + cm * px * py))
                cxz = chain[ib + 2] + (e02 - (hx * pz + px * hz + cm * px * pz))
                cyy = chain[ib + 4] + (e11 + diag - (2.0 * hy * py + cm * py * py))
                cyz = chain[ib + 5] + (e12 - (hy * pz + py * hz + cm * py * pz))
                czz = chain[ib + 8] + (e22 + diag - (2.0 * hz * pz + cm * pz * pz))
                chx = bx + (hx + cm * px)
                chy = by + (hy + cm * py)
                chz = bz + (hz + cm * pz)
                cm = m + cm
        work[ob + i] = nz
        work[w + W_CH], work[w + W_CH + 1], work[w + W_CH + 2] = chx, chy, chz
        work[w + W_CIZ], work[w + W_CIZ + 1], work[w + W_CIZ + 2] = cxz, cyz, czz
    if om < 0:
        return
    for i in range(n):
        w = ow + i * NWORK
        # composite i turning at unit rate about z_i: momentum (z x h_c, I_c z), carried inwards
        fx, fy, fz = -work[w + W_CH + 1], work[w + W_CH], 0.0
        nx, ny, nz = work[w + W_CIZ], work[w + W_CIZ + 1], work[w + W_CIZ + 2]
        work[om + i * n + i] = nz
        for j in range(i - 1, -1, -1):
            wc = ow + (j + 1) * NWORK
            oc = c0 + C_BODY + (j + 1) * NBODY
            fx, fy, fz = _mul(work, wc + W_R, fx, fy, fz)
            nx, ny, nz = _mul(work, wc + W_R, nx, ny, nz)
            mx, my, mz = _cross(chain[oc + B_P], chain[oc + B_P + 1], chain[oc + B_P + 2], fx, fy, fz)
            nx, ny, nz = nx + mx, ny + my, nz + mz
            work[om + j * n + i] = nz
            work[om + i * n + j] = nz


@numba.njit(**_HOT)
def _planar(chain: np.ndarray, c0: int, n: int, work: np.ndarray, oq: int, oqd: int, oqdd: int, gscale: float,
            ow: int, om: int, ob: int) -> None:
    """:func:`k_dynamics` by the 2-D recursions: every axis along z, so only the in-plane components of
    forces, first moments and accelerations and the z components of rates and moments enter the torques
    (``R_i = Rz(phi_i + q_i)``; the z offsets, the out-of-plane inertia and gravity's z drop out exactly)."""
    w = dw = 0.0
    ax = -gscale * chain[c0 + C_GRAV]
    ay = -gscale * chain[c0 + C_GRAV + 1]
    for i in range(n):
        o = c0 + C_BODY + i * NBODY
        k = ow + i * NWORK
        c, s = math.cos(work[oq + i]), math.sin(work[oq + i])
        cr = chain[o + B_R] * c + chain[o + B_R + 1] * s  # R_i's first column, as _rotation has it
        sr = chain[o + B_R + 3] * c + chain[o + B_R + 4] * s
        work[k + W_R], work[k + W_R + 3] = cr, sr
        px, py = chain[o + B_P], chain[o + B_P + 1]
        # origin acceleration a + dw x p + w x (w x p) in the parent's frame, then R^T of it; with qdd = 0
        # (the bias forces) every dw is 0 in the plane, and its terms are skipped (they add exact zeros)
        ww = w * w
        tx = ax - ww * px
        ty = ay - ww * py
        if oqdd >= 0:
            tx -= dw * py
            ty += dw * px
        ax = cr * tx + sr * ty
        ay = cr * ty - sr * tx
        w += work[oqd + i]
        m = chain[o + B_M]
        hx, hy = chain[o + B_H], chain[o + B_H + 1]
        ww = w * w
        fx = m * ax - ww * hx
        fy = m * ay - ww * hy
        nz = hx * ay - hy * ax
        if oqdd >= 0:
            dw += work[oqdd + i]
            fx -= dw * hy
            fy += dw * hx
            nz += chain[o + B_I + 8] * dw
        work[k + W_F], work[k + W_F + 1], work[k + W_N + 2] = fx, fy, nz
    fx = fy = nz = 0.0
    cm = chx = chy = ci = 0.0
    for i in range(n - 1, -1, -1):
        o = c0 + C_BODY + i * NBODY
        k = ow + i * NWORK
        m, bx, by, bi = chain[o + B_M], chain[o + B_H], chain[o + B_H + 1], chain[o + B_I + 8]
        if i < n - 1:
            # the child's force and moment, and its composite, carried into this frame
            cr, sr = work[k + NWORK + W_R], work[k + NWORK + W_R + 3]
            px, py = chain[o + NBODY + B_P], chain[o + NBODY + B_P + 1]
            gx = cr * fx - sr * fy
            gy = sr * fx + cr * fy
            fx = work[k + W_F] + gx
            fy = work[k + W_F + 1] + gy
            nz = work[k + W_N + 2] + (nz + (px * gy - py * gx))
            if om >= 0:
                hx = cr * chx - sr * chy
                hy = sr * chx + cr * chy
                ci = bi + (ci + 2.0 * (hx * px + hy * py) + cm * (px * px + py * py))
                chx = bx + (hx + cm * px)
                chy = by + (hy + cm * py)
                cm = m + cm
        else:
            fx, fy, nz = work[k + W_F], work[k + W_F + 1], work[k + W_N + 2]
            cm, chx, chy, ci = m, bx, by, bi
        work[ob + i] = nz
        work[k + W_CH], work[k + W_CH + 1], work[k + W_CIZ + 2] = chx, chy, ci
    if om < 0:
        return
    for i in range(n):
        k = ow + i * NWORK
        fx, fy, nz = -work[k + W_CH + 1], work[k + W_CH], work[k + W_CIZ + 2]
        work[om + i * n + i] = nz
        for j in range(i - 1, -1, -1):
            kc = ow + (j + 1) * NWORK
            oc = c0 + C_BODY + (j + 1) * NBODY
            cr, sr = work[kc + W_R], work[kc + W_R + 3]
            fx, fy = cr * fx - sr * fy, sr * fx + cr * fy
            nz += chain[oc + B_P] * fy - chain[oc + B_P + 1] * fx
            work[om + j * n + i] = nz
            work[om + i * n + j] = nz


@numba.njit(**_HOT)
def k_dynamics(chain: np.ndarray, c0: int, n: int, work: np.ndarray, oq: int, oqd: int, oqdd: int,
               gscale: float, ow: int, om: int, ob: int) -> None:
    """Inverse dynamics and the mass matrix in one pass (each joint's cos/sin computed once).

    Parameters
    ----------
    chain : ndarray
        Holds a :func:`pack_chain` vector at offset ``c0``.
    n : int
        Its number of joints (an argument, so that a caller may make it a compile-time constant).
    work : ndarray
        Holds ``q`` at ``oq``, ``qd`` at ``oqd`` and ``qdd`` at ``oqdd`` (n values each; ``oqdd < 0``:
        ``qdd = 0``); receives ``tau = M qdd + C qd + gscale G`` at ``ob`` and, unless ``om < 0``, ``M(q)``
        row-major at ``om``; ``n * NWORK`` values at ``ow`` are scratch. One array for all of them: an
        inlined kernel whose array arguments alias costs reference counts.
    gscale : float
        1 with gravity, 0 without (``C qd`` alone).
    """
    if chain[c0 + C_PLANAR] != 0.0:
        _planar(chain, c0, n, work, oq, oqd, oqdd, gscale, ow, om, ob)
    else:
        _spatial(chain, c0, n, work, oq, oqd, oqdd, gscale, ow, om, ob)


@numba.njit(**_FAST)  # (not inlined: the n > 3 path, dead code in the n <= 3 copies)
def _solve_ldl(a: np.ndarray, oa: int, n: int, ob: int, ox: int) -> None:
    """:func:`k_spd_solve` by ``L D L^T`` (no square roots); the upper triangle receives ``L D``."""
    for j in range(n):
        rj = oa + j * n
        d = a[rj + j]
        for k in range(j):
            u = a[rj + k]  # u_jk = l_jk d_k = a_jk - sum_m u_jm l_km
            for m in range(k):
                u -= a[oa + m * n + j] * a[oa + k * n + m]
            a[oa + k * n + j] = u
            lk = u / a[oa + k * n + k]
            a[rj + k] = lk
            d -= u * lk
        a[rj + j] = d
    for i in range(n):
        s = a[ob + i]
        for k in range(i):
            s -= a[oa + i * n + k] * a[ox + k]
        a[ox + i] = s
    for i in range(n - 1, -1, -1):
        s = a[ox + i] / a[oa + i * n + i]
        for k in range(i + 1, n):
            s -= a[oa + k * n + i] * a[ox + k]
        a[ox + i] = s


@numba.njit(**_HOT)
def _solve_small(a: np.ndarray, oa: int, n: int, ob: int, ox: int) -> None:
    """:func:`k_spd_solve` for n <= 3 by the adjugate: one division, no chain of them (as plant.robot)."""
    b0 = a[ob]
    if n == 1:
        a[ox] = b0 / a[oa]
    elif n == 2:
        a00, a10, a11 = a[oa], a[oa + 2], a[oa + 3]
        b1 = a[ob + 1]
        inv = 1.0 / (a00 * a11 - a10 * a10)
        a[ox] = (a11 * b0 - a10 * b1) * inv
        a[ox + 1] = (a00 * b1 - a10 * b0) * inv
    else:
        a00, a10, a11, a20, a21, a22 = a[oa], a[oa + 3], a[oa + 4], a[oa + 6], a[oa + 7], a[oa + 8]
        b1, b2 = a[ob + 1], a[ob + 2]
        c00 = a11 * a22 - a21 * a21
        c01 = a21 * a20 - a10 * a22
        c02 = a10 * a21 - a20 * a11
        c11 = a00 * a22 - a20 * a20
        c12 = a10 * a20 - a00 * a21
        c22 = a00 * a11 - a10 * a10
        inv = 1.0 / (a00 * c00 + a10 * c01 + a20 * c02)
        a[ox] = (c00 * b0 + c01 * b1 + c02 * b2) * inv
        a[ox + 1] = (c01 * b0 + c11 * b1 + c12 * b2) * inv
        a[ox + 2] = (c02 * b0 + c12 * b1 + c22 * b2) * inv


@numba.njit(**_HOT)
def k_spd_solve(a: np.ndarray, oa: int, n: int, ob: int, ox: int) -> None:
    """Solve ``A x = b`` for symmetric positive definite ``A``: by the adjugate for n <= 3, else ``L D L^T``.

    ``A`` is row-major at ``a[oa:]`` (lower triangle and diagonal read; overwritten), ``b`` at ``a[ob:]``,
    ``x`` written to ``a[ox:]`` (``ox == ob`` allowed).
    """
    if n <= 3:
        _solve_small(a, oa, n, ob, ox)
    else:
        _solve_ldl(a, oa, n, ob, ox)


@numba.njit(**_FAST)
def k_forward_dynamics(chain: np.ndarray, work: np.ndarray) -> None:
    """``qdd = M(q)^-1 (tau - C qd - G)``: ``work`` from :func:`work_array` holds ``(q, qd, tau)`` as its
    vectors 0-2 and receives ``qdd`` as vector 3 (vector ``k`` at ``n * (NWORK + n + k)``)."""
    n = int(chain[C_N])
    om = n * NWORK
    ov = om + n * n
    k_dynamics(chain, 0, n, work, ov, ov + n, -1, 1.0, 0, om, ov + 3 * n)
    for i in range(n):
        work[ov + 3 * n + i] = work[ov + 2 * n + i] - work[ov + 3 * n + i]
    k_spd_solve(work, om, n, ov + 3 * n, ov + 3 * n)


@numba.njit(cache=True)
def k_velocities(chain: np.ndarray, q: np.ndarray, qd: np.ndarray, work: np.ndarray,
                 out: np.ndarray) -> None:
    """Body velocities in body frames: ``out[i] = (v_O, w)`` (6 values per body)."""
    n = int(chain[C_N])
    _rotations(chain, q, work)
    vx = vy = vz = wx = wy = wz = 0.0
    for i in range(n):
        o = C_BODY + i * NBODY
        w = i * NWORK
        tx, ty, tz = _cross(wx, wy, wz, chain[o + B_P], chain[o + B_P + 1], chain[o + B_P + 2])
        vx, vy, vz = _mul_t(work, w + W_R, vx + tx, vy + ty, vz + tz)
        wx, wy, wz = _mul_t(work, w + W_R, wx, wy, wz)
        wz += qd[i]
        out[i, 0], out[i, 1], out[i, 2], out[i, 3], out[i, 4], out[i, 5] = vx, vy, vz, wx, wy, wz


@numba.njit(cache=True)
def k_kinematics(chain: np.ndarray, q: np.ndarray, work: np.ndarray, pos: np.ndarray,
                 rot: np.ndarray) -> None:
    """Base-frame origin ``pos[i]`` and rotation ``rot[i]`` of every body frame, then the tip (row n)."""
    n = int(chain[C_N])
    _rotations(chain, q, work)
    for i in range(n):
        o = C_BODY + i * NBODY
        w = i * NWORK
        for r in range(3):
            if i == 0:
                pos[0, r] = chain[o + B_P + r]
            else:
                s = pos[i - 1, r]
                for k in range(3):
                    s += rot[i - 1, r, k] * chain[o + B_P + k]
                pos[i, r] = s
            for c in range(3):
                if i == 0:
                    rot[0, r, c] = work[w + W_R + 3 * r + c]
                else:
                    s = 0.0
                    for k in range(3):
                        s += rot[i - 1, r, k] * work[w + W_R + 3 * k + c]
                    rot[i, r, c] = s
    for r in range(3):
        s = pos[n - 1, r]
        for k in range(3):
            s += rot[n - 1, r, k] * chain[C_TIP + k]
        pos[n, r] = s
        for c in range(3):
            rot[n, r, c] = rot[n - 1, r, c]


# ---- numpy wrappers ----------------------------------------------------------------------------------------

def _vec(chain: np.ndarray, x: np.ndarray | list[float], name: str) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    n = chain_joints(chain)
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be {n} finite values (one per joint), got {x!r}")
    return a


def _dynamics(chain: np.ndarray, q: np.ndarray | list[float], qd: np.ndarray | list[float],
              qdd: np.ndarray | list[float], gscale: float) -> tuple[np.ndarray, np.ndarray]:
    """``(M qdd + C qd + gscale G, M)`` from :func:`k_dynamics`."""
    n = chain_joints(chain)
    work = work_array(chain)
    om = n * NWORK
    ov = om + n * n
    for k, (v, name) in enumerate(((q, "q"), (qd, "qd"), (qdd, "qdd"))):
        work[ov + k * n:ov + k * n + n] = _vec(chain, v, name)
    k_dynamics(chain, 0, n, work, ov, ov + n, ov + 2 * n, gscale, 0, om, ov + 3 * n)
    return work[ov + 3 * n:].copy(), work[om:ov].reshape(n, n).copy()


def inverse_dynamics(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """Joint torques ``tau = M(q) qdd + C(q, qd) qd + G(q)`` [N m].

    Parameters
    ----------
    q, qd, qdd : array_like, shape (n,)
        Joint angles [rad], rates [rad/s] and accelerations [rad/s^2].
    chain : ndarray
        From :func:`pack_chain`.

    Returns
    -------
    ndarray, shape (n,)
    """
    return _dynamics(chain, q, qd, qdd, 1.0)[0]


def bias_forces(q: np.ndarray, qd: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """``C(q, qd) qd + G(q)`` [N m]: the torques that hold the chain at zero acceleration."""
    return inverse_dynamics(q, qd, np.zeros(chain_joints(chain)), chain)


def coriolis(q: np.ndarray, qd: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """Coriolis and centrifugal torques ``C(q, qd) qd`` [N m]."""
    return _dynamics(chain, q, qd, np.zeros(chain_joints(chain)), 0.0)[0]


def gravity(q: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """Gravity torques ``G(q)`` [N m] (the torques that hold the chain still)."""
    n = chain_joints(chain)
    return inverse_dynamics(q, np.zeros(n), np.zeros(n), chain)


def mass_matrix(q: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """Joint-space inertia matrix ``M(q)`` (n x n, symmetric positive definite) [kg m^2]."""
    n = chain_joints(chain)
    return _dynamics(chain, q, np.zeros(n), np.zeros(n), 0.0)[1]


def forward_dynamics(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """Joint accelerations ``qdd = M(q)^-1 (tau - C(q, qd) qd - G(q))`` [rad/s^2]."""
    n = chain_joints(chain)
    work = work_array(chain)
    ov = n * NWORK + n * n
    for k, (v, name) in enumerate(((q, "q"), (qd, "qd"), (tau, "tau"))):
        work[ov + k * n:ov + k * n + n] = _vec(chain, v, name)
    k_forward_dynamics(chain, work)
    return work[ov + 3 * n:].copy()


def forward_kinematics(q: np.ndarray, chain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every joint frame and the tip in the base frame.

    Returns
    -------
    positions : ndarray, shape (n + 1, 3)
        Origins of the joint frames (on each joint axis) [m], then the tip.
    rotations : ndarray, shape (n + 1, 3, 3)
        Orientations of the joint frames after their rotation, then the tip's (the last link's).
    """
    n = chain_joints(chain)
    pos, rot = np.zeros((n + 1, 3)), np.zeros((n + 1, 3, 3))
    k_kinematics(chain, _vec(chain, q, "q"), work_array(chain), pos, rot)
    return pos, rot


def kinetic_energy(q: np.ndarray, qd: np.ndarray, chain: np.ndarray) -> float:
    """Kinetic energy of the links and the payload [J], from the body velocities (not from ``M``)."""
    n = chain_joints(chain)
    vel = np.zeros((n, 6))
    k_velocities(chain, _vec(chain, q, "q"), _vec(chain, qd, "qd"), work_array(chain), vel)
    e = 0.0
    for i in range(n):
        o = C_BODY + i * NBODY
        v, w = vel[i, :3], vel[i, 3:]
        inertia = chain[o + B_I:o + B_I + 9].reshape(3, 3)
        h = chain[o + B_H:o + B_H + 3]
        e += 0.5 * chain[o + B_M] * v @ v + v @ np.cross(w, h) + 0.5 * w @ inertia @ w
    return float(e)


def potential_energy(q: np.ndarray, chain: np.ndarray) -> float:
    """Gravitational potential energy [J], zero with every mass at the height of the base origin."""
    pos, rot = forward_kinematics(q, chain)
    g = chain[C_GRAV:C_GRAV + 3]
    e = 0.0
    for i in range(chain_joints(chain)):
        o = C_BODY + i * NBODY
        e -= g @ (chain[o + B_M] * pos[i] + rot[i] @ chain[o + B_H:o + B_H + 3])
    return float(e)
