"""Generate ``hil/dsptwin.dbc``, the CAN protocol of the HIL loop, with cantools.

The DBC file is the source of truth at run time (``hil.protocol`` loads it); this script is how it is made, so
the layout is reviewed as code and the file is reproducible byte for byte. Run ``python scripts/gen_dbc.py``
after changing the layout and commit both files; ``tests/hil/test_can_protocol.py`` checks they agree.

Layout (classic CAN, 11-bit IDs, little-endian signals, lower ID = higher priority):

====  ===========  ===  ========  ===========================================================
ID    name         DLC  period    signals (bit start|length)
====  ===========  ===  ========  ===========================================================
0x020 CLEAR_FAULT  3    on event  Key 0|8 (must be 0xC1), Counter 8|4, Checksum 16|8
0x100 ENCODER      8    1 ms      Count1 0|24 signed, Count2 24|24 signed, Counter 48|4,
                                  Checksum 56|8
0x110 PWM          6    1 ms      Cmp1 0|16, Cmp2 16|16, Dir1 32|1, Dir2 33|1, Drive 34|2,
                                  Counter 36|4, Checksum 40|8
0x700 STATUS       6    100 ms    State 0|8, FaultFlags 8|8, Overruns 16|16, Counter 32|4,
                                  Checksum 40|8
====  ===========  ===  ========  ===========================================================

The checksum is the last byte of every frame: CRC-8 SAE J1850 (polynomial 0x1D, init 0xFF, final XOR 0xFF)
over the two bytes of the 11-bit identifier (low byte first, as AUTOSAR E2E's data ID) followed by the
payload bytes before the checksum. The encoder counts are the low 24 bits of the plant's x4 quadrature counts;
the firmware node extends them to the 32-bit eQEP counter by unwrapping against its previous value (valid
while a shaft moves less than 2**23 counts between two accepted frames).
"""

from __future__ import annotations

import sys
from pathlib import Path

from cantools.database.can import Database, Message, Node, Signal

from safeio import atomic_write

ROOT = Path(__file__).resolve().parents[1]
DBC_PATH = ROOT / "hil" / "dsptwin.dbc"

PLANT, FIRMWARE, HOST = "PLANT", "FIRMWARE", "HOST"


def _sig(name: str, start: int, length: int, comment: str, *, signed: bool = False,
         receivers: tuple[str, ...] = ()) -> Signal:
    """One raw integer signal (scale 1, offset 0) with its full range as minimum/maximum."""
    lo, hi = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed else (0, (1 << length) - 1)
    return Signal(name, start=start, length=length, byte_order="little_endian", is_signed=signed,
                  minimum=lo, maximum=hi, comment=comment, receivers=list(receivers))


def _cyclic_tail(counter_start: int, checksum_start: int, rx: tuple[str, ...]) -> list[Signal]:
    return [
        _sig("Counter", counter_start, 4, "rolling counter, +1 mod 16 per frame", receivers=rx),
        _sig("Checksum", checksum_start, 8, "CRC-8 SAE J1850 over ID (2 bytes, LE) and the bytes before it",
             receivers=rx),
    ]


def build_database() -> Database:
    """The protocol as a cantools database."""
    fw, pl, hb = (FIRMWARE,), (PLANT,), (PLANT, HOST)
    messages = [
        Message(frame_id=0x020, name="CLEAR_FAULT", length=3, senders=[HOST], comment=(
            "Host command: clear the firmware's latched fault (watchdog safe state). Key must be 0xC1."),
            signals=[_sig("Key", 0, 8, "0xC1 = clear latched faults; other values are rejected (reason key)",
                          receivers=fw),
                     *_cyclic_tail(8, 16, fw)]),
        Message(frame_id=0x100, name="ENCODER", length=8, senders=[PLANT], cycle_time=1, comment=(
            "Plant -> firmware, each 1 ms period: low 24 bits of both x4 encoder counts (encoder 1 on link "
            "1, encoder 2 on motor 2: hardware/prm2dof.toml)."),
            signals=[_sig("Count1", 0, 24, "encoder 1 counts (on link 1), low 24 bits", signed=True,
                          receivers=fw),
                     _sig("Count2", 24, 24, "encoder 2 counts (on motor 2), low 24 bits", signed=True,
                          receivers=fw),
                     *_cyclic_tail(48, 56, fw)]),
        Message(frame_id=0x110, name="PWM", length=6, senders=[FIRMWARE], cycle_time=1, comment=(
            "Firmware -> plant, each 1 ms period: ePWM compare values (duty = Cmp / TBPRD), direction pins "
            "(1 = positive voltage) and the driver state."),
            signals=[_sig("Cmp1", 0, 16, "ePWM1 compare value, 0..TBPRD", receivers=pl),
                     _sig("Cmp2", 16, 16, "ePWM2 compare value, 0..TBPRD", receivers=pl),
                     _sig("Dir1", 32, 1, "motor 1 direction pin", receivers=pl),
                     _sig("Dir2", 33, 1, "motor 2 direction pin", receivers=pl),
                     _sig("Drive", 34, 2, "driver state: 0 = coast (bridge off), 1 = drive, 2 = brake (both "
                          "low-side switches on); 3 is refused", receivers=pl),
                     *_cyclic_tail(36, 40, pl)]),
        Message(frame_id=0x700, name="STATUS", length=6, senders=[FIRMWARE], cycle_time=100, comment=(
            "Firmware heartbeat at 10 Hz and on every state or fault change."),
            signals=[_sig("State", 0, 8, "firmware state machine state", receivers=hb),
                     _sig("FaultFlags", 8, 8, "latched fault flags: bit 0 encoder watchdog, bit 1 count out "
                          "of range, bit 2 non-finite value", receivers=hb),
                     _sig("Overruns", 16, 16, "ISR overrun count (saturating)", receivers=hb),
                     *_cyclic_tail(32, 40, hb)]),
    ]
    return Database(messages=messages, nodes=[Node(PLANT), Node(FIRMWARE), Node(HOST)])


def write_dbc(path: Path = DBC_PATH) -> Path:
    """Write the DBC text to ``path`` atomically (temporary file in the same folder, then rename)."""
    text = build_database().as_dbc_string()
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, text)


def main(argv: list[str] | None = None) -> int:
    """Write the DBC (to the path given as the only argument, default ``hil/dsptwin.dbc``)."""
    args = sys.argv[1:] if argv is None else argv
    out = write_dbc(Path(args[0]) if args else DBC_PATH)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
