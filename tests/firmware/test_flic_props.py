"""FLIC: fuzzy surface (float32 inference and IQ table), controller properties, fixed-vs-float bound."""

import numpy as np
import pytest
from fwhelpers import make_ref, run_law
from hypothesis import assume, given
from hypothesis import strategies as st

from firmware import arith, flic
from firmware import qformats as Q
from firmware.kernel import kernel
from firmware.pid import DEFAULT_FC_HZ, filter_coefficients

ARITHS = [arith.IQ, arith.F32]
STEPS = {A.name: kernel(flic.make_flic_step(A)) for A in ARITHS}
TABLE = flic.surface_table()
VLSB = 2.0**-Q.Q_VOLT
XQ = st.integers(-(1 << 24), 1 << 24)  # x in Q24 over [-1, 1]
YQ = st.integers(-10 << 20, 10 << 20)  # y in Q20 over [-10, 10]
XF = st.floats(-1.0, 1.0, width=32)
YF = st.floats(-10.0, 10.0, width=32)
F32_MONO_TOL = 1e-5  # V: float32 rounding of the centroid (a ~20 V quotient of ~97-term sums)


def flc(x, y):
    return np.float32(flic.flc_f32(np.float32(x), np.float32(y)))


def surf(x, y):
    return int(flic.surface_iq(TABLE, np.int64(x), np.int64(y)))


@kernel
def _grid(table, xs, ys, f_out, i_out):
    for a in range(xs.size):
        for b in range(ys.size):
            f_out[a, b] = flic.flc_f32(np.float32(xs[a]) * np.float32(2.0**-24),
                                       np.float32(ys[b]) * np.float32(2.0**-20))
            i_out[a, b] = flic.surface_iq(table, xs[a], ys[b])


@pytest.fixture(scope="module")
def dense_grid():
    """661 x 661 points over the universes, not aligned with the 65 x 65 nodes, plus the nodes."""
    xs = np.unique(np.concatenate([np.round(np.linspace(-1, 1, 661) * 2**24),
                                   np.arange(flic.N_T) * 2**19 - 2**24])).astype(np.int64)
    ys = np.unique(np.concatenate([np.round(np.linspace(-10, 10, 661) * 2**20),
                                   np.round((np.arange(flic.N_T) * 0.3125 - 10) * 2**20)])).astype(np.int64)
    f = np.zeros((xs.size, ys.size), np.float32)
    i = np.zeros((xs.size, ys.size), np.int64)
    _grid(TABLE, xs, ys, f, i)
    return xs, ys, f, i


def test_surface_bound_measured_on_dense_grid(dense_grid) -> None:
    _, _, f, i = dense_grid
    err = np.abs(i * VLSB - f.astype(np.float64))
    # measured worst case 0.1509 V on 2001^2 points + local refinement (flic.py docstring)
    assert err.max() <= flic.SURFACE_BOUND_V
    assert err.max() > 0.5 * flic.SURFACE_BOUND_V  # the bound is a measured figure, not a loose guess


def test_surfaces_monotone_on_dense_grid(dense_grid) -> None:
    _, _, f, i = dense_grid
    assert np.diff(i, axis=0).min() >= 0 and np.diff(i, axis=1).min() >= 0  # exactly non-decreasing
    assert np.diff(f, axis=0).min() >= -F32_MONO_TOL and np.diff(f, axis=1).min() >= -F32_MONO_TOL
    assert f.max() == -f.min() and 21.0 < f.max() < Q.V_LIMIT


def test_table_is_exactly_odd_and_monotone() -> None:
    t = TABLE.reshape(flic.N_T, flic.N_T)
    assert np.array_equal(t, -t[::-1, ::-1])
    assert np.diff(t, axis=0).min() > 0 and np.diff(t, axis=1).min() > 0


@given(x=XQ, y=YQ)
def test_surface_within_bound_of_float(x, y) -> None:
    xf, yf = np.float32(x) * np.float32(2.0**-24), np.float32(y) * np.float32(2.0**-20)
    assert abs(surf(x, y) * VLSB - float(flc(xf, yf))) <= flic.SURFACE_BOUND_V


@given(x=XF, y=YF)
def test_float_inference_exactly_odd_and_zero_at_origin(x, y) -> None:
    assert flc(-x, -y) == -flc(x, y)
    assert flc(0.0, 0.0) == 0.0 and surf(0, 0) == 0
    assert abs(flc(x, y)) < Q.V_LIMIT


@given(x=XQ, y=YQ)
def test_fixed_surface_odd_within_bound(x, y) -> None:
    assert abs(surf(x, y) + surf(-x, -y)) <= flic.ODD_BOUND_LSB


@given(x=st.tuples(XQ, XQ), y=st.tuples(YQ, YQ))
def test_monotone_in_e_and_de(x, y) -> None:
    (x1, x2), (y1, y2) = sorted(x), sorted(y)
    assert surf(x1, y1) <= surf(x2, y1) and surf(x1, y1) <= surf(x1, y2)
    s = np.float32(2.0**-24)
    r = np.float32(2.0**-20)
    f11, f21, f12 = (flc(np.float32(a) * s, np.float32(b) * r) for a, b in ((x1, y1), (x2, y1), (x1, y2)))
    assert f11 <= f21 + F32_MONO_TOL and f11 <= f12 + F32_MONO_TOL


# ------------------------------------------------------------------------------------------ controller
ANG = st.floats(-2 * np.pi, 2 * np.pi)
FF = st.floats(-10.0, 10.0)  # feed-forward volts (the task's stay within a few V)
GAINS = st.tuples(*[st.floats(float(lo), float(hi))
                    for lo, hi in zip(flic.SPEC.gain_lo, flic.SPEC.gain_hi, strict=True)])
