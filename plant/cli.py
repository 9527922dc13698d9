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
import threading
from collections.abc import Sequence

from plant.app import PLANT_NODES, PlantApp, plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.bus import (OneLineArgumentParser, add_bus_arguments, bus_config_from_namespace,
                        describe_bus_config, exit_status, open_bus, positive_seconds,
                        resolve_bus_config)
from sbwbus.busload import bus_load, check_bus_load, frame_rates
from sbwbus.clock import Clock, MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import LoopStats, PeriodicRunner, frozen_heap, stop_on_signals

PROG = "sbw-plant"


def main(argv: Sequence[str] | None = None, *, clock: Clock | None = None) -> int:
    """Run ``sbw-plant``; return the exit status.  ``clock`` is for tests (default real time)."""
    args = list(sys.argv[1:] if argv is None else argv)
    return exit_status(lambda: _run(args, clock or MonotonicClock()), PROG)


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}")
    return value


def _run(args: list[str], clock: Clock) -> int:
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
    parser.add_argument("--seed", type=_seed, metavar="N", help="override the scenario's seed")
    try:
        namespace = parser.parse_args(args)
    except SystemExit as done:             # --help
        return int(done.code or 0)
    codec = load_database(namespace.dbc, require=plant_requirements(namespace.truth))
    scenario = load_scenario(namespace.scenario)
    if namespace.seed is not None:
        scenario = dataclasses.replace(scenario, seed=namespace.seed)
    period = namespace.period or min(codec[name].period for name in plant_requirements(False))
    duration = namespace.duration or scenario.duration_s
    simulator = PlantSimulator(scenario)
    bus_config, origin = resolve_bus_config(bus_config_from_namespace(namespace))
    load = bus_load(codec, frame_rates(codec, PLANT_NODES, period), bus_config.get("bitrate"))
    warning = check_bus_load(load)
    _say(f"scenario={scenario.name} ({scenario.source}) duration={duration} s period={period} s "
         f"truth={'on' if namespace.truth else 'off'} dbc={codec.source}")
    _say(f"bus {describe_bus_config(bus_config, origin)}")
    _say(load.describe())
    if warning:
        _say(warning)
    stats = LoopStats()
    stop = threading.Event()
    with stop_on_signals(stop), open_bus(bus_config) as bus:
        _say(f"running on {bus.channel_info}; stop with Ctrl-C")
        app = PlantApp(bus, codec, simulator, truth=namespace.truth)
        with frozen_heap():                 # no 35 ms full collection of the start-up heap in a slot
            PeriodicRunner(period, app.tick, clock, stop, stats,
                           max_slots=round(duration / period) + 1).run()
    _say(f"stopped: {stats.summary()} nan_frames={app.nan_frames} tx_errors={app.tx_errors}")
    return 0


def _say(text: str) -> None:
    print(f"{PROG}: {' '.join(text.split())}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
