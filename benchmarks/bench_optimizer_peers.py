"""Our optimisers against the peers on the tuning cost, at equal evaluation budgets (a script, not a test).

The cost is the one ``dsptwin tune`` minimises (:class:`tuning.tune.LoopCost`: fixed-point PID, MRSE of the
study's task, stability screen on, compiled batched direct loop), over the PID's gain bounds. Every
optimiser runs through :func:`tuning.peers.run_optimizer`: exactly ``--budget`` cost evaluations each, the
population batched, the best cost read from the evaluations themselves (see :mod:`tuning.peers`).

Per optimiser the table gives, over the seeds: the median and the min / IQR / max of the final cost, a 95 %
bootstrap interval of the median, the evaluations needed to reach ``--target`` (median over the seeds that
reached it, and how many did), and the median wall time of a run (cost evaluations included; compare walls
only within one run of this script, the machine is shared). Below it, each of ours against the best peer
(the lowest median of the packages): the ratio of the medians and the two-sided Mann-Whitney U p-value of
the two samples of final costs. The seed-to-seed spread is wide (an IQR of about 1 % of the cost), so ten
seeds resolve differences of the medians of about 1 % only: run 30 seeds to compare optimisers that close.

The cost is deterministic, so a run is a function of (optimiser, seed, budget, population, horizon):
``--load`` reads the ``--json`` files of earlier invocations (more seeds, other optimisers) and tabulates
them together; a run present in two files must agree, or the command refuses.

``--seconds`` shortens the task horizon (cheaper, but a different cost: the full task is 28 s); the header
of the output says which horizon the figures are for.

Usage::

    python benchmarks/bench_optimizer_peers.py --budget 900 --seeds 10 --target 0.0090208 \\
        --json runs/peers-28s.json                            # full task, 10 seeds
    python benchmarks/bench_optimizer_peers.py --seconds 6 --budget 900 --seeds 10   # a 6 s horizon
    python benchmarks/bench_optimizer_peers.py --quick        # smoke: 2 s horizon, 60 evaluations, 2 seeds
    python benchmarks/bench_optimizer_peers.py --load runs/a.json runs/b.json   # tabulate earlier runs
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware.registry import make_firmware  # noqa: E402
from plant.robot import PlantParams  # noqa: E402
from safeio import atomic_write  # noqa: E402
from tuning.optimizer import Bounds  # noqa: E402
from tuning.peers import OPTIMIZERS, available, evaluations_to_reach, run_optimizer  # noqa: E402
from tuning.tune import LoopCost  # noqa: E402

BOOTSTRAP_RESAMPLES = 10_000


def median_interval(costs: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Percentile bootstrap interval of the median of ``costs`` (a fixed generator: the same table each
    time)."""
    rng = np.random.default_rng(0)
    medians = np.median(rng.choice(costs, size=(BOOTSTRAP_RESAMPLES, costs.size)), axis=1)
    lo, hi = np.percentile(medians, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def summarise(records: list[dict], target: float) -> dict:
    """Median, its interval, spread, evaluations to target and wall time of one optimiser's runs."""
    costs = np.array([r["best_cost"] for r in records])
    hits = [evaluations_to_reach(np.array(r["trace"]), target) for r in records]
    reached = [h for h in hits if h is not None]
    q1, q3 = np.percentile(costs, [25, 75])
    ci_lo, ci_hi = median_interval(costs)
    return {
        "median": float(np.median(costs)), "median_ci95": [ci_lo, ci_hi], "costs": costs.tolist(),
        "min": float(costs.min()), "q1": float(q1), "q3": float(q3),
        "max": float(costs.max()), "reached": len(reached), "runs": len(records),
        "evals_to_target": float(np.median(reached)) if reached else None,
        "wall_s": float(np.median([r["wall_s"] for r in records])),
        "evaluations": sorted({r["n_evaluations"] for r in records}),
    }  # fmt: skip


def table(summary: dict[str, dict], target: float) -> str:
    """The markdown table of :func:`summarise` results, best median first."""
    lines = [
        f"| optimiser | median cost (95 % interval) | min / IQR / max "
        f"| evals to {target:.6g} (runs reaching) | median wall [s] |",
        "|---|---|---|---|---|",
    ]
    for name, s in sorted(summary.items(), key=lambda kv: kv[1]["median"]):
        ett = "-" if s["evals_to_target"] is None else f"{s['evals_to_target']:.0f}"
        ci_lo, ci_hi = s["median_ci95"]
        lines.append(
            f"| {OPTIMIZERS[name].label} | {s['median']:.6g} ({ci_lo:.6g}-{ci_hi:.6g}) | {s['min']:.6g} / "
            f"{s['q1']:.6g}-{s['q3']:.6g} / {s['max']:.6g} | {ett} ({s['reached']}/{s['runs']}) "
            f"| {s['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def against_best_peer(summary: dict[str, dict]) -> str:
    """Each of ours against the peer of the lowest median: the ratio of medians and the Mann-Whitney p."""
    from scipy.stats import mannwhitneyu

    peers = [n for n in summary if OPTIMIZERS[n].package is not None]
    ours = [n for n in summary if OPTIMIZERS[n].package is None]
    if not peers or not ours:
        return ""
    best = min(peers, key=lambda n: summary[n]["median"])
    ref = summary[best]
    lines = [f"against the best peer, {OPTIMIZERS[best].label} (median {ref['median']:.6g}, "
             f"{ref['runs']} runs):"]
    for name in sorted(ours, key=lambda n: summary[n]["median"]):
        s = summary[name]
        p = mannwhitneyu(s["costs"], ref["costs"], alternative="two-sided").pvalue
        lines.append(f"  {OPTIMIZERS[name].label}: median {s['median'] / ref['median']:.4f} x, "
                     f"Mann-Whitney p = {p:.3g} ({s['runs']} runs)")
    return "\n".join(lines)


def load_runs(paths: list[Path]) -> tuple[dict, dict[str, list[dict]]]:
    """The settings and the runs of earlier ``--json`` files, merged by (optimiser, seed).

    Raises
    ------
    SystemExit
        Files of different settings (horizon, budget, population), or one run recorded with two results.
    """
    settings: dict | None = None
    merged: dict[str, dict[int, dict]] = {}
    for path in paths:
        data = json.loads(path.read_text())
        these = {k: data[k] for k in ("seconds", "budget", "population")}
        if settings is not None and these != settings:
            raise SystemExit(f"--load: {path} has settings {these}; the first file has {settings}")
        settings = these
        labels = data.get("labels", {})
        for name, recs in data["runs"].items():
            if name not in OPTIMIZERS:
                raise SystemExit(f"--load: {path} has optimiser {name!r}, not one of {list(OPTIMIZERS)}")
            if name not in labels:
                raise SystemExit(f"--load: {path} was written before the files recorded each optimiser's "
                                 f"settings; run it again")
            if labels[name] != OPTIMIZERS[name].label:  # a name whose settings have changed since
                raise SystemExit(f"--load: {path} ran {name!r} as {labels[name]!r}; it is now "
                                 f"{OPTIMIZERS[name].label!r}")
            for rec in recs:
                old = merged.setdefault(name, {}).get(rec["seed"])
                if old is not None and old["best_cost"] != rec["best_cost"]:
                    raise SystemExit(f"--load: {name} seed {rec['seed']} has cost {old['best_cost']!r} in "
                                     f"one file and {rec['best_cost']!r} in {path} (a deterministic cost)")
                merged[name][rec["seed"]] = rec
    assert settings is not None
    return settings, {n: [by_seed[k] for k in sorted(by_seed)] for n, by_seed in merged.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run: 2 s horizon, budget 60, 2 seeds")
    ap.add_argument("--seconds", type=float, default=None, help="task horizon in s (default 28, quick 2)")
    ap.add_argument("--budget", type=int, default=None, help="evaluations per run (default 900, quick 60)")
    ap.add_argument("--population", type=int, default=30, help="population / batch size (default 30)")
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds 0..N-1 (default 10, quick 2)")
    ap.add_argument("--target", type=float, default=None,
                    help="cost to reach (default 1.05 x the best final cost of all runs)")
    ap.add_argument("--optimizers", nargs="*", default=[n for n, s in OPTIMIZERS.items() if not s.variant],
                    choices=list(OPTIMIZERS),
                    help="default: ours and the peers; the variants of ours (pso-*) on request")
    ap.add_argument("--json", type=Path, default=None, help="also write every run (with its trace) here")
    ap.add_argument("--load", type=Path, nargs="+", default=None, metavar="JSON",
                    help="tabulate the runs of earlier --json files instead of running")
    args = ap.parse_args(argv)
    if args.load is not None:
        settings, records = load_runs(args.load)
        print(f"# fixed-point PID, {settings['seconds']:g} s horizon, budget {settings['budget']} "
              f"evaluations, population {settings['population']}; runs from {len(args.load)} file(s)")
        report(records, args.target)
        return 0
    seconds = args.seconds if args.seconds is not None else (2.0 if args.quick else 28.0)
    budget = args.budget if args.budget is not None else (60 if args.quick else 900)
    n_seeds = args.seeds if args.seeds is not None else (2 if args.quick else 10)
    missing = [n for n in args.optimizers if not available(n)]
    if missing:
        ap.error(f"not installed: {missing}; install the bench extra (pip install -e '.[bench]')")
    warnings.filterwarnings("ignore", module="nevergrad|optuna|cma")

    fw = make_firmware("pid", "fixed")
    plant = PlantParams.default()
    lo, hi = fw.gain_bounds
    bounds = Bounds(lo, hi, names=list(fw.gain_names))
    cost = LoopCost(fw, plant, seconds, True)
    t0 = time.perf_counter()
    cost(np.atleast_2d(fw.default_gains))  # load the compiled kernels before any timing
    print(f"# fixed-point PID, {seconds:g} s horizon, budget {budget} evaluations, population "
          f"{args.population}, seeds 0..{n_seeds - 1}; kernels ready in {time.perf_counter() - t0:.1f} s",
          flush=True)
    records: dict[str, list[dict]] = {}
    for name in args.optimizers:
        records[name] = []
        for seed in range(n_seeds):
            r = run_optimizer(name, cost, bounds, budget=budget, population=args.population, seed=seed)
            if r.n_evaluations != budget:
                raise RuntimeError(f"{name} seed {seed}: spent {r.n_evaluations} evaluations, not {budget}")
            records[name].append({"seed": seed, "best_cost": r.best_cost, "best_x": r.best_x.tolist(),
                                  "n_evaluations": r.n_evaluations, "n_calls": r.n_calls,
                                  "wall_s": r.wall_s, "trace": r.trace.tolist()})
            print(f"  {name:11s} seed {seed}: {r.best_cost:.6g} in {r.wall_s:.1f} s", flush=True)
    target, summary = report(records, args.target)
    if args.json is not None:
        out = {"seconds": seconds, "budget": budget, "population": args.population, "seeds": n_seeds,
               "target": target, "summary": summary, "runs": records,
               "labels": {name: OPTIMIZERS[name].label for name in records}}
        atomic_write(args.json, json.dumps(out, indent=1) + "\n")
    return 0


def report(records: dict[str, list[dict]], target: float | None) -> tuple[float, dict[str, dict]]:
    """Print the table and the comparison with the best peer; the target used and the summaries."""
    if target is None:
        target = 1.05 * min(rec["best_cost"] for recs in records.values() for rec in recs)
    summary = {name: summarise(recs, target) for name, recs in records.items()}
    print()
    print(table(summary, target))
    print()
    print(against_best_peer(summary))
    return target, summary


if __name__ == "__main__":
    raise SystemExit(main())
