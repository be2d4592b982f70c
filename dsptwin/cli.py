"""``dsptwin``: one console script with subcommands over firmware, plant, hil and tuning.

Subcommands: ``simulate`` (direct loop), ``tune`` (PSO/DE/GA), ``export-header`` (gains -> C header),
``hil`` (both nodes over CAN in one process), ``hil-node`` (one node per process), ``bus-load``,
``campaign`` / ``campaign-report`` (grids of tunes on dask, :mod:`dsptwin.campaign_cli`).
Angles are printed in degrees, everything inside is SI.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsptwin import __version__
from hil.pacing import DEFAULT_OVERRUN_POLICY, OVERRUN_POLICIES, quiet_thread_pools
from tuning.optimizer import ALL_METHODS, METHODS

#: The extra of pyproject.toml that installs an optional package a command may need.
EXTRAS = {"distributed": "dist", "dask": "dist", "pyarrow": "dist", "msgpack": "can", "serial": "can"}
# hil.loop.COST_KINDS, stated again so that --help needs no numba import at start-up
COST_NAMES = ("mrse", "mae", "mrse+mae", "rmse_xyz", "mse_xyz", "ise", "iae", "msmae")
ARITHS = ("fixed", "float")
AGGREGATE_NAMES = ("mean", "max")  # tuning.tune.AGGREGATES, without importing numba at start-up


def _bounded(name: str, kind: type, lo: float, hi: float, unit: str = "") -> Any:
    """argparse type: a ``kind`` (int or float) in ``[lo, hi]``, with an error naming the option."""
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"--{name} = {text}: not {'an integer' if kind is int else 'a number'}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            span = f"[{lo}, {hi}]" if kind is int else f"[{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"--{name} = {text}: must be in {span}{unit}")
        return value
    return parse


_payload = _bounded("payload-kg", float, 0.0, 1.0, " kg (the study: 0 to 0.3)")
_particles = _bounded("particles", int, 2, 10_000)
_iterations = _bounded("iterations", int, 1, 1_000_000)
_seed = _bounded("seed", int, 0, 2**63 - 1)
_perturb = _bounded("perturb", int, 0, 100_000)
_seconds = _bounded("seconds", float, 0.001, 3600.0, " s (at least one 1 ms period)")


def _controller_options() -> dict[str, tuple[Any, list[str]]]:
    """Every option of every registered controller: ``{name: (Option, [controllers that have it])}``."""
    from firmware.registry import controller_names, get_spec

    table: dict[str, tuple[Any, list[str]]] = {}
    for c in controller_names():
        for o in get_spec(c).options:
            table.setdefault(o.name, (o, []))[1].append(c)
    return table


def _option_number(name: str) -> Any:
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--{name} = {text}: not a number") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"--{name} = {text}: must be a finite number")
        return value
    return parse


def _option_flags(p: argparse.ArgumentParser) -> None:
    """One flag per controller option (from the controllers' specs); each overrides the gains file's
    ``[options]``, and the firmware checks the value against the controller's allowed range."""
    for name, (o, owners) in _controller_options().items():
        flag = "--" + name.replace("_", "-")
        where = "/".join(owners)
        if isinstance(o.default, bool):
            p.add_argument(flag, dest=f"opt_{name}", choices=("on", "off"), default=None,
                           help=f"{where}: {o.doc} (default: the gains file's, else "
                                f"{'on' if o.default else 'off'})")
        else:
            p.add_argument(flag, dest=f"opt_{name}", metavar=name.upper(), type=_option_number(name),
                           default=None,
                           help=f"{where}: {o.doc}, allowed {o.allowed} (default: the gains file's, else "
                                f"{o.default:g})")


def _plant_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", type=Path, default=None,
                   help="the arm and its drives: an arm file (docs/arms.md; default arms/prm2dof.toml, the "
                        "study's 2-DOF arm)")


def _common(p: argparse.ArgumentParser) -> None:
    from firmware.registry import controller_names

    p.add_argument("--controller", choices=controller_names(), default=None,
                   help="controller (default: the --gains file's, else pid); a file for another one is "
                        "refused")
    p.add_argument("--arith", choices=ARITHS, default=None,
                   help="arithmetic (default: the --gains file's, else fixed: IQ); a file for another one is "
                        "refused")
    _plant_flag(p)
    p.add_argument("--payload-kg", type=_payload, default=None,
                   help="tip payload in kg (default: the plant file's, 0 for the study's arm)")
    p.add_argument("--seconds", type=_seconds, default=28.0, help="simulated time in s (default 28)")
    p.add_argument("--gains", type=Path, default=None, help="gains file (TOML); default: built-in gains")
    _option_flags(p)


def _firmware(a: argparse.Namespace, controller: str | None, arith: str | None) -> tuple[Any, np.ndarray]:
    """The firmware a command runs and its SI gains (the ``--gains`` file's, else the built-in ones).

    ``controller`` / ``arith`` None: the gains file's, else pid / fixed; given, a file for another one is
    refused. Options: the gains file's ``[options]``, overridden by ``--phi`` / ``--feedforward``; an option
    the controller does not have, or a value outside its range, is a ValueError naming it. ``--safe-state``,
    where the command has it, configures the image's safe state.
    """
    from tuning.gainsfile import load_firmware_gains

    if a.gains is None:
        controller, arith = controller or "pid", arith or "fixed"
    fw, gains = load_firmware_gains(a.gains, controller, arith, _option_values(a), _system(a))
    if getattr(a, "safe_state", None) is not None:
        fw = fw.with_safe_state(a.safe_state)
    return fw, gains


