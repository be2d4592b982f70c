"""Studies as data: a study file (``studies/*.toml``) says what :func:`tuning.study.run_study` runs.

Format (``studies/prm2dof.toml`` is the 2-DOF study, the default of ``dsptwin study``)::

    [study]
    name = "prm2dof"                       # the study's short name
    title = "..."                          # the report's title
    reference = "reference/prm2dof.md"     # where the system is described (text, for the report)
    arm = "../arms/prm2dof.toml"           # arm file, relative to this file
    task = "prm2dof-circle"                # the trajectory the firmware runs (TASKS)
    seconds = 28.0                         # simulated time of every run
    controllers = ["pid", "flic", "smc"]   # tuned and compared
    arith = "fixed"                        # fixed, float or both
    payloads_kg = [0.0, 0.1, 0.2, 0.3]     # every case runs at each
    perturb = 0                            # perturbed plants of the robustness evaluation
    metrics = ["mrse_deg", "mae_deg"]      # what metrics.csv reports (tuning.study.METRICS)
    task_params = { contour = "circle" }   # the arm's task with these parameters instead of the arm
                                           # file's [firmware.task_params] (all of them)
    max_error_rad = 0.5                    # the early stop of every run (hil.loop.EarlyStop)
    max_saturated_s = 2.0

    [tune]                                 # how the controllers are tuned
    optimizer = "pso"
    particles = 30
    iterations = 100
    seed = 1
    cost = "mrse"                          # or a list: a tuned case per optimiser, cost and controller
    payload_kg = 0.0                       # the tip payload the controllers are tuned at
    tuned_by = { smc = ["pso"] }           # optional: the optimisers that tune a controller (default all)
    [tune.optimizer_options.pso]           # passed to that optimiser; "none" is None (vmax_frac = "none")
    schedule = "constant"

    [options]                              # controller options, for each controller that has them
    phi = 0.5

    [[gain_set]]                           # a named gain set, run as given (--evaluate-only: only these)
    name = "published"
    controller = "pid"
    arith = "fixed"                        # optional: default every arith of the study
    source = "Table 5 of the paper"        # optional
    gains = { kp1 = 300.0, ki1 = 3000.0, kd1 = 8.0, kp2 = 400.0, ki2 = 3000.0, kd2 = 12.0 }
    options = { feedforward = false }      # optional

Every key but ``name`` is optional and defaults to the 2-DOF study's value. ``--set TABLE.KEY=VALUE``
(:func:`apply_override`) changes one entry for a run, the value read as a TOML value (``tune.particles=10``,
``study.payloads_kg=[0, 0.3]``, ``options.feedforward=false``; a bare word is a string:
``study.arith=both``; a dotted key reaches into a sub-table: ``tune.optimizer_options.pso.draws=dimension``).
Bad input is a ValueError naming the file, the table and key, the value and what is allowed; an unknown key
gets a did-you-mean.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware.tasks import TASKS as FIRMWARE_TASKS
from tuning.study import METRICS, GainSet, StudySettings

#: The folder of the shipped study files (resolved relative to the repository, as ``arms/``).
STUDIES_DIR = Path(__file__).resolve().parents[1] / "studies"
#: The 2-DOF study, what ``dsptwin study`` runs without a file.
DEFAULT_STUDY = STUDIES_DIR / "prm2dof.toml"
#: The tasks the firmware can run (:data:`firmware.tasks.TASKS`); a study's must be its arm's.
TASKS = tuple(FIRMWARE_TASKS)


def _text(v: Any) -> str:
    if not isinstance(v, str):
        raise TypeError("a string")
    return v


def _number(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise TypeError("a finite number")
    return float(v)


def _integer(v: Any) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError("an integer")
    return v


def _texts(v: Any) -> tuple[str, ...]:
    if not (isinstance(v, list) and v and all(isinstance(x, str) for x in v)):
        raise TypeError("a non-empty list of strings")
    return tuple(v)


def _numbers(v: Any) -> tuple[float, ...]:
    if not (isinstance(v, list) and v):
        raise TypeError("a non-empty list of numbers")
    return tuple(_number(x) for x in v)


def _text_or_texts(v: Any) -> str | tuple[str, ...]:
    return _texts(v) if isinstance(v, list) else _text(v)


def _table(v: Any) -> dict[str, Any]:
    if not isinstance(v, Mapping):
        raise TypeError("a table of option = value")
    return dict(v)


def _optimizer_table(v: Any) -> dict[str, Any]:
    """``[tune.optimizer_options]``: the string ``"none"`` stands for None (TOML has no null), e.g. PSO's
    ``vmax_frac = "none"``: no velocity clamp; also in an optimiser's own sub-table."""
    def none(x: Any) -> Any:
        return None if x == "none" else x

    return {k: {kk: none(y) for kk, y in x.items()} if isinstance(x, Mapping) else none(x)
            for k, x in _table(v).items()}


