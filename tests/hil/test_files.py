"""Atomic result files: complete or absent, never half-written; ordinary permissions; nothing else lost."""

import json
import os
import stat
from pathlib import Path

import pytest

from hil.files import (
    MARKER,
    MARKER_VERSION,
    OutDirError,
    atomic_dir,
    check_writable,
    read_marker,
)
from safeio import atomic_write


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _result(target: Path, kind: str = "simulate", files: tuple[str, ...] = ("summary.json",)) -> None:
    with atomic_dir(target, kind) as d:
        for name in files:
            (d / name).write_text("{}")


def test_atomic_write_gives_ordinary_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        p = atomic_write(tmp_path / "a.txt", "hello")
    finally:
        os.umask(old)
    assert p.read_text() == "hello"
    assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert [x.name for x in tmp_path.iterdir()] == ["a.txt"]


def test_failed_block_leaves_the_old_directory(tmp_path: Path) -> None:
    target = tmp_path / "run"
    with atomic_dir(target, "simulate") as d:
        (d / "x").write_text("1")
    with pytest.raises(RuntimeError), atomic_dir(target, "simulate") as d:
        (d / "x").write_text("2")
        raise RuntimeError("simulation failed")
    assert (target / "x").read_text() == "1"
    assert _names(tmp_path) == ["run"]


def test_interrupt_in_the_block_leaves_no_temporary_folder(tmp_path: Path) -> None:
    target = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt), atomic_dir(target, "tune") as d:
        (d / "x").write_text("2")
        raise KeyboardInterrupt
    assert _names(tmp_path) == []


def test_failed_final_rename_restores_the_old_directory(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "run"
    with atomic_dir(target, "simulate") as d:
        (d / "x").write_text("1")
    real_rename = Path.rename

    def rename(self: Path, dst):
        if self.name.startswith(".run.") and not self.name.startswith(".run.old"):
            raise OSError("disk full")
        return real_rename(self, dst)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(OSError, match="disk full"), atomic_dir(target, "simulate") as d:
        (d / "x").write_text("2")
    assert (target / "x").read_text() == "1"
    assert _names(tmp_path) == ["run"]
    assert stat.S_IMODE(target.stat().st_mode) & 0o055  # readable by others (umask permitting)


def test_result_folders_are_marked_with_kind_version_time_and_files(tmp_path: Path) -> None:
    target = tmp_path / "run"
    _result(target, "tune", ("summary.json", "gains.toml"))
    marker = json.loads((target / MARKER).read_text())
    assert marker["kind"] == "tune" and marker["version"] == MARKER_VERSION
    assert marker["files"] == ["gains.toml", "summary.json"]
    assert marker["created"].endswith("+00:00")
    assert read_marker(target) == marker
    assert read_marker(tmp_path) is None


def test_a_result_of_the_same_kind_is_refreshed_whole(tmp_path: Path) -> None:
    target = tmp_path / "run"
    _result(target, "simulate", ("summary.json", "old.csv"))
    assert check_writable(target, "simulate") == target.resolve()
    _result(target, "simulate", ("summary.json", "new.csv"))
    assert _names(target) == [MARKER, "new.csv", "summary.json"]
    assert _names(tmp_path) == ["run"]


def test_a_folder_of_other_files_is_refused_and_kept(tmp_path: Path) -> None:
    """The bug: ``mkdir proj; echo a > proj/thesis.tex; dsptwin simulate --out proj`` deleted thesis.tex."""
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "thesis.tex").write_text("a\n")
    for call in (lambda: check_writable(proj, "simulate"), lambda: _result(proj)):
        with pytest.raises(OutDirError, match=r"--out .*proj: exists and is not a dsptwin simulate result "
                                              r"\(it holds thesis\.tex\); choose a new or empty folder"):
            call()
    assert (proj / "thesis.tex").read_text() == "a\n"
    assert _names(tmp_path) == ["proj"] and _names(proj) == ["thesis.tex"]


