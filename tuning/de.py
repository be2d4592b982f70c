"""Differential evolution comparator: ``scipy.optimize.differential_evolution`` behind the common interface.

Settings follow the 3R planar study (F = 0.8, CR = 0.7, ``best1bin``), with no dithering, no final L-BFGS-B
polish (it would spend evaluations outside the budget) and scipy's population-convergence test disabled, so
the run stops only on the common conditions (iteration budget, target, stall, callback).

Two evaluation paths:

- default: ``vectorized=True``. scipy then calls the objective with ``x`` of shape ``(dim, S)`` and wants
  ``(S,)`` back; we transpose it into our ``(S, dim)`` population convention, so the whole trial population
  is one cost call (optionally spread over ``executor`` / ``map``). scipy forces ``updating="deferred"``
  (the population is replaced once per generation) in this mode.
- ``workers=``: passed through to scipy's own parallelism (an int number of processes, -1 for all CPUs, or
  a map-like callable). The cost is then called one point at a time (shape (1, dim)), as scipy's workers
  work per candidate, and must be picklable for process workers.

The initial population is drawn uniformly in the box from the run's ``numpy.random.Generator`` (like the
PSO swarm), the first rows optionally replaced by ``init_positions``; the same generator then drives scipy.
scipy stores its population scaled to the unit cube, so those rows reach the cost to within rounding (an
ulp of the range), not bit for bit.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution

from tuning.optimizer import (
    STOP_MAX_ITER,
    Bounds,
    CostFunction,
    MapFunction,
    OptimizeResult,
    PopulationEvaluator,
    ProgressCallback,
    _Tracker,
    as_bounds,
    check_int,
    check_real,
    start_run,
)

__all__ = ["de"]


class _Stop(Exception):
    """Raised from inside scipy's objective to end the run when the initial population already stops it."""


class _RowCost:
    """Per-candidate objective for scipy's workers path (picklable if the cost is)."""

    def __init__(self, cost: CostFunction) -> None:
        self.cost = cost

    def __call__(self, x: np.ndarray) -> float:
        c = float(
            np.asarray(self.cost(np.asarray(x, dtype=np.float64)[None, :]), dtype=np.float64).reshape(-1)[0]
        )
        return c if math.isfinite(c) else math.inf


class _Run:
    """Collects the initial population's record and counts evaluations on both paths."""

    def __init__(self, tracker: _Tracker) -> None:
        self.tracker = tracker
        self.n_evaluations = 0
        self.stop: str | None = None

    def batch(self, X: np.ndarray, costs: np.ndarray) -> None:
        self.n_evaluations += X.shape[0]
        if self.tracker.iteration == 0:  # the initial population: scipy's callback does not see it
            self.stop = self.tracker.step(X, costs, self.n_evaluations)
            if self.stop is not None:
                raise _Stop

    def generation(self, intermediate_result: Any) -> bool:
        energies = np.asarray(intermediate_result.population_energies, dtype=np.float64)
        self.tracker.offer(np.asarray(intermediate_result.x), float(intermediate_result.fun))
        self.stop = self.tracker.record(np.where(np.isfinite(energies), energies, np.inf), self.n_evaluations)
        return self.stop is not None


def _recording_map(inner: Callable[..., Iterable[Any]], run: _Run) -> Callable[..., list[float]]:
    def mapper(func: Callable[[np.ndarray], float], iterable: Iterable[np.ndarray]) -> list[float]:
        xs = [np.asarray(x, dtype=np.float64) for x in iterable]
        out = [float(c) for c in inner(func, xs)]
        run.batch(np.array(xs).reshape(len(xs), -1), np.array(out))
        return out

    return mapper


def de(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int = 40,
    max_iter: int = 1000,
    seed: int | None = None,
    F: float = 0.8,
    CR: float = 0.7,
    strategy: str = "best1bin",
    target: float | None = None,
    stall_iter: int | None = None,
    tol: float = 0.0,
    init_positions: np.ndarray | None = None,
    executor: Executor | None = None,
    map: MapFunction | None = None,  # noqa: A002
    n_chunks: int | None = None,
    workers: int | Callable[..., Iterable[Any]] | None = None,
    callback: ProgressCallback | None = None,
) -> OptimizeResult:
    """Minimise a population cost with scipy's differential evolution.

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box.
    population : int
        Total population size S (>= 5), independent of the dimension (scipy's ``popsize`` is a multiplier;
        we pass an explicit initial population instead).
    max_iter : int
        Iteration budget: the initial population plus ``max_iter - 1`` generations.
    seed : int, optional
        Seed of the ``numpy.random.Generator`` that draws the initial population and drives scipy.
    F, CR : float
        Differential weight (0 <= F <= 2) and crossover probability (0 <= CR <= 1).
    strategy : str
        scipy strategy name (default ``"best1bin"``).
    target, stall_iter, tol, init_positions, callback
        As in :func:`tuning.pso.pso`.
    executor, map, n_chunks
        Spread each (vectorised) population evaluation, see :class:`tuning.optimizer.PopulationEvaluator`.
    workers : int or map-like, optional
        Use scipy's per-candidate parallel path instead (see the module docstring); excludes executor/map.

    Returns
    -------
    OptimizeResult
    """
    b = as_bounds(bounds)
    dim = b.dim
    n = check_int("population", population, 5)
    check_real("F", F, 0, 2)
    check_real("CR", CR, 0, 1)
    if workers is not None and (executor is not None or map is not None):
        raise ValueError("workers: give either workers (scipy's path) or executor/map (ours), not both")
    if workers is not None and not callable(workers):
        if (
            isinstance(workers, bool)
            or not isinstance(workers, int | np.integer)
            or not (workers == -1 or workers >= 1)
        ):
            raise ValueError(
                f"workers: expected an integer >= 1, -1 (all CPUs) or a map-like callable, got {workers!r}"
            )
    tracker, rng, X0 = start_run(
        b, n, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    run = _Run(tracker)

    common = dict(
        bounds=list(zip(b.lo.tolist(), b.hi.tolist(), strict=True)),
        strategy=strategy,
        maxiter=max_iter - 1,
        mutation=float(F),
        recombination=float(CR),
        rng=rng,
        callback=run.generation,
        polish=False,
        init=X0,
        tol=0.0,
        atol=-1.0,  # std(energies) <= -1 never holds: scipy's convergence stop is off
        updating="deferred",
    )
    pool = None
    try:
        if workers is None:
            evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)

            def objective(x: np.ndarray) -> np.ndarray:
                X = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(dim, -1).T)
                costs = evaluate(X)
                run.batch(X, costs)
                return costs

            differential_evolution(objective, vectorized=True, **common)
        else:
            if callable(workers):
                inner = workers
            else:
                pool = multiprocessing.Pool(None if workers == -1 else int(workers))
                inner = pool.map
            differential_evolution(_RowCost(cost), workers=_recording_map(inner, run), **common)
    except _Stop:
        pass
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()

    options = dict(
        population=n, max_iter=max_iter, F=float(F), CR=float(CR), strategy=strategy, target=target,
        stall_iter=stall_iter, tol=tol, vectorized=workers is None,
    )  # fmt: skip
    stop = run.stop if run.stop is not None else STOP_MAX_ITER
    return tracker.result("de", seed, run.n_evaluations, stop, options)
