"""The planar 3R contour tasks (firmware/contour.py, reference/peer-3r-position-domain.md section 3): Table
3's peak joint speeds, the start and end poses of sections 3.2 and 3.3, the rates against the angles, the tip
on the contour, and the position-domain hook against the time reference; refusals."""

import math
from pathlib import Path

import numpy as np
import pytest

from firmware import contour
from firmware.tasks import make_task
from hil.system import load_system

ROOT = Path(__file__).resolve().parents[2]
PHI = math.pi / 3
LINKS = [0.5, 0.5, 0.3]
LINE = {"contour": "line", "start": [0.5, 0.5], "end": [0.7, 0.7], "phi": PHI, "seconds": 1.0, "links": LINKS}
CIRCLE = {"contour": "circle", "center": [0.0, 0.0], "radius": 0.6, "phi": PHI, "seconds": 8.0,
          "links": LINKS}


def _run(task):
    r = np.zeros(15, np.float32)
    out = []
    for k in range(task.n_ticks + 5):
        task.reference(task.data, k, r)
        out.append(r[:9].astype(np.float64))
    return np.array(out)


@pytest.fixture(scope="module")
def runs():
    return {name: (make_task("planar3r-contour", p), _run(make_task("planar3r-contour", p)))
            for name, p in (("line", LINE), ("circle", CIRCLE))}


def test_peak_joint_speeds_are_table_3s(runs) -> None:
    _, line = runs["line"]
    _, circle = runs["circle"]
    assert np.argmax(np.abs(line[:, 3:6]).max(0)) == 1 and round(np.abs(line[:, 4]).max(), 3) == 1.281
    assert np.argmax(np.abs(circle[:, 3:6]).max(0)) == 0 and round(np.abs(circle[:, 3]).max(), 3) == 2.290


def test_start_and_end_poses_are_sections_3_2_and_3_3(runs) -> None:
    line_task, line = runs["line"]
    circle_task, circle = runs["circle"]
    assert np.allclose(line[0, :3], [-0.5309, 2.2648, -0.6866], atol=5e-5)
    assert np.allclose(line[-1, :3], [-0.1142, 1.5783, -0.4169], atol=5e-5)
    assert np.allclose(circle[0, :3], [-1.5480, 2.0488, 0.5464], atol=5e-5)
    assert abs(circle[-1, 0] - 4.7352) < 5e-5 and abs(circle[-1, 2] - (0.5464 - 2 * math.pi)) < 5e-4
    assert 0.90 < circle[:, 1].min() and circle[:, 1].max() < 2.54  # q2 in [0.902, 2.532]
    # the master rises, to float32 noise
    assert np.all(np.diff(circle[:, 0]) > -1e-5) and np.all(np.diff(line[:, 0]) > -1e-5)
    for task, run in ((line_task, line), (circle_task, circle)):
        assert task.home == tuple(np.float32(run[0, :3]).tolist())
        assert np.all(run[task.n_ticks:, 3:] == 0) and np.all(run[task.n_ticks:, :3] == run[-1, :3])
        assert np.all(run[0, 3:9] == 0) or np.allclose(run[0, 3:6], 0)  # rest to rest


def test_rates_are_the_derivatives_of_the_angles(runs) -> None:
    """Central differences of the float32 angles (their noise, up to 5e-6 rad near the circle's end, is
    2.5e-3 rad/s in a difference over 2 ms) against the chip's rates."""
    for _, run in runs.values():
        q, qd, qdd = run[:, :3], run[:, 3:6], run[:, 6:9]
        dt = 1e-3
        mid = slice(1, len(run) - 6)
        assert np.max(np.abs((q[2:-5] - q[:-7]) / (2 * dt) - qd[mid])) < 1e-2
        assert np.max(np.abs((qd[2:-5] - qd[:-7]) / (2 * dt) - qdd[mid])) < 5e-3


