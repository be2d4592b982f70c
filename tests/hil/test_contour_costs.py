"""The contour costs of the loop kernel (hil/loop.py: ise, iae, msmae of reference/peer-3r-position-domain.md
sections 3.5 and 5) against the same figures computed in numpy from a recorded run: the true tip every 10th
period, its signed distance to the line or its radius error on the circle, rectangle rule, N - 1 std."""

import math
from pathlib import Path

import numpy as np
import pytest

from hil.loop import CONTOUR_SAMPLE_TICKS, EarlyStop, contour_error, simulate, simulate_batch
from hil.system import load_system

ROOT = Path(__file__).resolve().parents[2]
ARM = ROOT / "arms" / "planar3r.toml"
CIRCLE = {"contour": "circle", "center": [0.0, 0.0], "radius": 0.6, "phi": math.pi / 3, "seconds": 8.0,
          "links": [0.5, 0.5, 0.3]}
# the published PSO-ISE gains of each contour (Tables 6, 7), joint-major (kp, kd, ki per joint)
GAINS = {"line": [839.0, 3276.0, 9997.0, 4098.0, 666.0, 260.0, 2657.0, 291.0, 4773.0],
         "circle": [4190.0, 6708.0, 5826.0, 5728.0, 7823.0, 8660.0, 6905.0, 4957.0, 317.0]}


def _tip(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q1, q12, q123 = q[:, 0], q[:, 0] + q[:, 1], q.sum(1)
    return (0.5 * np.cos(q1) + 0.5 * np.cos(q12) + 0.3 * np.cos(q123),
            0.5 * np.sin(q1) + 0.5 * np.sin(q12) + 0.3 * np.sin(q123))


@pytest.mark.parametrize("contour", ["line", "circle"])
def test_contour_costs_are_the_recorded_runs(contour) -> None:
    system = load_system(ARM) if contour == "line" else load_system(ARM, CIRCLE)
    fw = system.firmware("pdc", "float")
    seconds = 0.6 if contour == "line" else 2.0
    gains = np.array(GAINS[contour])
    early = EarlyStop(max_error_rad=3.0, max_saturated_s=100.0)  # the published gains saturate (the studies')
    trace = simulate(fw, gains, system.arm, seconds, early)
    assert trace.stop_reason == "completed"
    x, y = _tip(trace.q_true[::CONTOUR_SAMPLE_TICKS])
    ec = (x - y) / math.sqrt(2) if contour == "line" else np.hypot(x, y) - 0.6
    a = np.abs(ec)
    want = {"ise": float(np.sum(ec**2) * 0.01), "iae": float(np.sum(a) * 0.01),
            "msmae": float(a.mean() + a.std(ddof=1) + a.max())}
    assert len(ec) == round(seconds * 100) and a.max() > 1e-6  # the run leaves the contour
    for cost, value in want.items():
        got = simulate_batch(fw, gains[None, :], system.arm, seconds, early, cost=cost).costs[0]
        assert got == pytest.approx(value, rel=1e-9, abs=1e-15), cost


def test_contour_error_signs() -> None:
    line = np.array([0.0, 0.5, 0.5, 0.2, 0.2, 0.0, 0.0, 0.0])
    circle = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6])
    assert contour_error(line, 0.6, 0.5) == pytest.approx(0.1 / math.sqrt(2))  # (x - y) / sqrt 2
    assert contour_error(line, 0.6, 0.6) == pytest.approx(0.0, abs=1e-15)
    assert contour_error(circle, 0.0, 0.7) == pytest.approx(0.1)
    assert contour_error(circle, -0.3, 0.0) == pytest.approx(-0.3)


def test_a_contour_cost_needs_a_contour_task() -> None:
    system = load_system(ROOT / "arms" / "dh3dof.toml")
    fw = system.firmware("pid", "fixed", feedforward=False)
    with pytest.raises(ValueError, match="has no contour"):
        simulate_batch(fw, fw.default_gains[None, :], system.arm, 0.01, cost="ise")
