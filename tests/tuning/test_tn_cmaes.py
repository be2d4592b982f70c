"""CMA-ES: the strategy parameters, the mirror and the update against the formulas, convergence to tight
tolerances, and the interface checks every population optimiser passes (tests/tuning/test_tn_sso.py)."""

from __future__ import annotations

import math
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

from tuning.benchfuncs import FUNCTIONS, rastrigin, rosenbrock, sphere
from tuning.cmaes import (
    Distribution,
    cmaes,
    default_population,
    inject,
    mirror,
    nearest_image,
    parameters,
    update,
)
from tuning.optimizer import Bounds, Interrupted, minimize

RUN = partial(cmaes, population=8, max_iter=15)


# --- the interface checks ----------------------------------------------------------------------------------


def test_same_seed_is_bit_identical():
    check_same_seed(RUN)


def test_executor_and_map_give_the_serial_run():
    check_executor(RUN)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stays_in_bounds_and_reaches_the_corner(seed):
    # unfolded, 200 generations approach the corner optimum to the last ulp, so the walls are hit exactly
    check_in_bounds(partial(cmaes, max_iter=200, lamarckian=False), seed)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_repaired_distribution_closes_on_the_corner_from_inside(seed):
    """Lamarckian repair: every point in the box, the corner optimum approached from inside, to 1 % of the
    box in 200 generations (the unrepaired distribution drifts beyond the walls and folds onto them
    exactly, test_stays_in_bounds_and_reaches_the_corner)."""
    rec = Recorder(lambda X: -np.sum(X, axis=1))
    box = Bounds([-2.0, 0.0], [1.0, 0.5])
    r = cmaes(rec, box, max_iter=200, seed=seed, lamarckian=True)
    assert all(box.contains(P).all() for P in rec.populations)
    assert np.all(box.hi - r.best_x <= 1e-2 * box.width)
    assert np.all(box.hi - r.best_x > 0)  # from inside: the walls themselves are not reached


def test_the_repaired_mean_is_a_convex_combination_of_evaluated_points():
    """With the folded steps, the new mean is the weighted mean of the mu best folded points: in the box."""
    rng = np.random.default_rng(8)
    par = parameters(3, 10, active=True)
    dist = Distribution.start(np.array([0.95, 0.02, 0.5]), 0.4)
    U = mirror(dist.m + dist.sigma * rng.standard_normal((10, 3)))
    costs = rng.uniform(size=10)
    new = update(dist, (U - dist.m) / dist.sigma, costs, par)
    best = np.argsort(costs, kind="stable")[: par.mu]
    assert np.allclose(new.m, par.weights @ U[best], rtol=0, atol=1e-15)
    assert np.all((new.m >= 0) & (new.m <= 1))


def test_result_is_the_best_point_evaluated():
    check_best_is_best_seen(RUN)


@pytest.mark.parametrize("k", [1, 2, 5, 12])
def test_interrupt_and_resume_give_the_uninterrupted_run(k):
    check_resume(RUN, k, 12)


def test_resume_with_starting_points_and_an_executor():
    kw = dict(seed=7, max_iter=20, init_positions=[[1.0, -2.0, 0.5, 0.0], [4.0, 4.0, -4.0, 3.0]])
    full = RUN(rastrigin, BOX4, **kw)
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, callback=_stop_after(6), **kw)
    resumed = RUN(rastrigin, BOX4, resume=info.value.result.state, map=map, n_chunks=3, **kw)
    assert same_run(resumed, full) and resumed.n_evaluations == full.n_evaluations == 160


def test_stop_conditions():
    check_stops(RUN)


def test_init_positions_and_non_finite_costs():
    check_init_and_non_finite(RUN)


def test_settings_are_validated():
    check_common_settings(partial(cmaes, max_iter=3), "population", 2)
    for value in (0.0, -0.1, 1.5, math.nan, math.inf):
        with pytest.raises(ValueError, match=rf"sigma0: expected 0.0 < sigma0 <= 1.0, got {value}"):
            cmaes(sphere, BOX3, max_iter=3, sigma0=value)
    with pytest.raises(ValueError, match="init_positions: 10 rows for a population of 9; at most population"):
        cmaes(sphere, BOX3, population=9, init_positions=np.zeros((10, 3)))
    for flag in ("active", "surrogate", "lamarckian"):
        with pytest.raises(ValueError, match=f"{flag}: expected True or False, got 1"):
            cmaes(sphere, BOX3, max_iter=3, **{flag: 1})


