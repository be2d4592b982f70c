"""Particle swarm optimisation (our own: pyswarms is unmaintained and has known defects).

Update rule (inertia form, Shi and Eberhart 1998), per particle i and dimension d, with fresh
``r1, r2 ~ U(0, 1)`` per particle and dimension::

    v <- w(k) v + c1 r1 (pbest_i - x_i) + c2 r2 (lbest_i - x_i)
    v <- clip(v, -V_max, V_max)                       (V_max = vmax_frac * (hi - lo) per dimension)
    x <- x + v, then the bounds are enforced ("reflect" or "clip")

(``draws="particle"``: one ``r1`` and one ``r2`` per particle and move, shared by its dimensions, as the
position-domain peer study writes the rule.) The initial velocities are uniform within the box's reach
(``init_velocity="uniform"``, ``v ~ U(lo - x, hi - x)``) or zero (``"zero"``, the peer studies'
assumption).

``lbest_i`` is the swarm's best point (``topology="gbest"``) or the best personal best among particle i and
its ``ring_k`` neighbours on each side of a ring (``topology="ring"``, the lbest topology).

Schedules of (w, c1, c2), see :func:`coefficients`:

- ``"constriction"``: Clerc and Kennedy (2002) constriction, chi = 0.7298 with phi = 4.1, written in the
  equivalent inertia form w = chi = 0.7298, c1 = c2 = chi * 2.05 = 1.49618.
- ``"spso2011"``: the SPSO-2011 coefficients w = 1/(2 ln 2) ~ 0.7213, c1 = c2 = 0.5 + ln 2 ~ 1.1931 (only
  the coefficients: the update is the one above, not SPSO-2011's hypersphere sampling or random topology).
- ``"linear"``: w(k) = w_max - (w_max - w_min) k / max_iter for iteration k (default 0.9 -> 0.4, so
  w(max_iter) = w_min), c1 = c2 = 2.0 unless given.
- ``"constant"``: w, c1, c2 as given (defaults 0.7298, 1.49618, 1.49618).
- ``"alpha-linear"``: the position-domain peer study's eq. 14-15, the inertia tied to c1 and c2 (given):
  ``w^k = w_a + (w_b - w_a) (k - 1) / K`` for the k-th move (k = 1 .. K, K = max_iter - 1 moves after the
  initial swarm), ``w_a = 1 - eps``, ``w_b = (c1 + c2) / 2 - 1 + eps`` (``eps`` default 0.01). With
  c1 = 0.5, c2 = 1.0 it runs from 0.99 to -0.199 at k = 30: negative at the end, as written.

Reproducibility: all random numbers come from one ``numpy.random.Generator(seed)`` drawn in a fixed order,
independent of how the cost evaluations are spread over an executor, so the same seed gives a bit-identical
run with or without an executor (for a cost function that evaluates each row independently). A run
interrupted by a :class:`KeyboardInterrupt` and continued with ``resume=`` gives the same run too (see
:mod:`tuning.optimizer`): the checkpoint holds the positions, velocities, personal bests and the
generator's state.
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
    check_choice,
    check_int,
    check_real,
    saved_array,
    start_run,
)

__all__ = [
    "pso", "move", "keep_better", "coefficients", "SCHEDULES", "TOPOLOGIES", "BOUNDARIES", "reflect", "clip",
]

SCHEDULES = ("constriction", "spso2011", "linear", "constant", "alpha-linear")
TOPOLOGIES = ("gbest", "ring")
BOUNDARIES = ("reflect", "clip")
DRAWS = ("dimension", "particle")
INIT_VELOCITIES = ("uniform", "zero")

CONSTRICTION_W = 0.7298
CONSTRICTION_C = 1.49618
SPSO2011_W = 1.0 / (2.0 * math.log(2.0))
SPSO2011_C = 0.5 + math.log(2.0)


def coefficients(
    schedule: str,
    iteration: int,
    max_iter: int,
    *,
    w: float | None = None,
    c1: float | None = None,
    c2: float | None = None,
    w_max: float = 0.9,
    w_min: float = 0.4,
    eps: float | None = None,
) -> tuple[float, float, float]:
    """Return (w, c1, c2) used for the velocity update that produces iteration ``iteration``.

    Parameters
    ----------
    schedule : {"constriction", "spso2011", "linear", "constant"}
        See the module docstring.
    iteration : int
        Iteration index k, 1 <= k <= max_iter (iteration 1 is the initial swarm, so updates use k >= 2).
    max_iter : int
        Iteration budget.
    w, c1, c2 : float, optional
        Only for ``"constant"`` (all three) and ``"linear"`` (c1, c2); the fixed schedules reject them.
    w_max, w_min : float
        End points of the ``"linear"`` schedule.
    eps : float, optional
        The ``"alpha-linear"`` schedule's epsilon, 0 <= eps < 1 (default 0.01).

    Returns
    -------
    tuple of float
        (w, c1, c2).
    """
    check_choice("schedule", schedule, SCHEDULES)
    check_int("max_iter", max_iter, 1)
    check_int("iteration", iteration, 0)
    if eps is not None and schedule != "alpha-linear":
        raise ValueError(f"eps: only the 'alpha-linear' schedule takes eps, not {schedule!r}")
    if schedule == "alpha-linear":
        if w is not None or c1 is None or c2 is None:
            raise ValueError("c1, c2: the 'alpha-linear' schedule needs c1 and c2 (w follows from them), "
                             "not w")
        e = 0.01 if eps is None else float(check_real("eps", eps, 0, 1, hi_open=True))
        a1, a2 = _coef("c1", c1, 0.0), _coef("c2", c2, 0.0)
        w_a, w_b = 1.0 - e, (a1 + a2) / 2.0 - 1.0 + e
        k = min(max(iteration - 1, 1), max(max_iter - 1, 1))  # the move that produces this iteration
        return w_a + (w_b - w_a) * (k - 1) / max(max_iter - 1, 1), a1, a2
    if schedule in ("constriction", "spso2011"):
        given = [n for n, v in (("w", w), ("c1", c1), ("c2", c2)) if v is not None]
        if given:
            raise ValueError(
                f"{given[0]}: the {schedule!r} schedule fixes w, c1, c2; use schedule='constant' to set them"
            )
        if schedule == "constriction":
            return CONSTRICTION_W, CONSTRICTION_C, CONSTRICTION_C
        return SPSO2011_W, SPSO2011_C, SPSO2011_C
    if schedule == "linear":
        if w is not None:
            raise ValueError("w: the 'linear' schedule takes w_max and w_min, not w")
        for name, v in (("w_max", w_max), ("w_min", w_min)):
            if not math.isfinite(v):
                raise ValueError(f"{name}: expected a finite value, got {v}")
        wk = w_max - (w_max - w_min) * min(iteration, max_iter) / max_iter
        return wk, _coef("c1", c1, 2.0), _coef("c2", c2, 2.0)
    if w is not None and not math.isfinite(w):
        raise ValueError(f"w: expected a finite value, got {w}")
    return (
        CONSTRICTION_W if w is None else float(w),
        _coef("c1", c1, CONSTRICTION_C),
        _coef("c2", c2, CONSTRICTION_C),
    )


def _coef(name: str, value: float | None, default: float) -> float:
    return default if value is None else float(check_real(name, value, 0))


def reflect(X: np.ndarray, V: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Fold out-of-bounds components back into [lo, hi] by mirror reflection, in place.

    A component that crossed a wall an odd number of times has its velocity reversed (it now moves the
    other way); any overshoot size is handled (folding with period 2 (hi - lo)).
    """
    out = (X < lo) | (X > hi)
    if not out.any():
        return
    width = np.broadcast_to(hi - lo, X.shape)
    t = X - lo
    k = np.floor(t / width)
    y = t - k * width
    odd = (k % 2) != 0
    y = np.where(odd, width - y, y)
    X[out] = (lo + y)[out]
    V[out & odd] = -V[out & odd]
    np.clip(X, lo, hi, out=X)  # guard against rounding in lo + y


