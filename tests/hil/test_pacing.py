"""Real-time pacing: the overrun policies, the host floor, argument checks and the BLAS thread-pool limit.

The exact figures come from a fake clock (``hil.pacing.time`` replaced: sleeping advances it exactly, every
reading advances it by 1 ns); the tests on the real clock inject a 20 ms stall and assert only structural
facts with wide margins, so that a stalling 2-core VM cannot make them fail.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from hil import pacing
from hil.pacing import FLOOR_KEYS, OVERRUN_POLICIES, SPIN_S, Realtime, measure_host_floor

OLD_KEYS = {"mode", "wall_s", "ticks_per_s", "lateness_p50_us", "lateness_p99_us", "lateness_max_us",
            "overruns", "overrun_fraction", "overrun_budget", "stopped_by_overload", "rt_scheduler"}


class FakeClock:
    """``perf_counter`` and ``sleep`` of a clock that only moves when told (and 1 ns per reading)."""

    def __init__(self, oversleep: dict[int, float] | None = None) -> None:
        self.t = 100.0
        self.sleeps = 0
        self.oversleep = oversleep or {}  # sleep call number -> extra seconds (a host stall)

    def perf_counter(self) -> float:
        self.t += 1e-9
        return self.t

    def sleep(self, s: float) -> None:
        assert s >= 0
        self.t += s + self.oversleep.get(self.sleeps, 0.0)
        self.sleeps += 1

    def stall(self, s: float) -> None:
        self.t += s


@pytest.fixture
def clock(monkeypatch: pytest.MonkeyPatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(pacing, "time", fake)
    return fake


def _run(pacer: Realtime, n: int, stall_at: int, stall_s: float, stall=time.sleep) -> None:
    pacer.start()
    try:
        for k in range(n):
            pacer.wait(k)
            if k == stall_at:
                stall(stall_s)
            assert pacer.done(k)
    finally:
        pacer.stop()


@pytest.mark.parametrize("policy", OVERRUN_POLICIES)
def test_a_stall_in_the_work_fake_clock(clock: FakeClock, policy: str) -> None:
    p = Realtime(30, 1e-3, overrun_budget=30, spin_s=0.0, overrun_policy=policy)
    _run(p, 30, 10, 5.5e-3, clock.stall)
    late = p.lateness * 1e3  # ms
    assert p.ticks == 30  # no tick is dropped
    assert np.all(late[:11] < 1e-3) and p.work[10] == pytest.approx(5.5e-3, abs=1e-6)
    if policy == "catch-up":  # the burst: 4.5, 3.5, 2.5, 1.5, 0.5 ms late, then on time
        assert late[11:16] == pytest.approx([4.5, 3.5, 2.5, 1.5, 0.5], abs=1e-4)
        assert np.all(late[16:] < 1e-3)
        assert p.overruns == 5 and p.skipped_periods == 0  # ticks 10..14 end past their slot
    else:  # one late tick, then the next boundary of the same grid
        assert late[11] == pytest.approx(4.5, abs=1e-4)
        assert np.all(late[12:] < 1e-3)
        assert p.overruns == 2 and p.skipped_periods == 4  # tick 10 (its work) and tick 11 (its start)
        deadline_12 = p.t0 + (12 + p.skipped_periods) * p.period
        start_11 = p.t0 + 11 * p.period + p.lateness[11]
        assert 0 < deadline_12 - start_11 <= p.period
    s = p.summary(30)
    assert OLD_KEYS | {"overrun_policy", "skipped_periods"} <= set(s)
    assert s["overrun_policy"] == policy and s["skipped_periods"] == p.skipped_periods
    assert s["lateness_max_us"] == pytest.approx(4500, abs=0.1)
    assert s["overruns_in_wait"] == 0  # tick 10 overran in its work, the late ticks after it are knock-ons


def _run_prepared(pacer: Realtime, clock: FakeClock, n: int, work: Callable[[int], float],
                  prepare: Callable[[int], float]) -> list[float]:
    """``n`` ticks of ``work(k)`` s each, each followed by a preparation of ``prepare(k)`` s; the slack
    the pacer gave each preparation."""
    slacks = []
    pacer.start()
    try:
        for k in range(n):
            pacer.wait(k)
            clock.stall(work(k))
            pacer.done(k)
            slacks.append(pacer.slack(k))
            clock.stall(prepare(k))
            pacer.prepared(k)
    finally:
        pacer.stop()
    return slacks


@pytest.mark.parametrize("policy", OVERRUN_POLICIES)
def test_a_preparation_that_ends_after_the_next_deadline_is_counted_and_delays_that_tick(
        clock: FakeClock, policy: str) -> None:
    """Ticks publish in 0.1 ms; the preparation after tick 5 takes 1.4 ms instead of 0.3 ms: it is counted
    late, tick 6 starts 0.5 ms late (its lateness, not an overrun of tick 5) and still prepares in time, and
    the slack a preparation may take ends spin_s before the next deadline."""
    p = Realtime(8, 1e-3, overrun_budget=8, spin_s=2e-4, overrun_policy=policy)
    slacks = _run_prepared(p, clock, 8, lambda k: 1e-4, lambda k: 1.4e-3 if k == 5 else 3e-4)
    assert slacks[0] == pytest.approx(1e-3 - 1e-4 - 2e-4, abs=1e-6)  # until the spin for tick 1
    assert p.prepare[5] == pytest.approx(1.4e-3, abs=1e-6) and p.prepare[4] == pytest.approx(3e-4, abs=1e-6)
    assert p.lateness[6] == pytest.approx(0.5e-3, abs=1e-6) and p.overruns == 0
    s = p.summary(8)
    assert s["prepare_late"] == p.prepare_late == 1
    assert s["prepare_max_us"] == pytest.approx(1400, abs=0.1)
    assert s["prepare_p50_us"] == pytest.approx(300, abs=1)


def test_after_a_skip_the_preparation_has_the_re_anchored_deadline(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stall makes tick 4 start 1.2 ms late; under skip the next deadline moves a period on, and the slack
    and the lateness of tick 4's preparation are counted from that deadline (not from the skipped one)."""
    fake = FakeClock(oversleep={4: 1.2e-3})
    monkeypatch.setattr(pacing, "time", fake)
    p = Realtime(8, 1e-3, overrun_budget=8, spin_s=0.0, overrun_policy="skip")
    slacks = _run_prepared(p, fake, 8, lambda k: 1e-4, lambda k: 3e-4)
    assert p.skipped_periods == 1 and p.lateness[4] == pytest.approx(1.2e-3, abs=1e-6)
    assert slacks[4] == pytest.approx(2e-3 - 1.2e-3 - 1e-4, abs=1e-6)  # until tick 5's moved deadline
    assert p.prepare_late == 0 and p.overruns == 1  # tick 4's own late start only
    assert p.summary(8)["missed_periods"] == 1


