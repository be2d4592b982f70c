"""SMC: the sign law by default, output limits, sign of u_c, boundary layer vs chattering, reaching the
surface on the motor model, reset, fixed-vs-float bound, gain and option validation."""

import numpy as np
import pytest
from fwhelpers import make_ref, run_law
from hypothesis import assume, example, given
from hypothesis import strategies as st

from firmware import arith, make_firmware, model, smc
from firmware import qformats as Q
from firmware.kernel import kernel

ARITHS = [arith.IQ, arith.F32]
STEPS = {A.name: kernel(smc.make_smc_step(A)) for A in ARITHS}
ANG = st.floats(-2 * np.pi, 2 * np.pi)
SMALL = st.floats(-0.05, 0.05)
RATE = st.floats(-5.0, 5.0)
GAINS = st.tuples(*[st.floats(float(lo), float(hi))
                    for lo, hi in zip(smc.SPEC.gain_lo, smc.SPEC.gain_hi, strict=True)])
PHI = st.one_of(st.just(0.0), st.floats(smc.PHI_MIN, smc.PHI_MAX))
# (q_r1, q_r2, q_m1, q_m2, qd_r1, qd_r2, qdd_r1, qdd_r2, tau1, tau2)
STEP_IN = st.tuples(ANG, ANG, ANG, ANG, RATE, RATE, st.floats(-10, 10), st.floats(-10, 10), st.floats(-3, 3),
                    st.floats(-1, 1))
SEQ = st.lists(STEP_IN, min_size=1, max_size=25)


def smc_ref(A, r):
    return make_ref(A, r[0:2], r[4:6], r[6:8], r[8:10])


def run(A, seq, gains=None, phi=smc.DEFAULT_PHI, g=None, cs=None):
    g = smc.encode_gains(np.array(gains), A, phi=phi) if g is None else g
    return run_law(STEPS[A.name], smc.SPEC.n_state, A, g, seq, smc_ref, cs)


def sig_uc(A, states):
    j = np.array([0, smc.NPJ])
    return A.decode(states[:, j + smc.X_SIG], Q.Q_RATE), A.decode(states[:, j + smc.X_UC], Q.Q_VOLT)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, phi=PHI, seq=SEQ)
def test_output_within_limits_and_sign_of_uc_follows_sigma(A, gains, phi, seq) -> None:
    outs, states, _ = run(A, seq, gains, phi)
    assert np.all(np.isfinite(outs)) and np.all(np.abs(outs) <= Q.V_LIMIT)
    sigma, uc = sig_uc(A, states)
    k = np.array([gains[1], gains[3]])
    assert np.all(uc * sigma >= 0.0) and np.all(np.abs(uc) <= k + 1e-6)
    if phi == 0.0:  # pure sign law: exactly +-k (the encoded k) off the surface
        kq = A.decode(smc.encode_gains(np.array(gains), A, phi=0.0)[[smc.G_K, smc.NGJ + smc.G_K]], Q.Q_VOLT)
        assert np.array_equal(uc, np.sign(sigma) * kq)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ)
def test_default_is_the_sign_law(A, gains, seq) -> None:
    """Without options the SMC is eq. 26 (sign corrected): u_c = +k or -k exactly wherever sigma != 0."""
    assert smc.DEFAULT_PHI == 0.0 and make_firmware("smc", A.name).options["phi"] == 0.0
    g = smc.encode_gains(np.array(gains), A)  # no phi given
    fw_g = make_firmware("smc", A.name).encode_gains(np.array(gains))
    assert g.tobytes() == fw_g.tobytes() and g[smc.G_INVPHI] == 0 and g[smc.NGJ + smc.G_INVPHI] == 0
    _, states, _ = run(A, seq, g=g)
    sigma, uc = sig_uc(A, states)
    kq = A.decode(g[[smc.G_K, smc.NGJ + smc.G_K]], Q.Q_VOLT)
    assert np.array_equal(uc, np.sign(sigma) * kq)  # sign(0) = 0: on the surface u_c = 0