def clip(X: np.ndarray, V: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Clip out-of-bounds components to the nearest wall and zero their velocity, in place."""
    out = (X < lo) | (X > hi)
    np.clip(X, lo, hi, out=X)
    V[out] = 0.0


_BOUNDARY = {"reflect": reflect, "clip": clip}


def _neighbourhood_best(P: np.ndarray, Pc: np.ndarray, topology: str, ring_k: int) -> np.ndarray:
    if topology == "gbest":
        return np.broadcast_to(P[int(np.argmin(Pc))], P.shape)
    n = Pc.size
    offsets = [0] + [s * j for j in range(1, ring_k + 1) for s in (-1, 1)]
    idx = (np.arange(n)[None, :] + np.array(offsets)[:, None]) % n  # (n_offsets, n)
    best = idx[np.argmin(Pc[idx], axis=0), np.arange(n)]
    return P[best]


def move(
    X: np.ndarray,
    V: np.ndarray,
    P: np.ndarray,
    Pc: np.ndarray,
    rng: np.random.Generator,
    coef: tuple[float, float, float],
    *,
    topology: str,
    ring_k: int,
    vmax: np.ndarray | None,
    lo: np.ndarray,
    hi: np.ndarray,
    boundary: str,
    draws: str = "dimension",
) -> tuple[np.ndarray, np.ndarray]:
    """One swarm move (the update rule of the module docstring); return the new positions and velocities.

    Parameters
    ----------
    X, V : ndarray, shape (n, dim)
        Positions and velocities (not modified: the new ones are returned).
    P, Pc : ndarray, shapes (n, dim) and (n,)
        Personal bests and their costs.
    rng : numpy.random.Generator
        Draws ``r1`` then ``r2``, each of shape (n, dim), or (n, 1) with ``draws="particle"``.
    coef : tuple of float
        (w, c1, c2) of this move, see :func:`coefficients`.
    topology, ring_k, boundary, draws
        As in :func:`pso`.
    vmax : ndarray or None
        Velocity clamp per dimension.
    lo, hi : ndarray
        The box.
    """
    wk, c1k, c2k = coef
    n, dim = X.shape
    L = _neighbourhood_best(P, Pc, topology, ring_k)
    shape = (n, dim) if draws == "dimension" else (n, 1)
    r1 = rng.random(shape)
    r2 = rng.random(shape)
    V = wk * V + c1k * r1 * (P - X) + c2k * r2 * (L - X)
    if vmax is not None:
        np.clip(V, -vmax, vmax, out=V)
    X = X + V
    _BOUNDARY[boundary](X, V, lo, hi)
    return X, V


def keep_better(P: np.ndarray, Pc: np.ndarray, X: np.ndarray, costs: np.ndarray) -> None:
    """Replace the personal bests (``P``, ``Pc``, in place) where ``X`` has a strictly lower cost."""
    better = costs < Pc
    P[better] = X[better]
    Pc[better] = costs[better]


def pso(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    n_particles: int = 40,
    max_iter: int = 1000,
    seed: int | None = None,
    schedule: str = "constriction",
    w: float | None = None,
    c1: float | None = None,
    c2: float | None = None,
    w_max: float = 0.9,
    w_min: float = 0.4,
    eps: float | None = None,
    topology: str = "gbest",
    ring_k: int = 1,
    vmax_frac: float | None = 0.5,
    boundary: str = "reflect",
    draws: str = "dimension",
    init_velocity: str = "uniform",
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
    """Minimise a population cost with particle swarm optimisation.

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box; the initial swarm is uniform in it and particles never leave it.
    n_particles : int
        Swarm size (>= 2).
    max_iter : int
        Iteration budget (population evaluations, the initial swarm being iteration 1).
    seed : int, optional
        Seed of the ``numpy.random.Generator``; same seed, same run, bit for bit.
    schedule, w, c1, c2, w_max, w_min, eps
        Coefficient schedule, see :func:`coefficients`.
    topology : {"gbest", "ring"}
        Global best, or lbest on a ring with ``ring_k`` neighbours on each side.
    vmax_frac : float or None
        Velocity clamp ``V_max = vmax_frac * (hi - lo)`` per dimension, 0 < vmax_frac <= 1; None: no clamp.
    boundary : {"reflect", "clip"}
        Mirror back into the box (velocity reversed), or clip to the wall with the clipped velocity zeroed.
    draws : {"dimension", "particle"}
        Fresh ``r1, r2`` per particle and dimension, or per particle (see the module docstring).
    init_velocity : {"uniform", "zero"}
        The initial velocities (see the module docstring).
    target : float, optional
        Stop as soon as the best cost is <= target.
    stall_iter : int, optional
        Stop when the best cost has not improved by more than ``tol`` for ``stall_iter`` iterations.
    tol : float
        Improvement threshold of the stall test.
    init_positions : array_like, shape (m, dim), optional
        Positions of the first m <= n_particles particles (e.g. the starting gains); must lie in the bounds.
    executor, map, n_chunks
        Spread each population evaluation, see :class:`tuning.optimizer.PopulationEvaluator`.
    callback : callable, optional
        Called with a :class:`tuning.optimizer.Progress` after each iteration; returning True stops the run.
    resume : dict, optional
        ``state`` of an interrupted run (:class:`tuning.optimizer.Interrupted`) to continue, with the same
        settings (a differing one is a ValueError naming it).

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
    n = check_int("n_particles", n_particles, 2)
    check_choice("topology", topology, TOPOLOGIES)
    check_choice("boundary", boundary, BOUNDARIES)
    check_choice("draws", draws, DRAWS)
    check_choice("init_velocity", init_velocity, INIT_VELOCITIES)
    check_int("ring_k", ring_k, 1)
    if topology == "ring" and 2 * ring_k + 1 > n:
        raise ValueError(
            f"ring_k: {ring_k} neighbours per side need at least {2 * ring_k + 1} particles, got {n}"
        )
    check_real("vmax_frac", vmax_frac, 0, 1, lo_open=True, or_none=True)
    coef_kw = dict(w=w, c1=c1, c2=c2, w_max=w_max, w_min=w_min, eps=eps)
    coefficients(schedule, 1, max_iter, **coef_kw)  # validate the schedule options up front
    tracker, rng, X = start_run(
        b, n, "n_particles", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)
    lo, hi = b.lo, b.hi
    vmax = None if vmax_frac is None else vmax_frac * b.width

    options = dict(
        n_particles=n, max_iter=max_iter, schedule=schedule, topology=topology, ring_k=ring_k,
        vmax_frac=vmax_frac, boundary=boundary, target=target, stall_iter=stall_iter, tol=tol,
        **{k: v for k, v in coef_kw.items() if v is not None},
    )  # fmt: skip
    # Named only when not the default, so that a checkpoint written before these switches still resumes.
    options.update({k: v for k, v, default in (("draws", draws, DRAWS[0]),
                                                ("init_velocity", init_velocity, INIT_VELOCITIES[0]))
                    if v != default})

    def snapshot() -> dict[str, Any]:
        return {"X": X.copy(), "V": V.copy(), "P": P.copy(), "Pc": Pc.copy(), "rng": rng.bit_generator.state}

    tracker.checkpoints("pso", seed, options, snapshot)
    try:
        if resume is None:
            # The velocities are drawn after the positions in every run, so the stream does not depend on
            # init_positions.
            V = rng.uniform(lo - X, hi - X) if init_velocity == "uniform" else np.zeros_like(X)
            if vmax is not None:
                np.clip(V, -vmax, vmax, out=V)
            costs = evaluate(X)
            P, Pc = X.copy(), costs.copy()
            stop = tracker.step(P, Pc, evaluate.n_evaluations, costs)
        else:
            saved = tracker.restore(resume)
            X, V, P = (saved_array(saved, k, (n, dim)) for k in ("X", "V", "P"))
            Pc = saved_array(saved, "Pc", (n,))
            rng.bit_generator.state = saved["rng"]
            evaluate.n_evaluations = tracker.n_evaluations
            stop = tracker.resume()
        while stop is None:
            coef = coefficients(schedule, tracker.iteration + 1, max_iter, **coef_kw)
            X, V = move(X, V, P, Pc, rng, coef, topology=topology, ring_k=ring_k, vmax=vmax, lo=lo, hi=hi,
                        boundary=boundary, draws=draws)
            costs = evaluate(X)
            keep_better(P, Pc, X, costs)
            stop = tracker.step(P, Pc, evaluate.n_evaluations, costs)
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("pso", seed, evaluate.n_evaluations, stop, options)
