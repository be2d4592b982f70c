"""Covariance matrix adaptation evolution strategy: Hansen's (mu/mu_w, lambda)-CMA-ES, our own.

Adopted because the CMA-type peers (nevergrad CMA and NGOpt, optuna's CMA-ES) beat our PSO, DE and GA on
the tuning cost at equal budgets (issue 13, item 3; ``benchmarks/bench_optimizer_peers.py``). The algorithm
and its default settings are those of N. Hansen, "The CMA Evolution Strategy: A Tutorial" (arXiv:1604.00772,
its notation below): weighted recombination of the mu best of lambda samples, the rank-one update over the
evolution path ``p_c``, the rank-mu update with the negative weights of active CMA (the worst lambda - mu
samples shrink the covariance along their steps, eqs. 49-53; ``active=False`` leaves them out), and
cumulative step-size adaptation (CSA) over the conjugate path ``p_sigma``.

The search runs in the unit box: a point ``x`` of the search space is ``u = (x - lo) / (hi - lo)`` per
dimension, so gains whose ranges differ by orders of magnitude start from one isotropic distribution (the
tutorial's advice to rescale the variables to similar ranges first). Per generation ``g``, with ``C = B D^2
B^T`` (eigendecomposition) and fresh ``z_k ~ N(0, I)`` for ``k = 1 .. lambda``::

    y_k = B D z_k,   u_k = m + sigma y_k                                sampling
    <y>_w = sum_{i <= mu} w_i y_{i:lambda}                               the mu best, ranked by cost
    m <- m + c_m sigma <y>_w
    p_sigma <- (1 - c_sigma) p_sigma + sqrt(c_sigma (2 - c_sigma) mu_eff) C^{-1/2} <y>_w
    h_sigma = [ |p_sigma| / sqrt(1 - (1 - c_sigma)^(2 (g + 1))) < (1.4 + 2 / (n + 1)) E|N(0, I)| ]
    p_c <- (1 - c_c) p_c + h_sigma sqrt(c_c (2 - c_c) mu_eff) <y>_w
    C <- (1 - c_1 - c_mu sum_i w_i + c_1 (1 - h_sigma) c_c (2 - c_c)) C + c_1 p_c p_c^T
         + c_mu sum_{i <= lambda} w_i^o y_{i:lambda} y_{i:lambda}^T
    sigma <- sigma exp((c_sigma / d_sigma) (|p_sigma| / E|N(0, I)| - 1))   (the exponent clipped to [-1, 1])

with the tutorial's defaults (:func:`parameters`, Table 1): ``lambda = 4 + floor(3 ln n)``, ``mu =
floor(lambda / 2)``, ``w_i`` proportional to ``ln((lambda + 1) / 2) - ln i`` (the positive ones summing to
1, the negative ones to ``-min(1 + c_1 / c_mu, 1 + 2 mu_eff^- / (mu_eff + 2), (1 - c_1 - c_mu) / (n c_mu))``,
and ``w_i^o = w_i n / |C^-1/2 y_i|^2`` for those), ``c_m = 1``, and ``c_sigma``,
``d_sigma``, ``c_c``, ``c_1``, ``c_mu`` from ``n`` and ``mu_eff``. ``E|N(0, I)|`` is approximated by
``sqrt(n) (1 - 1/(4 n) + 1/(21 n^2))``. The initial distribution is ``m`` = the first row of
``init_positions`` (the starting gains) or the centre of the box, ``sigma = sigma0`` (a fraction of the
box, default 1/6, the start of optuna's CMA-ES sampler; the tutorial's advice is a quarter to a third of the
domain, which did worse on the tuning cost: ``benchmarks/bench_optimizer_peers.py``, README), ``C = I``.

Bounds: the periodic mirror. The distribution lives in unbounded coordinates; a sample ``u`` is evaluated
at :func:`mirror` ``(u)`` (identity inside ``[0, 1]``, reflected at the walls, period 2), mapped back onto
the box, and the update uses the folded point (``lamarckian=True``, the default: Lamarckian repair, what
nevergrad does with a bounded array under its CMA and NGOpt; the mean, a convex combination of evaluated
points, then stays in the box) or the unfolded sample (``lamarckian=False``: the distribution follows its
own draws, the genotype-phenotype treatment of pycma's ``BoundTransform``, the same folding with quadratic
smoothing at the walls; this module's default before). The repair is what made nevergrad's CMA beat ours
on the tuning cost, whose best gains lie on a wall (joint 2's integral gain near 0): with it our CMA-ES
matches nevergrad's, 2.4 % below the unfolded one over 30 seeds (``benchmarks/bench_optimizer_peers.py``,
README). Its price: folded steps look short to the step-size control, so near a wall sigma shrinks early,
and beside a wall optimum with a curved valley (``tests/tuning/test_tn_cmaes.py``) a run needs several
times the generations of the unfolded distribution, which drifts past the wall and folds onto it exactly;
for long runs on such costs, ``lamarckian=False``.
Folding was chosen over the alternatives because it keeps the ranking honest with nothing to tune:

- clipping alone maps every point beyond a wall onto it, a plateau on which the mean drifts out of the box;
  repairing by clipping needs a penalty with adaptive weights (Hansen et al. 2009) whose scale must follow
  the cost's, and its weights are more state;
- resampling until feasible biases the distribution away from the walls, where an optimum may lie, and
  costs an unbounded number of draws (the ``cmaes`` package under optuna's sampler resamples, then clips).

Every evaluated point lies in the box. An optimum on a wall is approached from inside with the repair, and
from both sides of the fold without it.

Starting gains, ``init_positions``: besides the mean's start, its rows replace the first samples of
generation 1 and are evaluated as given; their steps ``y = (u - m) / sigma`` enter the update clipped in
Mahalanobis norm to ``sqrt(n) + 2 n / (n + 2)`` (Hansen 2011, "Injecting external solutions into CMA-ES";
the first row's step is 0).

House conventions (:mod:`tuning.optimizer`): one iteration is one generation, one population evaluation;
generation 1 is iteration 1, so ``n_evaluations == lambda * n_iterations``. Non-finite costs are +inf and
rank last; ties rank by sample index. There is no CMA-specific termination (tolx, condition number): the
run stops on the common conditions only. Reproducibility: all random numbers come from one
``numpy.random.Generator(seed)``: the uniform initial draw of :func:`tuning.optimizer.start_run` (shared
set-up, not used by CMA-ES), then one ``(lambda, n)`` block of standard normals per generation, independent
of how the cost is spread over an executor. A run interrupted by a :class:`KeyboardInterrupt` and continued
with ``resume=`` gives the same run: the checkpoint holds the distribution after the last update (``m``,
``sigma``, ``C``, both paths, the generation count) and the generator's state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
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
from tuning.surrogate import propose, sample_size

__all__ = ["cmaes", "Parameters", "Distribution", "parameters", "default_population", "mirror",
           "nearest_image", "update"]

SIGMA0 = 1.0 / 6.0  # initial step size, as a fraction of the box (unit-box coordinates)


def default_population(dim: int) -> int:
    """The tutorial's default ``lambda = 4 + floor(3 ln n)`` (6 for n = 2, 9 for the 6 PID gains)."""
    return 4 + int(math.floor(3.0 * math.log(dim)))


