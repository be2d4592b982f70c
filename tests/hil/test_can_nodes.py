"""The CAN nodes' content checks: frames a node refuses keep the period's slot; implausible encoder jumps."""

from __future__ import annotations

import itertools
import math

import can
import numpy as np
import pytest

from firmware.model import NOMINAL
from firmware.registry import make_firmware
from hardware.driver import DRIVE_ON
from hil.nodes import FirmwareNode, PlantNode, encoder_jump_limits
from hil.protocol import CLEAR_KEY, FrameCodec, load_database
from plant.robot import PlantParams, initial_state, pack, plant_step

_chan = itertools.count()
TBPRD = 3750


@pytest.fixture(scope="module")
def fw():
    return make_firmware("pid", "fixed")


@pytest.fixture
def buses():
    ch = f"nodes-{next(_chan)}"
    node, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    yield node, peer
    node.shutdown()
    peer.shutdown()


def _codec(name: str) -> FrameCodec:
    return FrameCodec(load_database().get_message_by_name(name))


def _send(bus: can.BusABC, codec: FrameCodec, counter: int, **values: int) -> None:
    bus.send(codec.encode(counter=counter, **values))


def test_pwm_compare_out_of_range_keeps_the_periods_slot(buses) -> None:
    node_bus, peer = buses
    pln = PlantNode(node_bus, PlantParams.default(), tbprd=TBPRD)
    pwm = _codec("PWM")
    _send(peer, pwm, 0, Cmp1=TBPRD + 1, Dir1=1, Cmp2=0, Dir2=0, Drive=DRIVE_ON)
    _send(peer, pwm, 0, Cmp1=TBPRD // 2, Dir1=1, Cmp2=TBPRD // 5, Dir2=0, Drive=DRIVE_ON)
    assert pln.step(0, timeout=1.0)  # the genuine frame of period 0 is taken
    assert (*pln.duty, pln.command[1], pln.drive) == (0.5, pytest.approx(0.2), 1, DRIVE_ON)
    st_pwm = pln.rx.stats["PWM"]
    assert st_pwm["compare"] == 1 and st_pwm["ok"] == 1 and st_pwm["repeated"] == 0 and st_pwm["range"] == 0


def test_the_plant_publishes_each_prepared_sample_once(buses) -> None:
    """The tick only sends what the preparation encoded: the counts of period k, with counter k."""
    node_bus, peer = buses
    pln = PlantNode(node_bus, PlantParams.default(), tbprd=TBPRD, n_record=4)
    with pytest.raises(RuntimeError, match="no sample prepared"):
        pln.publish()
    pln.counts[:] = (5, -7)
    pln.prepare_sample(3)
    pln.counts[:] = (0, 0)  # a step after the preparation does not change what goes out
    pln.publish()
    got = peer.recv(1.0)
    assert got is not None
    values = load_database().get_message_by_name("ENCODER").decode(got.data, scaling=False)
    assert (values["Counter"], values["Count1"], values["Count2"]) == (3, 5, -7)
    assert pln.sent["ENCODER"] == 1 and list(pln.record_counts[3]) == [5, -7]
    with pytest.raises(RuntimeError, match="no sample prepared"):
        pln.publish()


def test_clear_fault_with_a_wrong_key_keeps_the_slot(fw, buses) -> None:
    node_bus, peer = buses
    fwn = FirmwareNode(node_bus, fw)
    clear, enc = _codec("CLEAR_FAULT"), _codec("ENCODER")
    _send(peer, clear, 0, Key=CLEAR_KEY ^ 0xFF)
    _send(peer, clear, 0, Key=CLEAR_KEY)
    _send(peer, enc, 0, Count1=0, Count2=0)
    assert fwn.step(0, timeout=1.0)
    st_clear = fwn.rx.stats["CLEAR_FAULT"]
    assert fwn.clears == 1 and st_clear["key"] == 1 and st_clear["ok"] == 1 and st_clear["repeated"] == 0


def test_jump_limits_follow_supply_motor_and_encoder() -> None:
    """No-load speed V / K_b of each motor, through the gear, in counts of each encoder, x2 + 1 count."""
    dt = 1e-3
    joint1 = 24.0 / NOMINAL["Kb1"] / NOMINAL["n1"] * 14400 / (2 * math.pi) * dt  # encoder on link 1
    joint2 = 24.0 / NOMINAL["Kb2"] * 2000 / (2 * math.pi) * dt  # encoder on motor 2
    assert (round(joint1, 2), round(joint2, 2)) == (16.97, 173.62)
    assert encoder_jump_limits(dt) == (math.ceil(2 * joint1) + 1, math.ceil(2 * joint2) + 1) == (35, 349)
    assert encoder_jump_limits(2 * dt, margin=1.0) == (math.ceil(2 * joint1) + 1, math.ceil(2 * joint2) + 1)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="margin"):
            encoder_jump_limits(dt, margin=bad)


