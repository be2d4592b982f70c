"""The PSO switches the peer studies state: initial velocities zero, and r1, r2 drawn per particle."""

import numpy as np
import pytest

from tuning.pso import move, pso


def _sphere(X: np.ndarray) -> np.ndarray:
    return np.sum(X * X, axis=1)


def test_zero_initial_velocity_first_move_is_pure_attraction():
    # With V = 0 the first move of the best particle (its pbest and the gbest are where it is) leaves it in
    # place, whatever w is; with uniform initial velocities it moves.
    def moved(init_velocity: str) -> bool:
        seen = []

        def cost(X):
            seen.append(X.copy())
            return _sphere(X)

        pso(cost, [(-1.0, 1.0)] * 3, n_particles=5, max_iter=2, seed=3, init_velocity=init_velocity,
            schedule="constant", w=1.0, c1=2.0, c2=2.0, vmax_frac=None, boundary="clip")
        best = int(np.argmin(_sphere(seen[0])))
        return not np.array_equal(seen[1][best], seen[0][best])

    assert not moved("zero")
    assert moved("uniform")


def test_particle_draws_share_r_across_dimensions():
    rng = np.random.default_rng(0)
    X = np.zeros((4, 3))
    V = np.zeros((4, 3))
    P = np.ones((4, 3))                 # pbest - x = 1 in every dimension
    Pc = np.array([1.0, 2.0, 3.0, 4.0])
    lo, hi = np.full(3, -10.0), np.full(3, 10.0)
    Xn, _ = move(X, V, P, Pc, rng, (0.0, 1.0, 0.0), topology="gbest", ring_k=1, vmax=None, lo=lo, hi=hi,
                 boundary="clip", draws="particle")
    assert np.all(Xn == Xn[:, :1])      # one r1 per particle: the same step in every dimension
    Xd, _ = move(X, V, P, Pc, np.random.default_rng(0), (0.0, 1.0, 0.0), topology="gbest", ring_k=1,
                 vmax=None, lo=lo, hi=hi, boundary="clip")
    assert not np.all(Xd == Xd[:, :1])


@pytest.mark.parametrize("key, value", [("draws", "joint"), ("init_velocity", "random")])
def test_unknown_switch_values_are_refused(key, value):
    with pytest.raises(ValueError, match=key):
        pso(_sphere, [(-1.0, 1.0)] * 2, n_particles=3, max_iter=2, seed=1, **{key: value})
