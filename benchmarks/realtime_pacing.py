"""Real time, measured honestly: the realtime HIL loop against the host floor, in one process (a script).

For each overrun policy (:data:`hil.pacing.OVERRUN_POLICIES`) and each repetition, in this order:

1. the host floor before: :func:`hil.pacing.measure_host_floor`, the same pacer with no work;
2. the loop: :func:`hil.canrun.run_can` (fixed-point PID, python-can ``virtual`` bus, ``mode="realtime"``,
   an overrun budget that never stops the run), its ``summary["pacing"]``;
3. the host floor after (the host's load drifts: the two floors bracket the loop).

and prints the three, and the ratios loop / floor (the mean of the two floors) of the overrun fraction and of
the p99 lateness; the issue-9 targets are at most 1.5 and 2. At the end, per policy: the pooled overrun
fractions and the median p99s over the repetitions, with their ratios. Overrun and lateness are defined in
:mod:`hil.pacing`; the floor and the loop are measured the same way.

``--spin-study`` instead compares busy-wait lengths (``spin_s``), floor and loop interleaved (one short run
of each per value and round, so that every value sees the same host load); ``--host-study`` compares host
settings on the floor: the default, the process pinned to one CPU, a 1 ns timer slack.

``--two-process`` runs the loop as two processes instead, one node each (``dsptwin hil-node firmware`` and
``dsptwin hil-node plant``, :func:`hil.canrun.run_node`), over python-can's ``udp_multicast`` interface at hop
limit 0 (:data:`hil.bus.UDP_MULTICAST_HOP_LIMIT`: the frames stay on this host; the kernel here has no
vcan). The plant node paces the loop, so its pacing is the loop's; the floors are measured by this process
before and after, as for one process.

Usage::

    python benchmarks/realtime_pacing.py --seconds 10 --repeat 3
    python benchmarks/realtime_pacing.py --seconds 10 --policy skip --rt-priority 50
    python benchmarks/realtime_pacing.py --seconds 10 --repeat 3 --policy skip --two-process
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
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from firmware.registry import make_firmware  # noqa: E402
from hil import canrun  # noqa: E402
from hil.pacing import OVERRUN_POLICIES, SPIN_S, measure_host_floor  # noqa: E402

BUDGET = 10**9
"""Overrun budget of the loop runs: never stop on overload, measure."""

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


def run_loop(fw: object, seconds: float, **options: object) -> dict:
    """The realtime loop over the virtual bus; its ``summary["pacing"]``."""
    with pacer_options(**options) as kwargs:
        res = canrun.run_can(fw, seconds=seconds, mode="realtime", interface="virtual",
                             channel="realtime-pacing", overrun_budget=BUDGET, **kwargs)
    return {**res.summary["pacing"], "ticks": res.summary["ticks"]}


TWO_PROCESS_CHANNEL = "239.74.163.9"
"""The multicast group of ``--two-process`` (not python-can's default: a run beside other users of it)."""


def run_two_process(seconds: float, overrun_policy: str, rt_priority: int | None = None) -> dict:
    """The realtime loop as two ``dsptwin hil-node`` processes over udp_multicast; the plant's pacing.

    Each node writes to its own temporary files (a node's output never fills a pipe nobody reads); a node
    that fails stops the benchmark with its last error lines, and the firmware is killed and reaped if it
    outlives the plant.
    """
    common = [sys.executable, "-m", "dsptwin.cli", "hil-node", "--mode", "realtime", "--interface",
              "udp_multicast", "--channel", TWO_PROCESS_CHANNEL, "--seconds", f"{seconds:g}", "--json",
              "--overrun-policy", overrun_policy, "--overrun-budget", str(BUDGET), "--host-floor", "0"]
    if rt_priority is not None:
        common += ["--rt-priority", str(rt_priority)]
    path = [str(ROOT), *(p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as files:
        out = {(role, kind): files.enter_context(open(Path(tmp) / f"{role}.{kind}", "w"))
               for role in ("firmware", "plant") for kind in ("out", "err")}
        firmware = subprocess.Popen([*common[:4], "firmware", *common[4:]], stdout=out["firmware", "out"],
                                    stderr=out["firmware", "err"], env=env)
        try:
            plant = subprocess.run([*common[:4], "plant", *common[4:]], stdout=out["plant", "out"],
                                   stderr=out["plant", "err"], env=env, timeout=seconds + 120)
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
    return {**summary["pacing"], "ticks": summary["ticks"]}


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
    return text


def compare(policies: list[str], seconds: float, repeat: int, rt_priority: int | None = None,
            two_process: bool = False) -> None:
    """Floor, loop, floor for each policy and repetition; ratios per run and pooled."""
    fw = make_firmware("pid", "fixed")
    if two_process:
        run_two_process(0.2, policies[0])  # warm-up: the nodes' caches
        loop_of = run_two_process
        where = "two processes over udp_multicast (hop limit 0)"
    else:
        run_loop(fw, 0.2)  # warm-up: JIT caches, imports, the bus
        loop_of = functools.partial(run_loop, fw)
        where = "one process over the virtual bus"
    pooled: dict[str, dict[str, list]] = {p: {"floor": [], "loop": []} for p in policies}
    print(f"{seconds:g} s per run, period 1 ms, spin_s {SPIN_S * 1e6:.0f} us, pid/fixed, {where}, "
          f"rt_priority {rt_priority}")
    for r in range(repeat):
        for policy in policies:
            before = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            loop = loop_of(seconds, overrun_policy=policy, rt_priority=rt_priority)
            after = measure_host_floor(seconds, overrun_policy=policy, rt_priority=rt_priority)
            floor_frac = (before["overrun_fraction"] + after["overrun_fraction"]) / 2
            floor_p99 = (before["lateness_p99_us"] + after["lateness_p99_us"]) / 2
            print(f"[{r + 1}/{repeat}] {policy} ({loop['rt_scheduler']})")
            print(line("floor before", before))
            print(line("loop", loop))
            print(line("floor after", after))
            print(f"  ratios        overrun fraction {ratio(loop['overrun_fraction'], floor_frac):5.2f} "
                  f"(target <= {TARGET_OVERRUN_RATIO})  p99 {ratio(loop['lateness_p99_us'], floor_p99):5.2f} "
                  f"(target <= {TARGET_P99_RATIO})")
            pooled[policy]["floor"] += [before, after]
            pooled[policy]["loop"].append(loop)
    print("pooled over the repetitions (overrun fraction: all ticks; p99: median of the runs)")
    for policy, runs in pooled.items():
        fl, lp = runs["floor"], runs["loop"]
        f_frac = sum(s["overruns"] for s in fl) / sum(s["ticks"] for s in fl)
        l_frac = sum(s["overruns"] for s in lp) / sum(s["ticks"] for s in lp)
        f_p99 = statistics.median(s["lateness_p99_us"] for s in fl)
        l_p99 = statistics.median(s["lateness_p99_us"] for s in lp)
        print(f"  {policy:<9} floor {100 * f_frac:5.2f} % p99 {f_p99:6.0f} us | loop {100 * l_frac:5.2f} % "
              f"p99 {l_p99:6.0f} us | ratios {ratio(l_frac, f_frac):5.2f} (<= {TARGET_OVERRUN_RATIO}) "
              f"{ratio(l_p99, f_p99):5.2f} (<= {TARGET_P99_RATIO})")


def spin_study(policy: str, seconds: float, repeat: int, spins: list[float]) -> None:
    """Floor and loop per ``spin_s``, interleaved round by round."""
    fw = make_firmware("pid", "fixed")
    run_loop(fw, 0.2)
    rows: dict[float, dict[str, list]] = {s: {"floor": [], "loop": []} for s in spins}
    for _ in range(repeat):
        for spin in spins:
            rows[spin]["floor"].append(measure_host_floor(seconds, spin_s=spin, overrun_policy=policy))
            rows[spin]["loop"].append(run_loop(fw, seconds, spin_s=spin, overrun_policy=policy))
    print(f"spin_s study, {policy}, {repeat} x {seconds:g} s interleaved "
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
                    help="the loop as two hil-node processes over udp_multicast (hop limit 0: this host)")
    ap.add_argument("--host-study", action="store_true",
                    help="compare host settings on the floor (pinning, timer slack, switch interval)")
    a = ap.parse_args(argv)
    if not (math.isfinite(a.seconds) and a.seconds >= 0.01):
        ap.error(f"--seconds = {a.seconds!r}: must be a finite number >= 0.01 s")
    if a.repeat < 1:
        ap.error(f"--repeat = {a.repeat!r}: must be an integer >= 1")
    policies = list(OVERRUN_POLICIES) if a.policy == "both" else [a.policy]
    t = time.perf_counter()
    if a.spin_study:
        for p in policies:
            spin_study(p, a.seconds, a.repeat, a.spins)
    elif a.host_study:
        for p in policies:
            host_study(p, a.seconds, a.repeat)
    else:
        compare(policies, a.seconds, a.repeat, a.rt_priority, a.two_process)
    print(f"({time.perf_counter() - t:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
