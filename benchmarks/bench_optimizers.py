"""Benchmark the optimisers on the standard test functions (a script, not a test).

Full run: 30-D Sphere, Rosenbrock, Rastrigin, Griewank, Ackley; 10 seeds; every optimiser gets the same
budget of 200,000 evaluations:

- PSO (constriction, SPSO-2011 coefficients, linear inertia 0.9 -> 0.4 with c1 = c2 = 2): 40 particles x
  5000 iterations, gbest, V_max = 0.5 range, reflecting walls;
- scipy DE (best1bin, F = 0.8, CR = 0.7): population 40 x 5000 iterations, and scipy's default population
  size 15 * dim = 450 x 444 iterations (199,800 evaluations);
- GA (SUS, intermediate crossover, Gaussian mutation, 2 elites): 40 x 5000 iterations (elites are not
  re-evaluated, so it spends slightly fewer evaluations);
- SSO (Cuevas 2013 as the 3-DOF PID peer study states it, PF = 0.7): 40 spiders, with distances in box
  units (the reference) and in the unit box (the common variant); its mating children cost evaluations
  beyond the colony, so the run stops before the iteration that could pass the budget;
- GWO (Mirjalili 2014, a from 2 to 0): 40 wolves x 5000 iterations.

Every minimum but Rosenbrock's lies at the origin, the centre of the box, which flatters optimisers drawn
to the origin (GWO is); ``--shift`` moves each minimum by a fixed random offset of up to 40 % of the
half-range (``f(x - o)``, same minimum value).

Prints a table of median best costs over the seeds and the median wall time per run. One core only: the
BLAS/OpenMP thread counts are pinned to 1 before numpy loads.

Usage::

    python benchmarks/bench_optimizers.py            # full budget (several minutes)
    python benchmarks/bench_optimizers.py --quick    # 40 x 500, 3 seeds
    python benchmarks/bench_optimizers.py --quick --shift   # minima moved off the origin
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tuning.benchfuncs import FUNCTIONS  # noqa: E402
from tuning.gwo import gwo  # noqa: E402
from tuning.optimizer import OptimizeResult, Progress, minimize  # noqa: E402
from tuning.sso import n_females, sso  # noqa: E402

Runner = Callable[..., OptimizeResult]


def within(budget: int, per_iteration: int) -> Callable[[Progress], bool]:
    """Progress callback stopping a run before an iteration of up to ``per_iteration`` evaluations could
    take it past ``budget``."""
    return lambda p: p.n_evaluations + per_iteration > budget


def configs(dim: int, n: int, iters: int, budget: int) -> dict[str, tuple[Runner, dict]]:
    """Optimiser label -> (optimiser, options) for one budget."""
    big = 15 * dim
    # The colony plus at most one child per male (males <= n - floor(0.65 n)).
    sso_cap = dict(population=n, max_iter=iters, callback=within(budget, 2 * n - n_females(n, 1.0)))
    pso, de, ga = (partial(minimize, m) for m in ("pso", "de", "ga"))
    # sso and gwo are called directly until tuning.optimizer registers them (then: partial(minimize, ...)).
    return {
        "PSO constriction": (pso, dict(n_particles=n, max_iter=iters, schedule="constriction")),
        "PSO SPSO-2011": (pso, dict(n_particles=n, max_iter=iters, schedule="spso2011")),
        "PSO linear 0.9-0.4": (pso, dict(n_particles=n, max_iter=iters, schedule="linear")),
        f"DE pop {n}": (de, dict(population=n, max_iter=iters)),
        f"DE pop {big}": (de, dict(population=big, max_iter=budget // big)),
        f"GA pop {n}": (ga, dict(population=n, max_iter=iters)),
        f"SSO pop {n}": (sso, sso_cap),
        f"SSO pop {n} unit-box d": (sso, dict(sso_cap, distance="normalised")),
        f"GWO pop {n}": (gwo, dict(population=n, max_iter=iters)),
    }


SHIFT_SEED = 2024


def shifted(func: Callable[[np.ndarray], np.ndarray], lo: float, hi: float, dim: int) -> Callable:
    """``func(x - o)``, ``o`` uniform in ``[0.4 lo, 0.4 hi]^dim`` (the same offset for every run)."""
    o = np.random.default_rng(SHIFT_SEED).uniform(0.4 * lo, 0.4 * hi, dim)
    return lambda X: func(np.asarray(X) - o)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="40 x 500 iterations, 3 seeds")
    ap.add_argument("--dim", type=int, default=30)
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds (default 10, quick 3)")
    ap.add_argument("--functions", nargs="*", default=list(FUNCTIONS), choices=list(FUNCTIONS))
    ap.add_argument("--shift", action="store_true", help="move every minimum off the origin (see above)")
    ap.add_argument("--json", type=Path, default=None, help="also write all per-seed results here")
    args = ap.parse_args(argv)
    n = 40
    iters = 500 if args.quick else 5000
    seeds = args.seeds if args.seeds is not None else (3 if args.quick else 10)
    budget = n * iters
    table = configs(args.dim, n, iters, budget)
    where = ", minima shifted off the origin" if args.shift else ""
    print(f"# {args.dim}-D, budget {budget} evaluations, {seeds} seeds, one core{where}", flush=True)
    results: dict[str, dict[str, dict]] = {}
    for fname in args.functions:
        bf = FUNCTIONS[fname]
        func = shifted(bf.func, bf.lo, bf.hi, args.dim) if args.shift else bf.func
        results[fname] = {}
        for label, (optimiser, opts) in table.items():
            costs, walls, nevals = [], [], []
            for seed in range(seeds):
                t0 = time.perf_counter()
                r = optimiser(func, bf.bounds(args.dim), seed=seed, **opts)
                walls.append(time.perf_counter() - t0)
                costs.append(r.best_cost)
                nevals.append(r.n_evaluations)
            results[fname][label] = dict(costs=costs, wall_s=walls, n_evaluations=nevals)
            print(
                f"  {fname:10s} {label:24s} median {np.median(costs):.3e}  wall {np.median(walls):.2f} s"
                f"  evals {int(np.median(nevals))}",
                flush=True,
            )
    labels = list(table)
    print()
    print("| function | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for fname, row in results.items():
        print(f"| {fname} | " + " | ".join(f"{np.median(row[lab]['costs']):.3g}" for lab in labels) + " |")
    print(
        "| median wall per run [s] | "
        + " | ".join(
            f"{np.median([t for r in results.values() for t in r[lab]['wall_s']]):.2f}" for lab in labels
        )
        + " |"
    )
    if args.json is not None:
        tmp = args.json.with_suffix(args.json.suffix + ".tmp")
        out = dict(dim=args.dim, budget=budget, seeds=seeds, shift=args.shift, results=results)
        tmp.write_text(json.dumps(out, indent=1))
        tmp.replace(args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
