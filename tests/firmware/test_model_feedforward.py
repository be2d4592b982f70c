"""The model-based feed-forward of a task that carries the chip's model of the arm and its drives
(firmware.tasks.with_model, firmware.rnea.drive_command): against the plant's float64 inverse dynamics and
an independent float64 motor equation, bit for bit in C, and in the closed loop (PID with feed-forward on
the 3-DOF D-H arm: its C ISR the same bits, its tracking better than without)."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import arith as arith_
from firmware import flic, make_firmware, rnea, smc
from firmware.cbuild import ptr
from firmware.kernel import closure_kernel
from firmware.tasks import make_task
from hil.loop import simulate
from hil.system import load_system, nominal_drives, nominal_model
from plant import rigidbody as rb
from plant.armfile import load_arm

ROOT = Path(__file__).resolve().parents[2]
DH3 = load_system(ROOT / "arms" / "dh3dof.toml")


def _motor_volts(drive: dict, qd: float, qdd: float, tau: float) -> float:
    """Eq. 7 without its jerk terms, through the gear's constant-efficiency mesh loss (float64)."""
    n, eta = drive["ratio"], drive["efficiency"]
    tau_m = tau / (eta * n) if tau * qd >= 0 else eta * tau / n
    i_a = (drive["J_m"] * n * qdd + drive["B_m"] * n * qd + tau_m) / drive["K_m"]
    return drive["R_a"] * i_a + drive["K_b"] * n * qd + drive["L_a"] * drive["B_m"] * n * qdd / drive["K_m"]


@pytest.mark.parametrize("arm_name", ["dh3dof", "planar3r", "ctc3dof"])
def test_feedforward_is_the_inverse_dynamics_and_the_drives_equation(arm_name) -> None:
    arm = load_arm(ROOT / "arms" / f"{arm_name}.toml")
    drives = nominal_drives(arm)
    n = arm.n_joints
    task = make_task("joint-quintic", {"home": [0.0] * n, "goal": [0.5] * n, "seconds": 1.0,
                                       "model": nominal_model(arm), "drives": drives})
    assert task.has_model and task.model_offset > 0 and task.drives_offset > task.model_offset
    chain = rb.pack_chain(arm)
    rng = np.random.default_rng(3)
    r = np.zeros(5 * n, np.float32)
    for _ in range(100):
        r[:3 * n] = rng.uniform(-2.0, 2.0, 3 * n)
        task.feedforward(task.data, r)
        q, qd, qdd = (r[i * n:(i + 1) * n].astype(float) for i in range(3))
        tau = rb.inverse_dynamics(q, qd, qdd, chain)
        assert np.abs(r[4 * n:] - tau).max() <= 2e-5 * np.abs(tau).max() + 1e-6
        for j, drive in enumerate(drives):
            want = r[4 * n + j] if drive is None else _motor_volts(drive, qd[j], qdd[j], float(r[4 * n + j]))
            assert abs(r[3 * n + j] - want) <= 1e-5 * max(1.0, abs(want)), (j, drive is None)


_F = st.floats(-3.0, 3.0, width=32)


@settings(max_examples=200, deadline=None)
@given(r0=st.lists(_F, min_size=9, max_size=9))
def test_feedforward_bit_exact_in_c(clib, r0) -> None:
    task = DH3.task
    data = np.ascontiguousarray(task.data)
    r_py = np.zeros(15, np.float32)
    r_py[:9] = r0
    r_c = r_py.copy()
    task.feedforward(task.data, r_py)
    clib.task_model_feedforward(ptr(data[task.model_offset:]), ptr(data[task.drives_offset:]), 3, ptr(r_c))
    assert r_py.tobytes() == r_c.tobytes()


def test_pid_feedforward_tracks_the_helix_better_and_its_c_isr_is_the_same_bits(clib_for, isr_traces):
    on = DH3.firmware("pid", "fixed", fc_hz=15.915494309189533)
    off = DH3.firmware("pid", "fixed", fc_hz=15.915494309189533, feedforward=False)
    err = {}
    for name, fw in (("on", on), ("off", off)):
        tr = simulate(fw, plant_params=DH3.arm, seconds=8.0)
        assert tr.stop_reason == "completed"
        err[name] = float(np.sqrt(np.mean((tr.q_des - tr.q_true) ** 2)))
    assert err["on"] < 0.5 * err["off"], err
    _c_isr_is_the_same_bits(clib_for(on), isr_traces, on, seed=5)


def _c_isr_is_the_same_bits(lib, isr_traces, fw, seed: int) -> None:
    """The C ISR of ``fw``'s board and task against the Python one, on a count trace with dropped samples, a
    watchdog outage and a range fault (its default gains)."""
    gains = fw.encode_gains(fw.default_gains)
    qposcnt, rx = isr_traces.count_trace(fw, seed=seed, n_ticks=3000, outage_at=1000, range_at=2000)
    isr_traces.assert_same_runs(isr_traces.python_trace(fw, gains, qposcnt, rx),
                                isr_traces.c_trace(lib, fw, fw.controller, gains, qposcnt, rx))


