"""The nodes' periods, compiled: the firmware's ENCODER checks, ISR and PWM payloads, and the plant's PWM
checks, driver command, plant step and ENCODER payloads.

A real-time tick in one process is the plant's sample out and the firmware's answer (:mod:`hil.pacing`):
the receiver's checks of the ENCODER frames, the ISR and the packing of the PWM frames. Interpreted, that
answer is most of the tick, and a longer tick catches more of the host's stalls. These kernels are the same
rules compiled, for the frames of each period; everything else a node receives (CLEAR_FAULT, STATUS,
frames of other nodes, unknown IDs, frames of the wrong format) still goes through
:class:`hil.protocol.Receiver`.

- :func:`make_take`: one ENCODER frame, by :meth:`hil.protocol.Receiver.check`'s rules in its order (DLC,
  checksum, counter: repeated, late, stale; then the node's plausibility check of the counts, and only then
  the counter slot) and, when accepted, the node's action (:meth:`hil.nodes.FirmwareNode._take`): each
  joint's count extended from its 24 bits, the frame marked fresh for the period's sample.
- :func:`make_finish`: the period's end (:meth:`hil.nodes.FirmwareNode._period`): the sample, the ISR, the
  PWM payloads with their checksums, the record.
- The plant node (:class:`hil.nodes.PlantNode`) prepares each sample in the slack after the tick; its
  kernels shorten that preparation, which otherwise delays the next tick when the host stalls it:
  :func:`make_pwm_take` checks one PWM frame by the same receiver rules and the plant's content check
  (``compare``, ``drive``) and takes its command; :func:`make_drive` sets the driver's state for the
  period (the strongest of the frames', or the safe state after the command timeout) and steps the plant;
  :func:`make_encode` writes the next sample's ENCODER payloads as the codec does.

:class:`hil.protocol.Receiver` and :class:`hil.protocol.FrameCodec` are the reference. The kernels are their
compiled twin, as the C firmware is the Python one's, and ``tests/hil/test_node_kernel.py`` proves them
equal: random streams of frames (corrupted, repeated, late, stale, jumping, foreign) through a node of each
kind, with the same counters, counts, ISR state and frame bytes after every period. :func:`layout` says
which protocols the kernels cover; a node on any other falls back to the reference.

State (``rx``, int64 ``[frames, RX_COLUMNS]``, one row per frame the node takes: ENCODER for the firmware,
PWM for the plant): the last accepted counter (-1: none yet), its tick, the counter window
(:meth:`hil.protocol.Receiver.counter_window`, capped at :data:`NO_RESYNC`), and the tick and counter of the
frame accepted for the period's sample (-1: none; the plant's rows: :data:`RX_COMMAND_TICK`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from firmware.kernel import closure_kernel, kernel
from hil.protocol import (
    COUNT_BITS,
    COUNTER_MOD,
    CRC8_TABLE,
    JointFrame,
    RawCodec,
    Receiver,
    compile_raw_codec,
)

RX_LAST_COUNTER, RX_LAST_TICK, RX_WINDOW, RX_FRESH_TICK, RX_FRESH_COUNTER = range(5)
RX_COLUMNS = 5
RX_COMMAND_TICK = RX_FRESH_TICK
"""The plant's rows keep in this column the tick of the frame's last command taken (-1: none yet), the
driver's command timeout's clock; a PWM frame the plant only checks while it waits for its peer
(:meth:`hil.nodes.PlantNode.await_peer`) takes a counter slot but no command."""

NO_RESYNC = 1 << 62
"""The counter window of a message that never resyncs (:meth:`hil.protocol.Receiver.counter_window`
``inf``): longer than any run's ticks."""

RECEIVE_CODES = ("ok", "dlc", "checksum", "repeated", "late", "stale")
"""The receiver's rules every take applies first, by code: accepted so far, or the rejection reason of
:data:`hil.protocol.REASONS` it counts."""

_DLC, _CHECKSUM, _REPEATED, _LATE, _STALE = range(1, len(RECEIVE_CODES))  # their codes, in the kernels

