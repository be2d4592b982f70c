"""Opening a python-can bus from ``--interface auto|socketcan|inproc|hostcan|<any python-can interface>``.

``auto`` picks SocketCAN on ``vcan0`` when that interface exists and is up, else the twin's in-process bus
``inproc`` (:mod:`hil.inproc`: python-can's ``virtual`` bus without its deep copy per frame). Both in-process
buses (:data:`IN_PROCESS_INTERFACES`) connect only buses of the same process: :func:`check_cross_process`
refuses them for a run with one node per process.

Every problem of opening a bus is a :class:`BusError` (a ValueError, so the CLI prints it as one line and
exits 2) that says what to do: an unknown interface (with the nearest name), a missing Python package of an
optional python-can interface (:data:`EXTRA_PACKAGES`) or a vendor driver library
(:data:`DRIVER_LIBRARIES`), a kernel without SocketCAN, a SocketCAN interface that is missing or down.
python-can reports these in many shapes (``CanInterfaceNotImplementedError``, ``ImportError``, ``OSError``
with or without an errno, even ``NameError`` from the Kvaser backend without CANlib, plus warnings logged
while the backend is imported); :func:`open_bus` turns each into one line, with the backend's own warnings
folded in.
"""

from __future__ import annotations

import contextlib
import errno
import importlib.metadata
import logging
import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from types import MappingProxyType

import can

from hil.hostcan import DEFAULT_GROUP as HOSTCAN_GROUP
from hil.hostcan import HostCanBus
from hil.inproc import DEFAULT_CHANNEL as INPROC_CHANNEL
from hil.inproc import InProcessBus
from hil.names import did_you_mean

__all__ = ["BusError", "EXTRA_PACKAGES", "DRIVER_LIBRARIES", "IN_PROCESS_INTERFACES", "ONE_PROCESS_DEFAULT",
           "TWIN_INTERFACES", "UDP_MULTICAST_HOP_LIMIT", "VCAN", "VIRTUAL_CHANNEL", "check_cross_process",
           "install_hint", "link_up", "open_bus", "resolve"]

VIRTUAL_CHANNEL = INPROC_CHANNEL
#: udp_multicast's IP hop limit (TTL): 0 keeps every frame on this host (ip(7): "0 means restricted to the
#: same host"; IPv6 likewise, RFC 3493), where python-can's 1 sends it to the local network; the nodes of a
#: twin run on one machine. Pass ``hop_limit`` to :func:`open_bus` to span hosts.
UDP_MULTICAST_HOP_LIMIT = 0
VCAN = "vcan0"
SYSFS_NET = Path("/sys/class/net")  # where link_up looks for network interfaces

# The python-can interfaces that need a Python package python-can does not install (python-can 4.6's own
# extras: serial, seeedstudio, neovi, canalystii, cantact, gs-usb, nixnet, multicast, pywin32). pip names.
EXTRA_PACKAGES: dict[str, tuple[str, ...]] = {
    "udp_multicast": ("msgpack",),
    "serial": ("pyserial",),
    "slcan": ("pyserial",),
    "robotell": ("pyserial",),
    "seeedstudio": ("pyserial",),
    "neovi": ("python-ics", "filelock"),
    "canalystii": ("canalystii",),
    "cantact": ("cantact",),
    "gs_usb": ("gs-usb",),
    "nixnet": ("nixnet",),
    "usb2can": ("pywin32",),
}

# The python-can interfaces that wrap a vendor's native driver library (no pip package provides it).
DRIVER_LIBRARIES: dict[str, str] = {
    "kvaser": "Kvaser CANlib",
    "pcan": "PEAK PCAN-Basic (libpcanbasic on Linux, PCANBasic.dll on Windows)",
    "vector": "Vector XL Driver Library (Windows only)",
    "ixxat": "IXXAT VCI driver",
    "nican": "NI-CAN driver (Windows only)",
    "nixnet": "NI-XNET driver (Windows only)",
    "iscan": "IS-CAN driver (iscandrv)",
    "systec": "SYS TEC USB-CANmodul driver (Windows only)",
    "neousys": "Neousys WDT_DIO driver",
    "etas": "ETAS BOA (Windows only)",
    "usb2can": "8devices USB2CAN driver (Windows only)",
}

