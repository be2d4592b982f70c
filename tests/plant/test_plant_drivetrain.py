"""Drive-train pieces: friction curve, backlash dead band, PWM driver, encoder quantisation, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant.drivetrain import (
    JOINT2_RATIO,
    BacklashParams,
    EncoderParams,
    FrictionParams,
    GearParams,
    armature_voltage,
    backlash_torque,
    encoder_counts,
    friction_torque,
)

rates = st.floats(-50.0, 50.0, allow_nan=False)


def test_gear_ratios() -> None:
    g = GearParams()
    assert g.n1 == 86.0
    assert g.n2 == pytest.approx(86.0 * 44.0 / 13.0, rel=1e-15) == JOINT2_RATIO


@pytest.mark.parametrize("fr", [FrictionParams.joint1(), FrictionParams.joint2()], ids=["j1", "j2"])
def test_friction_shape(fr: FrictionParams) -> None:
    # odd, Stribeck peak above the Coulomb level at low speed, then Coulomb + viscous
    v = np.linspace(1e-4, 5.0, 20001)
    f = friction_torque(v, fr)
    np.testing.assert_array_equal(friction_torque(-v, fr), -f)
    assert f.max() > fr.g4
    assert f.max() <= fr.g1 + fr.g4 + fr.g6 * 5.0
    assert friction_torque(5.0, fr) == pytest.approx(fr.g4 + fr.g6 * 5.0, rel=1e-6)
    assert friction_torque(0.0, fr) == 0.0


@given(v=rates)
def test_friction_dissipates(v: float) -> None:
    for fr in (FrictionParams.joint1(), FrictionParams.joint2()):
        assert friction_torque(v, fr) * v >= 0.0


def test_friction_eq16_formula() -> None:
    fr = FrictionParams(g1=3.0, g2=100.0, g3=10.0, g4=0.1, g5=70.0, g6=0.01)
    v = 0.013
    want = 3 * (math.tanh(100 * v) - math.tanh(10 * v)) + 0.1 * math.tanh(70 * v) + 0.01 * v
    assert float(friction_torque(v, fr)) == pytest.approx(want, rel=1e-14)


@given(delta=st.floats(-0.01, 0.01), rate=rates)
def test_backlash_dead_band(delta: float, rate: float) -> None:
    bl = BacklashParams.joint1()
    t = backlash_torque(delta, rate, bl)
    if abs(delta) <= bl.width / 2:
        assert t == 0.0
    elif delta > 0:
        assert t >= 0.0  # contact can push, never pull
    else:
        assert t <= 0.0
    if rate == 0.0 and abs(delta) > bl.width / 2:
        assert t == pytest.approx(bl.stiffness * (abs(delta) - bl.width / 2) * math.copysign(1, delta))


def test_backlash_validation() -> None:
    with pytest.raises(ValueError, match="BacklashParams.stiffness"):
        BacklashParams(width=1e-3, stiffness=0.0)
    with pytest.raises(ValueError, match="BacklashParams.width"):
        BacklashParams(width=-1e-3, stiffness=1.0)


@given(duty=st.floats(-1.0, 2.0), direction=st.sampled_from([0, 1]), emf=st.floats(-100.0, 100.0))
def test_pwm_driver(duty: float, direction: int, emf: float) -> None:
    v = armature_voltage(duty, direction, True, emf, 24.0)
    d = min(max(duty, 0.0), 1.0)
    assert v == (d * 24.0 if direction else -d * 24.0)
    assert abs(v) <= 24.0
    off = armature_voltage(duty, direction, False, emf, 24.0)
    assert off == min(max(emf, -24.0), 24.0)  # bridge off: diodes clamp the terminals to the rails


def test_pwm_bad_direction() -> None:
    with pytest.raises(ValueError, match="direction"):
        armature_voltage(0.5, 2, True, 0.0, 24.0)


@given(theta=st.floats(-1e4, 1e4, allow_nan=False))
def test_encoder_quantisation(theta: float) -> None:
    for lines in (3600, 500):
        c = encoder_counts(theta, lines)
        step = 2 * math.pi / (4 * lines)
        assert c == math.floor(theta * (4 * lines / (2 * math.pi)))
        assert (c - 1) * step <= theta <= (c + 2) * step  # within one count of the edge (float rounding)


def test_encoder_counts_per_rev() -> None:
    assert encoder_counts(2 * math.pi + 1e-9, 3600) == 14400
    assert encoder_counts(2 * math.pi + 1e-9, 500) == 2000
    assert encoder_counts(-1e-12, 500) == -1
    with pytest.raises(ValueError, match="EncoderParams.lines2"):
        EncoderParams(lines2=0)