@dataclass(frozen=True)
class Parameters:
    """Strategy parameters of the (mu/mu_w, lambda)-CMA-ES: Hansen's tutorial, Table 1, with the negative
    weights of active CMA when :func:`parameters` is asked for them."""

    n: int  #: dimension
    lam: int  #: population size lambda
    mu: int  #: parents, floor(lambda / 2)
    weights: np.ndarray  #: recombination weights w_1 >= ... >= w_mu > 0, summing to 1, shape (mu,)
    mu_eff: float  #: variance effective selection mass, 1 / sum w_i^2
    c_m: float  #: learning rate of the mean (1)
    c_sigma: float  #: cumulation of the step-size path p_sigma
    d_sigma: float  #: damping of the step-size update
    c_c: float  #: cumulation of the rank-one path p_c
    c_1: float  #: learning rate of the rank-one update
    c_mu: float  #: learning rate of the rank-mu update
    chi_n: float  #: E|N(0, I)|, approximated
    #: active CMA: the negative weights of the lambda - mu worst samples (empty when not active), shape
    #: (lambda - mu,), ordered from the (mu + 1)-th best to the worst
    neg_weights: np.ndarray = field(default_factory=lambda: np.zeros(0))


def parameters(n: int, lam: int, active: bool = False) -> Parameters:
    """The default strategy parameters for dimension ``n`` and population ``lam`` (>= 2); ``active``: with
    the tutorial's negative weights for the worst ``lam - mu`` samples (its eqs. 49-53, "active CMA")."""
    mu = lam // 2
    w_all = math.log((lam + 1) / 2.0) - np.log(np.arange(1, lam + 1, dtype=np.float64))
    w = w_all[:mu] / w_all[:mu].sum()
    mu_eff = float(1.0 / np.sum(w * w))
    c_sigma = (mu_eff + 2.0) / (n + mu_eff + 5.0)
    d_sigma = 1.0 + 2.0 * max(0.0, math.sqrt((mu_eff - 1.0) / (n + 1.0)) - 1.0) + c_sigma
    c_c = (4.0 + mu_eff / n) / (n + 4.0 + 2.0 * mu_eff / n)
    alpha_cov = 2.0
    c_1 = alpha_cov / ((n + 1.3) ** 2 + mu_eff)
    rank_mu = alpha_cov * (0.25 + mu_eff + 1.0 / mu_eff - 2.0) / ((n + 2.0) ** 2 + alpha_cov * mu_eff / 2.0)
    c_mu = min(1.0 - c_1, rank_mu)
    chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
    neg = np.zeros(0)
    if active and lam > mu:
        w_neg = w_all[mu:]  # <= 0 (the (mu + 1)-th is 0 for odd lambda)
        mu_eff_neg = float(w_neg.sum() ** 2 / np.sum(w_neg * w_neg)) if np.any(w_neg) else 0.0
        alpha = min(1.0 + c_1 / c_mu, 1.0 + 2.0 * mu_eff_neg / (mu_eff + 2.0),
                    (1.0 - c_1 - c_mu) / (n * c_mu))
        neg = alpha * w_neg / max(float(np.abs(w_neg).sum()), 1e-300)
    w.setflags(write=False)
    neg.setflags(write=False)
    return Parameters(n, lam, mu, w, mu_eff, 1.0, c_sigma, d_sigma, c_c, c_1, c_mu, chi_n, neg)


