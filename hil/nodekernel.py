"""The firmware node's period, compiled: its ENCODER checks, the ISR and its PWM payloads in two kernels.

A real-time tick in one process is the plant's sample out and the firmware's answer (:mod:`hil.pacing`):
the receiver's checks of the ENCODER frames, the ISR and the packing of the PWM frames. Interpreted, that
answer is most of the tick, and a longer tick catches more of the host's stalls. These kernels are the same
rules compiled, for the frames of each period; everything else a node receives (CLEAR_FAULT, frames of
other nodes, unknown IDs, frames of the wrong format) still goes through :class:`hil.protocol.Receiver`.

- :func:`make_take`: one ENCODER frame, by :meth:`hil.protocol.Receiver.check`'s rules in its order (DLC,
  checksum, counter: repeated, late, stale; then the node's plausibility check of the counts, and only then
  the counter slot) and, when accepted, the node's action (:meth:`hil.nodes.FirmwareNode._take`): each
  joint's count extended from its 24 bits, the frame marked fresh for the period's sample.
- :func:`make_finish`: the period's end (:meth:`hil.nodes.FirmwareNode._period`): the sample, the ISR, the
  PWM payloads with their checksums, the record.

:class:`hil.protocol.Receiver` and :class:`hil.protocol.FrameCodec` are the reference. The kernels are their
compiled twin, as the C firmware is the Python one's, and ``tests/hil/test_node_kernel.py`` proves them
equal: random streams of frames (corrupted, repeated, late, stale, jumping, foreign) through a node of each
kind, with the same counters, counts, ISR state and frame bytes after every period. :func:`layout` says
which protocols the kernels cover; a node on any other falls back to the reference.

State (``rx``, int64 ``[frames, RX_COLUMNS]``, one row per ENCODER frame of the protocol): the last accepted
counter (-1: none yet), its tick, the counter window (:meth:`hil.protocol.Receiver.counter_window`, capped
at :data:`NO_RESYNC`), and the tick and counter of the frame accepted for the period's sample (-1: none).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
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

NO_RESYNC = 1 << 62
"""The counter window of a message that never resyncs (:meth:`hil.protocol.Receiver.counter_window`
``inf``): longer than any run's ticks."""

TAKE_CODES = ("ok", "dlc", "checksum", "repeated", "late", "stale", "implausible")
"""What :func:`make_take`'s kernel returns, by code: accepted, or the rejection reason of
:data:`hil.protocol.REASONS` it counts."""

TAKE_COMPLETE = 16
"""Added to :func:`make_take`'s code when the accepted frame completed the period's sample (every ENCODER
frame accepted, one counter, within one period of each other: :meth:`hil.nodes.FirmwareNode._sample`)."""

SOURCE_COUNTER = -1
"""Source of a PWM field that carries the frame's rolling counter (others: an index of ``pwm_out``)."""


def _crc_table() -> np.ndarray:
    return np.array(CRC8_TABLE, np.int64)


@dataclass(frozen=True)
class NodeLayout:
    """Where the firmware node's frames keep their signals, as the kernels read and write them.

    Attributes
    ----------
    enc_ids : tuple of int
        The ENCODER frame IDs, in the protocol's order (the rows of the ``rx`` state).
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
        hi)``: its source (an index of ``pwm_out``, or :data:`SOURCE_COUNTER`), its place, and the raw range
        a value must be in (the DBC's, as :class:`hil.protocol.FrameCodec` checks it); source -2: unused.
    id_bytes : ndarray
        int64 ``[enc + pwm frames, 2]``: each frame ID's two checksum bytes (little-endian), ENCODER first.
    """

    enc_ids: tuple[int, ...]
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


