"""The report of a campaign: ``DIR/report/report.md``, ``cells.json`` and PNG plots.

Per cell (axis values and period, seeds pooled) the statistics of :mod:`sbwsim.campaignstats`.
Plots, each drawn when the campaign has its axes (the markdown says which were not):

* ``detection_heatmap.png``: detection delay median over ``fault_magnitude`` × ``speed_m_s``
  (runs of the other axes pooled; a sampled axis is cut into :data:`BINS` equal bins);
* ``isolation_rate.png``: isolation rate with its Wilson interval over the first numeric axis;
* ``roc.png``: the trade-off over a ``false_alarms_per_hour`` (decision threshold) sweep:
  measured non-ok episodes and confirmed false alarms per hour against the detection delay.

The records are streamed from the store's partitions (:meth:`~sbwsim.campaignstore.CampaignStore
.iter_metrics`) and each is cut at once to its :class:`Digest` -- the numbers the report reads,
about 0.7 kB against the 7 kB of a record's JSON and its parsed form -- so a campaign of 10^6 runs
does not hold its records in memory.  A statistic sees the records of one group (a cell, a level
of a plot, a threshold, a target's scenario and period) at a time, rebuilt from the digests in
the campaign's order: the report is the same as from the whole records.

``python -m sbwsim.campaignreport CAMPAIGN.toml DIR`` rewrites the report of a store.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sbwbus.shell import OneLineArgumentParser, run_main
from sbwsim.campaignspec import AXES, Campaign, RunSpec, expand, load_campaign
from sbwsim.campaignstats import cell_statistics, group_cells, jsonable, poisson_rate, proportion, quantile_ci
from sbwsim.campaignstore import CampaignStore, atomic_write_bytes
from sbwsim.quality import evaluate, format_verdict, summarize, verdict_counts

PROG = "python -m sbwsim.campaignreport"
REPORT_DIR = "report"
BINS = 8
_DPI = 110


def _save(figure: Figure, path: Path) -> None:
    FigureCanvasAgg(figure)
    figure.savefig(path, dpi=_DPI)


#: The keys of an injection (``metrics["faults"][i]``) the report's statistics read.
_FAULT_KEYS = ("target", "detected", "detection_delay_s", "isolated", "isolation_delay_s", "rmse_rel",
               "ends_after_run", "clear_delay_s", "cycles", "flaps", "stale", "wrong_confirmations")
_RUN_KEYS = ("duration_s", "false_alarms", "false_alarms_per_min", "non_ok_episodes_per_min", "non_ok_time_s")


#: Stands in a :class:`Digest` for a key its record lacks.
_ABSENT = object()


class Digest(tuple):
    """What the report reads of one run record, as flat tuples of values (see :func:`digest`)."""

    __slots__ = ()


def _values(table: dict, keys: tuple[str, ...]) -> tuple:
    return tuple(_intern(table.get(key, _ABSENT)) for key in keys)


def _intern(value: object) -> object:
    return sys.intern(value) if isinstance(value, str) else value


def _pairs(values: tuple, keys: tuple[str, ...]) -> dict:
    return {key: value for key, value in zip(keys, values) if value is not _ABSENT}


def digest(record: dict) -> Digest:
    """The :class:`Digest` of a run ``record``: its scenario, period, noise, confirmed-alone times,
    the :data:`_RUN_KEYS` metrics, the number of non-ok episodes, the candidates of each
    not-isolable episode and per injection the :data:`_FAULT_KEYS` (strings interned: one
    fault name or scenario name object for every run).  About 0.7 kB, against the 7 kB of a
    record's JSON and its parsed form."""
    metrics = record["metrics"]
    return Digest((_intern(record["scenario"]), record["period_s"], record["noise"],
                   tuple((_intern(name), value) for name, value in record["confirmed_alone_s"].items()),
                   _values(metrics, _RUN_KEYS), len(metrics["non_ok_episodes"]),
                   tuple(tuple(map(_intern, episode["candidates"])) for episode in metrics.get("not_isolable", ())),
                   tuple(_values(fault, _FAULT_KEYS) for fault in metrics["faults"])))


def as_record(digest: Digest) -> dict:
    """A run record rebuilt from its :class:`Digest`: every key the report's statistics read.

    ``non_ok_episodes`` holds as many (empty) episodes as the run had, ``not_isolable`` each
    episode's ``candidates``.
    """
    scenario, period, noise, alone, run, episodes, not_isolable, faults = digest
    metrics = dict(_pairs(run, _RUN_KEYS), non_ok_episodes=[{}] * episodes,
                   not_isolable=[{"candidates": list(candidates)} for candidates in not_isolable],
                   faults=[_pairs(fault, _FAULT_KEYS) for fault in faults])
    return {"scenario": scenario, "period_s": period, "noise": noise, "confirmed_alone_s": dict(alone),
            "metrics": metrics}


