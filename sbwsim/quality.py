"""``sbw-quality [--quick] [--seeds N] [--periods S,S] [--scenarios A,B] [--json PATH] [--jobs J]``.

Benchmarks detection, isolation and reconstruction: each scenario with and without noise (its
``-clean`` twin), seeds 1..N, each period, in a process pool.  Prints a row per (scenario,
period, fault) and a PASS/FAIL/SKIP line per :data:`TARGETS` entry; writes all of it with the
raw per-run metrics to JSON.  Exit 0 even when targets fail; 2 on a bad flag or scenario.

A run that never detects (isolates) a fault counts as an infinite delay: a delay median (p90)
is None ("never", JSON ``null``) once over half (10 %) of the runs missed it.  ``rmse_rel``
statistics are over the isolated runs only.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import math
import os
import platform
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import list_scenarios, load_scenario
from sbwbus.errors import ConfigError
from sbwsim.cli import OneLineParser, StderrProgress, check_period, name_list, period_list, positive_int
from sbwsim.lockstep import Trace, run_lockstep

DEFAULT_SCENARIOS = ("paper-fig6", "paper-fig8", "paper-fig9-11", "yaw-rate-step", "steering-angle-step",
                     "yaw-rate-ramp", "damping-step", "ill-posed-caf-delta-bias", "no-fault-60s")
QUICK_SCENARIOS = ("yaw-rate-step", "steering-angle-step", "paper-fig8")
DEFAULT_PERIODS, DEFAULT_SEEDS, QUICK_SEEDS = (0.01, 0.001), 20, 3


@dataclasses.dataclass(frozen=True)
class Target:
    """One acceptance target: ``statistic op limit`` for the summary rows of (scenario, period).

    ``fault=None``: every fault row of the scenario must meet it; else only that fault's row.
    """

    label: str
    scenario: str
    period_s: float
    statistic: str
    op: str
    limit: float
    fault: str | None = None


_STEP, _FIG8, _FIG9, _ILL = "sensor step", "paper-fig8", "paper-fig9-11", "ill-posed-caf-delta-bias"
#: The acceptance targets: 10 ms and reference noise, except the 1 ms ``-clean`` ones.
TARGETS = tuple(Target(*row) for row in (
    (f"{_STEP} detection", "yaw-rate-step", 0.01, "detection_p90", "<=", 0.15),
    (f"{_STEP} isolation", "yaw-rate-step", 0.01, "isolation_rate", ">=", 1.0),
    (f"{_STEP} reconstruction", "yaw-rate-step", 0.01, "rmse_median", "<=", 0.05),
    (f"{_STEP} detection", "steering-angle-step", 0.01, "detection_p90", "<=", 0.15),
    (f"{_STEP} isolation", "steering-angle-step", 0.01, "isolation_rate", ">=", 1.0),
    (f"{_STEP} reconstruction", "steering-angle-step", 0.01, "rmse_median", "<=", 0.05),
    ("fig8 detection", _FIG8, 0.01, "detection_p90", "<=", 0.6),
    ("fig8 isolation", _FIG8, 0.01, "isolation_rate", ">=", 0.95),
    ("fig8 reconstruction", _FIG8, 0.01, "rmse_median", "<=", 0.10),
    ("fig9-11 detection", _FIG9, 0.01, "detection_p90", "<=", 0.6),
    ("fig9-11 both isolated before end", _FIG9, 0.01, "isolation_rate", ">=", 1.0),
    ("fig9-11 yaw-rate reconstruction", _FIG9, 0.01, "rmse_median", "<=", 0.15, "yaw_rate_sensor"),
    ("fig9-11 damping reconstruction", _FIG9, 0.01, "rmse_median", "<=", 0.10, "damping"),
    ("no-fault false alarms /min", "no-fault-60s", 0.01, "false_alarms_per_min", "<=", 0.1),
    ("ill-posed: C_af or delta confirmed alone [s]", _ILL, 0.01, "confirmed_alone_s", "<=", 0.0),
    ("ill-posed: not isolable reported", _ILL, 0.01, "not_isolable_rate", ">=", 1.0),
    ("1 ms clean detection", "yaw-rate-step-clean", 0.001, "detection_p90", "<=", 0.1),
    ("1 ms clean detection", "steering-angle-step-clean", 0.001, "detection_p90", "<=", 0.1),
    ("1 ms clean detection", f"{_FIG8}-clean", 0.001, "detection_p90", "<=", 0.1),
    ("1 ms clean detection", f"{_FIG9}-clean", 0.001, "detection_p90", "<=", 0.1),
    ("1 ms clean fig8 reconstruction", f"{_FIG8}-clean", 0.001, "rmse_median", "<=", 0.03),
    ("1 ms clean fig9-11 damping", f"{_FIG9}-clean", 0.001, "rmse_median", "<=", 0.02, "damping"),
    ("1 ms clean fig9-11 yaw-rate triangle", f"{_FIG9}-clean", 0.001, "rmse_median", "<=", 0.10,
     "yaw_rate_sensor"),
))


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


def confirmed_alone_s(trace: Trace) -> dict[str, float]:
    """Per injected fault: time [s] it was the only confirmed one among ≥ 2 simultaneously active faults."""
    active = {name: np.zeros(trace.time_s.size, dtype=bool) for name in FAULT_NAMES}
    for fault in trace.scenario.faults:
        active[fault.target] |= (trace.time_s >= fault.start_s) & (trace.time_s < fault.end_s)
    overlap = np.sum([active[name] for name in FAULT_NAMES], axis=0) >= 2
    confirmed = {name: (trace.states[name] == FaultState.CONFIRMED) & active[name] for name in FAULT_NAMES}
    result = {}
    for name in dict.fromkeys(fault.target for fault in trace.scenario.faults):
        others = np.any([confirmed[other] for other in FAULT_NAMES if other != name], axis=0)
        result[name] = round(float(np.count_nonzero(overlap & confirmed[name] & ~others)) * trace.period_s, 6)
    return result


def run_one(source: str, period_s: float, seed: int) -> dict:
    """Run one scenario (name or path) at ``period_s`` with ``seed``; return its raw record."""
    trace = run_lockstep(source, period_s, seed=seed)
    noise = any(dataclasses.astuple(trace.scenario.noise))
    return {"scenario": trace.scenario.name, "source": source, "period_s": period_s, "seed": seed,
            "noise": noise, "metrics": trace.metrics(), "confirmed_alone_s": confirmed_alone_s(trace)}


def quantile(values: list[float], q: float) -> float | None:
    """Linear-interpolation quantile (numpy's default) that copes with ``inf``; None if empty."""
    xs = sorted(values)
    if not xs:
        return None
    position = q * (len(xs) - 1)
    low, high = xs[math.floor(position)], xs[math.ceil(position)]
    return low if low == high else low + (high - low) * (position - math.floor(position))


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
        fa = float(np.mean([run["metrics"]["false_alarms_per_min"] for run in runs]))
        names = list(dict.fromkeys(f["target"] for run in runs for f in run["metrics"]["faults"])) or [None]
        for name in names:
            faults = [f for run in runs for f in run["metrics"]["faults"] if f["target"] == name]
            not_isolable = sum(1 for run in runs if any(
                name is None or name in episode["candidates"] for episode in run["metrics"]["not_isolable"]))
            rmse = [f["rmse_rel"] for f in faults if f["rmse_rel"] is not None]
            isolated = sum(1 for f in faults if f["isolated"])
            rows.append({
                "scenario": scenario, "period_s": period, "noise": runs[0]["noise"], "fault": name,
                "runs": len(runs), "injections": len(faults),
                "detection_median": _delay(faults, "detection_delay_s", 0.5),
                "detection_p90": _delay(faults, "detection_delay_s", 0.9),
                "isolated": isolated, "isolation_rate": isolated / len(faults) if faults else None,
                "isolation_median": _delay(faults, "isolation_delay_s", 0.5),
                "rmse_median": quantile(rmse, 0.5), "rmse_p90": quantile(rmse, 0.9),
                "false_alarms_per_min": fa, "not_isolable": not_isolable,
                "not_isolable_rate": not_isolable / len(runs),
                "confirmed_alone_s": max((run["confirmed_alone_s"].get(name, 0.0) for run in runs), default=0.0),
            })
    return rows


def evaluate(targets: tuple[Target, ...], rows: list[dict]) -> list[dict]:
    """Compare ``rows`` with ``targets``: verdict PASS, FAIL or SKIP (not run) per target."""
    results = []
    for target in targets:
        matching = [row for row in rows if row["scenario"] == target.scenario
                    and math.isclose(row["period_s"], target.period_s)
                    and (target.fault is None or row["fault"] == target.fault)]
        values = [row[target.statistic] for row in matching]
        if not matching:
            verdict = "SKIP"
        elif any(v is None for v in values):
            verdict = "FAIL"
        else:
            ok = all(v <= target.limit if target.op == "<=" else v >= target.limit for v in values)
            verdict = "PASS" if ok else "FAIL"
        results.append(dict(dataclasses.asdict(target), verdict=verdict,
                            values={str(row["fault"]): row[target.statistic] for row in matching}))
    return results


def _cell(value: float | None, scale: float = 1.0, digits: int = 3, missing: str = "-") -> str:
    return missing if value is None else f"{value * scale:.{digits}f}"


def format_table(rows: list[dict]) -> str:
    """The summary table as text (delays in s, rmse in %, rates as count/runs)."""
    head = ("scenario", "period", "noise", "fault", "det_med", "det_p90", "isolated", "iso_med",
            "rmse_med%", "rmse_p90%", "FA/min", "not_isol")
    lines = [head]
    for r in rows:
        never = "never" if r["fault"] else "-"
        lines.append((r["scenario"], f"{r['period_s'] * 1000:g}ms", "yes" if r["noise"] else "no",
                      r["fault"] or "-", _cell(r["detection_median"], missing=never),
                      _cell(r["detection_p90"], missing=never), f"{r['isolated']}/{r['injections']}",
                      _cell(r["isolation_median"], missing=never),
                      _cell(r["rmse_median"], 100, 1), _cell(r["rmse_p90"], 100, 1),
                      f"{r['false_alarms_per_min']:.2f}", f"{r['not_isolable']}/{r['runs']}"))
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(line, widths)).rstrip() for line in lines)


