"""GWO: the a schedule, the hunt and the leaders against hand-worked oracles, and the interface checks."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from test_tn_pso import Recorder, same_run
from test_tn_sso import (
    BOX3,
    BOX4,
    _stop_after,
    check_best_is_best_seen,
    check_common_settings,
    check_executor,
    check_in_bounds,
    check_init_and_non_finite,
    check_resume,
    check_same_seed,
    check_stops,
)

from tuning.benchfuncs import rastrigin, sphere
from tuning.gwo import a_of, gwo, hunt, leaders
from tuning.optimizer import Interrupted

RUN = partial(gwo, population=8, max_iter=15)


def test_same_seed_is_bit_identical():
    check_same_seed(RUN)


def test_executor_and_map_give_the_serial_run():
    check_executor(RUN)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stays_in_bounds(seed):
    check_in_bounds(partial(gwo, population=6, max_iter=30), seed)


def test_result_is_alpha_the_best_point_evaluated():
    check_best_is_best_seen(RUN)
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=5, callback=_stop_after(9))
    r = info.value.result
    saved = r.state["optimizer"]
    assert np.array_equal(saved["L"][0], r.best_x) and saved["Lc"][0] == r.best_cost


def test_on_a_flat_cost_the_first_leaders_are_never_beaten():
    with pytest.raises(Interrupted) as info:
        RUN(lambda X: np.ones(X.shape[0]), BOX4, seed=4, callback=_stop_after(6))
    X0 = np.random.default_rng(4).uniform(BOX4.lo, BOX4.hi, (8, 4))
    assert np.array_equal(info.value.result.state["optimizer"]["L"], X0[:3])


@pytest.mark.parametrize("k", [1, 2, 5, 12])
def test_interrupt_and_resume_give_the_uninterrupted_run(k):
    check_resume(RUN, k, 12)


def test_stop_conditions():
    check_stops(RUN)


def test_init_positions_and_non_finite_costs():
    check_init_and_non_finite(RUN)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_solves_sphere_3d_within_400_evaluations(seed):
    # Random search of as many points gets ~0.5 at best; the box is not centred on the minimum.
    box = [(-3.0, 5.0), (-5.0, 4.0), (-4.0, 5.0)]
    r = gwo(sphere, box, population=10, max_iter=40, seed=seed)
    assert r.best_cost < 1e-4 and r.n_evaluations == 400


def test_the_pack_is_one_cost_call_per_iteration():
    rec = Recorder()
    r = gwo(rec, BOX3, population=7, max_iter=9, seed=0)
    assert [P.shape for P in rec.populations] == [(7, 3)] * 9 and r.n_evaluations == 63


def test_settings_are_validated():
    check_common_settings(partial(gwo, max_iter=3), "population", 3)


def test_resume_refuses_another_population():
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, callback=_stop_after(2))
    with pytest.raises(ValueError, match="resume: population = 9 differs from the saved run's 8"):
        RUN(rastrigin, BOX4, seed=3, population=9, resume=info.value.result.state)


# --- the operators ----------------------------------------------------------------------------------------


def test_a_falls_linearly_from_2_over_the_moves():
    assert [a_of(k, 5) for k in range(2, 6)] == [2.0, 1.5, 1.0, 0.5]  # T = 4 moves: 2 - 2 t / 4
    assert [a_of(k, 9) for k in range(2, 10)] == [2.0 - 0.25 * t for t in range(8)]  # last: 2 / T


def test_leaders_are_the_three_best_and_move_down_when_beaten():
    L = np.array([[1.0], [2.0], [3.0]])
    P = np.array([[10.0], [20.0], [30.0], [40.0]])
    # a wolf equal to alpha does not beat it, but beats beta; beta moves down to delta
    got, cost = leaders(np.concatenate([L, P]), np.array([1.0, 2.0, 3.0, 5.0, 1.0, 0.5, 1.5]))
    assert got.ravel().tolist() == [30.0, 1.0, 20.0] and cost.tolist() == [0.5, 1.0, 1.0]
    got, cost = leaders(P, np.array([4.0, np.inf, 2.0, 3.0]))
    assert got.ravel().tolist() == [30.0, 40.0, 10.0] and cost.tolist() == [2.0, 3.0, 4.0]


def test_hunt_follows_the_formula_element_by_element():
    rng = np.random.default_rng(3)
    X = rng.uniform(-2, 2, (4, 2))
    L = rng.uniform(-2, 2, (3, 2))
    a = 1.25
    draws = np.random.default_rng(9)
    r1, r2 = draws.random((3, 4, 2)), draws.random((3, 4, 2))
    got = hunt(X, L, a, np.random.default_rng(9))
    for i in range(4):
        for d in range(2):
            moved = []
            for lead in range(3):
                A = 2.0 * a * r1[lead, i, d] - a
                C = 2.0 * r2[lead, i, d]
                moved.append(L[lead, d] - A * abs(C * L[lead, d] - X[i, d]))
            assert got[i, d] == (moved[0] + moved[1] + moved[2]) / 3.0


def test_with_a_zero_the_pack_lands_on_the_leaders_mean():
    X = np.random.default_rng(0).uniform(-1, 1, (5, 2))
    L = np.array([[0.0, 3.0], [1.5, 0.0], [3.0, -3.0]])
    assert hunt(X, L, 0.0, np.random.default_rng(1)).tolist() == [[1.5, 0.0]] * 5


# --- through the registry (tune-level resume: tests/tuning/test_tune_resume.py, over every method) ----

def test_minimize_dispatches_to_gwo():
    from tuning.optimizer import minimize

    a = minimize("gwo", rastrigin, BOX4, population=8, seed=3, max_iter=15)
    assert same_run(a, RUN(rastrigin, BOX4, seed=3))