IN_PROCESS_INTERFACES = frozenset({"inproc", "virtual"})  # buses that only reach buses of the same process
TWIN_INTERFACES: Mapping[str, type[can.BusABC]] = MappingProxyType({"hostcan": HostCanBus,
                                                                    "inproc": InProcessBus})
"""The twin's own python-can buses, opened directly (also before their entry points are installed)."""
ONE_PROCESS_DEFAULT = "inproc"
"""What ``auto`` picks without vcan0: the twin's in-process bus."""

_CROSS_PROCESS_ADVICE = (
    "--interface socketcan --channel vcan0 (scripts/setup_vcan.sh brings vcan0 up, on a kernel with vcan) "
    "or --interface hostcan (several processes of this host, any kernel)")


class BusError(ValueError):
    """A CAN bus that cannot be opened or used as asked; the message is one line and says what to do."""


def link_up(name: str = VCAN, sysfs: Path | None = None) -> bool:
    """True when network interface ``name`` exists and is up (``operstate`` up/unknown, or IFF_UP set).

    vcan devices report ``operstate`` ``unknown`` when up, so the ``flags`` IFF_UP bit decides. ``sysfs``
    defaults to :data:`SYSFS_NET`.
    """
    d = (SYSFS_NET if sysfs is None else sysfs) / name
    try:
        flags = int((d / "flags").read_text().strip(), 16)
    except (OSError, ValueError):
        return False
    return bool(flags & 0x1)


def _default_channel(interface: str) -> str | None:
    if interface == "udp_multicast":  # python-can's IPv4 group (its default is IPv6, absent on some hosts)
        from can.interfaces.udp_multicast import UdpMulticastBus

        return UdpMulticastBus.DEFAULT_GROUP_IPv4
    if interface == "hostcan":
        return HOSTCAN_GROUP
    return {"socketcan": VCAN, "virtual": VIRTUAL_CHANNEL, "inproc": INPROC_CHANNEL}.get(interface)


def resolve(interface: str = "auto", channel: str | None = None) -> tuple[str, str]:
    """The concrete ``(interface, channel)`` for a CLI choice.

    Parameters
    ----------
    interface : str
        ``auto``, ``socketcan``, ``inproc``, ``hostcan``, ``virtual`` or any name in
        ``can.interfaces.VALID_INTERFACES``.
    channel : str, optional
        Channel; defaults: ``vcan0`` for socketcan, ``dsptwin`` for inproc and virtual, the twin's group for
        hostcan, python-can's IPv4 group for udp_multicast.

    Raises
    ------
    BusError
        For an unknown interface (naming the nearest one and the allowed ones) or a missing channel.
    """
    if interface == "auto":
        if channel is None and link_up(VCAN):
            return "socketcan", VCAN
        if channel is not None and link_up(channel):
            return "socketcan", channel
        return ONE_PROCESS_DEFAULT, channel or INPROC_CHANNEL
    known = can.interfaces.VALID_INTERFACES | set(TWIN_INTERFACES)  # the twin's own, even before their entry
    valid = sorted(known)                                            # points are (an older editable install)
    if interface not in known:
        raise BusError(f"interface = {interface!r} is not a python-can interface"
                       f"{did_you_mean(interface, ['auto', *valid])}; allowed are 'auto' or one of {valid}")
    if channel is None:
        channel = _default_channel(interface)
        if channel is None:
            raise BusError(f"channel = None: interface {interface!r} needs an explicit --channel "
                           f"(the adapter's name, e.g. PCAN_USBBUS1 for pcan, 0 for kvaser, /dev/ttyACM0 "
                           f"for slcan)")
    return interface, channel


