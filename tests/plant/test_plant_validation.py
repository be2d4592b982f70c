"""Validation of the whole plant kernel against physics: energy, motor-arm coupling, free motor, encoders,
backlash, gear losses, the driver's current limit, an independent stiff ODE solution, the bits of the plant
before these features (a recording), and compiled/interpreted/batched bit-identity.

Run ``pytest tests/plant/test_plant_validation.py -s -q -n 0`` to see the measured figures (lines ``FIGURE``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from plant.arm import ArmParams, gravity, potential_energy
from plant.drivetrain import BacklashParams, EncoderParams, FrictionParams, GearParams
from plant.motor import MotorParams
from plant.robot import (
    NSTATE,
    S_DEL1,
    S_DEL2,
    S_DELD1,
    S_DELD2,
    S_I1,
    S_I2,
    S_ILIM1,
    S_ILIM2,
    S_IPK1,
    S_IPK2,
    S_Q01,
    S_Q02,
    S_Q1,
    S_Q2,
    S_QD1,
    S_QD2,
    S_T,
    S_TH1,
    S_TH2,
    S_WM1,
    S_WM2,
    PlantParams,
    Robot,
    initial_state,
    joint_angles,
    pack,
    plant_energy,
    plant_step,
)

sys.path.insert(0, str(Path(__file__).parent))
from _reference import rigid_reference  # noqa: E402

RIGID = (BacklashParams.rigid(), BacklashParams.rigid())
NO_FRICTION = (FrictionParams.none(), FrictionParams.none())
NO_LIMIT = tuple(dataclasses.replace(m, I_limit=0.0) for m in (MotorParams.joint1(), MotorParams.joint2()))
GOLDEN = Path(__file__).with_name("golden_plant_2026-12-12.npz")


def before_these_features(payload_kg: float = 0.0) -> PlantParams:
    """The plant as it was on 2026-12-12 (the recording): encoders on the motors, ideal gears, no current
    limit, and that day's friction and 0.1-degree backlash."""
    return PlantParams.default(payload_kg).replace(
        motors=NO_LIMIT, gears=GearParams.lossless(), encoders=EncoderParams(place1="motor"),
        friction=(FrictionParams(g1=0.02, g2=100.0, g3=10.0, g4=0.05, g5=100.0, g6=0.01),
                  FrictionParams(g1=0.01, g2=100.0, g3=10.0, g4=0.02, g5=100.0, g6=0.005)),
        backlash=(BacklashParams(width=math.radians(0.1), stiffness=300.0, damping=1.0),
                  BacklashParams(width=math.radians(0.1), stiffness=150.0, damping=0.4)))


@numba.njit(cache=True)
def _run(state, pcoef, inputs, enable, log):
    """inputs[k] = (duty1, dir1, duty2, dir2); log[k] = state after step k; returns the last counts."""
    counts = np.zeros(2, dtype=np.int64)
    counts_log = np.zeros((inputs.shape[0], 2), dtype=np.int64)
    for k in range(inputs.shape[0]):
        plant_step(state, pcoef, inputs[k, 0], int(inputs[k, 1]), inputs[k, 2], int(inputs[k, 3]), enable,
                   counts)
        log[k, :] = state
        counts_log[k, :] = counts
    return counts_log


def run(params: PlantParams, q0, inputs: np.ndarray, enable: bool = True, state: np.ndarray | None = None):
    s = initial_state(params, q0) if state is None else state
    log = np.empty((len(inputs), NSTATE))
    counts = _run(s, pack(params), np.ascontiguousarray(inputs, dtype=np.float64), enable, log)
    return log, counts


def run_enable(params: PlantParams, q0, inputs: np.ndarray):
    """``inputs[k] = (duty1, dir1, duty2, dir2, enable)``, stepped from Python (the recording's inputs)."""
    pc, s, c = pack(params), initial_state(params, q0), np.zeros(2, dtype=np.int64)
    log = np.empty((len(inputs), NSTATE))
    counts = np.empty((len(inputs), 2), dtype=np.int64)
    for k, u in enumerate(inputs):
        plant_step(s, pc, u[0], int(u[1]), u[2], int(u[3]), bool(u[4]), c)
        log[k], counts[k] = s, c
    return log, counts


