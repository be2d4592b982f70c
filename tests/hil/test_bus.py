"""Opening a bus: every problem is one BusError line that says what to do (no CAN hardware needed)."""

from __future__ import annotations

import errno
import importlib.metadata
import importlib.util
import logging
import os
import re
import socket
import time
import tomllib
from pathlib import Path

import can
import pytest

from hil import bus
from hil.bus import UDP_MULTICAST_HOP_LIMIT, BusError, check_cross_process, install_hint, open_bus, resolve
from hil.inproc import InProcessBus

ROOT = Path(__file__).resolve().parents[2]
NO_SOCKETCAN = ("interface 'socketcan': this kernel has no SocketCAN ([Errno 97] Address family not "
                "supported by protocol): use --interface inproc for one process (dsptwin hil) or "
                "--interface hostcan for several processes (dsptwin hil-node); on a machine whose "
                "kernel has vcan, scripts/setup_vcan.sh brings vcan0 up")
SIMULATE = ("to simulate without an adapter use --interface inproc (one process) or hostcan "
            "(several processes of this host)")


def _kernel_has_socketcan() -> bool:
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except (OSError, AttributeError):
        return False
    return True


@pytest.fixture
def sysfs(tmp_path, monkeypatch):
    """An empty /sys/class/net; ``sysfs(name, flags)`` adds a network interface."""
    monkeypatch.setattr(bus, "SYSFS_NET", tmp_path)

    def add(name: str, flags: str) -> None:
        (tmp_path / name).mkdir()
        (tmp_path / name / "flags").write_text(flags + "\n")

    return add


def failing_bus(monkeypatch, exc: BaseException, log: tuple[str, str] | None = None) -> list[dict]:
    """Make ``can.Bus`` raise ``exc``, after logging ``log = (logger, message)`` as a backend does."""
    calls: list[dict] = []

    def fake(**kwargs):
        calls.append(kwargs)
        if log is not None:
            logging.getLogger(log[0]).warning(log[1])
        raise exc

    monkeypatch.setattr(can, "Bus", fake)
    return calls


def one_line_error(*args, **kwargs) -> str:
    with pytest.raises(BusError) as exc:
        open_bus(*args, **kwargs)
    assert isinstance(exc.value, ValueError)  # the CLI's handler: one line, exit 2
    text = str(exc.value)
    assert "\n" not in text
    return text


# ------------------------------------------------------------------------------------- SocketCAN, for real
@pytest.mark.skipif(_kernel_has_socketcan(), reason="this kernel has SocketCAN: errno 97 cannot happen")
def test_a_kernel_without_socketcan_for_real():
    assert one_line_error("socketcan", "vcan0") == NO_SOCKETCAN
    assert one_line_error("socketcan") == NO_SOCKETCAN  # vcan0 is the default channel


