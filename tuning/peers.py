"""Optimiser peers behind one budgeted adapter, for the side-by-side benchmark (bench_optimizer_peers.py).

Every optimiser, ours and the peers', is run by :func:`run_optimizer` on the same footing:

- **One budget, counted the same way.** The population cost is wrapped in a :class:`BudgetedCost` that
  counts every row it evaluates and evaluates no row past the budget: a batch that would cross it is cut at
  the budget (the rows kept are evaluated and recorded), then :class:`BudgetExhausted` ends the run. So
  every run spends exactly ``budget`` evaluations, whatever the optimiser's own iteration accounting (the GA
  does not re-evaluate its elites, scipy's DE evaluates ``popsize * dim`` rows per generation, nevergrad
  and optuna ask one point at a time).
- **One record.** The wrapper keeps the best cost seen after each evaluation (:attr:`BudgetedCost.trace`),
  from which the final cost, the evaluations needed to reach a target and the best point are read; what an
  optimiser reports about itself is not used.
- **Batched where the peer allows.** Our optimisers, pyswarms and scipy's DE (``vectorized=True``) hand a
  whole population to the cost; nevergrad is driven by ask/tell with ``num_workers = population`` and the
  asked points are evaluated as one batch before they are told; optuna asks ``population`` trials, the
  batch is evaluated, then they are told (its CMA-ES sampler with ``popsize = population``, so one batch is
  one CMA generation).
- **Same search space.** Our optimisers work on the bounds directly (they scale by the box width per
  dimension). The peers search the unit cube ``[0, 1]^dim``, mapped linearly onto the box, so no peer is
  handicapped by gains whose ranges differ by orders of magnitude (kd up to 50, ki up to 20000).

Seeds. Each peer is seeded from the run's seed through its own mechanism: nevergrad's parametrization
``random_state``, optuna's sampler ``seed``, scipy's ``rng``; pyswarms draws from numpy's legacy global
generator, which is seeded for the run and restored afterwards. Same seed, same run.

The peer packages are optional (the ``bench`` extra): they are imported only when their adapter runs, and
:func:`available` tells which ones are installed. The table :data:`OPTIMIZERS` is the one list of what
can be run; the benchmark and its tests derive from it.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from tuning.optimizer import Bounds, CostFunction, check_int, minimize

__all__ = [
    "BudgetExhausted",
    "BudgetedCost",
    "OptimizerSpec",
    "OPTIMIZERS",
    "RunRecord",
    "available",
    "evaluations_to_reach",
    "run_optimizer",
]


class BudgetExhausted(Exception):
    """Raised by :class:`BudgetedCost` when the evaluation budget is spent (ends the optimiser's run)."""


class BudgetedCost:
    """A population cost that counts its evaluations, stops at a budget and records the best so far.

    Parameters
    ----------
    cost : CostFunction
        The population cost ``cost(X (n, dim)) -> (n,)`` in the real (bounded) space.
    budget : int
        The number of single-point evaluations allowed (>= 1).
    dim : int
        Number of columns of the points.

    Attributes
    ----------
    n_evaluations : int
        Rows evaluated so far (never more than ``budget``).
    n_calls : int
        Calls of ``cost`` (batches) so far.
    best_cost : float
        Lowest cost seen (``inf`` before any finite cost).
    best_x : ndarray, shape (dim,)
        Its point (nan before any finite cost).
    """

    def __init__(self, cost: CostFunction, budget: int, dim: int) -> None:
        self.cost = cost
        self.budget = check_int("budget", budget, 1)
        self.dim = check_int("dim", dim, 1)
        self.n_evaluations = 0
        self.n_calls = 0
        self.best_cost = math.inf
        self.best_x = np.full(self.dim, np.nan)
        self._trace = np.full(self.budget, np.inf)

    @property
    def exhausted(self) -> bool:
        """True once ``budget`` rows have been evaluated."""
        return self.n_evaluations >= self.budget

    @property
    def trace(self) -> np.ndarray:
        """Best cost after each evaluation so far, shape ``(n_evaluations,)``, non-increasing."""
        return self._trace[: self.n_evaluations].copy()

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """Costs of the rows of ``X``; raises :class:`BudgetExhausted` when the batch reaches past the budget.

        The rows up to the budget are evaluated and recorded before the exception, so the last, cut
        batch still counts.
        """
        X = np.ascontiguousarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"population: expected shape (n, {self.dim}), got {X.shape}")
        left = self.budget - self.n_evaluations
        if left <= 0:
            raise BudgetExhausted(f"budget of {self.budget} evaluations spent")
        take = X[:left]
        costs = np.asarray(self.cost(take), dtype=np.float64).reshape(-1)
        if costs.size != take.shape[0]:
            raise ValueError(f"cost: returned {costs.size} values for a population of {take.shape[0]}")
        costs = np.where(np.isfinite(costs), costs, np.inf)
        start = self.n_evaluations
        best = np.minimum.accumulate(np.concatenate([[self.best_cost], costs]))[1:]
        self._trace[start : start + costs.size] = best
        i = int(np.argmin(costs))
        if costs[i] < self.best_cost:
            self.best_cost = float(costs[i])
            self.best_x = take[i].copy()
        self.n_evaluations += costs.size
        self.n_calls += 1
        if X.shape[0] > left:
            raise BudgetExhausted(f"budget of {self.budget} evaluations spent inside a batch")
        return costs