def volts_to_inputs(volts: np.ndarray, vs: float = 24.0) -> np.ndarray:
    v = np.clip(volts, -vs, vs)
    cols = [np.abs(v[:, 0]) / vs, v[:, 0] >= 0, np.abs(v[:, 1]) / vs, v[:, 1] >= 0]
    return np.stack(cols, axis=1).astype(float)


def conservative(params: PlantParams, with_backlash: bool) -> PlantParams:
    """No friction, no damping, ideal gears; a bus far above any back-emf so the off bridge never conducts."""
    motors = tuple(dataclasses.replace(m, B_m=0.0, V_supply=1e4) for m in params.motors)
    bl = tuple(dataclasses.replace(b, damping=0.0) for b in params.backlash) if with_backlash else RIGID
    return params.replace(motors=motors, friction=NO_FRICTION, backlash=bl, gears=GearParams.lossless())


def energy_error(params: PlantParams, q0, seconds: float = 5.0) -> tuple[float, float]:
    """``(max |E(t) - E(0)|, max V - min V)`` [J] for the unforced arm released from rest at q0: the
    energy error and the swing of potential energy it is measured against."""
    n = round(seconds / params.dt)
    log, _ = run(params, q0, np.zeros((n, 4)), enable=False)
    e0 = plant_energy(initial_state(params, q0), params)
    rows = log[::5]
    e = np.array([plant_energy(r, params) for r in rows])
    v = np.array([potential_energy(r[[S_Q1, S_Q2]], params.arm) for r in rows])
    assert np.all(log[:, [S_I1, S_I2]] == 0.0)  # open circuit: no current ever flows
    return float(np.abs(e - e0).max()), float(v.max() - v.min())


def energy_drift(params: PlantParams, q0, seconds: float = 5.0) -> float:
    """max |E(t) - E(0)| / (max V - min V) for the unforced arm released from rest at q0."""
    error, swing = energy_error(params, q0, seconds)
    return error / swing


@pytest.mark.parametrize("with_backlash", [False, True], ids=["rigid", "backlash"])
def test_energy_drift_figure(with_backlash: bool) -> None:
    params = conservative(PlantParams.default(), with_backlash)
    rng = np.random.default_rng(20240601)
    worst = max(energy_drift(params, rng.uniform(-math.pi, math.pi, 2)) for _ in range(8))
    print(f"FIGURE energy drift ({'backlash' if with_backlash else 'rigid'}, 5 s, dt=1 ms, substeps="
          f"{params.substeps}): worst {worst:.3e} of the potential-energy swing")
    assert worst < 1e-4


@settings(max_examples=20)
@given(q1=st.floats(-math.pi, math.pi), q2=st.floats(-math.pi, math.pi), payload=st.sampled_from([0.0, 0.3]),
       with_backlash=st.booleans())
@example(q1=-1.5, q2=0.0, payload=0.0, with_backlash=True)  # failed a bound of 1e-4 of the swing
def test_energy_drift_property(q1: float, q2: float, payload: float, with_backlash: bool) -> None:
    """Rigid, RK4's energy error is at round-off (at most 1.3e-12 of the swing in over 100 releases). With the
    undamped backlash springs the RK4 sub-step across the band edge's kink dominates it, and it falls more
    slowly than the swing as the release nears the bottom (4e-7 J at a 1.5 mJ swing, 5e-5 J at 2.3 J: about
    swing^0.66). So the bound is 1e-4 of the geometric mean of the swing and the arm's whole potential
    range (bottom to top): 1e-4 of the swing for a release from the top, looser only near the bottom (0.7 %
    of a 1 mJ swing); over 790 releases, a third of them near the bottom, the worst was 0.17 of it. A bound
    of 1e-4 of the swing alone fails near the bottom: hypothesis found q1 = -1.5, q2 = 0 with backlash
    (1.5e-4 of a 5.5 mJ swing), and releases near the bottom reached 3.4e-4."""
    params = conservative(PlantParams.default(payload), with_backlash)
    poses = ((q1, q2), (-math.pi / 2, 0.0), (math.pi / 2, 0.0))  # released, bottom, top
    v = [potential_energy(np.array(q), params.arm) for q in poses]
    if v[0] - v[1] < 1e-3:  # released (almost) at the bottom: no swing to measure against
        return
    error, swing = energy_error(params, (q1, q2), seconds=2.0)
    if with_backlash:
        assert error < 1e-4 * math.sqrt(swing * (v[2] - v[1]))
    else:
        assert error < 1e-9 * swing