def _tuned_by(v: Any) -> dict[str, tuple[str, ...]]:
    if not isinstance(v, Mapping) or not all(isinstance(x, list) for x in v.values()):
        raise TypeError("a table of controller = [optimizer, ...]")
    return {str(k): tuple(_texts(x)) for k, x in v.items()}


def _bounds(v: Any) -> dict[str, tuple[float, float]]:
    if not isinstance(v, Mapping):
        raise TypeError("a table of gain = [lo, hi]")
    out = {}
    for k, pair in v.items():
        lo, hi = _numbers(pair) if isinstance(pair, list) and len(pair) == 2 else (math.nan, math.nan)
        if not lo <= hi:
            raise TypeError(f"a table of gain = [lo, hi] with lo <= hi (gain {k!r})")
        out[str(k)] = (lo, hi)
    return out


def _task(v: Any) -> str:
    if v not in TASKS:
        raise TypeError(f"one of {list(TASKS)}")
    return v


#: ``{table: {key: converter}}`` of the study file; a converter raises TypeError saying what it wants.
SCHEMA: dict[str, dict[str, Callable[[Any], Any]]] = {
    "study": {"name": _text, "title": _text, "reference": _text, "arm": _text, "task": _task,
              "seconds": _number, "controllers": _texts, "arith": _text, "payloads_kg": _numbers,
              "perturb": _integer, "metrics": _texts, "task_params": _table, "max_error_rad": _number,
              "max_saturated_s": _number},
    "tune": {"optimizer": _text_or_texts, "particles": _integer, "iterations": _integer, "seed": _integer,
             "cost": _text_or_texts, "optimizer_options": _optimizer_table, "bounds": _bounds,
             "payload_kg": _number, "tuned_by": _tuned_by},
}
_GAIN_SET_KEYS = ("name", "controller", "arith", "source", "gains", "options")


@dataclass(frozen=True)
class StudyFile:
    """A loaded study file.

    Attributes
    ----------
    path : Path
        The file.
    name, reference : str
        The study's short name and where its system is described.
    arm : Path or None
        The arm file (resolved), None for the built-in 2-DOF arm.
    settings : StudySettings
        What :func:`tuning.study.run_study` runs.
    """

    path: Path
    name: str
    reference: str
    arm: Path | None
    settings: StudySettings


def _unknown(where: str, key: str, known: Sequence[str]) -> ValueError:
    near = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return ValueError(f"{where}: unknown key {key!r} (allowed: {', '.join(known)}){hint}")


def apply_override(doc: dict[str, Any], text: str, label: str = "--set") -> None:
    """Apply one ``TABLE.KEY=VALUE`` to the parsed study document ``doc`` (in place).

    Raises
    ------
    ValueError
        Naming the override, for a malformed one or a table that is not ``study``, ``tune`` or ``options``.
    """
    key, sep, value = text.partition("=")
    table, dot, name = key.strip().partition(".")
    if not (sep and dot and name):
        raise ValueError(f"{label} {text!r}: expected TABLE.KEY=VALUE, e.g. tune.particles=10")
    if table not in (*SCHEMA, "options"):
        raise ValueError(f"{label} {text!r}: table {table!r} is not one of {[*SCHEMA, 'options']}")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()  # a bare word: a string
    *path, leaf = name.strip().split(".")  # a dotted key reaches into a sub-table (optimizer_options.pso.w)
    node = doc.setdefault(table, {})
    for part in path:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ValueError(f"{label} {text!r}: {table}.{'.'.join(path)} is not a table")
    node[leaf] = parsed


