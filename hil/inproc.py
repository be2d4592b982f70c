"""``inproc``: a python-can bus between the threads of one process, lean enough for a 1 kHz loop.

What it is for: the one-process CAN loop (``dsptwin hil`` without vcan0), whose nodes exchange four frames
per period. python-can's ``virtual`` bus, the stock bus for that, hands each receiver a ``copy.deepcopy`` of
the frame through a ``queue.Queue`` (a lock and a condition per frame); an ``inproc`` bus gives each
receiver a new ``can.Message`` built from the sent one's fields (its own copy of the data, so a sender may
reuse its frame object, as :class:`hil.protocol.FrameCodec` does) through a ``collections.deque``, and
takes a lock only for a receiver that has to wait. ``benchmarks/realtime_pacing.py --bus-study`` measures
the two on the loop.

Semantics, as python-can's ``virtual`` bus and SocketCAN's defaults:

- every bus on one channel (any hashable name; the twin's is ``"dsptwin"``) hears every other bus's frames,
  in the order they were sent; buses on other channels never do;
- a bus does not receive its own frames unless ``receive_own_messages=True`` (then with ``is_rx`` False);
- a received frame is stamped with the wall clock at send (``time.time()``; the sender's stamp with
  ``preserve_timestamps=True``) and its ``channel``;
- a frame that cannot be a CAN frame is refused on send (:func:`hil.canframe.frame_error`, python-can's own
  ``Message`` checks; ``virtual`` passes anything); a data frame's DLC is its data length, as on the wire;
- a receiver's queue holds at most ``rx_queue_size`` frames (0: no limit); a send that finds a queue full
  delivers to the others and raises (``virtual`` would block the sender instead);
- :meth:`InProcessBus.recv` may be called from any thread, also from several at once; a blocking ``recv``
  returns when a frame arrives, the timeout ends or the bus is shut down (then it raises, as every call
  after :meth:`InProcessBus.shutdown` does); filters are applied to the queued frames, so a frame that
  does not match never hides one behind it that does.

It is registered as a python-can interface (entry point ``can.interface``: ``inproc``), so any python-can
code in the process can join a run: ``can.Bus(interface="inproc", channel="dsptwin")``.
"""

from __future__ import annotations

import collections
import threading
import time

import can
from can.typechecking import AutoDetectedConfig, CanFilters

from hil.canframe import frame_error

__all__ = ["DEFAULT_CHANNEL", "InProcessBus"]

DEFAULT_CHANNEL = "dsptwin"
"""Default channel name (the twin's one-process loop uses it)."""


class _Endpoint:
    """The receiving side of one bus: what the channel holds (not the bus, which stays collectable)."""

    __slots__ = ("queue", "waiters", "ready", "limit")

    def __init__(self, limit: int) -> None:
        self.queue: collections.deque[can.Message] = collections.deque()
        self.waiters = 0  # receivers asleep on ``ready``; a sender takes the lock only when there are some
        self.ready = threading.Condition(threading.Lock())
        self.limit = limit


class _Channel:
    """The endpoints of one channel; the tuple is replaced, never changed: a sender iterates it unlocked."""

    __slots__ = ("endpoints",)

    def __init__(self) -> None:
        self.endpoints: tuple[_Endpoint, ...] = ()


_CHANNELS: dict[object, _Channel] = {}
_CHANNELS_LOCK = threading.Lock()

_FIELDS = frozenset(("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
                     "channel", "dlc", "data", "is_fd", "is_rx", "bitrate_switch", "error_state_indicator"))
# A copy sets these slots directly: Message.__init__ (its argument handling) was a third of a send's time,
# twice per frame in the one-process loop's tick. Only while they are all of a Message's fields (python-can
# 4.x); with any other slot the copy goes through __init__, which knows its defaults.
_SLOTS_ARE_FIELDS = set(getattr(can.Message, "__slots__", ())) - {"__weakref__"} == _FIELDS
_new_message = object.__new__


def _copy(msg: can.Message, stamp: float, channel: object, length: int, is_rx: bool) -> can.Message:
    """The frame a receiver gets: ``msg``'s fields with its own time stamp, channel and direction."""
    if not _SLOTS_ARE_FIELDS:
        return can.Message(
            timestamp=stamp, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
            is_remote_frame=msg.is_remote_frame, is_error_frame=msg.is_error_frame, channel=channel,
            dlc=length, data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=is_rx,
            bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator, check=False)
    copy = _new_message(can.Message)
    copy.timestamp = stamp
    copy.arbitration_id = msg.arbitration_id
    copy.is_extended_id = msg.is_extended_id
    copy.is_remote_frame = msg.is_remote_frame
    copy.is_error_frame = msg.is_error_frame
    copy.channel = channel
    copy.dlc = length
    copy.data = bytearray() if msg.is_remote_frame else bytearray(msg.data)  # as __init__: no remote data
    copy.is_fd = msg.is_fd
    copy.is_rx = is_rx
    copy.bitrate_switch = msg.bitrate_switch
    copy.error_state_indicator = msg.error_state_indicator
    return copy


