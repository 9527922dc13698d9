"""Resident memory over a long lockstep run, in a fresh subprocess.

``python -m benchmarks.memory --minutes M --period S`` steps the plant and the ECU core in
lockstep (as :func:`sbwsim.lockstep.run_lockstep`, but keeping no trace, whose preallocated
columns would grow the RSS by design) over ``M`` simulated minutes of ``no-fault-60s``
stretched to that length, samples ``VmRSS`` of ``/proc/self/status`` every simulated second and
prints one JSON object.  *Flat*: the RSS at the end exceeds the RSS after the first 10 % of the
run by at most ``max(1 MiB, 1 %)`` (the start itself includes imports and the core's design).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore, EcuInputs
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.shell import OneLineArgumentParser, positive_seconds, run_main

PROG = "python -m benchmarks.memory"
SCENARIO = "no-fault-60s"
ROOT = Path(__file__).resolve().parent.parent


def resident_kib() -> int:
    """``VmRSS`` of this process [KiB] (Linux ``/proc/self/status``)."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise OSError("VmRSS not found in /proc/self/status")


def measure(minutes: float, period_s: float) -> dict:
    """The lockstep loop with RSS samples every simulated second."""
    duration = 60.0 * minutes
    scenario = dataclasses.replace(load_scenario(SCENARIO), duration_s=duration)
    core = EcuCore(load_calibration().with_period(period_s))
    plant = PlantSimulator(scenario)
    steps = int(round(duration / period_s))
    every = max(1, int(round(1.0 / period_s)))
    samples = [(0.0, resident_kib())]
    for k in range(steps):
        s = plant.step_to(k * period_s)
        core.step(EcuInputs(s.measured_sideslip_rad, s.measured_yaw_rate_rad_per_s, s.measured_steering_angle_rad,
                            s.measured_steering_rate_rad_per_s, s.torque_command_n_m, s.speed_m_per_s,
                            valid=s.sideslip_valid))
        if (k + 1) % every == 0:
            samples.append(((k + 1) * period_s, resident_kib()))
    return {"minutes": minutes, "period_s": period_s, "steps": steps, "samples": samples}


def summarize(report: dict) -> dict:
    """Start / end / max RSS [MiB] and the flatness verdict of a :func:`measure` report."""
    rss = [kib for _, kib in report["samples"]]
    reference = rss[max(1, len(rss) // 10)] if len(rss) > 1 else rss[0]
    growth = rss[-1] - reference
    allowed = max(1024, 0.01 * reference)
    return {"name": "resident memory (lockstep, subprocess)", "unit": "MiB", "median": None, "p99": None,
            "start_mib": rss[0] / 1024, "end_mib": rss[-1] / 1024, "max_mib": max(rss) / 1024,
            "growth_after_10pct_mib": growth / 1024, "flat": growth <= allowed,
            "baseline": None, "target": "flat: end - RSS at 10 % <= max(1 MiB, 1 %)",
            "verdict": "PASS" if growth <= allowed else "FAIL",
            "note": f"{report['minutes']:g} simulated min at {report['period_s'] * 1000:g} ms, {report['steps']} steps",
            "series": report["samples"]}


def bench_memory(minutes: float, period_s: float = 0.01) -> dict:
    """Run :func:`measure` in a subprocess and summarise it."""
    done = subprocess.run([sys.executable, "-m", "benchmarks.memory", "--minutes", str(minutes),
                           "--period", str(period_s)], cwd=ROOT, capture_output=True, text=True, check=True)
    return summarize(json.loads(done.stdout))


def positive_minutes(text: str) -> float:
    """``argparse`` type of ``--minutes``: a finite number of minutes > 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number of minutes > 0, got {text!r}")
    return value


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=positive_minutes, default=10.0)
    parser.add_argument("--period", type=positive_seconds, default=0.01)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    print(json.dumps(measure(args.minutes, args.period)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
