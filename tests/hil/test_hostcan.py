"""The ``hostcan`` bus: frames between buses of this host, exactly, never back to their sender.

Every bus here is opened in this process (multicast at TTL 0 on the loopback: nothing leaves the machine).
"""

from __future__ import annotations

import os
import socket
import threading
import time

import can
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware.registry import make_firmware
from hil.bus import BusError, open_bus, resolve
from hil.canrun import run_can, run_node
from hil.hostcan import DEFAULT_GROUP, DEFAULT_PORT, HostCanBus

# A group of this test session only: a CLI run or another session on this host never shares it.
GROUP = f"239.75.{os.getpid() >> 8 & 0xFF}.{os.getpid() & 0xFF}"
OTHER_GROUP = f"239.76.{os.getpid() >> 8 & 0xFF}.{os.getpid() & 0xFF}"
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@pytest.fixture
def pair():
    """Two buses on one group, shut down after the test."""
    a, b = HostCanBus(GROUP), HostCanBus(GROUP)
    yield a, b
    a.shutdown()
    b.shutdown()


def _drain(bus: can.BusABC) -> None:
    while bus.recv(0.0) is not None:
        pass


@st.composite
def frames(draw) -> can.Message:
    fd = draw(st.booleans())
    extended = draw(st.booleans())
    remote = not fd and draw(st.booleans())
    length = draw(st.sampled_from(FD_LENGTHS if fd else FD_LENGTHS[:9]))
    return can.Message(arbitration_id=draw(st.integers(0, (1 << 29 if extended else 1 << 11) - 1)),
                       is_extended_id=extended, is_remote_frame=remote, is_fd=fd,
                       is_error_frame=not remote and draw(st.booleans()), check=True,
                       bitrate_switch=fd and draw(st.booleans()),
                       error_state_indicator=fd and draw(st.booleans()),
                       dlc=length, data=None if remote else draw(st.binary(min_size=length, max_size=length)))


FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "is_fd", "bitrate_switch",
          "error_state_indicator", "dlc")


@given(frames())
def test_a_frame_arrives_unchanged_at_the_other_bus(frame):
    a, b = HostCanBus(GROUP), HostCanBus(GROUP)
    try:
        a.send(frame)
        got = b.recv(2.0)
    finally:
        a.shutdown()
        b.shutdown()
    assert got is not None
    assert {f: getattr(got, f) for f in FIELDS} == {f: getattr(frame, f) for f in FIELDS}
    assert bytes(got.data) == bytes(frame.data)
    assert got.channel == GROUP and abs(got.timestamp - time.time()) < 5.0


def test_a_bus_does_not_hear_its_own_frames_unless_asked(pair):
    """SocketCAN's default (own frames not received back); receive_own_messages=True delivers them."""
    a, b = pair
    a.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
    assert b.recv(2.0).arbitration_id == 0x10
    assert a.recv(0.05) is None
    echo = HostCanBus(GROUP, receive_own_messages=True)
    try:
        echo.send(can.Message(arbitration_id=0x11, data=b"\x02", is_extended_id=False))
        assert echo.recv(2.0).arbitration_id == 0x11
    finally:
        echo.shutdown()
    assert b.recv(2.0).arbitration_id == 0x11  # the others hear it as well


def test_buses_on_other_groups_of_the_same_port_do_not_hear_each_other(pair):
    a, b = pair
    other = HostCanBus(OTHER_GROUP)
    try:
        other.send(can.Message(arbitration_id=0x20, is_extended_id=False))
        a.send(can.Message(arbitration_id=0x21, is_extended_id=False))
        assert b.recv(2.0).arbitration_id == 0x21
        assert b.recv(0.05) is None and other.recv(0.05) is None
    finally:
        other.shutdown()


def test_datagrams_that_are_not_frames_are_dropped_and_counted(pair):
    """Short, oversized, bad-flag, bad-length and out-of-range-ID records; the next good frame still comes."""
    a, b = pair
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
            raw.sendto(d, (GROUP, DEFAULT_PORT))
        a.send(can.Message(arbitration_id=0x30, data=b"\x03", is_extended_id=False))
        got = b.recv(2.0)
    finally:
        raw.close()
    assert got is not None and got.arbitration_id == 0x30
    assert b.malformed == len(bad)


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
def test_a_frame_that_is_not_a_can_frame_is_refused(pair, frame, message):
    """The checks python-can's own Message(check=True) makes, on a frame built without them."""
    a, b = pair
    with pytest.raises(can.CanOperationError, match=message):
        a.send(can.Message(**{"is_extended_id": False, **frame}, check=False))
    assert b.recv(0.05) is None


