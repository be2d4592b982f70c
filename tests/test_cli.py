"""The ``dsptwin`` console script: JSON output, result files, clear errors on bad input."""

from __future__ import annotations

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
    assert names == ["errors.png", "path.png", "summary.json", "trace.csv", "voltages.png"]
    assert len((out / "trace.csv").read_text().splitlines()) == 1001
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left behind


def test_tune_writes_gains_history_plot_header_summary(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    assert main(["tune", "--particles", "4", "--iterations", "2", "--seconds", "1", "--quiet", "--out",
                 str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["convergence.png", "gains.toml", "gains_pid_fixed.h", "history.csv", "summary.json"]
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
