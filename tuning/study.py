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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware.registry import BUILTIN_CONTROLLERS, Firmware, controller_names
from hil.loop import COST_KINDS, Trace, simulate
from plant.robot import PlantParams
from tuning import report
from tuning.tune import with_payload

#: The study's tip payloads (kg).
STUDY_PAYLOADS_KG = (0.0, 0.1, 0.2, 0.3)
#: Columns of ``results.csv`` and keys of each ``--json`` row, in order.
RESULT_COLUMNS = ("controller", "arith", "payload_kg", "mrse_deg", "mae_deg", "rmse_ee_mm",
                  "max_abs_err_j1_deg", "max_abs_err_j2_deg", "chattering_v")
ARITH_CHOICES = ("fixed", "float", "both")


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
    """

    controllers: tuple[str, ...] = BUILTIN_CONTROLLERS  # the study compares its three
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

    def __post_init__(self) -> None:
        bad = [c for c in self.controllers if c not in controller_names()]
        if not self.controllers or bad:
            raise ValueError(f"controllers = {list(self.controllers)!r}: each must be one of "
                             f"{list(controller_names())}")
        if self.arith not in ARITH_CHOICES:
            raise ValueError(f"arith = {self.arith!r} is not one of {list(ARITH_CHOICES)}")
        if not self.payloads_kg or not all(math.isfinite(m) and 0.0 <= m <= 1.0 for m in self.payloads_kg):
            raise ValueError(f"payloads_kg = {list(self.payloads_kg)!r}: each must be in [0, 1] kg")
        if self.cost not in COST_KINDS:
            raise ValueError(f"cost = {self.cost!r} is not one of {list(COST_KINDS)}")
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
    """Everything a study produced (see :func:`run_study`)."""

    settings: StudySettings
    gains: dict[tuple[str, str], TunedGains]
    rows: list[dict[str, Any]]
    traces: dict[tuple[str, str, float], Trace]
    plant: PlantParams
    perturb_rows: list[dict[str, Any]] = field(default_factory=list)
    wall_s: float = 0.0


def gains_file_name(controller: str, arith: str) -> str:
    """File name of one controller's gains inside a study folder (what ``gains_dir`` looks for)."""
    return f"gains_{controller}_{arith}.toml"


def result_row(trace: Trace, plant_params: PlantParams) -> dict[str, Any]:
    """One ``results.csv`` row of a run (metrics of the measured angles; NaN for a run stopped early)."""
    m = report.trace_metrics(trace, plant_params)
    done = trace.stop_reason == "completed"
    value = (lambda x: float(x)) if done else (lambda x: math.nan)  # noqa: E731 - a stopped run has no figures
    return {
        "controller": trace.meta["controller"], "arith": trace.meta["arith"],
        "payload_kg": float(plant_params.arm.payload),
        "mrse_deg": value(m.mrse_deg), "mae_deg": value(m.mae_deg), "rmse_ee_mm": value(m.rmse_ee_mm),
        "max_abs_err_j1_deg": value(m.max_abs_err_deg[0]), "max_abs_err_j2_deg": value(m.max_abs_err_deg[1]),
        "chattering_v": value(np.mean(m.chattering_v)),
    }


def options_for(controller: str, options: dict[str, Any]) -> dict[str, Any]:
    """The subset of ``options`` that ``controller`` has."""
    from firmware.registry import controller_options

    names = {o.name for o in controller_options(controller)}
    return {k: v for k, v in options.items() if k in names}


def _obtain_gains(s: StudySettings, controller: str, arith: str,
                  progress: Callable[[str], None]) -> TunedGains:
    from tuning.gainsfile import load_firmware_gains

    overrides = options_for(controller, s.options)
    if s.gains_dir is not None:
        path = Path(s.gains_dir) / gains_file_name(controller, arith)
        if not path.is_file():
            raise ValueError(f"gains_dir: {path} is missing (expected one file per controller and arith)")
        from tuning.gainsfile import read_gains

        fw, values = load_firmware_gains(path, controller, arith, overrides)
        progress(f"{controller}/{arith}: gains from {path}")
        return TunedGains(fw, values, {**read_gains(path).meta, "source": str(path)})
    from importlib.metadata import version

    from tuning.tune import provenance, tune

    t0 = time.perf_counter()
    tr = tune(controller, arith, "pso", s.particles, s.iterations, s.seed, 0.0, s.seconds, cost=s.cost,
              firmware_options=overrides)
    fw = tr.fw
    meta = provenance(tr, version("dsptwin"))
    meta["start_cost"] = tr.start_cost
    meta["wall_s"] = time.perf_counter() - t0
    lo, hi = fw.gain_bounds
    span = np.where(hi > lo, hi - lo, 1.0)
    meta["position_in_bounds"] = [float(v) for v in (tr.result.best_x - lo) / span]
    progress(f"{controller}/{arith}: tuned, {s.cost} {tr.result.best_cost:.5g} deg "
             f"(start {tr.start_cost:.5g}) in {meta['wall_s']:.0f} s")
    return TunedGains(fw, tr.result.best_x.copy(), meta)


