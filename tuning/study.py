"""The study's experiment as one run: tune each controller at no load, evaluate it at every payload.

Protocol (reference/prm2dof.md section 6, as the study ran it): each controller (PID + computed-torque
feed-forward, FLIC, SMC) is tuned by PSO on the 28 s circle task at no load, then the tuned gains are run
unchanged with 0, 100, 200 and 300 g at the tip. Every run reports, on the angles the firmware measures:
MRSE and MAE (eq. 28a, 28b, deg), the end-effector RMSE (mm), the maximum error per joint (deg) and the
chattering of the voltages (mean |u(k) - u(k-1)|, averaged over the two motors, V).

Robustness (``perturb > 0``): the evaluation is repeated on ``perturb`` plants whose uncertain parameters are
drawn within the ranges of ``arms/prm2dof.toml`` (:mod:`plant.perturb`); per payload the report gives, per
controller, the mean and spread of the MRSE and how often it ranks first.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware.registry import Firmware, controller_names
from hil.loop import CONTOUR_SAMPLE_TICKS, COST_KINDS, COST_UNITS, EarlyStop, Trace, contour_error, simulate
from hil.system import load_system
from plant.armfile import ArmModel
from plant.robot import PlantParams
from tuning import report, stepmetrics
from tuning.tune import firmware_for, payload_of, search_bounds, with_payload

#: The controllers the 2-DOF study compares (the default of :class:`StudySettings`).
STUDY_CONTROLLERS = ("pid", "flic", "smc")
#: The study's tip payloads (kg).
STUDY_PAYLOADS_KG = (0.0, 0.1, 0.2, 0.3)
#: Columns of ``results.csv`` and keys of each ``--json`` row, in order.
RESULT_COLUMNS = ("controller", "arith", "payload_kg", "mrse_deg", "mae_deg", "rmse_ee_mm",
                  "max_abs_err_j1_deg", "max_abs_err_j2_deg", "chattering_v", "case")
#: Further metrics a study file may name (``results.csv`` then has their columns too): the maximum error of
#: joints 3 to 6, and the tip's RMSE along the base axes on the true link angles and its sum (the 3-DOF PID
#: peer study's figures, in metres; z is 0 for a planar arm).
EXTRA_METRICS = (*(f"max_abs_err_j{j}_deg" for j in range(3, 7)), "rmse_x_m", "rmse_y_m", "rmse_z_m",
                 "rmse_total_m")
#: The computed-torque peer study's figures on a set-point sequence (:mod:`tuning.stepmetrics`; of the true
#: link angles, as the reference feeds back exact ones): the maximum joint error [rad], the settle time to
#: within 0.005 rad (its definition: tuning/stepmetrics.py), the commanded torque's range per joint [N m]
#: (torque-driven joints), and the tip cost J = mean(ex^2 + ey^2 + ez^2) [m^2] (the cost mse_xyz).
STEP_METRICS = (*(f"max_abs_err_j{j}_rad" for j in range(1, 7)), "settle_time_s",
                *(f"torque_{m}_j{j}_nm" for j in range(1, 7) for m in ("min", "max")), "mse_xyz_m2")
EXTRA_METRICS += STEP_METRICS
#: The position-domain peer study's figures (reference/peer-3r-position-domain.md section 7): the contour
#: error e_c of the true tip at the 100 Hz samples of the contour costs (hil.loop), as its mean |e_c| (the
#: reference's most plausible reading of "the contour error"), max |e_c| and RMS, in metres; and per joint the
#: time average of the applied (saturated) torque's magnitude over every period, N m. NaN on a task without a
#: contour, and for joints the arm does not have.
CONTOUR_METRICS = ("contour_error_m", "contour_error_max_m", "contour_error_rms_m",
                   *(f"mean_torque_j{j}_nm" for j in range(1, 7)))
EXTRA_METRICS = (*EXTRA_METRICS, *CONTOUR_METRICS)
#: The metrics of a run (the figures of ``results.csv``), what a study file's ``metrics`` may name.
METRICS = RESULT_COLUMNS[3:-1] + EXTRA_METRICS
ARITH_CHOICES = ("fixed", "float", "both")
_CASE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\Z")


@dataclass(frozen=True)
class GainSet:
    """A named gain set of a study, run as given (e.g. the gains a reference publishes).

    Attributes
    ----------
    name : str
        The case name in tables and ``metrics.csv``.
    controller : str
        A registered controller.
    gains : dict
        SI gains by the controller's gain names (every one of them).
    arith : str or None
        ``"fixed"`` or ``"float"``; None runs it in each arithmetic of the study.
    options : dict
        Controller options of this set (the study's options apply where it sets none).
    source : str
        Where the gains come from (the report says it).
    """

    name: str
    controller: str
    gains: dict[str, float]
    arith: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    source: str = ""

    def values(self, fw: Firmware) -> np.ndarray:
        """The gains in ``fw.gain_names`` order (ValueError naming a missing or unknown gain)."""
        missing = [n for n in fw.gain_names if n not in self.gains]
        unknown = [n for n in self.gains if n not in fw.gain_names]
        if missing or unknown:
            raise ValueError(f"gain set {self.name!r}: {fw.controller} has the gains {list(fw.gain_names)}; "
                             f"missing {missing}, unknown {unknown}")
        return np.array([float(self.gains[n]) for n in fw.gain_names])


@dataclass(frozen=True)
class Case:
    """One gain set the study runs at every payload: a tuned one or a named :class:`GainSet`.

    ``label`` heads its column in the tables (the controller for a tuned case), ``stem`` names its files.
    """

    name: str
    label: str
    controller: str
    arith: str
    stem: str
    gain_set: GainSet | None = field(default=None, compare=False)  # names are unique: hash by them
    optimizer: str = field(default="", compare=False)  # the tuned case's optimiser
    cost: str = field(default="", compare=False)  # the tuned case's cost, when the study tunes on several


@dataclass(frozen=True)
class StudySettings:
    """What one study run does (validated on construction).

    Attributes
    ----------
    controllers : tuple of str
        Controllers to tune and compare (default all three).
    arith : {"fixed", "float", "both"}
        Firmware arithmetic(s).
    payloads_kg : tuple of float
        Tip payloads of the evaluation, each in [0, 1] kg.
    particles, iterations : int
        PSO budget per controller (the study's default: 30 x 100).
    seed : int
        Seed of the optimiser (and, plus 1, of the perturbation draws).
    cost : {"mrse", "mae", "mrse+mae"}
        Tuning cost.
    seconds : float
        Simulated time of every run (28 s is the task; shorter only for quick checks).
    gains_dir : Path or None
        Reuse ``gains_<controller>_<arith>.toml`` files from this folder instead of tuning.
    perturb : int
        Number of perturbed plants for the robustness evaluation (0 = none), 0..1000.
    options : dict
        Controller options applied to every controller that has them (e.g. ``{"phi": 0.5}``,
        ``{"feedforward": False}``); a gains file's own options are overridden by these.
    optimizer : str
        The tuner's optimiser (:data:`tuning.optimizer.METHODS`).
    optimizers : tuple of str
        Several optimisers, each tuning every controller (a case per pair, ``<optimizer>-<controller>``);
        empty: ``(optimizer,)``.
    gain_sets : tuple of GainSet
        Named gain sets run as given, beside the tuned ones.
    evaluate_only : bool
        Run only the named gain sets: no tuning.
    title : str
        The report's title.
    metrics : tuple of str
        The metrics ``metrics.csv`` reports (of :data:`METRICS`).
    optimizer_options : dict
        Passed to the optimiser (e.g. PSO's ``schedule``, ``w``, ``c1``, ``c2``: a reference's settings); a
        key that names an optimiser holds a table of that optimiser's own options.
    gain_bounds : dict
        ``{gain name: (lo, hi)}`` search bounds of every joint's gain, within the controller's own.
    tuned_by : dict
        ``{controller: (optimizer, ...)}``: the optimisers that tune that controller (a subset of
        :attr:`tuners`); a controller not named is tuned by every one.
    tune_payload_kg : float
        The tip payload the controllers are tuned at, in [0, 1] kg (the 2-DOF study: none; a study whose
        payload is attached throughout, e.g. the computed-torque one, tunes with it).
    costs : tuple of str
        Several tuning costs, each tuning every optimiser and controller (a case per triple,
        ``<optimizer>-<cost>-<controller>``); empty: ``(cost,)``.
    task_params : dict
        The arm file's task with these parameters instead of its own (an N-joint arm:
        :func:`hil.system.load_system`), e.g. another contour on the same arm.
    max_error_rad, max_saturated_s : float
        The early stop of every run (:class:`hil.loop.EarlyStop`): a joint error beyond ``max_error_rad``
        or an output saturated for ``max_saturated_s`` stops the run (a tuning evaluation gets the penalty
        cost; a reported run has no figures).
    """

    controllers: tuple[str, ...] = STUDY_CONTROLLERS
    arith: str = "fixed"
    payloads_kg: tuple[float, ...] = STUDY_PAYLOADS_KG
    particles: int = 30
    iterations: int = 100
    seed: int = 1
    cost: str = "mrse"
    seconds: float = 28.0
    gains_dir: Path | None = None
    perturb: int = 0
    options: dict[str, Any] = field(default_factory=dict)
    optimizer: str = "pso"
    gain_sets: tuple[GainSet, ...] = ()
    evaluate_only: bool = False
    title: str = "The 2-DOF arm study, reproduced on the twin"
    metrics: tuple[str, ...] = RESULT_COLUMNS[3:-1]
    optimizer_options: dict[str, Any] = field(default_factory=dict)
    optimizers: tuple[str, ...] = ()
    gain_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    tune_payload_kg: float = 0.0
    tuned_by: dict[str, tuple[str, ...]] = field(default_factory=dict)
    costs: tuple[str, ...] = ()
    task_params: dict[str, Any] = field(default_factory=dict)
    max_error_rad: float = 0.5
    max_saturated_s: float = 2.0

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in controller_names()]
        if not self.controllers or bad:
            raise ValueError(f"controllers = {list(self.controllers)!r}: each must be one of "
                             f"{list(controller_names())}")
        if self.arith not in ARITH_CHOICES:
            raise ValueError(f"arith = {self.arith!r} is not one of {list(ARITH_CHOICES)}")
        if not self.payloads_kg or not all(math.isfinite(m) and 0.0 <= m <= 1.0 for m in self.payloads_kg):
            raise ValueError(f"payloads_kg = {list(self.payloads_kg)!r}: each must be in [0, 1] kg")
        if not (math.isfinite(self.tune_payload_kg) and 0.0 <= self.tune_payload_kg <= 1.0):
            raise ValueError(f"tune_payload_kg = {self.tune_payload_kg!r} is outside the allowed range "
                             "[0, 1] kg")
        for cost in (self.cost, *self.costs):
            if cost not in COST_KINDS:
                raise ValueError(f"cost = {cost!r} is not one of {list(COST_KINDS)}")
        if len(set(self.costs)) != len(self.costs):
            raise ValueError(f"costs = {list(self.costs)!r}: a cost appears twice")
        self.early_stop  # noqa: B018 - EarlyStop's own check of max_error_rad and max_saturated_s
        if not (isinstance(self.perturb, int) and 0 <= self.perturb <= 1000):
            raise ValueError(f"perturb = {self.perturb!r}: must be an integer in [0, 1000]")
        from firmware.registry import controller_options

        known = {o.name for c in self.controllers for o in controller_options(c)}
        for key in self.options:
            if key not in known:
                raise ValueError(f"option {key!r} applies to none of the controllers "
                                 f"{list(self.controllers)}; their options: {sorted(known)}")
        if self.gains_dir is not None and not Path(self.gains_dir).is_dir():
            raise ValueError(f"gains_dir = {str(self.gains_dir)!r} is not a folder")
        from tuning.optimizer import METHODS

        for opt in self.tuners:
            if opt not in METHODS:
                raise ValueError(f"optimizer = {opt!r} is not one of {list(METHODS)}")
        for c, opts in self.tuned_by.items():
            if c not in self.controllers or not opts or not set(opts) <= set(self.tuners):
                raise ValueError(f"tuned_by: {c} = {list(opts)}: the controller must be one of "
                                 f"{list(self.controllers)} and its optimisers some of {list(self.tuners)}")
        bad = [m for m in self.metrics if m not in METRICS]
        if bad or not self.metrics:
            raise ValueError(f"metrics = {list(self.metrics)!r}: each must be one of {list(METRICS)}")
        names = [g.name for g in self.gain_sets]
        for g in self.gain_sets:
            if not _CASE_NAME.match(g.name):
                raise ValueError(f"gain set name {g.name!r}: use letters, digits and _ . + - (names files)")
            if g.controller not in controller_names():
                raise ValueError(f"gain set {g.name!r}: controller = {g.controller!r} is not one of "
                                 f"{list(controller_names())}")
            if g.arith is not None and g.arith not in ("fixed", "float"):
                raise ValueError(f"gain set {g.name!r}: arith = {g.arith!r} is not one of ['fixed', 'float']")
            if names.count(g.name) > 1:
                raise ValueError(f"gain set name {g.name!r} appears twice")
        if self.evaluate_only and not self.gain_sets:
            raise ValueError("evaluate_only: this study has no named gain sets to run")
        cases = self.cases()
        for what, keys in (("case name", [c.name for c in cases]), ("file name", [c.stem for c in cases])):
            twice = sorted({k for k in keys if keys.count(k) > 1})
            if twice:
                raise ValueError(f"gain sets: the {what}s {twice} appear twice among the cases "
                                 f"{[c.name for c in cases]}; rename the gain set")

    def cases(self) -> list[Case]:
        """Every case the study runs, per arithmetic: the tuned controllers, then the named gain sets."""
        several = len(self.ariths) > 1
        out = []
        for arith in self.ariths:
            if not self.evaluate_only and self.costs:  # several costs: a case per optimiser, cost, controller
                out += [Case(f"{opt}-{cost}-{c}" + (f"-{arith}" if several else ""),
                             f"{opt.upper()}-{cost.upper()}-{c.upper()}", c, arith,
                             f"{opt}_{cost}_{c}_{arith}", optimizer=opt, cost=cost)
                        for opt in self.tuners for cost in self.costs for c in self.controllers
                        if opt in self.tuned_by.get(c, self.tuners)]
            elif not self.evaluate_only:
                many = len(self.tuners) > 1
                out += [Case(f"{opt}-{c}" + (f"-{arith}" if several else ""),
                             f"{opt.upper()}-{c.upper()}" if many else c.upper(), c, arith,
                             f"{opt}_{c}_{arith}" if many else f"{c}_{arith}", optimizer=opt)
                        for opt in self.tuners for c in self.controllers
                        if opt in self.tuned_by.get(c, self.tuners)]
            for g in self.gain_sets:
                if g.arith in (None, arith):
                    name = g.name + (f"-{arith}" if several and g.arith is None else "")
                    out.append(Case(name, name, g.controller, arith, name, g))
        return out

    @property
    def early_stop(self) -> EarlyStop:
        """The early stop of every run (ValueError naming a bad bound)."""
        return EarlyStop(max_error_rad=self.max_error_rad, max_saturated_s=self.max_saturated_s)

    @property
    def tuners(self) -> tuple[str, ...]:
        """The optimisers that tune: :attr:`optimizers`, else ``(optimizer,)``."""
        return self.optimizers or (self.optimizer,)

    def options_of(self, optimizer: str) -> dict[str, Any]:
        """The optimiser options for ``optimizer``: the shared ones and its own table."""
        from tuning.optimizer import METHODS

        shared = {k: v for k, v in self.optimizer_options.items() if k not in METHODS}
        return {**shared, **self.optimizer_options.get(optimizer, {})}

    @property
    def ariths(self) -> tuple[str, ...]:
        """The arithmetics to run."""
        return ("fixed", "float") if self.arith == "both" else (self.arith,)


@dataclass
class TunedGains:
    """The gains one controller/arith pair runs with, and where they came from."""

    fw: Firmware
    values: np.ndarray
    meta: dict[str, Any]


@dataclass
class StudyResult:
    """Everything a study produced (see :func:`run_study`); ``traces`` are keyed ``(case name, payload)``."""

    settings: StudySettings
    gains: dict[Case, TunedGains]
    rows: list[dict[str, Any]]
    traces: dict[tuple[str, float], Trace]
    plant: PlantParams | ArmModel
    perturb_rows: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0


def gains_file_name(controller: str, arith: str) -> str:
    """File name of one controller's gains inside a study folder (what ``gains_dir`` looks for)."""
    return f"gains_{controller}_{arith}.toml"


def contour_errors(trace: Trace, plant_params: PlantParams | ArmModel, contour: np.ndarray) -> np.ndarray:
    """The contour error e_c [m] of the true tip at the contour costs' 100 Hz samples (:mod:`hil.loop`)."""
    tip = report.end_effector(trace.q_true[::CONTOUR_SAMPLE_TICKS], report.arm_of(plant_params))
    return np.array([contour_error(contour, float(x), float(y)) for x, y in tip[:, :2]])


def result_row(trace: Trace, plant_params: PlantParams | ArmModel, case: str = "",
               contour: np.ndarray | None = None) -> dict[str, Any]:
    """One ``results.csv`` row of a run (metrics of the measured angles, the tip's per-axis RMSE of the true
    ones, the contour error when ``contour`` is given (:func:`hil.loop.contour_for`); NaN for a run stopped
    early, and for the errors of joints the arm does not have)."""
    m = report.trace_metrics(trace, plant_params)
    done = trace.stop_reason == "completed"
    value = (lambda x: float(x)) if done else (lambda x: math.nan)  # noqa: E731 - a stopped run has no figures
    arm = report.arm_of(plant_params)
    d = report.end_effector(trace.q_des, arm) - report.end_effector(trace.q_true, arm)
    axis_rmse = [float(np.sqrt(np.mean(d[:, i] ** 2))) if i < d.shape[1] else 0.0 for i in range(3)]
    n = trace.q_des.shape[1]
    step = {k: value(v) for k, v in _step_figures(trace, plant_params, d).items()}
    return {
        "controller": trace.meta["controller"], "arith": trace.meta["arith"],
        "payload_kg": float(payload_of(plant_params)),
        "mrse_deg": value(m.mrse_deg), "mae_deg": value(m.mae_deg), "rmse_ee_mm": value(m.rmse_ee_mm),
        **{f"max_abs_err_j{j + 1}_deg": value(m.max_abs_err_deg[j]) if j < n else math.nan for j in range(6)},
        "chattering_v": value(np.mean(m.chattering_v)), "case": case,
        "rmse_x_m": value(axis_rmse[0]), "rmse_y_m": value(axis_rmse[1]), "rmse_z_m": value(axis_rmse[2]),
        "rmse_total_m": value(sum(axis_rmse)), **step,
        **_contour_figures(trace, plant_params, contour, value),
    }


def _step_figures(trace: Trace, plant_params: PlantParams | ArmModel, d_tip: np.ndarray) -> dict[str, float]:
    """The :data:`STEP_METRICS` of a run (NaN for joints the arm does not have); ``d_tip`` the desired minus
    the true tip position per period."""
    n = trace.q_des.shape[1]
    if len(trace.t) < 2:
        return dict.fromkeys(STEP_METRICS, math.nan)
    err = np.abs(trace.q_des - trace.q_true).max(axis=0)
    arm = isinstance(plant_params, ArmModel)
    lo, hi = stepmetrics.torque_range(trace.volts, [arm and j.motor is None for j in
                                                    (plant_params.joints if arm else range(n))])
    pad = [math.nan] * (6 - n)
    return {
        **dict(zip((f"max_abs_err_j{j}_rad" for j in range(1, 7)), [*err, *pad], strict=True)),
        "settle_time_s": stepmetrics.settle_time(trace.q_des, trace.q_true, float(trace.t[1] - trace.t[0])),
        **dict(zip((f"torque_min_j{j}_nm" for j in range(1, 7)), [*lo, *pad], strict=True)),
        **dict(zip((f"torque_max_j{j}_nm" for j in range(1, 7)), [*hi, *pad], strict=True)),
        "mse_xyz_m2": float(np.mean(np.sum(d_tip**2, axis=1))),
    }


def _contour_figures(trace: Trace, plant_params: PlantParams | ArmModel, contour: np.ndarray | None,
                     value: Callable[[float], float]) -> dict[str, float]:
    """:data:`CONTOUR_METRICS` of a run."""
    n = trace.q_des.shape[1]
    torques = np.mean(np.abs(trace.volts), axis=0) if len(trace.t) else np.full(n, math.nan)
    out = {f"mean_torque_j{j + 1}_nm": value(torques[j]) if j < n else math.nan for j in range(6)}
    if contour is None or contour.size == 0 or not len(trace.t):
        return {"contour_error_m": math.nan, "contour_error_max_m": math.nan, "contour_error_rms_m": math.nan,
                **out}
    a = np.abs(contour_errors(trace, plant_params, contour))
    return {"contour_error_m": value(a.mean()), "contour_error_max_m": value(a.max()),
            "contour_error_rms_m": value(np.sqrt(np.mean(a * a))), **out}


def result_columns(settings: StudySettings) -> tuple[str, ...]:
    """The columns of ``results.csv``: :data:`RESULT_COLUMNS` and the further metrics the study names."""
    return RESULT_COLUMNS + tuple(m for m in settings.metrics if m in EXTRA_METRICS)


def table_rows(result: StudyResult) -> list[dict[str, Any]]:
    """The rows of ``results.csv`` (and of ``dsptwin study --json``): :func:`result_columns` of each run."""
    columns = result_columns(result.settings)
    return [{k: r[k] for k in columns} for r in result.rows]


def options_for(controller: str, options: dict[str, Any]) -> dict[str, Any]:
    """The subset of ``options`` that ``controller`` has."""
    from firmware.registry import controller_options

    names = {o.name for o in controller_options(controller)}
    return {k: v for k, v in options.items() if k in names}


def _obtain_gains(s: StudySettings, case: Case, plant: PlantParams | ArmModel,
                  progress: Callable[[str], None]) -> TunedGains:
    from tuning.gainsfile import load_firmware_gains

    controller, arith = case.controller, case.arith
    overrides = options_for(controller, s.options)
    if case.gain_set is not None:
        g = case.gain_set
        fw = firmware_for(controller, arith, plant, {**overrides, **g.options}, s.task_params or None)
        values = g.values(fw)
        fw.encode_gains(values)  # a gain outside its range is named here, before any run
        progress(f"{case.name}: gains as given ({g.source or 'the study file'})")
        return TunedGains(fw, values, {"source": g.source or "study file", "gain_set": g.name})
    if s.gains_dir is not None:
        path = Path(s.gains_dir) / _gains_file(case)  # gains_file_name(controller, arith) with one optimiser
        if not path.is_file():
            raise ValueError(f"gains_dir: {path} is missing (expected one file per controller and arith)")
        from tuning.gainsfile import read_gains

        system = load_system(plant.source, s.task_params or None) if isinstance(plant, ArmModel) else None
        fw, values = load_firmware_gains(path, controller, arith, overrides, system)
        progress(f"{controller}/{arith}: gains from {path}")
        return TunedGains(fw, values, {**read_gains(path).meta, "source": str(path)})
    from importlib.metadata import version

    from tuning.tune import provenance, tune

    t0 = time.perf_counter()
    cost = case.cost or s.cost
    tr = tune(controller, arith, case.optimizer, s.particles, s.iterations, s.seed, 0.0, s.seconds,
              cost=cost,
              firmware_options=overrides, plant_params=with_payload(plant, s.tune_payload_kg),
              gain_bounds=_bounds_for(s, controller), task_params=s.task_params or None,
              early_stop=None if s.early_stop == EarlyStop() else s.early_stop,
              **s.options_of(case.optimizer))
    fw = tr.fw
    meta = provenance(tr, version("dsptwin"))
    meta["start_cost"] = tr.start_cost
    meta["wall_s"] = time.perf_counter() - t0
    lo, hi = search_bounds(fw, _bounds_for(s, controller))  # the box the optimiser searched
    span = np.where(hi > lo, hi - lo, 1.0)
    meta["position_in_bounds"] = [float(v) for v in (tr.result.best_x - lo) / span]
    progress(f"{case.name}: tuned, {cost} {tr.result.best_cost:.5g} {COST_UNITS[cost]} "
             f"(start {tr.start_cost:.5g}) in {meta['wall_s']:.0f} s")
    return TunedGains(fw, tr.result.best_x.copy(), meta)


def run_study(settings: StudySettings, plant: PlantParams | ArmModel | None = None,
              progress: Callable[[str], None] | None = None,
              ranges: dict[str, dict[str, Any]] | None = None) -> StudyResult:
    """Tune (or load) every controller, then evaluate each at every payload (and on perturbed plants).

    Parameters
    ----------
    settings : StudySettings
        What to run.
    plant : PlantParams or ArmModel, optional
        The nominal plant (payload ignored: each run sets its own); default the study's plant. The
        controllers are tuned on it at no load. An N-joint arm runs the task and board of its arm file's
        ``[firmware]`` table (:mod:`hil.system`).
    progress : callable, optional
        Called with one line of text per finished step.
    ranges : dict, optional
        The perturbation ranges of the plant's arm file (:func:`plant.perturb.perturbation_ranges`);
        default those of ``arms/prm2dof.toml``.

    Returns
    -------
    StudyResult
    """
    say = progress or (lambda _line: None)
    t0 = time.perf_counter()
    base = plant or PlantParams.default()
    _check_runnable(settings, base)
    gains: dict[Case, TunedGains] = {}
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, float], Trace] = {}
    for case in settings.cases():
        tg = _obtain_gains(settings, case, base, say)
        gains[case] = tg
        for m in settings.payloads_kg:
            pp = with_payload(base, m)
            trace = simulate(tg.fw, tg.values, pp, settings.seconds, settings.early_stop)
            traces[(case.name, m)] = trace
            rows.append(result_row(trace, pp, case.name, _contour_of(tg.fw)))
    perturb_rows = _perturbed(settings, base, gains, ranges, say) if settings.perturb else []
    return StudyResult(settings, gains, rows, traces, base, perturb_rows, time.perf_counter() - t0)


