"""``inproc``: a python-can bus between the threads of one process, lean enough for a 1 kHz loop.

What it is for: the one-process CAN loop (``dsptwin hil`` without vcan0), whose two nodes exchange four
frames per period. python-can's ``virtual`` bus, the stock bus for that, hands each receiver a
``copy.deepcopy`` of the frame through a ``queue.Queue``: about 40 % of a lockstep loop tick on the build
host (``benchmarks/realtime_pacing.py --bus-study`` measures the two side by side). An ``inproc`` bus gives each
receiver a new ``can.Message`` built from the sent one's fields (its own copy of the data, so a sender may
reuse its frame object, as :class:`hil.protocol.FrameCodec` does), through a ``collections.deque``; a
receiver that waits sleeps on an event that the sender sets only when someone waits.

Semantics, as python-can's ``virtual`` bus and SocketCAN's defaults:

- every bus on one channel (any hashable name, e.g. ``"dsptwin"``) hears every other bus's frames, in
  the order they were sent; buses on other channels never do;
- a bus does not receive its own frames unless ``receive_own_messages=True``;
- a received frame is stamped with the wall clock at send (``time.time()``), its ``channel`` and ``is_rx``;
- a frame that cannot be a CAN frame is refused on send (:func:`hil.hostcan.frame_error`, python-can's own
  ``Message`` checks; ``virtual`` passes anything); the others are delivered as sent: no bit timing, no loss;
- :meth:`InProcessBus.recv` may be called from any thread, one receiving thread per bus (as a socket);
  a blocking ``recv`` returns when a frame arrives, the timeout ends or the bus is shut down.

It is registered as a python-can interface (entry point ``can.interface``: ``inproc``), so any python-can
code in the process can join a run: ``can.Bus(interface="inproc", channel="dsptwin")``.
"""

from __future__ import annotations

import collections
import threading
import time

import can
from can.typechecking import AutoDetectedConfig, CanFilters

from hil.hostcan import frame_error

__all__ = ["DEFAULT_CHANNEL", "InProcessBus"]

DEFAULT_CHANNEL = "dsptwin"
"""Default channel name (the twin's one-process loop uses it; python-can's ``virtual`` default is 0)."""


class _Channel:
    """The buses of one channel; the tuple is replaced, never changed, so a sender iterates it unlocked."""

    __slots__ = ("buses",)

    def __init__(self) -> None:
        self.buses: tuple[InProcessBus, ...] = ()


_CHANNELS: dict[object, _Channel] = {}
_CHANNELS_LOCK = threading.Lock()


class InProcessBus(can.BusABC):
    """A python-can bus to the other ``inproc`` buses of its channel in this process.

    Parameters
    ----------
    channel : hashable
        The channel's name; buses of one channel hear each other (default :data:`DEFAULT_CHANNEL`).
    receive_own_messages : bool
        Also receive this bus's own frames (default False).
    can_filters : list of dict, optional
        python-can receive filters (applied by ``BusABC.recv``).
    **kwargs
        Accepted and ignored (python-can's common bus options, e.g. ``bitrate``).
    """

    def __init__(self, channel: object = DEFAULT_CHANNEL, receive_own_messages: bool = False,
                 can_filters: CanFilters | None = None, **kwargs: object) -> None:
        try:
            hash(channel)
        except TypeError as exc:
            raise can.CanInitializationError(f"channel = {channel!r}: must be hashable (a name)") from exc
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel = channel
        self.channel_info = f"inproc channel {channel!r}"
        self.receive_own_messages = bool(receive_own_messages)
        self._queue: collections.deque[can.Message] = collections.deque()
        self._wake = threading.Event()
        self._waiting = False  # True while recv sleeps: only then does a sender set the event
        self._open = True
        with _CHANNELS_LOCK:
            self._channel = _CHANNELS.setdefault(channel, _Channel())
            self._channel.buses = (*self._channel.buses, self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver a copy of ``msg`` to every other bus of the channel (and to this one if it receives
        its own frames).

        Raises
        ------
        can.CanOperationError
            After :meth:`shutdown`, or for a frame that cannot be a CAN frame (nothing is delivered).
        """
        if not self._open:
            raise self._closed()
        data = msg.data
        problem = frame_error(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
                              msg.is_fd, msg.bitrate_switch, msg.error_state_indicator,
                              msg.dlc if msg.is_remote_frame else len(data))
        if problem is not None:
            raise can.CanOperationError(f"inproc {self.channel}: {problem}")
        now = time.time()
        for bus in self._channel.buses:
            if bus is self and not self.receive_own_messages:
                continue
            # The fields, not a deepcopy: a Message holds nothing else that a receiver could share.
            copy = can.Message(timestamp=now, arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame, channel=self.channel, dlc=msg.dlc,
                               data=bytearray(data), is_fd=msg.is_fd, is_rx=bus is not self,
                               bitrate_switch=msg.bitrate_switch,
                               error_state_indicator=msg.error_state_indicator, check=False)
            bus._queue.append(copy)
            if bus._waiting:  # read after the append: a receiver that went to sleep first is woken
                bus._wake.set()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        queue = self._queue
        if queue:
            return queue.popleft(), False
        if not self._open:
            raise self._closed()
        if timeout is not None and timeout <= 0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            self._wake.clear()
            self._waiting = True  # set before the queue is looked at again: no frame slips between
            try:
                if queue:
                    return queue.popleft(), False
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return None, False
                self._wake.wait(remaining)
            finally:
                self._waiting = False
            if queue:
                return queue.popleft(), False
            if not self._open:
                raise self._closed()

    def _closed(self) -> can.CanOperationError:
        return can.CanOperationError(f"inproc {self.channel}: the bus is shut down")

    def shutdown(self) -> None:
        """Leave the channel; a ``recv`` waiting in another thread returns with an error."""
        if self._open:
            self._open = False
            with _CHANNELS_LOCK:
                self._channel.buses = tuple(b for b in self._channel.buses if b is not self)
                if not self._channel.buses and _CHANNELS.get(self.channel) is self._channel:
                    del _CHANNELS[self.channel]
            self._wake.set()
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        """The channels in use in this process, and the default one."""
        with _CHANNELS_LOCK:
            names = list(dict.fromkeys([*_CHANNELS, DEFAULT_CHANNEL]))
        return [{"interface": "inproc", "channel": name} for name in names]
