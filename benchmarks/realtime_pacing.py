"""Real time, measured honestly: the realtime HIL loop against the host floor, in one process (a script).

For each overrun policy (:data:`hil.pacing.OVERRUN_POLICIES`) and each repetition, in this order:

1. the host floor before: :func:`hil.pacing.measure_host_floor`, the same pacer with no work;
2. the loop: :func:`hil.canrun.run_can` (fixed-point PID, ``mode="realtime"``, over ``--bus``: the twin's
   ``inproc``, the one-process default, or python-can's ``virtual``; an overrun budget that never stops the
   run), its ``summary["pacing"]``;
3. the host floor after (the host's load drifts: the two floors bracket the loop);
4. the work-matched floor: the same pacer, each tick busy-waiting for the loop's median work time
   (``measure_host_floor(work_s=...)``): whether the length of the loop's tick explains its overruns beyond
   the floor's (a stall that ends less than a period after the deadline overruns a tick with work, not an
   empty one), or what the work does in that time (memory, caches). Not the issue's floor: a tick
   that spins does not let the CPU halt as often, and this host stalls mostly on the wake-up from a halt.

and prints the four, and the ratios loop / floor (the mean of the two floors) of the overrun fraction and of
the p99 lateness; the issue-9 targets are at most 1.5 and 2. At the end, per policy: the pooled overrun
fractions and the median p99s over the repetitions, with their ratios and a 95 % confidence interval of each
(:func:`bootstrap_ci`: the repetitions resampled with replacement, so the host's drift between repetitions
counts), and a verdict: the goal is met when the interval lies below the target, missed when it lies above,
and not settled otherwise, or with fewer than :data:`MIN_ROUNDS` repetitions (a bootstrap of a few rounds
spans little more than their range: a 10 s run has 5-15 overruns, and the floor moves within minutes).
Overrun and lateness are defined in :mod:`hil.pacing`; the floor and the loop are measured the same way.
Beside the goal's two ratios, the missed periods of the loop (a tick that overran or a preparation that
ended after the next deadline: :mod:`hil.pacing`) against the floor's overruns, with the same 1.5 target:
a stricter reading than the floor's own overrun (:mod:`hil.pacing`), and without the periods a two-process
plant ran on a held command (printed beside it). The plant prepares in the slack since issue 9's last
round; the overrun ratios measured before it (README) counted the plant's step inside the tick, which the
missed-period ratio comes closest to now.

``--spin-study`` instead compares busy-wait lengths (``spin_s``), floor and loop interleaved (one short run
of each per value and round, so that every value sees the same host load); ``--host-study`` compares host
settings on the floor: the default, the process pinned to one CPU, a 1 ns timer slack.

``--two-process`` runs the loop as two processes instead, one node each (``dsptwin hil-node firmware`` and
``dsptwin hil-node plant``, :func:`hil.canrun.run_node`), over ``--transport``: the twin's ``hostcan``
(:mod:`hil.hostcan`, the default) or python-can's ``udp_multicast`` at hop limit 0
(:data:`hil.bus.UDP_MULTICAST_HOP_LIMIT`); both keep the frames on this host (the kernel here has no vcan).
The plant node paces the loop, so its pacing is the loop's; the floors are measured by this process before
and after, as for one process.

``--bus-study`` compares the one-process buses (``inproc``, ``virtual``) on the lockstep loop: microseconds
per tick, interleaved round by round; the best and the median over the rounds, and the ratio of the bests.

``--transport-study`` measures what a transport alone costs a two-process loop: this process paces a bare
ping-pong (one frame out per tick, wait for a second process's echo) on the same pacer, between floors, per
transport and round; the round trip is the tick's work.

Usage::

    python benchmarks/realtime_pacing.py --seconds 10 --repeat 3
    python benchmarks/realtime_pacing.py --seconds 4 --repeat 40 --policy skip        # ratios with intervals
    python benchmarks/realtime_pacing.py --bus-study --seconds 3 --repeat 5
    python benchmarks/realtime_pacing.py --seconds 10 --policy skip --rt-priority 50
    python benchmarks/realtime_pacing.py --seconds 10 --repeat 3 --policy skip --two-process [--pin]
    python benchmarks/realtime_pacing.py --transport-study --seconds 10 --repeat 2
    python benchmarks/realtime_pacing.py --spin-study --seconds 2 --repeat 5
    python benchmarks/realtime_pacing.py --host-study --seconds 2 --repeat 5
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import functools
import inspect
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from firmware.registry import make_firmware  # noqa: E402
from hil import canrun  # noqa: E402
from hil.bus import IN_PROCESS_INTERFACES, ONE_PROCESS_DEFAULT, open_bus  # noqa: E402
from hil.pacing import OVERRUN_POLICIES, SPIN_S, Realtime, measure_host_floor  # noqa: E402

BUDGET = 10**9
"""Overrun budget of the loop runs: never stop on overload, measure."""

PERIOD_S = 1e-3
"""The loop's period (the study's 1 kHz)."""

BUSY_MAX_S = 0.9 * PERIOD_S
"""Longest busy-wait of the work-matched floor (``measure_host_floor`` needs less than the period)."""

TARGET_OVERRUN_RATIO = 1.5
TARGET_P99_RATIO = 2.0


@contextlib.contextmanager
def pacer_options(**options: object) -> Iterator[dict]:
    """Make :func:`hil.canrun.run_can` build its pacer with ``options`` (policy, spin_s).

    Yields the keyword arguments to pass to ``run_can`` itself: the options it accepts (none today), the
    rest is bound into the ``Realtime`` it builds for the duration of the block.
    """
    accepted = inspect.signature(canrun.run_can).parameters
    direct = {k: v for k, v in options.items() if k in accepted}
    bound = {k: v for k, v in options.items() if k not in accepted}
    original = canrun.Realtime
    if bound:
        canrun.Realtime = functools.partial(original, **bound)
    try:
        yield direct
    finally:
        canrun.Realtime = original


ONE_PROCESS_BUSES = (ONE_PROCESS_DEFAULT, *sorted(IN_PROCESS_INTERFACES - {ONE_PROCESS_DEFAULT}))
"""The buses of the one-process loop (``--bus``), the default of ``dsptwin hil`` without vcan0 first."""
MIN_ROUNDS = 10
"""Repetitions below which :func:`verdict` says ``not settled`` whatever the interval."""


def run_loop(fw: object, seconds: float, bus: str = ONE_PROCESS_BUSES[0], **options: object) -> dict:
    """The realtime loop in one process over ``bus``; its ``summary["pacing"]``."""
    with pacer_options(**options) as kwargs:
        res = canrun.run_can(fw, seconds=seconds, mode="realtime", interface=bus,
                             channel="realtime-pacing", overrun_budget=BUDGET, **kwargs)
    return {**res.summary["pacing"], "ticks": res.summary["ticks"]}


def bus_study(seconds: float, repeat: int) -> None:
    """Lockstep microseconds per tick of the one-process loop per bus, interleaved round by round."""
    fw = make_firmware("pid", "fixed")
    per_tick: dict[str, list[float]] = {b: [] for b in ONE_PROCESS_BUSES}
    for bus in ONE_PROCESS_BUSES:  # warm-up
        canrun.run_can(fw, seconds=0.2, interface=bus, channel="bus-study")
    for _ in range(repeat):
        for bus in ONE_PROCESS_BUSES:
            res = canrun.run_can(fw, seconds=seconds, interface=bus, channel="bus-study")
            per_tick[bus].append(1e6 / res.summary["pacing"]["ticks_per_s"])
    base = min(per_tick[ONE_PROCESS_BUSES[-1]])
    print(f"bus study, lockstep, pid/fixed, {repeat} x {seconds:g} s interleaved (us per tick: best, median)")
    for bus, us in per_tick.items():
        print(f"  {bus:<8} {min(us):6.1f} {statistics.median(us):6.1f} us  ratio to "
              f"{ONE_PROCESS_BUSES[-1]} {min(us) / base:4.2f}")


TWO_PROCESS_CHANNEL = "239.74.163.9"
"""The multicast group of ``--two-process`` (not a default group: a run beside other users of it)."""
TRANSPORTS = ("hostcan", "udp_multicast")
"""The same-host buses of ``--two-process`` and ``--transport-study``; the first is the default."""
PING_ID, ECHO_ID, STOP_ID = 0x10, 0x20, 0x7FF


def _pinned(cpu: int) -> Callable[[], None]:
    return lambda: os.sched_setaffinity(0, {cpu})


def run_two_process(seconds: float, overrun_policy: str, rt_priority: int | None = None,
                    transport: str = TRANSPORTS[0], pin: bool = False) -> dict:
    """The realtime loop as two ``dsptwin hil-node`` processes over ``transport``; the plant's pacing.

    ``pin``: the plant on the first CPU this process may use, the firmware on the second, so that neither
    node's wake-up lands on the other's core and evicts its caches.

    Each node writes to its own temporary files (a node's output never fills a pipe nobody reads); a node
    that fails stops the benchmark with its last error lines, and the firmware is killed and reaped if it
    outlives the plant.
    """
    common = [sys.executable, "-m", "dsptwin.cli", "hil-node", "--mode", "realtime", "--interface",
              transport, "--channel", TWO_PROCESS_CHANNEL, "--seconds", f"{seconds:g}", "--json",
              "--overrun-policy", overrun_policy, "--overrun-budget", str(BUDGET), "--host-floor", "0"]
    if rt_priority is not None:
        common += ["--rt-priority", str(rt_priority)]
    env = _child_env()
    cpus: dict[str, Callable[[], None]] = {}
    if pin:
        allowed = sorted(os.sched_getaffinity(0))
        if len(allowed) < 2:
            raise SystemExit(f"--pin: needs two CPUs, this process may use {allowed}")
        cpus = {"plant": _pinned(allowed[0]), "firmware": _pinned(allowed[1])}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as files:
        out = {(role, kind): files.enter_context(open(Path(tmp) / f"{role}.{kind}", "w"))
               for role in ("firmware", "plant") for kind in ("out", "err")}
        firmware = subprocess.Popen([*common[:4], "firmware", *common[4:]], preexec_fn=cpus.get("firmware"),
                                    stdout=out["firmware", "out"], stderr=out["firmware", "err"], env=env)
        try:
            plant = subprocess.run([*common[:4], "plant", *common[4:]], preexec_fn=cpus.get("plant"),
                                   stdout=out["plant", "out"], stderr=out["plant", "err"], env=env,
                                   timeout=seconds + 120)
            firmware.wait(timeout=60)
        finally:
            if firmware.poll() is None:
                firmware.kill()
                firmware.wait()
        files.close()  # flushed: the nodes have exited
        text = {key: (Path(tmp) / f"{key[0]}.{key[1]}").read_text() for key in out}
    for role, code in (("plant", plant.returncode), ("firmware", firmware.returncode)):
        if code != 0:
            err = text[role, "err"].strip()[-400:]
            raise SystemExit(f"two-process run: the {role} node exited {code}: {err}")
    summary = json.loads(text["plant", "out"].strip().splitlines()[-1])
    return {**summary["pacing"], "ticks": summary["ticks"], "held": summary["watchdog"]["pwm_periods_missed"]}


def _child_env() -> dict[str, str]:
    """This environment, with the project first on the children's import path."""
    path = [str(ROOT), *(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p)]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path)}


