"""The HIL loop over the in-process buses (the twin's inproc, python-can's virtual): bit-exact with the direct
loop, watchdog, faults, logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from firmware.isr import FAULT_WATCHDOG, WATCHDOG_TICKS
from firmware.registry import make_firmware
from hardware.driver import DRIVE_BRAKE
from hil import logs
from hil.bus import IN_PROCESS_INTERFACES
from hil.canrun import run_can
from hil.faults import FaultConfig, Window
from hil.loop import simulate
from hil.pacing import Realtime
from hil.protocol import ENCODER_ID, PWM_ID

SECONDS = 1.5
FIELDS = ("q_des", "q_true", "q_meas", "volts", "fault")


@pytest.fixture(scope="module")
def fw():
    return make_firmware("pid", "fixed")


@pytest.fixture(scope="module")
def direct(fw):
    return simulate(fw, seconds=SECONDS)


def _same(a, b) -> None:
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape and np.array_equal(x, y), f


@pytest.mark.parametrize("bus", sorted(IN_PROCESS_INTERFACES))
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_an_in_process_bus_equals_direct_loop_bit_for_bit(fw, direct, mode: str, bus: str) -> None:
    res = run_can(fw, seconds=SECONDS, mode=mode, interface=bus, channel=f"bitexact-{mode}",
                  overrun_budget=10**6)
    _same(direct, res.trace)
    s = res.summary
    n = round(SECONDS * 1e3)
    assert s["ticks"] == n and s["frames"]["sent"]["ENCODER"] == n and s["frames"]["sent"]["PWM"] == n
    assert s["frames"]["received"]["firmware"]["ENCODER"]["ok"] == n
    assert s["frames"]["received"]["plant"]["PWM"]["ok"] == n
    assert s["watchdog"]["encoder_periods_missed"] == s["watchdog"]["pwm_periods_missed"] == 0
    assert s["bus"]["load_measured"] == pytest.approx(0.25115, abs=0.002)


def test_the_plant_counts_the_periods_it_ran_without_their_pwm_frames(fw) -> None:
    """The firmware's PWM frames of 0.2-0.25 s are cut: 50 periods on a held command, and no other."""
    res = run_can(fw, seconds=0.4, interface="inproc", channel="pwm-held",
                  windows={"firmware": [Window(0.2, 0.25, frozenset({PWM_ID}))]})
    assert res.summary["watchdog"]["pwm_periods_missed"] == 50
    assert res.summary["frames"]["received"]["plant"]["PWM"]["ok"] == 400 - 50


def test_watchdog_trips_latches_zero_volts_until_clear(fw) -> None:
    cut0, cut1, clear_t = 0.5, 1.0, 1.3
    res = run_can(fw, seconds=1.6, interface="inproc", channel="watchdog",
                  windows={"plant": [Window(cut0, cut1, frozenset({ENCODER_ID}))]}, clear_fault_at=[clear_t])
    ev = res.summary["watchdog"]["firmware_events"]
    k0, k_clear = round(cut0 * 1e3), round(clear_t * 1e3)
    assert [e["event"] for e in ev] == ["latched", "cleared"]
    assert k0 < ev[0]["tick"] <= k0 + WATCHDOG_TICKS + 1 and ev[0]["fault_flags"] & FAULT_WATCHDOG
    assert k_clear <= ev[1]["tick"] <= k_clear + 1
    pwm = res.extra["firmware"].record_pwm
    v = res.trace.volts
    latched = slice(ev[0]["tick"], ev[1]["tick"])
    assert np.all(pwm[latched, 0] == 0) and np.all(pwm[latched, 2] == 0) and np.all(v[latched] == 0.0)
    assert np.any(v[ev[1]["tick"] + 5:] != 0.0)  # control resumes after the clear
    # the STATUS frames on the bus carry the latched fault from the trip until the clear
    log = res.extra["plant"].status_log
    for tick, _state, flags, _ovr in log:
        faulted = ev[0]["tick"] <= tick - 1 < ev[1]["tick"]
        if tick - 1 not in (ev[0]["tick"], ev[1]["tick"]):
            assert bool(flags & FAULT_WATCHDOG) == faulted, tick
    assert any(flags & FAULT_WATCHDOG for _, _, flags, _ in log)
    assert res.summary["watchdog"]["clear_requests"] == 1 and res.summary["watchdog"]["clears_refused"] == 0
    # the plant's driver was told to brake (the default safe state) while latched
    assert np.all(res.extra["plant"].record_drive[ev[0]["tick"] + 2: ev[1]["tick"]] == DRIVE_BRAKE)


