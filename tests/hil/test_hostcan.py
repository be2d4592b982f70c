"""What only the ``hostcan`` bus has: datagrams on its port that are not its records, and its channel and port
checks. The contract it shares with ``inproc`` (frames exact, never back to their sender, isolation,
timeouts, the loop over it) is tested in ``test_twin_buses.py``.

Every bus here is opened in this process (multicast at TTL 0 on the loopback: nothing leaves the machine).
"""

from __future__ import annotations

import os
import socket

import can
import pytest

from hil.bus import BusError, open_bus
from hil.hostcan import DEFAULT_PORT, HostCanBus

# A group of this test session only: a CLI run or another session on this host never shares it.
GROUP = f"239.75.{os.getpid() >> 8 & 0xFF}.{os.getpid() & 0xFF}"


@pytest.fixture
def pair():
    """Two buses on one group, shut down after the test."""
    a, b = HostCanBus(GROUP), HostCanBus(GROUP)
    yield a, b
    a.shutdown()
    b.shutdown()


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

