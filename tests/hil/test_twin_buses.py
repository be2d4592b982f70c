"""The twin's own python-can buses, ``hostcan`` (processes of one host) and ``inproc`` (threads of one
process): one contract, the same tests; then what only one of them has (hostcan: datagrams on its port that
are not its records, its channel and port checks; inproc: copies, threads, queue limits, options).

Every bus here is opened in this process (hostcan: multicast at TTL 0 on the loopback, nothing leaves the
machine).
"""

from __future__ import annotations

import os
import socket
import threading
import time
from collections.abc import Callable

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware.registry import make_firmware
from hil.bus import BusError, open_bus, resolve
from hil.canframe import FD_LENGTHS
from hil.canrun import run_can, run_node
from hil.hostcan import DEFAULT_GROUP, DEFAULT_PORT, HostCanBus
from hil.inproc import DEFAULT_CHANNEL, InProcessBus

# Channels of this test session only: a CLI run or another session on this host never shares them.
_PID = f"{os.getpid() >> 8 & 0xFF}.{os.getpid() & 0xFF}"
BUSES = {"hostcan": (HostCanBus, f"239.75.{_PID}", f"239.76.{_PID}", DEFAULT_GROUP),
         "inproc": (InProcessBus, f"twin-bus-test-{_PID}", f"twin-bus-other-{_PID}", DEFAULT_CHANNEL)}
"""Per interface: the bus class, a channel, another channel, the default channel."""
KINDS = sorted(BUSES)
FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch",
          "error_state_indicator", "dlc")


def _open(kind: str, other: bool = False, **kwargs: object) -> can.BusABC:
    cls, chan, other_chan, _ = BUSES[kind]
    return cls(other_chan if other else chan, **kwargs)


@pytest.fixture(params=KINDS)
def kind(request) -> str:
    return request.param


@pytest.fixture
def pair(kind):
    """Two buses on one channel, shut down after the test."""
    a, b = _open(kind), _open(kind)
    yield a, b
    a.shutdown()
    b.shutdown()


@st.composite
def frames(draw) -> can.Message:
    fd = draw(st.booleans())
    extended = draw(st.booleans())
    remote = not fd and draw(st.booleans())
    length = draw(st.sampled_from(sorted(FD_LENGTHS) if fd else range(9)))
    return can.Message(arbitration_id=draw(st.integers(0, (1 << 29 if extended else 1 << 11) - 1)),
                       is_extended_id=extended, is_remote_frame=remote, is_fd=fd,
                       is_error_frame=not remote and draw(st.booleans()), check=True,
                       bitrate_switch=fd and draw(st.booleans()),
                       error_state_indicator=fd and draw(st.booleans()),
                       dlc=length, data=None if remote else draw(st.binary(min_size=length, max_size=length)))


@pytest.mark.parametrize("kind", KINDS)
@given(frame=frames())
def test_a_frame_arrives_unchanged_at_the_other_bus(kind, frame):
    a, b = _open(kind), _open(kind)
    try:
        a.send(frame)
        got = b.recv(2.0)
    finally:
        a.shutdown()
        b.shutdown()
    assert got is not None
    assert {f: getattr(got, f) for f in FIELDS} == {f: getattr(frame, f) for f in FIELDS}
    assert bytes(got.data) == bytes(frame.data)
    assert got.channel == BUSES[kind][1] and got.is_rx and abs(got.timestamp - time.time()) < 5.0


def test_a_bus_does_not_hear_its_own_frames_unless_asked(kind, pair):
    """SocketCAN's default (own frames not received back); receive_own_messages=True delivers them."""
    a, b = pair
    a.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
    assert b.recv(2.0).arbitration_id == 0x10
    assert a.recv(0.05) is None
    echo = _open(kind, receive_own_messages=True)
    try:
        echo.send(can.Message(arbitration_id=0x11, data=b"\x02", is_extended_id=False))
        assert echo.recv(2.0).arbitration_id == 0x11
    finally:
        echo.shutdown()
    assert b.recv(2.0).arbitration_id == 0x11  # the others hear it as well


def test_buses_on_other_channels_do_not_hear_each_other(kind, pair):
    a, b = pair
    other = _open(kind, other=True)
    try:
        other.send(can.Message(arbitration_id=0x20, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x21, is_extended_id=False))
        assert b.recv(2.0).arbitration_id == 0x21
        assert b.recv(0.05) is None and other.recv(0.05) is None
    finally:
        other.shutdown()