def _contour_of(fw: Firmware) -> np.ndarray | None:
    """The contour of ``fw``'s task (:func:`hil.loop.contour_for`), None for a task without one."""
    from hil.loop import contour_for

    try:
        return contour_for(fw, "ise")
    except ValueError:
        return None


def _bounds_for(s: StudySettings, controller: str) -> dict[str, tuple[float, float]] | None:
    """The study's search bounds of the gains ``controller`` has (None: the controller's own)."""
    from firmware.registry import get_spec

    spec = get_spec(controller)
    names = {g.name for g in (*spec.gains, *spec.blocks)}
    return {k: v for k, v in s.gain_bounds.items() if k in names} or None


def _check_runnable(s: StudySettings, base: PlantParams | ArmModel) -> None:
    """Refuse, before any case is tuned, what a case would refuse later: a firmware the arm cannot run (its
    controller, options or starting gains), search bounds outside a controller's range, the perturbed-plant
    evaluation on an N-joint arm."""
    if s.perturb and isinstance(base, ArmModel):
        raise ValueError(f"perturb = {s.perturb}: the perturbed-plant evaluation is for the 2-DOF arm only "
                         f"(not supported yet on {base.name!r}); set study.perturb = 0")
    for case in s.cases():
        own = case.gain_set.options if case.gain_set else {}
        options = {**options_for(case.controller, s.options), **own}
        try:
            fw = firmware_for(case.controller, case.arith, base, options, s.task_params or None)
            if case.gain_set is None:
                search_bounds(fw, _bounds_for(s, case.controller))
        except ValueError as exc:
            raise ValueError(f"case {case.name!r}: {exc}") from None