def test_a_kernel_without_socketcan_simulated(monkeypatch, sysfs):
    failing_bus(monkeypatch, OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"))
    assert one_line_error("socketcan", "vcan0") == NO_SOCKETCAN


def test_the_cli_prints_it_as_one_line_and_exits_2(monkeypatch, sysfs, capsys):
    from dsptwin.cli import main

    failing_bus(monkeypatch, OSError(errno.EAFNOSUPPORT, "Address family not supported by protocol"))
    assert main(["hil", "--interface", "socketcan", "--seconds", "0.01"]) == 2
    err = capsys.readouterr().err
    assert err == f"dsptwin hil: error: {NO_SOCKETCAN}\n"


def test_vcan0_missing(monkeypatch, sysfs):
    failing_bus(monkeypatch, OSError(errno.ENODEV, "No such device"))
    assert one_line_error("socketcan", "vcan0") == (
        "interface 'socketcan': there is no network interface 'vcan0' ([Errno 19] No such device): "
        "scripts/setup_vcan.sh vcan0 creates and brings it up (or: sudo modprobe vcan; sudo ip link add dev "
        "vcan0 type vcan; sudo ip link set up vcan0)")
    assert one_line_error("socketcan", "can0") == (
        "interface 'socketcan': there is no network interface 'can0' ([Errno 19] No such device): plug in "
        "the adapter, then: sudo ip link set can0 up type can bitrate <bit/s>")


def test_vcan0_down_is_refused_before_opening(monkeypatch, sysfs):
    calls = failing_bus(monkeypatch, AssertionError("not opened"))
    sysfs("vcan0", "0x80")  # exists, IFF_UP clear
    assert one_line_error("socketcan", "vcan0") == (
        "interface 'socketcan': 'vcan0' exists but is down: sudo ip link set up vcan0")
    assert calls == []
    failing_bus(monkeypatch, OSError(errno.ENETDOWN, "Network is down"))
    assert one_line_error("socketcan", "vcan1") == (
        "interface 'socketcan': 'vcan1' is down ([Errno 100] Network is down): sudo ip link set up vcan1")


def test_vcan0_up_is_opened_as_before(monkeypatch, sysfs):
    sysfs("vcan0", "0x1")
    opened = []
    monkeypatch.setattr(can, "Bus", lambda **kw: opened.append(kw) or "bus")
    assert open_bus("socketcan") == "bus"
    assert opened == [{"interface": "socketcan", "channel": "vcan0", "receive_own_messages": False}]
    assert open_bus("pcan", "PCAN_USBBUS1", 500_000) == "bus"
    assert opened[-1] == {"interface": "pcan", "channel": "PCAN_USBBUS1", "bitrate": 500_000}


def test_udp_multicast_stays_on_this_host_unless_told(monkeypatch):
    """Hop limit 0 (TTL 0: the frames never leave the machine) by default; a caller's hop_limit wins."""
    opened = []
    monkeypatch.setattr(can, "Bus", lambda **kw: opened.append(kw) or "bus")
    open_bus("udp_multicast")
    assert opened[-1]["hop_limit"] == UDP_MULTICAST_HOP_LIMIT == 0
    open_bus("udp_multicast", hop_limit=2)
    assert opened[-1]["hop_limit"] == 2


def test_udp_multicast_frames_reach_a_second_bus_on_this_host():
    """Two buses of this process over the loopback's multicast at hop limit 0 (nothing leaves the host).

    Another process of this host on the same group and port (a benchmark, a second test run) may send
    frames too: ``b`` waits for this frame, a payload of this process's own, and passes over the others.
    """
    payload = os.getpid().to_bytes(4, "little") + os.urandom(4)
    a, b = open_bus("udp_multicast"), open_bus("udp_multicast")
    got = None
    try:
        a.send(can.Message(arbitration_id=0x123, data=payload, is_extended_id=False))
        deadline = time.monotonic() + 2.0
        while got is None and (left := deadline - time.monotonic()) > 0:
            msg = b.recv(left)
            if msg is not None and msg.arbitration_id == 0x123 and bytes(msg.data) == payload:
                got = msg
    finally:
        a.shutdown()
        b.shutdown()
    assert got is not None, "the frame did not reach the second bus within 2 s"


# ----------------------------------------------------------------------------- missing packages and drivers
@pytest.mark.parametrize(
    "interface, channel, exc, log, message",
    [
        ("udp_multicast", None, can.CanInterfaceNotImplementedError("msgpack not installed"), None,
         "interface 'udp_multicast' is not available here (msgpack not installed): pip install msgpack; or "
         "use --interface hostcan (this host, no package needed) or, on a kernel with vcan, --interface "
         "socketcan --channel vcan0 (scripts/setup_vcan.sh)"),
        ("serial", "/dev/ttyUSB0", can.CanInterfaceNotImplementedError("the serial module is not installed"),
         ("can.serial", "You won't be able to use the serial can backend without the `pyserial` package"),
         f"interface 'serial' is not available here (the serial module is not installed): pip install "
         f"pyserial; {SIMULATE}"),
        ("neovi", "1", ImportError("Please install python-ics"), None,
         f"interface 'neovi' is not available here (Please install python-ics): pip install python-ics "
         f"filelock; {SIMULATE}"),
        ("kvaser", "0", NameError("name 'canGetNumberOfChannels' is not defined"),
         ("can.kvaser", "Kvaser canlib is unavailable."),
         f"interface 'kvaser' is not available here (Kvaser canlib is unavailable.): install the vendor's "
         f"Kvaser CANlib; {SIMULATE}"),
        ("pcan", "PCAN_USBBUS1", OSError("pcanbasic library not found."), None,
         f"interface 'pcan' is not available here (pcanbasic library not found.): install the vendor's PEAK "
         f"PCAN-Basic (libpcanbasic on Linux, PCANBasic.dll on Windows); {SIMULATE}"),
        ("gs_usb", "0", can.CanInterfaceNotImplementedError(
            "Cannot import module can.interfaces.gs_usb for CAN interface 'gs_usb': No module named 'usb'"),
         None, "interface 'gs_usb' is not available here (Cannot import module can.interfaces.gs_usb for CAN "
               f"interface 'gs_usb': No module named 'usb'): pip install gs-usb; {SIMULATE}"),
        ("canalystii", "0", can.CanInterfaceNotImplementedError("No module named 'canalystii'"), None,
         f"interface 'canalystii' is not available here (No module named 'canalystii'): pip install "
         f"canalystii; {SIMULATE}"),
    ],
)
def test_a_missing_package_or_driver_says_what_to_install(monkeypatch, interface, channel, exc, log,
                                                          message):
    monkeypatch.setattr(bus, "_extra_packages", lambda extra="can": set())  # dsptwin without a can extra
    failing_bus(monkeypatch, exc, log)
    assert one_line_error(interface, channel) == message


def test_the_can_extra_is_named_once_dsptwin_declares_it(monkeypatch):
    monkeypatch.setattr(bus, "_extra_packages", lambda extra="can": {"msgpack", "pyserial"})
    failing_bus(monkeypatch, can.CanInterfaceNotImplementedError("msgpack not installed"))
    assert one_line_error("udp_multicast").startswith(
        "interface 'udp_multicast' is not available here (msgpack not installed): pip install 'dsptwin[can]' "
        "(or: pip install msgpack); ")
    assert install_hint("slcan") == "pip install 'dsptwin[can]' (or: pip install pyserial)"
    assert install_hint("neovi") == "pip install python-ics filelock"  # not in the extra: named directly
    assert install_hint("kvaser") == "install the vendor's Kvaser CANlib"
    assert install_hint("virtual") == ""


def test_the_extra_is_read_from_the_installed_metadata(monkeypatch):
    requires = ['numpy>=1.26', 'msgpack>=1.0; extra == "can"', "pySerial>=3.5 ; extra == 'can'",
                'pytest>=8; extra == "test"']
    monkeypatch.setattr(importlib.metadata, "requires", lambda name: requires)
    assert bus._extra_packages("can") == {"msgpack", "pyserial"}

    def absent(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "requires", absent)
    assert bus._extra_packages("can") == set()


def test_other_failures_name_the_interface_and_channel(monkeypatch):
    failing_bus(monkeypatch, can.CanInitializationError("device busy"))
    assert one_line_error("pcan", "PCAN_USBBUS1") == (
        "interface 'pcan' channel 'PCAN_USBBUS1' could not be opened: device busy")
    failing_bus(monkeypatch, TimeoutError("connect_to_server: Failed to connect server for 10000 ms"))
    assert one_line_error("socketcand", "can0") == (
        "interface 'socketcand' channel 'can0' could not be opened: connect_to_server: Failed to connect "
        "server for 10000 ms")


_NOISY_BACKEND = """
import logging, sys
import can
from hil.bus import open_bus

def fake(**kwargs):
    logging.getLogger("can.pcan").warning("uptime library not available")
    if sys.argv[1] == "fail":
        raise OSError("pcanbasic library not found.")
    return "bus"

can.Bus = fake
try:
    print(open_bus("pcan", "PCAN_USBBUS1"))
except ValueError as exc:
    print(exc)
"""


@pytest.mark.parametrize("outcome", ["fail", "succeed"])
def test_backend_warnings_are_folded_into_a_failure_and_kept_after_a_success(outcome):
    """Without logging configured (the CLI), python-can's warnings would print as extra stderr lines."""
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _NOISY_BACKEND, outcome], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    if outcome == "fail":
        assert run.stdout.startswith("interface 'pcan' is not available here (pcanbasic library not found.)")
        assert run.stderr == ""  # one line in all: nothing else on stderr
    else:
        assert run.stdout == "bus\n"
        assert run.stderr == "uptime library not available\n"  # as python-can prints it without dsptwin