TAKE_CODES = (*RECEIVE_CODES, "implausible")
"""What :func:`make_take`'s kernel returns, by code: accepted, or the rejection reason it counts."""

TAKE_COMPLETE = 16
"""Added to :func:`make_take`'s code when the accepted frame completed the period's sample (every ENCODER
frame accepted, one counter, within one period of each other: :meth:`hil.nodes.FirmwareNode._sample`)."""

SOURCE_COUNTER = -1
"""Source of a PWM field that carries the frame's rolling counter (others: an index of ``pwm_out``)."""


def _ints(packed: bytes, *shape: int) -> np.ndarray:
    """An int64 array of ``shape`` (default flat) back from its ``tobytes()``: the factories take their
    tables as bytes, so that ``functools.cache`` can key a kernel on them."""
    return np.frombuffer(packed, np.int64).reshape(shape or (-1,)).copy()


def _crc_table() -> np.ndarray:
    return np.array(CRC8_TABLE, np.int64)


@dataclass(frozen=True)
class NodeLayout:
    """Where a node's ENCODER and PWM frames keep their signals, as the kernels read and write them.

    Attributes
    ----------
    enc_ids, pwm_ids : tuple of int
        The ENCODER and the PWM frame IDs, in the protocol's order (the rows of the ``rx`` state of the
        firmware node and of the plant node).
    enc_length : ndarray
        int64 ``[frames]``: each ENCODER frame's payload bytes.
    enc_counts : ndarray
        int64 ``[frames, slots, 4]``: per joint slot of a frame ``(joint, shift, mask, sign)`` of its count
        signal (joint -1: an unused slot).
    enc_counter : ndarray
        int64 ``[frames, 3]``: ``(shift, mask, sign)`` of each frame's ``Counter``.
    pwm_length : ndarray
        int64 ``[frames]``: each PWM frame's payload bytes.
    pwm_fields : ndarray
        int64 ``[frames, fields, 5]``: per field of a PWM frame but its checksum ``(source, shift, mask, lo,
        hi)``: its source (an index of ``pwm_out``, or :data:`SOURCE_COUNTER`: the value the firmware sends
        and the plant takes), its place, and the raw range a value must be in (the DBC's, as
        :class:`hil.protocol.FrameCodec` checks it); source -2: unused.
    id_bytes : ndarray
        int64 ``[enc + pwm frames, 2]``: each frame ID's two checksum bytes (little-endian), ENCODER first.
    """

    enc_ids: tuple[int, ...]
    pwm_ids: tuple[int, ...]
    enc_length: np.ndarray
    enc_counts: np.ndarray
    enc_counter: np.ndarray
    pwm_length: np.ndarray
    pwm_fields: np.ndarray
    id_bytes: np.ndarray


def _little_fields(codec: RawCodec | None) -> dict[str, tuple[int, int, int]] | None:
    """``name -> (shift, mask, sign)`` of a compiled codec whose fields fit an int64 read of its payload."""
    if codec is None or codec.length > 8:
        return None
    fields = {name: (shift, mask, sign) for name, shift, mask, sign in codec.fields}
    if any(shift + mask.bit_length() > 8 * codec.length or mask.bit_length() > 62
           for shift, mask, _ in fields.values()):
        return None  # a big-endian signal (read above the payload's bits), or too wide for int64
    return fields


def _ranged(frame: JointFrame) -> list[tuple[str, int]]:
    """The signals of ``frame`` whose every value the kernels write or take unchecked, and their bits
    (negative: signed): the 4-bit counter, and an ENCODER frame's counts."""
    counts = [(s.name, -s.length) for s in frame.message.signals if s.name.startswith("Count")
              and s.name != "Counter"]
    return [("Counter", 4), *counts]


def _full_range(signal, bits: int) -> bool:
    """Whether ``signal``'s DBC range holds every raw value of ``bits`` bits (negative: signed)."""
    n = abs(bits)
    lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if bits < 0 else (0, (1 << n) - 1)
    if signal.length != n or signal.scale != 1 or signal.offset != 0:
        return False
    return ((signal.minimum is None or signal.minimum <= lo)
            and (signal.maximum is None or signal.maximum >= hi))