def test_recv_waits_at_most_its_timeout(pair):
    a, _ = pair
    t = time.perf_counter()
    assert a.recv(0.0) is None
    assert a.recv(0.05) is None
    assert 0.04 <= time.perf_counter() - t < 1.0


@pytest.mark.parametrize("frame, message", [
    (dict(arbitration_id=1, data=bytes(12)), "data length = 12: CAN allows 0 .. 8 bytes"),
    (dict(arbitration_id=1, data=bytes(10), is_fd=True), "data length = 10: CAN allows 0 .. 8 bytes, CAN FD"),
    (dict(arbitration_id=0x800), "arbitration_id = 0x800: must be in 0 .. 0x7ff for a standard ID"),
    (dict(arbitration_id=1 << 29, is_extended_id=True),
     "arbitration_id = 0x20000000: must be in 0 .. 0x1fffffff for an extended ID"),
    (dict(arbitration_id=-1), "arbitration_id = -0x1: must be in 0 .. 0x7ff"),
    (dict(arbitration_id=1, is_remote_frame=True, is_fd=True), "a remote frame cannot be an FD or an error"),
    (dict(arbitration_id=1, bitrate_switch=True), "bitrate_switch and error_state_indicator exist only on"),
])
def test_a_frame_that_is_not_a_can_frame_is_refused(kind, pair, frame, message):
    """The checks python-can's own Message(check=True) makes, on a frame built without them."""
    a, b = pair
    with pytest.raises(can.CanOperationError, match=f"{kind} {BUSES[kind][1]}: {message}"):
        a.send(can.Message(**{"is_extended_id": False, **frame}, check=False))
    assert b.recv(0.05) is None


def test_a_data_frame_arrives_with_its_data_length_as_dlc(pair):
    """A frame built without python-can's checks, DLC 5 on 2 bytes: the wire carries the data's length."""
    a, b = pair
    a.send(can.Message(arbitration_id=0x12, data=b"\x01\x02", dlc=5, is_extended_id=False, check=False))
    got = b.recv(2.0)
    assert got.dlc == 2 and bytes(got.data) == b"\x01\x02"


def test_a_shut_down_bus_says_so(kind, pair):
    """Also with a frame still queued for it: a shut-down bus hands out nothing."""
    a, b = pair
    b.send(can.Message(arbitration_id=1, is_extended_id=False))
    time.sleep(0.05)  # the frame waits at a (hostcan: in its socket)
    a.shutdown()
    a.shutdown()  # a second call does nothing
    for op in (lambda: a.send(can.Message(arbitration_id=1, is_extended_id=False)), lambda: a.recv(0.0)):
        with pytest.raises(can.CanOperationError, match=f"{kind} {BUSES[kind][1]}: the bus is shut down"):
            op()


def test_recv_without_timeout_waits_for_the_next_frame(pair):
    a, b = pair
    sender = threading.Timer(0.1, a.send, (can.Message(arbitration_id=0x40, is_extended_id=False),))
    sender.start()
    try:
        got = b.recv(None)
    finally:
        sender.join()
    assert got.arbitration_id == 0x40


def test_filters_pass_only_the_frames_asked_for(kind):
    a, b = _open(kind), _open(kind, can_filters=[{"can_id": 0x50, "can_mask": 0x7FF}])
    try:
        for fid in (0x51, 0x50):
            a.send(can.Message(arbitration_id=fid, is_extended_id=False))
        assert b.recv(2.0).arbitration_id == 0x50
        assert b.recv(0.05) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_python_can_finds_it_by_name(kind):
    """The entry point: can.Bus(interface=...) and the CLI's resolve() (default channel)."""
    cls, chan, _, default = BUSES[kind]
    assert kind in can.interfaces.VALID_INTERFACES
    assert resolve(kind) == (kind, default)
    bus = can.Bus(interface=kind, channel=chan)
    try:
        assert isinstance(bus, cls)
        assert kind != "hostcan" or bus.fileno() >= 0
    finally:
        bus.shutdown()
    assert kind != "hostcan" or bus.fileno() == -1