def _faults(digest: Digest) -> list[dict]:
    return [_pairs(fault, _FAULT_KEYS) for fault in digest[7]]


def _levels(values: list[float]) -> tuple[list[float], np.ndarray]:
    """The distinct values (up to 12) or :data:`BINS` equal-width bin centres, and each value's level."""
    distinct = sorted(set(values))
    if len(distinct) <= 12:
        return distinct, np.array([distinct.index(v) for v in values])
    edges = np.linspace(min(values), max(values), BINS + 1)
    index = np.clip(np.digitize(values, edges[1:-1]), 0, BINS - 1)
    return list((edges[:-1] + edges[1:]) / 2), index


def _pooled(runs: list[tuple[dict, Digest]], axes: tuple[str, ...]) -> dict[tuple, list[Digest]]:
    groups: dict[tuple, list[Digest]] = {}
    for cell, run in runs:
        groups.setdefault(tuple(cell[a] for a in axes), []).append(run)
    return groups


def _delays(records: list[dict], key: str) -> list[float]:
    return [math.inf if f[key] is None else f[key] for r in records for f in r["metrics"]["faults"]]


def plot_heatmap(runs: list[tuple[dict, Digest]], path: Path, seed: int) -> bool:
    """Detection delay median over fault magnitude × speed; False when an axis is missing."""
    if not runs or not all(axis in runs[0][0] for axis in ("fault_magnitude", "speed_m_s")):
        return False
    magnitudes, mi = _levels([cell["fault_magnitude"] for cell, _ in runs])
    speeds, si = _levels([cell["speed_m_s"] for cell, _ in runs])
    grid = np.full((len(speeds), len(magnitudes)), np.nan)
    groups: dict[tuple[int, int], list[Digest]] = {}
    for (_, run), a, b in zip(runs, mi, si):
        groups.setdefault((int(a), int(b)), []).append(run)
    for s in range(len(speeds)):
        for m in range(len(magnitudes)):
            records = [as_record(run) for run in groups.get((m, s), [])]
            stat = quantile_ci(_delays(records, "detection_delay_s"), 0.5, seed) if records else None
            if stat is not None:
                grid[s, m] = stat["value"] if math.isfinite(stat["value"]) else np.nan
    figure = Figure(figsize=(6.4, 4.8))
    axis = figure.add_subplot()
    image = axis.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    axis.set_xticks(range(len(magnitudes)), [f"{v:.3g}" for v in magnitudes], rotation=45)
    axis.set_yticks(range(len(speeds)), [f"{v:.3g}" for v in speeds])
    axis.set_xlabel("fault magnitude (fault unit)")
    axis.set_ylabel("speed [m/s]")
    axis.set_title("detection delay median [s] (blank: never detected)")
    figure.colorbar(image, ax=axis, label="s")
    figure.tight_layout()
    _save(figure, path)
    return True


def _first_numeric_axis(campaign: Campaign) -> str | None:
    numeric = [axis for axis in campaign.axes if AXES[axis][0] == "number"]
    return "fault_magnitude" if "fault_magnitude" in numeric else (numeric[0] if numeric else None)


def plot_isolation(runs: list[tuple[dict, Digest]], axis_name: str | None, path: Path) -> bool:
    """Isolation rate (Wilson interval) over ``axis_name``; False without that axis or injections."""
    if axis_name is None or not runs:
        return False
    levels, index = _levels([cell[axis_name] for cell, _ in runs])
    counts = [[0, 0] for _ in levels]                       # isolated, injections
    for (_, run), level in zip(runs, index):
        for fault in _faults(run):
            counts[level][0] += fault["isolated"]
            counts[level][1] += 1
    rates = [proportion(isolated, injections) for isolated, injections in counts]
    if all(rate is None for rate in rates):
        return False
    x = [level for level, rate in zip(levels, rates) if rate is not None]
    kept = [rate for rate in rates if rate is not None]
    value = np.array([r["value"] for r in kept])
    errors = np.array([[r["value"] - r["low"] for r in kept], [r["high"] - r["value"] for r in kept]])
    figure = Figure(figsize=(6.4, 4.0))
    axis = figure.add_subplot()
    axis.errorbar(x, value, yerr=errors, marker="o", capsize=3)
    axis.set_ylim(-0.02, 1.02)
    axis.set_xlabel(axis_name)
    axis.set_ylabel("isolation rate (95 % Wilson)")
    axis.grid(True, alpha=0.3)
    figure.tight_layout()
    _save(figure, path)
    return True


