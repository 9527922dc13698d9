"""The ECU's data identifiers (DIDs): one table, codecs, and the readers of live values, pure.

Every DID has a fixed length and a big-endian layout (a :mod:`struct` format, or fixed-length
ASCII padded with spaces).  Physical values are IEEE-754 floats in SI units (float32 for live
values, float64 for the time and the tuning values, which must round-trip exactly).

Kinds:

* ``session`` -- 0xF186 activeDiagnosticSession, answered by the server itself;
* ``identification`` -- 0xF18C serial number, 0xF189 software version, 0xF190 VIN, from the
  configuration (:class:`Identification`);
* ``live`` -- the FDI core's outputs and the receive health of the current period
  (:class:`LiveValues`); 0x0114, 0x0120, 0x0121 and 0x0111 are also snapshot DIDs;
* ``snapshot`` -- only in DTC snapshot records (0x19 04);
* ``tuning`` -- observer and decision tuning, readable, writable in the extended session when
  unlocked (:mod:`ecu.uds.tuning`).

``python -m ecu.uds.dtctable`` prints the README's DID list from :data:`DID_TABLE`.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Mapping
from types import MappingProxyType

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.uds.dtc import Snapshot
from sbwbus.errors import ConfigError

#: Order of the receive counters in DID 0x0113 (``ecu.inputs.RxCounters`` field names).
RX_COUNTER_NAMES = ("frames", "error_frames", "unknown_ids", "not_for_ecu", "bad_dlc", "bad_crc",
                    "counter_errors", "invalid_values", "timeouts")
_UINT16_MAX = 0xFFFF


@dataclasses.dataclass(frozen=True)
class DataIdentifier:
    """One DID.

    Attributes
    ----------
    did : int
        The 2-byte identifier.
    name : str
        Short name (the tuning DIDs: the calibration key ``section.key``).
    layout : str
        A big-endian :mod:`struct` format, or ``"ascii<N>"`` for N ASCII characters.
    unit : str
        SI unit of the value(s), ``-`` for none.
    kind : str
        ``session``, ``identification``, ``live``, ``snapshot`` or ``tuning``.
    description : str
        One line for the README.
    """

    did: int
    name: str
    layout: str
    unit: str
    kind: str
    description: str

    @property
    def length(self) -> int:
        """Length of the data record [bytes]."""
        if self.layout.startswith("ascii"):
            return int(self.layout[5:])
        return struct.calcsize(self.layout)

    def encode(self, value) -> bytes:
        """The data record of ``value`` (a number, a tuple for multi-value layouts, or a str)."""
        if self.layout.startswith("ascii"):
            text = str(value)
            if len(text) > self.length or not text.isascii():
                raise ValueError(f"DID 0x{self.did:04X} {self.name}: {text!r} must be at most "
                                 f"{self.length} ASCII characters")
            return text.ljust(self.length).encode("ascii")
        values = value if isinstance(value, tuple) else (value,)
        return struct.pack(self.layout, *values)

    def decode(self, data: bytes):
        """The value of a data record (inverse of :meth:`encode`; ASCII without the padding)."""
        if len(data) != self.length:
            raise ValueError(f"DID 0x{self.did:04X} {self.name}: {len(data)} bytes, expected {self.length}")
        if self.layout.startswith("ascii"):
            return data.decode("ascii").rstrip(" ")
        values = struct.unpack(self.layout, data)
        return values[0] if len(values) == 1 else values


def _d(did, name, layout, unit, kind, description):
    return DataIdentifier(did, name, layout, unit, kind, description)


DID_TABLE: tuple[DataIdentifier, ...] = (
    _d(0xF186, "active_session", ">B", "-", "session", "active diagnostic session (1 default, 3 extended)"),
    _d(0xF18C, "serial_number", "ascii16", "-", "identification", "ECU serial number (configuration)"),
    _d(0xF189, "software_version", "ascii16", "-", "identification", "ECU software version"),
    _d(0xF190, "vin", "ascii17", "-", "identification", "vehicle identification number (configuration)"),
    _d(0x0100, "yaw_rate_sensor", ">f", "rad/s", "live", "reconstructed yaw-rate sensor fault f_gamma"),
    _d(0x0101, "steering_angle_sensor", ">f", "rad", "live", "reconstructed steering-angle sensor fault f_delta"),
    _d(0x0102, "cornering_stiffness", ">f", "N/rad", "live", "reconstructed Delta C_af"),
    _d(0x0103, "damping", ">f", "N m s/rad", "live", "reconstructed Delta R_s"),
    _d(0x0110, "fault_states", ">4B", "-", "live",
       "fault states in FAULT_NAMES order (0 ok, 1 suspected, 2 confirmed, 3 not isolable, 4 not estimable)"),
    _d(0x0111, "candidates", ">B", "-", "live", "not-isolable candidate mask (bit i: FAULT_NAMES[i])"),
    _d(0x0112, "observer_status", ">B", "-", "live", "observer status (0 init, 1 sliding, 2 holding, 3 reaching, 4 speed out of range)"),
    _d(0x0113, "rx_counters", ">9H", "-", "live",
       "input health counters since start, saturating: " + ", ".join(RX_COUNTER_NAMES)),
    _d(0x0114, "speed", ">f", "m/s", "live", "vehicle speed"),
    _d(0x0120, "yaw_rate", ">f", "rad/s", "live", "measured yaw rate gamma"),
    _d(0x0121, "steering_angle", ">f", "rad", "live", "measured front steering angle delta"),
    _d(0x0200, "snapshot_time", ">d", "s", "snapshot", "time of the snapshot (the ECU's time base)"),
    _d(0x0201, "snapshot_magnitude", ">f", "SI", "snapshot",
       "reconstructed magnitude of the DTC's fault (unit of its live DID; 0 for the others)"),
    _d(0x0300, "decision.false_alarms_per_hour", ">d", "1/h", "tuning", "declared false-alarm rate"),
    _d(0x0301, "decision.mis_isolation_probability", ">d", "-", "tuning", "declared mis-isolation probability"),
    _d(0x0302, "decision.false_clears_per_hour", ">d", "1/h", "tuning", "declared false-clear rate"),
    _d(0x0303, "decision.horizon_s", ">d", "s", "tuning", "horizon of the expected-separation rule"),
    _d(0x0304, "decision.separation_window_s", ">d", "s", "tuning", "averaging window of the separation rates"),
    _d(0x0305, "decision.max_coast_s", ">d", "s", "tuning", "longest input gap predicted through"),
    _d(0x0310, "observer.injection_gain", ">d", "-", "tuning", "sliding-mode injection gain rho"),
    _d(0x0311, "observer.boundary_layer_factor", ">d", "-", "tuning", "boundary-layer factor kappa"),
)
DIDS: Mapping[int, DataIdentifier] = MappingProxyType({d.did: d for d in DID_TABLE})
#: The DIDs of a snapshot record, in record order.
SNAPSHOT_DIDS = (0x0200, 0x0114, 0x0120, 0x0121, 0x0201, 0x0111)
ACTIVE_SESSION_DID = 0xF186
_MAGNITUDE_DIDS = {name: 0x0100 + index for index, name in enumerate(FAULT_NAMES)}


def snapshot_record(snapshot: Snapshot) -> bytes:
    """The DIDs and data of one snapshot record (after its record number and DID count)."""
    values = (snapshot.time_s, snapshot.speed_m_per_s, snapshot.yaw_rate_rad_per_s,
              snapshot.steering_angle_rad, snapshot.magnitude, snapshot.candidates)
    return b"".join(did.to_bytes(2, "big") + DIDS[did].encode(value)
                    for did, value in zip(SNAPSHOT_DIDS, values))


@dataclasses.dataclass(frozen=True)
class Identification:
    """The identification DIDs (from the configuration file).

    Raises
    ------
    ConfigError
        A value too long, not printable ASCII, or a VIN that is not 17 characters of
        ``A-Z 0-9`` without I, O, Q (ISO 3779).
    """

    serial_number: str
    software_version: str
    vin: str

    def __post_init__(self) -> None:
        for did, name in ((0xF18C, "serial_number"), (0xF189, "software_version"), (0xF190, "vin")):
            value = getattr(self, name)
            limit = DIDS[did].length
            if not isinstance(value, str) or not value.isascii() or not value.isprintable() \
                    or not 0 < len(value) <= limit:
                raise ConfigError(f"uds.{name} = {value!r} must be 1 to {limit} printable ASCII "
                                  f"characters", "Identification")
        if len(self.vin) != 17 or any(c not in "ABCDEFGHJKLMNPRSTUVWXYZ0123456789" for c in self.vin):
            raise ConfigError(f"uds.vin = {self.vin!r} must be 17 characters A-Z 0-9 without I, O, Q",
                              "Identification")

    def read(self, did: int) -> bytes | None:
        """The data record of an identification DID, None for any other DID."""
        name = {0xF18C: "serial_number", 0xF189: "software_version", 0xF190: "vin"}.get(did)
        return None if name is None else DIDS[did].encode(getattr(self, name))


@dataclasses.dataclass(frozen=True)
class LiveValues:
    """The live values of one period (SI units); ``states`` and ``magnitudes`` keyed by fault
    name, ``rx_counters`` in :data:`RX_COUNTER_NAMES` order."""

    magnitudes: Mapping[str, float]
    states: Mapping[str, FaultState]
    candidates: int
    observer_status: int
    rx_counters: tuple[int, ...]
    speed_m_per_s: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float

    def read(self, did: int) -> bytes | None:
        """The data record of a live DID, None for any other DID."""
        definition = DIDS.get(did)
        if definition is None or definition.kind != "live":
            return None
        return definition.encode(self._value(did))

    def _value(self, did: int):
        for name, magnitude_did in _MAGNITUDE_DIDS.items():
            if did == magnitude_did:
                return _finite(self.magnitudes[name])
        if did == 0x0110:
            return tuple(int(self.states[name]) for name in FAULT_NAMES)
        if did == 0x0111:
            return self.candidates
        if did == 0x0112:
            return int(self.observer_status)
        if did == 0x0113:
            if len(self.rx_counters) != len(RX_COUNTER_NAMES):
                raise ValueError(f"rx_counters has {len(self.rx_counters)} values, expected "
                                 f"{len(RX_COUNTER_NAMES)} ({', '.join(RX_COUNTER_NAMES)})")
            return tuple(min(_UINT16_MAX, max(0, int(count))) for count in self.rx_counters)
        return _finite({0x0114: self.speed_m_per_s, 0x0120: self.yaw_rate_rad_per_s,
                        0x0121: self.steering_angle_rad}[did])


def _finite(value: float) -> float:
    """A float32-representable value: NaN stays NaN (the tester sees "no value"), infinities
    and values beyond float32 saturate."""
    value = float(value)
    if math.isnan(value):
        return value
    return max(-3.4e38, min(3.4e38, value))