@pytest.mark.parametrize("payload_kg", [0.0, 0.5])
@pytest.mark.parametrize("direction", [0, 1])
def test_no_real_motion_reaches_the_jump_limit(payload_kg: float, direction: int) -> None:
    """Full 24 V drive from rest (one direction gravity-assisted), and the coasting fall: well inside."""
    params = PlantParams.default(payload_kg=payload_kg)
    pcoef = pack(params)
    limits = np.array(encoder_jump_limits(params.dt))
    for duty, enable in ((1.0, True), (0.0, False)):
        state, counts = initial_state(params), np.zeros(2, np.int64)
        peak = np.zeros(2, np.int64)
        for _ in range(1500):
            before = counts.copy()
            plant_step(state, pcoef, duty, direction, duty, direction, enable, counts)
            peak = np.maximum(peak, np.abs(counts - before))
        assert np.all(peak < 0.65 * limits), (duty, peak, limits)


def test_encoder_jump_beyond_any_motor_is_rejected_not_applied(fw, buses) -> None:
    node_bus, peer = buses
    fwn = FirmwareNode(node_bus, fw, n_record=4)
    enc = _codec("ENCODER")
    _send(peer, enc, 0, Count1=0, Count2=0)
    assert fwn.step(0, timeout=1.0)
    _send(peer, enc, 1, Count1=10_000, Count2=0)
    assert not fwn.step(1, timeout=0.05)  # rejected: the ISR runs with rx_ok False on the last counts
    assert fwn.counts == [0, 0] and fwn.missed == 1
    assert fwn.rx.stats["ENCODER"]["implausible"] == 1 and fwn.rx.stats["ENCODER"]["ok"] == 1
    volts = fwn.record_dbg[:2, 4:6]
    assert np.all(np.abs(volts[1] - volts[0]) < 1.0)  # not the 25 V swing of an applied +10,000 counts
    # the slot of period 1 stays free: the genuine frame, arriving late in the same period, is taken
    _send(peer, enc, 1, Count1=3, Count2=-7)
    assert fwn.step(1, timeout=1.0) and fwn.counts == [3, -7]


def test_encoder_jump_limit_is_exact_and_scales_with_elapsed_periods(fw, buses) -> None:
    node_bus, peer = buses
    fwn = FirmwareNode(node_bus, fw)
    lim1, lim2 = fwn.jump_limit
    enc = _codec("ENCODER")
    c1, c2 = 0, 0
    _send(peer, enc, 0, Count1=c1, Count2=c2)
    assert fwn.step(0, timeout=1.0)
    # (period, jump1, jump2 from the last accepted counts, accepted): the limit is per period elapsed since
    # the last accepted sample (a rejected one or a missing one leaves the reference where it was)
    steps = [(1, lim1, -lim2, True), (2, lim1 + 1, 0, False), (3, 0, -2 * lim2 - 1, False),
             (4, -3 * lim1, 3 * lim2, True), (5, 0, 0, True), (9, 4 * lim1, 0, True),
             (10, -lim1 - 1, 0, False), (11, -2 * lim1, -2 * lim2, True)]
    for k, j1, j2, accepted in steps:
        _send(peer, enc, k, Count1=c1 + j1, Count2=c2 + j2)
        assert fwn.step(k, timeout=1.0 if accepted else 0.05) == accepted, k
        if accepted:
            c1, c2 = c1 + j1, c2 + j2
        assert fwn.counts == [c1, c2], k
    assert fwn.rx.stats["ENCODER"]["implausible"] == 3
