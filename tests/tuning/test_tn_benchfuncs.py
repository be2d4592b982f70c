"""Benchmark functions: known minima, hand values, vectorisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tuning.benchfuncs import FUNCTIONS, ackley, griewank, rastrigin, rosenbrock, sphere


@pytest.mark.parametrize("name", list(FUNCTIONS))
@pytest.mark.parametrize("dim", [2, 5, 30])
def test_known_minimum(name, dim):
    f = FUNCTIONS[name]
    x = f.minimiser(dim)
    assert f.bounds(dim).contains(x[None, :]).all()
    assert f(x[None, :])[0] == pytest.approx(f.f_min, abs=1e-12)


def test_hand_values():
    one = np.ones((1, 3))
    assert sphere(np.array([[1.0, 2.0, 3.0]]))[0] == 14.0
    assert rosenbrock(np.zeros((1, 3)))[0] == 2.0
    assert rosenbrock(np.array([[2.0, 1.0]]))[0] == 100.0 * 9 + 1
    assert rastrigin(one)[0] == pytest.approx(3.0)
    assert rastrigin(0.5 * one)[0] == pytest.approx(3 * (10 + 0.25 + 10))  # cos(pi) = -1
    assert griewank(np.array([[math.pi, 0.0]]))[0] == pytest.approx(1 + math.pi**2 / 4000 + 1)
    assert ackley(one)[0] == pytest.approx(-20 * math.exp(-0.2) - math.e + 20 + math.e)


@given(X=arrays(np.float64, (7, 4), elements=st.floats(-5.0, 5.0)))
def test_vectorised_rows_match_single_rows_and_bound_the_minimum(X):
    for f in FUNCTIONS.values():
        batch = f(X)
        assert batch.shape == (7,)
        assert np.array_equal(batch, np.array([f(X[i : i + 1])[0] for i in range(7)]))
        assert np.all(batch >= f.f_min - 1e-12)


def test_bad_shapes():
    with pytest.raises(ValueError, match="population"):
        sphere(np.zeros(3))
    with pytest.raises(ValueError, match="dim >= 2"):
        rosenbrock(np.zeros((2, 1)))