# the float bound's tolerance missed the floor of r amplified by k here (a CI failure of the old test)
@example(gains=(0.0, 19.0, 0.0, 0.0), phi=31.0, seq=[(0.0,) * 10, (1e-6,) + (0.0,) * 9])
@given(gains=GAINS, phi=st.floats(0.01, smc.PHI_MAX), seq=SEQ)
def test_boundary_layer_bounds_chattering_fixed(gains, phi, seq) -> None:
    """IQ: u_c is Lipschitz in sigma, exactly: with the encoded k and 1/phi (Python ints), floors that are
    monotone give ``|dr| <= ceil(|d sigma| ip / 2^16)`` and ``|du_c| <= ceil(k |dr| / 2^20)``."""
    A = arith.IQ
    g = smc.encode_gains(np.array(gains), A, phi=phi)
    _, states, _ = run(A, seq, g=g)
    for j in range(2):
        k_q, ip_q = int(g[j * smc.NGJ + smc.G_K]), int(g[j * smc.NGJ + smc.G_INVPHI])
        sig = [int(v) for v in states[:, j * smc.NPJ + smc.X_SIG]]
        uc = [int(v) for v in states[:, j * smc.NPJ + smc.X_UC]]
        for i in range(1, len(sig)):
            dr = -(-abs(sig[i] - sig[i - 1]) * ip_q // 2**smc.SH_PHI)  # ceil, exact
            assert abs(uc[i] - uc[i - 1]) <= -(-k_q * dr // 2**smc.SH_K)


@given(gains=GAINS, phi=st.floats(0.01, smc.PHI_MAX), seq=SEQ)
def test_boundary_layer_bounds_chattering_float(gains, phi, seq) -> None:
    """float32: |du_c| <= (k / phi) |d sigma| up to float32 rounding of the two products."""
    A = arith.F32
    _, states, _ = run(A, seq, gains, phi)
    sigma, uc = sig_uc(A, states)
    k = np.array([gains[1], gains[3]])
    assert np.all(np.abs(np.diff(uc, axis=0)) <= (k / phi) * np.abs(np.diff(sigma, axis=0)) * (1 + 1e-4)
                  + 1e-5 * k + k * 2e-6 * (1 / phi))


def test_sign_law_chatters_and_boundary_layer_does_not() -> None:
    """On a sigma that crosses zero by tiny amounts the sign law jumps by 2 k, the boundary layer does not."""
    gains = (20.0, 5.0, 20.0, 5.0)
    seq = [(1e-5 * (-1) ** i, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0) for i in range(12)]
    for A in ARITHS:
        _, s_sign, _ = run(A, seq, gains, phi=0.0)
        _, s_bl, _ = run(A, seq, gains, phi=0.5)
        jump_sign = np.abs(np.diff(sig_uc(A, s_sign)[1][:, 0])).max()
        jump_bl = np.abs(np.diff(sig_uc(A, s_bl)[1][:, 0])).max()
        assert jump_sign == pytest.approx(10.0, abs=1e-5) and jump_bl < 0.2  # k / phi * d sigma


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, phi=PHI, r=st.lists(STEP_IN, min_size=1, max_size=10))
def test_zero_error_gives_the_model_feedforward(A, gains, phi, r) -> None:
    """On the surface at rest (e = 0 all along): u = c_acc qdd + c_vel qd + c_tau tau (eq. 25 with z = 0)."""
    seq = [(a[0], a[1], a[0], a[1], *a[4:]) for a in r]
    outs, states, _ = run(A, seq, gains, phi)
    sigma, uc = sig_uc(A, states)
    assert np.all(sigma == 0.0) and np.all(uc == 0.0)
    c = smc.model_coefficients()
    for k, a in enumerate(seq):
        for j in range(2):
            ff = c[j, 0] * a[6 + j] + c[j, 1] * a[4 + j] + c[j, 2] * a[8 + j]
            assert outs[k, j] == pytest.approx(np.clip(ff, -24, 24), abs=2e-4)


def _motor_loop(A, gains, phi, e0, n=1500):
    """Joint 1 as the SMC's own nominal model (a DC motor with gear, load torque known): the law must drive
    sigma to the surface and e to zero. Integrated in float64 with 20 substeps per 1 ms period."""
    p = model.MODEL.astype(np.float64)
    jm, ra, km, kb, bm, nn = (p[i] for i in (model.P_JM1, model.P_RA1, model.P_KM1, model.P_KB1,
                                               model.P_BM1, model.P_N1))
    mu1, mu2 = -(bm / jm + km * kb / (jm * ra)), km / (jm * ra)
    tau = 0.5  # constant joint load torque, known to the controller (tau_L)
    g = smc.encode_gains(np.array(gains), A, phi=phi)
    cs = np.zeros(smc.SPEC.n_state, A.dtype)
    th, om = -e0 * nn, 0.0  # motor angle and rate; reference at rest at 0
    sig = []
    for _ in range(n):
        ref = smc_ref(A, (0.0, 0.0, 0, 0, 0, 0, 0, 0, tau, 0))
        out = np.zeros(2, A.dtype)
        STEPS[A.name](cs, g, ref, A.encode([th / nn, 0.0], Q.Q_ANGLE), out)
        v = float(A.decode(out, Q.Q_VOLT)[0])
        for _ in range(20):
            om += 5e-5 * (mu1 * om + mu2 * v - tau / (nn * jm))
            th += 5e-5 * om
        sig.append(float(A.decode(cs[smc.X_SIG:smc.X_SIG + 1], Q.Q_RATE)[0]))
    return -th / nn, np.array(sig)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@pytest.mark.parametrize("phi", [0.0, 0.5])
def test_law_reaches_the_surface_on_the_motor_model(A, phi) -> None:
    k = 4.0
    e_end, sig = _motor_loop(A, (20.0, k, 20.0, k), phi, e0=0.05)
    # the sign law chatters in a band of one period's change of sigma under +-k: k dt / c_acc (~0.26 rad/s)
    band = 0.05 if phi > 0 else k * 1e-3 / smc.model_coefficients()[0, 0]
    assert abs(sig[0]) > 0.5 and np.all(np.abs(sig[-200:]) < band) and abs(e_end) < 2e-3


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, phi=PHI, seq=SEQ)
def test_reset_restores_initial_state(A, gains, phi, seq) -> None:
    first, _, cs = run(A, seq, gains, phi)
    cs[:] = 0
    again, _, _ = run(A, seq, gains, phi, cs=cs)
    assert np.array_equal(first, again)