SMC_GAINS = {"s": [20.0] * 3, "k": [4.0] * 3}


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_smc_runs_on_the_dh_arm_with_its_motors_and_its_c_isr_is_the_same_bits(clib_for, isr_traces, arith):
    fw = make_firmware("smc", arith, task=DH3.task, board=DH3.board, gains=SMC_GAINS, phi=0.5)
    assert fw.io.v_limit == (47.3,) * 3
    # the equivalent control's constants are this arm's motors through its 119:1 gears (c_tau: eta 0.8)
    si = make_firmware("smc", "float", task=DH3.task, board=DH3.board, gains=SMC_GAINS).encode_gains(
        fw.default_gains)
    got = [float(si[j * smc.NGJ + g]) for j in range(3) for g in (smc.G_CACC, smc.G_CVEL, smc.G_CTAU)]
    want = [119.0 * 0.0043 * 1.88 / 1.73, 119.0 * 1.06, 1.88 / (0.8 * 119.0 * 1.73)] * 3
    np.testing.assert_allclose(got, want, rtol=1e-6)
    tr = simulate(fw, plant_params=DH3.arm, seconds=8.0)
    assert tr.stop_reason == "completed" and np.abs(tr.volts).max() <= 47.3
    assert np.sqrt(np.mean((tr.q_des - tr.q_true) ** 2)) < 1e-3  # rad: on the helix
    _c_isr_is_the_same_bits(clib_for(fw), isr_traces, fw, seed=6)


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_flic_scales_its_output_universe_to_the_bridge(arith) -> None:
    """The first call after a reset (no integral, no derivative, no feed-forward): the fuzzy surface's
    output, scaled by V_s / 24 exactly as the chip does it (one Q24 multiply, or one float32 multiply)."""
    A = {"fixed": arith_.IQ, "float": arith_.F32}[arith]
    fw = make_firmware("flic", arith, feedforward=False)
    gains = fw.encode_gains([10.0, 1.0, 0.0, 10.0, 1.0, 0.0])
    ref = np.zeros(10, fw.dtype)
    ref[0:2] = [A.const(0.03, 24), A.const(-0.05, 24)]  # errors within the e universe
    outs = {}
    for v in (24.0, 47.3):
        step = closure_kernel(flic.make_flic_step(A, v_limit=v))
        cs, out = np.zeros(fw.n_ctrl, fw.dtype), np.zeros(2, fw.dtype)
        step(cs, gains, ref, np.zeros(2, fw.dtype), out)
        outs[v] = out
    k = A.const(47.3 / 24.0, flic.Q_SCALE)
    want = [A.rsmpy(u, k, flic.Q_SCALE) for u in outs[24.0]] if arith == "fixed" else outs[24.0] * k
    assert np.array_equal(outs[47.3], np.array(want, fw.dtype)) and np.all(outs[24.0] != 0)


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_flic_runs_on_the_dh_arm_and_its_c_isr_is_the_same_bits(clib_for, isr_traces, arith) -> None:
    gains = {"fkp": [10.0] * 3, "fkd": [1.0] * 3, "fki": [300.0] * 3}
    fw = make_firmware("flic", arith, task=DH3.task, board=DH3.board, gains=gains)
    tr = simulate(fw, plant_params=DH3.arm, seconds=8.0)
    assert tr.stop_reason == "completed" and np.abs(tr.volts).max() <= 47.3
    assert np.sqrt(np.mean((tr.q_des - tr.q_true) ** 2)) < 2e-3
    _c_isr_is_the_same_bits(clib_for(fw), isr_traces, fw, seed=8)


def test_smc_is_refused_on_a_torque_driven_joint() -> None:
    planar = load_arm(ROOT / "arms" / "planar3r.toml")
    sys3 = load_system(ROOT / "arms" / "planar3r.toml")
    task = make_task("joint-quintic", {"home": list(sys3.task.home), "goal": list(sys3.task.home),
                                       "seconds": 1.0, "model": nominal_model(planar),
                                       "drives": nominal_drives(planar)})
    with pytest.raises(ValueError, match="joint 1 is torque-driven: it has no motor model; the law needs"):
        make_firmware("smc", "fixed", task=task, board=sys3.board, gains=SMC_GAINS)


def test_the_drive_block_is_checked() -> None:
    good = nominal_drives(load_arm(ROOT / "arms" / "dh3dof.toml"))
    with pytest.raises(ValueError, match=r"drives\[2\].efficiency = 1.5 is outside the allowed range"):
        rnea.pack_drives([good[0], {**good[1], "efficiency": 1.5}, None])
    with pytest.raises(ValueError, match=r"drives\[1\]: takes"):
        rnea.pack_drives([{"R_a": 1.0}])
    with pytest.raises(ValueError, match="drives for 2 joints; the task has 3"):
        make_task("joint-quintic", {"home": [0.0] * 3, "goal": [0.1] * 3, "seconds": 1.0,
                                    "model": nominal_model(DH3.arm), "drives": good[:2]})
    fw = make_firmware("pid", "fixed", task=DH3.task, board=DH3.board, gains=DH3.gains["pid"])
    assert fw.task.has_model  # the default feed-forward on: no longer refused on this arm