def test_the_lockstep_loop_over_it_is_the_loop_over_the_virtual_bus(kind):
    """The same 0.3 s lockstep run, bit for bit: the transport changes nothing the loop computes."""
    fw = make_firmware("pid", "fixed")
    runs = [run_can(fw, seconds=0.3, interface=iface, channel=chan)
            for iface, chan in (("virtual", "twin-bus-loop"), (kind, BUSES[kind][1]))]
    for name in ("q_true", "q_meas", "volts"):
        np.testing.assert_array_equal(getattr(runs[0].trace, name), getattr(runs[1].trace, name))
    assert runs[1].summary["stop_reason"] == "completed"
    assert runs[1].summary["transport"]["interface"] == kind


def test_two_nodes_of_their_own_over_it_are_the_one_process_loop(kind, in_two_threads):
    """run_node per role, in two threads of this process (as two processes would be, for hostcan): the
    same trace, bit for bit, as both nodes in one loop, and every period's frames taken."""
    fw = make_firmware("pid", "fixed")
    seconds, n = 0.3, 300
    chan = BUSES[kind][1]
    out = in_two_threads(lambda role: run_node(role, fw, seconds=seconds, interface=kind, channel=chan,
                                               peer_timeout_s=5.0))
    one = run_can(fw, seconds=seconds, interface="virtual", channel="twin-bus-nodes")
    plant, firmware = out["plant"], out["firmware"]
    assert plant.summary["stop_reason"] == firmware.summary["stop_reason"] == "completed"
    np.testing.assert_array_equal(plant.trace.q_true, one.trace.q_true)
    assert plant.summary["frames"]["received"]["plant"]["PWM"]["ok"] == n
    assert firmware.summary["frames"]["received"]["firmware"]["ENCODER"]["ok"] == n


# hostcan only ------------------------------------------------------------------------------------------


def test_hostcan_drops_and_counts_datagrams_that_are_not_frames():
    """Short, oversized, bad-flag, bad-length and out-of-range-ID records; the next good frame still comes."""
    group = BUSES["hostcan"][1]
    a, b = _open("hostcan"), _open("hostcan")
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    raw.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    header = bytes((0xC1,)) + (7).to_bytes(8, "little")  # format byte, a sender tag
    bad = [b"junk",
           bytes((0xC2,)) + header[1:] + (0x10).to_bytes(4, "little") + bytes((0, 0)),  # another format
           header + (0x10).to_bytes(4, "little") + bytes((0, 9)) + bytes(9),      # classic, 9 bytes
           header + (0x10).to_bytes(4, "little") + bytes((1 << 6, 1)) + b"\x00",  # unknown flag
           header + (0x10).to_bytes(4, "little") + bytes((0, 3)) + b"\x00",       # says 3, carries 1
           header + (0x800).to_bytes(4, "little") + bytes((0, 0)),                # 12-bit standard ID
           header + (0x10).to_bytes(4, "little") + bytes((1 << 4, 1)) + b"\x00",  # BRS on classic CAN
           header + (0x10).to_bytes(4, "little") + bytes((1 << 3, 64)) + bytes(65)]  # oversized
    try:
        for d in bad:
            raw.sendto(d, (group, DEFAULT_PORT))
        a.send(can.Message(arbitration_id=0x30, data=b"\x03", is_extended_id=False))
        got = b.recv(2.0)
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()
    assert got is not None and got.arbitration_id == 0x30
    assert b.malformed == len(bad)


@pytest.mark.parametrize("kwargs, message", [
    ({"channel": "vcan0"}, "channel = 'vcan0': hostcan needs an IPv4 multicast group"),
    ({"channel": "10.0.0.1"}, "channel = '10.0.0.1': hostcan needs an IPv4 multicast group"),
    ({"channel": BUSES["hostcan"][1], "port": 0}, "port = 0: must be an integer in 1 .. 65535"),
    ({"channel": BUSES["hostcan"][1], "port": 70000}, "port = 70000: must be an integer in 1 .. 65535"),
])
def test_hostcan_refuses_a_bad_channel_or_port_in_one_clear_line(kwargs, message):
    with pytest.raises(can.CanInitializationError, match=message):
        HostCanBus(**kwargs)
    with pytest.raises(BusError, match="interface 'hostcan' channel .* could not be opened: " + message):
        open_bus("hostcan", **kwargs)


