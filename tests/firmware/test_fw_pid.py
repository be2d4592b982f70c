"""Properties of the discrete PID + feed-forward, in both arithmetics; the feed-forward switch of the PID and
the FLIC (the same ctrlparts kernel), for both controllers."""

import numpy as np
import pytest
from fwhelpers import make_ref, run_law
from hypothesis import assume, given
from hypothesis import strategies as st

from firmware import arith, flic, pid
from firmware import qformats as Q
from firmware.kernel import kernel

STEPS = {A.name: kernel(pid.make_pid_step(A)) for A in (arith.IQ, arith.F32)}
ARITHS = [arith.IQ, arith.F32]
ANG = st.floats(-2 * np.pi, 2 * np.pi)
FF = st.floats(-30.0, 30.0)


def gains_of(m):
    return st.tuples(*[st.floats(float(lo), float(hi))
                       for lo, hi in zip(m.SPEC.gain_lo, m.SPEC.gain_hi, strict=True)])


GAINS = gains_of(pid)
SEQ = st.lists(st.tuples(ANG, ANG, ANG, ANG, FF, FF), min_size=1, max_size=30)
VLSB = 2.0**-Q.Q_VOLT


def ref_with_ff(A, r):
    """Reference of an input row (q_d1, q_d2, q_m1, q_m2, v_ff1, v_ff2)."""
    return make_ref(A, r[0:2], ff=r[4:6])


def run(A, gains, seq, fc=50.0, cs=None, g=None):
    g = pid.encode_gains(np.array(gains), A, fc_hz=fc) if g is None else g
    return run_law(STEPS[A.name], pid.SPEC.n_state, A, g, seq, ref_with_ff, cs)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ, fc=st.floats(1.0, 500.0))
def test_output_within_limits_and_finite_and_integrator_bounded(A, gains, seq, fc) -> None:
    outs, states, _ = run(A, gains, seq, fc)
    assert np.all(np.isfinite(outs)) and np.all(np.abs(outs) <= Q.V_LIMIT)
    integ = A.decode(states[:, [pid.X_I, pid.NPJ + pid.X_I]], Q.Q_VOLT)
    assert np.all(np.abs(integ) <= Q.V_LIMIT)  # anti-windup: the integrator never leaves +-24 V


# ------------------------------------------------------------------- feed-forward switch: PID and FLIC
FF_CTRL = {"pid": pid, "flic": flic}
FF_STEPS = {(c, A.name): kernel(getattr(m, f"make_{c}_step")(A)) for c, m in FF_CTRL.items() for A in ARITHS}


def run_ff(c, A, gains, seq, feedforward):
    m = FF_CTRL[c]
    g = m.encode_gains(np.array(gains), A, feedforward=feedforward)
    return run_law(FF_STEPS[c, A.name], m.SPEC.n_state, A, g, seq, ref_with_ff)


@pytest.mark.parametrize("c", list(FF_CTRL))
@pytest.mark.parametrize("feedforward", [True, False], ids=["ff-on", "ff-off"])
@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(data=st.data(), q=st.tuples(ANG, ANG), ff=st.tuples(st.floats(-20, 20), st.floats(-20, 20)),
       n=st.integers(1, 20))
def test_zero_error_at_rest_gives_the_feedforward(c, A, feedforward, data, q, ff, n) -> None:
    """e = 0 all along (the FLIC's FLC(0, 0) = 0 exactly, its integral stays 0): exactly the encoded
    feed-forward voltage with the switch on, exactly 0 with it off."""
    gains = data.draw(gains_of(FF_CTRL[c]))
    outs, _, _ = run_ff(c, A, gains, [(q[0], q[1], q[0], q[1], ff[0], ff[1])] * n, feedforward)
    expect = A.decode(A.encode(list(ff), Q.Q_VOLT), Q.Q_VOLT) if feedforward else np.zeros(2)
    assert np.array_equal(outs, np.tile(expect, (n, 1)))


@pytest.mark.parametrize("c", list(FF_CTRL))
@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(data=st.data(), seq=SEQ, other=st.lists(st.tuples(FF, FF), min_size=30, max_size=30))
def test_feedforward_off_ignores_ref_ff(c, A, data, seq, other) -> None:
    """Switch off: outputs and state bit-identical whatever ref[REF_FF] holds (here: other values)."""
    gains = data.draw(gains_of(FF_CTRL[c]))
    swapped = [(*s[:4], *f) for s, f in zip(seq, other, strict=False)]
    out_a, st_a, _ = run_ff(c, A, gains, seq, False)
    out_b, st_b, _ = run_ff(c, A, gains, swapped, False)
    assert np.array_equal(out_a, out_b) and st_a.tobytes() == st_b.tobytes()


