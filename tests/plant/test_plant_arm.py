"""Arm dynamics against an independent sympy Lagrangian derivation, plus structural properties."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import given
from hypothesis import strategies as st

from plant.arm import (
    ArmParams,
    coriolis,
    forward_dynamics,
    forward_kinematics,
    gravity,
    inverse_dynamics,
    kinetic_energy,
    mass_matrix,
    potential_energy,
)


def _sympy_model():
    """Lagrangian of two planar rigid bodies and a tip point mass, from positions, not from plant.arm."""
    q1, q2, qd1, qd2, qdd1, qdd2 = sp.symbols("q1 q2 qd1 qd2 qdd1 qdd2", real=True)
    l1, l2, m1, m2, mp, c1x, c1y, c2x, c2y, i1, i2, g = sp.symbols(
        "l1 l2 m1 m2 mp c1x c1y c2x c2y i1 i2 g", real=True)
    t = sp.symbols("t")
    th1, th2 = sp.Function("th1")(t), sp.Function("th2")(t)

    def rot(a):
        return sp.Matrix([[sp.cos(a), -sp.sin(a)], [sp.sin(a), sp.cos(a)]])

    p1 = rot(th1) * sp.Matrix([c1x, c1y])
    j2 = rot(th1) * sp.Matrix([l1, 0])
    p2 = j2 + rot(th1 + th2) * sp.Matrix([c2x, c2y])
    pt = j2 + rot(th1 + th2) * sp.Matrix([l2, 0])
    v = [p.diff(t) for p in (p1, p2, pt)]
    kin = (m1 * v[0].dot(v[0]) + m2 * v[1].dot(v[1]) + mp * v[2].dot(v[2])
           + i1 * th1.diff(t) ** 2 + i2 * (th1.diff(t) + th2.diff(t)) ** 2) / 2
    pot = g * (m1 * p1[1] + m2 * p2[1] + mp * pt[1])
    lag = kin - pot
    taus = [sp.diff(lag.diff(th.diff(t)), t) - lag.diff(th) for th in (th1, th2)]
    subs = {th1.diff(t, 2): qdd1, th2.diff(t, 2): qdd2, th1.diff(t): qd1, th2.diff(t): qd2}
    taus = [tau.subs(subs).subs({th1: q1, th2: q2}) for tau in taus]
    pot = pot.subs({th1: q1, th2: q2})
    args = (q1, q2, qd1, qd2, qdd1, qdd2, l1, l2, m1, m2, mp, c1x, c1y, c2x, c2y, i1, i2, g)
    return sp.lambdify(args, taus, "math"), sp.lambdify(args, pot, "math")


TAU_SYM, POT_SYM = _sympy_model()

angles = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
rates = st.floats(-20.0, 20.0, allow_nan=False)
payloads = st.sampled_from([0.0, 0.1, 0.2, 0.3])


def _sym_args(q, qd, qdd, p: ArmParams):
    return (*q, *qd, *qdd, p.l1, p.l2, p.m1, p.m2, p.payload, p.c1x, p.c1y, p.c2x, p.c2y, p.Izz1, p.Izz2, p.g)


@st.composite
def arm_params(draw) -> ArmParams:
    """Table 2 and perturbed arms (non-zero c1y, payload) so every term of the model is exercised."""
    base = ArmParams(payload=draw(payloads))
    if draw(st.booleans()):
        return base
    f = st.floats(0.5, 2.0)
    return dataclasses.replace(base, m1=base.m1 * draw(f), c1y=draw(st.floats(-0.02, 0.02)),
                               c2y=draw(st.floats(-0.02, 0.02)), Izz2=base.Izz2 * draw(f))


@given(q1=angles, q2=angles, w1=rates, w2=rates, a1=rates, a2=rates, p=arm_params())
def test_inverse_dynamics_matches_sympy(q1, q2, w1, w2, a1, a2, p) -> None:
    want = np.array(TAU_SYM(*_sym_args((q1, q2), (w1, w2), (a1, a2), p)))
    got = inverse_dynamics(np.array([q1, q2]), np.array([w1, w2]), np.array([a1, a2]), p)
    scale = 1.0 + np.abs(want).max()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * scale)


@given(q1=angles, q2=angles, w1=rates, w2=rates, p=arm_params())
def test_terms_separately_match_sympy(q1, q2, w1, w2, p) -> None:
    q, qd = np.array([q1, q2]), np.array([w1, w2])
    g_sym = np.array(TAU_SYM(*_sym_args(q, (0, 0), (0, 0), p)))
    np.testing.assert_allclose(gravity(q, p), g_sym, rtol=0, atol=1e-12)
    c_sym = np.array(TAU_SYM(*_sym_args(q, qd, (0, 0), p))) - g_sym
    np.testing.assert_allclose(coriolis(q, qd, p), c_sym, rtol=0, atol=1e-11 * (1 + np.abs(c_sym).max()))
    for k in range(2):
        e = np.eye(2)[k]
        m_col = np.array(TAU_SYM(*_sym_args(q, (0, 0), e, p))) - g_sym
        np.testing.assert_allclose(mass_matrix(q, p)[:, k], m_col, rtol=0, atol=1e-14)
    assert potential_energy(q, p) == pytest.approx(POT_SYM(*_sym_args(q, qd, (0, 0), p)), abs=1e-13)


@given(q1=angles, q2=angles, p=arm_params())
def test_mass_matrix_symmetric_positive_definite(q1, q2, p) -> None:
    m = mass_matrix(np.array([q1, q2]), p)
    assert m[0, 1] == m[1, 0]
    assert np.all(np.linalg.eigvalsh(m) > 0.0)


@given(q1=angles, q2=angles, w1=rates, w2=rates, x1=rates, x2=rates, p=arm_params())
def test_mdot_minus_2c_is_skew(q1, q2, w1, w2, x1, x2, p) -> None:
    """With the Christoffel C(q, qd) built from dM/dq: C qd is coriolis(), and x^T (Mdot - 2C) x = 0."""
    q, qd, x = np.array([q1, q2]), np.array([w1, w2]), np.array([x1, x2])
    eps = 1e-6
    dm = [(mass_matrix(q + eps * e, p) - mass_matrix(q - eps * e, p)) / (2 * eps) for e in np.eye(2)]
    c = np.zeros((2, 2))
    for k in range(2):
        for j in range(2):
            c[k, j] = sum(0.5 * (dm[i][k, j] + dm[j][k, i] - dm[k][i, j]) * qd[i] for i in range(2))
    mdot = dm[0] * qd[0] + dm[1] * qd[1]
    scale = 1.0 + qd @ qd
    np.testing.assert_allclose(c @ qd, coriolis(q, qd, p), rtol=0, atol=1e-8 * scale)
    assert abs(x @ (mdot - 2 * c) @ x) <= 1e-8 * scale * (1.0 + x @ x)


@given(q1=angles, q2=angles, w1=rates, w2=rates, t1=rates, t2=rates, p=arm_params())
def test_forward_inverts_inverse(q1, q2, w1, w2, t1, t2, p) -> None:
    q, qd, tau = np.array([q1, q2]), np.array([w1, w2]), np.array([t1, t2])
    qdd = forward_dynamics(q, qd, tau, p)
    tol = 1e-9 * (1 + np.abs(tau).max())
    np.testing.assert_allclose(inverse_dynamics(q, qd, qdd, p), tau, rtol=0, atol=tol)


@given(q1=angles, q2=angles, w1=rates, w2=rates, p=arm_params())
def test_gravity_is_gradient_of_potential_and_energy_is_consistent(q1, q2, w1, w2, p) -> None:
    q = np.array([q1, q2])
    eps = 1e-6
    grad = [(potential_energy(q + eps * e, p) - potential_energy(q - eps * e, p)) / (2 * eps)
            for e in np.eye(2)]
    np.testing.assert_allclose(gravity(q, p), grad, rtol=0, atol=1e-8)
    qd = np.array([w1, w2])
    assert kinetic_energy(q, qd, p) >= 0.0


def test_forward_kinematics_geometry() -> None:
    p = ArmParams()
    np.testing.assert_allclose(forward_kinematics(np.array([0.0, 0.0]), p), [0.48, 0.0], atol=1e-15)
    np.testing.assert_allclose(forward_kinematics(np.array([math.pi / 2, -math.pi / 2]), p), [0.25, 0.23],
                               atol=1e-15)


def test_gravity_signs_horizontal_pose() -> None:
    """Links horizontal: holding them needs positive torque at both joints (printed tau2 says negative)."""
    g = gravity(np.array([0.0, 0.0]), ArmParams())
    p = ArmParams()
    assert g[1] == pytest.approx(p.g * p.m2 * p.c2x, rel=1e-12)
    assert g[0] == pytest.approx(p.g * (p.m1 * p.c1x + p.m2 * (p.l1 + p.c2x)), rel=1e-12)


def test_payload_adds_to_tip() -> None:
    p0, p1 = ArmParams(), ArmParams(payload=0.3)
    dg = gravity(np.zeros(2), p1) - gravity(np.zeros(2), p0)
    np.testing.assert_allclose(dg, [0.3 * 9.81 * 0.48, 0.3 * 9.81 * 0.25], rtol=1e-12)


@pytest.mark.parametrize("field,value", [("l1", 0.0), ("m2", -1.0), ("payload", -0.1), ("g", math.nan)])
def test_bad_arm_parameter(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"ArmParams.{field}"):
        ArmParams(**{field: value})


def test_bad_shape() -> None:
    with pytest.raises(ValueError, match="q must have shape"):
        mass_matrix(np.zeros(3), ArmParams())