@pytest.mark.parametrize("backlash", [RIGID, None], ids=["rigid", "backlash"])
def test_unforced_energy_never_increases_with_losses(backlash) -> None:
    """Bridge off, released from rest: friction, contact damping and the gear losses only take energy out,
    period by period (losses, friction and backlash at their defaults)."""
    params = PlantParams.default(payload_kg=0.2)
    if backlash is not None:
        params = params.replace(backlash=backlash)
    worst, drop = -math.inf, []
    for q0 in ((0.0, 0.0), (1.0, -2.0), (-0.5, 2.5), (2.0, 1.0)):
        log, _ = run(params, q0, np.zeros((2000, 4)), enable=False)
        e = np.array([plant_energy(r, params) for r in [initial_state(params, q0), *log]])
        worst = max(worst, float(np.diff(e).max()))
        drop.append(e[0] - e[-1])
    print(f"FIGURE unforced energy with losses ({'rigid' if backlash else 'backlash'}): largest step change "
          f"{worst:.3e} J, drops over 2 s {np.round(drop, 3)} J")
    assert worst <= 0.0
    # the gear losses take out more than friction alone
    lossless = params.replace(gears=GearParams.lossless())
    log, _ = run(lossless, (1.0, -2.0), np.zeros((2000, 4)), enable=False)
    e0 = plant_energy(initial_state(params, (1.0, -2.0)), params)
    assert plant_energy(log[-1], lossless) > e0 - drop[1]


def braking_coefficients(params: PlantParams) -> np.ndarray:
    return np.array([n * n * (m.K_m * m.K_b / m.R_a + m.B_m) for m, n in zip(params.motors, params.ratios,
                                                                             strict=True)])


def _back_driven_speed(tau: float, d: float, eta: float, vs: float) -> float:
    """Rotor speed w (link side) with d w = eta-loss-reduced torque: d w = tau - (1 - eta) |tau| s(w)."""
    w = tau / d
    for _ in range(200):
        w = (tau - (1.0 - eta) * abs(tau) * w / math.sqrt(w * w + vs * vs)) / d
    return w


@pytest.mark.parametrize("gears", [GearParams.lossless(), GearParams()], ids=["ideal", "lossy"])
@pytest.mark.parametrize("backlash", [RIGID, None], ids=["rigid", "backlash"])
def test_shorted_armature_fall_speed(backlash, gears: GearParams) -> None:
    """V = 0 from the horizontal pose: the quasi-steady fall speed balances gravity and braking torque; with
    gear losses the falling link back-drives the rotor, which receives eta of the gravity torque."""
    params = PlantParams.default().replace(friction=NO_FRICTION, gears=gears)
    if backlash is not None:
        params = params.replace(backlash=backlash)
    log, _ = run(params, (0.0, 0.0), np.zeros((300, 4)))
    d = braking_coefficients(params)
    # quasi-steady speed = mean over a window after the release transient (and, with backlash, the gear
    # rattle: contact modes at ~130 rad/s, damping ratio 0.2) has died out; the arm is still near horizontal
    # The braking torque acts on the rotor, so the speed is the rotor's, seen at the joint (theta_m / n). For
    # rigid gears it is the link rate; with backlash the link differs by the gear spring unwinding as the
    # gravity load changes (d(tau_g / k)/dt, ~1 % of the slow joint-2 speed here).
    k0, k1 = 150, 299
    n = np.array(params.ratios)
    got = (log[k1, [S_TH1, S_TH2]] - log[k0, [S_TH1, S_TH2]]) / n / ((k1 - k0) * params.dt)
    want = np.mean([[_back_driven_speed(-gt, dj, eta, gears.loss_speed)
                      for gt, dj, eta in zip(gravity(row[[S_Q1, S_Q2]], params.arm), d, gears.efficiencies,
                                             strict=True)]
                     for row in log[k0 + 1:k1 + 1]], axis=0)
    err = float(np.max(np.abs(got / want - 1.0)))
    assert abs(log[-1, S_Q1]) < math.radians(8.0)
    assert np.all(log[:, [S_ILIM1, S_ILIM2]] == 0.0)  # braking currents well below the driver's limits
    label = ("rigid" if backlash is not None else "backlash") + (", lossy" if gears.eta1 < 1.0 else "")
    print(f"FIGURE shorted-armature fall speed ({label}): {got} rad/s vs gravity/braking {want}: "
          f"relative error {err:.3e}")
    assert err < 0.02