def _perturbed(s: StudySettings, base: PlantParams, gains: dict[Case, TunedGains],
               ranges: dict[str, dict[str, Any]] | None, say: Callable[[str], None]) -> list[dict[str, Any]]:
    """Rows ``(plant, controller, arith, payload_kg, mrse_deg, mae_deg, case)`` on ``s.perturb`` plants."""
    from plant.perturb import draw_plants

    plants = draw_plants(base, s.perturb, np.random.default_rng(s.seed + 1), ranges)
    out = []
    for i, p in enumerate(plants):
        for case, tg in gains.items():
            for m in s.payloads_kg:
                pp = with_payload(p, m)
                row = result_row(simulate(tg.fw, tg.values, pp, s.seconds), pp)
                out.append({"plant": i, "controller": case.controller, "arith": case.arith, "payload_kg": m,
                            "mrse_deg": row["mrse_deg"], "mae_deg": row["mae_deg"], "case": case.name})
        say(f"perturbed plant {i + 1}/{len(plants)} evaluated")
    return out


def perturb_summary(result: StudyResult) -> list[dict[str, Any]]:
    """Per arith, payload and controller: mean and std of MRSE over the plants, and rank-1 frequency.

    A run stopped early (NaN MRSE) ranks last on its plant and is left out of the mean and spread.
    """
    rows = result.perturb_rows
    out = []
    for arith in result.settings.ariths:
        cases = _cases_of(result, arith)
        ctrls = [c.name for c in cases]
        for m in result.settings.payloads_kg:
            table = {c: {} for c in ctrls}
            for r in rows:
                if r["arith"] == arith and r["payload_kg"] == m:
                    table[r["case"]][r["plant"]] = r["mrse_deg"]
            plants = sorted(set().union(*(t.keys() for t in table.values())))
            wins = dict.fromkeys(ctrls, 0)
            for i in plants:
                scores = {c: table[c].get(i, math.nan) for c in ctrls}
                best = min(ctrls, key=lambda c: (math.isnan(scores[c]), scores[c]))
                wins[best] += 1
            for case in cases:
                c = case.name
                v = np.array([table[c][i] for i in plants])
                ok = v[np.isfinite(v)]
                out.append({"arith": arith, "payload_kg": m, "controller": case.controller, "case": c,
                            "plants": len(plants),
                            "mrse_mean_deg": float(ok.mean()) if ok.size else math.nan,
                            "mrse_std_deg": float(ok.std()) if ok.size else math.nan,
                            "stopped_early": int(v.size - ok.size),
                            "ranked_first": wins[c], "ranked_first_fraction": wins[c] / max(len(plants), 1)})
    return out


