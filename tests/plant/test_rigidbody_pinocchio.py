"""plant.rigidbody against pinocchio, an independent rigid-body library, on every shipped arm file.

The pinocchio model is built here from the arm's own description (the raw link fields: planar lengths and
COMs, or D-H rows with pinocchio's SE3 algebra), not from :func:`plant.rigidbody.pack_chain`. Agreement is
measured as ``|x - x_pin| / |x_pin|`` (2-norm of the vector, Frobenius norm of M), at 50 seeded random
states per arm; 1e-9 is the issue's bound (the kernels agree to ~1e-14, rounding of O(10) flops per term).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from plant import rigidbody as rb
from plant.armfile import ArmModel, DHLink, PlanarLink, load_arm, shipped_arms

ARMS = sorted(shipped_arms())
N_STATES = 50
TOL = 1e-9


def pinocchio_model(arm: ArmModel) -> pin.Model:
    """A pinocchio chain of revolute-z joints with the arm's links and tip payload."""
    model = pin.Model()
    parent = 0
    distal = pin.SE3.Identity()  # the previous link's distal frame, in its joint frame
    for i, joint in enumerate(arm.joints):
        link = joint.link
        if isinstance(link, PlanarLink):
            placement = distal
            body = pin.Inertia(link.mass, np.array([link.com[0], link.com[1], 0.0]),
                               np.diag([0.0, 0.0, link.inertia]))
            distal = pin.SE3(np.eye(3), np.array([link.length, 0.0, 0.0]))
        else:
            assert isinstance(link, DHLink)
            placement = distal * pin.SE3(pin.utils.rotate("z", link.theta_offset), np.zeros(3))
            # standard D-H: A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha); the COM and inertia are in frame i
            distal = (pin.SE3(np.eye(3), np.array([0.0, 0.0, link.d]))
                      * pin.SE3(np.eye(3), np.array([link.a, 0.0, 0.0]))
                      * pin.SE3(pin.utils.rotate("x", link.alpha), np.zeros(3)))
            body = distal.act(pin.Inertia(link.mass, np.array(link.com), np.array(link.inertia)))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"j{i + 1}")
        model.appendBodyToJoint(jid, body, pin.SE3.Identity())
        parent = jid
    if arm.payload > 0.0:
        model.appendBodyToJoint(parent, pin.Inertia(arm.payload, np.zeros(3), np.zeros((3, 3))), distal)
    model.gravity.linear = np.array(arm.gravity)
    return model


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    scale = np.linalg.norm(ref)
    assert scale > 0.0
    return float(np.linalg.norm(x - ref) / scale)


def _states(n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(N_STATES):
        yield (rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n), rng.uniform(-10.0, 10.0, n),
               rng.uniform(-5.0, 5.0, n))


def agreement(arm: ArmModel, seed: int = 0, planar: bool | None = None) -> dict[str, float]:
    """Largest relative differences of M, C qd, G and qdd over the random states (``planar``: as
    :func:`plant.rigidbody.pack_chain` takes it)."""
    model = pinocchio_model(arm)
    data = model.createData()
    chain = rb.pack_chain(arm, planar=planar)
    worst = dict.fromkeys(("M", "Cqd", "G", "qdd", "tau"), 0.0)
    for q, qd, qdd, tau in _states(arm.n_joints, seed):
        m_pin = pin.crba(model, data, q)
        m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T  # crba fills the upper triangle
        g_pin = pin.computeGeneralizedGravity(model, data, q).copy()
        cqd_pin = pin.nonLinearEffects(model, data, q, qd).copy() - g_pin
        got = {"M": (rb.mass_matrix(q, chain), m_pin), "G": (rb.gravity(q, chain), g_pin),
               "Cqd": (rb.coriolis(q, qd, chain), cqd_pin),
               "qdd": (rb.forward_dynamics(q, qd, tau, chain), pin.aba(model, data, q, qd, tau).copy()),
               "tau": (rb.inverse_dynamics(q, qd, qdd, chain), pin.rnea(model, data, q, qd, qdd).copy())}
        for key, (mine, ref) in got.items():
            worst[key] = max(worst[key], _rel(mine, ref))
    return worst