def run_study(settings: StudySettings, plant: PlantParams | None = None,
              progress: Callable[[str], None] | None = None) -> StudyResult:
    """Tune (or load) every controller, then evaluate each at every payload (and on perturbed plants).

    Parameters
    ----------
    settings : StudySettings
        What to run.
    plant : PlantParams, optional
        The nominal plant (payload ignored: each run sets its own); default the study's plant.
    progress : callable, optional
        Called with one line of text per finished step.

    Returns
    -------
    StudyResult
    """
    say = progress or (lambda _line: None)
    t0 = time.perf_counter()
    base = plant or PlantParams.default()
    gains: dict[tuple[str, str], TunedGains] = {}
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, str, float], Trace] = {}
    for arith in settings.ariths:
        for controller in settings.controllers:
            tg = _obtain_gains(settings, controller, arith, say)
            gains[(controller, arith)] = tg
            for m in settings.payloads_kg:
                pp = with_payload(base, m)
                trace = simulate(tg.fw, tg.values, pp, settings.seconds)
                traces[(controller, arith, m)] = trace
                rows.append(result_row(trace, pp))
    perturb_rows = _perturbed(settings, base, gains, say) if settings.perturb else []
    return StudyResult(settings, gains, rows, traces, base, perturb_rows, time.perf_counter() - t0)


def _perturbed(s: StudySettings, base: PlantParams, gains: dict[tuple[str, str], TunedGains],
               say: Callable[[str], None]) -> list[dict[str, Any]]:
    """Rows ``(plant, controller, arith, payload_kg, mrse_deg, mae_deg)`` on ``s.perturb`` drawn plants."""
    from plant.perturb import draw_plants

    plants = draw_plants(base, s.perturb, np.random.default_rng(s.seed + 1))
    out = []
    for i, p in enumerate(plants):
        for (controller, arith), tg in gains.items():
            for m in s.payloads_kg:
                pp = with_payload(p, m)
                row = result_row(simulate(tg.fw, tg.values, pp, s.seconds), pp)
                out.append({"plant": i, "controller": controller, "arith": arith, "payload_kg": m,
                            "mrse_deg": row["mrse_deg"], "mae_deg": row["mae_deg"]})
        say(f"perturbed plant {i + 1}/{len(plants)} evaluated")
    return out