def layout(enc: Sequence[JointFrame], pwm: Sequence[JointFrame], receiver: Receiver,
           pwm_source: Callable[[int, str], int | None]) -> NodeLayout | None:
    """The kernels' view of a protocol's ENCODER and PWM frames, or ``None`` when they cannot run it.

    Covered: standard 11-bit IDs, frames of at most 8 bytes that :func:`hil.protocol.compile_raw_codec`
    compiles with little-endian signals; ENCODER frames of exactly ``Count<j>`` (24 bits, signed, its DBC
    range the whole 24 bits) for their joints, a 4-bit ``Counter`` and the last-byte ``Checksum``; PWM
    frames of exactly ``Drive``, ``Cmp<j>`` and ``Dir<j>`` for their own joints (each unsigned, with its DBC
    range inside its bits), ``Counter`` and the last-byte ``Checksum``; every counter's DBC range 0..15; and
    a receiver that accepts every frame of one of the two families (the node takes those: ENCODER for the
    firmware, PWM for the plant) and decodes every frame it accepts raw. That is the study's DBC and every
    one :mod:`hil.dbcgen` generates.

    Parameters
    ----------
    enc, pwm : sequence of JointFrame
        The protocol's ENCODER and PWM frames (:func:`hil.protocol.joint_frames`).
    receiver : Receiver
        The node's receiver (its counter window per message, and whether it decodes a message raw).
    pwm_source : callable
        ``(PWM frame's index in pwm, signal name)`` -> the index in the ISR's ``pwm_out`` layout that the
        signal of that frame carries (the firmware sends it, the plant takes it), or ``None`` for none.
    """
    if any(not 0 <= f.frame_id <= 0x7FF or f.message.is_extended_frame for f in (*enc, *pwm)):
        return None
    if not any(all(f.name in receiver.compiled for f in family) for family in (enc, pwm)):
        return None  # the node takes one family through the kernels, so its receiver accepts all of it
    if any(receiver.compiled[f.name] is None for f in (*enc, *pwm) if f.name in receiver.compiled):
        return None  # the kernels read raw values, as the receiver decodes the frames it acts on
    if not all(_full_range(f.message.get_signal_by_name(name), bits)
               for f in (*enc, *pwm) for name, bits in _ranged(f)):
        return None  # a narrower DBC range than the bits: the codec would refuse a value the kernel writes
    slots = max(len(f.joints) for f in enc)
    enc_counts = np.full((len(enc), slots, 4), -1, np.int64)
    enc_counter = np.zeros((len(enc), 3), np.int64)
    for i, frame in enumerate(enc):
        m = frame.message
        fields = _little_fields(compile_raw_codec(m))
        if fields is None:
            return None
        want = {"Counter", "Checksum", *(f"Count{j + 1}" for j in frame.joints)}
        if set(fields) != want or fields["Checksum"] != (8 * (m.length - 1), 0xFF, 0):
            return None
        for s, j in enumerate(frame.joints):
            shift, mask, sign = fields[f"Count{j + 1}"]
            if mask != (1 << COUNT_BITS) - 1 or sign != 1 << (COUNT_BITS - 1):
                return None
            enc_counts[i, s] = (j, shift, mask, sign)
        enc_counter[i] = fields["Counter"]
        if enc_counter[i, 1] != COUNTER_MOD - 1 or enc_counter[i, 2] != 0:
            return None
    n_fields = max(len(f.message.signals) for f in pwm) - 1
    pwm_fields = np.full((len(pwm), n_fields, 5), -2, np.int64)
    for i, frame in enumerate(pwm):
        m = frame.message
        fields = _little_fields(compile_raw_codec(m))
        own = (f"{x}{j + 1}" for j in frame.joints for x in ("Cmp", "Dir"))
        want = {"Counter", "Checksum", "Drive", *own}
        if fields is None or set(fields) != want or fields["Checksum"] != (8 * (m.length - 1), 0xFF, 0):
            return None
        row = 0
        for s in m.signals:
            if s.name == "Checksum":
                continue
            source = SOURCE_COUNTER if s.name == "Counter" else pwm_source(i, s.name)
            if source is None:
                return None
            shift, mask, sign = fields[s.name]
            lo = -math.inf if s.minimum is None else (s.minimum - s.offset) / s.scale
            hi = math.inf if s.maximum is None else (s.maximum - s.offset) / s.scale
            lo, hi = min(lo, hi), max(lo, hi)
            # Integer bounds of FrameCodec's range check; the bits must hold them (its compiled codec's rule).
            lo_i = math.ceil(lo) if math.isfinite(lo) else -(1 << 62)
            hi_i = math.floor(hi) if math.isfinite(hi) else 1 << 62
            if sign or lo_i < 0 or hi_i > mask:
                return None
            pwm_fields[i, row] = (source, shift, mask, lo_i, hi_i)
            row += 1
    ids = [f.frame_id for f in (*enc, *pwm)]
    return NodeLayout(
        enc_ids=tuple(f.frame_id for f in enc), pwm_ids=tuple(f.frame_id for f in pwm),
        enc_length=np.array([f.message.length for f in enc], np.int64),
        enc_counts=enc_counts, enc_counter=enc_counter,
        pwm_length=np.array([f.message.length for f in pwm], np.int64), pwm_fields=pwm_fields,
        id_bytes=np.array([(i & 0xFF, i >> 8) for i in ids], np.int64))


