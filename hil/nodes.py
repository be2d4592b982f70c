"""The two CAN nodes of the HIL loop: the firmware (DSP board) and the plant (arm + drivers).

Each node owns one python-can bus and talks only through frames of its arm's protocol
(:func:`hil.protocol.protocol_database`: ``hil/dsptwin.dbc`` for the study's 2 joints, the generated one of
:mod:`hil.dbcgen` for N joints: two joints per ENCODER and per PWM frame). One control period ``k`` is, as in
the direct loop (:mod:`hil.loop`)::

    plant.publish()            ENCODER frames of period k: the counts after plant step k-1 (0 at power-up)
    firmware.step(k)           wait for the period's sample, ISR(counts, rx_ok), PWM frames (+ STATUS at
                               10 Hz / on change)
    plant.step(k)              wait for the PWM frames of period k, apply them, plant step -> counts
    plant.prepare_sample(k+1)  encode the next period's ENCODER frames (period 0's: before the first)

With ``sync=True`` (both nodes count the same periods: lockstep, or both in one process) a frame whose
rolling counter is not the current period's is ``late`` and ignored; with ``sync=False`` (a node paced by
its own clock) only repeated and stale counters are rejected.

The firmware node runs its ENCODER frames' checks, the ISR and the PWM payloads of each period through
the compiled kernels of :mod:`hil.nodekernel` when they cover the protocol (``compiled``): the receiver's
rules and the codec's bytes, proven equal to the interpreted path (:meth:`FirmwareNode._period`, the
reference) by ``tests/hil/test_node_kernel.py``, in about half a real-time tick's time. The plant node
runs its PWM frames' checks, the driver's command and timeout, the plant step and its ENCODER payloads the
same way (:meth:`PlantNode.step`'s interpreted path is the reference).

Each node checks the content of a frame through its receiver's validators, before the frame takes its
counter slot (so a refused frame leaves the slot to the genuine frame of the period): the plant refuses a
PWM compare value above TBPRD (``compare``) and a driver state the driver does not have (``drive``), the
firmware a CLEAR_FAULT key other than ``CLEAR_KEY`` (``key``) and an ENCODER frame whose counts jump further
than its joints' motors can turn in the elapsed periods (``implausible``, :func:`encoder_jump_limits`).

A period's data in several frames (an arm of more than two joints). Every frame is checked on its own, by
the rules above (its own counter, checksum, content check and counter slot), and:

- Firmware: the period's encoder sample is the set of every ENCODER frame of the period, all accepted and
  all carrying the same counter (in lockstep: the period's; unsynchronised: one counter, frames accepted in
  the same or adjacent periods). Only a complete set is a sample: the ISR runs with ``rx_ok`` and all the
  counts; when any frame of the set is missing or refused, the period has no sample (the ISR runs with
  ``rx_ok=False`` on the last valid counts, and its watchdog counts the period, latching the safe state after
  ``WATCHDOG_TICKS`` such periods, see ``firmware.isr``). The controller never mixes joints sampled in
  different periods. Each accepted frame still moves its joints' unwrap reference (the 24-bit extension and
  the plausibility check of its next frame are per frame, as the receiver's counter rules are).
- Plant: each PWM frame commands its own joints, as a CAN drive obeys its own command frame: the joints of a
  frame that arrived take its compare values and direction pins; the joints of a missing or refused frame
  hold their last command. The drivers share one driver-state line (the plant steps take one driver state):
  it takes the ``Drive`` of the period's accepted frames, and when they differ the safer one (brake over
  coast over drive: the one image sends one value in every frame of a period, so they differ only across a
  latch); without any frame it holds. After ``cmd_timeout_ticks`` periods without one of the PWM frames, the
  whole driver enters its own safe state (``safe_state``: brake by default, as the firmware's; see
  :mod:`hardware.driver`), since some of its bridges have no valid command, until every frame has come back
  within the timeout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import can
import numpy as np

from firmware.isr import (
    STATE_FAULT,
    SYS_CLEAR_REFUSED,
    WATCHDOG_TICKS,
    isr_layout,
    request_fault_clear,
    status,
)
from firmware.layout import Layout
from firmware.model import NOMINAL
from firmware.peripherals import GEAR, V_SUPPLY, board_io
from firmware.registry import Firmware
from hardware.board import Board, default_board
from hardware.driver import DEFAULT_SAFE_STATE, DRIVE_BRAKE, DRIVE_COAST, DRIVE_NAMES, DRIVE_ON, safe_drive
from hil import nodekernel
from hil.faults import SensorFaults
from hil.loop import LoopPlant, loop_plant
from hil.protocol import (
    CLEAR_FAULT_ID,
    CLEAR_KEY,
    COUNT_BITS,
    STATUS_ID,
    FrameCodec,
    JointFrame,
    Receiver,
    Validator,
    joint_frames,
    protocol_database,
    to_s24,
    unwrap_s24,
)
from plant.armfile import ArmModel
from plant.robot import PlantParams

_U32 = 0xFFFFFFFF

ENCODER_JUMP_MARGIN = 2.0
"""Factor on the no-load speed in :func:`encoder_jump_limits` (see there for why 2)."""

UNCHECKED_JUMP = 1 << (COUNT_BITS - 1)
"""The jump limit of a joint with no speed bound (a torque-driven joint without ``limits.velocity``): the
largest jump the 24-bit count can carry unambiguously, so the check never refuses its frames."""

#: Which driver state wins when the PWM frames of one period disagree (see the module docstring).
_DRIVE_RANK = {DRIVE_ON: 0, DRIVE_COAST: 1, DRIVE_BRAKE: 2}


def no_load_link_speeds(arm: ArmModel) -> tuple[float, ...]:
    """Per joint, the fastest its link turns on its own drive (rad/s): the motor's no-load speed
    ``V_supply / K_b`` through its gear, ``V_supply / (K_b n)``; for a torque-driven joint (no motor, no
    back-emf to bound it) its ``limits.velocity``, ``inf`` when the arm file gives none.

    Parameters
    ----------
    arm : ArmModel
        The arm (its arm file is the data sheet the firmware is configured from).
    """
    out = []
    for joint in arm.joints:
        m = joint.motor
        out.append(m.V_supply / (m.K_b * joint.gear.ratio) if m is not None else float(joint.limits.velocity))
    return tuple(out)


def encoder_jump_limits(dt: float = 1e-3, margin: float = ENCODER_JUMP_MARGIN, *, board: Board | None = None,
                        link_speed: Sequence[float] | None = None) -> tuple[int, ...]:
    """Largest plausible change of each joint's encoder count in one period ``dt``, in counts.

    ``ceil(margin * w_max * dt / rad_per_count) + 1`` per joint, with ``w_max`` the link rate at the motor's
    no-load speed (the speed at which the back-emf cancels the whole supply) seen through its gear, and
    ``rad_per_count`` the link radians per count of that joint's encoder (whichever shaft it sits on: on the
    study's link 1 it is 2 pi / 14400, on its motor 2 it is 2 pi / (2000 n2), so the gear enters once either
    way). The extra count is the quantisation (a shaft at the limit can show one count more in a period,
    depending on where the edges fall). A joint whose ``w_max`` is infinite is not checked
    (:data:`UNCHECKED_JUMP`).

    On the study's board ``w_max = V_SUPPLY / (K_b n)`` comes from the chip's nominal model
    (:data:`firmware.model.NOMINAL`): the check runs on the firmware side, which cannot see the plant. Any
    other board takes it from ``link_speed``, the arm file's data sheet (:func:`no_load_link_speeds`).

    Why ``margin = 2``: a load can drive the motor somewhat beyond its no-load speed (gravity on a falling
    link, a payload, a true K_b below the nominal one, plus the count quantisation), so a factor 1 would
    reject genuine samples; 2 leaves room for that spread (``tests/hil/test_can_nodes.py`` holds the plant's
    full-drive and coasting peaks, payload included, below 0.65 of these limits), while a corrupted or forged
    sample (a count jumping by hundreds or thousands) stays one to two orders of magnitude beyond it.

    Parameters
    ----------
    dt : float
        Control period (s).
    margin : float
        Factor on the no-load speed (> 0).
    board : Board, optional
        The board the firmware is built for (``fw.io.board``); default the study's.
    link_speed : sequence of float, optional
        ``w_max`` per joint (rad/s, > 0, ``inf``: unchecked); default the nominal model's, on the study's
        board only.

    Raises
    ------
    ValueError
        For a bad ``dt``, ``margin`` or ``link_speed``, or no ``link_speed`` for a board other than the
        study's.
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}: must be a finite period > 0 s")
    if not (math.isfinite(margin) and margin > 0):
        raise ValueError(f"margin = {margin!r}: must be a finite factor > 0")
    board = board or default_board()
    n = board.n_joints
    if link_speed is None:
        if board != default_board():
            raise ValueError(f"link_speed = None: board {board.name!r} needs its {n} no-load link rates in "
                             "rad/s (hil.nodes.no_load_link_speeds(arm)); the nominal model is the study's "
                             "arm's")
        link_speed = [V_SUPPLY / (NOMINAL[f"Kb{j + 1}"] * GEAR[j]) for j in range(n)]
    speeds = [float(w) for w in link_speed]
    if len(speeds) != n or not all(w > 0 for w in speeds):  # also refuses NaN
        raise ValueError(f"link_speed = {list(link_speed)!r}: must be {n} link rates > 0 rad/s "
                         "(inf: unchecked)")
    rad_per_count = board_io(board).rad_per_count
    return tuple(UNCHECKED_JUMP if math.isinf(w) else math.ceil(margin * w * dt / rad_per_count[j]) + 1
                 for j, w in enumerate(speeds))


