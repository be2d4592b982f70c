"""Opening a python-can bus from ``--interface auto|socketcan|virtual|<any python-can interface>``.

``auto`` picks SocketCAN on ``vcan0`` when that interface exists and is up, else python-can's in-process
``virtual`` bus (which connects only buses of the same process).
"""

from __future__ import annotations

from pathlib import Path

import can

VIRTUAL_CHANNEL = "dsptwin"
VCAN = "vcan0"


def link_up(name: str = VCAN, sysfs: Path = Path("/sys/class/net")) -> bool:
    """True when network interface ``name`` exists and is up (``operstate`` up/unknown, or IFF_UP set).

    vcan devices report ``operstate`` ``unknown`` when up, so the ``flags`` IFF_UP bit decides.
    """
    d = sysfs / name
    try:
        flags = int((d / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)


def resolve(interface: str = "auto", channel: str | None = None) -> tuple[str, str]:
    """The concrete ``(interface, channel)`` for a CLI choice.

    Parameters
    ----------
    interface : str
        ``auto``, ``socketcan``, ``virtual`` or any name in ``can.interfaces.VALID_INTERFACES``.
    channel : str, optional
        Channel; defaults: ``vcan0`` for socketcan, ``dsptwin`` for virtual.
    """
    if interface == "auto":
        if channel is None and link_up(VCAN):
            return "socketcan", VCAN
        if channel is not None and link_up(channel):
            return "socketcan", channel
        return "virtual", channel or VIRTUAL_CHANNEL
    if interface not in can.interfaces.VALID_INTERFACES:
        raise ValueError(f"interface = {interface!r}: allowed are 'auto' or one of "
                         f"{sorted(can.interfaces.VALID_INTERFACES)}")
    if channel is None:
        channel = {"socketcan": VCAN, "virtual": VIRTUAL_CHANNEL}.get(interface)
        if channel is None:
            raise ValueError(f"channel = None: interface {interface!r} needs an explicit --channel")
    return interface, channel


def open_bus(interface: str = "auto", channel: str | None = None, bitrate: int = 1_000_000,
             **kwargs: object) -> can.BusABC:
    """Open a bus (classic CAN, own frames not received back).

    Parameters
    ----------
    interface, channel : str
        See :func:`resolve`.
    bitrate : int
        Bit rate for real adapters (ignored by vcan and virtual), 10 kbit/s .. 1 Mbit/s.
    **kwargs
        Passed to ``can.Bus`` (e.g. adapter options).
    """
    if not 10_000 <= int(bitrate) <= 1_000_000:
        raise ValueError(f"bitrate = {bitrate!r}: classic CAN allows 10000 .. 1000000 bit/s")
    iface, chan = resolve(interface, channel)
    if iface in ("socketcan", "virtual"):
        return can.Bus(interface=iface, channel=chan, receive_own_messages=False, **kwargs)
    return can.Bus(interface=iface, channel=chan, bitrate=int(bitrate), **kwargs)