@dataclass
class RunRecord:
    """One optimiser run under a budget.

    Attributes
    ----------
    optimizer : str
        Key of :data:`OPTIMIZERS`.
    seed : int
        The run's seed.
    budget : int
        Evaluations allowed.
    n_evaluations : int
        Evaluations spent (equals ``budget`` unless the optimiser stopped by itself earlier).
    n_calls : int
        Batches the cost was called with.
    best_cost : float
        Lowest cost seen.
    best_x : ndarray, shape (dim,)
        Its point, in the real (bounded) space.
    trace : ndarray, shape (n_evaluations,)
        Best cost after each evaluation.
    wall_s : float
        Wall time of the run (s), cost evaluations included.
    """

    optimizer: str
    seed: int
    budget: int
    n_evaluations: int
    n_calls: int
    best_cost: float
    best_x: np.ndarray
    trace: np.ndarray
    wall_s: float


def evaluations_to_reach(trace: np.ndarray, target: float) -> int | None:
    """The 1-based number of evaluations after which the best cost is <= ``target`` (None: never)."""
    hit = np.flatnonzero(np.asarray(trace) <= target)
    return int(hit[0]) + 1 if hit.size else None


# ---------------------------------------------------------------------------------------------------------
# Adapters: run(cost_u, dim, population, seed, budget) on the unit cube, or on the box for ours.
# Each runs until the budget raises BudgetExhausted (caught by run_optimizer) or its own end.


