"""The UDS configuration file (``--uds-config FILE``): secret, identification, CAN IDs.

A TOML file with one ``[uds]`` table; every key is optional except that security access can only
be unlocked when ``secret_hex`` is given::

    [uds]
    secret_hex = "00112233445566778899aabbccddeeff"   # >= 16 bytes: the 0x27 key secret
    serial_number = "SBW-BENCH-0001"                   # DID F18C
    vin = "WVWZZZ1JZXW000001"                          # DID F190
    physical_request_id = 0x7E0                        # tester -> ECU
    response_id = 0x7E8                                # ECU -> tester
    functional_request_id = 0x7DF                      # tester -> all ECUs

The secret lives only in this file (never in the code): keep it readable by the ECU's user
alone.  Without a secret the ECU draws a random one per start, so nobody can unlock it (0x27 02
answers 0x35) -- stated on stderr at start.  Reading the file is the only I/O here.
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ecu.uds.dids import Identification
from ecu.uds.security import MIN_SECRET_LENGTH
from sbwbus.errors import ConfigError

DEFAULT_PHYSICAL_REQUEST_ID = 0x7E0
DEFAULT_RESPONSE_ID = 0x7E8
DEFAULT_FUNCTIONAL_REQUEST_ID = 0x7DF
DEFAULT_SERIAL_NUMBER = "SBW-ECU-VIRTUAL"
DEFAULT_VIN = "00000000000000000"
SOFTWARE_VERSION = "sbw-fdi 0.1.0"
_KEYS = {"secret_hex", "serial_number", "vin", "software_version", "physical_request_id", "response_id",
         "functional_request_id"}


@dataclasses.dataclass(frozen=True)
class UdsAddresses:
    """The CAN IDs of the diagnostic messages (11-bit, normal addressing, ISO 15765-2)."""

    physical_request_id: int = DEFAULT_PHYSICAL_REQUEST_ID
    response_id: int = DEFAULT_RESPONSE_ID
    functional_request_id: int = DEFAULT_FUNCTIONAL_REQUEST_ID

    def __post_init__(self) -> None:
        ids = (self.physical_request_id, self.response_id, self.functional_request_id)
        for name, value in zip(("physical_request_id", "response_id", "functional_request_id"), ids):
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0x7FF:
                raise ConfigError(f"uds.{name} = {value!r} must be an 11-bit CAN ID (0..0x7FF)", "UdsAddresses")
        if len(set(ids)) != 3:
            raise ConfigError(f"uds CAN IDs 0x{ids[0]:03X}, 0x{ids[1]:03X}, 0x{ids[2]:03X} must be distinct",
                              "UdsAddresses")

    @property
    def request_ids(self) -> frozenset[int]:
        """The IDs the ECU receives diagnostic requests on."""
        return frozenset((self.physical_request_id, self.functional_request_id))

    @property
    def all_ids(self) -> frozenset[int]:
        """Every diagnostic ID (requests and the response)."""
        return self.request_ids | {self.response_id}


@dataclasses.dataclass(frozen=True)
class UdsSettings:
    """What the configuration file sets.  ``secret`` None: no secret configured."""

    secret: bytes | None = dataclasses.field(default=None, repr=False)
    identification: Identification = Identification(DEFAULT_SERIAL_NUMBER, SOFTWARE_VERSION, DEFAULT_VIN)
    addresses: UdsAddresses = UdsAddresses()
    source: str = "<defaults>"

    def secret_or(self, rng: Callable[[int], bytes]) -> bytes:
        """The configured secret, else 32 random bytes from ``rng`` (nobody can unlock)."""
        return self.secret if self.secret is not None else bytes(rng(32))


def load_uds_settings(path: str | Path | None) -> UdsSettings:
    """Read the UDS configuration file (None: the defaults, no secret).

    Raises
    ------
    ConfigError
        Missing file, bad TOML, unknown key, a secret that is not hex or shorter than 16 bytes,
        a bad identification value or CAN ID (one line naming the key).
    """
    if path is None:
        return UdsSettings()
    source = str(path)
    try:
        with open(path, "rb") as handle:
            document = tomllib.load(handle)
    except FileNotFoundError:
        raise ConfigError("UDS configuration file not found", source) from None
    except OSError as error:
        raise ConfigError(f"UDS configuration file cannot be read ({error.strerror})", source) from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"not valid TOML: {error}", source) from None
    return settings_from_mapping(document, source)


def settings_from_mapping(document: dict[str, Any], source: str) -> UdsSettings:
    """Validate a parsed UDS configuration document (see the module docstring)."""
    extra = sorted(set(document) - {"uds"})
    if extra:
        raise ConfigError(f"unknown section [{extra[0]}]; expected [uds]", source)
    table = document.get("uds", {})
    if not isinstance(table, dict):
        raise ConfigError("[uds] must be a table", source)
    unknown = sorted(set(table) - _KEYS)
    if unknown:
        raise ConfigError(f"unknown key uds.{unknown[0]}; expected one of {sorted(_KEYS)}", source)
    secret = None
    if "secret_hex" in table:
        text = table["secret_hex"]
        try:
            secret = bytes.fromhex(text) if isinstance(text, str) else None
        except ValueError:
            secret = None
        if secret is None:
            raise ConfigError("uds.secret_hex must be a string of hexadecimal digits", source)
        if len(secret) < MIN_SECRET_LENGTH:
            raise ConfigError(f"uds.secret_hex: {len(secret)} bytes, at least {MIN_SECRET_LENGTH} required", source)
    try:
        identification = Identification(table.get("serial_number", DEFAULT_SERIAL_NUMBER),
                                         table.get("software_version", SOFTWARE_VERSION),
                                         table.get("vin", DEFAULT_VIN))
        addresses = UdsAddresses(table.get("physical_request_id", DEFAULT_PHYSICAL_REQUEST_ID),
                                 table.get("response_id", DEFAULT_RESPONSE_ID),
                                 table.get("functional_request_id", DEFAULT_FUNCTIONAL_REQUEST_ID))
    except ConfigError as error:
        raise ConfigError(error.message, source) from None
    return UdsSettings(secret, identification, addresses, source)