def test_a_missed_period_is_counted_once_by_its_tick_or_by_its_preparation(clock: FakeClock) -> None:
    """Tick 2 overruns (1.2 ms of work) and its preparation ends late too: one missed period; tick 5 ends in
    time but its preparation does not: a second one."""
    p = Realtime(8, 1e-3, overrun_budget=8, spin_s=0.0)
    _run_prepared(p, clock, 8, lambda k: 1.2e-3 if k == 2 else 1e-4, lambda k: 1.1e-3 if k == 5 else 1e-4)
    s = p.summary(8)
    assert s["overruns"] == 1 and s["prepare_late"] == 2
    assert s["missed_periods"] == 2 and s["missed_fraction"] == pytest.approx(2 / 8)


def test_a_pacer_without_preparations_reports_none_and_lockstep_never_limits_one(clock: FakeClock) -> None:
    p = Realtime(4, 1e-3, overrun_budget=4, spin_s=0.0)
    _run(p, 4, 1, 1.5e-3, clock.stall)  # tick 1 overruns
    s = p.summary(4)
    assert not any(key.startswith("prepare") for key in s)
    assert s["overruns"] == s["missed_periods"] == 1
    lock = pacing.Lockstep()
    assert lock.slack(0) == math.inf and lock.prepared(0) is None


