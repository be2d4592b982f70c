"""Robust gains vs no-load gains at every payload, on the study's protocol (prints a table).

Per controller: PSO tunes one gain set at no load (the study's protocol) and one for all payloads at once
(``tune(..., payloads=PAYLOADS, aggregate=...)``), with the same budget and seed; every gain set is then run
unchanged on the full task at each payload, and the MRSE (deg, measured angles, as the study) is printed,
with the mean and the worst over the payloads. A run stopped early (diverged / saturated) prints as
"stopped".

    python benchmarks/robust_vs_noload.py                                  # PID and SMC, PSO 30 x 100, 28 s
    python benchmarks/robust_vs_noload.py --controllers pid --particles 6 --iterations 4 --seconds 4
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from hil.loop import simulate
from plant.robot import PlantParams
from tuning import report
from tuning.study import STUDY_PAYLOADS_KG
from tuning.tune import tune, with_payload


def evaluate(fw, gains: np.ndarray, payloads: tuple[float, ...], seconds: float) -> list[float]:
    """MRSE (deg) of ``gains`` run unchanged at each payload; NaN for a run stopped early."""
    out = []
    for m in payloads:
        plant = with_payload(PlantParams.default(), m)
        trace = simulate(fw, gains, plant, seconds)
        done = trace.stop_reason == "completed"
        out.append(report.trace_metrics(trace, plant).mrse_deg if done else math.nan)
    return out


def run(controllers: list[str], aggregates: list[str], particles: int, iterations: int, seed: int,
        seconds: float, arith: str = "fixed") -> list[dict]:
    """One row per (controller, gain set): the tune's wall time and the MRSE at every payload."""
    rows = []
    for c in controllers:
        kinds = [("no-load", {})] + [(f"robust-{a}", {"payloads": STUDY_PAYLOADS_KG, "aggregate": a})
                                     for a in aggregates]
        for name, extra in kinds:
            t0 = time.perf_counter()
            tr = tune(c, arith, "pso", particles, iterations, seed, 0.0, seconds, **extra)
            wall = time.perf_counter() - t0
            mrse = evaluate(tr.fw, tr.result.best_x, STUDY_PAYLOADS_KG, seconds)
            rows.append({"controller": c, "gains": name, "tune_s": wall, "mrse": mrse,
                         "best_x": tr.result.best_x.copy()})
            print(f"# {c} {name}: tuned in {wall:.0f} s", flush=True)
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    cell = (lambda v: "stopped" if not math.isfinite(v) else f"{v:.4f}")  # noqa: E731
    head = ["controller", "gains", *[f"{1000 * m:.0f} g" for m in STUDY_PAYLOADS_KG], "mean", "worst",
            "tune [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        v = np.array(r["mrse"])
        worst = float(np.max(v)) if np.all(np.isfinite(v)) else math.nan
        mean = float(np.mean(v)) if np.all(np.isfinite(v)) else math.nan
        lines.append("| " + " | ".join([r["controller"].upper(), r["gains"], *map(cell, v), cell(mean),
                                        cell(worst), f"{r['tune_s']:.0f}"]) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="pid,smc")
    ap.add_argument("--aggregates", default="mean", help="comma-separated: mean, max")
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=28.0)
    ap.add_argument("--arith", default="fixed")
    a = ap.parse_args()
    t0 = time.perf_counter()
    rows = run(a.controllers.split(","), a.aggregates.split(","), a.particles, a.iterations, a.seed,
               a.seconds, a.arith)
    print(f"MRSE [deg] on the {a.seconds:g} s task, {a.arith} point, PSO {a.particles} x {a.iterations}, "
          f"seed {a.seed}; robust = one gain set tuned for 0/100/200/300 g at once")
    print(table(rows))
    for r in rows:
        print(f"# {r['controller']} {r['gains']} gains: " + ", ".join(f"{v:.6g}" for v in r["best_x"]))
    print(f"wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
