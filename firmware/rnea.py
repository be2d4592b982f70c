"""The chip's inverse dynamics of a serial arm: recursive Newton-Euler over a standard D-H chain, float32.

The chip carries a nominal model of the arm as float32 data (a task's data, :mod:`firmware.tasks`) and
computes ``tau = M(q) qdd + C(q, qd) qd + G(q)`` in one forward and one backward pass, in link frames, as
Corke's ``rne_dh`` (Robotics Toolbox; Craig, *Introduction to Robotics*, sec. 6.5, for the standard D-H
convention ``A_i = Rz(q_i + theta_offset) Tz(d) Tx(a) Rx(alpha)``)::

    forward, i = 1 .. n (base: w = wd = 0, vd = -gravity, which carries G):
      w_i  = R_i^T (w_{i-1} + z qd_i)
      wd_i = R_i^T (wd_{i-1} + z qdd_i + w_{i-1} x z qd_i)
      vd_i = wd_i x p_i + w_i x (w_i x p_i) + R_i^T vd_{i-1}          p_i = (a, d sin alpha, d cos alpha)
      F_i  = m_i (wd_i x c_i + w_i x (w_i x c_i) + vd_i)               c_i: COM in frame i
      N_i  = I_i wd_i + w_i x (I_i w_i)                                I_i: about the COM, frame i axes
    backward, i = n .. 1 (f, n of link n + 1 are 0):
      f_i = R_{i+1} f_{i+1} + F_i
      n_i = R_{i+1} n_{i+1} + p_i x (R_{i+1} f_{i+1}) + (p_i + c_i) x F_i + N_i
      tau_i = n_i . (0, sin alpha_i, cos alpha_i)                      (z_{i-1} in frame i)

``R_i = Rz(theta_i) Rx(alpha_i)`` maps frame ``i`` into frame ``i - 1``. Every intermediate is float32, in
the order of the C twin ``task_rnea_inverse_dynamics`` (``firmware/c/tasks.c``), which gives the same bits.

The model block (:func:`pack_model`, float32, at offset ``o`` of a task's data): ``n``, the gravity vector
``(gx, gy, gz)`` in the base frame, then per joint :data:`LINK_KEYS` (``sin alpha`` and ``cos alpha`` are
computed once on the host; a tip payload is folded into the last link's mass, COM and inertia on the host).
A drive block (:func:`pack_drives`, float32) beside it turns joint torques into the drives' commands, the
feed-forward of a task with a model (:mod:`firmware.tasks`): per joint :data:`DRIVE_KEYS`, a PMDC motor
through a gear (the armature voltage of the study's eq. 7 without its jerk terms, as
:func:`firmware.model.motor_voltage`, on the motor-side motion ``th = n q`` and the load torque
``tau_m`` at the motor: ``V = (R_a J_m / K_m) th'' + (R_a B_m / K_m) th' + R_a tau_m / K_m + K_b th'
+ (L_a B_m / K_m) th''``, with the gear's mesh loss as the plant's constant-efficiency model,
``tau_m = tau / (eta n)`` while the motor drives the link (``tau qd >= 0``), ``eta tau / n`` while the link
drives the motor) or a torque-driven joint (the command is the torque itself).
The host side (:func:`pack_model`) takes a plain description of the chain, so the firmware never sees the
plant's types: :mod:`hil.system` hands it the arm file's own links (the perfect-model assumption of the
computed-torque study) or a model a study states.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from firmware.f32math import cosf, sinf
from firmware.kernel import kernel

#: Per joint in the model block, in this order (COM and inertia about the COM in D-H frame i).
LINK_KEYS = ("a", "d", "sin_alpha", "cos_alpha", "theta_offset", "mass", "cx", "cy", "cz",
             "ixx", "iyy", "izz", "ixy", "ixz", "iyz")
(L_A, L_D, L_SA, L_CA, L_TH, L_M, L_CX, L_CY, L_CZ, L_IXX, L_IYY, L_IZZ, L_IXY, L_IXZ,
 L_IYZ) = range(len(LINK_KEYS))
N_LINK = len(LINK_KEYS)
#: Model block header: joint count and the gravity vector.
M_N, M_GX, M_GY, M_GZ = range(4)
N_HEAD = 4
#: What :func:`pack_model` reads from a chain description (each link's keys).
CHAIN_LINK_KEYS = ("a", "d", "alpha", "theta_offset", "mass", "com", "inertia")

_F0 = np.float32(0.0)


#: Per joint in the drive block: ``kind`` (:data:`DRIVE_TORQUE` or :data:`DRIVE_MOTOR`), then the motor's
#: armature resistance and inductance, torque and back-emf constants, rotor inertia, viscous friction, the
#: gear ratio and the gear's efficiency (all 0 for a torque-driven joint but ``kind``).
DRIVE_KEYS = ("kind", "R_a", "L_a", "K_m", "K_b", "J_m", "B_m", "ratio", "efficiency")
(D_KIND, D_RA, D_LA, D_KM, D_KB, D_JM, D_BM, D_N, D_ETA) = range(len(DRIVE_KEYS))
N_DRIVE = len(DRIVE_KEYS)
DRIVE_TORQUE, DRIVE_MOTOR = 0, 1
_MOTOR_KEYS = DRIVE_KEYS[1:]


def model_size(n: int) -> int:
    """Length of the model block of an ``n``-joint chain."""
    return N_HEAD + N_LINK * n


def pack_model(chain: Mapping[str, Any]) -> np.ndarray:
    """The float32 model block of a chain description (host side).

    Parameters
    ----------
    chain : mapping
        ``gravity``: ``[gx, gy, gz]`` [m/s^2] in the base frame; ``links``: one mapping per joint, base
        first, with :data:`CHAIN_LINK_KEYS` (SI: ``com`` ``[x, y, z]`` in D-H frame i, ``inertia`` the 3x3
        tensor about the COM in frame i axes); ``payload``: point mass [kg] at the tip (origin of the last
        frame), optional, default 0.

    Raises
    ------
    ValueError
        Naming the field, for a missing or unknown key, a non-finite value or a negative mass.
    """
    unknown = sorted(set(chain) - {"gravity", "links", "payload"})
    if unknown or "gravity" not in chain or "links" not in chain:
        raise ValueError(f"model: takes gravity, links and payload; got {sorted(chain)}")
    gravity = _vector(chain["gravity"], 3, "model.gravity")
    links = list(chain["links"])
    if not 1 <= len(links) <= 6:
        raise ValueError(f"model.links has {len(links)} links; allowed 1 .. 6")
    payload = float(chain.get("payload", 0.0))
    if not (np.isfinite(payload) and payload >= 0.0):
        raise ValueError(f"model.payload = {payload!r} is outside the allowed range [0, inf)")
    out = [float(len(links)), *gravity]
    for i, link in enumerate(links, start=1):
        where = f"model.links[{i}]"
        if set(link) != set(CHAIN_LINK_KEYS):
            raise ValueError(f"{where}: takes {list(CHAIN_LINK_KEYS)}; got {sorted(link)}")
        a, d, alpha, th = (_scalar(link[k], f"{where}.{k}") for k in ("a", "d", "alpha", "theta_offset"))
        m = _scalar(link["mass"], f"{where}.mass")
        if m < 0.0:
            raise ValueError(f"{where}.mass = {m!r} is outside the allowed range [0, inf)")
        c = np.array(_vector(link["com"], 3, f"{where}.com"))
        inertia = np.array(link["inertia"], dtype=np.float64)
        if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
            raise ValueError(f"{where}.inertia must be a finite 3x3 tensor; got {link['inertia']!r}")
        if i == len(links) and payload > 0.0:
            m, c, inertia = _with_point_mass(m, c, inertia, payload)
        out += [a, d, np.sin(alpha), np.cos(alpha), th, m, *c, inertia[0, 0], inertia[1, 1], inertia[2, 2],
                inertia[0, 1], inertia[0, 2], inertia[1, 2]]
    data = np.array(out, np.float32)
    data.setflags(write=False)
    return data


def pack_drives(drives: Sequence[Mapping[str, Any] | None]) -> np.ndarray:
    """The float32 drive block of the joints' drives (host side).

    Parameters
    ----------
    drives : sequence
        Per joint, base first: ``None`` for a torque-driven joint, or a mapping with every
        :data:`DRIVE_KEYS` entry but ``kind`` (SI; ``R_a, K_m, J_m, ratio`` > 0, ``efficiency`` in (0, 1],
        ``L_a, K_b, B_m`` >= 0).

    Raises
    ------
    ValueError
        Naming the joint and the field, for a missing or unknown key or a value out of its range.
    """
    drives = list(drives)
    if not 1 <= len(drives) <= 6:
        raise ValueError(f"drives: {len(drives)} joints; allowed 1 .. 6")
    out: list[float] = []
    for i, drive in enumerate(drives, start=1):
        where = f"drives[{i}]"
        if drive is None:
            out += [float(DRIVE_TORQUE)] + [0.0] * (N_DRIVE - 1)
            continue
        if set(drive) != set(_MOTOR_KEYS):
            raise ValueError(f"{where}: takes {list(_MOTOR_KEYS)} (or none: a torque-driven joint); got "
                             f"{sorted(drive)}")
        values = {k: _scalar(drive[k], f"{where}.{k}") for k in _MOTOR_KEYS}
        for k in ("R_a", "K_m", "J_m", "ratio"):
            if not values[k] > 0.0:
                raise ValueError(f"{where}.{k} = {values[k]!r} is outside the allowed range (0, inf)")
        for k in ("L_a", "K_b", "B_m"):
            if values[k] < 0.0:
                raise ValueError(f"{where}.{k} = {values[k]!r} is outside the allowed range [0, inf)")
        if not 0.0 < values["efficiency"] <= 1.0:
            raise ValueError(f"{where}.efficiency = {values['efficiency']!r} is outside the allowed range "
                             "(0, 1]")
        out += [float(DRIVE_MOTOR), *(values[k] for k in _MOTOR_KEYS)]
    data = np.array(out, np.float32)
    data.setflags(write=False)
    return data


def drive_coefficients(drives: np.ndarray, joint: int) -> tuple[float, float, float]:
    """``(c_acc, c_vel, c_tau)`` of joint ``joint``'s motor (float64 from the float32 block): the voltage per
    joint acceleration ``n J_m R_a / K_m`` [V s^2/rad], per joint rate ``n (K_b + R_a B_m / K_m)`` [V s/rad]
    and per joint load torque ``R_a / (eta n K_m)`` [V/(N m)] (the motor driving the link) of eq. 7 without
    the inductance terms, as the sliding-mode controller's equivalent control takes them.

    Raises
    ------
    ValueError
        For a torque-driven joint (it has no motor).
    """
    b = np.asarray(drives[N_DRIVE * joint:N_DRIVE * (joint + 1)], dtype=np.float64)
    if b[D_KIND] != DRIVE_MOTOR:
        raise ValueError(f"joint {joint + 1} is torque-driven: it has no motor model")
    n, jm, ra, km, kb, bm = b[D_N], b[D_JM], b[D_RA], b[D_KM], b[D_KB], b[D_BM]
    return n * jm * ra / km, n * (kb + ra * bm / km), ra / (b[D_ETA] * n * km)


def _with_point_mass(m: float, c: np.ndarray, inertia: np.ndarray,
                     mp: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Link plus a point mass ``mp`` at its frame origin: mass, COM and inertia about the new COM (exact
    parallel-axis sums, float64)."""
    mt = m + mp
    ct = m * c / mt
    dc = c - ct

    def shift(mass: float, r: np.ndarray) -> np.ndarray:
        return mass * (r @ r * np.eye(3) - np.outer(r, r))

    return mt, ct, inertia + shift(m, dc) + shift(mp, -ct)