class InProcessBus(can.BusABC):
    """A python-can bus to the other ``inproc`` buses of its channel in this process.

    Parameters
    ----------
    channel : hashable
        The channel's name; buses of one channel hear each other (default :data:`DEFAULT_CHANNEL`).
    can_filters : list of dict, optional
        python-can receive filters.
    receive_own_messages : bool
        Also receive this bus's own frames (default False).
    preserve_timestamps : bool
        Deliver the sender's ``timestamp`` instead of the time of the send (default False).
    rx_queue_size : int
        Frames this bus's queue holds at most, >= 0 (default 0: no limit).
    **kwargs
        Accepted and ignored, as python-can's software buses do (``bitrate``, ``fd``, ...).

    Raises
    ------
    can.CanInitializationError
        For a channel that is not hashable or a negative ``rx_queue_size``.
    """

    def __init__(self, channel: object = DEFAULT_CHANNEL, can_filters: CanFilters | None = None, *,
                 receive_own_messages: bool = False, preserve_timestamps: bool = False,
                 rx_queue_size: int = 0, **kwargs: object) -> None:
        self._open = False  # shutdown() is safe on a bus whose __init__ failed
        try:
            hash(channel)
        except TypeError as exc:
            raise can.CanInitializationError(f"channel = {channel!r}: must be hashable (a name)") from exc
        if isinstance(rx_queue_size, bool) or not (isinstance(rx_queue_size, int) and rx_queue_size >= 0):
            raise can.CanInitializationError(f"rx_queue_size = {rx_queue_size!r}: must be an integer >= 0 "
                                             "(0: no limit)")
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel = channel
        self.channel_info = f"inproc channel {channel!r}"
        self.receive_own_messages = bool(receive_own_messages)
        self.preserve_timestamps = bool(preserve_timestamps)
        self._rx = _Endpoint(rx_queue_size)
        with _CHANNELS_LOCK:
            self._channel = _CHANNELS.setdefault(channel, _Channel())
            self._channel.endpoints = (*self._channel.endpoints, self._rx)
        self._open = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver a copy of ``msg`` to every other bus of the channel (and to this one if it receives its
        own frames).

        Parameters
        ----------
        msg : can.Message
            The frame; the sender keeps it (each receiver gets a copy).
        timeout : float, optional
            Accepted for python-can's signature; a send never waits (a full queue raises instead).

        Raises
        ------
        can.CanOperationError
            After :meth:`shutdown`; for a frame that cannot be a CAN frame (delivered to nobody); when a
            receiver's queue was full (delivered to the others).
        """
        if not self._open:
            raise self._closed()
        data = msg.data
        remote = msg.is_remote_frame
        length = msg.dlc if remote else len(data)
        problem = frame_error(msg.arbitration_id, msg.is_extended_id, remote, msg.is_error_frame, msg.is_fd,
                              msg.bitrate_switch, msg.error_state_indicator, length)
        if problem is not None:
            raise can.CanOperationError(f"inproc {self.channel}: {problem}")
        stamp = msg.timestamp if self.preserve_timestamps else time.time()
        own, full = self._rx, 0
        for rx in self._channel.endpoints:
            if rx is own and not self.receive_own_messages:
                continue
            if rx.limit and len(rx.queue) >= rx.limit:
                full += 1
                continue
            # The fields, not a deepcopy: a Message holds nothing else that a receiver could share.
            rx.queue.append(_copy(msg, stamp, self.channel, length, rx is not own))
            if rx.waiters:  # read after the append: a receiver that counted itself in first is notified
                with rx.ready:
                    rx.ready.notify_all()
        if full:
            raise can.CanOperationError(f"inproc {self.channel}: {full} receiver queue(s) full "
                                        f"(rx_queue_size), the frame was not delivered to them")

    def _take(self) -> can.Message | None:
        """The next queued frame that passes the filters, or None (frames that do not are dropped)."""
        queue = self._rx.queue
        while True:
            try:
                msg = queue.popleft()
            except IndexError:  # empty, or another receiving thread took the last frame
                return None
            if self._filters is None or self._matches_filters(msg):
                return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._open:
            raise self._closed()
        msg = self._take()
        if msg is not None or (timeout is not None and timeout <= 0):
            return msg, True
        deadline = None if timeout is None else time.monotonic() + timeout
        rx = self._rx
        with rx.ready:
            rx.waiters += 1  # under the lock: a sender that sees it notifies only once this thread waits
            try:
                while True:
                    if not self._open:
                        raise self._closed()
                    msg = self._take()
                    if msg is not None:
                        return msg, True
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        return None, True
                    rx.ready.wait(remaining)
            finally:
                rx.waiters -= 1

    def _closed(self) -> can.CanOperationError:
        return can.CanOperationError(f"inproc {self.channel}: the bus is shut down")

    def shutdown(self) -> None:
        """Leave the channel, drop the queued frames; a ``recv`` waiting in another thread raises."""
        if self._open:
            self._open = False
            rx = self._rx
            with _CHANNELS_LOCK:
                self._channel.endpoints = tuple(e for e in self._channel.endpoints if e is not rx)
                if not self._channel.endpoints and _CHANNELS.get(self.channel) is self._channel:
                    del _CHANNELS[self.channel]
            with rx.ready:
                rx.queue.clear()
                rx.ready.notify_all()
        super().shutdown()

    @staticmethod
    def _detect_available_configs() -> list[AutoDetectedConfig]:
        """The channels in use in this process, and the default one."""
        with _CHANNELS_LOCK:
            names = list(dict.fromkeys([*_CHANNELS, DEFAULT_CHANNEL]))
        return [{"interface": "inproc", "channel": name} for name in names]