@pytest.mark.parametrize("c", list(FF_CTRL))
def test_feedforward_flag_is_an_encoded_constant(c) -> None:
    """One 0/1 entry (Q0) per joint block, everything else unchanged by the switch."""
    m = FF_CTRL[c]
    for A in ARITHS:
        on = m.encode_gains(m.SPEC.default_gains, A)
        off = m.encode_gains(m.SPEC.default_gains, A, feedforward=False)
        assert on.size == off.size == m.SPEC.n_gains == len(m.SPEC.encoded_layout) == 2 * m.NGJ
        flags = [m.G_FF, m.NGJ + m.G_FF]
        assert list(on[flags]) == [1, 1] and list(off[flags]) == [0, 0]
        assert np.array_equal(np.delete(on, flags), np.delete(off, flags))
    assert [m.SPEC.encoded_layout[i] for i in flags] == [("feedforward1", 0), ("feedforward2", 0)]


@given(gains=GAINS, seq=SEQ)
def test_sign_symmetry(gains, seq) -> None:
    neg = [tuple(-v for v in s) for s in seq]
    f_pos, _, _ = run(arith.F32, gains, seq)
    f_neg, _, _ = run(arith.F32, gains, neg)
    assert np.array_equal(f_pos, -f_neg)  # IEEE arithmetic is exactly odd
    i_pos, _, _ = run(arith.IQ, gains, seq)
    i_neg, _, _ = run(arith.IQ, gains, neg)
    # round-half-up is not odd at ties: a few LSB per step, accumulated through the integrator and filter
    assert np.max(np.abs(i_pos + i_neg)) <= 8 * len(seq) * VLSB + 1e-12


FIXED_VS_FLOAT_V = 2e-3  # volts: far below one PWM step (6.4 mV)


HEADROOM = 2000.0  # |terms| below the Q20 range (+-2048 V, +-2048 rad/s): no intermediate saturation


@st.composite
def walks(draw, min_size: int = 5, max_size: int = 40) -> list[tuple[float, ...]]:
    """Closed-loop-like inputs: angles from a random start moving by at most 0.01 rad per period (so the
    filter and the integrator build a real history), feed-forward anywhere in +-30 V."""
    n = draw(st.integers(min_size, max_size))
    start = np.array(draw(st.tuples(ANG, ANG, ANG, ANG)))
    steps = np.array(draw(st.lists(st.tuples(*[st.floats(-0.01, 0.01)] * 4), min_size=n, max_size=n)))
    path = np.clip(start + np.cumsum(steps, axis=0), -2 * np.pi, 2 * np.pi)
    ff = draw(st.lists(st.tuples(FF, FF), min_size=n, max_size=n))
    return [(*map(float, row), *f) for row, f in zip(path, ff, strict=True)]


@given(gains=GAINS, seq=st.one_of(walks(), st.lists(st.tuples(ANG, ANG, ANG, ANG, FF, FF), min_size=1,
                                                     max_size=30)))
def test_fixed_within_bound_of_float(gains, seq) -> None:
    # the float run uses the IQ-quantised gains, so that the bound is about the arithmetic, not gain rounding
    g_iq = pid.encode_gains(np.array(gains), arith.IQ)
    g_f = arith.IQ.decode(g_iq, [q for _, q in pid.SPEC.encoded_layout]).astype(np.float32)
    fo, fs, _ = run(arith.F32, gains, seq, g=g_f)
    io, _, _ = run(arith.IQ, gains, seq, g=g_iq)
    for j in range(2):
        kp, kd = gains[3 * j], gains[3 * j + 2]
        e = np.array([s[j] - s[2 + j] for s in seq])
        d = fs[:, j * pid.NPJ + pid.X_D].astype(np.float64)
        # documented limit of the bound: intermediate terms within the Q20 headroom (beyond it the IQ sums
        # saturate at +-2048 where float32 does not, and terms that cancel in float do not in IQ)
        assume(np.all(np.abs(kp * e) < HEADROOM) and np.all(np.abs(d) < HEADROOM)
               and np.all(np.abs(kd * d) < HEADROOM))
        # ... including the filter's new-sample term b (e_k - e_{k-1}) (|de| <= ~8 rad in one period)
        _, b = pid.filter_coefficients(pid.DEFAULT_FC_HZ)
        assume(np.all(np.abs(b * np.diff(e)) < HEADROOM))
    # + the input representation of e (float32 ULP 4.8e-7 rad near 2 pi, Q24 6e-8 rad: delta = 2^-20 rad)
    # through kp, the filter (2 b delta) and the integrator, + float32 rounding of the sums per period
    _, b = pid.filter_coefficients(pid.DEFAULT_FC_HZ)
    n = len(seq)
    kp, ki, kd = (max(gains[i], gains[3 + i]) for i in range(3))
    quant = (kp + 2 * kd * b + n * ki * pid.DT_S) * 2.0**-20
    assert np.max(np.abs(fo - io)) <= FIXED_VS_FLOAT_V + quant + 24 * 2.0**-20 * n


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ)
def test_reset_restores_initial_state(A, gains, seq) -> None:
    first, _, cs = run(A, gains, seq)
    cs[:] = 0  # the reset (what the ISR does on a fault clear, and pid_reset_* in C)
    again, _, _ = run(A, gains, seq, cs=cs)
    assert np.array_equal(first, again)