def _poll(bus: can.BusABC, timeout: float, take: Callable[[can.Message], None],
          done: Callable[[], bool]) -> bool:
    """Hand frames to ``take`` until ``done()`` (True) or until ``timeout`` s passed without it (False)."""
    if done():
        return True
    deadline = time.perf_counter() + timeout
    remaining = timeout
    while True:
        msg = bus.recv(remaining)
        if msg is None:
            return False
        take(msg)
        if done():
            return True
        if timeout > 0:
            remaining = max(0.0, deadline - time.perf_counter())


def _clear_key(values: dict[str, int], periods: int) -> str | None:
    """Receiver validator: ``key`` when a CLEAR_FAULT frame does not carry :data:`CLEAR_KEY`."""
    return None if values["Key"] == CLEAR_KEY else "key"


def _names(frames: Sequence[JointFrame]) -> tuple[str, ...]:
    return tuple(f.name for f in frames)


def _pwm_signals(frame: JointFrame, pwm: Layout) -> tuple[tuple[str, int, str, int], ...]:
    """Per joint of a PWM frame: its Cmp signal and that value's index in the ISR's ``pwm_out`` layout, its
    Dir signal and that index."""
    return tuple((f"Cmp{j + 1}", pwm.index(f"cmp{j + 1}"), f"Dir{j + 1}", pwm.index(f"dir{j + 1}"))
                 for j in frame.joints)


def _standard_data(msg: can.Message) -> bool:
    """Whether ``msg`` is a classic data frame with a standard ID, the only format the kernels take (the
    receiver counts any other as ``format``)."""
    return not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd)


