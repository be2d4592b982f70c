"""Running the HIL loop over CAN: both nodes in one process (:func:`run_can`) or one node per process
(:func:`run_node`), over any python-can bus, lockstep or real time, with faults and frame logging.

In one process three buses are opened on the same channel: the firmware's, the plant's and the host's
(it sends CLEAR_FAULT commands and sees every frame on the bus, like candump: it feeds the log and the
measured bus load). Faults wrap the firmware's and/or the plant's bus, so the host sees what really is on the
bus. ``python -m hil.canrun firmware|plant ...`` runs one node (used by the two-process tests; the ``dsptwin``
CLI wraps the same functions).

Any arm: the firmware's joints (``fw.n_joints``) choose the protocol (:func:`hil.protocol.protocol_database`:
two joints per ENCODER and per PWM frame) and the plant is the 2-DOF plant (:class:`PlantParams`) or an
N-joint arm (:class:`plant.armfile.ArmModel`, ``hil.system.load_system(FILE).arm``), checked against the
firmware's board. Traces, counts and after-latch travel have one column per joint; the bus load is that of
the arm's protocol. How a period split over several frames is received: :mod:`hil.nodes`.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from firmware.registry import Firmware, make_firmware
from hil.bus import IN_PROCESS_INTERFACES, open_bus, resolve
from hil.busload import bus_load, measured_load, protocol_frames
from hil.faults import FaultConfig, FaultyBus, SensorFault, SensorFaults, Window
from hil.logs import FrameLog
from hil.loop import Trace, loop_plant, n_ticks_of
from hil.nodes import FirmwareNode, PlantNode, no_load_link_speeds
from hil.pacing import DEFAULT_OVERRUN_POLICY, Lockstep, Realtime, measure_host_floor, quiet_thread_pools
from hil.protocol import CLEAR_FAULT_ID, CLEAR_KEY, FrameCodec, protocol_database
from hil.scenario import burst_frames
from plant.armfile import ArmModel
from plant.robot import PlantParams
from safeio import atomic_write

MODES = ("lockstep", "realtime")
ROLES = ("firmware", "plant")
HOST_FLOOR_S = 2.0
"""Default length (s) of the host-floor measurement before a real-time run (:func:`pacing_summary`)."""
PEER_TIMEOUT_S = 0.5
"""Default silence (s) after which a one-node-per-process run declares its peer lost (:func:`run_node`)."""


@dataclass
class CanRun:
    """Result of a CAN run: the JSON-able summary and the recorded trace (None for a firmware-only node)."""

    summary: dict
    trace: Trace | None = None
    counts: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


def _ticks(ms: float, dt: float) -> int:
    if not (math.isfinite(ms) and ms > 0):
        raise ValueError(f"cmd_timeout_ms = {ms!r}: must be a finite number > 0 ms")
    return max(1, int(round(ms * 1e-3 / dt)))


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r}: allowed {MODES}")


def _plant_of(fw: Firmware, plant_params: PlantParams | ArmModel | None) -> PlantParams | ArmModel:
    """The plant of a run: the one given, else the study's 2-DOF plant (for a 2-DOF image only); ValueError
    unless it is the firmware's board (:func:`hil.loop.loop_plant`)."""
    if plant_params is None:
        if fw.n_joints != 2:
            raise ValueError(f"plant_params = None: the firmware is built for board {fw.io.board.name!r} "
                             f"({fw.n_joints} joints); give its arm (hil.system.load_system(FILE).arm)")
        plant_params = PlantParams.default()
    loop_plant(plant_params, fw.io.board)
    return plant_params


def _link_speed(plant: PlantParams | ArmModel) -> tuple[float, ...] | None:
    """The firmware node's no-load link rates for its plausibility check: the arm file's for an N-joint arm,
    None (the chip's nominal model) for the study's 2-DOF arm."""
    return no_load_link_speeds(plant) if isinstance(plant, ArmModel) else None


def _trace(fwn: FirmwareNode | None, pln: PlantNode | None, ticks: int, dt: float) -> Trace | None:
    if fwn is None or pln is None:
        return None
    return Trace.from_dbg(fwn.record_dbg[:ticks], pln.record_q[:ticks], dt)


