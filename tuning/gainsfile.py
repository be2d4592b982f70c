"""Gains files: TOML a person can read and edit.

Format::

    controller = "pid"
    arith = "fixed"

    [gains]
    kp1 = 120.0
    kd1 = 4.5
    # ...

    [meta]          # optional, free-form provenance (cost, optimiser, seed, date, ...)
    cost = 0.0123

Gains are SI floats (TOML integers are accepted on load). Files are written atomically: to a temporary
file in the same directory, flushed to disk, then renamed over the target, so a reader never sees half a
file. Every load error is a ValueError that names the file and, for a gain, its name, value and the
allowed range.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from hil.files import atomic_write
from tuning.optimizer import Bounds

__all__ = ["save_gains", "load_gains", "read_gains", "GainsFile"]

BoundsLike = Bounds | Mapping[str, tuple[float, float]]


@dataclass(frozen=True)
class GainsFile:
    """Contents of a validated gains file."""

    path: Path
    controller: str
    arith: str
    values: dict[str, float]
    meta: dict[str, Any] = field(default_factory=dict)


def _plain(value: Any, where: str) -> Any:
    """Convert numpy scalars/arrays and tuples into TOML-serialisable Python values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return [_plain(v, where) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [_plain(v, where) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if value is None:
        raise ValueError(f"{where}: None cannot be stored in TOML; leave the key out instead")
    return value


def _check_text(path: Path | str, field: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise ValueError(f"{path}: {field!r} must be a non-empty string, got {value!r}")
    return value


def save_gains(
    path: str | os.PathLike[str],
    controller: str,
    arith: str,
    names: Sequence[str],
    values: Sequence[float] | np.ndarray,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write a gains file atomically.

    Parameters
    ----------
    path : path-like
        Target file (its directory must exist).
    controller, arith : str
        Controller and arithmetic names (e.g. ``"pid"``, ``"fixed"``).
    names : sequence of str
        Gain names, unique, each a bare TOML key (letters, digits, ``_``, ``-``).
    values : sequence of float
        Gain values (SI), finite, one per name.
    meta : mapping, optional
        Free-form provenance; values must be TOML-representable (numpy scalars are converted).

    Returns
    -------
    Path
        The written file.
    """
    path = Path(path)
    _check_text(path, "controller", controller)
    _check_text(path, "arith", arith)
    names = [str(n) for n in names]
    vals = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(names) != vals.size:
        raise ValueError(f"{path}: {len(names)} gain names for {vals.size} values; they must match")
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: gain names must be unique, got {names}")
    for n, v in zip(names, vals, strict=True):
        if not n or not all(c.isalnum() or c in "_-" for c in n):
            raise ValueError(f"{path}: gain name {n!r} must be a bare TOML key (letters, digits, '_', '-')")
        if not math.isfinite(v):
            raise ValueError(f"{path}: gain {n!r} = {v} is not finite; gains must be finite numbers")
    doc: dict[str, Any] = {
        "controller": controller,
        "arith": arith,
        "gains": {n: float(v) for n, v in zip(names, vals, strict=True)},
    }
    if meta:
        doc["meta"] = _plain(dict(meta), "meta")
    atomic_write(path, tomli_w.dumps(doc))
    return path


def _range_of(
    bounds: BoundsLike | None, names: Sequence[str] | None, path: Path
) -> dict[str, tuple[float, float]]:
    if bounds is None:
        return {}
    if isinstance(bounds, Bounds):
        keys = bounds.names if bounds.names is not None else (tuple(names) if names is not None else None)
        if keys is None or len(keys) != bounds.dim:
            raise ValueError(
                f"{path}: bounds without names need expected_names of the same length ({bounds.dim})"
            )
        return {k: (float(lo), float(hi)) for k, lo, hi in zip(keys, bounds.lo, bounds.hi, strict=True)}
    return {str(k): (float(v[0]), float(v[1])) for k, v in bounds.items()}


def load_gains(
    path: str | os.PathLike[str],
    expected_names: Sequence[str] | None = None,
    bounds: BoundsLike | None = None,
) -> tuple[str, dict[str, float], dict[str, Any]]:
    """Read and validate a gains file; return ``(controller, values, meta)``.

    See :func:`read_gains` (which also returns ``arith``) for the parameters and errors.
    """
    g = read_gains(path, expected_names, bounds)
    return g.controller, g.values, g.meta


def read_gains(
    path: str | os.PathLike[str],
    expected_names: Sequence[str] | None = None,
    bounds: BoundsLike | None = None,
) -> GainsFile:
    """Read and validate a gains file.

    Parameters
    ----------
    path : path-like
        The TOML file.
    expected_names : sequence of str, optional
        The gains the controller needs: every one must be present and no other; the returned dict is
        ordered like this sequence.
    bounds : Bounds or mapping name -> (lo, hi), optional
        Allowed closed range per gain (a :class:`Bounds` without names is aligned with ``expected_names``).

    Returns
    -------
    GainsFile
        controller, arith, values (dict name -> float) and meta (the ``[meta]`` table, empty if absent).

    Raises
    ------
    ValueError
        Naming the file (and the gain, its value and the allowed range where one applies) for: unreadable
        TOML, missing ``controller``/``arith``/``[gains]``, missing or unknown gains, non-numeric,
        non-finite or out-of-range values.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: gains file not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a valid TOML gains file: {exc}") from None
    controller = _check_text(path, "controller", doc.get("controller"))
    arith = _check_text(path, "arith", doc.get("arith"))
    gains = doc.get("gains")
    if not isinstance(gains, dict) or not gains:
        raise ValueError(f"{path}: needs a non-empty [gains] table of name = value entries")
    meta = doc.get("meta", {})
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: 'meta' must be a table, got {type(meta).__name__}")
    ranges = _range_of(bounds, expected_names, path)

    def allowed(name: str) -> str:
        return (
            f"allowed range [{ranges[name][0]}, {ranges[name][1]}]" if name in ranges else "a finite number"
        )

    if expected_names is not None:
        expected = [str(n) for n in expected_names]
        missing = [n for n in expected if n not in gains]
        if missing:
            raise ValueError(
                f"{path}: gain {missing[0]!r} is missing (needed: {expected}; {allowed(missing[0])})"
            )
        unknown = [n for n in gains if n not in expected]
        if unknown:
            raise ValueError(
                f"{path}: unknown gain {unknown[0]!r} = {gains[unknown[0]]!r}; expected only {expected}"
            )
        order = expected
    else:
        order = list(gains)
    values: dict[str, float] = {}
    for name in order:
        v = gains[name]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"{path}: gain {name!r} = {v!r} is not a number ({allowed(name)})")
        v = float(v)
        if not math.isfinite(v):
            raise ValueError(f"{path}: gain {name!r} = {v} is not finite ({allowed(name)})")
        if name in ranges and not (ranges[name][0] <= v <= ranges[name][1]):
            raise ValueError(f"{path}: gain {name!r} = {v} is out of bounds ({allowed(name)})")
        values[name] = v
    return GainsFile(path, controller, arith, values, meta)