@pytest.mark.parametrize("name", ARMS)
def test_dynamics_agree_with_pinocchio(name: str) -> None:
    worst = agreement(load_arm(shipped_arms()[name]))
    print(name, {k: f"{v:.1e}" for k, v in worst.items()})
    assert max(worst.values()) < TOL, worst


@pytest.mark.parametrize("name", ARMS)
def test_with_a_payload_too(name: str) -> None:
    arm = dataclasses.replace(load_arm(shipped_arms()[name]), payload=0.3)
    assert max(agreement(arm, seed=1).values()) < TOL


PLANAR = [name for name in ARMS if rb.pack_chain(load_arm(shipped_arms()[name]))[rb.C_PLANAR] != 0.0]


@pytest.mark.parametrize("name", PLANAR)
def test_the_general_recursions_agree_on_planar_arms_too(name: str) -> None:
    """The planar arms run the 2-D recursions by default; the 3-D ones must agree with pinocchio as well."""
    assert PLANAR == ["planar3r", "prm2dof"]
    worst = agreement(load_arm(shipped_arms()[name]), planar=False)
    assert max(worst.values()) < TOL, worst


@pytest.mark.parametrize("name", ARMS)
def test_tip_and_frames_agree_with_pinocchio(name: str) -> None:
    arm = load_arm(shipped_arms()[name])
    model = pinocchio_model(arm)
    data = model.createData()
    chain = rb.pack_chain(arm)
    for q, *_ in _states(arm.n_joints, 2):
        pin.forwardKinematics(model, data, q)
        pos, rot = rb.forward_kinematics(q, chain)
        for i in range(arm.n_joints):
            np.testing.assert_allclose(pos[i], data.oMi[i + 1].translation, rtol=0, atol=1e-14)
            np.testing.assert_allclose(rot[i], data.oMi[i + 1].rotation, rtol=0, atol=1e-14)
        last = data.oMi[arm.n_joints]
        tip = last.rotation @ arm.joints[-1].link.distal()[1] + last.translation
        np.testing.assert_allclose(pos[-1], tip, rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", ARMS)
def test_energy_is_conserved_unforced_and_frictionless(name: str) -> None:
    """RK4 on rigidbody.forward_dynamics, 1 s at 1e-4 s from rest at a random pose: the energy (kinetic from
    the body velocities, potential from the kinematics) drifts by < 1e-9 of its swing."""
    arm = load_arm(shipped_arms()[name])
    chain = rb.pack_chain(arm)
    n = arm.n_joints
    q = np.random.default_rng(3).uniform(-1.0, 1.0, n)
    qd = np.zeros(n)
    tau = np.zeros(n)
    h = 1e-4

    def energy(q, qd):
        return rb.kinetic_energy(q, qd, chain) + rb.potential_energy(q, chain)

    def acc(q, qd):
        return rb.forward_dynamics(q, qd, tau, chain)

    e0 = energy(q, qd)
    kinetic_peak = 0.0
    for _ in range(10_000):
        k1v, k1a = qd, acc(q, qd)
        k2v, k2a = qd + 0.5 * h * k1a, acc(q + 0.5 * h * k1v, qd + 0.5 * h * k1a)
        k3v, k3a = qd + 0.5 * h * k2a, acc(q + 0.5 * h * k2v, qd + 0.5 * h * k2a)
        k4v, k4a = qd + h * k3a, acc(q + h * k3v, qd + h * k3a)
        q = q + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        qd = qd + h / 6.0 * (k1a + 2 * k2a + 2 * k3a + k4a)
        kinetic_peak = max(kinetic_peak, rb.kinetic_energy(q, qd, chain))
    drift = abs(energy(q, qd) - e0) / kinetic_peak
    print(f"{name}: kinetic peak {kinetic_peak:.3g} J, energy drift {drift:.1e} of it")
    assert kinetic_peak > 0.01 and drift < 1e-9
