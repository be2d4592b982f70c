"""Social spider optimisation (Cuevas, Cienfuegos, Zaldivar and Perez-Cisneros 2013), as the 3-DOF PID peer
study uses it (``reference/peer-3dof-pid-pso-sso.md`` section 6).

The colony of N spiders is split once, at the start, into ``N_f = floor((0.9 - 0.25 U) N)`` females
(``U ~ U(0, 1)`` drawn once: 65 % to 90 % of the colony) and ``N_m = N - N_f`` males; spiders
``0 .. N_f - 1`` are female for the whole run. The initial colony is uniform in the box (iteration 1).
Then each iteration, on the colony of the previous one:

a. Weights ``w_i = (J_i - worst) / (best - worst)`` (best = min J, worst = max J), so ``w`` is in [0, 1].
b. Vibrations ``Vib_ij = w_j exp(-d_ij^2)`` (``d`` the Euclidean distance), from three spiders:
   ``c`` the nearest spider (either sex) heavier than i, ``b`` the heaviest spider, ``f`` the nearest
   female (for males).
c. Female i, with fresh ``alpha, beta, delta, r_m ~ U(0, 1)`` (scalars per spider) and ``rand ~ U(0, 1)``
   per dimension, moves by attraction (``r_m < PF``, sign +1) or repulsion (sign -1)::

       f_i <- f_i +- (alpha Vibc_i (s_c - f_i) + beta Vibb_i (s_b - f_i)) + delta (rand - 1/2)

d. Male i is dominant when ``w_i > median(male weights)``::

       dominant:      m_i <- m_i + alpha Vibf_i (s_f - m_i) + delta (rand - 1/2)
       non-dominant:  m_i <- m_i + alpha (mbar_w - m_i),  mbar_w = sum_h w_h m_h / sum_h w_h over the males

e. All moves of c-d use the colony and weights of a (synchronous); the colony is clipped to the box,
   evaluated (one cost call) and the weights recomputed.
f. Mating, with the mating radius ``r = sum_j (hi_j - lo_j) / (2 dim)``: each dominant male ``g`` (by the
   weights of e) with at least one female within distance ``r`` forms ``T_g`` = those females and itself,
   and makes a child coordinate by coordinate, each copied from a member of ``T_g`` drawn by roulette
   wheel on the weights (they cannot all be 0: a dominant male weighs > 0). The children are evaluated
   together (a second cost call, skipped when there are none); then, in male order, a child strictly
   better than the colony's worst spider replaces it (taking its index and sex), the worst being looked up
   again after each replacement.
g. The best spider ever seen is kept for the result (SSO itself has no memory).

Sources (the reference's tags): N = 20 spiders, 100 iterations and PF = 0.7 (Table 9), the female
fraction (eqs. 32-33), the weights (eq. 34), the vibration (eq. 35), the female and male moves (eqs. 36-37)
and the mating radius (eq. 38) are [paper], read through [Cuevas 2013]; the three vibration sources, the
median dominance test, roulette recombination and the replacement of the worst spider are [Cuevas 2013].
The reference's [ASSUMPTION]s, all taken here, with their alternatives:

- alpha, beta, delta (printed "1") are fresh U(0, 1) draws at each use; the literal constant 1 is the
  alternative.
- alpha, beta, delta are scalars per spider move, ``rand`` is per dimension (alternative: all per dimension).
- best = worst: every weight is 1. A spider with no heavier one (the heaviest) gets ``Vibc = 0``.
- The moves are synchronous (alternative: each spider sees the ones moved before it).
- Distances are in raw box units (``distance="raw"``, the published algorithm). With ranges of hundreds
  ``exp(-d^2)`` is practically 0, so the attraction terms vanish and the progress comes from mating and
  the non-dominant males; ``distance="normalised"`` measures ``d`` (and the mating radius, then 1/2) in
  ``(x - lo) / (hi - lo)`` coordinates, the common variant, a deviation from the reference.

Assumptions of this implementation where the reference is silent:

- Mating as one batch: every child is built from the colony of step e (the reference's "for each
  dominant male ... evaluate" does not say whether a later male sees an earlier child, whose weight is not
  defined until the weights are recomputed); the alternative is one cost call per child with the weights
  recomputed after each replacement. A female "within" the radius is at distance ``<= r``.
- Dominance for mating is tested on the weights of step e (those of a for the moves of d).
- Non-finite costs (+inf after :class:`tuning.optimizer.PopulationEvaluator`) weigh 0, the finite ones are
  scaled between the finite best and worst (the reference gives diverged runs a large penalty cost
  instead); if the males' weights sum to 0, ``mbar_w`` is their plain mean.
- Ties are broken by the lowest index (the heaviest spider, the nearest one, the worst one).
- The iteration convention is the house one (:mod:`tuning.optimizer`): ``max_iter = 100`` (the default,
  the reference's "100 iterations") is the initial colony and 99 iterations a-g; ``max_iter = 101`` gives
  the reference's initial colony plus 100. A run evaluates ``N`` spiders plus its children per iteration,
  so ``n_evaluations >= population * n_iterations``.

Reproducibility: every random number comes from one ``numpy.random.Generator(seed)`` drawn in a fixed
order (the initial colony, ``U``; per iteration ``(r_m, alpha, beta, delta)`` per spider, ``rand`` per
spider and dimension, then one roulette draw per dimension per mating male), independent of how the cost
is spread over an executor. A run interrupted by a :class:`KeyboardInterrupt` and continued with
``resume=`` gives the same run (see :mod:`tuning.optimizer`): the checkpoint holds the colony, its costs,
the number of females and the generator's state.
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

__all__ = ["sso", "weights", "n_females", "mating_radius", "vibrations", "DISTANCES"]

DISTANCES = ("raw", "normalised")


def n_females(n: int, u: float) -> int:
    """Number of females of a colony of ``n`` for the draw ``u ~ U(0, 1)``: ``floor((0.9 - 0.25 u) n)``."""
    return int(math.floor((0.9 - u * 0.25) * n))


def mating_radius(bounds: Bounds, distance: str = "raw") -> float:
    """``r = sum_j (hi_j - lo_j) / (2 dim)``, in the units of ``distance`` (1/2 in the unit box)."""
    check_choice("distance", distance, DISTANCES)
    width = np.ones(bounds.dim) if distance == "normalised" else bounds.width
    return float(np.sum(width) / (2 * bounds.dim))


def weights(costs: np.ndarray) -> np.ndarray:
    """Spider weights ``(J - worst) / (best - worst)`` in [0, 1]: 1 for the best, 0 for the worst.

    Non-finite costs weigh 0 and the finite ones are scaled between the finite extremes; when those are
    equal (or no cost is finite) the weights they define are 1.
    """
    finite = np.isfinite(costs)
    w = np.zeros(costs.size)
    if not finite.any():
        return np.ones(costs.size)
    J = costs[finite]
    best, worst = J.min(), J.max()
    w[finite] = 1.0 if best == worst else (J - worst) / (best - worst)
    return w


def vibrations(
    Z: np.ndarray, w: np.ndarray, n_female: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The three vibrations each spider perceives and their sources.

    Parameters
    ----------
    Z : ndarray, shape (n, dim)
        Spider coordinates the distances are measured in.
    w : ndarray, shape (n,)
        Weights.
    n_female : int
        Spiders ``0 .. n_female - 1`` are female.

    Returns
    -------
    vibc, vibb, vibf : ndarray, shape (n,)
        ``w_j exp(-d_ij^2)`` from the nearest heavier spider (0 when none is heavier), the heaviest spider
        and the nearest female.
    c, b, f : ndarray of int, shape (n,)
        Their indices (``c`` is meaningless where ``vibc = 0`` for want of a heavier spider).
    """
    n = w.size
    diff = Z[:, None, :] - Z[None, :, :]
    d2 = np.sum(diff * diff, axis=2)
    rows = np.arange(n)
    heavier = w[None, :] > w[:, None]  # [i, j]: j is heavier than i
    c = np.argmin(np.where(heavier, d2, np.inf), axis=1)
    vibc = np.where(heavier.any(axis=1), w[c] * np.exp(-d2[rows, c]), 0.0)
    b = np.full(n, int(np.argmax(w)))
    vibb = w[b] * np.exp(-d2[rows, b])
    f = np.argmin(d2[:, :n_female], axis=1)
    vibf = w[f] * np.exp(-d2[rows, f])
    return vibc, vibb, vibf, c, b, f


