"""Real-coded genetic algorithm comparator (the GA of the 3R planar study, MATLAB-toolbox style).

One generation, for a population of n:

1. Elitism: the ``elite_count`` best individuals pass unchanged (their costs are not re-evaluated).
2. Fitness scaling by rank: the individual of rank r (1 = lowest cost) gets fitness 1/sqrt(r), so the
   selection pressure does not depend on the cost's scale and +inf costs are still ranked (last).
3. Stochastic universal sampling (Baker 1987): one uniform offset, equally spaced pointers over the
   cumulative fitness, then the selected parents are shuffled before pairing.
4. Of the n - elite_count children, ``round(crossover_fraction * (n - elite_count))`` come from intermediate
   crossover ``child = p1 + u * R * (p2 - p1)`` with ``u ~ U(0, 1)`` per dimension and ratio R (R = 1 keeps
   the child in the box spanned by its parents); the rest from Gaussian mutation
   ``child = p + N(0, sigma_k^2)`` with ``sigma_k = scale * (1 - shrink * (k - 1) / max_iter) * (hi - lo)``
   for iteration k, then clipped to the bounds.

A run interrupted by a :class:`KeyboardInterrupt` continues with ``resume=`` to the same result (see
:mod:`tuning.optimizer`): the checkpoint holds the population, its costs and the generator's state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np

from tuning.optimizer import (
    Bounds,
    CostFunction,
    MapFunction,
    OptimizeResult,
    PopulationEvaluator,
    ProgressCallback,
    as_bounds,
    check_int,
    check_real,
    saved_array,
    start_run,
)

__all__ = ["ga", "sus", "rank_fitness"]


def rank_fitness(costs: np.ndarray) -> np.ndarray:
    """Fitness 1/sqrt(rank) per individual (rank 1 = lowest cost; ties broken by index)."""
    order = np.argsort(costs, kind="stable")
    ranks = np.empty(costs.size, dtype=np.float64)
    ranks[order] = np.arange(1, costs.size + 1)
    return 1.0 / np.sqrt(ranks)


def sus(fitness: np.ndarray, n_select: int, rng: np.random.Generator) -> np.ndarray:
    """Stochastic universal sampling: indices of ``n_select`` individuals, in pointer order.

    Individual i is selected ``floor`` or ``ceil`` of ``n_select * fitness_i / sum(fitness)`` times.
    """
    cum = np.cumsum(fitness)
    step = cum[-1] / n_select
    pointers = rng.uniform(0.0, step) + step * np.arange(n_select)
    return np.minimum(np.searchsorted(cum, pointers, side="right"), fitness.size - 1)


def ga(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int = 40,
    max_iter: int = 1000,
    seed: int | None = None,
    elite_count: int | None = None,
    crossover_fraction: float = 0.8,
    ratio: float = 1.0,
    mutation_scale: float = 0.1,
    mutation_shrink: float = 1.0,
    target: float | None = None,
    stall_iter: int | None = None,
    tol: float = 0.0,
    init_positions: np.ndarray | None = None,
    executor: Executor | None = None,
    map: MapFunction | None = None,  # noqa: A002
    n_chunks: int | None = None,
    callback: ProgressCallback | None = None,
    resume: dict[str, Any] | None = None,
) -> OptimizeResult:
    """Minimise a population cost with a real-coded genetic algorithm.

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box; children are kept inside it.
    population : int
        Population size (>= 2).
    max_iter : int
        Iteration budget: the initial population plus ``max_iter - 1`` generations.
    seed : int, optional
        Seed of the ``numpy.random.Generator``.
    elite_count : int, optional
        Individuals kept unchanged per generation, 0 <= elite_count < population (default
        ``max(1, ceil(0.05 * population))``).
    crossover_fraction : float
        Fraction of the non-elite children made by crossover, in [0, 1].
    ratio : float
        Intermediate crossover ratio R in (0, 1] (1 in the study).
    mutation_scale, mutation_shrink : float
        Gaussian mutation spread (fraction of the range, > 0) and its linear shrink over the run, in [0, 1].
    target, stall_iter, tol, init_positions, executor, map, n_chunks, callback, resume
        As in :func:`tuning.pso.pso`.

    Returns
    -------
    OptimizeResult

    Raises
    ------
    tuning.optimizer.Interrupted
        On a KeyboardInterrupt after the first iteration: the run so far, resumable.
    """
    b = as_bounds(bounds)
    dim = b.dim
    n = check_int("population", population, 2)
    n_elite = max(1, math.ceil(0.05 * n)) if elite_count is None else check_int("elite_count", elite_count, 0)
    if n_elite >= n:
        raise ValueError(f"elite_count: expected 0 <= elite_count < population = {n}, got {n_elite}")
    check_real("crossover_fraction", crossover_fraction, 0.0, 1.0)
    check_real("mutation_shrink", mutation_shrink, 0.0, 1.0)
    check_real("ratio", ratio, 0, 1, lo_open=True)
    check_real("mutation_scale", mutation_scale, 0, lo_open=True)
    tracker, rng, X = start_run(
        b, n, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)
    lo, hi, width = b.lo, b.hi, b.width
    n_children = n - n_elite
    n_cross = int(round(crossover_fraction * n_children))
    n_mut = n_children - n_cross

    options = dict(
        population=n, max_iter=max_iter, elite_count=n_elite, crossover_fraction=crossover_fraction,
        ratio=ratio, mutation_scale=mutation_scale, mutation_shrink=mutation_shrink, target=target,
        stall_iter=stall_iter, tol=tol,
    )  # fmt: skip

    def snapshot() -> dict[str, Any]:
        return {"X": X.copy(), "costs": costs.copy(), "rng": rng.bit_generator.state}

    tracker.checkpoints("ga", seed, options, snapshot)
    try:
        if resume is None:
            costs = evaluate(X)
            stop = tracker.step(X, costs, evaluate.n_evaluations)
        else:
            saved = tracker.restore(resume)
            X, costs = saved_array(saved, "X", (n, dim)), saved_array(saved, "costs", (n,))
            rng.bit_generator.state = saved["rng"]
            evaluate.n_evaluations = tracker.n_evaluations
            stop = tracker.resume()
        while stop is None:
            k = tracker.iteration + 1
            order = np.argsort(costs, kind="stable")
            elites = order[:n_elite]
            parents = sus(rank_fitness(costs), 2 * n_cross + n_mut, rng)
            parents = parents[rng.permutation(parents.size)]
            p1 = X[parents[0 : 2 * n_cross : 2]]
            p2 = X[parents[1 : 2 * n_cross : 2]]
            cross = p1 + rng.random((n_cross, dim)) * ratio * (p2 - p1)
            np.clip(cross, lo, hi, out=cross)  # rounding only: R <= 1 keeps the child between its parents
            sigma = mutation_scale * (1.0 - mutation_shrink * (k - 1) / max_iter) * width
            mut = X[parents[2 * n_cross :]] + sigma * rng.standard_normal((n_mut, dim))
            np.clip(mut, lo, hi, out=mut)
            children = np.concatenate([cross, mut], axis=0)
            child_costs = evaluate(children)
            X = np.concatenate([X[elites], children], axis=0)
            costs = np.concatenate([costs[elites], child_costs])
            stop = tracker.step(X, costs, evaluate.n_evaluations)
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("ga", seed, evaluate.n_evaluations, stop, options)
