"""The computed-torque peer study as a study file (studies/peer3dof_ctc.toml): its settings (Table III's
PSO, the GWO case, the printed gain sets, the payload attached while tuning), the cost J against its
definition, the set-point metrics, and a tiny-budget run of the whole study."""

import csv

import numpy as np
import pytest

from hil.loop import simulate, simulate_batch
from hil.system import load_system
from tuning import stepmetrics
from tuning.study import result_row, run_study, write_study_outputs
from tuning.studyfile import STUDIES_DIR, load_study
from tuning.tune import search_bounds

STUDY = STUDIES_DIR / "peer3dof_ctc.toml"


def test_the_study_file_states_the_reference_settings() -> None:
    f = load_study(STUDY)
    s = f.settings
    assert s.tuners == ("pso", "gwo") and s.particles == 6 and s.iterations == 5 and s.cost == "mse_xyz"
    assert s.options_of("pso") == {"schedule": "constant", "w": 1.0, "c1": 2.0, "c2": 2.0,
                                   "init_velocity": "zero", "boundary": "clip", "vmax_frac": None}
    assert s.options_of("gwo") == {} and s.tune_payload_kg == 0.16 and s.payloads_kg == (0.16,)
    assert s.tuned_by == {"ctc_nn": ("gwo",)}  # CTC-NN-GWO: no PSO case of the network
    assert [c.name for c in s.cases()] == [
        "pso-ctc-fixed", "gwo-ctc-fixed", "gwo-ctc_nn-fixed", "ctc-pso-fixed", "ctc-nn-gwo-settled-fixed",
        "pso-ctc-float", "gwo-ctc-float", "gwo-ctc_nn-float", "ctc-pso-float", "ctc-nn-gwo-settled-float"]
    system = load_system(f.arm)
    assert system.arm.payload == 0.16 and system.task.name == "setpoints"
    lo, hi = search_bounds(system.firmware("ctc", "fixed"), {k: s.gain_bounds[k] for k in ("kp", "kd")})
    assert list(hi) == [25.0] * 6 and not lo.any()
    nn = {k: v for k, v in s.gain_bounds.items() if k not in ("kp", "kd")}
    lo, hi = search_bounds(system.firmware("ctc_nn", "fixed"), nn)
    assert list(lo) == [-1.0] * 106 + [0.0] * 6 and list(hi) == [1.0] * 106 + [25.0] * 6


def test_cost_is_j_and_the_metrics_their_definitions() -> None:
    system = load_system(load_study(STUDY).arm)
    fw = system.firmware("ctc", "float")
    gains = np.array([fw.default_gains, [8.66, 4.658, 12.685, 3.417, 7.114, 8.115]])
    batch = simulate_batch(fw, gains, system.arm, seconds=6.0, cost="mse_xyz")
    for row, cost in zip(gains, batch.costs, strict=True):
        tr = simulate(fw, row, system.arm, seconds=6.0)
        r = result_row(tr, system.arm)
        assert r["mse_xyz_m2"] == pytest.approx(cost, rel=1e-9)
        assert r["settle_time_s"] == stepmetrics.settle_time(tr.q_des, tr.q_true, 1e-3)
        assert r["torque_max_j2_nm"] == tr.volts[:, 1].max() and r["torque_min_j3_nm"] == tr.volts[:, 2].min()
        assert r["max_abs_err_j1_rad"] == pytest.approx(np.pi, abs=1e-3)  # the 180 deg step at 5 s
        assert np.isnan(r["max_abs_err_j4_rad"]) and np.isnan(r["torque_max_j4_nm"])
    # the first 5 s segment with the printed CTC-PSO gains: joint 2's slow pole (s^2 + 12.205 s + 18.5:
    # -1.74 /s) takes the 60 deg step to 5 mrad in about ln(1.047 / 0.005) / 1.74 = 3.07 s; the 1.0 /s pole
    # of the printed NN row's joint 3 (s^2 + 8.115 s + 7.114) is not within the band after 5 s
    first = [result_row(simulate(fw, row, system.arm, seconds=5.0), system.arm)["settle_time_s"]
             for row in gains]
    assert 2.9 < first[0] < 3.4 and first[1] == np.inf


def test_tiny_budget_run_of_the_whole_study(tmp_path) -> None:
    study = load_study(STUDY, ["tune.particles=3", "tune.iterations=1", "study.seconds=1.0",
                               "study.arith=float"])
    system = load_system(study.arm)
    result = run_study(study.settings, plant=system.arm)
    assert [r["case"] for r in result.rows] == ["pso-ctc", "gwo-ctc", "gwo-ctc_nn", "ctc-pso",
                                                "ctc-nn-gwo-settled"]
    for case, tg in result.gains.items():
        if case.gain_set is None:
            lo = -1.0 if case.controller == "ctc_nn" else 0.0
            assert tg.meta["optimizer"] == case.optimizer and np.all((tg.values >= lo) & (tg.values <= 25))
    summary = write_study_outputs(tmp_path / "out", result, "test")
    with (tmp_path / "out" / "metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["metric"] for r in rows} == set(study.settings.metrics)
    assert set(summary["gains"]) == {"pso/ctc/float", "gwo/ctc/float", "gwo/ctc_nn/float", "ctc-pso",
                                     "ctc-nn-gwo-settled"}
    report_md = (tmp_path / "out" / "report.md").read_text()
    assert "**settle time to 0.005 rad [s], float32**" in report_md and "at 160 g" in report_md
    assert "**max tau2 [N m], float32**" in report_md