# (q_d1, q_d2, q_m1, q_m2, v_ff1, v_ff2)
SEQ = st.lists(st.tuples(ANG, ANG, ANG, ANG, FF, FF), min_size=1, max_size=25)


def run(A, seq, gains=None, g=None, cs=None, feedforward=True):
    g = flic.encode_gains(np.array(gains), A, feedforward=feedforward) if g is None else g
    return run_law(STEPS[A.name], flic.SPEC.n_state, A, g, seq,
                   lambda A, r: make_ref(A, r[0:2], ff=r[4:6]), cs)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ)
def test_output_within_limits_finite_integrator_bounded(A, gains, seq) -> None:
    outs, states, _ = run(A, seq, gains)
    assert np.all(np.isfinite(outs)) and np.all(np.abs(outs) <= Q.V_LIMIT)
    integ = A.decode(states[:, [flic.X_I, flic.NPJ + flic.X_I]], Q.Q_VOLT)
    assert np.all(np.abs(integ) <= Q.V_LIMIT)


# Zero error at rest (now the feed-forward voltage, or 0 with the switch off), "switch off ignores REF_FF"
# and the encoded flag: shared with the PID, parametrized over both in test_fw_pid.py.
@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ)
def test_feedforward_on_adds_the_ref_ff_voltage(A, gains, seq) -> None:
    """The first period after a reset: u_on = sat(adds(u_off, v_ff)) exactly, where u_off = FLC(x, y) is the
    output with the switch off (the integral is 0 then and |FLC| <= 21.3 V, so u_off is not saturated). IQ
    oracle in unbounded integers saturated at int32, then at +-24 V; float32: the same sum in float32."""
    on, _, _ = run(A, seq[:1], gains)
    off, _, _ = run(A, seq[:1], gains, feedforward=False)
    ff = A.encode(list(seq[0][4:6]), Q.Q_VOLT)
    if A.fixed:
        u_off = [int(v) for v in A.encode(list(off[0]), Q.Q_VOLT)]  # exact: off[0] is a decoded Q20 value
        vmax = int(Q.V_LIMIT * 2**Q.Q_VOLT)
        expect = [max(-vmax, min(vmax, max(-(2**31), min(2**31 - 1, u + int(f))))) for u, f in
                  zip(u_off, ff, strict=True)]
        assert list(A.encode(list(on[0]), Q.Q_VOLT)) == expect
    else:
        expect = np.clip(off[0].astype(np.float32) + ff, np.float32(-Q.V_LIMIT), np.float32(Q.V_LIMIT))
        assert np.array_equal(on[0].astype(np.float32), expect)


@pytest.mark.parametrize("A", ARITHS, ids=["fixed", "float"])
@given(gains=GAINS, seq=SEQ)
def test_reset_restores_initial_state(A, gains, seq) -> None:
    first, _, cs = run(A, seq, gains)
    cs[:] = 0  # the reset (ISR fault clear, flic_reset_* in C)
    again, _, _ = run(A, seq, gains, cs=cs)
    assert np.array_equal(first, again)


@given(gains=GAINS, seq=SEQ)
def test_float_controller_exactly_odd(gains, seq) -> None:
    pos, _, _ = run(arith.F32, seq, gains)
    neg, _, _ = run(arith.F32, [tuple(-v for v in s) for s in seq], gains)  # feed-forward negated too
    assert np.array_equal(pos, -neg)


@given(gains=GAINS, seq=SEQ)
def test_fixed_within_bound_of_float(gains, seq) -> None:
    g_iq = flic.encode_gains(np.array(gains), arith.IQ)
    # the same quantised gains
    g_f = arith.IQ.decode(g_iq, [q for _, q in flic.SPEC.encoded_layout]).astype(np.float32)
    fo, fs, _ = run(arith.F32, seq, g=g_f)
    io, _, _ = run(arith.IQ, seq, g=g_iq)
    # documented domain of the bound: no step at the output limit (there the conditional integration of the
    # two arithmetics may hold on different periods) and the filtered de/dt inside the Q20 range
    # (+-2048 rad/s; beyond it the IQ filter state saturates where float32 does not, as for the PID)
    assume(np.all(np.abs(fo) < Q.V_LIMIT - 0.5) and np.all(np.abs(io) < Q.V_LIMIT - 0.5))
    assume(np.all(np.abs(fs[:, [flic.X_D, flic.NPJ + flic.X_D]]) < 2000.0))
    # ... and so is each new-sample term b (e_k - e_{k-1}) of the filter (|de| <= ~8 rad in one period)
    _, b = filter_coefficients(DEFAULT_FC_HZ)
    e = np.array([(r1 - m1, r2 - m2) for r1, r2, m1, m2, _, _ in seq])
    assume(np.all(np.abs(b * np.diff(e, axis=0)) < 2000.0))
    # surface bound + input quantisation (angles Q24 vs float32, slope <= 40 V per unit x) + filter rounding
    fkp = max(gains[0], gains[3])
    assert np.max(np.abs(fo - io)) <= flic.SURFACE_BOUND_V + 40 * fkp * 2e-6 + 1e-3 * len(seq)


def test_bad_gain_raises_naming_the_gain() -> None:
    with pytest.raises(ValueError, match=r"gain fkd2 = 21.0 is outside the allowed range \[0.0, 20.0\]"):
        flic.encode_gains(np.array([1, 1, 1, 1, 21.0, 1]), arith.IQ)
    with pytest.raises(ValueError, match="shape"):
        flic.encode_gains(np.ones(4), arith.F32)
    with pytest.raises(ValueError, match="feedforward = 0 is not a bool"):
        flic.encode_gains(flic.SPEC.default_gains, arith.IQ, feedforward=0)
