"""Gain tuning: the whole-task cost on the batched direct loop, the search, and the result files.

The cost of a gain set is the MRSE (eq. 28a, degrees, the default), the MAE (eq. 28b) or their equal-weight
sum (``cost = "mrse" | "mae" | "mrse+mae"``) of the study's 28 s task, simulated by the same
firmware ISR and plant step that the HIL loop runs, for the whole population at once
(:func:`hil.loop.simulate_batch`). Gain sets whose linearised discrete closed loop is unstable are rejected
before simulation with :data:`UNSTABLE_COST` (see :mod:`tuning.screening`).

Interrupted runs. A :class:`KeyboardInterrupt` during :func:`tune` (Ctrl-C; the CLI turns SIGTERM into one)
ends the search at its last completed iteration and raises :class:`TuneInterrupted` (itself a
KeyboardInterrupt, so a caller that does not handle it stops as before), carrying the :class:`TuneResult`
so far: ``interrupted`` is True and ``state`` holds everything needed to continue, the settings, the start
cost, the cost counters and the optimiser's checkpoint (see :mod:`tuning.optimizer`).
:func:`write_tune_outputs` writes that result like a finished one, marked ``"interrupted": true`` in
``summary.json``, plus the state as :data:`STATE_FILE`. :func:`resume_tune` continues it: every setting
comes from the saved state, a setting given again must equal the saved one (a differing one is refused,
naming it), and the result is the one the uninterrupted run gives, bit for bit.

Robust tuning. ``tune(..., payloads=(0, 0.1, 0.2, 0.3), aggregate="mean" | "max", perturb=N)`` tunes one
gain set for several *scenarios* at once: every payload on every plant (the nominal one, or with
``perturb = N`` the ``N`` plants drawn by :func:`plant.perturb.draw_plants` from ``perturb_seed``). Each
population is simulated once per scenario, as one batch over the population
(:func:`hil.loop.simulate_batch` takes one plant per call), and the cost of a gain set is the mean or the
maximum of its scenario costs; a gain set is screened out when it is linearised-unstable on any scenario.
One scenario is the plain tune: the same bits as before. The robust settings are part of the saved state
(only when used, so older state files still resume).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as _dt
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware.registry import Firmware, make_firmware
from hil.files import read_marker
from hil.loop import COST_UNITS, PENALTY_COST, EarlyStop, cost_kind, simulate, simulate_batch
from hil.system import load_system
from plant.armfile import ArmModel, load_arm
from plant.perturb import draw_plants
from plant.robot import PlantParams
from tuning import report, screening
from tuning.gainsfile import save_gains
from tuning.optimizer import (
    ALL_METHODS,
    STOP_INTERRUPTED,
    Bounds,
    Interrupted,
    OptimizeResult,
    Progress,
    minimize,
)

#: Cost of a gain set rejected by the stability screen: worse than any simulated run.
UNSTABLE_COST = 3.0 * PENALTY_COST

#: The resumable state of an interrupted tune, inside its result folder (JSON, floats written exactly).
STATE_FILE = "state.json"

#: Format version of :data:`STATE_FILE`.
STATE_VERSION = 1

# Options that only spread the evaluations (the result does not depend on them): not part of the settings.
_SPREAD_OPTIONS = ("executor", "map", "n_chunks", "workers")

#: How the scenario costs of a robust tune combine into one cost per gain set.
AGGREGATES: dict[str, Callable[..., np.ndarray]] = {"mean": np.mean, "max": np.max}

#: The :func:`tune` keywords of robust tuning, saved among the settings when any differs from its default.
ROBUST_SETTINGS = {"payloads": None, "aggregate": "mean", "perturb": 0, "perturb_seed": 0}

#: Most scenarios (payloads x plants) one robust tune evaluates per gain set.
MAX_SCENARIOS = 1000


def with_payload(plant_params: PlantParams | ArmModel, payload_kg: float) -> PlantParams | ArmModel:
    """``plant_params`` (the 2-DOF plant or an N-joint arm) with ``payload_kg`` at the tip (validated by
    the plant's dataclasses)."""
    if isinstance(plant_params, ArmModel):
        if not (math.isfinite(payload_kg) and 0.0 <= payload_kg <= 100.0):
            raise ValueError(f"payload_kg = {payload_kg!r} is outside the allowed range [0, 100]")
        return dataclasses.replace(plant_params, payload=float(payload_kg))
    return plant_params.replace(arm=dataclasses.replace(plant_params.arm, payload=float(payload_kg)))


def payload_of(plant_params: PlantParams | ArmModel) -> float:
    """The tip payload [kg] of the 2-DOF plant or of an N-joint arm."""
    return plant_params.payload if isinstance(plant_params, ArmModel) else plant_params.arm.payload


def plant_settings(plant_params: PlantParams | ArmModel) -> dict[str, Any]:
    """What a saved tune records of its plant: the 2-DOF plant's parameters, or an N-joint arm's file, the
    SHA-256 of its contents and the payload (:func:`plant_from_settings` reads it back)."""
    if isinstance(plant_params, ArmModel):
        if not plant_params.source:
            raise ValueError(f"arm {plant_params.name!r} was not read from an arm file: tune needs its file "
                             "(the firmware's task and board are in its [firmware] table)")
        import hashlib

        path = os.path.abspath(plant_params.source)
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()  # a resume on an edited file is refused
        return {"arm_file": path, "arm_sha256": digest, "payload": plant_params.payload}
    return plant_params.to_dict()


def plant_from_settings(saved: dict[str, Any]) -> PlantParams | ArmModel:
    """The plant of :func:`plant_settings`."""
    if "arm_file" in saved:
        return with_payload(load_arm(saved["arm_file"]), saved["payload"])
    return PlantParams.from_dict(saved)


def search_bounds(fw: Firmware,
                  gain_bounds: dict[str, tuple[float, float]] | None) -> tuple[np.ndarray, np.ndarray]:
    """The firmware's gain bounds, narrowed per gain name (every joint) by ``gain_bounds``.

    Raises
    ------
    ValueError
        For an unknown gain name or bounds outside the controller's range or with lo > hi.
    """
    lo, hi = (b.copy() for b in fw.gain_bounds)
    for name, (b_lo, b_hi) in (gain_bounds or {}).items():
        g = fw.spec.gain_stem(name)
        if g is None:
            names = [x.name for x in (*fw.spec.gains, *fw.spec.blocks)]
            raise ValueError(f"gain_bounds: {name!r} is not a gain of {fw.controller} ({names})")
        if not (g.lo <= b_lo <= b_hi <= g.hi):
            raise ValueError(f"gain_bounds: {name} = [{b_lo}, {b_hi}] must lie within the controller's "
                             f"[{g.lo}, {g.hi}] {g.unit} with lo <= hi")
        for i in fw.spec.indices_of(name):  # every joint's entry, or every entry of a gain block
            lo[i], hi[i] = b_lo, b_hi
    return lo, hi


def _bounds_setting(gain_bounds: dict[str, tuple[float, float]] | None) -> dict[str, Any]:
    return {"gain_bounds": {k: list(v) for k, v in gain_bounds.items()}} if gain_bounds else {}


def firmware_for(controller: str, arith: str, plant_params: PlantParams | ArmModel | None,
                 options: dict[str, Any] | None = None,
                 task_params: dict[str, Any] | None = None) -> Firmware:
    """The firmware image for the plant: the study's board and task for the 2-DOF plant, the arm file's
    ``[firmware]`` task and board (:mod:`hil.system`) for an N-joint arm, with ``task_params`` in place of
    the arm file's task parameters when given (:func:`hil.system.load_system`)."""
    if isinstance(plant_params, ArmModel):
        return load_system(plant_params.source, task_params).firmware(controller, arith, **(options or {}))
    if task_params:
        raise ValueError("task_params: the study's 2-DOF plant runs its built-in task (no parameters)")
    return make_firmware(controller, arith, **(options or {}))


def scenarios_of(plant_params: PlantParams, payloads: Sequence[float] | None = None, perturb: int = 0,
                 perturb_seed: int = 0) -> tuple[list[dict[str, Any]], tuple[PlantParams, ...]]:
    """The scenarios of a (robust) tune: every payload on every plant, plant-major.

    Parameters
    ----------
    plant_params : PlantParams
        The nominal plant; its payload is the only one when ``payloads`` is None.
    payloads : sequence of float, optional
        Tip payloads (kg), each in [0, 1].
    perturb : int
        0: the nominal plant only; N > 0: the N plants :func:`plant.perturb.draw_plants` draws from
        ``numpy.random.default_rng(perturb_seed)`` (the nominal plant is not among them).
    perturb_seed : int
        Seed of the draws.

    Returns
    -------
    labels : list of dict
        ``{"payload_kg", "plant"}`` per scenario (``plant``: ``"nominal"`` or the draw's index from 0).
    plants : tuple of PlantParams
        The scenario plants, in the same order.

    Raises
    ------
    ValueError
        Naming ``payloads``, ``perturb`` or ``perturb_seed`` outside its range, or more than
        :data:`MAX_SCENARIOS` scenarios.
    """
    masses = [plant_params.arm.payload] if payloads is None else list(payloads)
    if not masses or not all(isinstance(m, int | float | np.floating) and not isinstance(m, bool)
                             and math.isfinite(m) and 0.0 <= m <= 1.0 for m in masses):
        raise ValueError(f"payloads = {_short(masses)}: must be a non-empty list of kg, each in [0, 1]")
    perturb = check_int_range("perturb", perturb, 0, MAX_SCENARIOS)
    perturb_seed = check_int_range("perturb_seed", perturb_seed, 0, 2**63 - 1)
    if len(masses) * max(perturb, 1) > MAX_SCENARIOS:
        raise ValueError(f"payloads x perturb = {len(masses)} x {max(perturb, 1)} scenarios: at most "
                         f"{MAX_SCENARIOS}")
    if perturb:
        bases = [(i, p) for i, p in enumerate(draw_plants(plant_params, perturb,
                                                          np.random.default_rng(perturb_seed)))]
    else:
        bases = [("nominal", plant_params)]
    labels = [{"payload_kg": float(m), "plant": i} for i, _ in bases for m in masses]
    plants = tuple(with_payload(p, m) for _, p in bases for m in masses)
    return labels, plants


@dataclass
class LoopCost:
    """Population cost ``X (n, n_gains) -> cost (n,)`` over the batched direct loop.

    Attributes
    ----------
    fw : Firmware
        The firmware whose gains are tuned.
    plant_params : PlantParams
        The plant (payload included); the only scenario unless ``scenarios`` is given.
    seconds : float
        Simulated time per evaluation (s).
    screen : bool
        Reject linearised-unstable gain sets before simulating them.
    early_stop : EarlyStop
        When a simulated run stops early with a penalty cost.
    cost : {"mrse", "mae", "mrse+mae"}
        The cost of a run (degrees, measured joint angles).
    counts : tuple of int
        (gain sets evaluated, rejected by the stability screen, simulated) so far; a resumed run starts from
        the saved ones.
    log : list of tuple
        ``counts`` at the start and after each call (:meth:`counts_at` reads the counts at an iteration).
    scenarios : tuple of PlantParams
        The plants of a robust tune (:func:`scenarios_of`); empty: ``(plant_params,)``.
    aggregate : {"mean", "max"}
        How the scenario costs of a gain set combine (:data:`AGGREGATES`).
    """

    fw: Firmware
    plant_params: PlantParams
    seconds: float = 28.0
    screen: bool = True
    early_stop: EarlyStop = field(default_factory=EarlyStop)
    cost: str = "mrse"
    counts: tuple[int, int, int] = (0, 0, 0)  # one assignment per call: never left half-updated
    log: list[tuple[int, int, int]] = field(default_factory=list)
    scenarios: tuple[PlantParams, ...] = ()
    aggregate: str = "mean"

    def __post_init__(self) -> None:
        self.log = [self.counts]
        if self.aggregate not in AGGREGATES:
            raise ValueError(f"aggregate = {self.aggregate!r} is not one of {list(AGGREGATES)}")
        if not self.scenarios:
            self.scenarios = (self.plant_params,)

    @property
    def n_screened(self) -> int:
        """Gain sets rejected by the stability screen so far."""
        return self.counts[1]

    @property
    def n_simulated(self) -> int:
        """Gain sets simulated so far."""
        return self.counts[2]

    def counts_at(self, evaluated: int) -> tuple[int, int, int]:
        """``counts`` when ``evaluated`` gain sets had been evaluated (the last call ending at or before)."""
        return next((c for c in reversed(self.log) if c[0] <= evaluated), self.log[0])

    def scenario_costs(self, X: np.ndarray) -> np.ndarray:
        """The cost of every gain set (rows of ``X``) on every scenario, shape (n_scenarios, n).

        Each scenario is one batched run of the whole population; nothing is screened or counted.
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        return np.stack([simulate_batch(self.fw, X, p, self.seconds, self.early_stop, self.cost).costs
                         for p in self.scenarios])

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        costs = np.full(X.shape[0], UNSTABLE_COST)
        ok = np.ones(X.shape[0], bool)
        if self.screen:
            ok = np.array([all(screening.is_stable(self.fw, row, p) for p in self.scenarios) for row in X],
                          dtype=bool)
        if ok.any():
            costs[ok] = AGGREGATES[self.aggregate](self.scenario_costs(X[ok]), axis=0)
        n, screened, simulated = self.counts
        self.counts = (n + X.shape[0], screened + int((~ok).sum()), simulated + int(ok.sum()))
        self.log.append(self.counts)
        return costs


@dataclass
class TuneResult:
    """Outcome of :func:`tune`: the optimiser result plus what produced it.

    ``state`` is set only for an interrupted run (``result.stop_reason == "interrupted"``): what
    :func:`resume_tune` continues from. ``resumed_at`` is the iteration a resumed run continued after.
    ``scenarios`` (labels) and ``scenario_plants`` are those of a robust tune (:func:`scenarios_of`), empty
    for a plain one; ``robust`` holds its settings (``payloads``, ``aggregate``, ``perturb``,
    ``perturb_seed``) or is empty.
    """

    fw: Firmware
    plant_params: PlantParams
    result: OptimizeResult
    start_gains: np.ndarray
    start_cost: float
    seconds: float
    cost_stats: dict[str, int]
    date: str
    cost: str = "mrse"
    state: dict[str, Any] | None = None
    resumed_at: int | None = None
    scenarios: list[dict[str, Any]] = field(default_factory=list)
    scenario_plants: tuple[PlantParams, ...] = ()
    robust: dict[str, Any] = field(default_factory=dict)

    @property
    def interrupted(self) -> bool:
        """True when the search was interrupted before it stopped by itself."""
        return self.result.stop_reason == STOP_INTERRUPTED


class TuneInterrupted(KeyboardInterrupt):
    """:func:`tune` ended by a KeyboardInterrupt after at least one iteration.

    Attributes
    ----------
    result : TuneResult
        The best so far, ``interrupted`` and with the ``state`` to resume from.
    """

    def __init__(self, result: TuneResult) -> None:
        r = result.result
        super().__init__(f"interrupted after iteration {r.n_iterations} of {r.options.get('max_iter')}")
        self.result = result


@dataclass(frozen=True)
class TuneState:
    """The saved state of an interrupted tune (:data:`STATE_FILE` of its result folder).

    Attributes
    ----------
    path : Path
        The result folder, as given.
    settings : dict
        Every setting of the run (see :func:`tune`), as plain JSON values.
    start_cost : float
        The cost of the starting gains.
    counts : tuple of int
        :attr:`LoopCost.counts` at the saved iteration.
    optimizer : dict
        The optimiser's checkpoint (``resume=`` of :func:`tuning.optimizer.minimize`).
    """

    path: Path
    settings: dict[str, Any]
    start_cost: float
    counts: tuple[int, int, int]
    optimizer: dict[str, Any]

    @property
    def iteration(self) -> int:
        """The last completed iteration of the interrupted run."""
        return len(self.optimizer["tracker"]["history_best_cost"])

    def check(self, settings: dict[str, Any]) -> None:
        """Refuse ``settings`` (a run's, as :func:`tune` records them) that differ from the saved ones.

        Raises
        ------
        ValueError
            Naming the first differing setting, its value and the saved one.
        """
        for name in [*settings, *(k for k in self.settings if k not in settings)]:
            diff = _difference(name, _plain(settings.get(name)), self.settings.get(name))
            if diff is not None:
                raise ValueError(f"--resume {self.path}: {diff}; leave it out to use the saved value")

    def check_given(self, name: str, value: Any) -> None:
        """Refuse one setting given again (a :func:`tune` keyword) that differs from the saved one.

        ``firmware_options`` may name only some options; ``plant_params`` is compared as a whole; any other
        name not among the settings is an optimiser option, looked up among the saved ones (the options that
        only spread the evaluations, ``executor`` ... ``workers``, may differ).

        Raises
        ------
        ValueError
            Naming the setting, its value and the saved one.
        """
        s = self.settings
        if name in _SPREAD_OPTIONS:
            return
        if name == "firmware_options":
            pairs = [(f"firmware_options.{k}", v, s["firmware_options"].get(k, "(not set)"))
                     for k, v in value.items()]
        elif name == "plant_params":
            pairs = [("plant", plant_settings(value), s["plant"])]
        elif name in s:
            pairs = [(name, value, s[name])]
        else:
            pairs = [(name, value, s["optimizer_options"].get(name, "(not set)"))]
        for label, v, saved in pairs:
            diff = _difference(label, _plain(v), saved)
            if diff is not None:
                raise ValueError(f"--resume {self.path}: {diff}; leave it out to use the saved value")

    def tune_kwargs(self) -> dict[str, Any]:
        """The :func:`tune` keywords of the saved run."""
        s = self.settings
        kwargs = {k: s[k] for k in ("controller", "arith", "optimizer", "particles", "iterations", "seed",
                                    "payload_kg", "seconds", "screen", "cost", "firmware_options")}
        kwargs["start_gains"] = np.array(s["start_gains"], dtype=np.float64)
        kwargs["plant_params"] = plant_from_settings(s["plant"])
        kwargs.update({k: s[k] for k in ROBUST_SETTINGS if k in s})
        if "gain_bounds" in s:
            kwargs["gain_bounds"] = {k: tuple(v) for k, v in s["gain_bounds"].items()}
        if "task_params" in s:
            kwargs["task_params"] = dict(s["task_params"])
        if "early_stop" in s:
            kwargs["early_stop"] = EarlyStop(**s["early_stop"])
        kwargs.update(s["optimizer_options"])
        return kwargs


def _plain(obj: Any) -> Any:
    """``obj`` as plain JSON values (numpy arrays and scalars converted; non-finite floats kept)."""
    return report.json_ready(obj, keep_nonfinite=True)


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _difference(name: str, value: Any, saved: Any) -> str | None:
    """The first difference between a setting and its saved value, as text naming it, or None."""
    if isinstance(value, dict) and isinstance(saved, dict):
        for key in [*value, *(k for k in saved if k not in value)]:
            diff = _difference(f"{name}.{key}", value.get(key, "(not set)"), saved.get(key, "(not set)"))
            if diff is not None:
                return diff
        return None
    same = type(value) is type(saved) if isinstance(value, bool) or isinstance(saved, bool) else True
    if same and value == saved:  # 2 and 2.0 are the same number of seconds; True is not 1
        return None
    return f"{name} = {_short(value)} differs from the saved run's {_short(saved)}"


def check_int_range(name: str, value: int, lo: int, hi: int) -> int:
    """Validate an integer option in ``[lo, hi]`` with a message naming it."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or not lo <= value <= hi:
        raise ValueError(f"{name} = {value!r}: must be an integer in [{lo}, {hi}]")
    return int(value)


def tune(controller: str = "pid", arith: str = "fixed", optimizer: str = "pso", particles: int = 30,
         iterations: int = 100, seed: int = 1, payload_kg: float = 0.0, seconds: float = 28.0,
         screen: bool = True, callback: Callable[[Progress], Any] | None = None,
         start_gains: np.ndarray | None = None, cost: str = "mrse", plant_params: PlantParams | None = None,
         firmware_options: dict[str, Any] | None = None, resume: TuneState | None = None,
         payloads: Sequence[float] | None = None, aggregate: str = "mean", perturb: int = 0,
         perturb_seed: int = 0, gain_bounds: dict[str, tuple[float, float]] | None = None,
         task_params: dict[str, Any] | None = None, early_stop: EarlyStop | None = None,
         **optimizer_options: Any) -> TuneResult:
    """Tune the gains of one controller on the study's task.

    Parameters
    ----------
    controller : {"pid", "flic", "smc"}
    arith : {"fixed", "float"}
    optimizer : {"pso", "de", "ga", "sso", "gwo", "cmaes", "halving"}
        ``"halving"``: PSO over successively longer horizons ending on ``seconds``
        (:func:`tuning.halving.halving`); ``cost_stats`` then counts the full-horizon evaluations only.
    particles : int
        Population size (2..1000).
    iterations : int
        Iteration (generation) budget (1..100000).
    seed : int
        Seed of the optimiser's ``numpy.random.Generator``.
    payload_kg : float
        Tip payload of the plant (0 to 0.3 kg in the study).
    seconds : float
        Simulated time per evaluation (s).
    screen : bool
        Reject linearised-unstable gain sets before simulating them.
    callback : callable, optional
        Called with a :class:`tuning.optimizer.Progress` after each iteration (the CLI's progress bar).
    start_gains : array_like, optional
        Starting gains (SI, order ``gain_names``), one member of the initial population; default the
        firmware's built-in gains.
    cost : {"mrse", "mae", "mrse+mae"}
        The tuning cost (study eq. 28a, 28b, or their equal-weight sum), degrees.
    plant_params : PlantParams or ArmModel, optional
        The plant to tune on; default the study's plant with ``payload_kg`` at the tip. An N-joint arm
        (read from its arm file) is tuned with the task and board of its ``[firmware]`` table
        (:mod:`hil.system`), without the stability screen (it linearises the 2-DOF plant) and without
        robust settings (not supported yet).
    firmware_options : dict, optional
        Controller options passed to :func:`firmware.registry.make_firmware` (e.g. ``phi``, ``feedforward``).
    resume : TuneState, optional
        Continue this interrupted run (:func:`load_state`); every setting must equal the saved one.
        :func:`resume_tune` fills them in from the state.
    payloads : sequence of float, optional
        Robust tuning: tune one gain set for all these tip payloads (kg, each in [0, 1]) at once; the
        plant's own payload (``payload_kg``) is then not used.
    aggregate : {"mean", "max"}
        How the scenario costs of a gain set combine (robust tuning).
    perturb : int
        Robust tuning over perturbed plants: 0 (the nominal plant) or the number of plants drawn by
        :func:`plant.perturb.draw_plants` (0..1000); every payload is run on every drawn plant.
    perturb_seed : int
        Seed of the perturbation draws.
    gain_bounds : dict, optional
        ``{gain name: (lo, hi)}``: narrower search bounds for that gain of every joint (e.g. a reference's
        ``kp = (0, 250)``), each within the controller's own range.
    task_params : dict, optional
        The arm file's task with these parameters instead of its own (an N-joint arm: a study running
        another contour on the same arm, :func:`hil.system.load_system`).
    early_stop : EarlyStop, optional
        When an evaluation stops with the penalty cost (default :class:`hil.loop.EarlyStop` ()).
    **optimizer_options
        Passed to the optimiser.

    Returns
    -------
    TuneResult

    Raises
    ------
    TuneInterrupted
        On a KeyboardInterrupt after the first iteration, carrying the result so far (resumable).
    ValueError
        A setting outside its range, or (with ``resume``) differing from the saved run's, named.
    """
    if optimizer not in ALL_METHODS:
        raise ValueError(f"optimizer = {optimizer!r} is not one of {list(ALL_METHODS)}")
    particles = check_int_range("particles", particles, 2, 1000)
    iterations = check_int_range("iterations", iterations, 1, 100_000)
    cost_kind(cost)  # a bad name fails before any work
    if aggregate not in AGGREGATES:
        raise ValueError(f"aggregate = {aggregate!r} is not one of {list(AGGREGATES)}")
    if plant_params is None:
        plant_params = PlantParams.default(payload_kg=payload_kg)
    fw = firmware_for(controller, arith, plant_params, firmware_options, task_params)
    robust = _robust_settings(None if payloads is None else [float(m) for m in payloads], aggregate, perturb,
                             perturb_seed)
    if isinstance(plant_params, ArmModel):
        if robust:
            raise ValueError(f"robust tuning (payloads, perturb) on the {plant_params.n_joints}-joint arm "
                             f"{plant_params.name!r} is not supported yet: tune one payload at a time")
        screen = False  # the stability screen linearises the 2-DOF plant model (tuning/screening.py)
    labels, plants = scenarios_of(plant_params, payloads, perturb, perturb_seed) if robust else ([], ())
    lo, hi = search_bounds(fw, gain_bounds)
    bounds = Bounds(lo, hi, names=list(fw.gain_names))
    start = fw.default_gains.copy() if start_gains is None else np.asarray(start_gains, dtype=np.float64)
    bounds.check_points(start[None, :], "start_gains")
    settings = _plain({
        "controller": fw.controller, "arith": fw.arith, "optimizer": optimizer, "particles": particles,
        "iterations": iterations, "seed": seed, "payload_kg": payload_of(plant_params), "seconds": seconds,
        "screen": bool(screen), "cost": cost, "firmware_options": fw.options, "start_gains": start,
        "plant": plant_settings(plant_params),
        "optimizer_options": {k: v for k, v in optimizer_options.items() if k not in _SPREAD_OPTIONS},
    } | robust | _bounds_setting(gain_bounds) | _task_setting(task_params, early_stop))  # fmt: skip
    if resume is None:
        loop_cost = LoopCost(fw, plant_params, seconds, screen, cost=cost, scenarios=plants,
                             aggregate=aggregate, early_stop=early_stop or EarlyStop())
        start_cost = float(loop_cost(start[None, :])[0])
    else:
        resume.check(settings)
        loop_cost = LoopCost(fw, plant_params, seconds, screen, cost=cost, counts=resume.counts,
                             scenarios=plants, aggregate=aggregate, early_stop=early_stop or EarlyStop())
        start_cost = resume.start_cost
    size_key = "n_particles" if optimizer == "pso" else "population"
    # The starting gains are one member of the initial population: the result is never worse than them.
    options = {size_key: particles, "max_iter": iterations, "seed": seed, "callback": callback,
               "init_positions": start[None, :]}
    options.update(optimizer_options)
    if resume is not None:
        options["resume"] = resume.optimizer

    def outcome(result: OptimizeResult, counts: tuple[int, int, int],
                state: dict[str, Any] | None = None) -> TuneResult:
        return TuneResult(fw=fw, plant_params=plant_params, result=result, start_gains=start,
                          start_cost=start_cost, seconds=seconds,
                          cost_stats={"screened_out": counts[1], "simulated": counts[2]},
                          date=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"), cost=cost,
                          state=state, resumed_at=None if resume is None else resume.iteration,
                          scenarios=labels, scenario_plants=plants, robust=_plain(robust))

    try:
        result = minimize(optimizer, loop_cost, bounds, **options)
    except Interrupted as exc:
        r = exc.result
        counts = loop_cost.counts_at(1 + r.n_evaluations)  # the starting gains were one evaluation
        state = {"format": STATE_VERSION, "settings": settings, "start_cost": start_cost,
                 "counts": list(counts), "optimizer": r.state}
        raise TuneInterrupted(outcome(r, counts, state)) from None
    return outcome(result, loop_cost.counts)


def _task_setting(task_params: dict[str, Any] | None, early_stop: EarlyStop | None) -> dict[str, Any]:
    """The saved settings of a tune's own task parameters and early stop (named only when given, so that
    earlier saved tunes still resume)."""
    out: dict[str, Any] = {}
    if task_params:
        out["task_params"] = _plain(dict(task_params))
    if early_stop is not None and early_stop != EarlyStop():
        out["early_stop"] = dataclasses.asdict(early_stop)
    return out


def load_state(out_dir: str | os.PathLike[str]) -> TuneState:
    """The saved state of the interrupted tune in ``out_dir`` (``--resume``).

    Raises
    ------
    ValueError
        Naming the folder when it is missing, is not a dsptwin tune result, holds a complete one (nothing to
        resume), or its state file is unreadable.
    """
    folder = Path(out_dir)
    shown = os.fspath(out_dir)
    if not folder.is_dir():
        raise ValueError(f"--resume {shown}: no such folder; give the --out folder of an interrupted tune")
    marker = read_marker(folder, f"--resume {shown}")
    if marker is not None and marker["kind"] != "tune":
        raise ValueError(f"--resume {shown}: holds a dsptwin {marker['kind']} result, not a tune one")
    path = folder / STATE_FILE
    if not path.is_file():
        summary = folder / "summary.json"
        if summary.is_file():
            try:
                prov = json.loads(summary.read_text(encoding="utf-8")).get("provenance", {})
            except (OSError, ValueError, AttributeError):
                prov = {}
            raise ValueError(f"--resume {shown}: is a complete tune result (stop: {prov.get('stop_reason')} "
                             f"after {prov.get('iterations')} iterations), nothing to resume; start a new "
                             "run with --out")
        raise ValueError(f"--resume {shown}: is not the result folder of an interrupted tune (no "
                         f"{STATE_FILE})")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("format") != STATE_VERSION:
            raise ValueError(f"format {data.get('format')!r}, this version reads {STATE_VERSION}")
        counts = tuple(int(v) for v in data["counts"])
        state = TuneState(path=Path(shown), settings=_robust_normalised(data["settings"]),
                          start_cost=float(data["start_cost"]),
                          counts=(counts[0], counts[1], counts[2]), optimizer=data["optimizer"])
        state.iteration  # noqa: B018 - the checkpoint has its history
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
        raise ValueError(f"--resume {shown}: {STATE_FILE} is unreadable ({exc}); start a new run with "
                         "--out") from None
    return state


def _robust_settings(payloads: list[float] | None, aggregate: str, perturb: int,
                    perturb_seed: int) -> dict[str, Any]:
    """The robust settings a tune records: {} when all are defaults (a plain tune), and the seed of the
    perturbed draws 0 when there are none (it draws nothing)."""
    robust = {"payloads": payloads, "aggregate": aggregate, "perturb": perturb,
              "perturb_seed": perturb_seed if perturb else 0}
    return robust if any(robust[k] != v for k, v in ROBUST_SETTINGS.items()) else {}


def _robust_normalised(settings: dict[str, Any]) -> dict[str, Any]:
    """Saved settings as :func:`tune` records them now (:func:`_robust_settings`), so that a state written
    before its rules still resumes."""
    if not all(k in settings for k in ROBUST_SETTINGS):
        return settings
    rest = {k: v for k, v in settings.items() if k not in ROBUST_SETTINGS}
    return rest | _robust_settings(*(settings[k] for k in ROBUST_SETTINGS))


def resume_tune(out_dir: str | os.PathLike[str], *, callback: Callable[[Progress], Any] | None = None,
                **given: Any) -> TuneResult:
    """Continue the interrupted tune saved in ``out_dir``; the result equals the uninterrupted run's.

    Parameters
    ----------
    out_dir : path-like
        The result folder of the interrupted run (:func:`write_tune_outputs` of a :class:`TuneInterrupted`).
    callback : callable, optional
        As in :func:`tune`; called once more for the saved iteration, then after each new one.
    **given
        :func:`tune` settings given again (e.g. ``iterations=100``): each must equal the saved one.

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError
        From :func:`load_state`, or naming a given setting that differs from the saved one.
    TuneInterrupted
        When interrupted again (resumable again).
    """
    state = load_state(out_dir)
    for name, value in given.items():
        state.check_given(name, value)
    kwargs = state.tune_kwargs()
    kwargs.update({k: v for k, v in given.items() if k in _SPREAD_OPTIONS})
    return tune(**kwargs, callback=callback, resume=state)


def write_history_csv(path: Path, result: OptimizeResult, names: tuple[str, ...]) -> None:
    """One row per iteration: best cost, mean cost and the best gains so far."""
    h = result.history
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["iteration", "best_cost", "mean_cost", *names])
        for k in range(len(h)):
            w.writerow([k + 1, repr(float(h.best_cost[k])), repr(float(h.mean_cost[k])),
                        *(repr(float(v)) for v in h.best_x[k])])


def plot_convergence(path: Path, result: OptimizeResult, title: str, cost: str = "mrse") -> None:
    """Best and mean cost per iteration (log scale)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    h = result.history
    it = np.arange(1, len(h) + 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(it, h.best_cost, label="best")
    mean = np.where(np.isfinite(h.mean_cost), h.mean_cost, np.nan)
    ax.semilogy(it, mean, alpha=0.6, label="population mean")
    ax.set(xlabel="iteration", ylabel=f"{cost.upper()} [deg]", title=title)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # iterations are whole numbers
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def provenance(tr: TuneResult, version: str) -> dict[str, Any]:
    """What produced the tuned gains (for gains files, headers and summaries)."""
    r = tr.result
    return {
        "controller": tr.fw.controller, "arith": tr.fw.arith, "cost": f"{tr.cost}_{COST_UNITS[tr.cost]}",
        "cost_value": float(r.best_cost), "optimizer": r.method, "seed": r.seed,
        "iterations": int(r.n_iterations), "evaluations": int(r.n_evaluations), "stop_reason": r.stop_reason,
        "payload_kg": payload_of(tr.plant_params), "seconds": tr.seconds, "date": tr.date,
        "project_version": version,
    } | ({} if tr.resumed_at is None else {"resumed_at_iteration": tr.resumed_at}) | _robust_meta(tr)


def _robust_meta(tr: TuneResult) -> dict[str, Any]:
    """The robust settings of a tune for its provenance (TOML-representable: no None), or {}."""
    if not tr.robust:
        return {}
    payloads = tr.robust["payloads"] or [payload_of(tr.plant_params)]
    return {"payloads_kg": list(payloads), "aggregate": tr.robust["aggregate"],
            "perturb_train": tr.robust["perturb"], "perturb_seed": tr.robust["perturb_seed"],
            "scenarios": len(tr.scenarios)}


def scenario_table(tr: TuneResult, gains: np.ndarray | None = None) -> list[dict[str, Any]]:
    """The cost of ``gains`` (default the best) on every scenario of a robust tune: ``{"payload_kg",
    "plant", "cost"}`` rows ([] for a plain tune), each scenario a single-plant batch of one row."""
    if not tr.scenarios:
        return []
    x = tr.result.best_x if gains is None else np.asarray(gains, dtype=np.float64)
    per = LoopCost(tr.fw, tr.plant_params, tr.seconds, cost=tr.cost,
                   scenarios=tr.scenario_plants).scenario_costs(x[None, :])[:, 0]
    return [{**label, "cost": float(c)} for label, c in zip(tr.scenarios, per, strict=True)]


def write_tune_outputs(out_dir: str | os.PathLike[str], tr: TuneResult, version: str) -> dict[str, Any]:
    """Write gains (TOML), history (CSV), convergence plot, C header and JSON summary atomically.

    An interrupted result (``tr.interrupted``) is written the same way, ``"interrupted": true`` in the
    summary, plus its resumable state (:data:`STATE_FILE`). ``out_dir`` must be new, empty or an earlier tune
    result (:func:`hil.files.atomic_dir`).

    Returns
    -------
    dict
        The JSON summary (``best_cost``, ``interrupted``, the metrics of the best gains, provenance).
    """
    from tuning.export import write_header

    fw, r = tr.fw, tr.result
    meta = provenance(tr, version)
    trace = simulate(fw, r.best_x, tr.plant_params, tr.seconds)
    with report.atomic_dir(out_dir, "tune") as tmp:
        save_gains(tmp / "gains.toml", fw.controller, fw.arith, fw.gain_names, r.best_x, meta,
                   options=fw.options)
        write_history_csv(tmp / "history.csv", r, fw.gain_names)
        plot_convergence(tmp / "convergence.png", r, f"{r.method.upper()} on {fw.controller} ({fw.arith})",
                         tr.cost)
        write_header(tmp / f"gains_{fw.controller}_{fw.arith}.h", fw, r.best_x, meta)
        if tr.state is not None:
            (tmp / STATE_FILE).write_text(json.dumps(_plain(tr.state)) + "\n", encoding="utf-8")
        summary = {
            "interrupted": tr.interrupted,
            "best_cost": float(r.best_cost),
            "start_cost": tr.start_cost,
            "improvement": tr.start_cost / r.best_cost if r.best_cost > 0 else math.inf,
            "best_gains": dict(zip(fw.gain_names, map(float, r.best_x), strict=True)),
            "provenance": meta,
            "cost_stats": tr.cost_stats,
            "metrics": report.summary(trace, tr.plant_params),
        }
        if tr.scenarios:
            summary["scenarios"] = scenario_table(tr)
        report.write_json(tmp / "summary.json", summary)
    return report.json_ready(summary)