def format_verdict(result: dict) -> str:
    """One PASS/FAIL/SKIP line of an :func:`evaluate` result."""
    values = ", ".join(f"{k}={_cell(v, digits=3)}" for k, v in result["values"].items()) or "not run"
    return (f"{result['verdict']}  {result['label']}: {result['scenario']} @ {result['period_s'] * 1000:g} ms "
            f"{result['statistic']} {result['op']} {result['limit']:g}: {values}")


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
    parser = OneLineParser(prog="sbw-quality", description="Benchmark the ECU over scenarios, seeds and periods.")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_SEEDS} seeds, 10 ms, scenarios {','.join(QUICK_SCENARIOS)}")
    parser.add_argument("--seeds", type=positive_int, metavar="N", help=f"seeds 1..N (default {DEFAULT_SEEDS})")
    parser.add_argument("--periods", type=period_list, metavar="S,S",
                        help="ECU periods [s] (default 0.01,0.001)")
    parser.add_argument("--scenarios", type=name_list, metavar="A,B",
                        help="scenario names or paths (each also runs its -clean twin)")
    parser.add_argument("--json", type=Path, default=Path("out/quality.json"), metavar="PATH",
                        help="JSON report (default out/quality.json)")
    parser.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, metavar="J",
                        help="worker processes (default: CPU count)")
    return parser


