"""The computed-torque controller with the neural-network gain scheduler (firmware/ctc_nn.py): its gains as
blocks once per controller, the network against a float64 oracle, its default network being the printed
NN row (the same bits as the constant-gain CTC with those gains), and the C twin bit for bit over a whole
closed-loop run with random weights and through faults (plain and under UBSan)."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import arith, ctc_nn, isr
from firmware import qformats as Q
from firmware.registry import get_spec
from hil.loop import simulate
from hil.system import load_system
from tuning.tune import search_bounds

ROOT = Path(__file__).resolve().parents[2]
CTC = load_system(ROOT / "arms" / "ctc3dof.toml")
N = 3
SPEC = ctc_nn.SPEC


def _random_net(seed: int, scale: float = 1.0) -> np.ndarray:
    """Default per-joint part, then weights and biases uniform in [-scale, scale], scales in [0, 25]."""
    rng = np.random.default_rng(seed)
    g = SPEC.default_gains.copy()
    o = N * len(SPEC.gains)
    g[o:o + 106] = rng.uniform(-scale, scale, 106)
    g[o + 106:] = rng.uniform(0.0, 25.0, 6)
    return g


def _oracle(g: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(Kp1, Kp2, Kp3, Kd1, Kd2, Kd3) of the network in float64 (section 4 of the reference)."""
    w1, b1 = g[0:30].reshape(10, 3), g[30:40]
    w2, b2, s = g[40:100].reshape(6, 10), g[100:106], g[106:112]
    h = 2.0 / (1.0 + np.exp(-2.0 * (w1 @ x + b1))) - 1.0
    return s / (1.0 + np.exp(-(w2 @ h + b2)))


def test_the_network_is_112_gains_once_per_controller() -> None:
    assert SPEC.gains == () and len(SPEC.gain_names) == 112 == SPEC.n_gains - N * SPEC.ngj
    assert SPEC.gain_names[:2] == ("w1_1", "w1_2") and SPEC.gain_names[-1] == "s_6"
    assert [SPEC.block_offset(b) for b in ("w1", "b1", "w2", "b2", "s")] == [
        ctc_nn.O_W1, ctc_nn.O_B1, ctc_nn.O_W2, ctc_nn.O_B2, ctc_nn.O_S]
    assert get_spec("ctc_nn") is SPEC
    fw = CTC.firmware("ctc_nn", "fixed")
    lo, hi = search_bounds(fw, {"w1": (-1.0, 1.0), "s": (0.0, 25.0)})
    assert list(lo[:30]) == [-1.0] * 30 and list(hi[106:]) == [25.0] * 6 and list(lo[30:40]) == [-10.0] * 10
    with pytest.raises(ValueError, match=r"gain_bounds: s = \[0.0, 200.0\] must lie within the "
                                         r"controller's \[0.0, 100.0\]"):
        search_bounds(fw, {"s": (0.0, 200.0)})
    with pytest.raises(ValueError, match="sized for 3 joints, not 2"):
        SPEC.for_joints(2, {})
    with pytest.raises(ValueError, match="gain w2_7 = 11.0 is outside the allowed range"):
        g = SPEC.default_gains.copy()
        g[SPEC.gain_names.index("w2_7")] = 11.0
        fw.encode_gains(g)
    header = SPEC.layout_header()
    assert "#define CTC_NN_B_W1 (CTC_NN_N_JOINTS * CTC_NN_NGJ)" in header
    assert "#define CTC_NN_N_GAINS (CTC_NN_B_S + 6)" in header


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), x=st.lists(st.floats(-3.2, 3.2), min_size=3, max_size=3),
       scale=st.sampled_from([0.1, 1.0, 10.0]))
@pytest.mark.parametrize("arith_name", ["float", "fixed"])
def test_network_matches_its_float64_oracle(arith_name, seed, x, scale) -> None:
    """float32 (and the IQ build's Q24 / Q16 parameters, its Q16 gains) within 1e-5 of the scale's
    range plus the output's LSB."""
    A = arith.get(arith_name)
    g = _random_net(seed, scale)
    enc = SPEC.encode_gains(g, A)
    xf = np.array(x, np.float32)
    kp, kd = (np.zeros(N, np.int64 if A.fixed else np.float32) for _ in range(2))
    SCHEDULE[arith_name](enc, xf, kp, kd)
    got = np.concatenate([A.decode(kp, Q.Q_GAIN), A.decode(kd, Q.Q_GAIN)])
    want = _oracle(g[N * len(SPEC.gains):], xf.astype(np.float64))
    assert np.all(np.abs(got - want) <= 1e-5 * 25.0 + 2.0**-Q.Q_GAIN), (got, want)


SCHEDULE = {a: ctc_nn.make_gain_scheduler(arith.get(a)) for a in ("float", "fixed")}


@pytest.mark.parametrize("arith_name", ["float", "fixed"])
def test_the_default_network_is_constant_gains(arith_name) -> None:
    """W = 0, b = 0: y = 1/2 exactly, so every gain is s / 2 = 12.5 at every error, and the run is the
    constant-gain CTC's with those gains, bit for bit."""
    nn = CTC.firmware("ctc_nn", arith_name)
    const = CTC.firmware("ctc", arith_name)
    a = simulate(nn, nn.default_gains, CTC.arm, seconds=6.0)
    b = simulate(const, np.full(6, ctc_nn.DEFAULT_SCALE / 2), CTC.arm, seconds=6.0)
    assert a.stop_reason == "completed" and a.volts.tobytes() == b.volts.tobytes()
    assert a.q_true.tobytes() == b.q_true.tobytes()


@pytest.mark.parametrize("arith_name", ["fixed", "float"])
def test_c_twin_bit_exact_over_a_closed_loop_run(clib_for, isr_traces, arith_name) -> None:
    fw = CTC.firmware("ctc_nn", arith_name)
    isr_traces.closed_loop_replay(clib_for(fw), fw, _random_net(4, 0.5), CTC.arm, CTC.task.seconds)


@pytest.mark.parametrize("arith_name", ["fixed", "float"])
def test_c_twin_bit_exact_through_faults_and_clears(clib_for, isr_traces, arith_name) -> None:
    fw = CTC.firmware("ctc_nn", arith_name)
    lib = clib_for(fw)
    gains = fw.encode_gains(_random_net(8, 1.0))
    qposcnt, rx = isr_traces.count_trace(fw, seed=12, n_ticks=7000, outage_at=2000, range_at=5000)
    rx[[2100, 5100]] = 1
    clears = (2025, 2100, 5002, 5100)
    py = isr_traces.python_trace(fw, gains, qposcnt, rx, clear_at=clears)
    isr_traces.assert_same_runs(py, isr_traces.c_trace(lib, fw, "ctc_nn", gains, qposcnt, rx,
                                                       clear_at=clears))
    fault = py[3][:, fw.layout.dbg.index("fault_flags")]
    assert fault[2050] == isr.FAULT_WATCHDOG and fault[5050] == isr.FAULT_RANGE and fault[-1] == 0