def roc_points(runs: list[tuple[dict, Digest]], seed: int) -> list[dict]:
    """Per ``false_alarms_per_hour`` value: measured event rates per hour and detection delay median."""
    if not runs or "false_alarms_per_hour" not in runs[0][0]:
        return []
    points = []
    for (threshold,), group in sorted(_pooled(runs, ("false_alarms_per_hour",)).items()):
        records = [as_record(run) for run in group]
        hours = sum(r["metrics"]["duration_s"] for r in records) / 3600.0
        points.append({
            "false_alarms_per_hour": threshold,
            "non_ok_episodes_per_h": poisson_rate(sum(len(r["metrics"]["non_ok_episodes"]) for r in records), hours),
            "false_alarms_per_h": poisson_rate(sum(r["metrics"]["false_alarms"] for r in records), hours),
            "detection_median_s": quantile_ci(_delays(records, "detection_delay_s"), 0.5, seed),
        })
    return points


def plot_roc(points: list[dict], path: Path) -> bool:
    """The trade-off of :func:`roc_points`; False when there is no threshold sweep."""
    usable = [p for p in points if p["detection_median_s"] is not None]
    if len(usable) < 2:
        return False
    figure = Figure(figsize=(6.4, 4.4))
    axis = figure.add_subplot()
    delay = [p["detection_median_s"]["value"] for p in usable]
    for key, label in (("non_ok_episodes_per_h", "non-ok episodes (detections without fault)"),
                       ("false_alarms_per_h", "confirmed false alarms")):
        rate = [p[key]["value"] for p in usable]
        axis.plot(rate, delay, marker="o", label=label)
    for p, d in zip(usable, delay):
        axis.annotate(f"{p['false_alarms_per_hour']:g}/h", (p["non_ok_episodes_per_h"]["value"], d),
                      fontsize=7, xytext=(3, 3), textcoords="offset points")
    axis.set_xlabel("measured events per hour")
    axis.set_ylabel("detection delay median [s]")
    axis.set_title("threshold sweep: declared false_alarms_per_hour")
    axis.legend(fontsize=8)
    axis.grid(True, alpha=0.3)
    figure.tight_layout()
    _save(figure, path)
    return True


def _show(stat: dict | None, scale: float = 1.0, digits: int = 3) -> str:
    if stat is None:
        return "-"

    def one(value: float) -> str:
        return "never" if math.isinf(value) else f"{value * scale:.{digits}f}"

    return f"{one(stat['value'])} [{one(stat['low'])}, {one(stat['high'])}]"


def _cell_text(cell: dict, keys: list[str]) -> str:
    return ", ".join(f"{key}={cell[key]:g}" if isinstance(cell[key], float) else f"{key}={cell[key]}"
                     for key in keys) or "all runs"


def markdown(campaign: Campaign, cells: list[dict], drawn: dict[str, bool], verdicts: list[dict], runs: int) -> str:
    """The text of ``report.md``."""
    keys = list(cells[0]["cell"]) if cells else []
    varying = [key for key in keys if len({json.dumps(c["cell"][key]) for c in cells}) > 1]
    fixed = _cell_text(cells[0]["cell"], [key for key in keys if key not in varying]) if cells else "-"
    lines = [f"# Campaign `{campaign.name}`", "", campaign.description or "", "",
             f"{runs} runs from `{campaign.source}`; axes: {', '.join(campaign.axes)}; periods "
             f"{', '.join(f'{p:g}' for p in campaign.periods_s)} s; seeds 1..{campaign.replicates}. "
             f"Intervals are 95 %: Wilson for rates, exact Poisson for events per hour, seeded bootstrap "
             f"({campaign.seed}) for quantiles; 'never' = a quantile in the misses.", "",
             f"Same in every cell: {fixed}.", "",
             "| cell | runs | detected | det. median [s] | det. p90 [s] | isolated | iso. median [s] | "
             "rmse median [%] | false alarms /h | non-ok /h |", "|" + "---|" * 10]
    for c in cells:
        lines.append(f"| {_cell_text(c['cell'], varying)} | {c['runs']} | {_show(c['detection_rate'], digits=2)} | "
                     f"{_show(c['detection_median_s'])} | {_show(c['detection_p90_s'])} | "
                     f"{_show(c['isolation_rate'], digits=2)} | {_show(c['isolation_median_s'])} | "
                     f"{_show(c['rmse_median'], 100, 1)} | {_show(c['false_alarms_per_h'], digits=1)} | "
                     f"{_show(c['non_ok_episodes_per_h'], digits=1)} |")
    lines.append("")
    for name, title, needs in (("detection_heatmap", "Detection delay over magnitude × speed",
                                "axes fault_magnitude and speed_m_s"),
                               ("isolation_rate", "Isolation rate", "a numeric axis with injected faults"),
                               ("roc", "False alarms / detection delay over the threshold sweep",
                                "a false_alarms_per_hour axis with two or more values")):
        lines += [f"## {title}", ""]
        lines.append(f"![{name}]({name}.png)" if drawn[name] else f"Not drawn: it needs {needs}.")
        lines.append("")
    if verdicts:
        lines += ["## Targets", "", "```", *map(format_verdict, verdicts), "```", "", verdict_counts(verdicts) + "."]
    return "\n".join(lines) + "\n"


