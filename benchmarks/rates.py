"""``python -m benchmarks.rates [--quick] [--jobs N] [--json PATH] [--doc PATH] [--render-only]``: achieved rates.

The thresholds of the sequential test (:mod:`ecu.fdi.decision`) are derived from the rates
declared in ``ecu/calibration.toml`` ``[decision]``; this Monte-Carlo benchmark measures the rates
the ECU actually achieves, with exact confidence intervals, next to the declared ones.

**False alarms** (``false_alarms_per_hour``, declared: detections in fault-free driving).  At the
product's 1 per hour a fault-free detection is far too rare to be seen in affordable simulation,
so the declared rate is also swept upward (1e2 ... 1e5 per hour): ``h_detect`` drops into the
measurable range and the derivation itself is checked where it can be.  For every declared rate
the ECU core (only ``false_alarms_per_hour`` overridden) drives fault-free runs:

* the shipped fault-free scenarios :data:`FAULT_FREE_SCENARIOS`, several seeds;
* the plant's model mismatch: :data:`MISMATCH_BASE` at :data:`MISMATCH_SPEEDS` with the 16 sign
  patterns of +-5 % on mass, yaw inertia and both cornering stiffnesses
  (:func:`plant.scenario.sign_patterns`); the product's row runs all 48, the others the same
  subset of every :attr:`Plan.mismatch_stride`-th (covering each sign pattern once).

*Detections* are the ``non_ok_episodes`` of :func:`ecu.metrics.score` (every maximal span in
which some fault state is not ``ok``: one per episode, however long); *confirmed* false alarms are
its ``false_alarms`` (transitions into ``confirmed``).  The achieved rate is the count over the
simulated hours, with the exact Poisson (Garwood) 95 % interval.

**Mis-isolation** (``mis_isolation_probability``, declared: confirming a wrong hypothesis).  The
declared probability is swept (the product's 0.001 and larger ones) over the single-fault shipped
scenarios and ``paper-fig9-11`` (two faults), several seeds, only ``mis_isolation_probability``
overridden.  Per injection (``metrics()["faults"]``) a mis-isolation is ``wrong_confirmations > 0``:
a fault that is not active (outside [start, end + 1 s) of all of its injections) confirmed at a
time inside [start, end + 1 s) of this injection.  The achieved probability is the fraction of
injections with one, with the exact (Clopper-Pearson) 95 % interval.

A row PASSes when the point estimate is at most the declared value; the interval is reported
either way, a row is *demonstrated* only when its upper bound is at most the declared value, and
a FAIL is *significant* when even its lower bound is above it.
Nothing is tuned here: a violated rate is reported, never corrected.

Seeded (the seeds are in the JSON), 10 ms period, runs on the campaign engine
(:func:`sbwsim.campaignrun.run_tasks` on ``--jobs`` loopback Dask workers); the numbers
do not depend on the clock or on the number of jobs.  Writes ``benchmarks/rates.json`` and
``docs/rates.md``; exit 0 even when a row fails (2 on a bad flag).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

from benchmarks.rateintervals import CONFIDENCE, clopper_pearson, garwood
from benchmarks.ratesplan import (FA, FA_SWEEP, FAULT_FREE_SCENARIOS, KEEP_EVENTS, MI, MI_SCENARIOS, MI_SWEEP,
                                  MISMATCH_BASE, MISMATCH_FRACTION, MISMATCH_SPEEDS, PERIOD_S, QUICK_MI_SCENARIOS,
                                  FaultFreeRows, Plan, RunSpec, expand, make_plan, mismatch_configs, with_product)
from benchmarks.ratesreport import _verdict, console, false_alarm_table, markdown, mis_isolation_table
from benchmarks.ratesruns import build_scenario, decision_for, record_from_metrics, run_all, run_on, run_one
from benchmarks.ratessummary import summarize_false_alarms, summarize_mis_isolation, thresholds_for
from benchmarks.report import CODE_PATHS, ROOT, machine_info, write_json
from ecu.calibration import load_calibration
from plant.scenario import load_scenario, sign_patterns
from sbwbus.errors import ConfigError
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main

PROG = "python -m benchmarks.rates"

__all__ = [  # the benchmark's names, from the modules that hold them (one job each)
    "CONFIDENCE", "FA", "FA_SWEEP", "FAULT_FREE_SCENARIOS", "KEEP_EVENTS", "MI", "MI_SCENARIOS", "MI_SWEEP",
    "MISMATCH_BASE", "MISMATCH_FRACTION", "MISMATCH_SPEEDS", "PERIOD_S", "QUICK_MI_SCENARIOS", "ROOT",
    "FaultFreeRows", "Plan", "RunSpec", "_verdict", "build_parser", "build_scenario", "clopper_pearson",
    "console", "decision_for", "dirty_diff_sha256", "dirty_paths", "expand", "false_alarm_table", "garwood",
    "load_scenario", "main", "make_plan", "markdown", "mis_isolation_table", "mismatch_configs",
    "record_from_metrics", "run_all", "run_on", "run_one", "sign_patterns", "summarize_false_alarms",
    "summarize_mis_isolation", "thresholds_for", "with_product", "write_json",
]


def dirty_paths() -> list[str]:
    """Tracked files with uncommitted changes under the code paths (they are what ran)."""
    try:
        done = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
                              cwd=ROOT, capture_output=True, text=True, check=False)
    except OSError:
        return []
    return sorted(line[3:] for line in done.stdout.splitlines() if line.strip()) if done.returncode == 0 else []


def dirty_diff_sha256() -> str | None:
    """SHA-256 of ``git diff HEAD`` over the code paths (None when clean or without git)."""
    try:
        done = subprocess.run(["git", "diff", "HEAD", "--", *CODE_PATHS], cwd=ROOT, capture_output=True, check=False)
    except OSError:
        return None
    return hashlib.sha256(done.stdout).hexdigest() if done.returncode == 0 and done.stdout else None


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(prog=PROG,
                                   description="Monte-Carlo benchmark: achieved against declared false-alarm and "
                                               "mis-isolation rates.")
    parser.add_argument("--quick", action="store_true", help="a few minutes: short runs, one seed, a subset")
    parser.add_argument("--jobs", type=positive_int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "rates.json", metavar="PATH",
                        help="JSON output (default benchmarks/rates.json)")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "rates.md", metavar="PATH",
                        help="markdown report (default docs/rates.md)")
    parser.add_argument("--render-only", action="store_true",
                        help="run nothing: rewrite --doc and print the tables from an existing --json")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    if args.render_only:
        try:
            document = json.loads(args.json.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ConfigError(f"--json = {str(args.json)!r}: cannot read: {error}", "<flag --json>") from None
        args.doc.parent.mkdir(parents=True, exist_ok=True)
        args.doc.write_text(markdown(document), encoding="utf-8")
        print(console(document))
        return 0
    started = time.perf_counter()
    # the commit that runs (before others move HEAD) and what of the code is not committed
    machine = dict(machine_info(), dirty_paths=dirty_paths(), dirty_diff_sha256=dirty_diff_sha256())
    calibration = load_calibration()
    decision = calibration.decision_tuning()
    plan = make_plan(args.quick, decision.false_alarms_per_hour, decision.mis_isolation_probability)
    specs = expand(plan)
    total_s = sum(build_scenario(s).duration_s for s in specs)
    print(f"benchmarks.rates: {len(specs)} runs, {total_s / 3600:.2f} simulated hours, {args.jobs} jobs",
          file=sys.stderr, flush=True)

    def progress(done: int, total: int, spec: RunSpec) -> None:
        if done == total or done % max(1, total // 20) == 0:
            print(f"benchmarks.rates: {done}/{total} ({time.perf_counter() - started:.0f} s, last {spec.label})",
                  file=sys.stderr, flush=True)

    records = run_all(specs, args.jobs, calibration, progress)
    document = {
        "command": shlex.join(["python", "-m", "benchmarks.rates", *argv]),
        "machine": machine,
        "wall_time_s": round(time.perf_counter() - started, 1),
        "period_s": PERIOD_S, "confidence": CONFIDENCE,
        "calibration": {"false_alarms_per_hour": decision.false_alarms_per_hour,
                        "mis_isolation_probability": decision.mis_isolation_probability,
                        "thresholds": thresholds_for(decision)},
        "plan": dict(dataclasses.asdict(plan), jobs=args.jobs),
        "runs": len(records), "simulated_hours": sum(r["duration_s"] for r in records) / 3600.0,
        "false_alarms": summarize_false_alarms(records, plan.fa_declared, plan.product_fa, decision),
        "mis_isolation": summarize_mis_isolation(records, plan.mi_declared, plan.product_mi, decision),
        "records": records,
    }
    write_json(document, args.json)
    args.doc.parent.mkdir(parents=True, exist_ok=True)
    args.doc.write_text(markdown(document), encoding="utf-8")
    print(console(document))
    print(f"\nwall time {document['wall_time_s']:.1f} s -> {args.json}, {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
