"""``python -m benchmarks.run [--quick] [--jobs N] [--out PATH] [--doc PATH] [--figures DIR] [--render-only]``.

Runs the detection-quality comparison (the ECU and three baselines on the same plant runs, on the
campaign engine: a loopback Dask cluster of ``--jobs`` workers), then the speed benchmarks on the otherwise idle process, prints both tables and
writes ``benchmarks/results.json``, ``docs/benchmarks.md`` and the PNG figures.  ``--quick``
(about a minute): 2 seeds of yaw-rate-step, paper-fig8, paper-fig9-11 and no-fault-60s at 10 ms,
2 s real-time loops, a 20 s replay log and 1 simulated minute of RSS.  Exit 0 even when targets
fail (they are printed, not enforced); 2 on a bad flag (one line on stderr).  ``--render-only`` rewrites the page
from an existing ``--out`` (after a change of the page layout) without running anything.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import os
import shlex
import sys
import tempfile
import time
from pathlib import Path
from types import MappingProxyType

from benchmarks.detection import BASELINES, METHODS, DetectionPlan, run_detection
from benchmarks.product import EcuMethod
from benchmarks.plots import draw_all
from benchmarks.report import ROOT, console, machine_info, read_json, write_json, write_markdown
from benchmarks.speed import run_speed
from benchmarks.sweep import MULTIPLIERS, summarize_sweep
from benchmarks.tables import summarize_detection
from sbwbus.errors import ConfigError
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main
from sbwsim.cli import StderrProgress
from sbwsim.quality import DEFAULT_SCENARIOS

PROG = "python -m benchmarks.run"
QUICK_SCENARIOS = ("yaw-rate-step", "paper-fig8", "paper-fig9-11", "no-fault-60s")
FULL_SEEDS, QUICK_SEEDS = 20, 2
METHOD_TEXT = MappingProxyType({
    "ecu-smo": "the product: `ecu.fdi.core.EcuCore` (discrete SMO on the exact ZOH, equivalent-injection "
               "hypothesis bank, windowed least squares, debounced states), shipped calibration",
    "paper-eq22": "the paper as printed: the ECU's SMO gains, raw injection ν, eq. (22) with "
                  "M* = [M_m, L M_s], eq. (24) pointwise division (δ_f = 1e-3); detection = a reconstructed "
                  "magnitude above its threshold, isolation = which ones",
    "kalman-chi2": "steady-state Kalman filter on the nominal ZOH model (low process noise), windowed "
                   "(EWMA 0.2 s) normalised innovation squared; isolation = channel with the largest "
                   "normalised innovation, as a sensor fault; no multiplicative magnitudes",
    "augmented-kf": "EKF with ΔC_af, ΔR_s, f_γ, f_δ as random-walk states (bilinear exact first-order ZOH "
                    "fault effect); detection = |estimate| / σ above its threshold, isolation = the "
                    "significant components",
})


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description="Speed and detection benchmarks.")
    parser.add_argument("--quick", action="store_true", help="under a minute: fewer scenarios, seeds, seconds")
    parser.add_argument("--jobs", type=positive_int, default=os.cpu_count() or 1, metavar="N",
                        help="worker processes for the detection runs (default: CPU count)")
    parser.add_argument("--seeds", type=positive_int, metavar="N", help="evaluation (and calibration) seeds")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results.json", metavar="PATH")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "benchmarks.md", metavar="PATH")
    parser.add_argument("--figures", type=Path, default=ROOT / "docs" / "figures", metavar="DIR")
    parser.add_argument("--render-only", action="store_true",
                        help="run nothing: rewrite --doc and print the tables from an existing --out")
    return parser


def plan_for(quick: bool, jobs: int, seeds: int | None) -> DetectionPlan:
    if quick:
        return DetectionPlan(QUICK_SCENARIOS, (0.01,), seeds or QUICK_SEEDS, jobs)
    return DetectionPlan(tuple(DEFAULT_SCENARIOS), (0.01, 0.001), seeds or FULL_SEEDS, jobs)


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    if args.render_only:
        try:
            document = read_json(args.out)
        except (OSError, ValueError) as error:
            raise ConfigError(f"--out = {str(args.out)!r}: cannot read: {error}", "<flag --out>") from None
        write_markdown(document, args.doc)
        print(console(document))
        return 0
    started = time.perf_counter()
    machine = machine_info()                     # the commit that runs, before others move HEAD
    plan = plan_for(args.quick, args.jobs, args.seeds)
    progress = StderrProgress("benchmarks: detection", sys.stderr)
    detection = run_detection(plan, extra_periods=(0.01, 0.001), progress=progress)
    progress.done()
    templates = detection.pop("templates")
    records = detection["records"]
    summary = summarize_detection(records, METHODS, plan.scenarios)
    curves = summarize_sweep([dict(r, **r["sweep"]) for r in records if "alarms" in r.get("sweep", {})],
                             [dict(r, **r["sweep"]) for r in records if "delays" in r.get("sweep", {})])
    detection_s = time.perf_counter() - started
    load = os.getloadavg()                       # other work on the machine skews the speed rows
    with tempfile.TemporaryDirectory(prefix="sbw-bench-") as work:
        speed = run_speed(templates, args.quick, Path(work),
                          progress=lambda text: print(f"benchmarks: {text}", file=sys.stderr, flush=True))
    speed_s = time.perf_counter() - started - detection_s
    figures = draw_all(records, curves, args.figures)
    for record in records:                       # the JSON keeps every run's metrics, lists cut to 10
        record.pop("series", None)
        metrics = record["metrics"]
        for key in ("false_alarm_events", "not_isolable"):
            metrics[f"{key}_total"] = len(metrics[key])
            metrics[key] = metrics[key][:10]
    channels = {name: klass.channels for name, klass in BASELINES.items()} | {"ecu-smo": EcuMethod.channels}
    document = {
        "command": shlex.join(["python", "-m", "benchmarks.run", *argv]),
        "machine": dict(machine, load_average_before_speed=[round(x, 2) for x in load]), "wall_time_s": round(time.perf_counter() - started, 1),
        "phases_s": {"detection": round(detection_s, 1), "speed": round(speed_s, 1)},
        "plan": {"quick": args.quick, "scenarios": list(plan.scenarios), "periods_s": list(plan.periods),
                 "seeds": plan.seeds, "calibration_seeds": plan.calibration_seed_list, "jobs": plan.jobs},
        "methods": dict(METHOD_TEXT), "speed": speed,
        "detection": {"summary": summary, "thresholds": detection["thresholds"], "channels": channels,
                      "sweep": {"multipliers": list(MULTIPLIERS), "curves": curves}, "runs": records},
        "figures": figures,
    }
    write_json(document, args.out)
    write_markdown(document, args.doc)
    print(console(document))
    print(f"\nwall time {time.perf_counter() - started:.1f} s -> {args.out}, {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
