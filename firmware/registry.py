"""Controller registry and :func:`make_firmware`: names -> controller specs -> compiled firmware.

A controller is one :class:`firmware.spec.ControllerSpec` in its own module (``SPEC``). The registry knows:

- the built-in controllers, :data:`BUILTIN_CONTROLLERS` (modules ``firmware.<name>``);
- controllers of installed packages, through the entry-point group ``dsptwin.controllers``
  (``[project.entry-points."dsptwin.controllers"] mine = "mypkg.mine:SPEC"``), as python-can finds its
  interfaces;
- controllers registered at run time with :func:`register_controller` (tests, notebooks).

Their names (:func:`controller_names`) are the CLI's choices and the gains files' allowed controllers; the
spec (:func:`get_spec`) gives everything else. Modules are imported on first use, to keep import of this
module cheap. See ``docs/adding-a-controller.md``.

Options (``make_firmware(controller, arith, **options)``) are validated against the controller's table
before anything is built, and resolved: :attr:`Firmware.options` holds every option of the controller,
given or default, so a firmware says exactly how it was built (gains files, headers and screening read it).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from importlib.metadata import entry_points
from typing import Any

import numpy as np

from firmware import arith as _arith
from firmware import isr as _isr
from firmware import peripherals, qformats
from firmware.spec import ControllerSpec, Option
from firmware.tasks import DEFAULT_TASK, Task
from hardware.board import Board, default_board
from hardware.driver import DEFAULT_SAFE_STATE, safe_drive

#: The controllers of this package, each the ``SPEC`` of module ``firmware.<name>``.
BUILTIN_CONTROLLERS = ("pid", "flic", "smc", "ctc", "ctc_nn", "pdc")

#: Entry-point group of controllers from other packages (each entry point loads a ControllerSpec).
ENTRY_POINT_GROUP = "dsptwin.controllers"

_SPECS: dict[str, ControllerSpec] = {}
_LOADED = False


def _load() -> dict[str, ControllerSpec]:
    global _LOADED
    if not _LOADED:
        for name in BUILTIN_CONTROLLERS:
            _SPECS.setdefault(name, importlib.import_module(f"firmware.{name}").SPEC)
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            try:
                spec = ep.load()
            except Exception as exc:  # a broken plug-in must not break every command: left out, said why
                warnings.warn(f"controller entry point {ep.name!r} ({ep.value}) does not load and is left "
                              f"out: {type(exc).__name__}: {exc}", stacklevel=2)
                continue
            if not isinstance(spec, ControllerSpec) or spec.name != ep.name:
                warnings.warn(f"controller entry point {ep.name!r} ({ep.value}) is not a ControllerSpec "
                              f"named {ep.name!r}: left out", stacklevel=2)
                continue
            _SPECS.setdefault(spec.name, spec)
        _LOADED = True
    return _SPECS


def register_controller(spec: ControllerSpec, replace: bool = False) -> ControllerSpec:
    """Add ``spec`` to the registry (``make_firmware(spec.name, ...)``, the CLI, gains files, export).

    Parameters
    ----------
    spec : ControllerSpec
        The controller.
    replace : bool
        Allow replacing a registered controller of the same name (its cached builds are dropped).

    Raises
    ------
    ValueError
        If a controller of that name is registered already and ``replace`` is False.
    """
    specs = _load()
    if spec.name in specs and specs[spec.name] is not spec:
        if not replace:
            raise ValueError(f"controller {spec.name!r} is registered already (replace=True replaces it)")
        _drop_builds(spec.name)
    specs[spec.name] = spec
    return spec


def unregister_controller(name: str) -> None:
    """Remove a controller added by :func:`register_controller` (its cached builds too).

    Raises
    ------
    ValueError
        For a built-in or unknown controller.
    """
    if name in BUILTIN_CONTROLLERS:
        raise ValueError(f"controller {name!r} is built in: it cannot be unregistered")
    get_spec(name)
    del _SPECS[name]
    _drop_builds(name)


def _drop_builds(name: str) -> None:
    for cache in (_CACHE, _ISRS):
        for key in [k for k in cache if k[0] == name]:
            del cache[key]


def controller_names() -> tuple[str, ...]:
    """Names of every registered controller: the built-in ones first, in :data:`BUILTIN_CONTROLLERS` order."""
    return tuple(_load())


def get_spec(controller: str) -> ControllerSpec:
    """The spec of ``controller``.

    Raises
    ------
    ValueError
        For an unknown controller, naming the registered ones.
    """
    specs = _load()
    if controller not in specs:
        raise ValueError(f"controller = {controller!r} is not one of {sorted(specs)}")
    return specs[controller]


def controller_options(controller: str) -> tuple[Option, ...]:
    """The options table of ``controller`` (what ``make_firmware`` accepts as keywords).

    Raises
    ------
    ValueError
        For an unknown controller.
    """
    return get_spec(controller).options


@dataclass
class Firmware:
    """A compiled firmware image: ISR kernel plus the host-side helpers to feed it (see docs/contracts.md)."""

    controller: str
    arith: str
    spec: ControllerSpec = field(repr=False)
    isr: Any
    dtype: Any
    gain_names: tuple[str, ...]
    default_gains: np.ndarray
    gain_bounds: tuple[np.ndarray, np.ndarray]
    tbprd: int
    n_ctrl: int
    _encode: Callable[[np.ndarray], np.ndarray] = field(repr=False)
    options: dict[str, Any] = field(default_factory=dict)  # every option of the controller, resolved
    encoded_layout: tuple[tuple[str, int], ...] = ()  # (name, Q) of each entry of encode_gains' array
    safe_state: str = DEFAULT_SAFE_STATE  # the driver state of the latched safe state: "brake" or "coast"
    task: Task = field(default=DEFAULT_TASK, repr=False)  # the on-chip reference and feed-forward
    io: peripherals.BoardIO = field(default=peripherals.DEFAULT_IO, repr=False)  # the board's eQEP/ePWM

    @property
    def n_joints(self) -> int:
        """Joints the image serves."""
        return self.io.n_joints

    @property
    def layout(self) -> _isr.IsrLayout:
        """Where everything sits in the ISR's arrays (:func:`firmware.isr.isr_layout`)."""
        return _isr.isr_layout(self.n_joints)

    def new_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Power-up ``(sys_state int64[n_sys], ctrl_state dtype[n_isr + n_ctrl])``, with ``safe_state``."""
        return (_isr.new_sys_state(self.safe_state, self.n_joints),
                np.zeros(self.layout.n_isr + self.n_ctrl, dtype=self.dtype))

    def with_safe_state(self, safe_state: str) -> Firmware:
        """The same image configured for another safe state (``"brake"`` or ``"coast"``; ValueError else)."""
        safe_drive(safe_state)
        return dataclasses.replace(self, safe_state=safe_state)

    def new_outputs(self) -> tuple[np.ndarray, np.ndarray]:
        """Preallocated ``(pwm_out int64[len(pwm)], dbg float32[len(dbg)])`` (:attr:`layout`)."""
        lay = self.layout
        return np.zeros(len(lay.pwm), dtype=np.int64), np.zeros(len(lay.dbg), dtype=np.float32)

    def encode_gains(self, values_si: np.ndarray) -> np.ndarray:
        """Gain array in the firmware's dtype from SI values (ValueError naming a bad gain and its range)."""
        return self._encode(values_si)


