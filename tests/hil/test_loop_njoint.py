"""The firmware and the direct loop on arms other than the study's: the 3-joint D-H arm of the PID peer study
(arms/dh3dof.toml, its helical loop) and a 3-joint joint-space task; the firmware's refusals."""

import dataclasses

import numpy as np
import pytest

from firmware import isr, make_firmware
from firmware.tasks import H_D1, helix_fk, make_task
from hardware.board import Board, JointIO
from hardware.encoders import EncoderSpec
from hil.loop import Trace, simulate, simulate_batch
from hil.system import load_system
from plant.armfile import ARMS_DIR

DH3 = ARMS_DIR / "dh3dof.toml"
PID_OPTIONS = {"feedforward": False, "fc_hz": 100.0 / (2.0 * np.pi)}  # Simulink's N = 100 rad/s


@pytest.fixture(scope="module")
def dh3():
    return load_system(DH3)


def test_dh3_powers_up_on_the_helix_at_the_reference_pose(dh3) -> None:
    # reference/peer-3dof-pid-pso-sso.md section 1.4: q = (0.7328, -0.2304, 1.4202) rad at (0.50, 0.45, 0.50)
    assert dh3.n_joints == 3 and dh3.task.name == "dh3-helix"
    np.testing.assert_allclose(dh3.task.home, (0.7328, -0.2304, 1.4202), atol=1e-4)
    assert dh3.board.home == dh3.task.home
    assert [j.full_scale for j in dh3.board.joints] == [47.3] * 3


def test_helix_reference_is_on_the_path_with_consistent_rates(dh3) -> None:
    data, n = dh3.task.data, dh3.task.n_ticks
    r = np.zeros((n + 5, 15), np.float32)
    for k in range(n + 5):
        dh3.task.reference(data, k, r[k])
        dh3.task.feedforward(data, r[k])
    t = np.arange(n) * 1e-3
    w = float(data[7])
    tip = np.array([helix_fk(data, *row[:3]) for row in r[:n]], np.float64)
    path = np.stack([0.45 + 0.05 * np.cos(w * t), 0.45 + 0.05 * np.sin(w * t), 0.5 + 0.003 * t], axis=1)
    assert np.max(np.abs(tip - path)) < 2e-6  # float32 IK and FK, metres
    assert float(data[H_D1]) == np.float32(0.15)
    # central differences of q and qd against the Jacobian rates: O(dt^2) = 1e-6 plus float32 noise / dt
    qd_fd = (r[2:n, 0:3].astype(np.float64) - r[:n - 2, 0:3]) / 2e-3
    assert np.max(np.abs(qd_fd - r[1:n - 1, 3:6])) < 2e-3
    qdd_fd = (r[2:n, 3:6].astype(np.float64) - r[:n - 2, 3:6]) / 2e-3
    assert np.max(np.abs(qdd_fd - r[1:n - 1, 6:9])) < 2e-3
    tau = np.zeros(3, np.float32)  # the arm file's model on the chip: the load torque of the desired motion
    for k in (0, 1234, n - 1):
        dh3.task.hook("inverse_dynamics")(data, r[k, 0:3].copy(), r[k, 3:6].copy(), r[k, 6:9].copy(), tau)
        assert r[k, 12:15].tobytes() == tau.tobytes() and np.all(np.abs(r[k, 9:12]) < 47.3)
    assert not r[n:, 3:9].any() and np.array_equal(r[n], r[n + 4])  # holds the end point at rest


def test_untuned_pid_tracks_the_helix_with_the_reference_peak_voltages(dh3) -> None:
    fw = dh3.firmware("pid", "fixed", **PID_OPTIONS)
    tr = simulate(fw, None, dh3.arm, seconds=8.0)
    assert tr.stop_reason == "completed" and tr.q_des.shape == (8000, 3) and tr.counts.shape == (8000, 3)
    # the reference's check of the untuned gains: peak voltages of about 2-3 V
    peak = np.max(np.abs(tr.volts), axis=0)
    assert 0.5 < peak.max() < 4.0, peak
    assert np.all(tr.fault == 0)
    np.testing.assert_allclose(tr.q_true[0], dh3.task.home)  # at rest on the path at power-up
    # link encoders: the count floors the angle, so within one count below it, plus the resolution of the
    # measured angle near 1.4 rad (the Q24 home angle and the float32 debug word: 2e-7 rad)
    count = 2 * np.pi / 14400
    err = tr.q_true - tr.q_meas
    assert err.min() > -2e-7 and err.max() < count + 2e-7


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_batched_rows_equal_single_runs_on_three_joints(dh3, arith) -> None:
    fw = dh3.firmware("pid", arith, **PID_OPTIONS)
    gains = np.array([fw.default_gains, [200.0, 230.0, 40.0] * 3, [60.0, 20.0, 10.0] * 3])
    batch = simulate_batch(fw, gains, dh3.arm, seconds=1.0)
    for row, cost in zip(gains, batch.costs, strict=True):
        assert simulate(fw, row, dh3.arm, seconds=1.0).meta["cost_loop"] == cost


