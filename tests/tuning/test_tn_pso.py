"""PSO: reproducibility, schedules, clamping, bounds handling, stop conditions, convergence."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from tuning.benchfuncs import rastrigin, sphere
from tuning.optimizer import Bounds
from tuning.pso import clip, coefficients, pso, reflect

BOX5 = Bounds(np.full(5, -5.0), np.full(5, 5.0))


class Recorder:
    """Population cost that keeps every population it was given."""

    def __init__(self, func=sphere):
        self.func = func
        self.populations: list[np.ndarray] = []

    def __call__(self, X):
        self.populations.append(np.array(X))
        return self.func(X)


def same_run(a, b):
    return (
        np.array_equal(a.best_x, b.best_x)
        and a.best_cost == b.best_cost
        and np.array_equal(a.history.best_cost, b.history.best_cost)
        and np.array_equal(a.history.mean_cost, b.history.mean_cost, equal_nan=True)
        and np.array_equal(a.history.best_x, b.history.best_x)
    )


@pytest.mark.parametrize("schedule", ["constriction", "spso2011", "linear", "constant"])
@pytest.mark.parametrize("topology", ["gbest", "ring"])
def test_same_seed_is_bit_identical_and_other_seed_differs(schedule, topology):
    kw = dict(n_particles=12, max_iter=60, schedule=schedule, topology=topology)
    a = pso(rastrigin, BOX5, seed=3, **kw)
    b = pso(rastrigin, BOX5, seed=3, **kw)
    c = pso(rastrigin, BOX5, seed=4, **kw)
    assert same_run(a, b)
    assert not np.array_equal(a.history.best_x, c.history.best_x)


@pytest.mark.parametrize("n_chunks", [1, 2, 5, 12])
def test_executor_and_map_give_the_same_run(n_chunks):
    kw = dict(n_particles=12, max_iter=40, seed=11)
    plain = pso(rastrigin, BOX5, **kw)
    with ThreadPoolExecutor(max_workers=2) as ex:
        threaded = pso(rastrigin, BOX5, executor=ex, n_chunks=n_chunks, **kw)
    mapped = pso(rastrigin, BOX5, map=map, n_chunks=n_chunks, **kw)
    assert same_run(plain, threaded)
    assert same_run(plain, mapped)


def test_executor_really_splits_the_population():
    rec = Recorder()
    with ThreadPoolExecutor(max_workers=2) as ex:
        pso(rec, BOX5, n_particles=10, max_iter=3, seed=0, executor=ex, n_chunks=3)
    assert sorted(p.shape[0] for p in rec.populations[:3]) == [3, 3, 4]
    assert len(rec.populations) == 9


def test_schedules_give_the_documented_values():
    assert coefficients("constriction", 5, 100) == (0.7298, 1.49618, 1.49618)
    w, c1, c2 = coefficients("spso2011", 5, 100)
    assert w == pytest.approx(0.7213475204444817) and w == 1 / (2 * math.log(2))
    assert c1 == c2 == pytest.approx(1.1931471805599454)
    assert coefficients("linear", 0, 100) == (0.9, 2.0, 2.0)
    assert coefficients("linear", 50, 100)[0] == pytest.approx(0.65)
    assert coefficients("linear", 100, 100)[0] == pytest.approx(0.4)
    assert coefficients("linear", 10, 20, w_max=0.8, w_min=0.2, c1=1.0, c2=1.5) == pytest.approx(
        (0.5, 1.0, 1.5)
    )
    assert coefficients("constant", 7, 9, w=0.5, c1=1.0, c2=2.0) == (0.5, 1.0, 2.0)
    ws = [coefficients("linear", k, 30)[0] for k in range(31)]
    assert all(a > b for a, b in zip(ws, ws[1:], strict=False))


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(schedule="constriction", w=0.5), "w"),
        (dict(schedule="spso2011", c1=1.0), "c1"),
        (dict(schedule="linear", w=0.5), "w"),
        (dict(schedule="constant", c2=-1.0), "c2"),
        (dict(schedule="nope"), "schedule"),
    ],
)
def test_schedule_options_are_validated(kw, field):
    with pytest.raises(ValueError, match=field):
        pso(sphere, BOX5, max_iter=3, **kw)


@pytest.mark.parametrize("boundary", ["reflect", "clip"])
@pytest.mark.parametrize("vmax_frac", [0.05, 0.3, 1.0])
def test_velocity_clamp_bounds_every_step(boundary, vmax_frac):
    rec = Recorder()
    b = Bounds([-1.0, 0.0, 10.0], [1.0, 4.0, 11.0])
    pso(rec, b, n_particles=8, max_iter=50, seed=2, vmax_frac=vmax_frac, boundary=boundary)
    vmax = vmax_frac * b.width
    for prev, cur in zip(rec.populations, rec.populations[1:], strict=False):
        # a reflection or a clip only shortens the step
        assert np.all(np.abs(cur - prev) <= vmax * (1 + 1e-12))
    steps = np.abs(np.diff(np.array(rec.populations), axis=0))
    assert steps.max() > 0.5 * vmax.min()  # the clamp is reached, so the check above bites


@given(
    x=arrays(np.float64, (6, 3), elements=st.floats(-1e6, 1e6)),
    v=arrays(np.float64, (6, 3), elements=st.floats(-1e6, 1e6)),
    lo=st.floats(-100, 100),
    width=st.floats(1e-3, 100),
)
def test_boundary_handlers_keep_points_inside(x, v, lo, width):
    lo_a, hi_a = np.full(3, lo), np.full(3, lo + width)
    for handler in (reflect, clip):
        X, V = x.copy(), v.copy()
        handler(X, V, lo_a, hi_a)
        assert np.all((X >= lo_a) & (X <= hi_a))
        inside = (x >= lo_a) & (x <= hi_a)
        assert np.array_equal(X[inside], x[inside]) and np.array_equal(V[inside], v[inside])
        if handler is clip:
            assert np.all(V[~inside] == 0.0)


def test_reflect_mirrors_a_small_overshoot_and_reverses_velocity():
    X = np.array([[1.25, -1.5]])
    V = np.array([[0.5, -0.75]])
    reflect(X, V, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    assert X.tolist() == [[0.75, -0.5]] and V.tolist() == [[-0.5, 0.75]]
    X = np.array([[3.5]])  # crossed twice: keeps its direction
    V = np.array([[4.0]])
    reflect(X, V, np.array([-1.0]), np.array([1.0]))
    assert X.tolist() == [[-0.5]] and V.tolist() == [[4.0]]


@given(seed=st.integers(0, 2**32 - 1), boundary=st.sampled_from(["reflect", "clip"]))
def test_whole_run_stays_in_bounds(seed, boundary):
    rec = Recorder(lambda X: -np.sum(X, axis=1))  # drives the swarm into the upper walls
    b = Bounds([-2.0, 0.0], [1.0, 0.5])
    r = pso(rec, b, n_particles=5, max_iter=8, seed=seed, boundary=boundary, vmax_frac=None)
    assert all(b.contains(P).all() for P in rec.populations)
    assert b.contains(r.best_x[None, :]).all()


def test_converges_on_sphere_5d():
    r = pso(sphere, Bounds(np.full(5, -100.0), np.full(5, 100.0)), n_particles=20, max_iter=300, seed=0)
    assert r.best_cost < 1e-6
    assert np.all(np.diff(r.history.best_cost) <= 0)
    assert r.n_evaluations == 20 * 300 and r.n_iterations == 300 and len(r.history) == 300


def test_stops_on_target():
    r = pso(sphere, BOX5, n_particles=20, max_iter=1000, seed=0, target=1e-3)
    assert r.stop_reason == "target" and r.best_cost <= 1e-3 and r.n_iterations < 1000
    assert r.history.best_cost[-2] > 1e-3  # stopped at the first iteration that reached it


def test_stops_on_stall():
    flat = lambda X: np.ones(X.shape[0])  # noqa: E731 - nothing can ever improve
    r = pso(flat, BOX5, n_particles=6, max_iter=1000, seed=0, stall_iter=7)
    assert r.stop_reason == "stall" and r.n_iterations == 8
    r = pso(sphere, BOX5, n_particles=20, max_iter=5000, seed=0, stall_iter=20, tol=1e-3)
    assert r.stop_reason == "stall" and r.n_iterations < 5000
    h = r.history.best_cost
    assert h[-21] - h[-1] <= 1e-3


def test_stops_on_budget_and_on_callback():
    r = pso(sphere, BOX5, n_particles=4, max_iter=17, seed=0)
    assert r.stop_reason == "max_iter" and r.n_iterations == 17 and r.n_evaluations == 68
    seen = []

    def cb(p):
        seen.append((p.iteration, p.best_cost, p.n_evaluations))
        return p.iteration == 5

    r = pso(sphere, BOX5, n_particles=4, max_iter=17, seed=0, callback=cb)
    assert r.stop_reason == "callback" and r.n_iterations == 5
    assert [s[0] for s in seen] == [1, 2, 3, 4, 5] and seen[-1][2] == 20
    assert [s[1] for s in seen] == r.history.best_cost.tolist()


def test_init_positions_seed_the_swarm():
    start = np.array([[0.1, -0.2, 0.3, 0.0, 0.0]])
    rec = Recorder()
    r = pso(rec, BOX5, n_particles=6, max_iter=1, seed=0, init_positions=start)
    assert np.array_equal(rec.populations[0][0], start[0])
    assert np.array_equal(r.best_x, start[0])  # by far the best of the random swarm
    with pytest.raises(ValueError, match="init_positions.*outside"):
        pso(sphere, BOX5, max_iter=2, init_positions=[[9.0, 0, 0, 0, 0]])
    with pytest.raises(ValueError, match="at most n_particles"):
        pso(sphere, BOX5, n_particles=2, max_iter=2, init_positions=np.zeros((3, 5)))


def test_non_finite_costs_never_win():
    def cost(X):
        c = sphere(X)
        c[X[:, 0] > 0] = np.nan  # half the box "diverges"
        c[X[:, 1] > 4] = -np.inf
        return c

    r = pso(cost, BOX5, n_particles=10, max_iter=30, seed=1)
    assert math.isfinite(r.best_cost) and r.best_x[0] <= 0 and r.best_x[1] <= 4


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(n_particles=1), "n_particles"),
        (dict(max_iter=0), "max_iter"),
        (dict(topology="star"), "topology"),
        (dict(boundary="wrap"), "boundary"),
        (dict(vmax_frac=0.0), "vmax_frac"),
        (dict(vmax_frac=1.5), "vmax_frac"),
        (dict(topology="ring", ring_k=3, n_particles=6), "ring_k"),
        (dict(seed=-1), "seed"),
        (dict(stall_iter=0), "stall_iter"),
        (dict(tol=-1.0), "tol"),
        (dict(executor=ThreadPoolExecutor(1), map=map), "executor and map"),
    ],
)
def test_bad_options_raise(kw, field):
    with pytest.raises(ValueError, match=field):
        pso(sphere, BOX5, **{"max_iter": 3, **kw})


def test_cost_returning_wrong_shape_raises():
    with pytest.raises(ValueError, match="cost: returned 1 values"):
        pso(lambda X: np.zeros(1), BOX5, n_particles=4, max_iter=2)
