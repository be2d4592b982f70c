"""The nodes' compiled periods (hil/nodekernel.py) against the interpreted ones they replace.

The receiver (hil.protocol.Receiver) and the frame codec are the reference; the kernels are their compiled
twin. Each property drives two firmware nodes, one of each kind, with the same random stream of frames
(valid, with a wrong counter, replayed, with a bit flipped, of a wrong length or format, from other IDs,
CLEAR_FAULT with a right or wrong key, jumping counts, junk with a valid checksum) and checks after every
period that both counted the same, moved the same counts, ran the ISR into the same state and sent the same
frames, byte for byte. The plant node's properties do the same with PWM frames (also with compare values
above TBPRD, unknown driver states, STATUS frames and gaps past the command timeout): the same counters,
commands, driver state, plant state, encoder faults and ENCODER frames.
"""

from __future__ import annotations

import collections
import copy
import math
from functools import cache

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from firmware.registry import make_firmware
from hil import nodekernel
from hil.nodes import FirmwareNode
from hil.protocol import (
    CLEAR_FAULT_ID,
    CLEAR_KEY,
    PWM_ID,
    STATUS_ID,
    FrameCodec,
    Receiver,
    frame_checksum,
    joint_frames,
    protocol_database,
)
from hil.system import load_system
from plant.armfile import ARMS_DIR


class ListBus:
    """Just what a node uses of a bus: ``recv`` from a queue filled by the test, ``send`` recorded."""

    def __init__(self) -> None:
        self.queue: collections.deque[can.Message] = collections.deque()
        self.sent: list[tuple[int, int, bytes]] = []

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.queue.popleft() if self.queue else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((msg.arbitration_id, msg.dlc, bytes(msg.data)))


@cache
def _firmware(name: str):
    if name == "dh3dof":
        return load_system(ARMS_DIR / "dh3dof.toml").firmware("pid", "fixed", feedforward=False,
                                                                fc_hz=15.9155)
    controller, arith = name.split("-")
    return make_firmware(controller, arith)


FIRMWARES = ("pid-fixed", "smc-float", "dh3dof")
LINK_SPEED = {"dh3dof": (1.0, math.inf, 1.0)}  # joint 2 unchecked: its jump limit is 2**23


def _pair(name: str) -> tuple[FirmwareNode, FirmwareNode]:
    fw = _firmware(name)
    nodes = tuple(FirmwareNode(ListBus(), fw, n_record=64, link_speed=LINK_SPEED.get(name), compiled=c)
                  for c in (False, True))
    assert not nodes[0].compiled and nodes[1].compiled
    return nodes


def _message(fid: int, data: bytes | bytearray, **flags: object) -> can.Message:
    flags.setdefault("is_extended_id", False)  # python-can's default is an extended ID
    return can.Message(arbitration_id=fid, data=bytearray(data), dlc=flags.pop("dlc", len(data)),
                       check=False, **flags)


SPOILT = ("bitflip", "length", "dlc", "short", "extended", "remote", "error", "fd", "junk")


def _spoilt(kind: str, fid: int, data: bytearray, p: int) -> can.Message:
    """A frame of ``fid`` made from the genuine payload ``data`` as ``kind`` of :data:`SPOILT` (``p``: where
    or how much): a bit flipped, a wrong length or DLC, the right DLC on fewer bytes, a wrong format, or
    junk with a valid checksum."""
    if kind == "bitflip":
        data[p % len(data)] ^= 1 << (p % 8)
        return _message(fid, data)
    if kind == "length":
        return _message(fid, data[: p % len(data)] if p % 2 else data + b"\0")
    if kind == "dlc":
        return _message(fid, data, dlc=p % 9 if p % 9 != len(data) else 0)
    if kind == "short":  # the right DLC on fewer data bytes
        return _message(fid, data[: p % len(data)], dlc=len(data))
    if kind == "junk":
        payload = (p & 0xFFFFFFFFFFFFFF).to_bytes(7, "little")[: len(data) - 1]
        return _message(fid, payload + bytes((frame_checksum(fid, payload),)))
    flag = {"extended": "is_extended_id", "remote": "is_remote_frame", "error": "is_error_frame",
            "fd": "is_fd"}[kind]
    return _message(fid, data, **{flag: True})