def new_rx_state(frame_ids: Sequence[int], receiver: Receiver) -> np.ndarray:
    """Power-up ``rx`` state of the frames ``frame_ids`` (a node's :attr:`NodeLayout.enc_ids` or
    :attr:`NodeLayout.pwm_ids`): nothing accepted yet, each frame's counter window from ``receiver``."""
    rx = np.full((len(frame_ids), RX_COLUMNS), -1, np.int64)
    for i, fid in enumerate(frame_ids):
        w = receiver.counter_window(fid)
        rx[i, RX_WINDOW] = NO_RESYNC if w >= NO_RESYNC else int(w)
    rx[:, RX_LAST_TICK] = 0
    return rx


@kernel
def _field(x, shift, mask, sign):
    """A signal's raw value in the payload's read ``x`` (:class:`hil.protocol.RawCodec`'s rule)."""
    return (((x >> shift) & mask) ^ sign) - sign


@kernel
def _receive(data, dlc, n, id_lo, id_hi, table, counter_field, rx_row, tick, expected):
    """:meth:`hil.protocol.Receiver.check`'s rules up to the node's own check, for one frame of ``n`` bytes
    whose ID has the checksum bytes ``id_lo, id_hi``: DLC and length, checksum, counter (repeated, late,
    stale) against the frame's ``rx`` row. Returns ``(code, x, c, periods)``: the code of
    :data:`RECEIVE_CODES`, and when accepted so far, the payload's little-endian read, its counter and the
    periods since the frame's last accepted one (the validators' ``periods``)."""
    if dlc != n or len(data) != n:
        return _DLC, 0, 0, 0
    crc = 0xFF
    crc = table[crc ^ id_lo]
    crc = table[crc ^ id_hi]
    for b in range(n - 1):
        crc = table[crc ^ data[b]]
    if (crc ^ 0xFF) != data[n - 1]:
        return _CHECKSUM, 0, 0, 0
    x = 0  # the payload's little-endian read (bit 63 wraps to the sign; no field reads it as such)
    for b in range(n):
        x |= np.int64(data[b]) << (8 * b)
    c = _field(x, counter_field[0], counter_field[1], counter_field[2])
    last = rx_row[RX_LAST_COUNTER]
    has = last >= 0
    since = tick - rx_row[RX_LAST_TICK] if has else tick + 1
    recent = has and since < rx_row[RX_WINDOW]
    if recent and c == last:
        return _REPEATED, x, c, 0
    if expected >= 0:
        if c != expected % COUNTER_MOD:
            return _LATE, x, c, 0
    elif recent and (c - last) % COUNTER_MOD >= COUNTER_MOD // 2:
        return _STALE, x, c, 0
    step = (c - (last if has else -1)) % COUNTER_MOD
    return 0, x, c, max(since, step, 1)


