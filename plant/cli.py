"""``sbw-plant``: the vehicle of a scenario, in real time, on a CAN bus.

Usage::

    sbw-plant --scenario NAME|FILE [-i IFACE] [-c CHANNEL] [-b BITRATE] [...python-can...]
              [--truth] [--period S] [--dbc FILE] [--duration S] [--seed N]

Sends the sensor frames (and ``PlantTruth`` with ``--truth``) every period until the
scenario's end (or ``--duration``), SIGINT or SIGTERM.  Bus flags and exit status as
``sbw-ecu``: 0 clean stop, 2 bad flag/scenario/DBC or bus load past 100 %, 3 bus not opened.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import dataclasses
import sys
from collections.abc import Sequence

from plant.app import PLANT_NODES, PlantApp, plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.bus import add_bus_arguments
from sbwbus.clock import Clock, MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.node import plan_bus, run_node
from sbwbus.shell import OneLineArgumentParser, positive_seconds, run_main, say, seed_value

PROG = "sbw-plant"


def main(argv: Sequence[str] | None = None, *, clock: Clock | None = None) -> int:
    """Run ``sbw-plant``; return the exit status.  ``clock`` is for tests (default real time)."""
    return run_main(PROG, build_parser, lambda namespace, _argv: _run(namespace, clock or MonotonicClock()), argv)


def build_parser() -> OneLineArgumentParser:
    """The parser of ``sbw-plant``."""
    parser = OneLineArgumentParser(prog=PROG, description="SbW vehicle plant on a CAN bus.")
    add_bus_arguments(parser)
    parser.add_argument("--scenario", required=True, metavar="NAME|FILE",
                        help="shipped scenario name (e.g. paper-fig8) or a scenario TOML")
    parser.add_argument("--truth", action="store_true",
                        help="also send the injected-fault truth frame PlantTruth")
    parser.add_argument("--period", type=positive_seconds, metavar="S",
                        help="send period [s] (default: the DBC cycle time of the sensors)")
    parser.add_argument("--dbc", metavar="FILE", default=str(DEFAULT_DBC_PATH),
                        help="the bus contract (default: %(default)s)")
    parser.add_argument("--duration", type=positive_seconds, metavar="S",
                        help="stop after S seconds (default: the scenario's duration)")
    parser.add_argument("--seed", type=seed_value, metavar="N", help="override the scenario's seed")
    return parser


def _run(namespace: argparse.Namespace, clock: Clock) -> int:
    codec = load_database(namespace.dbc, require=plant_requirements(namespace.truth))
    scenario = load_scenario(namespace.scenario)
    if namespace.seed is not None:
        scenario = dataclasses.replace(scenario, seed=namespace.seed)
    period = namespace.period or min(codec[name].period for name in plant_requirements(False))
    duration = namespace.duration or scenario.duration_s
    simulator = PlantSimulator(scenario)
    plan = plan_bus(namespace, codec, PLANT_NODES, period)
    say(PROG, f"scenario={scenario.name} ({scenario.source}) duration={duration} s period={period} s "
              f"truth={'on' if namespace.truth else 'off'} dbc={codec.source}")
    run_node(PROG, plan, period, clock,
             lambda bus, _stats: PlantApp(bus, codec, simulator, truth=namespace.truth),
             round(duration / period) + 1,
             lambda app: f"nan_frames={app.nan_frames} tx_errors={app.tx_errors}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