def echo(transport: str, channel: str, idle_s: float = 10.0) -> int:
    """The second process of ``--transport-study``: answer each ping frame with an echo frame, until the stop
    frame or ``idle_s`` of silence."""
    bus = open_bus(transport, channel)
    try:
        while (msg := bus.recv(idle_s)) is not None and msg.arbitration_id != STOP_ID:
            if msg.arbitration_id == PING_ID:
                bus.send(can.Message(arbitration_id=ECHO_ID, data=msg.data, is_extended_id=False))
    finally:
        bus.shutdown()
    return 0


def run_ping_pong(seconds: float, transport: str, overrun_policy: str,
                  rt_priority: int | None = None) -> dict:
    """A bare paced ping-pong with an :func:`echo` process: per tick one numbered frame out and its echo
    back, waited for until the end of the tick's slot (a later echo is an overrun, and a stale one is
    discarded by its number); the pacer's summary, with ``lost`` echoes (never back within the slot)."""
    channel = TWO_PROCESS_CHANNEL
    child = None
    bus = open_bus(transport, channel)
    try:
        child = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--echo", transport,
                                  channel], env=_child_env())
        ping = can.Message(arbitration_id=PING_ID, data=bytes(8), is_extended_id=False)
        deadline = time.perf_counter() + 30.0
        while True:  # the echo process is up when it answers
            bus.send(ping)
            msg = bus.recv(0.1)
            if msg is not None and msg.arbitration_id == ECHO_ID:
                break
            if time.perf_counter() > deadline or child.poll() is not None:
                raise SystemExit(f"ping-pong over {transport}: the echo process never answered")
        n = max(1, round(seconds / PERIOD_S))
        pacer = Realtime(n, PERIOD_S, overrun_budget=n, rt_priority=rt_priority,
                         overrun_policy=overrun_policy)
        lost = 0
        pacer.start()
        try:
            for k in range(n):
                pacer.wait(k)
                number = (k + 1).to_bytes(8, "little")  # 0 was the start-up's
                ping.data[:] = number
                bus.send(ping)
                slot_end = time.perf_counter() - pacer.lateness[k] + pacer.period  # its deadline + 1 period
                while True:
                    msg = bus.recv(max(0.0, slot_end - time.perf_counter()))
                    if msg is None:
                        lost += 1
                        break
                    if msg.arbitration_id == ECHO_ID and bytes(msg.data) == number:
                        break
                pacer.done(k)
        finally:
            pacer.stop()
        bus.send(can.Message(arbitration_id=STOP_ID, is_extended_id=False))
    finally:
        bus.shutdown()
        if child is not None:
            try:
                child.wait(timeout=15)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
    return {**pacer.summary(pacer.ticks), "ticks": pacer.ticks, "lost": lost}


