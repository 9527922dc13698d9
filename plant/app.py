"""The plant's I/O shell: ``PlantApp.tick(k, t)`` steps the vehicle and sends its sensor frames.

The only plant module of the periodic path that imports ``can``.  Per tick:

1. :meth:`plant.simulator.PlantSimulator.step_to` ``t`` (scenario time [s]);
2. encode the sensor frames — steering encoder (``SasSteering``), actuator torque
   (``SasTorque``), yaw rate (``YrsYawRate``), sideslip + validity (``InsSideslip``), speed
   (``InsSpeed``) — with the E2E counter and CRC, and, when ``truth`` is on, the injected-fault
   truth (``PlantTruth``, unprotected);
3. send them (:meth:`PlantApp._send` is the hook).

Values saturate to the DBC ranges (the codec clamps, ±inf included), so encoding never raises
for a value.  NaN never reaches the bus: a NaN sideslip is sent as ``Sideslip=0,
SideslipValid=0`` (the INS says "invalid"); any other NaN skips that frame this tick
(``nan_frames`` counts it; the E2E counter does not advance) and the ECU times it out.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import can

from plant.simulator import PlantSample, PlantSimulator
from sbwbus.bus import FrameSender
from sbwbus.codec import Codec, MessageCodec
from sbwbus.e2e import E2EProtector
from sbwbus.errors import ConfigError

#: Message -> {signal: PlantSample field}, sent every tick.
SENSOR_SIGNALS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "SasSteering": {"SteerAngle": "measured_steering_angle_rad",
                    "SteerRate": "measured_steering_rate_rad_per_s"},
    "SasTorque": {"SteerTorqueCmd": "torque_command_n_m"},
    "YrsYawRate": {"YawRate": "measured_yaw_rate_rad_per_s"},
    "InsSideslip": {"Sideslip": "measured_sideslip_rad", "SideslipValid": "sideslip_valid"},
    "InsSpeed": {"VehicleSpeed": "speed_m_per_s"},
})
#: The truth frame, sent only when asked for.
TRUTH_SIGNALS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "PlantTruth": {"TruthYrsFault": "yaw_rate_sensor_fault_rad_per_s",
                   "TruthSasFault": "steering_angle_sensor_fault_rad",
                   "TruthDeltaCaf": "cornering_stiffness_delta_n_per_rad",
                   "TruthDeltaRs": "damping_delta_n_m_s_per_rad"},
})
#: Value signal -> its validity signal: a NaN value is sent as 0 with validity 0.
VALIDITY_SIGNALS: Mapping[str, str] = MappingProxyType({"Sideslip": "SideslipValid"})
PLANT_NODES = "SAS,YRS,INS,PLANT_SIM"


def plant_requirements(truth: bool) -> dict[str, tuple[str, ...]]:
    """``{message: signals}`` the plant needs in the DBC (for ``load_database(require=…)``)."""
    wanted = dict(SENSOR_SIGNALS) | (dict(TRUTH_SIGNALS) if truth else {})
    return {name: tuple(signals) for name, signals in wanted.items()}


class _Frame:
    """One message the plant sends: its codec, protector and where each value comes from."""

    __slots__ = ("codec", "protector", "fields", "validity")

    def __init__(self, codec: MessageCodec, signals: Mapping[str, str], source: str) -> None:
        missing = [name for name in signals if name not in codec.names]
        extra = [name for name in codec.names if name not in signals]
        if missing or extra:
            raise ConfigError(f"message '{codec.name}': plant signals {sorted(signals)} do not "
                              f"match the DBC's {list(codec.names)}", source)
        self.codec = codec
        self.protector = E2EProtector(codec) if codec.protected else None
        self.fields = tuple(signals[name] for name in codec.names)
        self.validity = tuple((codec.index(value), codec.index(flag))
                              for value, flag in VALIDITY_SIGNALS.items()
                              if value in signals and flag in signals)

    def payload(self, sample: PlantSample) -> bytes | None:
        """The frame's bytes for ``sample``, or ``None`` when a value is NaN."""
        values = [float(getattr(sample, field)) for field in self.fields]
        for value_index, flag_index in self.validity:
            if values[value_index] != values[value_index]:
                values[value_index] = 0.0
                values[flag_index] = 0.0
        if any(value != value for value in values):
            return None
        if self.protector is not None:
            return self.protector.protect(values)
        return self.codec.encode(values)


class PlantApp(FrameSender):
    """The vehicle on one bus.

    Parameters
    ----------
    bus:
        An open python-can bus.
    codec:
        The DBC codecs.
    simulator:
        The scenario's plant.
    truth:
        Also send ``PlantTruth`` (off by default: a real vehicle has no truth).

    Raises
    ------
    ConfigError
        The DBC lacks a message or signal the plant sends.
    """

    def __init__(self, bus: can.BusABC, codec: Codec, simulator: PlantSimulator,
                 truth: bool = False) -> None:
        codec.require(plant_requirements(truth))
        wanted = dict(SENSOR_SIGNALS) | (dict(TRUTH_SIGNALS) if truth else {})
        self.bus = bus
        self.simulator = simulator
        self.truth = truth
        self._frames = tuple(_Frame(codec[name], signals, codec.source) for name, signals in wanted.items())
        self.nan_frames = 0
        self.tx_errors = 0
        self.last_sample: PlantSample | None = None

    def tick(self, k: int, t: float) -> PlantSample:
        """Step the plant to ``t`` [s] and send this tick's frames; return the sample."""
        sample = self.simulator.step_to(t)
        for frame in self._frames:
            data = frame.payload(sample)
            if data is None:
                self.nan_frames += 1
                continue
            self._send(frame.codec.frame_id, data, t)
        self.last_sample = sample
        return sample
