"""Robust tuning: one gain set for several payloads / perturbed plants, costs aggregated exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from plant.perturb import draw_plants
from plant.robot import PlantParams
from tuning.tune import (
    STATE_FILE,
    LoopCost,
    TuneInterrupted,
    load_state,
    resume_tune,
    scenario_table,
    scenarios_of,
    tune,
    with_payload,
    write_tune_outputs,
)

SMALL = {"controller": "pid", "arith": "fixed", "particles": 5, "iterations": 3, "seed": 4, "seconds": 1.0}
PAYLOADS = (0.0, 0.1, 0.3)


def _population(fw, n: int = 6, seed: int = 0) -> np.ndarray:
    lo, hi = fw.gain_bounds
    rng = np.random.default_rng(seed)
    return np.vstack([fw.default_gains, lo + (hi - lo) * rng.uniform(0.05, 0.3, (n - 1, lo.size))])


@pytest.mark.parametrize("aggregate", ["mean", "max"])
def test_robust_cost_is_the_aggregate_of_the_scenario_costs_computed_one_by_one(aggregate: str) -> None:
    from firmware.registry import make_firmware

    fw = make_firmware("pid", "fixed")
    base = PlantParams.default()
    labels, plants = scenarios_of(base, PAYLOADS, perturb=2, perturb_seed=5)
    assert [(lab["plant"], lab["payload_kg"]) for lab in labels] == [(i, m) for i in (0, 1) for m in PAYLOADS]
    X = _population(fw)
    robust = LoopCost(fw, base, 1.0, screen=False, scenarios=plants, aggregate=aggregate)(X)
    one_by_one = np.stack([LoopCost(fw, p, 1.0, screen=False)(X) for p in plants])
    expected = one_by_one.mean(axis=0) if aggregate == "mean" else one_by_one.max(axis=0)
    assert robust.tobytes() == expected.tobytes()
    assert len(set(one_by_one[:, 0])) == len(plants)  # the scenarios really differ


def test_scenarios_are_the_drawn_plants_at_every_payload() -> None:
    base = PlantParams.default()
    _, plants = scenarios_of(base, (0.0, 0.2), perturb=3, perturb_seed=9)
    drawn = draw_plants(base, 3, np.random.default_rng(9))
    assert plants == tuple(with_payload(p, m) for p in drawn for m in (0.0, 0.2))
    assert scenarios_of(base)[1] == (base,)


def test_one_payload_is_the_plain_tune_bit_for_bit() -> None:
    plain = tune(**SMALL, payload_kg=0.2)
    robust = tune(**SMALL, payloads=[0.2])
    assert robust.result.best_x.tobytes() == plain.result.best_x.tobytes()
    assert robust.result.history.best_cost.tobytes() == plain.result.history.best_cost.tobytes()
    assert robust.robust and not plain.robust


@pytest.mark.parametrize("aggregate", ["mean", "max"])
def test_robust_tune_best_cost_is_the_aggregate_of_its_scenario_table(aggregate: str) -> None:
    tr = tune(**SMALL, payloads=PAYLOADS, aggregate=aggregate)
    costs = np.array([row["cost"] for row in scenario_table(tr)])
    assert [row["payload_kg"] for row in scenario_table(tr)] == list(PAYLOADS)
    agg = costs.mean() if aggregate == "mean" else costs.max()
    assert tr.result.best_cost == agg


def test_robust_tune_resumes_bit_for_bit(tmp_path) -> None:
    settings = {**SMALL, "iterations": 5, "payloads": (0.0, 0.3), "perturb": 1, "aggregate": "max"}
    whole = tune(**settings)

    def stop(p) -> None:
        if p.iteration == 2:
            raise KeyboardInterrupt

    with pytest.raises(TuneInterrupted) as exc:
        tune(**settings, callback=stop)
    out = tmp_path / "run"
    write_tune_outputs(out, exc.value.result, "test")
    saved = json.loads((out / STATE_FILE).read_text())["settings"]
    assert (saved["payloads"], saved["aggregate"], saved["perturb"]) == ([0.0, 0.3], "max", 1)
    resumed = resume_tune(out)
    assert resumed.result.best_x.tobytes() == whole.result.best_x.tobytes()
    assert resumed.result.history.best_cost.tobytes() == whole.result.history.best_cost.tobytes()
    with pytest.raises(ValueError, match=r"aggregate = 'mean' differs from the saved run's 'max'"):
        load_state(out).check_given("aggregate", "mean")


def test_robust_summary_lists_every_scenario(tmp_path) -> None:
    tr = tune(**SMALL, payloads=(0.0, 0.3))
    summary = write_tune_outputs(tmp_path / "t", tr, "test")
    assert [s["payload_kg"] for s in summary["scenarios"]] == [0.0, 0.3]
    assert summary["provenance"]["payloads_kg"] == [0.0, 0.3]


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"payloads": [0.0, 1.5]}, r"payloads = \[0.0, 1.5\]: must be a non-empty list of kg, each in \[0, 1\]"),
    ({"payloads": []}, r"payloads = \[\]: must be a non-empty list"),
    ({"aggregate": "median"}, r"aggregate = 'median' is not one of \['mean', 'max'\]"),
    ({"perturb": -1}, r"perturb = -1: must be an integer in \[0, 1000\]"),
    ({"payloads": [0.0] * 11, "perturb": 100}, r"payloads x perturb = 11 x 100 scenarios: at most 1000"),
])
def test_bad_robust_settings_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        tune(**SMALL, **kwargs)
