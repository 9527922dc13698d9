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
FLAG_SUFFIXES = ("Timeout", "CrcError", "CounterError")
OUTPUT_MESSAGES = (STATUS, "EcuSensorFault", "EcuParamFault", VIRTUAL, HEALTH, RX_ERRORS)
#: ``{message: signals}`` the encoder needs in the DBC (for ``Codec.require``), DBC order.
OUTPUT_REQUIREMENTS: Mapping[str, tuple[str, ...]] = MappingProxyType({
    STATUS: (*(state for state, *_ in FAULT_SIGNALS.values()), "ObserverStatus", "NotIsolableMask"),
    "EcuSensorFault": ("YrsFaultEst", "SasFaultEst"),
    "EcuParamFault": ("DeltaCafEst", "DeltaRsEst"),
    VIRTUAL: tuple(VIRTUAL_SIGNALS),
    HEALTH: ("LoopOverruns", "WorstExecTime", "RxErrorFrames", "RxTimeouts"),
    RX_ERRORS: ("RxBadDlc", "RxBadCrc", "RxCounterErrors", "RxUnknownIds"),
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
        health = self._messages[HEALTH]
        frames.append((health.frame_id, health.encode(health.from_dict({
            "LoopOverruns": overruns, "WorstExecTime": worst_exec_s,
            "RxErrorFrames": counters.error_frames, "RxTimeouts": counters.timeouts}))))
        errors = self._messages[RX_ERRORS]
        frames.append((errors.frame_id, errors.encode(errors.from_dict({
            "RxBadDlc": counters.bad_dlc, "RxBadCrc": counters.bad_crc,
            "RxCounterErrors": counters.counter_errors, "RxUnknownIds": counters.unknown_ids}))))
        return frames

    def _virtual(self, virtual: VirtualSensors) -> tuple[int, bytes]:
        message = self._messages[VIRTUAL]
        values = {signal: getattr(virtual, field) for signal, field in VIRTUAL_SIGNALS.items()}
        values = {name: int(value) if isinstance(value, (bool, int)) else value
                  for name, value in values.items()}
        return message.frame_id, self._protectors[VIRTUAL].protect(message.from_dict(values))

    def _status(self, outputs: EcuOutputs) -> tuple[int, bytes]:
        status = self._messages[STATUS]
        values: dict[str, float] = dict.fromkeys(status.names, 0)
        values["ObserverStatus"] = int(outputs.observer_status)
        mask = 0
        for fault, (state_signal, _, _, bit) in FAULT_SIGNALS.items():
            values[state_signal] = int(outputs.states[fault])
            if fault in outputs.candidates:
                mask |= 1 << bit
        values["NotIsolableMask"] = mask
        for name, flags in self.receiver.flags().items():
            signals = self._flag_names.get(name)
            if signals is not None:
                for signal, flag in zip(signals, flags):
                    values[signal] = int(flag)
        return status.frame_id, self._protectors[STATUS].protect(status.from_dict(values))