def test_trace_from_dbg_reads_three_joints(dh3) -> None:
    fw = dh3.firmware("pid", "float", **PID_OPTIONS)
    s, cs = fw.new_state()
    pwm, dbg = fw.new_outputs()
    assert len(pwm) == 7 and len(dbg) == 11
    rows = []
    g = fw.encode_gains(fw.default_gains)
    for k in range(3):
        fw.isr(s, cs, g, np.array([k, 2 * k, 3 * k], np.int64), True, pwm, dbg)
        rows.append(dbg.copy())
    tr = Trace.from_dbg(np.array(rows))
    assert tr.q_des.shape == (3, 3) and np.array_equal(tr.q_meas[:, 0], np.array(rows)[:, 3])


def _quintic_board(n: int, home: tuple[float, ...]) -> Board:
    return Board("test", tuple(JointIO(EncoderSpec(3600, "link"), 50.0, 24.0) for _ in range(n)), home)


def test_joint_quintic_runs_rest_to_rest_from_home_to_goal() -> None:
    task = make_task("joint-quintic", {"home": [0.1, -0.2, 0.3], "goal": [0.5, 0.0, -0.1], "seconds": 2.0})
    r = np.zeros((2005, 15), np.float32)
    for k in range(2005):
        task.reference(task.data, k, r[k])
    assert np.array_equal(r[0, :3], np.float32([0.1, -0.2, 0.3])) and not r[0, 3:].any()
    assert np.array_equal(r[2000, :3], np.float32([0.5, 0.0, -0.1])) and not r[2000, 3:].any()
    assert np.array_equal(r[2000], r[2004])
    fw = make_firmware("pid", "fixed", task=task, board=_quintic_board(3, task.home), feedforward=False,
                       gains={"kp": [10.0] * 3, "ki": [0.0] * 3, "kd": [0.0] * 3})
    s, cs = fw.new_state()
    pwm, dbg = fw.new_outputs()
    fw.isr(s, cs, fw.encode_gains(fw.default_gains), np.zeros(3, np.int64), True, pwm, dbg)
    # counts 0 are the home pose: no error, no output at tick 0
    np.testing.assert_allclose(dbg[3:6], task.home, atol=1e-7)
    assert list(pwm) == [0, 0, 0, 0, 0, 0, isr.DRIVE_ON]


def test_firmware_refuses_what_the_task_or_board_cannot_serve(dh3) -> None:
    plain = make_task("joint-quintic", {"home": [0.0] * 3, "goal": [0.1] * 3, "seconds": 1.0})  # no model
    with pytest.raises(ValueError, match=r"needs the task's feed-forward model; task 'joint-quintic' has "
                                         r"none \(set feedforward = false\)"):
        make_firmware("pid", "fixed", task=plain, board=dataclasses.replace(dh3.board, home=plain.home),
                      gains=dh3.gains["pid"])
    with pytest.raises(ValueError, match=r"'smc' on 3 joints needs starting gains for \['s', 'k'\]"):
        make_firmware("smc", "fixed", task=dh3.task, board=dh3.board)  # the arm file's gains not given
    smc = make_firmware("smc", "fixed").spec
    with pytest.raises(ValueError, match=r"controller .smc. with options .* needs the task.s feed-forward"):
        make_firmware("smc", "fixed", task=plain, board=dataclasses.replace(dh3.board, home=plain.home),
                      gains={g.name: [g.default[0]] * 3 for g in smc.gains})
    with pytest.raises(ValueError, match="task 'dh3-helix' serves 3 joints; board 'test' has 2"):
        make_firmware("pid", "fixed", task=dh3.task, board=_quintic_board(2, (0.0, 0.0)))
    with pytest.raises(ValueError, match=r"gain kp = \[1.0, 2.0\] must be 3 values"):
        make_firmware("pid", "fixed", task=dh3.task, board=dh3.board, feedforward=False,
                      gains={"kp": [1.0, 2.0], "ki": [0.0] * 3, "kd": [0.0] * 3})


def test_loop_refuses_a_plant_that_is_not_the_board(dh3) -> None:
    fw = dh3.firmware("pid", "fixed", **PID_OPTIONS)
    other = dataclasses.replace(dh3.arm, joints=dh3.arm.joints[:2])
    with pytest.raises(ValueError, match="differ from the board 'dh3dof'"):
        simulate(fw, None, other, seconds=0.1)
    with pytest.raises(ValueError, match="PlantParams.encoders"):
        simulate(fw, None, None, seconds=0.1)


def test_arm_files_the_firmware_cannot_serve_are_refused_naming_the_field(tmp_path) -> None:
    study_arm = (ARMS_DIR / "prm2dof.toml").read_text()
    other_gear = tmp_path / "geared.toml"
    other_gear.write_text(study_arm.replace("ratio = 86.0", "ratio = 100.0", 1))
    assert "ratio = 100.0" in other_gear.read_text()
    with pytest.raises(ValueError, match=r"joint\[1\].gear.ratio = 100.0 differs from the study's board"):
        load_system(other_gear)
    typo = tmp_path / "typo.toml"
    typo.write_text(DH3.read_text().replace("[firmware.gains.pid]", "[firmware.gains.PID]"))
    with pytest.raises(ValueError, match=r"\[firmware.gains.PID\]: not a controller"):
        load_system(typo)
    short = tmp_path / "short.toml"
    short.write_text(DH3.read_text().replace("kp = [10.0, 10.0, 10.0]", "kp = [10.0, 10.0]"))
    with pytest.raises(ValueError, match=r"\[firmware.gains.pid\]: .*gain kp = \[10.0, 10.0\] must be 3"):
        load_system(short)
