"""``sbw-quality [--quick] [--seeds N] [--periods S,S] [--scenarios A,B] [--json PATH] [--jobs J]``
and ``sbw-quality --mismatch-sweep [--sweep-duration S] [--sweep-seeds N] [--periods S,S] ...``.

Benchmarks detection, isolation, reconstruction, clearing and false alarms: each scenario with
and without noise (its ``-clean`` twin), seeds 1..N, each period.  The suite is a campaign: its
scenarios, seeds, periods and :data:`TARGETS` are the shipped campaign file
``sbwsim/campaigns/quality.toml`` (:data:`QUALITY_CAMPAIGN`; ``--quick`` is its ``[quick]``
table), the flags override them, and the runs go through the campaign engine
(:func:`sbwsim.campaignrun.execute`) on a loopback Dask ``LocalCluster`` of ``--jobs`` worker
processes, stored in a temporary directory -- the same runner as ``sbw-campaign``.  Prints a
row per (scenario, period, fault) and a PASS/FAIL/SKIP (INFO for report-only) line per
:data:`TARGETS` entry, each value next to its bound; writes all of it with the raw per-run
metrics to JSON.  Exit 0 even when targets fail; 2 on a bad flag, scenario or ``--json`` (one line
``sbw-quality: error: ...`` on stderr, :func:`sbwbus.shell.run_main`).

A run that never detects (isolates, clears) a fault counts as an infinite delay: a delay median
(p90) is None ("never", JSON ``null``) once over half (10 %) of the runs missed it.  Clearing
statistics leave out injections that end at or after the run end.  ``rmse_rel`` statistics are
over the isolated runs only.

``--mismatch-sweep`` instead drives fault-free (``no-fault-60s`` with ``duration`` and
``speed`` replaced and a ``[mismatch]`` table added) at each speed of :data:`SWEEP_SPEEDS`, for
every sign pattern of ±:data:`SWEEP_FRACTION` on :data:`SWEEP_PARAMETERS`, for seeds 1..N, and
checks :data:`SWEEP_TARGETS` (no confirmed false alarm, no non-ok episode).  Each run's scenario
is a TOML file written to a temporary directory and run by path.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import dataclasses
import itertools
import json
import math
import os
import platform
import shlex
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from plant.scenario import SCENARIO_DIR, list_scenarios, load_scenario
from sbwbus.errors import ConfigError
from sbwbus.shell import OneLineArgumentParser, positive_int, positive_seconds, run_main
from sbwsim.campaigncluster import campaign_client
from sbwsim.campaignrun import Progress, execute, fair_batch_size
from sbwsim.campaignstats import quantile
from sbwsim.campaignspec import (Campaign, RunSpec, Target, expand, load_campaign, run_body, run_id,
                                 scenario_table, specs_digest)
from sbwsim.campaignstore import CampaignStore
from sbwsim.cli import check_period, name_list, period_list
from sbwsim.virtualsensors import format_virtual, summarize_virtual

PROG = "sbw-quality"
#: The shipped campaign file of the suite: scenarios (with their -clean twins), seeds, periods,
#: ``[quick]`` and the ``[[target]]`` table.
QUALITY_CAMPAIGN = Path(__file__).resolve().parent / "campaigns" / "quality.toml"
_QUALITY = load_campaign(QUALITY_CAMPAIGN)
_QUICK = _QUALITY.with_quick()


def _named(campaign: Campaign) -> tuple[str, ...]:
    """The campaign's scenarios without their ``-clean`` twins (the flags' form)."""
    return tuple(name for axis, names in campaign.grid if axis == "scenario" for name in names
                 if not name.endswith("-clean"))


DEFAULT_SCENARIOS, QUICK_SCENARIOS = _named(_QUALITY), _named(_QUICK)
DEFAULT_PERIODS, DEFAULT_SEEDS, QUICK_SEEDS = _QUALITY.periods_s, _QUALITY.replicates, _QUICK.replicates
#: The acceptance targets (``[[target]]`` of :data:`QUALITY_CAMPAIGN`): 10 ms and reference noise
#: (20 seeds), except the 1 ms ``-clean`` ones.
TARGETS: tuple[Target, ...] = _QUALITY.targets
#: Scenarios of :data:`DEFAULT_SCENARIOS` with a fault that ends before the run end (clearing,
#: flapping and stale-confirmation targets).
FAULT_SCENARIOS = ("paper-fig8", "paper-fig9-11", "yaw-rate-step", "steering-angle-step", "yaw-rate-ramp",
                   "damping-step", "ill-posed-caf-delta-bias")
#: Fault-free scenarios of :data:`DEFAULT_SCENARIOS` (false-alarm targets).
FAULT_FREE_SCENARIOS = ("no-fault-60s", "paper-fig6")
#: ``--mismatch-sweep``: speeds [m/s], swept parameters (``[mismatch]`` keys), fraction, base.
SWEEP_SPEEDS = (5.0, 10.0, 15.0)
SWEEP_PARAMETERS = ("mass", "yaw_inertia", "front_cornering_stiffness", "rear_cornering_stiffness")
SWEEP_FRACTION = 0.05
SWEEP_BASE = SCENARIO_DIR / "no-fault-60s.toml"
SWEEP_DURATION_S, SWEEP_SEEDS, SWEEP_SCENARIO = 120.0, 3, "mismatch-sweep"
def sweep_targets(periods: tuple[float, ...] = (0.01,)) -> tuple[Target, ...]:
    """The sweep's targets per period, on its summary row (totals over all its runs): 0 and 0."""
    return tuple(target for period in periods for target in (
        Target("mismatch sweep: confirmed false alarms, all runs", SWEEP_SCENARIO, period, "false_alarms", "<=", 0),
        Target("mismatch sweep: non-ok episodes, all runs", SWEEP_SCENARIO, period, "non_ok_episodes", "<=", 0)))