KINDS = ("valid", "counter", "previous", "replay", "bitflip", "length", "dlc", "short", "extended", "remote",
         "error", "fd", "foreign", "pwm", "status", "clear", "clear_bad_key", "jump", "junk")

# An integer parameter near the boundaries the rules have: counters, jump limits, the 24-bit wrap.
param = st.one_of(st.integers(-20, 20), st.integers(-(1 << 24), 1 << 24))
# The counter kinds drawn more often: they reach the counter rules' corners (window, staleness, samples).
action = st.tuples(st.sampled_from((*KINDS, "counter", "counter", "previous", "previous", "valid")),
                   st.integers(0, 3), param)
# A move of each count: (multiple of its jump limit, counts beside it), so that moves land on the limit.
move = st.tuples(st.sampled_from((-2, -1, -1, 0, 0, 0, 1, 1, 2)), st.integers(-1, 1))
period = st.tuples(st.lists(move, min_size=3, max_size=3),
                   st.lists(action, max_size=4),
                   st.sampled_from(("all", "all", "none", "first", "last")),  # the genuine frames sent first
                   # the sender's counter step (unsynchronised: 0 repeats, 8 and more look stale)
                   st.sampled_from((1, 1, 1, 0, 2, 7, 8, 9, 15)),
                   st.sampled_from((0, 0, 0, 1, 2, 7, 8, 9)),  # periods after it without frames
                   st.sampled_from((False,) * 7 + (True,)))  # this period in the other sync mode


STILL = [(0, 0)] * 3


class Stream:
    """Builds each period's frames from the drawn actions, the same for both nodes."""

    def __init__(self, name: str, start: list[int], limits: tuple[int, ...]) -> None:
        db = protocol_database(_firmware(name).n_joints)
        self.limits = limits
        self.enc = joint_frames(db, "ENCODER")
        self.codecs = [FrameCodec(f.message) for f in self.enc]
        self.counts = list(start[: sum(len(f.joints) for f in self.enc)])
        self.history: list[can.Message] = []
        self.counter = self.previous = -1

    def genuine(self, i: int, counter: int, offset: int = 0) -> can.Message:
        frame = self.enc[i]
        values = {f"Count{j + 1}": ((self.counts[j] + offset + (1 << 23)) & 0xFFFFFF) - (1 << 23)
                  for j in frame.joints}
        msg = self.codecs[i].encode(counter=counter, **values)
        return _message(msg.arbitration_id, msg.data)

    def frames(self, k: int, moves: list[tuple[int, int]], actions: list, genuine: str, counter_step: int,
               sync: bool) -> list[can.Message]:
        """Period ``k``'s frames: the genuine ones (all, none, or only the first or the last ENCODER
        frame; the period's counter, or unsynchronised the sender's, stepped by ``counter_step``), then
        ``actions``."""
        for j in range(len(self.counts)):
            times, beside = moves[j]
            self.counts[j] += times * self.limits[j] + beside
        self.previous = self.counter
        self.counter = k if sync else self.counter + counter_step
        n = len(self.enc)
        rows = {"all": range(n), "none": (), "first": (0,), "last": (n - 1,)}[genuine]
        out = [self.genuine(i, self.counter) for i in rows]
        for kind, i, p in actions:
            i %= len(self.enc)
            fid = self.enc[i].frame_id
            good = self.genuine(i, self.counter)
            data = bytearray(good.data)
            if kind == "valid":
                msg = good
            elif kind == "counter":
                msg = self.genuine(i, p)
            elif kind == "previous":  # the last period's counter: late, or a frame of that sample
                msg = self.genuine(i, self.previous)
            elif kind == "replay":
                msg = self.history[p % len(self.history)] if self.history else good
            elif kind in SPOILT:
                msg = _spoilt(kind, fid, data, p)
            elif kind in ("foreign", "pwm", "status"):
                fid = {"foreign": p % 0x7FF, "pwm": PWM_ID, "status": STATUS_ID}[kind]
                msg = _message(fid, bytes(range(p % 9)))
            elif kind in ("clear", "clear_bad_key"):
                key = CLEAR_KEY if kind == "clear" else (CLEAR_KEY + 1 + p % 255) % 256
                payload = bytes((key, p % 16))
                msg = _message(CLEAR_FAULT_ID, payload + bytes((frame_checksum(CLEAR_FAULT_ID, payload),)))
            elif kind == "jump":
                msg = self.genuine(i, k, offset=p if abs(p) > 20 else p * self.limits[0] + p % 3 - 1)
            else:
                raise AssertionError(kind)
            out.append(msg)
        self.history.extend(out)
        return out