def check_cross_process(interface: str = "auto", channel: str | None = None) -> tuple[str, str]:
    """:func:`resolve`, refusing a bus that cannot reach another process (for one node per process).

    Raises
    ------
    BusError
        When the interface (given, or picked by ``auto``) is an in-process bus (``inproc``, ``virtual``),
        naming the interfaces that cross processes.
    """
    iface, chan = resolve(interface, channel)
    if iface in IN_PROCESS_INTERFACES:
        what = "the twin's in-process bus" if iface == "inproc" else "python-can's virtual bus"
        how = (f"found no {channel or VCAN} that is up and fell back to {what}" if interface == "auto"
               else f"is {what}")
        raise BusError(f"interface {interface!r} {how}, which only connects buses of one process: a node "
                       f"in another process would never hear this one. For one node per process use "
                       f"{_CROSS_PROCESS_ADVICE}; or run both nodes in one process with 'dsptwin hil'")
    return iface, chan


def _requirement_name(text: str) -> str:
    m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", text)
    return re.sub(r"[-_.]+", "-", m.group(1)).lower() if m else ""


def _extra_packages(extra: str = "can") -> set[str]:
    """The normalised names the installed dsptwin declares under ``extra`` (empty if none)."""
    try:
        requires = importlib.metadata.requires("dsptwin") or []
    except importlib.metadata.PackageNotFoundError:
        return set()
    marker = re.compile(r"""extra\s*==\s*["']""" + re.escape(extra) + r"""["']""")
    return {_requirement_name(r) for r in requires if marker.search(r)}


def install_hint(interface: str) -> str:
    """What to install for ``interface`` (``""`` when nothing is known).

    Its Python packages (:data:`EXTRA_PACKAGES`; through dsptwin's ``can`` extra when the installed dsptwin
    declares them there) and its vendor driver library (:data:`DRIVER_LIBRARIES`).
    """
    parts = []
    packages = EXTRA_PACKAGES.get(interface, ())
    if packages:
        plain = "pip install " + " ".join(packages)
        if {_requirement_name(p) for p in packages} <= _extra_packages("can"):
            parts.append(f"pip install 'dsptwin[can]' (or: {plain})")
        else:
            parts.append(plain)
    if interface in DRIVER_LIBRARIES:
        parts.append(f"install the vendor's {DRIVER_LIBRARIES[interface]}")
    return ", and ".join(parts)