#: The sweep's targets at the default period.
SWEEP_TARGETS = sweep_targets()


def expand_scenarios(names: list[str]) -> list[str]:
    """Each name or path followed by its ``-clean`` twin when that exists (duplicates dropped)."""
    shipped = set(list_scenarios())
    out: list[str] = []
    for name in names:
        out.append(name)
        if name.endswith("-clean") or name.endswith("-clean.toml"):
            continue
        if name in shipped and f"{name}-clean" in shipped:
            out.append(f"{name}-clean")
        elif name.endswith(".toml") and Path(name[:-5] + "-clean.toml").is_file():
            out.append(name[:-5] + "-clean.toml")
    return list(dict.fromkeys(out))


def _delay(faults: list[dict], key: str, q: float) -> float | None:
    """Quantile ``q`` of the delays ``key``; a missing delay counts as infinite, an infinite result is None."""
    value = quantile([math.inf if f[key] is None else f[key] for f in faults], q)
    return None if value is None or math.isinf(value) else value


def summarize(records: list[dict]) -> list[dict]:
    """One row per (scenario, period, fault) of the raw run ``records`` (fault None: no fault)."""
    groups: dict[tuple[str, float], list[dict]] = {}
    for record in records:
        groups.setdefault((record["scenario"], record["period_s"]), []).append(record)
    rows = []
    for (scenario, period), runs in groups.items():
        metrics = [run["metrics"] for run in runs]
        fa = float(np.mean([m["false_alarms_per_min"] for m in metrics]))
        run_level = {
            "false_alarms_per_min": fa,
            "false_alarms": sum(m["false_alarms"] for m in metrics),
            "non_ok_episodes": sum(len(m["non_ok_episodes"]) for m in metrics),
            "non_ok_episodes_per_min": float(np.mean([m["non_ok_episodes_per_min"] for m in metrics])),
            "non_ok_time_s": round(sum(m["non_ok_time_s"] for m in metrics), 6),
        }
        names = list(dict.fromkeys(f["target"] for m in metrics for f in m["faults"])) or [None]
        for name in names:
            faults = [f for m in metrics for f in m["faults"] if f["target"] == name]
            clearable = [f for f in faults if not f["ends_after_run"]]
            not_isolable = sum(1 for m in metrics if any(
                name is None or name in episode["candidates"] for episode in m["not_isolable"]))
            rmse = [f["rmse_rel"] for f in faults if f["rmse_rel"] is not None]
            isolated = sum(1 for f in faults if f["isolated"])
            rows.append({
                "scenario": scenario, "period_s": period, "noise": runs[0]["noise"], "fault": name,
                "runs": len(runs), "injections": len(faults),
                "detection_median": _delay(faults, "detection_delay_s", 0.5),
                "detection_p90": _delay(faults, "detection_delay_s", 0.9),
                "isolated": isolated, "isolation_rate": isolated / len(faults) if faults else None,
                "isolation_median": _delay(faults, "isolation_delay_s", 0.5),
                "isolation_p90": _delay(faults, "isolation_delay_s", 0.9),
                "clear_measured": len(clearable),
                "clear_median": _delay(clearable, "clear_delay_s", 0.5),
                "clear_p90": _delay(clearable, "clear_delay_s", 0.9),
                "max_cycles": max((f["cycles"] for f in faults), default=None),
                "max_flaps": max((f["flaps"] for f in faults), default=None),
                "stale": sum(1 for f in faults if f["stale"]),
                "wrong_confirmations": sum(f["wrong_confirmations"] for f in faults),
                "rmse_median": quantile(rmse, 0.5), "rmse_p90": quantile(rmse, 0.9),
                **run_level, "not_isolable": not_isolable,
                "not_isolable_rate": not_isolable / len(runs),
                "confirmed_alone_s": max((run["confirmed_alone_s"].get(name, 0.0) for run in runs), default=0.0),
            })
    return rows


