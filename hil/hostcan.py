"""``hostcan``: a python-can bus between the processes of one host, lean enough for a 1 kHz loop.

What it is for: a twin with one node per process on a kernel without vcan (this project's build hosts).
python-can's ``udp_multicast`` works there, but each of its frames is a msgpack dictionary that becomes a
``can.Message`` through keyword checks, and every frame is also delivered back to its sender (a wake-up and
a decode for nothing). A ``hostcan`` frame is one fixed binary record; measured by
``benchmarks/realtime_pacing.py --transport-study`` (a firmware-plant round trip in two processes).

How it works:

- IPv4 multicast on the loopback interface at TTL 0 (ip(7): restricted to the same host), so a frame never
  leaves the machine and no network route is needed;
- every bus on one group (the channel, e.g. ``239.74.163.9``) and port hears every other bus's frames, as
  nodes on one CAN wire;
- a bus does not receive its own frames back unless ``receive_own_messages=True`` (SocketCAN's default,
  ``CAN_RAW_RECV_OWN_MSGS`` off); each bus tags its frames with a random 64-bit sender tag;
- each socket is bound to its group address, so a bus hears only its group: on Linux a socket bound to the
  wildcard address hears every group joined on its port;
- classic CAN and CAN FD frames, with the extended-ID, remote, error, FD, BRS and ESI flags; the receive
  timestamp is the wall clock (``time.time()``) when the frame is taken from the socket.

It is registered as a python-can interface (entry point ``can.interface``: ``hostcan``), so any python-can
program on the host can join a run: ``can.Bus(interface="hostcan", channel="239.74.163.9")``, or
``python -m can.logger -i hostcan -c 239.74.163.9`` to watch one. Datagrams that are not ``hostcan``
records (another program on the port) are dropped and counted (:attr:`HostCanBus.malformed`).
"""

from __future__ import annotations

import ipaddress
import os
import select
import socket
import struct
import time

import can
from can.typechecking import AutoDetectedConfig, CanFilters

__all__ = ["DEFAULT_GROUP", "DEFAULT_PORT", "HostCanBus"]

DEFAULT_GROUP = "239.74.163.1"
"""Default channel: an administratively scoped IPv4 multicast group (RFC 2365)."""
DEFAULT_PORT = 43114
"""Default UDP port (python-can's udp_multicast uses 43113: the two never hear each other)."""

_HEADER = struct.Struct("<QIBB")  # sender tag, arbitration ID, flags, data length
_EXTENDED, _REMOTE, _ERROR, _FD, _BRS, _ESI = (1 << i for i in range(6))
_FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
_RECORD_MAX = _HEADER.size + 64
_LOOPBACK = socket.inet_aton("127.0.0.1")


def _group(channel: object) -> str:
    try:
        addr = ipaddress.IPv4Address(str(channel))
    except ValueError:
        addr = None
    if addr is None or not addr.is_multicast:
        raise can.CanInitializationError(
            f"channel = {channel!r}: hostcan needs an IPv4 multicast group, 224.0.0.0 .. 239.255.255.255 "
            f"(e.g. {DEFAULT_GROUP})")
    return str(addr)