def _ours(method: str, size_key: str, per_iteration: bool = True, **extra: Any) -> Callable[..., None]:
    """Adapter of our optimiser ``method``; ``per_iteration``: it evaluates a whole population each iteration.

    Then ``max_iter`` is the iterations the budget pays for (rounded up, the budget cuts the last one), so
    schedules over ``max_iter`` (the linear inertia) run their full course. The GA spends fewer than a
    population per generation (its elites are not re-evaluated): it gets ``max_iter = budget``, more than
    enough, and the budget ends it.
    """

    def run(cost: BudgetedCost, bounds: Bounds, population: int, seed: int) -> None:
        max_iter = -(-cost.budget // population) if per_iteration else cost.budget
        minimize(method, cost, bounds, **{size_key: population}, max_iter=max_iter, seed=seed, **extra)

    return run


def _scalar(value: Any) -> float:
    """``float`` that also takes a one-element array (what numpy >= 2.4 no longer converts implicitly)."""
    return float(np.asarray(value, dtype=np.float64).reshape(-1)[0]) if np.ndim(value) else float(value)


@contextlib.contextmanager
def _nevergrad_metamodel_fix() -> Iterator[None]:
    """Work around nevergrad issue #1612 for the duration of a run.

    nevergrad's meta-model (which NGOpt picks in low dimension) calls ``float(model.predict(x[None, :]))``
    on a one-element array; numpy 2.4 turned that deprecation into a TypeError, which kills the run and
    leaves nevergrad's recaster thread waiting forever. The fix shadows ``float`` in that one module by one
    that takes the single element (the value nevergrad means), and is undone afterwards.
    """
    from nevergrad.optimization import metamodel

    had = "float" in vars(metamodel)
    old = vars(metamodel).get("float")
    metamodel.float = _scalar  # type: ignore[attr-defined]
    try:
        yield
    finally:
        if had:
            metamodel.float = old  # type: ignore[attr-defined]
        else:
            del metamodel.float  # type: ignore[attr-defined]


def _nevergrad(name: str) -> Callable[..., None]:
    def run(cost_u: Callable[[np.ndarray], np.ndarray], dim: int, population: int, seed: int,
            budget: int) -> None:
        import nevergrad as ng

        param = ng.p.Array(shape=(dim,), lower=0.0, upper=1.0)
        param.random_state = np.random.RandomState(seed)
        opt = ng.optimizers.registry[name](parametrization=param, budget=budget, num_workers=population)
        with _nevergrad_metamodel_fix():
            while True:
                cands = [opt.ask() for _ in range(population)]
                U = np.array([c.value for c in cands], dtype=np.float64)
                costs = cost_u(U)
                for c, f in zip(cands, costs, strict=True):
                    opt.tell(c, float(f) if math.isfinite(f) else 1e300)

    return run


def _optuna_cma(cost_u: Callable[[np.ndarray], np.ndarray], dim: int, population: int, seed: int,
                budget: int) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.CmaEsSampler(seed=seed, popsize=population, n_startup_trials=0,
                                           warn_independent_sampling=False)
    study = optuna.create_study(sampler=sampler, direction="minimize")
    space = {f"u{k}": optuna.distributions.FloatDistribution(0.0, 1.0) for k in range(dim)}
    while True:
        trials = [study.ask(space) for _ in range(population)]
        U = np.array([[t.params[f"u{k}"] for k in range(dim)] for t in trials], dtype=np.float64)
        costs = cost_u(U)
        for t, f in zip(trials, costs, strict=True):
            study.tell(t, float(f) if math.isfinite(f) else 1e300)


@contextlib.contextmanager
def _pyswarms_contained() -> Iterator[None]:
    """Keep pyswarms' Reporter out of the caller's folder and logging: each one it builds (on import and per
    optimiser) reconfigures the root logger with a file handler on ``./report.log``. Run it in a scratch
    working directory and put the root logger's level and handlers, and the loggers it disabled, back
    afterwards."""
    import logging
    import os
    import tempfile

    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    enabled = [lg for lg in logging.Logger.manager.loggerDict.values()
               if isinstance(lg, logging.Logger) and not lg.disabled]  # dictConfig disables them
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="dsptwin-pyswarms-") as scratch:
        os.chdir(scratch)
        try:
            yield
        finally:
            os.chdir(cwd)
            for h in root.handlers[:]:
                if h not in handlers:
                    root.removeHandler(h)
                    h.close()
            for h in handlers:
                if h not in root.handlers:
                    root.addHandler(h)
            root.setLevel(level)
            for lg in enabled:
                lg.disabled = False


def _pyswarms(cost_u: Callable[[np.ndarray], np.ndarray], dim: int, population: int, seed: int,
              budget: int) -> None:
    with _pyswarms_contained():
        _pyswarms_run(cost_u, dim, population, seed, budget)


