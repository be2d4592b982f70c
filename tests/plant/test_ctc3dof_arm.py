"""arms/ctc3dof.toml is the CTC-NN-GWO peer study's Model A (reference/peer-3dof-ctc-nn-gwo.md, section 1.4)
on the house's generic RNEA plant: the reference's unit-test values of M(q) and G(q) to the printed digits,
and its closed forms of M, C and G (the corrected Lagrangian, written out here from section 1.4) at random
states to 1e-12."""

from pathlib import Path

import numpy as np
import pytest

from plant import rigidbody as rb
from plant.armfile import load_arm

ROOT = Path(__file__).resolve().parents[2]
ARM = load_arm(ROOT / "arms" / "ctc3dof.toml")
CHAIN = rb.pack_chain(ARM)

# Table II [PAPER] in SI, as section 1.4 maps them (Model A)
G0 = 9.81
D1, A2, A3 = 0.110, 0.135, 0.160
M2, M3, MP = 0.25, 0.34, 0.16
RC2, RC3 = 0.07945, 0.13235
I1Z, I2Z, I2Y, I3Z, I3Y, IMZ, IMY = (43641e-6, 862.2e-6, 892.5e-6, 1336.3e-6, 142.8e-6, 97.13e-6, 971.1e-6)


def model_a(q, qd):
    """Model A's M(q), C(q, qd) and G(q) (section 1.4, as printed there)."""
    _, t2, t3 = q
    c2, s2, c3, s3 = np.cos(t2), np.sin(t2), np.cos(t3), np.sin(t3)
    c23, s23 = np.cos(t2 + t3), np.sin(t2 + t3)
    r3 = A2 * c2 + RC3 * c23
    rm = A2 * c2 + A3 * c23
    p = M3 * RC3 + MP * A3
    h = A2 * p * s3
    m = np.zeros((3, 3))
    m[0, 0] = I1Z + I2Z + I3Z + IMZ + M2 * RC2**2 * c2**2 + M3 * r3**2 + MP * rm**2
    m[1, 1] = (I2Y + I3Y + IMY + M2 * RC2**2 + M3 * (A2**2 + RC3**2 + 2 * A2 * RC3 * c3)
               + MP * (A2**2 + A3**2 + 2 * A2 * A3 * c3))
    m[1, 2] = m[2, 1] = I3Y + IMY + M3 * (RC3**2 + A2 * RC3 * c3) + MP * (A3**2 + A2 * A3 * c3)
    m[2, 2] = I3Y + IMY + M3 * RC3**2 + MP * A3**2
    d2 = (-2 * M2 * RC2**2 * c2 * s2 - 2 * M3 * r3 * (A2 * s2 + RC3 * s23)
          - 2 * MP * rm * (A2 * s2 + A3 * s23))
    d3 = -2 * (M3 * RC3 * r3 + MP * A3 * rm) * s23
    w1, w2, w3 = qd
    c = np.array([[0.5 * (d2 * w2 + d3 * w3), 0.5 * d2 * w1, 0.5 * d3 * w1],
                  [-0.5 * d2 * w1, -h * w3, -h * (w2 + w3)],
                  [-0.5 * d3 * w1, h * w2, 0.0]])
    g = np.array([0.0, G0 * ((M2 * RC2 + (M3 + MP) * A2) * c2 + p * c23), G0 * p * c23])
    return m, c, g


def test_the_arm_is_what_the_reference_states() -> None:
    assert ARM.kind == "dh" and ARM.n_joints == 3 and ARM.gravity == (0.0, 0.0, -G0) and ARM.payload == MP
    links = [j.link for j in ARM.joints]
    assert [lk.a for lk in links] == [0.0, A2, A3] and [lk.d for lk in links] == [D1, 0.0, 0.0]
    assert [lk.alpha for lk in links] == [np.pi / 2, 0.0, 0.0]
    assert all(j.motor is None and j.encoder.place == "link" for j in ARM.joints)


@pytest.mark.parametrize(("q_deg", "m_printed", "g_printed", "g_places"), [
    ((0.0, 0.0, 0.0), (0.085741, 0.041810, 0.020696, 0.011166), (0.0, 1.5496, 0.6926), 4),
    ((0.0, 60.0, 60.0), (0.046357, 0.032279, 0.015931, 0.011166), (0.0, 0.08223, -0.34629), 5),
])
def test_mass_matrix_and_gravity_match_the_printed_unit_test_values(q_deg, m_printed, g_printed,
                                                                    g_places) -> None:
    """To one unit of the last printed digit: the reference rounds its own G2 = 0.0822250 at (0, 60, 60) deg
    (Model A's closed form with Table II's values, 0.08222 to 5 places) up to 0.08223; every other entry is
    within half a unit."""
    q = np.radians(q_deg)
    m = rb.mass_matrix(q, CHAIN)
    g = rb.gravity(q, CHAIN)
    for got, printed in zip((m[0, 0], m[1, 1], m[1, 2], m[2, 2]), m_printed, strict=True):
        assert abs(got - printed) <= 1e-6, (got, printed)
    assert max(abs(m[0, 1]), abs(m[0, 2])) < 1e-17  # the theta1 row decouples
    for got, printed in zip(g, g_printed, strict=True):
        assert abs(got - printed) <= 10.0**-g_places * (1 + 1e-9), (got, printed)
    # half a unit everywhere but the one entry the reference rounded the other way
    half = [abs(x - p) <= 0.5 * 10.0**-g_places for x, p in zip(g, g_printed, strict=True)]
    assert half == [True, g_places == 4, True]


def test_plant_is_model_a_at_random_states() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 3)
        qd = rng.uniform(-5.0, 5.0, 3)
        m, c, g = model_a(q, qd)
        np.testing.assert_allclose(rb.mass_matrix(q, CHAIN), m, rtol=0, atol=1e-12 * np.abs(m).max())
        np.testing.assert_allclose(rb.gravity(q, CHAIN), g, rtol=0, atol=1e-12 * np.abs(g).max())
        cqd = c @ qd
        np.testing.assert_allclose(rb.coriolis(q, qd, CHAIN), cqd, rtol=0,
                                   atol=1e-12 * max(np.abs(cqd).max(), 1.0))
        # and C is Model A's Christoffel form: Mdot - 2 C is skew-symmetric
        eps = 1e-6
        mdot = (model_a(q + eps * qd, qd)[0] - model_a(q - eps * qd, qd)[0]) / (2 * eps)
        s = mdot - 2 * c
        assert np.abs(s + s.T).max() < 1e-8