def _copy(msg: can.Message) -> can.Message:
    return can.Message(arbitration_id=msg.arbitration_id, data=bytearray(msg.data), dlc=msg.dlc,
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, is_fd=msg.is_fd, check=False)


def _assert_same(ref: FirmwareNode, fast: FirmwareNode, k: int) -> None:
    assert fast.rx.stats == ref.rx.stats, k
    assert fast.counts == ref.counts, k
    for name in ("heard", "missed", "clears", "events", "sent"):
        assert getattr(fast, name) == getattr(ref, name), (name, k)
    for a, b in ((fast.sys_state, ref.sys_state), (fast.ctrl_state, ref.ctrl_state), (fast.pwm, ref.pwm),
                 (fast.dbg, ref.dbg), (fast._qposcnt, ref._qposcnt), (fast.record_dbg, ref.record_dbg),
                 (fast.record_pwm, ref.record_pwm)):
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert fast.bus.sent == ref.bus.sent, k
    assert [c.counter for c, _ in fast._tx_pwm] == [c.counter for c, _ in ref._tx_pwm], k


# Where both nodes' counts start (their state set alike): anywhere, or near the 24-bit wrap at +-2**23.
count = st.one_of(st.integers(-(1 << 30), 1 << 30), st.integers((1 << 23) - 2000, (1 << 23) + 2000),
                  st.integers(-(1 << 23) - 2000, -(1 << 23) + 2000))


@pytest.mark.parametrize("name", FIRMWARES)
@settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(start=st.lists(count, min_size=3, max_size=3),
       periods=st.lists(period, min_size=1, max_size=40), sync=st.booleans(), await_first=st.booleans())
@example(start=[(1 << 23) - 5, -(1 << 23) + 3, 0], await_first=False,  # the 24-bit wrap
         periods=[([(0, 2), (0, -2), (0, 0)], [], "all", 1, 0, False)] * 4, sync=True)
# a repeated counter 8 periods on (the window's end: accepted), then 7 on (repeated)
@example(start=[0, 0, 0], sync=False, await_first=False,
         periods=[(STILL, [], "all", 1, 7, False), (STILL, [], "all", 0, 6, False),
                  (STILL, [], "all", 0, 0, False)])
@example(start=[0, 0, 0], sync=False, await_first=True,  # 3 joints: one counter two periods apart: no sample
         periods=[(STILL, [], "first", 1, 1, False), (STILL, [("previous", 1, 0)], "none", 1, 0, False)])
@example(start=[0, 0, 0], periods=[(STILL, [("counter", 1, 5)], "first", 1, 0, False)] * 2, await_first=False,
         sync=False)  # 3 joints: frames of two counters in one period are not a sample
def test_compiled_period_equals_the_interpreted_one(name: str, start: list[int], periods: list,
                                                    sync: bool, await_first: bool) -> None:
    ref, fast = _pair(name)
    for node in (ref, fast):
        node._counts[:] = start[: node.n_joints]
    stream = Stream(name, start, ref.jump_limit)
    k = 0
    for moves, actions, genuine, counter_step, idle, flip in periods:
        mode = sync != flip
        frames = stream.frames(k, moves, actions, genuine, counter_step, mode)
        for node in (ref, fast):
            node.bus.queue.extend(_copy(m) for m in frames)
            if await_first and k == 0:  # the first frame kept aside while waiting for the peer
                assert node.await_peer(0.0 if not frames else 1.0) == bool(frames)
        for _ in range(1 + idle):
            assert fast.step(k, 0.0, mode) == ref.step(k, 0.0, mode), k
            _assert_same(ref, fast, k)
            # what a period left queued (frames after its complete sample) waits for the next, in both
            assert [bytes(m.data) for m in fast.bus.queue] == [bytes(m.data) for m in ref.bus.queue]
            k += 1