def _check_compiled(compiled: object) -> None:
    if compiled not in (None, True, False):
        raise ValueError(f"compiled = {compiled!r}: allowed None (when covered), True, False")


def _not_covered() -> ValueError:
    return ValueError("compiled = True: the compiled period does not cover this protocol "
                      "(hil.nodekernel.layout); use compiled = None or False")


def _pwm_index(joints: tuple[tuple[str, int, str, int], ...], drive: int, signal: str) -> int | None:
    """The index in ``pwm_out`` of ``signal`` of a PWM frame of ``joints`` (:func:`_pwm_signals`), whose
    driver state is at ``drive``; ``None`` for another signal."""
    if signal == "Drive":
        return drive
    for cmp_name, i_cmp, dir_name, i_dir in joints:
        if signal in (cmp_name, dir_name):
            return i_cmp if signal == cmp_name else i_dir
    return None


def _check_joints(frames: Sequence[JointFrame], n: int, what: str) -> None:
    carried = sum(len(f.joints) for f in frames)
    if carried != n:
        raise ValueError(f"protocol: its {_names(frames)} frames carry {carried} joints; {what} has {n}")


class FirmwareNode:
    """The DSP board: ISR on each period's ENCODER frames, PWM frames out, STATUS heartbeat, CLEAR_FAULT in.

    Parameters
    ----------
    bus : can.BusABC
        Its bus.
    fw : Firmware
        The firmware build; its joints (``fw.n_joints``) choose the protocol
        (:func:`hil.protocol.protocol_database`).
    gains : ndarray, optional
        SI gains (default ``fw.default_gains``).
    n_record : int
        Periods to record (``dbg`` and ``pwm`` per period); 0 records nothing.
    status_period_ticks : int
        Heartbeat period in control periods (100 = 10 Hz at 1 kHz); STATUS is also sent on every change.
    dt : float
        Control period (s), for event times and the encoder plausibility check.
    link_speed : sequence of float, optional
        Per joint the link's no-load rate (rad/s) of the plausibility check (:func:`encoder_jump_limits`;
        needed for a board other than the study's: :func:`no_load_link_speeds` of its arm).
    compiled : bool, optional
        Run each period's ENCODER checks, ISR and PWM payloads through the compiled kernels of
        :mod:`hil.nodekernel` (the same frames, counters and state as the interpreted receiver and codecs,
        proven by tests, in about half the time of a real-time tick): ``None`` (default) when they cover
        the protocol, ``True`` always (ValueError when they do not), ``False`` never.

    Attributes
    ----------
    jump_limit : tuple of int
        Largest accepted change of each encoder count per elapsed period (:func:`encoder_jump_limits`).
    counts : list of int
        The unbounded counts extended from the frames' 24-bit values, per joint (read-only: a copy).
    heard : bool
        Whether the last :meth:`step` accepted at least one ENCODER frame (the plant is alive, even when
        the sample was incomplete).
    """

    def __init__(self, bus: can.BusABC, fw: Firmware, gains: np.ndarray | None = None, n_record: int = 0,
                 status_period_ticks: int = 100, dt: float = 1e-3,
                 link_speed: Sequence[float] | None = None, compiled: bool | None = None) -> None:
        _check_compiled(compiled)
        if not (isinstance(status_period_ticks, int) and status_period_ticks >= 1):
            raise ValueError(f"status_period_ticks = {status_period_ticks!r}: must be an integer >= 1")
        n = fw.n_joints
        db = protocol_database(n)
        self.bus, self.fw, self.dt, self.n_joints = bus, fw, dt, n
        self.isr = fw.isr
        self.gains = fw.encode_gains(fw.default_gains if gains is None else np.asarray(gains, np.float64))
        self.sys_state, self.ctrl_state = fw.new_state()
        self.pwm, self.dbg = fw.new_outputs()
        self.jump_limit = encoder_jump_limits(dt, board=fw.io.board, link_speed=link_speed)
        enc, pwm = joint_frames(db, "ENCODER"), joint_frames(db, "PWM")
        _check_joints(enc, n, f"firmware for board {fw.io.board.name!r}")
        # per ENCODER frame ID: (joint, its Count signal) pairs
        self._enc = {f.frame_id: tuple((j, f"Count{j + 1}") for j in f.joints) for f in enc}
        validators = {"CLEAR_FAULT": _clear_key,
                      **{f.name: self._plausible(self._enc[f.frame_id]) for f in enc}}
        self.rx = Receiver(db, accept=(*_names(enc), "CLEAR_FAULT"), ignore=(*_names(pwm), "STATUS"),
                           tick_s=dt, validators=validators)
        self._tx_pwm = [(FrameCodec(f.message), _pwm_signals(f, fw.layout.pwm)) for f in pwm]
        self._drive = fw.layout.pwm.index("drive")  # the driver-state lines in pwm_out
        self.tx_status = FrameCodec(db.get_message_by_frame_id(STATUS_ID))
        self.status_period = status_period_ticks
        self._counts = np.zeros(n, np.int64)
        self.sent = {**dict.fromkeys(_names(pwm), 0), "STATUS": 0}
        self.missed = 0
        self.clears = 0  # CLEAR_FAULT requests received (the ISR applies or refuses each)
        self.heard = False
        self.events: list[dict] = []
        self._last_status: tuple[int, int, int] | None = None
        self._pending: can.Message | None = None
        # ENCODER ID -> (tick, counter) of its frame accepted since the last sample
        self._fresh: dict[int, tuple[int, int]] = {}
        self.record_dbg = np.zeros((n_record, len(fw.layout.dbg)), np.float32)
        self.record_pwm = np.zeros((n_record, len(fw.layout.pwm)), np.int64)
        self.ticks = 0
        self._qposcnt = np.zeros(n, np.int64)  # the eQEP position counters the ISR reads
        self._kernels = None
        lay = nodekernel.layout(enc, pwm, self.rx, self._pwm_source) if compiled is not False else None
        if lay is not None:
            self._setup_kernels(lay)
        elif compiled is True:
            raise _not_covered()
        # Compile the ISR for these argument types now, on scratch state: a first-call JIT inside the
        # loop would stall it for seconds (minutes in an emulated VM) and the peer would time out.
        self.isr(self.sys_state.copy(), self.ctrl_state.copy(), self.gains, np.zeros(n, np.int64), True,
                 *fw.new_outputs())

    @property
    def compiled(self) -> bool:
        """Whether each period runs through the compiled kernels (:mod:`hil.nodekernel`)."""
        return self._kernels is not None

    @property
    def counts(self) -> list[int]:
        """The unbounded counts extended from the frames' 24-bit values, per joint (a copy)."""
        return [int(c) for c in self._counts]

    def _pwm_source(self, frame: int, signal: str) -> int | None:
        """The index in ``pwm_out`` that :meth:`_send_pwm` sends in ``signal`` of PWM frame ``frame`` (its
        index in the protocol's PWM frames), or ``None``."""
        return _pwm_index(self._tx_pwm[frame][1], self._drive, signal)

    def _setup_kernels(self, lay: nodekernel.NodeLayout) -> None:
        """Build the compiled period (its state beside the reference's) and compile it now, on scratch
        state, for the same reason as the ISR below."""
        self._rxs = nodekernel.new_rx_state(lay.enc_ids, self.rx)
        self._enc_row = {fid: i for i, fid in enumerate(lay.enc_ids)}
        names = {f: self.rx.db.get_message_by_frame_id(f).name for f in lay.enc_ids}
        self._enc_stats = [self.rx.stats[names[f]] for f in lay.enc_ids]
        self._payloads = tuple(np.frombuffer(codec.frame.data, np.uint8) for codec, _ in self._tx_pwm)
        take = nodekernel.make_take(lay, self.jump_limit)
        finish = nodekernel.make_finish(self.isr, self.n_joints, lay)
        take(bytearray(int(lay.enc_length[0])), int(lay.enc_length[0]), 0, 0, -1, self._rxs.copy(),
             self._counts.copy())
        finish(self.sys_state.copy(), self.ctrl_state.copy(), self.gains, self._qposcnt.copy(),
               self._rxs.copy(), self._counts.copy(), True, True, 0, *self.fw.new_outputs(),
               tuple(p.copy() for p in self._payloads), self.record_dbg[:0], self.record_pwm[:0])
        self._kernels = (take, finish)

    def clear_summary(self) -> dict[str, int]:
        """CLEAR_FAULT requests received and refused by the ISR (inputs not yet valid again)."""
        return {"clear_requests": self.clears, "clears_refused": int(self.sys_state[SYS_CLEAR_REFUSED])}

    def enter_safe_state(self, k: int) -> int:
        """The plant is gone: run the ISR without samples from period ``k`` on, without waiting, until its
        watchdog latches (each period's PWM frames are still sent: the last ones command the safe state).

        Returns the number of periods run in all (``k`` + the extra ones).
        """
        for i in range(WATCHDOG_TICKS + 1):
            if status(self.sys_state)[0] == STATE_FAULT:
                return k + i
            self.step(k + i, 0.0)
        return k + WATCHDOG_TICKS + 1

    def _plausible(self, joints: tuple[tuple[int, str], ...]) -> Validator:
        """Receiver validator of one ENCODER frame: ``implausible`` when a count of its ``joints`` moved
        further than its motor can in ``periods``."""
        def check(values: dict[str, int], periods: int) -> str | None:
            for j, name in joints:
                c = int(self._counts[j])
                if abs(unwrap_s24(c, values[name]) - c) > periods * self.jump_limit[j]:
                    return "implausible"
            return None

        return check

    def _on_other(self, fid: int, values: dict) -> None:
        if fid == CLEAR_FAULT_ID:
            request_fault_clear(self.sys_state)
            self.clears += 1

    def _take(self, msg: can.Message, expected: int | None) -> None:
        """Check one received frame and act on it: an ENCODER frame moves its joints' counts and joins the
        period's sample, a CLEAR_FAULT frame requests a clear."""
        fid = msg.arbitration_id
        joints = self._enc.get(fid)
        values = self.rx.check(msg, expected if joints is not None else None)
        if values is None:
            return
        if joints is None:
            self._on_other(fid, values)
            return
        for j, name in joints:
            self._counts[j] = unwrap_s24(int(self._counts[j]), values[name])
        self._fresh[fid] = (self.rx.tick, values["Counter"])
        self.heard = True

    def _take_compiled(self, msg: can.Message, expected: int | None) -> None:
        """:meth:`_take` through the compiled check (:mod:`hil.nodekernel`) for an ENCODER frame."""
        i = self._enc_row.get(msg.arbitration_id)
        if i is None or not _standard_data(msg):
            self._take(msg, expected)  # the receiver's own rules: format, other IDs, CLEAR_FAULT
            return
        code = self._kernels[0](msg.data, msg.dlc, i, self.rx.tick, -1 if expected is None else expected,
                                self._rxs, self._counts)
        if code >= nodekernel.TAKE_COMPLETE:
            code -= nodekernel.TAKE_COMPLETE
            self._complete = True
        self._enc_stats[i][nodekernel.TAKE_CODES[code]] += 1
        if code == 0:
            self.heard = True

    def _sample(self) -> bool:
        """Whether the frames accepted since the last sample form one: every ENCODER frame, one counter,
        accepted within one period of each other."""
        fresh = self._fresh
        if len(fresh) != len(self._enc):
            return False
        ticks = [t for t, _ in fresh.values()]
        return len({c for _, c in fresh.values()}) == 1 and max(ticks) - min(ticks) <= 1

    def await_peer(self, timeout: float, heartbeat_s: float = 0.05) -> bool:
        """Send STATUS every ``heartbeat_s`` until a frame arrives (kept for :meth:`step`) or timeout."""
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            self.send_status()
            msg = self.bus.recv(heartbeat_s)
            if msg is not None:
                self._pending = msg
                return True
        return False

    def send_status(self) -> None:
        """Send a STATUS frame now."""
        st, flags, overruns = status(self.sys_state)
        self.bus.send(self.tx_status.encode(State=int(st) & 0xFF, FaultFlags=int(flags) & 0xFF,
                                            Overruns=min(int(overruns), 0xFFFF)))
        self.sent["STATUS"] += 1

    def step(self, k: int, timeout: float = 0.0, sync: bool = True) -> bool:
        """Run control period ``k``; returns whether the period's sample arrived complete (``rx_ok``).

        Parameters
        ----------
        k : int
            Period index (its low 4 bits are the expected ENCODER counter when ``sync``).
        timeout : float
            Seconds to wait for the period's ENCODER frames.
        sync : bool
            Require the frames of period ``k``.
        """
        if k < 0:
            raise ValueError(f"k = {k!r}: a period index must be >= 0")
        self.rx.tick = k
        self.heard = False
        ok = self._period_compiled(k, timeout, sync) if self._kernels is not None else \
            self._period(k, timeout, sync)
        if not ok:
            self.missed += 1
        st = status(self.sys_state)
        st = (int(st[0]), int(st[1]), int(st[2]))
        faulted = st[1] != 0
        last = self._last_status
        if last is None or st[:2] != last[:2] or k % self.status_period == 0:
            if last is not None and (st[1] != 0) != (last[1] != 0):
                self.events.append({"t": k * self.dt, "tick": k, "event": "latched" if faulted else "cleared",
                                    "fault_flags": st[1]})
            self._last_status = st
            self.send_status()
        self.ticks += 1
        return ok

    def _period(self, k: int, timeout: float, sync: bool) -> bool:
        """The period's sample, ISR, record and PWM frames, interpreted (the reference of
        :meth:`_period_compiled`); returns whether the sample arrived."""
        expected = k if sync else None
        if sync:
            self._fresh.clear()  # only frames of this period count
        if self._pending is not None:
            msg, self._pending = self._pending, None
            self._take(msg, expected)
        ok = _poll(self.bus, timeout, lambda msg: self._take(msg, expected), self._sample)
        if ok:
            counter = next(iter(self._fresh.values()))[1]
            self._fresh.clear()
            for j, c in enumerate(self._counts):
                self._qposcnt[j] = int(c) & _U32
        else:
            counter = k
        pwm, dbg = self.pwm, self.dbg
        self.isr(self.sys_state, self.ctrl_state, self.gains, self._qposcnt, ok, pwm, dbg)
        # Unsynchronised, the PWM frames echo the counter of the ENCODER frames they answer.
        if sync:
            counter = k
        self._send_pwm(counter)
        if k < self.record_dbg.shape[0]:
            self.record_dbg[k] = dbg
            self.record_pwm[k] = pwm
        return ok

    def _send_pwm(self, counter: int) -> None:
        """Encode and send the period's PWM frames from ``pwm_out`` (raises for a value out of range)."""
        pwm = self.pwm
        drive = int(pwm[self._drive])
        for codec, joints in self._tx_pwm:
            values = {"Drive": drive}
            for cmp_name, i_cmp, dir_name, i_dir in joints:
                values[cmp_name] = int(pwm[i_cmp])
                values[dir_name] = int(pwm[i_dir])
            self.bus.send(codec.encode(counter=counter, **values))
            self.sent[codec.message.name] += 1

    def _period_compiled(self, k: int, timeout: float, sync: bool) -> bool:
        """:meth:`_period` through the compiled kernels (:mod:`hil.nodekernel`), frame for frame the same.

        One difference on a bus that fails: the kernel records the period and fills the PWM frames before
        they are sent, so when a send raises the period is recorded (the reference records after sending).
        The kernels hold the node's ISR and jump limits as built: to change either, build a new node.
        """
        expected = k if sync else None
        if sync:
            self._rxs[:, nodekernel.RX_FRESH_COUNTER] = -1  # only frames of this period count
        self._complete = False
        if self._pending is not None:
            msg, self._pending = self._pending, None
            self._take_compiled(msg, expected)
        ok = _poll(self.bus, timeout, lambda msg: self._take_compiled(msg, expected), self._sampled)
        counter = self._kernels[1](self.sys_state, self.ctrl_state, self.gains, self._qposcnt, self._rxs,
                                   self._counts, ok, sync, k, self.pwm, self.dbg, self._payloads,
                                   self.record_dbg, self.record_pwm)
        if counter < 0:  # a pwm_out value outside its signal's range: the codec raises, naming it
            self._send_pwm(-counter - 1)
            return ok
        counter = int(counter)  # a numpy integer when numba is disabled
        for codec, _ in self._tx_pwm:
            codec.counter = counter
            self.bus.send(codec.frame)
            self.sent[codec.message.name] += 1
        return ok

    def _sampled(self) -> bool:
        return self._complete


