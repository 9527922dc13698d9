"""``python -m tests.uds_crash_driver CHANNEL NVM [sbw-ecu flags...]``: a real ``sbw-ecu`` (its
``main``) on python-can's virtual bus, with a plant in the same process (the virtual bus does
not cross processes) that drops each input message in a rotating pattern: the ECU's timeout
DTCs fail and pass every few periods, a steady burst of status changes and NVM writes for the
kill -9 test (tests/test_uds_crash.py).  The plant thread runs on the real-time runner.
"""

from __future__ import annotations

import sys
import threading

import can

from ecu import cli
from plant.app import PlantApp, plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.clock import MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import LoopStats, PeriodicRunner

PERIOD_S = 0.01
#: Slots per phase of the drop pattern: message i is silent in phase (i + phase) % 3 == 0.
PHASE_SLOTS = 8


class FlakyPlant(PlantApp):
    """The plant, with message ``i`` silent in every third phase (module docstring)."""

    def tick(self, k: int, t: float):
        phase = k // PHASE_SLOTS
        self._drop = {index for index in range(len(self._frames)) if (index + phase) % 3 == 0}
        return super().tick(k, t)

    def _send(self, frame_id: int, data: bytes, t: float) -> None:
        index = next(i for i, frame in enumerate(self._frames) if frame.codec.frame_id == frame_id)
        if index not in self._drop:
            super()._send(frame_id, data, t)


def main(argv: list[str]) -> int:
    channel, nvm, *flags = argv
    codec = load_database(DEFAULT_DBC_PATH, require=plant_requirements(False))
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as bus:
        plant = FlakyPlant(bus, codec, PlantSimulator(load_scenario("no-fault-60s")), truth=False)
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
