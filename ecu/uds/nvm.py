r"""The persistent image of the fault memory, the security lockout and the tuning, pure codec.

Layout (big-endian)::

    offset  size  field
    0       8     magic b"SBW-NVM\n"
    8       2     format version (1)
    10      4     fingerprint of the DTC table (CRC-32 of its DTC numbers in order)
    14      4     payload length N
    18      N     payload: UTF-8 JSON (sorted keys)
    18+N    4     CRC-32 (zlib) of bytes 0 .. 18+N

Payload: ``{"dtcs": [{"dtc", "status", "occurrences", "aging", "first", "latest"}, ...],
"failed_attempts": n, "tuning": {"section.key": value}}``, a snapshot as the list ``[time_s,
speed, yaw rate, steering angle, magnitude, candidates]`` (floats round-trip exactly).

:func:`decode` checks, in order: length, magic (a foreign file), declared length (truncated or
extended), checksum (corrupt), version, fingerprint (a memory of another DTC table) and every
field; the first failure raises :class:`NvmError` with a one-line reason.  Writing the file
atomically is :mod:`ecu.uds.nvmfile`'s job; :class:`CommitScheduler` decides when.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import zlib
from collections.abc import Mapping
from typing import Any

from ecu.uds.dtc import AGING_CYCLES, COUNTER_MAX, DTC_TABLE, DtcDefinition, DtcRecord, Snapshot
from sbwbus.errors import SbwError

MAGIC = b"SBW-NVM\n"
VERSION = 1
_HEADER = struct.Struct(">8sHII")
_CRC = struct.Struct(">I")
#: Largest payload accepted [bytes] (a sane bound: the real one is a few kB).
MAX_PAYLOAD = 1 << 20


class NvmError(SbwError):
    """An NVM image that is refused; ``str()`` is the one-line reason."""


@dataclasses.dataclass(frozen=True)
class NvmImage:
    """Everything persistent: the DTC records (table order), the security access's failed-attempt
    counter and the tuning overrides."""

    dtcs: tuple[DtcRecord, ...]
    failed_attempts: int = 0
    tuning: Mapping[str, float] = dataclasses.field(default_factory=dict)


def table_fingerprint(table: tuple[DtcDefinition, ...] = DTC_TABLE) -> int:
    """CRC-32 of the table's DTC numbers (3 bytes each, in order)."""
    return zlib.crc32(b"".join(d.number.to_bytes(3, "big") for d in table))


def encode(image: NvmImage, table: tuple[DtcDefinition, ...] = DTC_TABLE) -> bytes:
    """The bytes of ``image`` (deterministic: equal images give equal bytes)."""
    payload = json.dumps({
        "dtcs": [{"dtc": r.number, "status": r.status, "occurrences": r.occurrences, "aging": r.aging,
                  "first": _snapshot_list(r.first), "latest": _snapshot_list(r.latest)} for r in image.dtcs],
        "failed_attempts": image.failed_attempts,
        "tuning": dict(image.tuning),
    }, sort_keys=True, separators=(",", ":")).encode("utf-8")
    body = _HEADER.pack(MAGIC, VERSION, table_fingerprint(table), len(payload)) + payload
    return body + _CRC.pack(zlib.crc32(body))


def _snapshot_list(snapshot: Snapshot | None) -> list | None:
    if snapshot is None:
        return None
    return [snapshot.time_s, snapshot.speed_m_per_s, snapshot.yaw_rate_rad_per_s, snapshot.steering_angle_rad,
            snapshot.magnitude, snapshot.candidates]