def _plant_board(params: PlantParams | ArmModel, board: Board | None) -> Board | None:
    """The board a plant node checks its plant against: the one given, else the study's for the 2-DOF plant
    (None), else the board of the arm's file (:func:`hil.system.load_system`)."""
    if board is not None or isinstance(params, PlantParams):
        return board
    if not params.source:
        raise ValueError(f"board = None: arm {params.name!r} was built in code, so its board cannot be read "
                         "from its file; give the firmware's (fw.io.board)")
    from hil.system import load_system

    return load_system(params.source).board


class PlantNode:
    """The arm and its drivers: ENCODER frames out, PWM frames in, the driver's safe state on command timeout.

    Parameters
    ----------
    bus : can.BusABC
        Its bus.
    params : PlantParams or ArmModel
        The plant: the study's 2-DOF plant (:mod:`plant.robot`) or an N-joint arm (:mod:`plant.chain`), run
        through :func:`hil.loop.loop_plant` as the direct loop runs it.
    tbprd : int
        ePWM period of the firmware (duty = Cmp / TBPRD).
    n_record : int
        Periods to record (true joint angles and counts per period).
    cmd_timeout_ticks : int
        Periods without a valid frame of one of the PWM frames before the driver enters its safe state.
    sensor_faults : SensorFaults, optional
        Encoder faults applied before sending.
    safe_state : {"brake", "coast"}
        The driver's state on command timeout (and before the first command), default brake.
    board : Board, optional
        The board the firmware is built for (``fw.io.board``), checked against the plant's joints and
        encoders; default the study's for a :class:`PlantParams`, the board of the arm's file for an
        :class:`ArmModel`.
    compiled : bool, optional
        Run each period's PWM checks, command, plant step and ENCODER payloads through the compiled kernels
        of :mod:`hil.nodekernel` (the same frames, counters and state as the interpreted receiver and
        codecs, proven by tests): ``None`` (default) when they cover the protocol, ``True`` always
        (ValueError when they do not), ``False`` never.

    Attributes
    ----------
    command : ndarray of int64
        The commands in force, in the ISR's ``pwm_out`` layout (``cmp1, dir1, ..., cmpn, dirn, drive``), the
        last entry the commanded driver state (the safe state overrides it on a timeout).
    heard : bool
        Whether the last :meth:`step` accepted at least one PWM frame.
    """

    def __init__(self, bus: can.BusABC, params: PlantParams | ArmModel, tbprd: int, n_record: int = 0,
                 cmd_timeout_ticks: int = 20, sensor_faults: SensorFaults | None = None,
                 safe_state: str = DEFAULT_SAFE_STATE, board: Board | None = None,
                 compiled: bool | None = None) -> None:
        _check_compiled(compiled)
        if not (isinstance(tbprd, int | np.integer) and 1 <= tbprd <= 0xFFFF):
            raise ValueError(f"tbprd = {tbprd!r}: must be an integer in 1..65535")
        if not (isinstance(cmd_timeout_ticks, int) and cmd_timeout_ticks >= 1):
            raise ValueError(f"cmd_timeout_ticks = {cmd_timeout_ticks!r}: must be an integer >= 1")
        # the plant the firmware image was built for: its joints, its encoders, its 1 ms period
        self.plant: LoopPlant = loop_plant(params, _plant_board(params, board))
        n = self.plant.n_joints
        if sensor_faults is not None:
            sensor_faults.check_joints(n)
        db = protocol_database(n)
        self.bus, self.params, self.dt, self.n_joints = bus, params, self.plant.dt, n
        self.tbprd = int(tbprd)
        self.inv_tbprd = 1.0 / self.tbprd  # the direct loop multiplies by 1/TBPRD: same bits
        self.state = self.plant.state0.copy()
        self.work = self.plant.work0.copy()
        self._pdir = np.zeros(n, np.int64)
        self.counts = np.zeros(n, np.int64)
        enc, pwm = joint_frames(db, "ENCODER"), joint_frames(db, "PWM")
        _check_joints(pwm, n, "the plant")
        # The command in force is kept in the ISR's pwm_out layout, the plant steps' input; per PWM frame
        # ID: (Cmp signal, its index, Dir signal, its index) per joint
        layout = isr_layout(n).pwm
        self._pwm = {f.frame_id: _pwm_signals(f, layout) for f in pwm}
        self._drive = layout.index("drive")
        self._cmp = [layout.index(f"cmp{j + 1}") for j in range(n)]
        self.rx = Receiver(db, accept=(*_names(pwm), "STATUS"), ignore=(*_names(enc), "CLEAR_FAULT"),
                           tick_s=self.dt, validators={f.name: self._pwm_valid(self._pwm[f.frame_id])
                                                       for f in pwm})
        self._tx_enc = [(FrameCodec(f.message), tuple((j, f"Count{j + 1}") for j in f.joints)) for f in enc]
        self._pwm_name = {f.frame_id: f.name for f in pwm}
        self.missed = 0  # periods stepped without every PWM frame of theirs (held command, or safe drive)
        self.sensor_faults = sensor_faults
        self.cmd_timeout = cmd_timeout_ticks
        self.safe_drive = safe_drive(safe_state)
        self.command = np.zeros(len(layout), np.int64)
        self.command[self._drive] = self.safe_drive  # no command yet
        self._out = self.command.copy()  # what the plant step gets: the command, or the safe state
        self._last_cmd_tick = dict.fromkeys(self._pwm, -1)  # per PWM frame ID (the reference path's)
        self.timed_out = False
        self.heard = False
        self._enc_names = _names(enc)
        self.sent = dict.fromkeys(self._enc_names, 0)
        self._sample: list[can.Message | None] = [None] * len(enc)  # the next period's (prepare_sample)
        self._prepared = False
        self.events: list[dict] = []
        self.status_log: list[tuple[int, int, int, int]] = []  # (tick, state, fault_flags, overruns)
        self.record_q = np.zeros((n_record, n), np.float64)
        self.record_counts = np.zeros((n_record, n), np.int64)
        self.record_drive = np.zeros(n_record, np.int64)
        self._k = 0
        self._kernels = None
        def source(frame: int, signal: str) -> int | None:  # the command index a PWM signal is taken into
            return _pwm_index(self._pwm[pwm[frame].frame_id], self._drive, signal)

        lay = nodekernel.layout(enc, pwm, self.rx, source) if compiled is not False else None
        if lay is not None:
            self._setup_kernels(lay)
        elif compiled is True:
            raise _not_covered()
        # Compile the plant step for these argument types now, on scratch state (see FirmwareNode).
        self.plant.step(self.state.copy(), self.plant.coef, self.work.copy(), self._pdir.copy(),
                        self._out.copy(), self.inv_tbprd, self.counts.copy())

    @property
    def compiled(self) -> bool:
        """Whether each period runs through the compiled kernels (:mod:`hil.nodekernel`)."""
        return self._kernels is not None

    @property
    def last_cmd_tick(self) -> dict[int, int]:
        """Per PWM frame ID, the period of its last command taken (-1: none yet): the command timeout's
        clock (a copy)."""
        if self._kernels is None:
            return dict(self._last_cmd_tick)
        ticks = self._rxs[:, nodekernel.RX_COMMAND_TICK]
        return {fid: int(t) for fid, t in zip(self._pwm, ticks, strict=True)}

    def _setup_kernels(self, lay: nodekernel.NodeLayout) -> None:
        """Build the compiled period (its state beside the reference's) and compile it now, on scratch
        state (see FirmwareNode)."""
        self._rxs = nodekernel.new_rx_state(lay.pwm_ids, self.rx)
        self._pwm_row = {fid: i for i, fid in enumerate(lay.pwm_ids)}
        self._pwm_stats = [self.rx.stats[self._pwm_name[fid]] for fid in lay.pwm_ids]
        self._got = np.full(len(lay.pwm_ids), -1, np.int64)
        self._enc_payloads = tuple(np.frombuffer(codec.frame.data, np.uint8) for codec, _ in self._tx_enc)
        take = nodekernel.make_pwm_take(lay, self.tbprd, self._drive, self._cmp, tuple(DRIVE_NAMES))
        drive = nodekernel.make_drive(self.plant.step, lay, self._drive, _DRIVE_RANK)
        encode = nodekernel.make_encode(lay)
        n = int(lay.pwm_length[0])
        take(bytearray(n), n, 0, 0, -1, self._rxs.copy(), self.command.copy(), self._got.copy(), True)
        drive(self._got.copy(), self._rxs.copy(), 0, self.cmd_timeout, self.safe_drive, self.command.copy(),
              self._out.copy(), self.record_drive[:0], self.state.copy(), self.plant.coef, self.work.copy(),
              self._pdir.copy(), self.inv_tbprd, self.counts.copy())
        encode(self.counts.copy(), 0, tuple(p.copy() for p in self._enc_payloads))
        self._kernels = (take, drive, encode)

    @property
    def drive(self) -> int:
        """The driver state last commanded (before a timeout's safe state)."""
        return int(self.command[self._drive])

    @property
    def duty(self) -> np.ndarray:
        """The commanded duty of each joint (Cmp / TBPRD)."""
        return self.command[self._cmp] * self.inv_tbprd

    def enter_safe_state(self, k: int) -> int:
        """The firmware is gone: the driver enters its safe state now, as on its own command timeout.

        Returns ``k`` (no period is run).
        """
        if not self.timed_out:
            self.timed_out = True
            self.events.append({"t": k * self.dt, "tick": k, "event": "peer_lost"})
        return k

    def _pwm_valid(self, joints: tuple[tuple[str, int, str, int], ...]) -> Validator:
        """Receiver validator of one PWM frame: ``compare`` when a compare value of its ``joints`` exceeds
        TBPRD (a duty above 1), ``drive`` when the driver state is not one the driver has."""
        def check(values: dict[str, int], periods: int) -> str | None:
            if any(values[cmp_name] > self.tbprd for cmp_name, _, _, _ in joints):
                return "compare"
            return None if values["Drive"] in DRIVE_NAMES else "drive"

        return check

    def _on_other(self, fid: int, values: dict) -> None:
        if fid == STATUS_ID:
            self.status_log.append((self._k, values["State"], values["FaultFlags"], values["Overruns"]))

    def await_peer(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a valid STATUS frame (the firmware is up)."""
        end = time.perf_counter() + timeout
        seen = []

        def take(msg: can.Message) -> None:
            if self._kernels is not None and self._kernel_row(msg) is not None:
                self._take_compiled(msg, self.rx.tick, -1, False)  # a command only counts once stepping
                return
            values = self.rx.check(msg)
            if values is not None and msg.arbitration_id == STATUS_ID:
                self._on_other(STATUS_ID, values)
                seen.append(True)

        while (left := end - time.perf_counter()) > 0:
            if _poll(self.bus, left, take, lambda: bool(seen)):
                return True
        return False

    def prepare_sample(self, k: int) -> None:
        """Encode the ENCODER frames of period ``k`` (counts after step ``k - 1``) for :meth:`publish`;
        record the true angles. Call once per period, after step ``k - 1`` (before the first period: 0)."""
        c = self.counts if self.sensor_faults is None else self.sensor_faults.apply(k * self.dt, self.counts)
        if self._kernels is not None:
            counter = int(self._kernels[2](c, k, self._enc_payloads))
            for i, (codec, _) in enumerate(self._tx_enc):
                codec.counter = counter
                self._sample[i] = codec.frame
        else:
            for i, (codec, joints) in enumerate(self._tx_enc):
                self._sample[i] = codec.encode(counter=k, **{name: to_s24(c[j]) for j, name in joints})
        self._prepared = True
        if k < self.record_q.shape[0]:
            self.record_q[k] = self.state[:self.n_joints]  # both plants keep the link angles first
            self.record_counts[k] = self.counts

    def publish(self) -> None:
        """Send the ENCODER frames :meth:`prepare_sample` encoded: at the period's instant only the bus
        writes are left (as a HIL simulator writes the outputs its last step computed). Each prepared sample
        is published once."""
        if not self._prepared:
            raise RuntimeError("PlantNode.publish: no sample prepared since the last one was published "
                               "(call prepare_sample(k) after the plant step of period k - 1)")
        self._prepared = False
        for name, msg in zip(self._enc_names, self._sample, strict=True):
            self.bus.send(msg)
            self.sent[name] += 1

    def step(self, k: int, timeout: float = 0.0, sync: bool = True) -> bool:
        """Wait for the PWM frames of period ``k``, apply them (or hold / time out) and step the plant.

        Returns whether every PWM frame of the period arrived.
        """
        if k < 0:
            raise ValueError(f"k = {k!r}: a period index must be >= 0")
        self._k = k
        self.rx.tick = k
        self.heard = False
        if self._kernels is not None:
            return self._step_compiled(k, timeout, sync)
        got: dict[int, int] = {}  # PWM frame ID -> its Drive, for the frames accepted in this period
        cmd = self.command

        def take(msg: can.Message) -> None:
            fid = msg.arbitration_id
            joints = self._pwm.get(fid)
            values = self.rx.check(msg, k if sync and joints is not None else None)
            if values is None:
                return
            if joints is None:
                self._on_other(fid, values)
                return
            for cmp_name, i_cmp, dir_name, i_dir in joints:
                cmd[i_cmp] = values[cmp_name]
                cmd[i_dir] = values[dir_name]
            got[fid] = values["Drive"]
            self._last_cmd_tick[fid] = k

        complete = _poll(self.bus, timeout, take, lambda: len(got) == len(self._pwm))
        if not complete:
            self.missed += 1
        if got:
            self.heard = True
            cmd[self._drive] = max(got.values(), key=_DRIVE_RANK.__getitem__)
        self._timeouts(k, [self._pwm_name[fid] for fid, t in self._last_cmd_tick.items()
                           if k - t > self.cmd_timeout])
        out = self._out
        out[:] = cmd
        if self.timed_out:
            out[self._drive] = self.safe_drive
        if k < self.record_drive.shape[0]:
            self.record_drive[k] = out[self._drive]
        self.plant.step(self.state, self.plant.coef, self.work, self._pdir, out, self.inv_tbprd, self.counts)
        return complete

    def _timeouts(self, k: int, lost: list[str]) -> None:
        """The driver's command timeout after period ``k``'s frames: ``lost``, the PWM frames not heard for
        longer than it (entered on the first, left when none is)."""
        if lost and not self.timed_out:
            self.timed_out = True
            self.events.append({"t": k * self.dt, "tick": k, "event": "command_timeout", "frames": lost})
        elif not lost and self.timed_out:
            self.timed_out = False
            self.events.append({"t": k * self.dt, "tick": k, "event": "command_restored"})

    def _take_other(self, msg: can.Message) -> None:
        """A frame the PWM kernel does not take (STATUS, ignored or unknown IDs, a wrong format): the
        receiver's own rules."""
        values = self.rx.check(msg)
        if values is not None:
            self._on_other(msg.arbitration_id, values)

    def _kernel_row(self, msg: can.Message) -> int | None:
        """The row in the kernels' state of a PWM frame they take, or None (any other frame)."""
        if not _standard_data(msg):
            return None  # the receiver's own rules: a wrong format
        return self._pwm_row.get(msg.arbitration_id)

    def _take_compiled(self, msg: can.Message, tick: int, expected: int, command: bool) -> bool:
        """One PWM frame through the compiled check (counted); with ``command`` its command is taken.
        Returns whether it completed the period's commands."""
        i = self._pwm_row[msg.arbitration_id]
        code = self._kernels[0](msg.data, msg.dlc, i, tick, expected, self._rxs, self.command, self._got,
                                command)
        complete = code >= nodekernel.TAKE_COMPLETE
        self._pwm_stats[i][nodekernel.PWM_TAKE_CODES[code - nodekernel.TAKE_COMPLETE * complete]] += 1
        return complete

    def _step_compiled(self, k: int, timeout: float, sync: bool) -> bool:
        """:meth:`step` through the compiled kernels (:mod:`hil.nodekernel`), frame for frame the same.
        The kernels' state holds the PWM frames' counters and command ticks (the receiver's own counters
        of them are not kept on this path)."""
        drive = self._kernels[1]
        got, rxs, cmd = self._got, self._rxs, self.command
        got[:] = -1
        expected = k if sync else -1
        done = [False]

        def on_frame(msg: can.Message) -> None:
            if self._kernel_row(msg) is None:
                self._take_other(msg)
            elif self._take_compiled(msg, k, expected, True):
                done[0] = True

        complete = _poll(self.bus, timeout, on_frame, lambda: done[0])
        if not complete:
            self.missed += 1
        r = int(drive(got, rxs, k, self.cmd_timeout, self.safe_drive, cmd, self._out, self.record_drive,
                      self.state, self.plant.coef, self.work, self._pdir, self.inv_tbprd, self.counts))
        self.heard = bool(r & 1)
        lost = r >> 1
        if bool(lost) != self.timed_out:
            self._timeouts(k, [self._pwm_name[fid] for f, fid in enumerate(self._pwm) if lost >> f & 1])
        return complete
