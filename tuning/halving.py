"""PSO over successively longer horizons (successive halving), ending on the full task.

The tuning cost simulates the whole task; most of a swarm's evaluations early in a run only need to tell
poor gain sets from fair ones, which a shorter simulated horizon does almost as well (the ranking of
random gain sets at 6 s already agrees closely with the 28 s one) at a fraction of the time. Near the
optimum, short horizons stop ranking correctly (the laps after the approach matter), so the run moves to
longer ones, with fewer particles, and always ends on the cost's own, full horizon: the result is a cost
of the full task, never a short-horizon estimate.

The run is divided into rungs ``r = 0 .. R``: horizons ``horizons[0] < ... < horizons[R-1]`` (shorter than
the cost's own ``seconds``), then the cost's own horizon (rung R). Rung r has ``n_r = max(2, ceil(n /
eta^r))`` particles and a share ``split[r]`` of the ``max_iter`` iterations. Within a rung the swarm moves
with the PSO update of :mod:`tuning.pso` (:func:`tuning.pso.move`, the same code). The first iteration of a
rung r > 0 is its *promotion*: the ``n_r`` best personal bests of the previous rung (ties by index) become
the positions and personal bests, keep their velocities, and are evaluated on the new horizon (costs on
different horizons are not compared). One iteration is one population evaluation, as everywhere
(:mod:`tuning.optimizer`): the promotions count.

The stop conditions ``target`` and ``stall_iter`` apply in the last rung only (a short-horizon cost
reaching the target proves nothing about the task); the best cost and the history restart at each
promotion (``history.best_cost`` is non-increasing within a rung). A progress callback asking to stop in
an earlier rung ends the run with the last rung's promotion, so even then the result is confirmed on the
full horizon. A run interrupted (:class:`tuning.optimizer.Interrupted`) in an earlier rung carries that
rung's best; resuming it (bit for bit the uninterrupted run) finishes on the full horizon.

The cost must have a horizon: a ``seconds`` attribute and either an ``at_seconds(s)`` method returning the
same cost on horizon ``s`` or be a dataclass with a ``seconds`` field (as :class:`tuning.tune.LoopCost`),
which is copied with :func:`dataclasses.replace`. The cost itself is used for the last rung.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np

from tuning.optimizer import (
    STOP_CALLBACK,
    Bounds,
    CostFunction,
    MapFunction,
    OptimizeResult,
    PopulationEvaluator,
    ProgressCallback,
    as_bounds,
    check_choice,
    check_int,
    check_real,
    saved_array,
    start_run,
)
from tuning.pso import BOUNDARIES, TOPOLOGIES, coefficients, keep_better, move

__all__ = ["halving", "at_horizon", "rung_plan", "DEFAULT_FRACTIONS"]

#: Default short horizons as fractions of the full one: for the 28 s task, 6 s (the 4 s approach and a
#: quarter lap: ranks gain sets far from the optimum almost as the full task does) and 12 s (the approach
#: and a whole lap: every motion of the task once, still ranking gain sets near the optimum fairly).
DEFAULT_FRACTIONS = (3 / 14, 3 / 7)


def at_horizon(cost: CostFunction, seconds: float) -> CostFunction:
    """The same population cost simulated over ``seconds``.

    Raises
    ------
    ValueError
        When ``cost`` has no horizon to change (see the module docstring).
    """
    if hasattr(cost, "at_seconds"):
        return cost.at_seconds(seconds)  # type: ignore[attr-defined]
    if dataclasses.is_dataclass(cost) and any(f.name == "seconds" for f in dataclasses.fields(cost)):
        return dataclasses.replace(cost, seconds=seconds)  # type: ignore[type-var]
    raise ValueError(
        f"cost: the halving optimiser needs a cost with a horizon (an at_seconds(s) method or a dataclass "
        f"with a 'seconds' field, as tuning.tune.LoopCost), got {type(cost).__name__}"
    )


def rung_plan(
    n: int, max_iter: int, n_rungs: int, eta: float, split: Sequence[float] | None
) -> tuple[list[int], list[int]]:
    """Particles per rung and the last iteration of each rung.

    Parameters
    ----------
    n : int
        Particles of rung 0.
    max_iter : int
        Iterations of the whole run (every rung gets at least one).
    n_rungs : int
        Number of rungs, the full horizon included.
    eta : float
        Reduction factor of the swarm per rung (>= 1).
    split : sequence of float, optional
        Share of the iterations per rung (positive; normalised); default equal shares.

    Returns
    -------
    sizes : list of int
        ``max(2, ceil(n / eta^r))`` per rung r.
    ends : list of int
        The last iteration (1-based) of each rung; ``ends[-1] == max_iter``.

    Raises
    ------
    ValueError
        A share that is not positive, the wrong number of shares, or ``max_iter`` too small for a rung to
        get an iteration.
    """
    if split is None:
        shares = np.full(n_rungs, 1.0 / n_rungs)
    else:
        shares = np.array(split, dtype=np.float64).reshape(-1)
        if shares.size != n_rungs:
            raise ValueError(f"split: {shares.size} shares for {n_rungs} rungs (horizons + the full one)")
        if not np.all(np.isfinite(shares) & (shares > 0)):
            raise ValueError(f"split: every share must be a finite number > 0, got {list(shares)}")
        shares = shares / shares.sum()
    ends = [int(round(max_iter * c)) for c in np.cumsum(shares)]
    ends[-1] = max_iter
    starts = [0, *ends[:-1]]
    if any(e <= s for s, e in zip(starts, ends, strict=True)):
        raise ValueError(
            f"max_iter: {max_iter} iterations leave a rung empty (rungs end at {ends}); "
            f"need at least one iteration per rung"
        )
    sizes = [max(2, math.ceil(n / eta**r - 1e-9)) for r in range(n_rungs)]
    return sizes, ends


def halving(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int = 30,
    max_iter: int = 60,
    seed: int | None = None,
    horizons: Sequence[float] | None = None,
    eta: float = 2.0,
    split: Sequence[float] | None = None,
    schedule: str = "constriction",
    w: float | None = None,
    c1: float | None = None,
    c2: float | None = None,
    w_max: float = 0.9,
    w_min: float = 0.4,
    topology: str = "gbest",
    ring_k: int = 1,
    vmax_frac: float | None = 0.5,
    boundary: str = "reflect",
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
    """Minimise a horizon cost with PSO over successively longer horizons, ending on the full one.

    Parameters
    ----------
    cost : CostFunction
        Population cost with a horizon (see :func:`at_horizon`); its own ``seconds`` is the full horizon.
    bounds : Bounds or sequence of (lo, hi)
        Search box.
    population : int
        Particles of the first rung (>= 2).
    max_iter : int
        Iterations of the whole run, promotions included (at least one per rung).
    seed : int, optional
        Seed of the ``numpy.random.Generator``; same seed, same run, bit for bit.
    horizons : sequence of float, optional
        The shorter horizons (s), strictly increasing, each > 0 and < ``cost.seconds``; may be empty (then
        this is a PSO on the full horizon). Default :data:`DEFAULT_FRACTIONS` of the full horizon: 6 s and
        12 s of the 28 s task.
    eta : float
        Swarm reduction per rung (1 <= eta <= population): rung r keeps ``ceil(population / eta^r)``.
    split : sequence of float, optional
        Share of ``max_iter`` per rung (len(horizons) + 1 positive numbers); default equal.
    schedule, w, c1, c2, w_max, w_min, topology, ring_k, vmax_frac, boundary
        The PSO settings, as in :func:`tuning.pso.pso` (the linear schedule runs over the whole run).
    target, stall_iter, tol
        Stop conditions, checked in the last rung only.
    init_positions, executor, map, n_chunks, callback, resume
        As in :func:`tuning.pso.pso`.

    Returns
    -------
    OptimizeResult
        ``best_cost`` is a cost on the full horizon (except for an interrupted run, see the module
        docstring); ``n_evaluations`` counts the evaluations on every horizon.

    Raises
    ------
    ValueError
        A setting out of range (named), or a cost without a horizon.
    tuning.optimizer.Interrupted
        On a KeyboardInterrupt after the first iteration: the run so far, resumable.
    """
    b = as_bounds(bounds)
    dim = b.dim
    n = check_int("population", population, 2)
    check_int("max_iter", max_iter, 1)
    full = getattr(cost, "seconds", None)
    if full is None:
        at_horizon(cost, 1.0)  # raises the message naming what a horizon cost needs
    full = float(check_real("cost.seconds", full, 0, lo_open=True))
    hs = [full * f for f in DEFAULT_FRACTIONS] if horizons is None else [float(h) for h in horizons]
    for k, h in enumerate(hs):
        if not (math.isfinite(h) and 0 < h < full):
            raise ValueError(f"horizons[{k}] = {h}: must be > 0 and < the cost's full horizon {full} s")
        if k and not h > hs[k - 1]:
            raise ValueError(f"horizons: must be strictly increasing, got {hs}")
    check_real("eta", eta, 1, float(n))
    check_choice("topology", topology, TOPOLOGIES)
    check_choice("boundary", boundary, BOUNDARIES)
    check_int("ring_k", ring_k, 1)
    check_real("vmax_frac", vmax_frac, 0, 1, lo_open=True, or_none=True)
    coef_kw = dict(w=w, c1=c1, c2=c2, w_max=w_max, w_min=w_min)
    coefficients(schedule, 1, max_iter, **coef_kw)
    sizes, ends = rung_plan(n, max_iter, len(hs) + 1, float(eta), split)
    if topology == "ring" and 2 * ring_k + 1 > sizes[-1]:
        raise ValueError(
            f"ring_k: {ring_k} neighbours per side need at least {2 * ring_k + 1} particles; the last rung "
            f"has {sizes[-1]} (population {n}, eta {eta})"
        )
    tracker, rng, X = start_run(
        b, n, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    last = len(ends) - 1
    costs_by_rung = [at_horizon(cost, h) for h in hs] + [cost]
    evaluators = [PopulationEvaluator(c, dim, executor=executor, map=map, n_chunks=n_chunks)
                  for c in costs_by_rung]  # fmt: skip
    lo, hi = b.lo, b.hi
    vmax = None if vmax_frac is None else vmax_frac * b.width
    options = dict(
        population=n, max_iter=max_iter, horizons=hs, full_seconds=full, eta=float(eta),
        split=None if split is None else [float(v) for v in split], schedule=schedule, topology=topology,
        ring_k=ring_k, vmax_frac=vmax_frac, boundary=boundary, target=target, stall_iter=stall_iter, tol=tol,
        **{k: v for k, v in coef_kw.items() if v is not None},
    )  # fmt: skip
    count = [0]

    def rung_of(iteration: int) -> int:
        return next(r for r, e in enumerate(ends) if iteration <= e)

    def enter(r: int) -> None:
        # target and stall only on the full horizon
        tracker.target = None if (r < last or target is None) else float(target)
        tracker.stall_iter = stall_iter if r == last else None

    def evaluate(r: int, Y: np.ndarray) -> np.ndarray:
        c = evaluators[r](Y)
        count[0] += Y.shape[0]
        return c

    def promote(r: int, V: np.ndarray, P: np.ndarray, Pc: np.ndarray) -> tuple[np.ndarray, ...]:
        keep = np.argsort(Pc, kind="stable")[: sizes[r]]
        X, V = P[keep].copy(), V[keep].copy()
        tracker.rebase()
        enter(r)
        costs = evaluate(r, X)
        return X, V, X.copy(), costs.copy(), costs

    def snapshot() -> dict[str, Any]:
        return {"X": X.copy(), "V": V.copy(), "P": P.copy(), "Pc": Pc.copy(), "rng": rng.bit_generator.state}

    tracker.checkpoints("halving", seed, options, snapshot)
    try:
        if resume is None:
            V = rng.uniform(lo - X, hi - X)
            if vmax is not None:
                np.clip(V, -vmax, vmax, out=V)
            enter(0)
            costs = evaluate(0, X)
            P, Pc = X.copy(), costs.copy()
            stop = tracker.step(P, Pc, count[0], costs)
        else:
            saved = tracker.restore(resume)
            m = sizes[rung_of(tracker.iteration)]
            X, V, P = (saved_array(saved, k, (m, dim)) for k in ("X", "V", "P"))
            Pc = saved_array(saved, "Pc", (m,))
            rng.bit_generator.state = saved["rng"]
            count[0] = tracker.n_evaluations
            enter(rung_of(tracker.iteration))
            stop = tracker.resume()
        while stop is None:
            k = tracker.iteration + 1
            r = rung_of(k)
            if r > rung_of(k - 1):
                X, V, P, Pc, costs = promote(r, V, P, Pc)
            else:
                coef = coefficients(schedule, k, max_iter, **coef_kw)
                X, V = move(X, V, P, Pc, rng, coef, topology=topology, ring_k=ring_k, vmax=vmax, lo=lo,
                            hi=hi, boundary=boundary)
                costs = evaluate(r, X)
                keep_better(P, Pc, X, costs)
            stop = tracker.step(P, Pc, count[0], costs)
            if stop == STOP_CALLBACK and r < last:
                # asked to stop early: confirm the best on the full horizon (callback already answered)
                tracker.callback = None
                X, V, P, Pc, costs = promote(last, V, P, Pc)
                tracker.step(P, Pc, count[0], costs)
                tracker.callback = callback
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("halving", seed, count[0], stop, options)