FIXED_VS_FLOAT_V = 5e-3


@given(gains=GAINS, phi=st.floats(0.05, smc.PHI_MAX),
       seq=st.lists(st.tuples(SMALL, SMALL, SMALL, SMALL, RATE, RATE, st.floats(-10, 10), st.floats(-10, 10),
                              st.floats(-3, 3), st.floats(-1, 1)), min_size=1, max_size=25))
def test_fixed_within_bound_of_float(gains, phi, seq) -> None:
    g_iq = smc.encode_gains(np.array(gains), arith.IQ, phi=phi)
    g_f = arith.IQ.decode(g_iq, [q for _, q in smc.SPEC.encoded_layout]).astype(np.float32)
    fo, fs, _ = run(arith.F32, seq, g=g_f)
    io, _, _ = run(arith.IQ, seq, g=g_iq)
    assume(np.all(np.abs(fs[:, [smc.X_D, smc.NPJ + smc.X_D]]) < 2000.0))  # z2 inside the Q20 range
    # angle quantisation (Q24 vs float32, ~1e-7 rad) through the filter (b ~ 240 1/s) into k/phi and k_z2
    k_phi = max(gains[1], gains[3]) / phi
    assert np.max(np.abs(fo - io)) <= FIXED_VS_FLOAT_V + (k_phi + 30.0) * 240 * 2e-7 * (1 + 0.1 * len(seq))


def test_bad_input_raises_naming_the_field() -> None:
    with pytest.raises(ValueError, match=r"gain k1 = 30.0 is outside the allowed range \[0.0, 24.0\]"):
        smc.encode_gains(np.array([1, 30.0, 1, 1]), arith.IQ)
    with pytest.raises(ValueError, match=r"phi = 0.0001 is outside the allowed range 0 or \[0.001, 100.0\]"):
        smc.encode_gains(smc.SPEC.default_gains, arith.F32, phi=1e-4)
    with pytest.raises(ValueError, match=r"phi = 0.0001 is outside"):
        make_firmware("smc", "fixed", phi=1e-4)  # before any build
    with pytest.raises(ValueError, match="phi = True is not a number"):
        smc.encode_gains(smc.SPEC.default_gains, arith.F32, phi=True)
