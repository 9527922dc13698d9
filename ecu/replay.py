"""``sbw-ecu replay LOG``: the same ECU app over a recorded log, the log's timestamps as clock.

Any log python-can reads (``can.LogReader``: candump ``-L`` ``.log``, ``.asc``, ``.blf``,
``.trc`` …) is streamed in file order.  With ``t0`` the first frame's timestamp, tick ``k`` is
at ``t0 + k * period``; a frame stamped ``ts`` belongs to the first tick at or after it
(``ts <= t0 + k * period``).  Each time a frame crosses a period boundary the ticks up to it
run, each after its frames were fed — exactly what the lockstep does (plant sends at ``t``,
the ECU ticks at ``t``), as fast as the CPU allows.

- frames the ECU itself sends (its IDs in the DBC) are dropped from the input: the replayed
  ECU makes its own;
- everything else reaches :class:`ecu.app.EcuApp` unchanged through :class:`ReplayBus`, a
  python-can bus whose ``_recv_internal`` hook serves the fed frames and whose ``send`` writes
  to ``DIR/ecu.log`` (candump ``-L``, ``can.CanutilsLogWriter``);
- ``PlantTruth`` frames, when present, give the injected truth (held between frames) and
  ``DIR/metrics.json`` is scored with :func:`ecu.metrics.score` over
  :func:`ecu.metrics.intervals_from_truth`.

Nothing depends on the wall clock (no loop stats are measured), so the same log gives
byte-identical outputs.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import os
import struct
from collections.abc import Iterator
from pathlib import Path
from types import MappingProxyType

import can
import numpy as np

from ecu.app import EcuApp, EcuAppConfig
from ecu.calibration import EcuCalibration
from ecu.fdi.core import CoreTuning, EcuCore
from ecu.inputs import ECU_NODE
from ecu.metrics import intervals_from_truth, score
from ecu.fdi.model import FAULT_NAMES
from sbwbus.codec import Codec
from sbwbus.errors import ConfigError

TRUTH_MESSAGE = "PlantTruth"
#: PlantTruth signal of each fault.
TRUTH_SIGNALS = MappingProxyType({
    "yaw_rate_sensor": "TruthYrsFault", "steering_angle_sensor": "TruthSasFault",
    "cornering_stiffness": "TruthDeltaCaf", "damping": "TruthDeltaRs"})
ECU_LOG = "ecu.log"
METRICS = "metrics.json"
LOG_CHANNEL = "vcan0"
_BOUNDARY_EPS = 1e-6          # of a period: a frame this close after a boundary belongs to it
#: What python-can's readers raise for a file they cannot read.
_READER_ERRORS = (ValueError, OSError, IndexError, struct.error, NotImplementedError,
                  ImportError, can.io.blf.BLFParseError)


class ReplayBus(can.BusABC):
    """A bus fed by the replay: ``recv`` serves :meth:`feed`-ed frames, ``send`` logs."""

    def __init__(self, writer: can.io.generic.MessageWriter | None, **kwargs: object) -> None:
        super().__init__(channel="replay", **kwargs)
        self.channel_info = "sbw-ecu replay"
        self._pending: collections.deque[can.Message] = collections.deque()
        self._writer = writer

    def feed(self, message: can.Message) -> None:
        """Queue a frame from the log for the next drain."""
        self._pending.append(message)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self._pending.popleft() if self._pending else None), False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Write the ECU's frame to the output log."""
        if self._writer is not None:
            msg.channel = LOG_CHANNEL
            self._writer.on_message_received(msg)


@dataclasses.dataclass(frozen=True)
class ReplayResult:
    """What a replay did."""

    ticks: int
    frames_read: int
    ecu_log: Path
    metrics_path: Path | None
    metrics: dict | None