def transport_study(policy: str, seconds: float, repeat: int, rt_priority: int | None = None) -> None:
    """Floor, ping-pong, floor per transport, interleaved round by round; ratios pooled."""
    rows: dict[str, dict[str, list]] = {t: {"floor": [], "loop": []} for t in TRANSPORTS}
    for r in range(repeat):
        for transport in TRANSPORTS:
            before = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            pp = run_ping_pong(seconds, transport, policy, rt_priority)
            after = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            print(f"[{r + 1}/{repeat}] {transport}: echoes not back within their slot {pp['lost']}")
            print(line("floor before", before))
            print(line("ping-pong", pp))
            print(line("floor after", after))
            rows[transport]["floor"] += [before, after]
            rows[transport]["loop"].append(pp)
    print(f"transport study, {policy}, {repeat} x {seconds:g} s: a bare two-process ping-pong on the pacer "
          "(work = round trip; overrun %: pooled)")
    for transport, runs in rows.items():
        fl, lp = runs["floor"], runs["loop"]
        f_frac, l_frac = pooled_fraction(fl), pooled_fraction(lp)
        late = sum(s["lost"] for s in lp)
        print(f"  {transport:<14} floor {100 * f_frac:5.3f} % | ping-pong {100 * l_frac:5.3f} % ({late} "
              f"late), ratio {ratio(l_frac, f_frac):5.2f} (<= {TARGET_OVERRUN_RATIO}) | round trip p50 "
              f"{statistics.median(s['work_p50_us'] for s in lp):4.0f} us, p99 "
              f"{statistics.median(s['work_p99_us'] for s in lp):4.0f} us")