@pytest.mark.parametrize(("policy", "overruns", "skipped"), [("catch-up", 3, 0), ("skip", 1, 3)])
def test_host_floor_counts_a_host_stall_like_the_loop(policy: str, overruns: int, skipped: int,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    fake = FakeClock(oversleep={5: 3.5e-3})  # the 6th sleep wakes 3.5 ms late
    monkeypatch.setattr(pacing, "time", fake)
    f = measure_host_floor(0.05, spin_s=0.0, overrun_policy=policy)
    assert set(f) == set(FLOOR_KEYS) and f["ticks"] == 50 and f["seconds"] == pytest.approx(0.05)
    assert f["overruns"] == overruns and f["skipped_periods"] == skipped
    assert f["overruns_in_wait"] == 1  # the stalled sleep; a catch-up burst's late ticks are its knock-ons
    assert f["overrun_fraction"] == pytest.approx(overruns / 50)
    assert f["lateness_max_us"] == pytest.approx(3500, abs=0.1) and f["overrun_policy"] == policy


def test_a_busy_floor_overruns_on_a_stall_that_an_empty_one_absorbs(monkeypatch: pytest.MonkeyPatch) -> None:
    """A stall that ends 0.995 ms after a deadline: no overrun of an empty tick, one of a tick busy for 10 us
    (its end is past its slot), and neither counts as a stall in the wait (it started less than a period
    late)."""
    for work_s, overruns in ((0.0, 0), (1e-5, 1)):
        monkeypatch.setattr(pacing, "time", FakeClock(oversleep={3: 0.995e-3}))
        f = measure_host_floor(0.01, spin_s=0.0, work_s=work_s)
        assert set(f) == set(FLOOR_KEYS) and f["work_s"] == work_s and f["ticks"] == 10
        assert f["overruns"] == overruns and f["overruns_in_wait"] == 0
        assert f["lateness_max_us"] == pytest.approx(995, abs=0.1)


def test_host_floor_real_clock_keys_and_never_stops() -> None:
    f = measure_host_floor(0.05)
    assert set(f) == set(FLOOR_KEYS) and f["ticks"] == 50
    assert 0 <= f["overruns"] <= 50 and f["overrun_fraction"] == f["overruns"] / 50
    assert 0 <= f["lateness_p50_us"] <= f["lateness_p99_us"] <= f["lateness_max_us"]
    assert f["overrun_policy"] == pacing.DEFAULT_OVERRUN_POLICY and f["rt_scheduler"] == "default"
    # 2000 ticks of 20 us with the Python overhead: overruns are likely, the run never stops
    g = measure_host_floor(0.04, period=2e-5, spin_s=0.0, overrun_policy="catch-up")
    assert g["ticks"] == 2000 and g["seconds"] == pytest.approx(0.04)


@pytest.mark.parametrize("policy", OVERRUN_POLICIES)
def test_a_real_20ms_stall(policy: str) -> None:
    period, n, at, stall = 2e-3, 40, 10, 20e-3
    p = Realtime(n, period, overrun_budget=n, overrun_policy=policy)
    _run(p, n, at, stall)
    assert p.ticks == n
    late = p.lateness / period  # in periods
    after = late[at + 1: at + 11]
    # the first tick after the stall starts ~9 periods late under either policy (more if the VM stalled too)
    assert after[0] >= 6
    if policy == "catch-up":  # a burst: ~9 ticks at least half a period late, none skipped
        assert np.count_nonzero(after >= 0.5) >= 6 and p.skipped_periods == 0 and p.overruns >= 6
    else:  # one late tick; a host stall of its own could add one or two more
        assert np.count_nonzero(after[1:] >= 0.5) <= 3 and p.skipped_periods >= 6 and p.overruns >= 2


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"seconds": 0.0}, "seconds"), ({"seconds": -1.0}, "seconds"), ({"seconds": math.nan}, "seconds"),
    ({"seconds": math.inf}, "seconds"), ({"seconds": 1e-4}, "seconds"), ({"seconds": "1"}, "seconds"),
    ({"period": 0.0}, "period"), ({"period": math.nan}, "period"), ({"period": None}, "period"),
    ({"spin_s": 2e-3}, "spin_s"), ({"spin_s": -1e-4}, "spin_s"), ({"spin_s": math.nan}, "spin_s"),
    ({"rt_priority": 0}, "rt_priority"), ({"rt_priority": 100}, "rt_priority"),
    ({"overrun_policy": "drop"}, "overrun_policy"), ({"overrun_policy": "skip "}, "overrun_policy"),
    ({"work_s": -1e-6}, "work_s"), ({"work_s": 1e-3}, "work_s"), ({"work_s": math.nan}, "work_s"),
    ({"work_s": None}, "work_s"),
])
def test_host_floor_argument_errors(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field} = "):
        measure_host_floor(**{"seconds": 0.01, **kwargs})


@pytest.mark.parametrize(("args", "kwargs", "field"), [
    ((0,), {}, "n_ticks"), ((10.0,), {}, "n_ticks"), ((10, 0.0), {}, "period"), ((10, -1e-3), {}, "period"),
    ((10,), {"overrun_budget": -1}, "overrun_budget"), ((10,), {"overrun_budget": 1.5}, "overrun_budget"),
    ((10,), {"spin_s": 1.5e-3}, "spin_s"), ((10,), {"rt_priority": 0}, "rt_priority"),
    ((10,), {"overrun_policy": "catchup"}, "overrun_policy"),
    ((10,), {"overrun_policy": None}, "overrun_policy"),
])
def test_realtime_argument_errors(args: tuple, kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=rf"^{field} = "):
        Realtime(*args, **kwargs)