@pytest.mark.parametrize(("name", "joint"), [("pid-fixed", 0), ("dh3dof", 2)])
def test_a_pwm_value_out_of_range_raises_as_the_codec_does(name: str, joint: int) -> None:
    """The compiled range check of the PWM signals hands the period to the codec, which names the value
    (the 3-joint arm's Cmp3 is in its second PWM frame: the first one is sent before the error)."""
    import numba

    ref, fast = _pair(name)
    i_cmp = 2 * joint  # pwm_out: cmp1, dir1, cmp2, ...

    @numba.njit
    def isr_out_of_range(sys_state, ctrl_state, gains, qposcnt, ok, pwm, dbg):
        pwm[:] = 0
        pwm[i_cmp] = 70_000  # a Cmp signal holds 0..65535

    db = protocol_database(fast.n_joints)
    lay = nodekernel.layout(joint_frames(db, "ENCODER"), joint_frames(db, "PWM"), fast.rx, fast._pwm_source)
    fast._kernels = (fast._kernels[0], nodekernel.make_finish(isr_out_of_range, fast.n_joints, lay))
    ref.isr = isr_out_of_range
    errors = []
    for node in (ref, fast):
        with pytest.raises(ValueError, match=f"Cmp{joint + 1} = 70000") as exc:
            node.step(0, 0.0)
        errors.append(str(exc.value))
    assert errors[0] == errors[1] and fast.bus.sent == ref.bus.sent
    assert len(ref.bus.sent) == (joint == 2)  # PWM, then PWM2 raised
    assert not fast.record_pwm.any()  # the period was not recorded, as the reference records after the send


def test_a_period_index_is_not_negative_and_huge_jump_limits_stay_compiled() -> None:
    """A negative period would read as "unsynchronised" in the kernel: refused. A link rate so large that
    its jump limit leaves int64 is capped at the 24-bit half range, which accepts the same moves."""
    ref, fast = _pair("pid-fixed")
    for node in (ref, fast):
        with pytest.raises(ValueError, match="k = -1"):
            node.step(-1, 0.0)
    node = FirmwareNode(ListBus(), _firmware("pid-fixed"), link_speed=(1e20, 1e20))
    assert node.compiled and node.jump_limit[0] > 1 << 63


def test_the_kernels_cover_every_protocol_the_twin_generates() -> None:
    for n in (1, 2, 3, 4, 5, 6, 7):
        db = protocol_database(n)
        fw_like = FirmwareNode.__new__(FirmwareNode)  # only _pwm_source's inputs are needed
        fw_like._drive = 2 * n
        fw_like._tx_pwm = [(None, tuple((f"Cmp{j + 1}", 2 * j, f"Dir{j + 1}", 2 * j + 1) for j in f.joints))
                           for f in joint_frames(db, "PWM")]
        enc = joint_frames(db, "ENCODER")
        rx = Receiver(db, accept=[f.name for f in enc])
        assert nodekernel.layout(enc, joint_frames(db, "PWM"), rx, fw_like._pwm_source) is not None, n


