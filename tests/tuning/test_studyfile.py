"""Studies as data: the 2-DOF study file is today's study, named gain sets run as given (alone with
--evaluate-only), metrics.csv is long-format, --set changes one entry, and bad files are refused by name."""

import csv
import json
import math
from pathlib import Path

import pytest

from dsptwin.cli import main
from firmware import pid
from tuning.study import StudySettings, metrics_rows, run_study
from tuning.studyfile import DEFAULT_STUDY, load_study

ARM = Path(__file__).resolve().parents[2] / "arms" / "prm2dof.toml"
GAINS = dict(zip(pid.SPEC.gain_names, map(float, pid.SPEC.default_gains), strict=True))


def _study_file(tmp_path: Path, extra: str = "", name: str = "mine") -> Path:
    gains = ", ".join(f"{k} = {v!r}" for k, v in GAINS.items())
    text = f"""
[study]
name = "{name}"
arm = "{ARM}"
seconds = 0.5
controllers = ["pid"]
payloads_kg = [0.0, 0.3]
metrics = ["mrse_deg", "mae_deg"]

[tune]
particles = 3
iterations = 1

[[gain_set]]
name = "given"
controller = "pid"
source = "the firmware's default gains"
gains = {{ {gains} }}
{extra}"""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


def test_the_default_study_file_is_the_built_in_study() -> None:
    study = load_study(DEFAULT_STUDY)
    assert study.name == "prm2dof" and study.arm == ARM.resolve()
    assert study.settings == StudySettings()  # every setting as before: the same outputs


def test_evaluate_only_runs_the_gain_sets_as_given_and_metrics_are_long_format(tmp_path) -> None:
    study = load_study(_study_file(tmp_path), evaluate_only=True)
    result = run_study(study.settings)
    assert [c.name for c in result.gains] == ["given"]
    (case, tg), = result.gains.items()
    assert list(tg.values) == list(GAINS.values())
    rows = metrics_rows(result)
    assert {r["metric"] for r in rows} == {"mrse_deg@0g", "mae_deg@0g", "mrse_deg@300g", "mae_deg@300g"}
    by = {(r["case"], r["payload_kg"]): r for r in result.rows}
    for r in rows:
        metric, grams = r["metric"].split("@")
        assert r["case"] == "given" and r["value"] == by[("given", float(grams[:-1]) / 1000)][metric]


def test_a_study_tunes_its_controllers_and_runs_its_gain_sets_beside_them(tmp_path) -> None:
    result = run_study(load_study(_study_file(tmp_path)).settings)
    assert [c.name for c in result.gains] == ["pso-pid", "given"]
    assert {r["case"] for r in result.rows} == {"pso-pid", "given"}
    assert all(math.isfinite(r["mrse_deg"]) for r in result.rows)


def test_set_changes_one_entry_and_wins_over_the_file(tmp_path) -> None:
    path = _study_file(tmp_path)
    s = load_study(path, ["tune.particles=5", "study.payloads_kg=[0.1]", "options.feedforward=false",
                          "study.arith=both"]).settings
    assert (s.particles, s.payloads_kg, s.options, s.arith) == (5, (0.1,), {"feedforward": False}, "both")
    assert [c.name for c in s.cases()] == ["pso-pid-fixed", "given-fixed", "pso-pid-float", "given-float"]