# ---- tables ----------------------------------------------------------------------------------------------

TABLES = (("mrse_deg", "MRSE [deg]", "{:.4f}"), ("mae_deg", "MAE [deg]", "{:.4f}"),
          ("rmse_ee_mm", "end-effector RMSE [mm]", "{:.3f}"),
          ("max_abs_err_j1_deg", "max |e1| [deg]", "{:.4f}"),
          ("max_abs_err_j2_deg", "max |e2| [deg]", "{:.4f}"),
          ("chattering_v", "chattering, mean |du| [V]", "{:.4f}"))


_CONTOUR_TITLES = {"contour_error_m": "contour error, mean |e_c| [m]",
                   "contour_error_max_m": "contour error, max |e_c| [m]",
                   "contour_error_rms_m": "contour error, RMS [m]"}


def _extra_title(metric: str) -> str:
    """A table title for one of :data:`EXTRA_METRICS`."""
    if metric in STEP_METRICS:
        return _step_title(metric)
    if metric.startswith("max_abs_err_j"):
        j = metric[len("max_abs_err_j"):].split("_")[0]
        return f"max |e{j}| [deg]"
    if metric in _CONTOUR_TITLES:
        return _CONTOUR_TITLES[metric]
    if metric.startswith("mean_torque_j"):
        return f"mean |tau{metric[len('mean_torque_j'):].split('_')[0]}| [N m]"
    axis = metric[len("rmse_"):-len("_m")]
    return f"tip RMSE, {axis} [m]" if axis != "total" else "tip RMSE, x + y + z [m]"