def _option_values(a: argparse.Namespace) -> dict[str, Any]:
    """The controller options given on the command line (``--phi``, ``--feedforward``, ``--fc-hz``, ...)."""
    options: dict[str, Any] = {}
    for name, (o, _) in _controller_options().items():
        value = getattr(a, f"opt_{name}", None)
        if value is not None:
            options[name] = value == "on" if isinstance(o.default, bool) else value
    return options


def _system(a: argparse.Namespace) -> Any:
    """The arm, board and task of ``--plant FILE`` (else the study's 2-DOF arm), :mod:`hil.system`."""
    from hil.system import default_system, load_system

    path = getattr(a, "plant", None)
    return default_system() if path is None else load_system(path)


def _plant_params(a: argparse.Namespace) -> Any:
    """The plant a command runs: ``--plant FILE`` (else the study's arm) with ``--payload-kg`` where given.

    The study's 2-DOF arm gives its :class:`plant.robot.PlantParams`, any other arm its
    :class:`plant.armfile.ArmModel`. Sets ``a.payload_kg`` to the payload in force, so that the summary
    states it. A bad file is a ValueError naming the file, the field, the value and the allowed range.
    """
    import dataclasses

    from tuning.tune import with_payload

    system = _system(a)
    if system.plant_params is None:
        arm = system.arm
        if a.payload_kg is not None:
            arm = dataclasses.replace(arm, payload=float(a.payload_kg))
        a.payload_kg = arm.payload
        return arm
    pp = system.plant_params
    if a.payload_kg is not None:
        pp = with_payload(pp, a.payload_kg)
    a.payload_kg = pp.arm.payload
    return pp


def _identity(fw: Any, gains: np.ndarray, payload_kg: float) -> dict[str, Any]:
    """What every run's summary says about what ran: the same keys in simulate, hil and hil-node."""
    return {"controller": fw.controller, "arith": fw.arith, "payload_kg": payload_kg,
            "gains": dict(zip(fw.gain_names, map(float, gains), strict=True)), "options": dict(fw.options),
            "safe_state": fw.safe_state, "project_version": __version__}


def _print_summary(title: str, s: dict[str, Any]) -> None:
    print(title)
    keys = ("stop_reason", "mrse_deg", "mae_deg", "max_abs_err_deg", "rmse_ee_mm", "max_ee_err_mm",
            "peak_voltage_v", "saturated_fraction", "chattering_v")
    for k in keys:
        if k in s and s[k] is not None:
            v = s[k]
            text = ", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else (
                f"{v:.4g}" if isinstance(v, float) else str(v))
            print(f"  {k:<20} {text}")
    lim = s.get("current_limit")
    if lim:
        def joint(j: int) -> str:
            limit = lim["limit_a"][j]
            if not isinstance(limit, int | float) or math.isnan(limit):
                return f"joint {j + 1}: torque-driven"
            return (f"motor {j + 1}: {lim['periods_at_limit'][j]} periods at {limit:g} A "
                    f"(peak {lim['peak_current_a'][j]:.2f} A)")

        print(f"  {'current limit':<20} " + ", ".join(joint(j) for j in range(len(lim["limit_a"]))))


def cmd_simulate(a: argparse.Namespace) -> int:
    from hil.loop import simulate
    from tuning import report

    if a.out:
        from hil.files import check_writable

        check_writable(a.out, "simulate")
    fw, gains = _firmware(a, a.controller, a.arith)
    pp = _plant_params(a)
    trace = simulate(fw, gains, pp, a.seconds)
    extra = _identity(fw, gains, a.payload_kg)
    if a.out:
        summary = report.write_run(a.out, trace, pp, extra)
    else:
        summary = report.summary(trace, pp, extra)
    if a.json:
        print(json.dumps(summary))
    else:
        _print_summary(f"simulate {fw.controller} ({fw.arith}), payload {a.payload_kg} kg, {a.seconds} s",
                       summary)
        if a.out:
            print(f"  results in {a.out}/ (trace.csv, summary.json, path.png, angles.png, errors.png, "
                  "voltages.png)")
    return 0


#: The tune settings with an option of their own; None (not given) means tune()'s default, or with --resume
#: the saved value.
TUNE_SETTINGS = ("optimizer", "particles", "iterations", "seed", "payload_kg", "seconds", "cost", "payloads",
                 "aggregate", "perturb", "perturb_seed")


def _raise_interrupt(signum: int, frame: Any) -> None:
    """SIGTERM handler of ``tune``: stop as Ctrl-C does, so the best gains so far are saved."""
    raise KeyboardInterrupt


def _tune_settings(a: argparse.Namespace) -> dict[str, Any]:
    """The :func:`tuning.tune.tune` settings the command line gives (with --resume, compared to the saved)."""
    given = {k: getattr(a, k) for k in TUNE_SETTINGS if getattr(a, k) is not None}
    if a.plant is not None:  # the file's plant, with --payload-kg where given (tune's plant_params)
        given["plant_params"] = _plant_params(a)
        given.pop("payload_kg", None)
        if getattr(a, "perturb", None):
            from plant.perturb import perturbation_ranges

            if perturbation_ranges(a.plant) != perturbation_ranges():
                raise ValueError(f"--perturb-train with --plant {a.plant}: the file states other "
                                 "perturbation ranges than arms/prm2dof.toml, and tune draws within those of "
                                 "arms/prm2dof.toml only (not supported yet)")
    if a.no_screen:
        given["screen"] = False
    if a.resume is None or a.gains is not None:
        fw, start = _firmware(a, a.controller, a.arith)
        given.update(controller=fw.controller, arith=fw.arith, firmware_options=fw.options)
        if a.gains is not None:
            given["start_gains"] = start
    else:
        given.update({k: getattr(a, k) for k in ("controller", "arith") if getattr(a, k) is not None})
        if _option_values(a):
            given["firmware_options"] = _option_values(a)
    return given