@pytest.mark.parametrize(("extra", "sets", "message"), [
    ("", ["tune.particels=5"], r"\[tune\]: unknown key 'particels'.*did you mean 'particles'"),
    ("", ["tune.particles=many"], r"\[tune\] particles = 'many': must be an integer"),
    ("", ["plant.mass=1"], r"table 'plant' is not one of"),
    ("", ["tune.particles"], r"expected TABLE.KEY=VALUE"),
    ("", ["study.controllers=['pdi']"], r"controllers = \['pdi'\]: each must be one of"),
    ("", ["study.metrics=['mrse']"], r"metrics = \['mrse'\]: each must be one of"),
    ("", ["study.task='helix'"],
     r"task = 'helix': must be one of \['prm2dof-circle', 'dh3-helix', 'joint-quintic', 'planar3r-contour'"),
    ("", ["study.task='dh3-helix'"], r"task = 'dh3-helix', but its arm runs 'prm2dof-circle'"),
    ("[[gain_set]]\nname = \"bad\"\ncontroller = \"pid\"\ngains = { kp1 = 1.0 }\n", [],
     r"gain set 'bad': pid has the gains .* missing \['ki1'"),
    ("[[gain_set]]\nname = \"given\"\ncontroller = \"pid\"\ngains = { kp1 = 1.0 }\n", [],
     r"gain set name 'given' appears twice"),
    ("[[gain_set]]\nname = \"a/b\"\ncontroller = \"pid\"\ngains = { kp1 = 1.0 }\n", [],
     r"gain set name 'a/b': use letters, digits"),
])
def test_a_bad_study_is_refused_naming_the_entry(tmp_path, extra, sets, message) -> None:
    with pytest.raises(ValueError, match=message):
        study = load_study(_study_file(tmp_path, extra), sets, evaluate_only=True)
        run_study(study.settings)


def test_evaluate_only_needs_gain_sets() -> None:
    with pytest.raises(ValueError, match="evaluate_only: this study has no named gain sets"):
        load_study(DEFAULT_STUDY, evaluate_only=True)


def test_cli_study_file_evaluate_only_writes_metrics_csv(tmp_path, capsys) -> None:
    out = tmp_path / "run"
    assert main(["study", str(_study_file(tmp_path)), "--evaluate-only", "--quiet", "--out", str(out)]) == 0
    with (out / "metrics.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["case", "metric", "value"] and len(rows) == 1 + 4
    assert {r[0] for r in rows[1:]} == {"given"}
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["gains"]) == {"given"} and (out / "gains_given.toml").is_file()
    assert "given" in (out / "report.md").read_text()
    assert main(["study", str(tmp_path / "nothere.toml")]) == 2
    assert "no such study file" in capsys.readouterr().err


def test_a_study_tunes_on_its_own_arm(tmp_path, monkeypatch) -> None:
    """The controllers are tuned on the study's plant (at no load), not on the built-in arm."""
    import tuning.tune as tune_module
    from plant.robot import PlantParams

    seen = []
    real = tune_module.tune

    def spy(*args, **kwargs):
        seen.append(kwargs.get("plant_params"))
        return real(*args, **kwargs)

    monkeypatch.setattr(tune_module, "tune", spy)
    heavy = PlantParams.default(payload_kg=0.25)
    run_study(load_study(_study_file(tmp_path)).settings, plant=heavy)
    assert seen == [PlantParams.default()]  # the given plant, its payload set to 0 for tuning
    seen.clear()
    other = heavy.replace(substeps=3)
    run_study(load_study(_study_file(tmp_path)).settings, plant=other)
    assert seen == [other.replace(arm=PlantParams.default().arm)]


@pytest.mark.parametrize(("extra", "sets", "message"), [
    ("name = \"pso-pid\"\ncontroller = \"pid\"\n", [], r"case names \['pso-pid'\] appear twice"),
    ("name = \"pid_fixed\"\ncontroller = \"pid\"\n", [], r"file names \['pid_fixed'\] appear twice"),
    ("name = \"given-fixed\"\ncontroller = \"pid\"\narith = \"fixed\"\n", ["study.arith=both"],
     r"case names \['given-fixed'\] appear twice"),
])
def test_case_names_that_would_collide_are_refused(tmp_path, extra, sets, message) -> None:
    gains = "gains = { kp1 = 1.0 }\n"
    with pytest.raises(ValueError, match=message):
        load_study(_study_file(tmp_path, "[[gain_set]]\n" + extra + gains), sets)