def _step_title(metric: str) -> str:
    """A table title for one of :data:`STEP_METRICS`."""
    if metric == "settle_time_s":
        return f"settle time to {stepmetrics.SETTLE_BAND_RAD:g} rad [s]"
    if metric == "mse_xyz_m2":
        return "tip J = mean(ex^2 + ey^2 + ez^2) [m^2]"
    j = metric.split("_j")[1].split("_")[0]
    if metric.startswith("max_abs_err"):
        return f"max |e{j}| (true) [rad]"
    return f"{metric.split('_')[1]} tau{j} [N m]"


def _cases_of(result: StudyResult, arith: str) -> list[Case]:
    return [c for c in result.gains if c.arith == arith]


def tables(result: StudyResult, markdown: bool = False) -> str:
    """The results laid out like a paper's table: rows = payload, columns = case (the tuned controllers,
    then the named gain sets), one table per metric."""
    by = {(r["case"], r["payload_kg"]): r for r in result.rows}
    blocks = []
    extra = [(m, _extra_title(m), "{:.5g}") for m in result.settings.metrics if m in EXTRA_METRICS]
    for arith in result.settings.ariths:
        cases = _cases_of(result, arith)
        for key, title, fmt in (*TABLES, *extra):
            head = ["payload [g]", *[c.label for c in cases]]
            body = [[f"{1000 * m:.0f}", *[_cell(by[(c.name, m)][key], fmt) for c in cases]]
                    for m in result.settings.payloads_kg]
            blocks.append(_render(f"{title}, {arith} point" if arith == "fixed" else f"{title}, float32",
                                  head, body, markdown))
    return "\n".join(blocks)


