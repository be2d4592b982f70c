"""Grey wolf optimisation (Mirjalili, Mirjalili and Lewis 2014), as the CTC-NN-GWO peer study states it
(``reference/peer-3dof-ctc-nn-gwo.md`` section 6).

The pack of N wolves starts uniform in the box (iteration 1); its three best are the leaders alpha, beta,
delta (best to third best). Each later iteration moves every wolf i, in every dimension d, towards the
leaders, with fresh ``r1, r2 ~ U(0, 1)`` per wolf, dimension and leader L::

    A = 2 a r1 - a,   C = 2 r2,   D_L = |C X_L,d - X_i,d|,   X'_L = X_L,d - A D_L
    X_i,d <- (X'_alpha + X'_beta + X'_delta) / 3

then clips the pack to the box, evaluates it (one cost call) and updates the leaders: a wolf that beats
alpha, beta or delta takes that place and the ones below move down (in wolf order, strict comparisons;
equivalently the three best of the old leaders followed by the new pack, ties to the earlier). The
leaders therefore are the three best points seen so far, and alpha is the result.

``a`` falls linearly from 2 towards 0: move ``t = 0 .. T - 1`` of a run of ``T`` moves uses
``a = 2 - 2 t / T`` (the reference's formula). In the house convention (:mod:`tuning.optimizer`) a run of
``max_iter`` iterations makes ``T = max_iter - 1`` moves, so the move that produces iteration ``k`` uses
``a = 2 - 2 (k - 2) / (max_iter - 1)``: 2 on the first move, ``2 / T`` on the last.

Settings: the reference gives none for GWO; its [ASSUMPTION], taken as the defaults here, is 6 wolves and
5 iterations (budget parity with its PSO, 6 particles x 5 iterations, read as ``max_iter = 5`` like the
other study budgets; ``max_iter = 6`` is the reading "5 moves after the initial pack"), with 20 wolves x
50 iterations as its larger run. Assumptions of this implementation, with the alternatives:

- Leaders move down when beaten (the reference's "update alpha, beta, delta whenever a wolf beats the
  current alpha, beta or delta"); Mirjalili's published code overwrites a beaten leader without demoting
  it, the alternative.
- The random numbers are drawn as two blocks per move, ``r1`` then ``r2``, each of shape
  (3 leaders, N, dim) (the published code interleaves them per wolf and dimension: the same distribution).
- ``a`` counts the moves of the run (above); ``a = 2 - 2 (k - 1) / max_iter`` would count iterations.

Reproducibility: all random numbers come from one ``numpy.random.Generator(seed)`` drawn in a fixed order,
independent of how the cost is spread over an executor. A run interrupted by a :class:`KeyboardInterrupt`
and continued with ``resume=`` gives the same run (see :mod:`tuning.optimizer`): the checkpoint holds the
pack, the leaders and their costs, and the generator's state.
"""

from __future__ import annotations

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
    saved_array,
    start_run,
)

__all__ = ["gwo", "a_of", "hunt", "leaders"]

N_LEADERS = 3  # alpha, beta, delta


def a_of(iteration: int, max_iter: int) -> float:
    """The ``a`` of the move that produces iteration ``iteration`` (2 <= iteration <= max_iter)."""
    return 2.0 - 2.0 * (iteration - 2) / (max_iter - 1)


def leaders(X: np.ndarray, costs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The three best rows of ``X`` and their costs, best first, ties to the earlier row."""
    best = np.argsort(costs, kind="stable")[:N_LEADERS]
    return X[best].copy(), costs[best].copy()


def hunt(X: np.ndarray, L: np.ndarray, a: float, rng: np.random.Generator) -> np.ndarray:
    """One move of the pack ``X`` (n, dim) towards the leaders ``L`` (3, dim), before clipping."""
    shape = (N_LEADERS, *X.shape)
    r1 = rng.random(shape)
    r2 = rng.random(shape)
    A = 2.0 * a * r1 - a
    C = 2.0 * r2
    P = L[:, None, :] - A * np.abs(C * L[:, None, :] - X[None, :, :])
    return (P[0] + P[1] + P[2]) / 3.0


def gwo(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int = 6,
    max_iter: int = 5,
    seed: int | None = None,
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
    """Minimise a population cost with grey wolf optimisation (the algorithm of the module docstring).

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box; wolves are clipped to it after every move.
    population : int
        Pack size (>= 3: alpha, beta and delta); the reference's assumed 6.
    max_iter : int
        Iteration budget (pack evaluations, the initial pack being iteration 1); the reference's assumed 5.
    seed : int, optional
        Seed of the ``numpy.random.Generator``; same seed, same run, bit for bit.
    target, stall_iter, tol, init_positions, executor, map, n_chunks, callback, resume
        As in :func:`tuning.pso.pso`.

    Returns
    -------
    OptimizeResult

    Raises
    ------
    ValueError
        A setting outside its allowed range, named with its value.
    tuning.optimizer.Interrupted
        On a KeyboardInterrupt after the first iteration: the run so far, resumable.
    """
    b = as_bounds(bounds)
    dim = b.dim
    n = check_int("population", population, N_LEADERS)
    tracker, rng, X = start_run(
        b, n, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)
    lo, hi = b.lo, b.hi
    options = dict(population=n, max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol)

    def snapshot() -> dict[str, Any]:
        return {"X": X.copy(), "L": L.copy(), "Lc": Lc.copy(), "rng": rng.bit_generator.state}

    tracker.checkpoints("gwo", seed, options, snapshot)
    try:
        if resume is None:
            costs = evaluate(X)
            L, Lc = leaders(X, costs)
            stop = tracker.step(X, costs, evaluate.n_evaluations)
        else:
            saved = tracker.restore(resume)
            X = saved_array(saved, "X", (n, dim))
            L, Lc = saved_array(saved, "L", (N_LEADERS, dim)), saved_array(saved, "Lc", (N_LEADERS,))
            rng.bit_generator.state = saved["rng"]
            evaluate.n_evaluations = tracker.n_evaluations
            stop = tracker.resume()
        while stop is None:
            X = hunt(X, L, a_of(tracker.iteration + 1, max_iter), rng)
            np.clip(X, lo, hi, out=X)
            costs = evaluate(X)
            # Old leaders first: a wolf must beat a leader strictly to take its place.
            L, Lc = leaders(np.concatenate([L, X]), np.concatenate([Lc, costs]))
            stop = tracker.step(X, costs, evaluate.n_evaluations)
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("gwo", seed, evaluate.n_evaluations, stop, options)
