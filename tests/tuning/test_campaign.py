"""Campaigns: grid expansion, validation, the results table, resume, a killed worker, the report."""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hil.files import MARKER, OutDirError
from tuning.campaign import (
    KEYS,
    SPEC_FILE,
    TABLE_FILE,
    CampaignInterrupted,
    CampaignSpec,
    check_new_folder,
    cluster_client,
    environment_kept,
    job_plant,
    open_campaign,
    read_table,
    run_campaign,
    write_table,
)

ROOT = Path(__file__).resolve().parents[2]

TINY = """
[grid]
controller = ["pid", "smc"]
seed = [1, 2]
[tune]
particles = 3
iterations = 2
seconds = 0.5
"""


def _spec(text: str, path: Path | None = None) -> CampaignSpec:
    return CampaignSpec.from_text(text, path)


@pytest.fixture(scope="module")
def cluster():
    """One two-worker LocalCluster on 127.0.0.1 for the module's campaigns (``--scheduler``)."""
    from distributed import LocalCluster

    with environment_kept(), LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR, env={"NUMBA_NUM_THREADS": "1"}) as c:
        yield c


def test_the_local_cluster_leaves_this_process_environment_as_it_was(monkeypatch) -> None:
    """Its nannies set the BLAS thread counts to 1 in the starting process (for the workers they spawn):
    later children of this process would inherit them."""
    counts = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    for key in counts:  # unset, so that the nannies' setting shows
        monkeypatch.delenv(key, raising=False)
    before = dict(os.environ)
    with cluster_client(n_workers=1) as client:
        assert client.submit(int, "7").result(timeout=60) == 7
        assert any(key in os.environ for key in counts), "dask no longer sets them: nothing to test here"
    assert dict(os.environ) == before


def test_environment_kept_undoes_what_the_block_set_changed_or_removed(monkeypatch) -> None:
    monkeypatch.setenv("DSPTWIN_KEPT_CHANGED", "before")
    monkeypatch.setenv("DSPTWIN_KEPT_REMOVED", "here")
    monkeypatch.delenv("DSPTWIN_KEPT_ADDED", raising=False)
    before = dict(os.environ)
    with environment_kept():
        os.environ["DSPTWIN_KEPT_CHANGED"] = "after"
        del os.environ["DSPTWIN_KEPT_REMOVED"]
        os.environ["DSPTWIN_KEPT_ADDED"] = "1"
    assert dict(os.environ) == before


# ---- the campaign file -----------------------------------------------------------------------------------


def test_grid_expands_in_file_order_with_tune_settings_and_defaults() -> None:
    spec = _spec(TINY + 'cost = "mae"\n')
    jobs = spec.jobs()
    assert spec.n_jobs == 4
    assert [(j.settings["controller"], j.settings["seed"]) for j in jobs] == [
        ("pid", 1), ("pid", 2), ("smc", 1), ("smc", 2)]
    s = jobs[0].settings
    assert (s["particles"], s["iterations"], s["seconds"], s["cost"]) == (3, 2, 0.5, "mae")
    assert {k: s[k] for k in ("arith", "payload_kg", "optimizer", "plant", "perturb")} == {
        "arith": "fixed", "payload_kg": 0.0, "optimizer": "pso", "plant": "default", "perturb": 0}
    assert set(s) == {*KEYS, "plant_sha256"}
    assert len({j.id for j in jobs}) == 4


def test_job_ids_are_stable_and_depend_only_on_the_settings() -> None:
    a = _spec(TINY).jobs()
    b = _spec("[tune]\nseconds = 0.5\niterations = 2\nparticles = 3\n"
              "[grid]\nseed = [1, 2]\ncontroller = [\"pid\", \"smc\"]\n").jobs()
    assert {j.id for j in a} == {j.id for j in b}  # the same jobs, whatever the order in the file
    c = _spec(TINY.replace("seconds = 0.5", "seconds = 0.6")).jobs()
    assert not {j.id for j in a} & {j.id for j in c}
    assert a[0].id == "7bf0e29b5f6b9e4d"  # fixed across runs and machines (a hash of the settings)


def test_job_ids_do_not_change_when_a_controller_with_new_options_is_registered() -> None:
    import dataclasses

    from firmware import pid, registry
    from firmware.spec import Option
    from tuning import campaign

    before = [j.id for j in _spec(TINY).jobs()]
    extra = dataclasses.replace(pid.SPEC, name="pidx", options=(*pid.SPEC.options, Option("zeta", 1.0, "a")))
    registry.register_controller(extra)
    try:
        keys = tuple(k.name for k in campaign._option_keys())
        assert "zeta" in keys
        settings = {**_spec(TINY).jobs()[0].settings, "zeta": None}
        assert campaign.job_id(settings) == before[0]
    finally:
        registry.unregister_controller("pidx")