def _cell(v: float, fmt: str) -> str:
    if v == math.inf:
        return "never"  # a settle time: a segment never settled
    return "stopped" if not math.isfinite(v) else fmt.format(v)


def _render(title: str, head: list[str], body: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines) + "\n"
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join([title, fmt.format(*head), *(fmt.format(*r) for r in body)]) + "\n"


def perturb_table(result: StudyResult, markdown: bool = False) -> str:
    """Per payload: MRSE mean +- std over the perturbed plants and rank-1 frequency, per controller."""
    summ = perturb_summary(result)
    blocks = []
    for arith in result.settings.ariths:
        cases = _cases_of(result, arith)
        head = ["payload [g]", *[f"{c.label} MRSE [deg]" for c in cases],
                *[f"{c.label} first" for c in cases]]
        body = []
        for m in result.settings.payloads_kg:
            cells = {r["case"]: r for r in summ if r["arith"] == arith and r["payload_kg"] == m}
            body.append([f"{1000 * m:.0f}",
                         *[f"{cells[c.name]['mrse_mean_deg']:.4f} +- {cells[c.name]['mrse_std_deg']:.4f}"
                           for c in cases],
                         *[f"{cells[c.name]['ranked_first']}/{cells[c.name]['plants']}" for c in cases]])
        blocks.append(_render(f"{result.settings.perturb} perturbed plants, {arith}", head, body, markdown))
    return "\n".join(blocks)


# ---- result files ----------------------------------------------------------------------------------------

def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    import csv

    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([repr(float(r[c])) if isinstance(r[c], float) else r[c] for c in columns])


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _finish(fig, legend_ax, path: Path, title: str) -> None:
    """Legend, title, layout, PNG, close: the common tail of every study figure."""
    legend_ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)