@kernel
def _seal(out, x, n, id_lo, id_hi, table):
    """Write the payload ``x`` (little-endian, its last byte left for the checksum) into ``out`` and the
    checksum over the ID's bytes ``id_lo, id_hi`` and the payload into its last byte."""
    crc = 0xFF
    crc = table[crc ^ id_lo]
    crc = table[crc ^ id_hi]
    for b in range(n - 1):
        byte = (x >> (8 * b)) & 0xFF
        out[b] = byte
        crc = table[crc ^ byte]
    out[n - 1] = crc ^ 0xFF


@cache
def _take_kernel(enc_length: bytes, enc_counts: bytes, counts_shape: tuple, enc_counter: bytes,
                 id_bytes: bytes, jump: tuple[int, ...]):
    lengths = _ints(enc_length)
    fields = _ints(enc_counts, *counts_shape)
    counter_f = _ints(enc_counter, -1, 3)
    idb = _ints(id_bytes, -1, 2)
    limit = np.array(jump, np.int64)
    table = _crc_table()
    slots = fields.shape[1]
    half, wrap = 1 << (COUNT_BITS - 1), (1 << COUNT_BITS) - 1
    c_ok, c_jump = 0, TAKE_CODES.index("implausible")
    complete = TAKE_COMPLETE

    def take(data, dlc, i, tick, expected, rx, counts):
        code, x, c, periods = _receive(data, dlc, lengths[i], idb[i, 0], idb[i, 1], table, counter_f[i],
                                       rx[i], tick, expected)
        if code != c_ok:
            return code
        for apply in (False, True):  # check every joint of the frame, then move them (the slot taken)
            if apply:
                rx[i, RX_LAST_COUNTER] = c
                rx[i, RX_LAST_TICK] = tick
            for s in range(slots):
                j = fields[i, s, 0]
                if j >= 0:
                    raw = _field(x, fields[i, s, 1], fields[i, s, 2], fields[i, s, 3])
                    move = ((raw - counts[j] + half) & wrap) - half  # hil.protocol.unwrap_s24
                    if apply:
                        counts[j] += move
                    elif abs(move) > periods * limit[j]:
                        return c_jump
        rx[i, RX_FRESH_TICK] = tick
        rx[i, RX_FRESH_COUNTER] = c
        lo_t = hi_t = tick
        for r in range(rx.shape[0]):
            if rx[r, RX_FRESH_COUNTER] != c:
                return c_ok
            lo_t = min(lo_t, rx[r, RX_FRESH_TICK])
            hi_t = max(hi_t, rx[r, RX_FRESH_TICK])
        return c_ok + complete if hi_t - lo_t <= 1 else c_ok

    return closure_kernel(take)


def make_take(lay: NodeLayout, jump_limit: Sequence[int]) -> Callable:
    """The compiled check and take of one ENCODER frame.

    Returns
    -------
    callable
        ``take(data, dlc, i, tick, expected, rx, counts) -> code`` (:data:`TAKE_CODES`, plus
        :data:`TAKE_COMPLETE` when the frame completed the period's sample): ``data`` the
        frame's payload (bytearray), ``dlc`` its DLC, ``i`` its row in ``rx``, ``tick`` the receiver's tick,
        ``expected`` the period index whose counter (mod 16) the frame must carry (negative: unsynchronised,
        any counter), ``counts`` int64 per joint, moved in place.
    """
    # A limit of 2**23 already accepts every move a 24-bit count can carry: larger ones (a joint without a
    # speed bound, a huge velocity limit) are capped there, which changes no result and keeps int64 exact.
    cap = 1 << (COUNT_BITS - 1)
    return _take_kernel(lay.enc_length.tobytes(), lay.enc_counts.tobytes(), lay.enc_counts.shape,
                        lay.enc_counter.tobytes(), lay.id_bytes.tobytes(),
                        tuple(min(int(v), cap) for v in jump_limit))


