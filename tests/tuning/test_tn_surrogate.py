"""The quadratic surrogate (tuning.surrogate) and CMA-ES with it: the model's minimiser, its refusals, and
the proposal's place in a generation."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from test_tn_sso import check_resume, check_same_seed

from tuning.benchfuncs import rastrigin
from tuning.cmaes import cmaes
from tuning.surrogate import propose, sample_size

CENTRE = np.array([0.3, 0.55, 0.4, 0.6])
SCALES = np.array([1.0, 3.0, 10.0, 0.5])


def bowl(X: np.ndarray) -> np.ndarray:
    """A convex quadratic with its minimum at CENTRE, rotated (cross terms) and scaled."""
    D = X - CENTRE
    return np.sum(SCALES * D**2, axis=1) + 0.8 * D[:, 0] * D[:, 1]


def test_sample_size_is_the_number_of_quadratic_coefficients():
    assert [sample_size(n) for n in (1, 2, 6)] == [3, 6, 28]


def test_a_quadratic_is_minimised_exactly_inside_the_points_box():
    X = np.random.default_rng(1).uniform(0.0, 1.0, (40, 4))
    x = propose(X, bowl(X))
    assert x is not None and np.allclose(x, CENTRE, atol=1e-5)


def test_the_proposal_stays_in_the_box_of_the_best_points():
    """Points far on one side of the minimum: the model is not extrapolated beyond them."""
    X = np.random.default_rng(2).uniform(0.7, 1.0, (40, 4))
    x = propose(X, bowl(X))
    best = X[np.argsort(bowl(X))[: sample_size(4)]]
    assert x is not None and np.all(x >= best.min(axis=0) - 1e-12) and np.all(x <= best.max(axis=0) + 1e-12)
    assert bowl(x[None, :])[0] < bowl(X).min()


@pytest.mark.parametrize("case", ["too few", "flat", "ties"])
def test_an_untrustworthy_model_proposes_nothing(case):
    rng = np.random.default_rng(3)
    X = rng.uniform(0.0, 1.0, (40, 4))
    if case == "too few":
        assert propose(X[: sample_size(4) - 1], bowl(X[: sample_size(4) - 1])) is None
    elif case == "flat":
        assert propose(X, np.ones(40)) is None
    else:  # ties among the k best: the interpolant cannot order them strictly
        f = np.round(rastrigin(4.0 * X), 0)
        assert propose(X, f) is None


def test_cmaes_evaluates_the_proposal_as_its_last_sample():
    seen = []

    def cost(X):
        seen.append(X.copy())
        return bowl(X)

    r = cmaes(cost, [(0.0, 1.0)] * 4, population=16, max_iter=6, seed=4, surrogate=True)
    pts = np.concatenate(seen[:2])
    expected = propose(pts, bowl(pts))  # what generation 3 is offered, from the 32 points before it
    assert expected is not None and np.array_equal(seen[2][-1], expected)
    assert r.best_cost <= bowl(seen[2][-1:])[0]


def test_the_surrogate_finds_a_quadratic_faster():
    def best(surrogate: bool) -> float:
        return np.median([cmaes(bowl, [(0.0, 1.0)] * 4, population=16, max_iter=8, seed=s,
                                surrogate=surrogate).best_cost for s in range(5)])

    assert best(True) < 0.1 * best(False)


RUN = partial(cmaes, population=8, max_iter=15, surrogate=True)


def test_same_seed_is_bit_identical():
    check_same_seed(RUN)


@pytest.mark.parametrize("k", [1, 3, 9])
def test_interrupt_and_resume_give_the_uninterrupted_run(k):
    """The checkpoint carries the best points the model is fitted on."""
    check_resume(RUN, k, 12)


def test_bad_points_are_refused_with_their_shapes():
    X = np.zeros((30, 4))
    with pytest.raises(ValueError, match=r"expected 30 finite values for the 30 points, got shape \(29"):
        propose(X, np.zeros(29))
    with pytest.raises(ValueError, match="costs: expected 30 finite values"):
        propose(X, np.full(30, np.nan))
