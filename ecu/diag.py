"""The ECU's diagnostic node: UDS server, fault memory, NVM and ISO-TP, stepped by the period.

:class:`EcuDiagnostics` joins the pure core of :mod:`ecu.uds` to the ECU app: the app's drain
hands it the frames of the diagnostic IDs (:meth:`EcuDiagnostics.on_frame`), and once per period,
after the FDI core, :meth:`EcuDiagnostics.step` at the tick time ``t``:

1. feeds the fault memory with the period's fault states and input flags
   (:func:`ecu.uds.memory.monitor_results`: settled = inputs valid and the observer sliding or
   reaching; the input DTCs are not tested while 0x28 disabled the reception);
2. runs the transport, hands every complete request to
   :meth:`ecu.uds.dispatcher.DiagnosticServer.process` and :meth:`~ecu.uds.dispatcher.DiagnosticServer.poll`
   with ``now_s = t``, and queues the responses;
3. persists: a status change marks the image dirty, written at most once per
   ``commit_interval_s``; the server's own commits (0x14, 0x11, 0x2E, the security counter) are
   written at once, and the responses of that request are held until the write has completed
   (NRC 0x72 instead of a positive response when it failed);
4. after the positive response to 0x11 has left, resets: soft (03) the server already began a
   new operation cycle; hard (01) also restarts the app's core and receiver through the app's
   ``reset`` hook and begins a new operation cycle.

The writes are done by :class:`NvmStore` -- on a writer thread in the ECU process (an fsync never
lengthens a period), inline in the deterministic lockstep runs.  Nothing here reads a clock;
with a ``cpu_timer`` injected (the CLI passes :func:`time.thread_time`) each step's own CPU time
is kept in :class:`StepCost` -- what the node's work costs the period, preemption excluded.
"""

from __future__ import annotations

import collections
import dataclasses
import os
import secrets
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ecu.calibration import default_calibration_path
from ecu.fdi.core import EcuInputs, EcuOutputs, ObserverStatus
from ecu.inputs import InputReceiver
from ecu.uds.config import UdsSettings
from ecu.uds.dids import RX_COUNTER_NAMES, LiveValues
from ecu.uds.dispatcher import Application, DiagnosticServer, ServerConfig
from ecu.uds.dtc import SnapshotValues
from ecu.uds.memory import DtcMemory, InputHealth, candidate_mask, monitor_results
from ecu.uds.nvm import CommitScheduler, NvmImage, encode
from ecu.nvmstore import NvmStore
from ecu.uds.nvmfile import LoadResult
from ecu.uds.services import NEGATIVE_RESPONSE_SID, POSITIVE_RESPONSE_OFFSET, Nrc, ResetType, negative_response
from ecu.uds.tuning import TuningStore
from sbwbus.errors import ConfigError

NVM_FILE_NAME = "nvm.bin"
STATE_DIR_NAME = "sbw-fdi"
_SETTLED = (ObserverStatus.SLIDING, ObserverStatus.REACHING)


@dataclasses.dataclass(slots=True)
class StepCost:
    """CPU time of the node's steps (measured with the injected ``cpu_timer``).

    Attributes
    ----------
    steps, request_steps:
        Steps timed; of them, steps that served at least one request.
    worst_s, worst_request_s:
        Longest step [s]; longest step that served a request [s].
    worst_services:
        The service IDs of the requests served in the longest request step.
    """

    steps: int = 0
    request_steps: int = 0
    worst_s: float = 0.0
    worst_request_s: float = 0.0
    worst_services: tuple[int, ...] = ()

    def record(self, cost_s: float, services: tuple[int, ...]) -> None:
        """Add one step of ``cost_s`` [s] that served ``services``."""
        self.steps += 1
        if cost_s > self.worst_s:
            self.worst_s = cost_s
        if services:
            self.request_steps += 1
            if cost_s > self.worst_request_s:
                self.worst_request_s = cost_s
                self.worst_services = services

    def summary(self) -> str:
        """One line fragment for the ``stopped:`` line."""
        services = " ".join(f"{sid:02X}" for sid in self.worst_services) or "-"
        return (f"uds_steps={self.steps} uds_request_steps={self.request_steps} "
                f"uds_worst_step={self.worst_s * 1e6:.0f}us uds_worst_request_step={self.worst_request_s * 1e6:.0f}us "
                f"(services {services})")