def pooled_fraction(runs: list[dict], key: str = "overruns") -> float:
    """``key`` (overruns, missed periods) over all the ticks of ``runs``."""
    return sum(s[key] for s in runs) / sum(s["ticks"] for s in runs)


def ratio(a: float, b: float) -> float:
    """``a / b``; inf when only ``b`` is 0, 1 when both are."""
    if b > 0:
        return a / b
    return 1.0 if a == 0 else math.inf


def line(name: str, s: dict) -> str:
    """One row of figures."""
    text = (f"  {name:<13} overruns {s['overruns']:5d} ({100 * s['overrun_fraction']:5.2f} %)  lateness "
            f"p50 {s['lateness_p50_us']:6.1f}  p99 {s['lateness_p99_us']:6.0f}  "
            f"max {s['lateness_max_us']:6.0f} us  skipped {s['skipped_periods']:5d}")
    if "work_p50_us" in s:
        text += f"  work p50 {s['work_p50_us']:4.0f} p99 {s['work_p99_us']:5.0f} us"
    if "prepare_late" in s:
        text += (f"  prepare p50 {s['prepare_p50_us']:4.0f} p99 {s['prepare_p99_us']:5.0f} us, "
                 f"{s['prepare_late']} late")
    if "held" in s:
        text += f", {s['held']} periods held"
    return text


