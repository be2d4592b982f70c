"""The optimiser settings of the position-domain peer study: PSO's inertia of eqs. 14-15 (schedule
"alpha-linear", exact values as Fractions), DE's clipping of out-of-box trial genes."""

from fractions import Fraction

import numpy as np
import pytest

from tuning.de import de
from tuning.pso import coefficients, pso


def test_alpha_linear_inertia_is_eqs_14_15() -> None:
    """w^k = w_a + (w_b - w_a)(k - 1)/K, w_a = 1 - eps, w_b = (c1 + c2)/2 - 1 + eps, K = 30 moves after the
    initial swarm (max_iter = 31): 0.99 at the first move, -0.199 at the 30th (reference section 4.2)."""
    eps, c1, c2 = Fraction(1, 100), Fraction(1, 2), Fraction(1)
    w_a, w_b = 1 - eps, (c1 + c2) / 2 - 1 + eps
    for k in range(1, 31):
        want = w_a + (w_b - w_a) * (k - 1) / 30
        w, a1, a2 = coefficients("alpha-linear", k + 1, 31, c1=0.5, c2=1.0)  # the move making iteration k+1
        assert abs(Fraction(w) - want) < Fraction(1, 10**12) and (a1, a2) == (0.5, 1.0), k
    assert coefficients("alpha-linear", 31, 31, c1=0.5, c2=1.0)[0] == pytest.approx(-0.199)
    assert coefficients("alpha-linear", 2, 31, c1=0.5, c2=1.0, eps=0.1)[0] == pytest.approx(0.9)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"c1": 0.5}, "needs c1 and c2"), ({"c1": 0.5, "c2": 1.0, "w": 0.3}, "not w"),
    ({"c1": 0.5, "c2": 1.0, "eps": 1.0}, "eps"),
])
def test_alpha_linear_refuses_what_it_cannot_take(kwargs, message) -> None:
    with pytest.raises(ValueError, match=message):
        coefficients("alpha-linear", 2, 31, **kwargs)
    with pytest.raises(ValueError, match="only the 'alpha-linear' schedule takes eps"):
        coefficients("linear", 2, 31, eps=0.01)


def test_pso_runs_the_schedule_with_the_study_switches() -> None:
    r = pso(lambda X: np.sum((X - 0.3) ** 2, axis=1), [(0.0, 1.0)] * 3, n_particles=10, max_iter=31, seed=2,
            schedule="alpha-linear", c1=0.5, c2=1.0, eps=0.01, draws="particle", init_velocity="zero",
            boundary="clip", vmax_frac=1.0)
    assert r.best_cost < 1e-2 and r.n_evaluations == 310


def test_de_clip_keeps_trial_genes_on_the_walls() -> None:
    """A cost whose optimum lies beyond a wall: with clipping the trials pile up exactly on it (scipy's own
    rule redraws them inside the box, so almost never exactly there)."""
    def cost_of(seen):
        def cost(X):
            seen.append(X.copy())
            return -np.sum(X, axis=1)
        return cost

    clipped, redrawn = [], []
    de(cost_of(clipped), [(0.0, 1.0)] * 4, population=10, max_iter=15, seed=1, strategy="rand1bin",
       boundary="clip")
    de(cost_of(redrawn), [(0.0, 1.0)] * 4, population=10, max_iter=15, seed=1, strategy="rand1bin")
    on_wall = [np.mean(np.vstack(s[1:]) == 1.0) for s in (clipped, redrawn)]
    assert on_wall[0] > 0.2 and on_wall[1] < 0.01
    for s in clipped:
        assert np.all((s >= 0.0) & (s <= 1.0))
    with pytest.raises(ValueError, match="boundary"):
        de(cost_of([]), [(0.0, 1.0)] * 2, population=5, max_iter=2, seed=1, boundary="reflect")