@dataclass(frozen=True)
class Distribution:
    """The search distribution N(m, sigma^2 C) and its evolution paths, in unit-box coordinates."""

    m: np.ndarray  #: mean, shape (n,)
    sigma: float  #: step size
    C: np.ndarray  #: covariance matrix, symmetric positive definite, shape (n, n)
    p_sigma: np.ndarray  #: conjugate evolution path (step size), shape (n,)
    p_c: np.ndarray  #: evolution path (rank-one update), shape (n,)
    g: int  #: updates made so far (the generation count of h_sigma's correction)

    @classmethod
    def start(cls, m: np.ndarray, sigma0: float) -> Distribution:
        n = m.size
        return cls(m.copy(), float(sigma0), np.eye(n), np.zeros(n), np.zeros(n), 0)

    def eig(self) -> tuple[np.ndarray, np.ndarray]:
        """``B, D`` with ``C = B diag(D)^2 B^T`` (eigenvalues floored at 1e-300 against rounding)."""
        d2, B = np.linalg.eigh(self.C)
        return B, np.sqrt(np.maximum(d2, 1e-300))

    def state(self) -> dict[str, Any]:
        return {"m": self.m.copy(), "sigma": self.sigma, "C": self.C.copy(), "p_sigma": self.p_sigma.copy(),
                "p_c": self.p_c.copy(), "g": self.g}  # fmt: skip

    @classmethod
    def from_state(cls, saved: dict[str, Any], n: int) -> Distribution:
        sigma, g = float(saved["sigma"]), int(saved["g"])
        if not (math.isfinite(sigma) and sigma > 0 and g >= 0):
            raise ValueError(f"resume: the saved sigma = {sigma}, g = {g}; expected sigma > 0 and g >= 0")
        vectors = (saved_array(saved, k, (n,)) for k in ("m", "p_sigma", "p_c"))
        m, p_sigma, p_c = (v.copy() for v in vectors)
        return cls(m, sigma, saved_array(saved, "C", (n, n)).copy(), p_sigma, p_c, g)