def test_the_cli_refuses_the_folder_in_one_line_exit_2(tmp_path: Path, capsys) -> None:
    from dsptwin.cli import main

    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "thesis.tex").write_text("a\n")
    assert main(["simulate", "--seconds", "0.01", "--out", str(proj)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "thesis.tex" in err and "Traceback" not in err
    assert _names(proj) == ["thesis.tex"] and _names(tmp_path) == ["proj"]


def test_a_file_is_not_replaced_by_a_folder(tmp_path: Path) -> None:
    f = tmp_path / "afile.txt"
    f.write_text("keep")
    with pytest.raises(OutDirError, match="afile.txt: is a file, not a folder"):
        _result(f)
    with pytest.raises(OutDirError, match="is a file, not a folder; choose another place"):
        check_writable(f / "sub", "simulate")
    assert f.read_text() == "keep" and _names(tmp_path) == ["afile.txt"]


def test_dot_is_resolved_refused_when_not_a_result_and_leaves_nothing_behind(tmp_path: Path,
                                                                           monkeypatch) -> None:
    """The bug: ``--out .`` failed and left a hidden ``..xxxxxxxx/`` folder behind on every try."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    with pytest.raises(OutDirError, match=r"--out \.: is the current folder"):
        _result(Path("."))
    (work / "notes.txt").write_text("n")
    with pytest.raises(OutDirError, match=r"--out \.: exists and is not a dsptwin simulate result"):
        _result(Path("."))
    with pytest.raises(OutDirError, match=r"--out \.\.: exists and is not"):
        _result(Path(".."))
    assert _names(tmp_path) == ["work"] and _names(work) == ["notes.txt"]


def test_the_current_folder_is_refreshed_when_it_is_a_result_of_that_kind(tmp_path: Path,
                                                                         monkeypatch) -> None:
    run = tmp_path / "run"
    _result(run, "hil", ("summary.json", "a"))
    monkeypatch.chdir(run)
    with pytest.raises(OutDirError, match="holds a dsptwin hil result, not a simulate one"):
        _result(Path("."), "simulate")
    _result(Path("."), "hil", ("summary.json", "b"))
    os.chdir(run)  # the old folder (this process's cwd) was replaced
    assert _names(run) == [MARKER, "b", "summary.json"] and _names(tmp_path) == ["run"]


def test_a_result_of_another_kind_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "run"
    _result(target, "tune")
    with pytest.raises(OutDirError, match=r"run: holds a dsptwin tune result, not a simulate one"):
        check_writable(target, "simulate")
    assert (target / "summary.json").is_file()


def test_a_file_added_to_a_result_is_never_deleted(tmp_path: Path) -> None:
    target = tmp_path / "run"
    _result(target, "simulate")
    (target / "notes.txt").write_text("mine")
    with pytest.raises(OutDirError, match=r"the simulate result there also holds notes\.txt, which dsptwin "
                                          "did not write; move it out"):
        _result(target, "simulate")
    assert (target / "notes.txt").read_text() == "mine"


def test_an_unreadable_marker_is_refused(tmp_path: Path) -> None:
    target = tmp_path / "run"
    target.mkdir()
    (target / MARKER).write_text("not json")
    with pytest.raises(OutDirError, match=f"its {MARKER} marker is unreadable"):
        check_writable(target, "simulate")


def test_an_empty_folder_is_used(tmp_path: Path) -> None:
    target = tmp_path / "empty"
    target.mkdir()
    _result(target, "study")
    assert read_marker(target)["kind"] == "study"  # type: ignore[index]


def test_a_result_written_before_the_marker_is_recognised_by_its_summary_and_files(tmp_path: Path) -> None:
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.json").write_text(json.dumps({"controller": "pid", "arith": "fixed", "stop_reason": None,
                                                  "mrse_deg": 0.1, "mae_deg": 0.2}))
    for name in ("trace.csv", "path.png", "errors.png", "voltages.png"):
        (old / name).write_text("x")
    with pytest.raises(OutDirError, match="not a dsptwin tune result"):
        check_writable(old, "tune")  # another kind's summary
    (old / "thesis.tex").write_text("a")
    with pytest.raises(OutDirError, match="thesis.tex"):
        check_writable(old, "simulate")  # a file that kind never wrote
    (old / "thesis.tex").unlink()
    _result(old, "simulate", ("summary.json", "trace.csv"))
    assert _names(old) == [MARKER, "summary.json", "trace.csv"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "summary.json").write_text(json.dumps({"total": 3}))  # someone else's summary.json
    with pytest.raises(OutDirError, match="not a dsptwin hil result"):
        check_writable(other, "hil")


def test_check_writable_creates_nothing_and_returns_the_resolved_path(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert check_writable("a/b/../c", "simulate") == tmp_path / "a" / "c"
    assert _names(tmp_path) == []
    with atomic_dir("a/b/../c", "simulate") as d:
        (d / "x").write_text("1")
    assert _names(tmp_path / "a") == ["c"]


def test_a_place_the_os_refuses_is_named_with_its_reason(tmp_path: Path, monkeypatch) -> None:
    import hil.files

    def refuse(**kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(hil.files.tempfile, "mkdtemp", refuse)
    with pytest.raises(OutDirError, match=r"new/run: cannot write in .* \(Permission denied\); choose a "
                                          "folder you can write"):
        check_writable(tmp_path / "new" / "run", "tune")


def test_an_unknown_kind_is_a_value_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"kind = 'sim': must be one of \['simulate', 'tune', 'study', "):
        check_writable(tmp_path / "x", "sim")
