"""Tables and plots of a campaign's results table, one per grid dimension (``dsptwin campaign-report``).

A *dimension* is a setting of :data:`tuning.campaign.KEYS` that takes more than one value in the table. For
each dimension except ``seed``, the rows are grouped by series (the controller; by arithmetic when the
dimension is the controller itself) and by the dimension's value, and each group's MRSE and MAE are given
as mean, standard deviation (population, over the group's runs), minimum and maximum: the spread over the
seeds and every other dimension that varies. A run whose evaluation stopped early (NaN metrics) is counted
under ``stopped`` and left out of the figures.

Files, each written atomically into the campaign folder and listed in its marker: ``report.md`` (every
table, the figures), ``report_<dim>.csv`` (one row per group) and ``mrse_vs_<dim>.png`` (mean +- std per
series, every run as a dot; log scale).
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safeio import atomic_write
from tuning.campaign import KEYS, TABLE_FILE, mark, open_campaign, read_table

#: Columns of ``report_<dim>.csv``, in order.
STAT_COLUMNS = ("series", "value", "runs", "stopped", "mrse_mean_deg", "mrse_std_deg", "mrse_min_deg",
                "mrse_max_deg", "mae_mean_deg", "mae_std_deg")


@dataclass
class Report:
    """What :func:`write_report` wrote.

    Attributes
    ----------
    files : list of Path
        The files written.
    tables : dict
        Dimension -> its group rows (keys :data:`STAT_COLUMNS`).
    text : str
        The tables as plain text (what the command prints).
    """

    files: list[Path]
    tables: dict[str, list[dict[str, Any]]]
    text: str


def dimensions(rows: Sequence[dict[str, Any]]) -> list[str]:
    """The settings that take more than one value in ``rows``, in :data:`KEYS` order."""
    return [k for k in KEYS if len({_key(r.get(k)) for r in rows}) > 1]


def _key(v: Any) -> Any:
    """A hashable, orderable stand-in for a cell (None first, numbers by value, text after numbers)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return (0, "")
    if isinstance(v, bool):
        return (1, str(v))
    if isinstance(v, int | float):
        return (1, float(v))
    return (2, str(v))


def _shown(dim: str, v: Any) -> str:
    if dim == "payloads":
        return "[" + v + "]" if v else "payload_kg"
    if v is None:
        return "default"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _series_key(dim: str) -> str | None:
    """What the series of a dimension's table are: the controller, or the arith for the controller itself."""
    key = "arith" if dim == "controller" else "controller"
    return key if key != dim else None


