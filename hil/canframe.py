"""What makes a CAN frame a CAN frame: the one check of the twin's python-can buses (:mod:`hil.hostcan`,
:mod:`hil.inproc`), python-can's own ``Message(check=True)`` rules as a function of the frame's fields."""

from __future__ import annotations

__all__ = ["FD_LENGTHS", "frame_error"]

FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))
"""The data lengths a CAN FD frame may have (bytes); classic CAN: 0 .. 8."""


def frame_error(arbitration_id: int, extended: bool, remote: bool, error: bool, fd: bool, brs: bool,
                esi: bool, length: int) -> str | None:
    """Why a frame cannot be a CAN frame (python-can's own ``Message`` checks), or None when it can.

    The one check of the twin's buses: :meth:`hil.hostcan.HostCanBus.send` and
    :meth:`hil.inproc.InProcessBus.send` refuse such a frame, and a hostcan receiver drops one.

    Parameters
    ----------
    arbitration_id : int
        The identifier.
    extended, remote, error, fd, brs, esi : bool
        The frame's flags: extended ID, remote, error, CAN FD, bit rate switch, error state indicator.
    length : int
        Its data length in bytes (a remote frame's DLC).

    Returns
    -------
    str or None
        One line naming the field, its value and what CAN allows.
    """
    limit, kind = (1 << 29, "an extended") if extended else (1 << 11, "a standard")
    if not 0 <= arbitration_id < limit:
        return f"arbitration_id = {arbitration_id:#x}: must be in 0 .. {limit - 1:#x} for {kind} ID"
    if length not in FD_LENGTHS or (not fd and length > 8):
        return f"data length = {length}: CAN allows 0 .. 8 bytes, CAN FD {sorted(FD_LENGTHS)}"
    if remote and (fd or error):
        return "a remote frame cannot be an FD or an error frame"
    if not fd and (brs or esi):
        return "bitrate_switch and error_state_indicator exist only on CAN FD frames"
    return None
