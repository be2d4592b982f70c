"""The CAN protocol: DBC reproducible from the script, codec against cantools, checksum, validation."""

from __future__ import annotations

import importlib.util
import math
import struct
from pathlib import Path

import can
import cantools
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import given
from hypothesis import strategies as st

from hil import busload
from hil.protocol import (
    CLEAR_FAULT_ID,
    DBC_PATH,
    ENCODER_ID,
    PWM_ID,
    STATUS_ID,
    FrameCodec,
    Receiver,
    crc8_j1850,
    frame_checksum,
    load_database,
    to_s24,
    unwrap_s24,
)

ROOT = Path(__file__).resolve().parents[2]


def _gen_dbc():
    spec = importlib.util.spec_from_file_location("gen_dbc", ROOT / "scripts" / "gen_dbc.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_committed_dbc_is_what_the_script_generates(tmp_path: Path) -> None:
    out = _gen_dbc().write_dbc(tmp_path / "x.dbc")
    assert out.read_text() == DBC_PATH.read_text()


@pytest.mark.parametrize("n_joints", [1, 3, 4, 5])
def test_the_protocol_of_n_joints_has_two_joints_per_frame(tmp_path: Path, n_joints: int) -> None:
    from hil.busload import bus_load, frame_bits, protocol_frames
    from hil.dbcgen import build_database

    db = build_database(n_joints)
    k = -(-n_joints // 2)
    names = [m.name for m in db.messages]
    assert names == ["CLEAR_FAULT", *[f"ENCODER{i + 1}" if i else "ENCODER" for i in range(k)],
                     *[f"PWM{i + 1}" if i else "PWM" for i in range(k)], "STATUS"]
    for m in db.messages:
        used = sorted(b for s in m.signals for b in range(s.start, s.start + s.length))
        assert len(used) == len(set(used)) and used[-1] < 8 * m.length
        assert m.get_signal_by_name("Checksum").start == 8 * (m.length - 1) and m.frame_id <= STATUS_ID
    counts = {s.name for m in db.messages if m.name.startswith("ENCODER") for s in m.signals}
    assert {f"Count{j + 1}" for j in range(n_joints)} <= counts
    assert f"Count{n_joints + 1}" not in counts and f"Cmp{n_joints}" in {
        s.name for m in db.messages for s in m.signals}
    # what a standard tool reads back, and the load it means: k encoder and k PWM frames at 1 kHz
    path = tmp_path / "n.dbc"
    path.write_text(db.as_dbc_string())
    again = cantools.database.load_file(str(path))
    assert [m.name for m in again.messages] == names
    expect = k * (frame_bits(8) + frame_bits(6)) * 1000 + frame_bits(6) * 10
    assert bus_load(protocol_frames(again).values()) == pytest.approx(expect / 1e6, rel=1e-12)


def test_the_two_joint_protocol_is_the_shipped_dbc_and_n_is_range_checked() -> None:
    from hil.dbcgen import MAX_JOINTS, build_database

    assert build_database(2).as_dbc_string().replace("\r\n", "\n") == DBC_PATH.read_text()
    for bad in (0, MAX_JOINTS + 1, 2.0):
        with pytest.raises(ValueError, match="n_joints = .* is outside the allowed range"):
            build_database(bad)


def test_layout_classic_can() -> None:
    db = load_database()
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {"CLEAR_FAULT": CLEAR_FAULT_ID, "ENCODER": ENCODER_ID, "PWM": PWM_ID, "STATUS": STATUS_ID}
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id < 0x800 and m.length <= 8
        used = sorted(b for s in m.signals for b in range(s.start, s.start + s.length))
        assert len(used) == len(set(used)) and used[-1] < 8 * m.length  # no overlap, inside the payload
        assert m.get_signal_by_name("Checksum").start == 8 * (m.length - 1)
    # cyclic control frames outrank the heartbeat; the clear command outranks all
    assert CLEAR_FAULT_ID < ENCODER_ID < PWM_ID < STATUS_ID


def test_crc8_j1850_check_value() -> None:
    assert crc8_j1850(b"123456789") == 0x4B  # catalogue check value of CRC-8/SAE-J1850
    assert crc8_j1850(b"") == 0x00


@given(st.integers(-(2**40), 2**40), st.integers(-(2**22), 2**22))
def test_s24_unwrap_recovers_count(prev: int, delta: int) -> None:
    assert unwrap_s24(prev, to_s24(prev + delta)) == prev + delta
    assert -(2**23) <= to_s24(prev) < 2**23


@given(c1=st.integers(-(2**23), 2**23 - 1), c2=st.integers(-(2**23), 2**23 - 1), ctr=st.integers(0, 100))
def test_encoder_codec_matches_cantools(c1: int, c2: int, ctr: int) -> None:
    db = load_database()
    frame = FrameCodec(db.get_message_by_name("ENCODER")).encode(counter=ctr, Count1=c1, Count2=c2)
    # an independent cantools database loaded from the file decodes the same values
    ref = cantools.database.load_file(str(DBC_PATH)).decode_message(ENCODER_ID, bytes(frame.data))
    assert (ref["Count1"], ref["Count2"], ref["Counter"]) == (c1, c2, ctr % 16)
    assert ref["Checksum"] == frame_checksum(ENCODER_ID, frame.data[:-1])
    rx = Receiver(db, ["ENCODER"])
    assert rx.check(frame) == {"Count1": c1, "Count2": c2, "Counter": ctr % 16, "Checksum": ref["Checksum"]}


def test_codec_rejects_bad_values() -> None:
    codec = FrameCodec(load_database().get_message_by_name("PWM"))
    with pytest.raises(ValueError, match="unknown signal"):
        codec.encode(Cmp3=1)
    with pytest.raises(Exception, match="Cmp1"):
        codec.encode(Cmp1=70000)


def _copy(m: can.Message, **kw) -> can.Message:
    d = {"arbitration_id": m.arbitration_id, "is_extended_id": m.is_extended_id, "data": bytes(m.data)}
    d.update(kw)
    return can.Message(**d)


def test_each_malformed_kind_is_counted_and_ignored() -> None:
    db = load_database()
    rx = Receiver(db, ["ENCODER"], ignore=["PWM"])
    enc = FrameCodec(db.get_message_by_name("ENCODER"))
    f0 = _copy(enc.encode(counter=0, Count1=10, Count2=20))
    assert rx.check(f0) is not None
    bad_crc = bytearray(f0.data)
    bad_crc[0] ^= 0x01
    cases = {
        "dlc": _copy(f0, data=bytes(f0.data[:7])),
        "checksum": _copy(f0, data=bytes(bad_crc)),
        "repeated": _copy(f0),
        "unknown_id": _copy(f0, arbitration_id=0x555),
        "format": _copy(f0, is_extended_id=True),
    }
    for reason, frame in cases.items():
        assert rx.check(frame) is None, reason
    st_enc, st_other = rx.stats["ENCODER"], rx.stats["other"]
    assert st_enc["ok"] == 1 and st_enc["dlc"] == 1 and st_enc["checksum"] == 1 and st_enc["repeated"] == 1
    assert st_other["unknown_id"] == 1 and st_other["format"] == 1
    # stale: counter older than the last accepted one (delta 15 = one behind)
    rx.tick = 1
    assert rx.check(_copy(enc.encode(counter=15))) is None and st_enc["stale"] == 1
    # late: not the counter of the current period when the receiver is period-synchronous
    assert rx.check(_copy(enc.encode(counter=3)), expected_counter=2) is None and st_enc["late"] == 1
    assert rx.check(_copy(enc.encode(counter=2)), expected_counter=2) is not None and st_enc["ok"] == 2
    # a known frame for another node is not an error
    assert rx.check(_copy(f0, arbitration_id=PWM_ID, data=bytes(6))) is None and st_other["ignored"] == 1
    # after a long gap any counter resynchronises
    rx.tick = 100
    assert rx.check(_copy(enc.encode(counter=1))) is not None


def test_nonfinite_and_range_values_are_rejected() -> None:
    """Float signals are checked after decoding (the generic path of the receiver)."""
    msg = Message(frame_id=0x123, name="FLOATY", length=6, signals=[
        Signal("Value", start=0, length=32, conversion=BaseConversion.factory(is_float=True), minimum=-10.0,
               maximum=10.0),
        Signal("Counter", start=32, length=4), Signal("Checksum", start=40, length=8)])
    rx = Receiver(Database(messages=[msg]), ["FLOATY"])
    for i, (value, reason) in enumerate(((math.nan, "nonfinite"), (math.inf, "nonfinite"), (20.0, "range"),
                                         (1.5, "ok"))):
        payload = struct.pack("<fB", value, i)
        frame = can.Message(arbitration_id=0x123, is_extended_id=False,
                            data=payload + bytes([frame_checksum(0x123, payload)]))
        assert (rx.check(frame) is None) == (reason != "ok"), reason
    assert rx.stats["FLOATY"]["nonfinite"] == 2 and rx.stats["FLOATY"]["range"] == 1
    assert rx.stats["FLOATY"]["ok"] == 1


@pytest.mark.parametrize("dlc,bits", [(0, 47 + 8), (1, 55 + 10), (8, 135)])
def test_frame_bits_worst_case_stuffing(dlc: int, bits: int) -> None:
    assert busload.frame_bits(dlc) == bits


def test_frame_bits_formula_and_errors() -> None:
    assert busload.frame_bits(8, extended=True) == 160
    unstuffed = [busload.frame_bits(n, worst_case_stuffing=False) for n in range(9)]
    assert unstuffed == [47 + 8 * n for n in range(9)]
    for bad in (-1, 9, 2.0):
        with pytest.raises(ValueError, match="dlc"):
            busload.frame_bits(bad)


def test_protocol_bus_load_under_budget() -> None:
    frames = busload.protocol_frames()
    load = busload.bus_load(frames.values())
    assert load == pytest.approx((135 * 1000 + 115 * 1000 + 115 * 10) / 1e6)
    assert load < 0.35
    assert "total" in busload.report()


def test_content_reject_keeps_the_counter_slot() -> None:
    """A frame the node's validator refuses is counted under its reason and leaves the period's slot free."""
    db = load_database()
    rx = Receiver(db, ["PWM"], validators={"PWM": lambda v, periods: "compare" if v["Cmp1"] > 3750 else None})
    pwm = FrameCodec(db.get_message_by_name("PWM"))
    rx.tick = 5
    assert rx.check(_copy(pwm.encode(counter=5, Cmp1=5000)), expected_counter=5) is None
    got = rx.check(_copy(pwm.encode(counter=5, Cmp1=100)), expected_counter=5)
    assert got is not None and got["Cmp1"] == 100
    st_pwm = rx.stats["PWM"]
    assert st_pwm["compare"] == 1 and st_pwm["ok"] == 1 and st_pwm["repeated"] == 0
    # the committed slot is the genuine frame's: a replay of it is a duplicate
    assert rx.check(_copy(pwm.encode(counter=5, Cmp1=100)), expected_counter=5) is None
    assert st_pwm["repeated"] == 1


def test_validator_sees_the_periods_since_the_last_accepted_frame() -> None:
    db = load_database()
    seen = []
    rx = Receiver(db, ["ENCODER"], validators={"ENCODER": lambda v, periods: seen.append(periods)})
    enc = FrameCodec(db.get_message_by_name("ENCODER"))
    for tick, counter in ((0, 0), (3, 3), (4, 6), (9, 7), (100, 1)):
        rx.tick = tick
        assert rx.check(_copy(enc.encode(counter=counter))) is not None
    # power-up is tick -1, counter -1; then the larger of the tick step and the sender's counter step
    assert seen == [1, 3, 3, 5, 91]


@pytest.mark.parametrize("name,later", [("STATUS", 8), ("STATUS", 99), ("STATUS", 799), ("CLEAR_FAULT", 8),
                                        ("CLEAR_FAULT", 10**6)])
def test_replay_is_a_duplicate_within_the_frames_own_period(name: str, later: int) -> None:
    """The counter rules hold for 8 of the frame's own periods (DBC cycle time); forever for event frames."""
    db = load_database()
    rx = Receiver(db, [name])
    frame = _copy(FrameCodec(db.get_message_by_name(name)).encode(counter=3))
    assert rx.check(frame) is not None
    rx.tick = later
    assert rx.check(frame) is None and rx.stats[name]["repeated"] == 1
    older = _copy(FrameCodec(db.get_message_by_name(name)).encode(counter=2))
    assert rx.check(older) is None and rx.stats[name]["stale"] == 1


def test_cyclic_frames_resync_after_eight_of_their_periods() -> None:
    db = load_database()
    rx = Receiver(db, ["STATUS", "ENCODER"])
    names = ("STATUS", "ENCODER")
    frames = {n: _copy(FrameCodec(db.get_message_by_name(n)).encode(counter=3)) for n in names}
    for f in frames.values():
        assert rx.check(f) is not None
    rx.tick = 8  # 8 ENCODER periods: a restarted sender is taken again
    assert rx.check(frames["ENCODER"]) is not None and rx.check(frames["STATUS"]) is None
    rx.tick = 800  # 8 STATUS periods (100 ms each)
    assert rx.check(frames["STATUS"]) is not None
