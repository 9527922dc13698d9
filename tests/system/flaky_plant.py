"""``python -m tests.system.flaky_plant CHANNEL``: :class:`tests.flakyplant.FlakyPlant` on a
SocketCAN interface in real time until SIGTERM/SIGINT (the status-change burst of
tests/system/test_vcan_uds_crash.py).  Prints ``running on ...`` once the bus is open and a
``stopped: ...`` line with the loop's counters at the end, as ``sbw-plant`` does.
"""

from __future__ import annotations

import sys
import threading

import can

from plant.app import plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.clock import MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import PeriodicRunner, frozen_heap, stop_on_signals
from tests.flakyplant import SCENARIO, FlakyPlant

PERIOD_S = 0.01
PROG = "flaky-plant"


def main(argv: list[str]) -> int:
    (channel,) = argv
    codec = load_database(DEFAULT_DBC_PATH, require=plant_requirements(False))
    stop = threading.Event()
    with stop_on_signals(stop), can.Bus(interface="socketcan", channel=channel) as bus:
        plant = FlakyPlant(bus, codec, PlantSimulator(load_scenario(SCENARIO)), truth=False)
        print(f"{PROG}: running on {bus.channel_info}", file=sys.stderr, flush=True)
        with frozen_heap():
            stats = PeriodicRunner(PERIOD_S, plant.tick, MonotonicClock(), stop).run()
    print(f"{PROG}: stopped: {stats.summary()} tx_errors={plant.tx_errors}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
