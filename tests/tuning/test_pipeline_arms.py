"""The whole pipeline on the two shipped 3-joint arms, through the command line: simulate, tune, export the
C headers (and run them in C, bit-exact against the Python firmware), and the HIL loop over CAN (marked
slow: CI runs them with ``-m slow``).

``arms/dh3dof.toml`` is the 3-DOF PID peer study's D-H arm (PMDC motors through 119:1 gears, its helical
loop); ``arms/planar3r.toml`` the position-domain peer study's planar arm in the vertical plane
(torque-driven joints, the line contour), run with a PID per joint and with its own position-domain PID
(``pdc``, tuned on the contour cost ISE).
"""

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


#: (arm, controller, its flags, tuning cost): the PID per joint on both arms, the position-domain PID on its
#: planar arm (tuned on the contour cost ISE, m^2 s).
CASES = [("dh3dof", "pid", ["--feedforward", "off"], "mrse"),
         ("planar3r", "pid", ["--feedforward", "off"], "mrse"), ("planar3r", "pdc", [], "ise")]


@pytest.mark.parametrize(("arm", "controller", "flags", "cost"), CASES, ids=[f"{c[0]}-{c[1]}" for c in CASES])
def test_simulate_tune_export_hil_on_a_three_joint_arm(arm: str, controller: str, flags: list[str], cost: str,
                                                       tmp_path: Path, capsys) -> None:
    plant = str(ARMS_DIR / f"{arm}.toml")
    common = ["--plant", plant, "--controller", controller, *flags, "--json"]

    assert main(["simulate", "--seconds", "0.5", *common]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["stop_reason"] == "completed" and len(sim["max_abs_err_deg"]) == 3

    out = tmp_path / "tune"
    assert main(["tune", "--seconds", "0.5", "--particles", "4", "--iterations", "2", "--cost", cost,
                 "--quiet", "--out", str(out), *common]) == 0
    tuned = json.loads(capsys.readouterr().out)
    assert tuned["best_cost"] <= tuned["start_cost"] and len(tuned["best_gains"]) == 9
    gains_file = out / "gains.toml"

    header = tmp_path / "c" / f"gains_{controller}_fixed.h"
    header.parent.mkdir()
    assert main(["export-header", "--gains", str(gains_file), "--plant", plant, "--out", str(header)]) == 0
    capsys.readouterr()
    system = load_system(plant)
    fw, gains = load_firmware_gains(gains_file, None, None, None, system)
    assert fw.n_joints == 3 and fw.controller == controller
    assert sorted(p.name for p in header.parent.iterdir())[0].startswith("board_")
    assert_header_runs_bit_exact(header.parent, fw, gains, header, plant=system.arm)

    assert main(["hil", "--seconds", "0.4", "--gains", str(gains_file), "--interface", "virtual",
                 "--channel", f"pipeline-{arm}-{controller}", *common]) == 0
    hil = json.loads(capsys.readouterr().out)
    direct = simulate(fw, gains, system.arm, seconds=0.4)
    assert hil["stop_reason"] == "completed"
    assert hil["mrse_deg"] == pytest.approx(float(np.degrees(np.hypot.reduce(direct.error, axis=1)).mean()),
                                            rel=1e-12)