RATIOS = ("overrun", "p99", "missed")
"""What :func:`pooled_ratios` compares, loop / floor: overruns (the goal's), p99 lateness (the goal's), missed
periods (overruns and late preparations: a real-time target's overrun, :mod:`hil.pacing`)."""


def pooled_ratios(rounds: list[tuple[list[dict], dict]]) -> tuple[float, float, float]:
    """Loop / floor of the pooled overrun fraction (all ticks), of the median p99 lateness and of the pooled
    missed-period fraction (the floor's missed periods are its overruns), over ``rounds`` of (the round's
    floors, its loop run)."""
    floors = [f for fl, _ in rounds for f in fl]
    loops = [lp for _, lp in rounds]
    f_frac, l_frac, l_missed = pooled_fraction(floors), pooled_fraction(loops), \
        pooled_fraction(loops, "missed_periods")
    return (ratio(l_frac, f_frac), ratio(statistics.median(s["lateness_p99_us"] for s in loops),
                                         statistics.median(s["lateness_p99_us"] for s in floors)),
            ratio(l_missed, f_frac))


def bootstrap_ci(rounds: list[tuple[list[dict], dict]], n_resamples: int = 4000, seed: int = 0,
                 level: float = 0.95) -> list[tuple[float, float]]:
    """A percentile bootstrap interval of each of :func:`pooled_ratios`: the rounds resampled with
    replacement (a round keeps its floors with its loop run, so the host's drift between rounds is in the
    interval, and overruns that come in bursts are not taken for independent events)."""
    rng = np.random.default_rng(seed)
    draws = np.array([pooled_ratios([rounds[i] for i in rng.integers(0, len(rounds), len(rounds))])
                      for _ in range(n_resamples)])
    tail = 100 * (1 - level) / 2
    # inverted_cdf: an interval end is one of the resampled ratios (no interpolation between inf and a number)
    return [(float(np.percentile(d, tail, method="inverted_cdf")),
             float(np.percentile(d, 100 - tail, method="inverted_cdf"))) for d in draws.T]


def verdict(interval: tuple[float, float], target: float, rounds: int) -> str:
    """``met`` when the whole interval is at or below ``target``, ``missed`` when above, else (or with
    fewer than :data:`MIN_ROUNDS` ``rounds``) ``not settled``."""
    lo, hi = interval
    if rounds < MIN_ROUNDS:
        return f"not settled (fewer than {MIN_ROUNDS} repetitions)"
    return "met" if hi <= target else "missed" if lo > target else "not settled"