def decode(data: bytes, table: tuple[DtcDefinition, ...] = DTC_TABLE) -> NvmImage:
    """The image in ``data``.

    Raises
    ------
    NvmError
        Foreign, truncated, corrupt, another version or DTC table, or an invalid field; the
        message is one line naming what and the values.
    """
    data = bytes(data)
    minimum = _HEADER.size + _CRC.size
    if len(data) < minimum:
        raise NvmError(f"truncated: {len(data)} bytes, a header and checksum need {minimum}")
    magic, version, fingerprint, length = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise NvmError(f"not a fault-memory image: magic {magic!r}, expected {MAGIC!r}")
    if len(data) != minimum + length:
        raise NvmError(f"length mismatch: header declares a {length}-byte payload, the file has "
                       f"{len(data) - minimum}")
    stored_crc = _CRC.unpack_from(data, len(data) - _CRC.size)[0]
    computed_crc = zlib.crc32(data[:-_CRC.size])
    if stored_crc != computed_crc:
        raise NvmError(f"checksum mismatch: stored 0x{stored_crc:08X}, computed 0x{computed_crc:08X}")
    if version != VERSION:
        raise NvmError(f"format version {version}, this ECU reads version {VERSION}")
    expected = table_fingerprint(table)
    if fingerprint != expected:
        raise NvmError(f"foreign DTC table: fingerprint 0x{fingerprint:08X}, this ECU's is 0x{expected:08X}")
    if length > MAX_PAYLOAD:
        raise NvmError(f"payload of {length} bytes exceeds the limit {MAX_PAYLOAD}")
    try:
        document = json.loads(data[_HEADER.size:_HEADER.size + length].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise NvmError(f"payload is not JSON: {error}") from None
    return _image(document, table)


def _image(document: Any, table: tuple[DtcDefinition, ...]) -> NvmImage:
    _keys("payload", document, {"dtcs", "failed_attempts", "tuning"})
    dtcs = document["dtcs"]
    if not isinstance(dtcs, list) or len(dtcs) != len(table):
        count = len(dtcs) if isinstance(dtcs, list) else type(dtcs).__name__
        raise NvmError(f"dtcs: {count} records, the DTC table has {len(table)}")
    records = tuple(_record(item, definition) for item, definition in zip(dtcs, table))
    failed = _integer("failed_attempts", document["failed_attempts"], 0, COUNTER_MAX)
    tuning = document["tuning"]
    if not isinstance(tuning, dict):
        raise NvmError(f"tuning = {tuning!r} must be an object")
    for key, value in tuning.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise NvmError(f"tuning.{key} = {value!r} must be a finite number")
    return NvmImage(records, failed, {key: float(value) for key, value in tuning.items()})


def _keys(name: str, value: Any, keys: set[str]) -> None:
    if not isinstance(value, dict) or set(value) != keys:
        found = sorted(value) if isinstance(value, dict) else type(value).__name__
        raise NvmError(f"{name}: keys {found}, expected {sorted(keys)}")


def _integer(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise NvmError(f"{name} = {value!r} must be an integer in {low}..{high}")
    return value


def _record(item: Any, definition: DtcDefinition) -> DtcRecord:
    label = f"dtc {definition.label}"
    _keys(label, item, {"dtc", "status", "occurrences", "aging", "first", "latest"})
    number = _integer(f"{label}: dtc", item["dtc"], 0, 0xFFFFFF)
    if number != definition.number:
        raise NvmError(f"{label}: record holds DTC 0x{number:06X}, expected 0x{definition.number:06X}")
    status = _integer(f"{label}: status", item["status"], 0, 0xFF)
    if status & 0x80 and not definition.safety_relevant:
        raise NvmError(f"{label}: status 0x{status:02X} has the warning bit set, the DTC is not safety relevant")
    occurrences = _integer(f"{label}: occurrences", item["occurrences"], 0, COUNTER_MAX)
    aging = _integer(f"{label}: aging", item["aging"], 0, AGING_CYCLES - 1)
    first = _snapshot(f"{label}: first", item["first"])
    latest = _snapshot(f"{label}: latest", item["latest"])
    if (first is None) != (latest is None):
        raise NvmError(f"{label}: first and latest snapshots must both be present or both absent")
    return DtcRecord(number, status, occurrences, aging, first, latest)


def _snapshot(name: str, value: Any) -> Snapshot | None:
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != 6:
        raise NvmError(f"{name} = {value!r} must be null or a list of 6 values")
    floats = value[:5]
    if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in floats):
        raise NvmError(f"{name} = {value!r}: the first 5 values must be numbers")
    candidates = _integer(f"{name}: candidates", value[5], 0, 0xFF)
    return Snapshot(*(float(v) for v in floats), candidates)


class CommitScheduler:
    """When to write the image: only after a change, at most once per ``min_interval_s``, at once
    when forced (0x14, 0x11, a security counter change: the caller writes then directly).

    Parameters
    ----------
    min_interval_s:
        Shortest time between two writes caused by status changes [s].
    """

    def __init__(self, min_interval_s: float = 1.0) -> None:
        if not min_interval_s >= 0.0:
            raise ValueError(f"min_interval_s = {min_interval_s!r} must be >= 0")
        self.min_interval_s = float(min_interval_s)
        self.dirty = False
        self._last_s: float | None = None

    def mark(self) -> None:
        """The persistent state changed."""
        self.dirty = True

    def due(self, now_s: float) -> bool:
        """Whether a write is due at ``now_s`` [s]."""
        return self.dirty and (self._last_s is None or now_s - self._last_s >= self.min_interval_s)

    def written(self, now_s: float) -> None:
        """The image was written at ``now_s`` [s]."""
        self.dirty = False
        self._last_s = now_s
