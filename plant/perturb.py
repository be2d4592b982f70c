"""Perturbed plants: the uncertain parameters drawn within the ranges that ``arms/prm2dof.toml`` states.

Each uncertain value in the arm file (or a plant-parameter file) carries its range beside it,
``<key>_range = [lo, hi]`` (with its source or "our estimate" in the comment), or
``<key>_range = "<other key>"`` to be drawn equal to another key of the same table (``K_b`` follows
``K_m``: they are one constant in SI units; ``g5`` follows ``g2``: one sharpness for the Stribeck and
Coulomb terms). A value is drawn uniformly in its range, or log-uniformly
when ``hi / lo >= LOG_RATIO`` (a range that spans a factor of 3 or more says the order of magnitude is what
is uncertain).

A feature that ``base`` switches off stays off: a motor without a current limit (``I_limit`` 0 or inf), an
ideal gear (``eta = 1``) and a rigid gear (backlash ``width = 0``, with its stiffness and damping) keep their
values; drawing them would change the model's structure, not its uncertain numbers.

The ranges are chosen so that every drawn plant integrates stably at the default sub-step (0.5 ms; the
stiffest corner of the friction ranges is tested); on a coarser ``base`` step :func:`plant.robot.pack`
rejects a draw that needs more sub-steps and says how many.

Draws are made plant by plant, parameter by parameter in the order of :meth:`PlantParams.to_dict` (an arm
file's ranges are put in that order by :meth:`plant.armfile.ArmModel.plant_dict`), so plant ``i`` of ``n``
depends only on the generator's state and ``i``: the first ``k`` plants of ``n`` draws are the ``k`` plants
of ``k`` draws with the same seed. The parameters are named ``"section.key"`` of that dict
(``"motor1.R_a"``, ``"gears.eta2"``).
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from plant.armfile import DEFAULT_ARM, plant_dict_from_file
from plant.robot import RANGE_SUFFIX, PlantParams

__all__ = ["LOG_RATIO", "MAX_PLANTS", "perturbation_ranges", "draw_plants", "describe"]

#: hi / lo from which a range is drawn log-uniformly.
LOG_RATIO = 3.0
#: Upper bound of ``n`` in :func:`draw_plants`.
MAX_PLANTS = 100_000

DEFAULT_FILE = DEFAULT_ARM


def _read_ranges(path: Path) -> dict[str, dict[str, Any]]:
    data = plant_dict_from_file(path)
    base = PlantParams.from_dict(data)  # validates the values themselves
    fields = base.to_dict()
    out: dict[str, dict[str, Any]] = {}
    for section, table in data.items():
        for key, spec in table.items():
            if not key.endswith(RANGE_SUFFIX):
                continue
            name = key[: -len(RANGE_SUFFIX)]
            where = f"{path}: [{section}] {key}"
            default = fields.get(section, {}).get(name)
            if isinstance(spec, str):
                if spec not in fields.get(section, {}) or spec == name:
                    raise ValueError(f"{where} = {spec!r} must name another key of [{section}]")
                out[f"{section}.{name}"] = {"same_as": f"{section}.{spec}", "default": default}
                continue
            ok = (isinstance(spec, list) and len(spec) == 2
                  and all(isinstance(v, int | float) and math.isfinite(v) for v in spec)
                  and spec[0] <= spec[1])
            if not ok:
                raise ValueError(f"{where} = {spec!r} must be [lo, hi] with finite lo <= hi (or a key name)")
            lo, hi = float(spec[0]), float(spec[1])
            if not lo <= default <= hi:
                raise ValueError(f"{where} = {spec!r} does not contain the value {default!r}")
            law = "log-uniform" if lo > 0.0 and hi >= LOG_RATIO * lo else "uniform"
            out[f"{section}.{name}"] = {"lo": lo, "hi": hi, "law": law, "default": default}
    for name, entry in out.items():
        if "same_as" in entry and "lo" not in out.get(entry["same_as"], {}):
            raise ValueError(f"{path}: {name} follows {entry['same_as']}, which has no [lo, hi] range")
    # both ends must be valid plants (e.g. a backlash band within its allowed width)
    for end in ("lo", "hi"):
        try:
            _with(base, {n: out[e["same_as"]][end] if "same_as" in e else e[end] for n, e in out.items()})
        except ValueError as exc:
            raise ValueError(f"{path}: the {end} ends of the ranges: {exc}") from None
    return out


@cache
def _default_ranges() -> dict[str, dict[str, Any]]:
    return _read_ranges(DEFAULT_FILE)


def perturbation_ranges(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """The uncertain parameters and their ranges, for the draws and for the report.

    Parameters
    ----------
    path : str or Path, optional
        An arm file of a 2-joint planar arm or a plant-parameter file (default: ``arms/prm2dof.toml``).

    Returns
    -------
    dict
        ``"section.key"`` -> ``{"lo", "hi", "law", "default"}`` (``law``: ``"uniform"`` or
        ``"log-uniform"``) or, for a value tied to another, ``{"same_as": "section.key", "default"}``;
        in file order.

    Raises
    ------
    ValueError
        Naming the file and the key, for a malformed range, a range that misses its default value, a tie to a
        key without a range, or an end of a range outside the field's allowed range.
    """
    ranges = _default_ranges() if path is None else _read_ranges(Path(path))
    return {k: dict(v) for k, v in ranges.items()}


def _switched_off(d: dict[str, dict[str, Any]], name: str) -> bool:
    """Whether ``name`` ("section.key") belongs to a feature the plant dict ``d`` switches off."""
    section, key = name.split(".")
    v = d[section][key]
    if key == "I_limit":
        return not 0.0 < v < math.inf
    if key in ("eta1", "eta2"):
        return v == 1.0
    return section.startswith("backlash") and d[section]["width"] == 0.0


def _with(base: PlantParams, values: dict[str, float]) -> PlantParams:
    """``base`` with ``"section.key"`` values replaced (validated by the dataclasses)."""
    d = base.to_dict()
    for name, v in values.items():
        section, key = name.split(".")
        d[section][key] = v
    return PlantParams.from_dict(d)


def draw_plants(base: PlantParams, n: int, rng: np.random.Generator,
                ranges: dict[str, dict[str, Any]] | None = None) -> list[PlantParams]:
    """``n`` plants equal to ``base`` except for the uncertain parameters, each drawn within its range.

    Parameters
    ----------
    base : PlantParams
        The plant to perturb (payload, time step and every parameter without a range are kept).
    n : int
        Number of plants, 0..MAX_PLANTS (0 gives ``[]``).
    rng : numpy.random.Generator
        The source of the draws (the same seed gives the same plants).
    ranges : dict, optional
        As :func:`perturbation_ranges` returns (default: those of ``arms/prm2dof.toml``).

    Raises
    ------
    ValueError
        For ``n`` outside 0..MAX_PLANTS or not an integer, ``base`` not a PlantParams or ``rng`` not a
        Generator.
    """
    if not (isinstance(n, int | np.integer) and not isinstance(n, bool) and 0 <= n <= MAX_PLANTS):
        raise ValueError(f"n = {n!r} is outside the allowed range 0..{MAX_PLANTS} (a whole number of plants)")
    if not isinstance(base, PlantParams):
        raise ValueError(f"base must be a PlantParams, got {type(base).__name__}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    ranges = _default_ranges() if ranges is None else ranges
    d = base.to_dict()
    live = {name: r for name, r in ranges.items() if not _switched_off(d, name)}
    plants = []
    for _ in range(int(n)):
        drawn: dict[str, float] = {}
        for name, r in live.items():
            if "same_as" in r:
                continue
            if r["law"] == "log-uniform":
                v = math.exp(rng.uniform(math.log(r["lo"]), math.log(r["hi"])))
            else:
                v = rng.uniform(r["lo"], r["hi"])
            drawn[name] = min(max(v, r["lo"]), r["hi"])  # exp(log(hi)) may round just past hi
        for name, r in live.items():
            if "same_as" in r:
                drawn[name] = drawn[r["same_as"]]
        plants.append(_with(base, drawn))
    return plants


def describe(p: PlantParams, ranges: dict[str, dict[str, Any]] | None = None) -> dict[str, float]:
    """The uncertain parameters' values in ``p`` (``"section.key"`` -> value), e.g. for a perturbation log."""
    ranges = _default_ranges() if ranges is None else ranges
    d = p.to_dict()
    return {name: d[name.split(".")[0]][name.split(".")[1]] for name in ranges}