def test_free_motor_steady_speed() -> None:
    """No load (massless arm, no gravity, no friction): constant voltage gives V K_m / (R_a B_m + K_m K_b)."""
    arm = ArmParams(m1=0.0, m2=0.0, Izz1=0.0, Izz2=0.0, g=0.0)
    params = PlantParams.default().replace(arm=arm, friction=NO_FRICTION, backlash=RIGID)
    volts = np.array([12.0, -7.0])
    log, _ = run(params, (0.0, 0.0), volts_to_inputs(np.tile(volts, (300, 1))))
    want = volts * np.array([m.free_speed_per_volt for m in params.motors])
    got = log[-1, [S_WM1, S_WM2]]
    err = float(np.max(np.abs(got / want - 1.0)))
    print(f"FIGURE free-motor steady speed: {got} rad/s vs analytic {want}: relative error {err:.3e}")
    assert err < 1e-3


def test_driver_disabled_open_circuit_and_regeneration() -> None:
    """Bridge off: below the rails the current dies and the rotor coasts; above them the diodes brake it."""
    arm = ArmParams(m1=0.0, m2=0.0, Izz1=0.0, Izz2=0.0, g=0.0)
    params = PlantParams.default().replace(arm=arm, friction=NO_FRICTION, backlash=RIGID)
    log, _ = run(params, (0.0, 0.0), volts_to_inputs(np.tile([24.0, 24.0], (300, 1))))
    state = log[-1].copy()
    spun = state[[S_WM1, S_WM2]].copy()
    # same plant on a 12 V bus, bridge off: emf ~ 24 V > 12 V -> regenerative braking down to the rail
    low = params.replace(motors=tuple(dataclasses.replace(m, V_supply=12.0) for m in params.motors))
    log2, _ = run(low, (0.0, 0.0), np.zeros((300, 4)), enable=False, state=state)
    cur = log2[:, [S_I1, S_I2]]
    assert np.all(cur[0] < 0.0)  # generator current opposes the motion
    assert np.all(cur <= 0.0)  # the diodes never let the bus drive the motor
    rail_speed = np.array([12.0 / m.K_b for m in params.motors])
    w = log2[:, [S_WM1, S_WM2]]
    assert np.all(w[0] < spun)
    # braked down to the rail, then open circuit: the rotor only coasts on its own viscous friction
    for j, m in enumerate(params.motors):
        k_open = int(np.argmax(np.abs(cur[:, j]) < 1e-12))
        assert 0 < k_open < 100
        assert w[k_open, j] == pytest.approx(rail_speed[j], rel=5e-3)
        coast = w[k_open, j] * np.exp(-m.B_m / m.J_m * params.dt * (len(w) - 1 - k_open))
        assert w[-1, j] == pytest.approx(coast, rel=1e-6)
    assert np.all(np.abs(cur[100:]) < 1e-12)


