"""``sbw-sim``: run one scenario with the plant and the ECU, write trace, metrics and plots.

Usage::

    sbw-sim SCENARIO [--period S] [--out DIR] [--seed N] [--calibration FILE]
                     [--no-bus | --bus] [--no-plots]

SCENARIO is a shipped name (``plant/scenarios/<name>.toml``) or a path to a scenario file.
Writes ``DIR/trace.csv``, ``DIR/metrics.json`` and, unless ``--no-plots``, ``DIR/states.png``
and ``DIR/faults.png``; DIR defaults to ``out/<scenario>-<period ms>ms``.  Prints progress on
stderr for long runs and one summary line on stdout.

Exit status: 0 done, 2 bad scenario, calibration or flag, 3 bus error (each one line
``sbw-sim: error: ...`` on stderr, as ``sbw-ecu``: :func:`sbwbus.shell.run_main`).
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path
from typing import TextIO

from ecu.calibration import EcuCalibration, load_calibration
from ecu.fdi.core import CoreTuning, EcuCore
from plant.scenario import load_scenario
from sbwbus.errors import ConfigError
from sbwbus.shell import OneLineArgumentParser, positive_seconds, run_main, seed_value
from sbwsim.buslockstep import run_bus_lockstep
from sbwsim.lockstep import Trace, run_lockstep
from sbwsim.plots import plot_faults, plot_states
from sbwsim.traceio import write_metrics_json, write_trace_csv

PROG = "sbw-sim"
#: Runs of at least this many periods report progress on stderr.
LONG_RUN_STEPS = 3000


class StderrProgress:
    """Percent-done reporter for the ``progress`` callback of the runners.

    Parameters
    ----------
    label:
        Text in front of the percentage.
    stream:
        Where to write; on a terminal the line is rewritten in place, elsewhere one line is
        written per 10 %.
    """

    def __init__(self, label: str, stream: TextIO) -> None:
        self.label, self.stream = label, stream
        self.tty = stream.isatty()
        self.last = -1

    def __call__(self, fraction: float) -> None:
        percent = int(100 * fraction)
        step = percent if self.tty else percent - percent % 10
        if step <= self.last:
            return
        self.last = step
        end = "\r" if self.tty else "\n"
        self.stream.write(f"{self.label} {step:3d}%{end}")
        self.stream.flush()

    def done(self) -> None:
        """Report 100 %."""
        self.last = -1
        self(1.0)
        if self.tty:
            self.stream.write("\n")


def period_list(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated periods [s], each as :func:`~sbwbus.shell.positive_seconds`."""
    return tuple(positive_seconds(item.strip()) for item in text.split(","))


def name_list(text: str) -> tuple[str, ...]:
    """argparse type: comma-separated non-empty names."""
    values = tuple(item.strip() for item in text.split(",") if item.strip())
    if not values:
        raise argparse.ArgumentTypeError(f"{text!r} must be a non-empty comma-separated list")
    return values


def build_parser() -> argparse.ArgumentParser:
    """Return the ``sbw-sim`` argument parser."""
    parser = OneLineArgumentParser(prog=PROG, description="Run one scenario with the plant and the ECU; "
                                                          "write trace, metrics and plots.")
    parser.add_argument("scenario", metavar="SCENARIO", help="shipped scenario name or path to a .toml file")
    parser.add_argument("--period", type=positive_seconds, default=0.01, metavar="S",
                        help="ECU period [s] (default 0.01)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="output directory (default out/<scenario>-<period ms>ms)")
    parser.add_argument("--seed", type=seed_value, metavar="N", help="noise seed (default: the scenario's)")
    parser.add_argument("--calibration", type=Path, metavar="FILE", help="ECU calibration TOML")
    bus = parser.add_mutually_exclusive_group()
    bus.add_argument("--bus", dest="bus", action="store_true", default=True,
                     help="run the plant and ECU apps over a python-can virtual bus in lockstep, "
                          "writing DIR/bus.log (default)")
    bus.add_argument("--no-bus", dest="bus", action="store_false",
                     help="run the pure cores in lockstep without a bus")
    parser.add_argument("--no-plots", dest="plots", action="store_false", help="skip the PNG plots")
    return parser


def check_period(period_s: float, calibration: EcuCalibration | None = None, flag: str = "--period") -> None:
    """Build the ECU core for ``period_s`` once, so that a period it rejects names the ``flag``.

    Raises
    ------
    ConfigError
        The observer cannot be designed for this period with this calibration.
    """
    try:
        EcuCore((calibration or load_calibration()).with_period(period_s), CoreTuning())
    except ConfigError as error:
        raise ConfigError(f"{flag} = {period_s!r} s is rejected by the ECU: {error}",
                          f"<flag {flag}>") from None


def default_out_dir(scenario_name: str, period_s: float) -> Path:
    """``out/<scenario>-<period ms>ms``, e.g. ``out/paper-fig8-10ms``."""
    return Path("out") / f"{scenario_name}-{period_s * 1000:g}ms"


def run(args: argparse.Namespace, scenario, calibration, out_dir: Path,
        progress: StderrProgress | None) -> Trace:
    """Run ``scenario`` with the runner chosen by ``--bus`` / ``--no-bus``."""
    if not args.bus:
        return run_lockstep(scenario, args.period, calibration=calibration, progress=progress)
    return run_bus_lockstep(scenario, args.period, out_dir, calibration=calibration, progress=progress)


def summary_line(metrics: dict, out_dir: Path) -> str:
    """One line: per fault detected/isolated/delays/rmse, then false alarms."""
    parts = []
    for fault in metrics["faults"]:
        text = f"{fault['target']} [{fault['start']:g}-{fault['end']:g} s] "
        text += (f"detected +{fault['detection_delay_s']:.3f} s" if fault["detected"] else "not detected")
        if fault["isolated"]:
            text += f", isolated +{fault['isolation_delay_s']:.3f} s, rmse {100 * fault['rmse_rel']:.1f} %"
        else:
            text += ", not isolated"
        parts.append(text)
    faults = "; ".join(parts) or "no fault injected"
    return (f"{metrics['scenario']} @ {metrics['period_s'] * 1000:g} ms: {faults}; "
            f"false alarms {metrics['false_alarms']} ({metrics['false_alarms_per_min']:.2f}/min); "
            f"not isolable episodes {len(metrics['not_isolable'])} -> {out_dir}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sbw-sim``; returns the exit status."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None:
        scenario = dataclasses.replace(scenario, seed=args.seed)
    calibration = load_calibration(args.calibration) if args.calibration is not None else None
    check_period(args.period, calibration)
    out_dir = args.out if args.out is not None else default_out_dir(scenario.name, args.period)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ConfigError(f"--out = {str(out_dir)!r}: cannot create directory: "
                          f"{error.strerror}", "<flag --out>") from None
    steps = scenario.duration_s / args.period
    progress = StderrProgress(f"{PROG}: {scenario.name}", sys.stderr) if steps >= LONG_RUN_STEPS else None
    trace = run(args, scenario, calibration, out_dir, progress)
    if progress is not None:
        progress.done()
    write_trace_csv(trace, out_dir / "trace.csv")
    metrics = write_metrics_json(trace.metrics(), shlex.join([PROG, *argv]), out_dir / "metrics.json")
    if args.plots:
        plot_states(trace, out_dir / "states.png")
        plot_faults(trace, out_dir / "faults.png")
    print(summary_line(metrics, out_dir))
    return 0
