"""The system a run is built for: the arm's plant, the board the firmware is built for, and the on-chip task.

One arm file gives all three: the links, motors, gears and encoders (the plant, :mod:`plant.armfile`); per
joint the encoder, gear ratio and bridge supply (the board, :mod:`hardware.board`); and its ``[firmware]``
table, the task the chip runs on it (:mod:`firmware.tasks`) and the controllers' starting gains::

    [firmware]
    task = "dh3-helix"                 # a firmware.tasks.TASKS key
    [firmware.task_params]             # that task's parameters
    d1 = 0.15
    ...
    [firmware.gains.pid]               # starting gains per joint, one list per gain
    kp = [10.0, 10.0, 10.0]

The study's 2-DOF arm (``arms/prm2dof.toml``, and the default of every command) runs the 2-DOF plant step
(:mod:`plant.robot`, which models its gear backlash) on the built-in board and task; any other arm runs the
N-joint plant step (:mod:`plant.chain`) and powers up at its task's home pose.

``nominal_model = "arm"`` in ``[firmware]`` gives the task the arm file's own links, payload and gravity as
the chip's nominal model (:func:`nominal_model`) and its joints' motors and gears as the drives
(:func:`nominal_drives`; :func:`firmware.tasks.with_model`): the perfect-model assumption of
computed-torque control, and the model-based feed-forward of PID and SMC on any arm. The firmware never
reads the arm file itself.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from firmware.registry import Firmware, make_firmware
from firmware.tasks import DEFAULT_TASK, HOLDING_TASKS, Task, make_task
from hardware.board import Board, JointIO, default_board
from plant.armfile import ArmModel, load_arm
from plant.robot import PlantParams

__all__ = ["System", "board_of", "default_system", "load_system", "nominal_drives", "nominal_model"]

_FIRMWARE_KEYS = {"task", "task_params", "gains", "nominal_model"}
#: ``[firmware] nominal_model``: where the chip's model of the arm comes from, handed to the task as its
#: parameter ``model`` (:func:`firmware.rnea.pack_model`); "arm" = the arm file's own links and payload.
NOMINAL_MODELS = ("arm",)


@dataclass(frozen=True)
class System:
    """An arm with its board and on-chip task.

    Attributes
    ----------
    name : str
        The arm's name.
    board : Board
        What the firmware is built for.
    task : Task
        What the chip runs.
    plant_params : PlantParams or None
        The 2-DOF plant (the study's arm), else None.
    arm : ArmModel or None
        The N-joint arm (run by :mod:`plant.chain`), else None.
    gains : dict
        Starting gains per controller from the arm file: ``{controller: {gain: [value per joint]}}``.
    """

    name: str
    board: Board
    task: Task
    plant_params: PlantParams | None = None
    arm: ArmModel | None = field(default=None, compare=False)
    gains: dict[str, dict[str, list[float]]] = field(default_factory=dict, compare=False, hash=False)

    @property
    def n_joints(self) -> int:
        """Joints of the arm."""
        return self.board.n_joints

    def firmware(self, controller: str, arith: str, **options: Any) -> Firmware:
        """The firmware image of ``controller`` in ``arith`` for this system (:func:`make_firmware`).

        Raises
        ------
        ValueError
            As :func:`make_firmware`, e.g. for a controller the arm file gives no starting gains for.
        """
        return make_firmware(controller, arith, task=self.task, board=self.board,
                             gains=self.gains.get(controller), **options)


def default_system(plant_params: PlantParams | None = None) -> System:
    """The study's 2-DOF arm (``plant_params``, default :meth:`PlantParams.default`) on its board and task."""
    return System("prm2dof", default_board(), DEFAULT_TASK, plant_params or PlantParams.default())


def board_of(arm: ArmModel, home: tuple[float, ...]) -> Board:
    """The board of ``arm`` powered up at ``home`` [rad]: per joint its encoder, gear ratio and full scale
    (the motor's bridge supply, or a torque-driven joint's effort limit).

    Raises
    ------
    ValueError
        Naming the joint, for a joint without an encoder or a torque-driven joint without an effort limit.
    """
    where = arm.source or arm.name
    joints = []
    for j, joint in enumerate(arm.joints, start=1):
        if joint.encoder is None:
            raise ValueError(f"{where}: joint[{j}] has no encoder: the firmware reads every joint's eQEP")
        if joint.motor is not None:
            joints.append(JointIO(joint.encoder, joint.gear.ratio, joint.motor.V_supply))
        elif np.isfinite(joint.limits.effort):
            joints.append(JointIO(joint.encoder, joint.gear.ratio, joint.limits.effort, torque_driven=True))
        else:
            raise ValueError(f"{where}: joint[{j}] is torque-driven and needs limits.effort (the amplifier's "
                             "full-scale torque, N m)")
    return Board(arm.name, tuple(joints), tuple(home))


def _holding_torques(arm: ArmModel, home: tuple[float, ...]) -> list[float]:
    """The joint torques that hold ``arm`` at rest at ``home`` [N m], G(q0) of its links (the bumpless start
    of reference/peer-3r-position-domain.md section 2.5 item 4: the chip carries them in its task data)."""
    from plant import rigidbody as rb

    return [float(v) for v in rb.gravity(np.array(home, np.float64), rb.pack_chain(arm))]


@lru_cache(maxsize=16)
def _load(path: str, mtime_ns: int, task_params: tuple[tuple[str, Any], ...] = ()) -> System:
    arm = load_arm(path)
    with open(path, "rb") as fh:
        raw = tomllib.load(fh).get("firmware", {})
    unknown = sorted(set(raw) - _FIRMWARE_KEYS)
    if unknown:
        raise ValueError(f"{path}: [firmware] has unknown keys {unknown}; allowed: {sorted(_FIRMWARE_KEYS)}")
    gains = raw.get("gains", {})
    if not isinstance(gains, dict) or not all(isinstance(v, dict) for v in gains.values()):
        raise ValueError(f"{path}: [firmware.gains.<controller>] tables expected, got {gains!r}")
    if not isinstance(raw.get("task_params", {}), dict):
        raise ValueError(f"{path}: [firmware] task_params must be a table of the task's parameters")
    if task_params:  # a study's own parameters of the arm's task (e.g. another contour): all of them
        raw = {**raw, "task_params": dict(task_params)}
    if arm.n_joints == 2 and arm.kind == "planar" and "task" not in raw:
        return _study_board(path, arm, raw)
    if "task" not in raw:
        raise ValueError(f"{path}: [firmware] task is missing: the chip needs a task on this "
                         f"{arm.n_joints}-joint arm (tasks: firmware/tasks.py)")
    params = dict(raw.get("task_params", {}))
    if "nominal_model" in raw:
        if raw["nominal_model"] not in NOMINAL_MODELS:
            raise ValueError(f"{path}: [firmware] nominal_model = {raw['nominal_model']!r} is not one of "
                             f"{list(NOMINAL_MODELS)}")
        given = sorted({"model", "drives"} & set(params))
        if given:
            raise ValueError(f"{path}: [firmware] gives both nominal_model and task_params.{given[0]}: keep "
                             "one")
        params["model"] = nominal_model(arm)
        params["drives"] = nominal_drives(arm)
    try:
        task = make_task(raw["task"], params)
        if task.name in HOLDING_TASKS:
            hold = _holding_torques(arm, task.home)
            task = make_task(raw["task"], {**params, "hold": hold})
    except ValueError as exc:
        raise ValueError(f"{path}: [firmware] {exc}") from None
    if task.n_joints != arm.n_joints:
        raise ValueError(f"{path}: [firmware] task {task.name!r} serves {task.n_joints} joints; the arm has "
                         f"{arm.n_joints}")
    try:
        board = board_of(arm, task.home)
    except ValueError as exc:
        raise ValueError(f"{path}: the board of its joints: {exc}") from None
    _check_gains(path, arm.n_joints, gains)
    return System(arm.name, board, task, None, arm, gains)


def nominal_model(arm: ArmModel) -> dict[str, Any]:
    """The chain description of ``arm`` that :func:`firmware.rnea.pack_model` takes: gravity, per joint its
    D-H row, mass, COM and inertia about the COM in D-H frame i, and the tip payload. A planar link is the
    D-H row ``a = length``, ``alpha = d = 0`` (its COM moved from the joint frame to the distal frame; only
    its ``I_zz`` acts)."""
    links = []
    for joint in arm.joints:
        lk = joint.link
        if arm.kind == "dh":
            links.append({"a": lk.a, "d": lk.d, "alpha": lk.alpha, "theta_offset": lk.theta_offset,
                          "mass": lk.mass, "com": list(lk.com), "inertia": [list(r) for r in lk.inertia]})
        else:
            links.append({"a": lk.length, "d": 0.0, "alpha": 0.0, "theta_offset": 0.0, "mass": lk.mass,
                          "com": [lk.com[0] - lk.length, lk.com[1], 0.0],
                          "inertia": np.diag([0.0, 0.0, lk.inertia]).tolist()})
    return {"gravity": list(arm.gravity), "links": links, "payload": arm.payload}


def nominal_drives(arm: ArmModel) -> list[dict[str, float] | None]:
    """The drives of ``arm`` that :func:`firmware.rnea.pack_drives` takes: per joint its motor's constants,
    gear ratio and mesh efficiency, or None for a torque-driven joint."""
    out: list[dict[str, float] | None] = []
    for joint in arm.joints:
        m = joint.motor
        out.append(None if m is None else {
            "R_a": m.R_a, "L_a": m.L_a, "K_m": m.K_m, "K_b": m.K_b, "J_m": m.J_m, "B_m": m.B_m,
            "ratio": joint.gear.ratio, "efficiency": joint.gear.efficiency})
    return out


def _study_board(path: str, arm: ArmModel, raw: dict[str, Any]) -> System:
    """A 2-joint planar arm without a task runs the study's firmware: only on the study's board."""
    if raw:
        raise ValueError(f"{path}: [firmware] without a task: a 2-joint planar arm without a task runs the "
                         f"study's firmware and task; give [firmware] task to run another")
    ours, study = board_of(arm, (0.0, 0.0)).joints, default_board().joints
    for j, (a, b) in enumerate(zip(ours, study, strict=True), start=1):
        for what, field_name in (("encoder", "joint[{j}].encoder"), ("gear_ratio", "joint[{j}].gear.ratio"),
                                 ("full_scale", "joint[{j}].motor.V_supply")):
            if getattr(a, what) != getattr(b, what):
                raise ValueError(f"{path}: {field_name.format(j=j)} = {getattr(a, what)!r} differs from the "
                                 f"study's board ({getattr(b, what)!r}), which the study's firmware is built "
                                 "for; give the arm a [firmware] task to build its own (docs/arms.md)")
    return default_system(arm.to_plant_params())


def _check_gains(path: str, n_joints: int, gains: dict[str, dict[str, Any]]) -> None:
    """The ``[firmware.gains.<controller>]`` tables: known controllers, one valid value per joint."""
    from firmware.registry import controller_names, get_spec

    for controller, table in gains.items():
        if controller not in controller_names():
            raise ValueError(f"{path}: [firmware.gains.{controller}]: not a controller; the registered ones "
                             f"are {list(controller_names())}")
        bad = [k for k, v in table.items() if not (isinstance(v, list) and all(
            isinstance(x, int | float) and not isinstance(x, bool) for x in v))]
        if bad:
            raise ValueError(f"{path}: [firmware.gains.{controller}] {bad[0]} = {table[bad[0]]!r} must be a "
                             f"list of {n_joints} numbers, one per joint")
        try:
            get_spec(controller).for_joints(n_joints, table)
        except ValueError as exc:
            raise ValueError(f"{path}: [firmware.gains.{controller}]: {exc}") from None


def load_system(path: str | Path, task_params: dict[str, Any] | None = None) -> System:
    """The system of an arm file (see the module docstring).

    Parameters
    ----------
    path : path
        The arm file.
    task_params : dict, optional
        Parameters of the arm file's task that replace its ``[firmware.task_params]`` (all of them): a study
        running the same arm on another contour (``{"contour": "circle", ...}``).

    Raises
    ------
    ValueError
        Naming the file and the field, for a bad arm file or ``[firmware]`` table.
    """
    p = Path(path)
    if not p.is_file():
        load_arm(p)  # its one-line error naming the shipped arm files
    frozen = tuple(sorted((k, _frozen(v)) for k, v in (task_params or {}).items()))
    return _load(str(p), p.stat().st_mtime_ns, frozen)


def _frozen(value: Any) -> Any:
    """A hashable copy of a TOML value (the cache key of :func:`load_system`)."""
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        raise ValueError(f"task_params: {value!r}: a task parameter is a number, a string or a list")
    return value
