"""Acceptance runs on the full 28 s task (marked slow: CI runs them with ``-m slow``).

They check the figures the issues set as targets that can be asserted without a stopwatch: the PSO-tuned
fixed-point PID tracks to below 0.02 deg MRSE and 4x better than untuned starting gains, every controller and
arithmetic completes the task, and the CAN loop reproduces the direct loop over the whole task.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware import make_firmware
from firmware.registry import BUILTIN_CONTROLLERS, get_spec
from firmware.tasks import DEFAULT_TASK
from hil.canrun import run_can
from hil.loop import simulate
from plant.robot import PlantParams
from tuning.tune import tune

pytestmark = pytest.mark.slow

#: The built-in controllers that run on the study's task (computed-torque control needs a task with an
#: inverse-dynamics hook, which the 2-DOF circle has not).
ON_THE_DEFAULT_TASK = tuple(c for c in BUILTIN_CONTROLLERS
                            if set(get_spec(c).task_hooks) <= set(DEFAULT_TASK.hooks))

#: Untuned gains (soft, no integral to speak of): the start PSO must improve on.
UNTUNED_PID = np.array([150.0, 300.0, 2.0, 150.0, 300.0, 2.0])


def test_pso_tuned_fixed_point_pid_meets_the_target() -> None:
    tr = tune("pid", "fixed", "pso", particles=16, iterations=30, seed=1, payload_kg=0.0,
              start_gains=UNTUNED_PID)
    best, start = tr.result.best_cost, tr.start_cost
    # joint 1 counts 0.025 deg on the link: half a count of uniform quantisation error alone is 0.00625 deg
    assert best < 0.02, best
    assert start / best >= 4.0, (start, best)


@pytest.mark.parametrize("arith", ["fixed", "float"])
@pytest.mark.parametrize("controller", ON_THE_DEFAULT_TASK)
@pytest.mark.parametrize("payload", [0.0, 0.3])
def test_every_controller_completes_the_task(controller: str, arith: str, payload: float) -> None:
    fw = make_firmware(controller, arith)
    trace = simulate(fw, plant_params=PlantParams.default(payload_kg=payload))
    assert trace.stop_reason == "completed" and len(trace.t) == 28_000
    assert np.all(trace.fault == 0)
    assert np.all(np.abs(trace.volts) <= 24.0)
    mrse = np.degrees(np.hypot(trace.error[:, 0], trace.error[:, 1])).mean()
    assert mrse < 1.0, mrse  # untuned defaults: tracking, not a target figure


def test_full_task_over_the_default_in_process_bus_equals_direct_loop() -> None:
    fw = make_firmware("pid", "fixed")
    direct = simulate(fw)
    res = run_can(fw, seconds=28.0, interface="inproc", channel="acceptance-full")
    for field in ("q_des", "q_true", "q_meas", "volts", "fault"):
        assert np.array_equal(getattr(direct, field), getattr(res.trace, field)), field
