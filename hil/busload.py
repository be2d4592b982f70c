"""CAN bus load with worst-case bit stuffing.

A classic data frame with an ``n``-byte payload has ``47 + 8 n`` bits (11-bit ID) or ``67 + 8 n`` bits
(29-bit ID), interframe space included. Bit stuffing applies from SOF to the end of the CRC sequence
(``34 + 8 n`` resp. ``54 + 8 n`` bits); in the worst case one stuff bit follows the first five equal bits and
then every four, so ``floor((s - 1) / 4)`` stuff bits for ``s`` stuffable bits: 135 bits for an 8-byte
standard frame, 160 for an extended one.

``python -m hil.busload`` prints the load of the protocol of ``hil/dsptwin.dbc`` at 1 Mbit/s; :func:`report`
with ``n_joints`` gives the load of the protocol of an arm with that many joints (:mod:`hil.dbcgen`).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable

from cantools.database.can import Database

from hil.protocol import load_database

BITRATE = 1_000_000


def frame_bits(dlc: int, extended: bool = False, worst_case_stuffing: bool = True) -> int:
    """Bits on the wire for one classic data frame, interframe space included.

    Parameters
    ----------
    dlc : int
        Payload length in bytes, 0..8.
    extended : bool
        29-bit identifier instead of 11-bit.
    worst_case_stuffing : bool
        Add the maximum number of stuff bits (else none).
    """
    if not isinstance(dlc, int) or not 0 <= dlc <= 8:
        raise ValueError(f"dlc = {dlc!r}: a classic CAN payload has 0..8 bytes")
    base = (67 if extended else 47) + 8 * dlc
    stuffable = (54 if extended else 34) + 8 * dlc
    return base + ((stuffable - 1) // 4 if worst_case_stuffing else 0)


def bus_load(frames: Iterable[tuple[int, float]], bitrate: float = BITRATE, extended: bool = False) -> float:
    """Fraction of the bus time used by periodic frames.

    Parameters
    ----------
    frames : iterable of (dlc, rate_hz)
        Payload length and frames per second of each periodic frame.
    bitrate : float
        Bus bit rate in bit/s (> 0).
    extended : bool
        29-bit identifiers.
    """
    if not bitrate > 0:
        raise ValueError(f"bitrate = {bitrate!r}: must be > 0 bit/s")
    return sum(frame_bits(d, extended) * r for d, r in frames) / bitrate


def protocol_frames(db: Database | None = None) -> dict[str, tuple[int, float]]:
    """``{name: (dlc, rate_hz)}`` of the cyclic frames of ``db`` (default the DBC; rate from
    ``GenMsgCycleTime``, ms)."""
    db = load_database() if db is None else db
    return {m.name: (m.length, 1000.0 / m.cycle_time) for m in db.messages if m.cycle_time}


def measured_load(bits_by_dlc: dict[int, int], seconds: float, bitrate: float = BITRATE) -> float:
    """Bus load of frames counted during a run: ``{dlc: number of frames}`` over ``seconds``."""
    if not seconds > 0:
        raise ValueError(f"seconds = {seconds!r}: must be > 0")
    return sum(frame_bits(d) * n for d, n in bits_by_dlc.items()) / (bitrate * seconds)


def report(bitrate: float = BITRATE, n_joints: int | None = None) -> str:
    """Human-readable bus load of the protocol (of an arm of ``n_joints`` joints; default the DBC's 2)."""
    if n_joints is None:
        frames, what = protocol_frames(), ""
    else:
        from hil.dbcgen import build_database

        frames, what = protocol_frames(build_database(n_joints)), f", {n_joints} joints"
    lines = [f"bus load at {bitrate / 1e6:g} Mbit/s{what}, worst-case bit stuffing:"]
    for name, (dlc, rate) in frames.items():
        b = frame_bits(dlc)
        lines.append(f"  {name:8s} DLC {dlc}  {b:3d} bit  {rate:7.1f} Hz  {100 * b * rate / bitrate:6.2f} %")
    total = bus_load(frames.values(), bitrate)
    verdict = "fits" if total <= 1.0 else "does NOT fit: use a higher bit rate or fewer frames"
    lines.append(f"  total {100 * total:.2f} % ({verdict})")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report())
    sys.exit(0)
