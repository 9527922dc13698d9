"""``python -m benchmarks.plantperiod [--quick] [--scenario NAME ...] [--no-startup]``.

One plant period: ``PlantSimulator.step_to(k T)`` at T = 10 ms, i.e. 10 ms of physics (ten
internal 1 ms RK4 steps with their inputs) plus the sensor readings and the
:class:`~plant.simulator.PlantSample`, every period of a seeded scenario run timed on its own
(:func:`benchmarks.timing.time_each`).  The compiled kernel (``compiled=True``, the default) is
timed next to the pure-python oracle (``compiled=False``) on the same scenario, and the two runs
are compared sample by sample (the note gives the largest difference).

Then, each in a fresh subprocess: the kernel's first-use compilation (an empty
``NUMBA_CACHE_DIR``), its load from that cache, and ``import plant.simulator`` (which does not
import numba).  :func:`bench_plant_period` returns the rows for the speed table
(``rows += bench_plant_period(quick)`` in :func:`benchmarks.speed.run_speed`).
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Sequence

import numpy as np

from benchmarks.report import ROOT
from benchmarks.tables import format_speed
from benchmarks.timing import Target, result, time_each
from plant.scenario import load_scenario
from plant.simulator import PLANT_SAMPLE_FIELDS, PlantSimulator
from sbwbus.shell import OneLineArgumentParser, run_main

PROG = "python -m benchmarks.plantperiod"
PERIOD_S = 0.01
PERIOD_TARGET = Target("median", "<=", 30.0)
COMPILE_TARGET = Target("median", "<=", 10.0, unit="s")
SCENARIOS = ("paper-fig9-11", "speed-ramp-caf", "random-steer-caf")
WARMUP_PERIODS = 10
# Run in a subprocess: wall and CPU seconds of one statement, as JSON.
_TIMED = """
import json, time
wall, cpu = time.perf_counter(), time.process_time()
{statement}
print(json.dumps({{"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}}))
"""


def _timed_periods(simulator: PlantSimulator, periods: int) -> tuple[dict, dict]:
    """Every ``step_to`` of ``periods`` periods timed; (statistics, the run's sample columns)."""
    samples = []

    def period(t: float) -> None:
        samples.append(simulator.step_to(t))

    simulator.reset()
    measured = time_each(period, [(k * PERIOD_S,) for k in range(periods)], warmup=WARMUP_PERIODS)
    columns = {name: np.array([getattr(s, name) for s in samples], dtype=float)
               for name in PLANT_SAMPLE_FIELDS}
    return measured, columns


def bench_scenario(name: str, seconds: float) -> dict:
    """Kernel vs oracle per plant period on ``name`` (its seed) for ``seconds``."""
    scenario = load_scenario(name)
    periods = int(round(min(seconds, scenario.duration_s) / PERIOD_S))
    kernel, compiled = _timed_periods(PlantSimulator(scenario, compiled=True), periods)
    oracle, reference = _timed_periods(PlantSimulator(scenario, compiled=False), periods)
    worst = max(float(np.max(np.abs(compiled[n] - reference[n]))) for n in PLANT_SAMPLE_FIELDS)
    agreement = "bit-identical" if worst == 0.0 else f"max |kernel - oracle| {worst:.2g}"
    return result(f"plant period (step_to, {name})", kernel, baseline=oracle,
                  baseline_name="pure-python oracle", target=PERIOD_TARGET,
                  note=f"seed {scenario.seed}, {periods} periods of {PERIOD_S * 1000:g} ms after "
                       f"{WARMUP_PERIODS}; {agreement}")


def _subprocess_seconds(statement: str, environment: dict[str, str]) -> dict:
    done = subprocess.run([sys.executable, "-c", _TIMED.format(statement=statement)], cwd=ROOT,
                          env=environment, capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def bench_startup() -> list[dict]:
    """Cold compile, cached load (fresh NUMBA_CACHE_DIR) and the simulator's import time [s]."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="sbw-numba-") as cache:
        environment = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("compile (cold cache)", "load (cached)"):
            seconds = _subprocess_seconds("import plant.kernel", environment)
            rows.append(result(f"plant kernel {label}", {"median": seconds["wall_s"]}, unit="s",
                               target=COMPILE_TARGET if label.startswith("compile") else None,
                               note=f"import plant.kernel in a fresh process, numba import "
                                    f"included; CPU {seconds['cpu_s']:.2f} s"))
    seconds = _subprocess_seconds("import plant.simulator", dict(os.environ))
    rows.append(result("import plant.simulator", {"median": seconds["wall_s"]}, unit="s",
                       note=f"fresh process, numpy included, numba not; CPU {seconds['cpu_s']:.2f} s"))
    return rows


def bench_plant_period(quick: bool = False, scenarios: Sequence[str] = SCENARIOS,
                       startup: bool = True) -> list[dict]:
    """Speed-table rows: one per scenario (kernel vs oracle), then the start-up costs."""
    seconds = 5.0 if quick else 20.0
    rows = [bench_scenario(name, seconds) for name in scenarios]
    return rows + (bench_startup() if startup else [])


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description="Plant period: compiled kernel vs oracle.")
    parser.add_argument("--quick", action="store_true", help="5 s per scenario instead of 20 s")
    parser.add_argument("--scenario", action="append", metavar="NAME",
                        help=f"scenario to run (repeatable; default: {', '.join(SCENARIOS)})")
    parser.add_argument("--no-startup", action="store_true",
                        help="skip the compile / cached-load / import subprocesses")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    rows = bench_plant_period(args.quick, tuple(args.scenario or SCENARIOS),
                              startup=not args.no_startup)
    print(format_speed(rows))
    print(f"load average {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
