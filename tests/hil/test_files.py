"""Atomic result files: complete or absent, never half-written; ordinary permissions."""

import os
import stat
from pathlib import Path

import pytest

from hil.files import atomic_dir, atomic_write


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
    with atomic_dir(target) as d:
        (d / "x").write_text("1")
    with pytest.raises(RuntimeError), atomic_dir(target) as d:
        (d / "x").write_text("2")
        raise RuntimeError("simulation failed")
    assert (target / "x").read_text() == "1"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run"]


def test_failed_final_rename_restores_the_old_directory(tmp_path: Path, monkeypatch) -> None:
    target = tmp_path / "run"
    with atomic_dir(target) as d:
        (d / "x").write_text("1")
    real_rename = Path.rename

    def rename(self: Path, dst):
        if self.name.startswith(".run.") and not self.name.startswith(".run.old"):
            raise OSError("disk full")
        return real_rename(self, dst)

    monkeypatch.setattr(Path, "rename", rename)
    with pytest.raises(OSError, match="disk full"), atomic_dir(target) as d:
        (d / "x").write_text("2")
    assert (target / "x").read_text() == "1"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["run"]
    assert stat.S_IMODE(target.stat().st_mode) & 0o055  # readable by others (umask permitting)