def evaluate(targets: tuple[Target, ...], rows: list[dict]) -> list[dict]:
    """Compare ``rows`` with ``targets``: verdict PASS, FAIL, INFO (``op="report"``) or SKIP.

    SKIP: no row of that scenario and period, or the rows lack the statistic (an older report).
    A None value (a delay that is infinite, a statistic with nothing to average) fails.
    """
    results = []
    for target in targets:
        matching = [row for row in rows if row["scenario"] == target.scenario
                    and math.isclose(row["period_s"], target.period_s)
                    and (target.fault is None or row["fault"] == target.fault)]
        present = bool(matching) and all(target.statistic in row for row in matching)
        values = [row.get(target.statistic) for row in matching]
        if not present:
            verdict = "SKIP"
        elif target.op == "report":
            verdict = "INFO"
        elif any(v is None for v in values):
            verdict = "FAIL"
        else:
            ok = all(v <= target.limit if target.op == "<=" else v >= target.limit for v in values)
            verdict = "PASS" if ok else "FAIL"
        results.append(dict(dataclasses.asdict(target), verdict=verdict, measured=present,
                            values={str(row["fault"]): row.get(target.statistic) for row in matching}))
    return results


def _cell(value: float | None, scale: float = 1.0, digits: int = 3, missing: str = "-") -> str:
    return missing if value is None else f"{value * scale:.{digits}f}"


def _count(value: int | None) -> str:
    return "-" if value is None else str(value)


def format_table(rows: list[dict]) -> str:
    """The summary table as text (delays in s, rmse in %, rates as count/runs).

    Columns missing from a row (a report written before they existed) show as ``n/a``.
    """
    head = ("scenario", "period", "noise", "fault", "det_med", "det_p90", "isolated", "iso_med", "iso_p90",
            "clr_p90", "cycles", "stale", "rmse_med%", "rmse_p90%", "FA/min", "NOK/min", "not_isol")
    lines = [head]
    for r in rows:
        never = "never" if r["fault"] else "-"
        clear_never = "never" if r.get("clear_measured") else "-"

        def new(key: str, text, r: dict = r) -> str:
            return text(r[key]) if key in r else "n/a"

        lines.append((r["scenario"], f"{r['period_s'] * 1000:g}ms", "yes" if r["noise"] else "no",
                      r["fault"] or "-", _cell(r["detection_median"], missing=never),
                      _cell(r["detection_p90"], missing=never), f"{r['isolated']}/{r['injections']}",
                      _cell(r["isolation_median"], missing=never),
                      new("isolation_p90", lambda v, never=never: _cell(v, missing=never)),
                      new("clear_p90", lambda v, never=clear_never: _cell(v, missing=never)),
                      new("max_cycles", _count), new("stale", _count),
                      _cell(r["rmse_median"], 100, 1), _cell(r["rmse_p90"], 100, 1),
                      f"{r['false_alarms_per_min']:.2f}", new("non_ok_episodes_per_min", lambda v: f"{v:.2f}"),
                      f"{r['not_isolable']}/{r['runs']}"))
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in lines)