def test_resume_refuses_another_sigma0_or_population():
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, callback=_stop_after(2))
    state = info.value.result.state
    with pytest.raises(ValueError, match="resume: sigma0 = 0.2 differs from the saved run's 0.1666"):
        RUN(rastrigin, BOX4, seed=3, sigma0=0.2, resume=state)
    with pytest.raises(ValueError, match="resume: active = .* differs from the saved run's True"):
        RUN(rastrigin, BOX4, seed=3, active=False, resume=state)
    with pytest.raises(ValueError, match="resume: population = 9 differs from the saved run's 8"):
        RUN(rastrigin, BOX4, seed=3, population=9, resume=state)


def test_a_positive_weights_run_resumes_as_a_checkpoint_of_that_default_did():
    """active=False is not named in the options (the module's first default): such a checkpoint, older or
    new, resumes to the uninterrupted run."""
    whole = RUN(rastrigin, BOX4, seed=3, active=False, sigma0=0.3)
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, active=False, sigma0=0.3, callback=_stop_after(4))
    assert "active" not in info.value.result.state["options"]
    again = RUN(rastrigin, BOX4, seed=3, active=False, sigma0=0.3, resume=info.value.result.state)
    assert same_run(again, whole)


def test_an_unfolded_checkpoint_resumes_only_unfolded():
    """A checkpoint of a run without the repair (lamarckian=False, or before the option) is refused under
    the default, naming the switch, and resumes to the uninterrupted run with lamarckian=False."""
    whole = RUN(rastrigin, BOX4, seed=3, lamarckian=False)
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, lamarckian=False, callback=_stop_after(4))
    state = info.value.result.state
    assert "lamarckian" not in state["options"]
    with pytest.raises(ValueError, match=r"resume: lamarckian = True differs from the saved run's '\(not"):
        RUN(rastrigin, BOX4, seed=3, resume=state)
    assert same_run(RUN(rastrigin, BOX4, seed=3, lamarckian=False, resume=state), whole)


def test_one_cost_call_of_lambda_rows_per_generation_default_lambda():
    rec = Recorder()
    r = cmaes(rec, BOX3, max_iter=9, seed=0)
    assert [P.shape for P in rec.populations] == [(7, 3)] * 9 and r.n_evaluations == 63  # 4 + floor(3 ln 3)
    assert r.method == "cmaes" and r.options["population"] == 7 and r.options["sigma0"] == 1 / 6
    assert r.options["active"] is True


def test_minimize_dispatches_to_cmaes():
    assert same_run(minimize("cmaes", rastrigin, BOX4, population=8, seed=3, max_iter=15),
                    RUN(rastrigin, BOX4, seed=3))


# --- convergence -------------------------------------------------------------------------------------------


def shifted(name: str, dim: int, shift: float):
    """Benchmark function ``name`` with its minimiser moved by ``shift`` times the box width, same box."""
    f = FUNCTIONS[name]
    offset = shift * (f.hi - f.lo)
    return (lambda X: f(X - offset)), f.bounds(dim), f.minimiser(dim) + offset


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    "name, dim, shift, max_iter, tol",
    [
        ("sphere", 10, 0.17, 500, 1e-12),  # off centre: the start at the box centre is no help
        ("sphere", 2, -0.43, 300, 1e-12),  # near a wall: the mirror must not get in the way
        # the curved valley needs the covariance to turn; from 4 dimensions on Rosenbrock also has a local
        # minimum near (-1, 1, ..., 1) that CMA-ES finds in some runs (about 1 in 4 in 6 dimensions)
        ("rosenbrock", 3, 0.05, 800, 1e-12),
        ("rosenbrock", 4, 0.0, 800, 1e-12),
    ],
)
def test_converges_to_tight_tolerances(name, dim, shift, max_iter, tol, seed):
    f, box, x_min = shifted(name, dim, shift)
    r = cmaes(f, box, max_iter=max_iter, seed=seed)
    assert r.best_cost < tol and np.max(np.abs(r.best_x - x_min)) < 1e-5


