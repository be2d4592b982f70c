"""The whole pipeline on the computed-torque peer study's arm (arms/ctc3dof.toml, its set-point sequence),
through the command line, for the constant-gain CTC and the NN-scheduled one: simulate, tune, export the C
headers (and run them in C, bit-exact against the Python firmware), and the HIL loop over CAN (marked slow:
CI runs them with ``-m slow``)."""

import json
from pathlib import Path

import numpy as np
import pytest
from test_export_header import assert_header_runs_bit_exact

from dsptwin.cli import main
from hil.loop import simulate
from hil.system import load_system
from plant.armfile import ARMS_DIR
from tuning.gainsfile import load_firmware_gains

pytestmark = pytest.mark.slow
PLANT = str(ARMS_DIR / "ctc3dof.toml")


@pytest.mark.parametrize(("controller", "n_gains"), [("ctc", 6), ("ctc_nn", 112)])
@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_simulate_tune_export_hil_on_the_ctc_arm(controller: str, n_gains: int, arith: str, tmp_path: Path,
                                                 capsys) -> None:
    common = ["--plant", PLANT, "--controller", controller, "--arith", arith, "--json"]

    assert main(["simulate", "--seconds", "0.5", *common]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["stop_reason"] == "completed" and len(sim["max_abs_err_deg"]) == 3
    assert sim["payload_kg"] == 0.16  # the arm file's, attached throughout

    out = tmp_path / "tune"
    assert main(["tune", "--seconds", "0.5", "--particles", "4", "--iterations", "2", "--quiet",
                 "--out", str(out), *common]) == 0
    tuned = json.loads(capsys.readouterr().out)
    assert tuned["best_cost"] <= tuned["start_cost"] and len(tuned["best_gains"]) == n_gains
    gains_file = out / "gains.toml"

    header = tmp_path / "c" / f"gains_{controller}_{arith}.h"
    header.parent.mkdir()
    assert main(["export-header", "--gains", str(gains_file), "--plant", PLANT, "--out", str(header)]) == 0
    capsys.readouterr()
    system = load_system(PLANT)
    fw, gains = load_firmware_gains(gains_file, None, None, None, system)
    assert fw.controller == controller and fw.arith == arith and fw.n_joints == 3
    assert (header.parent / "board_ctc3dof_setpoints.h").is_file()
    assert_header_runs_bit_exact(header.parent, fw, gains, header, plant=system.arm)

    assert main(["hil", "--seconds", "0.4", "--gains", str(gains_file), "--interface", "virtual",
                 "--channel", f"pipeline-{controller}-{arith}", "--plant", PLANT, "--json"]) == 0
    hil = json.loads(capsys.readouterr().out)
    direct = simulate(fw, gains, system.arm, seconds=0.4)
    assert hil["stop_reason"] == "completed"
    assert hil["mrse_deg"] == pytest.approx(float(np.degrees(np.hypot.reduce(direct.error, axis=1)).mean()),
                                            rel=1e-12)
