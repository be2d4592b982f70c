"""``hostcan``: a python-can bus between the processes of one host, lean enough for a 1 kHz loop.

What it is for: a twin with one node per process on a kernel without vcan (this project's build hosts).
python-can's ``udp_multicast`` works there, but each of its frames is a msgpack dictionary that becomes a
``can.Message`` through keyword checks, every frame is also delivered back to its sender (a wake-up and a
decode for nothing), and on Linux its wildcard-bound socket hears every group joined on its port (two runs
on two channels cross-talk). A ``hostcan`` frame is one fixed binary record; the round trip of each is
measured by ``benchmarks/realtime_pacing.py --transport-study`` (a paced ping-pong in two processes).

How it works:

- IPv4 multicast on the loopback interface at TTL 0 (ip(7): restricted to the same host), so a frame never
  leaves the machine and no network route is needed;
- every bus on one group (the channel, e.g. ``239.74.163.9``) and port hears every other bus's frames, as
  nodes on one CAN wire;
- a bus does not receive its own frames back unless ``receive_own_messages=True`` (SocketCAN's default,
  ``CAN_RAW_RECV_OWN_MSGS`` off); each bus tags its frames with a random 64-bit sender tag;
- each socket is bound to its group address, with ``IP_MULTICAST_ALL`` off on Linux, so a bus hears only
  its own group (two runs on two groups never cross-talk; two runs on one group do, as on one vcan), and
  only from this host: a datagram whose source is not the loopback address is dropped;
- classic CAN and CAN FD frames, with the extended-ID, remote, error, FD, BRS and ESI flags; the receive
  timestamp is the wall clock (``time.time()``) when the frame is taken from the socket.

It is registered as a python-can interface (entry point ``can.interface``: ``hostcan``), so any python-can
program on the host can join a run: ``can.Bus(interface="hostcan", channel="239.74.163.9")``, or
``python -m can.logger -i hostcan -c 239.74.163.9`` to watch one. Datagrams that are not ``hostcan``
records (another program on the port; each record starts with a format byte) are dropped and counted
(:attr:`HostCanBus.malformed`).
"""

from __future__ import annotations

import ipaddress
import math
import os
import select
import socket
import struct
import sys
import time

import can
from can.typechecking import AutoDetectedConfig, CanFilters

from hil.canframe import frame_error

__all__ = ["DEFAULT_GROUP", "DEFAULT_PORT", "HostCanBus"]

DEFAULT_GROUP = "239.74.163.1"
"""Default channel: an administratively scoped IPv4 multicast group (RFC 2365)."""
DEFAULT_PORT = 43114
"""Default UDP port (python-can's udp_multicast uses 43113: the two never hear each other)."""