# inproc only -------------------------------------------------------------------------------------------


def test_inproc_takes_the_fast_copy_with_this_python_can():
    """python-can's Message has exactly the fields the copy sets: otherwise the copy still works (through
    ``Message.__init__``) but the one-process tick loses this speed-up, and ``hil.inproc._FIELDS`` needs
    the new field."""
    from hil import inproc

    assert inproc._SLOTS_ARE_FIELDS, sorted(set(can.Message.__slots__) ^ inproc._FIELDS)


@given(frame=frames(), is_rx=st.booleans(), stamp=st.floats(0, 2e9), late_data=st.binary(max_size=8))
def test_inproc_copies_a_frame_as_message_init_would(frame, is_rx, stamp, late_data):
    """The copy that sets the slots directly has every field the ``Message(...)`` copy has (the one used
    when python-can's Message has other slots than these), also for a remote frame given data after it
    was made (``Message.__init__`` drops a remote frame's data)."""
    from hil import inproc

    if frame.is_remote_frame and late_data:
        frame.data = bytearray(late_data)
    length = frame.dlc if frame.is_remote_frame else len(frame.data)
    kept = inproc._SLOTS_ARE_FIELDS
    try:
        inproc._SLOTS_ARE_FIELDS = True
        fast = inproc._copy(frame, stamp, "ch", length, is_rx)
        inproc._SLOTS_ARE_FIELDS = False
        slow = inproc._copy(frame, stamp, "ch", length, is_rx)
    finally:
        inproc._SLOTS_ARE_FIELDS = kept
    assert {f: getattr(fast, f) for f in inproc._FIELDS} == {f: getattr(slow, f) for f in inproc._FIELDS}
    assert fast.data is not frame.data and fast.equals(slow, timestamp_delta=None)


def test_inproc_hands_each_receiver_its_own_copy():
    """A sender may reuse its frame object (FrameCodec does); two receivers never share one either."""
    a, b, c = (_open("inproc") for _ in range(3))
    try:
        frame = can.Message(arbitration_id=0x60, data=b"\x01\x02", is_extended_id=False)
        a.send(frame)
        frame.data[0] = 0xFF
        got_b, got_c = b.recv(0.0), c.recv(0.0)
        assert bytes(got_b.data) == bytes(got_c.data) == b"\x01\x02"
        got_b.data[1] = 0xEE
        assert bytes(got_c.data) == b"\x01\x02" and got_b is not got_c
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def _run_threads(*targets: Callable[[], None], timeout_s: float = 30.0) -> None:
    threads = [threading.Thread(target=t, daemon=True) for t in targets]
    for t in threads:
        t.start()
    end = time.monotonic() + timeout_s
    for t in threads:
        t.join(max(0.0, end - time.monotonic()))
    assert not any(t.is_alive() for t in threads), "a thread still runs"


def test_inproc_keeps_each_senders_order_across_threads():
    """Two threads send 2,000 numbered frames each at once: every frame arrives once, in its sender's
    order, at a receiver that blocks in a third thread, and none waits out its timeout (a lost wake-up)."""
    n = 2000
    senders = [_open("inproc"), _open("inproc")]
    rx = _open("inproc")
    got: list[can.Message] = []
    waits: list[float] = []

    def receive() -> None:
        while len(got) < 2 * n:
            t = time.perf_counter()
            msg = rx.recv(5.0)
            waits.append(time.perf_counter() - t)
            if msg is None:
                return
            got.append(msg)

    def sender(i: int) -> Callable[[], None]:
        def send() -> None:
            for k in range(n):
                senders[i].send(can.Message(arbitration_id=i, data=k.to_bytes(2, "little"),
                                            is_extended_id=False))
        return send

    try:
        _run_threads(receive, sender(0), sender(1))
    finally:
        for bus in (*senders, rx):
            bus.shutdown()
    for i in (0, 1):
        assert [int.from_bytes(m.data, "little") for m in got if m.arbitration_id == i] == list(range(n))
    assert max(waits) < 4.0


