"""``python -m tests.uds_crash_driver CHANNEL NVM [sbw-ecu flags...]``: a real ``sbw-ecu`` (its
``main``) on python-can's virtual bus, with a plant in the same process (the virtual bus does
not cross processes) that drops each input message in a rotating pattern
(:class:`tests.flakyplant.FlakyPlant`) for the kill -9 test (tests/integration/test_uds_crash.py).
The plant thread runs on the real-time runner.
"""

from __future__ import annotations

import sys
import threading

import can

from ecu import cli
from plant.app import plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.clock import MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import LoopStats, PeriodicRunner
from tests.flakyplant import SCENARIO, FlakyPlant

PERIOD_S = 0.01


def main(argv: list[str]) -> int:
    channel, nvm, *flags = argv
    codec = load_database(DEFAULT_DBC_PATH, require=plant_requirements(False))
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as bus:
        plant = FlakyPlant(bus, codec, PlantSimulator(load_scenario(SCENARIO)), truth=False)
        runner = PeriodicRunner(PERIOD_S, plant.tick, MonotonicClock(), stop, LoopStats())
        thread = threading.Thread(target=runner.run, daemon=True)
        thread.start()
        try:
            return cli.main(["-i", "virtual", "-c", channel, "--nvm", nvm, *flags])
        finally:
            stop.set()
            thread.join()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
