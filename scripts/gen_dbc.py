"""Write ``hil/dsptwin.dbc`` (or, with ``--joints N``, the protocol of an N-joint arm) from :mod:`hil.dbcgen`.

Usage: ``python scripts/gen_dbc.py [--joints N] [FILE]`` (default FILE: ``hil/dsptwin.dbc``, N = 2).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.dbcgen import build_database  # noqa: E402
from safeio import atomic_write  # noqa: E402

DBC_PATH = ROOT / "hil" / "dsptwin.dbc"


def write_dbc(path: Path = DBC_PATH, n_joints: int = 2) -> Path:
    """Write the DBC text to ``path`` atomically (temporary file in the same folder, then rename)."""
    text = build_database(n_joints).as_dbc_string()
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, text)


def main(argv: list[str] | None = None) -> int:
    """Write the DBC (to FILE, default ``hil/dsptwin.dbc``)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", type=Path, default=DBC_PATH)
    ap.add_argument("--joints", type=int, default=2, help="joints of the arm (default 2)")
    a = ap.parse_args(argv)
    print(f"wrote {write_dbc(a.file, a.joints)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