def compare(policies: list[str], seconds: float, repeat: int, rt_priority: int | None = None,
            two_process: bool = False, transport: str = TRANSPORTS[0], pin: bool = False,
            bus: str = ONE_PROCESS_BUSES[0]) -> None:
    """Floor, loop, floor and the work-matched floor for each policy and repetition; ratios per run and
    pooled, with their intervals and verdicts."""
    fw = make_firmware("pid", "fixed")
    if two_process:
        run_two_process(0.2, policies[0], transport=transport, pin=pin)  # warm-up: the nodes' caches
        loop_of = functools.partial(run_two_process, transport=transport, pin=pin)
        where = f"two processes over {transport} (this host only){', pinned' if pin else ''}"
    else:
        run_loop(fw, 0.2, bus)  # warm-up: JIT caches, imports, the bus
        loop_of = functools.partial(run_loop, fw, bus=bus)
        where = f"one process over {bus}"
    pooled: dict[str, dict[str, list]] = {p: {"floor": [], "loop": [], "busy": []} for p in policies}
    print(f"{seconds:g} s per run, period 1 ms, spin_s {SPIN_S * 1e6:.0f} us, pid/fixed, {where}, "
          f"rt_priority {rt_priority}")
    for r in range(repeat):
        for policy in policies:
            before = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            loop = loop_of(seconds, overrun_policy=policy, rt_priority=rt_priority)
            after = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            busy = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority,
                                      work_s=min(loop["work_p50_us"] * 1e-6, BUSY_MAX_S))
            floor_frac = (before["overrun_fraction"] + after["overrun_fraction"]) / 2
            floor_p99 = (before["lateness_p99_us"] + after["lateness_p99_us"]) / 2
            print(f"[{r + 1}/{repeat}] {policy} ({loop['rt_scheduler']})")
            print(line("floor before", before))
            print(line("loop", loop))
            print(line("floor after", after))
            print(line(f"floor, {busy['work_s'] * 1e6:.0f} us", busy))
            print(f"  ratios        overrun fraction {ratio(loop['overrun_fraction'], floor_frac):5.2f} "
                  f"(target <= {TARGET_OVERRUN_RATIO})  p99 {ratio(loop['lateness_p99_us'], floor_p99):5.2f} "
                  f"(target <= {TARGET_P99_RATIO})")
            pooled[policy]["floor"] += [before, after]
            pooled[policy]["loop"].append(loop)
            pooled[policy]["busy"].append(busy)
    print("pooled over the repetitions (overrun fraction: all ticks; p99: median of the runs; 95 % "
          "intervals: the repetitions bootstrapped)")
    for policy, runs in pooled.items():
        fl, lp = runs["floor"], runs["loop"]
        for name, group in (("floor", fl), ("loop", lp)):
            overruns, ticks = sum(s["overruns"] for s in group), sum(s["ticks"] for s in group)
            print(f"  {policy:<9} {name:<5} overruns {overruns:5d} of {ticks:7d} ticks "
                  f"({100 * overruns / ticks:5.3f} %), p99 lateness "
                  f"{statistics.median(s['lateness_p99_us'] for s in group):6.0f} us")
        busy = runs["busy"]
        busy_us = statistics.median(s["work_s"] for s in busy) * 1e6
        print(f"  {policy:<9} work-matched floor overruns {sum(s['overruns'] for s in busy):5d} "
              f"({100 * pooled_fraction(busy):5.3f} %), busy {busy_us:.0f} us per tick (median)")
        in_wait = [sum(s["overruns_in_wait"] for s in group) for group in (fl, lp)]
        print(f"  {policy:<9} overruns of a stall in the pacer's wait: floor {in_wait[0]} "
              f"({100 * pooled_fraction(fl, 'overruns_in_wait'):5.3f} %), loop {in_wait[1]} "
              f"({100 * pooled_fraction(lp, 'overruns_in_wait'):5.3f} %); the loop's others (a stall in "
              f"its work or preparation, or their knock-on) {sum(s['overruns'] for s in lp) - in_wait[1]}")
        late, missed = sum(s["prepare_late"] for s in lp), sum(s["missed_periods"] for s in lp)
        print(f"  {policy:<9} loop  preparations past the next deadline {late}; missed periods {missed}"
              + (f"; periods on a held command (a firmware answer too late) {sum(s['held'] for s in lp)}"
                 if "held" in lp[0] else ""))
        rounds = [(fl[2 * i: 2 * i + 2], loop) for i, loop in enumerate(lp)]
        targets = (TARGET_OVERRUN_RATIO, TARGET_P99_RATIO, TARGET_OVERRUN_RATIO)
        for name, value, interval, target in zip(RATIOS, pooled_ratios(rounds),
                                                 bootstrap_ci(rounds), targets, strict=True):
            print(f"  {policy:<9} {name:<7} ratio {value:5.2f} [{interval[0]:.2f}, {interval[1]:.2f}]: "
                  f"{verdict(interval, target, len(rounds))} (target <= {target})")
        matched = [([b], loop) for b, loop in zip(busy, lp, strict=True)]
        value, interval = pooled_ratios(matched)[0], bootstrap_ci(matched)[0]
        print(f"  {policy:<9} overrun ratio to the work-matched floor {value:5.2f} [{interval[0]:.2f}, "
              f"{interval[1]:.2f}] (1 or less: the tick's length explains the loop's excess; above: what its "
              "work does)")


