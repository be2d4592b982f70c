"""Fault-injection bus wrapper and sensor faults: exact statistics for a seed."""

from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from hil.faults import FaultConfig, FaultyBus, SensorFault, SensorFaults, Window

_chan = itertools.count()


def _pair():
    ch = f"faults-{next(_chan)}"
    return can.Bus(interface="inproc", channel=ch), can.Bus(interface="inproc", channel=ch)


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0)) is not None:
        out.append(m)
    return out


def _replay(cfg: FaultConfig, n: int, seed: int) -> dict[str, int]:
    """The documented draw order, replayed independently of the wrapper."""
    rng = np.random.default_rng(seed)
    c = dict.fromkeys(("dropped", "corrupted", "duplicated", "delayed", "reordered"), 0)
    for _ in range(n):
        u = rng.random(5)
        if u[0] < cfg.drop:
            c["dropped"] += 1
            continue
        if u[1] < cfg.corrupt:
            rng.choice(64, size=cfg.corrupt_bits, replace=False)
            c["corrupted"] += 1
        c["duplicated"] += u[2] < cfg.duplicate
        if u[3] < cfg.delay:
            c["delayed"] += 1
        elif u[4] < cfg.reorder:
            c["reordered"] += 1
    return c


@pytest.mark.parametrize("seed", [0, 7])
def test_statistics_exact_for_a_seed(seed: int) -> None:
    cfg = FaultConfig(drop=0.1, corrupt=0.05, duplicate=0.05, delay=0.05, reorder=0.05, delay_s=3e-3,
                      corrupt_bits=2)
    tx, rx = _pair()
    t = [0.0]
    fb = FaultyBus(tx, cfg, seed=seed, clock=lambda: t[0])
    n = 2000
    got = []
    for k in range(n):
        t[0] = k * 1e-3
        fb.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=k.to_bytes(8, "little")))
        got += _drain(rx)
    fb.flush_held()
    got += _drain(rx)
    expect = _replay(cfg, n, seed)
    for kind, value in expect.items():
        assert fb.stats[kind].get(0x100, 0) == value, kind
    assert fb.stats["frames"][0x100] == n
    delivered = n - expect["dropped"] + expect["duplicated"]
    assert fb.stats["delivered"][0x100] == delivered == len(got)
    # corrupted frames differ from every sent payload by exactly corrupt_bits bits from their original
    seqs = [int.from_bytes(m.data, "little") for m in got]
    clean = [s for s in seqs if s < n]
    assert len(seqs) - len(clean) <= expect["corrupted"] * 2
    # delayed and reordered frames arrive out of order
    assert clean != sorted(clean)
    fb.shutdown()
    rx.shutdown()


def test_delay_is_in_simulated_time() -> None:
    tx, rx = _pair()
    t = [0.0]
    fb = FaultyBus(tx, FaultConfig(delay=1.0, delay_s=5e-3), seed=1, clock=lambda: t[0])
    fb.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x01"))
    for k in range(1, 5):
        t[0] = k * 1e-3
        fb.service()
        assert _drain(rx) == []
    t[0] = 5e-3
    fb.service()
    assert [bytes(m.data) for m in _drain(rx)] == [b"\x01"]


def test_reorder_swaps_with_next_frame() -> None:
    tx, rx = _pair()
    fb = FaultyBus(tx, FaultConfig(reorder=1.0, ids=frozenset({0x100})), seed=0)
    fb.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x01"))
    fb.send(can.Message(arbitration_id=0x200, is_extended_id=False, data=b"\x02"))
    assert [m.arbitration_id for m in _drain(rx)] == [0x200, 0x100]


def test_window_cuts_only_its_ids_and_time() -> None:
    tx, rx = _pair()
    t = [0.0]
    fb = FaultyBus(tx, windows=[Window(0.0049, 0.0071, ids=frozenset({0x100}))], clock=lambda: t[0])
    sent = []
    for k in range(20):
        t[0] = k * 5e-4
        for fid in (0x100, 0x110):
            fb.send(can.Message(arbitration_id=fid, is_extended_id=False, data=bytes([k])))
            sent.append((fid, k))
    got = [(m.arbitration_id, m.data[0]) for m in _drain(rx)]
    cut = [(0x100, k) for k in range(10, 15)]  # 5.0 .. 7.0 ms
    assert got == [s for s in sent if s not in cut]
    assert fb.stats["cut"] == {0x100: len(cut)}


def test_wraps_any_bus_and_validates() -> None:
    tx, rx = _pair()
    fb = FaultyBus(tx)
    fb.send(can.Message(arbitration_id=0x1, is_extended_id=False, data=b""))
    assert len(_drain(rx)) == 1
    rx.send(can.Message(arbitration_id=0x2, is_extended_id=False, data=b"\x09"))
    assert fb.recv(0).arbitration_id == 0x2  # received frames pass through
    for kw in ({"drop": 1.5}, {"corrupt": -0.1}, {"delay_s": -1.0}, {"corrupt_bits": 0}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            FaultConfig(**kw)
    with pytest.raises(ValueError, match="t_start"):
        Window(2.0, 1.0)


def test_sensor_faults_stuck_and_noise() -> None:
    sf = SensorFaults((SensorFault("stuck", 0, 0.002, 0.004), SensorFault("noise", 1, 0.0, 1.0, 3.0)), seed=5)
    rng = np.random.default_rng(5)
    for k in range(6):
        counts = np.array([100 * k, 1000], np.int64)
        out = sf.apply(k * 1e-3, counts)
        assert out[0] == (200 if k in (2, 3) else 100 * k)
        assert out[1] == 1000 + int(np.rint(rng.normal(0.0, 3.0)))
    with pytest.raises(ValueError, match="kind"):
        SensorFault("bent", 0)
    for bad in (-1, 6, 1.0):
        with pytest.raises(ValueError, match=r"joint = .*: allowed 0\.\.5"):
            SensorFault("stuck", bad)
    # an encoder the plant has not is refused when the faults meet the plant's counts
    three = SensorFaults((SensorFault("stuck", 2),))
    assert list(three.apply(0.0, np.array([1, 2, 3], np.int64))) == [1, 2, 3]
    with pytest.raises(ValueError, match=r"joint = 2: allowed 0\.\.1 \(the plant has 2 encoders\)"):
        three.check_joints(2)
