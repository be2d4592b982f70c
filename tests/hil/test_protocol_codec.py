"""The compiled raw codec (``hil.protocol.RawCodec``) against its oracle, cantools, on exact integers.

Every message of the protocol of every joint count, random layouts of either byte order, and the nodes'
``FrameCodec`` and ``Receiver`` against the same classes built the old way (cantools encoding and decoding
every frame: :func:`hil.protocol.compile_raw_codec` patched to compile nothing).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar
from unittest import mock

import can
import cantools
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.database.conversion import BaseConversion
from hypothesis import given
from hypothesis import strategies as st

from hil.dbcgen import MAX_JOINTS
from hil.protocol import FrameCodec, Receiver, compile_raw_codec, frame_checksum, protocol_database

#: The protocol of every joint count (parsed once here: ``protocol_database`` caches only a few).
DATABASES = {n: protocol_database(n) for n in range(1, MAX_JOINTS + 1)}
T = TypeVar("T")


def _bit_range(s: Signal) -> tuple[int, int]:
    """The raw values ``s``'s bits hold."""
    return (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)


def _raw_values(m: Message) -> st.SearchStrategy[dict[str, int]]:
    """One raw value per signal of ``m``, anywhere its bits hold."""
    return st.fixed_dictionaries({s.name: st.integers(*_bit_range(s)) for s in m.signals})


def _cantools_decode(m: Message, data: bytes) -> dict[str, int]:
    return m.decode(data, scaling=False, decode_choices=False)


def _assert_codec_is_cantools(m: Message, values: dict[str, int], payload: bytes) -> None:
    """The compiled codec of ``m`` encodes ``values`` and decodes ``payload`` as cantools does (keys in the
    same order)."""
    codec = compile_raw_codec(m)
    assert codec is not None, m.name
    assert codec.encode(values) == m.encode(values, scaling=False, strict=False), (m.name, values)
    got, want = codec.decode(payload), _cantools_decode(m, payload)
    assert got == want and list(got) == list(want), (m.name, payload.hex())
    assert all(type(x) is int for x in got.values())


@st.composite
def _protocol_messages(draw: st.DrawFn) -> Message:
    return draw(st.sampled_from(DATABASES[draw(st.integers(1, MAX_JOINTS))].messages))


@given(st.data())
def test_compiled_encode_is_cantools_on_every_protocol(data: st.DataObject) -> None:
    m = data.draw(_protocol_messages())
    values = data.draw(_raw_values(m))
    codec = compile_raw_codec(m)
    assert codec is not None
    assert codec.encode(values) == m.encode(values, scaling=False, strict=False)


@given(st.data())
def test_compiled_decode_is_cantools_on_every_payload(data: st.DataObject) -> None:
    m = data.draw(_protocol_messages())
    payload = data.draw(st.binary(min_size=m.length, max_size=m.length))
    codec = compile_raw_codec(m)
    assert codec is not None
    got, want = codec.decode(payload), _cantools_decode(m, payload)
    assert got == want and list(got) == list(want)


@pytest.mark.parametrize("n_joints", range(1, MAX_JOINTS + 1))
def test_every_message_compiles_and_every_bit_lands_where_cantools_puts_it(n_joints: int) -> None:
    """Each message of the protocol, each payload bit alone and each signal alone at its extremes and at 1
    (an off-by-one start bit, length, byte order or sign shows in one of them)."""
    for m in DATABASES[n_joints].messages:
        zero = {s.name: 0 for s in m.signals}
        payloads = [bytes(m.length), b"\xff" * m.length, b"\xa5" * m.length,
                    *((1 << b).to_bytes(m.length, "little") for b in range(8 * m.length))]
        for s in m.signals:
            lo, hi = _bit_range(s)
            for x in {lo, hi, 1, -1 if s.is_signed else 0}:
                _assert_codec_is_cantools(m, {**zero, s.name: x}, payloads[0])
        for p in payloads:
            _assert_codec_is_cantools(m, zero, p)