def replay(log: str | os.PathLike[str], out_dir: str | os.PathLike[str], codec: Codec,
           calibration: EcuCalibration, tuning: CoreTuning = CoreTuning(),
           app_config: EcuAppConfig = EcuAppConfig()) -> ReplayResult:
    """Replay ``log`` through a fresh ECU at ``calibration``'s period; write into ``out_dir``.

    Raises
    ------
    ConfigError
        The log is missing, of an unknown format or unreadable.
    """
    source = check_log(log)
    period = calibration.observer.period_s
    own_ids = {message.frame_id for message in codec.sent_by(ECU_NODE)}
    truth_codec = codec[TRUTH_MESSAGE] if TRUTH_MESSAGE in codec else None
    truth_index = ({fault: truth_codec.index(signal) for fault, signal in TRUTH_SIGNALS.items()}
                   if truth_codec is not None else {})
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    columns = _Columns()
    truth_now = dict.fromkeys(FAULT_NAMES, 0.0)
    seen_truth = False
    frames = 0
    t0: float | None = None
    next_k = 0
    with can.CanutilsLogWriter(out / ECU_LOG, channel=LOG_CHANNEL) as writer, \
            ReplayBus(writer) as bus:
        app = EcuApp(bus, codec, EcuCore(calibration, tuning), app_config)

        def run_tick(k: int) -> None:
            outputs = app.tick(k, t0 + k * period)
            columns.add(k * period, truth_now, outputs)

        for message in _read(source):
            frames += 1
            if t0 is None:
                t0 = message.timestamp
            k = max(0, math.ceil((message.timestamp - t0) / period - _BOUNDARY_EPS))
            while next_k < k:
                run_tick(next_k)
                next_k += 1
            if message.is_error_frame or message.is_extended_id:
                bus.feed(message)
                continue
            if message.arbitration_id in own_ids:
                continue
            if truth_codec is not None and message.arbitration_id == truth_codec.frame_id:
                if len(message.data) == truth_codec.length and not message.is_remote_frame:
                    values = truth_codec.decode(bytes(message.data))
                    truth_now = {fault: float(values[i]) for fault, i in truth_index.items()}
                    seen_truth = True
            bus.feed(message)
        if t0 is not None:
            run_tick(next_k)
            next_k += 1
    metrics = metrics_path = None
    if seen_truth:
        metrics = columns.score(Path(source).stem, period)
        metrics_path = out / METRICS
        metrics_path.write_text(json.dumps(metrics, indent=2, sort_keys=True,
                                           default=_json_default) + "\n")
    return ReplayResult(next_k, frames, out / ECU_LOG, metrics_path, metrics)


def check_log(log: str | os.PathLike[str]) -> str:
    """Return ``log`` as a string once it is a file python-can has a reader for.

    Raises
    ------
    ConfigError
        Missing file or unknown log format.
    """
    source = os.fspath(log)
    if not os.path.isfile(source):
        raise ConfigError("log file not found", source)
    try:
        can.LogReader(source).stop()
    except _READER_ERRORS as error:
        raise ConfigError(f"cannot read log: {' '.join(str(error).split())}", source) from None
    return source


def _read(source: str) -> Iterator[can.Message]:
    """Messages of the log; a reader failure becomes a ConfigError naming the file."""
    try:
        reader = can.LogReader(source)
    except _READER_ERRORS as error:
        raise ConfigError(f"cannot read log: {' '.join(str(error).split())}", source) from None
    with reader:
        iterator = iter(reader)
        while True:
            try:
                message = next(iterator)
            except StopIteration:
                return
            except _READER_ERRORS as error:
                raise ConfigError(f"cannot read log: {' '.join(str(error).split())}",
                                  source) from None
            yield message


class _Columns:
    """Per-tick columns for scoring."""

    def __init__(self) -> None:
        self.time_s: list[float] = []
        self.truth: dict[str, list[float]] = {name: [] for name in FAULT_NAMES}
        self.reconstructed: dict[str, list[float]] = {name: [] for name in FAULT_NAMES}
        self.states: dict[str, list[int]] = {name: [] for name in FAULT_NAMES}
        self.candidates: list[tuple[str, ...]] = []

    def add(self, t: float, truth: dict[str, float], outputs) -> None:
        self.time_s.append(t)
        for name in FAULT_NAMES:
            self.truth[name].append(truth[name])
            self.reconstructed[name].append(float(outputs.magnitudes[name]))
            self.states[name].append(int(outputs.states[name]))
        self.candidates.append(tuple(outputs.candidates))

    def score(self, name: str, period: float) -> dict:
        time_s = np.asarray(self.time_s)
        truth = {k: np.asarray(v) for k, v in self.truth.items()}
        reconstructed = {k: np.asarray(v) for k, v in self.reconstructed.items()}
        states = {k: np.asarray(v, dtype=np.int8) for k, v in self.states.items()}
        return score(time_s, truth, reconstructed, states, intervals_from_truth(time_s, truth),
                     self.candidates, name, period)


def _json_default(value: object) -> object:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {value!r}")