def spin_study(policy: str, seconds: float, repeat: int, spins: list[float],
               bus: str = ONE_PROCESS_BUSES[0]) -> None:
    """Floor and loop (over ``bus``) per ``spin_s``, interleaved round by round."""
    fw = make_firmware("pid", "fixed")
    run_loop(fw, 0.2, bus)
    rows: dict[float, dict[str, list]] = {s: {"floor": [], "loop": []} for s in spins}
    for _ in range(repeat):
        for spin in spins:
            rows[spin]["floor"].append(measure_host_floor(seconds, spin_s=spin, overrun_policy=policy))
            rows[spin]["loop"].append(run_loop(fw, seconds, bus, spin_s=spin, overrun_policy=policy))
    print(f"spin_s study, {policy}, one process over {bus}, {repeat} x {seconds:g} s interleaved "
          "(overrun %: pooled; p99: median of the runs)")
    for spin, runs in rows.items():
        fl, lp = runs["floor"], runs["loop"]
        f_frac = statistics.fmean(s["overrun_fraction"] for s in fl)
        l_frac = statistics.fmean(s["overrun_fraction"] for s in lp)
        f_p99 = statistics.median(s["lateness_p99_us"] for s in fl)
        l_p99 = statistics.median(s["lateness_p99_us"] for s in lp)
        print(f"  spin_s {spin * 1e6:5.0f} us  floor {100 * f_frac:5.2f} % p99 {f_p99:6.0f} us | loop "
              f"{100 * l_frac:5.2f} % p99 {l_p99:6.0f} us, work p50 "
              f"{statistics.median(s['work_p50_us'] for s in lp):4.0f} us")


@contextlib.contextmanager
def host_setting(name: str) -> Iterator[None]:
    """Apply one host setting of :data:`HOST_SETTINGS` for the block (and restore it)."""
    if name == "pinned cpu0":
        old = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(old)})
        try:
            yield
        finally:
            os.sched_setaffinity(0, old)
    elif name == "timer slack 1 ns":
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set, pr_get = 29, 30  # PR_SET_TIMERSLACK, PR_GET_TIMERSLACK (linux/prctl.h)
        old = libc.prctl(pr_get, 0, 0, 0, 0)
        libc.prctl(pr_set, 1, 0, 0, 0)
        try:
            yield
        finally:
            libc.prctl(pr_set, old, 0, 0, 0)
    elif name == "switchinterval 0.1 ms":
        old = sys.getswitchinterval()
        sys.setswitchinterval(1e-4)
        try:
            yield
        finally:
            sys.setswitchinterval(old)
    else:
        yield


HOST_SETTINGS = ("default", "pinned cpu0", "timer slack 1 ns", "switchinterval 0.1 ms")