def _move(
    S: np.ndarray, w: np.ndarray, Z: np.ndarray, n_female: int, pf: float, rng: np.random.Generator
) -> np.ndarray:
    """Steps b-d: the female and male moves of the whole colony (synchronous), before clipping."""
    n, dim = S.shape
    u = rng.random((n, 4))  # r_m, alpha, beta, delta per spider
    noise = rng.random((n, dim)) - 0.5
    r_m, alpha, beta, delta = (u[:, k : k + 1] for k in range(4))
    vibc, vibb, vibf, c, b, f = vibrations(Z, w, n_female)
    new = np.empty_like(S)

    fem = slice(0, n_female)
    Sf = S[fem]
    sign = np.where(r_m[fem] < pf, 1.0, -1.0)  # attraction or repulsion
    pull = alpha[fem] * vibc[fem, None] * (S[c[fem]] - Sf) + beta[fem] * vibb[fem, None] * (S[b[fem]] - Sf)
    new[fem] = Sf + sign * pull + delta[fem] * noise[fem]

    mal = slice(n_female, n)
    Sm, wm = S[mal], w[mal]
    total = wm.sum()
    mean = (wm[:, None] * Sm).sum(axis=0) / total if total > 0 else Sm.mean(axis=0)
    dominant = (wm > np.median(wm))[:, None]
    to_female = Sm + alpha[mal] * vibf[mal, None] * (S[f[mal]] - Sm) + delta[mal] * noise[mal]
    to_mean = Sm + alpha[mal] * (mean - Sm)
    new[mal] = np.where(dominant, to_female, to_mean)
    return new


