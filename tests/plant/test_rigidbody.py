"""plant.rigidbody against plant.arm's closed form (2-link planar) and the peer references' printed values."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from plant import arm as closed
from plant import rigidbody as rb
from plant.armfile import DEFAULT_ARM, load_arm, shipped_arms

PRM2DOF = load_arm(DEFAULT_ARM)


def _rel(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref) / np.linalg.norm(ref))


@pytest.mark.parametrize("payload", [0.0, 0.3])
def test_two_link_planar_matches_the_closed_form(payload: float) -> None:
    """M, C qd, G, inverse and forward dynamics, kinematics and energies of plant.arm, to 1e-12 relative
    (2-norm; Frobenius for M) at 200 seeded random states, with and without the tip payload."""
    model = dataclasses.replace(PRM2DOF, payload=payload)
    chain = rb.pack_chain(model)
    p = model.to_plant_params().arm
    rng = np.random.default_rng(11)
    for _ in range(200):
        q, qd, qdd = rng.uniform(-4, 4, 2), rng.uniform(-20, 20, 2), rng.uniform(-50, 50, 2)
        assert _rel(rb.mass_matrix(q, chain), closed.mass_matrix(q, p)) < 1e-12
        assert _rel(rb.coriolis(q, qd, chain), closed.coriolis(q, qd, p)) < 1e-12
        assert _rel(rb.gravity(q, chain), closed.gravity(q, p)) < 1e-12
        assert _rel(rb.bias_forces(q, qd, chain), closed.coriolis(q, qd, p) + closed.gravity(q, p)) < 1e-12
        assert _rel(rb.inverse_dynamics(q, qd, qdd, chain), closed.inverse_dynamics(q, qd, qdd, p)) < 1e-12
        assert _rel(rb.forward_dynamics(q, qd, qdd, chain), closed.forward_dynamics(q, qd, qdd, p)) < 1e-12
        assert _rel(rb.forward_kinematics(q, chain)[0][-1, :2], closed.forward_kinematics(q, p)) < 1e-12
        assert math.isclose(rb.kinetic_energy(q, qd, chain), closed.kinetic_energy(q, qd, p), rel_tol=1e-12)
        assert math.isclose(rb.potential_energy(q, chain), closed.potential_energy(q, p), rel_tol=1e-12,
                            abs_tol=1e-12)


def test_planar3r_reproduces_the_reference_terms() -> None:
    """peer-3r-position-domain.md sec. 1.3: M = 0.90625 + 0.5 c2 + ..., h, G = 9.81 c1 + 4.905 c12 + ..."""
    chain = rb.pack_chain(load_arm(shipped_arms()["planar3r"]))
    rng = np.random.default_rng(5)
    for _ in range(50):
        q, qd = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
        s2, s3, s23 = math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2])
        m11 = 0.90625 + 0.5 * c2 + 0.125 * c23 + 0.125 * c3
        m12 = 0.36875 + 0.25 * c2 + 0.0625 * c23 + 0.125 * c3
        m13 = 0.08125 + 0.0625 * c23 + 0.0625 * c3
        m22, m23, m33 = 0.36875 + 0.125 * c3, 0.08125 + 0.0625 * c3, 0.08125
        want_m = np.array([[m11, m12, m13], [m12, m22, m23], [m13, m23, m33]])
        a, b, c = 0.25, 0.0625, 0.0625
        w1, w2, w3 = qd
        h = np.array([-a * s2 * (2 * w1 * w2 + w2**2) - b * s23 * (w2 + w3) * (2 * w1 + w2 + w3)
                      - c * s3 * w3 * (2 * w1 + 2 * w2 + w3),
                      (a * s2 + b * s23) * w1**2 - c * s3 * w3 * (2 * w1 + 2 * w2 + w3),
                      b * s23 * w1**2 + c * s3 * (w1 + w2) ** 2])
        c1, c12, c123 = math.cos(q[0]), math.cos(q[0] + q[1]), math.cos(q.sum())
        g = np.array([9.81 * c1 + 4.905 * c12 + 1.22625 * c123, 4.905 * c12 + 1.22625 * c123, 1.22625 * c123])
        assert _rel(rb.mass_matrix(q, chain), want_m) < 1e-13
        assert _rel(rb.coriolis(q, qd, chain), h) < 1e-13
        assert _rel(rb.gravity(q, chain), g) < 1e-13


def test_dh3dof_reproduces_the_reference_terms() -> None:
    """peer-3dof-pid-pso-sso.md sec. 1.3 and 1.5: the forward kinematics (eq. 6) and the point-mass model."""
    chain = rb.pack_chain(load_arm(shipped_arms()["dh3dof"]))
    m2 = m3 = 0.5
    l1, l2, lc2, lc3, g = 0.15, 0.5, 0.25, 0.25, 9.81
    rng = np.random.default_rng(6)
    for _ in range(50):
        q, qd = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)
        c1, s1 = math.cos(q[0]), math.sin(q[0])
        c2, s2, c3, s3 = math.cos(q[1]), math.sin(q[1]), math.cos(q[2]), math.sin(q[2])
        c23, s23 = math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
        reach = l2 * c2 + 0.5 * c23
        tip = np.array([c1 * reach, s1 * reach, l1 + l2 * s2 + 0.5 * s23])
        assert np.abs(rb.forward_kinematics(q, chain)[0][-1] - tip).max() < 1e-15
        ar, az = l2 * c2 + lc3 * c23, l2 * s2 + lc3 * s23
        want_m = np.zeros((3, 3))
        want_m[0, 0] = m2 * lc2**2 * c2**2 + m3 * ar**2
        want_m[1, 1] = m2 * lc2**2 + m3 * (l2**2 + lc3**2 + 2 * l2 * lc3 * c3)
        want_m[1, 2] = want_m[2, 1] = m3 * (lc3**2 + l2 * lc3 * c3)
        want_m[2, 2] = m3 * lc3**2
        k = m2 * lc2**2 * s2 * c2 + m3 * ar * az
        w1, w2, w3 = qd
        h = np.array([-2 * k * w1 * w2 - 2 * m3 * lc3 * s23 * ar * w1 * w3,
                      k * w1**2 - 2 * m3 * l2 * lc3 * s3 * w2 * w3 - m3 * l2 * lc3 * s3 * w3**2,
                      m3 * lc3 * s23 * ar * w1**2 + m3 * l2 * lc3 * s3 * w2**2])
        grav = np.array([0.0, g * ((m2 * lc2 + m3 * l2) * c2 + m3 * lc3 * c23), g * m3 * lc3 * c23])
        assert _rel(rb.mass_matrix(q, chain), want_m) < 1e-13
        assert _rel(rb.coriolis(q, qd, chain), h) < 1e-13
        assert _rel(rb.gravity(q, chain), grav) < 1e-13


def test_kernels_reject_a_wrong_state_size() -> None:
    chain = rb.pack_chain(PRM2DOF)
    with pytest.raises(ValueError, match=r"q must be 2 finite values \(one per joint\)"):
        rb.mass_matrix(np.zeros(3), chain)
    with pytest.raises(ValueError, match="qd must be 2 finite values"):
        rb.coriolis(np.zeros(2), [0.0, math.nan], chain)


def _planar_dh(arm):
    """``arm`` (D-H) with every twist 0: all joint axes parallel, gravity along them."""
    return dataclasses.replace(arm, joints=tuple(
        dataclasses.replace(j, link=dataclasses.replace(j.link, alpha=0.0)) for j in arm.joints))


PLANAR_ARMS = {"prm2dof": PRM2DOF, "prm2dof+payload": dataclasses.replace(PRM2DOF, payload=0.3),
               "planar3r": load_arm(shipped_arms()["planar3r"]),
               "dh3dof, alpha = 0": _planar_dh(load_arm(shipped_arms()["dh3dof"]))}


@pytest.mark.parametrize("name", sorted(PLANAR_ARMS))
def test_planar_recursions_agree_with_the_general_ones(name: str) -> None:
    """The 2-D recursions (chosen by pack_chain for parallel axes) against the 3-D ones, to 1e-12 relative,
    at 200 seeded random states: M, C qd + G (qdd = 0, the plant's call), C qd, inverse and forward
    dynamics."""
    arm = PLANAR_ARMS[name]
    fast, general = rb.pack_chain(arm), rb.pack_chain(arm, planar=False)
    assert fast[rb.C_PLANAR] == 1.0 and general[rb.C_PLANAR] == 0.0
    rng = np.random.default_rng(12)
    n = arm.n_joints
    for _ in range(200):
        q, qd, qdd = rng.uniform(-4, 4, n), rng.uniform(-20, 20, n), rng.uniform(-50, 50, n)
        assert _rel(rb.mass_matrix(q, fast), rb.mass_matrix(q, general)) < 1e-12
        assert _rel(rb.bias_forces(q, qd, fast), rb.bias_forces(q, qd, general)) < 1e-12
        assert _rel(rb.coriolis(q, qd, fast), rb.coriolis(q, qd, general)) < 1e-12
        assert _rel(rb.inverse_dynamics(q, qd, qdd, fast), rb.inverse_dynamics(q, qd, qdd, general)) < 1e-12
        assert _rel(rb.forward_dynamics(q, qd, qdd, fast), rb.forward_dynamics(q, qd, qdd, general)) < 1e-12


def test_the_planar_flag_is_set_only_for_parallel_axes() -> None:
    dh = load_arm(shipped_arms()["dh3dof"])
    assert rb.pack_chain(dh)[rb.C_PLANAR] == 0.0  # the waist axis is vertical, the others horizontal
    with pytest.raises(ValueError, match="planar=True, but the joint axes are not all parallel"):
        rb.pack_chain(dh, planar=True)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_small_solve_agrees_with_ldl(n: int) -> None:
    """The adjugate solve used for n <= 3 against the L D L^T one, to 1e-12 relative, on seeded random
    symmetric positive definite matrices (condition numbers up to ~1e3) and right-hand sides."""
    rng = np.random.default_rng(n)
    for _ in range(200):
        u = np.linalg.qr(rng.normal(size=(n, n)))[0]
        a = u @ np.diag(10.0 ** rng.uniform(-3, 0, n)) @ u.T
        b = rng.normal(size=n)
        got = {}
        for name, solve in (("small", rb._solve_small), ("ldl", rb._solve_ldl)):
            w = np.concatenate((a.ravel(), b, np.zeros(n)))
            solve(w, 0, n, n * n, n * n + n)
            got[name] = w[n * n + n:]
        want = np.linalg.solve(a, b)
        assert _rel(got["small"], got["ldl"]) < 1e-12
        assert _rel(got["ldl"], want) < 1e-12
