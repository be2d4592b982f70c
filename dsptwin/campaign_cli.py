"""``dsptwin campaign`` and ``dsptwin campaign-report``: the subcommands of :mod:`tuning.campaign`.

:func:`register` adds both to the ``dsptwin`` parser (``dsptwin.cli.build_parser``); the command functions
follow the house conventions: a one-line error (``dsptwin <command>: error: ...``, exit code 2, printed by
``dsptwin.cli.main``), ``--json`` for one JSON object, progress on stderr, exit code 130 with a line saying
how to resume after Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from dsptwin import __version__
from dsptwin.cli import _bounded, _raise_interrupt


def cmd_campaign(a: argparse.Namespace) -> int:
    """Run (or resume) a campaign; print its summary."""
    import signal

    from tuning.campaign import CampaignInterrupted, CampaignSpec, open_campaign, run_campaign

    if (a.out is None) == (a.resume is None):
        raise ValueError("give either FILE.toml with --out DIR (a new campaign) or --resume DIR (continue "
                         "one)")
    if a.resume is None and a.file is None:
        raise ValueError("--out needs the campaign file: dsptwin campaign FILE.toml --out DIR")
    folder = a.out if a.out is not None else a.resume
    if a.file is not None:
        spec = CampaignSpec.from_file(a.file)
    else:
        spec = open_campaign(a.resume)[1]
    say = (lambda line: None) if (a.quiet or a.json) else (lambda line: print(line, file=sys.stderr))
    on_term = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        result = run_campaign(spec, folder, resume=a.resume is not None, scheduler=a.scheduler,
                              n_workers=a.workers, progress=say)
    except CampaignInterrupted as exc:
        r = exc.result
        print(f"dsptwin campaign: interrupted, {r.done} of {r.total} jobs saved in {folder}/results.parquet; "
              f"continue with: dsptwin campaign --resume {folder}", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, on_term)
    if a.json:
        print(json.dumps(result.summary()))
    else:
        print(f"campaign: {result.done} of {result.total} jobs in {folder}/results.parquet ({result.ran} run "
              f"now, {result.skipped} skipped as finished) in {result.wall_s:.0f} s on {result.workers} "
              f"workers; report: dsptwin campaign-report {folder}")
    if result.failed:
        first = result.failed[0]
        print(f"dsptwin campaign: {len(result.failed)} jobs failed on every attempt (first: "
              f"{first['label']}: {first['error']}); they are not in the table: dsptwin campaign --resume "
              f"{folder} tries them again", file=sys.stderr)
        return 1
    return 0


def cmd_campaign_report(a: argparse.Namespace) -> int:
    """Write the tables and plots of a campaign folder; print the tables."""
    from tuning.campaign_report import write_report

    rep = write_report(a.dir, version=__version__)
    if a.json:
        print(json.dumps({"files": [str(p) for p in rep.files], "tables": rep.tables}))
    else:
        print(rep.text)
        print(f"report in {a.dir}/ ({', '.join(p.name for p in rep.files)})")
    return 0


def register(sub: Any, formatter_class: type[argparse.HelpFormatter] = argparse.HelpFormatter) -> None:
    """Add ``campaign`` and ``campaign-report`` to the ``dsptwin`` subparsers ``sub``."""
    p = sub.add_parser(
        "campaign", help="run a grid of tunes (a campaign file) on dask.distributed",
        formatter_class=formatter_class,
        description="Expand the campaign file's [grid] (controller, arith, payload_kg, seed, optimizer, "
                    "particles, iterations, plant, perturb, cost, ...) into jobs, each a tune with the "
                    "[tune] settings; run them on a local dask cluster (one worker per core) or on "
                    "--scheduler; append each finished job's row (settings, metrics, gains) to "
                    "DIR/results.parquet. Ctrl-C saves and exits 130; --resume DIR skips finished jobs.",
        epilog="examples:\n"
               "  dsptwin campaign examples/campaigns/small.toml --out runs/campaign-small\n"
               "  dsptwin campaign --resume runs/campaign-small\n"
               "  dsptwin campaign examples/campaigns/small.toml --out runs/c --scheduler tcp://10.0.0.5:8786")
    p.add_argument("file", type=Path, nargs="?", default=None, metavar="FILE.toml",
                   help="the campaign file (with --resume: optional, replaces the saved one, e.g. with more "
                        "seeds; finished jobs are still skipped)")
    p.add_argument("--out", type=Path, default=None, help="new or empty folder for the results")
    p.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="continue the campaign in DIR: jobs already in its table are skipped")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="address of a running dask scheduler (dask scheduler; dask worker ADDRESS), e.g. "
                        "tcp://127.0.0.1:8786; default: a local cluster started and stopped here")
    p.add_argument("--workers", type=_bounded("workers", int, 1, 1024), default=None,
                   help="workers of the local cluster (default: one per core)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the summary)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser(
        "campaign-report", help="tables and plots of a campaign's results per grid dimension",
        formatter_class=formatter_class,
        description="Read DIR/results.parquet and write, for every grid dimension, a table and a plot of "
                    "MRSE per controller against that dimension (mean, spread and range over the other "
                    "dimensions, e.g. over seeds): report.md, report_<dim>.csv, mrse_vs_<dim>.png.",
        epilog="example:\n  dsptwin campaign-report runs/campaign-small")
    p.add_argument("dir", type=Path, metavar="DIR", help="the campaign folder")
    p.add_argument("--json", action="store_true", help="print one JSON object (files and tables)")
    p.set_defaults(func=cmd_campaign_report)