def format_verdict(result: dict) -> str:
    """One PASS/FAIL/INFO/SKIP line of an :func:`evaluate` result: the values next to the bound."""
    if not result["values"]:
        values = "not run"
    elif not result.get("measured", True):
        values = "not in report"
    else:
        values = ", ".join(f"{k}={_cell(v, digits=3, missing='none')}" for k, v in result["values"].items())
    bound = "" if result["op"] == "report" else f" {result['op']} {result['limit']:g}"
    return (f"{result['verdict']}  {result['label']}: {result['scenario']} @ {result['period_s'] * 1000:g} ms "
            f"{result['statistic']}{bound}: {values}")


def verdict_counts(results: list[dict]) -> str:
    """``"P passed, F failed, S skipped"`` (and ``", I reported"`` when there are INFO lines)."""
    count = {v: sum(r["verdict"] == v for r in results) for v in ("PASS", "FAIL", "SKIP", "INFO")}
    text = f"{count['PASS']} passed, {count['FAIL']} failed, {count['SKIP']} skipped"
    return text + (f", {count['INFO']} reported" if count["INFO"] else "")


# ------------------------------------------------------------------------------ mismatch sweep

@dataclasses.dataclass(frozen=True)
class SweepRun:
    """One run of the mismatch sweep: its scenario as TOML text (``[mismatch]`` included)."""

    name: str
    speed_m_per_s: float
    signs: tuple[int, ...]
    seed: int
    duration_s: float
    mismatch: dict[str, float]
    toml: str

    @property
    def pattern(self) -> str:
        """The signs as ``+``/``-`` in the order of :data:`SWEEP_PARAMETERS`, e.g. ``+-+-``."""
        return _pattern(self.signs)

    @property
    def filename(self) -> str:
        return f"{self.name}-seed{self.seed}.toml"


def _pattern(signs: tuple[int, ...]) -> str:
    return "".join("+" if sign > 0 else "-" for sign in signs)


def sign_patterns(count: int = len(SWEEP_PARAMETERS)) -> list[tuple[int, ...]]:
    """All ``2**count`` sign patterns, ``(+1, ..., +1)`` first, the last entry varying fastest."""
    return list(itertools.product((1, -1), repeat=count))


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write {value!r} to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)            # a valid TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(item) for item in value) + "]"
    raise ValueError(f"cannot write {value!r} to TOML")


def _is_table_array(value: object) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(item, dict) for item in value)


def toml_text(document: dict) -> str:
    """``document`` (values, nested tables, arrays of tables) as TOML text that ``tomllib`` reads back."""
    return _toml_table(document, "", "") + "\n"


def _toml_table(table: dict, path: str, header: str) -> str:
    lines = ([header] if header else []) + [f"{key} = {_toml_value(value)}" for key, value in table.items()
                                            if not isinstance(value, dict) and not _is_table_array(value)]
    blocks = ["\n".join(lines)] if lines else []
    for key, value in table.items():
        name = f"{path}.{key}" if path else key
        if isinstance(value, dict):
            blocks.append(_toml_table(value, name, f"[{name}]"))
        elif _is_table_array(value):
            blocks += [_toml_table(item, name, f"[[{name}]]") for item in value]
    return "\n\n".join(blocks)


def sweep_runs(duration_s: float = SWEEP_DURATION_S, seeds: int = SWEEP_SEEDS,
               speeds: tuple[float, ...] = SWEEP_SPEEDS, fraction: float = SWEEP_FRACTION,
               base: Path = SWEEP_BASE) -> list[SweepRun]:
    """The sweep's runs, speed-major, then sign pattern, then seed 1..``seeds``.

    Each scenario is ``base`` (fault-free) with ``name``, ``description``, ``duration``,
    ``speed`` and ``seed`` replaced, ``model_mismatch`` dropped and a ``[mismatch]`` table of
    :data:`SWEEP_PARAMETERS`, each ``sign * fraction`` (true = nominal × (1 + value)).
    """
    template = tomllib.loads(Path(base).read_text(encoding="utf-8"))
    template.pop("model_mismatch", None)
    template.pop("fault", None)
    runs = []
    for speed in speeds:
        for signs in sign_patterns():
            mismatch = {key: sign * fraction for key, sign in zip(SWEEP_PARAMETERS, signs)}
            name = f"{SWEEP_SCENARIO}-{speed:g}mps-{_pattern(signs)}"
            described = ", ".join(f"{key} {value:+.0%}" for key, value in mismatch.items())
            for seed in range(1, seeds + 1):
                document = dict(template, name=name, duration=float(duration_s), speed=float(speed), seed=seed,
                                description=f"Fault-free mismatch sweep at {speed:g} m/s: {described}")
                document["mismatch"] = mismatch
                ordered = {key: document.pop(key) for key in ("name", "description", "duration", "speed", "seed")}
                runs.append(SweepRun(name, float(speed), signs, seed, float(duration_s), mismatch,
                                     toml_text({**ordered, **document})))
    return runs


