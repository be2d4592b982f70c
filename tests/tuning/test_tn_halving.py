"""Successive-halving PSO (tuning.halving): rungs, horizons, the full-horizon result, stops, resume."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import pytest

from tuning.benchfuncs import rastrigin, sphere
from tuning.halving import at_horizon, rung_plan
from tuning.optimizer import ALL_METHODS, METHODS, Bounds, Interrupted, minimize

BOX = Bounds(np.full(4, -5.12), np.full(4, 5.12))


@dataclass
class HorizonCost:
    """A cost with a horizon: rastrigin, shifted by an amount that vanishes on the full horizon.

    Every call appends (seconds, rows) to the shared ``calls`` list, so a test sees which horizon
    evaluated how many points.
    """

    seconds: float = 10.0
    calls: list[tuple[float, int]] = field(default_factory=list)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.calls.append((self.seconds, X.shape[0]))
        return rastrigin(X - 0.1 * (10.0 - self.seconds))


def run(**kw):
    cost = HorizonCost()
    opts = dict(population=12, max_iter=15, seed=3, horizons=(2.0, 5.0), eta=2.0) | kw
    return minimize("halving", cost, BOX, **opts), cost


def same(a, b) -> None:
    assert a.best_cost == b.best_cost and a.best_x.tobytes() == b.best_x.tobytes()
    assert a.n_evaluations == b.n_evaluations and a.n_iterations == b.n_iterations
    assert a.history.best_cost.tobytes() == b.history.best_cost.tobytes()
    assert a.history.best_x.tobytes() == b.history.best_x.tobytes()
    assert np.array_equal(a.history.mean_cost, b.history.mean_cost, equal_nan=True)


def test_registry_keeps_halving_apart_from_the_population_optimisers():
    assert "halving" in ALL_METHODS and "halving" not in METHODS


def test_rungs_run_the_documented_horizons_and_swarm_sizes():
    r, cost = run()
    # 15 iterations in 3 equal rungs: 12 particles x 5 at 2 s, 6 x 5 at 5 s, 3 x 5 at the full 10 s
    assert cost.calls == [(2.0, 12)] * 5 + [(5.0, 6)] * 5 + [(10.0, 3)] * 5
    assert r.n_evaluations == 12 * 5 + 6 * 5 + 3 * 5 and r.n_iterations == 15
    assert r.stop_reason == "max_iter" and r.method == "halving"
    # the result is a cost of the full horizon, of its own point
    assert r.best_cost == HorizonCost()(r.best_x[None, :])[0]
    assert r.best_cost == r.history.best_cost[-1]
    for rung in (slice(0, 5), slice(5, 10), slice(10, 15)):
        assert np.all(np.diff(r.history.best_cost[rung]) <= 0)  # non-increasing within a rung


def test_promotion_carries_the_best_personal_bests():
    r, cost = run()
    # the first full-horizon evaluation re-evaluates the 3 best of the 5 s rung: its best point is one of
    # the best points the 5 s rung found
    assert any(np.array_equal(r.history.best_x[10], x) for x in r.history.best_x[5:10])


def test_same_seed_same_run_with_and_without_executor_and_other_seed_differs():
    a, _ = run()
    b, _ = run()
    with ThreadPoolExecutor(max_workers=2) as ex:
        c, _ = run(executor=ex, n_chunks=2)
    d, _ = run(seed=4)
    same(a, b)
    same(a, c)
    assert not np.array_equal(a.history.best_x, d.history.best_x)


def test_default_horizons_are_fractions_of_the_full_one():
    cost = HorizonCost(seconds=28.0)
    r = minimize("halving", cost, BOX, population=4, max_iter=3, seed=0)
    assert [s for s, _ in cost.calls] == [6.0, 12.0, 28.0] and r.options["horizons"] == [6.0, 12.0]


def test_no_horizons_is_a_pso_on_the_full_horizon():
    r, cost = run(horizons=())
    assert cost.calls == [(10.0, 12)] * 15
    assert r.best_cost == HorizonCost()(r.best_x[None, :])[0]


def test_target_and_stall_act_on_the_full_horizon_only():
    r, cost = run(target=1e9)  # every cost reaches it: the run ends on the first full-horizon iteration
    assert r.stop_reason == "target" and r.n_iterations == 11 and cost.calls[-1] == (10.0, 3)
    flat = HorizonCost()
    r = minimize("halving", lambda_flat(flat), BOX, population=12, max_iter=40, seed=1, horizons=(2.0,),
                 stall_iter=3)
    assert r.stop_reason == "stall" and r.n_iterations == 20 + 4  # stalls only count in the last rung


def lambda_flat(base: HorizonCost):
    """A flat cost with the horizon of ``base``."""

    @dataclass
    class Flat:
        seconds: float = base.seconds

        def __call__(self, X: np.ndarray) -> np.ndarray:
            return np.zeros(X.shape[0])

    return Flat()


def test_a_callback_stop_in_a_short_rung_still_ends_on_the_full_horizon():
    calls = []
    r, cost = run(callback=lambda p: calls.append(p.iteration) or p.iteration == 3)
    assert r.stop_reason == "callback" and r.n_iterations == 4
    assert cost.calls[-1] == (10.0, 3) and calls == [1, 2, 3]
    assert r.best_cost == HorizonCost()(r.best_x[None, :])[0]


def _stop_after(k: int):
    def callback(p) -> None:
        if p.iteration == k:
            raise KeyboardInterrupt

    return callback


@pytest.mark.parametrize("k", [1, 5, 6, 10, 11, 14])  # inside rungs and on both sides of the promotions
def test_resume_is_bit_for_bit_from_any_iteration(k):
    full, _ = run()
    with pytest.raises(Interrupted) as info:
        run(callback=_stop_after(k))
    part = info.value.result
    assert part.n_iterations == k and part.stop_reason == "interrupted"
    assert part.history.best_cost.tobytes() == full.history.best_cost[:k].tobytes()
    state = json.loads(json.dumps(part.state, default=np.ndarray.tolist))
    resumed, cost = run(resume=state)
    same(resumed, full)
    assert sum(n for _, n in cost.calls) == full.n_evaluations - part.n_evaluations


def test_resume_refuses_other_settings():
    with pytest.raises(Interrupted) as info:
        run(callback=_stop_after(4))
    with pytest.raises(ValueError, match="resume: horizons"):
        run(horizons=(3.0, 5.0), resume=info.value.result.state)


def test_rung_plan():
    assert rung_plan(30, 60, 3, 2.0, None) == ([30, 15, 8], [20, 40, 60])
    assert rung_plan(30, 10, 2, 3.0, [3, 1]) == ([30, 10], [8, 10])
    assert rung_plan(5, 3, 3, 5.0, None) == ([5, 2, 2], [1, 2, 3])
    with pytest.raises(ValueError, match="max_iter: 2 iterations leave a rung empty"):
        rung_plan(30, 2, 3, 2.0, None)
    with pytest.raises(ValueError, match="split: 2 shares for 3 rungs"):
        rung_plan(30, 60, 3, 2.0, [1, 1])
    with pytest.raises(ValueError, match="split: every share"):
        rung_plan(30, 60, 2, 2.0, [1, 0])


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(horizons=(2.0, 10.0)), r"horizons\[1\] = 10.0: must be > 0 and < the cost's full horizon"),
        (dict(horizons=(5.0, 2.0)), "horizons: must be strictly increasing"),
        (dict(horizons=(-1.0,)), r"horizons\[0\] = -1.0"),
        (dict(eta=0.5), "eta"),
        (dict(population=1), "population"),
        (dict(max_iter=2), "max_iter"),
        (dict(topology="ring", ring_k=2), "ring_k: 2 neighbours per side need at least 5 particles"),
        (dict(schedule="nope"), "schedule"),
    ],
)
def test_bad_settings_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        run(**kw)


def test_a_cost_without_a_horizon_is_refused():
    with pytest.raises(ValueError, match="cost: the halving optimiser needs a cost with a horizon"):
        minimize("halving", sphere, BOX, max_iter=6)


def test_at_horizon_copies_a_dataclass_cost_and_uses_at_seconds():
    base = HorizonCost(seconds=10.0)
    short = at_horizon(base, 4.0)
    assert isinstance(short, HorizonCost) and short.seconds == 4.0 and base.seconds == 10.0

    class Own:
        seconds = 8.0

        def at_seconds(self, s):
            return ("own", s)

    assert at_horizon(Own(), 3.0) == ("own", 3.0)


def test_on_the_loop_cost():
    from firmware.registry import make_firmware
    from plant.robot import PlantParams
    from tuning.tune import LoopCost

    fw = make_firmware("pid", "fixed")
    plant = PlantParams.default()
    cost = LoopCost(fw, plant, 0.6, True)
    short = at_horizon(cost, 0.3)
    assert isinstance(short, LoopCost) and short.seconds == 0.3 and cost.seconds == 0.6
    lo, hi = fw.gain_bounds
    r = minimize("halving", cost, Bounds(lo, hi), population=4, max_iter=4, seed=1, horizons=(0.3,),
                 init_positions=fw.default_gains[None, :])
    assert r.n_evaluations == 4 * 2 + 2 * 2
    assert cost.counts[0] == 2 * 2  # the full-horizon cost evaluated the last rung only
    assert r.best_cost == LoopCost(fw, plant, 0.6, True)(r.best_x[None, :])[0]


def test_through_tune_interrupted_and_resumed(monkeypatch, tmp_path):
    import tuning.tune as tt
    from firmware.registry import make_firmware
    from plant.robot import PlantParams
    from tuning.tune import LoopCost, TuneInterrupted, resume_tune, write_tune_outputs

    # tune() accepts the names of tuning.optimizer.METHODS until the one-line patch of the report (check
    # against ALL_METHODS) is applied in tuning/tune.py; this stands in for that patch.
    monkeypatch.setattr(tt, "METHODS", ALL_METHODS, raising=False)
    settings = dict(optimizer="halving", particles=6, iterations=6, seconds=1.4, seed=2)
    full = tt.tune(**settings)
    r = full.result
    assert r.method == "halving" and r.options["horizons"] == [0.3, 0.6]
    assert r.n_evaluations == 2 * (6 + 3 + 2)
    fw = make_firmware("pid", "fixed")
    assert r.best_cost == LoopCost(fw, PlantParams.default(), 1.4, True)(r.best_x[None, :])[0]
    with pytest.raises(TuneInterrupted) as info:
        tt.tune(callback=_stop_after(3), **settings)
    out = tmp_path / "t"
    write_tune_outputs(out, info.value.result, "test")
    resumed = resume_tune(out)
    same(resumed.result, r)
