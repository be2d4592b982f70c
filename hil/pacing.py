"""Pacing of the HIL loop: lockstep (as fast as possible, deterministic) or wall-clock real time.

:class:`Realtime` paces tick ``k`` to a deadline on a grid of period boundaries with a sleep/busy-wait
hybrid (sleep until ``spin_s`` before the deadline, then spin on ``time.perf_counter``), records each tick's
lateness and work time in preallocated arrays, and counts overruns. Like a real-time target's overload
handler, the run stops once the overruns exceed the budget. Simulated time is always ``k * period``: ticks
are never dropped, only the wall-clock schedule may slip.

Definitions (the same for the loop and for the host floor, :func:`measure_host_floor`, which runs the same
pacer with no work):

- deadline of tick ``k``: ``d_k = t0 + (k + m_k) * period``, where ``t0`` is one period after
  :meth:`Realtime.start` and ``m_k`` the periods skipped before tick ``k`` (always 0 under ``catch-up``);
- start of tick ``k``: ``s_k``, the first clock reading at or after ``d_k`` in :meth:`Realtime.wait`
  (the call time itself when ``d_k`` has already passed);
- lateness of tick ``k``: ``s_k - d_k`` (>= 0), under the policy in force;
- end of tick ``k``: ``e_k``, the clock reading in :meth:`Realtime.done`; its work time is ``e_k - s_k``;
- overrun: tick ``k`` overruns when ``e_k > d_k + period``, i.e. it did not finish inside its own period
  slot (under ``catch-up`` the slot ends at the next tick's deadline). With no work, an overrun is a tick
  that started more than one period late. ``overruns_in_wait`` counts the overruns whose tick the pacer
  began to wait for before its deadline and that still started more than a period late: a stall while the
  pacer slept or spun, the floor's kind. The others overran in their own work, or were held past their slot
  by the tick or the preparation before them (a knock-on of a stall there, or a catch-up burst).
- preparation (a node that publishes at the deadline and prepares the next publication in the slack, as a
  HIL plant simulator does: :meth:`Realtime.slack`, :meth:`Realtime.prepared`): its time, from ``e_k`` to
  the end of the preparation, and whether it ended after the next tick's deadline ``d_{k+1}`` (after a
  ``skip`` re-anchor, the re-anchored one). A late preparation delays that tick (its lateness; beyond
  a period, its overrun).
- missed period: its tick overran, or its preparation ended after the next deadline (counted once). This is
  a real-time target's overrun for a step computed ahead ("the step was not done by the next sample hit"):
  ``missed_periods`` and ``missed_fraction`` in the summary, equal to the overruns for a pacer whose node
  prepares nothing (the floor). Overruns measure what the loop does at its instants against the floor's
  stalls; missed periods, whether each period's work ends by the next instant. Stricter than the floor's
  overrun (any overshoot of the next deadline counts, and one long stall can miss two periods), so a ratio
  of missed periods to the floor's overruns bounds what the loop adds from above. A period a node ran
  without its input (a plant on its held command: ``watchdog.pwm_periods_missed``) is not a missed period
  here: the node reports it.

Overrun policies (:data:`OVERRUN_POLICIES`), i.e. what happens to the schedule after a stall:

- ``catch-up``: the deadlines stay at ``t0 + k * period``; after a stall the late ticks run back to back
  until the schedule is caught up, so one stall of ``T`` seconds makes a burst of about
  ``T / (period - work)`` late ticks (and as many overruns).
- ``skip`` (the default, :data:`DEFAULT_OVERRUN_POLICY`): the first tick after a stall runs at once (late);
  if it is a period or more late the schedule is re-anchored, ``m += floor(lateness / period)``, so that the
  next deadline is the next period boundary after its start (the grid keeps its phase) and the skipped
  boundaries are counted (``skipped_periods``). One stall makes one late tick instead of a burst.

Why ``skip`` is the default for the twin: it is what the chip does. A C28x CPU-timer interrupt that fires
while the ISR is still running latches one pending flag, so after an overrun exactly one ISR runs late and
the next ones fall on the timer's grid again; missed timer periods are lost, not replayed back to back. A
catch-up burst, by contrast, sends the other node frames several times faster than the bus schedule, and
turns one host stall into many overruns of the overload budget.
``benchmarks/realtime_pacing.py`` measures both policies against the host floor in one process.

What the pacer does about the host, and what it leaves alone (``benchmarks/realtime_pacing.py`` measures
each choice: ``--spin-study``, ``--host-study``): the garbage collector is paused for the run (its pauses
would be the loop's, not the host's); the lateness and work records are preallocated and touched before
``t0`` (no page faults or allocation of records per tick); the default ``spin_s`` (:data:`SPIN_S`) covers
the bulk of ``time.sleep``'s wake-up overshoot on a virtual machine without spinning the whole period.
Spinning the whole period keeps the core's caches hot (the loop's work runs faster) and wins on an idle
host, but a thread that never sleeps loses the scheduler's wake-up preference, and on a loaded host it is
preempted for whole time slices (and under ``SCHED_FIFO`` the kernel's RT bandwidth limit throttles it).
The switch interval, CPU affinity and timer slack are left alone: the loop runs in a single Python
thread (the switch interval never applies), and neither pinning nor a 1 ns timer slack moved the floor
beyond its run-to-run spread. ``SCHED_FIFO`` (``rt_priority``, when
permitted) is the one host setting that does. A real-time run (:func:`hil.canrun.run_can`,
:func:`hil.canrun.run_node`, the CLI's ``--mode realtime``) keeps the process's BLAS thread pools at one
thread (:func:`quiet_thread_pools`): otherwise the worker threads of numpy's and scipy's
OpenBLAS busy-wait for about 0.1 s after the set-up's calls, as the clock starts.
"""