def test_a_shut_down_bus_says_so(pair):
    a, _ = pair
    a.shutdown()
    a.shutdown()  # a second call does nothing
    for op in (lambda: a.send(can.Message(arbitration_id=1, is_extended_id=False)), lambda: a.recv(0.0)):
        with pytest.raises(can.CanOperationError, match=f"hostcan {GROUP}: the bus is shut down"):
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


def test_filters_pass_only_the_frames_asked_for():
    a, b = HostCanBus(GROUP), HostCanBus(GROUP, can_filters=[{"can_id": 0x50, "can_mask": 0x7FF}])
    try:
        for fid in (0x51, 0x50):
            a.send(can.Message(arbitration_id=fid, is_extended_id=False))
        assert b.recv(2.0).arbitration_id == 0x50
        assert b.recv(0.05) is None
    finally:
        a.shutdown()
        b.shutdown()


@pytest.mark.parametrize("kwargs, message", [
    ({"channel": "vcan0"}, "channel = 'vcan0': hostcan needs an IPv4 multicast group"),
    ({"channel": "10.0.0.1"}, "channel = '10.0.0.1': hostcan needs an IPv4 multicast group"),
    ({"channel": GROUP, "port": 0}, "port = 0: must be an integer in 1 .. 65535"),
    ({"channel": GROUP, "port": 70000}, "port = 70000: must be an integer in 1 .. 65535"),
])
def test_a_bad_channel_or_port_is_one_clear_error(kwargs, message):
    with pytest.raises(can.CanInitializationError, match=message):
        HostCanBus(**kwargs)
    with pytest.raises(BusError, match="interface 'hostcan' channel .* could not be opened: " + message):
        open_bus("hostcan", **kwargs)


def test_python_can_finds_it_by_name():
    """The entry point: can.Bus(interface="hostcan") and the CLI's resolve() (default group)."""
    assert "hostcan" in can.interfaces.VALID_INTERFACES
    assert resolve("hostcan") == ("hostcan", DEFAULT_GROUP)
    bus = can.Bus(interface="hostcan", channel=GROUP)
    try:
        assert isinstance(bus, HostCanBus) and bus.fileno() >= 0
    finally:
        bus.shutdown()
    assert bus.fileno() == -1


def test_the_lockstep_loop_over_hostcan_is_the_loop_over_the_virtual_bus():
    """The same 0.3 s lockstep run, bit for bit: the transport changes nothing the loop computes."""
    fw = make_firmware("pid", "fixed")
    runs = [run_can(fw, seconds=0.3, interface=iface, channel=chan)
            for iface, chan in (("virtual", "hostcan-test"), ("hostcan", GROUP))]
    for name in ("q_true", "q_meas", "volts"):
        np.testing.assert_array_equal(getattr(runs[0].trace, name), getattr(runs[1].trace, name))
    assert runs[1].summary["stop_reason"] == "completed"


def test_two_nodes_of_their_own_over_hostcan_are_the_one_process_loop(in_two_threads):
    """run_node per role over hostcan, in two threads of this process (as two processes would be): the same
    trace, bit for bit, as both nodes in one loop, and every period's frames taken."""
    fw = make_firmware("pid", "fixed")
    seconds, n = 0.3, 300
    out = in_two_threads(lambda role: run_node(role, fw, seconds=seconds, interface="hostcan", channel=GROUP,
                                               peer_timeout_s=5.0))
    one = run_can(fw, seconds=seconds, interface="virtual", channel="hostcan-nodes")
    plant, firmware = out["plant"], out["firmware"]
    assert plant.summary["stop_reason"] == firmware.summary["stop_reason"] == "completed"
    np.testing.assert_array_equal(plant.trace.q_true, one.trace.q_true)
    assert plant.summary["frames"]["received"]["plant"]["PWM"]["ok"] == n
    assert firmware.summary["frames"]["received"]["firmware"]["ENCODER"]["ok"] == n
