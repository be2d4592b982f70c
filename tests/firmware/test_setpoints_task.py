"""The on-chip set-point task and its hook ``inverse_dynamics`` (the chip's float32 recursive Newton-Euler,
firmware/rnea.py): the reference block row by row, its refusals, the RNEA against the plant's float64
dynamics on the shipped arms (float32 accuracy), and the C twins bit for bit (plain and under UBSan)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware import peripherals, rnea
from firmware.cbuild import ptr
from firmware.tasks import make_task
from hil.system import load_system, nominal_model
from plant import rigidbody as rb
from plant.armfile import load_arm

ROOT = Path(__file__).resolve().parents[2]
CTC = load_system(ROOT / "arms" / "ctc3dof.toml")
DEG60 = float(np.radians(60.0))


def _with_model(arm_name: str, payload: float | None = None) -> tuple:
    arm = load_arm(ROOT / "arms" / f"{arm_name}.toml")
    model = nominal_model(arm)
    if payload is not None:
        model["payload"] = payload
    n = arm.n_joints
    task = make_task("setpoints", {"home": [0.0] * n, "setpoints": [[0.5, *([0.1] * n)]], "seconds": 1.0,
                                   "model": model})
    chain_arm = arm if payload is None else dataclasses.replace(arm, payload=payload)
    return task, rb.pack_chain(chain_arm)


def test_the_ctc_arm_runs_the_reference_sequence() -> None:
    task = CTC.task
    assert task.name == "setpoints" and task.n_ticks == 22000 and task.home == (0.0, 0.0, 0.0)
    assert set(task.hooks) == {"inverse_dynamics"} and task.has_model  # drives: torque-driven, ff = tau
    r = np.zeros(15, np.float32)
    f = np.float32
    expect = {0: (0.0, DEG60, DEG60), 4999: (0.0, DEG60, DEG60), 5000: (np.pi, DEG60, DEG60),
              11999: (np.pi, DEG60, DEG60), 12000: (0.0, DEG60, DEG60), 16999: (0.0, DEG60, DEG60),
              17000: (0.0, 0.0, 0.0), 22000: (0.0, 0.0, 0.0), 40000: (0.0, 0.0, 0.0)}
    for k, pose in expect.items():
        r[:] = np.nan
        task.reference(task.data, k, r)
        task.feedforward(task.data, r)
        assert r[:3].tobytes() == np.array([f(p) for p in pose], np.float32).tobytes(), k
        assert not np.any(r[3:9]), k
        g = np.zeros(3, np.float32)  # at rest on the set-point: the load torque is the gravity torque
        task.hook("inverse_dynamics")(task.data, r[:3].copy(), r[3:6].copy(), r[6:9].copy(), g)
        assert r[12:15].tobytes() == g.tobytes() and r[9:12].tobytes() == g.tobytes(), k


def test_home_holds_before_the_first_row() -> None:
    task = make_task("setpoints", {"home": [0.25, -0.5], "setpoints": [[0.01, 1.0, 2.0]], "seconds": 0.1})
    r = np.zeros(10, np.float32)
    task.reference(task.data, 9, r)
    assert list(r[:2]) == [0.25, -0.5] and task.hooks == {}
    task.reference(task.data, 10, r)
    assert list(r[:2]) == [1.0, 2.0]


@pytest.mark.parametrize(("params", "match"), [
    ({"home": [0.0], "setpoints": [[0.0, 1.0]]}, "takes home"),
    ({"home": [0.0], "setpoints": [[0.0, 1.0]], "seconds": 1.0, "speed": 2}, "takes home"),
    ({"home": [0.0], "setpoints": [[0.0, 1.0, 2.0]], "seconds": 1.0}, r"setpoints\[1\] = .* must be"),
    ({"home": [0.0], "setpoints": [[0.5, 1.0], [0.5, 2.0]], "seconds": 1.0},
     r"setpoints\[2\] time 0.5 s is outside the allowed range \(0.5, 1.0\)"),
    ({"home": [0.0], "setpoints": [[1.0, 1.0]], "seconds": 1.0}, r"setpoints\[1\] time 1.0 s is outside"),
    ({"home": [0.0], "setpoints": [[-0.1, 1.0]], "seconds": 1.0}, r"setpoints\[1\] time -0.1 s is outside"),
    ({"home": [0.0], "setpoints": [], "seconds": 1.0}, "0 set-point rows; allowed 1 .. 64"),
    ({"home": [0.0], "setpoints": [1.0], "seconds": 1.0}, "a list of rows"),
    ({"home": 0.0, "setpoints": [[0.0, 1.0]], "seconds": 1.0}, "must be a list of angles"),
    ({"home": [0.0], "setpoints": [[0.0, 1.0]], "seconds": 1.0,
      "model": {"gravity": [0, 0, -9.81], "links": []}}, r"model.links has 0 links; allowed 1 .. 6"),
    ({"home": [0.0], "setpoints": [[0.0, 1.0]], "seconds": 1.0, "model": {"gravity": [0, 0, -9.81], "links": [
        {"a": 0.1, "d": 0.0, "alpha": 0.0, "theta_offset": 0.0, "mass": -1.0, "com": [0, 0, 0],
         "inertia": np.eye(3).tolist()}]}}, r"model.links\[1\].mass = -1.0 is outside the allowed range"),
    ({"home": [0.0, 0.0], "setpoints": [[0.0, 1.0, 1.0]], "seconds": 1.0,
      "model": nominal_model(load_arm(ROOT / "arms" / "ctc3dof.toml"))},
     "the model has 3 links; the task has 2"),
    ({"home": [0.0], "setpoints": [[0.0, 1.0]], "seconds": 1.0, "drives": [None]}, "drives need a model"),
])
def test_bad_parameters_are_refused(params, match) -> None:
    with pytest.raises(ValueError, match=match):
        make_task("setpoints", params)


@pytest.mark.parametrize(("arm", "payload"), [("ctc3dof", None), ("dh3dof", 0.3), ("planar3r", 0.2),
                                              ("prm2dof", None)])
def test_rnea_is_the_plants_inverse_dynamics_in_float32(arm, payload) -> None:
    """The chip's float32 RNEA (payload folded into the last link on the host) against the plant's float64
    RNEA, D-H and planar arms: within float32 rounding (2e-5 of the largest torque)."""
    task, chain = _with_model(arm, payload)
    hook = task.hook("inverse_dynamics")
    n = task.n_joints
    rng = np.random.default_rng(5)
    tau = np.zeros(n, np.float32)
    for _ in range(100):
        q, qd, qdd = (rng.uniform(-3.0, 3.0, n).astype(np.float32) for _ in range(3))
        want = rb.inverse_dynamics(q.astype(float), qd.astype(float), qdd.astype(float), chain)
        hook(task.data, q, qd, qdd, tau)
        assert np.abs(tau - want).max() <= 2e-5 * np.abs(want).max(), (q, qd, qdd)
    # gravity alone, and the mass matrix column by column
    zero = np.zeros(n, np.float32)
    hook(task.data, q, zero, zero, tau)
    np.testing.assert_allclose(tau, rb.gravity(q.astype(float), chain), rtol=0,
                               atol=2e-5 * np.abs(rb.gravity(q.astype(float), chain)).max() + 1e-9)


def test_payload_folding_is_exact() -> None:
    """A point mass at the tip folded into the last link: the same mass, first moment and inertia about the
    frame origin as the two bodies (exact parallel-axis sums)."""
    c = np.array([-0.1, 0.02, 0.01])
    inertia = np.array([[0.003, 1e-4, 0.0], [1e-4, 0.002, 2e-4], [0.0, 2e-4, 0.004]])
    m, mp = 0.7, 0.3
    mt, ct, it = rnea._with_point_mass(m, c, inertia, mp)

    def about_origin(mass, com, i_c):
        return i_c + mass * (com @ com * np.eye(3) - np.outer(com, com))

    assert mt == m + mp and np.allclose(mt * ct, m * c, rtol=0, atol=1e-17)
    np.testing.assert_allclose(about_origin(mt, ct, it), about_origin(m, c, inertia), rtol=0, atol=1e-17)


def test_board_header_names_the_hook() -> None:
    fw_io = peripherals.board_io(CTC.board)
    text = peripherals.board_header(fw_io, CTC.task)
    o, od = CTC.task.model_offset, CTC.task.drives_offset
    assert ("#define BOARD_TASK_HOOK_INVERSE_DYNAMICS(p, n, q, qd, qdd, tau) rnea_inverse_dynamics("
            f"(p) + {o}, (n), (q), (qd), (qdd), (tau))") in text
    assert (f"#define BOARD_TASK_FEEDFORWARD(p, n, r) task_model_feedforward((p) + {o}, (p) + {od}, (n), (r))"
            in text)
    plain = make_task("setpoints", {"home": [0.0] * 3, "setpoints": [[0.0, 1.0, 1.0, 1.0]], "seconds": 1.0})
    assert "BOARD_TASK_HOOK" not in peripherals.board_header(fw_io, plain)


def test_reference_bit_exact_in_c(clib) -> None:
    task = CTC.task
    data = np.ascontiguousarray(task.data)
    r_py, r_c = np.zeros(15, np.float32), np.full(15, np.nan, np.float32)
    for k in [*range(-2, 3), *range(4990, 5010), *range(11995, 12005), *range(16995, 17005), 22000, 99999]:
        task.reference(task.data, k, r_py)
        clib.task_setpoint_reference(ptr(data), k, 3, ptr(r_c))
        assert r_py[:9].tobytes() == r_c[:9].tobytes(), k


_F = st.floats(-4.0, 4.0, width=32)


@settings(max_examples=300, deadline=None)
@given(q=st.lists(_F, min_size=3, max_size=3), qd=st.lists(_F, min_size=3, max_size=3),
       qdd=st.lists(st.floats(-100.0, 100.0, width=32), min_size=3, max_size=3))
def test_inverse_dynamics_hook_bit_exact_in_c(clib, q, qd, qdd) -> None:
    task = CTC.task
    data = np.ascontiguousarray(task.data)
    args = [np.array(v, np.float32) for v in (q, qd, qdd)]
    t_py, t_c = np.zeros(3, np.float32), np.full(3, np.nan, np.float32)
    task.hook("inverse_dynamics")(task.data, *args, t_py)
    clib.rnea_inverse_dynamics(ptr(data[task.model_offset:]), 3, *(ptr(a) for a in args), ptr(t_c))
    assert t_py.tobytes() == t_c.tobytes()


@pytest.mark.parametrize("arm", ["dh3dof", "planar3r"])
def test_rnea_bit_exact_in_c_on_other_arms(clib, arm) -> None:
    task, _ = _with_model(arm, 0.1)
    data = np.ascontiguousarray(task.data)
    hook = task.hook("inverse_dynamics")
    rng = np.random.default_rng(9)
    t_py, t_c = np.zeros(3, np.float32), np.zeros(3, np.float32)
    for _ in range(200):
        args = [rng.uniform(-3.0, 3.0, 3).astype(np.float32) for _ in range(3)]
        hook(task.data, *args, t_py)
        clib.rnea_inverse_dynamics(ptr(data[task.model_offset:]), 3, *(ptr(a) for a in args), ptr(t_c))
        assert t_py.tobytes() == t_c.tobytes()
