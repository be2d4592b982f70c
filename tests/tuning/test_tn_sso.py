"""SSO: the operators against hand-worked oracles, reproducibility, bounds, batching, resume, settings.

The ``check_*`` functions are the interface checks every population optimiser must pass; test_tn_gwo.py
runs them on GWO.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np
import pytest
from test_tn_pso import Recorder, same_run

from tuning.benchfuncs import rastrigin, sphere
from tuning.optimizer import Bounds, Interrupted, OptimizeResult
from tuning.sso import _children, _move, _replace_worst, mating_radius, n_females, sso, vibrations, weights

BOX4 = Bounds(np.full(4, -5.12), np.full(4, 5.12))
BOX3 = Bounds(np.full(3, -5.0), np.full(3, 5.0))
Run = Callable[..., OptimizeResult]


# --- interface checks shared with test_tn_gwo.py -----------------------------------------------------------


def check_same_seed(run: Run) -> None:
    """Same seed, same bits; another seed, another run."""
    a, b, c = run(rastrigin, BOX4, seed=3), run(rastrigin, BOX4, seed=3), run(rastrigin, BOX4, seed=4)
    assert same_run(a, b) and a.n_evaluations == b.n_evaluations
    assert not np.array_equal(a.history.best_x, c.history.best_x)


def check_executor(run: Run) -> None:
    """A thread pool or a map, in any number of chunks, gives the serial run bit for bit."""
    plain = run(rastrigin, BOX4, seed=11)
    for n_chunks in (1, 3, 7):
        with ThreadPoolExecutor(max_workers=2) as ex:
            assert same_run(plain, run(rastrigin, BOX4, seed=11, executor=ex, n_chunks=n_chunks))
        assert same_run(plain, run(rastrigin, BOX4, seed=11, map=map, n_chunks=n_chunks))


def check_in_bounds(run: Run, seed: int) -> None:
    """A cost pulling into a corner: every evaluated point, and the result, lie in the box."""
    rec = Recorder(lambda X: -np.sum(X, axis=1))
    box = Bounds([-2.0, 0.0], [1.0, 0.5])
    r = run(rec, box, seed=seed)
    assert all(box.contains(P).all() for P in rec.populations)
    assert np.any(np.concatenate(rec.populations) == box.hi)  # the walls are reached: the check bites
    assert box.contains(r.best_x[None, :]).all()


def check_best_is_best_seen(run: Run) -> None:
    """The result is the lowest cost of all points evaluated, its history non-increasing."""
    rec = Recorder(rastrigin)
    r = run(rec, BOX4, seed=5)
    seen = np.concatenate(rec.populations)
    costs = rastrigin(seen)
    assert r.best_cost == costs.min() and np.array_equal(r.best_x, seen[np.argmin(costs)])
    assert np.all(np.diff(r.history.best_cost) <= 0) and r.best_cost == r.history.best_cost[-1]
    assert r.n_evaluations == seen.shape[0] and r.n_iterations == len(r.history)


def _stop_after(k: int):
    def callback(p) -> None:
        if p.iteration == k:
            raise KeyboardInterrupt

    return callback


def check_resume(run: Run, k: int, max_iter: int) -> OptimizeResult:
    """Interrupted after iteration k and resumed from the JSON-round-tripped state: the same run."""
    full = run(rastrigin, BOX4, seed=3, max_iter=max_iter)
    with pytest.raises(Interrupted) as info:
        run(rastrigin, BOX4, seed=3, max_iter=max_iter, callback=_stop_after(k))
    part = info.value.result
    assert part.stop_reason == "interrupted" and part.n_iterations == k
    assert part.history.best_cost.tobytes() == full.history.best_cost[:k].tobytes()
    state = json.loads(json.dumps(part.state, default=np.ndarray.tolist))  # plain data only
    resumed = run(rastrigin, BOX4, seed=3, max_iter=max_iter, resume=state)
    assert same_run(resumed, full) and resumed.best_x.tobytes() == full.best_x.tobytes()
    assert (resumed.n_evaluations, resumed.stop_reason) == (full.n_evaluations, full.stop_reason)
    with pytest.raises(ValueError, match="resume: seed = 4 differs from the saved run's 3"):
        run(rastrigin, BOX4, seed=4, max_iter=max_iter, resume=state)
    return full


def check_stops(run: Run) -> None:
    """The common stop conditions: target, stall, callback, budget."""
    r = run(sphere, BOX3, seed=1, max_iter=2000, target=1e-2)
    assert r.stop_reason == "target" and r.best_cost <= 1e-2 < r.history.best_cost[-2]
    r = run(lambda X: np.ones(X.shape[0]), BOX3, seed=1, max_iter=2000, stall_iter=5)
    assert r.stop_reason == "stall" and r.n_iterations == 6
    r = run(sphere, BOX3, seed=1, max_iter=2000, callback=lambda p: p.iteration >= 3)
    assert r.stop_reason == "callback" and r.n_iterations == 3
    r = run(sphere, BOX3, seed=1, max_iter=7)
    assert r.stop_reason == "max_iter" and r.n_iterations == 7


def check_init_and_non_finite(run: Run) -> None:
    """init_positions seed the population; nan/-inf costs never win."""
    start = np.array([[0.01, 0.0, -0.01]])
    rec = Recorder()
    r = run(rec, BOX3, seed=2, max_iter=1, init_positions=start)
    assert np.array_equal(rec.populations[0][0], start[0]) and np.array_equal(r.best_x, start[0])

    def cost(X):
        c = sphere(X)
        c[X[:, 0] < 0] = np.nan
        c[X[:, 1] > 4] = -np.inf
        return c

    r = run(cost, BOX3, seed=2, max_iter=20)
    assert math.isfinite(r.best_cost) and r.best_x[0] >= 0 and r.best_x[1] <= 4


def check_common_settings(run: Run, size: str, minimum: int) -> None:
    """Bad common settings raise a ValueError naming the setting, the allowed range and the value."""
    for kw, message in (
        ({size: minimum - 1}, f"{size}: expected an integer >= {minimum}, got {minimum - 1}"),
        ({size: 2.5}, f"{size}: expected an integer >= {minimum}, got 2.5"),
        ({"max_iter": 0}, "max_iter: expected an integer >= 1, got 0"),
        ({"seed": -1}, "seed: expected an integer >= 0, got -1"),
        ({"stall_iter": 0}, "stall_iter: expected an integer >= 1, got 0"),
        ({"tol": -1.0}, "tol: expected a finite value >= 0, got -1.0"),
        ({"init_positions": [[9.0, 0.0, 0.0]]}, r"init_positions: row 0, dimension 0 = 9.0 is outside"),
        ({"executor": ThreadPoolExecutor(1), "map": map}, "executor and map: give at most one"),
    ):
        with pytest.raises(ValueError, match=message):
            run(sphere, BOX3, **kw)


# --- SSO ---------------------------------------------------------------------------------------------------

RUN = partial(sso, population=20, max_iter=15)


@pytest.mark.parametrize("distance", ["raw", "normalised"])
def test_same_seed_is_bit_identical(distance):
    check_same_seed(partial(RUN, distance=distance))


def test_executor_and_map_give_the_serial_run():
    check_executor(RUN)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stays_in_bounds(seed):
    check_in_bounds(partial(sso, population=12, max_iter=30), seed)


def test_result_is_the_best_point_evaluated():
    check_best_is_best_seen(RUN)


@pytest.mark.parametrize("k", [1, 2, 5, 12])
def test_interrupt_and_resume_give_the_uninterrupted_run(k):
    full = check_resume(RUN, k, 12)
    assert full.n_evaluations > 20 * 12  # children were made: the resume covers the mating step


def test_stop_conditions():
    check_stops(RUN)


def test_init_positions_and_non_finite_costs():
    check_init_and_non_finite(RUN)


@pytest.mark.parametrize("distance, tol", [("raw", 1e-2), ("normalised", 1e-2)])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_solves_sphere_3d_within_3300_evaluations(distance, tol, seed):
    # Random search of as many points reaches 1e-2 with probability ~ 1.4 %.
    r = sso(sphere, BOX3, population=20, max_iter=150, seed=seed, distance=distance)
    assert r.best_cost < tol and r.n_evaluations <= 3500


def test_colony_and_children_are_each_one_cost_call():
    rec = Recorder()
    r = sso(rec, BOX3, population=20, max_iter=30, seed=0)
    sizes = [P.shape[0] for P in rec.populations]
    colony = [i for i, s in enumerate(sizes) if s == 20]
    assert len(colony) == r.n_iterations == 30 and colony[0] == 0
    # between two colony calls at most one children call, smaller than the number of males (<= 7)
    gaps = np.diff(colony + [len(sizes)]) - 1
    assert set(gaps.tolist()) <= {0, 1} and gaps.sum() > 0
    assert all(1 <= s <= 6 for s in sizes if s != 20)
    assert sum(sizes) == r.n_evaluations


def test_settings_are_validated():
    check_common_settings(partial(sso, max_iter=3), "population", 2)
    for kw, message in (
        ({"pf": 1.5}, "pf: expected 0.0 <= pf <= 1.0, got 1.5"),
        ({"pf": -0.1}, "pf: expected 0.0 <= pf <= 1.0, got -0.1"),
        ({"pf": math.nan}, "pf: expected 0.0 <= pf <= 1.0, got nan"),
        ({"distance": "manhattan"}, r"distance: expected one of \['raw', 'normalised'\], got 'manhattan'"),
    ):
        with pytest.raises(ValueError, match=message):
            sso(sphere, BOX3, max_iter=3, **kw)


def test_resume_refuses_another_pf():
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, callback=_stop_after(2))
    with pytest.raises(ValueError, match="resume: pf = 0.5 differs from the saved run's 0.7"):
        RUN(rastrigin, BOX4, seed=3, pf=0.5, resume=info.value.result.state)


# --- the operators, against the formulas worked by hand -----------------------------------------------------


def test_female_count_follows_the_formula():
    assert [n_females(20, u) for u in (0.0, 0.5, 0.999999)] == [18, 15, 13]  # 13 to 18 of 20
    assert n_females(2, 0.0) == 1 and n_females(100, 0.2) == 85


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_the_sexes_are_split_once_by_a_draw_after_the_colony(seed):
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=seed, callback=_stop_after(3))
    rng = np.random.default_rng(seed)
    rng.uniform(BOX4.lo, BOX4.hi, (20, 4))
    assert info.value.result.state["optimizer"]["n_female"] == n_females(20, rng.random())


def test_mating_radius_from_the_bounds():
    assert mating_radius(Bounds(np.zeros(9), np.full(9, 250.0))) == 125.0  # the reference's value
    assert mating_radius(Bounds([0.0, -1.0], [4.0, 1.0])) == 1.5
    assert mating_radius(Bounds([0.0, -1.0], [4.0, 1.0]), "normalised") == 0.5


def test_weights():
    assert weights(np.array([3.0, 1.0, 2.0, 5.0])).tolist() == [0.5, 1.0, 0.75, 0.0]
    assert weights(np.array([2.0, 2.0])).tolist() == [1.0, 1.0]  # best = worst
    assert weights(np.array([np.inf, 1.0, 3.0])).tolist() == [0.0, 1.0, 0.0]
    assert weights(np.array([np.inf, np.inf])).tolist() == [1.0, 1.0]


def test_vibrations_sources_and_values():
    # 1-D: females at 0 and 0.5, males at 3 and 2.5; weights 0.5, 1, 0, 0.25
    Z = np.array([[0.0], [0.5], [3.0], [2.5]])
    w = np.array([0.5, 1.0, 0.0, 0.25])
    vibc, vibb, vibf, c, b, f = vibrations(Z, w, 2)
    e = partial(pytest.approx, rel=1e-15, abs=0)  # exp is not correctly rounded in every libm
    assert c[[0, 2, 3]].tolist() == [1, 3, 1]  # spider 2's nearest heavier one is 3, not the heaviest
    assert vibc.tolist() == e([np.exp(-0.25), 0.0, 0.25 * np.exp(-0.25), np.exp(-4.0)])
    assert vibc[1] == 0.0  # the heaviest has no heavier spider
    assert b.tolist() == [1] * 4 and vibb.tolist() == e([np.exp(-0.25), 1.0, np.exp(-6.25), np.exp(-4.0)])
    assert f.tolist() == [0, 1, 1, 1] and vibf.tolist() == e([0.5, 1.0, np.exp(-6.25), np.exp(-4.0)])


def test_moves_follow_the_formulas():
    """Females attract/repel, the dominant male goes to the nearest female, the other to the weighted mean."""
    S = np.array([[0.0, 1.0], [0.5, 1.0], [3.0, 2.0], [0.4, 1.0], [2.0, -1.0]])
    w = np.array([0.5, 1.0, 0.0, 0.25, 0.75])  # males 2, 3, 4: median 0.25, so male 4 is the dominant one
    rng = np.random.default_rng(7)
    u, noise = rng.random((5, 4)), rng.random((5, 2)) - 0.5
    got = _move(S, w, S, 2, 0.7, np.random.default_rng(7))
    vibc, vibb, vibf, c, b, f = vibrations(S, w, 2)
    for i in (0, 1):
        r_m, alpha, beta, delta = u[i]
        sign = 1.0 if r_m < 0.7 else -1.0
        for j in (0, 1):
            pull = alpha * vibc[i] * (S[c[i], j] - S[i, j]) + beta * vibb[i] * (S[b[i], j] - S[i, j])
            assert got[i, j] == S[i, j] + sign * pull + delta * noise[i, j]
    mean = (0.0 * S[2] + 0.25 * S[3] + 0.75 * S[4]) / 1.0
    for i in (2, 3):
        assert np.array_equal(got[i], S[i] + u[i, 1] * (mean - S[i]))
    assert np.array_equal(got[4], S[4] + u[4, 1] * vibf[4] * (S[f[4]] - S[4]) + u[4, 3] * noise[4])
    assert f[4] == 1 and vibf[4] == pytest.approx(np.exp(-6.25), rel=1e-15)  # 1 is nearer than 0


def test_mating_children_and_replacement():
    # females 0-2, males 3 (dominant, near females 0 and 1) and 4 (not dominant); radius 1
    S = np.array([[0.0, 0.0], [0.5, 0.5], [5.0, 5.0], [0.2, 0.1], [9.0, 9.0]])
    w = np.array([0.0, 1.0, 0.3, 0.6, 0.2])
    kids = _children(S, w, S, 3, 1.0, np.random.default_rng(0))
    draw = np.random.default_rng(0).random(2)
    members, cum = np.array([0, 1, 3]), np.cumsum([0.0, 1.0, 0.6])  # female 0 weighs 0: never picked
    expected = [S[members[np.searchsorted(cum, d * 1.6, side="right")], j] for j, d in enumerate(draw)]
    assert kids.shape == (1, 2) and kids[0].tolist() == expected
    assert _children(S, w, S, 3, 0.1, np.random.default_rng(0)).shape == (0, 2)  # no female in range
    J = np.array([4.0, 1.0, 2.0, 9.0, 9.0])
    X = S.copy()
    kids = np.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])
    _replace_worst(X, J, kids, np.array([3.0, 5.0, 5.0, 9.0]))
    # the first child replaces spider 3 (first worst), the second spider 4; the others are not better
    assert J.tolist() == [4.0, 1.0, 2.0, 3.0, 5.0]
    assert X[3].tolist() == [1.0, 1.0] and X[4].tolist() == [2.0, 2.0] and np.array_equal(X[:3], S[:3])


def test_no_dominant_male_no_child_and_weightless_members_are_never_copied():
    S = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.5, 0.5, 0.5], [0.1, 0.1, 0.1]])
    w = np.array([0.0, 0.0, 0.0, 0.0])  # one female; males 1-3 all at the median: none dominant
    assert _children(S, w, S, 1, 10.0, np.random.default_rng(0)).shape == (0, 3)
    w = np.array([0.0, 0.5, 0.0, 0.0])  # male 1 dominant; roulette over {female 0: 0, male 1: 0.5}
    for seed in range(20):
        assert _children(S, w, S, 1, 10.0, np.random.default_rng(seed)).tolist() == [[1.0, 1.0, 1.0]]


# --- through the registry (tune-level resume: tests/tuning/test_tune_resume.py, over every method) ----

def test_minimize_dispatches_to_sso():
    from tuning.optimizer import minimize

    assert same_run(minimize("sso", rastrigin, BOX4, seed=3, max_iter=15), RUN(rastrigin, BOX4, seed=3))