def plot_joints(path: Path, result: StudyResult, case: Case) -> None:
    """Desired vs measured joint angles (top) and joint errors (bottom) over time, every payload."""
    plt = _plt()
    n = result.traces[(case.name, result.settings.payloads_kg[0])].q_des.shape[1]
    fig, axs = plt.subplots(2, n, figsize=(5.5 * n, 6.5), sharex=True, squeeze=False)
    for i, m in enumerate(result.settings.payloads_kg):
        tr = result.traces[(case.name, m)]
        for j in range(n):
            if i == 0:
                axs[0, j].plot(tr.t, np.degrees(tr.q_des[:, j]), "k--", lw=1.2, label="desired")
            axs[0, j].plot(tr.t, np.degrees(tr.q_meas[:, j]), f"C{i}", lw=0.8,
                           label=f"measured, {1000 * m:.0f} g")
            axs[1, j].plot(tr.t, np.degrees(tr.error[:, j]), f"C{i}", lw=0.6, label=f"{1000 * m:.0f} g")
    for j in range(n):
        axs[0, j].set(ylabel=f"q{j + 1} [deg]", title=f"joint {j + 1}")
        axs[1, j].set(ylabel=f"e{j + 1} = q{j + 1},d - q{j + 1},m [deg]", xlabel="t [s]")
        for a in axs[:, j]:
            a.grid(alpha=0.3)
    axs[1, 0].legend(fontsize=7)
    _finish(fig, axs[0, 0], path, f"{case.label} ({case.arith}): joint angles and errors at every payload")


def plot_paths(path: Path, result: StudyResult, arith: str) -> None:
    """End-effector path (true tip) against the desired circle, one panel per case."""
    plt = _plt()
    cases = _cases_of(result, arith)
    fig, axs = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 4.4), squeeze=False)
    for ax, c in zip(axs[0], cases, strict=True):
        for i, m in enumerate(result.settings.payloads_kg):
            tr = result.traces[(c.name, m)]
            pp = with_payload(result.plant, m)
            arm = report.arm_of(pp)
            if i == 0:
                pd = report.end_effector(tr.q_des, arm)
                ax.plot(pd[:, 0] * 1e3, pd[:, 1] * 1e3, "k--", lw=1.2, label="desired")
            pa = report.end_effector(tr.q_true, arm)
            ax.plot(pa[:, 0] * 1e3, pa[:, 1] * 1e3, f"C{i}", lw=0.7, label=f"{1000 * m:.0f} g")
        ax.set(xlabel="x [mm]", ylabel="y [mm]", title=c.label, aspect="equal")
        ax.grid(alpha=0.3)
    _finish(fig, axs[0, 0], path, f"End-effector path ({arith}), true tip position (x-y)")


