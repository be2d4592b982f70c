"""The HIL loop over CAN for an arm of more joints: the 3-joint D-H arm (arms/dh3dof.toml, its helix task)
over python-can's virtual bus, bit for bit with the direct loop; its frames and bus load; a period split over
two ENCODER and two PWM frames (the multi-frame rules of hil/nodes.py); and the 2-joint protocol unchanged."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import can
import numpy as np
import pytest

from firmware.isr import FAULT_WATCHDOG, SYS_COUNTS, WATCHDOG_TICKS
from firmware.peripherals import TBPRD
from firmware.registry import make_firmware
from hardware.driver import DRIVE_BRAKE, DRIVE_COAST, DRIVE_ON
from hil import logs
from hil.busload import bus_load, frame_bits, protocol_frames, report
from hil.canrun import run_can, run_node
from hil.faults import FaultConfig, SensorFault, SensorFaults, Window
from hil.loop import loop_plant, simulate
from hil.nodes import (
    ENCODER_JUMP_MARGIN,
    UNCHECKED_JUMP,
    FirmwareNode,
    PlantNode,
    encoder_jump_limits,
    no_load_link_speeds,
)
from hil.protocol import PWM_ID, FrameCodec, joint_frames, load_database, protocol_database
from hil.scenario import parse_scenario
from hil.system import load_system
from plant.armfile import ARMS_DIR

DH3 = ARMS_DIR / "dh3dof.toml"
SECONDS = 0.6
N = round(SECONDS * 1e3)
FIELDS = ("q_des", "q_true", "q_meas", "volts", "fault")
ENCODER2, PWM2 = 0x101, 0x111
_chan = itertools.count()


def _channel() -> str:
    return f"njoint-{next(_chan)}"


@pytest.fixture(scope="module")
def dh3():
    return load_system(DH3)


@pytest.fixture(scope="module")
def fw(dh3):
    return dh3.firmware("pid", "fixed", feedforward=False, fc_hz=15.9155)


@pytest.fixture(scope="module")
def direct(fw, dh3):
    return simulate(fw, None, dh3.arm, SECONDS)


def _same(a, b, upto: int | None = None) -> None:
    for f in FIELDS:
        x, y = getattr(a, f)[:upto], getattr(b, f)[:upto]
        assert x.shape == y.shape and np.array_equal(x, y), f


# ------------------------------------------------------------------------------------------- the whole run
def test_three_joints_over_the_virtual_bus_equal_the_direct_loop_bit_for_bit(fw, dh3, direct) -> None:
    res = run_can(fw, None, dh3.arm, SECONDS, interface="virtual", channel=_channel())
    _same(direct, res.trace)
    assert res.trace.q_true.shape == (N, 3) and np.array_equal(res.counts, direct.counts)
    s = res.summary
    assert s["joints"] == 3 and s["ticks"] == N and s["stop_reason"] == "completed"
    # two ENCODER and two PWM frames per period, the heartbeat every 100 periods
    assert s["bus"]["frames_by_id"] == {"0x100": N, "0x101": N, "0x110": N, "0x111": N, "0x700": N // 100}
    assert s["frames"]["sent"] == {"PWM": N, "PWM2": N, "STATUS": N // 100, "ENCODER": N, "ENCODER2": N,
                                   "CLEAR_FAULT": 0}
    for node, names in (("firmware", ("ENCODER", "ENCODER2")), ("plant", ("PWM", "PWM2"))):
        for name in names:
            st = s["frames"]["received"][node][name]
            assert st["ok"] == N and sum(st.values()) == N, (node, name)
    assert s["watchdog"]["encoder_periods_missed"] == 0 and not s["watchdog"]["firmware_events"]
    # the bus load of the 3-joint protocol: 2 x 8-byte and 2 x 6-byte frames at 1 kHz, STATUS at 10 Hz
    expect = ((2 * frame_bits(8) + 2 * frame_bits(6)) * 1000 + frame_bits(6) * 10) / 1e6
    assert s["bus"]["load_protocol"] == pytest.approx(expect, rel=1e-12) == pytest.approx(0.50115)
    assert s["bus"]["load_protocol"] == bus_load(protocol_frames(protocol_database(3)).values())
    assert s["bus"]["load_measured"] == pytest.approx(expect, rel=1e-9)  # every frame was on the bus
    assert "total 50.11 % (fits)" in report(n_joints=3)


def test_three_joints_in_two_nodes_of_their_own_equal_the_direct_loop(fw, dh3, direct,
                                                                      in_two_threads) -> None:
    """run_node per role, in two threads on one virtual channel (as two processes would be)."""
    ch, seconds = _channel(), 0.3
    out = in_two_threads(lambda role: run_node(role, fw, None, dh3.arm, seconds, interface="virtual",
                                               channel=ch, peer_timeout_s=5.0))
    n = round(seconds * 1e3)
    plant, firmware = out["plant"], out["firmware"]
    assert plant.summary["stop_reason"] == firmware.summary["stop_reason"] == "completed"
    assert np.array_equal(plant.trace.q_true, direct.q_true[:n]) and plant.trace.q_des.shape == (n, 3)
    assert np.array_equal(plant.counts, direct.counts[:n])
    dbg = firmware.extra["dbg"].astype(np.float64)
    assert dbg.shape == (n, len(fw.layout.dbg))
    assert np.array_equal(dbg[:, 0:3], direct.q_des[:n]) and np.array_equal(dbg[:, 6:9], direct.volts[:n])
    assert firmware.summary["frames"]["received"]["firmware"]["ENCODER2"]["ok"] == n
    assert plant.summary["frames"]["received"]["plant"]["PWM2"]["ok"] == n
    assert firmware.summary["bus"]["load_protocol"] == pytest.approx(0.50115)


def test_a_real_time_plant_tick_does_not_wait_for_its_own_answer(in_two_threads) -> None:
    """A real-time plant tick publishes its sample; the answer is awaited in the slack after it (until the
    pacer spins for the next instant), not in the tick, and not given up at once.

    Over python-can's virtual bus a one-process plant does not wait at all (receive timeout 0). Were the
    node's plant to look for the answer to its counts with that timeout, the firmware (another thread here,
    another process in use) could not have answered yet, and the plant would hold its command every period.
    """
    fw2, ch, seconds = make_firmware("pid", "fixed"), _channel(), 0.3
    out = in_two_threads(lambda role: run_node(role, fw2, seconds=seconds, mode="realtime",
                                               interface="virtual", channel=ch, peer_timeout_s=5.0,
                                               overrun_budget=10**6, host_floor_s=0))
    n = round(seconds * 1e3)
    plant = out["plant"].summary
    assert plant["stop_reason"] == "completed" and plant["ticks"] == n
    assert plant["frames"]["received"]["plant"]["PWM"]["ok"] >= 0.5 * n  # 0 of n with no wait
    assert {"prepare_p50_us", "prepare_late"} <= set(plant["pacing"])  # the step and the wait, in the slack


def test_node_logs_stamp_each_frame_with_its_period_and_keep_the_fault_counts(tmp_path: Path,
                                                                            in_two_threads) -> None:
    """Both nodes log their frames: a PWM frame carries the same time (its period's) in the firmware's log,
    which sent it, and in the plant's, which took it in the slack after its tick; a logging node still
    reports and flushes its bus faults."""
    fw2, ch, seconds = make_firmware("pid", "fixed"), _channel(), 0.1
    faults = FaultConfig(drop=0.05)
    out = in_two_threads(lambda role: run_node(role, fw2, seconds=seconds, interface="virtual", channel=ch,
                                               peer_timeout_s=5.0,
                                               # a firmware missing a dropped sample answers long before
                                               # the plant would give its answer up
                                               rx_timeout_s=0.02 if role == "firmware" else 1.0,
                                               log=tmp_path / f"{role}.asc",
                                               faults=faults if role == "plant" else None))
    assert out["plant"].summary["stop_reason"] == "completed"
    assert out["plant"].summary["frames"]["faults"]["plant"]["dropped"]  # some ENCODER frames dropped

    def pwm_times(role: str) -> list[float]:
        return [round(m.timestamp, 6) for m in logs.read_frames(tmp_path / f"{role}.asc")
                if m.arbitration_id == PWM_ID]

    sent = pwm_times("firmware")
    assert len(sent) == round(seconds * 1e3) and sent == pwm_times("plant")


def test_the_node_runner_takes_an_arm_file_and_controller_options(direct, tmp_path: Path, in_two_threads,
                                                                  capsys) -> None:
    """``python -m hil.canrun firmware|plant --plant FILE --option NAME=VALUE`` (here in two threads)."""
    from hil.canrun import main

    ch, seconds = _channel(), 0.2
    base = ["--seconds", str(seconds), "--interface", "virtual", "--channel", ch, "--plant", str(DH3),
            "--option", "feedforward=false", "--option", "fc_hz=15.9155", "--peer-timeout", "5"]
    codes = in_two_threads(lambda role: main([role, *base, "--out", str(tmp_path / role)]))
    assert codes == {"firmware": 0, "plant": 0}
    n = round(seconds * 1e3)
    assert np.array_equal(np.load(tmp_path / "plant.npz")["q_true"], direct.q_true[:n])
    assert np.array_equal(np.load(tmp_path / "firmware.npz")["dbg"][:, 6:9], direct.volts[:n])
    capsys.readouterr()
    # bad input: one line naming it, exit 2 (as dsptwin's commands)
    for argv, message in ((["firmware", "--option", "fc_hz"], "--option 'fc_hz': expected NAME=VALUE"),
                          (["plant", "--seconds", "-1"], "seconds = -1.0: must be in [0.001, 3600]")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"python -m hil.canrun {argv[0]}: error: {message}" in err, err


def test_a_three_joint_log_decodes_with_the_generated_protocol(fw, dh3, tmp_path: Path) -> None:
    path = tmp_path / "dh3.asc"
    res = run_can(fw, None, dh3.arm, 0.1, interface="virtual", channel=_channel(), log=path)
    frames = logs.read_frames(path)
    assert {m.arbitration_id for m in frames} == {0x100, 0x101, 0x110, 0x111, 0x700}
    db = protocol_database(3)
    enc2 = [db.decode_message(m.arbitration_id, bytes(m.data))
            for m in frames if m.arbitration_id == ENCODER2]
    assert [v["Count3"] for v in enc2] == res.counts[:, 2].tolist()
    pwm2 = [db.decode_message(m.arbitration_id, bytes(m.data), decode_choices=False)
            for m in frames if m.arbitration_id == PWM2]
    cmd = res.extra["firmware"].record_pwm
    assert [(v["Cmp3"], v["Dir3"], v["Drive"]) for v in pwm2] == [tuple(r) for r in cmd[:, 4:7].tolist()]
    # The whole log back as trajectories: every joint's counts, the firmware's angles, the ISR's outputs
    tr = logs.trajectory(path, dh3.board)
    assert np.array_equal(tr["counts"], res.counts)
    assert np.allclose(tr["t_enc"], np.arange(100) * 1e-3, atol=1e-6)
    assert np.allclose(tr["q"], res.trace.q_meas, atol=1e-4)  # the firmware's eQEP conversion, home included
    assert np.array_equal(tr["pwm"], cmd)
    with pytest.raises(ValueError, match=r"frames \['0x101', '0x111'\] belong to an arm with more joints "
                                         r"than the 2 of board"):
        logs.trajectory(path)  # the 2-DOF default would drop joint 3's frames


# --------------------------------------------------------------------------- one frame of the period lost
def test_a_dropped_encoder2_frame_makes_the_period_a_missing_sample(fw, dh3, direct) -> None:
    # a period from 0.2 s on in which joint 1 or 2 moved by a count: the one whose ENCODER2 frame is lost
    k0 = 200 + int(np.flatnonzero(np.any(direct.counts[200:, :2] != direct.counts[199:-1, :2], axis=1))[0])
    assert k0 < 300
    res = run_can(fw, None, dh3.arm, 0.3, interface="virtual", channel=_channel(),
                  windows={"plant": [Window(k0 * 1e-3, (k0 + 0.5) * 1e-3, frozenset({ENCODER2}))]})
    s = res.summary
    rx = s["frames"]["received"]["firmware"]
    assert s["frames"]["faults"]["plant"]["cut"] == {"0x101": 1}
    assert rx["ENCODER"]["ok"] == 300 and rx["ENCODER2"]["ok"] == 299  # ENCODER itself was fine
    assert s["watchdog"]["encoder_periods_missed"] == 1 and not s["watchdog"]["firmware_events"]
    _same(direct, res.trace, k0)  # identical up to the lost frame
    # no sample in period k0: the ISR held every joint's last counts, joints 1-2 included
    assert np.array_equal(res.trace.q_meas[k0], res.trace.q_meas[k0 - 1])
    assert not np.array_equal(direct.q_meas[k0], direct.q_meas[k0 - 1])
    assert np.all(res.trace.fault == 0)


def test_encoder2_lost_for_good_latches_the_watchdog_after_its_ticks(fw, dh3) -> None:
    k0 = 200
    res = run_can(fw, None, dh3.arm, 0.3, interface="virtual", channel=_channel(),
                  windows={"plant": [Window(k0 * 1e-3, 1.0, frozenset({ENCODER2}))]})
    s = res.summary
    (ev,) = s["watchdog"]["firmware_events"]
    # the k0-th period is the first without a sample, the WATCHDOG_TICKS-th such period latches
    assert ev["event"] == "latched" and ev["tick"] == k0 + WATCHDOG_TICKS - 1
    assert ev["fault_flags"] & FAULT_WATCHDOG
    assert s["watchdog"]["encoder_periods_missed"] == 100
    assert s["frames"]["received"]["firmware"]["ENCODER"]["ok"] == 300
    pwm = res.extra["firmware"].record_pwm
    assert np.all(pwm[ev["tick"]:, 6] == DRIVE_BRAKE) and np.all(pwm[ev["tick"]:, 0:6:2] == 0)
    assert np.all(res.extra["plant"].record_drive[ev["tick"]:] == DRIVE_BRAKE)
    assert len(s["after_latch_travel_deg"]) == 3  # per joint


def test_an_encoder_loss_scenario_cuts_both_encoder_frames(fw, dh3) -> None:
    sc = parse_scenario({"event": [{"at_s": 0.1, "kind": "encoder_loss", "duration_s": 0.05}]})
    res = run_can(fw, None, dh3.arm, 0.2, interface="virtual", channel=_channel(), windows=sc.windows(0.2))
    s = res.summary
    cut = s["frames"]["faults"]["plant"]["cut"]
    assert set(cut) == {"0x100", "0x101"} and cut["0x100"] == cut["0x101"] in (50, 51)  # 0.1 + 0.05 > 0.15
    assert s["watchdog"]["encoder_periods_missed"] == cut["0x100"]
    assert [e["event"] for e in s["watchdog"]["firmware_events"]] == ["latched"]


def test_pwm2_lost_holds_joint_3_then_the_driver_enters_its_safe_state(fw, dh3) -> None:
    k0 = 200
    res = run_can(fw, None, dh3.arm, 0.3, interface="virtual", channel=_channel(),
                  windows={"firmware": [Window(k0 * 1e-3, 1.0, frozenset({PWM2}))]})
    s, pln = res.summary, res.extra["plant"]
    assert s["frames"]["received"]["plant"]["PWM"]["ok"] == 300 and s["frames"]["received"]["plant"][
        "PWM2"]["ok"] == k0
    (ev,) = pln.events
    # the last PWM2 frame was period k0 - 1: the driver times out after cmd_timeout_ticks (20) periods
    assert ev == {"t": pytest.approx((k0 + 20) * 1e-3), "tick": k0 + 20, "event": "command_timeout",
                  "frames": ["PWM2"]}
    assert np.all(pln.record_drive[:k0 + 20] == DRIVE_ON)
    assert np.all(pln.record_drive[k0 + 20:] == DRIVE_BRAKE)
    assert not s["watchdog"]["firmware_events"]  # the firmware's samples were fine


# ---------------------------------------------------------------------------- the node rules, frame by frame
@pytest.fixture
def buses():
    ch = _channel()
    node, peer = can.Bus(interface="virtual", channel=ch), can.Bus(interface="virtual", channel=ch)
    yield node, peer
    node.shutdown()
    peer.shutdown()


def _codec(name: str, n_joints: int = 3) -> FrameCodec:
    return FrameCodec(protocol_database(n_joints).get_message_by_name(name))


def test_the_plant_holds_the_joints_of_a_missing_pwm_frame_and_merges_the_drive(dh3, buses) -> None:
    node_bus, peer = buses
    pln = PlantNode(node_bus, dh3.arm, TBPRD, board=dh3.board)
    pwm, pwm2 = _codec("PWM"), _codec("PWM2")
    peer.send(pwm.encode(counter=0, Cmp1=100, Dir1=1, Cmp2=200, Dir2=0, Drive=DRIVE_ON))
    peer.send(pwm2.encode(counter=0, Cmp3=300, Dir3=1, Drive=DRIVE_ON))
    assert pln.step(0, timeout=1.0) and pln.heard
    assert list(pln.command) == [100, 1, 200, 0, 300, 1, DRIVE_ON]
    # only PWM arrives: joints 1-2 take it, joint 3 holds its last command; the period is incomplete
    peer.send(pwm.encode(counter=1, Cmp1=110, Dir1=0, Cmp2=210, Dir2=1, Drive=DRIVE_ON))
    assert not pln.step(1, timeout=0.05) and pln.heard
    assert list(pln.command) == [110, 0, 210, 1, 300, 1, DRIVE_ON]
    # the frames of a period disagree on the driver state (across a latch): the safer one wins
    k = 1
    for drives, merged in (((DRIVE_ON, DRIVE_BRAKE), DRIVE_BRAKE), ((DRIVE_COAST, DRIVE_ON), DRIVE_COAST),
                           ((DRIVE_COAST, DRIVE_BRAKE), DRIVE_BRAKE)):
        k += 1
        peer.send(pwm.encode(counter=k, Cmp1=0, Dir1=0, Cmp2=0, Dir2=0, Drive=drives[0]))
        peer.send(pwm2.encode(counter=k, Cmp3=0, Dir3=0, Drive=drives[1]))
        assert pln.step(k, timeout=1.0) and pln.drive == merged, drives
    # each frame's own checks: a compare value above TBPRD in PWM2 refuses PWM2 only
    k += 1
    peer.send(pwm.encode(counter=k, Cmp1=5, Dir1=0, Cmp2=6, Dir2=0, Drive=DRIVE_ON))
    peer.send(pwm2.encode(counter=k, Cmp3=TBPRD + 1, Dir3=0, Drive=DRIVE_ON))
    assert not pln.step(k, timeout=0.05)
    assert list(pln.command[:5]) == [5, 0, 6, 0, 0] and pln.drive == DRIVE_ON
    assert pln.rx.stats["PWM2"]["compare"] == 1 and pln.rx.stats["PWM"]["compare"] == 0


def test_the_firmware_takes_only_complete_samples(fw, buses) -> None:
    node_bus, peer = buses
    fwn = FirmwareNode(node_bus, fw, n_record=8, link_speed=(1.0, 1.0, 1.0))
    enc, enc2 = _codec("ENCODER"), _codec("ENCODER2")
    peer.send(enc.encode(counter=0, Count1=1, Count2=2))
    peer.send(enc2.encode(counter=0, Count3=3))
    assert fwn.step(0, timeout=1.0) and fwn.counts == [1, 2, 3]
    held = slice(SYS_COUNTS, SYS_COUNTS + 3)  # the ISR's last valid counts
    assert [int(c) for c in fwn.sys_state[held]] == [1, 2, 3]
    # ENCODER2 of period 1 missing: no sample, the ISR holds every count; the frame that came is still
    # checked and moves its joints' unwrap reference
    peer.send(enc.encode(counter=1, Count1=2, Count2=3))
    assert not fwn.step(1, timeout=0.05) and fwn.heard and fwn.missed == 1
    assert fwn.counts == [2, 3, 3] and [int(c) for c in fwn.sys_state[held]] == [1, 2, 3]
    # a late ENCODER2 of period 1 in period 2 is late (lockstep); then the complete period 2
    peer.send(enc2.encode(counter=1, Count3=4))
    peer.send(enc.encode(counter=2, Count1=3, Count2=4))
    peer.send(enc2.encode(counter=2, Count3=5))
    assert fwn.step(2, timeout=1.0) and [int(c) for c in fwn.sys_state[held]] == [3, 4, 5]
    assert fwn.rx.stats["ENCODER2"]["late"] == 1
    # each frame's plausibility against its own joints' limits: ENCODER2 jumps, the period has no sample
    lim3 = fwn.jump_limit[2]
    peer.send(enc.encode(counter=3, Count1=3, Count2=4))
    peer.send(enc2.encode(counter=3, Count3=5 + lim3 + 1))
    assert not fwn.step(3, timeout=0.05)
    assert fwn.rx.stats["ENCODER2"]["implausible"] == 1 and fwn.rx.stats["ENCODER"]["implausible"] == 0
    # unsynchronised: one counter makes a sample; frames of two counters do not, until they agree
    peer.send(enc.encode(counter=7, Count1=4, Count2=4))
    peer.send(enc2.encode(counter=6, Count3=5))
    assert not fwn.step(4, timeout=0.05, sync=False)
    peer.send(enc2.encode(counter=7, Count3=6))
    assert fwn.step(5, timeout=1.0, sync=False) and [int(c) for c in fwn.sys_state[held]] == [4, 4, 6]
    # the PWM frames answer with the sample's counter
    pwm = [m for m in iter(lambda: peer.recv(0), None) if m.arbitration_id in (0x110, 0x111)]
    assert [m.data[4] >> 4 for m in pwm[-2:]] == [7, 7]


def test_the_plausibility_limits_of_the_arm_follow_its_motors(dh3) -> None:
    speeds = no_load_link_speeds(dh3.arm)
    assert speeds == pytest.approx([47.3 / (1.06 * 119.0)] * 3)
    lim = encoder_jump_limits(1e-3, board=dh3.board, link_speed=speeds)
    per_period = 47.3 / (1.06 * 119.0) * 14400 / (2 * np.pi) * 1e-3  # counts/ms, 3600-line link encoder
    assert lim == (int(np.ceil(ENCODER_JUMP_MARGIN * per_period)) + 1,) * 3 == (3, 3, 3)
    unchecked = encoder_jump_limits(1e-3, board=dh3.board, link_speed=(speeds[0], np.inf, 1.0))
    assert unchecked[1] == UNCHECKED_JUMP
    # full drive in either direction, and coasting, payload or not, stay below the limits
    for payload in (0.0, 0.5):
        plant = loop_plant(dataclasses.replace(dh3.arm, payload=payload), dh3.board)
        for direction, drive, cmp in ((0, DRIVE_ON, TBPRD), (1, DRIVE_ON, TBPRD), (0, DRIVE_COAST, 0)):
            state, work = plant.state0.copy(), plant.work0.copy()
            pdir, counts = np.zeros(3, np.int64), np.zeros(3, np.int64)
            pwm = np.array([cmp, direction] * 3 + [drive], np.int64)
            peak, rate = np.zeros(3, np.int64), np.zeros(3)
            for _ in range(2000):
                before = counts.copy()
                plant.step(state, plant.coef, work, pdir, pwm, 1.0 / TBPRD, counts)
                peak = np.maximum(peak, np.abs(counts - before))
                rate = np.maximum(rate, np.abs(state[3:6]))  # link rates (plant.chain J_QD)
            # the underdamped motor (L/R > J R / (K_m K_b) / 4) overshoots its no-load speed by ~30 %
            assert np.all(peak < np.array(lim))
            assert np.all(rate < 0.7 * ENCODER_JUMP_MARGIN * np.array(speeds))


# ------------------------------------------------------------------------------------------- bad input
def test_n_joint_runs_refuse_what_they_cannot_serve(fw, dh3) -> None:
    with pytest.raises(ValueError, match=r"plant_params = None: the firmware is built for board 'dh3dof' "
                                         r"\(3 joints\); give its arm"):
        run_can(fw, seconds=0.01, interface="virtual", channel=_channel())
    with pytest.raises(ValueError, match="differ from the board 'dh3dof'"):
        run_can(fw, None, dataclasses.replace(dh3.arm, joints=dh3.arm.joints[:2]), 0.01,
                interface="virtual", channel=_channel())
    with pytest.raises(ValueError, match=r"link_speed = None: board 'dh3dof' needs its 3 no-load link rates"):
        encoder_jump_limits(1e-3, board=dh3.board)
    for bad in ((1.0, 1.0), (1.0, 0.0, 1.0), (1.0, np.nan, 1.0)):
        with pytest.raises(ValueError, match=r"link_speed = .*: must be 3 link rates > 0 rad/s"):
            encoder_jump_limits(1e-3, board=dh3.board, link_speed=bad)
    bus = can.Bus(interface="virtual", channel=_channel())
    try:
        in_code = dataclasses.replace(dh3.arm, source="")
        with pytest.raises(ValueError, match="board = None: arm 'dh3dof' was built in code"):
            PlantNode(bus, in_code, TBPRD)
        PlantNode(bus, dh3.arm, TBPRD)  # the board of its arm file
        with pytest.raises(ValueError, match=r"joint = 3: allowed 0\.\.2 \(the plant has 3 encoders\)"):
            PlantNode(bus, dh3.arm, TBPRD, sensor_faults=SensorFaults((SensorFault("stuck", 3),)))
    finally:
        bus.shutdown()


# ---------------------------------------------------------------------------------- 2 joints: as before
def test_the_two_joint_protocol_and_nodes_are_as_before() -> None:
    assert protocol_database(2) is load_database()
    db = protocol_database(3)
    assert [(f.name, f.frame_id, f.joints) for f in joint_frames(db, "ENCODER")] == [
        ("ENCODER", 0x100, (0, 1)), ("ENCODER2", 0x101, (2,))]
    assert [(f.name, f.joints) for f in joint_frames(load_database(), "PWM")] == [("PWM", (0, 1))]
    assert encoder_jump_limits(1e-3) == (35, 349)
    fw2 = make_firmware("pid", "fixed")
    res = run_can(fw2, seconds=0.2, interface="virtual", channel=_channel())
    s = res.summary
    assert s["joints"] == 2 and s["frames"]["sent"] == {"PWM": 200, "STATUS": 2, "ENCODER": 200,
                                                        "CLEAR_FAULT": 0}
    assert s["bus"]["frames_by_id"] == {"0x100": 200, "0x110": 200, "0x700": 2}
    assert set(s["frames"]["received"]["firmware"]) == {"ENCODER", "CLEAR_FAULT", "other"}
    assert s["bus"]["load_protocol"] == pytest.approx(0.25115)
    assert res.trace.q_true.shape == (200, 2) and res.counts.shape == (200, 2)
    assert list(res.extra["firmware"].jump_limit) == [35, 349]
