"""On-chip tasks: the reference generator (trajectory and inverse kinematics) and the model-based
feed-forward the ISR calls every period, one :class:`Task` per arm and motion, all in float32.

A task is a pair of kernels over its own float32 data (the nominal geometry and the path parameters the chip
carries, :attr:`Task.data`) and a float32 vector ``r`` of ``5 n`` values grouped by quantity, as the ISR's
reference block (:mod:`firmware.isr`) is::

    reference(data, k, r)   writes r[0:n] = q_d, r[n:2n] = qd_d, r[2n:3n] = qdd_d     at tick k (t = k dt)
    feedforward(data, r)    writes r[3n:4n] = feed-forward voltages [V], r[4n:5n] = joint load torques [N m]

Shipped tasks (:data:`TASKS`, :func:`make_task`):

- ``prm2dof-circle``: the study's 28 s task on the 2-DOF arm, :mod:`firmware.trajectory` with the
  computed-torque feed-forward of :mod:`firmware.model` (eqs. 6, 7). It is what the 2-DOF ISR always ran:
  the same kernels, so the same bits.
- ``dh3-helix``: the 3-DOF PID peer study's helical loop (reference/peer-3dof-pid-pso-sso.md, section 4) on a
  D-H arm with a waist and two joints in a vertical plane: the tip on ``(xc + r cos wt, yc + r sin wt,
  z0 + vz t)``, joint references from the corrected closed-form inverse kinematics of its section 1.4
  (elbow branch ``q3 >= 0``), rates and accelerations from the Jacobian. No feed-forward model (the study's
  PID has none): ``r[3n:]`` is 0.
- ``joint-quintic``: any arm, rest to rest from the power-up pose to a goal pose in joint space
  (``q = q0 (1 - s(u)) + q_goal s(u)``, ``s = 10 u^3 - 15 u^4 + 6 u^5``, ``u = t / T``: exactly ``q0`` and
  ``q_goal`` at the ends in float32), then holding the goal.
  No feed-forward model.
- ``setpoints``: any arm, piecewise-constant set-points (a table of ``(time, pose)`` rows: each pose holds
  from its time until the next row's, the power-up pose ``home`` before the first), rates and accelerations
  0.
- ``planar3r-contour``: the position-domain peer study's Cartesian contours on a planar 3R arm
  (reference/peer-3r-position-domain.md section 3; :mod:`firmware.contour`): a line or a circle at a fixed
  tip orientation, quintic ``s(t)``, closed-form inverse kinematics (q2 > 0); the hook
  ``"position_reference"`` gives the slaves' references as functions of the master angle.

The chip's model of the arm, on every task but ``prm2dof-circle`` (which carries the study's own): with the
parameter ``model`` (a D-H chain description, :func:`firmware.rnea.pack_model`; :mod:`hil.system` hands it
the arm file's own links when its ``[firmware]`` table says ``nominal_model = "arm"``) the task has the hook
``inverse_dynamics(data, q, qd, qdd, tau)``: the chip's recursive Newton-Euler on that model
(:mod:`firmware.rnea`), for computed-torque control. With ``drives`` too (per joint its motor and gear, or
none for a torque-driven joint, :func:`firmware.rnea.pack_drives`) its feed-forward is model-based: the
inverse dynamics on the desired motion (``r[4n:5n]``) and each drive's command for it (``r[3n:4n]``: the
armature voltage of eq. 7, or the torque), as the study's task computes it for the 2-DOF arm, so PID's
feed-forward and SMC run on any arm (:attr:`Task.has_model`). Both blocks go after the task's own data.

After its last tick a task holds its end pose at rest. Every task starts at its :attr:`Task.home` pose: the
board powers up there (counts 0), and the plant starts there at rest.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from types import MappingProxyType
from typing import Any

import numpy as np

from firmware import model as _model
from firmware import rnea as _rnea
from firmware import trajectory as _traj
from firmware.f32math import atan2f, cosf, sinf, sqrtf
from firmware.kernel import closure_kernel, kernel
from firmware.spec import DT_S

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_F2 = np.float32(2.0)
_DT = np.float32(DT_S)


@dataclass(frozen=True)
class Task:
    """One on-chip task (see the module docstring).

    Attributes
    ----------
    name : str
        The task's name (a :data:`TASKS` key).
    n_joints : int
        Joints it serves.
    data : np.ndarray[float32]
        The task's data (read-only), passed to both kernels.
    reference, feedforward : kernel
        The two kernels of the module docstring.
    has_model : bool
        True when ``feedforward`` computes a model-based voltage and torque (controllers that use them,
        e.g. PID with ``feedforward`` on or SMC, need it); False when it writes zeros.
    home : tuple of float
        The pose it starts from [rad] (the board's power-up pose).
    n_ticks : int
        Its length in control periods.
    summary : str
        One line for reports.
    hooks : Mapping[str, kernel]
        Further float32 kernels over :attr:`data` that a controller calls from its own step, by name (e.g.
        the chip's inverse dynamics at the measured state for computed-torque control, or a reference
        indexed by a joint's position for position-domain control). A controller names the hooks it needs
        (:attr:`firmware.spec.ControllerSpec.task_hooks`) and takes them with :meth:`hook`.
    step_rad : float
        The largest jump of any joint's reference between two ticks [rad] (0 for a smooth task; a set-point
        task's largest step): a tracking error of that size right after it is the task, not a divergence
        (the loop's early stop allows it, :class:`hil.loop.EarlyStop`).
    """

    name: str
    n_joints: int
    data: np.ndarray
    reference: Any
    feedforward: Any
    has_model: bool
    home: tuple[float, ...]
    n_ticks: int
    summary: str
    hooks: Mapping[str, Any] = field(default_factory=dict, compare=False)
    model_offset: int = -1
    drives_offset: int = -1
    step_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "hooks", MappingProxyType(dict(self.hooks)))

    def hook(self, name: str) -> Any:
        """The task's kernel ``name`` (:attr:`hooks`); ValueError naming the hooks it has."""
        if name not in self.hooks:
            raise ValueError(f"task {self.name!r} has no hook {name!r}; its hooks are {sorted(self.hooks)}")
        return self.hooks[name]

    @property
    def seconds(self) -> float:
        """Its length [s]."""
        return self.n_ticks * DT_S


# ---------------------------------------------------------------------------------------- prm2dof-circle
@kernel
def _circle_reference(p, k, r):
    q1, q2, qd1, qd2, qdd1, qdd2 = _traj.reference(p, k)
    r[0], r[1], r[2], r[3], r[4], r[5] = q1, q2, qd1, qd2, qdd1, qdd2


@kernel
def _circle_feedforward(p, r):
    r[6], r[7], r[8], r[9] = _model.feedforward(p, r[0], r[1], r[2], r[3], r[4], r[5])


def _prm2dof_circle(params: dict[str, float]) -> Task:
    if params:
        raise ValueError(f"task 'prm2dof-circle' takes no parameters (it carries the study's model): got "
                         f"{sorted(params)}")
    return Task("prm2dof-circle", 2, _model.MODEL, _circle_reference, _circle_feedforward, True, (0.0, 0.0),
                _traj.N_TICKS, "the study's 28 s task: 4 s approach, three 8 s circles "
                "(firmware/trajectory.py)")


# ------------------------------------------------------------------------------------------ dh3-helix
HELIX_KEYS = ("d1", "a2", "a3", "xc", "yc", "z0", "radius", "omega", "vz", "seconds")
(H_D1, H_A2, H_A3, H_XC, H_YC, H_Z0, H_R, H_W, H_VZ, H_T) = range(len(HELIX_KEYS))


@kernel
def helix_ik(p, x, y, z):
    """Joint angles ``(q1, q2, q3)`` of tip ``(x, y, z)`` [m]: waist, shoulder from the horizontal, elbow
    relative to link 2, on the branch ``q3 >= 0`` (reference section 1.4, corrected)."""
    a2 = p[H_A2]
    a3 = p[H_A3]
    rr = sqrtf(x * x + y * y)
    zz = z - p[H_D1]
    c3 = (rr * rr + zz * zz - a2 * a2 - a3 * a3) / (_F2 * a2 * a3)
    q3 = atan2f(sqrtf(_F1 - c3 * c3), c3)
    q2 = atan2f(zz, rr) - atan2f(a3 * sinf(q3), a2 + a3 * cosf(q3))
    return atan2f(y, x), q2, q3


@kernel
def helix_fk(p, q1, q2, q3):
    """Tip position ``(x, y, z)`` [m] of the D-H arm (reference section 1.3)."""
    reach = p[H_A2] * cosf(q2) + p[H_A3] * cosf(q2 + q3)
    return cosf(q1) * reach, sinf(q1) * reach, p[H_D1] + p[H_A2] * sinf(q2) + p[H_A3] * sinf(q2 + q3)


@kernel
def two_link_rates(la, lb, qa, qb, vx, vy, ax, ay):
    """Joint rates and accelerations ``(qd_a, qd_b, qdd_a, qdd_b)`` of a planar 2R arm (links ``la``, ``lb``,
    angles ``qa`` from the plane's x axis and ``qb`` relative) whose tip moves at ``(vx, vy)`` with
    acceleration ``(ax, ay)``: ``J qd = v``, ``J qdd = a - Jdot qd``."""
    ca = cosf(qa)
    sa = sinf(qa)
    cab = cosf(qa + qb)
    sab = sinf(qa + qb)
    # J = [[-la sa - lb sab, -lb sab], [la ca + lb cab, lb cab]], det = la lb sin qb
    j11 = -la * sa - lb * sab
    j12 = -lb * sab
    j21 = la * ca + lb * cab
    j22 = lb * cab
    det = j11 * j22 - j12 * j21
    qda = (j22 * vx - j12 * vy) / det
    qdb = (j11 * vy - j21 * vx) / det
    wa = qda
    wab = qda + qdb
    b1 = ax + la * ca * wa * wa + lb * cab * wab * wab  # a - Jdot qd
    b2 = ay + la * sa * wa * wa + lb * sab * wab * wab
    return qda, qdb, (j22 * b1 - j12 * b2) / det, (j11 * b2 - j21 * b1) / det


@kernel
def _helix_reference(p, k, r):
    n_ticks = np.int64(p[H_T] / _DT + np.float32(0.5))
    moving = k < n_ticks
    t = np.float32(k if moving else n_ticks) * _DT
    wt = p[H_W] * t
    cw = cosf(wt)
    sw = sinf(wt)
    rad = p[H_R]
    w = p[H_W]
    x = p[H_XC] + rad * cw
    y = p[H_YC] + rad * sw
    z = p[H_Z0] + p[H_VZ] * t
    q1, q2, q3 = helix_ik(p, x, y, z)
    r[0], r[1], r[2] = q1, q2, q3
    for i in range(3, 9):
        r[i] = _F0
    if not moving:
        return
    vx = -rad * w * sw
    vy = rad * w * cw
    vz = p[H_VZ]
    ax = -rad * w * w * cw
    ay = -rad * w * w * sw
    # waist: polar angle of (x, y); the shoulder and elbow: a 2R arm in the (reach, height) plane
    rho = sqrtf(x * x + y * y)
    rho_d = (x * vx + y * vy) / rho
    qd1 = (x * vy - y * vx) / (rho * rho)
    qdd1 = (x * ay - y * ax) / (rho * rho) - _F2 * rho_d * qd1 / rho
    rho_dd = (vx * vx + vy * vy + x * ax + y * ay) / rho - rho_d * rho_d / rho
    # the shoulder and the elbow: a 2R arm in the (reach, height) plane, z'' = 0 on the helix
    qd2, qd3, qdd2, qdd3 = two_link_rates(p[H_A2], p[H_A3], q2, q3, rho_d, vz, rho_dd, _F0)
    r[3], r[4], r[5] = qd1, qd2, qd3
    r[6], r[7], r[8] = qdd1, qdd2, qdd3


@kernel
def _zero_feedforward(p, r):
    n = r.shape[0] // 5
    for i in range(3 * n, 5 * n):
        r[i] = _F0


def _dh3_helix(params: dict[str, float]) -> Task:
    data = _task_data("dh3-helix", params, HELIX_KEYS)
    for key in ("a2", "a3", "radius", "omega", "seconds"):
        if not params[key] > 0:
            raise ValueError(f"task 'dh3-helix': {key} = {params[key]!r} is outside the allowed range "
                             "(0, inf)")
    p = data
    home = tuple(float(v) for v in helix_ik(p, p[H_XC] + p[H_R], p[H_YC], p[H_Z0]))
    if not all(np.isfinite(home)):
        raise ValueError(f"task 'dh3-helix': the start point ({params['xc'] + params['radius']}, "
                         f"{params['yc']}, {params['z0']}) m is out of the arm's reach")
    return Task("dh3-helix", 3, data, _helix_reference, _zero_feedforward, False, home,
                _n_ticks("dh3-helix", params["seconds"]),
                f"helical loop, centre ({params['xc']}, {params['yc']}) m, radius {params['radius']} m, "
                f"{params['seconds']} s (reference/peer-3dof-pid-pso-sso.md section 4)")


# -------------------------------------------------------------------------------------- joint-quintic
@kernel
def _quintic_reference(p, k, r):
    n = r.shape[0] // 5
    n_ticks = np.int64(p[0] / _DT + np.float32(0.5))
    u = np.float32(k if k < n_ticks else n_ticks) / np.float32(n_ticks)
    t_total = p[0]
    s = u * u * u * (np.float32(10.0) + u * (np.float32(-15.0) + np.float32(6.0) * u))
    sd = np.float32(30.0) * u * u * (_F1 - u) * (_F1 - u) / t_total
    sdd = np.float32(60.0) * u * (_F1 - u) * (_F1 - _F2 * u) / (t_total * t_total)
    for j in range(n):
        span = p[1 + n + j] - p[1 + j]
        r[j] = p[1 + j] * (_F1 - s) + p[1 + n + j] * s  # exactly home at u = 0 and exactly goal at u = 1
        r[n + j] = span * sd
        r[2 * n + j] = span * sdd


def _joint_quintic(params: dict[str, Any]) -> Task:
    unknown = set(params) - {"home", "goal", "seconds"}
    if unknown or not {"home", "goal", "seconds"} <= set(params):
        raise ValueError(f"task 'joint-quintic' takes home, goal (rad, one per joint) and seconds: got "
                         f"{sorted(params)}")
    home = [float(v) for v in params["home"]]
    goal = [float(v) for v in params["goal"]]
    if len(home) != len(goal) or not home or not all(np.isfinite(home + goal)):
        raise ValueError(f"task 'joint-quintic': home = {home} and goal = {goal} must be finite and of equal "
                         "length")
    seconds = float(params["seconds"])
    n_ticks = _n_ticks("joint-quintic", seconds)
    data = np.array([seconds, *home, *goal], np.float32)
    data.setflags(write=False)
    return Task("joint-quintic", len(home), data, _quintic_reference, _zero_feedforward, False,
                tuple(float(np.float32(h)) for h in home), n_ticks,
                f"joint-space quintic from {home} to {goal} rad in {seconds} s")


# ---------------------------------------------------------------------------------------------- setpoints
# Data: seconds, n_rows, home[n], n_rows rows (t, pose[n]), then the model block (firmware.rnea) if any.
SP_SECONDS, SP_ROWS, SP_HOME = range(3)


@kernel
def _setpoint_reference(p, k, r):
    n = r.shape[0] // 5
    n_rows = np.int64(p[SP_ROWS])
    sel = SP_HOME
    for i in range(n_rows):
        o = SP_HOME + n + i * (n + 1)
        if k >= np.int64(p[o] / _DT + np.float32(0.5)):
            sel = o + 1
    for j in range(n):
        r[j] = p[sel + j]
        r[n + j] = _F0
        r[2 * n + j] = _F0


def _setpoints(params: dict[str, Any]) -> Task:
    keys = {"home", "setpoints", "seconds"}
    unknown = sorted(set(params) - keys)
    if unknown or not keys <= set(params):
        raise ValueError(f"task 'setpoints' takes home (rad, one per joint), setpoints (rows [t, q1 .. qn]), "
                         f"seconds, and optionally model and drives: got {sorted(params)}")
    try:
        home = [float(v) for v in params["home"]]
        rows = [[float(v) for v in row] for row in params["setpoints"]]
        seconds = float(params["seconds"])
    except (TypeError, ValueError):
        raise ValueError(f"task 'setpoints': home = {params['home']!r} must be a list of angles [rad], "
                         f"setpoints = {params['setpoints']!r} a list of rows [t, q1 .. qn], seconds = "
                         f"{params['seconds']!r} a number") from None
    n = len(home)
    if not (1 <= n <= 6 and all(np.isfinite(home))):
        raise ValueError(f"task 'setpoints': home = {home} must be 1 .. 6 finite angles [rad]")
    n_ticks = _n_ticks("setpoints", seconds)
    if not 1 <= len(rows) <= 64:
        raise ValueError(f"task 'setpoints': {len(rows)} set-point rows; allowed 1 .. 64")
    t_prev = -1.0
    for i, row in enumerate(rows, start=1):
        if len(row) != n + 1 or not all(np.isfinite(row)):
            raise ValueError(f"task 'setpoints': setpoints[{i}] = {row} must be [t, q1 .. q{n}], finite")
        if not (t_prev < row[0] < seconds and row[0] >= 0.0):
            raise ValueError(f"task 'setpoints': setpoints[{i}] time {row[0]} s is outside the allowed range "
                             f"({t_prev}, {seconds}) s (times increase from 0, within the task)")
        t_prev = row[0]
    arr = np.array([seconds, float(len(rows)), *home, *(v for row in rows for v in row)], np.float32)
    arr.setflags(write=False)
    poses = np.array([home, *(row[1:] for row in rows)])
    return Task("setpoints", n, arr, _setpoint_reference, _zero_feedforward, False,
                tuple(float(np.float32(h)) for h in home), n_ticks,
                f"piecewise-constant set-points, {len(rows)} rows over {seconds:g} s",
                step_rad=float(np.abs(np.diff(poses, axis=0)).max()))


# ------------------------------------------------------------------------------- the chip's model of the arm
@cache
def _model_kernels(o_model: int, o_drives: int) -> tuple[Any, Any]:
    """The hook ``inverse_dynamics`` and the model-based feed-forward of a task whose model block starts at
    ``o_model`` of its data and whose drive block at ``o_drives`` (-1: none, the feed-forward is None)."""
    rnea_at, command = _rnea.inverse_dynamics_at, _rnea.drive_command

    def inverse_dynamics(p, q, qd, qdd, tau):
        rnea_at(p, o_model, q, qd, qdd, tau)

    def model_feedforward(p, r):
        n = r.shape[0] // 5
        tau = np.empty(n, np.float32)
        rnea_at(p, o_model, r[0:n], r[n:2 * n], r[2 * n:3 * n], tau)
        for j in range(n):
            r[4 * n + j] = tau[j]
            r[3 * n + j] = command(p, o_drives, j, r[n + j], r[2 * n + j], tau[j])

    ff = closure_kernel(model_feedforward) if o_drives >= 0 else None
    return closure_kernel(inverse_dynamics), ff


def with_model(task: Task, model: dict[str, Any], drives: list[Any] | None = None) -> Task:
    """``task`` carrying the chip's model of the arm (and its drives): see the module docstring.

    Raises
    ------
    ValueError
        For a model or drive block of another joint count than the task's, or a bad description
        (:func:`firmware.rnea.pack_model`, :func:`firmware.rnea.pack_drives`).
    """
    where = f"task {task.name!r}"
    block = _rnea.pack_model(model)
    if int(block[_rnea.M_N]) != task.n_joints:
        raise ValueError(f"{where}: the model has {int(block[_rnea.M_N])} links; the task has "
                         f"{task.n_joints} joints")
    o_model = len(task.data)
    parts = [np.asarray(task.data, np.float32), block]
    o_drives = -1
    if drives is not None:
        dblock = _rnea.pack_drives(drives)
        if len(dblock) != _rnea.N_DRIVE * task.n_joints:
            raise ValueError(f"{where}: drives for {len(dblock) // _rnea.N_DRIVE} joints; the task has "
                             f"{task.n_joints}")
        o_drives = o_model + len(block)
        parts.append(dblock)
    data = np.concatenate(parts).astype(np.float32)
    data.setflags(write=False)
    hook, ff = _model_kernels(o_model, o_drives)
    what = "the chip's RNEA of its D-H model" + (" with its drives' feed-forward" if ff is not None else "")
    return dataclasses.replace(task, data=data, feedforward=ff or task.feedforward, has_model=ff is not None,
                               summary=f"{task.summary}; {what}",
                               hooks={**task.hooks, "inverse_dynamics": hook}, model_offset=o_model,
                               drives_offset=o_drives)


def _n_ticks(task: str, seconds: float) -> int:
    """The task's length in ticks, as the kernels compute it from their float32 data (``T / dt + 0.5``,
    truncated), so that the host and the chip agree."""
    if not (np.isfinite(seconds) and DT_S <= seconds <= 3600.0):
        raise ValueError(f"task {task!r}: seconds = {seconds!r} is outside the allowed range [{DT_S}, 3600]")
    return int(np.float32(np.float32(seconds) / _DT) + np.float32(0.5))


def _task_data(task: str, params: dict[str, Any], keys: tuple[str, ...]) -> np.ndarray:
    missing = [k for k in keys if k not in params]
    unknown = sorted(set(params) - set(keys))
    if missing or unknown:
        raise ValueError(f"task {task!r}: missing {missing}, unknown {unknown}; it takes {list(keys)}")
    for k in keys:
        v = params[k]
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise ValueError(f"task {task!r}: {k} = {v!r} must be a finite number")
    data = np.array([params[k] for k in keys], np.float32)
    data.setflags(write=False)
    return data


# ---------------------------------------------------------------------------------- planar3r-contour
#: Tasks whose data carry the joint torques that hold the arm at its home pose (parameter ``hold``, N m):
#: the host computes them from the arm file (:mod:`hil.system`).
HOLDING_TASKS = ("planar3r-contour",)


def _planar3r_contour(params: dict[str, Any]) -> Task:
    from firmware import contour

    data, summary = contour.contour_data("planar3r-contour", params)
    n_ticks = _n_ticks("planar3r-contour", float(data[contour.C_T]))
    home = contour.check_reference("planar3r-contour", data, n_ticks)
    return Task("planar3r-contour", contour.N_JOINTS, data, contour.contour_reference, _zero_feedforward,
                False, home, n_ticks, summary,
                hooks={"position_reference": contour.contour_position_reference})


#: The shipped tasks: name -> factory of the task from its parameters.
TASKS: dict[str, Callable[[dict[str, Any]], Task]] = {
    "prm2dof-circle": _prm2dof_circle,
    "dh3-helix": _dh3_helix,
    "joint-quintic": _joint_quintic,
    "setpoints": _setpoints,
    "planar3r-contour": _planar3r_contour,
}


def make_task(name: str, params: dict[str, Any] | None = None) -> Task:
    """The task ``name`` with its parameters.

    Parameters
    ----------
    name : str
        A :data:`TASKS` key.
    params : dict, optional
        The task's parameters (none for ``prm2dof-circle``; :data:`HELIX_KEYS` for ``dh3-helix``; ``home``,
        ``goal``, ``seconds`` for ``joint-quintic``; ``home``, ``setpoints``, ``seconds`` for ``setpoints``),
        and on all but ``prm2dof-circle`` optionally ``model`` and ``drives`` (:func:`with_model`).

    Raises
    ------
    ValueError
        For an unknown task (naming the shipped ones) or a missing, unknown or out-of-range parameter.
    """
    if name not in TASKS:
        raise ValueError(f"task = {name!r} is not one of {sorted(TASKS)}")
    params = dict(params or {})
    if name == "prm2dof-circle":
        return TASKS[name](params)
    model, drives = params.pop("model", None), params.pop("drives", None)
    task = TASKS[name](params)
    if model is None:
        if drives is not None:
            raise ValueError(f"task {name!r}: drives need a model (the feed-forward is its inverse dynamics)")
        return task
    return with_model(task, model, drives)


#: The study's task on the 2-DOF arm (the default of every command).
DEFAULT_TASK = make_task("prm2dof-circle")