@pytest.mark.parametrize("place1", ["link", "motor"])
def test_encoder_counts_are_the_quantised_shaft_angle(place1: str) -> None:
    """Joint 1's encoder counts the link angle since power-up (default) or the rotor's; joint 2's, the
    rotor's."""
    params = PlantParams.default(payload_kg=0.2).replace(encoders=EncoderParams(place1=place1))
    rng = np.random.default_rng(7)
    volts = np.repeat(rng.uniform(-24.0, 24.0, (40, 2)), 25, axis=0)
    log, counts = run(params, (0.3, -0.2), volts_to_inputs(volts))
    cols = ((S_Q1, S_Q01, S_DEL1, S_TH1, 3600, place1), (S_Q2, S_Q02, S_DEL2, S_TH2, 500, "motor"))
    for j, (sq, sq0, sd, sth, lines, place) in enumerate(cols):
        n = params.ratios[j]
        theta = n * (log[:, sq] - log[:, sq0] + log[:, sd])
        np.testing.assert_array_equal(theta, log[:, sth])
        angle = log[:, sq] - log[:, sq0] if place == "link" else theta
        want = np.floor(angle * (4 * lines / (2 * math.pi))).astype(np.int64)
        np.testing.assert_array_equal(counts[:, j], want)
        assert counts[:, j].min() < 0 < counts[:, j].max()  # both directions exercised
    if place1 == "link":
        # the link encoder sees the backlash and compliance: counts that the motor-side angle would not give
        from_rotor = np.floor(log[:, S_TH1] / params.ratios[0] * (4 * 3600 / (2 * math.pi))).astype(np.int64)
        assert np.abs(counts[:, 0] - from_rotor).max() > 10


def test_joint1_counts_per_link_revolution() -> None:
    """Joint 1 turned through one full link revolution (no gravity or friction, driven at 24 V): its
    encoder, on the link, reads 14,400 counts; joint 2's, on the motor, 2,000 per motor turn."""
    params = PlantParams.default().replace(arm=ArmParams(g=0.0), friction=NO_FRICTION)
    s = initial_state(params)
    pc, c = pack(params), np.zeros(2, dtype=np.int64)
    before = 0
    while s[S_Q1] < 2.0 * math.pi:
        before = int(c[0])
        plant_step(s, pc, 1.0, 1, 0.3, 1, True, c)
        assert s[S_T] < 20.0
    assert before < 14_400 <= c[0] == math.floor(s[S_Q1] * 14_400 / (2 * math.pi))
    assert c[0] - 14_400 <= s[S_QD1] * params.dt * 14_400 / (2 * math.pi) + 1  # within one period's travel
    assert c[1] == math.floor(s[S_TH2] * 2000 / (2 * math.pi)) and c[1] > 2000
    assert 2 * math.pi / 14_400 == pytest.approx(math.radians(0.025), rel=1e-15)


@pytest.mark.parametrize("name", ["backlash", "rigid", "mixed"])
def test_features_off_give_the_recorded_bits(name: str) -> None:
    """Encoder 1 on the motor, eta = 1 and no current limit reproduce the plant of 2026-12-12 bit for bit:
    state and counts, through drive, regeneration and a disabled bridge (recorded before these features)."""
    params, q0 = {"backlash": (before_these_features(0.1), (0.4, -1.0)),
                  "rigid": (before_these_features(0.3).replace(backlash=RIGID), (0.0, 0.0)),
                  "mixed": (before_these_features().replace(backlash=(before_these_features().backlash[0],
                                                                      BacklashParams.rigid())),
                            (1.0, 0.5))}[name]
    golden = np.load(GOLDEN)
    log, counts = run_enable(params, q0, golden[f"{name}_inputs"])
    old = np.ascontiguousarray(log[:, :17])  # the state of that day; the rest is new (limit counters, peaks)
    np.testing.assert_array_equal(old[9::10], golden[f"{name}_states_every10"])
    assert hashlib.sha256(old.tobytes()).hexdigest() == str(golden[f"{name}_sha256"])
    np.testing.assert_array_equal(counts, golden[f"{name}_counts"])
    assert np.all(log[:, [S_ILIM1, S_ILIM2]] == 0.0)
    assert log[:, S_IPK1].max() > 10.0  # far above today's 2.2 A limit: the comparison means something
    # encoder 1 on the link changes only its counts; the physics keeps its bits
    log_l, counts_l = run_enable(params.replace(encoders=EncoderParams()), q0, golden[f"{name}_inputs"])
    assert log_l.tobytes() == log.tobytes() and np.array_equal(counts_l[:, 1], counts[:, 1])
    assert not np.array_equal(counts_l[:, 0], counts[:, 0])


def _stalled(limits: tuple[float, float]) -> PlantParams:
    """Rotors locked by links of enormous inertia (rigid gears, no gravity), drivers limited to ``limits``."""
    motors = tuple(dataclasses.replace(m, I_limit=lim) for m, lim in zip(NO_LIMIT, limits, strict=True))
    return PlantParams.default().replace(arm=ArmParams(Izz1=1e6, Izz2=1e6, g=0.0), backlash=RIGID,
                                         motors=motors)


