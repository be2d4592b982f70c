"""The ``dsptwin`` console script: JSON output, result files, clear errors on bad input."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from dsptwin.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_simulate_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", "pid", "--arith", "fixed", "--payload-kg", "0.2",
                 "--seconds", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("mrse_deg", "mae_deg", "rmse_ee_mm", "max_abs_err_deg", "saturated_fraction", "true_link"):
        assert key in out, key
    assert len(out["max_abs_err_deg"]) == 2 and out["payload_kg"] == 0.2


def test_simulate_out_writes_trace_json_and_plots(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["simulate", "--seconds", "1", "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [".dsptwin-result", "angles.png", "errors.png", "path.png", "summary.json", "trace.csv",
                     "voltages.png"]
    assert len((out / "trace.csv").read_text().splitlines()) == 1001
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_tune_writes_gains_history_plot_header_summary(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    assert main(["tune", "--particles", "4", "--iterations", "2", "--seconds", "1", "--quiet", "--out",
                 str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [".dsptwin-result", "convergence.png", "gains.toml", "gains_pid_fixed.h", "history.csv",
                     "summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["best_cost"] <= summary["start_cost"]
    # the tuned gains file runs and exports
    assert main(["simulate", "--gains", str(out / "gains.toml"), "--seconds", "1"]) == 0
    assert main(["export-header", "--gains", str(out / "gains.toml"), "--out", str(tmp_path / "g.h")]) == 0
    assert "#ifndef DSPTWIN_GAINS_PID_FIXED_H" in (tmp_path / "g.h").read_text()
    # tuning again from the tuned gains starts where the first run ended
    again = tmp_path / "again"
    assert main(["tune", "--particles", "4", "--iterations", "1", "--seconds", "1", "--quiet", "--gains",
                 str(out / "gains.toml"), "--out", str(again)]) == 0
    assert json.loads((again / "summary.json").read_text())["start_cost"] == summary["best_cost"]


def test_out_is_checked_before_the_work_and_never_replaces_other_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "thesis.tex").write_text("a\n")
    for argv in (["simulate"], ["tune", "--particles", "4", "--iterations", "2", "--quiet"],
                 ["study", "--controllers", "pid", "--payloads", "0", "--quiet"], ["hil"]):
        assert main([*argv, "--seconds", "0.5", "--out", str(proj)]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "thesis.tex" in err and "choose a new or empty folder" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["proj"]
    assert sorted(p.name for p in proj.iterdir()) == ["thesis.tex"]


def test_tune_interrupted_saves_exits_130_and_resumes_to_the_same_gains(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import tuning.tune as tt

    args = ["tune", "--particles", "4", "--iterations", "6", "--seconds", "1", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "full")]) == 0
    real, calls = tt.simulate_batch, []

    def interrupt_fifth(*a, **k):
        calls.append(1)
        if len(calls) == 5:  # the start gains, iterations 1 to 3, then Ctrl-C inside iteration 4
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(tt, "simulate_batch", interrupt_fifth)
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "t")]) == 130
    err = capsys.readouterr().err
    assert err == (f"dsptwin tune: interrupted after iteration 3 of 6; the best gains so far are saved in "
                   f"{tmp_path / 't'}/; continue with: dsptwin tune --resume {tmp_path / 't'}\n")
    assert json.loads((tmp_path / "t" / "summary.json").read_text())["interrupted"] is True
    monkeypatch.setattr(tt, "simulate_batch", real)
    assert main(["tune", "--resume", str(tmp_path / "t"), "--particles", "5"]) == 2
    assert "particles = 5 differs from the saved run's 4" in capsys.readouterr().err
    assert main(["tune", "--resume", str(tmp_path / "t"), "--quiet"]) == 0
    done, full = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("t", "full"))
    assert done["best_gains"] == full["best_gains"] and done["best_cost"] == full["best_cost"]
    assert done["interrupted"] is False and done["provenance"]["resumed_at_iteration"] == 3
    assert main(["tune", "--resume", str(tmp_path / "t")]) == 2
    assert "is a complete tune result" in capsys.readouterr().err


def test_bad_gains_file_fails_with_a_clear_message(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('controller = "pid"\narith = "fixed"\n[gains]\nkp1 = 1e9\nki1 = 1\nkd1 = 1\n'
                   'kp2 = 1\nki2 = 1\nkd2 = 1\n')
    assert main(["simulate", "--gains", str(bad), "--seconds", "1"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "'kp1' = 1000000000.0" in err and "[0.0, 2000.0]" in err


def test_bad_option_value_names_the_field() -> None:
    proc = subprocess.run([sys.executable, "-m", "dsptwin.cli", "simulate", "--payload-kg", "-1"], cwd=ROOT,
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "--payload-kg" in proc.stderr and "[0, 1]" in proc.stderr


def test_bus_load_is_printed(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bus-load"]) == 0
    assert "total" in capsys.readouterr().out


@pytest.mark.parametrize(("args", "options"), [
    (["--controller", "smc"], {"fc_hz": 50.0, "phi": 0.0}),  # the sign law by default
    (["--controller", "smc", "--phi", "0.5"], {"fc_hz": 50.0, "phi": 0.5}),
    (["--controller", "pid", "--feedforward", "off"], {"fc_hz": 50.0, "feedforward": False}),
    (["--controller", "flic"], {"fc_hz": 50.0, "feedforward": True}),
])
def test_simulate_runs_with_the_option_flags(capsys: pytest.CaptureFixture[str], args, options) -> None:
    assert main(["simulate", *args, "--seconds", "0.5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["options"] == options


@pytest.mark.parametrize(("args", "message"), [
    (["--controller", "pid", "--phi", "0.5"],
     "unknown option 'phi' for controller 'pid'; allowed: ['fc_hz', 'feedforward']"),
    (["--controller", "smc", "--feedforward", "on"], "unknown option 'feedforward' for controller 'smc'"),
    (["--controller", "smc", "--phi", "-1"], "phi = -1.0 is outside the allowed range 0 or [0.001, 100.0]"),
])
def test_bad_option_flags_fail_with_a_clear_message(capsys: pytest.CaptureFixture[str], args,
                                                    message) -> None:
    assert main(["simulate", *args, "--seconds", "0.5"]) == 2
    assert message in capsys.readouterr().err


def test_option_flags_are_checked_by_argparse() -> None:
    for flags, word in ((["--feedforward", "maybe"], "--feedforward"), (["--phi", "inf"], "--phi")):
        proc = subprocess.run([sys.executable, "-m", "dsptwin.cli", "simulate", *flags], cwd=ROOT,
                              capture_output=True, text=True)
        assert proc.returncode == 2 and word in proc.stderr


def _header_defines(path: Path) -> dict[str, str]:
    import re

    return dict(re.findall(r"^#define (\w+) (\S+)", path.read_text(), re.M))


def test_gains_file_options_flags_override_them_and_the_header_carries_them(tmp_path: Path) -> None:
    from tuning.gainsfile import save_gains

    g = save_gains(tmp_path / "smc.toml", "smc", "float", ["s1", "k1", "s2", "k2"], [20.0, 4.0, 20.0, 4.0],
                   options={"phi": 0.5})
    assert main(["export-header", "--gains", str(g), "--out", str(tmp_path / "a.h")]) == 0
    assert _header_defines(tmp_path / "a.h")["DSPTWIN_SMC_PHI_F32"] == "0.5f"
    assert main(["export-header", "--gains", str(g), "--phi", "0", "--out", str(tmp_path / "b.h")]) == 0
    assert _header_defines(tmp_path / "b.h")["DSPTWIN_SMC_PHI_F32"] == "0.0f"
    p = save_gains(tmp_path / "pid.toml", "pid", "fixed", ["kp1", "ki1", "kd1", "kp2", "ki2", "kd2"],
                   [150.0, 300.0, 2.0, 150.0, 300.0, 2.0], options={"feedforward": False})
    assert main(["export-header", "--gains", str(p), "--out", str(tmp_path / "c.h")]) == 0
    defs = _header_defines(tmp_path / "c.h")
    assert defs["DSPTWIN_PID_FEEDFORWARD"] == "0" and defs["DSPTWIN_PID_FEEDFORWARD1_IQ"] == "((int32_t)0)"
    assert main(["export-header", "--gains", str(p), "--feedforward", "on", "--out",
                 str(tmp_path / "d.h")]) == 0
    assert _header_defines(tmp_path / "d.h")["DSPTWIN_PID_FEEDFORWARD"] == "1"
    bad = tmp_path / "bad.toml"
    bad.write_text(p.read_text().replace("feedforward = false", "feedforward = 2"))
    assert main(["simulate", "--gains", str(bad), "--seconds", "0.5"]) == 2


def _tune_smc(out: Path, phi: str) -> None:
    assert main(["tune", "--controller", "smc", "--phi", phi, "--particles", "4", "--iterations", "2",
                 "--seconds", "0.5", "--quiet", "--out", str(out)]) == 0


def test_tune_runs_the_sign_law_smc_and_its_header_says_phi(tmp_path: Path) -> None:
    """PSO on the sign-law SMC (phi = 0: not screened, the simulation judges) and on a boundary layer."""
    for phi in ("0", "0.5"):
        _tune_smc(tmp_path / phi, phi)
        defs = _header_defines(tmp_path / phi / "gains_smc_fixed.h")
        assert defs["DSPTWIN_SMC_PHI_F32"] == f"{float(phi)}f"
        assert json.loads((tmp_path / phi / "summary.json").read_text())["best_cost"] > 0


def test_tune_records_the_options_in_the_gains_file(tmp_path: Path) -> None:
    from tuning.gainsfile import read_gains

    _tune_smc(tmp_path, "0.5")
    assert read_gains(tmp_path / "gains.toml").options == {"fc_hz": 50.0, "phi": 0.5}
    assert main(["simulate", "--controller", "smc", "--gains", str(tmp_path / "gains.toml"), "--seconds",
                 "0.5"]) == 0


def test_cli_cost_choices_are_the_loops_cost_kinds() -> None:
    from dsptwin.cli import COST_NAMES
    from hil.loop import COST_KINDS

    assert COST_NAMES == tuple(COST_KINDS)  # stated twice only so that --help needs no numba import
    from dsptwin.cli import AGGREGATE_NAMES
    from tuning.tune import AGGREGATES

    assert AGGREGATE_NAMES == tuple(AGGREGATES)


def test_hil_json_shares_the_vocabulary_and_its_bus_load_follows_the_bitrate(
        capsys: pytest.CaptureFixture[str]) -> None:
    from hil.busload import bus_load, protocol_frames

    assert main(["hil", "--seconds", "0.2", "--interface", "virtual", "--bitrate", "125000", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["stop_reason"] == "completed" and "stopped" not in s
    assert {"controller", "arith", "payload_kg", "gains", "options", "mrse_deg", "mae_deg"} <= set(s)
    assert s["bus"]["load_protocol"] == bus_load(protocol_frames().values(), 125_000) > 2.0
    main(["bus-load", "--bitrate", "125000"])
    assert f"total {100 * s['bus']['load_protocol']:.2f} %" in capsys.readouterr().out


def test_every_subcommand_has_a_description_an_example_and_explained_options() -> None:
    from dsptwin.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        assert parser.description and len(parser.description) > 60, name
        assert "dsptwin " + name in (parser.epilog or "") + parser.description, name  # an example
        for action in parser._actions:
            assert action.help, (name, action.dest)


def test_plant_file_default_arm_is_the_built_in_plant_bit_for_bit(capsys) -> None:
    """``--plant arms/prm2dof.toml`` is the default plant: the same run, the same figures to the bit."""
    from plant.armfile import ARMS_DIR

    arm, runs = str(ARMS_DIR / "prm2dof.toml"), []
    for extra in ([], ["--plant", arm], ["--payload-kg", "0.2"], ["--plant", arm, "--payload-kg", "0.2"]):
        assert main(["simulate", "--seconds", "1", "--json", *extra]) == 0
        runs.append(json.loads(capsys.readouterr().out))
    assert runs[0]["payload_kg"] == 0.0 and runs[2]["payload_kg"] == 0.2
    for a, b in ((runs[0], runs[1]), (runs[2], runs[3])):
        assert {k: a[k] for k in ("mrse_deg", "mae_deg", "max_abs_err_deg", "payload_kg")} == {
            k: b[k] for k in ("mrse_deg", "mae_deg", "max_abs_err_deg", "payload_kg")}


@pytest.mark.parametrize(("plant", "message"), [
    ("planar3r.toml", "needs the task's feed-forward model; task '"),
    ("nothere.toml", "nothere.toml: no such file"),
])
def test_a_plant_file_the_loop_cannot_run_is_one_line_exit_2(capsys, plant, message) -> None:
    from plant.armfile import ARMS_DIR

    assert main(["simulate", "--seconds", "1", "--plant", str(ARMS_DIR / plant)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_bus_load_of_a_three_joint_arm_is_reported_and_judged(capsys) -> None:
    from plant.armfile import ARMS_DIR

    assert main(["bus-load", "--plant", str(ARMS_DIR / "dh3dof.toml")]) == 0
    out = capsys.readouterr().out
    assert "3 joints" in out and "ENCODER2" in out and "PWM2" in out and "total 50.11 % (fits)" in out
    assert main(["bus-load", "--plant", str(ARMS_DIR / "dh3dof.toml"), "--bitrate", "500000"]) == 0
    assert "does NOT fit" in capsys.readouterr().out


def test_simulate_runs_a_three_joint_arm_file(capsys) -> None:
    from plant.armfile import ARMS_DIR

    argv = ["simulate", "--seconds", "0.5", "--plant", str(ARMS_DIR / "dh3dof.toml"), "--feedforward", "off",
            "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["stop_reason"] == "completed" and len(out["max_abs_err_deg"]) == 3
    assert out["options"]["feedforward"] is False and len(out["gains"]) == 9


def test_hil_node_plant_reports_the_true_links(monkeypatch, capsys) -> None:
    """The plant node's summary: its trace has true links but no voltages or measured angles (all NaN, as
    :func:`hil.canrun.run_node` returns them); the true-link figures are computed from it, not refused."""
    import numpy as np

    import hil.bus
    import hil.canrun
    from hil.canrun import CanRun

    def plant_node(role, fw, gains, pp, seconds, **kw):
        res = hil.canrun.run_can(fw, gains, pp, seconds, interface="virtual", channel="cli-plant-node")
        tr = res.trace
        nan = np.full_like(tr.q_true, np.nan)
        tr.q_des, tr.q_meas, tr.volts = nan, nan.copy(), nan.copy()
        return CanRun(res.summary, tr, res.counts)

    monkeypatch.setattr(hil.bus, "check_cross_process", lambda *a: ("socketcan", "vcan0"))
    monkeypatch.setattr(hil.canrun, "run_node", plant_node)
    assert main(["hil-node", "plant", "--interface", "socketcan", "--seconds", "0.3", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert set(s["true_link"]) == {"mrse_deg", "mae_deg", "max_abs_err_deg", "rmse_ee_mm", "max_ee_err_mm"}
    assert all(np.isfinite(s["true_link"]["max_abs_err_deg"]))