def run_all(sources: list[str], periods: tuple[float, ...], seeds: int, jobs: int) -> list[dict]:
    """Run every (source, period, seed) in a process pool; records in that order."""
    tasks = [(source, period, seed) for source in sources for period in periods for seed in range(1, seeds + 1)]
    progress = StderrProgress(f"sbw-quality: {len(tasks)} runs", sys.stderr)
    records: dict[tuple, dict] = {}
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=jobs)
    try:
        futures = {pool.submit(run_one, *task): task for task in tasks}
        for future in concurrent.futures.as_completed(futures):
            records[futures[future]] = future.result()
            progress(len(records) / len(tasks))
    finally:
        pool.shutdown(wait=True, cancel_futures=True)   # on an error: do not run what is left
    return [records[task] for task in tasks]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sbw-quality``; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(argv)
    seeds = args.seeds or (QUICK_SEEDS if args.quick else DEFAULT_SEEDS)
    periods = args.periods or ((0.01,) if args.quick else DEFAULT_PERIODS)
    sources = expand_scenarios(list(args.scenarios or (QUICK_SCENARIOS if args.quick else DEFAULT_SCENARIOS)))
    started = time.perf_counter()
    try:
        for source in sources:
            load_scenario(source)
        for period in periods:
            check_period(period, flag="--periods")
        records = run_all(sources, periods, seeds, args.jobs)
    except ConfigError as error:
        print(f"sbw-quality: {error}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - started
    rows = summarize(records)
    results = evaluate(TARGETS, rows)
    print(format_table(rows), "", *map(format_verdict, results), sep="\n")
    passed, failed, skipped = (sum(r["verdict"] == v for r in results) for v in ("PASS", "FAIL", "SKIP"))
    print(f"\n{passed} passed, {failed} failed, {skipped} skipped; "
          f"{len(records)} runs in {wall:.1f} s with {args.jobs} jobs -> {args.json}")
    machine = {"platform": platform.platform(), "python": platform.python_version(), "cpu_count": os.cpu_count()}
    document = {"command": shlex.join(["sbw-quality", *argv]), "git_commit": git_commit(), "machine": machine,
                "wall_time_s": round(wall, 3), "jobs": args.jobs, "seeds": list(range(1, seeds + 1)),
                "periods_s": list(periods), "scenarios": sources, "summary": rows, "targets": results,
                "runs": records}
    try:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(document, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    except OSError as error:
        print(f"sbw-quality: --json = {str(args.json)!r}: cannot write: {error.strerror}", file=sys.stderr)
        return 2
    return 0