def test_stalled_motor_settles_at_the_current_limit() -> None:
    """24 V into a stalled motor: the driver holds the current at its limit (it would reach 24 V / R_a),
    approaching it with the armature's time constant, and counts every period it acts."""
    params = _stalled((2.2, 1.7))
    log, _ = run(params, (0.0, 0.0), volts_to_inputs(np.tile([24.0, -24.0], (40, 1))))
    assert log[-1, S_I1] == pytest.approx(2.2, rel=1e-12) and log[-1, S_I2] == pytest.approx(-1.7, rel=1e-12)
    assert np.all(np.abs(log[:, [S_I1, S_I2]]) <= np.array([2.2, 1.7]) * (1 + 1e-12))
    np.testing.assert_array_equal(log[:, S_ILIM1], np.arange(1, 41))
    np.testing.assert_array_equal(log[:, S_ILIM2], np.arange(1, 41))
    peaks = np.maximum.accumulate(np.abs(log[:, [S_I1, S_I2]]))
    np.testing.assert_array_equal(log[:, [S_IPK1, S_IPK2]], peaks)
    # the exact ZOH approach: after the first period the current is within exp(-dt/tau_e) of the limit
    tau_e = params.motors[0].L_a / params.motors[0].R_a
    assert 2.2 - log[0, S_I1] == pytest.approx(2.2 * math.exp(-params.dt / tau_e), rel=1e-9)
    # 3 V drives 3 / R_a = 1.84 A and 0.41 A: below both limits, so they never act
    low, _ = run(params, (0.0, 0.0), volts_to_inputs(np.tile([3.0, 3.0], (40, 1))))
    assert low[-1, S_I1] == pytest.approx(3.0 / 1.63, rel=1e-6) and low[-1, S_I2] == pytest.approx(3.0 / 7.31)
    assert np.all(low[:, [S_ILIM1, S_ILIM2]] == 0.0)


@pytest.mark.parametrize("none", [0.0, math.inf])
def test_no_current_limit_gives_the_unlimited_bits(none: float) -> None:
    stalled = _stalled((none, none))
    log, _ = run(stalled, (0.0, 0.0), volts_to_inputs(np.tile([24.0, -24.0], (40, 1))))
    assert log[-1, S_I1] == pytest.approx(24.0 / 1.63, rel=1e-6)
    assert np.all(log[:, [S_ILIM1, S_ILIM2]] == 0.0)
    assert pack(stalled).tobytes() == pack(_stalled((0.0, 0.0))).tobytes()


def test_current_limit_lets_a_loaded_arm_move() -> None:
    """The default arm at full voltage: the limits act while the current would exceed them, the current never
    settles above them while the bridge can hold it, and the peak is reported."""
    params = PlantParams.default(payload_kg=0.3)
    log, _ = run(params, (0.0, 0.0), volts_to_inputs(np.tile([24.0, 24.0], (300, 1))))
    assert 0 < log[-1, S_ILIM1] <= 300 and 0 < log[-1, S_ILIM2] <= 300
    assert log[-1, S_IPK1] <= 2.2 * (1 + 1e-12) and log[-1, S_IPK2] <= 1.7 * (1 + 1e-12)
    assert log[-1, S_IPK1] == pytest.approx(np.abs(log[:, S_I1]).max(), abs=0.05)


def test_backlash_width_zero_is_the_rigid_plant_bit_for_bit() -> None:
    stiff_but_zero = (BacklashParams(width=0.0, stiffness=300.0, damping=1.0),
                      BacklashParams(width=0.0, stiffness=150.0, damping=0.4))
    volts = np.repeat(np.random.default_rng(3).uniform(-20, 20, (20, 2)), 20, axis=0)
    a, ca = run(PlantParams.default().replace(backlash=stiff_but_zero), (0.1, 0.4), volts_to_inputs(volts))
    b, cb = run(PlantParams.default().replace(backlash=RIGID), (0.1, 0.4), volts_to_inputs(volts))
    assert a.tobytes() == b.tobytes() and ca.tobytes() == cb.tobytes()
    assert np.all(a[:, [S_DEL1, S_DEL2, S_DELD1, S_DELD2]] == 0.0)