def test_a_plant_file_counts_by_content_not_by_path(tmp_path: Path) -> None:
    arm = tmp_path / "one" / "arm.toml"
    arm.parent.mkdir()
    arm.write_text("[arm]\npayload = 0.0\n[friction1]\ng1 = 0.05\n")
    moved = tmp_path / "two" / "other.toml"
    moved.parent.mkdir()
    shutil.copy(arm, moved)
    text = '[grid]\nseed = [1]\n[tune]\nplant = "{}"\n'
    j1 = _spec(text.format("arm.toml"), arm.parent / "c.toml").jobs()[0]
    j2 = _spec(text.format("other.toml"), moved.parent / "c.toml").jobs()[0]
    assert j1.id == j2.id and j1.settings["plant_sha256"] is not None
    assert job_plant(j1).friction[0].g1 == 0.05
    moved.write_text("[arm]\npayload = 0.0\n[friction1]\ng1 = 0.06\n")
    assert _spec(text.format("other.toml"), moved.parent / "c.toml").jobs()[0].id != j1.id


def test_the_saved_campaign_file_finds_a_relative_plant_file_from_the_result_folder(tmp_path: Path) -> None:
    """--resume and campaign-report read the copy in the result folder: its plant paths must still work."""
    arm = tmp_path / "user" / "arm.toml"
    arm.parent.mkdir()
    shutil.copy(ROOT / "arms" / "prm2dof.toml", arm)
    text = '[grid]\nseed = [1, 2]\n[tune]\nplant = "arm.toml"\n'
    spec = CampaignSpec.from_file(_write(arm.parent / "c.toml", text))
    out = tmp_path / "out"
    out.mkdir()
    (out / SPEC_FILE).write_text(spec.saved_text())
    again = CampaignSpec.from_file(out / SPEC_FILE)
    assert [j.id for j in again.jobs()] == [j.id for j in spec.jobs()]
    assert CampaignSpec.from_file(_write(tmp_path / "plain.toml", TINY)).saved_text() == TINY  # no plant


def test_every_controller_option_is_a_campaign_key_checked_by_the_firmware() -> None:
    from tuning.campaign import OPTION_KEYS, check_variants, firmware_options

    assert {"fc_hz", "feedforward", "phi"} <= set(OPTION_KEYS)
    spec = _spec('[grid]\ncontroller = ["pid", "smc"]\nfc_hz = [20.0, "default"]\n[tune]\nphi = 0.5\n')
    opts = {(j.settings["controller"], j.settings["fc_hz"]): firmware_options(j.settings)
            for j in spec.jobs()}
    assert opts == {("pid", 20.0): {"fc_hz": 20.0}, ("pid", None): {},
                    ("smc", 20.0): {"fc_hz": 20.0, "phi": 0.5}, ("smc", None): {"phi": 0.5}}
    check_variants(spec.jobs(), "c.toml")
    with pytest.raises(ValueError, match=r"c.toml: controller 'pid' \(fixed\): fc_hz = 900.0 is outside"):
        check_variants(_spec("[tune]\nfc_hz = 900.0\n").jobs(), "c.toml")


