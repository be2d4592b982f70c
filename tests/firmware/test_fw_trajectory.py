"""On-chip trajectory: continuity, reachability by IK, the task geometry, the dropped feed-forward terms."""

import numpy as np

from firmware import model
from firmware import trajectory as T

P = model.MODEL
REF = np.array([T.reference(P, k) for k in range(-1, T.N_TICKS + 1000)], dtype=np.float64)
Q, QD, QDD = REF[:, 0:2], REF[:, 2:4], REF[:, 4:6]
DT = 1e-3


def test_starts_on_the_horizontal_line_at_rest_and_holds_after_28s() -> None:
    assert np.all(REF[:2] == 0.0)
    x, y = T.fk(P, np.float32(0.0), np.float32(0.0))
    assert np.isclose(x, 0.48) and y == 0.0
    assert np.all(QD[T.N_TICKS + 1:] == 0.0) and np.all(QDD[T.N_TICKS + 1:] == 0.0)
    assert np.all(Q[T.N_TICKS + 1:] == Q[T.N_TICKS + 1])


def test_continuous_in_position_velocity_and_acceleration() -> None:
    # one tick moves at most max|qd| dt (+ float32 rounding of the IK, a few 1e-7 rad)
    assert np.max(np.abs(np.diff(Q, axis=0))) <= np.max(np.abs(QD)) * DT + 1e-6
    assert np.max(np.abs(np.diff(QD, axis=0))) <= np.max(np.abs(QDD)) * DT + 1e-4
    jerk_bound = 5.0  # rad/s^3: the quintic blends keep the acceleration continuous too
    assert np.max(np.abs(np.diff(QDD, axis=0))) <= jerk_bound * DT + 1e-3
    # derivatives consistent with the positions (central differences, float32 noise ~1e-3 rad/s)
    assert np.max(np.abs((Q[2:] - Q[:-2]) / (2 * DT) - QD[1:-1])) < 3e-3


def test_circle_reached_at_4s_and_followed_three_times() -> None:
    k4 = 4000 + 1  # REF[0] is tick -1
    xy = np.array([T.fk(P, np.float32(a), np.float32(b)) for a, b in Q[k4:T.N_TICKS + 1:10]], np.float64)
    r = np.hypot(xy[:, 0] - 0.30, xy[:, 1] - 0.30)
    assert np.max(np.abs(r - 0.05)) < 1e-6  # IK reaches every point of the circle
    ang = np.unwrap(np.arctan2(xy[:, 1] - 0.30, xy[:, 0] - 0.30))
    assert np.isclose(ang[-1] - ang[0], 6 * np.pi, atol=1e-4)
    assert np.all(Q[k4:, 1] > 0)  # fixed elbow: q2 > 0 throughout the circle


def test_dropped_jerk_terms_are_below_a_sixth_of_a_pwm_step() -> None:
    jerk = np.diff(QDD, axis=0) / DT
    tau = np.array([model.inverse_dynamics(P, *[np.float32(v) for v in r]) for r in REF[::5]], np.float64)
    dtau = np.diff(tau, axis=0) / (5 * DT)
    for j in range(2):
        la, jm, km, n = (float(P[i + j]) for i in (model.P_LA1, model.P_JM1, model.P_KM1, model.P_N1))
        dropped = la * jm / km * n * np.abs(jerk[:, j]).max() + la / (n * km) * np.abs(dtau[:, j]).max()
        assert dropped < 1e-3, (j, dropped)