def host_study(policy: str, seconds: float, repeat: int) -> None:
    """The floor under each host setting, interleaved round by round."""
    rows: dict[str, list[dict]] = {h: [] for h in HOST_SETTINGS}
    for _ in range(repeat):
        for h in HOST_SETTINGS:
            with host_setting(h):
                rows[h].append(measure_host_floor(seconds, overrun_policy=policy))
    print(f"host settings, floor, {policy}, {repeat} x {seconds:g} s interleaved")
    for h, runs in rows.items():
        frac = statistics.fmean(s["overrun_fraction"] for s in runs)
        p99 = statistics.median(s["lateness_p99_us"] for s in runs)
        each = " ".join(f"{100 * s['overrun_fraction']:.2f}" for s in runs)
        print(f"  {h:<22} overruns {100 * frac:5.2f} %  p99 {p99:6.0f} us  (runs: {each} %)")


def main(argv: list[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each run (s), default 10")
    ap.add_argument("--policy", choices=(*OVERRUN_POLICIES, "both"), default="both")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions (rounds in the studies)")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority 1..99 for the floor and the loop (when permitted)")
    ap.add_argument("--spin-study", action="store_true", help="compare spin_s values (floor and loop)")
    ap.add_argument("--spins", type=float, nargs="+", default=[0.0, 1e-4, 3e-4, 6e-4, 1e-3],
                    help="spin_s values of --spin-study (s)")
    ap.add_argument("--two-process", action="store_true",
                    help="the loop as two hil-node processes over --transport (this host only)")
    ap.add_argument("--transport", choices=TRANSPORTS, default=None,
                    help=f"the bus of --two-process (default {TRANSPORTS[0]})")
    ap.add_argument("--pin", action="store_true",
                    help="with --two-process: the plant on one CPU, the firmware on another")
    ap.add_argument("--bus", choices=ONE_PROCESS_BUSES, default=None,
                    help=f"the bus of the one-process loop (default {ONE_PROCESS_BUSES[0]})")
    ap.add_argument("--bus-study", action="store_true",
                    help="compare the one-process buses on the lockstep loop (us per tick)")
    ap.add_argument("--transport-study", action="store_true",
                    help="compare the transports on a bare two-process ping-pong against the floor")
    ap.add_argument("--echo", nargs=2, metavar=("TRANSPORT", "CHANNEL"), help=argparse.SUPPRESS)
    ap.add_argument("--host-study", action="store_true",
                    help="compare host settings on the floor (pinning, timer slack, switch interval)")
    a = ap.parse_args(argv)
    if a.echo:
        return echo(*a.echo)
    if a.transport is not None and not a.two_process:
        ap.error("--transport: only with --two-process (--transport-study compares every transport)")
    if a.bus is not None and (a.two_process or a.bus_study or a.transport_study or a.host_study):
        ap.error("--bus: only for the one-process loop and --spin-study (--transport is the bus of "
                 "--two-process; --bus-study compares every one-process bus)")
    if a.pin and not a.two_process:
        ap.error("--pin: only with --two-process (one process has one node thread)")
    if not (math.isfinite(a.seconds) and a.seconds >= 0.01):
        ap.error(f"--seconds = {a.seconds!r}: must be a finite number >= 0.01 s")
    if a.repeat < 1:
        ap.error(f"--repeat = {a.repeat!r}: must be an integer >= 1")
    policies = list(OVERRUN_POLICIES) if a.policy == "both" else [a.policy]
    t = time.perf_counter()
    if a.spin_study:
        for p in policies:
            spin_study(p, a.seconds, a.repeat, a.spins, a.bus or ONE_PROCESS_BUSES[0])
    elif a.host_study:
        for p in policies:
            host_study(p, a.seconds, a.repeat)
    elif a.bus_study:
        bus_study(a.seconds, a.repeat)
    elif a.transport_study:
        for p in policies:
            transport_study(p, a.seconds, a.repeat, a.rt_priority)
    else:
        compare(policies, a.seconds, a.repeat, a.rt_priority, a.two_process, a.transport or TRANSPORTS[0],
                a.pin, a.bus or ONE_PROCESS_BUSES[0])
    print(f"({time.perf_counter() - t:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