def plot_error_vs_payload(path: Path, result: StudyResult, arith: str) -> None:
    """MRSE and MAE against the payload, one line per case."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    ms = np.array(result.settings.payloads_kg) * 1000
    for k, (key, label) in enumerate((("mrse_deg", "MRSE [deg]"), ("mae_deg", "MAE [deg]"))):
        for c in _cases_of(result, arith):
            v = [r[key] for r in result.rows if r["case"] == c.name]
            axs[k].plot(ms, v, "o-", label=c.label)
        axs[k].set(xlabel="payload [g]", ylabel=label, xticks=ms)
        axs[k].grid(alpha=0.3)
    _finish(fig, axs[0], path, f"Tracking error vs payload ({arith})")


def conditions(plant: PlantParams | ArmModel, task_params: dict[str, Any] | None = None) -> list[str]:
    """The plant conditions in force, one line each (for the report)."""
    from firmware import peripherals

    if isinstance(plant, ArmModel):
        system = load_system(plant.source, task_params or None)
        io = peripherals.board_io(system.board)
        lines = [f"- arm file `{plant.source}` ({plant.name}, {plant.n_joints} joints, {plant.kind}); task "
                 f"{system.task.name}: {system.task.summary}"]
        lines += [f"- joint {j + 1}: encoder {e.lines} lines on the {e.place} shaft "
                  f"({math.degrees(io.rad_per_count[j]):.3g} deg per count), gear {jt.gear_ratio:g}:1, "
                  f"full scale {jt.full_scale:g}" for j, (e, jt) in
                  enumerate(zip(system.board.encoders, system.board.joints, strict=True))]
        return lines

    lines = [f"- encoder joint {j + 1}: {peripherals.LINES[j]} lines on the "
             f"{peripherals.ENCODER_PLACE[j]} shaft, "
             f"{peripherals.COUNTS_PER_LINK_REV[j]:,.0f} counts per link revolution "
             f"({math.degrees(peripherals.RAD_PER_COUNT[j]):.3g} deg per count)" for j in range(2)]
    for section, values in plant.to_dict().items():
        if section in ("arm", "motor1", "motor2"):
            continue
        lines.append(f"- [{section}] " + ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
                                                   for k, v in values.items()))
    lines.append("- the friction, backlash and gear-loss values are estimates (the study gives none): "
                 "see arms/prm2dof.toml for each value's source or 'our estimate'")
    return lines


def metrics_rows(result: StudyResult) -> list[dict[str, Any]]:
    """``metrics.csv`` in long format: ``case, metric, value``, one row per case and metric of
    ``settings.metrics``. With more than one payload the metric names it: ``mrse_deg@300g``."""
    several = len(result.settings.payloads_kg) > 1
    out = []
    for r in result.rows:
        at = f"@{1000 * r['payload_kg']:.0f}g" if several else ""
        out += [{"case": r["case"], "metric": f"{m}{at}", "value": r[m]} for m in result.settings.metrics]
    return out


def _gains_key(case: Case) -> str:
    """The case's key in ``summary.json``'s gains: ``controller/arith`` for a tuned one, else its name."""
    if case.gain_set is not None:
        return case.name
    tuned = f"{case.controller}/{case.arith}"
    if case.cost:
        return f"{case.optimizer}/{case.cost}/{tuned}"
    return tuned if case.stem == f"{case.controller}_{case.arith}" else f"{case.optimizer}/{tuned}"


def _gains_file(case: Case) -> str:
    if case.gain_set is None:
        return f"gains_{case.stem}.toml"  # gains_file_name(controller, arith) with one optimiser
    return f"gains_{case.name}.toml"


def write_study_outputs(out_dir: str | Path, result: StudyResult, version: str) -> dict[str, Any]:
    """Write results.csv, metrics.csv, gains files, figures, report.md (and perturb.csv) atomically; return
    the summary."""
    from tuning.gainsfile import save_gains

    s = result.settings
    summary: dict[str, Any] = {
        "rows": table_rows(result),
        "settings": {**dataclasses.asdict(s), "gains_dir": str(s.gains_dir) if s.gains_dir else None},
        "gains": {_gains_key(c): {"values": dict(zip(tg.fw.gain_names, map(float, tg.values), strict=True)),
                                  "meta": tg.meta, "case": c.name} for c, tg in result.gains.items()},
        "wall_s": result.wall_s, "project_version": version,
    }
    if result.perturb_rows:
        summary["perturb"] = perturb_summary(result)
    with report.atomic_dir(out_dir, "study") as tmp:
        _write_csv(tmp / "results.csv", result.rows, result_columns(s))
        _write_csv(tmp / "metrics.csv", metrics_rows(result), ("case", "metric", "value"))
        for c, tg in result.gains.items():
            save_gains(tmp / _gains_file(c), c.controller, c.arith, tg.fw.gain_names, tg.values,
                       {k: v for k, v in tg.meta.items() if v is not None}, options=tg.fw.options)
        figs = []
        for a in s.ariths:
            for c in _cases_of(result, a):
                figs.append(f"joints_{c.stem}.png")
                plot_joints(tmp / figs[-1], result, c)
            figs.append(f"path_{a}.png")
            plot_paths(tmp / figs[-1], result, a)
            figs.append(f"error_vs_payload_{a}.png")
            plot_error_vs_payload(tmp / figs[-1], result, a)
        if result.perturb_rows:
            _write_csv(tmp / "perturb.csv", result.perturb_rows,
                       ("plant", "controller", "arith", "payload_kg", "mrse_deg", "mae_deg", "case"))
        (tmp / "report.md").write_text(report_md(result, figs, version), encoding="utf-8")
        report.write_json(tmp / "summary.json", summary)
    return report.json_ready(summary)


def _limit_table(result: StudyResult) -> str:
    """Periods each motor spent at its driver current limit, per run (Markdown)."""
    head = ["controller", "arith", *[f"{1000 * m:.0f} g" for m in result.settings.payloads_kg]]
    body = []
    for c in result.gains:
        cells = []
        for m in result.settings.payloads_kg:
            lim = result.traces[(c.name, m)].meta.get("current_limit", {})
            cells.append(" / ".join(str(n) for n in lim.get("periods_at_limit", [])))
        body.append([c.label, c.arith, *cells])
    return _render("Periods at the driver current limit (motor 1 / motor 2 / ...)", head, body, True)


def _task_words(plant: PlantParams | ArmModel, seconds: float,
                task_params: dict[str, Any] | None = None) -> str:
    if isinstance(plant, ArmModel):
        return f"{seconds:g} s of the task {load_system(plant.source, task_params or None).task.summary}"
    return f"the {seconds:g} s circle task"


def report_md(result: StudyResult, figures: Sequence[str], version: str) -> str:
    """The one-page report: settings, conditions, tables, figures."""
    s = result.settings
    if s.evaluate_only:
        how = "the named gain sets run as given (no tuning)"
    elif s.gains_dir:
        how = f"gains read from `{s.gains_dir}`"
    else:
        costs = " / ".join(c.upper() for c in (s.costs or (s.cost,)))
        how = (f"each controller tuned by {' and by '.join(t.upper() for t in s.tuners)} ({s.particles} "
               f"particles x {s.iterations} iterations, seed {s.seed}, cost {costs}) "
               + (f"at {1000 * s.tune_payload_kg:.0f} g" if s.tune_payload_kg else "at no load"))
    if s.gain_sets and not s.evaluate_only:
        how += ", with the named gain sets run as given beside them"
    lines = [
        f"# {s.title}", "",
        f"dsptwin {version}; {how}; then run unchanged at "
        + ", ".join(f"{1000 * m:.0f} g" for m in s.payloads_kg)
        + f" on {_task_words(result.plant, s.seconds, s.task_params)} (arith: {s.arith}). "
        f"Wall time {result.wall_s:.0f} s.", "",
        "Errors are the desired joint angles minus the angles the firmware measures at its encoders "
        "(the study's definition); the end-effector RMSE is of the true tip. Chattering is the mean "
        "|u(k) - u(k-1)| of the motor voltages, averaged over both motors.", "",
        "## Conditions in force", "", *conditions(result.plant, s.task_params), "",
        "## Gains", "",
    ]
    for c, tg in result.gains.items():
        vals = ", ".join(f"{n} = {v:.5g}" for n, v in zip(tg.fw.gain_names, tg.values, strict=True))
        pos = tg.meta.get("position_in_bounds")
        where = ("; position in bounds " + ", ".join(f"{p:.2f}" for p in pos)) if pos else ""
        opts = ", ".join(f"{k} = {v}" for k, v in tg.fw.options.items())
        gs = c.gain_set
        src = f" ({c.controller}; {gs.source})" if gs is not None and gs.source else ""
        lines.append(f"- {c.label}{src} ({c.arith}): {vals}{where}; options: {opts}")
    lines += ["", "## Results", "", tables(result, markdown=True), _limit_table(result)]
    if result.perturb_rows:
        lines += ["## Robustness of the ranking", "",
                  f"The evaluation rerun on {s.perturb} plants drawn within the ranges of "
                  "arms/prm2dof.toml (friction, backlash, rotor inertia, motor constants; estimates where "
                  "the study gives none).",
                  "", perturb_table(result, markdown=True)]
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)
