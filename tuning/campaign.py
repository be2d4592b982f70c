"""Tuning campaigns: a declarative grid of tunes, run as jobs on dask.distributed.

A campaign file (TOML) has three tables::

    [campaign]                   # optional: how the jobs run
    retries = 2                  # extra attempts of a job that raises (dask's retries=)
    [grid]                       # every combination is one job; each value is a list
    controller = ["pid", "smc"]
    payload_kg = [0.0, 0.3]
    seed = [1, 2]
    [tune]                       # what every job does; one value per key
    optimizer = "pso"
    particles = 8
    iterations = 5
    seconds = 5.0

Every key of :data:`KEYS` may stand in ``[grid]`` (a list of values, expanded in file order, the last key
varying fastest) or in ``[tune]`` (one value), not in both; a key in neither takes its default. A job tunes
one controller (:func:`tuning.tune.tune`) on its plant (the study's, or ``plant = "arm.toml"``, a plant
parameter file or an arm file of any joint count with its board and task, :mod:`hil.system`, relative to the
campaign file; ``perturb = i > 0``: the ``i``-th plant drawn by
:func:`plant.perturb.draw_plants` from ``perturb_seed``) at its ``payload_kg``, then runs the best gains once
on that plant and records the study's metrics. ``payloads`` / ``aggregate`` / ``perturb_train`` make the
job's tune a robust one (:mod:`tuning.tune`); the job's own plant stays the one it is evaluated on.

The result folder (``--out``) is marked like every dsptwin result (:data:`hil.files.MARKER`, kind
``campaign``) and holds ``campaign.toml`` (the campaign file as given, what ``--resume`` runs), the results
table :data:`TABLE_FILE` (Parquet, one row per finished job: its job id, every setting, the metrics, the
gains as ``gain_<name>`` columns and as JSON, and where and how long it ran) and, once the campaign ends or
is interrupted, ``summary.json``. The table is rewritten whole, atomically, after every finished job
(:func:`safeio.atomic_write`), so it is never half-written and an interrupted campaign loses at most the
jobs in flight. A job's id is a hash of its settings (a plant file by its content), so ``--resume`` skips
the jobs already in the table, and a campaign file grown by more grid values runs only the new jobs.

Running. The jobs are dask futures (``retries=`` for a job that raises); a job whose worker dies is
rescheduled on another worker by the scheduler (up to ``distributed.scheduler.allowed-failures`` times).
Default cluster: a :class:`distributed.LocalCluster` on 127.0.0.1, one single-threaded worker process per
core (numba's threads per worker: cores / workers), started and stopped by :func:`run_campaign`; or an
existing scheduler's address. Numba's kernels are compiled once, not per job: the campaign's firmware
variants are run once in the calling process (filling the on-disk cache) and then once on every worker as
it starts (:class:`WarmWorkers`, a worker plugin, so a worker restarted after a crash is warmed too);
every row records the worker's warm-up (``warm_s``, ``warm_compiled``: kernels the warm-up compiled rather
than loaded) and ``job_new_kernels``, the loop kernels that appeared during the job itself (0 when the
warm-up did its work).
"""

from __future__ import annotations

import asyncio
import contextlib
import datetime as _dt
import hashlib
import io
import itertools
import json
import math
import os
import signal
import socket
import threading
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

try:
    from distributed import WorkerPlugin
except ModuleNotFoundError:  # running needs the dist extra (cluster_client says so); reading results does not
    WorkerPlugin = object

from hil.files import MARKER, MARKER_VERSION, OutDirError, read_marker
from hil.names import did_you_mean
from safeio import atomic_write

#: The kind written in a campaign folder's marker.
KIND = "campaign"
#: The campaign file as given, inside the result folder.
SPEC_FILE = "campaign.toml"
#: The results table inside the result folder.
TABLE_FILE = "results.parquet"
#: Written when the campaign ends or is interrupted.
SUMMARY_FILE = "summary.json"
#: Most jobs one campaign may expand to.
MAX_JOBS = 1_000_000
#: Default extra attempts of a job that raises.
DEFAULT_RETRIES = 2


# ---- the keys of a campaign file -------------------------------------------------------------------------


def _choice(*names: str) -> Callable[[str, Any], Any]:
    def check(where: str, v: Any) -> Any:
        if not isinstance(v, str) or v not in names:
            raise ValueError(f"{where} = {v!r} is not one of {list(names)}"
                             + (did_you_mean(v, names) if isinstance(v, str) else ""))
        return v
    return check


def _integer(lo: int, hi: int) -> Callable[[str, Any], Any]:
    def check(where: str, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ValueError(f"{where} = {v!r}: must be an integer in [{lo}, {hi}]")
        return int(v)
    return check


def _number(lo: float, hi: float, unit: str = "") -> Callable[[str, Any], Any]:
    def check(where: str, v: Any) -> Any:
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and lo <= v <= hi):
            raise ValueError(f"{where} = {v!r}: must be a number in [{lo:g}, {hi:g}]{unit}")
        return float(v)
    return check


def _text(where: str, v: Any) -> Any:
    if not isinstance(v, str) or not v:
        raise ValueError(f"{where} = {v!r}: must be a non-empty string")
    return v


def _lazy_choice(names: Callable[[], Sequence[str]]) -> Callable[[str, Any], Any]:
    """A choice among names owned elsewhere (looked up when first checked)."""
    def check(where: str, v: Any) -> Any:
        return _choice(*names())(where, v)
    return check


def _optimizers() -> Sequence[str]:
    from tuning.optimizer import METHODS

    return list(METHODS)


def _costs() -> Sequence[str]:
    from hil.loop import COST_KINDS

    return list(COST_KINDS)