def test_compiled_true_refuses_a_protocol_it_does_not_cover(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(nodekernel, "layout", lambda *a: None)
    fw = _firmware("pid-fixed")
    with pytest.raises(ValueError, match="compiled = True"):
        FirmwareNode(ListBus(), fw, compiled=True)
    assert not FirmwareNode(ListBus(), fw).compiled  # the default falls back to the reference
    with pytest.raises(ValueError, match="compiled = 'yes'"):
        FirmwareNode(ListBus(), fw, compiled="yes")


def test_a_can_run_uses_the_compiled_period_without_compiling_in_the_loop() -> None:
    """The node compiles its kernels for the types the loop passes before the clock starts (a first-call
    JIT inside a real-time loop would stall it for seconds), caches them on disk (a fresh node process
    loads them), and a CAN run takes the compiled path."""
    from numba.core.caching import NullCache

    from hil.canrun import run_can

    res = run_can(make_firmware("pid", "fixed"), seconds=0.05, interface="inproc", channel="node-kernel-run")
    fwn = res.extra["firmware"]
    assert fwn.compiled and res.summary["frames"]["received"]["firmware"]["ENCODER"]["ok"] == 50
    assert [len(kernel.signatures) for kernel in fwn._kernels] == [1, 1]
    assert not any(isinstance(kernel._cache, NullCache) for kernel in fwn._kernels)


# ------------------------------------------------------------------------------------------------------
# The plant node's compiled period: its PWM checks, the driver's command, the plant step and the ENCODER
# payloads, against the interpreted receiver, codec and node.

PLANTS = ("2dof", "dh3dof")
PLANT_KINDS = ("valid", "counter", "previous", "replay", "bitflip", "length", "dlc", "short", "extended",
               "remote", "error", "fd", "foreign", "encoder", "status", "clear", "compare", "tbprd",
               "drive_bad", "junk")


@cache
def _plant(name: str):
    """(plant parameters, board, TBPRD) of a plant node under test."""
    fw = _firmware("pid-fixed" if name == "2dof" else name)
    if name == "2dof":
        from plant.robot import PlantParams

        return PlantParams.default(), fw.io.board, fw.tbprd
    return load_system(ARMS_DIR / "dh3dof.toml").arm, fw.io.board, fw.tbprd


def _plant_pair(name: str, faults: tuple = (), cmd_timeout: int = 3, safe_state: str = "brake") -> tuple:
    from hil.faults import SensorFaults
    from hil.nodes import PlantNode

    params, board, tbprd = _plant(name)
    nodes = tuple(PlantNode(ListBus(), params, tbprd, n_record=64, cmd_timeout_ticks=cmd_timeout, board=board,
                            sensor_faults=SensorFaults(faults, seed=7) if faults else None,
                            safe_state=safe_state, compiled=c)
                  for c in (False, True))
    assert not nodes[0].compiled and nodes[1].compiled
    return nodes


# A command: per joint (compare as a fraction of TBPRD in 1/8, direction), and the driver state.
command = st.tuples(st.lists(st.tuples(st.integers(0, 8), st.integers(0, 1)), min_size=3, max_size=3),
                    st.sampled_from((1, 1, 1, 0, 2)))
plant_action = st.tuples(st.sampled_from((*PLANT_KINDS, "counter", "previous", "valid")), st.integers(0, 3),
                         param, command)
plant_period = st.tuples(command, st.lists(plant_action, max_size=4),
                         st.sampled_from(("all", "all", "none", "first", "last")),
                         st.sampled_from((1, 1, 1, 0, 2, 7, 8, 9, 15)),
                         st.sampled_from((0, 0, 0, 1, 2, 3, 4, 9)),
                         st.sampled_from((False,) * 7 + (True,)))


class PwmStream:
    """Builds each period's frames to the plant node from the drawn actions, the same for both nodes."""

    def __init__(self, name: str, tbprd: int) -> None:
        db = protocol_database(_firmware("pid-fixed" if name == "2dof" else name).n_joints)
        self.tbprd = tbprd
        self.pwm = joint_frames(db, "PWM")
        self.codecs = [FrameCodec(f.message) for f in self.pwm]
        self.enc = joint_frames(db, "ENCODER")
        self.status = FrameCodec(db.get_message_by_frame_id(STATUS_ID))
        self.history: list[can.Message] = []
        self.counter = self.previous = -1

    def genuine(self, i: int, counter: int, cmd: tuple, cmp: int | None = None,
                drive: int | None = None) -> can.Message:
        joints, drv = cmd
        values = {"Drive": drv if drive is None else drive}
        for j in self.pwm[i].joints:
            eighths, direction = joints[j]
            values[f"Cmp{j + 1}"] = eighths * self.tbprd // 8 if cmp is None else cmp
            values[f"Dir{j + 1}"] = direction
        msg = self.codecs[i].encode(counter=counter, **values)
        return _message(msg.arbitration_id, msg.data)

    def frames(self, k: int, cmd: tuple, actions: list, genuine: str, counter_step: int,
               sync: bool) -> list[can.Message]:
        self.previous = self.counter
        self.counter = k if sync else self.counter + counter_step
        n = len(self.pwm)
        rows = {"all": range(n), "none": (), "first": (0,), "last": (n - 1,)}[genuine]
        out = [self.genuine(i, self.counter, cmd) for i in rows]
        for kind, i, p, other in actions:
            i %= n
            fid = self.pwm[i].frame_id
            good = self.genuine(i, self.counter, other)
            data = bytearray(good.data)
            if kind == "valid":
                msg = good
            elif kind == "counter":
                msg = self.genuine(i, p, other)
            elif kind == "previous":
                msg = self.genuine(i, self.previous, other)
            elif kind == "replay":
                msg = self.history[p % len(self.history)] if self.history else good
            elif kind in SPOILT:
                msg = _spoilt(kind, fid, data, p)
            elif kind in ("foreign", "encoder", "clear"):
                fid = {"foreign": p % 0x7FF, "encoder": self.enc[i % len(self.enc)].frame_id,
                       "clear": CLEAR_FAULT_ID}[kind]
                msg = _message(fid, bytes(range(p % 9)))
            elif kind == "status":  # a valid STATUS frame (logged), or one whose counter repeats
                s = self.status.encode(counter=p, State=p % 256, FaultFlags=i, Overruns=abs(p) % 65536)
                msg = _message(STATUS_ID, s.data)
            elif kind in ("compare", "tbprd"):  # a compare value above TBPRD (refused), or at it (taken)
                above = (1 + abs(p) % 100) * (kind == "compare")
                msg = self.genuine(i, self.counter, other, cmp=self.tbprd + above)
            elif kind == "drive_bad":
                msg = self.genuine(i, self.counter, other, drive=3)
            else:
                raise AssertionError(kind)
            out.append(msg)
        self.history.extend(out)
        return out


def _assert_same_plant(ref, fast, k: int) -> None:
    assert fast.rx.stats == ref.rx.stats, k
    for name in ("heard", "missed", "events", "sent", "timed_out", "status_log"):
        assert getattr(fast, name) == getattr(ref, name), (name, k)
    assert fast.last_cmd_tick == ref.last_cmd_tick, k
    for a, b in ((fast.command, ref.command), (fast._out, ref._out), (fast.state, ref.state),
                 (fast.work, ref.work), (fast._pdir, ref._pdir), (fast.counts, ref.counts),
                 (fast.record_q, ref.record_q), (fast.record_counts, ref.record_counts),
                 (fast.record_drive, ref.record_drive)):
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), k
    assert fast.bus.sent == ref.bus.sent, k
    assert [c.counter for c, _ in fast._tx_enc] == [c.counter for c, _ in ref._tx_enc], k