class HostCanBus(can.BusABC):
    """A CAN bus over IPv4 multicast on the loopback interface: the processes of one host share it.

    Parameters
    ----------
    channel : str
        The multicast group of the bus (default :data:`DEFAULT_GROUP`), in 224.0.0.0/4.
    can_filters : list of dict, optional
        python-can's software filters.
    port : int
        UDP port (default :data:`DEFAULT_PORT`), 1 .. 65535.
    receive_own_messages : bool
        Also deliver this bus's own frames back to it (default False, as SocketCAN).
    **kwargs
        Accepted and ignored, as python-can's software buses do (``bitrate``, ``fd``, ...).

    Attributes
    ----------
    malformed : int
        Datagrams received on the group and port that were not a valid ``hostcan`` record.
    """

    def __init__(self, channel: str = DEFAULT_GROUP, can_filters: CanFilters | None = None, *,
                 port: int = DEFAULT_PORT, receive_own_messages: bool = False, **kwargs: object) -> None:
        self._sock: socket.socket | None = None  # shutdown() is safe on a bus whose __init__ failed
        group = _group(channel)
        if not (isinstance(port, int) and not isinstance(port, bool) and 1 <= port <= 65535):
            raise can.CanInitializationError(f"port = {port!r}: must be an integer in 1 .. 65535")
        self.channel = self.channel_info = group
        self.port = port
        self.receive_own_messages = bool(receive_own_messages)
        self.malformed = 0
        self._tag = int.from_bytes(os.urandom(8), "little")
        self._dest = (group, port)
        self._can_protocol = can.CanProtocol.CAN_FD
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            if hasattr(socket, "SO_REUSEPORT"):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.bind((group, port))
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + _LOOPBACK)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, _LOOPBACK)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"hostcan {group}:{port} could not be opened: {exc}") from exc
        self._sock = sock
        super().__init__(channel=group, can_filters=can_filters, **kwargs)

    def _decode(self, data: bytes) -> can.Message | None:
        """The frame a record carries; None for this bus's own frame (unless wanted) or a malformed record."""
        if len(data) < _HEADER.size:
            self.malformed += 1
            return None
        tag, arbitration_id, flags, length = _HEADER.unpack_from(data)
        if tag == self._tag and not self.receive_own_messages:
            return None
        fd, extended, remote = bool(flags & _FD), bool(flags & _EXTENDED), bool(flags & _REMOTE)
        payload = 0 if remote else length  # a remote frame carries its DLC and no data
        if (len(data) != _HEADER.size + payload or flags >> 6 or length not in _FD_LENGTHS
                or (not fd and length > 8) or arbitration_id >= (1 << 29 if extended else 1 << 11)):
            self.malformed += 1
            return None
        return can.Message(timestamp=time.time(), arbitration_id=arbitration_id, is_extended_id=extended,
                           is_remote_frame=remote, is_error_frame=bool(flags & _ERROR),
                           channel=self.channel, dlc=length, data=None if remote else data[_HEADER.size:],
                           is_fd=fd, bitrate_switch=bool(flags & _BRS),
                           error_state_indicator=bool(flags & _ESI), check=False)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        sock = self._sock
        deadline = None if timeout is None else time.perf_counter() + timeout
        while True:
            try:
                data = sock.recv(_RECORD_MAX + 1)  # one byte more: an oversized datagram is seen as such
            except BlockingIOError:
                wait = None if deadline is None else deadline - time.perf_counter()
                if wait is not None and wait <= 0:
                    return None, False
                if not select.select((sock,), (), (), wait)[0]:
                    return None, False
                continue
            msg = self._decode(data)
            if msg is not None:
                return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame to every other bus of the group (``timeout``: how long a full socket buffer may
        block the send, None for ever)."""
        length = len(msg.data) if not msg.is_remote_frame else msg.dlc
        if length not in _FD_LENGTHS or (not msg.is_fd and length > 8):
            raise can.CanOperationError(f"data length = {length}: CAN allows 0 .. 8 bytes, CAN FD "
                                        f"{sorted(_FD_LENGTHS)}")
        flags = (msg.is_extended_id * _EXTENDED | msg.is_remote_frame * _REMOTE | msg.is_error_frame * _ERROR
                 | msg.is_fd * _FD | msg.bitrate_switch * _BRS | msg.error_state_indicator * _ESI)
        payload = b"" if msg.is_remote_frame else bytes(msg.data)
        record = _HEADER.pack(self._tag, msg.arbitration_id, flags, length) + payload
        try:
            self._sock.sendto(record, self._dest)
        except BlockingIOError:
            if not select.select((), (self._sock,), (), timeout)[1]:
                raise can.CanOperationError(f"hostcan {self.channel}: socket buffer full for {timeout} s") \
                    from None
            self._sock.sendto(record, self._dest)
        except OSError as exc:
            raise can.CanOperationError(f"hostcan {self.channel}: send failed: {exc}") from exc

    def fileno(self) -> int:
        """The socket's file descriptor (python-can's Notifier can wait on it)."""
        return self._sock.fileno() if self._sock is not None else -1

    def shutdown(self) -> None:
        """Close the socket."""
        super().shutdown()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        return [{"interface": "hostcan", "channel": DEFAULT_GROUP}]
