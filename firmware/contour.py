"""Cartesian contour tasks of a planar 3R arm (reference/peer-3r-position-domain.md, section 3), float32.

The tip ``P(s)`` runs along a straight line or a circle with its orientation held at ``phi``; the path
parameter is the quintic rest-to-rest profile ``s(u) = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T`` (section 3.2,
[RECON]: it is the profile that gives Table 3's peak joint speeds). Per tick the chip computes::

    W   = P(s) - l3 (cos phi, sin phi)                       wrist point
    q2  = atan2(+sqrt(1 - c2^2), c2),  c2 = (|W|^2 - l1^2 - l2^2) / (2 l1 l2)     the q2 > 0 branch
    q1  = angle(W) - atan2(l2 sin q2, l1 + l2 cos q2),   q3 = phi - q1 - q2
    qd  = J^-1 v,   qdd = J^-1 (a - Jdot qd)                 (J of the 2R wrist; qd3 = -qd1 - qd2)

with ``v = P_s sd``, ``a = P_ss sd^2 + P_s sdd``. Unwrapping without state: ``angle(W)`` is taken relative
to a guide angle ``g(s) = guide0 + guide_rate s`` (the direction of the start wrist point for the line;
``theta0 + 2 pi turns s``, the direction of the tip from the circle's centre, for the circle), as
``g + atan2(u_g x W, u_g . W)``, continuous while ``W`` stays within 90 degrees of ``u_g``; the factory
checks the whole task on the host and refuses a contour where it does not.

The position-domain reference (hook ``"position_reference"``, section 3.4): a table over the master angle,
computed on the host in float64 (the chip carries it in flash, as it carries the geometry) with the slaves'
``q_i(q_m)`` and ``q'_i(q_m) = (dq_i/ds) / (dq_1/ds)`` at ``table_points`` equally spaced master angles;
the kernel interpolates ``q_i`` by cubic Hermite on those slopes and ``q'_i`` linearly, and holds the end
values outside the table ([ASSUMPTION], section 3.4). ``q1`` must rise strictly along the contour (the
mapping of section 2.2 needs it): refused otherwise.

Data layout: :data:`CONTOUR_KEYS`, then ``hold[3]`` (the joint torques that hold the arm at the home pose,
N m: the host computes them from the arm file, :mod:`hil.system`; the bumpless start of a controller reads
them, section 2.5 item 4), then the table ``q2[N], q3[N], q2'[N], q3'[N]``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware.f32math import atan2f, cosf, sinf, sqrtf
from firmware.kernel import kernel
from firmware.spec import DT_S
from firmware.tasks import two_link_rates

CONTOUR_KEYS = ("l1", "l2", "l3", "phi", "shape", "x0", "y0", "x1", "y1", "xc", "yc", "radius", "theta0",
                "turns", "seconds", "guide0", "guide_rate", "n_table", "qm0", "dqm")
(C_L1, C_L2, C_L3, C_PHI, C_SHAPE, C_X0, C_Y0, C_X1, C_Y1, C_XC, C_YC, C_R, C_TH0, C_TURNS, C_T, C_G0, C_GR,
 C_NTAB, C_QM0, C_DQM) = range(len(CONTOUR_KEYS))
C_HOLD = len(CONTOUR_KEYS)
N_JOINTS = 3
C_TABLE = C_HOLD + N_JOINTS
SHAPES = {"line": 0, "circle": 1}
DEFAULT_TABLE_POINTS = 512

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_F3 = np.float32(3.0)
_TWO_PI = np.float32(2.0 * math.pi)
_DT = np.float32(DT_S)


@kernel
def contour_path(p, s):
    """Tip point, first and second derivative in ``s``: ``(x, y, xs, ys, xss, yss)`` [m]."""
    if p[C_SHAPE] == _F0:
        dx = p[C_X1] - p[C_X0]
        dy = p[C_Y1] - p[C_Y0]
        return p[C_X0] + s * dx, p[C_Y0] + s * dy, dx, dy, _F0, _F0
    w = _TWO_PI * p[C_TURNS]
    th = p[C_TH0] + w * s
    c = cosf(th)
    sn = sinf(th)
    rad = p[C_R]
    return (p[C_XC] + rad * c, p[C_YC] + rad * sn, -rad * w * sn, rad * w * c, -rad * w * w * c,
            -rad * w * w * sn)


@kernel
def contour_ik(p, s, x, y):
    """Joint angles ``(q1, q2, q3)`` of tip ``(x, y)`` at path parameter ``s`` (the guide angle's), q2 > 0."""
    l1 = p[C_L1]
    l2 = p[C_L2]
    phi = p[C_PHI]
    wx = x - p[C_L3] * cosf(phi)
    wy = y - p[C_L3] * sinf(phi)
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (_F2 * l1 * l2)
    q2 = atan2f(sqrtf(_F1 - c2 * c2), c2)
    g = p[C_G0] + p[C_GR] * s
    cg = cosf(g)
    sg = sinf(g)
    aw = g + atan2f(cg * wy - sg * wx, cg * wx + sg * wy)
    q1 = aw - atan2f(l2 * sinf(q2), l1 + l2 * cosf(q2))
    return q1, q2, phi - q1 - q2


@kernel
def contour_reference(p, k, r):
    """The task's reference block at tick ``k`` (:mod:`firmware.tasks`): q, qd, qdd of the three joints."""
    n_ticks = np.int64(p[C_T] / _DT + np.float32(0.5))
    kk = k if k < n_ticks else n_ticks
    if kk < 0:
        kk = 0
    u = np.float32(kk) / np.float32(n_ticks)
    t_total = p[C_T]
    s = u * u * u * (np.float32(10.0) + u * (np.float32(-15.0) + np.float32(6.0) * u))
    sd = np.float32(30.0) * u * u * (_F1 - u) * (_F1 - u) / t_total
    sdd = np.float32(60.0) * u * (_F1 - u) * (_F1 - _F2 * u) / (t_total * t_total)
    x, y, xs, ys, xss, yss = contour_path(p, s)
    q1, q2, q3 = contour_ik(p, s, x, y)
    vx = xs * sd
    vy = ys * sd
    ax = xss * sd * sd + xs * sdd
    ay = yss * sd * sd + ys * sdd
    # the wrist moves as the tip (phi is constant): links 1 and 2 are a 2R arm
    qd1, qd2, qdd1, qdd2 = two_link_rates(p[C_L1], p[C_L2], q1, q2, vx, vy, ax, ay)
    r[0], r[1], r[2] = q1, q2, q3
    r[3], r[4], r[5] = qd1, qd2, -qd1 - qd2
    r[6], r[7], r[8] = qdd1, qdd2, -qdd1 - qdd2


@kernel
def contour_position_reference(p, qm, out):
    """Hook ``"position_reference"``: the slaves' ``q_d(q_m)`` in ``out[0:2]`` [rad] and ``q'_d(q_m)`` in
    ``out[2:4]`` [rad/rad] at master angle ``qm`` (float32): Hermite / linear in the table, ends held."""
    n_tab = np.int64(p[C_NTAB])
    h = p[C_DQM]
    u = (qm - p[C_QM0]) / h
    if not u > _F0:  # also a NaN angle: the start values
        i = np.int64(0)
        t = _F0
    elif u >= np.float32(n_tab - 1):
        i = n_tab - 2
        t = _F1
    else:
        i = np.int64(u)
        t = u - np.float32(i)
    t2 = t * t
    t3 = t2 * t
    h00 = _F2 * t3 - _F3 * t2 + _F1
    h10 = t3 - _F2 * t2 + t
    h01 = _F3 * t2 - _F2 * t3
    h11 = t3 - t2
    for j in range(2):
        oq = C_TABLE + j * n_tab + i
        od = C_TABLE + (2 + j) * n_tab + i
        d0 = p[od]
        d1 = p[od + 1]
        out[j] = h00 * p[oq] + h10 * (d0 * h) + h01 * p[oq + 1] + h11 * (d1 * h)
        out[2 + j] = d0 + t * (d1 - d0)


# ------------------------------------------------------------------------------------------------ host side
def _ik64(geo: dict[str, float], x: np.ndarray, y: np.ndarray, guide: np.ndarray) -> np.ndarray:
    """float64 twin of :func:`contour_ik` over arrays: (3, len) joint angles."""
    l1, l2, l3, phi = geo["l1"], geo["l2"], geo["l3"], geo["phi"]
    wx, wy = x - l3 * math.cos(phi), y - l3 * math.sin(phi)
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    q2 = np.arctan2(np.sqrt(np.clip(1 - c2 * c2, 0, None)), c2)
    aw = guide + np.arctan2(np.cos(guide) * wy - np.sin(guide) * wx, np.cos(guide) * wx + np.sin(guide) * wy)
    q1 = aw - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.array([q1, q2, phi - q1 - q2])


def _path64(geo: dict[str, float], s: np.ndarray) -> tuple[np.ndarray, ...]:
    """float64 twin of :func:`contour_path`: x, y, xs, ys."""
    if geo["shape"] == 0:
        dx, dy = geo["x1"] - geo["x0"], geo["y1"] - geo["y0"]
        return geo["x0"] + s * dx, geo["y0"] + s * dy, np.full_like(s, dx), np.full_like(s, dy)
    w = 2 * math.pi * geo["turns"]
    th = geo["theta0"] + w * s
    r = geo["radius"]
    return geo["xc"] + r * np.cos(th), geo["yc"] + r * np.sin(th), -r * w * np.sin(th), r * w * np.cos(th)


def _dq_ds(geo: dict[str, float], q: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """(3, len) geometric joint slopes dq/ds = J^-1 dP/ds."""
    l1, l2 = geo["l1"], geo["l2"]
    q1, q12 = q[0], q[0] + q[1]
    j11, j12 = -l1 * np.sin(q1) - l2 * np.sin(q12), -l2 * np.sin(q12)
    j21, j22 = l1 * np.cos(q1) + l2 * np.cos(q12), l2 * np.cos(q12)
    det = j11 * j22 - j12 * j21
    d1 = (j22 * xs - j12 * ys) / det
    d2 = (j11 * ys - j21 * xs) / det
    return np.array([d1, d2, -d1 - d2])


def _pair(task: str, params: dict[str, Any], key: str) -> tuple[float, float]:
    v = params.get(key)
    if not (isinstance(v, list | tuple) and len(v) == 2 and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
        raise ValueError(f"task {task!r}: {key} = {v!r} must be two finite numbers [x, y] (m)")
    return float(v[0]), float(v[1])


def _num(task: str, params: dict[str, Any], key: str, lo: float, hi: float, default: float | None = None,
         open_lo: bool = False) -> float:
    v = params.get(key, default)
    ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    if not ok or not ((lo < v) if open_lo else (lo <= v)) or not v <= hi:
        raise ValueError(f"task {task!r}: {key} = {v!r} is outside the allowed range "
                         f"{'(' if open_lo else '['}{lo}, {hi}]")
    return float(v)


def contour_data(name: str, params: dict[str, Any]) -> tuple[np.ndarray, str]:
    """The task data (float32, read-only) of a contour and its one-line summary.

    Parameters
    ----------
    name : str
        The task's name (for the messages).
    params : dict
        ``contour`` (``"line"`` or ``"circle"``), ``links`` (``[l1, l2, l3]`` m), ``phi`` (rad), ``seconds``;
        for a line ``start`` and ``end`` (``[x, y]`` m); for a circle ``center`` (``[x, y]`` m), ``radius``
        (m), ``start_angle`` (rad, default 0) and ``turns`` (default 1, > 0: counter-clockwise);
        optionally ``table_points`` (2 .. 4096, default 512) and ``hold`` (three torques, N m, default 0).

    Raises
    ------
    ValueError
        Naming the parameter, for a missing, unknown or out-of-range one; for a contour out of reach, one
        the stateless unwrapping cannot follow, or one along which the master angle q1 does not rise
        strictly.
    """
    common = {"contour", "links", "phi", "seconds", "table_points", "hold"}
    shape = params.get("contour")
    if shape not in SHAPES:
        raise ValueError(f"task {name!r}: contour = {shape!r} is not one of {list(SHAPES)}")
    own = {"line": {"start", "end"}, "circle": {"center", "radius", "start_angle", "turns"}}[shape]
    unknown = sorted(set(params) - common - own)
    if unknown:
        raise ValueError(f"task {name!r}: unknown parameters {unknown} for a {shape}; it takes "
                         f"{sorted(common | own)}")
    links = params.get("links")
    if not (isinstance(links, list | tuple) and len(links) == 3 and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0
            for v in links)):
        raise ValueError(f"task {name!r}: links = {links!r} must be three lengths > 0 (m)")
    geo: dict[str, float] = dict.fromkeys(CONTOUR_KEYS, 0.0)
    geo.update(l1=float(links[0]), l2=float(links[1]), l3=float(links[2]), shape=float(SHAPES[shape]),
               phi=_num(name, params, "phi", -2 * math.pi, 2 * math.pi),
               seconds=_num(name, params, "seconds", DT_S, 3600.0))
    n_tab = params.get("table_points", DEFAULT_TABLE_POINTS)
    if isinstance(n_tab, bool) or not isinstance(n_tab, int) or not 2 <= n_tab <= 4096:
        raise ValueError(f"task {name!r}: table_points = {n_tab!r} is outside the allowed range 2..4096")
    hold = params.get("hold", [0.0] * N_JOINTS)
    if not (isinstance(hold, list | tuple) and len(hold) == N_JOINTS and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in hold)):
        raise ValueError(f"task {name!r}: hold = {hold!r} must be {N_JOINTS} finite torques (N m)")
    if shape == "line":
        geo["x0"], geo["y0"] = _pair(name, params, "start")
        geo["x1"], geo["y1"] = _pair(name, params, "end")
        if (geo["x0"], geo["y0"]) == (geo["x1"], geo["y1"]):
            raise ValueError(f"task {name!r}: start = end = {params['start']}: the line has no length")
        wx0 = geo["x0"] - geo["l3"] * math.cos(geo["phi"])
        wy0 = geo["y0"] - geo["l3"] * math.sin(geo["phi"])
        geo["guide0"], geo["guide_rate"] = math.atan2(wy0, wx0), 0.0
        summary = (f"tip line {list(params['start'])} -> {list(params['end'])} m at phi = "
                   f"{geo['phi']:.4g} rad")
    else:
        geo["xc"], geo["yc"] = _pair(name, params, "center")
        geo["radius"] = _num(name, params, "radius", 0.0, math.inf, open_lo=True)
        geo["theta0"] = _num(name, params, "start_angle", -2 * math.pi, 2 * math.pi, 0.0)
        geo["turns"] = _num(name, params, "turns", 0.0, 4.0, 1.0, open_lo=True)
        geo["guide0"], geo["guide_rate"] = geo["theta0"], 2 * math.pi * geo["turns"]
        summary = (f"tip circle about {list(params['center'])} m, radius {geo['radius']:g} m, "
                   f"{geo['turns']:g} turn(s), phi = {geo['phi']:.4g} rad")
    summary += f", quintic s(t) in {geo['seconds']:g} s (reference/peer-3r-position-domain.md section 3)"
    # the table over the master angle, from a dense grid in s (float64, Newton-refined at the nodes)
    s = np.linspace(0.0, 1.0, 20001)
    x, y, xs, ys = _path64(geo, s)
    guide = geo["guide0"] + geo["guide_rate"] * s
    wx, wy = x - geo["l3"] * math.cos(geo["phi"]), y - geo["l3"] * math.sin(geo["phi"])
    reach = np.hypot(wx, wy)
    if not (np.all(reach < geo["l1"] + geo["l2"]) and np.all(reach > abs(geo["l1"] - geo["l2"]))):
        raise ValueError(f"task {name!r}: the wrist leaves the reach of links 1 and 2 along the {shape} "
                         f"(|W| in [{reach.min():.4g}, {reach.max():.4g}] m)")
    rel = np.arctan2(np.cos(guide) * wy - np.sin(guide) * wx, np.cos(guide) * wx + np.sin(guide) * wy)
    if np.max(np.abs(rel)) > 0.45 * math.pi:
        raise ValueError(f"task {name!r}: the wrist point turns {np.max(np.abs(rel)):.3g} rad away from the "
                         "guide angle: the on-chip unwrapping cannot follow this contour")
    q = _ik64(geo, x, y, guide)
    dq = _dq_ds(geo, q, xs, ys)
    if not np.all(dq[0] > 0):
        raise ValueError(f"task {name!r}: q1 does not rise strictly along the {shape} (min dq1/ds = "
                         f"{dq[0].min():.4g} rad): the position-domain mapping needs a monotonic master")
    qm0, qm1 = float(q[0, 0]), float(q[0, -1])
    nodes = np.linspace(qm0, qm1, n_tab)
    sn = np.interp(nodes, q[0], s)
    for _ in range(3):  # Newton on q1(s) = node
        xn, yn, xsn, ysn = _path64(geo, sn)
        qn = _ik64(geo, xn, yn, geo["guide0"] + geo["guide_rate"] * sn)
        dqn = _dq_ds(geo, qn, xsn, ysn)
        sn = np.clip(sn - (qn[0] - nodes) / dqn[0], 0.0, 1.0)
    xn, yn, xsn, ysn = _path64(geo, sn)
    qn = _ik64(geo, xn, yn, geo["guide0"] + geo["guide_rate"] * sn)
    dqn = _dq_ds(geo, qn, xsn, ysn)
    geo.update(n_table=float(n_tab), qm0=qm0, dqm=(qm1 - qm0) / (n_tab - 1))
    table = np.concatenate([qn[1], qn[2], dqn[1] / dqn[0], dqn[2] / dqn[0]])
    head = [geo[k] for k in CONTOUR_KEYS] + [float(v) for v in hold]
    data = np.concatenate([head, table]).astype(np.float32)
    data.setflags(write=False)
    return data, summary


def contour_geometry(task: Any) -> np.ndarray:
    """The contour of a ``planar3r-contour`` task as the loop's contour costs take it (float64):
    ``[shape (0 line, 1 circle), x0, y0, dx, dy, xc, yc, radius]``.

    Raises
    ------
    ValueError
        For another task (it has no contour).
    """
    if task.name != "planar3r-contour":
        raise ValueError(f"task {task.name!r} has no contour: the contour costs (ise, iae, msmae) need the "
                         "task planar3r-contour")
    # the decimals the task was given (the shortest decimal that rounds to each float32), not the float32
    # values: 0.6 m, not 0.6000000238 m, whose 2.4e-8 m would bias a millimetre-level cost by 1e-5
    p = [float(str(v)) for v in np.asarray(task.data, np.float32)[:len(CONTOUR_KEYS)]]
    return np.array([p[C_SHAPE], p[C_X0], p[C_Y0], p[C_X1] - p[C_X0], p[C_Y1] - p[C_Y0], p[C_XC], p[C_YC],
                     p[C_R]])


def check_reference(name: str, data: np.ndarray, n_ticks: int) -> tuple[float, float, float]:
    """The home pose of the on-chip reference; ValueError if it jumps anywhere along the task (a contour
    the unwrapping or the float32 inverse kinematics cannot follow)."""
    r = np.zeros(5 * N_JOINTS, np.float32)
    prev = None
    home = None
    step = max(1, n_ticks // 4000)
    for k in [*range(0, n_ticks, step), n_ticks]:
        contour_reference(data, k, r)
        q = r[:N_JOINTS].astype(np.float64)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"task {name!r}: the on-chip reference is not finite at tick {k}")
        if prev is not None and np.max(np.abs(q - prev)) > 0.2:
            raise ValueError(f"task {name!r}: the on-chip reference jumps by {np.max(np.abs(q - prev)):.3g} "
                             f"rad at tick {k}")
        prev = q
        if home is None:
            home = tuple(float(v) for v in q)
    return home