@pytest.mark.parametrize("name", PLANTS)
@settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(periods=st.lists(plant_period, min_size=1, max_size=40), sync=st.booleans(),
       noisy=st.booleans(), await_first=st.booleans(), cmd_timeout=st.sampled_from((1, 3, 3, 20)),
       safe_state=st.sampled_from(("brake", "coast")))
@example(periods=[(([(8, 1)] * 3, 1), [("tbprd", 0, 0, ([(0, 0)] * 3, 2))], "all", 1, 4, False)] * 2,
         sync=True, noisy=False, await_first=False, cmd_timeout=3,
         safe_state="brake")  # a compare at TBPRD is taken; a gap past the timeout, then restored
@example(periods=[(([(4, 0)] * 3, 1), [("status", 0, 3, ([(0, 0)] * 3, 1))], "all", 0, 0, False)] * 2,
         sync=True, noisy=False, await_first=True, cmd_timeout=3,
         safe_state="coast")  # PWM frames seen while waiting for the peer take their counter, no command
def test_compiled_plant_period_equals_the_interpreted_one(name: str, periods: list, sync: bool, noisy: bool,
                                                          await_first: bool, cmd_timeout: int,
                                                          safe_state: str) -> None:
    from hil.faults import SensorFault

    faults = (SensorFault("noise", 0, 0.0, 0.02, sigma_counts=3.0), SensorFault("stuck", 1, 0.01, 0.03)) \
        if noisy else ()
    ref, fast = _plant_pair(name, faults, cmd_timeout, safe_state)
    stream = PwmStream(name, ref.tbprd)
    k = 0
    for node in (ref, fast):
        node.prepare_sample(0)
    for cmd, actions, genuine, counter_step, idle, flip in periods:
        mode = sync != flip
        frames = stream.frames(k, cmd, actions, genuine, counter_step, mode)
        for node in (ref, fast):
            node.bus.queue.extend(_copy(m) for m in frames)
            if await_first and k == 0:  # the frames up to the first valid STATUS, while waiting for the peer
                node.await_peer(0.002)  # (returns at the first valid STATUS frame, else after 2 ms)
        if await_first and k == 0:
            _assert_same_plant(ref, fast, -1)
        for _ in range(1 + idle):
            for node in (ref, fast):
                node.publish()
            assert fast.step(k, 0.0, mode) == ref.step(k, 0.0, mode), k
            for node in (ref, fast):
                node.prepare_sample(k + 1)
            _assert_same_plant(ref, fast, k)
            assert [bytes(m.data) for m in fast.bus.queue] == [bytes(m.data) for m in ref.bus.queue]
            k += 1


