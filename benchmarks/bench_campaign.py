"""Scale-out figures of campaigns: jobs/s on 1 and 2 workers, scheduler overhead per job, and a 10,000-job
campaign on 64 workers extrapolated from them (prints the figures and the model).

Measured in one process, one after the other, on LocalClusters of 1 and 2 single-threaded worker processes
(numba 1 thread each), warmed first (:class:`tuning.campaign.WarmWorkers`):

- real jobs: the same ``--jobs`` small tunes (:func:`tuning.campaign.run_job`, PSO particles x iterations on
  ``--seconds`` of the task) submitted at once; jobs/s = jobs / (first submit .. last result);
- trivial jobs: ``--trivial`` tasks that return at once: (wall time) / tasks is the scheduler's overhead per
  job (submit, schedule, run, result) when nothing else limits;
- the driver's table write: :func:`tuning.campaign.write_table` of 1,000 and 10,000 rows (the whole table is
  rewritten after every finished job).

Model of the extrapolation (stated with the figures): ``T = T_start + max(N t_job / (W e), N o, D)`` with
``t_job`` the job's time on one worker, ``e`` the parallel efficiency measured here at 2 workers (assumed to
hold per worker on 64 cores, i.e. memory bandwidth and the machine do not degrade it further), ``o`` the
scheduler overhead per job (the scheduler handles jobs one by one, so ``N o`` bounds the campaign from
below whatever ``W``), ``D`` the driver's table rewrites (sum over the jobs of a write of the table so far,
``c N^2 / 2`` with ``c`` the cost per row; they overlap the workers' compute as long as one write, ``c N``,
is shorter than the interval between finished jobs). ``T_start``: cluster start and warm-up, measured here.
``t_job`` is given for this benchmark's job and for the study's tune (PSO 30 x 100 on the 28 s task), the
latter scaled from the job's measured ticks per second per worker.

    python benchmarks/bench_campaign.py                 # ~2 min on 2 cores
    python benchmarks/bench_campaign.py --jobs 12 --trivial 500
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from tempfile import TemporaryDirectory

from distributed import wait

from tuning.campaign import CampaignSpec, ResultsTable, WarmWorkers, cluster_client, run_job, variants, warm


def _noop(i: int) -> int:
    return i


def _spec(n_jobs: int, particles: int, iterations: int, seconds: float) -> CampaignSpec:
    return CampaignSpec.from_text(
        f"[grid]\nseed = {list(range(1, n_jobs + 1))}\n[tune]\ncontroller = \"pid\"\n"
        f"particles = {particles}\niterations = {iterations}\nseconds = {seconds}\n")


def measure(n_workers: int, spec: CampaignSpec, n_trivial: int) -> dict[str, float]:
    """Cluster start + warm-up, real jobs/s and trivial-task overhead on ``n_workers`` workers."""
    jobs = spec.jobs()
    t0 = time.perf_counter()
    with cluster_client(n_workers=n_workers) as client:
        client.register_plugin(WarmWorkers(variants(jobs)), name=WarmWorkers.name)
        client.run(lambda: None)  # every worker up and warmed
        start = time.perf_counter() - t0
        t1 = time.perf_counter()
        futures = [client.submit(run_job, j, key=f"bench-{n_workers}-{j.id}", pure=False) for j in jobs]
        rows = client.gather(futures)
        real = time.perf_counter() - t1
        t2 = time.perf_counter()
        trivial = [client.submit(_noop, i, key=f"noop-{n_workers}-{i}", pure=False) for i in range(n_trivial)]
        wait(trivial)
        over = time.perf_counter() - t2
    return {"workers": n_workers, "start_s": start, "wall_s": real, "jobs_per_s": len(jobs) / real,
            "job_s_mean": sum(r["wall_s"] for r in rows) / len(rows), "overhead_s": over / n_trivial,
            "rows": rows}


def table_write_cost(row: dict) -> dict[int, float]:
    """Seconds to append one row to a table of n rows (rewriting it), for n = 1,000 and 10,000."""
    out = {}
    with TemporaryDirectory() as tmp:
        ResultsTable(Path(tmp), [row]).append(row)  # pyarrow's first write loads its code
        for n in (1000, 10_000):
            table = ResultsTable(Path(tmp), [{**row, "job_id": f"{k:016x}"} for k in range(n)])
            t0 = time.perf_counter()
            table.append({**row, "job_id": "f" * 16})
            out[n] = time.perf_counter() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=24)
    ap.add_argument("--particles", type=int, default=10)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--trivial", type=int, default=1000)
    ap.add_argument("--target-jobs", type=int, default=10_000)
    ap.add_argument("--target-workers", type=int, default=64)
    a = ap.parse_args()
    spec = _spec(a.jobs, a.particles, a.iterations, a.seconds)
    w = warm(variants(spec.jobs()))
    print(f"kernels in this process: {w['compiled']} compiled, {w['loaded']} loaded ({w['seconds']:.1f} s)")
    one = measure(1, spec, a.trivial)
    two = measure(2, spec, a.trivial)
    eff = two["jobs_per_s"] / (2 * one["jobs_per_s"])
    print(f"job: PID fixed, PSO {a.particles} x {a.iterations} on {a.seconds:g} s of the task, "
          f"{a.jobs} jobs per measurement")
    for m in (one, two):
        print(f"  {m['workers']} worker(s): {m['jobs_per_s']:.3f} jobs/s ({m['wall_s']:.1f} s for {a.jobs} "
              f"jobs; mean job {m['job_s_mean']:.3f} s inside the worker); cluster start + warm-up "
              f"{m['start_s']:.1f} s; scheduler overhead {1e3 * m['overhead_s']:.2f} ms per trivial job "
              f"({a.trivial} jobs)")
    print(f"  speed-up 2 vs 1 worker: {two['jobs_per_s'] / one['jobs_per_s']:.2f}x, parallel efficiency "
          f"{100 * eff:.0f} %")
    writes = table_write_cost(one["rows"][0])
    c = writes[10_000] / 10_000
    print(f"  table append (whole-table atomic rewrite): {1e3 * writes[1000]:.0f} ms at 1,000 rows, "
          f"{1e3 * writes[10_000]:.0f} ms at 10,000 rows ({1e6 * c:.1f} us per row)")

    n, workers = a.target_jobs, a.target_workers
    t_job = one["wall_s"] / a.jobs  # one worker, everything included
    ticks = a.particles * a.iterations * round(a.seconds / 1e-3) + round(a.seconds / 1e-3)
    study_ticks = 30 * 100 * 28_000 + 28_000
    t_study = t_job * study_ticks / ticks
    o = max(one["overhead_s"], two["overhead_s"])
    drv = c * n * n / 2
    print(f"extrapolation, {n:,} jobs on {workers} workers: T = T_start + max(N t_job / (W e), N o, D), "
          f"e = {eff:.2f} (measured at 2 workers), o = {1e3 * o:.2f} ms, D = c N^2/2 = {drv:.0f} s "
          f"(one write at N: {c * n:.2f} s), T_start = {two['start_s']:.0f} s")
    for name, tj in (("this benchmark's job", t_job), ("the study's tune (PSO 30 x 100, 28 s)", t_study)):
        compute = n * tj / (workers * eff)
        total = two["start_s"] + max(compute, n * o, drv)
        bound = max((compute, "workers"), (n * o, "scheduler"), (drv, "driver table writes"))[1]
        print(f"  {name}: t_job = {tj:.2f} s on one worker -> {total / 60:.1f} min "
              f"({total / 3600:.2f} h; compute {compute:.0f} s, scheduler {n * o:.0f} s, driver {drv:.0f} s; "
              f"bound by the {bound}; one write {c * n:.2f} s vs a job finishing every "
              f"{tj / (workers * eff):.2f} s)")


if __name__ == "__main__":
    main()