@pytest.mark.parametrize("seed", [0, 1])
def test_learns_a_rotated_ill_conditioned_ellipsoid(seed):
    # condition number 1e6 in a random rotation: isotropic search (sigma alone) would stall far above 1e-10
    dim = 5
    Q, _ = np.linalg.qr(np.random.default_rng(100 + seed).standard_normal((dim, dim)))
    scale = 10.0 ** (3.0 * np.arange(dim) / (dim - 1))

    def ellipsoid(X):
        return np.sum(((X - 0.3) @ Q * scale) ** 2, axis=1)

    r = cmaes(ellipsoid, [(-1.0, 1.0)] * dim, max_iter=700, seed=seed)
    assert r.best_cost < 1e-10
    with pytest.raises(Interrupted) as info:
        cmaes(ellipsoid, [(-1.0, 1.0)] * dim, max_iter=700, seed=seed, callback=_stop_after(300))
    C = np.array(info.value.result.state["optimizer"]["C"])
    eig = np.linalg.eigvalsh(C)
    assert 1e4 < eig.max() / eig.min() < 1e8  # the covariance learned the 1e6 conditioning (while converging)


def test_the_starting_gains_seed_the_mean():
    start = np.array([[4.0, -4.0, 3.0]])
    rec = Recorder()
    with pytest.raises(Interrupted) as info:
        cmaes(rec, BOX3, population=40, max_iter=5, seed=1, init_positions=start, callback=_stop_after(1))
    first = rec.populations[0]
    assert np.array_equal(first[0], start[0])
    # the samples of generation 1 spread around the start with sigma0 * width = 3 (mirrored at the walls)
    assert np.abs(np.median(first[1:], axis=0) - start[0]).max() < 2.0
    state = info.value.result.state["optimizer"]
    assert state["sigma"] != 0.3 and state["g"] == 1  # generation 1 was used for an update


# --- the operators, against the formulas ------------------------------------------------------------------


def test_default_population_and_parameters():
    assert [default_population(n) for n in (1, 2, 3, 6, 10, 30)] == [4, 6, 7, 9, 10, 14]
    p = parameters(10, 10)
    assert p.mu == 5 and p.weights.size == 5 and p.weights.sum() == pytest.approx(1.0, abs=1e-15)
    assert np.all(np.diff(p.weights) < 0)
    assert p.weights[0] == pytest.approx(0.456, abs=1e-3) and p.mu_eff == pytest.approx(3.167, abs=1e-3)
    assert p.c_sigma == pytest.approx((p.mu_eff + 2) / (10 + p.mu_eff + 5))
    assert p.c_1 == pytest.approx(2 / (11.3**2 + p.mu_eff))
    assert p.chi_n == pytest.approx(math.sqrt(10) * (1 - 1 / 40 + 1 / 2100))
    for n, lam in ((1, 2), (2, 6), (6, 30), (6, 200), (50, 14)):
        p = parameters(n, lam)
        assert p.mu == lam // 2 and 0 < p.c_1 and 0 < p.c_mu and p.c_1 + p.c_mu <= 1
        assert 0 < p.c_sigma < 1 and 0 < p.c_c <= 1 and p.d_sigma >= 1


def test_mirror_folds_into_the_unit_interval():
    U = np.array([0.0, 0.3, 1.0, -0.25, 1.25, 2.5, -1.75, 3.0, 101.9])
    assert mirror(U).tolist() == pytest.approx([0.0, 0.3, 1.0, 0.25, 0.75, 0.5, 0.25, 1.0, 0.1], abs=1e-12)
    inside = np.random.default_rng(0).random(100)
    assert np.array_equal(mirror(inside), inside)  # the identity inside, bit for bit