def _children(
    S: np.ndarray, w: np.ndarray, Z: np.ndarray, n_female: int, radius: float, rng: np.random.Generator
) -> np.ndarray:
    """Step f's recombination: one child per dominant male with a female within ``radius``, shape (m, dim)."""
    n, dim = S.shape
    wm = w[n_female:]
    kids = []
    for g in n_female + np.flatnonzero(wm > np.median(wm)):
        near = np.flatnonzero(np.sqrt(np.sum((Z[:n_female] - Z[g]) ** 2, axis=1)) <= radius)
        if near.size == 0:
            continue
        members = np.append(near, g)
        # Roulette per coordinate. The reference's "all weights 0: uniform" cannot occur: a dominant male
        # weighs more than the median male weight, so more than 0.
        cum = np.cumsum(w[members])
        pick = np.minimum(np.searchsorted(cum, rng.random(dim) * cum[-1], side="right"), members.size - 1)
        kids.append(S[members[pick], np.arange(dim)])
    return np.array(kids).reshape(-1, dim)


def _replace_worst(S: np.ndarray, J: np.ndarray, kids: np.ndarray, kid_costs: np.ndarray) -> None:
    """Step f's replacement, in place: each child in turn replaces the worst spider if strictly better."""
    for x, cost in zip(kids, kid_costs, strict=True):
        worst = int(np.argmax(J))
        if cost < J[worst]:
            S[worst] = x
            J[worst] = cost


def sso(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int = 20,
    max_iter: int = 100,
    seed: int | None = None,
    pf: float = 0.7,
    distance: str = "raw",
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
    """Minimise a population cost with social spider optimisation (the algorithm of the module docstring).

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box; spiders are clipped to it after every move, children lie in it by construction.
    population : int
        Colony size N (>= 2, so there is at least one female and one male); the reference's 20.
    max_iter : int
        Iteration budget (colony evaluations, the initial colony being iteration 1); the reference's 100.
    seed : int, optional
        Seed of the ``numpy.random.Generator``; same seed, same run, bit for bit.
    pf : float
        Probability of a female's attraction move (else repulsion), in [0, 1]; the reference's 0.7.
    distance : {"raw", "normalised"}
        Distances (vibrations and mating radius) in box units (the reference) or in the unit box.
    target, stall_iter, tol, init_positions, executor, map, n_chunks, callback, resume
        As in :func:`tuning.pso.pso` (each iteration is one or two cost calls: the colony, the children).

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
    n = check_int("population", population, 2)
    check_real("pf", pf, 0.0, 1.0)
    check_choice("distance", distance, DISTANCES)
    tracker, rng, S = start_run(
        b, n, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)
    lo, hi, width = b.lo, b.hi, b.width
    normalised = distance == "normalised"
    radius = mating_radius(b, distance)

    def coords(X: np.ndarray) -> np.ndarray:
        return (X - lo) / width if normalised else X

    options = dict(
        population=n, max_iter=max_iter, pf=pf, distance=distance, target=target, stall_iter=stall_iter,
        tol=tol,
    )  # fmt: skip

    def snapshot() -> dict[str, Any]:
        return {"X": S.copy(), "costs": J.copy(), "n_female": n_female, "rng": rng.bit_generator.state}

    tracker.checkpoints("sso", seed, options, snapshot)
    try:
        if resume is None:
            n_female = n_females(n, float(rng.random()))  # drawn after the colony: init_positions-free
            J = evaluate(S)
            stop = tracker.step(S, J, evaluate.n_evaluations)
        else:
            saved = tracker.restore(resume)
            S, J = saved_array(saved, "X", (n, dim)), saved_array(saved, "costs", (n,))
            n_female = int(saved["n_female"])
            if not 1 <= n_female < n:
                raise ValueError(f"resume: the saved n_female = {n_female}; expected 1 to {n - 1}")
            rng.bit_generator.state = saved["rng"]
            evaluate.n_evaluations = tracker.n_evaluations
            stop = tracker.resume()
        while stop is None:
            S = _move(S, weights(J), coords(S), n_female, pf, rng)
            np.clip(S, lo, hi, out=S)
            J = evaluate(S)
            kids = _children(S, weights(J), coords(S), n_female, radius, rng)
            if kids.shape[0]:
                _replace_worst(S, J, kids, evaluate(kids))
            stop = tracker.step(S, J, evaluate.n_evaluations)
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("sso", seed, evaluate.n_evaluations, stop, options)
