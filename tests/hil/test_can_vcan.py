"""The HIL loop over a real SocketCAN vcan0 (CI runs these inside a qemu VM: scripts/run_vcan_tests_vm.sh).

Without vcan0 these tests fail when they were asked for (``-m vcan``, or ``DSPTWIN_REQUIRE_VCAN=1`` as the
VM runner sets), and are skipped with the reason otherwise (the default suite on a machine without CAN).

The two-process runs fork their nodes from this process (:class:`ForkedNode`), each running the command
line of ``python -m hil.canrun``; one test starts ``dsptwin hil-node`` as fresh interpreters. Why: in the
emulated VM a fresh interpreter spends about 200 s importing numpy, scipy and python-control, once per
node and test; a fork has them already.
"""

from __future__ import annotations

import faulthandler
import json
import logging
import multiprocessing
import os
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np
import pytest

from firmware.registry import make_firmware
from hil import canrun
from hil.bus import VCAN, link_up
from hil.canrun import run_can
from hil.loop import simulate

pytestmark = pytest.mark.vcan
ROOT = Path(__file__).resolve().parents[2]
SECONDS = 1.0


def _node_main(argv: list[str], stdout: Path, stderr: Path) -> None:
    """The forked child: ``python -m hil.canrun ARGV``, its output in two files; ends with its exit code.

    As a fresh interpreter would: warnings of the logging module and a fatal error's trace go to the stderr
    file (not to pytest's handlers, which the fork inherited), an uncaught exception prints its traceback
    there and exits 1, and ``SystemExit`` with a message prints it and exits 1.
    """
    with stdout.open("w") as out, stderr.open("w") as err:
        os.dup2(out.fileno(), 1)  # also what C code (numba, python-can's backends) writes
        os.dup2(err.fileno(), 2)
        sys.stdout, sys.stderr = out, err
        for handler in logging.root.handlers[:]:  # pytest's capture: a fresh root logger has none
            logging.root.removeHandler(handler)
        logging.root.setLevel(logging.WARNING)
        faulthandler.enable(err)
        try:
            code = canrun.main(argv)
        except SystemExit as exc:
            code = exc.code
        except BaseException:  # reported as the interpreter would, then exit 1
            traceback.print_exc(file=err)
            code = 1
        if code is not None and not isinstance(code, int):
            print(code, file=err)
            code = 1
        out.flush()
        err.flush()
    os._exit(code or 0)  # not multiprocessing's exit: it would run the parent's (pytest's) atexit hooks


class ForkedNode:
    """A node's process forked from this one, with the command line of ``python -m hil.canrun ARGV --out
    OUT``.

    Its own process and its own SocketCAN socket, as a fresh ``hil.canrun`` would have. Inherited from this
    process, unlike a fresh one: the imported modules and their state (the JIT-compiled kernels among
    them), the environment, the working directory and the signal handlers. Output goes to
    ``<out>.stdout`` and ``<out>.stderr``, beside the node's ``<out>.json`` and ``<out>.npz``. A daemon: one
    left running when the tests end is killed.
    """

    def __init__(self, argv: list[str], out: Path) -> None:
        self._files = out.with_suffix(".stdout"), out.with_suffix(".stderr")
        # fork, not spawn: a spawned child would import everything again (the cost this class avoids)
        fork = multiprocessing.get_context("fork")
        self.process = fork.Process(target=_node_main, args=([*argv, "--out", str(out)], *self._files),
                                    daemon=True)
        self.process.start()

    def poll(self) -> int | None:
        """Its exit code, or None while it runs."""
        return self.process.exitcode

    def communicate(self, timeout: float) -> tuple[str, str]:
        """Wait up to ``timeout`` s for it to end (killed after that); its stdout and stderr."""
        self.process.join(timeout)
        if self.process.exitcode is None:
            self.process.kill()
            self.process.join()
        out, err = (f.read_text() if f.exists() else "" for f in self._files)
        return out, err

    @property
    def returncode(self) -> int | None:
        """Its exit code (negative: the signal that ended it), or None while it runs."""
        return self.process.exitcode


@pytest.fixture(autouse=True)
def _need_vcan(request: pytest.FixtureRequest) -> None:
    if link_up(VCAN):
        return
    asked = "vcan" in (request.config.getoption("-m") or "") or os.environ.get("DSPTWIN_REQUIRE_VCAN") == "1"
    msg = f"{VCAN} is not up (scripts/setup_vcan.sh, or scripts/run_vcan_tests_vm.sh for a VM)"
    if asked or os.environ.get("CI") == "true" and os.environ.get("DSPTWIN_REQUIRE_VCAN") != "0":
        pytest.fail(msg)
    pytest.skip(msg)


@pytest.fixture(scope="module")
def fw():
    return make_firmware("pid", "fixed")