def _aggregates() -> Sequence[str]:
    from tuning.tune import AGGREGATES

    return list(AGGREGATES)


def _boolean(where: str, v: Any) -> Any:
    if not isinstance(v, bool):
        raise ValueError(f"{where} = {v!r}: must be true or false")
    return v


def _optional_number(where: str, v: Any) -> Any:
    if isinstance(v, str) and v == "default":
        return None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{where} = {v!r}: must be a finite number or \"default\"")
    return float(v)


def _optional_bool(where: str, v: Any) -> Any:
    if isinstance(v, str) and v == "default":
        return None
    return _boolean(where, v)


def _option_keys() -> tuple[Key, ...]:
    """One key per option of the registered controllers (``"default"``: the controller's own default); the
    firmware checks the value against the controller's allowed range (:func:`check_variants`)."""
    from firmware.registry import controller_names, get_spec

    keys: dict[str, Key] = {}
    for c in controller_names():
        for o in get_spec(c).options:
            check = _optional_bool if isinstance(o.default, bool) else _optional_number
            keys.setdefault(o.name, Key(o.name, check, None, f"controller option: {o.doc}, where the "
                                        "controller has it (default: its own)"))
    return tuple(keys.values())


def _payload_list(where: str, v: Any) -> Any:
    if isinstance(v, str) and v == "none":
        return None
    check = _number(0.0, 1.0, " kg")
    if not isinstance(v, list) or not v:
        raise ValueError(f"{where} = {v!r}: must be a non-empty list of payloads in kg, or \"none\"")
    return [check(f"{where}[{i}]", m) for i, m in enumerate(v)]


def _plant_file(where: str, v: Any) -> Any:
    if not isinstance(v, str) or not v:
        raise ValueError(f"{where} = {v!r}: must be \"default\" or the path of a plant parameter file")
    return v


@dataclass(frozen=True)
class Key:
    """One key of a campaign's ``[grid]`` / ``[tune]`` tables.

    Attributes
    ----------
    name : str
        The key (as :func:`tuning.tune.tune` names the setting, where it has one).
    check : callable
        ``check(where, value) -> value``: the value normalised, or ValueError naming ``where``, the value and
        the allowed range.
    default : object
        Its value when the file does not give it.
    help : str
        One line for the documentation.
    """

    name: str
    check: Callable[[str, Any], Any]
    default: Any
    help: str


_SEED_MAX = 2**63 - 1

#: Every key a campaign's ``[grid]`` or ``[tune]`` may hold, in the order of the results table's columns.
KEYS: dict[str, Key] = {k.name: k for k in (
    Key("controller", _text, "pid", "controller, any the registry knows (pid, flic, smc built in)"),
    Key("arith", _choice("fixed", "float"), "fixed", "firmware arithmetic"),
    Key("payload_kg", _number(0.0, 1.0, " kg"), 0.0, "tip payload of the job's plant (kg)"),
    Key("seed", _integer(0, _SEED_MAX), 1, "seed of the optimiser"),
    Key("optimizer", _lazy_choice(_optimizers), "pso", "optimiser"),
    Key("particles", _integer(2, 1000), 30, "population size"),
    Key("iterations", _integer(1, 100_000), 100, "iteration budget"),
    Key("seconds", _number(0.001, 3600.0, " s"), 28.0, "simulated time per run (s)"),
    Key("cost", _lazy_choice(_costs), "mrse", "tuning cost"),
    Key("screen", _boolean, True, "reject linearised-unstable gain sets"),
    Key("plant", _plant_file, "default", "plant parameter file (relative to the campaign file) or default"),
    Key("perturb", _integer(0, 100_000), 0, "0: the plant itself; i > 0: its i-th perturbed draw"),
    Key("perturb_seed", _integer(0, _SEED_MAX), 0, "seed of the perturbed draws of `perturb`"),
    Key("payloads", _payload_list, None, "payloads (kg) the tune runs on (default \"none\": payload_kg); "
        "several: one robust gain set for all"),
    Key("aggregate", _lazy_choice(_aggregates), "mean", "robust tune: how the scenario costs combine"),
    Key("perturb_train", _integer(0, 1000), 0, "robust tune: number of perturbed training plants"),
    Key("perturb_train_seed", _integer(0, _SEED_MAX), 1, "robust tune: seed of the training plants"),
    *_option_keys(),
)}
#: The keys that are controller options (from the controllers' specs).
OPTION_KEYS = tuple(k.name for k in _option_keys())
#: The keys that are not controller options (those come and go with the registered controllers).
_SETTING_KEYS = (frozenset(KEYS) - frozenset(OPTION_KEYS)) | {"plant_sha256"}

#: The keys of the optional ``[campaign]`` table.
CAMPAIGN_KEYS: dict[str, Key] = {k.name: k for k in (
    Key("name", _text, "", "a label"),
    Key("retries", _integer(0, 100), DEFAULT_RETRIES, "extra attempts of a job that raises"),
)}

#: Results columns of a job's outcome (after the settings), each a float unless noted.
METRIC_COLUMNS = ("best_cost", "start_cost", "mrse_deg", "mae_deg", "rmse_ee_mm", "max_abs_err_j1_deg",
                  "max_abs_err_j2_deg", "chattering_v")