@given(seq=st.lists(st.tuples(ANG, ANG, ANG, ANG, FF, FF), min_size=1, max_size=40))
def test_fixed_point_never_overflows_silently(seq) -> None:
    """Over the documented domain every IQ intermediate either fits or is saturated: compare the IQ
    integrator/filter to an exact (unbounded) re-computation with the same rounding, saturating at int32."""
    gains = tuple(pid.SPEC.gain_hi)  # the most overflow-prone gains
    A = arith.IQ
    _, states, _ = run(A, gains, seq)
    g = pid.encode_gains(np.array(gains), A).astype(object)
    d = [0, 0]
    ep = [None, None]
    for k, (r1, r2, m1, m2, _f1, _f2) in enumerate(seq):
        for j, (r, m) in enumerate(((r1, m1), (r2, m2))):
            e = int(A.encode([r], Q.Q_ANGLE)[0]) - int(A.encode([m], Q.Q_ANGLE)[0])
            prev = e if ep[j] is None else ep[j]

            def rs(a, b, s):
                return max(-(2**31), min(2**31 - 1, (a * b + (1 << (s - 1))) >> s))
            d[j] = max(-(2**31), min(2**31 - 1, rs(d[j], int(g[j * pid.NGJ + pid.G_FA]), pid.SH_FA)
                                     + rs(e - prev, int(g[j * pid.NGJ + pid.G_FB]), pid.SH_FB)))
            ep[j] = e
            assert states[k, j * pid.NPJ + pid.X_D] == d[j]
            assert states[k, j * pid.NPJ + pid.X_EPREV] == e


def test_bad_gain_raises_naming_the_gain() -> None:
    with pytest.raises(ValueError, match=r"gain kd2 = 60.0 is outside the allowed range \[0.0, 50.0\]"):
        pid.encode_gains(np.array([1, 1, 1, 1, 1, 60.0]), arith.IQ)
    with pytest.raises(ValueError, match="fc_hz"):
        pid.encode_gains(pid.SPEC.default_gains, arith.F32, fc_hz=600.0)
    with pytest.raises(ValueError, match=r"feedforward = 1 is not a bool \(allowed: true or false\)"):
        pid.encode_gains(pid.SPEC.default_gains, arith.F32, feedforward=1)


def test_make_firmware_resolves_and_validates_options() -> None:
    """Options reach encode_gains, every option of the controller is resolved, bad ones fail early."""
    from firmware import make_firmware
    from firmware.registry import controller_options

    fw = make_firmware("pid", "fixed", feedforward=False)
    assert fw.options == {"fc_hz": pid.DEFAULT_FC_HZ, "feedforward": False}
    assert list(fw.encode_gains(fw.default_gains)[[pid.G_FF, pid.NGJ + pid.G_FF]]) == [0, 0]
    assert fw.encoded_layout == pid.SPEC.encoded_layout
    assert make_firmware("pid", "fixed") is make_firmware("pid", "fixed", feedforward=True, fc_hz=50)
    assert fw.isr is make_firmware("pid", "fixed").isr  # options are data: one ISR build serves them all
    assert [o.name for o in controller_options("smc")] == ["fc_hz", "phi"]
    with pytest.raises(ValueError, match=r"unknown option 'phi' for controller 'pid'; "
                                         r"allowed: \['fc_hz', 'feedforward'\]"):
        make_firmware("pid", "fixed", phi=0.5)
    with pytest.raises(ValueError, match=r"unknown option 'feedforward' for controller 'smc'"):
        make_firmware("smc", "float", feedforward=False)
    with pytest.raises(ValueError, match=r"fc_hz = 0.0 is outside the allowed range \(0, 500.0\]"):
        make_firmware("flic", "float", fc_hz=0.0)
    with pytest.raises(ValueError, match="feedforward = 'off' is not a bool"):
        make_firmware("flic", "fixed", feedforward="off")