def summarize_sweep(records: list[dict]) -> dict:
    """The sweep report of run ``records`` (each with its ``"sweep"`` entry).

    ``rows``: per run, its confirmed false alarms, non-ok episodes and non-ok time; ``summary``:
    one row per period with the totals (the row :data:`SWEEP_TARGETS` are checked on).
    """
    rows = []
    for record in records:
        metrics, sweep = record["metrics"], record["sweep"]
        rows.append({"scenario": record["scenario"], "period_s": record["period_s"], "seed": record["seed"],
                     "speed_m_per_s": sweep["speed_m_per_s"], "pattern": sweep["pattern"],
                     "false_alarms": metrics["false_alarms"],
                     "non_ok_episodes": len(metrics["non_ok_episodes"]),
                     "non_ok_time_s": metrics["non_ok_time_s"],
                     "non_ok_states": sorted({label for episode in metrics["non_ok_episodes"]
                                              for labels in episode["states"].values() for label in labels})})
    summary = []
    for period in dict.fromkeys(row["period_s"] for row in rows):
        mine = [row for row in rows if row["period_s"] == period]
        summary.append({
            "scenario": SWEEP_SCENARIO, "period_s": period, "fault": None, "runs": len(mine),
            "false_alarms": sum(row["false_alarms"] for row in mine),
            "non_ok_episodes": sum(row["non_ok_episodes"] for row in mine),
            "non_ok_time_s": round(sum(row["non_ok_time_s"] for row in mine), 6),
            "runs_with_false_alarms": sum(1 for row in mine if row["false_alarms"]),
            "runs_with_non_ok_episodes": sum(1 for row in mine if row["non_ok_episodes"]),
        })
    return {"rows": rows, "summary": summary}


def format_sweep(report: dict, flagged_only: bool = False) -> str:
    """The per-run table and the totals of a :func:`summarize_sweep` report as text.

    ``flagged_only``: list only the runs with a confirmed false alarm or a non-ok episode.
    """
    head = ("period", "speed", "m/Iz/Caf/Car", "seed", "confirmed", "non_ok", "non_ok_s", "states")
    lines = [head]
    for r in report["rows"]:
        if flagged_only and not (r["false_alarms"] or r["non_ok_episodes"]):
            continue
        lines.append((f"{r['period_s'] * 1000:g}ms", f"{r['speed_m_per_s']:g}", r["pattern"], str(r["seed"]),
                      str(r["false_alarms"]), str(r["non_ok_episodes"]), f"{r['non_ok_time_s']:.2f}",
                      ",".join(r["non_ok_states"]) or "-"))
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    text = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in lines] if len(lines) > 1 \
        else ["no run with a confirmed false alarm or a non-ok episode"]
    for s in report["summary"]:
        text.append(f"total @ {s['period_s'] * 1000:g} ms: {s['runs']} runs, {s['false_alarms']} confirmed "
                    f"false alarms ({s['runs_with_false_alarms']} runs), {s['non_ok_episodes']} non-ok episodes "
                    f"({s['runs_with_non_ok_episodes']} runs, {s['non_ok_time_s']:.2f} s)")
    return "\n".join(text)


def git_commit() -> str | None:
    """``git rev-parse HEAD`` of the source tree, or None when git or the repository is missing."""
    try:
        done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent,
                              capture_output=True, text=True, check=False)
    except OSError:
        return None
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else None