@st.composite
def _layouts(draw: st.DrawFn) -> Message:
    """A message of 1..8 bytes: its first bytes hold signals of one byte order, the rest of one (maybe the
    other), in random lengths, signedness and gaps; some bits belong to no signal."""
    n = draw(st.integers(1, 8))
    split = draw(st.integers(0, n))
    signals = []
    for first, end_byte in ((0, split), (split, n)):
        order = draw(st.sampled_from(["little_endian", "big_endian"]))
        # ``pos`` counts the region's bits in the order's own numbering: from bit 0 of byte 0 up for
        # little-endian, from the MSB of byte 0 on for big-endian (whose DBC start is that MSB, sawtooth).
        pos, end = 8 * first, 8 * end_byte
        while (pos := pos + draw(st.integers(0, 3))) < end:
            length = draw(st.integers(1, end - pos))
            start = pos if order == "little_endian" else 8 * (pos // 8) + 7 - pos % 8
            signals.append(Signal(f"S{len(signals)}", start=start, length=length, byte_order=order,
                                  is_signed=draw(st.booleans())))
            pos += length
    return Message(frame_id=0x123, name="LAYOUT", length=n, signals=signals, strict=True)


@given(st.data())
def test_compiled_codec_is_cantools_on_random_layouts_of_either_byte_order(data: st.DataObject) -> None:
    m = data.draw(_layouts())
    _assert_codec_is_cantools(m, data.draw(_raw_values(m)),
                              data.draw(st.binary(min_size=m.length, max_size=m.length)))


@given(st.data())
def test_a_value_that_is_not_an_int_is_rounded_as_cantools_rounds_it(data: st.DataObject) -> None:
    """Halves included (Python's round: to even), on an unsigned and a signed signal."""
    m = DATABASES[2].get_message_by_name("ENCODER")
    values = {s.name: data.draw(st.integers(*_bit_range(s)).map(lambda v: v - 0.5 if v > 0 else v + 0.5)
                                | st.floats(*_bit_range(s)).filter(lambda x: abs(x) < 2**20))
              for s in m.signals}
    assert compile_raw_codec(m).encode(values) == m.encode(values, scaling=False, strict=False)


def test_decode_refuses_another_length() -> None:
    codec = compile_raw_codec(DATABASES[2].get_message_by_name("ENCODER"))
    with pytest.raises(ValueError, match="ENCODER: 7 bytes, expected 8"):
        codec.decode(bytes(7))


def _old_way(make: Callable[[], T]) -> T:
    """``make()`` (a FrameCodec or Receiver) built as before the compiled codec: cantools for every frame."""
    with mock.patch("hil.protocol.compile_raw_codec", return_value=None):
        return make()


_PAYLOAD_SIGNALS = {"Counter", "Checksum"}


@given(st.data())
def test_frame_codec_frames_are_unchanged(data: st.DataObject) -> None:
    m = data.draw(_protocol_messages())
    new, old = FrameCodec(m), _old_way(lambda: FrameCodec(m))
    assert new.compiled is not None and old.compiled is None
    for _ in range(data.draw(st.integers(1, 5))):
        values = data.draw(_raw_values(m))
        values = {k: v for k, v in values.items() if k not in _PAYLOAD_SIGNALS and data.draw(st.booleans())}
        counter = data.draw(st.none() | st.integers(-40, 40))
        frame = new.encode(counter, **values)
        ref = old.encode(counter, **values)
        assert frame is new.frame  # the one reused frame object
        assert bytes(frame.data) == bytes(ref.data)
        assert (frame.arbitration_id, frame.dlc, frame.is_extended_id) == (m.frame_id, m.length, False)
        assert new.values == old.values and new.counter == old.counter


def test_frame_codec_errors_are_unchanged() -> None:
    m = DATABASES[2].get_message_by_name("PWM")
    for bad in ({"Cmp3": 1}, {"Cmp1": 70000}, {"Dir1": -1}):
        errors = []
        for codec in (FrameCodec(m), _old_way(lambda: FrameCodec(m))):
            with pytest.raises(ValueError) as exc:
                codec.encode(**bad)
            errors.append(str(exc.value))
        assert errors[0] == errors[1], bad


@st.composite
def _frames(draw: st.DrawFn, db: Database) -> can.Message:
    """A frame a receiver may see: a message of ``db`` with a random payload and (mostly) its checksum,
    now and then a wrong DLC or an identifier of no message."""
    m = draw(st.sampled_from(db.messages))
    body = draw(st.binary(min_size=m.length - 1, max_size=m.length - 1))
    kind = draw(st.sampled_from(["ok"] * 6 + ["checksum", "dlc", "unknown"]))
    crc = frame_checksum(m.frame_id, body)
    data = body + bytes([crc ^ 1 if kind == "checksum" else crc])
    if kind == "dlc":
        data = data[:-1]
    return can.Message(arbitration_id=0x7FF if kind == "unknown" else m.frame_id, is_extended_id=False,
                       data=data)


@given(st.data())
def test_receiver_results_and_counts_are_unchanged(data: st.DataObject) -> None:
    db = DATABASES[data.draw(st.integers(1, MAX_JOINTS))]
    names = [m.name for m in db.messages]
    resync = data.draw(st.sampled_from([0, 8]))
    new = Receiver(db, names, resync_after=resync)
    old = _old_way(lambda: Receiver(db, names, resync_after=resync))
    assert all(c is not None for c in new.compiled.values()) and not any(old.compiled.values())
    for tick in range(data.draw(st.integers(1, 12))):
        new.tick = old.tick = tick
        for frame in data.draw(st.lists(_frames(db), max_size=4)):
            got, want = new.check(frame), old.check(frame)
            assert got == want
            if got is not None:
                assert got == _cantools_decode(db.get_message_by_frame_id(frame.arbitration_id),
                                               bytes(frame.data))
    assert new.stats == old.stats


# Messages with what the compiled codec does not compile: cantools encodes and decodes them, as before.

def _float_message() -> Message:
    return Message(frame_id=0x123, name="FLOATY", length=6, signals=[
        Signal("Value", start=0, length=32, conversion=BaseConversion.factory(is_float=True), minimum=-10.0,
               maximum=10.0),
        Signal("Counter", start=32, length=4, minimum=0, maximum=15),
        Signal("Checksum", start=40, length=8, minimum=0, maximum=255)])


def _scaled_message() -> Message:
    return Message(frame_id=0x124, name="HALVES", length=3, signals=[
        Signal("Half", start=0, length=8, conversion=BaseConversion.factory(scale=0.5, offset=0),
               minimum=0, maximum=100),
        Signal("Counter", start=8, length=4, minimum=0, maximum=15),
        Signal("Checksum", start=16, length=8, minimum=0, maximum=255)])


_MUX_DBC = """VERSION ""
BS_:
BU_: A B
BO_ 293 MUXED: 4 A
 SG_ Mux M : 0|4@1+ (1,0) [0|15] "" B
 SG_ Low m0 : 8|8@1+ (1,0) [0|255] "" B
 SG_ High m1 : 8|8@1+ (1,0) [0|255] "" B
 SG_ Counter : 16|4@1+ (1,0) [0|15] "" B
 SG_ Checksum : 24|8@1+ (1,0) [0|255] "" B
"""


def _round_trip(m: Message, **values: float) -> tuple[FrameCodec, Receiver, dict[str, float] | None]:
    """``m`` encoded by a FrameCodec (counter 3), then checked by a Receiver: both, and what it returned."""
    codec = FrameCodec(m)
    rx = Receiver(Database(messages=[m]), [m.name])
    return codec, rx, rx.check(codec.encode(counter=3, **values))


@given(st.floats(-10.0, 10.0, width=32))
def test_a_float_signal_takes_cantools_path_and_round_trips(x: float) -> None:
    m = _float_message()
    assert compile_raw_codec(m) is None
    codec, rx, got = _round_trip(m, Value=x)
    assert codec.compiled is None and rx.compiled == {"FLOATY": None}
    assert got is not None and got["Value"] == x and got["Counter"] == 3
    assert got == m.decode(bytes(codec.frame.data), scaling=True, decode_choices=False)


@given(st.integers(0, 200))
def test_a_scaled_signal_is_decoded_scaled_by_cantools_and_round_trips(raw: int) -> None:
    """A raw encode is exact whatever the scale (compiled); the receiver decodes with scaling (cantools)."""
    m = _scaled_message()
    codec, rx, got = _round_trip(m, Half=raw)
    assert codec.compiled is not None and rx.compiled == {"HALVES": None}
    assert got == {"Half": raw * 0.5, "Counter": 3, "Checksum": codec.frame.data[-1]}


@given(st.integers(0, 1), st.integers(0, 255))
def test_a_multiplexed_message_takes_cantools_path_and_round_trips(mux: int, x: int) -> None:
    m = cantools.database.load_string(_MUX_DBC, database_format="dbc").get_message_by_name("MUXED")
    assert compile_raw_codec(m) is None
    name = ("Low", "High")[mux]
    codec, rx, got = _round_trip(m, Mux=mux, **{name: x})
    assert codec.compiled is None and rx.compiled == {"MUXED": None}
    assert got == {"Mux": mux, name: x, "Counter": 3, "Checksum": codec.frame.data[-1]}


def test_overlapping_or_outside_signals_are_not_compiled() -> None:
    overlap = Message(frame_id=1, name="OVERLAP", length=2, strict=False, signals=[
        Signal("A", start=0, length=8), Signal("B", start=4, length=8)])
    outside = Message(frame_id=2, name="OUTSIDE", length=1, strict=False, signals=[
        Signal("A", start=4, length=8)])
    outside_be = Message(frame_id=3, name="OUTSIDE_BE", length=1, strict=False, signals=[
        Signal("A", start=3, length=8, byte_order="big_endian")])
    assert [compile_raw_codec(m) for m in (overlap, outside, outside_be)] == [None, None, None]


def test_a_range_its_bits_do_not_hold_keeps_cantools_overflow_error() -> None:
    """No DBC range: FrameCodec's check passes any value, and cantools (not a silent mask) refuses it."""
    m = Message(frame_id=0x125, name="OPEN", length=2, signals=[
        Signal("Open", start=0, length=4), Signal("Counter", start=4, length=4),
        Signal("Checksum", start=8, length=8)])
    codec = FrameCodec(m)
    assert codec.compiled is None and compile_raw_codec(m) is not None
    assert codec.encode(counter=1, Open=15).data[0] == 0x1F
    with pytest.raises(OverflowError):
        codec.encode(counter=1, Open=16)
