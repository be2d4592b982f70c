"""The position-domain peer study files (studies/peer3r_pdc_*.toml): their cases, the reference's optimiser
settings, the published gain sets, and a whole study (tune every optimiser on every cost, then report) on a
tiny budget."""

import math
from pathlib import Path

import numpy as np
import pytest

from tuning.study import run_study
from tuning.studyfile import load_study

ROOT = Path(__file__).resolve().parents[2]
STUDIES = {c: ROOT / "studies" / f"peer3r_pdc_{c}.toml" for c in ("linear", "circular")}


@pytest.mark.parametrize("contour", list(STUDIES))
def test_the_cases_are_the_papers(contour) -> None:
    s = load_study(STUDIES[contour]).settings
    names = [c.name for c in s.cases()]
    published = [f"{o}-{c}-{contour}" for o in ("de", "ga", "pso") for c in ("ise", "iae", "msmae")]
    tuned = [f"{o}-{c}-pdc" for o in ("de", "pso", "ga") for c in ("ise", "iae", "msmae")]
    assert names == tuned + published
    assert (s.particles, s.iterations, s.costs, s.tuners) == (30, 31, ("ise", "iae", "msmae"),
                                                              ("de", "pso", "ga"))
    assert s.options_of("de") == {"strategy": "rand1bin", "F": 0.8, "CR": 0.7, "boundary": "clip"}
    assert s.options_of("pso")["schedule"] == "alpha-linear" and s.options_of("pso")["c1"] == 0.5
    assert s.options_of("ga")["mutation_scale"] == 1.0 and s.options_of("ga")["elite_count"] == 2
    assert s.gain_bounds == {"kp": (0.0, 1e4), "kd": (0.0, 1e4), "ki": (0.0, 1e4)}
    assert s.seconds == (1.001 if contour == "linear" else 8.001)
    assert load_study(STUDIES[contour], ["tune.bounds={kp=[100,1e4],kd=[100,1e4],ki=[100,1e4]}",
                                         "options.bumpless=false", "options.epsilon=0.1"]).settings.options \
        == {"epsilon": 0.1, "bumpless": False, "rate_ticks": 1}


def test_tuned_by_restricts_the_optimisers_with_several_costs_too() -> None:
    s = load_study(STUDIES["linear"], ['tune.tuned_by={pdc=["de"]}']).settings
    assert [c.name for c in s.cases() if c.optimizer] == ["de-ise-pdc", "de-iae-pdc", "de-msmae-pdc"]


def test_the_assumptions_switch_from_the_command_line() -> None:
    sets = ["tune.optimizer_options.pso.draws=dimension", "tune.optimizer_options.pso.eps=0.05",
            "options.rate_ticks=10"]
    s = load_study(STUDIES["linear"], sets).settings
    pso = s.options_of("pso")
    assert pso["draws"] == "dimension" and pso["eps"] == 0.05 and pso["c2"] == 1.0  # the rest kept
    assert s.options_of("de")["boundary"] == "clip" and s.options["rate_ticks"] == 10
    with pytest.raises(ValueError, match="is not a table"):
        load_study(STUDIES["linear"], ["tune.optimizer_options.pso.draws.x=1"])


def test_published_gains_are_tables_6_and_7_in_joint_major_order() -> None:
    line = {g.name: g for g in load_study(STUDIES["linear"]).settings.gain_sets}
    circle = {g.name: g for g in load_study(STUDIES["circular"]).settings.gain_sets}
    assert line["de-ise-linear"].gains == {"kp1": 100, "kd1": 100, "ki1": 100, "kp2": 4885, "kd2": 10000,
                                           "ki2": 10000, "kp3": 155, "kd3": 385, "ki3": 9783}
    assert circle["pso-msmae-circular"].gains["ki3"] == 226 and circle["ga-iae-circular"].gains["kp1"] == 517
    assert len(line) == len(circle) == 9


def test_a_tiny_study_tunes_every_optimiser_on_every_cost_and_reports_the_contour_error() -> None:
    study = load_study(STUDIES["linear"], ["tune.particles=5", "tune.iterations=2", "study.seconds=0.201"])
    from hil.system import load_system

    result = run_study(study.settings, plant=load_system(study.arm).arm)
    rows = {r["case"]: r for r in result.rows}
    assert len(rows) == 18
    for case in ("de-ise-pdc", "pso-iae-pdc", "ga-msmae-pdc"):
        r = rows[case]
        assert math.isfinite(r["contour_error_m"]) and r["contour_error_max_m"] >= r["contour_error_m"] > 0
        assert r["contour_error_rms_m"] >= r["contour_error_m"]
        assert 0 < r["mean_torque_j1_nm"] <= 15.0 and math.isnan(r["mean_torque_j4_nm"])
    costs = {c.name: c.cost for c in result.gains}
    assert costs["de-ise-pdc"] == "ise" and costs["ga-msmae-pdc"] == "msmae"
    tuned = np.array([rows[f"{o}-ise-pdc"]["contour_error_m"] for o in ("de", "pso", "ga")])
    assert np.all(tuned < 0.05)


def test_a_tune_on_another_contour_with_its_early_stop_resumes_to_the_same_result(tmp_path) -> None:
    """tune() on the arm's circle (task_params) with the studies' early stop, interrupted after its second
    iteration and resumed: the uninterrupted run's result, and the saved settings name both."""
    from hil.loop import EarlyStop
    from hil.system import load_system
    from tuning.tune import TuneInterrupted, load_state, resume_tune, tune, write_tune_outputs

    arm = load_system(ROOT / "arms" / "planar3r.toml").arm
    circle = load_study(STUDIES["circular"]).settings.task_params
    kw = dict(controller="pdc", arith="fixed", optimizer="pso", particles=4, iterations=4, seed=2,
              seconds=0.3, cost="iae", plant_params=arm, task_params=circle,
              early_stop=EarlyStop(3.0, 100.0), schedule="alpha-linear", c1=0.5, c2=1.0, boundary="clip")
    whole = tune(**kw)
    assert whole.fw.task.n_ticks == 8000  # the circle, not the arm file's line

    def stop(p) -> None:
        if p.iteration == 2:
            raise KeyboardInterrupt

    with pytest.raises(TuneInterrupted) as exc:
        tune(**kw, callback=stop)
    write_tune_outputs(tmp_path / "run", exc.value.result, "test")
    saved = load_state(tmp_path / "run").settings
    assert saved["task_params"]["contour"] == "circle" and saved["early_stop"]["max_error_rad"] == 3.0
    resumed = resume_tune(tmp_path / "run")
    assert resumed.result.best_x.tobytes() == whole.result.best_x.tobytes()
    assert resumed.result.best_cost == whole.result.best_cost
