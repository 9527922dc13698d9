"""The ECU's I/O shell: ``EcuApp.tick(k, t)`` drains the bus, runs the core, sends the outputs.

The only ECU module of the periodic path that imports ``can``.  One tick, python-can style —
:meth:`EcuApp.tick` holds the shared logic, :meth:`EcuApp._send` is the small hook a
subclass may change:

1. drain every pending frame without blocking (``bus.recv(timeout=0)``, at most
   ``max_frames_per_tick``; the rest waits for the next tick and ``drain_limit_hits`` counts
   it) into :class:`ecu.inputs.InputReceiver` — E2E, DLC, ID and range checks.  A receive
   error of the bus (SocketCAN reports ``ENETDOWN`` once when the link goes down) ends the
   drain and is counted in ``rx_errors``; the loop goes on, the inputs time out while nothing
   arrives and recover by themselves;
2. build :class:`ecu.fdi.core.EcuInputs` (timeouts supervised at ``t``; ``valid=False`` while any
   required input is invalid) and call :meth:`ecu.fdi.core.EcuCore.step`;
3. encode (:class:`ecu.frames.OutputEncoder`) and send the status, magnitude, virtual-sensor and
   health frames (:class:`sbwbus.bus.FrameSender`: a refused frame is counted in ``tx_errors``).

The app reads no clock: ``t`` is the tick time on the caller's time base (real time, lockstep
FakeClock, or a log's timestamps) and stamps the frames sent.  Loop health (overruns, worst
execution time) is read from the :class:`sbwbus.runner.LoopStats` the runner fills.
"""

from __future__ import annotations

import dataclasses

import can

from ecu.fdi.core import EcuCore, EcuInputs, EcuOutputs
from ecu.frames import OutputEncoder
from ecu.inputs import InputReceiver, RxConfig
from sbwbus.bus import FrameSender
from sbwbus.codec import Codec
from sbwbus.errors import ConfigError
from sbwbus.runner import LoopStats


@dataclasses.dataclass(frozen=True, slots=True)
class EcuAppConfig:
    """Shell tuning (code defaults < CLI flags)."""

    rx: RxConfig = RxConfig()
    max_frames_per_tick: int = 512

    def __post_init__(self) -> None:
        if isinstance(self.max_frames_per_tick, bool) or self.max_frames_per_tick < 1:
            raise ConfigError(f"max_frames_per_tick = {self.max_frames_per_tick!r} must be "
                              f">= 1", "EcuAppConfig")


class EcuApp(FrameSender):
    """One ECU on one bus.

    Parameters
    ----------
    bus:
        An open python-can bus (any interface; ``recv(timeout=0)`` and ``send``).
    codec:
        The DBC codecs.
    core:
        The pure FDI core, at the period the app is ticked with.
    config:
        Receive and drain tuning.
    stats:
        Loop measurements reported in ``EcuHealth`` (the runner's); zeros when nothing measures
        (lockstep, replay), which keeps those runs deterministic.

    Attributes
    ----------
    receiver, encoder:
        The receive and transmit state machines.
    last_inputs, last_outputs:
        Of the latest tick.
    tx_errors, rx_errors, drain_limit_hits:
        Frames the bus refused to send; receive errors of the bus; ticks that left frames
        pending.
    """

    def __init__(self, bus: can.BusABC, codec: Codec, core: EcuCore,
                 config: EcuAppConfig = EcuAppConfig(), stats: LoopStats | None = None) -> None:
        self.bus = bus
        self.codec = codec
        self.core = core
        self.config = config
        self.stats = stats if stats is not None else LoopStats()
        self.receiver = InputReceiver(codec, config.rx)
        self.encoder = OutputEncoder(codec, self.receiver)
        self.last_inputs: EcuInputs | None = None
        self.last_outputs: EcuOutputs | None = None
        self._last_k: int | None = None
        self.tx_errors = 0
        self.rx_errors = 0
        self.drain_limit_hits = 0

    def tick(self, k: int, t: float) -> EcuOutputs:
        """Run period ``k`` at tick time ``t`` [s]: drain, compute, send; return the outputs."""
        self.drain(t)
        inputs = self.receiver.inputs(t)
        if self._last_k is not None and k - self._last_k > 1:
            inputs = dataclasses.replace(inputs, periods=k - self._last_k)   # slots were missed
        self._last_k = k
        outputs = self.core.step(inputs)
        stats = self.stats
        for frame_id, data in self.encoder.encode(outputs, stats.overruns, stats.worst_exec_s):
            self._send(frame_id, data, t)
        self.last_inputs = inputs
        self.last_outputs = outputs
        return outputs

    def drain(self, t: float) -> int:
        """Feed every pending frame to the receiver; return how many were read."""
        recv = self.bus.recv
        on_frame = self.receiver.on_frame
        limit = self.config.max_frames_per_tick
        for count in range(limit):
            try:
                msg = recv(timeout=0)
            except can.CanError:           # e.g. the link went down: counted, not raised
                self.rx_errors += 1
                return count
            if msg is None:
                return count
            on_frame(msg.arbitration_id, msg.data, t, dlc=msg.dlc,
                     is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame,
                     is_error=msg.is_error_frame, is_fd=msg.is_fd)
        self.drain_limit_hits += 1
        return limit