@cache
def _finish_kernel(isr, n_joints: int, pwm_length: bytes, pwm_fields: bytes, fields_shape: tuple,
                   id_bytes: bytes, n_enc: int):
    lengths = _ints(pwm_length)
    fields = _ints(pwm_fields, *fields_shape)
    idb = _ints(id_bytes, -1, 2)
    table = _crc_table()
    n_pwm, n_fields = fields.shape[0], fields.shape[1]
    mod, u32 = COUNTER_MOD, 0xFFFFFFFF

    def finish(sys_state, ctrl_state, gains, qposcnt, rx, counts, ok, sync, k, pwm, dbg, payloads,
               rec_dbg, rec_pwm):
        counter = k
        if ok:
            counter = rx[0, RX_FRESH_COUNTER]
            for i in range(rx.shape[0]):
                rx[i, RX_FRESH_COUNTER] = -1
            for j in range(n_joints):
                qposcnt[j] = counts[j] & u32
        isr(sys_state, ctrl_state, gains, qposcnt, ok, pwm, dbg)
        if sync:
            counter = k
        counter %= mod
        for f in range(n_pwm):
            x = 0
            for s in range(n_fields):
                source = fields[f, s, 0]
                if source == -2:
                    continue
                v = counter if source == SOURCE_COUNTER else pwm[source]
                if source != SOURCE_COUNTER and (v < fields[f, s, 3] or v > fields[f, s, 4]):
                    return -counter - 1  # out of its DBC range: the reference codec says which (hil.nodes)
                x |= (v & fields[f, s, 2]) << fields[f, s, 1]
            _seal(payloads[f], x, lengths[f], idb[n_enc + f, 0], idb[n_enc + f, 1], table)
        if 0 <= k < rec_dbg.shape[0]:
            for i in range(dbg.shape[0]):
                rec_dbg[k, i] = dbg[i]
            for i in range(pwm.shape[0]):
                rec_pwm[k, i] = pwm[i]
        return counter

    return closure_kernel(finish)


def make_finish(isr: Callable, n_joints: int, lay: NodeLayout) -> Callable:
    """The compiled end of a period: the sample (when ``ok``), the ISR, the record, the PWM payloads.

    Returns
    -------
    callable
        ``finish(sys_state, ctrl_state, gains, qposcnt, rx, counts, ok, sync, k, pwm, dbg, payloads,
        rec_dbg, rec_pwm) -> counter``: the counter the PWM frames carry, or ``-counter - 1`` when a
        ``pwm_out`` value is outside its signal's DBC range (the payloads are then not all written, nor the
        record).
        ``payloads`` is a tuple of the PWM frames' data (uint8 views, written in place); ``rec_dbg``,
        ``rec_pwm`` record period ``k`` when it is inside them.
    """
    return _finish_kernel(isr, n_joints, lay.pwm_length.tobytes(), lay.pwm_fields.tobytes(),
                          lay.pwm_fields.shape, lay.id_bytes.tobytes(), len(lay.enc_ids))



# ------------------------------------------------------------------------------------------------------
# The plant node's period (hil.nodes.PlantNode): its PWM checks, the driver's command and the plant step,
# and its ENCODER payloads.

PWM_TAKE_CODES = (*RECEIVE_CODES, "compare", "drive")
"""What :func:`make_pwm_take`'s kernel returns, by code: accepted, or the rejection reason it counts (the
plant node's validators: a compare value above TBPRD, a driver state the driver does not have)."""


def _pwm_counter_fields(lay: NodeLayout) -> np.ndarray:
    """``(shift, mask, sign)`` of each PWM frame's ``Counter`` (unsigned: :func:`layout`)."""
    out = np.zeros((len(lay.pwm_ids), 3), np.int64)
    for f in range(len(lay.pwm_ids)):
        row = lay.pwm_fields[f, lay.pwm_fields[f, :, 0] == SOURCE_COUNTER][0]
        out[f] = (row[1], row[2], 0)
    return out