def test_stiff_tight_backlash_converges_to_rigid() -> None:
    """The compliant gear with a tiny band and a stiff, well-damped spring tends to the rigid plant, mesh
    losses included (the rigid gear's loss, solved with the accelerations, is the compliant one's limit)."""
    t = np.arange(300) * 1e-3
    volts = np.stack([10 * np.sin(2 * np.pi * 2 * t), 6 * np.cos(2 * np.pi * 3 * t)], axis=1)
    base = PlantParams.default().replace(motors=NO_LIMIT)  # gear losses on (a limit acts per sub-step)
    rigid, _ = run(base.replace(backlash=RIGID), (0.0, 0.0), volts_to_inputs(volts))
    errs = []
    for k, sub in ((2e4, 20), (2e5, 60)):
        tight = tuple(BacklashParams(width=1e-6, stiffness=k, damping=2 * 0.7 * math.sqrt(k * jr))
                      for jr in (0.021, 0.008))
        a, _ = run(base.replace(backlash=tight, substeps=sub), (0.0, 0.0), volts_to_inputs(volts))
        errs.append(np.abs(a[:, [S_Q1, S_Q2]] - rigid[:, [S_Q1, S_Q2]]).max())
    print(f"FIGURE compliant (w=1e-6 rad, k=2e4 / 2e5 N m/rad) vs rigid, 0.3 s: max joint-angle difference "
          f"{errs[0]:.2e} / {errs[1]:.2e} rad")
    assert errs[1] < 5e-5 and errs[0] > 5 * errs[1]


@pytest.mark.parametrize("joint", [0, 1])
def test_backlash_free_travel_across_the_band(joint: int) -> None:
    """Zero gravity and friction, rotor at rest, link coasting at v0 from the centre of the band: no gear
    torque until the deflection reaches the band edge at t = (w/2) / v0, then the gear stops the link
    (contact damping ratio 0.2, so it bounces back into the band)."""
    narrow = (BacklashParams(math.radians(0.1), 300.0, 1.0), BacklashParams(math.radians(0.1), 150.0, 0.4))
    params = PlantParams.default().replace(arm=ArmParams(g=0.0), friction=NO_FRICTION, backlash=narrow)
    sqd, sdel, sdeld = ((S_QD1, S_DEL1, S_DELD1), (S_QD2, S_DEL2, S_DELD2))[joint]
    v0, half = 0.01, params.backlash[joint].width / 2
    state = initial_state(params, (0.3, 0.7))
    state[sqd], state[sdeld] = v0, -v0  # motor rate = qd + ddelta = 0
    log, _ = run(params, (0.0, 0.0), np.zeros((200, 4)), state=state)
    k_contact = int(half / v0 / params.dt)  # 87 periods
    free = log[: k_contact - 1]
    sq, sq0 = ((S_Q1, S_Q01), (S_Q2, S_Q02))[joint]
    # the rotor never feels the link inside the band: it stays exactly at rest, so delta = -(q - q0)
    assert np.all(free[:, [S_WM1, S_WM2]] == 0.0)
    np.testing.assert_allclose(free[:, sdel], -(free[:, sq] - free[:, sq0]), rtol=1e-9, atol=1e-15)
    assert np.all(np.abs(free[:, sqd] / v0 - 1.0) < 1e-2)  # (only the other link's inertial coupling acts)
    assert log[:, sdel].min() < -half  # contact made at the band edge: the spring is compressed
    swm = (S_WM1, S_WM2)[joint]
    assert log[-1, swm] > 0.0  # the link has pushed the rotor along
    assert log[-1, sqd] < 0.5 * v0  # and the gear has stopped (or bounced back) the link