def test_random_drop_finishes_with_exact_counts_and_bounded_error(fw, direct) -> None:
    cfg = FaultConfig(drop=0.05)
    res = run_can(fw, seconds=SECONDS, interface="inproc", channel="drop5",
                  faults={"plant": cfg, "firmware": cfg}, seed=3)
    s = res.summary
    n = round(SECONDS * 1e3)
    assert s["ticks"] == n and s["stop_reason"] == "completed"
    enc_drop = s["frames"]["faults"]["plant"]["dropped"]["0x100"]
    pwm_drop = s["frames"]["faults"]["firmware"]["dropped"]["0x110"]
    assert 0.03 * n < enc_drop < 0.07 * n and 0.03 * n < pwm_drop < 0.07 * n
    assert s["frames"]["received"]["firmware"]["ENCODER"]["ok"] == n - enc_drop
    assert s["watchdog"]["encoder_periods_missed"] == enc_drop
    assert s["frames"]["received"]["plant"]["PWM"]["ok"] == n - pwm_drop
    assert s["bus"]["frames_by_id"]["0x100"] == n - enc_drop
    err = np.abs(res.trace.error).max()
    assert np.isfinite(err) and err < 2.0 * np.abs(direct.error).max() + 0.02
    assert not s["watchdog"]["firmware_events"]  # isolated losses do not trip the watchdog


def test_corrupt_and_duplicate_frames_counted_exactly_and_ignored(fw, direct) -> None:
    faults = {"plant": FaultConfig(corrupt=0.05, corrupt_bits=1),  # CRC-8 catches every 1-bit error
              "firmware": FaultConfig(duplicate=0.05)}
    res = run_can(fw, seconds=SECONDS, interface="inproc", channel="corrupt", faults=faults, seed=11)
    s = res.summary
    n = round(SECONDS * 1e3)
    corrupted = s["frames"]["faults"]["plant"]["corrupted"]["0x100"]
    duplicated = s["frames"]["faults"]["firmware"]["duplicated"]["0x110"]
    enc = s["frames"]["received"]["firmware"]["ENCODER"]
    pwm = s["frames"]["received"]["plant"]["PWM"]
    assert corrupted > 0 and duplicated > 0
    assert enc["checksum"] == corrupted and enc["ok"] == n - corrupted
    assert pwm["repeated"] == duplicated and pwm["ok"] == n
    assert s["watchdog"]["encoder_periods_missed"] == corrupted
    # duplicates are never acted on: with only duplicated commands the run is the direct one
    res_dup = run_can(fw, seconds=SECONDS, interface="inproc", channel="dup", faults={"firmware": faults[
        "firmware"]}, seed=11)
    _same(direct, res_dup.trace)


@pytest.mark.parametrize("suffix", logs.SUFFIXES)
def test_written_log_decodes_to_the_same_trajectory(fw, tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    res = run_can(fw, seconds=0.5, interface="inproc", channel=f"log{suffix}", log=path)
    tr = logs.trajectory(path)
    assert np.array_equal(tr["counts"], res.counts)
    assert np.allclose(tr["t_enc"], np.arange(500) * 1e-3, atol=1e-6)
    assert np.allclose(tr["q"], res.trace.q_meas, atol=1e-4)  # the firmware's own eQEP conversion
    pwm = res.extra["firmware"].record_pwm
    assert np.array_equal(tr["pwm"], pwm)  # Cmp1, Dir1, Cmp2, Dir2, Drive: the ISR's outputs, in order
    frames = logs.read_frames(path)
    assert {m.arbitration_id for m in frames} == {ENCODER_ID, PWM_ID, 0x700}


def test_realtime_overload_handler_stops_the_run() -> None:
    pacer = Realtime(200, period=2e-5, overrun_budget=3, spin_s=0.0)
    pacer.start()
    k = 0
    try:
        for k in range(200):
            pacer.wait(k)
            x = 0
            for i in range(2000):  # ~50 us of work per 20 us tick
                x += i
            if not pacer.done(k):
                break
    finally:
        pacer.stop()
    s = pacer.summary(k + 1)
    assert s["stopped_by_overload"] and s["overruns"] == 4 and k == 3
    assert s["lateness_max_us"] > 0


def test_frame_log_never_replaces_a_file_and_marks_an_unfinished_run(fw, tmp_path: Path) -> None:
    from hil.logs import FrameLog

    path = tmp_path / "sub" / "run.asc"
    res = run_can(fw, seconds=0.05, interface="inproc", channel="log-new", log=path)
    assert path.is_file() and res.summary["stop_reason"] == "completed"
    assert sorted(p.name for p in path.parent.iterdir()) == ["run.asc"]  # no temporary file left
    before = path.read_bytes()
    with pytest.raises(ValueError, match="run.asc: exists; choose another file name"):
        run_can(fw, seconds=0.05, interface="inproc", channel="log-again", log=path)
    assert path.read_bytes() == before
    log = FrameLog(tmp_path / "broken.blf")  # a run that fails half-way keeps its frames, labelled partial
    assert log.close(complete=False) == tmp_path / "broken.partial.blf" and log.close(False) is None
    with pytest.raises(ValueError, match="broken.partial.blf: exists"):
        FrameLog(tmp_path / "broken.blf")