def test_inject_clips_the_step_in_mahalanobis_norm():
    B, D = np.eye(2), np.array([1.0, 4.0])
    limit = math.sqrt(2) + 1.0  # sqrt(n) + 2 n / (n + 2)
    Y = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0], [0.0, 8.0], [0.0, 40.0]])
    got = inject(Y, D, B)
    assert got[:2].tolist() == Y[:2].tolist() and got[3].tolist() == Y[3].tolist()  # within the limit
    assert got[2] == pytest.approx([limit, 0.0]) and got[4] == pytest.approx([0.0, 4.0 * limit])


def test_update_follows_the_formulas():
    """The update of the module docstring, written out once more by loops over the samples."""
    rng = np.random.default_rng(4)
    n, lam = 3, 8
    A = rng.standard_normal((n, n))
    dist = Distribution(rng.random(n), 0.2, A @ A.T + np.eye(n), rng.standard_normal(n) * 0.3,
                        rng.standard_normal(n) * 0.1, 4)
    Y = rng.standard_normal((lam, n))
    costs = rng.random(lam)
    costs[2] = np.inf
    p = parameters(n, lam)
    got = update(dist, Y, costs, p)

    order = sorted(range(lam), key=lambda k: costs[k])[: p.mu]
    yw = sum(p.weights[i] * Y[k] for i, k in enumerate(order))
    d2, B = np.linalg.eigh(dist.C)
    c_inv_sqrt = B @ np.diag(d2**-0.5) @ B.T
    cs, cc = p.c_sigma, p.c_c
    ps = (1 - cs) * dist.p_sigma + math.sqrt(cs * (2 - cs) * p.mu_eff) * c_inv_sqrt @ yw
    h = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * 5)) < (1.4 + 2 / (n + 1)) * p.chi_n
    pc = (1 - cc) * dist.p_c + h * math.sqrt(cc * (2 - cc) * p.mu_eff) * yw
    C = (1 - p.c_1 - p.c_mu + (1 - h) * p.c_1 * cc * (2 - cc)) * dist.C + p.c_1 * np.outer(pc, pc)
    for i, k in enumerate(order):
        C = C + p.c_mu * p.weights[i] * np.outer(Y[k], Y[k])
    sigma = 0.2 * math.exp(cs / p.d_sigma * (np.linalg.norm(ps) / p.chi_n - 1))

    np.testing.assert_allclose(got.m, dist.m + 0.2 * yw, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(got.p_sigma, ps, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got.p_c, pc, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(got.C, C, rtol=1e-12, atol=1e-14)
    assert np.array_equal(got.C, got.C.T) and got.g == 5
    assert got.sigma == pytest.approx(sigma, rel=1e-12)


def test_active_weights_follow_the_tutorial():
    """Eqs. 49-53 of Hansen's tutorial: w'_i = ln((lambda + 1) / 2) - ln i; the negative ones scaled to sum
    to -min(alpha_mu, alpha_mu_eff, alpha_posdef)."""
    n, lam = 6, 30
    p, pa = parameters(n, lam), parameters(n, lam, active=True)
    assert p.neg_weights.size == 0 and np.array_equal(pa.weights, p.weights) and pa.c_mu == p.c_mu
    raw = [math.log((lam + 1) / 2) - math.log(i) for i in range(1, lam + 1)]
    neg = raw[lam // 2:]
    mu_eff_neg = sum(neg) ** 2 / sum(w * w for w in neg)
    alpha = min(1 + p.c_1 / p.c_mu, 1 + 2 * mu_eff_neg / (p.mu_eff + 2), (1 - p.c_1 - p.c_mu) / (n * p.c_mu))
    np.testing.assert_allclose(pa.neg_weights, [alpha * w / sum(abs(v) for v in neg) for w in neg],
                               rtol=1e-13)
    assert np.all(np.diff(pa.neg_weights) < 0)  # the worst sample weighs most


def test_active_update_follows_the_formulas():
    """The active covariance update, written out by loops: the worst steps rescaled to n / |C^-1/2 y|^2."""
    rng = np.random.default_rng(7)
    n, lam = 3, 8
    A = rng.standard_normal((n, n))
    dist = Distribution(rng.random(n), 0.2, A @ A.T + np.eye(n), np.zeros(n), np.zeros(n), 4)
    Y = rng.standard_normal((lam, n))
    costs = rng.random(lam)
    p, pa = parameters(n, lam), parameters(n, lam, active=True)
    plain, got = update(dist, Y, costs, p), update(dist, Y, costs, pa)
    order = sorted(range(lam), key=lambda k: costs[k])
    d2, B = np.linalg.eigh(dist.C)
    c_inv_sqrt = B @ np.diag(d2**-0.5) @ B.T
    C = plain.C - p.c_mu * sum(pa.neg_weights) * dist.C
    for i, k in enumerate(order[p.mu:]):
        C = C + p.c_mu * pa.neg_weights[i] * n / np.sum((c_inv_sqrt @ Y[k]) ** 2) * np.outer(Y[k], Y[k])
    np.testing.assert_allclose(got.C, C, rtol=1e-12, atol=1e-14)
    assert np.array_equal(got.m, plain.m) and got.sigma == plain.sigma  # the mean and CSA are unchanged
    assert np.all(np.linalg.eigvalsh(got.C) > 0)


def test_active_cma_learns_an_ill_conditioned_ellipsoid_faster():
    def ellipsoid(X):
        return np.sum(10.0 ** (6 * np.arange(X.shape[1]) / (X.shape[1] - 1)) * X * X, axis=1)

    box = [(-3.0, 3.0)] * 8
    plain = [cmaes(ellipsoid, box, max_iter=120, seed=s, active=False).best_cost for s in range(5)]
    active = [cmaes(ellipsoid, box, max_iter=120, seed=s).best_cost for s in range(5)]
    assert np.median(active) < 0.5 * np.median(plain)
    with pytest.raises(ValueError, match="active"):
        cmaes(ellipsoid, box, max_iter=2, active="yes")


def test_step_size_grows_on_a_slope_and_shrinks_at_the_optimum():
    p = parameters(4, 8)
    rng = np.random.default_rng(0)
    slope = Distribution.start(np.zeros(4), 0.1)
    flat_bottom = Distribution.start(np.zeros(4), 0.1)
    for _ in range(10):
        Y = rng.standard_normal((8, 4))
        slope = update(slope, Y, Y[:, 0] * slope.sigma + slope.m[0], p)  # linear cost: keep going
        Y = rng.standard_normal((8, 4))
        X = flat_bottom.m + flat_bottom.sigma * Y
        flat_bottom = update(flat_bottom, Y, np.sum(X * X, axis=1), p)  # sphere, started at its minimum
    assert slope.sigma > 0.3 and flat_bottom.sigma < 0.1


def test_the_state_is_plain_data_and_refuses_a_bad_one():
    with pytest.raises(Interrupted) as info:
        RUN(rastrigin, BOX4, seed=3, callback=_stop_after(3))
    state = info.value.result.state
    saved = state["optimizer"]
    assert set(saved) == {"m", "sigma", "C", "p_sigma", "p_c", "g", "rng"}
    assert all(saved[k].dtype == np.float64 for k in ("m", "C", "p_sigma", "p_c"))
    bad = {**state, "optimizer": {**saved, "C": np.eye(3)}}
    with pytest.raises(ValueError, match=r"resume: the saved C has shape \(3, 3\); expected \(4, 4\)"):
        RUN(rastrigin, BOX4, seed=3, resume=bad)
    bad = {**state, "optimizer": {**saved, "sigma": 0.0}}
    with pytest.raises(ValueError, match="resume: the saved sigma = 0.0"):
        RUN(rastrigin, BOX4, seed=3, resume=bad)


def test_huge_steps_stay_in_the_box():
    # sigma0 = 1 on a cost that favours the walls: the mirror folds far samples back in (unfolded update)
    rec = Recorder(lambda X: -np.abs(X[:, 0]) + rosenbrock(np.column_stack([X[:, 1], X[:, 2]])))
    box = Bounds([-1.0, -2.0, -2.0], [3.0, 2.0, 2.0])
    r = cmaes(rec, box, sigma0=1.0, max_iter=300, seed=0, lamarckian=False)
    assert all(box.contains(P).all() for P in rec.populations)
    assert r.best_x[0] == pytest.approx(3.0, abs=1e-9) and r.best_x[1:] == pytest.approx([1.0, 1.0], abs=1e-6)


def test_the_repair_is_slow_beside_a_wall_optimum():
    """The price of the Lamarckian repair (the default): on the same cost its folded steps shrink sigma at
    the wall, and after 300 generations it is still short of the optimum the unfolded update has found to
    rounding; it gets there later. How much later depends on the rounding of the linear algebra along the
    way (1000 generations with the packages of the earlier CI runs, about 2000 with numpy 2.4.6 and scipy
    1.17.1), so it is given 3000. 1000 unfolded generations run to the end: the step size's log change is
    bounded (the covariance, ill-conditioned by then, once overflowed exp())."""
    box = Bounds([-1.0, -2.0, -2.0], [3.0, 2.0, 2.0])

    def cost(X):
        return -np.abs(X[:, 0]) + rosenbrock(np.column_stack([X[:, 1], X[:, 2]]))

    repaired = cmaes(cost, box, sigma0=1.0, max_iter=300, seed=0)
    unfolded = cmaes(cost, box, sigma0=1.0, max_iter=300, seed=0, lamarckian=False)
    assert unfolded.best_cost == pytest.approx(-3.0, abs=1e-9) and repaired.best_cost > -3.0 + 0.1
    assert cmaes(cost, box, sigma0=1.0, max_iter=3000, seed=0).best_cost < -3.0 + 1e-3
    assert cmaes(cost, box, sigma0=1.0, max_iter=1000, seed=0, lamarckian=False).n_iterations == 1000


def test_nearest_image_folds_onto_the_point_and_is_nearest_the_mean():
    rng = np.random.default_rng(9)
    u = rng.uniform(0.0, 1.0, (200, 3))
    m = rng.uniform(-4.0, 5.0, (200, 3))
    img = nearest_image(u, m)
    assert np.allclose(mirror(img), u, rtol=0, atol=1e-12)
    for k in range(-4, 6):  # no other image of u is nearer the mean
        for other in (u + 2 * k, 2 * k - u):
            assert np.all(np.abs(img - m) <= np.abs(other - m) + 1e-12)
    assert np.array_equal(nearest_image(u, u), u)  # a mean inside: the point itself


def test_the_update_is_pycmas_given_its_step_size_constants():
    """pycma (Hansen's reference implementation) as the oracle: fed pycma's own samples and costs for 12
    generations, our update keeps pycma's mean (to rounding), step size (0.1 %) and covariance (1 %),
    once our CSA takes pycma's c_sigma and d_sigma (its later revision of the tutorial's; ours are the
    tutorial's). The optimiser benchmark's CMA-ES peers run pycma; this says their lead over ours at
    equal budgets is not in the update."""
    import dataclasses

    cma = pytest.importorskip("cma")  # in the test extra
    n, lam = 6, 12
    rs = np.random.RandomState(5)
    es = cma.CMAEvolutionStrategy(np.full(n, 0.5), 0.05, {"popsize": lam, "verbose": -9, "seed": np.nan,
                                                          "randn": rs.randn})
    es.adapt_sigma.initialize(es)
    par = dataclasses.replace(parameters(n, lam, active=True), c_sigma=es.adapt_sigma.cs,
                              d_sigma=es.adapt_sigma.damps)
    ours = Distribution.start(np.full(n, 0.5), 0.05)
    for _ in range(12):
        U = np.array(es.ask())
        costs = FUNCTIONS["rosenbrock"].func(4.0 * U - 2.0)
        es.tell(list(U), list(costs))
        ours = update(ours, (U - ours.m) / ours.sigma, costs, par)
        cov_pycma = es.sigma**2 * np.asarray(es.sm.C)
        assert np.allclose(ours.m, es.mean, rtol=0, atol=1e-12)
        assert ours.sigma == pytest.approx(es.sigma, rel=1e-3)
        assert np.max(np.abs(ours.sigma**2 * ours.C - cov_pycma)) <= 1e-2 * np.max(np.abs(cov_pycma))