@pytest.fixture(scope="module")
def direct(fw):
    return simulate(fw, seconds=SECONDS)


def test_lockstep_over_vcan0_equals_direct(fw, direct) -> None:
    res = run_can(fw, seconds=SECONDS, mode="lockstep", interface="socketcan", channel=VCAN)
    for f in ("q_des", "q_true", "q_meas", "volts", "fault"):
        assert np.array_equal(getattr(direct, f), getattr(res.trace, f)), f
    s = res.summary
    assert s["transport"]["interface"] == "socketcan"
    assert s["frames"]["received"]["firmware"]["ENCODER"]["ok"] == round(SECONDS * 1e3)
    print("vcan0 lockstep ticks/s:", s["pacing"]["ticks_per_s"])


def test_two_processes_over_vcan0_equal_direct(direct, tmp_path: Path) -> None:
    # the emulated VM is ~100x slower than the host: a generous silence limit keeps every period in step
    base = ["--seconds", str(SECONDS), "--interface", "socketcan", "--channel", VCAN,
            "--startup-timeout", "120", "--peer-timeout", "10"]
    fw_p = ForkedNode([*base, "firmware"], tmp_path / "fw")
    pl_p = ForkedNode([*base, "plant"], tmp_path / "plant")
    outs = [p.communicate(timeout=600) for p in (fw_p, pl_p)]
    assert fw_p.returncode == 0, outs[0][1]
    assert pl_p.returncode == 0, outs[1][1]
    plant = np.load(tmp_path / "plant.npz")
    firmware = np.load(tmp_path / "fw.npz")
    assert np.array_equal(plant["q_true"], direct.q_true)
    dbg = firmware["dbg"].astype(np.float64)
    assert np.array_equal(dbg[:, 0:2], direct.q_des) and np.array_equal(dbg[:, 4:6], direct.volts)
    summary = json.loads((tmp_path / "fw.json").read_text())
    assert summary["frames"]["received"]["firmware"]["ENCODER"]["ok"] == round(SECONDS * 1e3)


@pytest.mark.parametrize("dying", ["plant", "firmware"])
def test_two_processes_a_dying_peer_is_detected(tmp_path: Path, dying: str) -> None:
    """One node stops answering after 1 s of a 28 s run (its process exits); the other must exit with code 3
    within the peer timeout (plus the VM's slowness), naming the silent node, instead of waiting for hours."""
    survivor = "plant" if dying == "firmware" else "firmware"
    peer_timeout = 2.0
    base = ["--interface", "socketcan", "--channel", VCAN, "--startup-timeout", "120", "--peer-timeout",
            str(peer_timeout)]
    procs = {role: ForkedNode([*base, role, "--seconds", "1.0" if role == dying else "28.0"], tmp_path / role)
             for role in (survivor, dying)}
    t_dead = t_exit = None
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline and t_exit is None:
        if t_dead is None and procs[dying].poll() is not None:
            t_dead = time.monotonic()
        if procs[survivor].poll() is not None:
            t_exit = time.monotonic()
        time.sleep(0.01)
    outs = {role: p.communicate(timeout=60) for role, p in procs.items()}
    assert procs[dying].returncode == 0, outs[dying][1]
    assert procs[survivor].returncode == 3, outs[survivor][1]
    assert f"the {dying} node went silent" in outs[survivor][1]
    summary = json.loads((tmp_path / f"{survivor}.json").read_text())
    assert summary["stop_reason"] == "peer_lost" and summary["peer_lost"]["silent_node"] == dying
    delay = t_exit - (t_dead if t_dead is not None else t_exit)
    print(f"{dying} exited; {survivor} exited {delay:.2f} s later (peer timeout {peer_timeout} s)")
    assert delay < peer_timeout + 10.0


def test_the_cli_nodes_over_vcan0_report_their_sides(tmp_path: Path) -> None:
    """``dsptwin hil-node`` firmware and plant in two processes: both exit 0 with their JSON summaries, the
    firmware's with the study's metrics, the plant's with the true links (it once failed at the end of
    every run on its trace's missing voltages)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    base = [sys.executable, "-m", "dsptwin.cli", "hil-node", "--seconds", "0.2", "--interface", "socketcan",
            "--channel", VCAN, "--startup-timeout", "120", "--peer-timeout", "10", "--json"]
    procs = {role: subprocess.Popen([*base, role], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for role in ("firmware", "plant")}
    outs = {role: p.communicate(timeout=600) for role, p in procs.items()}
    for role, p in procs.items():
        assert p.returncode == 0, outs[role][1]
    firmware, plant = (json.loads(outs[r][0].strip().splitlines()[-1]) for r in ("firmware", "plant"))
    assert firmware["ticks"] == plant["ticks"] == 200 and "mrse_deg" in firmware
    assert np.all(np.isfinite(plant["true_link"]["max_abs_err_deg"]))