_MAGIC = 0xC1  # first byte of every record: "hostcan, format 1" (anything else is not ours)
_HEADER = struct.Struct("<BQIBB")  # magic, sender tag, arbitration ID, flags, data length
_EXTENDED, _REMOTE, _ERROR, _FD, _BRS, _ESI = (1 << i for i in range(6))
_RECORD_MAX = _HEADER.size + 64
_LOOPBACK = "127.0.0.1"
_IP_MULTICAST_ALL = 49  # linux/in.h; Python has no constant for it
_READ, _WRITE = select.POLLIN, select.POLLOUT
_FD_SETSIZE = 1024  # select() takes descriptors below it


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
            loopback = socket.inet_aton(_LOOPBACK)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + loopback)
            if sys.platform.startswith("linux"):  # hear only the groups this socket joined
                sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, loopback)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"hostcan {group}:{port} could not be opened: {exc}") from exc
        self._sock = sock
        super().__init__(channel=group, can_filters=can_filters, **kwargs)

    def _socket(self) -> socket.socket:
        if self._sock is None:
            raise can.CanOperationError(f"hostcan {self.channel}: the bus is shut down")
        return self._sock

    def _decode(self, data: bytes, source: str) -> can.Message | None:
        """The frame a record carries; None for this bus's own frame (unless wanted) or a malformed record
        (counted), which includes any datagram from outside this host."""
        if len(data) < _HEADER.size or data[0] != _MAGIC or source != _LOOPBACK:
            self.malformed += 1
            return None
        _, tag, arbitration_id, flags, length = _HEADER.unpack_from(data)
        if tag == self._tag and not self.receive_own_messages:
            return None
        fd, extended, remote = bool(flags & _FD), bool(flags & _EXTENDED), bool(flags & _REMOTE)
        error, brs, esi = bool(flags & _ERROR), bool(flags & _BRS), bool(flags & _ESI)
        payload = 0 if remote else length  # a remote frame carries its DLC and no data
        if (len(data) != _HEADER.size + payload or flags >> 6
                or frame_error(arbitration_id, extended, remote, error, fd, brs, esi, length) is not None):
            self.malformed += 1
            return None
        return can.Message(timestamp=time.time(), arbitration_id=arbitration_id, is_extended_id=extended,
                           is_remote_frame=remote, is_error_frame=error, channel=self.channel, dlc=length,
                           data=None if remote else data[_HEADER.size:], is_fd=fd, bitrate_switch=brs,
                           error_state_indicator=esi, check=False)

    def _wait(self, event: int, deadline: float | None) -> bool:
        """Wait until the socket is ready for ``event`` (_READ or _WRITE) or the deadline passed (False).

        select() where it can (microsecond timeouts: a 1 kHz loop waits fractions of a millisecond); poll()
        for a descriptor beyond select's FD_SETSIZE (millisecond timeouts, rounded up).
        """
        sock = self._socket()
        wait = None if deadline is None else max(0.0, deadline - time.perf_counter())
        try:
            if sock.fileno() < _FD_SETSIZE:
                ready = select.select(*(((sock,), ()) if event == _READ else ((), (sock,))), (), wait)
                return bool(ready[0] or ready[1])
            poller = select.poll()
            poller.register(sock, event)
            return bool(poller.poll(-1 if wait is None else math.ceil(wait * 1e3)))
        except OSError as exc:
            raise can.CanOperationError(f"hostcan {self.channel}: wait failed: {exc}") from exc

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        sock = self._socket()
        deadline = None if timeout is None else time.perf_counter() + timeout
        while True:
            try:
                # one byte more than a record can be: an oversized datagram shows as such
                data, (source, _) = sock.recvfrom(_RECORD_MAX + 1)
            except BlockingIOError:
                if deadline is not None and time.perf_counter() >= deadline:
                    return None, False
                if not self._wait(_READ, deadline):
                    return None, False
                continue
            except OSError as exc:
                raise can.CanOperationError(f"hostcan {self.channel}: receive failed: {exc}") from exc
            msg = self._decode(data, source)
            if msg is not None:
                return msg, False
            if deadline is not None and time.perf_counter() >= deadline:
                return None, False  # a stream of own or foreign datagrams does not stretch the timeout

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame to every other bus of the group.

        Parameters
        ----------
        msg : can.Message
            The frame; refused (``CanOperationError``) when it is not a valid CAN frame
            (:func:`frame_error`).
        timeout : float, optional
            How long a full socket buffer may block the send (s); None: as long as it takes.
        """
        sock = self._socket()
        length = msg.dlc if msg.is_remote_frame else len(msg.data)
        problem = frame_error(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
                              msg.is_fd, msg.bitrate_switch, msg.error_state_indicator, length)
        if problem is not None:
            raise can.CanOperationError(f"hostcan {self.channel}: {problem}")
        flags = (msg.is_extended_id * _EXTENDED | msg.is_remote_frame * _REMOTE | msg.is_error_frame * _ERROR
                 | msg.is_fd * _FD | msg.bitrate_switch * _BRS | msg.error_state_indicator * _ESI)
        payload = b"" if msg.is_remote_frame else bytes(msg.data)
        record = _HEADER.pack(_MAGIC, self._tag, msg.arbitration_id, flags, length) + payload
        deadline = None if timeout is None else time.perf_counter() + timeout
        while True:
            try:
                sock.sendto(record, self._dest)
                return
            except BlockingIOError:
                if not self._wait(_WRITE, deadline):
                    raise can.CanOperationError(
                        f"hostcan {self.channel}: socket buffer full for {timeout} s") from None
            except OSError as exc:
                raise can.CanOperationError(f"hostcan {self.channel}: send failed: {exc}") from exc

    def fileno(self) -> int:
        """The socket's file descriptor (python-can's Notifier can wait on it); -1 once shut down."""
        return self._sock.fileno() if self._sock is not None else -1

    def shutdown(self) -> None:
        """Close the socket (a second call does nothing)."""
        super().shutdown()
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        return [{"interface": "hostcan", "channel": DEFAULT_GROUP}]
