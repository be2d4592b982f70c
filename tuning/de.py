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

A run interrupted by a :class:`KeyboardInterrupt` continues with ``resume=`` to the same result (see
:mod:`tuning.optimizer`). This needs the solver between generations, so the run drives scipy's
``DifferentialEvolutionSolver`` (what ``differential_evolution`` runs, from the private module
``scipy.optimize._differentialevolution``) itself: the checkpoint holds the solver's population (in its
unit-cube scaling, so nothing is rounded), energies, feasibility, evaluation count, the index array it
shuffles in place to pick the mutation's members, and the generator's state.
"""

from __future__ import annotations

import math
import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np
from scipy.optimize._differentialevolution import DifferentialEvolutionSolver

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
    check_choice,
    check_int,
    check_real,
    saved_array,
    start_run,
)

__all__ = ["de"]


#: What happens to a trial gene outside the box (:func:`de`'s ``boundary``).
BOUNDARIES = ("random", "clip")


class _ClippingSolver(DifferentialEvolutionSolver):
    """scipy's solver with out-of-box trial genes clipped to the box (its unit cube) instead of redrawn."""

    def _ensure_constraint(self, trial: np.ndarray) -> None:
        np.clip(trial, 0.0, 1.0, out=trial)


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
        self.initial_costs: np.ndarray | None = None  # until scipy has stored them as its energies

    def batch(self, X: np.ndarray, costs: np.ndarray) -> None:
        self.n_evaluations += X.shape[0]
        if self.tracker.iteration == 0:  # the initial population: scipy's callback does not see it
            self.initial_costs = np.array(costs, dtype=np.float64)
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


def _restore(solver: DifferentialEvolutionSolver, saved: dict[str, Any], n: int, dim: int) -> None:
    """Put a checkpoint's population back into a new solver (built with the same settings)."""
    solver.population = saved_array(saved, "population", (n, dim))
    solver.population_energies = saved_array(saved, "energies", (n,))
    solver.feasible = saved_array(saved, "feasible", (n,)) != 0
    solver.constraint_violation = saved_array(saved, "constraint_violation", (n, -1))
    solver._random_population_index = saved_array(saved, "index", (n,)).astype(np.int64)
    solver._nfev = int(saved["nfev"])
    if saved["initial"]:  # checkpointed inside the initial evaluation, before scipy stored its energies
        solver._promote_lowest_energy()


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
    boundary: str = "random",
    target: float | None = None,
    stall_iter: int | None = None,
    tol: float = 0.0,
    init_positions: np.ndarray | None = None,
    executor: Executor | None = None,
    map: MapFunction | None = None,  # noqa: A002
    n_chunks: int | None = None,
    workers: int | Callable[..., Iterable[Any]] | None = None,
    callback: ProgressCallback | None = None,
    resume: dict[str, Any] | None = None,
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
        scipy strategy name (default ``"best1bin"``; ``"rand1bin"`` is DE/rand/1/bin).
    boundary : {"random", "clip"}
        A trial gene outside the box: redrawn uniformly in it (scipy's own rule) or clipped to the wall it
        crossed (the position-domain peer study's assumption).
    target, stall_iter, tol, init_positions, callback, resume
        As in :func:`tuning.pso.pso`.
    executor, map, n_chunks
        Spread each (vectorised) population evaluation, see :class:`tuning.optimizer.PopulationEvaluator`.
    workers : int or map-like, optional
        Use scipy's per-candidate parallel path instead (see the module docstring); excludes executor/map.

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
    n = check_int("population", population, 5)
    check_real("F", F, 0, 2)
    check_real("CR", CR, 0, 1)
    check_choice("boundary", boundary, BOUNDARIES)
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
    options = dict(
        population=n, max_iter=max_iter, F=float(F), CR=float(CR), strategy=strategy, target=target,
        stall_iter=stall_iter, tol=tol, vectorized=workers is None,
    )  # fmt: skip
    if boundary != BOUNDARIES[0]:  # named only when not scipy's rule: earlier checkpoints still resume
        options["boundary"] = boundary
    solver_class = DifferentialEvolutionSolver if boundary == "random" else _ClippingSolver

    common = dict(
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
    bounds_list = list(zip(b.lo.tolist(), b.hi.tolist(), strict=True))
    pool = None
    try:
        if workers is None:
            evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)

            def objective(x: np.ndarray) -> np.ndarray:
                X = np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(dim, -1).T)
                costs = evaluate(X)
                run.batch(X, costs)
                return costs

            solver = solver_class(objective, bounds_list, vectorized=True, **common)
        else:
            if callable(workers):
                inner = workers
            else:
                pool = multiprocessing.Pool(None if workers == -1 else int(workers))
                inner = pool.map
            solver = solver_class(_RowCost(cost), bounds_list, workers=_recording_map(inner, run), **common)

        def snapshot() -> dict[str, Any]:
            energies = solver.population_energies
            initial = bool(np.all(np.isinf(energies))) and run.initial_costs is not None
            return {
                "population": solver.population.copy(),
                "energies": (run.initial_costs if initial else energies).copy(),
                "feasible": solver.feasible.astype(np.float64),
                "constraint_violation": np.array(solver.constraint_violation, dtype=np.float64),
                "index": solver._random_population_index.astype(np.float64),  # shuffled in place
                "initial": initial,
                "nfev": int(solver._nfev),
                "rng": rng.bit_generator.state,
            }

        tracker.checkpoints("de", seed, options, snapshot)
        with solver:
            if resume is None:
                solver.solve()
            else:
                saved = tracker.restore(resume)
                _restore(solver, saved, n, dim)
                rng.bit_generator.state = saved["rng"]
                run.n_evaluations = tracker.n_evaluations
                run.stop = tracker.resume()
                if run.stop is None:
                    solver.solve()
    except _Stop:
        pass
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()

    stop = run.stop if run.stop is not None else STOP_MAX_ITER
    return tracker.result("de", seed, run.n_evaluations, stop, options)