def test_rigid_plant_matches_stiff_ode_reference() -> None:
    """Rigid plant vs scipy Radau (rtol 1e-11) on the 6-state motor+arm ODE with ZOH voltages, 30 periods
    (default friction and gear losses; the reference has no current limit)."""
    params = PlantParams.default(payload_kg=0.1).replace(backlash=RIGID, motors=NO_LIMIT)
    t = np.arange(30) * 1e-3
    volts = np.stack([12 * np.sin(2 * np.pi * 10 * t) + 3, -8 * np.cos(2 * np.pi * 15 * t)], axis=1)
    ref = rigid_reference(params, (0.2, -0.5), volts)
    log, _ = run(params, (0.2, -0.5), volts_to_inputs(volts))
    got = log[:, [S_Q1, S_Q2, S_QD1, S_QD2, S_I1, S_I2]]
    err = np.abs(got - ref).max(axis=0)
    print(f"FIGURE rigid plant vs Radau, 30 ms: max |err| q {err[:2]}, qd {err[2:4]}, i {err[4:]}")
    assert np.all(err[:2] < 5e-6) and np.all(err[2:4] < 2e-3) and np.all(err[4:] < 5e-3)


_CHILD = """
import sys, numpy as np
sys.path.insert(0, {here!r})
from test_plant_validation import scripted_run
print(scripted_run().tobytes().hex())
"""


def scripted_run() -> np.ndarray:
    """A short run through every branch (backlash and rigid gears with their losses, current limits,
    payload, disabled driver) without numba-only helpers."""
    out = []
    lossy = PlantParams.default(payload_kg=0.1)
    for params in (lossy, lossy.replace(backlash=RIGID)):
        pc = pack(params)
        s = initial_state(params, (0.4, -1.0))
        c = np.zeros(2, dtype=np.int64)
        for k in range(60):
            plant_step(s, pc, 0.5 + 0.5 * math.sin(0.3 * k), int(k % 3 != 0), 0.3 + 0.7 * (k % 7 == 0), k % 2,
                       k < 45, c)
            out.append(np.concatenate([s, c.astype(np.float64)]))
    out = np.array(out)
    assert np.all(out[-1, [S_ILIM1, S_ILIM2]] > 0)  # the limits acted
    return out


def test_compiled_equals_interpreted() -> None:
    here = str(Path(__file__).parent)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    res = subprocess.run([sys.executable, "-c", _CHILD.format(here=here)], env=env, capture_output=True,
                         text=True, check=True, cwd=str(Path(__file__).parents[2]))
    interpreted = res.stdout.strip().splitlines()[-1]
    assert interpreted == scripted_run().tobytes().hex()


@numba.njit(parallel=True, cache=True)
def _batch(states, pcoef, inputs, counts):
    for b in numba.prange(states.shape[0]):
        for k in range(inputs.shape[1]):
            plant_step(states[b], pcoef, inputs[b, k, 0], int(inputs[b, k, 1]), inputs[b, k, 2],
                       int(inputs[b, k, 3]), True, counts[b])


def test_batched_rows_equal_single_runs() -> None:
    params = PlantParams.default()
    rng = np.random.default_rng(11)
    nb, nk = 6, 200
    inputs = np.stack([volts_to_inputs(np.repeat(rng.uniform(-24, 24, (10, 2)), nk // 10, axis=0))
                       for _ in range(nb)])
    q0s = rng.uniform(-1, 1, (nb, 2))
    states = np.stack([initial_state(params, q) for q in q0s])
    counts = np.zeros((nb, 2), dtype=np.int64)
    _batch(states, pack(params), inputs, counts)
    for b in range(nb):
        log, c = run(params, q0s[b], inputs[b])
        assert states[b].tobytes() == log[-1].tobytes() and np.array_equal(counts[b], c[-1])


def test_robot_wrapper_saturates_and_reports() -> None:
    r1, r2 = Robot(), Robot()
    for _ in range(20):
        c1 = r1.step((100.0, -100.0))
        c2 = r2.step((24.0, -24.0))
    assert np.array_equal(c1, c2) and r1.state.tobytes() == r2.state.tobytes()
    assert c1[0] > 0 > c1[1]
    assert joint_angles(r1.state) == r1.q
    with pytest.raises(ValueError, match="voltage_cmd"):
        r1.step((1.0,))


@pytest.mark.parametrize("changes,match", [({"dt": 0.0}, "PlantParams.dt"),
                                           ({"substeps": 0}, "PlantParams.substeps"),
                                           ({"motors": (1, 2)}, "PlantParams.motors")])
def test_plant_params_validation(changes, match) -> None:
    with pytest.raises(ValueError, match=match):
        PlantParams.default().replace(**changes)