def _scalar(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) or not np.isfinite(v):
        raise ValueError(f"{name} = {v!r} must be a finite number")
    return float(v)


def _vector(v: Sequence[Any], n: int, name: str) -> list[float]:
    if isinstance(v, str | bytes) or not hasattr(v, "__len__") or len(v) != n:
        raise ValueError(f"{name} = {v!r} must be {n} finite numbers")
    return [_scalar(x, f"{name}[{i}]") for i, x in enumerate(v)]


def _study_drives() -> np.ndarray:
    from firmware.model import NOMINAL

    return pack_drives([{"R_a": NOMINAL[f"Ra{j}"], "L_a": NOMINAL[f"La{j}"], "K_m": NOMINAL[f"Km{j}"],
                         "K_b": NOMINAL[f"Kb{j}"], "J_m": NOMINAL[f"Jm{j}"], "B_m": NOMINAL[f"Bm{j}"],
                         "ratio": NOMINAL[f"n{j}"], "efficiency": 1.0} for j in (1, 2)])


#: The study's two motors and gears as a drive block: the chip's nominal model (firmware.model, which has
#: no gear loss: efficiency 1).
STUDY_DRIVES = _study_drives()


@kernel
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@kernel
def _rot_t(ct, st, ca, sa, x, y, z):
    """``R^T v`` with ``R = Rz(theta) Rx(alpha)``: frame i-1 coordinates into frame i."""
    return ct * x + st * y, -st * ca * x + ct * ca * y + sa * z, st * sa * x - ct * sa * y + ca * z