def default_nvm_path() -> Path:
    """``$XDG_STATE_HOME/sbw-fdi/nvm.bin`` when ``XDG_STATE_HOME`` is absolute, else
    ``~/.local/state/sbw-fdi/nvm.bin``."""
    xdg = os.environ.get("XDG_STATE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".local" / "state"
    return base / STATE_DIR_NAME / NVM_FILE_NAME


def calibration_document(path: str | Path | None) -> tuple[dict[str, Any], str]:
    """The parsed calibration TOML and its name (the shipped one when ``path`` is None), for the
    tuning store; ``load_calibration`` has validated the same file before."""
    file = Path(path) if path is not None else default_calibration_path()
    try:
        with open(file, "rb") as handle:
            return tomllib.load(handle), str(file)
    except (OSError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"calibration file cannot be read: {error}", str(file)) from None


class PersistentState:
    """What a start reads from the NVM file: the image's parts, and the one-line notices."""

    def __init__(self, result: LoadResult, document: dict[str, Any], source: str) -> None:
        image = result.image
        self.refused = result.refused
        self.notices: list[str] = [result.message] if result.message else []
        self.image = image
        overrides = dict(image.tuning) if image is not None else {}
        try:
            self.tuning = TuningStore(document, source, overrides)
        except ConfigError as error:        # a new calibration file refuses the old overrides
            self.notices.append(f"tuning overrides of the fault memory dropped: {error}")
            self.tuning = TuningStore(document, source, {})


class EcuDiagnostics(Application):
    """The diagnostic node of one ECU app (module docstring).

    Parameters
    ----------
    transport:
        A transport of :mod:`ecu.udstransport` (its ``send_frame``, if any, is the app's).
    settings:
        Secret, identification and CAN IDs (:mod:`ecu.uds.config`).
    nvm:
        Where the image is written.
    state:
        What the start read from it (:class:`PersistentState`).
    now_s:
        The start time [s] on the tick time base.
    rng:
        ``rng(n) -> n random bytes`` (seeds; the secret when none is configured).
    server_config:
        Timing of the server; its ``secret`` is replaced by the configured one.
    commit_interval_s:
        Shortest time between two writes caused by status changes [s].
    cpu_timer:
        ``cpu_timer() -> s``, the calling thread's CPU time (:func:`time.thread_time`): each
        step's cost is kept in :attr:`cost`; None measures nothing.

    Attributes
    ----------
    memory : DtcMemory
    server : DiagnosticServer
    tuning : TuningStore
    requests, responses : int
        Counters since start.
    cost : StepCost
        The steps' CPU time (with a ``cpu_timer``).
    """

    def __init__(self, transport, settings: UdsSettings, nvm: NvmStore, state: PersistentState,
                 now_s: float = 0.0, rng: Callable[[int], bytes] = secrets.token_bytes,
                 server_config: ServerConfig | None = None, commit_interval_s: float = 1.0,
                 cpu_timer: Callable[[], float] | None = None) -> None:
        self.transport = transport
        self.settings = settings
        self.addresses = settings.addresses
        self.ids = settings.addresses.all_ids
        self._request_ids = settings.addresses.request_ids
        self.nvm = nvm
        self.tuning = state.tuning
        self.notices = list(state.notices)
        self.memory = DtcMemory()
        failed = 0
        config = server_config or ServerConfig(secret=b"\x00" * 16)
        if state.image is not None:
            self.memory.restore(state.image.dtcs)
            failed = min(state.image.failed_attempts, config.max_attempts)
        self.memory.new_operation_cycle()            # a start begins an operation cycle
        self.memory.report_nvm(not state.refused, now_s)
        config = dataclasses.replace(config, secret=settings.secret_or(rng))
        self.server = DiagnosticServer(config, self.memory, self, rng, now_s, failed)
        self.scheduler = CommitScheduler(commit_interval_s)
        self.scheduler.mark()                        # the new cycle's status: written soon
        self.requests = 0
        self.responses = 0
        self.reset_handler: Callable[[ResetType], None] | None = None
        self._live: tuple[EcuInputs, EcuOutputs, InputReceiver] | None = None
        self._held: collections.deque[tuple[int | None, list[tuple[int | None, bytes]]]] = collections.deque()
        self._now_s = now_s
        self._commit_generation: int | None = None
        self._reset: ResetType | None = None
        self._cpu_timer = cpu_timer
        self.cost = StepCost()

    # -- the period ---------------------------------------------------------------------------

    @property
    def tx_enabled(self) -> bool:
        """Whether the cyclic frames are sent (CommunicationControl)."""
        return self.server.tx_enabled

    @property
    def rx_enabled(self) -> bool:
        """Whether the normal frames are received (CommunicationControl)."""
        return self.server.rx_enabled

    def on_frame(self, frame_id: int, data: bytes, is_extended: bool = False, is_remote: bool = False,
                 is_fd: bool = False) -> None:
        """A frame of a diagnostic ID from the app's drain (the response ID is ignored)."""
        if frame_id in self._request_ids:
            self.transport.on_frame(frame_id, data, is_extended, is_remote, is_fd)

    def step(self, t: float, inputs: EcuInputs, outputs: EcuOutputs, receiver: InputReceiver) -> None:
        """One period at tick time ``t`` [s] (module docstring), its CPU time kept in :attr:`cost`."""
        timer = self._cpu_timer
        if timer is None:
            self._step(t, inputs, outputs, receiver)
            return
        begin = timer()
        services = self._step(t, inputs, outputs, receiver)
        self.cost.record(timer() - begin, services)

    def _step(self, t: float, inputs: EcuInputs, outputs: EcuOutputs, receiver: InputReceiver) -> tuple[int, ...]:
        """The work of :meth:`step`; returns the service IDs of the requests it served."""
        self._live = (inputs, outputs, receiver)
        self._now_s = t
        server = self.server
        if self.server.rx_enabled:
            health = {name: InputHealth(rx.values is not None, rx.timed_out, rx.crc.active or rx.counter.active)
                      for name, rx in receiver.messages.items()}
        else:
            health = {}
        settled = inputs.valid and outputs.observer_status in _SETTLED
        results = monitor_results(outputs.states, settled, health)
        values = SnapshotValues(inputs.speed_m_per_s, inputs.yaw_rate_rad_per_s, inputs.steering_angle_rad,
                                outputs.magnitudes, candidate_mask(outputs.candidates))
        if self.memory.update(results, t, values):
            self.scheduler.mark()
        transport = self.transport
        transport.process()
        services: tuple[int, ...] = ()
        for request, functional in transport.requests():
            services += (request[0] if request else 0,)
            self.requests += 1
            self._commit_generation = None
            responses = server.process(request, functional, t)
            self._hold(request[0] if request else 0, responses)
        polled = server.poll(t)
        if polled:
            self._hold(None, polled)
        self._release()
        if server.reset_requested is not None and self._reset is None and not self._held:
            self._reset = server.reset_requested
            server.reset_requested = None
        elif self._reset is not None and transport.idle:
            self._do_reset(t)
        if self.scheduler.due(t) and self.nvm.idle:
            self.nvm.submit(self._image())
            self.scheduler.written(t)
        transport.process()
        return services

    def _hold(self, sid: int | None, responses: list[bytes]) -> None:
        if not responses:
            return
        generation = self._commit_generation
        self._commit_generation = None
        self._held.append((generation, [(sid, response) for response in responses]))

    def _release(self) -> None:
        held = self._held
        while held:
            generation, responses = held[0]
            written = True if generation is None else self.nvm.status(generation)
            if written is None:
                return                      # the write of this request's commit is pending
            held.popleft()
            for sid, response in responses:
                if not written and response[:1] != bytes((NEGATIVE_RESPONSE_SID,)) and sid is not None:
                    response = negative_response(sid, Nrc.GENERAL_PROGRAMMING_FAILURE)
                    if sid + POSITIVE_RESPONSE_OFFSET == 0x51:
                        self.server.reset_requested = None
                self.transport.send(response)
                self.responses += 1

    def _do_reset(self, t: float) -> None:
        reset, self._reset = self._reset, None
        if reset is ResetType.HARD:
            self.memory.new_operation_cycle()
            self.scheduler.mark()
            if self.reset_handler is not None:
                self.reset_handler(reset)
        else:
            self.scheduler.mark()

    def _image(self) -> bytes:
        return encode(NvmImage(self.memory.records(), self.server.failed_attempts, dict(self.tuning.overrides)))

    def close(self) -> None:
        """Write a dirty image, finish the writes and release the transport (at the stop)."""
        if self.scheduler.dirty:
            self.nvm.submit(self._image())
        self.nvm.close()
        self.transport.close()

    # -- Application (called by the server) ---------------------------------------------------

    def read_data(self, did: int) -> bytes | None:
        data = self.settings.identification.read(did)
        if data is None:
            data = self.tuning.read(did)
        if data is None and self._live is not None:
            data = self._live_values().read(did)
        return data

    def _live_values(self) -> LiveValues:
        inputs, outputs, receiver = self._live
        counters = receiver.counters
        return LiveValues(outputs.magnitudes, outputs.states, candidate_mask(outputs.candidates),
                          int(outputs.observer_status), tuple(getattr(counters, n) for n in RX_COUNTER_NAMES),
                          inputs.speed_m_per_s, inputs.yaw_rate_rad_per_s, inputs.steering_angle_rad)

    def write_data(self, did: int, data: bytes) -> int:
        code = self.tuning.write(did, data)
        if code and self.tuning.last_refusal:
            self.notices.append(f"tuning write of DID 0x{did:04X} refused: {self.tuning.last_refusal}")
        return code

    def commit(self) -> bool:
        generation = self.nvm.submit(self._image())
        self._commit_generation = generation
        self.scheduler.written(self._now_s)
        status = self.nvm.status(generation)
        return status is not False

    def self_test(self) -> bytes:
        live_ok = self._live is not None and self._live[0].valid
        return b"\x00" if live_ok and self.nvm.errors == 0 else b"\x01"
