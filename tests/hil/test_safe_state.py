"""The safe state holds the vertical arm (dynamic braking), on a firmware latch and on the driver's own
command timeout; a node whose peer goes silent puts the drive in that state and stops within the peer
timeout."""

from __future__ import annotations

import itertools
import json
import time

import can
import numpy as np
import pytest

from dsptwin.cli import main
from firmware.isr import FAULT_WATCHDOG, PWM_DRIVE, STATE_FAULT
from firmware.registry import make_firmware
from hardware.driver import DRIVE_BRAKE, DRIVE_COAST
from hil.canrun import run_can, run_node, stop_message
from hil.faults import Window
from hil.nodes import PlantNode
from hil.protocol import ENCODER_ID, PWM_ID, FrameCodec, load_database
from plant.robot import PlantParams

_chan = itertools.count()
CUT_AT = 1.0  # s: every frame of one kind is cut from here to the end


def _cut_run(fw, safe_state: str, frame_id: int, sender: str, payload_kg: float = 0.0, seconds: float = 2.5):
    return run_can(fw.with_safe_state(safe_state), None, PlantParams.default(payload_kg=payload_kg), seconds,
                   interface="inproc", channel=f"safe-{next(_chan)}",
                   windows={sender: [Window(CUT_AT, 1e9, frozenset({frame_id}))]})


@pytest.fixture(scope="module")
def fw():
    return make_firmware("pid", "fixed")


@pytest.mark.parametrize("payload_kg", [0.0, 0.3])
def test_braking_safe_state_holds_the_arm_after_a_watchdog_latch(fw, payload_kg: float) -> None:
    """Encoder frames lost: the watchdog latches 20 ms later. Coasting, link 1 falls > 150 deg in the first
    second (the audit's 172 deg); braking, the shorted armatures let it sink a small fraction of that."""
    travel = {}
    for safe in ("brake", "coast"):
        res = _cut_run(fw, safe, ENCODER_ID, "plant", payload_kg)
        s = res.summary
        assert [e["event"] for e in s["watchdog"]["firmware_events"]] == ["latched"]
        assert s["watchdog"]["safe_state"] == safe
        pwm = res.extra["firmware"].record_pwm
        k = s["watchdog"]["firmware_events"][0]["tick"]
        assert np.all(pwm[k:, PWM_DRIVE] == (DRIVE_BRAKE if safe == "brake" else DRIVE_COAST))
        travel[safe] = np.array(s["after_latch_travel_deg"])
        assert np.allclose(np.radians(travel[safe]), res.trace.after_latch_travel(), rtol=0, atol=1e-12)
    assert travel["coast"][0] > 150.0
    assert travel["brake"][0] < 0.2 * travel["coast"][0] and travel["brake"][1] < 0.5 * travel["coast"][1]


def test_no_latch_no_after_latch_travel(fw) -> None:
    res = run_can(fw, seconds=0.3, interface="inproc", channel=f"safe-{next(_chan)}")
    assert "after_latch_travel_deg" not in res.summary and res.trace.after_latch_travel() is None


def test_plant_driver_brakes_on_its_own_command_timeout(fw) -> None:
    """PWM frames lost (the firmware still runs): after 20 ms without a command the driver enters the same
    safe state as the firmware's, and the arm barely moves; coasting, it falls."""
    fall = {}
    for safe in ("brake", "coast"):
        res = _cut_run(fw, safe, PWM_ID, "firmware")
        pln = res.extra["plant"]
        (event,) = pln.events
        assert event["event"] == "command_timeout" and CUT_AT <= event["t"] <= CUT_AT + 0.025
        k = event["tick"]
        assert np.all(pln.record_drive[k:] == (DRIVE_BRAKE if safe == "brake" else DRIVE_COAST))
        q = res.trace.q_true
        fall[safe] = np.degrees(np.max(np.abs(q[k:k + 1000] - q[k]), axis=0))
    assert fall["coast"][0] > 150.0 and fall["brake"][0] < 0.2 * fall["coast"][0]


def test_pwm_frame_with_an_unknown_driver_state_is_refused() -> None:
    ch = f"safe-{next(_chan)}"
    node_bus, peer = can.Bus(interface="inproc", channel=ch), can.Bus(interface="inproc", channel=ch)
    try:
        pln = PlantNode(node_bus, PlantParams.default(), tbprd=3750)
        codec = FrameCodec(load_database().get_message_by_name("PWM"))
        peer.send(codec.encode(counter=0, Cmp1=100, Dir1=1, Cmp2=0, Dir2=0, Drive=3))
        assert not pln.step(0, timeout=0.05)
        assert pln.rx.stats["PWM"]["drive"] == 1 and pln.rx.stats["PWM"]["ok"] == 0
    finally:
        node_bus.shutdown()
        peer.shutdown()