def _search(a: argparse.Namespace) -> tuple[Any, Path | None]:
    """Run (or resume) the tune; an interrupted one returns its result so far. Returns (result, --out)."""
    import signal

    on_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        from tqdm import tqdm

        from hil.files import check_writable
        from tuning.tune import TuneInterrupted, load_state, resume_tune, tune

        out = a.out if a.out is not None else a.resume
        if out is not None:
            check_writable(out, "tune")  # before the search, not after it
        given = _tune_settings(a)
        state = None if a.resume is None else load_state(a.resume)
        if state is not None:
            for name, value in given.items():
                state.check_given(name, value)  # refused now, not after the progress bar appeared
        with tqdm(total=given.get("iterations") if state is None else state.settings["iterations"],
                  initial=0 if state is None else state.iteration - 1,
                  desc="tune" if state is None else f"tune (resuming {a.resume})", unit="it",
                  disable=a.quiet, file=sys.stderr) as bar:

            def progress(p: Any) -> None:
                bar.total = p.max_iter
                bar.set_postfix(best=f"{p.best_cost:.4g}", refresh=False)
                bar.update(p.iteration - bar.n)

            try:
                tr = (tune(callback=progress, **given) if a.resume is None
                      else resume_tune(a.resume, callback=progress, **given))
            except TuneInterrupted as exc:  # stopped at its last whole iteration: written like a finished run
                tr = exc.result
    finally:
        signal.signal(signal.SIGTERM, on_term)
    return tr, out


def cmd_tune(a: argparse.Namespace) -> int:
    import signal

    from tuning.tune import write_tune_outputs

    try:
        tr, out = _search(a)
    except KeyboardInterrupt:
        print("dsptwin tune: interrupted before the first iteration completed; nothing to save",
              file=sys.stderr)
        return 130
    r = tr.result
    held = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:  # a second Ctrl-C must not lose the result while it is written
        if out is not None:
            summary = write_tune_outputs(out, tr, __version__)
        else:
            from hil.loop import simulate
            from tuning import report

            best = report.trace_metrics(simulate(tr.fw, r.best_x, tr.plant_params, tr.seconds),
                                        tr.plant_params)
            summary = {"cost": tr.cost, "interrupted": tr.interrupted, "best_cost": float(r.best_cost),
                       "start_cost": tr.start_cost,
                       "best_gains": dict(zip(tr.fw.gain_names, map(float, r.best_x), strict=True)),
                       "cost_stats": tr.cost_stats,
                       "metrics": {"mrse_deg": best.mrse_deg, "mae_deg": best.mae_deg}}
    finally:
        for sig, handler in held.items():
            signal.signal(sig, handler)
    if a.json:
        print(json.dumps(summary))
    else:
        m = summary["metrics"]
        from hil.loop import COST_UNITS

        unit = COST_UNITS[tr.cost]
        print(f"best {tr.cost.upper()} {r.best_cost:.5g} {unit} (start {tr.start_cost:.5g} {unit}), "
              f"{r.n_evaluations} evaluations, stop: {r.stop_reason}; best gains: "
              f"MRSE {m['mrse_deg']:.5g} deg, MAE {m['mae_deg']:.5g} deg")
        for n, v in zip(tr.fw.gain_names, r.best_x, strict=True):
            print(f"  {n:<6} = {v:.6g}")
        if out is not None:
            print(f"  results in {out}/ (gains.toml, history.csv, convergence.png, header, summary.json)")
    if tr.interrupted:
        where = (f"saved in {out}/; continue with: dsptwin tune --resume {out}" if out is not None
                 else "printed above, not saved (no --out), so the run cannot be resumed")
        print(f"dsptwin tune: interrupted after iteration {r.n_iterations} of {r.options.get('max_iter')}; "
              f"the best gains so far are {where}", file=sys.stderr)
        return 130
    return 0