def build_parser() -> argparse.ArgumentParser:
    """Return the ``sbw-quality`` argument parser."""
    parser = OneLineArgumentParser(prog=PROG, description="Benchmark the ECU over scenarios, seeds and periods.")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_SEEDS} seeds, 10 ms, scenarios {','.join(QUICK_SCENARIOS)}")
    parser.add_argument("--seeds", type=positive_int, metavar="N", help=f"seeds 1..N (default {DEFAULT_SEEDS})")
    parser.add_argument("--periods", type=period_list, metavar="S,S",
                        help="ECU periods [s] (default 0.01,0.001; --mismatch-sweep: 0.01)")
    parser.add_argument("--scenarios", type=name_list, metavar="A,B",
                        help="scenario names or paths (each also runs its -clean twin)")
    parser.add_argument("--json", type=Path, metavar="PATH",
                        help="JSON report (default out/quality.json; --mismatch-sweep: out/mismatch-sweep.json)")
    parser.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, metavar="J",
                        help="worker processes (default: CPU count)")
    sweep = parser.add_argument_group("mismatch sweep")
    sweep.add_argument("--mismatch-sweep", action="store_true",
                       help=f"fault-free drives at {', '.join(f'{v:g}' for v in SWEEP_SPEEDS)} m/s x "
                            f"{2 ** len(SWEEP_PARAMETERS)} sign patterns of +-{SWEEP_FRACTION * 100:g} %% on "
                            f"{', '.join(SWEEP_PARAMETERS)} x seeds; target: 0 confirmed, 0 non-ok episodes")
    sweep.add_argument("--sweep-duration", type=positive_seconds, metavar="S",
                       help=f"duration of each sweep run [s] (default {SWEEP_DURATION_S:g})")
    sweep.add_argument("--sweep-seeds", type=positive_int, metavar="N",
                       help=f"sweep seeds 1..N (default {SWEEP_SEEDS})")
    return parser


def run_specs(specs: list[RunSpec], jobs: int, batch_size: int = _QUALITY.batch_size) -> list[dict]:
    """Run ``specs`` through the campaign engine on ``jobs`` local workers; records in spec order.

    The store is a temporary directory (the JSON report is this command's output).
    """
    with tempfile.TemporaryDirectory(prefix="sbw-quality-") as directory:
        store = CampaignStore.open(Path(directory), {"name": "sbw-quality", "digest": specs_digest(specs)},
                                   resume=False)
        with campaign_client(jobs) as client:
            execute(specs, store, fair_batch_size(len(specs), jobs, batch_size), client,
                    Progress("sbw-quality", len(specs), 0))
        stored = store.records()
    return [json.loads(stored[spec.run_id][1]) for spec in specs]


def run_tasks(tasks: list[tuple[str, float, int]], jobs: int) -> list[dict]:
    """Run every (source, period, seed) task through the campaign engine; records in task order.

    A source is a shipped scenario name or a path (relative to the working directory).
    """
    tables: dict[str, dict] = {}
    specs = []
    for source, period, seed in tasks:
        if source not in tables:
            tables[source] = scenario_table(source, Path.cwd(), source)
        body = run_body(source, tables[source], period, seed)
        specs.append(RunSpec(run_id(body), {"scenario": source, "period_s": period, "seed": seed}, body))
    return run_specs(specs, jobs)


def quality_campaign(sources: list[str], periods: tuple[float, ...], seeds: int, quick: bool = False) -> Campaign:
    """:data:`QUALITY_CAMPAIGN` (its ``[quick]`` variant if ``quick``) with the flags' values."""
    return dataclasses.replace(_QUICK if quick else _QUALITY, grid=(("scenario", tuple(sources)),),
                               replicates=seeds, periods_s=tuple(periods), directory=Path.cwd())


def run_all(sources: list[str], periods: tuple[float, ...], seeds: int, jobs: int) -> list[dict]:
    """Run every (source, period, seed) of the quality campaign with these values; records in that order."""
    return run_specs(expand(quality_campaign(sources, periods, seeds)), jobs)


def run_sweep(runs: list[SweepRun], periods: tuple[float, ...], jobs: int) -> list[dict]:
    """Write each run's TOML to a temporary directory, load it (ConfigError on a bad one), run
    every (run, period) and return the records, each with a ``"sweep"`` entry describing it."""
    with tempfile.TemporaryDirectory(prefix="sbw-mismatch-sweep-") as directory:
        paths = []
        for run in runs:
            path = Path(directory) / run.filename
            path.write_text(run.toml, encoding="utf-8")
            load_scenario(path)
            paths.append(str(path))
        tasks = [(path, period, run.seed) for path, run in zip(paths, runs) for period in periods]
        records = run_tasks(tasks, jobs)
    by_task = iter(records)
    for run in runs:
        for _ in periods:
            record = next(by_task)
            record["source"] = f"<{SWEEP_SCENARIO}>/{run.filename}"
            record["sweep"] = {"speed_m_per_s": run.speed_m_per_s, "pattern": run.pattern,
                               "mismatch": run.mismatch, "duration_s": run.duration_s}
    return records