@pytest.mark.parametrize(("dying", "survivor"), [("plant", "firmware"), ("firmware", "plant")])
def test_a_silent_peer_is_detected_within_the_peer_timeout(fw, dying: str, survivor: str,
                                                           in_two_threads) -> None:
    """Two nodes on one in-process bus in two threads; one ends after 0.3 s of a 3 s run (as a process that
    died). The survivor stops within the peer timeout (plus a period's work), names the silent node, and
    leaves the drive in the safe state."""
    ch, peer_timeout = f"safe-{next(_chan)}", 0.4

    def run(role: str) -> tuple:
        res = run_node(role, fw, seconds=3.0 if role == survivor else 0.3, interface="inproc", channel=ch,
                       peer_timeout_s=peer_timeout)
        return res, time.perf_counter()

    out = in_two_threads(run)
    res, t_exit = out[survivor]
    s = res.summary
    assert s["stop_reason"] == "peer_lost" and s["peer_lost"]["silent_node"] == dying
    assert peer_timeout < t_exit - out[dying][1] < peer_timeout + 0.3
    assert s["ticks"] < 1000
    assert dying in stop_message(s) and "brake" in stop_message(s)
    if survivor == "firmware":
        dbg, pwm = res.extra["dbg"], res.extra["pwm"]
        assert int(dbg[-1, 7]) == STATE_FAULT and int(dbg[-1, 6]) & FAULT_WATCHDOG
        assert pwm[-1, PWM_DRIVE] == DRIVE_BRAKE  # its last PWM frame commands the safe state
    else:
        assert s["watchdog"]["plant_events"][-1]["event"] == "peer_lost"


def test_hil_scenario_reports_after_latch_travel(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    sc = tmp_path / "loss.toml"
    sc.write_text('[[event]]\nat_s = 0.5\nkind = "encoder_loss"\n')
    assert main(["hil", "--seconds", "1.6", "--interface", "inproc", "--scenario", str(sc), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["watchdog"]["firmware_events"][0]["event"] == "latched"
    assert len(s["after_latch_travel_deg"]) == 2 and s["after_latch_travel_deg"][0] < 30.0
    assert (s["controller"], s["arith"], s["payload_kg"]) == ("pid", "fixed", 0.0) and "kp1" in s["gains"]


@pytest.mark.parametrize(("args", "message"), [
    (["--drop", "-0.1"], "--drop = -0.1: must be in [0, 1]"),
    (["--drop", "nan"], "--drop = nan: must be in [0, 1]"),
    (["--corrupt", "1.5"], "--corrupt = 1.5"),
    (["--reorder", "x"], "--reorder = x: not a number"),
    (["--overrun-budget", "-1"], "--overrun-budget = -1"),
    (["--rt-priority", "100"], "--rt-priority = 100"),
    (["--seconds", "abc"], "--seconds = abc: not a number"),
    (["--seconds", "0.0005"], "--seconds = 0.0005: must be in [0.001"),
    (["--safe-state", "hold"], "invalid choice: 'hold'"),
])
def test_hil_fault_options_are_range_checked(capsys: pytest.CaptureFixture[str], args, message) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["hil", *args])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_hil_node_refuses_an_in_process_bus(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hil-node", "plant", "--interface", "inproc", "--seconds", "0.1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "only connects buses of one process" in err


def test_a_run_that_stops_early_exits_3_with_one_line(capsys, monkeypatch) -> None:
    import hil.canrun

    real = hil.canrun.run_can

    def overloaded(*args, **kwargs):
        res = real(*args, **kwargs)
        res.summary.update(stop_reason="overload", pacing={**res.summary["pacing"], "overruns": 5,
                                                       "overrun_budget": 4})
        return res

    monkeypatch.setattr(hil.canrun, "run_can", overloaded)
    assert main(["hil", "--seconds", "0.05", "--interface", "inproc"]) == 3
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "real-time overload: 5 overruns exceeded the budget of 4" in err


def test_ctrl_c_in_a_can_run_reports_the_run_so_far(fw, tmp_path) -> None:
    def ctrl_c_at_100_ms(t: float) -> int:
        if t >= 0.1:
            raise KeyboardInterrupt
        return 0

    log = tmp_path / "run.asc"
    res = run_can(fw, seconds=2.0, interface="inproc", channel=f"safe-{next(_chan)}", junk=ctrl_c_at_100_ms,
                  log=log)
    assert res.summary["stop_reason"] == "interrupted" and res.summary["ticks"] == 100
    assert len(res.trace.t) == 100 and not log.exists() and (tmp_path / "run.partial.asc").is_file()
    assert stop_message(res.summary) == "interrupted (Ctrl-C) after 100 ticks"


def test_ctrl_c_in_hil_exits_130_with_one_line(capsys, monkeypatch) -> None:
    import hil.canrun

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(hil.canrun, "run_can", interrupted)
    assert main(["hil", "--seconds", "0.05", "--interface", "inproc"]) == 130
    assert capsys.readouterr().err == "dsptwin hil: interrupted\n"