@cache
def _pwm_take_kernel(pwm_length: bytes, pwm_fields: bytes, fields_shape: tuple, pwm_counter: bytes,
                     id_bytes: bytes, n_enc: int, tbprd: int, drive_index: int, is_cmp: bytes,
                     drive_valid: bytes):
    lengths = _ints(pwm_length)
    fields = _ints(pwm_fields, *fields_shape)
    counter_f = _ints(pwm_counter, -1, 3)
    idb = _ints(id_bytes, -1, 2)
    cmp_at = _ints(is_cmp)
    valid = _ints(drive_valid)
    table = _crc_table()
    n_pwm, n_fields = fields.shape[0], fields.shape[1]
    c_ok, c_compare, c_drive = 0, PWM_TAKE_CODES.index("compare"), PWM_TAKE_CODES.index("drive")
    complete = TAKE_COMPLETE

    def take(data, dlc, i, tick, expected, rx, cmd, got, command):
        code, x, c, periods = _receive(data, dlc, lengths[i], idb[n_enc + i, 0], idb[n_enc + i, 1], table,
                                       counter_f[i], rx[i], tick, expected)
        if code != c_ok:
            return code
        drive = -1
        for s in range(n_fields):  # the validator: every compare value first, then the driver state
            source = fields[i, s, 0]
            if source < 0:
                continue
            v = _field(x, fields[i, s, 1], fields[i, s, 2], 0)
            if source == drive_index:
                drive = v
            elif cmp_at[source] and v > tbprd:
                return c_compare
        if drive < 0 or drive >= valid.shape[0] or not valid[drive]:
            return c_drive
        rx[i, RX_LAST_COUNTER] = c
        rx[i, RX_LAST_TICK] = tick
        if not command:
            return c_ok
        rx[i, RX_COMMAND_TICK] = tick
        for s in range(n_fields):
            source = fields[i, s, 0]
            if source >= 0 and source != drive_index:
                cmd[source] = _field(x, fields[i, s, 1], fields[i, s, 2], 0)
        got[i] = drive
        for f in range(n_pwm):
            if got[f] < 0:
                return c_ok
        return c_ok + complete

    return closure_kernel(take)


def make_pwm_take(lay: NodeLayout, tbprd: int, drive_index: int, cmp_indices: Sequence[int],
                  drives: Sequence[int]) -> Callable:
    """The compiled check and take of one PWM frame by the plant node.

    Parameters
    ----------
    lay : NodeLayout
        The protocol (:func:`layout`, with the plant's ``pwm_out`` indices as sources).
    tbprd : int
        The firmware's ePWM period: a larger compare value is refused (``compare``).
    drive_index : int
        The index of the driver state in ``pwm_out``.
    cmp_indices : sequence of int
        The indices of the compare values in ``pwm_out``.
    drives : sequence of int
        The driver states the driver has (another is refused: ``drive``).

    Returns
    -------
    callable
        ``take(data, dlc, i, tick, expected, rx, cmd, got, command) -> code`` (:data:`PWM_TAKE_CODES`,
        plus :data:`TAKE_COMPLETE` when every PWM frame was accepted in the period): ``i`` the frame's row
        in ``rx``, ``expected`` as :func:`make_take`'s; when accepted and ``command``, its compare values
        and direction pins are written into ``cmd`` (``pwm_out`` layout), its driver state into ``got[i]``
        (-1: no frame of that row accepted this period) and ``tick`` into its :data:`RX_COMMAND_TICK`;
        without ``command`` (a frame seen while waiting for the peer) it only takes its counter slot.
    """
    is_cmp = np.zeros(max(int(lay.pwm_fields[:, :, 0].max()), *cmp_indices) + 1, np.int64)
    is_cmp[list(cmp_indices)] = 1
    valid = np.zeros(max(drives) + 1, np.int64)
    valid[list(drives)] = 1
    return _pwm_take_kernel(lay.pwm_length.tobytes(), lay.pwm_fields.tobytes(), lay.pwm_fields.shape,
                            _pwm_counter_fields(lay).tobytes(), lay.id_bytes.tobytes(), len(lay.enc_ids),
                            int(tbprd), int(drive_index), is_cmp.tobytes(), valid.tobytes())