def test_defaults_and_backwards_compatible_construction() -> None:
    p = Realtime(100, 1e-3, None, rt_priority=None)  # as hil.canrun builds it
    assert p.budget == 1 and p.spin == SPIN_S and p.overrun_policy == pacing.DEFAULT_OVERRUN_POLICY
    assert pacing.DEFAULT_OVERRUN_POLICY in OVERRUN_POLICIES
    assert Realtime(10, np.float64(1e-3)).period == 1e-3  # numpy scalars are numbers too


def test_a_realtime_can_run_reports_its_host_floor_and_the_ratios(capsys) -> None:
    """issue 9 item 10: pacing.host_floor.* beside the loop's own pacing figures, in the JSON summary."""
    import json

    from dsptwin.cli import main

    code = main(["hil", "--mode", "realtime", "--seconds", "0.3", "--host-floor", "0.2", "--interface",
                 "virtual", "--overrun-budget", "300", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert code == 0 and s["stop_reason"] == "completed"
    pacing, floor = s["pacing"], s["pacing"]["host_floor"]
    assert floor["ticks"] == 200 and {"overrun_fraction", "lateness_p99_us"} <= set(floor)
    assert {"overrun_fraction", "lateness_p99_us", "overrun_policy", "skipped_periods"} <= set(pacing)
    for key, loop, base in (("overrun_ratio_to_floor", "overrun_fraction", "overrun_fraction"),
                            ("lateness_p99_ratio_to_floor", "lateness_p99_us", "lateness_p99_us")):
        ratio = pacing[key]
        assert (ratio is None) == (floor[base] == 0)
        assert ratio is None or ratio == pacing[loop] / floor[base]


def test_the_default_overrun_budget_allows_for_the_host_floor() -> None:
    from hil.canrun import _budget

    assert _budget(None, 28_000, None) is None  # no floor: the pacer's own default (0.1 %)
    assert _budget(None, 28_000, {"overrun_fraction": 0.0}) == 28
    assert _budget(None, 28_000, {"overrun_fraction": 0.005}) == 280  # twice the host's own 0.5 %
    assert _budget(7, 28_000, {"overrun_fraction": 0.005}) == 7  # a given budget is kept


def _pool_sizes() -> set[int]:
    """The thread counts of this process's BLAS pools (numpy's OpenBLAS at least)."""
    from threadpoolctl import threadpool_info

    sizes = {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"}
    assert sizes, "threadpoolctl found no BLAS thread pool: numpy's should be one"
    return sizes


@pytest.fixture
def two_thread_pools() -> Iterator[None]:
    """Every BLAS pool at two threads, as on the 2-core hosts where the spinning workers were found."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):
        assert _pool_sizes() == {2}
        yield


def test_quiet_thread_pools_hold_one_thread_until_the_last_overlapping_block_leaves(
        two_thread_pools: None) -> None:
    with pacing.quiet_thread_pools(False):
        assert _pool_sizes() == {2}
    first, second = pacing.quiet_thread_pools(), pacing.quiet_thread_pools()
    first.__enter__()
    second.__enter__()
    assert _pool_sizes() == {1}
    first.__exit__(None, None, None)  # the two nodes of a run in two threads: the first leaves early
    assert _pool_sizes() == {1}
    second.__exit__(None, None, None)
    assert _pool_sizes() == {2}


@pytest.fixture
def pools_seen(monkeypatch: pytest.MonkeyPatch) -> dict[str, set[int]]:
    """The pool sizes when a node's plant is built (its discretisation: the set-up's BLAS calls) and when a
    real-time clock starts."""
    from hil import canrun, nodes

    seen: dict[str, set[int]] = {}
    build = nodes.loop_plant

    def recording_build(*args: object, **kwargs: object) -> object:
        seen["plant built"] = _pool_sizes()
        return build(*args, **kwargs)

    class RecordingRealtime(Realtime):
        def start(self) -> None:
            seen["clock started"] = _pool_sizes()
            super().start()

    monkeypatch.setattr(nodes, "loop_plant", recording_build)
    monkeypatch.setattr(canrun, "Realtime", RecordingRealtime)
    return seen


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_real_time_run_builds_and_paces_its_nodes_on_one_thread_pools(
        two_thread_pools: None, pools_seen: dict[str, set[int]], mode: str) -> None:
    """Set-up and loop with one-thread pools in real time (so no BLAS worker spins as the clock starts), the
    pools restored after the run; a lockstep run leaves them alone."""
    from firmware.registry import make_firmware
    from hil.canrun import run_can

    res = run_can(make_firmware("pid", "fixed"), seconds=0.05, mode=mode, interface="inproc",
                  channel="quiet-pools", host_floor_s=0, overrun_budget=10**6)
    assert res.summary["stop_reason"] == "completed"
    expected = {"plant built": {1}, "clock started": {1}} if mode == "realtime" else {"plant built": {2}}
    assert pools_seen == expected
    assert _pool_sizes() == {2}


def test_one_node_per_thread_real_time_nodes_share_the_limit(
        two_thread_pools: None, pools_seen: dict[str, set[int]], in_two_threads: Callable) -> None:
    from firmware.registry import make_firmware
    from hil.canrun import run_node

    fw = make_firmware("pid", "fixed")
    out = in_two_threads(lambda role: run_node(role, fw, seconds=0.05, mode="realtime", interface="virtual",
                                               channel="quiet-pools-nodes", peer_timeout_s=5.0,
                                               overrun_budget=10**6, host_floor_s=0))
    assert out["plant"].summary["stop_reason"] == "completed"
    assert pools_seen == {"plant built": {1}, "clock started": {1}}
    assert _pool_sizes() == {2}  # restored once both nodes left, whichever left first


POOL_SIZE_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _in_a_fresh_process(script: str, tmp_path: Path) -> dict:
    """Run ``script`` in a new interpreter (only what it imports is loaded) from the project root; the JSON
    it writes to the file named by ``sys.argv[1]``."""
    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "probe.json"
    # Without the thread-count variables: the pools' own sizes are the subject, whatever this process's
    # environment says (a user's setting, or one a library left: tuning.campaign.environment_kept).
    env = {k: v for k, v in os.environ.items() if k not in POOL_SIZE_VARIABLES}
    env["PYTHONPATH"] = os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script), str(out)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(out.read_text())


BLAS_SIZES = """
    def blas_sizes():
        from threadpoolctl import threadpool_info

        return {p["filepath"]: p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
"""


def test_a_pool_loaded_inside_a_block_is_limited_by_the_next_entry(tmp_path: Path) -> None:
    """A CLI command enters the limit, then its imports load scipy's OpenBLAS: the run's own (nested) entry
    limits that pool too, and the last block to leave restores both."""
    seen = _in_a_fresh_process(BLAS_SIZES + """
    import json, sys
    import numpy
    from hil.pacing import quiet_thread_pools

    seen = {"before": blas_sizes()}
    with quiet_thread_pools():
        import scipy.linalg  # a pool loaded inside the block
        seen["loaded"] = blas_sizes()
        with quiet_thread_pools():
            seen["nested"] = blas_sizes()
    seen["after"] = blas_sizes()
    json.dump(seen, open(sys.argv[1], "w"))
    """, tmp_path)
    (numpy_pool,) = seen["before"]
    scipy_pool = (set(seen["loaded"]) - {numpy_pool}).pop()
    assert seen["loaded"][numpy_pool] == 1 and seen["loaded"][scipy_pool] > 1  # a 2-core host: 2 threads
    assert set(seen["nested"].values()) == {1}
    assert seen["after"] == {numpy_pool: seen["before"][numpy_pool], scipy_pool: seen["loaded"][scipy_pool]}


def test_the_real_time_cli_builds_its_firmware_on_one_thread_pools(tmp_path: Path) -> None:
    """From the command line (a fresh process: scipy is not loaded when the command starts), numpy's and
    scipy's pools are both at one thread when the firmware is built; a lockstep run leaves them alone."""
    seen = _in_a_fresh_process(BLAS_SIZES + """
    import contextlib, io, json, sys
    from dsptwin import cli

    seen = []
    build = cli._firmware

    def recording_firmware(*args):
        seen.append(blas_sizes())
        return build(*args)

    cli._firmware = recording_firmware
    with contextlib.redirect_stdout(io.StringIO()):
        codes = [cli.main(["hil", "--mode", "realtime", "--seconds", "0.05", "--host-floor", "0",
                           "--overrun-budget", "1000", "--json"]),
                 cli.main(["hil", "--seconds", "0.05", "--json"])]
    json.dump({"codes": codes, "seen": seen}, open(sys.argv[1], "w"))
    """, tmp_path)
    assert seen["codes"] == [0, 0]
    realtime, lockstep = seen["seen"]
    assert len(realtime) >= 2 and set(realtime.values()) == {1}  # numpy's and scipy's OpenBLAS
    assert min(lockstep.values()) > 1  # as the host set them (2 on a 2-core host)
