"""Pacing of the HIL loop: lockstep (as fast as possible, deterministic) or wall-clock real time.

:class:`Realtime` starts tick ``k`` at ``t0 + k * period`` with a sleep/busy-wait hybrid (sleep until
``spin_s`` before the deadline, then spin on ``time.perf_counter``), records each tick's lateness (start time
minus deadline) in a preallocated array, and counts overruns: ticks whose work ended after the next tick's
deadline. Like a real-time target's overload handler, the run stops once the overruns exceed the budget.
Ticks are never skipped: simulated time stays ``k * period``.
"""

from __future__ import annotations

import gc
import math
import os
import time

import numpy as np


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

    def stop(self) -> None:
        """End of the run."""
        self.elapsed = time.perf_counter() - self.t0

    def summary(self, ticks: int) -> dict:
        """Wall time and ticks per second."""
        rate = ticks / self.elapsed if self.elapsed > 0 else math.inf
        return {"mode": self.mode, "wall_s": self.elapsed, "ticks_per_s": rate}


class Realtime(Lockstep):
    """Wall-clock pacing at ``1 / period`` with lateness statistics and an overrun budget.

    Parameters
    ----------
    n_ticks : int
        Ticks of the run (size of the lateness record).
    period : float
        Tick period (s), > 0.
    overrun_budget : int, optional
        Overruns tolerated before the run is stopped (default: 0.1 % of ``n_ticks``, at least 1).
    spin_s : float
        Busy-wait this long before each deadline (s); the rest is slept.
    rt_priority : int, optional
        Run under ``SCHED_FIFO`` at this priority (1..99) when the OS allows it (Linux, root or
        CAP_SYS_NICE); whether it was applied is in the summary (``rt_scheduler``).
    """

    mode = "realtime"

    def __init__(self, n_ticks: int, period: float = 1e-3, overrun_budget: int | None = None,
                 spin_s: float = 3e-4, rt_priority: int | None = None) -> None:
        if not (isinstance(n_ticks, int) and n_ticks >= 1):
            raise ValueError(f"n_ticks = {n_ticks!r}: must be an integer >= 1")
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period = {period!r}: must be a finite number > 0 s")
        if overrun_budget is None:
            overrun_budget = max(1, n_ticks // 1000)
        if not (isinstance(overrun_budget, int) and overrun_budget >= 0):
            raise ValueError(f"overrun_budget = {overrun_budget!r}: must be an integer >= 0")
        if not (math.isfinite(spin_s) and 0 <= spin_s <= period):
            raise ValueError(f"spin_s = {spin_s!r}: must be in [0, period]")
        if rt_priority is not None and not (isinstance(rt_priority, int) and 1 <= rt_priority <= 99):
            raise ValueError(f"rt_priority = {rt_priority!r}: must be an integer in 1..99")
        self.period, self.budget, self.spin = period, overrun_budget, spin_s
        self.rt_priority = rt_priority
        self.rt_scheduler = "default"
        self.lateness = np.zeros(n_ticks, np.float64)
        self.overruns = 0
        self.ticks = 0
        self.stopped_by_overload = False

    def start(self) -> None:
        """Start the clock one period from now; the garbage collector is paused to avoid its pauses."""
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
        """Wait for the deadline of tick ``k`` and record its lateness."""
        deadline = self.t0 + k * self.period
        now = time.perf_counter()
        if deadline - now > self.spin:
            time.sleep(deadline - now - self.spin)
        while (now := time.perf_counter()) < deadline:
            pass
        self.lateness[k] = now - deadline

    def done(self, k: int) -> bool:
        """Tick ``k``'s work finished: count an overrun if it ended past the next deadline.

        Returns False when the overrun budget is exhausted (the run must stop).
        """
        self.ticks = k + 1
        if time.perf_counter() > self.t0 + (k + 1) * self.period:
            self.overruns += 1
            if self.overruns > self.budget:
                self.stopped_by_overload = True
                return False
        return True

    def stop(self) -> None:
        """End of the run: restore the garbage collector."""
        super().stop()
        if self._sched is not None:
            os.sched_setscheduler(0, *self._sched)
        if self._gc:
            gc.enable()

    def summary(self, ticks: int) -> dict:
        """Lateness p50/p99/max (microseconds), overruns and whether the overload handler stopped the run."""
        lat = self.lateness[: self.ticks] * 1e6
        out = super().summary(ticks)
        out.update({
            "lateness_p50_us": float(np.percentile(lat, 50)) if lat.size else 0.0,
            "lateness_p99_us": float(np.percentile(lat, 99)) if lat.size else 0.0,
            "lateness_max_us": float(lat.max()) if lat.size else 0.0,
            "overruns": self.overruns,
            "overrun_fraction": self.overruns / max(1, self.ticks),
            "overrun_budget": self.budget,
            "stopped_by_overload": self.stopped_by_overload,
            "rt_scheduler": self.rt_scheduler,
        })
        return out