def test_backend_warnings_reach_configured_logging_once(monkeypatch, caplog):
    def noisy(**kwargs):
        logging.getLogger("can.pcan").warning("uptime library not available")
        return "bus"

    monkeypatch.setattr(can, "Bus", noisy)
    with caplog.at_level(logging.WARNING):
        assert open_bus("pcan", "PCAN_USBBUS1") == "bus"
    seen = [(r.name, r.getMessage()) for r in caplog.records]
    assert seen == [("can.pcan", "uptime library not available")]  # once: not re-logged after the open


def test_udp_multicast_without_msgpack_for_real(monkeypatch):
    """python-can's own check, with msgpack hidden from it (as on a machine without the can extra)."""
    import can.interfaces.udp_multicast.utils as udp_utils

    monkeypatch.setattr(udp_utils, "msgpack", None)
    monkeypatch.setattr(bus, "_extra_packages", lambda extra="can": set())
    assert one_line_error("udp_multicast").startswith(
        "interface 'udp_multicast' is not available here (msgpack not installed): pip install msgpack; ")


def test_slcan_without_pyserial_for_real(monkeypatch):
    """python-can's own check, with pyserial hidden from it."""
    import can.interfaces.slcan as slcan

    monkeypatch.setattr(slcan, "serial", None)
    monkeypatch.setattr(bus, "_extra_packages", lambda extra="can": set())
    assert re.fullmatch(r"interface 'slcan' is not available here \(The serial module is not installed\): "
                        r"pip install pyserial; " + re.escape(SIMULATE),
                        one_line_error("slcan", "/dev/ttyACM0"))


