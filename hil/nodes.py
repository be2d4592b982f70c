"""The two CAN nodes of the HIL loop: the firmware (DSP board) and the plant (arm + drivers).

Each node owns one python-can bus and talks only through frames of ``hil/dsptwin.dbc``. One control period
``k`` is, as in the direct loop (:mod:`hil.loop`)::

    plant.send_counts(k)   ENCODER frame with the counts after plant step k-1 (0 at power-up)
    firmware.step(k)       wait for that frame, ISR(counts, rx_ok), PWM frame (+ STATUS at 10 Hz / on change)
    plant.step(k)          wait for the PWM frame of period k, apply it, plant step -> counts

With ``sync=True`` (both nodes count the same periods: lockstep, or both in one process) a frame whose
rolling counter is not the current period's is ``late`` and ignored; with ``sync=False`` (a node paced by
its own clock) only repeated and stale counters are rejected.

Each node checks the content of a frame through its receiver's validators, before the frame takes its
counter slot (so a refused frame leaves the slot to the genuine frame of the period): the plant refuses a
PWM compare value above TBPRD (``compare``), the firmware a CLEAR_FAULT key other than ``CLEAR_KEY``
(``key``) and an ENCODER sample whose counts jump further than any motor can turn in the elapsed periods
(``implausible``, :func:`encoder_jump_limits`).

When no valid ENCODER frame arrived in a period, the firmware ISR runs with ``rx_ok=False`` and the last
counts (its watchdog latches the safe state after too many such periods, see ``firmware.isr``); when no
valid PWM frame arrived, the plant holds the last command, and after ``cmd_timeout_ticks`` periods
without one its driver enters its own safe state (``safe_state``: brake by default, as the firmware's; see
:mod:`hardware.driver`) until commands come back.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import can
import numpy as np

from firmware.isr import (
    N_DBG,
    N_PWM,
    PWM_CMP1,
    PWM_CMP2,
    PWM_DIR1,
    PWM_DIR2,
    PWM_DRIVE,
    STATE_FAULT,
    SYS_CLEAR_REFUSED,
    WATCHDOG_TICKS,
    request_fault_clear,
    status,
)
from firmware.model import NOMINAL
from firmware.peripherals import ENCODER_PLACE, GEAR, RAD_PER_COUNT, V_SUPPLY
from firmware.registry import Firmware
from hardware.driver import DEFAULT_SAFE_STATE, DRIVE_COAST, DRIVE_NAMES, safe_drive
from hil.faults import SensorFaults
from hil.loop import check_board
from hil.protocol import (
    CLEAR_FAULT_ID,
    CLEAR_KEY,
    ENCODER_ID,
    PWM_ID,
    STATUS_ID,
    FrameCodec,
    Receiver,
    load_database,
    to_s24,
    unwrap_s24,
)
from plant.robot import S_Q1, S_Q2, PlantParams, initial_state, pack, plant_step

_U32 = 0xFFFFFFFF

ENCODER_JUMP_MARGIN = 2.0
"""Factor on the no-load speed in :func:`encoder_jump_limits` (see there for why 2)."""


def encoder_jump_limits(dt: float = 1e-3, margin: float = ENCODER_JUMP_MARGIN) -> tuple[int, int]:
    """Largest plausible change of each joint's encoder count in one period ``dt``, in counts.

    ``ceil(margin * w_max * dt / rad_per_count) + 1`` per joint, with ``w_max = V_SUPPLY / (K_b n)`` the link
    rate at the motor's no-load speed ``V_SUPPLY / K_b`` (the speed at which the back-emf cancels the whole
    supply) seen through its gear ``n``, and ``rad_per_count`` the link radians per count of that joint's
    encoder (:data:`firmware.peripherals.RAD_PER_COUNT`, whichever shaft :data:`ENCODER_PLACE` puts it on:
    on the link it is 2 pi / 14400, on motor 2 it is 2 pi / (2000 n2), so the gear enters once either way).
    The motor constants are the chip's nominal model (:data:`firmware.model.NOMINAL`): the check runs on the
    firmware side, which cannot see the plant. The extra count is the quantisation (a shaft at the limit can
    show one count more in a period, depending on where the edges fall).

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
    """
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt = {dt!r}: must be a finite period > 0 s")
    if not (math.isfinite(margin) and margin > 0):
        raise ValueError(f"margin = {margin!r}: must be a finite factor > 0")
    limits = []
    for j, place in enumerate(ENCODER_PLACE):
        assert place in ("link", "motor"), place  # RAD_PER_COUNT is per link radian on either shaft
        w_link = V_SUPPLY / (NOMINAL[f"Kb{j + 1}"] * GEAR[j])
        limits.append(math.ceil(margin * w_link * dt / RAD_PER_COUNT[j]) + 1)
    return limits[0], limits[1]


def _poll(bus: can.BusABC, rx: Receiver, timeout: float, want: int, expected: int | None,
          on_other: Callable[[int, dict], None]) -> dict | None:
    """Read frames until a valid one of ID ``want`` (returned) or until ``timeout`` s passed (None).

    Valid frames of other accepted IDs go to ``on_other(frame_id, values)``; the rest is counted by ``rx``.
    """
    deadline = time.perf_counter() + timeout
    remaining = timeout
    while True:
        msg = bus.recv(remaining)
        if msg is None:
            return None
        fid = msg.arbitration_id
        values = rx.check(msg, expected if fid == want else None)
        if values is not None:
            if fid == want:
                return values
            on_other(fid, values)
        if timeout > 0:
            remaining = max(0.0, deadline - time.perf_counter())


def _clear_key(values: dict[str, int], periods: int) -> str | None:
    """Receiver validator: ``key`` when a CLEAR_FAULT frame does not carry :data:`CLEAR_KEY`."""
    return None if values["Key"] == CLEAR_KEY else "key"


class FirmwareNode:
    """The DSP board: ISR on received ENCODER frames, PWM frames out, STATUS heartbeat, CLEAR_FAULT in.

    Parameters
    ----------
    bus : can.BusABC
        Its bus.
    fw : Firmware
        The firmware build.
    gains : ndarray, optional
        SI gains (default ``fw.default_gains``).
    n_record : int
        Periods to record (``dbg`` and ``pwm`` per period); 0 records nothing.
    status_period_ticks : int
        Heartbeat period in control periods (100 = 10 Hz at 1 kHz); STATUS is also sent on every change.
    dt : float
        Control period (s), for event times and the encoder plausibility check.

    Attributes
    ----------
    jump_limit : tuple of int
        Largest accepted change of each encoder count per elapsed period (:func:`encoder_jump_limits`).
    """

    def __init__(self, bus: can.BusABC, fw: Firmware, gains: np.ndarray | None = None, n_record: int = 0,
                 status_period_ticks: int = 100, dt: float = 1e-3) -> None:
        if not (isinstance(status_period_ticks, int) and status_period_ticks >= 1):
            raise ValueError(f"status_period_ticks = {status_period_ticks!r}: must be an integer >= 1")
        db = load_database()
        self.bus, self.fw, self.dt = bus, fw, dt
        self.isr = fw.isr
        self.gains = fw.encode_gains(fw.default_gains if gains is None else np.asarray(gains, np.float64))
        self.sys_state, self.ctrl_state = fw.new_state()
        self.pwm, self.dbg = fw.new_outputs()
        self.jump_limit = encoder_jump_limits(dt)
        self.rx = Receiver(db, accept=("ENCODER", "CLEAR_FAULT"), ignore=("PWM", "STATUS"), tick_s=dt,
                           validators={"ENCODER": self._plausible, "CLEAR_FAULT": _clear_key})
        self.tx_pwm = FrameCodec(db.get_message_by_frame_id(PWM_ID))
        self.tx_status = FrameCodec(db.get_message_by_frame_id(STATUS_ID))
        self.status_period = status_period_ticks
        self.count1 = 0  # unbounded counts extended from the 24-bit frame values
        self.count2 = 0
        self.sent = {"PWM": 0, "STATUS": 0}
        self.missed = 0
        self.clears = 0  # CLEAR_FAULT requests received (the ISR applies or refuses each)
        self.events: list[dict] = []
        self._last_status: tuple[int, int, int] | None = None
        self._pending: can.Message | None = None
        self.record_dbg = np.zeros((n_record, N_DBG), np.float32)
        self.record_pwm = np.zeros((n_record, N_PWM), np.int64)
        self.ticks = 0
        # Compile the ISR for these argument types now, on scratch state: a first-call JIT inside the
        # loop would stall it for seconds (minutes in an emulated VM) and the peer would time out.
        self.isr(self.sys_state.copy(), self.ctrl_state.copy(), self.gains, 0, 0, True, *fw.new_outputs())

    def clear_summary(self) -> dict[str, int]:
        """CLEAR_FAULT requests received and refused by the ISR (inputs not yet valid again)."""
        return {"clear_requests": self.clears, "clears_refused": int(self.sys_state[SYS_CLEAR_REFUSED])}

    def enter_safe_state(self, k: int) -> int:
        """The plant is gone: run the ISR without samples from period ``k`` on, without waiting, until its
        watchdog latches (each period's PWM frame is still sent: the last ones command the safe state).

        Returns the number of periods run in all (``k`` + the extra ones).
        """
        for i in range(WATCHDOG_TICKS + 1):
            if status(self.sys_state)[0] == STATE_FAULT:
                return k + i
            self.step(k + i, 0.0)
        return k + WATCHDOG_TICKS + 1

    def _plausible(self, values: dict[str, int], periods: int) -> str | None:
        """Receiver validator: ``implausible`` when a count moved further than a motor can in ``periods``."""
        lim1, lim2 = self.jump_limit
        if (abs(unwrap_s24(self.count1, values["Count1"]) - self.count1) > periods * lim1
                or abs(unwrap_s24(self.count2, values["Count2"]) - self.count2) > periods * lim2):
            return "implausible"
        return None

    def _on_other(self, fid: int, values: dict) -> None:
        if fid == CLEAR_FAULT_ID:
            request_fault_clear(self.sys_state)
            self.clears += 1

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
        """Run control period ``k``; returns whether a valid ENCODER frame arrived (``rx_ok``).

        Parameters
        ----------
        k : int
            Period index (its low 4 bits are the expected ENCODER counter when ``sync``).
        timeout : float
            Seconds to wait for the ENCODER frame.
        sync : bool
            Require the frame of period ``k``.
        """
        self.rx.tick = k
        values = None
        if self._pending is not None:
            msg, self._pending = self._pending, None
            values = self.rx.check(msg, k if sync and msg.arbitration_id == ENCODER_ID else None)
            if values is not None and msg.arbitration_id != ENCODER_ID:
                self._on_other(msg.arbitration_id, values)
                values = None
        if values is None:
            values = _poll(self.bus, self.rx, timeout, ENCODER_ID, k if sync else None, self._on_other)
        ok = values is not None
        if ok:
            self.count1 = unwrap_s24(self.count1, values["Count1"])
            self.count2 = unwrap_s24(self.count2, values["Count2"])
        else:
            self.missed += 1
        pwm, dbg = self.pwm, self.dbg
        self.isr(self.sys_state, self.ctrl_state, self.gains, self.count1 & _U32, self.count2 & _U32, ok, pwm,
                 dbg)
        st = status(self.sys_state)
        st = (int(st[0]), int(st[1]), int(st[2]))
        faulted = st[1] != 0
        # Unsynchronised, the PWM frame echoes the counter of the ENCODER frame it answers.
        counter = values["Counter"] if ok and not sync else k
        self.bus.send(self.tx_pwm.encode(counter=counter, Cmp1=int(pwm[PWM_CMP1]), Dir1=int(pwm[PWM_DIR1]),
                                         Cmp2=int(pwm[PWM_CMP2]), Dir2=int(pwm[PWM_DIR2]),
                                         Drive=int(pwm[PWM_DRIVE])))
        self.sent["PWM"] += 1
        last = self._last_status
        if last is None or st[:2] != last[:2] or k % self.status_period == 0:
            if last is not None and (st[1] != 0) != (last[1] != 0):
                self.events.append({"t": k * self.dt, "tick": k, "event": "latched" if faulted else "cleared",
                                    "fault_flags": st[1]})
            self._last_status = st
            self.send_status()
        if k < self.record_dbg.shape[0]:
            self.record_dbg[k] = dbg
            self.record_pwm[k] = pwm
        self.ticks += 1
        return ok


class PlantNode:
    """The arm and its drivers: ENCODER frames out, PWM frames in, the driver's safe state on command timeout.

    Parameters
    ----------
    bus : can.BusABC
        Its bus.
    params : PlantParams
        The plant.
    tbprd : int
        ePWM period of the firmware (duty = Cmp / TBPRD).
    n_record : int
        Periods to record (true joint angles and counts per period).
    cmd_timeout_ticks : int
        Periods without a valid PWM frame before the driver enters its safe state.
    sensor_faults : SensorFaults, optional
        Encoder faults applied before sending.
    safe_state : {"brake", "coast"}
        The driver's state on command timeout (and before the first command), default brake.
    """

    def __init__(self, bus: can.BusABC, params: PlantParams, tbprd: int, n_record: int = 0,
                 cmd_timeout_ticks: int = 20, sensor_faults: SensorFaults | None = None,
                 safe_state: str = DEFAULT_SAFE_STATE) -> None:
        if not (isinstance(tbprd, int | np.integer) and 1 <= tbprd <= 0xFFFF):
            raise ValueError(f"tbprd = {tbprd!r}: must be an integer in 1..65535")
        if not (isinstance(cmd_timeout_ticks, int) and cmd_timeout_ticks >= 1):
            raise ValueError(f"cmd_timeout_ticks = {cmd_timeout_ticks!r}: must be an integer >= 1")
        db = load_database()
        self.bus, self.params, self.dt = bus, params, params.dt
        self.tbprd = int(tbprd)
        self.inv_tbprd = 1.0 / self.tbprd  # the direct loop multiplies by 1/TBPRD: same bits
        self.state = initial_state(params)
        check_board(params)  # the plant the firmware image was built for: its encoders, its 1 ms period
        self.pcoef = pack(params)
        self.counts = np.zeros(2, np.int64)
        self.rx = Receiver(db, accept=("PWM", "STATUS"), ignore=("ENCODER", "CLEAR_FAULT"), tick_s=self.dt,
                           validators={"PWM": self._pwm_valid})
        self.tx_enc = FrameCodec(db.get_message_by_frame_id(ENCODER_ID))
        self.sensor_faults = sensor_faults
        self.cmd_timeout = cmd_timeout_ticks
        self.duty1 = self.duty2 = 0.0
        self.dir1 = self.dir2 = 0
        self.safe_drive = safe_drive(safe_state)
        self.drive = self.safe_drive  # no command yet
        self.last_cmd_tick = -1
        self.timed_out = False
        self.sent = {"ENCODER": 0}
        self.events: list[dict] = []
        self.status_log: list[tuple[int, int, int, int]] = []  # (tick, state, fault_flags, overruns)
        self.record_q = np.zeros((n_record, 2), np.float64)
        self.record_counts = np.zeros((n_record, 2), np.int64)
        self.record_drive = np.zeros(n_record, np.int64)
        self._k = 0
        # Compile plant_step for these argument types now, on scratch state (see FirmwareNode).
        plant_step(self.state.copy(), self.pcoef, 0.0, 0, 0.0, 0, DRIVE_COAST, np.zeros(2, np.int64))

    def enter_safe_state(self, k: int) -> int:
        """The firmware is gone: the driver enters its safe state now, as on its own command timeout.

        Returns ``k`` (no period is run).
        """
        if not self.timed_out:
            self.timed_out = True
            self.events.append({"t": k * self.dt, "tick": k, "event": "peer_lost"})
        return k

    def _pwm_valid(self, values: dict[str, int], periods: int) -> str | None:
        """Receiver validator: ``compare`` when a PWM compare value exceeds TBPRD (a duty above 1),
        ``drive`` when the driver state is not one the driver has."""
        if values["Cmp1"] > self.tbprd or values["Cmp2"] > self.tbprd:
            return "compare"
        return None if values["Drive"] in DRIVE_NAMES else "drive"

    def _on_other(self, fid: int, values: dict) -> None:
        if fid == STATUS_ID:
            self.status_log.append((self._k, values["State"], values["FaultFlags"], values["Overruns"]))

    def await_peer(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for a valid STATUS frame (the firmware is up)."""
        end = time.perf_counter() + timeout
        while (left := end - time.perf_counter()) > 0:
            if _poll(self.bus, self.rx, left, STATUS_ID, None, self._on_other) is not None:
                return True
        return False

    def send_counts(self, k: int) -> None:
        """Send the ENCODER frame of period ``k`` (counts after step ``k - 1``) and record the true angles."""
        c = self.counts if self.sensor_faults is None else self.sensor_faults.apply(k * self.dt, self.counts)
        self.bus.send(self.tx_enc.encode(counter=k, Count1=to_s24(c[0]), Count2=to_s24(c[1])))
        self.sent["ENCODER"] += 1
        if k < self.record_q.shape[0]:
            self.record_q[k, 0] = self.state[S_Q1]
            self.record_q[k, 1] = self.state[S_Q2]
            self.record_counts[k] = self.counts

    def step(self, k: int, timeout: float = 0.0, sync: bool = True) -> bool:
        """Wait for the PWM frame of period ``k``, apply it (or hold / time out) and step the plant.

        Returns whether a valid command arrived.
        """
        self._k = k
        self.rx.tick = k
        values = _poll(self.bus, self.rx, timeout, PWM_ID, k if sync else None, self._on_other)
        if values is not None:
            self.duty1 = values["Cmp1"] * self.inv_tbprd
            self.duty2 = values["Cmp2"] * self.inv_tbprd
            self.dir1, self.dir2 = values["Dir1"], values["Dir2"]
            self.drive = values["Drive"]
            self.last_cmd_tick = k
            if self.timed_out:
                self.timed_out = False
                self.events.append({"t": k * self.dt, "tick": k, "event": "command_restored"})
        elif not self.timed_out and k - self.last_cmd_tick > self.cmd_timeout:
            self.timed_out = True
            self.events.append({"t": k * self.dt, "tick": k, "event": "command_timeout"})
        drive = self.safe_drive if self.timed_out else self.drive
        if k < self.record_drive.shape[0]:
            self.record_drive[k] = drive
        plant_step(self.state, self.pcoef, self.duty1, self.dir1, self.duty2, self.dir2, drive, self.counts)
        return values is not None