def _pyswarms_run(cost_u: Callable[[np.ndarray], np.ndarray], dim: int, population: int, seed: int,
                  budget: int) -> None:
    import pyswarms as ps

    # pyswarms draws from numpy's legacy global generator: seed it for the run, restore it afterwards
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        # pyswarms' documented example coefficients (it has no defaults)
        opt = ps.single.GlobalBestPSO(n_particles=population, dimensions=dim,
                                      options={"c1": 0.5, "c2": 0.3, "w": 0.9},
                                      bounds=(np.zeros(dim), np.ones(dim)))
        opt.optimize(cost_u, iters=-(-budget // population), verbose=False)
    finally:
        np.random.set_state(saved)  # noqa: NPY002


def _scipy_de(cost_u: Callable[[np.ndarray], np.ndarray], dim: int, population: int, seed: int,
              budget: int) -> None:
    from scipy.optimize import differential_evolution

    # scipy's defaults (best1bin, dithered F in [0.5, 1), CR = 0.7, Latin hypercube start), with its
    # population of popsize * dim made as close to `population` as a multiple of dim allows, no final
    # L-BFGS-B polish and no convergence stop: the budget ends the run.
    popsize = max(1, population // dim)
    differential_evolution(lambda u: cost_u(np.ascontiguousarray(u.T)), [(0.0, 1.0)] * dim,
                           popsize=popsize, maxiter=budget, tol=0.0, atol=0.0, polish=False,
                           vectorized=True, updating="deferred", rng=seed)


@dataclass(frozen=True)
class OptimizerSpec:
    """One entry of :data:`OPTIMIZERS`.

    Attributes
    ----------
    label : str
        How tables name it.
    package : str or None
        The import name of the peer package it needs (None: ours, always available).
    run : callable
        The adapter.
    unit_cube : bool
        True when the adapter searches ``[0, 1]^dim`` (peers), False when it gets the box (ours).
    variant : bool
        A variant of one of ours (settings other than its defaults): benchmarked on request only.
    """

    label: str
    package: str | None
    run: Callable[..., None]
    unit_cube: bool
    variant: bool = False


OPTIMIZERS: dict[str, OptimizerSpec] = {
    "pso": OptimizerSpec("ours PSO (constriction)", None, _ours("pso", "n_particles"), False),
    "de": OptimizerSpec("ours DE (best1bin 0.8/0.7)", None, _ours("de", "population"), False),
    "ga": OptimizerSpec("ours GA", None, _ours("ga", "population", per_iteration=False), False),
    # ours, adopted from the peers that won (issue 13): lambda = the population, active CMA, sigma0 1/6
    "cmaes": OptimizerSpec("ours CMA-ES (active, sigma0 1/6, mirror, Lamarckian)", None,
                           _ours("cmaes", "population"), False),
    # its Lamarckian repair (the update takes the folded points) came from nevergrad's bounded arrays, under
    # its CMA and NGOpt; without it (the default before), and with nevergrad's sigma0
    "cmaes-unfolded": OptimizerSpec("ours CMA-ES (active, sigma0 1/6, mirror)", None,
                                    _ours("cmaes", "population", lamarckian=False), False, True),
    "cmaes-lamarck-0.05": OptimizerSpec("ours CMA-ES (active, sigma0 0.05, mirror, Lamarckian)", None,
                                        _ours("cmaes", "population", sigma0=0.05), False, True),
    # the variants it was chosen from (unfolded): the tutorial's positive weights and sigma0 of 0.2-0.3 of
    # the range, and nevergrad's start (pycma's sigma0 0.3 in its standardised space, where a bounded Array
    # is 6 sigmas wide: 0.05 of the range)
    **{f"cmaes-{label}": OptimizerSpec(
        f"ours CMA-ES ({'active' if active else 'positive weights'}, sigma0 {sigma0:.3g}, mirror)", None,
        _ours("cmaes", "population", active=active, sigma0=sigma0, lamarckian=False), False, True)
       for label, active, sigma0 in (("plain-0.3", False, 0.3), ("plain-0.2", False, 0.2),
                                     ("plain-sixth", False, 1 / 6), ("active-0.3", True, 0.3),
                                     ("active-0.05", True, 0.05))},
    # with the quadratic surrogate of nevergrad's NGOpt (unfolded): one proposal per generation
    **{f"cmaes-surrogate{suffix}": OptimizerSpec(
        f"ours CMA-ES (active, sigma0 {sigma0:.3g}, mirror, quadratic surrogate)", None,
        _ours("cmaes", "population", surrogate=True, sigma0=sigma0, lamarckian=False), False, True)
       for suffix, sigma0 in (("", 1 / 6), ("-0.05", 0.05))},
    # variants of our PSO (benchmarked on request), to find what closes the gap to the CMA-ES peers
    "pso-ring": OptimizerSpec("ours PSO (constriction, ring k=2)", None,
                              _ours("pso", "n_particles", topology="ring", ring_k=2), False, True),
    "pso-spso": OptimizerSpec("ours PSO (SPSO-2011 coefficients)", None,
                              _ours("pso", "n_particles", schedule="spso2011"), False, True),
    "pso-linear": OptimizerSpec("ours PSO (linear inertia 0.9-0.4, c = 2)", None,
                                _ours("pso", "n_particles", schedule="linear"), False, True),
    "pso-vmax": OptimizerSpec("ours PSO (constriction, V_max = 0.2 range)", None,
                              _ours("pso", "n_particles", vmax_frac=0.2), False, True),
    "ng-pso": OptimizerSpec("nevergrad PSO", "nevergrad", _nevergrad("PSO"), True),
    "ng-cma": OptimizerSpec("nevergrad CMA", "nevergrad", _nevergrad("CMA"), True),
    "ng-ngopt": OptimizerSpec("nevergrad NGOpt", "nevergrad", _nevergrad("NGOpt"), True),
    "optuna-cma": OptimizerSpec("optuna CmaEsSampler", "optuna", _optuna_cma, True),
    "pyswarms": OptimizerSpec("pyswarms GlobalBestPSO", "pyswarms", _pyswarms, True),
    "scipy-de": OptimizerSpec("scipy differential_evolution", "scipy", _scipy_de, True),
}


def available(name: str) -> bool:
    """True when the package optimiser ``name`` needs is installed (ours always are)."""
    spec = _spec(name)
    return spec.package is None or importlib.util.find_spec(spec.package) is not None


def _spec(name: str) -> OptimizerSpec:
    if name not in OPTIMIZERS:
        raise ValueError(f"optimizer: expected one of {list(OPTIMIZERS)}, got {name!r}")
    return OPTIMIZERS[name]


def run_optimizer(name: str, cost: CostFunction, bounds: Bounds, *, budget: int, population: int,
                  seed: int) -> RunRecord:
    """Run optimiser ``name`` on ``cost`` over ``bounds`` for exactly ``budget`` evaluations.

    Parameters
    ----------
    name : str
        A key of :data:`OPTIMIZERS`.
    cost : CostFunction
        Population cost in the real space.
    bounds : Bounds
        Search box.
    budget : int
        Evaluations (>= 1); the run ends when they are spent.
    population : int
        Population / swarm / batch size (>= 5, DE's minimum).
    seed : int
        Seed (>= 0) of the run.

    Returns
    -------
    RunRecord

    Raises
    ------
    ValueError
        An unknown name, or a budget, population or seed out of range.
    ModuleNotFoundError
        When the peer's package is not installed.
    """
    spec = _spec(name)
    check_int("population", population, 5)
    check_int("seed", seed, 0)
    budgeted = BudgetedCost(cost, budget, bounds.dim)
    lo, width = bounds.lo, bounds.width

    def cost_u(U: np.ndarray) -> np.ndarray:
        U = np.clip(np.asarray(U, dtype=np.float64).reshape(-1, bounds.dim), 0.0, 1.0)
        return budgeted(lo + U * width)

    t0 = time.perf_counter()
    try:
        if spec.unit_cube:
            spec.run(cost_u, bounds.dim, population, seed, budget)
        else:
            spec.run(budgeted, bounds, population, seed)
    except BudgetExhausted:
        pass
    wall = time.perf_counter() - t0
    return RunRecord(optimizer=name, seed=seed, budget=budget, n_evaluations=budgeted.n_evaluations,
                     n_calls=budgeted.n_calls, best_cost=budgeted.best_cost, best_x=budgeted.best_x,
                     trace=budgeted.trace, wall_s=wall)