from __future__ import annotations

import contextlib
import gc
import math
import numbers
import os
import threading
import time
from collections.abc import Iterator

import numpy as np

OVERRUN_POLICIES = ("catch-up", "skip")
"""What the schedule does after a stall (see the module docstring)."""

DEFAULT_OVERRUN_POLICY = "skip"
"""Default policy: one late tick per stall, like a latched timer interrupt on the chip."""

SPIN_S = 3e-4
"""Default busy-wait before each deadline (s); the rest of the wait is slept.

A longer spin catches more of the sleep's wake-up overshoot (better on a quiet host); a shorter one uses less
CPU, which keeps the scheduler's wake-up preference (better on a loaded one). Compare values on a given host
with ``benchmarks/realtime_pacing.py --spin-study``.
"""


@contextlib.contextmanager
def quiet_thread_pools(active: bool = True) -> Iterator[None]:
    """Limit this process's BLAS thread pools to one thread for the block (``threadpoolctl``).

    Why: numpy and scipy each bundle an OpenBLAS with a worker thread per further core, and a worker
    busy-waits before it sleeps. On this 2-core host each worker ran about 0.1 s of CPU right after a node's
    firmware was built (its ``/proc/<pid>/task/*/stat`` times), and a fresh node builds its firmware and its
    plant just before its clock starts. In a diagnostic run of two processes (README), 10 of 13 loop
    overruns came in the first 500 periods, and 2 of 10 with ``OPENBLAS_NUM_THREADS=1``; with this limit
    (and the plant's sample encoded outside its tick, the same round) the two-process overrun ratio to the
    floor went from 3.58 to 1.10 (``benchmarks/realtime_pacing.py --two-process``, README). The loop's
    matrices are a few joints in size: one thread costs them nothing. OpenMP pools (numba's parallel
    layer) are left alone: the loop runs no parallel region.

    The blocks that overlap (the two nodes of a run in two threads of one process, a run inside a CLI
    command) share one limit: every entry also limits the pools loaded since the last one (a command's
    imports load scipy's), and the last block to leave restores every pool it limited to its size before,
    whatever order the blocks leave in and from whichever thread. A limit that another thread sets on a pool
    while a block holds it is not kept. A pool that limits per thread (an OpenBLAS built on OpenMP) is
    limited in the first thread that enters after it was loaded only.

    Parameters
    ----------
    active : bool
        False: do nothing (a lockstep run keeps the pools as they are).
    """
    if not active:
        yield
        return
    _POOLS.enter()
    try:
        yield
    finally:
        _POOLS.leave()


