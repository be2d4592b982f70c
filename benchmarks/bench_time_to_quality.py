"""Time to quality: today's 30 x 100 PSO tune against the successive-halving PSO (a script, not a test).

For each seed, in one process (so the wall times compare; the machine is shared):

1. the baseline, ``tuning.tune.tune(particles=30, iterations=100, seed=s)`` (what ``dsptwin tune
   --particles 30 --iterations 100 --seed s`` runs): its wall time and final MRSE on the 28 s task;
2. the halving run set up exactly as ``tune`` sets up an optimiser (the same :class:`tuning.tune.LoopCost`
   on the 28 s task with the stability screen, the starting gains evaluated once and put in the initial
   population), with ``minimize("halving", ...)``: its wall time, from building the cost to the result;
3. the confirmation: the halving result's gains simulated again on the full 28 s task
   (:func:`hil.loop.simulate`, the run ``dsptwin simulate`` makes) and their MRSE recomputed from that trace.

It prints the wall-time ratio (halving / baseline) and the MRSE ratio per seed; the goal is a wall-time
ratio <= 0.25 with the MRSE within 5 % of the baseline's.

Usage::

    python benchmarks/bench_time_to_quality.py                         # seed 1 (the CLI's default)
    python benchmarks/bench_time_to_quality.py --seeds 1 2 3 --json runs/ttq.json
    python benchmarks/bench_time_to_quality.py --iterations 60 --horizons 6 12 --eta 2 --schedule spso2011
    python benchmarks/bench_time_to_quality.py --quick                 # smoke: 4 s task, tiny budgets
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware.registry import make_firmware  # noqa: E402
from hil.loop import simulate  # noqa: E402
from plant.robot import PlantParams  # noqa: E402
from safeio import atomic_write  # noqa: E402
from tuning import report  # noqa: E402
from tuning.optimizer import Bounds, minimize  # noqa: E402
from tuning.tune import LoopCost, tune  # noqa: E402


def halving_tune(seed: int, particles: int, iterations: int, seconds: float, horizons: list[float],
                 eta: float, split: list[float] | None, schedule: str) -> tuple[object, float]:
    """The halving run as :func:`tuning.tune.tune` would set it up; returns (OptimizeResult, start cost)."""
    fw = make_firmware("pid", "fixed")
    plant = PlantParams.default()
    lo, hi = fw.gain_bounds
    bounds = Bounds(lo, hi, names=list(fw.gain_names))
    start = fw.default_gains.copy()
    cost = LoopCost(fw, plant, seconds, True, cost="mrse")
    start_cost = float(cost(start[None, :])[0])
    r = minimize("halving", cost, bounds, population=particles, max_iter=iterations, seed=seed,
                 init_positions=start[None, :], horizons=horizons, eta=eta, split=split, schedule=schedule)
    return r, start_cost


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[1])
    ap.add_argument("--seconds", type=float, default=None, help="the full task horizon (default 28, quick 4)")
    ap.add_argument("--particles", type=int, default=30, help="baseline swarm and halving's first rung")
    ap.add_argument("--baseline-iterations", type=int, default=None, help="default 100 (quick 5)")
    ap.add_argument("--iterations", type=int, default=None, help="halving's iterations (default 60, quick 6)")
    ap.add_argument("--horizons", type=float, nargs="*", default=None, help="default 6 12 (quick 1 2)")
    ap.add_argument("--eta", type=float, default=2.0)
    ap.add_argument("--split", type=float, nargs="*", default=None, help="iteration shares per rung")
    ap.add_argument("--schedule", default="constriction",
                    help="halving's PSO coefficients (default constriction, halving's own default)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    q = args.quick
    seconds = args.seconds if args.seconds is not None else (4.0 if q else 28.0)
    base_iters = args.baseline_iterations or (5 if q else 100)
    iters = args.iterations or (6 if q else 60)
    horizons = args.horizons if args.horizons is not None else ([1.0, 2.0] if q else [6.0, 12.0])

    tune("pid", "fixed", particles=2, iterations=1, seconds=1.0)  # load the compiled kernels first
    print(f"# {seconds:g} s task; baseline PSO {args.particles} x {base_iters}; halving {args.particles} "
          f"particles, {iters} iterations, horizons {horizons} + {seconds:g} s, eta {args.eta}, "
          f"split {args.split or 'equal'}, {args.schedule} coefficients", flush=True)
    rows = []
    for seed in args.seeds:
        t0 = time.perf_counter()
        base = tune("pid", "fixed", particles=args.particles, iterations=base_iters, seed=seed,
                    seconds=seconds)
        t_base = time.perf_counter() - t0
        t0 = time.perf_counter()
        r, _ = halving_tune(seed, args.particles, iters, seconds, horizons, args.eta, args.split,
                            args.schedule)
        t_half = time.perf_counter() - t0
        fw, plant = make_firmware("pid", "fixed"), PlantParams.default()
        confirmed = report.summary(simulate(fw, r.best_x, plant, seconds), plant)["mrse_deg"]
        row = {
            "seed": seed, "baseline_mrse": float(base.result.best_cost), "baseline_wall_s": t_base,
            "baseline_evaluations": int(base.result.n_evaluations) + 1,
            "halving_mrse": float(r.best_cost), "halving_confirmed_mrse": float(confirmed),
            "halving_wall_s": t_half, "halving_evaluations": int(r.n_evaluations) + 1,
            "wall_ratio": t_half / t_base, "mrse_ratio": float(confirmed) / float(base.result.best_cost),
            "halving_gains": r.best_x.tolist(),
        }  # fmt: skip
        rows.append(row)
        print(f"  seed {seed}: baseline MRSE {row['baseline_mrse']:.6g} deg in {t_base:.1f} s; halving "
              f"{row['halving_mrse']:.6g} (confirmed {confirmed:.6g}) in {t_half:.1f} s: wall ratio "
              f"{row['wall_ratio']:.3f}, MRSE ratio {row['mrse_ratio']:.4f}", flush=True)
    print()
    print("| seed | baseline MRSE [deg] | baseline wall [s] | halving MRSE, confirmed on the full task [deg] "
          "| halving wall [s] | wall ratio | MRSE ratio |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['seed']} | {row['baseline_mrse']:.6g} | {row['baseline_wall_s']:.1f} | "
              f"{row['halving_confirmed_mrse']:.6g} | {row['halving_wall_s']:.1f} | "
              f"{row['wall_ratio']:.3f} | {row['mrse_ratio']:.4f} |")
    print(f"| median | | | | | {np.median([r['wall_ratio'] for r in rows]):.3f} | "
          f"{np.median([r['mrse_ratio'] for r in rows]):.4f} |")
    if args.json is not None:
        atomic_write(args.json, json.dumps({"settings": vars(args) | {"json": str(args.json)}, "rows": rows},
                                           indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
