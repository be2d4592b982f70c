"""Stability screening: poles of the linearised discrete closed loop, checked against python-control."""

import control
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import ctrlparts, flic, make_firmware, pid
from hil.loop import simulate_batch
from plant.robot import PlantParams
from tuning import screening

PP = PlantParams.default()


@settings(max_examples=40)
@given(st.tuples(st.floats(1, 2000), st.floats(0, 20000), st.floats(0, 50)))
def test_polynomial_poles_equal_python_control_feedback(g) -> None:
    fw = make_firmware("pid", "fixed")
    kp, ki, kd = g
    poles = screening.closed_loop_poles(fw, np.array([kp, ki, kd, kp, ki, kd]), PP)[0]
    a, b = pid.filter_coefficients(50.0)
    z = control.TransferFunction.z
    ctl = kp + kd * b * (z - 1) / (z - a)
    if ki * 1e-3 >= ctrlparts.INTEGRATOR_LSB:
        ctl = ctl + ki * 1e-3 / (z - 1)
    num, den = screening.joint_plant(PP, 0, 0.0)
    ref = control.poles(control.feedback(ctl * control.tf(num, den, 1e-3), 1))
    # python-control cancels the filter pole when kd = 0; the spectral radius decides stability
    assert abs(np.abs(poles).max() - np.abs(ref).max()) < 1e-6
    if len(poles) == len(ref):
        assert np.allclose(np.sort(np.abs(poles)), np.sort(np.abs(ref)), atol=1e-6)


def test_default_gains_of_every_controller_pass() -> None:
    for controller in ("pid", "flic", "smc"):
        fw = make_firmware(controller, "fixed")
        assert screening.is_stable(fw, fw.default_gains, PP), controller


def test_integral_heavy_pid_is_rejected_and_really_is_unstable() -> None:
    fw = make_firmware("pid", "fixed")
    bad = np.array([10.0, 20000.0, 0.0, 10.0, 20000.0, 0.0])
    assert not screening.is_stable(fw, bad, PP)
    assert max(np.abs(p).max() for p in screening.closed_loop_poles(fw, bad, PP)) > 1.0
    # the simulated loop agrees: the run diverges or rings far worse than the screened-stable defaults
    res = simulate_batch(fw, np.array([bad, fw.default_gains]), PP, seconds=28.0)
    assert res.costs[0] > 10 * res.costs[1]


def test_pure_sign_smc_is_not_linearisable_and_passes() -> None:
    fw = make_firmware("smc", "fixed", phi=0.0)
    assert fw is make_firmware("smc", "fixed")  # the default SMC is the sign law
    assert screening.closed_loop_poles(fw, fw.default_gains, PP) == []
    assert screening.is_stable(fw, fw.default_gains, PP)
    assert screening.is_stable(fw, fw.gain_bounds[1], PP)  # whatever the gains: the simulation judges


def test_boundary_layer_smc_is_still_screened() -> None:
    fw = make_firmware("smc", "fixed", phi=0.5)
    assert len(screening.closed_loop_poles(fw, fw.default_gains, PP)) == 4  # joint 1 at 3 poses, joint 2
    assert screening.is_stable(fw, fw.default_gains, PP)
    thin = make_firmware("smc", "fixed", phi=1e-3)  # k / phi = 24000 V s/rad: far beyond the sampled loop
    assert not screening.is_stable(thin, np.array([20.0, 24.0, 20.0, 24.0]), PP)


def test_feedforward_switch_does_not_move_the_poles() -> None:
    for controller in ("pid", "flic"):
        on, off = make_firmware(controller, "fixed"), make_firmware(controller, "fixed", feedforward=False)
        for p_on, p_off in zip(screening.closed_loop_poles(on, on.default_gains, PP),
                               screening.closed_loop_poles(off, off.default_gains, PP), strict=True):
            assert np.array_equal(p_on, p_off)


def test_flic_linearisation_uses_the_surface_slopes() -> None:
    sx, sy = flic.flc_slopes()
    assert 15.0 < sx < 25.0 and 1.5 < sy < 2.5
    fw = make_firmware("flic", "fixed")
    assert screening.is_stable(fw, np.array([150.0, 1.0, 300.0, 150.0, 1.0, 300.0]), PP)  # kp_eq ~ 3000 V/rad
    assert not screening.is_stable(fw, np.array([400.0, 1.0, 300.0, 400.0, 1.0, 300.0]), PP)  # ~ 8000 V/rad