def layout(enc: Sequence[JointFrame], pwm: Sequence[JointFrame], receiver: Receiver,
           pwm_source: Callable[[int, str], int | None]) -> NodeLayout | None:
    """The kernels' view of a protocol's ENCODER and PWM frames, or ``None`` when they cannot run it.

    Covered: standard 11-bit IDs, frames of at most 8 bytes that :func:`hil.protocol.compile_raw_codec`
    compiles with little-endian signals; ENCODER frames of exactly ``Count<j>`` (24 bits, signed) for their
    joints, a 4-bit ``Counter`` and the last-byte ``Checksum``, which the receiver decodes raw; PWM frames
    of exactly ``Drive``, ``Cmp<j>`` and ``Dir<j>`` for their own joints (each unsigned, with its DBC range
    inside its bits), ``Counter`` and the last-byte ``Checksum``. That is the study's DBC and every one
    :mod:`hil.dbcgen` generates.

    Parameters
    ----------
    enc, pwm : sequence of JointFrame
        The protocol's ENCODER and PWM frames (:func:`hil.protocol.joint_frames`).
    receiver : Receiver
        The node's receiver (its counter window per message, and whether it decodes a message raw).
    pwm_source : callable
        ``(PWM frame's index in pwm, signal name)`` -> the index in the ISR's ``pwm_out`` that the node
        sends in that signal of that frame, or ``None`` when it sends none there.
    """
    if any(not 0 <= f.frame_id <= 0x7FF or f.message.is_extended_frame for f in (*enc, *pwm)):
        return None
    slots = max(len(f.joints) for f in enc)
    enc_counts = np.full((len(enc), slots, 4), -1, np.int64)
    enc_counter = np.zeros((len(enc), 3), np.int64)
    for i, frame in enumerate(enc):
        m = frame.message
        fields = _little_fields(compile_raw_codec(m))
        if fields is None or receiver.compiled.get(m.name) is None:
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
        enc_ids=tuple(f.frame_id for f in enc),
        enc_length=np.array([f.message.length for f in enc], np.int64),
        enc_counts=enc_counts, enc_counter=enc_counter,
        pwm_length=np.array([f.message.length for f in pwm], np.int64), pwm_fields=pwm_fields,
        id_bytes=np.array([(i & 0xFF, i >> 8) for i in ids], np.int64))


def new_rx_state(lay: NodeLayout, receiver: Receiver) -> np.ndarray:
    """Power-up ``rx`` state: nothing accepted yet, each frame's counter window from ``receiver``."""
    rx = np.full((len(lay.enc_ids), RX_COLUMNS), -1, np.int64)
    for i, fid in enumerate(lay.enc_ids):
        w = receiver.counter_window(fid)
        rx[i, RX_WINDOW] = NO_RESYNC if w >= NO_RESYNC else int(w)
    rx[:, RX_LAST_TICK] = 0
    return rx


@kernel
def _field(x, shift, mask, sign):
    """A signal's raw value in the payload's read ``x`` (:class:`hil.protocol.RawCodec`'s rule)."""
    return (((x >> shift) & mask) ^ sign) - sign


@cache
def _take_kernel(enc_length: bytes, enc_counts: bytes, counts_shape: tuple, enc_counter: bytes,
                 id_bytes: bytes, jump: tuple[int, ...]):
    lengths = np.frombuffer(enc_length, np.int64).copy()
    fields = np.frombuffer(enc_counts, np.int64).reshape(counts_shape).copy()
    counter_f = np.frombuffer(enc_counter, np.int64).reshape(-1, 3).copy()
    idb = np.frombuffer(id_bytes, np.int64).reshape(-1, 2).copy()
    limit = np.array(jump, np.int64)
    table = _crc_table()
    slots = fields.shape[1]
    half, wrap = 1 << (COUNT_BITS - 1), (1 << COUNT_BITS) - 1
    c_ok, c_dlc, c_crc, c_rep, c_late, c_stale, c_jump = range(len(TAKE_CODES))
    mod, half_mod = COUNTER_MOD, COUNTER_MOD // 2
    complete = TAKE_COMPLETE

    def take(data, dlc, i, tick, expected, rx, counts):
        n = lengths[i]
        if dlc != n or len(data) != n:
            return c_dlc
        crc = 0xFF
        crc = table[crc ^ idb[i, 0]]
        crc = table[crc ^ idb[i, 1]]
        for b in range(n - 1):
            crc = table[crc ^ data[b]]
        if (crc ^ 0xFF) != data[n - 1]:
            return c_crc
        x = 0  # the payload's little-endian read (bit 63 wraps to the sign; no field reads it as such)
        for b in range(n):
            x |= np.int64(data[b]) << (8 * b)
        c = _field(x, counter_f[i, 0], counter_f[i, 1], counter_f[i, 2])
        last = rx[i, RX_LAST_COUNTER]
        has = last >= 0
        since = tick - rx[i, RX_LAST_TICK] if has else tick + 1
        recent = has and since < rx[i, RX_WINDOW]
        if recent and c == last:
            return c_rep
        if expected >= 0:
            if c != expected % mod:
                return c_late
        elif recent and (c - last) % mod >= half_mod:
            return c_stale
        step = (c - (last if has else -1)) % mod
        periods = max(since, step, 1)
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
    lengths = np.frombuffer(pwm_length, np.int64).copy()
    fields = np.frombuffer(pwm_fields, np.int64).reshape(fields_shape).copy()
    idb = np.frombuffer(id_bytes, np.int64).reshape(-1, 2).copy()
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
            out = payloads[f]
            n = lengths[f]
            crc = 0xFF
            crc = table[crc ^ idb[n_enc + f, 0]]
            crc = table[crc ^ idb[n_enc + f, 1]]
            for b in range(n - 1):
                byte = (x >> (8 * b)) & 0xFF
                out[b] = byte
                crc = table[crc ^ byte]
            out[n - 1] = crc ^ 0xFF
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