@cache
def _drive_kernel(plant_step, n_pwm: int, drive_index: int, rank: tuple[int, ...]):
    ranks = np.array(rank, np.int64)

    def drive(got, rx, k, cmd_timeout, safe_drive, cmd, out, record_drive, state, coef, work, pdir,
              inv_tbprd, counts):
        best = -1  # the strongest driver state among the period's frames (brake over coast over drive)
        for f in range(n_pwm):
            g = got[f]
            if g >= 0 and (best < 0 or ranks[g] > ranks[best]):
                best = g
        if best >= 0:
            cmd[drive_index] = best
        lost = 0
        for f in range(n_pwm):
            if k - rx[f, RX_COMMAND_TICK] > cmd_timeout:
                lost |= 1 << f
        for i in range(cmd.shape[0]):
            out[i] = cmd[i]
        if lost:
            out[drive_index] = safe_drive
        if 0 <= k < record_drive.shape[0]:
            record_drive[k] = out[drive_index]
        plant_step(state, coef, work, pdir, out, inv_tbprd, counts)
        return 2 * lost + (best >= 0)

    return closure_kernel(drive)


def make_drive(plant_step: Callable, lay: NodeLayout, drive_index: int, rank: Mapping[int, int]) -> Callable:
    """The compiled rest of the plant node's period: the driver's command and the plant step.

    Parameters
    ----------
    plant_step : kernel
        The plant's step (:class:`hil.loop.LoopPlant`).
    lay : NodeLayout
        The protocol.
    drive_index : int
        The index of the driver state in ``pwm_out``.
    rank : mapping of int to int
        Per driver state its strength: the strongest of a period's frames is commanded.

    Returns
    -------
    callable
        ``drive(got, rx, k, cmd_timeout, safe_drive, cmd, out, record_drive, state, coef, work, pdir,
        inv_tbprd, counts) -> 2 * lost + heard``: the driver state of the period's frames into ``cmd``;
        ``lost``, the bit mask of the PWM frames whose last command taken (:data:`RX_COMMAND_TICK`) is
        more than ``cmd_timeout`` periods before ``k`` (the driver then applies ``safe_drive``);
        ``heard``, whether any frame was accepted; ``out`` gets what the plant steps on, recorded in
        ``record_drive[k]`` when inside it.
    """
    ranks = [-1] * (max(rank) + 1)
    for state, r in rank.items():
        ranks[state] = r
    return _drive_kernel(plant_step, len(lay.pwm_ids), int(drive_index), tuple(ranks))


@cache
def _encode_kernel(enc_length: bytes, enc_counts: bytes, counts_shape: tuple, enc_counter: bytes,
                   id_bytes: bytes):
    lengths = _ints(enc_length)
    fields = _ints(enc_counts, *counts_shape)
    counter_f = _ints(enc_counter, -1, 3)
    idb = _ints(id_bytes, -1, 2)
    table = _crc_table()
    n_enc, slots = fields.shape[0], fields.shape[1]

    def encode(counts, k, payloads):
        counter = k % COUNTER_MOD
        for f in range(n_enc):
            x = (counter & counter_f[f, 1]) << counter_f[f, 0]
            for s in range(slots):
                j = fields[f, s, 0]
                if j >= 0:
                    x |= (counts[j] & fields[f, s, 2]) << fields[f, s, 1]  # the low 24 bits, two's complement
            _seal(payloads[f], x, lengths[f], idb[f, 0], idb[f, 1], table)
        return counter

    return closure_kernel(encode)


def make_encode(lay: NodeLayout) -> Callable:
    """The compiled ENCODER payloads of a period, as :class:`hil.protocol.FrameCodec` encodes them.

    Returns
    -------
    callable
        ``encode(counts, k, payloads) -> counter``: each frame's counts (int64 per joint, their low 24 bits)
        and the counter of period ``k`` (returned) with the checksum, written into ``payloads`` (a tuple of
        the ENCODER frames' data, uint8 views, in place).
    """
    return _encode_kernel(lay.enc_length.tobytes(), lay.enc_counts.tobytes(), lay.enc_counts.shape,
                          lay.enc_counter.tobytes(), lay.id_bytes.tobytes())
