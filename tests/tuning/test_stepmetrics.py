"""tuning/stepmetrics.py: the segments of a set-point reference and the settle time of a sequence, against
a brute-force oracle in integer ticks (the definition of the module docstring, read literally), and the
torque range."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tuning import stepmetrics as sm


def _oracle(q_des: np.ndarray, q: np.ndarray, band: float) -> list[float]:
    """Per segment: the first tick s from which every later tick of the segment is inside, minus its start."""
    out = []
    for k0, k1 in sm.segments(q_des):
        ok = [bool(np.all(np.abs(q_des[k] - q[k]) <= band)) for k in range(k0, k1)]
        first = next((s for s in range(k1 - k0) if all(ok[s:])), None)
        out.append(math.inf if first is None else float(first))
    return out


@st.composite
def _runs(draw):
    n = draw(st.integers(1, 3))
    rows = draw(st.integers(1, 5))
    lengths = draw(st.lists(st.integers(1, 12), min_size=rows, max_size=rows))
    levels = draw(st.lists(st.lists(st.integers(-3, 3), min_size=n, max_size=n), min_size=rows,
                           max_size=rows))
    q_des = np.repeat(np.array(levels, float), lengths, axis=0)
    # errors in whole multiples of 1/8 of the band: exact in binary, on both sides of it and on it
    err = np.array(draw(st.lists(st.integers(-16, 16), min_size=q_des.size, max_size=q_des.size)))
    return q_des, q_des - err.reshape(q_des.shape) * 0.125


@settings(max_examples=300, deadline=None)
@given(run=_runs())
def test_settle_ticks_are_the_definition(run) -> None:
    q_des, q = run
    assert sm.settle_ticks(q_des, q, band=1.0) == _oracle(q_des, q, 1.0)
    starts = [k0 for k0, _ in sm.segments(q_des)]
    changed = [0] + [k for k in range(1, len(q_des)) if np.any(q_des[k] != q_des[k - 1])]
    assert starts == changed


def test_a_worked_sequence() -> None:
    q_des = np.array([[1.0]] * 4 + [[2.0]] * 4)
    q = np.array([[0.0], [0.9], [1.0], [1.0], [1.0], [1.5], [2.1], [1.99]])
    # segment 1: inside from tick 1 (|0.1| <= 0.2), segment 2: outside at its tick 2 (0.1 > 0.05)
    assert sm.settle_ticks(q_des, q, band=0.2) == [1.0, 2.0]
    assert sm.settle_ticks(q_des, q, band=0.05) == [2.0, 3.0]
    assert sm.settle_time(q_des, q, dt=0.5, band=0.05) == 1.5
    q[-1] = 2.5
    assert sm.settle_time(q_des, q, dt=0.5, band=0.05) == math.inf


def test_torque_range_and_refusals() -> None:
    lo, hi = sm.torque_range(np.array([[1.0, -2.0], [-3.0, 4.0]]), [True, False])
    assert lo[0] == -3.0 and hi[0] == 1.0 and math.isnan(lo[1]) and math.isnan(hi[1])
    with pytest.raises(ValueError, match=r"band = 0.0 is outside the allowed range \(0, inf\) rad"):
        sm.settle_ticks(np.zeros((2, 1)), np.zeros((2, 1)), band=0.0)
    with pytest.raises(ValueError, match="must have the same shape"):
        sm.settle_ticks(np.zeros((2, 1)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match=r"q_des must have shape \(N >= 1, n_joints\)"):
        sm.segments(np.zeros(3))
