"""The budgeted adapters of the optimiser-peer benchmark (tuning.peers): exact budget accounting, one record.

Our optimisers (pso, de, ga) are always tested. The peers (nevergrad, optuna, pyswarms) are in the
``bench`` extra, not the ``test`` one: each peer's test imports its package with ``pytest.importorskip``,
so it is skipped only when that package is not installed, and runs wherever it is. scipy is a core
dependency, so its DE is always tested.
"""

from __future__ import annotations

import numpy as np
import pytest

from tuning.benchfuncs import FUNCTIONS
from tuning.peers import (
    OPTIMIZERS,
    BudgetedCost,
    BudgetExhausted,
    available,
    evaluations_to_reach,
    run_optimizer,
)

SPHERE = FUNCTIONS["sphere"]
BOX = SPHERE.bounds(4)
OURS = [n for n, s in OPTIMIZERS.items() if s.package is None]


class Counting:
    """The raw cost, counting every row it is given."""

    def __init__(self) -> None:
        self.rows = 0
        self.calls = 0

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.rows += X.shape[0]
        self.calls += 1
        return SPHERE.func(X)


def need(name: str) -> None:
    """Skip a peer whose package (the bench extra) is not installed; found without importing it (pyswarms
    writes ./report.log on import, tuning.peers keeps it in a scratch folder)."""
    if not available(name):
        pytest.skip(f"{OPTIMIZERS[name].package} is not installed (the bench extra)")


def test_ours_are_in_the_table_and_always_available():
    assert {"pso", "de", "ga"} <= set(OURS)
    assert all(available(n) for n in OURS)


# 95 is not a multiple of the population: the last batch is cut inside the budget.
@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_every_adapter_spends_exactly_the_budget(name):
    need(name)
    raw = Counting()
    r = run_optimizer(name, raw, BOX, budget=95, population=10, seed=3)
    assert r.n_evaluations == 95 == raw.rows
    assert r.n_calls == raw.calls
    assert r.trace.shape == (95,)
    assert np.all(np.diff(r.trace) <= 0)
    assert r.trace[-1] == r.best_cost
    assert BOX.contains(r.best_x[None, :])[0]
    assert SPHERE.func(r.best_x[None, :])[0] == r.best_cost
    assert r.best_cost < SPHERE.func(np.zeros((1, 4)) + 50.0)[0]  # it searched: better than a poor point


@pytest.mark.parametrize("name", list(OPTIMIZERS))
def test_same_seed_same_run(name):
    need(name)
    a = run_optimizer(name, SPHERE.func, BOX, budget=40, population=10, seed=5)
    b = run_optimizer(name, SPHERE.func, BOX, budget=40, population=10, seed=5)
    assert np.array_equal(a.trace, b.trace) and np.array_equal(a.best_x, b.best_x)


# Rows per cost call: the population, except scipy's DE (popsize * dim = 2 * 4 for a population of 10)
# and the GA (its elites are not re-evaluated, so it is left out here).
@pytest.mark.parametrize("name, batch", [(n, 8 if n == "scipy-de" else 10) for n in OPTIMIZERS if n != "ga"])
def test_the_population_is_one_batch(name, batch):
    need(name)
    raw = Counting()
    r = run_optimizer(name, raw, BOX, budget=60, population=10, seed=0)
    assert raw.calls == r.n_calls == -(-60 // batch)


def test_budgeted_cost_cuts_the_crossing_batch_and_then_refuses():
    raw = Counting()
    c = BudgetedCost(raw, 7, 4)
    X = np.arange(20.0).reshape(5, 4)
    np.testing.assert_array_equal(c(X), SPHERE.func(X))
    with pytest.raises(BudgetExhausted):
        c(X)  # 5 rows asked, 2 left: the 2 are evaluated, then the run ends
    assert c.n_evaluations == 7 == raw.rows and c.exhausted
    with pytest.raises(BudgetExhausted):
        c(X)
    assert raw.rows == 7  # nothing evaluated past the budget
    best = np.minimum.accumulate(np.concatenate([SPHERE.func(X), SPHERE.func(X[:2])]))
    np.testing.assert_array_equal(c.trace, best)


def test_budgeted_cost_records_nonfinite_as_inf():
    c = BudgetedCost(lambda X: np.array([np.nan, 2.0, -np.inf]), 3, 1)
    np.testing.assert_array_equal(c(np.zeros((3, 1))), [np.inf, 2.0, np.inf])
    assert c.best_cost == 2.0 and c.trace.tolist() == [np.inf, 2.0, 2.0]


def test_evaluations_to_reach():
    trace = np.array([5.0, 4.0, 4.0, 1.0, 0.5])
    assert evaluations_to_reach(trace, 4.0) == 2
    assert evaluations_to_reach(trace, 0.5) == 5
    assert evaluations_to_reach(trace, 0.1) is None


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(name="nope"), "optimizer"),
        (dict(budget=0), "budget"),
        (dict(population=2), "population"),
        (dict(seed=-1), "seed"),
    ],
)
def test_bad_settings_are_named(kw, field):
    args = dict(name="pso", budget=10, population=10, seed=0) | kw
    name = args.pop("name")
    with pytest.raises(ValueError, match=field):
        run_optimizer(name, SPHERE.func, BOX, **args)