def _machine() -> dict:
    return {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count()}


def _write_json(path: Path, document: dict) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as error:
        raise ConfigError(f"--json = {str(path)!r}: cannot write: {error.strerror}", "<flag --json>") from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sbw-quality``; returns the exit status."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    if args.mismatch_sweep:
        clash = [flag for flag, value in (("--quick", args.quick), ("--seeds", args.seeds),
                                          ("--scenarios", args.scenarios)) if value]
        if clash:
            raise ConfigError(f"--mismatch-sweep cannot be combined with {', '.join(clash)} (use --sweep-seeds)",
                              "command line")
        return sweep_main(args, argv)
    if args.sweep_duration is not None or args.sweep_seeds is not None:
        raise ConfigError("--sweep-duration and --sweep-seeds need --mismatch-sweep", "command line")
    seeds = args.seeds or (QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    periods = args.periods or ((0.01,) if args.quick else DEFAULT_PERIODS)
    sources = expand_scenarios(list(args.scenarios or (QUICK_SCENARIOS if args.quick else DEFAULT_SCENARIOS)))
    json_path = args.json or Path("out/quality.json")
    started = time.perf_counter()
    for source in sources:
        load_scenario(source)
    for period in periods:
        check_period(period, flag="--periods")
    records = run_all(sources, periods, seeds, args.jobs)
    wall = time.perf_counter() - started
    rows = summarize(records)
    results = evaluate(TARGETS, rows)
    print(format_table(rows), "", *map(format_verdict, results), sep="\n")
    virtual = summarize_virtual(records)
    if virtual:
        print("", "virtual sensors (EcuVirtualSensors) against the plant's truth, rms:", format_virtual(virtual),
              sep="\n")
    print(f"\n{verdict_counts(results)}; {len(records)} runs in {wall:.1f} s with {args.jobs} jobs -> {json_path}")
    document = {"command": shlex.join([PROG, *argv]), "git_commit": git_commit(), "machine": _machine(),
                "wall_time_s": round(wall, 3), "jobs": args.jobs, "seeds": list(range(1, seeds + 1)),
                "periods_s": list(periods), "scenarios": sources, "summary": rows, "targets": results,
                "virtual_sensors": virtual, "runs": records}
    _write_json(json_path, document)
    return 0


def sweep_main(args: argparse.Namespace, argv: list[str]) -> int:
    """``sbw-quality --mismatch-sweep``: run the sweep, print per-run rows, totals and verdicts."""
    periods = args.periods or (0.01,)
    seeds = args.sweep_seeds or SWEEP_SEEDS
    duration = args.sweep_duration or SWEEP_DURATION_S
    json_path = args.json or Path("out/mismatch-sweep.json")
    started = time.perf_counter()
    for period in periods:
        check_period(period, flag="--periods")
    runs = sweep_runs(duration, seeds)
    records = run_sweep(runs, periods, args.jobs)
    wall = time.perf_counter() - started
    report = summarize_sweep(records)
    results = evaluate(sweep_targets(periods), report["summary"])
    print(format_sweep(report), "", *map(format_verdict, results), sep="\n")
    print(f"\n{verdict_counts(results)}; {len(records)} runs in {wall:.1f} s with {args.jobs} jobs -> {json_path}")
    document = {"command": shlex.join([PROG, *argv]), "git_commit": git_commit(), "machine": _machine(),
                "wall_time_s": round(wall, 3), "jobs": args.jobs, "mode": SWEEP_SCENARIO,
                "seeds": list(range(1, seeds + 1)), "periods_s": list(periods),
                "sweep": {"base": SWEEP_BASE.name, "speeds_m_per_s": list(SWEEP_SPEEDS),
                          "parameters": list(SWEEP_PARAMETERS), "fraction": SWEEP_FRACTION,
                          "duration_s": duration, **report},
                "summary": [], "targets": results, "runs": records}
    _write_json(json_path, document)
    return 0
