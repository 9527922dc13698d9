"""CRC-8 SAE J1850, table driven, as used by AUTOSAR ``Crc_CalculateCRC8`` and E2E Profile 1.

Parameters of the CRC: polynomial 0x1D, initial value 0xFF, final XOR 0xFF, no reflection.
The check value of ``b"123456789"`` is 0x4B.

Two levels are offered:

- :func:`crc8_j1850` computes the complete CRC of a byte string (init and final XOR applied);
- :func:`crc8_j1850_update` advances the raw register without the final XOR, so that a
  constant prefix (the E2E data ID) can be folded once at start-up and the payload added per
  frame.  ``crc8_j1850(a + b) == crc8_j1850_update(crc8_j1850_update(CRC8_J1850_INIT, a), b)
  ^ CRC8_J1850_XOROUT``.
"""

from __future__ import annotations

from collections.abc import Iterable

CRC8_J1850_POLY = 0x1D
CRC8_J1850_INIT = 0xFF
CRC8_J1850_XOROUT = 0xFF
CRC8_J1850_CHECK = 0x4B


def _make_table(poly: int) -> tuple[int, ...]:
    """Return the 256-entry table of a non-reflected CRC-8 with polynomial ``poly``."""
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: ``CRC8_J1850_TABLE[register ^ byte]`` is the register after one byte.  A tuple: immutable.
CRC8_J1850_TABLE: tuple[int, ...] = _make_table(CRC8_J1850_POLY)


def crc8_j1850_update(register: int, data: Iterable[int]) -> int:
    """Advance the raw CRC register over ``data`` (no initial value, no final XOR).

    Parameters
    ----------
    register:
        The register before ``data``: :data:`CRC8_J1850_INIT` for a fresh CRC.
    data:
        Bytes (or any iterable of ints 0..255).

    Returns
    -------
    int
        The register after ``data``; XOR it with :data:`CRC8_J1850_XOROUT` for the CRC.
    """
    table = CRC8_J1850_TABLE
    for byte in data:
        register = table[register ^ byte]
    return register


def crc8_j1850(data: Iterable[int]) -> int:
    """Return the CRC-8 SAE J1850 of ``data`` (init 0xFF, final XOR 0xFF).

    Parameters
    ----------
    data:
        Bytes (or any iterable of ints 0..255).

    Returns
    -------
    int
        The CRC, 0..255.  ``crc8_j1850(b"123456789") == 0x4B``.
    """
    return crc8_j1850_update(CRC8_J1850_INIT, data) ^ CRC8_J1850_XOROUT