def test_the_plant_kernels_cover_every_protocol_the_twin_generates_and_compile_before_the_loop() -> None:
    """The compiled plant period covers the generated protocols (the layout with a receiver of their PWM
    frames and the plant node's command layout) but not one whose DBC narrows a count's range below its
    bits (the codec would refuse a count the kernel writes); a CAN run takes it with one signature per
    kernel (compiled before the clock starts) and a disk cache; bad arguments are refused."""
    from numba.core.caching import NullCache

    from firmware.isr import isr_layout
    from hil.canrun import run_can
    from hil.nodes import PlantNode, _pwm_index, _pwm_signals

    for n in (1, 2, 3, 4, 5, 6):  # the ISR's joints (firmware.isr.isr_layout)
        db = protocol_database(n)
        pwm = joint_frames(db, "PWM")
        rx = Receiver(db, accept=[f.name for f in pwm])
        out = isr_layout(n).pwm  # the plant node's command layout and sources, as it builds them
        signals = [_pwm_signals(f, out) for f in pwm]
        drive = out.index("drive")
        def source(i: int, signal: str, signals: list = signals, drive: int = drive) -> int | None:
            return _pwm_index(signals[i], drive, signal)

        assert nodekernel.layout(joint_frames(db, "ENCODER"), pwm, rx, source), n
    narrow = copy.deepcopy(protocol_database(2))
    narrow.get_message_by_frame_id(joint_frames(narrow, "ENCODER")[0].frame_id).get_signal_by_name(
        "Count1").minimum = -1000
    pwm = joint_frames(narrow, "PWM")
    rx = Receiver(narrow, accept=[f.name for f in pwm])
    assert nodekernel.layout(joint_frames(narrow, "ENCODER"), pwm, rx, source) is None
    res = run_can(make_firmware("pid", "fixed"), seconds=0.05, interface="inproc", channel="plant-kernel-run")
    pln = res.extra["plant"]
    assert pln.compiled and res.summary["frames"]["received"]["plant"]["PWM"]["ok"] == 50
    assert [len(kernel.signatures) for kernel in pln._kernels] == [1, 1, 1]
    assert not any(isinstance(kernel._cache, NullCache) for kernel in pln._kernels)
    with pytest.raises(ValueError, match="k = -1"):
        pln.step(-1)
    params, board, tbprd = _plant("2dof")
    with pytest.raises(ValueError, match="compiled = 'no'"):
        PlantNode(ListBus(), params, tbprd, compiled="no")


def test_plant_compiled_true_refuses_a_protocol_it_does_not_cover(monkeypatch: pytest.MonkeyPatch) -> None:
    from hil.nodes import PlantNode

    params, board, tbprd = _plant("2dof")
    monkeypatch.setattr(nodekernel, "layout", lambda *a: None)
    with pytest.raises(ValueError, match="compiled = True"):
        PlantNode(ListBus(), params, tbprd, compiled=True)
    assert not PlantNode(ListBus(), params, tbprd).compiled  # the default falls back to the reference