class _Notes(logging.Handler):
    """Collects the warnings python-can logs while a backend is imported and opened."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


def _handled_elsewhere(logger: logging.Logger, mine: logging.Handler) -> bool:
    """True when a handler other than ``mine`` sees what ``logger`` logs (as :meth:`Logger.callHandlers`)."""
    c: logging.Logger | None = logger
    while c is not None:
        if any(h is not mine for h in c.handlers):
            return True
        c = c.parent if c.propagate else None
    return False


@contextlib.contextmanager
def _backend_notes() -> Iterator[list[logging.LogRecord]]:
    """Collect python-can's warnings during an open, and keep them off stderr's last-resort handler.

    Where logging is configured, its handlers see the warnings as usual. Where it is not (the CLI), python's
    last resort would print each as an extra stderr line: after a failure they are folded into the error
    instead; after a success they are printed as python-can would have printed them.
    """
    logger, notes = logging.getLogger("can"), _Notes()
    logger.addHandler(notes)
    ok = False
    try:
        yield notes.records
        ok = True
    finally:
        logger.removeHandler(notes)
        last = logging.lastResort
        if ok and last is not None:
            for r in notes.records:
                if r.levelno >= last.level and not _handled_elsewhere(logging.getLogger(r.name), notes):
                    last.handle(r)


def _unavailable(iface: str, exc: BaseException, notes: list[str]) -> str:
    reason = str(exc)
    if isinstance(exc, NameError) or not reason:  # kvaser without CANlib: the log says, the NameError doesn't
        reason = "; ".join(notes) or f"{type(exc).__name__}: {exc}"
    todo = install_hint(iface) or "see python-can's page on this interface for what it needs"
    if iface == "udp_multicast":
        other = ("or use --interface hostcan (this host, no package needed) or, on a kernel with vcan, "
                 "--interface socketcan --channel vcan0 (scripts/setup_vcan.sh)")
    else:
        other = "to simulate without an adapter use --interface inproc (one process) or hostcan " \
                "(several processes of this host)"
    return f"interface {iface!r} is not available here ({reason}): {todo}; {other}"


def _no_socketcan(exc: OSError) -> str:
    return (f"interface 'socketcan': this kernel has no SocketCAN ({exc}): use --interface inproc for one "
            f"process (dsptwin hil) or --interface hostcan for several processes (dsptwin hil-node); "
            f"on a machine whose kernel has vcan, scripts/setup_vcan.sh brings vcan0 up")


def _bring_up(chan: str) -> str:
    if chan.startswith("vcan"):
        return (f"scripts/setup_vcan.sh {chan} creates and brings it up (or: sudo modprobe vcan; "
                f"sudo ip link add dev {chan} type vcan; sudo ip link set up {chan})")
    return f"plug in the adapter, then: sudo ip link set {chan} up type can bitrate <bit/s>"


def _os_problem(iface: str, chan: str, exc: OSError, notes: list[str]) -> str:
    if iface == "socketcan":
        if exc.errno == errno.EAFNOSUPPORT:
            return _no_socketcan(exc)
        if exc.errno == errno.ENODEV:
            return f"interface 'socketcan': there is no network interface {chan!r} ({exc}): {_bring_up(chan)}"
        if exc.errno == errno.ENETDOWN:
            return f"interface 'socketcan': {chan!r} is down ({exc}): sudo ip link set up {chan}"
        if exc.errno in (errno.EPERM, errno.EACCES):
            return f"interface 'socketcan': no permission to open {chan!r} ({exc}): run with CAP_NET_RAW"
    elif exc.errno is None and iface in DRIVER_LIBRARIES:  # pcan: OSError("pcanbasic library not found.")
        return _unavailable(iface, exc, notes)
    return f"interface {iface!r} channel {chan!r} could not be opened: {exc}"


def open_bus(interface: str = "auto", channel: str | None = None, bitrate: int = 1_000_000,
             **kwargs: object) -> can.BusABC:
    """Open a bus (classic CAN, own frames not received back).

    Parameters
    ----------
    interface, channel : str
        See :func:`resolve`.
    bitrate : int
        Bit rate for real adapters (not passed to vcan, inproc, virtual, hostcan, udp_multicast), 10 kbit/s ..
        1 Mbit/s.
    **kwargs
        Passed to ``can.Bus`` (e.g. adapter options); udp_multicast's ``hop_limit`` defaults to
        :data:`UDP_MULTICAST_HOP_LIMIT` (0: the frames stay on this host).

    Raises
    ------
    BusError
        One line saying what to do, for: a bit rate out of range; an unknown interface or a missing channel
        (:func:`resolve`); an interface whose Python package or driver library is missing; a kernel without
        SocketCAN; a SocketCAN interface that does not exist or is down; any other failure to open (python-
        can's message, naming the interface and channel).
    """
    if not 10_000 <= int(bitrate) <= 1_000_000:
        raise BusError(f"bitrate = {bitrate!r}: classic CAN allows 10000 .. 1000000 bit/s")
    iface, chan = resolve(interface, channel)
    if iface == "socketcan" and (SYSFS_NET / chan).exists() and not link_up(chan):
        raise BusError(f"interface 'socketcan': {chan!r} exists but is down: sudo ip link set up {chan}")
    if iface in ("socketcan", "virtual", *TWIN_INTERFACES):
        kwargs = {"receive_own_messages": False, **kwargs}
    elif iface == "udp_multicast":
        kwargs = {"hop_limit": UDP_MULTICAST_HOP_LIMIT, **kwargs}
    else:
        kwargs = {"bitrate": int(bitrate), **kwargs}
    records: list[logging.LogRecord] = []
    try:
        with _backend_notes() as records:
            if iface in TWIN_INTERFACES:
                return TWIN_INTERFACES[iface](chan, **kwargs)
            return can.Bus(interface=iface, channel=chan, **kwargs)
    except (ImportError, NotImplementedError, NameError) as exc:  # CanInterfaceNotImplementedError included
        raise BusError(_unavailable(iface, exc, [r.getMessage() for r in records])) from exc
    except OSError as exc:  # TimeoutError (socketcand) included
        raise BusError(_os_problem(iface, chan, exc, [r.getMessage() for r in records])) from exc
    except (can.CanError, ValueError) as exc:
        raise BusError(f"interface {iface!r} channel {chan!r} could not be opened: {exc}") from exc