# ------------------------------------------------------------------------------------ resolve and arguments
def test_unknown_interface_names_the_nearest(sysfs):
    with pytest.raises(BusError) as exc:
        resolve("socketcna")
    assert str(exc.value).startswith("interface = 'socketcna' is not a python-can interface (did you mean "
                                     "'socketcan'?); allowed are 'auto' or one of ['canalystii', ")
    with pytest.raises(BusError, match=r"interface 'kvaser' needs an explicit --channel \(the adapter"):
        resolve("kvaser")
    with pytest.raises(BusError, match=r"bitrate = 5: classic CAN allows 10000 \.\. 1000000 bit/s"):
        open_bus("virtual", bitrate=5)


def test_default_channels(sysfs):
    from can.interfaces.udp_multicast import UdpMulticastBus

    assert resolve("socketcan") == ("socketcan", "vcan0")
    assert resolve("virtual") == ("virtual", "dsptwin")
    assert resolve("udp_multicast") == ("udp_multicast", UdpMulticastBus.DEFAULT_GROUP_IPv4)
    assert resolve("inproc") == ("inproc", "dsptwin")
    assert resolve("auto") == ("inproc", "dsptwin")  # no vcan0 in this sysfs: the twin's in-process bus
    bus = open_bus("auto")
    try:
        assert isinstance(bus, InProcessBus)
    finally:
        bus.shutdown()
    sysfs("vcan0", "0x1")
    assert resolve("auto") == ("socketcan", "vcan0")


# --------------------------------------------------------------------------------------- across processes
def test_the_in_process_buses_are_refused_for_one_node_per_process(sysfs):
    with pytest.raises(BusError) as exc:
        check_cross_process("virtual")
    assert str(exc.value) == (
        "interface 'virtual' is python-can's virtual bus, which only connects buses of one process: a node "
        "in another process would never hear this one. For one node per process use --interface socketcan "
        "--channel vcan0 (scripts/setup_vcan.sh brings vcan0 up, on a kernel with vcan) or --interface "
        "hostcan (several processes of this host, any kernel); or run both nodes in one process with "
        "'dsptwin hil'")
    with pytest.raises(BusError, match="^interface 'inproc' is the twin's in-process bus, which only conn"):
        check_cross_process("inproc")
    with pytest.raises(BusError) as exc:
        check_cross_process("auto")  # the README's two-process example on a machine without vcan0
    assert str(exc.value).startswith("interface 'auto' found no vcan0 that is up and fell back to "
                                     "the twin's in-process bus, which only connects buses of one process")


def test_interfaces_that_cross_processes_pass(sysfs):
    assert check_cross_process("udp_multicast", "239.0.0.1") == ("udp_multicast", "239.0.0.1")
    assert check_cross_process("socketcan") == ("socketcan", "vcan0")
    assert check_cross_process("pcan", "PCAN_USBBUS1") == ("pcan", "PCAN_USBBUS1")
    sysfs("vcan0", "0x1")
    assert check_cross_process("auto") == ("socketcan", "vcan0")


# ------------------------------------------------------------------------------------------- the tables
def test_the_tables_name_python_can_interfaces_and_its_own_extras():
    valid = can.interfaces.VALID_INTERFACES
    assert set(bus.EXTRA_PACKAGES) <= valid and set(bus.DRIVER_LIBRARIES) <= valid
    assert bus.IN_PROCESS_INTERFACES <= valid
    declared = {bus._requirement_name(r) for r in importlib.metadata.requires("python-can") or []}
    for interface, packages in bus.EXTRA_PACKAGES.items():
        for p in packages:  # every package is one python-can itself names (in its extras)
            assert bus._requirement_name(p) in declared, (interface, p)


def test_pyproject_can_extra_covers_the_interfaces_the_readme_offers():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"].get("optional-dependencies", {})
    assert "can" in extras, "pyproject.toml declares no 'can' extra"
    names = {bus._requirement_name(r) for r in extras["can"]}
    for interface in ("udp_multicast", "serial", "slcan"):
        assert {bus._requirement_name(p) for p in bus.EXTRA_PACKAGES[interface]} <= names, interface
