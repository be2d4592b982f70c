"""The direct loop: batch rows equal single runs bit for bit; compiled equals interpreted; early stop."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware import make_firmware
from hil.loop import PENALTY_COST, EarlyStop, simulate, simulate_batch
from plant.robot import PlantParams

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_batch_rows_equal_single_runs(arith: str) -> None:
    fw = make_firmware("pid", arith)
    gains = np.array([fw.default_gains, fw.default_gains * 0.5, fw.default_gains * 1.5])
    batch = simulate_batch(fw, gains, seconds=2.0)
    for row, cost in zip(gains, batch.costs, strict=True):
        single = simulate(fw, row, seconds=2.0)
        assert single.meta["mrse_deg_loop"] == cost  # exact: same kernel, same order of operations


def test_payload_changes_the_run() -> None:
    fw = make_firmware("pid", "fixed")
    a = simulate(fw, seconds=1.0)
    b = simulate(fw, plant_params=PlantParams.default(payload_kg=0.3), seconds=1.0)
    assert not np.array_equal(a.q_true, b.q_true)


def test_diverging_gains_stop_early_with_penalty() -> None:
    fw = make_firmware("pid", "fixed")
    zero = np.zeros(len(fw.gain_names))  # no feedback: the arm falls under gravity
    res = simulate_batch(fw, zero[None, :], seconds=28.0)
    assert res.stop_reasons[0] in ("diverged", "saturated")
    assert res.ticks[0] < 28_000
    assert res.costs[0] > PENALTY_COST


@pytest.mark.parametrize("seconds", [-1.0, 0.0, 0.0004, float("nan"), 4000.0])
def test_bad_seconds_is_rejected(seconds: float) -> None:
    fw = make_firmware("pid", "fixed")
    with pytest.raises(ValueError, match="seconds"):
        simulate(fw, seconds=seconds)
    with pytest.raises(ValueError, match="seconds"):
        simulate_batch(fw, fw.default_gains[None, :], seconds=seconds)


def test_saturation_limit_shorter_than_a_period_is_rejected() -> None:
    fw = make_firmware("pid", "fixed")
    with pytest.raises(ValueError, match="max_saturated_s"):
        simulate(fw, seconds=1.0, early_stop=EarlyStop(max_saturated_s=1e-4))


SCRIPT = """
import json, sys, numpy as np
from firmware import make_firmware
from hil.loop import simulate
tr = simulate(make_firmware(sys.argv[1], sys.argv[2]), seconds=float(sys.argv[3]))
print(json.dumps({"q": tr.q_true.tobytes().hex(), "v": tr.volts.tobytes().hex()}))
"""


@pytest.mark.parametrize("arith", ["fixed", "float"])
def test_compiled_equals_interpreted(arith: str) -> None:
    def run(disable_jit: str) -> dict:
        env = dict(os.environ, NUMBA_DISABLE_JIT=disable_jit)
        out = subprocess.run([sys.executable, "-c", SCRIPT, "pid", arith, "0.2"], cwd=ROOT, env=env,
                             capture_output=True, text=True, check=True)
        return json.loads(out.stdout)

    assert run("1") == run("0")


def test_a_plant_at_another_period_than_the_isr_is_refused_by_both_loops() -> None:
    """The ISR's filters, integrators and trajectory assume 1 ms: a 2 ms plant would run silently wrong."""
    import can

    from hil.nodes import PlantNode

    slow = PlantParams.default().replace(dt=0.002)
    with pytest.raises(ValueError, match=r"PlantParams.dt = 0.002 s differs from the firmware's control"):
        simulate(make_firmware("pid", "fixed"), None, slow, 0.1)
    with can.Bus(interface="virtual", channel="dt-check") as bus, pytest.raises(
            ValueError, match="differs from the firmware's control period"):
        PlantNode(bus, slow, tbprd=3750)
