"""Validation of the whole plant kernel against physics: energy, motor-arm coupling, free motor, encoders,
backlash, an independent stiff ODE solution, and compiled/interpreted/batched bit-identity.

Run ``pytest tests/plant/test_plant_validation.py -s -q`` to see the measured figures (lines ``FIGURE``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.arm import ArmParams, gravity, potential_energy
from plant.drivetrain import BacklashParams, FrictionParams
from plant.robot import (
    NSTATE,
    S_DEL1,
    S_DEL2,
    S_DELD1,
    S_DELD2,
    S_I1,
    S_I2,
    S_Q01,
    S_Q02,
    S_Q1,
    S_Q2,
    S_QD1,
    S_QD2,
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


def volts_to_inputs(volts: np.ndarray, vs: float = 24.0) -> np.ndarray:
    v = np.clip(volts, -vs, vs)
    cols = [np.abs(v[:, 0]) / vs, v[:, 0] >= 0, np.abs(v[:, 1]) / vs, v[:, 1] >= 0]
    return np.stack(cols, axis=1).astype(float)


def conservative(params: PlantParams, with_backlash: bool) -> PlantParams:
    """No friction, no damping anywhere; a bus far above any back-emf so the off bridge never conducts."""
    motors = tuple(dataclasses.replace(m, B_m=0.0, V_supply=1e4) for m in params.motors)
    bl = tuple(dataclasses.replace(b, damping=0.0) for b in params.backlash) if with_backlash else RIGID
    return params.replace(motors=motors, friction=NO_FRICTION, backlash=bl)


def energy_drift(params: PlantParams, q0, seconds: float = 5.0) -> float:
    """max |E(t) - E(0)| / (max V - min V) for the unforced arm released from rest at q0."""
    n = round(seconds / params.dt)
    log, _ = run(params, q0, np.zeros((n, 4)), enable=False)
    e0 = plant_energy(initial_state(params, q0), params)
    rows = log[::5]
    e = np.array([plant_energy(r, params) for r in rows])
    v = np.array([potential_energy(r[[S_Q1, S_Q2]], params.arm) for r in rows])
    assert np.all(log[:, [S_I1, S_I2]] == 0.0)  # open circuit: no current ever flows
    return float(np.abs(e - e0).max() / (v.max() - v.min()))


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
def test_energy_drift_property(q1: float, q2: float, payload: float, with_backlash: bool) -> None:
    params = conservative(PlantParams.default(payload), with_backlash)
    v = [potential_energy(np.array(q), params.arm) for q in ((q1, q2), (-math.pi / 2, 0.0))]
    if v[0] - v[1] < 1e-3:  # released (almost) at the bottom: no swing to measure against
        return
    assert energy_drift(params, (q1, q2), seconds=2.0) < 1e-4


def braking_coefficients(params: PlantParams) -> np.ndarray:
    return np.array([n * n * (m.K_m * m.K_b / m.R_a + m.B_m) for m, n in zip(params.motors, params.ratios,
                                                                             strict=True)])


@pytest.mark.parametrize("backlash", [RIGID, None], ids=["rigid", "backlash"])
def test_shorted_armature_fall_speed(backlash) -> None:
    """V = 0 from the horizontal pose: the quasi-steady fall speed balances gravity and braking torque."""
    params = PlantParams.default().replace(friction=NO_FRICTION)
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
    want = np.mean([-gravity(row[[S_Q1, S_Q2]], params.arm) / d for row in log[k0 + 1:k1 + 1]], axis=0)
    err = float(np.max(np.abs(got / want - 1.0)))
    assert abs(log[-1, S_Q1]) < math.radians(8.0)
    label = "rigid" if backlash is not None else "backlash"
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


def test_encoder_counts_are_the_quantised_motor_angle() -> None:
    params = PlantParams.default(payload_kg=0.2)
    rng = np.random.default_rng(7)
    volts = np.repeat(rng.uniform(-24.0, 24.0, (40, 2)), 25, axis=0)
    log, counts = run(params, (0.3, -0.2), volts_to_inputs(volts))
    cols = ((S_Q1, S_Q01, S_DEL1, S_TH1, 3600), (S_Q2, S_Q02, S_DEL2, S_TH2, 500))
    for j, (sq, sq0, sd, sth, lines) in enumerate(cols):
        n = params.ratios[j]
        theta = n * (log[:, sq] - log[:, sq0] + log[:, sd])
        np.testing.assert_array_equal(theta, log[:, sth])
        want = np.floor(theta * (4 * lines / (2 * math.pi))).astype(np.int64)
        np.testing.assert_array_equal(counts[:, j], want)
        assert counts[:, j].min() < 0 < counts[:, j].max()  # both directions exercised


def test_backlash_width_zero_is_the_rigid_plant_bit_for_bit() -> None:
    stiff_but_zero = (BacklashParams(width=0.0, stiffness=300.0, damping=1.0),
                      BacklashParams(width=0.0, stiffness=150.0, damping=0.4))
    volts = np.repeat(np.random.default_rng(3).uniform(-20, 20, (20, 2)), 20, axis=0)
    a, ca = run(PlantParams.default().replace(backlash=stiff_but_zero), (0.1, 0.4), volts_to_inputs(volts))
    b, cb = run(PlantParams.default().replace(backlash=RIGID), (0.1, 0.4), volts_to_inputs(volts))
    assert a.tobytes() == b.tobytes() and ca.tobytes() == cb.tobytes()
    assert np.all(a[:, [S_DEL1, S_DEL2, S_DELD1, S_DELD2]] == 0.0)


def test_stiff_tight_backlash_converges_to_rigid() -> None:
    """The compliant gear with a tiny band and a stiff, well-damped spring tends to the rigid plant."""
    t = np.arange(300) * 1e-3
    volts = np.stack([10 * np.sin(2 * np.pi * 2 * t), 6 * np.cos(2 * np.pi * 3 * t)], axis=1)
    rigid, _ = run(PlantParams.default().replace(backlash=RIGID), (0.0, 0.0), volts_to_inputs(volts))
    errs = []
    for k, sub in ((2e4, 20), (2e5, 60)):
        tight = tuple(BacklashParams(width=1e-6, stiffness=k, damping=2 * 0.7 * math.sqrt(k * jr))
                      for jr in (0.021, 0.008))
        params = PlantParams.default().replace(backlash=tight, substeps=sub)
        a, _ = run(params, (0.0, 0.0), volts_to_inputs(volts))
        errs.append(np.abs(a[:, [S_Q1, S_Q2]] - rigid[:, [S_Q1, S_Q2]]).max())
    print(f"FIGURE compliant (w=1e-6 rad, k=2e4 / 2e5 N m/rad) vs rigid, 0.3 s: max joint-angle difference "
          f"{errs[0]:.2e} / {errs[1]:.2e} rad")
    assert errs[1] < 5e-5 and errs[0] > 5 * errs[1]


@pytest.mark.parametrize("joint", [0, 1])
def test_backlash_free_travel_across_the_band(joint: int) -> None:
    """Zero gravity and friction, rotor at rest, link coasting at v0 from the centre of the band: no gear
    torque until the deflection reaches the band edge at t = (w/2) / v0, then the gear stops the link
    (contact damping ratio 0.2, so it bounces back into the band)."""
    params = PlantParams.default().replace(arm=ArmParams(g=0.0), friction=NO_FRICTION)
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
    """Rigid plant vs scipy Radau (rtol 1e-11) on the 6-state motor+arm ODE with ZOH voltages, 30 periods."""
    params = PlantParams.default(payload_kg=0.1).replace(backlash=RIGID)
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
    """A short run through every branch (backlash, payload, disabled driver) without numba-only helpers."""
    params = PlantParams.default(payload_kg=0.1)
    pc = pack(params)
    s = initial_state(params, (0.4, -1.0))
    c = np.zeros(2, dtype=np.int64)
    out = []
    for k in range(60):
        plant_step(s, pc, 0.5 + 0.5 * math.sin(0.3 * k), int(k % 3 != 0), 0.3, k % 2, k < 45, c)
        out.append(np.concatenate([s, c.astype(np.float64)]))
    return np.array(out)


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
