"""The plant with its input messages dropped in a rotating pattern: message ``i`` is silent in
every third phase of :data:`PHASE_SLOTS` slots, so the ECU's timeout DTCs fail and pass every
few periods -- a steady burst of fault-memory status changes and NVM writes for the kill -9
tests (tests/integration/test_uds_crash.py on the virtual bus, tests/system/test_vcan_uds_crash.py
on vcan0 in the VM).
"""

from __future__ import annotations

from plant.app import PlantApp

#: Slots per phase of the drop pattern: message i is silent in phase (i + phase) % 3 == 0.
PHASE_SLOTS = 8
#: The drive (no fault: only the drops change the fault memory).
SCENARIO = "no-fault-60s"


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