def _payload_list(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--payloads = {text}: expected comma-separated kg, e.g. 0,0.1,0.2,0.3") from None
    if not all(math.isfinite(v) and 0.0 <= v <= 1.0 for v in values):
        raise argparse.ArgumentTypeError(f"--payloads = {text}: each must be in [0, 1] kg")
    return values


#: ``dsptwin study`` flags that override an entry of the study file: ``{dest: (table.key, to TOML value)}``.
STUDY_FLAGS: dict[str, tuple[str, Any]] = {
    "controllers": ("study.controllers", lambda v: json.dumps(v.split(","))),
    "arith": ("study.arith", json.dumps), "payloads": ("study.payloads_kg", lambda v: json.dumps(list(v))),
    "seconds": ("study.seconds", repr), "perturb": ("study.perturb", str),
    "particles": ("tune.particles", str), "iterations": ("tune.iterations", str), "seed": ("tune.seed", str),
    "cost": ("tune.cost", json.dumps), "optimizer": ("tune.optimizer", json.dumps),
}


def _study_overrides(a: argparse.Namespace) -> list[str]:
    """The ``--set`` entries a study's flags stand for (then the explicit ``--set``, which win)."""
    sets = [f"{key}={to_toml(getattr(a, dest))}" for dest, (key, to_toml) in STUDY_FLAGS.items()
            if getattr(a, dest) is not None]
    sets += [f"options.{k}={json.dumps(v)}" for k, v in _option_values(a).items()]
    if a.plant is not None:
        sets.append(f"study.arm={json.dumps(str(Path(a.plant).resolve()))}")
    return sets + list(a.set or ())


def cmd_study(a: argparse.Namespace) -> int:
    from tuning.study import perturb_table, run_study, tables, write_study_outputs
    from tuning.studyfile import DEFAULT_STUDY, load_study

    study = load_study(a.file if a.file is not None else DEFAULT_STUDY, _study_overrides(a),
                       gains_dir=a.gains_dir, evaluate_only=a.evaluate_only)
    settings = study.settings
    if a.out:
        from hil.files import check_writable

        check_writable(a.out, "study")
    say = (lambda line: None) if (a.quiet or a.json) else (lambda line: print(line, file=sys.stderr))
    plant, ranges = None, None
    if study.arm is not None:
        from hil.system import load_system
        from plant.perturb import perturbation_ranges

        system = load_system(study.arm)
        plant = system.plant_params if system.plant_params is not None else system.arm
        ranges = perturbation_ranges(study.arm) if system.plant_params is not None else None
    result = run_study(settings, plant=plant, progress=say, ranges=ranges)
    summary = write_study_outputs(a.out, result, __version__) if a.out else None
    if a.json:
        from tuning import report
        from tuning.study import table_rows

        rows = summary["rows"] if summary else report.json_ready(table_rows(result))
        print(json.dumps({"rows": rows}))
        return 0
    print(tables(result))
    if result.perturb_rows:
        print(perturb_table(result))
    print(f"study wall time {result.wall_s:.0f} s")
    if a.out:
        print(f"results in {a.out}/ (results.csv, metrics.csv, report.md, figures, gains files, "
              "summary.json)")
    return 0


def cmd_export_header(a: argparse.Namespace) -> int:
    from tuning.export import write_header
    from tuning.gainsfile import read_gains

    fw, gains = _firmware(a, None, a.arith)
    g = read_gains(a.gains)
    meta = dict(g.meta)
    meta.setdefault("project_version", __version__)
    out = a.out or Path(f"gains_{fw.controller}_{fw.arith}.h")
    write_header(out, fw, gains, meta)
    print(f"wrote {out}")
    return 0


def _can_kwargs(a: argparse.Namespace) -> dict[str, Any]:
    return {"mode": a.mode, "interface": a.interface, "channel": a.channel, "bitrate": a.bitrate,
            "seed": a.seed, "log": a.log, "overrun_budget": a.overrun_budget, "rt_priority": a.rt_priority,
            "overrun_policy": a.overrun_policy, "host_floor_s": a.host_floor}


FAULT_RATES = ("drop", "corrupt", "duplicate", "delay", "reorder")


def _fault_config(a: argparse.Namespace) -> Any:
    """The random frame faults of ``--drop`` ... ``--reorder`` (each already checked in [0, 1]), or None."""
    from hil.faults import FaultConfig

    rates = {name: getattr(a, name) for name in FAULT_RATES}
    return FaultConfig(**rates) if any(rates.values()) else None


def _stopped_early(command: str, summary: dict[str, Any]) -> int:
    """One line on stderr and exit code 3 when the run stopped early (lost peer, overload), 130 when Ctrl-C
    stopped it (after its summary was printed and written), else 0."""
    from hil.canrun import stop_message

    message = stop_message(summary)
    if message is None:
        return 0
    print(f"dsptwin {command}: stopped: {message}", file=sys.stderr)
    return 130 if summary.get("stop_reason") == "interrupted" else 3


def _quiet_in_realtime(command: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    """Run a CAN command with one-thread BLAS pools in ``--mode realtime`` from its first step: building the
    firmware and the plant makes the BLAS calls whose workers would spin as the clock starts (hil.pacing)."""
    @functools.wraps(command)
    def run(a: argparse.Namespace) -> int:
        import hil.canrun  # noqa: F401  (loads scipy's OpenBLAS now, so that the limit covers it too)

        with quiet_thread_pools(a.mode == "realtime"):
            return command(a)

    return run


@_quiet_in_realtime
def cmd_hil(a: argparse.Namespace) -> int:
    from hil.canrun import run_can
    from tuning import report

    fw, gains = _firmware(a, a.controller, a.arith)
    pp = _plant_params(a)
    config = _fault_config(a)
    faults = {"firmware": config, "plant": config} if config is not None else None
    scenario_kwargs: dict[str, Any] = {}
    if a.scenario is not None:
        from hil.scenario import load_scenario

        sc = load_scenario(a.scenario)
        if not a.json:
            for line in sc.describe():
                print(f"  scenario: {line}", file=sys.stderr)
        for warning in sc.check(a.seconds):
            print(f"dsptwin hil: warning: {warning}", file=sys.stderr)
        scenario_kwargs = {"windows": sc.windows(a.seconds), "clear_fault_at": sc.clear_times(a.seconds),
                           "junk": sc.burst_count if sc.has_burst else None}
    if a.out:
        from hil.files import check_writable

        check_writable(a.out, "hil")
    res = run_can(fw, gains, pp, a.seconds, faults=faults, **scenario_kwargs, **_can_kwargs(a))
    summary = dict(res.summary)
    summary.update(_identity(fw, gains, a.payload_kg))
    if res.trace is not None and len(res.trace.t):
        summary.update(report.trace_metrics(res.trace, pp).to_dict())
        summary["true_link"] = report.true_link_summary(res.trace, pp)
    return _report_can_run(a, "hil", f"hil {fw.controller} ({fw.arith})", summary)


def _report_can_run(a: argparse.Namespace, command: str, title: str, summary: dict[str, Any]) -> int:
    """The end of ``hil`` and ``hil-node``: write ``--out``, print JSON or the human summary, exit code."""
    from tuning import report

    summary = report.json_ready(summary)
    if a.out:
        with report.atomic_dir(a.out, command) as tmp:
            report.write_json(tmp / "summary.json", summary)
    if a.json:
        print(json.dumps(summary))
    else:
        transport = summary.get("transport", {})
        _print_summary(f"{title} over {transport.get('interface')}:{transport.get('channel')}, {a.mode}, "
                       f"{a.seconds} s", summary)
        if command == "hil-node" and "true_link" in summary:  # hil's true-link figures are in its JSON
            _print_summary("  true links (plant side):", summary["true_link"])
        _print_can_summary(summary)
    return _stopped_early(command, summary)


def _print_can_summary(s: dict[str, Any]) -> None:
    """Frames, bus load, pacing and watchdog of a CAN run, one line each."""
    pacing, bus = s.get("pacing", {}), s.get("bus", {})
    wd, frames = s.get("watchdog", {}), s.get("frames", {})
    rate = pacing.get("ticks_per_s", 0)
    print(f"  {'ticks':<20} {s.get('ticks')} ({s.get('stop_reason')}), {rate:,.0f} ticks/s")
    if "lateness_p99_us" in pacing:
        print(f"  {'lateness':<20} p50 {pacing['lateness_p50_us']:.0f} us, "
              f"p99 {pacing['lateness_p99_us']:.0f} us, max {pacing['lateness_max_us']:.0f} us, "
              f"overruns {pacing['overruns']} ({100 * pacing['overrun_fraction']:.2f} %; "
              f"{pacing['overruns_in_wait']} of a stall in the wait), "
              f"{pacing['overrun_policy']} policy, {pacing['rt_scheduler']} scheduler")
        print(f"  {'tick work':<20} p50 {pacing['work_p50_us']:.0f} us, p99 {pacing['work_p99_us']:.0f} us"
              + (f"; the plant's preparation in the slack: p50 {pacing['prepare_p50_us']:.0f} us, p99 "
                 f"{pacing['prepare_p99_us']:.0f} us, {pacing['prepare_late']} past the next deadline; "
                 f"missed periods {pacing['missed_periods']} ({100 * pacing['missed_fraction']:.2f} %)"
                 if "prepare_late" in pacing else ""))
    floor = pacing.get("host_floor")
    if floor is not None:
        def times(r: float | None) -> str:
            return "n/a (floor 0)" if r is None else f"{r:.2f}x"
        ratios = (times(pacing["overrun_ratio_to_floor"]), times(pacing["lateness_p99_ratio_to_floor"]))
        print(f"  {'host floor':<20} {floor['seconds']:g} s, no work: p99 {floor['lateness_p99_us']:.0f} us, "
              f"overruns {100 * floor['overrun_fraction']:.2f} %; the loop: overruns {ratios[0]}, "
              f"p99 {ratios[1]} the floor's")
    print(f"  {'bus load':<20} {100 * bus.get('load_protocol', 0):.1f} % (protocol, worst-case stuffing), "
          f"{100 * bus.get('load_measured', 0):.1f} % measured")
    if bus.get("load_protocol", 0) > 1.0:
        print(f"  {'':<20} the protocol needs more than this bit rate: a real bus would drop frames "
              f"(see dsptwin bus-load --bitrate ...)")
    print(f"  {'frames sent':<20} " + ", ".join(f"{k} {v}" for k, v in frames.get("sent", {}).items()))
    for node, per_id in frames.get("received", {}).items():
        parts = []
        for name, counts in per_id.items():
            bad = {k: v for k, v in counts.items() if k not in ("ok", "ignored") and v}
            parts.append(f"{name} ok {counts.get('ok', counts.get('ignored', 0))}"
                         + (f" rejected {bad}" if bad else ""))
        print(f"  {'received by ' + node:<20} " + ", ".join(parts))
    events = wd.get("firmware_events", []) + wd.get("plant_events", [])
    held = (f", {wd['pwm_periods_missed']} PWM periods missed (run without all their PWM frames)"
            if wd.get("pwm_periods_missed") else "")
    print(f"  {'watchdog':<20} {len(events)} events, {wd.get('encoder_periods_missed', 0)} encoder periods "
          f"missed{held}, {wd.get('clear_requests', 0)} clear requests ({wd.get('clears_refused', 0)} "
          f"refused), safe state {wd.get('safe_state')}")
    travel = s.get("after_latch_travel_deg")
    if travel is not None:
        moved = ", ".join(f"{t:.2f} deg" for t in travel)
        print(f"  {'after the latch':<20} links moved {moved} in the first second")


def _node_trace(role: str, res: Any, fw: Any) -> Any:
    """What one node of a two-process run can reconstruct of the run's trace.

    The firmware node has its ISR's debug outputs (desired and measured angles, voltages, fault flags) but
    not the true arm; the plant node has the true arm, and the desired angles recomputed with the firmware's
    own on-chip task (the same float32 kernel, tick by tick), but not what the ISR measured.
    """
    from hil.loop import Trace

    if role == "firmware":
        return Trace.from_dbg(res.extra["dbg"])
    tr = res.trace
    n = fw.n_joints
    r = np.zeros(5 * n, np.float32)
    rows = []
    for k in range(len(tr.t)):
        fw.task.reference(fw.task.data, k, r)
        rows.append(r[:n].copy())
    tr.q_des = np.array(rows, np.float64).reshape(-1, n)
    return tr


@_quiet_in_realtime
def cmd_hil_node(a: argparse.Namespace) -> int:
    from hil.bus import check_cross_process
    from hil.canrun import run_node
    from tuning import report

    check_cross_process(a.interface, a.channel)  # a bus of this process only would wait for a peer in vain
    fw, gains = _firmware(a, a.controller, a.arith)
    if a.out:
        from hil.files import check_writable

        check_writable(a.out, "hil-node")
    pp = _plant_params(a)
    res = run_node(a.role, fw, gains, pp, a.seconds, faults=_fault_config(a),
                   startup_timeout_s=a.startup_timeout, peer_timeout_s=a.peer_timeout, **_can_kwargs(a))
    summary = dict(res.summary)
    summary.update(_identity(fw, gains, a.payload_kg))
    trace = _node_trace(a.role, res, fw)
    if len(trace.t):
        if a.role == "firmware":  # the study's metrics: desired vs measured, as the firmware sees them
            summary.update(report.trace_metrics(trace, pp).to_dict())
        else:  # what only the plant sees: the true links against the desired motion
            summary["true_link"] = report.true_link_summary(trace, pp)
    return _report_can_run(a, "hil-node", f"hil-node {a.role}: {fw.controller} ({fw.arith})", summary)


def cmd_bus_load(a: argparse.Namespace) -> int:
    from hil.busload import report

    n_joints = None
    if a.plant is not None:
        from plant.armfile import load_arm

        n_joints = load_arm(a.plant).n_joints
    print(report(a.bitrate, n_joints))
    return 0


def _fault_options(p: argparse.ArgumentParser) -> None:
    """Random faults on the frames each node sends (both nodes in ``hil``, this node in ``hil-node``)."""
    for name, what in (("drop", "dropped"), ("corrupt", "corrupted (one bit flipped)"),
                       ("duplicate", "sent twice"), ("delay", "delayed by 2 ms"),
                       ("reorder", "held back behind the next frame")):
        p.add_argument(f"--{name}", type=_bounded(name, float, 0.0, 1.0, " (a probability)"), default=0.0,
                       metavar="P",
                       help=f"probability in [0, 1] that a frame is {what} (default 0)")
    p.add_argument("--safe-state", choices=("brake", "coast"), default=None,
                   help="the driver state while a fault is latched and on the driver's command timeout: "
                        "brake (default: shorted armatures hold the vertical arm back) or coast (bridge off)")


def _can_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep (deterministic, as fast as possible) or realtime (wall-clock 1 kHz)")
    p.add_argument("--interface", default="auto",
                   help="python-can interface: auto (vcan0 if up, else inproc), socketcan, inproc, hostcan, "
                        "virtual, pcan...")
    p.add_argument("--channel", default=None, help="bus channel (e.g. vcan0, PCAN_USBBUS1)")
    p.add_argument("--bitrate", type=_bounded("bitrate", int, 10_000, 1_000_000, " bit/s"), default=1_000_000,
                   help="bit rate (default 1 Mbit/s)")
    p.add_argument("--seed", type=_seed, default=0, help="seed of fault injection and sensor noise")
    p.add_argument("--log", type=Path, default=None, help="write every frame (.blf, .asc, .log candump)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--overrun-budget", type=_bounded("overrun-budget", int, 0, 10**9), default=None,
                   help="realtime: overruns tolerated before the run stops, exit code 3 (default 0.1 %% of "
                        "the ticks)")
    p.add_argument("--rt-priority", type=_bounded("rt-priority", int, 1, 99), default=None,
                   help="realtime: run under SCHED_FIFO at this priority (1..99) where the OS allows it")
    p.add_argument("--overrun-policy", choices=OVERRUN_POLICIES, default=DEFAULT_OVERRUN_POLICY,
                   help="realtime: after a stall, skip to the next period boundary (one late tick, default) "
                        "or catch up (late ticks back to back)")
    p.add_argument("--host-floor", type=_bounded("host-floor", float, 0.0, 600.0, " s"), default=2.0,
                   help="realtime: first measure the host floor (the same pacer with no work) for this long "
                        "and report the loop's figures against it (s, default 2; 0: skip)")


class _HelpFormatter(argparse.HelpFormatter):
    """Wraps a description to the terminal as argparse does; keeps the epilog's examples line by line."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def build_parser() -> argparse.ArgumentParser:
    """The ``dsptwin`` argument parser."""
    ap = argparse.ArgumentParser(prog="dsptwin", description=__doc__.splitlines()[0])
    ap.add_argument("--version", action="version", version=f"dsptwin {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "simulate", help="run the 28 s task on the direct loop and print the metrics",
        formatter_class=_HelpFormatter,
        description="Run the firmware (ISR + controller, IQ or float32) against the plant in one process, "
                    "without CAN, over the study's task (4 s approach, three 8 s circles), and print the "
                    "tracking metrics (MRSE, MAE, end-effector errors, voltages).",
        epilog="examples:\n"
               "  dsptwin simulate --controller pid --arith fixed --payload-kg 0.2 --out runs/pid\n"
               "  dsptwin simulate --gains runs/tune-pid/gains.toml --json")
    _common(p)
    p.add_argument("--out", type=Path, default=None, help="directory for trace CSV, JSON and PNG plots")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser(
        "tune", help="tune the gains by PSO (or DE / GA) on the batched direct loop",
        formatter_class=_HelpFormatter,
        description="Tune one controller's gains offline: every particle is a full closed-loop run of the "
                    "task on the compiled direct loop (batched over the swarm), the cost is MRSE (or MAE), "
                    "linearised-unstable gain sets are screened out first. The best gains leave as a gains "
                    "file and a C header.",
        epilog="examples:\n"
               "  dsptwin tune --controller pid --particles 30 --iterations 100 --out runs/tune-pid\n"
               "  dsptwin tune --controller smc --optimizer de --cost mae --seed 2 --quiet --json")
    _common(p)
    p.add_argument("--optimizer", choices=ALL_METHODS, default=None,
                   help="optimiser: pso (default, the study's), de, ga, sso, gwo or cmaes (CMA-ES), or "
                        "halving: PSO on the first 6 s, then 12 s of the task (3/14, 3/7 of --seconds), the "
                        "swarm halved each time, ending on the full task")
    p.add_argument("--particles", type=_particles, default=None, help="swarm / population size (default 30)")
    p.add_argument("--iterations", type=_iterations, default=None, help="iteration budget (default 100)")
    p.add_argument("--seed", type=_seed, default=None, help="seed (default 1; same seed, same result)")
    p.add_argument("--no-screen", action="store_true", help="do not reject linearised-unstable gains")
    p.add_argument("--payloads", type=_payload_list, default=None,
                   help="robust tuning: one gain set for all these tip payloads at once, kg, comma-separated "
                        "(e.g. 0,0.1,0.2,0.3); --payload-kg is then not used")
    p.add_argument("--aggregate", choices=AGGREGATE_NAMES, default=None,
                   help="robust tuning: a gain set's cost is the mean (default) or the max of its scenario "
                        "costs")
    p.add_argument("--perturb-train", dest="perturb", type=_bounded("perturb-train", int, 0, 1000),
                   default=None, metavar="N",
                   help="robust tuning over N plants drawn within the plant file's ranges, each at every "
                        "payload (default 0: the nominal plant)")
    p.add_argument("--perturb-seed", type=_seed, default=None,
                   help="seed of the --perturb-train draws (default 0)")
    p.add_argument("--cost", choices=tuple(COST_NAMES), default=None,
                   help="tuning cost: mrse (eq. 28a, default), mae (eq. 28b) or mrse+mae (their sum); "
                        "both MRSE and MAE are always reported")
    p.add_argument("--out", type=Path, default=None,
                   help="directory for gains.toml, history.csv, convergence.png, C header, summary.json; on "
                        "Ctrl-C or SIGTERM the best gains so far are written there (exit code 130) with the "
                        "state --resume continues from")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue the interrupted tune saved in DIR with its saved settings (an option given "
                        "again must equal the saved one); the result is the uninterrupted run's; written "
                        "into DIR unless --out is given")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    # None: not given (tune()'s default, or with --resume the saved value), see TUNE_SETTINGS.
    p.set_defaults(func=cmd_tune, payload_kg=None, seconds=None)

    p = sub.add_parser(
        "study", help="run a study file: tune each controller at no load, run every case at every payload",
        description="Run a study file (studies/*.toml, default the 2-DOF study: tune PID, FLIC and SMC by "
                    "PSO at no load, or reuse gains files, run each at 0, 100, 200 and 300 g) and print the "
                    "results like a paper's tables (rows = payload, columns = case). Writes results.csv, "
                    "metrics.csv (case, metric, value), report.md and figures with --out. Example: dsptwin "
                    "study --out runs/study  (default budget 30 x 100; --perturb 20 reruns the evaluation "
                    "on 20 perturbed plants; --set tune.particles=10 changes one entry of the file).")
    p.add_argument("file", nargs="?", type=Path, default=None,
                   help="study file (studies/*.toml; default studies/prm2dof.toml, the 2-DOF study)")
    p.add_argument("--evaluate-only", action="store_true",
                   help="run only the study file's named gain sets, as given: no tuning")
    p.add_argument("--set", action="append", metavar="TABLE.KEY=VALUE",
                   help="change one entry of the study file for this run, e.g. --set tune.particles=10 "
                        "(repeatable; wins over the flags below)")
    p.add_argument("--controllers", default=None,
                   help="comma-separated registered controllers (default: the study file's)")
    p.add_argument("--arith", choices=("fixed", "float", "both"), default=None,
                   help="firmware arithmetic (default: the study file's; the 2-DOF study: fixed, IQ)")
    p.add_argument("--payloads", type=_payload_list, default=None,
                   help="tip payloads in kg, comma-separated (default: the study file's, 0,0.1,0.2,0.3)")
    p.add_argument("--optimizer", choices=METHODS, default=None,
                   help="tuning optimiser (default: the study file's, pso)")
    p.add_argument("--particles", type=_particles, default=None,
                   help="population per controller (default: the study file's, 30)")
    p.add_argument("--iterations", type=_iterations, default=None,
                   help="iterations per controller (default: the study file's, 100)")
    p.add_argument("--seed", type=_seed, default=None,
                   help="seed of the optimiser (and, +1, of the perturbed plants; default: the file's, 1)")
    p.add_argument("--cost", choices=COST_NAMES, default=None, help="tuning cost (default: the file's, mrse)")
    p.add_argument("--seconds", type=_seconds, default=None,
                   help="simulated time per run (default: the file's, 28 s)")
    p.add_argument("--gains-dir", type=Path, default=None,
                   help="reuse gains_<controller>_<arith>.toml from this folder (e.g. an earlier --out) "
                        "instead of tuning")
    _plant_flag(p)
    p.add_argument("--perturb", type=_perturb, default=None,
                   help="also evaluate on N plants drawn within the arm file's ranges (default: the "
                        "file's, 0)")
    _option_flags(p)
    p.add_argument("--out", type=Path, default=None,
                   help="directory for results.csv, report.md, figures, gains files, summary.json")
    p.add_argument("--json", action="store_true", help='print {"rows": [...]} (one object)')
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_study)

    p = sub.add_parser(
        "export-header", help="write a C header of the gains in a gains file",
        formatter_class=_HelpFormatter,
        description="Encode a gains file's SI gains for the firmware (IQ constants or float32, with the "
                    "controller's options) and write them as a C header that firmware/c compiles against.",
        epilog="example:\n  dsptwin export-header --gains runs/tune-pid/gains.toml --out runs/gains_pid.h")
    p.add_argument("--gains", type=Path, required=True, help="gains file (TOML)")
    p.add_argument("--arith", choices=ARITHS, default=None,
                   help="arithmetic (default: the file's); a file for another one is refused")
    p.add_argument("--out", type=Path, default=None, help="header path (default gains_<ctl>_<arith>.h)")
    _plant_flag(p)
    _option_flags(p)
    p.set_defaults(func=cmd_export_header)

    p = sub.add_parser(
        "hil", help="run firmware and plant nodes over CAN in one process",
        formatter_class=_HelpFormatter,
        description="The HIL loop: the firmware node and the plant node exchange the frames of "
                    "hil/dsptwin.dbc over a python-can bus (vcan0 when it is up, else the twin's "
                    "in-process bus inproc), in lockstep (deterministic, equals the direct loop bit for bit) "
                    "or at 1 kHz wall clock, with random frame faults, timed fault scenarios and a frame "
                    "log. Exit code 3 when a real-time run stops on overload.",
        epilog="examples:\n"
               "  dsptwin hil --interface socketcan --channel vcan0 --mode realtime --log runs/run.blf\n"
               "  dsptwin hil --drop 0.05 --json\n"
               "  dsptwin hil --seconds 4 --scenario examples/scenarios/encoder_loss.toml")
    _common(p)
    _can_options(p)
    _fault_options(p)
    p.add_argument("--scenario", type=Path, default=None,
                   help="timed fault events (TOML: encoder_loss, pwm_loss, plant_stop, firmware_stop, burst, "
                        "clear_fault), see examples/scenarios/")
    p.add_argument("--out", type=Path, default=None, help="directory for summary.json")
    p.set_defaults(func=cmd_hil)

    p = sub.add_parser(
        "hil-node", help="run one node (firmware or plant) on a CAN bus",
        formatter_class=_HelpFormatter,
        description="Run one node of the HIL loop in this process; the other runs in another process or "
                    "on real hardware on the same bus (socketcan, hostcan, udp_multicast, or an adapter: not "
                    "an in-process bus, inproc or virtual). A node whose peer is silent for --peer-timeout "
                    "puts the drive in its safe state and exits with code 3.",
        epilog="example (two terminals):\n"
               "  dsptwin hil-node plant --interface socketcan --channel vcan0\n"
               "  dsptwin hil-node firmware --interface socketcan --channel vcan0")
    p.add_argument("role", choices=("firmware", "plant"), help="which node this process runs")
    _common(p)
    _can_options(p)
    _fault_options(p)
    p.add_argument("--startup-timeout", type=_bounded("startup-timeout", float, 0.001, 3600.0, " s"),
                   default=20.0, help="how long to wait for the peer to come up (s, default 20)")
    p.add_argument("--out", type=Path, default=None, help="directory for this node's summary.json")
    p.add_argument("--peer-timeout", type=_bounded("peer-timeout", float, 0.001, 3600.0, " s"), default=0.5,
                   help="silence after which the peer counts as lost: the drive goes to its safe state and "
                        "the node exits with code 3 (s, default 0.5)")
    p.set_defaults(func=cmd_hil_node)

    p = sub.add_parser(
        "bus-load", help="print the protocol's bus load (worst-case bit stuffing)",
        formatter_class=_HelpFormatter,
        description="Bits per frame (classic CAN, 11-bit IDs, worst-case stuffing) times the frame rates of "
                    "the protocol, as a fraction of the bit rate; with --plant, of the protocol for that "
                    "arm's joints (two joints per encoder and per PWM frame, hil/dbcgen.py).",
        epilog="examples:\n  dsptwin bus-load --bitrate 500000\n  dsptwin bus-load --plant arms/dh3dof.toml")
    p.add_argument("--bitrate", type=_bounded("bitrate", int, 10_000, 1_000_000, " bit/s"), default=1_000_000,
                   help="bit rate (default 1 Mbit/s)")
    p.add_argument("--plant", type=Path, default=None,
                   help="arm file: the load of the protocol for its number of joints (default: 2 joints)")
    p.set_defaults(func=cmd_bus_load)

    from dsptwin import campaign_cli  # here, not at the top: it imports this module's argument types

    campaign_cli.register(sub, _HelpFormatter)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``dsptwin`` console script."""
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        return int(a.func(a) or 0)
    except (ValueError, OSError, TimeoutError) as exc:  # bad input, unreadable file, absent CAN peer
        print(f"dsptwin {a.command}: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional dependency of this command (pyproject's extras)
        extra = EXTRAS.get((exc.name or "").split(".")[0])
        hint = f": pip install -e '.[{extra}]'" if extra else ""
        print(f"dsptwin {a.command}: error: this needs the package {exc.name!r}, which is not "
              f"installed{hint}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C outside a loop that reports its partial run (start-up, writing)
        print(f"dsptwin {a.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