def group_stats(rows: Sequence[dict[str, Any]], dim: str) -> list[dict[str, Any]]:
    """MRSE and MAE per (series, value of ``dim``) over every other dimension (seeds included).

    Returns
    -------
    list of dict
        Keys :data:`STAT_COLUMNS`, ordered by series, then by value; plus ``mrse_values`` (the finite ones).
    """
    series = _series_key(dim)
    groups: dict[tuple[Any, Any], list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault((_key(r.get(series)) if series else (0, ""), _key(r.get(dim))), []).append(r)
    out = []
    for (_, _), members in sorted(groups.items()):
        mrse = np.array([m["mrse_deg"] for m in members], dtype=np.float64)
        mae = np.array([m["mae_deg"] for m in members], dtype=np.float64)
        ok = np.isfinite(mrse)
        out.append({"series": str(members[0].get(series)) if series else "all",
                    "value": _shown(dim, members[0].get(dim)), "runs": len(members),
                    "stopped": int((~ok).sum()),
                    "mrse_mean_deg": _stat(np.mean, mrse, ok), "mrse_std_deg": _stat(np.std, mrse, ok),
                    "mrse_min_deg": _stat(np.min, mrse, ok), "mrse_max_deg": _stat(np.max, mrse, ok),
                    "mae_mean_deg": _stat(np.mean, mae, ok), "mae_std_deg": _stat(np.std, mae, ok),
                    "mrse_values": [float(v) for v in mrse[ok]], "_x": members[0].get(dim)})
    return out


def _stat(f: Any, values: np.ndarray, ok: np.ndarray) -> float:
    """``f`` of the runs that completed (NaN when none did)."""
    return float(f(values[ok])) if ok.any() else math.nan


def _table_text(dim: str, stats: Sequence[dict[str, Any]], markdown: bool) -> str:
    head = ["series", dim, "runs", "stopped", "MRSE mean [deg]", "std", "min", "max", "MAE mean [deg]"]
    body = [[s["series"], s["value"], str(s["runs"]), str(s["stopped"]),
             *(_cell(s[k]) for k in ("mrse_mean_deg", "mrse_std_deg", "mrse_min_deg", "mrse_max_deg",
                                     "mae_mean_deg"))] for s in stats]
    title = f"MRSE by {dim}"
    if markdown:
        lines = [f"**{title}**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in body]) + "\n"
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    fmt = "  ".join(f"{{:>{w}}}" for w in widths)
    return "\n".join([title, fmt.format(*head), *(fmt.format(*r) for r in body)]) + "\n"


def _cell(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.4g}"


def _csv_bytes(stats: Sequence[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(STAT_COLUMNS)
    for s in stats:
        w.writerow([repr(s[c]) if isinstance(s[c], float) else s[c] for c in STAT_COLUMNS])
    return buf.getvalue().encode("utf-8")


def _plot_png(dim: str, stats: Sequence[dict[str, Any]], title: str) -> bytes:
    """MRSE against ``dim``: mean +- std per series, every run as a dot (PNG bytes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numeric = all(isinstance(s["_x"], int | float) and not isinstance(s["_x"], bool) for s in stats)
    labels = list(dict.fromkeys(s["value"] for s in stats))
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for k, name in enumerate(dict.fromkeys(s["series"] for s in stats)):
        mine = [s for s in stats if s["series"] == name and s["mrse_values"]]
        if not mine:
            continue
        x = np.array([float(s["_x"]) if numeric else labels.index(s["value"]) for s in mine])
        mean = np.array([s["mrse_mean_deg"] for s in mine])
        std = np.array([s["mrse_std_deg"] for s in mine])
        ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, color=f"C{k}", label=f"{name} (mean +- std)")
        for xi, s in zip(x, mine, strict=True):
            ax.plot(np.full(len(s["mrse_values"]), xi), s["mrse_values"], ".", color=f"C{k}", alpha=0.4)
    if not numeric:
        ax.set_xticks(range(len(labels)), labels)
    ax.set_yscale("log")
    ax.set(xlabel=dim, ylabel="MRSE [deg]", title=title)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def write_report(folder: str | os.PathLike[str], version: str = "") -> Report:
    """Write the report files of the campaign in ``folder`` (see the module docstring).

    Raises
    ------
    ValueError
        Naming the folder when it is not a campaign folder or its table holds no job yet.
    """
    path, spec = open_campaign(folder)
    rows = read_table(path)
    shown = os.fspath(folder)
    if not rows:
        raise ValueError(f"{shown}: its {TABLE_FILE} holds no finished job yet; run or resume the campaign "
                         "first")
    dims = [d for d in dimensions(rows) if d != "seed"]
    seeds = sorted({r["seed"] for r in rows})
    name = spec.name or path.name
    files: list[Path] = []
    tables: dict[str, list[dict[str, Any]]] = {}
    texts: list[str] = []
    md = [f"# Campaign report: {name}", "",
          f"{len(rows)} of the campaign's {spec.n_jobs} jobs in {TABLE_FILE}"
          f"{f', dsptwin {version}' if version else ''}. Dimensions: "
          f"{', '.join(dimensions(rows)) or 'none (one setting)'}; seeds {seeds}.", "",
          "Each row: the runs with that series and value, over every other dimension (the spread over "
          "seeds and the rest). MRSE / MAE of the best gains, evaluated once on the job's plant "
          f"({rows[0]['seconds']:g} s of the task for the first job). 'stopped': evaluations stopped early "
          "(no figure).", ""]
    for dim in dims or ["controller"]:
        stats = group_stats(rows, dim)
        tables[dim] = [{k: s[k] for k in STAT_COLUMNS} for s in stats]
        texts.append(_table_text(dim, stats, markdown=False))
        md.append(_table_text(dim, stats, markdown=True))
        files.append(atomic_write(path / f"report_{dim}.csv", _csv_bytes(stats)))
        png = f"mrse_vs_{dim}.png"
        files.append(atomic_write(path / png, _plot_png(dim, stats, f"{name}: MRSE vs {dim}")))
        md += [f"![MRSE vs {dim}]({png})", ""]
    files.append(atomic_write(path / "report.md", "\n".join(md) + "\n"))
    mark(path, [f.name for f in files])
    return Report(files=files, tables=tables, text="\n".join(texts))