_CACHE: dict[tuple, Firmware] = {}
_ISRS: dict[tuple, Any] = {}  # options live in the gain array: one ISR build serves them all


def make_firmware(controller: str, arith: str, *, task: Task | None = None, board: Board | None = None,
                  gains: dict[str, Any] | None = None, **options: Any) -> Firmware:
    """Build (and cache) the firmware for ``controller`` in ``arith``, for a task on a board.

    Parameters
    ----------
    controller : str
        A registered controller (:func:`controller_names`: ``"pid"``, ``"flic"``, ``"smc"`` built in).
    arith : {"fixed", "float"}
    task : Task, optional
        The on-chip task (:mod:`firmware.tasks`); default the study's 28 s circle on the 2-DOF arm.
    board : Board, optional
        The board's joints (:mod:`hardware.board`); default the study's lab arm. Its joint count must be
        the task's.
    gains : dict, optional
        Starting gains per joint, ``{gain name: [value per joint]}`` (:meth:`ControllerSpec.for_joints`):
        needed for an arm with another joint count than the controller's defaults.
    **options
        The controller's options (:func:`controller_options`), e.g. ``fc_hz`` (derivative filter corner
        frequency, Hz), ``feedforward`` (PID, FLIC: bool, default True), ``phi`` (SMC: boundary layer,
        default 0 = sign law).

    Raises
    ------
    ValueError
        For an unknown controller or arithmetic, an option the controller does not have (naming the
        allowed ones) or an option value outside its allowed range, a board and task of different joint
        counts, a controller that needs a feed-forward model the task does not have, or a board whose
        output limits the controller cannot take.
    """
    A = _arith.get(arith)
    task = task or DEFAULT_TASK
    io = peripherals.board_io(board or default_board())
    if task.n_joints != io.n_joints:
        raise ValueError(f"task {task.name!r} serves {task.n_joints} joints; board {io.board.name!r} has "
                         f"{io.n_joints}")
    spec = get_spec(controller).for_joints(io.n_joints, gains)
    resolved = spec.resolve_options(options)
    if not task.has_model and spec.uses_model(resolved):
        hint = " (set feedforward = false)" if "feedforward" in resolved else ""
        raise ValueError(f"controller {controller!r} with options {resolved} needs the task's feed-forward "
                         f"model; task {task.name!r} has none{hint}")
    volts = [j for j, joint in enumerate(io.board.joints, start=1) if not joint.torque_driven]
    if spec.commands_torque and volts:
        raise ValueError(f"controller {controller!r} commands joint torques; board {io.board.name!r} drives "
                         f"joints {volts} by motor voltage (it takes only torque-driven joints)")
    missing = [h for h in spec.task_hooks if h not in task.hooks]
    if missing:
        raise ValueError(f"controller {controller!r} needs the task hooks {missing}; task {task.name!r} has "
                         f"{sorted(task.hooks)}")
    make_step = _step_factory(spec, io, task)
    drives = None if task.drives_offset < 0 else np.asarray(task.data[task.drives_offset:])
    key = (controller, arith, tuple(resolved.items()), spec.default_gains.tobytes(), task.name,
           task.data.tobytes(), io.board)
    if key not in _CACHE:
        spec.encode_gains(spec.default_gains, A, drives=drives, **resolved)  # its checks, before any build
        isr_key = (controller, arith, task.name, task.data.tobytes(), io.board)
        if isr_key not in _ISRS:
            _ISRS[isr_key] = _isr.make_isr(make_step, A, spec.n_state, task, io)
        _CACHE[key] = Firmware(
            controller=controller, arith=arith, spec=spec, isr=_ISRS[isr_key],
            dtype=A.dtype, gain_names=spec.gain_names, default_gains=spec.default_gains.copy(),
            gain_bounds=(spec.gain_lo.copy(), spec.gain_hi.copy()), tbprd=peripherals.TBPRD,
            n_ctrl=spec.n_state, _encode=partial(spec.encode_gains, A=A, drives=drives, **resolved),
            options=resolved,
            encoded_layout=spec.encoded_layout, task=task, io=io,
        )
    return _CACHE[key]


def _step_factory(spec: ControllerSpec, io: peripherals.BoardIO, task: Task) -> Callable:
    """``spec.make_step`` for the board's output limit (a factory keyword ``v_limit``, V) and, for a
    controller with task hooks, the task (keyword ``task``)."""
    make_step = partial(spec.make_step, task=task) if spec.task_hooks else spec.make_step
    if spec.isr_saturates:  # the ISR limits each joint at its own full scale
        return make_step
    limits = set(io.v_limit)
    if limits == {qformats.V_LIMIT}:
        return make_step
    if len(limits) != 1:
        raise ValueError(f"board {io.board.name!r}: joints with different full scales {list(io.v_limit)} are "
                         "not supported by the controllers yet")
    if "v_limit" not in inspect.signature(spec.make_step).parameters:
        raise ValueError(f"controller {spec.name!r} is written for a {qformats.V_LIMIT:g} V bridge; board "
                         f"{io.board.name!r} has {io.v_limit[0]:g} (its step factory takes no v_limit)")
    return partial(make_step, v_limit=io.v_limit[0])
