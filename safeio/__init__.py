"""Writing a file so that nobody ever sees half of it: the one helper every room may import.

It is the bottom of the house with :mod:`hardware`: it imports no room (an import-linter contract checks
it), so the firmware's generated headers, the DBC script, the loop's logs and the tuner's results all write
through the same code. Result *folders* (markers, refresh rules) are the loop's business:
:mod:`hil.files`.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "umask"]


def umask() -> int:
    """The process's file-creation mask (read without changing it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` (text is UTF-8 encoded) to ``path`` atomically.

    Parameters
    ----------
    path : path-like
        The target file; its folder must exist.
    data : bytes or str
        The whole content.

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    raw = data.encode("utf-8") if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