def perturb_summary(result: StudyResult) -> list[dict[str, Any]]:
    """Per arith, payload and controller: mean and std of MRSE over the plants, and rank-1 frequency.

    A run stopped early (NaN MRSE) ranks last on its plant and is left out of the mean and spread.
    """
    rows = result.perturb_rows
    out = []
    ctrls = result.settings.controllers
    for arith in result.settings.ariths:
        for m in result.settings.payloads_kg:
            table = {c: {} for c in ctrls}
            for r in rows:
                if r["arith"] == arith and r["payload_kg"] == m:
                    table[r["controller"]][r["plant"]] = r["mrse_deg"]
            plants = sorted(set().union(*(t.keys() for t in table.values())))
            wins = dict.fromkeys(ctrls, 0)
            for i in plants:
                scores = {c: table[c].get(i, math.nan) for c in ctrls}
                best = min(ctrls, key=lambda c: (math.isnan(scores[c]), scores[c]))
                wins[best] += 1
            for c in ctrls:
                v = np.array([table[c][i] for i in plants])
                ok = v[np.isfinite(v)]
                out.append({"arith": arith, "payload_kg": m, "controller": c, "plants": len(plants),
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


def tables(result: StudyResult, markdown: bool = False) -> str:
    """The results laid out like a paper's table: rows = payload, columns = controller, one per metric."""
    ctrls = result.settings.controllers
    by = {(r["controller"], r["arith"], r["payload_kg"]): r for r in result.rows}
    blocks = []
    for arith in result.settings.ariths:
        for key, title, fmt in TABLES:
            head = ["payload [g]", *[c.upper() for c in ctrls]]
            body = [[f"{1000 * m:.0f}", *[_cell(by[(c, arith, m)][key], fmt) for c in ctrls]]
                    for m in result.settings.payloads_kg]
            blocks.append(_render(f"{title}, {arith} point" if arith == "fixed" else f"{title}, float32",
                                  head, body, markdown))
    return "\n".join(blocks)


def _cell(v: float, fmt: str) -> str:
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
    ctrls = result.settings.controllers
    blocks = []
    for arith in result.settings.ariths:
        head = ["payload [g]", *[f"{c.upper()} MRSE [deg]" for c in ctrls],
                *[f"{c.upper()} first" for c in ctrls]]
        body = []
        for m in result.settings.payloads_kg:
            cells = {r["controller"]: r for r in summ if r["arith"] == arith and r["payload_kg"] == m}
            body.append([f"{1000 * m:.0f}",
                         *[f"{cells[c]['mrse_mean_deg']:.4f} +- {cells[c]['mrse_std_deg']:.4f}"
                           for c in ctrls],
                         *[f"{cells[c]['ranked_first']}/{cells[c]['plants']}" for c in ctrls]])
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


def plot_joints(path: Path, result: StudyResult, controller: str, arith: str) -> None:
    """Desired vs measured joint angles (top) and joint errors (bottom) over time, every payload."""
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for i, m in enumerate(result.settings.payloads_kg):
        tr = result.traces[(controller, arith, m)]
        for j in range(2):
            if i == 0:
                axs[0, j].plot(tr.t, np.degrees(tr.q_des[:, j]), "k--", lw=1.2, label="desired")
            axs[0, j].plot(tr.t, np.degrees(tr.q_meas[:, j]), f"C{i}", lw=0.8,
                           label=f"measured, {1000 * m:.0f} g")
            axs[1, j].plot(tr.t, np.degrees(tr.error[:, j]), f"C{i}", lw=0.6, label=f"{1000 * m:.0f} g")
    for j in range(2):
        axs[0, j].set(ylabel=f"q{j + 1} [deg]", title=f"joint {j + 1}")
        axs[1, j].set(ylabel=f"e{j + 1} = q{j + 1},d - q{j + 1},m [deg]", xlabel="t [s]")
        for a in axs[:, j]:
            a.grid(alpha=0.3)
    axs[1, 0].legend(fontsize=7)
    _finish(fig, axs[0, 0], path, f"{controller.upper()} ({arith}): joint angles and errors at every payload")


def plot_paths(path: Path, result: StudyResult, arith: str) -> None:
    """End-effector path (true tip) against the desired circle, one panel per controller."""
    plt = _plt()
    ctrls = result.settings.controllers
    fig, axs = plt.subplots(1, len(ctrls), figsize=(4.2 * len(ctrls), 4.4), squeeze=False)
    for ax, c in zip(axs[0], ctrls, strict=True):
        for i, m in enumerate(result.settings.payloads_kg):
            tr = result.traces[(c, arith, m)]
            pp = with_payload(result.plant, m)
            if i == 0:
                pd = report.end_effector(tr.q_des, pp.arm)
                ax.plot(pd[:, 0] * 1e3, pd[:, 1] * 1e3, "k--", lw=1.2, label="desired")
            pa = report.end_effector(tr.q_true, pp.arm)
            ax.plot(pa[:, 0] * 1e3, pa[:, 1] * 1e3, f"C{i}", lw=0.7, label=f"{1000 * m:.0f} g")
        ax.set(xlabel="x [mm]", ylabel="y [mm]", title=c.upper(), aspect="equal")
        ax.grid(alpha=0.3)
    _finish(fig, axs[0, 0], path, f"End-effector path ({arith}), true tip position")


def plot_error_vs_payload(path: Path, result: StudyResult, arith: str) -> None:
    """MRSE and MAE against the payload, one line per controller."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4))
    ms = np.array(result.settings.payloads_kg) * 1000
    for k, (key, label) in enumerate((("mrse_deg", "MRSE [deg]"), ("mae_deg", "MAE [deg]"))):
        for c in result.settings.controllers:
            v = [r[key] for r in result.rows if r["controller"] == c and r["arith"] == arith]
            axs[k].plot(ms, v, "o-", label=c.upper())
        axs[k].set(xlabel="payload [g]", ylabel=label, xticks=ms)
        axs[k].grid(alpha=0.3)
    _finish(fig, axs[0], path, f"Tracking error vs payload ({arith})")


def conditions(plant: PlantParams) -> list[str]:
    """The plant conditions in force, one line each (for the report)."""
    from firmware import peripherals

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


def write_study_outputs(out_dir: str | Path, result: StudyResult, version: str) -> dict[str, Any]:
    """Write results.csv, gains files, figures, report.md (and perturb.csv) atomically; return the summary."""
    from tuning.gainsfile import save_gains

    s = result.settings
    summary: dict[str, Any] = {
        "rows": [{k: r[k] for k in RESULT_COLUMNS} for r in result.rows],
        "settings": {**dataclasses.asdict(s), "gains_dir": str(s.gains_dir) if s.gains_dir else None},
        "gains": {f"{c}/{a}": {"values": dict(zip(tg.fw.gain_names, map(float, tg.values), strict=True)),
                               "meta": tg.meta} for (c, a), tg in result.gains.items()},
        "wall_s": result.wall_s, "project_version": version,
    }
    if result.perturb_rows:
        summary["perturb"] = perturb_summary(result)
    with report.atomic_dir(out_dir, "study") as tmp:
        _write_csv(tmp / "results.csv", result.rows, RESULT_COLUMNS)
        for (c, a), tg in result.gains.items():
            save_gains(tmp / gains_file_name(c, a), c, a, tg.fw.gain_names, tg.values,
                       {k: v for k, v in tg.meta.items() if v is not None}, options=tg.fw.options)
        figs = []
        for a in s.ariths:
            for c in s.controllers:
                figs.append(f"joints_{c}_{a}.png")
                plot_joints(tmp / figs[-1], result, c, a)
            figs.append(f"path_{a}.png")
            plot_paths(tmp / figs[-1], result, a)
            figs.append(f"error_vs_payload_{a}.png")
            plot_error_vs_payload(tmp / figs[-1], result, a)
        if result.perturb_rows:
            _write_csv(tmp / "perturb.csv", result.perturb_rows,
                       ("plant", "controller", "arith", "payload_kg", "mrse_deg", "mae_deg"))
        (tmp / "report.md").write_text(report_md(result, figs, version), encoding="utf-8")
        report.write_json(tmp / "summary.json", summary)
    return report.json_ready(summary)


def _limit_table(result: StudyResult) -> str:
    """Periods each motor spent at its driver current limit, per run (Markdown)."""
    head = ["controller", "arith", *[f"{1000 * m:.0f} g" for m in result.settings.payloads_kg]]
    body = []
    for (c, a), _ in result.gains.items():
        cells = []
        for m in result.settings.payloads_kg:
            lim = result.traces[(c, a, m)].meta.get("current_limit", {})
            cells.append(" / ".join(str(n) for n in lim.get("periods_at_limit", [])))
        body.append([c.upper(), a, *cells])
    return _render("Periods at the driver current limit (motor 1 / motor 2)", head, body, True)


def report_md(result: StudyResult, figures: Sequence[str], version: str) -> str:
    """The one-page report: settings, conditions, tables, figures."""
    s = result.settings
    how = (f"gains read from `{s.gains_dir}`" if s.gains_dir else
           f"each controller tuned by PSO ({s.particles} particles x {s.iterations} iterations, "
           f"seed {s.seed}, "
           f"cost {s.cost.upper()}) at no load")
    lines = [
        "# The 2-DOF arm study, reproduced on the twin", "",
        f"dsptwin {version}; {how}; then run unchanged at "
        + ", ".join(f"{1000 * m:.0f} g" for m in s.payloads_kg) + f" on the {s.seconds:g} s circle task "
        f"(arith: {s.arith}). Wall time {result.wall_s:.0f} s.", "",
        "Errors are the desired joint angles minus the angles the firmware measures at its encoders "
        "(the study's definition); the end-effector RMSE is of the true tip. Chattering is the mean "
        "|u(k) - u(k-1)| of the motor voltages, averaged over both motors.", "",
        "## Conditions in force", "", *conditions(result.plant), "",
        "## Gains", "",
    ]
    for (c, a), tg in result.gains.items():
        vals = ", ".join(f"{n} = {v:.5g}" for n, v in zip(tg.fw.gain_names, tg.values, strict=True))
        pos = tg.meta.get("position_in_bounds")
        where = ("; position in bounds " + ", ".join(f"{p:.2f}" for p in pos)) if pos else ""
        opts = ", ".join(f"{k} = {v}" for k, v in tg.fw.options.items())
        lines.append(f"- {c.upper()} ({a}): {vals}{where}; options: {opts}")
    lines += ["", "## Results", "", tables(result, markdown=True), _limit_table(result)]
    if result.perturb_rows:
        lines += ["## Robustness of the ranking", "",
                  f"The evaluation rerun on {s.perturb} plants drawn within the ranges of "
                  "arms/prm2dof.toml (friction, backlash, rotor inertia, motor constants; estimates where "
                  "the study gives none).",
                  "", perturb_table(result, markdown=True)]
    lines += ["## Figures", ""] + [f"![{f}]({f})" for f in figures] + [""]
    return "\n".join(lines)