@kernel
def _rot(ct, st, ca, sa, x, y, z):
    """``R v``: frame i coordinates into frame i-1."""
    return ct * x - st * ca * y + st * sa * z, st * x + ct * ca * y - ct * sa * z, sa * y + ca * z


@kernel
def _inertia_mul(p, o, x, y, z):
    return (p[o + L_IXX] * x + p[o + L_IXY] * y + p[o + L_IXZ] * z,
            p[o + L_IXY] * x + p[o + L_IYY] * y + p[o + L_IYZ] * z,
            p[o + L_IXZ] * x + p[o + L_IYZ] * y + p[o + L_IZZ] * z)


@kernel
def drive_command(p, o, j, qd, qdd, tau):
    """The command of joint ``j``'s drive (drive block at ``p[o:]``) for the joint's rate [rad/s],
    acceleration [rad/s^2] and load torque [N m]: the armature voltage [V] of a motor, the torque [N m] of a
    torque-driven joint (module docstring). The study's own task keeps
    :func:`firmware.model.motor_voltage` (the same equation without the mesh loss, in another float32
    operation order: its bits are the study's)."""
    b = o + N_DRIVE * j
    if p[b + D_KIND] == np.float32(DRIVE_TORQUE):
        return tau
    ra = p[b + D_RA]
    km = p[b + D_KM]
    jm = p[b + D_JM]
    bm = p[b + D_BM]
    n = p[b + D_N]
    eta = p[b + D_ETA]
    thd = n * qd
    thdd = n * qdd
    tau_m = tau / (eta * n) if tau * qd >= _F0 else eta * tau / n
    return ((ra * jm / km) * thdd + (ra * bm / km) * thd + (ra / km) * tau_m + p[b + D_KB] * thd
            + (p[b + D_LA] * bm / km) * thdd)