def test_inproc_two_receiving_threads_take_each_frame_once():
    n = 3000
    tx, rx = _open("inproc"), _open("inproc")
    got: list[list[int]] = [[], []]

    def receiver(i: int) -> Callable[[], None]:
        def receive() -> None:
            while (msg := rx.recv(0.5)) is not None:
                got[i].append(int.from_bytes(msg.data, "little"))
        return receive

    def send() -> None:
        for k in range(n):
            tx.send(can.Message(arbitration_id=1, data=k.to_bytes(2, "little"), is_extended_id=False))

    try:
        _run_threads(receiver(0), receiver(1), send)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert sorted(got[0] + got[1]) == list(range(n))


def test_inproc_shutdown_wakes_a_waiting_recv():
    bus = _open("inproc")
    errors: list[BaseException] = []

    def wait() -> None:
        try:
            bus.recv(None)
        except can.CanOperationError as exc:
            errors.append(exc)

    t = threading.Thread(target=wait, daemon=True)
    t.start()
    time.sleep(0.1)
    bus.shutdown()
    t.join(5.0)
    assert not t.is_alive() and "the bus is shut down" in str(errors[0])


def test_inproc_shutdown_at_the_moment_recv_goes_to_sleep_still_wakes_it():
    """The shutdown comes from another thread exactly as the receiver starts to wait: it is not lost."""
    bus = _open("inproc")
    ready = bus._rx.ready
    real_wait = ready.wait

    def wait_after_a_shutdown(timeout: float | None = None) -> bool:
        threading.Thread(target=bus.shutdown, daemon=True).start()  # blocks until this wait lets the lock go
        return real_wait(timeout)

    ready.wait = wait_after_a_shutdown
    t = time.perf_counter()
    with pytest.raises(can.CanOperationError, match="the bus is shut down"):
        bus.recv(5.0)
    assert time.perf_counter() - t < 2.0


def test_inproc_own_frames_are_not_rx_and_timestamps_can_be_preserved():
    a = _open("inproc", receive_own_messages=True, preserve_timestamps=True)
    b = _open("inproc")
    try:
        a.send(can.Message(timestamp=12.5, arbitration_id=0x70, is_extended_id=False))
        own, other = a.recv(0.0), b.recv(0.0)
        assert not own.is_rx and other.is_rx
        assert own.timestamp == other.timestamp == 12.5
    finally:
        a.shutdown()
        b.shutdown()


def test_inproc_a_full_queue_refuses_the_frame_and_the_others_still_get_it():
    a, small, big = _open("inproc"), _open("inproc", rx_queue_size=2), _open("inproc")
    try:
        for k in range(2):
            a.send(can.Message(arbitration_id=k, is_extended_id=False))
        with pytest.raises(can.CanOperationError, match=r"1 receiver queue\(s\) full \(rx_queue_size\)"):
            a.send(can.Message(arbitration_id=2, is_extended_id=False))
        assert [small.recv(0.0).arbitration_id for _ in range(2)] == [0, 1] and small.recv(0.0) is None
        assert [big.recv(0.0).arbitration_id for _ in range(3)] == [0, 1, 2]
    finally:
        for bus in (a, small, big):
            bus.shutdown()


def test_inproc_filters_never_let_a_frame_hide_the_one_behind_it():
    a, b = _open("inproc"), _open("inproc", can_filters=[{"can_id": 0x50, "can_mask": 0x7FF}])
    try:
        for fid in (0x51, 0x50):
            a.send(can.Message(arbitration_id=fid, is_extended_id=False))
        assert b.recv(0.0).arbitration_id == 0x50
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("kwargs, message", [
    ({"channel": ["a"]}, r"channel = \['a'\]: must be hashable"),
    ({"rx_queue_size": -1}, "rx_queue_size = -1: must be an integer >= 0"),
    ({"rx_queue_size": True}, "rx_queue_size = True: must be an integer >= 0"),
])
def test_inproc_refuses_a_bad_option_in_one_clear_line(kwargs, message):
    with pytest.raises(can.CanInitializationError, match=message):
        InProcessBus(**kwargs)


def test_inproc_lists_the_channels_in_use():
    bus = _open("inproc")
    try:
        configs = can.detect_available_configs(interfaces=["inproc"])
        assert {"interface": "inproc", "channel": BUSES["inproc"][1]} in configs
        assert {"interface": "inproc", "channel": DEFAULT_CHANNEL} in configs
    finally:
        bus.shutdown()