class _SharedPoolLimit:
    """The one-thread limit of :func:`quiet_thread_pools`, counted over the blocks that hold it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._holders = 0
        self._before: dict[str, tuple[object, int]] = {}  # library path -> (its controller, its size before)

    def enter(self) -> None:
        from threadpoolctl import ThreadpoolController  # only a real-time run needs it loaded

        with self._lock:
            pools = ThreadpoolController().select(user_api="blas").lib_controllers
            _release_pool_control(pools)
            for lib in pools:
                if lib.filepath not in self._before:
                    self._before[lib.filepath] = (lib, lib.num_threads)  # saved before it is changed
                    lib.set_num_threads(1)
            self._holders += 1  # once in force: a failed entry holds no count (a later leave restores)

    def leave(self) -> None:
        with self._lock:
            self._holders -= 1
            if self._holders == 0:
                before, self._before = self._before, {}  # a failed restore leaves nothing marked limited
                pools = [lib for lib, _ in before.values()]
                _release_pool_control(pools)
                try:
                    for lib, size in before.values():
                        if size is not None:
                            lib.set_num_threads(size)
                finally:
                    _release_pool_control(pools)


def _release_pool_control(pools: list) -> None:
    """Let this thread set the pools: threadpoolctl (3.8) lets only the first thread that sets a
    process-wide OpenBLAS pool set it again until it is released, and silently ignores the others."""
    for lib in pools:
        release = getattr(lib, "clear_controlling_thread", None)  # absent before threadpoolctl 3.8
        if release is not None:
            release(force=True)


_POOLS = _SharedPoolLimit()


class Lockstep:
    """No wall-clock pacing: each node waits for the other's frame of the same period."""

    mode = "lockstep"

    def start(self) -> None:
        """Start the run (records the wall time)."""
        self.t0 = time.perf_counter()
        self.elapsed = 0.0

    def wait(self, k: int) -> None:
        """Nothing to wait for."""

    def done(self, k: int) -> bool:
        """Tick ``k`` finished; always continue."""
        return True

    def slack(self, k: int) -> float:
        """Seconds a preparation after tick ``k`` may take: unbounded (no wall clock)."""
        return math.inf

    def prepared(self, k: int) -> None:
        """The preparation after tick ``k`` ended (nothing to record)."""

    def stop(self) -> None:
        """End of the run."""
        self.elapsed = time.perf_counter() - self.t0

    def summary(self, ticks: int) -> dict:
        """Wall time and ticks per second."""
        rate = ticks / self.elapsed if self.elapsed > 0 else math.inf
        return {"mode": self.mode, "wall_s": self.elapsed, "ticks_per_s": rate}


def _finite(x: object) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def _percentile_us(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) * 1e6 if x.size else 0.0