def test_perturbing_a_plant_file_with_other_ranges_is_refused(tmp_path: Path) -> None:
    arm = tmp_path / "arm.toml"
    arm.write_text((ROOT / "arms" / "prm2dof.toml").read_text().replace(
        "R_a_range = [1.5485, 2.0375]", "R_a_range = [1.6, 1.7]"))
    with pytest.raises(ValueError, match="states other perturbation ranges than arms/prm2dof.toml"):
        CampaignSpec.from_file(_write(tmp_path / "c.toml",
                                      f'[grid]\nperturb = [1]\n[tune]\nplant = "{arm}"\n'))


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(("text", "message"), [
    ("[grid]\npayload_kg = [0.0, 1.5]\n",
     r"c.toml: \[grid\] payload_kg\[1\] = 1.5: must be a number in \[0, 1\] kg"),
    ("[grid]\npaylod_kg = [0.0]\n",
     r"unknown key 'paylod_kg' in \[grid\]; allowed: .* \(did you mean 'payload_kg'\?\)"),
    ("[tune]\nparticles = 1\n", r"\[tune\] particles = 1: must be an integer in \[2, 1000\]"),
    ("[tune]\noptimizer = \"cma\"\n",
     r"\[tune\] optimizer = 'cma' is not one of \['pso', 'de', 'ga', 'sso', 'gwo', 'cmaes'\]"),
    ("[grid]\nseed = []\n", r"\[grid\] seed = \[\]: must be a non-empty list of values"),
    ("[grid]\nseed = 3\n", r"\[grid\] seed = 3: must be a non-empty list of values"),
    ("[grid]\nseed = [1, 1]\n", r"\[grid\] seed: 1 is listed twice"),
    ("[grid]\nseed = [1]\n[tune]\nseed = 2\n", r"'seed' is in both \[grid\] and \[tune\]"),
    ("[gird]\nseed = [1]\n",
     r"unknown table \[gird\]; allowed: \[campaign\], \[grid\], \[tune\] \(did you mean 'grid'\?\)"),
    ("[campaign]\nretries = -1\n", r"\[campaign\] retries = -1: must be an integer in \[0, 100\]"),
    ("[tune]\nscreen = 1\n", r"\[tune\] screen = 1: must be true or false"),
    ("[tune]\npayloads = [0.0, 2.0]\n", r"\[tune\] payloads\[1\] = 2.0: must be a number in \[0, 1\] kg"),
    ("[tune]\nplant = \"missing.toml\"\n", r"plant = 'missing.toml': cannot read .*missing.toml"),
    ("[grid]\nseed = [1\n", r"c.toml: not valid TOML"),
])  # fmt: skip
def test_bad_campaign_files_are_refused_naming_the_key(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _spec(text, tmp_path / "c.toml")


def test_an_unknown_controller_is_refused_before_any_job(tmp_path: Path) -> None:
    spec = _spec('[grid]\ncontroller = ["pid", "lqr"]\n', tmp_path / "c.toml")
    with pytest.raises(ValueError, match=r"c.toml: controller 'lqr' \(fixed\): .*lqr"):
        run_campaign(spec, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_the_example_campaigns_are_valid() -> None:
    sizes = {p.stem: CampaignSpec.from_file(p).n_jobs for p in (ROOT / "examples/campaigns").glob("*.toml")}
    assert sizes["issue13"] == 8 and sizes["small"] == 36


# ---- folders ---------------------------------------------------------------------------------------------


def test_out_folder_must_be_new_or_empty_and_nothing_is_deleted(tmp_path: Path) -> None:
    assert check_new_folder(tmp_path / "new") == (tmp_path / "new").resolve()
    (tmp_path / "empty").mkdir()
    check_new_folder(tmp_path / "empty")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(OutDirError, match=r"--out .*busy: exists and is not empty \(it holds notes.txt\)"):
        check_new_folder(busy)
    tuned = tmp_path / "tuned"
    tuned.mkdir()
    (tuned / MARKER).write_text(json.dumps({"kind": "tune", "version": 1, "files": []}))
    with pytest.raises(OutDirError, match="holds a dsptwin tune result, not a campaign"):
        check_new_folder(tuned)
    with pytest.raises(ValueError, match=r"--resume .*tuned: is not a campaign folder \(a dsptwin tune"):
        open_campaign(tuned)
    assert (busy / "notes.txt").read_text() == "mine"


def test_the_table_is_written_whole_and_atomically(tmp_path: Path) -> None:
    rows = [{"job_id": "a", "x": 1.0, "gains_json": "{}", "gain_kp1": 2.0},
            {"job_id": "b", "x": None, "gains_json": "{}", "gain_s1": 3.0, "host": "h"}]
    write_table(tmp_path, rows)
    back = read_table(tmp_path)
    assert [r["job_id"] for r in back] == ["a", "b"]
    assert list(back[0]) == ["job_id", "x", "gains_json", "gain_kp1", "gain_s1", "host"]
    assert back[1]["gain_kp1"] is None and back[1]["gain_s1"] == 3.0
    assert [p.name for p in tmp_path.iterdir()] == [TABLE_FILE]  # no temporary file left


# ---- running ---------------------------------------------------------------------------------------------


@pytest.fixture
def ctrl_c_delivered():
    """SIGINT as a terminal's foreground job gets it (Python's handler), whatever this process inherited:
    a suite started in the background of a non-interactive shell inherits SIGINT ignored."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_a_ctrl_c_that_library_code_swallowed_still_stops_the_campaign(tmp_path: Path, cluster,
                                                                       ctrl_c_delivered) -> None:
    """Ctrl-C after the first finished job, its KeyboardInterrupt caught on the way (as Python does with one
    raised in a ``__del__`` or a callback): the campaign stops at its next step, with that job saved."""
    def progress(line: str) -> None:
        if " jobs done" in line and not hit:
            hit.append(line)
            try:
                signal.raise_signal(signal.SIGINT)
            except KeyboardInterrupt:
                pass

    hit: list[str] = []
    with pytest.raises(CampaignInterrupted) as err:
        run_campaign(_spec(TINY), tmp_path / "c", scheduler=cluster.scheduler_address, progress=progress)
    assert err.value.result.interrupted and (err.value.result.ran, err.value.result.total) == (1, 4)
    assert len(read_table(tmp_path / "c")) == 1
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_campaign_table_rows_hold_settings_metrics_and_the_tuned_gains(tmp_path: Path, cluster) -> None:
    from hil.loop import simulate
    from tuning import report
    from tuning.tune import tune

    spec = _spec(TINY.replace('"smc"]', '"smc"]\npayload_kg = [0.0, 0.2]'))
    lines: list[str] = []
    result = run_campaign(spec, tmp_path / "c", scheduler=cluster.scheduler_address, progress=lines.append)
    assert (result.total, result.ran, result.skipped, result.failed) == (8, 8, 0, [])
    rows = read_table(tmp_path / "c")
    assert sorted(r["job_id"] for r in rows) == sorted(j.id for j in spec.jobs())
    assert any("dashboard http://127.0.0.1:" in line for line in lines)
    assert any(line.startswith("campaign: 8/8 jobs done, ETA") for line in lines)
    for job in spec.jobs()[:: 3]:  # the row is what the same tune gives in this process, bit for bit
        row = next(r for r in rows if r["job_id"] == job.id)
        s = job.settings
        assert {k: row[k] for k in ("controller", "seed", "payload_kg", "particles")} == {
            k: s[k] for k in ("controller", "seed", "payload_kg", "particles")}
        tr = tune(s["controller"], s["arith"], particles=3, iterations=2, seed=s["seed"], seconds=0.5,
                  payload_kg=s["payload_kg"])
        assert [row[f"gain_{n}"] for n in tr.fw.gain_names] == [float(v) for v in tr.result.best_x]
        assert json.loads(row["gains_json"]) == dict(zip(tr.fw.gain_names, map(float, tr.result.best_x),
                                                                  strict=True))
        m = report.trace_metrics(simulate(tr.fw, tr.result.best_x, tr.plant_params, 0.5), tr.plant_params)
        assert (row["best_cost"], row["mrse_deg"], row["mae_deg"]) == (tr.result.best_cost, m.mrse_deg,
                                                                       m.mae_deg)
        assert row["warm_compiled"] == 0 and row["job_new_kernels"] == 0  # warmed once per worker
    marker = json.loads((tmp_path / "c" / MARKER).read_text())
    assert marker["kind"] == "campaign" and {SPEC_FILE, TABLE_FILE, "summary.json"} <= set(marker["files"])
    with pytest.raises(OutDirError, match="holds a campaign already; continue it with: dsptwin campaign "
                                          "--resume"):
        run_campaign(spec, tmp_path / "c", scheduler=cluster.scheduler_address)


def test_a_campaign_runs_over_n_joint_arm_files(tmp_path: Path, cluster) -> None:
    """Arm files with their own board and task (hil.system) are a grid dimension like the 2-DOF plant:
    each job's row is what the same tune on that arm gives in this process, with every joint's error."""
    from hil.loop import simulate
    from plant.armfile import load_arm
    from tuning import report
    from tuning.tune import tune

    for name in ("dh3dof.toml", "planar3r.toml"):
        shutil.copy(ROOT / "arms" / name, tmp_path / name)
    text = ('[grid]\nplant = ["dh3dof.toml", "planar3r.toml"]\n[tune]\nparticles = 3\niterations = 2\n'
            'seconds = 0.3\nscreen = false\nfeedforward = false\n')
    spec = _spec(text, tmp_path / "c.toml")
    result = run_campaign(spec, tmp_path / "out", scheduler=cluster.scheduler_address)
    assert (result.total, result.ran, result.failed) == (2, 2, [])
    rows = {r["job_id"]: r for r in read_table(tmp_path / "out")}
    for job in spec.jobs():
        row = rows[job.id]
        arm = load_arm(tmp_path / job.settings["plant"])
        tr = tune("pid", "fixed", particles=3, iterations=2, seed=1, seconds=0.3, screen=False,
                  plant_params=arm, firmware_options={"feedforward": False})
        assert [row[f"gain_{n}"] for n in tr.fw.gain_names] == [float(v) for v in tr.result.best_x]
        m = report.trace_metrics(simulate(tr.fw, tr.result.best_x, arm, 0.3), arm)
        assert (row["best_cost"], row["mrse_deg"], row["max_abs_err_j3_deg"]) == (
            tr.result.best_cost, m.mrse_deg, m.max_abs_err_deg[2])
        assert row["warm_compiled"] == 0 and row["job_new_kernels"] == 0
    edited = tmp_path / "dh3dof.toml"
    edited.write_text(edited.read_text() + "\n# edited\n")
    with pytest.raises(ValueError, match="the arm file changed since the campaign started"):
        job_plant(spec.jobs()[0])


@pytest.mark.parametrize(("extra", "message"), [
    ("[tune]\nperturb = 1\n", "perturbed draws exist for the study's 2-DOF arm only"),
    ("[tune]\npayloads = [0.0, 0.1]\n", r"payloads = \[0.0, 0.1\] with an N-joint arm file as plant: robust"),
    ("[grid]\naggregate = [\"mean\", \"max\"]\n", "aggregate = 'max' with an N-joint arm file as plant"),
    ("[tune]\nperturb_train = 3\n", "perturb_train = 3 with an N-joint arm file as plant"),
])
def test_what_exists_for_the_2dof_arm_only_is_refused_beside_an_arm_file(tmp_path: Path, extra: str,
                                                                          message: str) -> None:
    shutil.copy(ROOT / "arms" / "dh3dof.toml", tmp_path / "dh3dof.toml")
    text = extra.replace("[tune]\n", '[tune]\nplant = "dh3dof.toml"\n') if extra.startswith("[tune]") else \
        extra + '[tune]\nplant = "dh3dof.toml"\n'
    with pytest.raises(ValueError, match=message):
        _spec(text, tmp_path / "c.toml")


def test_resume_skips_finished_jobs_and_runs_only_the_rest(tmp_path: Path, cluster) -> None:
    out = tmp_path / "c"
    first = run_campaign(_spec(TINY), out, scheduler=cluster.scheduler_address)
    rows = read_table(out)
    assert first.ran == 4
    write_table(out, rows[:-1])  # as if the last job had been in flight when the campaign was interrupted
    grown = _spec(TINY.replace("seed = [1, 2]", "seed = [1, 2, 3]"))
    again = run_campaign(grown, out, resume=True, scheduler=cluster.scheduler_address)
    assert (again.total, again.skipped, again.ran) == (6, 3, 3)
    after = read_table(out)
    assert sorted(r["job_id"] for r in after) == sorted(j.id for j in grown.jobs())
    assert after[:3] == rows[:3]  # finished rows are kept as they were
    assert open_campaign(out)[1].text == grown.text
    assert run_campaign(grown, out, resume=True, scheduler=cluster.scheduler_address).ran == 0


def test_the_report_has_a_table_and_a_plot_per_dimension(tmp_path: Path, cluster) -> None:
    from tuning.campaign_report import write_report

    out = tmp_path / "c"
    spec = _spec(TINY.replace("seed = [1, 2]", "seed = [1, 2]\npayload_kg = [0.0, 0.3]"))
    run_campaign(spec, out, scheduler=cluster.scheduler_address)
    rep = write_report(out)
    names = {p.name for p in rep.files}
    assert names == {"report.md", "report_controller.csv", "report_payload_kg.csv", "mrse_vs_controller.png",
                     "mrse_vs_payload_kg.png"}
    assert names <= set(json.loads((out / MARKER).read_text())["files"])
    assert all((out / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names if n.endswith(".png"))
    rows = read_table(out)
    with (out / "report_payload_kg.csv").open() as fh:
        table = list(csv.DictReader(fh))
    assert [(t["series"], t["value"], t["runs"]) for t in table] == [
        ("pid", "0", "2"), ("pid", "0.3", "2"), ("smc", "0", "2"), ("smc", "0.3", "2")]
    seeds = [r["mrse_deg"] for r in rows if r["controller"] == "smc" and r["payload_kg"] == 0.3]
    assert float(table[3]["mrse_mean_deg"]) == float(np.mean(seeds))  # the spread is over the seeds
    assert float(table[3]["mrse_std_deg"]) == float(np.std(seeds))
    assert "MRSE by payload_kg" in rep.text and "mrse_vs_payload_kg.png" in (out / "report.md").read_text()


# ---- the command -----------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    from dsptwin.campaign_cli import register

    ap = argparse.ArgumentParser(prog="dsptwin")
    register(ap.add_subparsers(dest="command", required=True))
    return ap


@pytest.mark.parametrize(("argv", "message"), [
    (["campaign", "x.toml"], "give either FILE.toml with --out DIR"),
    (["campaign", "x.toml", "--out", "a", "--resume", "b"], "give either FILE.toml with --out DIR"),
    (["campaign", "--out", "a"], "--out needs the campaign file"),
])
def test_campaign_command_needs_out_or_resume(argv: list[str], message: str) -> None:
    a = _parser().parse_args(argv)
    with pytest.raises(ValueError, match=message):
        a.func(a)


_RUNNER = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, even if started with it ignored
from dsptwin.campaign_cli import register
import argparse
ap = argparse.ArgumentParser(prog="dsptwin")
register(ap.add_subparsers(dest="command", required=True))
a = ap.parse_args(sys.argv[1:])
sys.exit(a.func(a))
"""


@pytest.mark.slow
def test_ctrl_c_saves_the_finished_jobs_exits_130_and_resume_completes(tmp_path: Path) -> None:
    """The command run as a user runs it (its own local cluster), interrupted after the first finished job."""
    camp = tmp_path / "c.toml"
    camp.write_text(TINY.replace("seed = [1, 2]", "seed = [1, 2, 3, 4, 5, 6]").replace(
        "iterations = 2", "iterations = 6").replace("seconds = 0.5", "seconds = 2.0"))
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", _RUNNER, "campaign", str(camp), "--out", str(out),
                             "--workers", "1"], stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path)
    for line in proc.stderr:
        if "1/12 jobs done" in line:
            proc.send_signal(signal.SIGINT)
            break
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 130, rest
    assert f"continue with: dsptwin campaign --resume {out}" in rest
    done = read_table(out)
    assert 1 <= len(done) < 12
    assert json.loads((out / "summary.json").read_text())["interrupted"] is True
    resumed = subprocess.run([sys.executable, "-c", _RUNNER, "campaign", "--resume", str(out), "--json",
                              "--workers", "1"], capture_output=True, text=True, env=env, timeout=120)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads(resumed.stdout)
    assert (summary["skipped"], summary["done"]) == (len(done), 12)
    assert sorted(r["job_id"] for r in read_table(out)) == sorted(
        j.id for j in CampaignSpec.from_file(camp).jobs())


