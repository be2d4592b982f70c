"""Result files written so that nothing half-written is ever left behind, and nothing else is ever lost.

:func:`atomic_dir` writes a whole result folder under a temporary name beside the target and renames it
over the target when complete (single files: :func:`safeio.atomic_write`), with the permissions an ordinary
``mkdir`` would give (``0777`` less the umask), not the private ``0700`` of :mod:`tempfile`.

Result folders are marked: :func:`atomic_dir` writes a small JSON file :data:`MARKER` (``.dsptwin-result``)
into every folder it makes, with the result's ``kind`` (one of :data:`RESULT_KINDS`), the marker's format
``version``, the UTC time it was ``created`` and the names of the ``files`` it wrote. An ``--out`` folder is
written only when it is

- new (its parent folders are made as needed),
- empty (and not the current folder), or
- an earlier result of the same kind: its marker names that kind and the folder holds nothing the marker
  does not list (a file a person added, e.g. notes, is never deleted), or a result written before the
  marker existed, recognised by :data:`LEGACY_LAYOUTS`: its ``summary.json`` is a JSON object with the
  keys that kind always wrote and every entry matches a file name that kind wrote.

Anything else (a file, a folder of other files, a result of another kind, the file-system root) is refused
with :class:`OutDirError` (an :class:`OSError`) naming the folder and what to do, before anything is
written; nothing is deleted. The path is resolved first, so ``.`` and ``..`` name real folders.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import fnmatch
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from safeio import umask

#: The kinds of result folder, one per command that writes one.
RESULT_KINDS = ("simulate", "tune", "study", "hil", "hil-node", "campaign")

#: Name of the marker file inside every result folder.
MARKER = ".dsptwin-result"

#: Format version of the marker file.
MARKER_VERSION = 1

#: How results written before the marker existed are recognised, per kind: the keys their ``summary.json``
#: always had, and the patterns of every file name they wrote. Frozen: it describes what older versions
#: wrote, so it does not follow later changes of the writers (``hil-node`` wrote no folder then).
LEGACY_LAYOUTS: dict[str, tuple[frozenset[str], tuple[str, ...]]] = {
    "simulate": (frozenset({"controller", "arith", "stop_reason", "mrse_deg"}),
                 ("summary.json", "trace.csv", "path.png", "errors.png", "voltages.png")),
    "tune": (frozenset({"best_cost", "best_gains", "provenance"}),
             ("summary.json", "gains.toml", "history.csv", "convergence.png", "gains_*.h")),
    "study": (frozenset({"rows", "settings"}),
              ("summary.json", "results.csv", "perturb.csv", "report.md", "gains_*.toml", "joints_*.png",
               "path_*.png", "error_vs_payload_*.png")),
    "hil": (frozenset({"transport", "ticks"}), ("summary.json",)),
}


class OutDirError(OSError):
    """A result folder that must not (or cannot) be written; raised before anything is written."""


def read_marker(folder: str | os.PathLike[str], label: str | None = None) -> dict[str, object] | None:
    """The marker of a result folder, or None when ``folder`` has none.

    ``label`` names the folder in messages (default: ``folder``).

    Raises
    ------
    OutDirError
        When the marker exists but is not a marker this version can read.
    """
    path = Path(folder) / MARKER
    label = os.fspath(folder) if label is None else label
    if not path.is_file():
        return None
    try:
        marker = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OutDirError(f"{label}: its {MARKER} marker is unreadable ({exc}); move the folder away or "
                          "choose another (nothing was written)") from None
    if not (isinstance(marker, dict) and marker.get("kind") in RESULT_KINDS
            and isinstance(marker.get("files"), list)):
        raise OutDirError(f"{label}: its {MARKER} marker is not one dsptwin writes (expected a kind in "
                          f"{list(RESULT_KINDS)} and a list of files); choose another folder (nothing was "
                          "written)")
    return marker


def _check_kind(kind: str) -> None:
    if kind not in RESULT_KINDS:
        raise ValueError(f"kind = {kind!r}: must be one of {list(RESULT_KINDS)}")


def _legacy_result(folder: Path, kind: str, names: list[str]) -> bool:
    """True when ``folder`` holds a result of ``kind`` written before the marker (see LEGACY_LAYOUTS)."""
    keys, patterns = LEGACY_LAYOUTS.get(kind, (frozenset(), ()))
    if not patterns or "summary.json" not in names:
        return False
    if not all(any(fnmatch.fnmatchcase(n, p) for p in patterns) for n in names):
        return False
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(summary, dict) and keys <= summary.keys()


def _list(names: list[str], limit: int = 3) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _cwd() -> Path | None:
    try:
        return Path.cwd().resolve()
    except OSError:  # the current folder was removed
        return None


def _check_folder(shown: str, path: Path, kind: str) -> None:
    """Refuse an existing ``path`` that is not empty and not an earlier result of ``kind``."""
    if path.parent == path:
        raise OutDirError(f"--out {shown}: is the file-system root; choose a new folder, e.g. --out "
                          f"runs/{kind} (nothing was written)")
    if not path.is_dir():
        raise OutDirError(f"--out {shown}: is a file, not a folder; choose a new folder name, e.g. --out "
                          f"runs/{kind} (nothing was written)")
    names = sorted(p.name for p in path.iterdir())
    marker = read_marker(path, f"--out {shown}")
    if marker is not None:
        if marker["kind"] != kind:
            raise OutDirError(f"--out {shown}: holds a dsptwin {marker['kind']} result, not a {kind} one; "
                              "choose another folder (nothing was written)")
        listed = {str(n) for n in marker["files"]} | {MARKER}  # type: ignore[union-attr]
        extra = [n for n in names if n not in listed]
        if extra:
            raise OutDirError(f"--out {shown}: the {kind} result there also holds {_list(extra)}, which "
                              "dsptwin did not write; move it out or choose another folder (nothing was "
                              "written)")
        return
    if not names:
        if path == _cwd():
            raise OutDirError(f"--out {shown}: is the current folder; give a folder name instead, e.g. --out "
                              f"runs/{kind} (nothing was written)")
        return
    if _legacy_result(path, kind, names):
        return
    patterns = LEGACY_LAYOUTS.get(kind, (frozenset(), ()))[1]
    foreign = [n for n in names if not any(fnmatch.fnmatchcase(n, p) for p in patterns)]
    raise OutDirError(f"--out {shown}: exists and is not a dsptwin {kind} result (it holds "
                      f"{_list(foreign or names)}); choose a new or empty folder (nothing was written)")


def check_writable(target: str | os.PathLike[str], kind: str) -> Path:
    """Fail now, not after hours of work, if :func:`atomic_dir` could not, or should not, write ``target``.

    Nothing is created or deleted.

    Parameters
    ----------
    target : path-like
        The result folder (``--out``).
    kind : {"simulate", "tune", "study", "hil", "hil-node"}
        The kind of result that will be written.

    Returns
    -------
    Path
        ``target`` resolved (absolute, symbolic links and ``..`` followed).

    Raises
    ------
    OutDirError
        Naming ``target``: when it exists and is neither an empty folder (other than the current one) nor an
        earlier result of ``kind`` (see the module docstring), or when its folder cannot be written.
    ValueError
        When ``kind`` is not one of :data:`RESULT_KINDS`.
    """
    _check_kind(kind)
    shown = os.fspath(target)
    path = Path(target).expanduser().resolve()
    if path.exists():
        _check_folder(shown, path, kind)
    base = path.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise OutDirError(f"--out {shown}: {base} is a file, not a folder; choose another place (nothing was "
                          "written)")
    try:
        Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=base)).rmdir()
    except OSError as exc:
        raise OutDirError(f"--out {shown}: cannot write in {base} ({exc.strerror or exc}); choose a folder "
                          "you can write (nothing was written)") from None
    return path


def _write_marker(folder: Path, kind: str) -> None:
    marker = {"kind": kind, "version": MARKER_VERSION,
              "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
              "files": sorted(p.name for p in folder.iterdir())}
    (folder / MARKER).write_text(json.dumps(marker, indent=1) + "\n", encoding="utf-8")


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike[str], kind: str) -> Iterator[Path]:
    """Yield a temporary folder that replaces ``target`` when the block completes without error.

    ``target`` is checked first (:func:`check_writable`): a new folder, an empty one, or an earlier result of
    the same ``kind``; anything else raises :class:`OutDirError` before the block runs. The marker
    (:data:`MARKER`) is added when the block completes. On error the temporary folder is removed and
    ``target`` is left as it was; an existing ``target`` is replaced only at the end (and restored if the
    final rename fails). No temporary folder is left behind.

    Parameters
    ----------
    target : path-like
        The result folder.
    kind : {"simulate", "tune", "study", "hil", "hil-node"}
        The kind of result written.

    Yields
    ------
    Path
        The temporary folder to write the result files into.
    """
    path = check_writable(target, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        _write_marker(tmp, kind)
        os.chmod(tmp, 0o777 & ~umask())
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    aside = None
    try:
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            path.rename(old)
            aside = old
        tmp.rename(path)
    except BaseException:
        if aside is not None:
            aside.rename(path)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