# ---- the campaign file and its jobs ----------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    """One tune of a campaign.

    Attributes
    ----------
    id : str
        16 hex digits of the SHA-256 of the settings (a plant file counted by its content): stable across
        runs, machines and file moves.
    settings : dict
        Every key of :data:`KEYS` with its value, plus ``plant_sha256`` (None for the default plant).
    plant : dict or None
        The plant file's parameters (:meth:`plant.robot.PlantParams.to_dict`), None for the default plant.
    """

    id: str
    settings: dict[str, Any]
    plant: dict[str, Any] | None = None

    def label(self) -> str:
        """A short description for progress lines."""
        s = self.settings
        return f"{s['controller']}/{s['arith']} payload {s['payload_kg']:g} kg seed {s['seed']}"


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file.

    Attributes
    ----------
    path : Path or None
        The file (relative plant paths are resolved against its folder); None when built from a dict.
    text : str
        The file's text (copied into the result folder).
    grid : dict
        Key -> list of values, in file order.
    fixed : dict
        Key -> value of the ``[tune]`` table.
    retries : int
        Extra attempts of a job that raises.
    name : str
        The ``[campaign] name``, or "".
    """

    path: Path | None
    text: str
    grid: dict[str, list[Any]]
    fixed: dict[str, Any]
    retries: int = DEFAULT_RETRIES
    name: str = ""
    _plants: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> CampaignSpec:
        """Read and validate a campaign file.

        Raises
        ------
        ValueError
            Naming the file, the table, the key, the value and what is allowed; or an unreadable file.
        """
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the campaign file ({exc.strerror or exc})") from None
        return cls.from_text(text, p)

    @classmethod
    def from_text(cls, text: str, path: Path | None = None) -> CampaignSpec:
        """Validate a campaign file's text (``path`` names it in messages and anchors plant files)."""
        label = "campaign" if path is None else os.fspath(path)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{label}: not valid TOML ({exc})") from None
        for section in data:
            if section not in ("campaign", "grid", "tune"):
                raise ValueError(f"{label}: unknown table [{section}]; allowed: [campaign], [grid], [tune]"
                                 + did_you_mean(section, ("campaign", "grid", "tune")))
            if not isinstance(data[section], dict):
                raise ValueError(f"{label}: {section} must be a table ([{section}])")
        meta = data.get("campaign", {})
        for key in meta:
            if key not in CAMPAIGN_KEYS:
                raise ValueError(f"{label}: unknown key {key!r} in [campaign]; allowed: {list(CAMPAIGN_KEYS)}"
                                 + did_you_mean(key, list(CAMPAIGN_KEYS)))
        opts = {k: CAMPAIGN_KEYS[k].check(f"{label}: [campaign] {k}", v) for k, v in meta.items()}
        grid_in, tune_in = data.get("grid", {}), data.get("tune", {})
        for table, entries in (("grid", grid_in), ("tune", tune_in)):
            for key in entries:
                if key not in KEYS:
                    raise ValueError(f"{label}: unknown key {key!r} in [{table}]; allowed: {list(KEYS)}"
                                     + did_you_mean(key, list(KEYS)))
        both = [k for k in grid_in if k in tune_in]
        if both:
            raise ValueError(f"{label}: {both[0]!r} is in both [grid] and [tune]; give it in one of them")
        grid: dict[str, list[Any]] = {}
        for key, values in grid_in.items():
            where = f"{label}: [grid] {key}"
            if not isinstance(values, list) or not values:
                raise ValueError(f"{where} = {values!r}: must be a non-empty list of values (one job each)")
            checked = [KEYS[key].check(f"{where}[{i}]", v) for i, v in enumerate(values)]
            dup = next((v for i, v in enumerate(checked) if v in checked[:i]), None)
            if dup is not None:
                raise ValueError(f"{where}: {dup!r} is listed twice; every value must differ")
            grid[key] = checked
        fixed = {k: KEYS[k].check(f"{label}: [tune] {k}", v) for k, v in tune_in.items()}
        n_jobs = math.prod(len(v) for v in grid.values())
        if n_jobs > MAX_JOBS:
            raise ValueError(f"{label}: the grid expands to {n_jobs} jobs; at most {MAX_JOBS}")
        spec = cls(path=path, text=text, grid=grid, fixed=fixed, retries=opts.get("retries", DEFAULT_RETRIES),
                   name=opts.get("name", ""))
        for value in {*grid.get("plant", []), fixed.get("plant", "default")}:
            if value != "default":
                spec._plants[value] = spec._load_plant(value, label)
        if spec._plants and any([*grid.get("perturb", []), fixed.get("perturb", 0)]):
            spec._check_perturbable(label)
        if any("arm_file" in carried for _, carried in spec._plants.values()):
            spec._check_not_robust(label)
        return spec

    def _check_not_robust(self, label: str) -> None:
        """Robust tunes (several payloads, another aggregate, perturbed training plants) exist for the
        study's 2-DOF arm only: refuse them beside an N-joint arm file, before any job."""
        for key in ("payloads", "aggregate", "perturb_train"):
            values = self.grid.get(key, [self.fixed.get(key, KEYS[key].default)])
            odd = [v for v in values if v != KEYS[key].default]
            if odd:
                raise ValueError(f"{label}: {key} = {odd[0]!r} with an N-joint arm file as plant: robust "
                                 "tuning exists for the study's 2-DOF arm only (not supported yet)")

    def _plant_file(self, value: str) -> Path:
        base = Path(".") if self.path is None else self.path.parent
        return Path(value) if Path(value).is_absolute() else base / value

    def _check_perturbable(self, label: str) -> None:
        """Perturbed draws use arms/prm2dof.toml's ranges: refuse a plant file that states other ones, and
        an N-joint arm (the draws perturb the 2-DOF plant's parameters)."""
        from plant.perturb import perturbation_ranges

        for value, (_, carried) in self._plants.items():
            if "arm_file" in carried:
                raise ValueError(f"{label}: plant = {value!r} with perturb: perturbed draws exist for the "
                                 "study's 2-DOF arm only, not for an N-joint arm file (not supported yet)")
            if perturbation_ranges(self._plant_file(value)) != perturbation_ranges():
                raise ValueError(f"{label}: plant = {value!r} with perturb: its file states other "
                                 "perturbation ranges than arms/prm2dof.toml, and campaigns draw within "
                                 "those of arms/prm2dof.toml only (not supported yet)")

    def saved_text(self) -> str:
        """The campaign file as saved in its folder: plant files by absolute path, so that ``--resume`` and
        ``campaign-report`` find them from there (job ids count a plant file by its content)."""
        if not self._plants:
            return self.text
        import tomli_w

        data = tomllib.loads(self.text)

        def absolute(v: str) -> str:
            return v if v == "default" else str(self._plant_file(v).resolve())

        for table in ("grid", "tune"):
            if "plant" in data.get(table, {}):
                v = data[table]["plant"]
                data[table]["plant"] = [absolute(x) for x in v] if isinstance(v, list) else absolute(v)
        return tomli_w.dumps(data)

    def _load_plant(self, value: str, label: str) -> tuple[str, dict[str, Any]]:
        """(SHA-256 of the file, what a job carries of it) of a ``plant`` value; ValueError naming it.

        A 2-DOF plant file (the study's arm, :mod:`plant.robot`) travels as its parameters; an N-joint arm
        file (:mod:`hil.system`: its plant, board and on-chip task) as its absolute path, its digest and its
        payload (:func:`tuning.tune.plant_settings`), which every worker reads from that path (a shared file
        system, as the campaign folder)."""
        from hil.system import load_system
        from plant.armfile import plant_params_from_file
        from tuning.tune import plant_settings

        file = self._plant_file(value)
        where = f"{label}: plant = {value!r}"
        try:
            raw = file.read_bytes()
            if "joint" in tomllib.loads(raw.decode("utf-8")):  # an arm file, of any joint count
                system = load_system(file)
                carried = (system.plant_params.to_dict() if system.plant_params is not None
                           else plant_settings(system.arm))
            else:  # a 2-DOF plant parameter file
                carried = plant_params_from_file(file).to_dict()
        except OSError as exc:
            raise ValueError(f"{where}: cannot read {file} ({exc.strerror or exc})") from None
        except (ValueError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(f"{where}: {exc}") from None
        return hashlib.sha256(raw).hexdigest(), carried

    @property
    def n_jobs(self) -> int:
        """Number of jobs the grid expands to."""
        return math.prod(len(v) for v in self.grid.values())

    def jobs(self) -> list[Job]:
        """The grid expanded: one :class:`Job` per combination, the last grid key varying fastest.

        Raises
        ------
        ValueError
            When a combination names a controller option or controller the registry refuses.
        """
        keys = list(self.grid)
        out = []
        for combo in itertools.product(*(self.grid[k] for k in keys)):
            settings = {k.name: k.default for k in KEYS.values()} | self.fixed | dict(zip(keys, combo,
                                                                                          strict=True))
            digest, plant = self._plants.get(settings["plant"], (None, None))
            settings["plant_sha256"] = digest
            out.append(Job(job_id(settings), settings, plant))
        return out


def job_id(settings: dict[str, Any]) -> str:
    """16 hex digits identifying a job's settings (the plant file by ``plant_sha256``, not by its path; the
    controller options it leaves at the controller's default left out, so that registering a controller
    with options of its own changes no job's id)."""
    keyed = {k: v for k, v in settings.items() if (k != "plant" or settings.get("plant_sha256") is None)
             and not (v is None and k not in _SETTING_KEYS)}
    text = json.dumps(keyed, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def firmware_options(settings: dict[str, Any]) -> dict[str, Any]:
    """The controller options a job's settings give (those set, where its controller has them)."""
    from tuning.study import options_for

    options = {k: settings[k] for k in OPTION_KEYS if settings.get(k) is not None}
    return options_for(settings["controller"], options)


#: One firmware build of a campaign: (controller, arith, options, the arm file or None for the 2-DOF arm).
Variant = tuple[str, str, tuple[tuple[str, Any], ...], str | None]


def _arm_file(job: Job) -> str | None:
    """The N-joint arm file a job runs on (None: the 2-DOF arm, whose board and task are built in)."""
    return None if job.plant is None else job.plant.get("arm_file")


def variants(jobs: Sequence[Job]) -> list[Variant]:
    """The distinct firmware builds of ``jobs`` (:data:`Variant`), in order of appearance."""
    seen: dict[Variant, None] = {}
    for j in jobs:
        seen[(j.settings["controller"], j.settings["arith"],
              tuple(sorted(firmware_options(j.settings).items())), _arm_file(j))] = None
    return list(seen)


def _variant_plant(arm_file: str | None) -> Any:
    """The plant a variant is warmed on: the arm file's arm, or None (the 2-DOF default)."""
    from plant.armfile import load_arm

    return None if arm_file is None else load_arm(arm_file)


def check_variants(jobs: Sequence[Job], label: str) -> None:
    """Build every firmware variant once: a controller or option the registry refuses fails now, named."""
    from tuning.tune import firmware_for

    seen = set()
    for j in jobs:
        s = j.settings
        key = (s["controller"], s["arith"], tuple(s[k] for k in OPTION_KEYS), _arm_file(j))
        if key in seen:
            continue
        seen.add(key)
        on = "" if key[-1] is None else f" on {key[-1]}"
        try:
            firmware_for(s["controller"], s["arith"], _variant_plant(key[-1]), firmware_options(s))
        except ValueError as exc:
            raise ValueError(f"{label}: controller {s['controller']!r} ({s['arith']}){on}: {exc}") from None


# ---- numba warm-up, in this process and on every worker --------------------------------------------------


def _loop_kernels(fw: Any, plant: Any = None) -> tuple[Any, ...]:
    from hil.loop import loop_kernels

    return loop_kernels(fw, plant)


def warm(variant_list: Sequence[Variant]) -> dict[str, Any]:
    """Run every firmware variant's loops once (10 ms, single and batched), so their kernels are ready.

    Returns
    -------
    dict
        ``seconds`` taken, ``loaded`` (kernel signatures read from numba's on-disk cache) and ``compiled``
        (signatures compiled here: 0 once the cache holds them), summed over the loop kernels.
    """
    from hil.loop import simulate, simulate_batch
    from tuning.tune import firmware_for

    t0 = time.perf_counter()
    loaded = compiled = 0
    for controller, arith, options, arm_file in variant_list:
        plant = _variant_plant(arm_file)
        fw = firmware_for(controller, arith, plant, dict(options))
        simulate_batch(fw, fw.default_gains[None, :], plant, seconds=0.01)
        simulate(fw, plant_params=plant, seconds=0.01)
        for kernel in _loop_kernels(fw, plant):
            loaded += sum(kernel.stats.cache_hits.values())
            compiled += sum(kernel.stats.cache_misses.values())
    return {"seconds": time.perf_counter() - t0, "loaded": loaded, "compiled": compiled}


_WARM: dict[str, Any] = {}  # this worker's warm-up figures (set by WarmWorkers.setup)


class WarmWorkers(WorkerPlugin):
    """dask worker plugin: :func:`warm` the campaign's firmware variants once per worker, as it starts.

    Registered with ``Client.register_plugin``; a worker that joins later (e.g. restarted by its nanny after
    a crash) is warmed when it joins.
    """

    name = "dsptwin-warm"

    def __init__(self, variant_list: Sequence[Variant]) -> None:
        self.variant_list = list(variant_list)

    async def setup(self, worker: Any) -> None:
        """Warm in a thread (the worker keeps answering the scheduler meanwhile)."""
        _WARM.update(await asyncio.to_thread(warm, self.variant_list))


# ---- one job ---------------------------------------------------------------------------------------------


def job_plant(job: Job) -> Any:
    """The plant a job is tuned and evaluated on: its file's (or the study's), payload, perturbed draw."""
    from plant.perturb import draw_plants
    from plant.robot import PlantParams
    from tuning.tune import plant_from_settings, with_payload

    s = job.settings
    if _arm_file(job) is not None:
        digest = hashlib.sha256(Path(job.plant["arm_file"]).read_bytes()).hexdigest()
        if digest != job.plant["arm_sha256"]:
            raise ValueError(f"plant = {job.plant['arm_file']}: the arm file changed since the campaign "
                             "started (its SHA-256 differs); restore it or start a new campaign")
        return with_payload(plant_from_settings(job.plant), s["payload_kg"])
    base = PlantParams.default() if job.plant is None else PlantParams.from_dict(job.plant)
    if s["perturb"]:
        base = draw_plants(base, s["perturb"], np.random.default_rng(s["perturb_seed"]))[-1]
    return with_payload(base, s["payload_kg"])


def run_job(job: Job) -> dict[str, Any]:
    """Tune one job and run its best gains once on its plant: the job's results-table row.

    Returns
    -------
    dict
        ``job_id``, every setting, :data:`METRIC_COLUMNS`, ``stop_reason`` of the evaluation run, the tune's
        ``tune_stop_reason`` / ``tune_iterations`` / ``evaluations`` / ``screened_out`` / ``simulated``,
        ``gains_json`` and one ``gain_<name>`` per gain, and ``host``, ``worker_pid``, ``wall_s``, ``warm_s``,
        ``warm_compiled``, ``job_new_kernels``, ``finished`` (UTC).
    """
    from hil.loop import simulate
    from tuning import report
    from tuning.tune import firmware_for, tune

    t0 = time.perf_counter()
    s = job.settings
    plant = job_plant(job)
    robust = {"payloads": s["payloads"], "aggregate": s["aggregate"], "perturb": s["perturb_train"],
              "perturb_seed": s["perturb_train_seed"]}
    fw = firmware_for(s["controller"], s["arith"], plant, firmware_options(s))
    kernels = _loop_kernels(fw, plant)
    before = sum(len(k.overloads) for k in kernels)
    tr = tune(s["controller"], s["arith"], s["optimizer"], s["particles"], s["iterations"], s["seed"],
              s["payload_kg"], s["seconds"], s["screen"], cost=s["cost"], plant_params=plant,
              firmware_options=firmware_options(s), **robust)
    r = tr.result
    trace = simulate(tr.fw, r.best_x, plant, s["seconds"])
    m = report.trace_metrics(trace, plant)
    done = trace.stop_reason == "completed"
    gains = dict(zip(tr.fw.gain_names, map(float, r.best_x), strict=True))
    err = [*m.max_abs_err_deg, math.nan]  # a 1-joint arm has no joint 2
    values = (float(r.best_cost), float(tr.start_cost), m.mrse_deg, m.mae_deg, m.rmse_ee_mm, err[0], err[1],
              float(np.mean(m.chattering_v)))
    row = {"job_id": job.id, **_row_settings(s)}
    row.update({k: (float(v) if done or k in ("best_cost", "start_cost") else math.nan)
                for k, v in zip(METRIC_COLUMNS, values, strict=True)})
    # Joints beyond the second (an N-joint arm file): their own columns, null in the 2-DOF rows.
    row.update({f"max_abs_err_j{j + 1}_deg": float(e) if done else math.nan
                for j, e in enumerate(m.max_abs_err_deg) if j >= 2})
    row.update({
        "stop_reason": trace.stop_reason, "tune_stop_reason": r.stop_reason,
        "tune_iterations": int(r.n_iterations),
        "evaluations": int(r.n_evaluations), "screened_out": tr.cost_stats["screened_out"],
        "simulated": tr.cost_stats["simulated"], "gains_json": json.dumps(gains),
        **{f"gain_{n}": v for n, v in gains.items()},
        "host": socket.gethostname(), "worker_pid": os.getpid(), "wall_s": time.perf_counter() - t0,
        "warm_s": _WARM.get("seconds", math.nan), "warm_compiled": _WARM.get("compiled", -1),
        "job_new_kernels": sum(len(k.overloads) for k in kernels) - before,
        "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
    })  # fmt: skip
    return row


def _row_settings(s: dict[str, Any]) -> dict[str, Any]:
    """A job's settings as table cells (a payload list as comma-separated text, "" when none)."""
    out = dict(s)
    out["payloads"] = "" if s["payloads"] is None else ",".join(repr(m) for m in s["payloads"])
    return out


# ---- the results table -----------------------------------------------------------------------------------


def read_table(folder: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a campaign folder's results table ([] when none was written yet).

    Raises
    ------
    ValueError
        Naming the file when it cannot be read as a results table.
    """
    return ResultsTable.read(Path(folder)).rows()


def _ordered(columns: Sequence[str]) -> list[str]:
    """Column order of the table: every controller's ``gain_*`` columns right after ``gains_json``."""
    gains = [c for c in columns if c.startswith("gain_")]
    rest = [c for c in columns if c not in gains]
    at = rest.index("gains_json") + 1 if "gains_json" in rest else len(rest)
    return [*rest[:at], *gains, *rest[at:]]


class ResultsTable:
    """The results table of a campaign folder, appended one row at a time and rewritten atomically.

    The rows are kept as one Arrow table (columns: the union of the rows' keys; a column a row lacks is
    null there), so an append costs one C++ concatenation and one Parquet write of the whole table
    (tens of milliseconds at 10,000 rows), never a Python pass over every cell.
    """

    def __init__(self, folder: Path, rows: Sequence[dict[str, Any]] = ()) -> None:
        import pyarrow as pa

        self.folder = folder
        self._table = None
        if rows:
            columns = dict.fromkeys(k for r in rows for k in r)
            self._table = pa.table({c: pa.array([r.get(c) for r in rows]) for c in columns})

    @classmethod
    def read(cls, folder: Path) -> ResultsTable:
        """The folder's table as written (empty when none was written yet); ValueError when unreadable."""
        import pyarrow.parquet as pq

        out = cls(folder)
        path = folder / TABLE_FILE
        if path.is_file():
            try:
                out._table = pq.read_table(path)
            except (OSError, ValueError) as exc:  # pyarrow's errors derive from these
                raise ValueError(f"{path}: unreadable results table ({exc})") from None
            if "job_id" not in out._table.column_names:
                raise ValueError(f"{path}: not a campaign results table (no job_id column)")
        return out

    def __len__(self) -> int:
        return 0 if self._table is None else self._table.num_rows

    def job_ids(self) -> set[str]:
        """The ids of the jobs in the table."""
        return set() if self._table is None else set(self._table.column("job_id").to_pylist())

    def rows(self) -> list[dict[str, Any]]:
        """Every row as a dict."""
        return [] if self._table is None else self._table.to_pylist()

    def append(self, *rows: dict[str, Any]) -> Path:
        """Add ``rows`` and rewrite the table file atomically; returns its path."""
        import pyarrow as pa

        new = ResultsTable(self.folder, rows)._table
        table = new if self._table is None else pa.concat_tables([self._table, new],
                                                                 promote_options="default")
        self._table = table.combine_chunks()
        return self.write()

    def write(self) -> Path:
        """Write the table file atomically (:func:`safeio.atomic_write` of the Parquet bytes)."""
        import pyarrow.parquet as pq

        table = self._table.select(_ordered(self._table.column_names))
        buf = io.BytesIO()
        pq.write_table(table, buf)
        return atomic_write(self.folder / TABLE_FILE, buf.getvalue())


def write_table(folder: Path, rows: Sequence[dict[str, Any]]) -> Path:
    """Write ``rows`` as the folder's whole results table, atomically."""
    return ResultsTable(folder, rows).write()


# ---- the result folder -----------------------------------------------------------------------------------


def mark(folder: Path, written: Sequence[str]) -> None:
    """Write (or extend) the folder's marker: kind ``campaign``, listing every file dsptwin wrote there."""
    old = read_marker(folder)
    files = sorted({*(old["files"] if old else ()), *written})
    created = old["created"] if old else _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    atomic_write(folder / MARKER, json.dumps({"kind": KIND, "version": MARKER_VERSION, "created": created,
                                              "files": files}, indent=1) + "\n")


def check_new_folder(target: str | os.PathLike[str]) -> Path:
    """The ``--out`` folder of a new campaign: new or empty; anything else refused, nothing deleted.

    Raises
    ------
    OutDirError
        Naming the folder: an earlier campaign (continue it with ``--resume``), another result, a file, or
        a folder holding other files.
    """
    shown = os.fspath(target)
    path = Path(target).expanduser().resolve()
    if not path.exists():
        return path
    if not path.is_dir():
        raise OutDirError(f"--out {shown}: is a file, not a folder; choose a new folder (nothing was "
                          "written)")
    marker = read_marker(path)
    if marker is not None and marker["kind"] == KIND:
        raise OutDirError(f"--out {shown}: holds a campaign already; continue it with: dsptwin campaign "
                          f"--resume {shown} (or choose a new folder)")
    if marker is not None:
        raise OutDirError(f"--out {shown}: holds a dsptwin {marker['kind']} result, not a campaign; choose a "
                          "new folder (nothing was written)")
    names = sorted(p.name for p in path.iterdir())
    if names:
        raise OutDirError(f"--out {shown}: exists and is not empty (it holds {', '.join(names[:3])}"
                          f"{' ...' if len(names) > 3 else ''}); choose a new or empty folder (nothing was "
                          "written)")
    return path


def open_campaign(folder: str | os.PathLike[str]) -> tuple[Path, CampaignSpec]:
    """The folder of an earlier campaign (``--resume``) and its saved campaign file.

    Raises
    ------
    ValueError
        Naming the folder when it is missing, not a campaign folder, or its campaign file is invalid.
    """
    shown = os.fspath(folder)
    path = Path(folder).expanduser().resolve()
    if not path.is_dir():
        raise ValueError(f"--resume {shown}: no such folder; give the --out folder of a campaign")
    marker = read_marker(path)
    if marker is None or marker["kind"] != KIND:
        what = "no dsptwin result marker" if marker is None else f"a dsptwin {marker['kind']} result"
        raise ValueError(f"--resume {shown}: is not a campaign folder ({what})")
    if not (path / SPEC_FILE).is_file():
        raise ValueError(f"--resume {shown}: its {SPEC_FILE} is missing; start the campaign again with --out")
    return path, CampaignSpec.from_file(path / SPEC_FILE)


# ---- running ---------------------------------------------------------------------------------------------


class CampaignInterrupted(KeyboardInterrupt):
    """A campaign stopped by Ctrl-C / SIGTERM; the table holds every job that finished.

    Attributes
    ----------
    result : CampaignResult
        What was done (``interrupted`` True).
    """

    def __init__(self, result: CampaignResult) -> None:
        super().__init__(f"interrupted after {result.done} of {result.total} jobs")
        self.result = result


@dataclass
class CampaignResult:
    """Outcome of :func:`run_campaign`.

    Attributes
    ----------
    folder : Path
        The result folder.
    total : int
        Jobs in the grid.
    skipped : int
        Jobs found finished in the table (``--resume``) and not run again.
    ran : int
        Jobs finished by this run.
    failed : list of dict
        ``{"job_id", "label", "error"}`` of jobs that raised on every attempt (not in the table).
    wall_s : float
        Wall time of this run (s), cluster start included.
    workers : int
        Workers the cluster had at start.
    dashboard : str or None
        The dask dashboard's address.
    interrupted : bool
        Stopped by Ctrl-C / SIGTERM.
    """

    folder: Path
    total: int
    skipped: int = 0
    ran: int = 0
    failed: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0
    workers: int = 0
    dashboard: str | None = None
    interrupted: bool = False

    @property
    def done(self) -> int:
        """Jobs in the table now."""
        return self.skipped + self.ran

    def summary(self) -> dict[str, Any]:
        """The JSON summary (``summary.json`` and ``--json``)."""
        return {"folder": str(self.folder), "jobs": self.total, "done": self.done, "skipped": self.skipped,
                "ran": self.ran, "failed": self.failed, "interrupted": self.interrupted,
                "wall_s": self.wall_s, "workers": self.workers, "dashboard": self.dashboard,
                "table": str(self.folder / TABLE_FILE)}


def local_cluster_size(n_workers: int | None = None) -> tuple[int, int]:
    """(workers, numba threads per worker) of the default cluster: one worker per core unless given."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = cores if n_workers is None else n_workers
    return workers, max(1, cores // workers)


@contextlib.contextmanager
def cluster_client(scheduler: str | None = None, n_workers: int | None = None) -> Iterator[Any]:
    """A dask Client: on ``scheduler`` (an address), or on a LocalCluster on 127.0.0.1 closed on exit.

    The local cluster has ``n_workers`` (default: one per core) single-threaded worker processes, each with
    cores / workers numba threads; its dashboard listens on 127.0.0.1 only. On exit ``os.environ`` is as it
    was on entry (:func:`environment_kept`: the nannies' thread counts, and whatever the block changed).
    """
    import logging

    try:
        from distributed import Client, LocalCluster
    except ModuleNotFoundError:
        raise ValueError("campaigns run on dask.distributed, which is not installed: "
                         "pip install -e '.[dist]'") from None

    if scheduler is not None:
        with Client(scheduler, timeout="20s") as client:
            yield client
        return
    workers, threads = local_cluster_size(n_workers)
    env = {"NUMBA_NUM_THREADS": str(threads)}
    with environment_kept(), LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address="127.0.0.1:0", worker_dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR, env=env) as cluster, Client(cluster) as client:
        yield client


@contextlib.contextmanager
def environment_kept() -> Iterator[None]:
    """Give ``os.environ`` back as it was on entry: every variable the block set, changed or removed.

    Why: a dask ``LocalCluster``'s nannies set ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS`` and
    ``OPENBLAS_NUM_THREADS`` to 1 (and ``MALLOC_TRIM_THRESHOLD_``, ``PYTHONHASHSEED``: dask's
    ``distributed.nanny.pre-spawn-environ``) in the environment of the process that starts them, for the
    workers they spawn, and leave them there: every process started later from it (a two-process HIL run,
    a benchmark's child) would inherit one-thread BLAS pools it did not ask for. Inside the block they
    stay set (a nanny that restarts a worker sets them again), and so a process started there inherits
    them. What the block itself changed in the environment is undone too.

    Yields
    ------
    None
    """
    before = dict(os.environ)
    try:
        yield
    finally:
        for key in set(os.environ) - set(before):
            del os.environ[key]
        for key, value in before.items():
            if os.environ.get(key) != value:
                os.environ[key] = value


def dashboard_line(client: Any) -> str:
    """The dashboard's address, saying when bokeh (which serves its pages) is missing."""
    import importlib.util

    link = client.dashboard_link
    if importlib.util.find_spec("bokeh") is None:
        return f"{link} (its pages need bokeh, not installed: pip install 'bokeh>=3.1')"
    return link


@contextlib.contextmanager
def _ctrl_c_flag() -> Iterator[threading.Event]:
    """An event that Ctrl-C (SIGINT) or SIGTERM sets inside the block, where each still does what its
    handler did (Python's raises KeyboardInterrupt, so does the CLI's for SIGTERM).

    The event outlives a KeyboardInterrupt that other code swallowed: Python only prints one raised while a
    ``__del__`` or a callback runs (dask's futures have both), so a loop that checks the event still stops.
    Only handlers written in Python are wrapped, and only in the main thread (signals are handled there);
    an ignored or default-action signal is left as it is.
    """
    event = threading.Event()
    wrapped: dict[int, Callable] = {}
    try:  # a signal between two installs still restores the first
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handler = signal.getsignal(sig)
                if callable(handler):
                    def on_signal(signum: int, frame: object, handler: Callable = handler) -> None:
                        event.set()
                        handler(signum, frame)

                    wrapped[sig] = handler
                    signal.signal(sig, on_signal)
        yield event
    finally:
        for sig, handler in wrapped.items():
            signal.signal(sig, handler)


def _eta(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60} min {seconds % 60:02d} s" if seconds >= 60 else f"{seconds} s"


def run_campaign(spec: CampaignSpec, folder: str | os.PathLike[str], *, resume: bool = False,
                 scheduler: str | None = None, n_workers: int | None = None,
                 progress: Callable[[str], None] | None = None) -> CampaignResult:
    """Run a campaign's jobs on dask, appending each finished job's row to the results table.

    Parameters
    ----------
    spec : CampaignSpec
        The campaign (its file is saved in the folder, replacing an earlier one on resume).
    folder : path-like
        The result folder: new or empty (``resume`` False), or an earlier campaign's (``resume`` True: the
        jobs in its table are skipped).
    resume : bool
        Continue the campaign in ``folder``.
    scheduler : str, optional
        Address of a running dask scheduler (``tcp://host:8786``); default a LocalCluster.
    n_workers : int, optional
        Workers of the LocalCluster (default one per core).
    progress : callable, optional
        Called with one line of text: the dashboard at start, then per finished job (done / total, ETA).

    Returns
    -------
    CampaignResult

    Raises
    ------
    CampaignInterrupted
        On Ctrl-C (KeyboardInterrupt), after saving the table and the summary.
    ValueError, OutDirError
        A bad folder or campaign, before any job runs.
    """
    from distributed import as_completed

    say = progress or (lambda _line: None)
    t0 = time.perf_counter()
    label = os.fspath(spec.path) if spec.path is not None else "campaign"
    if resume:
        path = Path(folder).expanduser().resolve()
        open_campaign(path)
    else:
        path = check_new_folder(folder)
    jobs = spec.jobs()
    check_variants(jobs, label)
    table = ResultsTable.read(path) if resume else ResultsTable(path)
    finished = table.job_ids()
    todo = [j for j in jobs if j.id not in finished]
    result = CampaignResult(folder=path, total=len(jobs), skipped=len(jobs) - len(todo))
    path.mkdir(parents=True, exist_ok=True)
    atomic_write(path / SPEC_FILE, spec.saved_text())
    mark(path, [SPEC_FILE])
    if result.skipped:
        say(f"campaign: {result.skipped} of {len(jobs)} jobs already in {TABLE_FILE}, skipped")
    if todo:
        kinds = variants(todo)
        w = warm(kinds)  # fills the on-disk cache once, before any worker loads it
        say(f"campaign: kernels ready in this process in {w['seconds']:.1f} s ({w['compiled']} compiled, "
            f"{w['loaded']} loaded from the cache)")
    try:
        if todo:
            with cluster_client(scheduler, n_workers) as client, _ctrl_c_flag() as ctrl_c:
                result.workers = len(client.scheduler_info(n_workers=-1)["workers"])
                result.dashboard = client.dashboard_link
                say(f"campaign: {len(todo)} jobs on {result.workers} workers; dashboard "
                    f"{dashboard_line(client)}")
                client.register_plugin(WarmWorkers(kinds), name=WarmWorkers.name)
                futures = {client.submit(run_job, j, key=f"dsptwin-job-{j.id}", retries=spec.retries,
                                         pure=False): j for j in todo}
                started = time.perf_counter()
                for fut in as_completed(futures):
                    job = futures[fut]
                    try:
                        row = fut.result()
                    except Exception as exc:  # the job raised on every attempt: reported, not in the table
                        result.failed.append({"job_id": job.id, "label": job.label(),
                                              "error": f"{type(exc).__name__}: {exc}"})
                        say(f"campaign: job {job.id} ({job.label()}) failed: {type(exc).__name__}: {exc}")
                    else:
                        table.append(row)
                        if result.ran == 0:
                            mark(path, [TABLE_FILE])
                        result.ran += 1
                        left = len(todo) - result.ran - len(result.failed)
                        rate = result.ran / (time.perf_counter() - started)
                        say(f"campaign: {result.done}/{result.total} jobs done, ETA {_eta(left / rate)}; "
                            f"{job.label()}: MRSE {row['mrse_deg']:.4g} deg")
                    if ctrl_c.is_set():  # a Ctrl-C whose KeyboardInterrupt was swallowed on the way
                        raise KeyboardInterrupt
    except KeyboardInterrupt:
        result.interrupted = True
        raise CampaignInterrupted(_finish(result, t0)) from None
    return _finish(result, t0)


def _finish(result: CampaignResult, t0: float) -> CampaignResult:
    result.wall_s = time.perf_counter() - t0
    atomic_write(result.folder / SUMMARY_FILE, json.dumps(result.summary(), indent=2) + "\n")
    mark(result.folder, [SUMMARY_FILE])
    return result