@pytest.mark.slow
def test_a_killed_worker_does_not_lose_its_job(tmp_path: Path, cluster) -> None:
    """SIGKILL the worker process running a job: the job is rescheduled and every job lands exactly once."""
    from distributed import Client

    spec = _spec(TINY.replace("seed = [1, 2]", "seed = [1, 2, 3, 4]").replace(
        "iterations = 2", "iterations = 12").replace("particles = 3", "particles = 8").replace(
        "seconds = 0.5", "seconds = 6.0"))
    out = tmp_path / "c"
    box: dict[str, object] = {}
    runner = threading.Thread(target=lambda: box.update(result=run_campaign(
        spec, out, scheduler=cluster.scheduler_address)))
    killed: dict[str, object] = {}
    with Client(cluster.scheduler_address) as client:
        runner.start()
        deadline = time.monotonic() + 120
        while not killed and time.monotonic() < deadline:
            busy = {w: keys for w, keys in client.processing().items() if keys}
            if busy and len(read_table(out)) >= 1:  # warmed workers, and a job running now
                worker, keys = next(iter(busy.items()))
                time.sleep(0.3)
                pid = client.run(os.getpid, workers=[worker])[worker]
                if keys[0] in client.processing().get(worker, ()):  # still running: else pick another
                    os.kill(pid, signal.SIGKILL)
                    killed.update(pid=pid, key=keys[0])
            time.sleep(0.05)
        runner.join(timeout=300)
    assert killed, "no job was seen running"
    result = box["result"]
    rows = read_table(out)
    ids = [r["job_id"] for r in rows]
    assert len(ids) == len(set(ids)) == spec.n_jobs == result.ran + result.skipped
    assert result.failed == []
    victim = next(r for r in rows if f"dsptwin-job-{r['job_id']}" == killed["key"])
    assert victim["worker_pid"] != killed["pid"]  # it finished on another (or the restarted) worker
