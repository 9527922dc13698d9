"""Transmit side of the ECU: core outputs and loop/RX health as DBC payloads, pure (no ``can``).

:class:`OutputEncoder.encode` returns ``[(frame_id, payload), ...]`` for one period, in DBC
order of the ECU's messages:

- ``EcuFaultStatus`` (E2E): observer status, the four fault states, per input message the
  timeout / CRC / counter comm-fault flags (signals ``<Message>Timeout``, ``<Message>CrcError``,
  ``<Message>CounterError``), and the not-isolable candidate mask;
- ``EcuSensorFault``, ``EcuParamFault`` (E2E): reconstructed magnitudes [SI];
- ``EcuVirtualSensors`` (E2E): yaw rate and steering angle with a confirmed sensor fault removed,
  each with its qualifier, and the observer's sideslip (:mod:`ecu.fdi.virtual`);
- ``EcuHealth``: loop overruns, worst execution time, RX error frames and timeouts;
- ``EcuRxErrors``: bad DLC, bad CRC, counter errors, unknown IDs.

Values saturate to the DBC ranges (the codec does it; counters stop at 65535).  A NaN
magnitude never reaches the bus: that frame is not sent this period (``nan_frames`` counts it)
and its E2E counter does not advance, so the receiver sees no gap.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from ecu.fdi.core import EcuOutputs
from ecu.fdi.virtual import VirtualSensors
from ecu.inputs import InputReceiver
from ecu.fdi.model import FAULT_NAMES
from sbwbus.codec import Codec, MessageCodec
from sbwbus.e2e import E2EProtector
from sbwbus.errors import ConfigError

#: Per fault: (state signal, magnitude signal, magnitude message, bit of NotIsolableMask).
FAULT_SIGNALS: Mapping[str, tuple[str, str, str, int]] = MappingProxyType({
    "yaw_rate_sensor": ("FaultStateYrs", "YrsFaultEst", "EcuSensorFault", 0),
    "steering_angle_sensor": ("FaultStateSas", "SasFaultEst", "EcuSensorFault", 1),
    "cornering_stiffness": ("FaultStateCaf", "DeltaCafEst", "EcuParamFault", 2),
    "damping": ("FaultStateRs", "DeltaRsEst", "EcuParamFault", 3),
})
STATUS = "EcuFaultStatus"
HEALTH = "EcuHealth"
RX_ERRORS = "EcuRxErrors"
VIRTUAL = "EcuVirtualSensors"
#: Signals of ``EcuVirtualSensors`` in DBC order, from the fields of :class:`VirtualSensors`.
VIRTUAL_SIGNALS: Mapping[str, str] = MappingProxyType({
    "YawRateQualifier": "yaw_rate_qualifier", "SteerAngleQualifier": "steering_angle_qualifier",
    "YawRateCorrected": "yaw_rate_rad_per_s", "SteerAngleCorrected": "steering_angle_rad",
    "SideslipEst": "sideslip_rad", "SideslipEstValid": "sideslip_valid",
})
#: Signals of ``EcuHealth``: the loop's ``overruns`` / ``worst_exec_s`` (arguments of
#: :meth:`OutputEncoder.encode`) and fields of :class:`~ecu.inputs.RxCounters`.
HEALTH_SIGNALS: Mapping[str, str] = MappingProxyType({
    "LoopOverruns": "overruns", "WorstExecTime": "worst_exec_s", "RxErrorFrames": "error_frames",
    "RxTimeouts": "timeouts",
})
#: Signals of ``EcuRxErrors``: fields of :class:`~ecu.inputs.RxCounters`.
RX_ERROR_SIGNALS: Mapping[str, str] = MappingProxyType({
    "RxBadDlc": "bad_dlc", "RxBadCrc": "bad_crc", "RxCounterErrors": "counter_errors", "RxUnknownIds": "unknown_ids",
})
FLAG_SUFFIXES = ("Timeout", "CrcError", "CounterError")
OUTPUT_MESSAGES = (STATUS, "EcuSensorFault", "EcuParamFault", VIRTUAL, HEALTH, RX_ERRORS)
#: ``{message: signals}`` the encoder needs in the DBC (for ``Codec.require``), DBC order.
OUTPUT_REQUIREMENTS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    STATUS: (*(state for state, *_ in FAULT_SIGNALS.values()), "ObserverStatus", "NotIsolableMask"),
    "EcuSensorFault": ("YrsFaultEst", "SasFaultEst"),
    "EcuParamFault": ("DeltaCafEst", "DeltaRsEst"),
    VIRTUAL: tuple(VIRTUAL_SIGNALS),
    HEALTH: tuple(HEALTH_SIGNALS),
    RX_ERRORS: tuple(RX_ERROR_SIGNALS),
})


class OutputEncoder:
    """Encodes one period of ECU outputs; holds the E2E protectors (alive counters).

    Parameters
    ----------
    codec:
        The DBC codecs.
    receiver:
        The input side whose flags and counters are reported.

    Raises
    ------
    ConfigError
        The DBC lacks an output message or signal the ECU sends.
    """

    def __init__(self, codec: Codec, receiver: InputReceiver) -> None:
        codec.require(OUTPUT_REQUIREMENTS)
        self.codec = codec
        self.receiver = receiver
        self.nan_frames = 0
        self._messages: dict[str, MessageCodec] = {name: codec[name] for name in OUTPUT_MESSAGES}
        self._protectors = {name: E2EProtector(message)
                            for name, message in self._messages.items() if message.protected}
        status = self._messages[STATUS]
        self._flag_names = {name: tuple(f"{name}{suffix}" for suffix in FLAG_SUFFIXES)
                            for name in receiver.messages
                            if all(f"{name}{s}" in status.names for s in FLAG_SUFFIXES)}
        self._magnitude_index = {}
        for fault, (_, signal, message, _) in FAULT_SIGNALS.items():
            self._magnitude_index[fault] = (message, self._messages[message].index(signal))
        # where each value goes in the messages' value tuples (codec order), resolved once: a
        # period fills lists by position instead of building and checking {signal: value} dicts
        self._status_size = len(status.names)
        self._observer_slot = status.index("ObserverStatus")
        self._mask_slot = status.index("NotIsolableMask")
        self._state_slots = tuple((fault, status.index(state), 1 << bit)
                                  for fault, (state, _, _, bit) in FAULT_SIGNALS.items())
        self._flag_slots = tuple((rx, tuple(status.index(signal) for signal in self._flag_names[name]))
                                 for name, rx in receiver.messages.items() if name in self._flag_names)
        self._virtual_fields = _fields_in_codec_order(codec, self._messages[VIRTUAL], VIRTUAL_SIGNALS)
        self._health_fields = _fields_in_codec_order(codec, self._messages[HEALTH], HEALTH_SIGNALS)
        self._errors_fields = _fields_in_codec_order(codec, self._messages[RX_ERRORS], RX_ERROR_SIGNALS)

    def encode(self, outputs: EcuOutputs, overruns: int, worst_exec_s: float
               ) -> list[tuple[int, bytes]]:
        """Return the payloads of one period (see the module docstring)."""
        frames = [self._status(outputs)]
        magnitudes = {"EcuSensorFault": [0.0, 0.0], "EcuParamFault": [0.0, 0.0]}
        for fault in FAULT_NAMES:
            message, index = self._magnitude_index[fault]
            magnitudes[message][index] = float(outputs.magnitudes[fault])
        for name, values in magnitudes.items():
            if any(value != value for value in values):     # NaN: never on the bus
                self.nan_frames += 1
                continue
            frames.append((self._messages[name].frame_id, self._protectors[name].protect(values)))
        frames.append(self._virtual(outputs.virtual))
        counters = self.receiver.counters
        loop = {"overruns": overruns, "worst_exec_s": worst_exec_s}
        health = self._messages[HEALTH]
        frames.append((health.frame_id, health.encode(
            [loop[field] if field in loop else getattr(counters, field) for field in self._health_fields])))
        errors = self._messages[RX_ERRORS]
        frames.append((errors.frame_id, errors.encode([getattr(counters, field) for field in self._errors_fields])))
        return frames

    def _virtual(self, virtual: VirtualSensors) -> tuple[int, bytes]:
        values = [getattr(virtual, field) for field in self._virtual_fields]
        values = [int(value) if isinstance(value, (bool, int)) else value for value in values]   # enums, flags
        return self._messages[VIRTUAL].frame_id, self._protectors[VIRTUAL].protect(values)

    def _status(self, outputs: EcuOutputs) -> tuple[int, bytes]:
        values: list[float] = [0] * self._status_size
        values[self._observer_slot] = int(outputs.observer_status)
        mask = 0
        states, candidates = outputs.states, outputs.candidates
        for fault, slot, bit in self._state_slots:
            values[slot] = int(states[fault])
            if fault in candidates:
                mask |= bit
        values[self._mask_slot] = mask
        for rx, (timeout, crc, counter) in self._flag_slots:   # InputReceiver.flags, by position
            values[timeout] = int(rx.timed_out)
            values[crc] = int(rx.crc.active)
            values[counter] = int(rx.counter.active)
        return self._messages[STATUS].frame_id, self._protectors[STATUS].protect(values)


def _fields_in_codec_order(codec: Codec, message: MessageCodec, fields: Mapping[str, str]) -> tuple[str, ...]:
    """The source field of each data signal of ``message``, in its codec order.

    Raises
    ------
    ConfigError
        The DBC gives ``message`` a data signal the ECU has no value for.
    """
    unknown = [name for name in message.names if name not in fields]
    if unknown:
        raise ConfigError(f"message '{message.name}' (0x{message.frame_id:03X}): data signal(s) {unknown} "
                          f"the ECU has no value for (it sends {list(fields)})", codec.source)
    return tuple(fields[name] for name in message.names)
