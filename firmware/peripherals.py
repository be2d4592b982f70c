"""eQEP (encoder counts -> joint angle) and ePWM (voltage -> compare value + direction) conversions.

eQEP: the 32-bit position counter QPOSCNT (0 .. 2**32 - 1, wraps) is read as int32 by two's complement
(``(int32_t)QPOSCNT``: counting down through 0 gives -1). x4 quadrature decoding. Which shaft each encoder
sits on is a hardware fact read from :mod:`hardware` (``hardware/prm2dof.toml``), the same place the plant
reads it: joint 1's 3600-line encoder on the 86:1 gearmotor's output shaft, i.e. the link (14,400 counts per
link turn, 0.025 deg per count), joint 2's 500-line encoder on the back of motor 2 (2000 counts per motor
turn, joint angle = motor angle / n2 with n2 = 86 * 44 / 13). Counts are 0 at power-up, with the arm at
``q = (0, 0)``. The constants go to the C firmware as the generated ``firmware/c/board_prm2dof.h``.

- IQ: ``angle_Q24 = (counts * K) >> s`` (:func:`firmware.iqmath.iqmpy`, floor) with
  ``K = round(rad_per_count * 2**(24 + s))`` and the largest ``s`` that keeps ``K`` in int32 (so ``K`` has 31
  significant bits: relative error <= 2**-31, i.e. < 1 Q24 LSB over the whole angle range). The product fits
  int64 for every int32 count; the result fits Q24 because counts beyond :data:`COUNT_LIMIT` (the angle
  limit) are rejected before the conversion (the ISR latches a range fault).
- float32: ``angle = (float)counts * rad_per_count_f32`` (exact conversion: ``|counts| <= 2**24``).

ePWM: TBCLK = SYSCLKOUT = 150 MHz, up-down count mode with TBPRD = 3750 gives a 20 kHz symmetric PWM, and
with the action qualifier set on CMPA up-match / cleared on CMPA down-match the duty is exactly
``CMPA / TBPRD``; so the duty is quantised in steps of 1/3750 (6.4 mV of the 24 V supply). The compare value
is ``round_half_up(|V| * TBPRD / 24 V)`` clamped to [0, TBPRD]; the direction pin is 1 for V > 0, else 0.
IQ: ``cmp = (|V_Q20| * K_PWM_Q16 + 2**35) >> 36`` with ``K_PWM = TBPRD / 24 = 156.25`` exact in Q16;
float32: ``cmp = (int32)(|V| * 156.25f + 0.5f)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from firmware import iqmath
from firmware.arith import Arith
from firmware.f32math import c_literal
from firmware.kernel import closure_kernel, kernel
from firmware.qformats import ANGLE_LIMIT, Q_ANGLE, Q_VOLT
from hardware.board import Board, default_board

SYSCLK_HZ = 150_000_000
PWM_HZ = 20_000
TBPRD = SYSCLK_HZ // (2 * PWM_HZ)  # up-down count: period = 2 * TBPRD cycles


def _count_scale(rpc: float) -> tuple[int, int]:
    s = 0
    while round(rpc * 2.0 ** (Q_ANGLE + s + 1)) < 2**31:
        s += 1
    return int(round(rpc * 2.0 ** (Q_ANGLE + s))), s


@dataclass(frozen=True)
class BoardIO:
    """The eQEP and ePWM constants of a :class:`hardware.board.Board`, one entry per joint.

    Attributes
    ----------
    board : Board
        What they are derived from.
    rad_per_count, counts_per_link_rev : tuple of float
        Link angle per x4 count [rad], and counts per link revolution.
    k_count, s_count : tuple of int
        IQ count-to-angle scale: ``angle_Q24 = home_Q24 + ((counts * K) >> s)``.
    count_lo, count_hi : tuple of int
        Accepted counts: those whose angle ``home + counts * rad_per_count`` is within +-ANGLE_LIMIT.
    rpc_f32, home_f32 : tuple of np.float32
        float32 angle ``(float)counts * rpc + home``.
    home_q24 : tuple of int
        The power-up angles in Q24.
    v_limit : tuple of float
        Output saturation: the joint's full scale (bridge supply [V] or amplifier torque [N m]).
    k_pwm_q16, k_pwm_f32 : tuple
        ``TBPRD / full_scale`` in Q16 and float32 (ePWM compare per unit of output).
    """

    board: Board
    rad_per_count: tuple[float, ...]
    counts_per_link_rev: tuple[float, ...]
    k_count: tuple[int, ...]
    s_count: tuple[int, ...]
    count_lo: tuple[int, ...]
    count_hi: tuple[int, ...]
    rpc_f32: tuple[np.float32, ...]
    home_f32: tuple[np.float32, ...]
    home_q24: tuple[int, ...]
    v_limit: tuple[float, ...]
    k_pwm_q16: tuple[int, ...]
    k_pwm_f32: tuple[np.float32, ...]

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return self.board.n_joints

    def arrays(self) -> dict[str, np.ndarray]:
        """The per-joint constants as the numpy arrays the kernels capture."""
        i64 = {k: np.array(getattr(self, k), np.int64) for k in
               ("k_count", "s_count", "count_lo", "count_hi", "home_q24", "k_pwm_q16")}
        f32 = {k: np.array(getattr(self, k), np.float32) for k in ("rpc_f32", "home_f32", "k_pwm_f32")}
        return {**i64, **f32, "v_limit": np.array(self.v_limit, np.float64)}


@cache
def board_io(board: Board | None = None) -> BoardIO:
    """The eQEP/ePWM constants of ``board`` (default: the study's arm, :func:`hardware.board.default_board`).

    Raises
    ------
    ValueError
        If a home angle lies outside +-ANGLE_LIMIT, or a full scale makes ``TBPRD / full_scale`` zero in Q16.
    """
    board = board or default_board()
    rpc = tuple(1.0 / j.encoder.counts_per_link_rad(j.gear_ratio) for j in board.joints)
    for i, h in enumerate(board.home, start=1):
        if abs(h) >= ANGLE_LIMIT:
            raise ValueError(f"board {board.name!r}: home[{i}] = {h!r} rad is outside the allowed range "
                             f"(-{ANGLE_LIMIT:.6g}, {ANGLE_LIMIT:.6g})")
    scales = tuple(_count_scale(r) for r in rpc)
    k_pwm = tuple(int(iqmath.iq(TBPRD / j.full_scale, 16)) for j in board.joints)
    if min(k_pwm) <= 0:
        raise ValueError(f"board {board.name!r}: a full scale beyond {TBPRD * 2**16} leaves no PWM "
                         "resolution")
    return BoardIO(
        board=board, rad_per_count=rpc, counts_per_link_rev=tuple(2.0 * np.pi / r for r in rpc),
        k_count=tuple(k for k, _ in scales), s_count=tuple(s for _, s in scales),
        count_lo=tuple(int(np.ceil((-ANGLE_LIMIT - h) / r)) for h, r in zip(board.home, rpc, strict=True)),
        count_hi=tuple(int(np.floor((ANGLE_LIMIT - h) / r)) for h, r in zip(board.home, rpc, strict=True)),
        rpc_f32=tuple(np.float32(r) for r in rpc), home_f32=tuple(np.float32(h) for h in board.home),
        home_q24=tuple(int(iqmath.iq(h, Q_ANGLE)) for h in board.home),
        v_limit=tuple(float(j.full_scale) for j in board.joints), k_pwm_q16=k_pwm,
        k_pwm_f32=tuple(np.float32(TBPRD / j.full_scale) for j in board.joints))


# The study's board, by name (the 2-DOF CAN protocol, the reports and the tests read these).
DEFAULT_IO = board_io()
ENCODERS = DEFAULT_IO.board.encoders
LINES = tuple(e.lines for e in ENCODERS)
#: Shaft of each joint's encoder: "link" (gear output) or "motor".
ENCODER_PLACE = tuple(e.place for e in ENCODERS)
GEAR = tuple(j.gear_ratio for j in DEFAULT_IO.board.joints)
V_SUPPLY = DEFAULT_IO.v_limit[0]
#: x4 counts per link revolution (14,400 for joint 1 on the link).
COUNTS_PER_LINK_REV = DEFAULT_IO.counts_per_link_rev
RAD_PER_COUNT = DEFAULT_IO.rad_per_count
#: Largest |counts| accepted per joint (the angle limit of :mod:`firmware.qformats`; home = 0).
COUNT_LIMIT = DEFAULT_IO.count_hi
K_COUNT = DEFAULT_IO.k_count
S_COUNT = DEFAULT_IO.s_count
RPC_F32 = DEFAULT_IO.rpc_f32
K_PWM_Q16 = DEFAULT_IO.k_pwm_q16[0]
assert K_PWM_Q16 / 2.0**16 == TBPRD / V_SUPPLY, "TBPRD / 24 must be exact in Q16"
K_PWM_F32 = DEFAULT_IO.k_pwm_f32[0]


@kernel
def qposcnt_to_counts(qposcnt):
    """eQEP QPOSCNT (int64 holding 0 .. 2**32-1; higher bits ignored) -> signed int32 counts."""
    return iqmath.wrap32(qposcnt & np.int64(0xFFFFFFFF))


def make_counts_in_range(io: BoardIO = DEFAULT_IO):
    """Kernel ``(j, counts) -> bool``: True when joint ``j``'s counts are within ``io.count_lo ..
    count_hi``."""
    arr = io.arrays()
    lo, hi = arr["count_lo"], arr["count_hi"]

    def in_range(j, counts):
        return counts <= hi[j] and counts >= lo[j]

    return closure_kernel(in_range)  # one cache entry per board (firmware/kernel.py)


#: :func:`make_counts_in_range` of the study's board.
counts_in_range = make_counts_in_range()


def make_counts_to_angle(A: Arith, io: BoardIO = DEFAULT_IO):
    """Kernel ``(j, counts) -> joint angle`` of joint ``j`` in ``A`` (Q24 register or float32)."""
    arr = io.arrays()
    if A.fixed:
        k, s, home = arr["k_count"], arr["s_count"], arr["home_q24"]

        def conv(j, counts):
            return iqmath.iqmpy(counts, k[j], s[j]) + home[j]
    else:
        rpc, home = arr["rpc_f32"], arr["home_f32"]

        def conv(j, counts):
            return np.float32(counts) * rpc[j] + home[j]
    return closure_kernel(conv)


def make_volts_to_pwm(A: Arith, io: BoardIO = DEFAULT_IO):
    """Kernel ``(j, v) -> (cmp, dir)``: ePWM compare value (0 .. TBPRD) and direction pin of joint ``j``'s
    output ``v`` (V, or N m for a torque-driven joint)."""
    tbprd = np.int64(TBPRD)
    arr = io.arrays()
    if A.fixed:
        k_pwm = arr["k_pwm_q16"]
        shift = np.int64(Q_VOLT + 16)

        def conv(j, v):
            mag = v if v >= 0 else -v
            c = iqmath.iqrmpy(mag, k_pwm[j], shift)
            c = c if c < tbprd else tbprd
            return c, np.int64(1) if v > 0 else np.int64(0)
    else:
        half = np.float32(0.5)
        k_pwm = arr["k_pwm_f32"]
        vmax = arr["v_limit"].astype(np.float32)

        def conv(j, v):
            mag = v if v >= np.float32(0.0) else -v
            if mag != mag:  # NaN: no drive (the ISR latches a fault before this anyway)
                mag = np.float32(0.0)
            mag = mag if mag < vmax[j] else vmax[j]  # also keeps the float -> int conversion defined
            c = np.int64(np.int32(mag * k_pwm[j] + half))
            c = c if c < tbprd else tbprd
            return c, np.int64(1) if v > np.float32(0.0) else np.int64(0)
    return closure_kernel(conv)


# ------------------------------------------------------------------------------------ the C board header
#: The C twin of each shipped task (:data:`firmware.tasks.TASKS`): its reference and feed-forward functions
#: (``firmware/c/tasks.h``) and a name per entry of its data.
C_TASKS: dict[str, tuple[str, str]] = {
    "prm2dof-circle": ("task_circle_reference", "task_circle_feedforward"),
    "dh3-helix": ("task_helix_reference", "task_zero_feedforward"),
    "joint-quintic": ("task_quintic_reference", "task_zero_feedforward"),
    "setpoints": ("task_setpoint_reference", "task_zero_feedforward"),
    "planar3r-contour": ("task_contour_reference", "task_zero_feedforward"),
}
#: The C twins of the tasks' own hooks (:attr:`firmware.tasks.Task.hooks`): task -> {hook: C function}; the
#: board header names each as ``BOARD_TASK_HOOK_<HOOK>`` (a controller's C body calls it by that name). The
#: hook ``inverse_dynamics`` of a task with a model (:func:`firmware.tasks.with_model`) is
#: ``rnea_inverse_dynamics`` on the task's model block, and its feed-forward ``task_model_feedforward``.
C_TASK_HOOKS: dict[str, dict[str, str]] = {
    "planar3r-contour": {"position_reference": "task_contour_position_reference"},
}
#: The board header of the study's board and task, shipped in ``firmware/c`` (``board.h``'s default).
DEFAULT_BOARD_HEADER = "board_prm2dof.h"


def _c_ident(text: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in text).upper()


def _c_hooks(task) -> dict[str, str]:
    """The board header's ``BOARD_TASK_HOOK_<HOOK>`` line of every hook the task has a C twin for: its own
    C functions (:data:`C_TASK_HOOKS`), and for a task with a model the inverse dynamics,
    ``rnea_inverse_dynamics`` on its model block."""
    own = C_TASK_HOOKS.get(task.name, {})
    out = {h: f"#define BOARD_TASK_HOOK_{_c_ident(h)} {fn}" for h, fn in own.items()}
    if task.model_offset >= 0:
        out["inverse_dynamics"] = ("#define BOARD_TASK_HOOK_INVERSE_DYNAMICS(p, n, q, qd, qdd, tau) "
                                   f"rnea_inverse_dynamics((p) + {task.model_offset}, (n), (q), (qd), (qdd), "
                                   "(tau))")
    return out


def _c_feedforward(task, ff_fn: str) -> str:
    """The board header's ``BOARD_TASK_FEEDFORWARD``: the task's own, or the model-based one on its model
    and drive blocks."""
    if task.drives_offset >= 0:
        return (f"#define BOARD_TASK_FEEDFORWARD(p, n, r) task_model_feedforward((p) + {task.model_offset}, "
                f"(p) + {task.drives_offset}, (n), (r))")
    return f"#define BOARD_TASK_FEEDFORWARD {ff_fn}"


def _task_data_names(task) -> list[str]:
    """A name per entry of the task's data: its own parameters, then its model and drive blocks."""
    from firmware import model, rnea, tasks

    n = task.n_joints
    own = len(task.data) if task.model_offset < 0 else task.model_offset
    if task.name == "prm2dof-circle" and own == len(model.NOMINAL):
        names = list(model.NOMINAL)
    elif task.name == "dh3-helix":
        names = list(tasks.HELIX_KEYS)
    elif task.name == "joint-quintic":
        names = ["seconds", *(f"home{j + 1}" for j in range(n)), *(f"goal{j + 1}" for j in range(n))]
    elif task.name == "planar3r-contour":
        from firmware import contour

        n_tab = int(task.data[contour.C_NTAB])
        names = [*contour.CONTOUR_KEYS, *(f"hold{j + 1}" for j in range(contour.N_JOINTS)),
                 *(f"{what}[{i}]" for what in ("q2", "q3", "dq2", "dq3") for i in range(n_tab))]
    else:
        names = [f"data[{i}]" for i in range(own)]
    if task.model_offset >= 0:
        names += ["model.n", "model.gx", "model.gy", "model.gz",
                  *(f"link{j + 1}.{k}" for j in range(n) for k in rnea.LINK_KEYS)]
    if task.drives_offset >= 0:
        names += [f"drive{j + 1}.{k}" for j in range(n) for k in rnea.DRIVE_KEYS]
    return names


def board_header_name(io: BoardIO, task) -> str:
    """File name of the board header of ``io`` running ``task``: :data:`DEFAULT_BOARD_HEADER` for the
    study's board and task, else ``board_<board>_<task>.h``."""
    from firmware.tasks import DEFAULT_TASK

    if io.board == default_board() and task.name == DEFAULT_TASK.name and \
            np.array_equal(task.data, DEFAULT_TASK.data):
        return DEFAULT_BOARD_HEADER
    return f"board_{_c_ident(io.board.name).lower()}_{_c_ident(task.name).lower()}.h"


def board_header(io: BoardIO, task) -> str:
    """Text of the C board header of ``io`` running ``task`` (``firmware/c/board.h`` includes it).

    It states every per-joint constant the C ISR and the eQEP/ePWM conversions use (the arrays of
    :class:`BoardIO`), the controllers' output limit, the task's C functions and its data, and a
    fingerprint ``BOARD_ID`` of all of it (an exported gains header checks it). The study's board and task
    give ``firmware/c/board_prm2dof.h`` (``python -m firmware.generated``); another board's header is
    written beside its exported gains header (:func:`tuning.export.write_header`).

    Raises
    ------
    ValueError
        For a task of another joint count than the board's, or one without a C twin (:data:`C_TASKS`).
    """
    import hashlib
    import textwrap

    n = io.n_joints
    if task.n_joints != n:
        raise ValueError(f"task {task.name!r} serves {task.n_joints} joints; board {io.board.name!r} has {n}")
    if task.name not in C_TASKS:
        raise ValueError(f"task {task.name!r} has no C twin in firmware/c/tasks.c; those with one: "
                         f"{sorted(C_TASKS)}")
    hooks = _c_hooks(task)
    missing = sorted(set(task.hooks) - set(hooks))
    if missing:
        raise ValueError(f"task {task.name!r}: the hooks {missing} have no C twin (firmware.peripherals."
                         "C_TASK_HOOKS)")
    name = board_header_name(io, task)
    guard = f"DSPTWIN_{_c_ident(name.removesuffix('.h'))}_H"
    ref_fn, ff_fn = C_TASKS[task.name]

    def init(values) -> str:
        return "{" + ", ".join(values) + "}"

    def i64(v) -> str:
        return str(int(v))

    body = [f"#define BOARD_NAME \"{io.board.name}\"", f"#define BOARD_N_JOINTS {n}", ""]
    for j, joint in enumerate(io.board.joints):
        what = "torque-driven, amplifier full scale" if joint.torque_driven else "bridge supply"
        body += [f"/* joint {j + 1}: {joint.encoder.lines} lines on the {joint.encoder.place} shaft, gear "
                 f"{joint.gear_ratio:g}, {io.counts_per_link_rev[j]:.1f} counts per link revolution,",
                 f" * home {io.board.home[j]!r} rad, {what} {joint.full_scale:g} */"]
    body += [
        "",
        "/* eQEP: counts -> joint angle, IQ home_Q24 + ((counts * K) >> S) (Q24), float32",
        " * (float)counts * RPC + HOME; accepted counts COUNT_LO .. COUNT_HI (the joint-angle limit). */",
        f"#define BOARD_QEP_K_INIT {init(i64(v) for v in io.k_count)}",
        f"#define BOARD_QEP_S_INIT {init(i64(v) for v in io.s_count)}",
        f"#define BOARD_QEP_COUNT_LO_INIT {init(i64(v) for v in io.count_lo)}",
        f"#define BOARD_QEP_COUNT_HI_INIT {init(i64(v) for v in io.count_hi)}",
        f"#define BOARD_QEP_HOME_Q24_INIT {init(i64(v) for v in io.home_q24)}",
        f"#define BOARD_QEP_RPC_F32_INIT {init(c_literal(v) for v in io.rpc_f32)}",
        f"#define BOARD_QEP_HOME_F32_INIT {init(c_literal(v) for v in io.home_f32)}",
        "",
        "/* ePWM: compare = round(|v| * K_PWM) clamped to TBPRD, K_PWM = TBPRD / full scale in Q16 and",
        " * float32; the ISR saturates joint j's output at +-V_LIMIT[j] (its full scale: V, or N m for a",
        " * torque-driven joint). */",
        f"#define BOARD_PWM_K_Q16_INIT {init(i64(v) for v in io.k_pwm_q16)}",
        f"#define BOARD_PWM_K_F32_INIT {init(c_literal(v) for v in io.k_pwm_f32)}",
        f"#define BOARD_V_LIMIT_INIT {init(repr(float(v)) for v in io.v_limit)}",
    ]
    if len(set(io.v_limit)) == 1:
        body.append(f"#define BOARD_CTRL_V_LIMIT {float(io.v_limit[0])!r} /* the controllers' output and "
                    "integrator limit (make_pid_step's v_limit) */")
    else:
        body.append("/* the joints' full scales differ: no BOARD_CTRL_V_LIMIT (the controllers need one) */")
    names = _task_data_names(task)
    data = [f"    {c_literal(v)}, /* {k} */" for k, v in zip(names, np.asarray(task.data, np.float32),
                                                        strict=True)]
    body += [
        "",
        f"/* On-chip task {task.name!r} (firmware/tasks.py; its C twin in tasks.c):",
        *(f" * {line}" for line in textwrap.wrap(task.summary.replace("*/", "* /") + ".", 100)),
        " * r = float[5 BOARD_N_JOINTS] grouped by quantity (q, qd, qdd, ff, tau): reference(data, k, n, r)",
        " * writes r[0:3n] at tick k, feedforward(data, n, r) writes r[3n:5n]. */",
        f"#define BOARD_TASK_NAME \"{task.name}\"",
        f"#define BOARD_TASK_REFERENCE {ref_fn}",
        _c_feedforward(task, ff_fn),
        *(hooks[h] for h in sorted(task.hooks)),
        f"#define BOARD_TASK_N_TICKS {task.n_ticks}",
        f"#define BOARD_TASK_N_DATA {len(task.data)}",
        "#define BOARD_TASK_DATA_INIT { \\",
        *(line + " \\" for line in data),
        "}",
    ]
    fingerprint = hashlib.sha256("\n".join(body).encode()).hexdigest()[:8]
    head = [
        f"/* GENERATED from board {io.board.name!r} and task {task.name!r} by",
        " * firmware.peripherals.board_header (`python -m firmware.generated` for the study's, tuning.export",
        " * for another): do not edit. The board the C firmware is built for: per joint its eQEP and ePWM",
        " * constants, and the on-chip task. board.h includes it: -DDSPTWIN_BOARD_HEADER=\"<this file>\"",
        " * selects it, board_prm2dof.h is the default. */",
        f"#ifndef {guard}", f"#define {guard}", "",
        f"#define BOARD_ID 0x{fingerprint}u /* fingerprint of the rest (exported gains headers check it) */",
    ]
    return "\n".join(head + body + ["", f"#endif /* {guard} */", ""])


def board_id(io: BoardIO, task) -> str:
    """The ``BOARD_ID`` literal of :func:`board_header` (``0x...u``)."""
    text = board_header(io, task)
    return text.split("#define BOARD_ID ", 1)[1].split(" ", 1)[0]