def stored_runs(store: CampaignStore, specs: list[RunSpec]) -> list[tuple[dict, Digest]]:
    """``(cell, digest)`` of every run of ``specs`` the store holds, in the order of ``specs``.

    The records are streamed (:meth:`CampaignStore.iter_metrics`) and each is cut to its
    :func:`digest` as it is read; a run the store holds twice counts once.
    """
    positions: dict[str, list[int]] = {}
    for position, spec in enumerate(specs):
        positions.setdefault(spec.run_id, []).append(position)
    found: dict[int, Digest] = {}
    for run_id, text in store.iter_metrics():
        if run_id in positions and positions[run_id][0] not in found:
            run = digest(json.loads(text))
            for position in positions[run_id]:
                found[position] = run
    return [(specs[position].cell, found[position]) for position in sorted(found)]


def _cell_statistics(runs: list[tuple[dict, Digest]], seed: int) -> list[dict]:
    """:func:`~sbwsim.campaignstats.cell_statistics` per cell, one cell's records rebuilt at a time."""
    return [cell_statistics(cell, [as_record(run) for run in group], seed) for cell, group in group_cells(runs)]


def _verdicts(campaign: Campaign, runs: list[tuple[dict, Digest]]) -> list[dict]:
    """The targets' verdicts over the runs of the targets' scenarios and periods (the rows of the others
    are never looked at: :func:`~sbwsim.quality.summarize` makes each (scenario, period) row from its own runs)."""
    if not campaign.targets:
        return []
    wanted = [(target.scenario, target.period_s) for target in campaign.targets]
    records = [as_record(run) for _, run in runs
               if any(run[0] == scenario and math.isclose(run[1], period) for scenario, period in wanted)]
    return evaluate(campaign.targets, summarize(records))


def write_report(store: CampaignStore, campaign: Campaign, specs: list[RunSpec]) -> Path:
    """Write ``report.md``, ``cells.json`` and the plots of the runs of ``specs`` in ``store``; return the md path."""
    runs = stored_runs(store, specs)
    directory = store.directory / REPORT_DIR
    directory.mkdir(parents=True, exist_ok=True)
    cells = _cell_statistics(runs, campaign.seed)
    drawn = {"detection_heatmap": plot_heatmap(runs, directory / "detection_heatmap.png", campaign.seed),
             "isolation_rate": plot_isolation(runs, _first_numeric_axis(campaign), directory / "isolation_rate.png")}
    points = roc_points(runs, campaign.seed)
    drawn["roc"] = plot_roc(points, directory / "roc.png")
    verdicts = _verdicts(campaign, runs)
    document = {"campaign": campaign.name, "runs": len(runs), "cells": cells, "roc": points, "targets": verdicts}
    atomic_write_bytes(directory / "cells.json", (json.dumps(jsonable(document), indent=1) + "\n").encode())
    path = directory / "report.md"
    atomic_write_bytes(path, markdown(campaign, cells, drawn, verdicts, len(runs)).encode())
    return path


def build_parser() -> OneLineArgumentParser:
    """Return the ``python -m sbwsim.campaignreport`` argument parser."""
    parser = OneLineArgumentParser(prog=PROG, description="Rewrite the report of a campaign's store.")
    parser.add_argument("campaign", metavar="CAMPAIGN.toml", help="the campaign file")
    parser.add_argument("directory", metavar="DIR", type=Path, help="the campaign's store (its output directory)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``python -m sbwsim.campaignreport CAMPAIGN.toml DIR``: rewrite the report of a store."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    campaign = load_campaign(args.campaign)
    print(write_report(CampaignStore(args.directory), campaign, expand(campaign)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
