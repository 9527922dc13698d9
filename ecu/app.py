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

With a diagnostic node attached (:meth:`EcuApp.attach_diagnostics`, :mod:`ecu.diag`), the drain
hands the frames of the diagnostic IDs to it instead of the receiver, the node is stepped after
the core (fault memory, UDS requests and responses, NVM), CommunicationControl (0x28) gates the
cyclic frames and the reception of the normal frames, and a hard ECUReset restarts the core
(``core_factory``) and the receiver.

The app reads no clock: ``t`` is the tick time on the caller's time base (real time, lockstep
FakeClock, or a log's timestamps) and stamps the frames sent.  Loop health (overruns, worst
execution time) is read from the :class:`sbwbus.runner.LoopStats` the runner fills.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import can

from ecu.fdi.core import EcuCore, EcuInputs, EcuOutputs
from ecu.frames import OutputEncoder
from ecu.inputs import InputReceiver, RxConfig
from ecu.uds.services import ResetType
from sbwbus.bus import FrameSender, send_nonblocking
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
    diagnostics : ecu.diag.EcuDiagnostics or None
        The diagnostic node, once attached.
    core_factory:
        Builds a fresh core at a hard ECUReset (None: the core is kept).
    """

    def __init__(self, bus: can.BusABC, codec: Codec, core: EcuCore,
                 config: EcuAppConfig = EcuAppConfig(), stats: LoopStats | None = None,
                 core_factory: Callable[[], EcuCore] | None = None) -> None:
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
        self.diagnostics = None
        self.core_factory = core_factory
        self.resets = 0
        self._diag_ids: frozenset[int] = frozenset()
        self._tick_s = 0.0

    def attach_diagnostics(self, diagnostics) -> None:
        """Attach the diagnostic node (:class:`ecu.diag.EcuDiagnostics`) before the first tick."""
        self.diagnostics = diagnostics
        self._diag_ids = frozenset(diagnostics.ids)
        diagnostics.reset_handler = self._hard_reset

    def send_frame(self, frame_id: int, data: bytes) -> bool:
        """Send one frame now (the diagnostic transport's send), stamped with the tick time."""
        if send_nonblocking(self.bus, frame_id, data, self._tick_s):
            return True
        self.tx_errors += 1
        return False

    def _hard_reset(self, reset: ResetType) -> None:
        """ECUReset 01 after its response: a fresh core and receiver, as after a restart."""
        if self.core_factory is not None:
            self.core = self.core_factory()
        self.receiver = InputReceiver(self.codec, self.config.rx)
        self.encoder = OutputEncoder(self.codec, self.receiver)
        self.resets += 1

    def tick(self, k: int, t: float) -> EcuOutputs:
        """Run period ``k`` at tick time ``t`` [s]: drain, compute, send; return the outputs."""
        self._tick_s = t
        self.drain(t)
        inputs = self.receiver.inputs(t)
        if self._last_k is not None and k - self._last_k > 1:
            inputs = inputs._replace(periods=k - self._last_k)   # slots were missed
        self._last_k = k
        outputs = self.core.step(inputs)
        stats = self.stats
        diagnostics = self.diagnostics
        if diagnostics is None or diagnostics.tx_enabled:
            for frame_id, data in self.encoder.encode(outputs, stats.overruns, stats.worst_exec_s):
                self._send(frame_id, data, t)
        if diagnostics is not None:
            diagnostics.step(t, inputs, outputs, self.receiver)
        self.last_inputs = inputs
        self.last_outputs = outputs
        return outputs

    def drain(self, t: float) -> int:
        """Feed every pending frame to the receiver; return how many were read."""
        recv = self.bus.recv
        on_frame = self.receiver.on_frame
        limit = self.config.max_frames_per_tick
        diag_ids = self._diag_ids
        if diag_ids:
            return self._drain_with_diagnostics(t, recv, on_frame, limit, diag_ids)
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

    def _drain_with_diagnostics(self, t: float, recv, on_frame, limit: int, diag_ids: frozenset[int]) -> int:
        """:meth:`drain` with the diagnostic IDs routed to the node, the other frames dropped
        while CommunicationControl disabled the reception."""
        diagnostics = self.diagnostics
        rx_enabled = diagnostics.rx_enabled
        for count in range(limit):
            try:
                msg = recv(timeout=0)
            except can.CanError:
                self.rx_errors += 1
                return count
            if msg is None:
                return count
            frame_id = msg.arbitration_id
            if frame_id in diag_ids and not msg.is_extended_id and not msg.is_error_frame:
                diagnostics.on_frame(frame_id, msg.data, False, msg.is_remote_frame, msg.is_fd)
            elif rx_enabled:
                on_frame(frame_id, msg.data, t, dlc=msg.dlc,
                         is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame,
                         is_error=msg.is_error_frame, is_fd=msg.is_fd)
        self.drain_limit_hits += 1
        return limit
