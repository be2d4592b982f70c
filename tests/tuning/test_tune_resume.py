"""Interrupted tunes keep their best-so-far and resume to exactly the uninterrupted result."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from hil.files import MARKER, OutDirError, read_marker
from tuning.benchfuncs import rastrigin
from tuning.optimizer import METHODS, Interrupted, OptimizeResult, minimize
from tuning.tune import (
    STATE_FILE,
    TuneInterrupted,
    TuneResult,
    load_state,
    resume_tune,
    tune,
    write_tune_outputs,
)

SETTINGS = {"controller": "pid", "arith": "fixed", "particles": 6, "iterations": 6, "seed": 1, "seconds": 2.0}


def _size(method: str) -> str:
    return "n_particles" if method == "pso" else "population"


def _same_run(a: OptimizeResult, b: OptimizeResult) -> None:
    assert a.best_x.tobytes() == b.best_x.tobytes()
    assert a.best_cost == b.best_cost
    assert (a.n_iterations, a.n_evaluations) == (b.n_iterations, b.n_evaluations)
    assert a.stop_reason == b.stop_reason
    assert a.history.best_cost.tobytes() == b.history.best_cost.tobytes()
    assert a.history.mean_cost.tobytes() == b.history.mean_cost.tobytes()
    assert a.history.best_x.tobytes() == b.history.best_x.tobytes()


def _same_tune(a: TuneResult, b: TuneResult) -> None:
    _same_run(a.result, b.result)
    assert (a.start_cost, a.cost_stats) == (b.start_cost, b.cost_stats)


def _stop_after(k: int):
    def callback(p) -> None:
        if p.iteration == k:
            raise KeyboardInterrupt

    return callback


@pytest.mark.parametrize("method", ["pso", "de", "ga"])
@pytest.mark.parametrize("k", [1, 2, 5, 12])
def test_optimisers_resume_bit_for_bit_from_any_iteration(method: str, k: int) -> None:
    opts = {_size(method): 8, "seed": 3, "max_iter": 12}
    bounds = [(-5.12, 5.12)] * 4
    full = minimize(method, rastrigin, bounds, **opts)
    with pytest.raises(Interrupted) as info:
        minimize(method, rastrigin, bounds, callback=_stop_after(k), **opts)
    part = info.value.result
    assert part.stop_reason == "interrupted" and part.n_iterations == k
    assert part.history.best_cost.tobytes() == full.history.best_cost[:k].tobytes()
    assert part.best_cost == full.history.best_cost[k - 1]
    state = json.loads(json.dumps(part.state, default=np.ndarray.tolist))  # plain data and float64 arrays
    _same_run(minimize(method, rastrigin, bounds, resume=state, **opts), full)


def test_optimiser_refuses_a_state_of_other_settings() -> None:
    bounds = [(-5.12, 5.12)] * 4
    with pytest.raises(Interrupted) as info:
        minimize("pso", rastrigin, bounds, n_particles=8, seed=3, max_iter=12, callback=_stop_after(2))
    state = info.value.result.state
    with pytest.raises(ValueError, match="resume: seed = 4 differs from the saved run's 3"):
        minimize("pso", rastrigin, bounds, n_particles=8, seed=4, max_iter=12, resume=state)
    with pytest.raises(ValueError, match="resume: n_particles = 9 differs from the saved run's 8"):
        minimize("pso", rastrigin, bounds, n_particles=9, seed=3, max_iter=12, resume=state)
    with pytest.raises(ValueError, match="resume: method = 'ga' differs from the saved run's 'pso'"):
        minimize("ga", rastrigin, bounds, population=8, seed=3, max_iter=12, resume=state)


def test_an_interrupt_before_the_first_iteration_is_a_plain_keyboard_interrupt() -> None:
    def cost(X: np.ndarray) -> np.ndarray:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as info:
        minimize("pso", cost, [(0.0, 1.0)] * 2, n_particles=4, seed=1, max_iter=3)
    assert type(info.value) is KeyboardInterrupt


@pytest.fixture(scope="module", params=METHODS)
def uninterrupted(request) -> TuneResult:
    """The 6 x 6 tune of each registered optimiser, never interrupted (the first one compiles the loop)."""
    return tune(optimizer=request.param, **SETTINGS)


def test_tune_interrupted_after_iteration_3_saves_and_resumes_to_the_same_result(uninterrupted: TuneResult,
                                                                                tmp_path: Path) -> None:
    method = uninterrupted.result.method
    with pytest.raises(TuneInterrupted) as info:
        tune(optimizer=method, callback=_stop_after(3), **SETTINGS)
    part = info.value.result
    assert part.interrupted and part.result.n_iterations == 3 and part.result.stop_reason == "interrupted"
    assert part.result.best_cost >= uninterrupted.result.best_cost
    out = tmp_path / "t"
    summary = write_tune_outputs(out, part, "test")
    assert summary["interrupted"] is True and summary["provenance"]["stop_reason"] == "interrupted"
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    assert (out / STATE_FILE).is_file() and (out / "gains.toml").is_file()
    assert read_marker(out)["kind"] == "tune"  # type: ignore[index]
    assert load_state(out).iteration == 3

    resumed = resume_tune(out)
    _same_tune(resumed, uninterrupted)
    assert resumed.resumed_at == 3 and not resumed.interrupted
    summary = write_tune_outputs(out, resumed, "test")
    assert summary["interrupted"] is False and summary["provenance"]["resumed_at_iteration"] == 3
    assert sorted(p.name for p in out.iterdir()) == [MARKER, "convergence.png", "gains.toml",
                                                      "gains_pid_fixed.h", "history.csv", "summary.json"]
    with pytest.raises(ValueError, match=r"is a complete tune result \(stop: max_iter after 6 iterations\), "
                                         "nothing to resume"):
        resume_tune(out)


def test_an_interrupt_inside_an_evaluation_resumes_from_the_last_whole_iteration(tmp_path: Path,
                                                                               monkeypatch) -> None:
    import tuning.tune as tt

    full = tune(**SETTINGS)
    real = tt.simulate_batch
    calls = []

    def interrupted_fifth(*args, **kwargs):
        calls.append(1)
        if len(calls) == 5:  # the starting gains, iterations 1 to 3, then inside iteration 4
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tt, "simulate_batch", interrupted_fifth)
    with pytest.raises(TuneInterrupted) as info:
        tune(**SETTINGS)
    monkeypatch.setattr(tt, "simulate_batch", real)
    part = info.value.result
    assert part.result.n_iterations == 3 and part.cost_stats["simulated"] == 1 + 3 * 6 - part.cost_stats[
        "screened_out"]
    write_tune_outputs(tmp_path / "t", part, "test")
    _same_tune(resume_tune(tmp_path / "t"), full)


def test_sigterm_raising_keyboard_interrupt_saves_like_ctrl_c(tmp_path: Path) -> None:
    """What the CLI installs: SIGTERM -> KeyboardInterrupt, handled at the next bytecode."""

    def on_term(signum, frame):
        raise KeyboardInterrupt

    def term_at_2(p) -> None:
        if p.iteration == 2:
            os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        with pytest.raises(TuneInterrupted) as info:
            tune(callback=term_at_2, **SETTINGS)
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert info.value.result.result.n_iterations in (2, 3)


@pytest.fixture(scope="module")
def interrupted_dir(tmp_path_factory) -> Path:
    with pytest.raises(TuneInterrupted) as info:
        tune(callback=_stop_after(2), **SETTINGS)
    out = tmp_path_factory.mktemp("resume") / "t"
    write_tune_outputs(out, info.value.result, "test")
    return out


@pytest.mark.parametrize("given, message", [
    ({"particles": 8}, "particles = 8 differs from the saved run's 6"),
    ({"seed": 2}, "seed = 2 differs from the saved run's 1"),
    ({"controller": "smc"}, "controller = 'smc' differs from the saved run's 'pid'"),
    ({"payload_kg": 0.1}, "payload_kg = 0.1 differs from the saved run's 0.0"),
    ({"firmware_options": {"feedforward": False}}, "firmware_options.feedforward = False differs from the "
                                                   "saved run's True"),
    ({"schedule": "linear"}, "schedule = 'linear' differs from the saved run's '\\(not set\\)'"),
])
def test_resume_refuses_a_setting_that_differs_naming_it(interrupted_dir: Path, given: dict,
                                                         message: str) -> None:
    with pytest.raises(ValueError, match=f"--resume .*t: {message}; leave it out to use the saved value"):
        resume_tune(interrupted_dir, **given)


def test_resume_accepts_the_saved_settings_given_again(interrupted_dir: Path) -> None:
    state = load_state(interrupted_dir)
    for name, value in SETTINGS.items():
        state.check_given(name, value)
    state.check_given("seconds", 2)  # the same number
    state.check_given("firmware_options", {"feedforward": True})


def test_a_state_that_saved_a_draw_seed_without_draws_still_resumes(interrupted_dir: Path, tmp_path: Path):
    """Before the seed of perturbed draws counted only with draws, ``perturb_seed`` alone made a tune's
    robust settings be saved: such a state resumes to the same run as one without them."""
    import shutil

    old = tmp_path / "old"
    shutil.copytree(interrupted_dir, old)
    state = json.loads((old / STATE_FILE).read_text())
    state["settings"].update({"payloads": None, "aggregate": "mean", "perturb": 0, "perturb_seed": 7})
    (old / STATE_FILE).write_text(json.dumps(state))
    assert load_state(old).settings == load_state(interrupted_dir).settings
    _same_tune(resume_tune(old), resume_tune(interrupted_dir))


def test_tune_refuses_a_state_for_other_settings(interrupted_dir: Path) -> None:
    with pytest.raises(ValueError, match="iterations = 7 differs from the saved run's 6"):
        tune(**{**SETTINGS, "iterations": 7}, resume=load_state(interrupted_dir))


def test_resume_refuses_what_is_not_an_interrupted_tune(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--resume .*nowhere: no such folder"):
        resume_tune(tmp_path / "nowhere")
    sim = tmp_path / "sim"
    from hil.files import atomic_dir

    with atomic_dir(sim, "simulate") as d:
        (d / "summary.json").write_text("{}")
    with pytest.raises(ValueError, match="holds a dsptwin simulate result, not a tune one"):
        resume_tune(sim)
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=f"not the result folder of an interrupted tune \\(no {STATE_FILE}"):
        resume_tune(tmp_path / "empty")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / STATE_FILE).write_text("{")
    with pytest.raises(ValueError, match=f"{STATE_FILE} is unreadable"):
        resume_tune(bad)


def test_tune_outputs_refuse_a_folder_that_is_not_a_tune_result(tmp_path: Path) -> None:
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "thesis.tex").write_text("a")
    with pytest.raises(TuneInterrupted) as info:
        tune(callback=_stop_after(1), **SETTINGS)
    with pytest.raises(OutDirError, match="not a dsptwin tune result"):
        write_tune_outputs(proj, info.value.result, "test")
    assert sorted(p.name for p in proj.iterdir()) == ["thesis.tex"]