def mirror(U: np.ndarray) -> np.ndarray:
    """Fold ``U`` into [0, 1]: the identity inside, mirror reflection at 0 and 1, period 2."""
    t = np.mod(U, 2.0)
    return np.where(t > 1.0, 2.0 - t, t)


def nearest_image(u: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The point nearest ``m``, per coordinate, that :func:`mirror` folds onto ``u`` (in [0, 1]): one of
    ``u + 2k`` and ``2k - u``. A point injected into an unfolded distribution whose mean lies beyond a wall
    enters the update as that image, the step the distribution would have drawn to reach it."""
    shifted = u + 2.0 * np.round((m - u) / 2.0)
    reflected = 2.0 * np.round((m + u) / 2.0) - u
    return np.where(np.abs(shifted - m) <= np.abs(reflected - m), shifted, reflected)


def inject(Y: np.ndarray, D: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Clip injected steps ``Y`` (rows) to Mahalanobis norm ``sqrt(n) + 2 n / (n + 2)`` (Hansen 2011)."""
    n = Y.shape[1]
    limit = math.sqrt(n) + 2.0 * n / (n + 2.0)
    norm = np.linalg.norm((Y @ B) / D, axis=1)
    scale = np.where(norm > limit, limit / np.where(norm > 0, norm, 1.0), 1.0)
    return Y * scale[:, None]


def update(dist: Distribution, Y: np.ndarray, costs: np.ndarray, par: Parameters) -> Distribution:
    """One generation's update (the module docstring) from the steps ``Y`` (lambda, n) and their costs."""
    B, D = dist.eig()
    best = np.argsort(costs, kind="stable")[: par.mu]
    Ysel = Y[best]
    yw = par.weights @ Ysel
    m = dist.m + par.c_m * dist.sigma * yw
    c_s, c_c = par.c_sigma, par.c_c
    p_sigma = (1.0 - c_s) * dist.p_sigma + math.sqrt(c_s * (2.0 - c_s) * par.mu_eff) * (B @ ((yw @ B) / D))
    g = dist.g + 1
    norm_ps = float(np.linalg.norm(p_sigma))
    h_sigma = norm_ps / math.sqrt(1.0 - (1.0 - c_s) ** (2 * g)) < (1.4 + 2.0 / (par.n + 1.0)) * par.chi_n
    p_c = (1.0 - c_c) * dist.p_c + (math.sqrt(c_c * (2.0 - c_c) * par.mu_eff) * yw if h_sigma else 0.0)
    keep = 1.0 - par.c_1 - par.c_mu + (0.0 if h_sigma else par.c_1 * c_c * (2.0 - c_c))
    rank_mu = (Ysel * par.weights[:, None]).T @ Ysel
    if par.neg_weights.size:  # active CMA: the worst steps, rescaled to length sqrt(n), shrink C along them
        order = np.argsort(costs, kind="stable")[par.mu:]
        Yneg = Y[order]
        sq = np.sum(((Yneg @ B) / D) ** 2, axis=1)  # |C^-1/2 y|^2
        w_o = par.neg_weights * par.n / np.maximum(sq, 1e-300)
        rank_mu = rank_mu + (Yneg * w_o[:, None]).T @ Yneg
        keep -= par.c_mu * float(par.neg_weights.sum())
    C = keep * dist.C + par.c_1 * np.outer(p_c, p_c) + par.c_mu * rank_mu
    C = (C + C.T) / 2.0
    # |log change| <= 1 per generation (pycma's max_delta_log_sigma): a covariance grown ill-conditioned
    # over hundreds of generations can make |p_sigma| huge, and exp() overflow
    step = (c_s / par.d_sigma) * (norm_ps / par.chi_n - 1.0)
    sigma = dist.sigma * math.exp(min(1.0, max(-1.0, step)))
    return Distribution(m, sigma, C, p_sigma, p_c, g)


def cmaes(
    cost: CostFunction,
    bounds: Bounds | Sequence[tuple[float, float]],
    *,
    population: int | None = None,
    max_iter: int = 1000,
    seed: int | None = None,
    sigma0: float = SIGMA0,
    active: bool = True,
    surrogate: bool = False,
    lamarckian: bool = True,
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
    """Minimise a population cost with CMA-ES (the algorithm of the module docstring).

    Parameters
    ----------
    cost : CostFunction
        ``cost(X (n, dim)) -> (n,)``; non-finite costs count as +inf.
    bounds : Bounds or sequence of (lo, hi)
        Search box; samples are mirrored into it (module docstring), so every evaluated point lies in it.
    population : int, optional
        lambda, the samples per generation (>= 2); default ``4 + floor(3 ln dim)``. mu = lambda // 2.
    max_iter : int
        Iteration budget (generations, each one population evaluation).
    seed : int, optional
        Seed of the ``numpy.random.Generator``; same seed, same run, bit for bit.
    sigma0 : float
        Initial step size as a fraction of the box width in every dimension, 0 < sigma0 <= 1.
    active : bool
        Active CMA: the worst ``lambda - mu`` samples shrink the covariance along their steps (negative
        recombination weights, Hansen's tutorial eqs. 49-53, as pycma under nevergrad and the ``cmaes``
        package under optuna do by default); False: positive weights only (this module's first default).
    surrogate : bool
        Once per generation, one sample is replaced by the minimiser of a quadratic model of the best
        points so far (:mod:`tuning.surrogate`, what nevergrad's NGOpt adds to CMA-ES in low dimension),
        when the model is trusted; it enters the update as an injected solution (its step clipped).
    lamarckian : bool
        True (default): the update takes each sample as evaluated, folded into the box (Lamarckian repair,
        what nevergrad does with a bounded array; on the tuning cost it matches nevergrad's CMA, but it is
        slow beside an optimum on a wall, module docstring); False: the unfolded sample.
    init_positions : array_like, shape (m, dim), optional
        m <= lambda points inside the bounds (e.g. the starting gains): the first is the mean's start, all
        are evaluated in generation 1. Default: the mean starts at the centre of the box.
    target, stall_iter, tol, executor, map, n_chunks, callback, resume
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
    lam = default_population(dim) if population is None else check_int("population", population, 2)
    check_real("sigma0", sigma0, 0.0, 1.0, lo_open=True)
    tracker, rng, X0 = start_run(
        b, lam, "population", init_positions, seed,
        max_iter=max_iter, target=target, stall_iter=stall_iter, tol=tol, callback=callback,
    )  # fmt: skip
    n_init = 0 if init_positions is None else np.atleast_2d(init_positions).shape[0]
    init = X0[:n_init].copy()  # validated by start_run, exactly as given
    evaluate = PopulationEvaluator(cost, dim, executor=executor, map=map, n_chunks=n_chunks)
    lo, hi, width = b.lo, b.hi, b.width
    for name, flag in (("active", active), ("surrogate", surrogate), ("lamarckian", lamarckian)):
        if not isinstance(flag, bool):
            raise ValueError(f"{name}: expected True or False, got {flag!r}")
    par = parameters(dim, lam, active)
    options = dict(population=lam, max_iter=max_iter, sigma0=sigma0, target=target, stall_iter=stall_iter,
                   tol=tol)  # fmt: skip
    if active:  # named only when on: a checkpoint of the positive-weights default before it still resumes
        options["active"] = True
    if surrogate:  # likewise
        options["surrogate"] = True
    if lamarckian:  # named only when on: a checkpoint of an unfolded run resumes with lamarckian=False
        options["lamarckian"] = True
    k_model = sample_size(dim)
    elite_u, elite_f = np.zeros((0, dim)), np.zeros(0)  # the k_model best points so far (unit box)

    def remember(X: np.ndarray, costs: np.ndarray) -> None:
        nonlocal elite_u, elite_f
        ok = np.isfinite(costs)
        U = np.concatenate([elite_u, (X[ok] - lo) / width])
        F = np.concatenate([elite_f, costs[ok]])
        keep = np.argsort(F, kind="stable")[:k_model]
        elite_u, elite_f = U[keep], F[keep]

    def snapshot() -> dict[str, Any]:
        extra = {"elite_u": elite_u.copy(), "elite_f": elite_f.copy()} if surrogate else {}
        return {**dist.state(), "rng": rng.bit_generator.state, **extra}

    def sample() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A generation: the steps Y, the points X in the box, and the B, D they were drawn with."""
        B, D = dist.eig()
        Y = (rng.standard_normal((lam, dim)) * D) @ B.T
        U = mirror(dist.m + dist.sigma * Y)
        if lamarckian:  # the distribution learns from the points evaluated
            Y = (U - dist.m) / dist.sigma
        X = np.clip(lo + U * width, lo, hi)
        proposal = propose(elite_u, elite_f) if surrogate else None
        if proposal is not None:  # the last sample's place (they are exchangeable)
            u = np.clip(proposal, 0.0, 1.0)
            X[-1] = np.clip(lo + u * width, lo, hi)
            Y[-1] = inject(((nearest_image(u, dist.m) - dist.m) / dist.sigma)[None, :], D, B)[0]
        return Y, X, B, D

    tracker.checkpoints("cmaes", seed, options, snapshot)
    try:
        if resume is None:
            m0 = (init[0] - lo) / width if n_init else np.full(dim, 0.5)
            dist = Distribution.start(m0, sigma0)
            Y, X, B, D = sample()
            if n_init:  # evaluated as given; their steps clipped (the first one's is 0: the mean)
                X[:n_init] = init
                Y[:n_init] = inject(((init - lo) / width - dist.m) / dist.sigma, D, B)
            costs = evaluate(X)
            if surrogate:
                remember(X, costs)
            dist = update(dist, Y, costs, par)
            stop = tracker.step(X, costs, evaluate.n_evaluations)
        else:
            saved = tracker.restore(resume)
            dist = Distribution.from_state(saved, dim)
            rng.bit_generator.state = saved["rng"]
            if surrogate:
                elite_f = saved_array(saved, "elite_f", (-1,)).copy()
                elite_u = saved_array(saved, "elite_u", (elite_f.size, dim)).copy()
            evaluate.n_evaluations = tracker.n_evaluations
            stop = tracker.resume()
        while stop is None:
            Y, X, _, _ = sample()
            costs = evaluate(X)
            if surrogate:
                remember(X, costs)
            dist = update(dist, Y, costs, par)
            stop = tracker.step(X, costs, evaluate.n_evaluations)
    except KeyboardInterrupt as exc:
        raise tracker.interruption(exc) from None
    return tracker.result("cmaes", seed, evaluate.n_evaluations, stop, options)