def _rx_timeout(iface: str, mode: str, rx_timeout_s: float | None, dt: float) -> float:
    if rx_timeout_s is not None:
        if not (math.isfinite(rx_timeout_s) and rx_timeout_s >= 0):
            raise ValueError(f"rx_timeout_s = {rx_timeout_s!r}: must be a finite number >= 0 s")
        return rx_timeout_s
    if iface in IN_PROCESS_INTERFACES:
        return 0.0  # an in-process bus delivers synchronously within the process
    return 0.05 if mode == "lockstep" else 0.4 * dt


def _host_floor(seconds: float, dt: float, rt_priority: int | None, overrun_policy: str) -> dict | None:
    """The host floor (:func:`hil.pacing.measure_host_floor`) for a real-time run, or None for 0 s."""
    if not (math.isfinite(seconds) and seconds >= 0):
        raise ValueError(f"host_floor_s = {seconds!r}: must be a finite number >= 0 s (0: not measured)")
    if seconds == 0:
        return None
    return measure_host_floor(max(seconds, dt), dt, rt_priority=rt_priority, overrun_policy=overrun_policy)


def _budget(given: int | None, n: int, floor: dict | None) -> int | None:
    """The overrun budget of a real-time run: the one given, else twice what the host alone would cost
    (the floor's overrun fraction over ``n`` ticks), at least 0.1 % of the ticks and 1; None without a
    floor (the pacer's own default). A run then stops on overload only when the loop, not the host, is it."""
    if given is not None or floor is None:
        return given
    return max(1, n // 1000, math.ceil(2.0 * floor["overrun_fraction"] * n))


def _pacer(paced: bool, n: int, dt: float, overrun_budget: int | None, rt_priority: int | None,
           overrun_policy: str, host_floor_s: float) -> tuple[Lockstep, dict | None]:
    """The run's pacer and host floor: real time (floor measured first, budget from it), else lockstep."""
    if not paced:
        return Lockstep(), None
    floor = _host_floor(host_floor_s, dt, rt_priority, overrun_policy)
    return Realtime(n, dt, _budget(overrun_budget, n, floor), rt_priority=rt_priority,
                    overrun_policy=overrun_policy), floor


def _ratio(loop: float, floor: float) -> float | None:
    return loop / floor if floor > 0 else None


def pacing_summary(pacer: Lockstep, ticks: int, floor: dict | None) -> dict:
    """The pacer's summary; for a real-time run with a measured floor also ``host_floor`` (the same pacer,
    same process, no work, just before the run) and the loop-to-floor ratios ``overrun_ratio_to_floor`` and
    ``lateness_p99_ratio_to_floor`` (None when the floor is 0: a ratio to nothing is no figure)."""
    out = pacer.summary(ticks)
    if floor is not None:
        out["host_floor"] = floor
        out["overrun_ratio_to_floor"] = _ratio(out["overrun_fraction"], floor["overrun_fraction"])
        out["lateness_p99_ratio_to_floor"] = _ratio(out["lateness_p99_us"], floor["lateness_p99_us"])
    return out


def _wrap(bus: can.BusABC, faults: FaultConfig | None, windows: Sequence[Window],
          seed: np.random.SeedSequence, clock: Callable[[], float]) -> can.BusABC:
    if faults is None and not windows:
        return bus
    return FaultyBus(bus, faults, windows, seed=seed, clock=clock)


class _Host:
    """The observer on the bus: logs every frame, counts frames per ID and DLC, sends CLEAR_FAULT."""

    def __init__(self, bus: can.BusABC, log: str | Path | None, n_joints: int = 2) -> None:
        self.bus = bus
        self.writer = FrameLog(log) if log is not None else None
        self.by_id: dict[int, int] = {}
        self.by_dlc: dict[int, int] = {}
        self.clear = FrameCodec(protocol_database(n_joints).get_message_by_frame_id(CLEAR_FAULT_ID))
        self.clears_sent = 0
        self.junk_sent = 0

    def drain(self, t: float, timeout: float = 0.0) -> None:
        while (msg := self.bus.recv(timeout)) is not None:
            self._count(t, msg)

    def send_junk(self, t: float, frames: list[can.Message]) -> None:
        """Put junk frames on the bus (a scenario's ``burst``); counted and logged like the others."""
        for msg in frames:
            self.bus.send(msg)
            self.junk_sent += 1
            self._count(t, msg)

    def _count(self, t: float, msg: can.Message) -> None:
        self.by_id[msg.arbitration_id] = self.by_id.get(msg.arbitration_id, 0) + 1
        self.by_dlc[msg.dlc] = self.by_dlc.get(msg.dlc, 0) + 1
        if self.writer is not None:
            msg.timestamp = t
            self.writer(msg)

    def send_clear(self, t: float) -> None:
        msg = self.clear.encode(Key=CLEAR_KEY)
        self.bus.send(msg)
        self.clears_sent += 1
        self._count(t, msg)

    def close(self, complete: bool) -> None:
        """Finish the log: under its name after a complete run, as ``<stem>.partial<suffix>`` otherwise."""
        if self.writer is not None:
            self.writer.close(complete)
            self.writer = None


def _protocol_load(n_joints: int, bitrate: float) -> float:
    """Worst-case load of the cyclic frames of the protocol of ``n_joints`` joints (:mod:`hil.busload`)."""
    return bus_load(protocol_frames(protocol_database(n_joints)).values(), bitrate)


def _frames_summary(sent: dict, rx: Mapping[str, dict], faulty: Mapping[str, can.BusABC]) -> dict:
    return {
        "sent": sent,
        "received": {node: stats for node, stats in rx.items()},
        "faults": {node: b.summary() for node, b in faulty.items() if isinstance(b, FaultyBus)},
    }


def run_can(fw: Firmware, gains: np.ndarray | None = None, plant_params: PlantParams | ArmModel | None = None,
            seconds: float = 28.0, *, mode: str = "lockstep", interface: str = "auto",
            channel: str | None = None, bitrate: int = 1_000_000,
            faults: Mapping[str, FaultConfig] | None = None,
            windows: Mapping[str, Sequence[Window]] | None = None, sensor_faults: Iterable[SensorFault] = (),
            seed: int = 0, log: str | Path | None = None, clear_fault_at: Iterable[float] = (),
            cmd_timeout_ms: float = 20.0, overrun_budget: int | None = None,
            rx_timeout_s: float | None = None, rt_priority: int | None = None,
            junk: Callable[[float], int] | None = None,
            overrun_policy: str = DEFAULT_OVERRUN_POLICY, host_floor_s: float = HOST_FLOOR_S) -> CanRun:
    """Run firmware node and plant node in one process over one bus configuration.

    A tick ``k`` is what the chip does at its instant: the plant's sample goes out (the counts of period
    ``k``), the firmware's ISR runs on it and its PWM frames go out; an ISR that ends past the tick's slot is
    an overrun, as on the chip. The plant's step through the period (and the observer's frames) are its
    preparation of the next sample, in the slack before the next instant, as a HIL plant simulator computes
    ahead (:mod:`hil.pacing`: a late preparation delays the next tick and is counted). The order of the frames
    is the same either way.

    Parameters
    ----------
    fw : Firmware
        The firmware build.
    gains : ndarray, optional
        SI gains (default ``fw.default_gains``).
    plant_params : PlantParams or ArmModel, optional
        The plant: the 2-DOF plant's parameters or an N-joint arm, of the firmware's board (default
        ``PlantParams.default()``, for a 2-joint image only).
    seconds : float
        Simulated time (s).
    mode : {"lockstep", "realtime"}
        Pacing.
    interface, channel, bitrate
        Bus configuration (see :func:`hil.bus.open_bus`).
    faults : mapping, optional
        ``{"firmware": FaultConfig, "plant": FaultConfig}``: random faults on the frames each node sends.
    windows : mapping, optional
        ``{"firmware" | "plant": [Window, ...]}``: timed cuts of the frames each node sends.
    sensor_faults : iterable of SensorFault
        Encoder faults of the plant.
    seed : int
        Seed of every random stream (fault wrappers, sensor noise).
    log : path, optional
        Write every frame to this file (``.blf``, ``.asc``, ``.log`` ...: python-can's writer by suffix),
        time-stamped with the simulated time in lockstep.
    clear_fault_at : iterable of float
        Simulated times (s) at which the host sends CLEAR_FAULT.
    cmd_timeout_ms : float
        Plant-side command timeout (ms).
    overrun_budget : int, optional
        Realtime overruns tolerated before the run stops (default: twice the host floor's over the run, at
        least 0.1 % of the ticks; 0.1 % without a floor).
    rx_timeout_s : float, optional
        How long each node waits for the other's frame (default 0 on an in-process bus, else 50 ms in lockstep
        and 0.4 periods in real time).
    rt_priority : int, optional
        Realtime mode: SCHED_FIFO at this priority when permitted (see :class:`hil.pacing.Realtime`).
    junk : callable, optional
        ``junk(t) -> n``: the host puts ``n`` random frames (:func:`hil.scenario.burst_frames`) on the bus
        in the period starting at ``t``, before the firmware reads its ENCODER frame (a scenario's burst).
    overrun_policy : {"skip", "catch-up"}
        Realtime mode: the schedule after a stall (:data:`hil.pacing.OVERRUN_POLICIES`).
    host_floor_s : float
        Realtime mode: measure the host floor for this long first (0: not measured), see
        :func:`pacing_summary`.

    The firmware's safe state (``fw.safe_state``) is also the plant driver's state on its command timeout.

    In real time the paced tick holds the plant's counts and the firmware's answer; the plant's step and
    the host's drain are the tick's preparation (``pacing.prepare_*``; a period whose tick overran or whose
    preparation ended after the next deadline is a missed period, ``pacing.missed_periods``).

    Returns
    -------
    CanRun
        Summary (``joints``; frames sent/received/dropped/invalid per ID and reason, bus load of the arm's
        protocol, pacing, watchdog events, and ``after_latch_travel_deg`` per joint when a fault latched:
        :meth:`hil.loop.Trace.after_latch_travel`), the trace (same fields as :func:`hil.loop.simulate`,
        one column per joint) and the counts the plant sent (int64, shape (ticks, joints)).

    Raises
    ------
    ValueError
        For a bad argument, or a plant that is not the firmware's board (:func:`hil.loop.loop_plant`).
    """
    _check_mode(mode)
    plant_params = _plant_of(fw, plant_params)
    dt = plant_params.dt
    n = n_ticks_of(seconds, dt)
    faults = dict(faults or {})
    windows = dict(windows or {})
    for key in (*faults, *windows):
        if key not in ROLES:
            raise ValueError(f"fault target {key!r}: allowed {ROLES}")
    iface, chan = resolve(interface, channel)
    timeout = _rx_timeout(iface, mode, rx_timeout_s, dt)
    ss_fw, ss_pl, ss_sensor, ss_junk = np.random.SeedSequence(seed).spawn(4)
    junk_rng = np.random.default_rng(ss_junk)
    now = [0.0]

    def clock() -> float:
        return now[0]

    with quiet_thread_pools(mode == "realtime"):  # no BLAS worker spins beside the loop (hil.pacing)
        buses: list[can.BusABC] = []
        host = None
        try:
            buses += [open_bus(iface, chan, bitrate) for _ in range(3)]
            fw_bus = _wrap(buses[0], faults.get("firmware"), windows.get("firmware", ()), ss_fw, clock)
            pl_bus = _wrap(buses[1], faults.get("plant"), windows.get("plant", ()), ss_pl, clock)
            buses[0], buses[1] = fw_bus, pl_bus  # a fault wrapper shuts its own bus down with it
            host = _Host(buses[2], log, fw.n_joints)
            fwn = FirmwareNode(fw_bus, fw, gains, n_record=n, dt=dt, link_speed=_link_speed(plant_params))
            sensors = SensorFaults(tuple(sensor_faults), seed=ss_sensor) if sensor_faults else None
            pln = PlantNode(pl_bus, plant_params, fw.tbprd, n_record=n,
                            cmd_timeout_ticks=_ticks(cmd_timeout_ms, dt), sensor_faults=sensors,
                            safe_state=fw.safe_state, board=fw.io.board)
            clear_ticks = {int(round(t / dt)) for t in clear_fault_at}
            pacer, floor = _pacer(mode == "realtime", n, dt, overrun_budget, rt_priority, overrun_policy,
                                  host_floor_s)
            ticks, stopped = 0, "completed"
            pln.prepare_sample(0)
            pacer.start()
            try:
                for k in range(n):
                    t = k * dt
                    now[0] = t
                    pacer.wait(k)
                    if k in clear_ticks:
                        host.send_clear(t)
                    pln.publish()
                    if junk is not None and (n_junk := junk(t)) > 0:
                        host.send_junk(t, burst_frames(junk_rng, n_junk))
                    fwn.step(k, timeout)
                    in_time = pacer.done(k)  # the tick: the sample out, the firmware's ISR and its answer
                    ticks = k + 1
                    pln.step(k, min(timeout, pacer.slack(k)))  # the plant's preparation of the next sample
                    if k + 1 < n:
                        pln.prepare_sample(k + 1)
                    host.drain(t)
                    pacer.prepared(k)
                    if not in_time:
                        stopped = "overload"
                        break
            except KeyboardInterrupt:  # Ctrl-C: the run so far is reported (and logged as partial)
                stopped = "interrupted"
            finally:
                pacer.stop()
            for b in (fw_bus, pl_bus):
                if isinstance(b, FaultyBus):
                    b.flush_held()
            host.drain(ticks * dt, 0.0 if iface in IN_PROCESS_INTERFACES else 0.05)
            host.close(stopped == "completed")
            sim_s = ticks * dt
            summary = {
                "transport": {"interface": iface, "channel": chan, "bitrate": bitrate, "mode": mode},
                "joints": fw.n_joints, "ticks": ticks, "seconds": sim_s, "stop_reason": stopped,
                "frames": _frames_summary({**fwn.sent, **pln.sent, "CLEAR_FAULT": host.clears_sent},
                                          {"firmware": fwn.rx.stats, "plant": pln.rx.stats},
                                          {"firmware": fw_bus, "plant": pl_bus}),
                "bus": {"frames_by_id": {f"0x{i:03X}": c for i, c in sorted(host.by_id.items())},
                        "load_protocol": _protocol_load(fw.n_joints, bitrate),
                        "load_measured": measured_load(host.by_dlc, sim_s, bitrate) if sim_s > 0 else 0.0},
                "pacing": pacing_summary(pacer, ticks, floor),
                "watchdog": {"firmware_events": fwn.events, "plant_events": pln.events,
                             "encoder_periods_missed": fwn.missed, "pwm_periods_missed": pln.missed,
                             **fwn.clear_summary(),
                             "status_frames": len(pln.status_log), "safe_state": fw.safe_state},
            }
            if junk is not None:
                summary["frames"]["sent"]["junk"] = host.junk_sent
            trace = _trace(fwn, pln, ticks, dt)
            travel = trace.after_latch_travel() if trace is not None else None
            if travel is not None:
                summary["after_latch_travel_deg"] = [math.degrees(x) for x in travel]
            return CanRun(summary, trace, pln.record_counts[:ticks].copy(), {"firmware": fwn, "plant": pln})
        finally:
            if host is not None:
                # idempotent; after a failure the frames up to it are in <stem>.partial<suffix>
                host.close(False)
            for b in buses:
                b.shutdown()


def run_node(role: str, fw: Firmware, gains: np.ndarray | None = None,
             plant_params: PlantParams | ArmModel | None = None, seconds: float = 28.0, *,
             mode: str = "lockstep",
             interface: str = "auto", channel: str | None = None, bitrate: int = 1_000_000,
             faults: FaultConfig | None = None, windows: Sequence[Window] = (),
             sensor_faults: Iterable[SensorFault] = (), seed: int = 0, log: str | Path | None = None,
             cmd_timeout_ms: float = 20.0, overrun_budget: int | None = None,
             rx_timeout_s: float | None = None, startup_timeout_s: float = 20.0,
             peer_timeout_s: float = PEER_TIMEOUT_S, rt_priority: int | None = None,
             overrun_policy: str = DEFAULT_OVERRUN_POLICY, host_floor_s: float = HOST_FLOOR_S) -> CanRun:
    """Run one node (``"firmware"`` or ``"plant"``) in this process; the other runs elsewhere on the bus.

    The plant paces the loop (lockstep: it waits for each period's PWM frames; realtime: its own 1 kHz clock)
    after the firmware's first STATUS frame; the firmware answers each period's ENCODER frames. As a HIL plant
    simulator, a plant tick ``k`` publishes the sample of its instant (the counts of period ``k``, from the
    step before), and the rest of period ``k`` is its preparation, in the slack before the next instant: the
    firmware's answer (the PWM frames of period ``k``; in real time awaited until the pacer starts to spin
    for the next deadline, :meth:`hil.pacing.Realtime.slack`) and the plant's step through the period. The
    round trip to the other process and the step thus fall between two instants instead of in a tick; a
    preparation that ends after the next deadline delays that tick (its lateness) and is counted
    (``pacing.prepare_late``). The simulated loop is the same as in one process. Parameters as
    :func:`run_can` (both roles take the plant: the plant node runs it, the firmware node configures its
    encoder plausibility check from it); ``log`` writes the frames this node sends and receives;
    ``startup_timeout_s`` bounds the wait for the peer.

    A lost peer. Once running, a node that has received no valid frame from its peer for ``peer_timeout_s``
    (wall-clock seconds; default :data:`PEER_TIMEOUT_S`) stops with ``stopped = "peer_lost"`` and a
    ``peer_lost`` entry naming the silent node. Before stopping, the firmware runs its ISR without samples
    until the watchdog latches (at most ``WATCHDOG_TICKS`` periods, without waiting), so its last PWM frames
    command the safe state; the plant's driver enters its safe state (``fw.safe_state``), as on its own
    command timeout. In lockstep each period waits at most ``peer_timeout_s / 4`` for the peer's frame (a
    frame lost on the bus costs one missed period, not the run); ``rx_timeout_s`` overrides that wait. In
    real time the plant waits for the firmware's answer until the pacer spins for the next instant (a given
    ``rx_timeout_s`` can only shorten that), the firmware for the plant's counts up to 1.5 periods; an
    answer that comes later is counted ``late`` and the plant runs that period on its held command, as a
    drive keeps its last PWM compare.

    Returns
    -------
    CanRun
        The node's summary; the plant's ``counts`` and a trace whose firmware fields are NaN (the plant
        cannot see them), the firmware's ``extra["dbg"]`` per period.
    """
    if role not in ROLES:
        raise ValueError(f"role = {role!r}: allowed {ROLES}")
    _check_mode(mode)
    if not (isinstance(peer_timeout_s, int | float) and math.isfinite(peer_timeout_s) and peer_timeout_s > 0):
        raise ValueError(f"peer_timeout_s = {peer_timeout_s!r}: must be a finite number > 0 s")
    plant_params = _plant_of(fw, plant_params)
    dt = plant_params.dt
    n = n_ticks_of(seconds, dt)
    iface, chan = resolve(interface, channel)
    if rx_timeout_s is not None or mode == "realtime":
        timeout = _rx_timeout(iface, mode, rx_timeout_s, dt)
    else:
        timeout = peer_timeout_s / 4.0  # lockstep across processes: silence beyond it is a missed period
    peer = "plant" if role == "firmware" else "firmware"
    ss_bus, ss_sensor = np.random.SeedSequence(seed).spawn(2)
    now = [0.0]
    with quiet_thread_pools(mode == "realtime"):  # as run_can
        raw = open_bus(iface, chan, bitrate)
        outer = raw
        writer = FrameLog(log) if log is not None else None
        complete = False  # the log keeps its name only for a run that completed
        try:
            bus = _wrap(raw, faults, windows, ss_bus, lambda: now[0])
            outer = faulty = bus  # shut down instead of raw: a wrapper shuts its own bus down with it
            if writer is not None:
                bus = outer = _LoggingBus(bus, writer, now)
            pacer, floor = _pacer(mode == "realtime" and role == "plant", n, dt, overrun_budget, rt_priority,
                                  overrun_policy, host_floor_s)
            stopped, ticks, lost = "completed", 0, None
            if role == "plant":
                sensors = SensorFaults(tuple(sensor_faults), seed=ss_sensor) if sensor_faults else None
                node = PlantNode(bus, plant_params, fw.tbprd, n_record=n, sensor_faults=sensors,
                                 cmd_timeout_ticks=_ticks(cmd_timeout_ms, dt), safe_state=fw.safe_state,
                                 board=fw.io.board)
                if not node.await_peer(startup_timeout_s):
                    raise TimeoutError(f"no STATUS frame from the firmware node on {iface}:{chan} "
                                       f"within {startup_timeout_s} s")

                # As a HIL plant simulator: a tick publishes the sample of its instant (the counts, prepared
                # by the step before it), then, in the slack, the firmware's answer to it is taken and the
                # plant steps through the period, so the next sample is ready at the next instant. In real
                # time the answer may take until the pacer starts to spin for that instant (Realtime.slack);
                # a late preparation delays the next tick (its lateness) and is counted
                # (pacing.prepare_late). In lockstep the answer has the period's timeout; a given
                # rx_timeout_s can only shorten the wait.
                plant_wait = timeout if mode == "lockstep" or rx_timeout_s is not None else math.inf

                node.prepare_sample(0)

                def period(k: int) -> bool:
                    node.publish()
                    return False  # the answer comes in the slack

                def prepare(k: int) -> bool:
                    now[0] = k * dt  # its frames are logged (and its faults serviced) at that period's time
                    node.step(k, min(plant_wait, pacer.slack(k)))
                    if k + 1 < n:
                        node.prepare_sample(k + 1)
                    now[0] = (k + 1) * dt
                    return node.heard
            else:
                node = FirmwareNode(bus, fw, gains, n_record=n, dt=dt, link_speed=_link_speed(plant_params))
                if not node.await_peer(startup_timeout_s):
                    raise TimeoutError(f"no frame from the plant node on {iface}:{chan} "
                                       f"within {startup_timeout_s} s")
                sync = mode == "lockstep"
                fw_timeout = timeout if sync else 1.5 * dt

                def period(k: int) -> bool:
                    node.step(k, fw_timeout, sync=sync)
                    return node.heard

                def prepare(k: int) -> bool:
                    """Nothing to prepare: the firmware answers each period in its tick."""
                    return False
            pacer.start()
            heard = time.perf_counter()
            try:
                for k in range(n):
                    now[0] = k * dt
                    pacer.wait(k)
                    heard_in_tick = period(k)
                    in_time = pacer.done(k)
                    ticks = k + 1  # its sample is out (the firmware: its answer)
                    heard_in_slack = prepare(k)
                    pacer.prepared(k)
                    if heard_in_tick or heard_in_slack:
                        heard = time.perf_counter()
                    silence = time.perf_counter() - heard
                    if silence > peer_timeout_s:
                        stopped = "peer_lost"
                        lost = {"silent_node": peer, "tick": k, "t_s": k * dt, "silence_s": silence,
                                "peer_timeout_s": peer_timeout_s}
                        ticks = node.enter_safe_state(k + 1)
                        break
                    if not in_time:
                        stopped = "overload"
                        break
            except KeyboardInterrupt:  # Ctrl-C: leave the drive in the safe state, report the run so far
                stopped = "interrupted"
                ticks = node.enter_safe_state(ticks)
            finally:
                pacer.stop()
            complete = stopped == "completed"
            if isinstance(faulty, FaultyBus):  # under the frame log's wrapper, when there is one
                faulty.flush_held()
            summary = {
                "role": role,
                "transport": {"interface": iface, "channel": chan, "bitrate": bitrate, "mode": mode},
                "joints": fw.n_joints, "ticks": ticks, "seconds": ticks * dt, "stop_reason": stopped,
                "frames": _frames_summary(node.sent, {role: node.rx.stats}, {role: faulty}),
                "bus": {"load_protocol": _protocol_load(fw.n_joints, bitrate)},
                "pacing": pacing_summary(pacer, ticks, floor),
                "watchdog": {f"{role}_events": node.events, "safe_state": fw.safe_state},
            }
            if lost is not None:
                summary["peer_lost"] = lost
            if role == "plant":
                nan = np.full((ticks, fw.n_joints), np.nan)
                trace = Trace(t=np.arange(ticks) * dt, q_des=nan, q_true=node.record_q[:ticks].copy(),
                              q_meas=nan.copy(), volts=nan.copy(), fault=np.zeros(ticks, np.int64))
                summary["watchdog"].update({"status_frames": len(node.status_log),
                                            "pwm_periods_missed": node.missed})
                return CanRun(summary, trace, node.record_counts[:ticks].copy())
            summary["watchdog"].update({"encoder_periods_missed": node.missed, **node.clear_summary()})
            return CanRun(summary, None, None, {"dbg": node.record_dbg[:ticks].copy(),
                                                "pwm": node.record_pwm[:ticks].copy()})
        finally:
            if writer is not None:
                writer.close(complete)
            outer.shutdown()


def stop_message(summary: Mapping[str, object]) -> str | None:
    """One line saying why a run stopped early (a lost peer, an overload), or None when it completed."""
    stopped = summary.get("stop_reason")
    if stopped == "peer_lost":
        lost = summary["peer_lost"]
        return (f"the {lost['silent_node']} node went silent: no valid frame for {lost['silence_s']:.2f} s "
                f"(limit {lost['peer_timeout_s']:g} s) at t = {lost['t_s']:.3f} s; the "
                f"{summary.get('role', 'other')} node put the drive in its safe state "
                f"({summary['watchdog']['safe_state']}) and stopped")
    if stopped == "interrupted":
        return (f"interrupted (Ctrl-C) after {summary.get('ticks')} ticks; the drive was left in its safe "
                f"state ({summary['watchdog']['safe_state']})" if "role" in summary
                else f"interrupted (Ctrl-C) after {summary.get('ticks')} ticks")
    if stopped == "overload":
        pacing = summary.get("pacing", {})
        return (f"real-time overload: {pacing.get('overruns')} overruns exceeded the budget of "
                f"{pacing.get('overrun_budget')} after {summary.get('ticks')} ticks (raise --overrun-budget, "
                f"or run --mode lockstep)")
    return None


class _LoggingBus(can.BusABC):
    """Writes every frame sent or received through ``bus`` (time-stamped with the simulated time)."""

    def __init__(self, bus: can.BusABC, writer: can.Listener, now: list[float]) -> None:
        self.bus, self.writer, self.now = bus, writer, now
        super().__init__(channel=bus.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)
        stamped = can.Message(timestamp=self.now[0], arbitration_id=msg.arbitration_id, is_extended_id=False,
                              dlc=msg.dlc, data=bytes(msg.data), is_rx=False)
        self.writer(stamped)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.bus.recv(timeout)
        if msg is not None:
            msg.timestamp = self.now[0]
            self.writer(msg)
        return msg, True

    def summary(self) -> dict:
        return self.bus.summary() if isinstance(self.bus, FaultyBus) else {}

    def shutdown(self) -> None:
        """Shut down the wrapped bus too."""
        super().shutdown()
        self.bus.shutdown()


def _write_json(path: Path, obj: object) -> None:
    atomic_write(path, json.dumps(obj, indent=2, default=str))


def _save_npz(path: Path, **arrays: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write(path, buf.getvalue())


def _options(items: Sequence[str]) -> dict[str, object]:
    """``--option NAME=VALUE`` items as a dict, each VALUE read as a TOML value (ValueError naming it)."""
    out: dict[str, object] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not (sep and name.strip()):
            raise ValueError(f"--option {item!r}: expected NAME=VALUE (e.g. feedforward=false)")
        try:
            out[name.strip()] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            raise ValueError(f"--option {item!r}: VALUE must be a TOML value (true, false, 15.9, ...)"
                             ) from None
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.canrun firmware|plant``: run one node; ``--out`` writes JSON + arrays (.npz)."""
    ap = argparse.ArgumentParser(prog="python -m hil.canrun", description=__doc__.splitlines()[0])
    ap.add_argument("role", choices=ROLES)
    ap.add_argument("--controller", default="pid")
    ap.add_argument("--arith", default="fixed")
    ap.add_argument("--seconds", type=float, default=28.0)
    ap.add_argument("--mode", choices=MODES, default="lockstep")
    ap.add_argument("--interface", default="auto")
    ap.add_argument("--channel", default=None)
    ap.add_argument("--bitrate", type=int, default=1_000_000)
    ap.add_argument("--log", default=None)
    ap.add_argument("--startup-timeout", type=float, default=20.0)
    ap.add_argument("--peer-timeout", type=float, default=PEER_TIMEOUT_S)
    ap.add_argument("--safe-state", choices=("brake", "coast"), default="brake")
    ap.add_argument("--out", default=None, help="prefix: writes <out>.json and <out>.npz")
    ap.add_argument("--plant", default=None,
                    help="arm file (default: the study's 2-DOF arm); the firmware is built for its board")
    ap.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                    help="controller option, VALUE a TOML value (feedforward=false, fc_hz=15.9155); "
                         "repeatable")
    a = ap.parse_args(argv)
    try:
        return _run_main(a)
    except (ValueError, OSError, TimeoutError) as exc:  # bad input, unreadable file, absent CAN peer
        print(f"python -m hil.canrun {a.role}: error: {exc}", file=sys.stderr)
        return 2


def _run_main(a: argparse.Namespace) -> int:
    """:func:`main` after its arguments were parsed."""
    options = _options(a.option)
    if a.plant is None:
        fw, plant = make_firmware(a.controller, a.arith, **options), None
    else:
        from hil.system import load_system

        system = load_system(a.plant)
        fw = system.firmware(a.controller, a.arith, **options)
        plant = system.plant_params if system.plant_params is not None else system.arm
    fw = fw.with_safe_state(a.safe_state)
    res = run_node(a.role, fw, None, plant, seconds=a.seconds, mode=a.mode, interface=a.interface,
                   channel=a.channel, bitrate=a.bitrate, log=a.log, startup_timeout_s=a.startup_timeout,
                   peer_timeout_s=a.peer_timeout)
    if a.out:
        out = Path(a.out)
        _write_json(out.with_suffix(".json"), res.summary)
        arrays = {"counts": res.counts, "q_true": res.trace.q_true} if res.trace is not None else res.extra
        _save_npz(out.with_suffix(".npz"), **arrays)
    json.dump(res.summary, sys.stdout, indent=2, default=str)
    print()
    message = stop_message(res.summary)
    if message is not None:  # the results are written: now say why the run ended early
        print(f"hil.canrun {a.role}: stopped: {message}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