@kernel
def inverse_dynamics_at(p, o, q, qd, qdd, tau):
    """``tau = M(q) qdd + C(q, qd) qd + G(q)`` [N m] of the model block at ``p[o:]`` (float32 arrays of the
    block's ``n``; ``tau`` written). See the module docstring for the recursion."""
    n = q.shape[0]
    # per link: cos theta, sin theta, F (3), N (3)
    w = np.empty(8 * n, np.float32)
    wx = wy = wz = _F0
    ax = ay = az = _F0
    vx = -p[o + M_GX]
    vy = -p[o + M_GY]
    vz = -p[o + M_GZ]
    for i in range(n):
        b = o + N_HEAD + N_LINK * i
        th = q[i] + p[b + L_TH]
        ct = cosf(th)
        st = sinf(th)
        sa = p[b + L_SA]
        ca = p[b + L_CA]
        # angular acceleration before the rotation: wd + z qdd + w x z qd
        ux = ax + wy * qd[i]
        uy = ay - wx * qd[i]
        uz = az + qdd[i]
        wx, wy, wz = _rot_t(ct, st, ca, sa, wx, wy, wz + qd[i])
        ax, ay, az = _rot_t(ct, st, ca, sa, ux, uy, uz)
        px = p[b + L_A]
        py = p[b + L_D] * sa
        pz = p[b + L_D] * ca
        vx, vy, vz = _rot_t(ct, st, ca, sa, vx, vy, vz)
        t1 = _cross(ax, ay, az, px, py, pz)
        t2 = _cross(wx, wy, wz, px, py, pz)
        t3 = _cross(wx, wy, wz, t2[0], t2[1], t2[2])
        vx = t1[0] + t3[0] + vx
        vy = t1[1] + t3[1] + vy
        vz = t1[2] + t3[2] + vz
        cx = p[b + L_CX]
        cy = p[b + L_CY]
        cz = p[b + L_CZ]
        m = p[b + L_M]
        t1 = _cross(ax, ay, az, cx, cy, cz)
        t2 = _cross(wx, wy, wz, cx, cy, cz)
        t3 = _cross(wx, wy, wz, t2[0], t2[1], t2[2])
        s = 8 * i
        w[s] = ct
        w[s + 1] = st
        w[s + 2] = m * (t1[0] + t3[0] + vx)
        w[s + 3] = m * (t1[1] + t3[1] + vy)
        w[s + 4] = m * (t1[2] + t3[2] + vz)
        ia = _inertia_mul(p, b, ax, ay, az)
        iw = _inertia_mul(p, b, wx, wy, wz)
        t1 = _cross(wx, wy, wz, iw[0], iw[1], iw[2])
        w[s + 5] = ia[0] + t1[0]
        w[s + 6] = ia[1] + t1[1]
        w[s + 7] = ia[2] + t1[2]
    fx = fy = fz = _F0
    nx = ny = nz = _F0
    for i in range(n - 1, -1, -1):
        b = o + N_HEAD + N_LINK * i
        s = 8 * i
        if i < n - 1:  # link i + 1's force and moment, into frame i
            b1 = b + N_LINK
            s1 = s + 8
            fx, fy, fz = _rot(w[s1], w[s1 + 1], p[b1 + L_CA], p[b1 + L_SA], fx, fy, fz)
            nx, ny, nz = _rot(w[s1], w[s1 + 1], p[b1 + L_CA], p[b1 + L_SA], nx, ny, nz)
        sa = p[b + L_SA]
        ca = p[b + L_CA]
        px = p[b + L_A]
        py = p[b + L_D] * sa
        pz = p[b + L_D] * ca
        t1 = _cross(px, py, pz, fx, fy, fz)
        t2 = _cross(px + p[b + L_CX], py + p[b + L_CY], pz + p[b + L_CZ], w[s + 2], w[s + 3], w[s + 4])
        nx = nx + t1[0] + t2[0] + w[s + 5]
        ny = ny + t1[1] + t2[1] + w[s + 6]
        nz = nz + t1[2] + t2[2] + w[s + 7]
        fx = fx + w[s + 2]
        fy = fy + w[s + 3]
        fz = fz + w[s + 4]
        tau[i] = ny * sa + nz * ca