class Realtime(Lockstep):
    """Wall-clock pacing at ``1 / period`` with lateness statistics and an overrun budget.

    Deadlines, lateness, overruns and the policies are defined in the module docstring.

    Parameters
    ----------
    n_ticks : int
        Ticks of the run (size of the lateness record), >= 1.
    period : float
        Tick period (s), > 0.
    overrun_budget : int, optional
        Overruns tolerated before the run is stopped (default: 0.1 % of ``n_ticks``, at least 1);
        ``n_ticks`` or more never stops the run.
    spin_s : float
        Busy-wait this long before each deadline (s), in ``[0, period]``; the rest is slept.
    rt_priority : int, optional
        Run under ``SCHED_FIFO`` at this priority (1..99) when the OS allows it (Linux, root or
        CAP_SYS_NICE); whether it was applied is in the summary (``rt_scheduler``). Keep ``spin_s`` well
        below ``period`` then: a FIFO thread that never sleeps is throttled by ``sched_rt_runtime_us``.
    overrun_policy : {"skip", "catch-up"}
        What the schedule does after a stall (see :data:`OVERRUN_POLICIES`).

    Attributes
    ----------
    lateness : ndarray
        Lateness of each tick (s), ``n_ticks`` entries (the first ``ticks`` are valid).
    work : ndarray
        Work time of each tick, from its start to :meth:`done` (s).
    prepare : ndarray
        Time of each tick's preparation, from :meth:`done` to :meth:`prepared` (s; 0 without one).
    prepare_late : int
        Preparations that ended after the next tick's deadline.
    missed : int
        Periods whose tick ended in its slot but whose preparation ended after the next deadline (with
        :attr:`overruns`: the missed periods, ``missed_periods`` in the summary).
    overruns : int
        Ticks that did not finish inside their period slot.
    overruns_in_wait : int
        Of those, the ticks waited for in time that still started more than a period late (module docstring).
    skipped_periods : int
        Period boundaries skipped by re-anchoring (``skip`` only).
    """

    mode = "realtime"

    def __init__(self, n_ticks: int, period: float = 1e-3, overrun_budget: int | None = None,
                 spin_s: float = SPIN_S, rt_priority: int | None = None,
                 overrun_policy: str = DEFAULT_OVERRUN_POLICY) -> None:
        if not (isinstance(n_ticks, int) and n_ticks >= 1):
            raise ValueError(f"n_ticks = {n_ticks!r}: must be an integer >= 1")
        if not (_finite(period) and period > 0):
            raise ValueError(f"period = {period!r}: must be a finite number > 0 s")
        if overrun_budget is None:
            overrun_budget = max(1, n_ticks // 1000)
        if not (isinstance(overrun_budget, int) and overrun_budget >= 0):
            raise ValueError(f"overrun_budget = {overrun_budget!r}: must be an integer >= 0")
        if not (_finite(spin_s) and 0 <= spin_s <= period):
            raise ValueError(f"spin_s = {spin_s!r}: must be in [0, period = {period!r}] s")
        if rt_priority is not None and not (isinstance(rt_priority, int) and 1 <= rt_priority <= 99):
            raise ValueError(f"rt_priority = {rt_priority!r}: must be an integer in 1..99")
        if overrun_policy not in OVERRUN_POLICIES:
            raise ValueError(f"overrun_policy = {overrun_policy!r}: allowed {OVERRUN_POLICIES}")
        self.period, self.budget, self.spin = float(period), overrun_budget, float(spin_s)
        self.rt_priority = rt_priority
        self.overrun_policy = overrun_policy
        self._skip = overrun_policy == "skip"
        self.rt_scheduler = "default"
        self.lateness = np.zeros(n_ticks, np.float64)
        self.work = np.zeros(n_ticks, np.float64)
        self.prepare = np.zeros(n_ticks, np.float64)
        self.prepare_late = self._prepared = 0
        self._end = self._next = 0.0
        self._overran = False
        self.missed = 0
        self.overruns = self.overruns_in_wait = 0
        self._waited = False
        self.skipped_periods = 0
        self.ticks = 0
        self.stopped_by_overload = False
        self._start = 0.0
        self._slot_end = 0.0

    def start(self) -> None:
        """Start the clock one period from now; the garbage collector is paused to avoid its pauses."""
        self.lateness.fill(0.0)  # touch the records' pages now, not on the first write of each page
        self.work.fill(0.0)
        self.prepare.fill(0.0)
        self.overruns = self.skipped_periods = self.ticks = self.prepare_late = self._prepared = 0
        self.overruns_in_wait = 0
        self.missed = 0
        self.stopped_by_overload = False
        self._gc = gc.isenabled()
        gc.disable()
        self._sched = None
        if self.rt_priority is not None and hasattr(os, "sched_setscheduler"):
            try:
                self._sched = (os.sched_getscheduler(0), os.sched_getparam(0))
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
                self.rt_scheduler = f"SCHED_FIFO {self.rt_priority}"
            except OSError:
                self._sched = None  # not permitted: stay on the default scheduler
        super().start()
        self.t0 += self.period

    def wait(self, k: int) -> None:
        """Wait for the deadline of tick ``k``, record its lateness and, under ``skip``, re-anchor."""
        period = self.period
        deadline = self.t0 + (k + self.skipped_periods) * period
        clock = time.perf_counter
        now = clock()
        self._waited = now < deadline  # the tick before (and its preparation) ended in time
        if deadline - now > self.spin:
            time.sleep(deadline - now - self.spin)
        while (now := clock()) < deadline:
            pass
        late = now - deadline
        self.lateness[k] = late
        self._start = now
        self._slot_end = deadline + period
        if late >= period and self._skip:
            self.skipped_periods += int(late / period)  # next deadline: the next boundary after now
        self._next = self.t0 + (k + 1 + self.skipped_periods) * period  # tick k + 1's deadline

    @property
    def tick_start(self) -> float:
        """Clock reading (``time.perf_counter``, s) at which the current tick started: :meth:`wait`'s end."""
        return self._start

    def done(self, k: int) -> bool:
        """Tick ``k``'s work finished: count an overrun if it ended past the end of its period slot.

        Returns False when the overrun budget is exhausted (the run must stop).
        """
        now = time.perf_counter()
        self.ticks = k + 1
        self._end = now
        self.work[k] = now - self._start
        self._overran = now > self._slot_end
        if self._overran:
            self.overruns += 1
            if self._waited and self.lateness[k] > self.period:
                self.overruns_in_wait += 1
            if self.overruns > self.budget:
                self.stopped_by_overload = True
                return False
        return True

    def slack(self, k: int) -> float:
        """Seconds from now until the pacer starts to busy-wait for the deadline of tick ``k + 1`` (0 when
        that is past): how long a preparation after tick ``k`` may wait for input and still end in time."""
        return max(0.0, self._next - self.spin - time.perf_counter())

    def prepared(self, k: int) -> None:
        """The preparation after tick ``k`` ended: record its time, count it late if it ended after the
        next tick's deadline."""
        now = time.perf_counter()
        self.prepare[k] = now - self._end
        self._prepared += 1
        if now > self._next:
            self.prepare_late += 1
            if not self._overran:  # a period is missed once: by its tick or by its preparation
                self.missed += 1

    def stop(self) -> None:
        """End of the run: restore the scheduler and the garbage collector."""
        super().stop()
        if self._sched is not None:
            os.sched_setscheduler(0, *self._sched)
            self._sched = None
        if self._gc:
            gc.enable()

    def summary(self, ticks: int) -> dict:
        """Lateness and work p50/p99/max (microseconds), overruns (and those of a stall in the pacer's wait),
        missed periods, policy and skipped periods.

        Also whether the overload handler stopped the run and which scheduler ran it, and, for a node that
        prepared in the slack, ``prepare_p50_us``, ``prepare_p99_us``, ``prepare_max_us`` and
        ``prepare_late`` (preparations that ended after the next deadline).
        """
        lat = self.lateness[: self.ticks]
        work = self.work[: self.ticks]
        out = super().summary(ticks)
        out.update({
            "lateness_p50_us": _percentile_us(lat, 50),
            "lateness_p99_us": _percentile_us(lat, 99),
            "lateness_max_us": float(lat.max()) * 1e6 if lat.size else 0.0,
            "overruns": self.overruns,
            "overrun_fraction": self.overruns / max(1, self.ticks),
            "overruns_in_wait": self.overruns_in_wait,
            "missed_periods": self.overruns + self.missed,
            "missed_fraction": (self.overruns + self.missed) / max(1, self.ticks),
            "overrun_budget": self.budget,
            "stopped_by_overload": self.stopped_by_overload,
            "rt_scheduler": self.rt_scheduler,
            "overrun_policy": self.overrun_policy,
            "skipped_periods": self.skipped_periods,
            "work_p50_us": _percentile_us(work, 50),
            "work_p99_us": _percentile_us(work, 99),
            "work_max_us": float(work.max()) * 1e6 if work.size else 0.0,
        })
        if self._prepared:
            prep = self.prepare[: self.ticks]
            out.update({"prepare_p50_us": _percentile_us(prep, 50),
                        "prepare_p99_us": _percentile_us(prep, 99),
                        "prepare_max_us": float(prep.max()) * 1e6, "prepare_late": self.prepare_late})
        return out


FLOOR_KEYS = ("seconds", "ticks", "work_s", "overruns", "overruns_in_wait", "overrun_fraction",
              "lateness_p50_us", "lateness_p99_us", "lateness_max_us", "skipped_periods", "overrun_policy",
              "rt_scheduler")
"""Keys of :func:`measure_host_floor`'s result."""


def measure_host_floor(seconds: float = 2.0, period: float = 1e-3, spin_s: float = SPIN_S,
                       rt_priority: int | None = None,
                       overrun_policy: str = DEFAULT_OVERRUN_POLICY, work_s: float = 0.0) -> dict:
    """What the host alone costs real-time pacing: the same :class:`Realtime` pacer with no work per tick
    (or, with ``work_s``, a busy-wait).

    The run never stops on overload (the budget is every tick), so its figures are the floor the HIL loop's
    own ``summary()["pacing"]`` figures can be compared with, measured the same way (module docstring).

    With ``work_s`` > 0 each tick busy-waits that long before it is done: what the host's stalls cost a
    tick of that length that does nothing else. A stall that ends less than a period after the deadline
    overruns such a tick when it ends within ``work_s`` of the period (no work: never). The busy-wait runs
    to a fixed end, so a stall inside it overruns the tick only when the stall itself ends past the slot
    (real work would add the whole stall: the milder case). Beside a loop whose ticks take ``work_s``, it
    tells whether the tick's length explains the loop's overruns beyond the floor's, or what the work does
    in that time (``benchmarks/realtime_pacing.py`` measures both; the loop's preparation in the slack is
    not in it). It is not the floor: a tick that spins lets the CPU halt less often, and a virtual
    machine's stalls come mostly on the wake-up from a halt.

    Parameters
    ----------
    seconds : float
        Length of the measurement (s), at least one period.
    period : float
        Tick period (s), > 0.
    spin_s : float
        Busy-wait before each deadline (s), in ``[0, period]`` (as :class:`Realtime`).
    rt_priority : int, optional
        ``SCHED_FIFO`` priority (1..99) when permitted (as :class:`Realtime`).
    overrun_policy : {"skip", "catch-up"}
        Schedule after a stall (as :class:`Realtime`); compare a loop with the floor of its own policy.
    work_s : float
        Busy-wait this long in each tick (s), in ``[0, period)``; 0: no work (the floor of issue 9).

    Returns
    -------
    dict
        ``seconds`` (paced time, ticks * period), ``ticks``, ``work_s``, ``overruns``, ``overrun_fraction``,
        ``lateness_p50_us``, ``lateness_p99_us``, ``lateness_max_us``, ``skipped_periods``,
        ``overrun_policy`` and ``rt_scheduler`` (:data:`FLOOR_KEYS`).
    """
    if not (_finite(period) and period > 0):
        raise ValueError(f"period = {period!r}: must be a finite number > 0 s")
    if not (_finite(seconds) and seconds >= period):
        raise ValueError(f"seconds = {seconds!r}: must be a finite number >= period = {period!r} s")
    if not (_finite(work_s) and 0 <= work_s < period):
        raise ValueError(f"work_s = {work_s!r}: must be in [0, period = {period!r}) s")
    n = int(round(seconds / period))
    pacer = Realtime(n, period, overrun_budget=n, spin_s=spin_s, rt_priority=rt_priority,
                     overrun_policy=overrun_policy)
    wait, done, clock = pacer.wait, pacer.done, time.perf_counter
    pacer.start()
    try:
        for k in range(n):
            wait(k)
            if work_s:
                end = pacer.tick_start + work_s
                while clock() < end:
                    pass
            done(k)
    finally:
        pacer.stop()
    s = pacer.summary(pacer.ticks)
    figures = {key: s[key] for key in FLOOR_KEYS if key not in ("seconds", "ticks", "work_s")}
    return {"seconds": pacer.ticks * period, "ticks": pacer.ticks, "work_s": float(work_s), **figures}