def _gain_set(where: str, raw: Any) -> GainSet:
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: must be a table")
    for key in raw:
        if key not in _GAIN_SET_KEYS:
            raise _unknown(where, key, _GAIN_SET_KEYS)
    for key in ("name", "controller", "gains"):
        if key not in raw:
            raise ValueError(f"{where}: needs {key!r}")
    if not isinstance(raw["gains"], Mapping) or not raw["gains"]:
        raise ValueError(f"{where}.gains: must be a table of gain = value")
    gains = {}
    for k, v in raw["gains"].items():
        try:
            gains[k] = _number(v)
        except TypeError as exc:
            raise ValueError(f"{where}.gains.{k} = {v!r}: must be {exc}") from None
    options = raw.get("options", {})
    if not isinstance(options, Mapping):
        raise ValueError(f"{where}.options: must be a table of option = value")
    for key in ("name", "controller", "arith", "source"):
        if key in raw and not isinstance(raw[key], str):
            raise ValueError(f"{where}.{key} = {raw[key]!r}: must be a string")
    return GainSet(raw["name"], raw["controller"], gains, raw.get("arith"), dict(options),
                   raw.get("source", ""))


def load_study(path: str | Path = DEFAULT_STUDY, overrides: Sequence[str] = (),
               **settings: Any) -> StudyFile:
    """Read, override and validate a study file.

    Parameters
    ----------
    path : path
        The study file.
    overrides : sequence of str
        ``TABLE.KEY=VALUE`` changes (``--set``), applied before validation.
    **settings
        Further :class:`tuning.study.StudySettings` fields that are not part of a file (``gains_dir``,
        ``evaluate_only``).

    Raises
    ------
    ValueError
        Naming the file, the table and key, the value and what is allowed.
    """
    path = Path(path)
    label = str(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        shipped = ", ".join(sorted(p.name for p in STUDIES_DIR.glob("*.toml")))
        raise ValueError(f"{label}: no such study file (shipped in {STUDIES_DIR}: {shipped})") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{label}: not a readable TOML file ({exc})") from None
    for text in overrides:
        apply_override(doc, text)
    for table in doc:
        if table not in (*SCHEMA, "options", "gain_set"):
            raise _unknown(label, table, [*SCHEMA, "options", "gain_set"])
    values: dict[str, Any] = {}
    for table, keys in SCHEMA.items():
        raw = doc.get(table, {})
        if not isinstance(raw, Mapping):
            raise ValueError(f"{label}: [{table}] must be a table")
        for key, v in raw.items():
            if key not in keys:
                raise _unknown(f"{label}: [{table}]", key, list(keys))
            try:
                values[key] = keys[key](v)
            except TypeError as exc:
                raise ValueError(f"{label}: [{table}] {key} = {v!r}: must be {exc}") from None
    if "name" not in values:
        raise ValueError(f"{label}: [study] needs a name")
    options = doc.get("options", {})
    if not isinstance(options, Mapping):
        raise ValueError(f"{label}: [options] must be a table of option = value")
    raw_sets = doc.get("gain_set", [])
    if not isinstance(raw_sets, list):
        raise ValueError(f"{label}: gain_set must be an array of tables ([[gain_set]])")
    gain_sets = tuple(_gain_set(f"{label}: gain_set[{i + 1}]", g) for i, g in enumerate(raw_sets))
    arm = values.pop("arm", None)
    name, reference = values.pop("name"), values.pop("reference", "")
    task = values.pop("task", None)
    if isinstance(values.get("optimizer"), tuple):  # several: one tuned case per optimiser and controller
        values["optimizers"] = values.pop("optimizer")
    if isinstance(values.get("cost"), tuple):  # several: one tuned case per optimiser, cost and controller
        values["costs"] = values.pop("cost")
    if "bounds" in values:
        values["gain_bounds"] = values.pop("bounds")
    if "payloads_kg" in values:
        values["payloads_kg"] = tuple(values["payloads_kg"])
    if "payload_kg" in values:
        values["tune_payload_kg"] = values.pop("payload_kg")
    try:
        study = StudySettings(options=dict(options), gain_sets=gain_sets, **values, **settings)
    except ValueError as exc:
        raise ValueError(f"{label}: {exc}") from None
    arm_path = None if arm is None else (path.parent / arm).resolve()
    if arm_path is not None and not arm_path.is_file():
        raise ValueError(f"{label}: [study] arm = {arm!r}: no such file ({arm_path})")
    if task is not None:
        from hil.system import default_system, load_system

        tp = study.task_params or None
        runs = (default_system() if arm_path is None else load_system(arm_path, tp)).task.name
        if task != runs:
            raise ValueError(f"{label}: [study] task = {task!r}, but its arm runs {runs!r} (the arm file's "
                             "[firmware] task)")
    return StudyFile(path, name, reference, arm_path, study)


__all__ = ["DEFAULT_STUDY", "METRICS", "SCHEMA", "STUDIES_DIR", "TASKS", "StudyFile", "apply_override",
           "load_study"]