def test_the_tip_is_on_the_contour_at_the_fixed_orientation(runs) -> None:
    for name, (_, run) in runs.items():
        q1, q12, q123 = run[:, 0], run[:, 0] + run[:, 1], run[:, :3].sum(1)
        x = 0.5 * np.cos(q1) + 0.5 * np.cos(q12) + 0.3 * np.cos(q123)
        y = 0.5 * np.sin(q1) + 0.5 * np.sin(q12) + 0.3 * np.sin(q123)
        ec = (x - y) / math.sqrt(2) if name == "line" else np.hypot(x, y) - 0.6
        assert np.max(np.abs(ec)) < 2e-6 and np.max(np.abs(q123 - PHI)) < 1e-5


def test_position_reference_follows_the_time_reference_and_holds_its_ends(runs) -> None:
    for task, run in runs.values():
        hook = task.hook("position_reference")
        out = np.zeros(4, np.float32)
        moving = np.abs(run[:, 3]) > 0.05
        for k in range(0, task.n_ticks, 7):
            hook(task.data, np.float32(run[k, 0]), out)
            assert np.max(np.abs(out[:2] - run[k, 1:3])) < 2e-5, k
            if moving[k]:
                assert np.max(np.abs(out[2:] - run[k, 4:6] / run[k, 3])) < 1e-3, k
        n = int(task.data[contour.C_NTAB])
        table = task.data[contour.C_TABLE:].reshape(4, n)
        held = np.zeros(4, np.float32)
        ends = ((run[0, 0] - 0.3, run[0, 0] - 0.01, 0), (run[-1, 0] + 0.3, run[-1, 0] + 0.01, -1),
                (np.nan, run[0, 0] - 0.01, 0))
        for beyond, near, node in ends:
            hook(task.data, np.float32(beyond), out)
            hook(task.data, np.float32(near), held)
            assert out.tobytes() == held.tobytes() and np.allclose(out, table[:, node], rtol=0, atol=1e-6)


def test_position_reference_bounds_are_section_3_4s(runs) -> None:
    """The q'_d ranges the reference lists (section 3.4), from the table."""
    expect = {"line": ((-1.80, -1.43), (0.43, 0.80)), "circle": ((-0.64, 1.75), (-2.75, -0.36))}
    for name, (task, _) in runs.items():
        n = int(task.data[contour.C_NTAB])
        table = task.data[contour.C_TABLE:].reshape(4, n)
        for j, (lo, hi) in enumerate(expect[name]):
            assert abs(table[2 + j].min() - lo) < 0.011 and abs(table[2 + j].max() - hi) < 0.011, (name, j)


def test_the_arm_file_runs_the_line_and_carries_the_holding_torques() -> None:
    system = load_system(ROOT / "arms" / "planar3r.toml")
    assert system.task.name == "planar3r-contour" and "line" in system.task.summary
    hold = system.task.data[contour.C_HOLD:contour.C_HOLD + 3]
    q1, q12, q123 = system.task.home[0], sum(system.task.home[:2]), sum(system.task.home)
    g = [9.81 * math.cos(q1) + 4.905 * math.cos(q12) + 1.22625 * math.cos(q123),
         4.905 * math.cos(q12) + 1.22625 * math.cos(q123), 1.22625 * math.cos(q123)]  # section 1.3
    assert np.allclose(hold, g, atol=1e-5)
    circle = load_system(ROOT / "arms" / "planar3r.toml", CIRCLE)
    assert "circle" in circle.task.summary and circle.task.n_ticks == 8000


@pytest.mark.parametrize(("change", "message"), [
    ({"contour": "spiral"}, "contour = 'spiral'"),
    ({"end": [0.5, 0.5]}, "no length"),
    ({"start": [1.2, 1.2]}, "reach"),
    ({"start": [0.7, 0.7], "end": [0.5, 0.5]}, "q1 does not rise"),
    ({"seconds": 0.0}, "seconds = 0.0"),
    ({"table_points": 1}, "table_points = 1"),
    ({"links": [0.5, 0.5]}, "links"),
    ({"radius": 0.6}, "unknown parameters"),
])
def test_bad_contours_are_refused(change, message) -> None:
    with pytest.raises(ValueError, match=message):
        make_task("planar3r-contour", {**LINE, **change})
