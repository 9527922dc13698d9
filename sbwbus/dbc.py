"""Loading and validating the DBC contract (``dbc/sbw.dbc``).

:func:`load_dbc` loads a DBC with cantools in strict mode and checks the rules the fast codec
and the E2E scheme rely on, raising :class:`~sbwbus.errors.ConfigError` with one line that
names the file, the message or signal, the rule and the value:

- classic CAN: standard 11-bit IDs, DLC 8, no multiplexing, no container messages;
- every signal little-endian, integer (not IEEE float), with a minimum and a maximum that the
  raw field can represent;
- every message periodic: a ``GenMsgCycleTime`` attribute > 0 [ms];
- E2E: a message with an ``E2EDataId`` attribute has exactly one 8-bit, byte-aligned, unsigned
  ``Crc`` signal and one 4-bit unsigned ``Counter`` signal (signal attribute ``E2ESignal``),
  and vice versa; data IDs are unique;
Diagnostic messages (message attribute ``DiagRequest`` or ``DiagResponse`` = ``Yes``: the UDS
requests and responses, ISO-TP frames that are neither periodic nor signal-coded) are only
documented in the DBC: they must have a standard ID and DLC 8, and :func:`load_dbc` leaves them
out of the database it returns (the ECU's diagnostic transport handles their IDs,
:mod:`ecu.udstransport`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Signal
from cantools.database.errors import Error as CantoolsError

from sbwbus.errors import ConfigError

#: The project's DBC: ``<repo>/dbc/sbw.dbc`` in a checkout or an editable install; a wheel
#: carries it as package data ``sbwbus/sbw.dbc`` (a symlink to the same file in the repository).
_REPOSITORY_DBC = Path(__file__).resolve().parent.parent / "dbc" / "sbw.dbc"
DEFAULT_DBC_PATH = _REPOSITORY_DBC if _REPOSITORY_DBC.is_file() else Path(__file__).parent / "sbw.dbc"

CYCLE_TIME_ATTRIBUTE = "GenMsgCycleTime"
E2E_DATA_ID_ATTRIBUTE = "E2EDataId"
E2E_SIGNAL_ATTRIBUTE = "E2ESignal"
E2E_CRC = "Crc"
E2E_COUNTER = "Counter"
DIAGNOSTIC_ATTRIBUTES = ("DiagRequest", "DiagResponse")

FRAME_LENGTH = 8
MAX_STANDARD_ID = 0x7FF
CRC_LENGTH = 8
COUNTER_LENGTH = 4


@dataclass(frozen=True, slots=True)
class E2ELayout:
    """Where the E2E fields of one protected message are.

    Attributes
    ----------
    data_id:
        The 16-bit E2E data ID.
    crc_signal, counter_signal:
        Names of the CRC and counter signals.
    crc_byte:
        Index of the CRC byte in the payload.
    counter_start:
        Start bit (little-endian numbering) of the 4-bit counter.
    """

    data_id: int
    crc_signal: str
    counter_signal: str
    crc_byte: int
    counter_start: int


def load_dbc(path: str | os.PathLike[str]) -> Database:
    """Load ``path`` with cantools (strict) and check the contract rules.

    Parameters
    ----------
    path:
        The DBC file.  What a caller needs of it: :meth:`sbwbus.codec.Codec.require`.

    Returns
    -------
    cantools.database.can.Database
        The loaded database.

    Raises
    ------
    ConfigError
        The file is missing or unreadable, does not parse, or breaks a rule; the message is
        one line naming the file and what is wrong.
    """
    source = os.fspath(path)
    if not os.path.isfile(source):
        what = "is a directory, not a DBC file" if os.path.isdir(source) else "not found"
        raise ConfigError(f"DBC file {what}", source)
    try:
        database = cantools.database.load_file(source, database_format="dbc", strict=True)
    except (CantoolsError, OSError, UnicodeDecodeError) as error:
        raise ConfigError(f"cannot load DBC: {_one_line(str(error))}", source) from error
    if not isinstance(database, Database):
        raise ConfigError("not a CAN database", source)
    diagnostic = [message for message in database.messages if is_diagnostic(message)]
    for message in diagnostic:
        _check_frame(message, source)
    if diagnostic:
        database.messages[:] = [message for message in database.messages if not is_diagnostic(message)]
        database.refresh()
    check_database(database, source)
    return database


def is_diagnostic(message: Message) -> bool:
    """Whether ``message`` is a diagnostic message (module docstring)."""
    attributes = message.dbc.attributes if message.dbc else {}
    return any(name in attributes and attributes[name].value in (1, "Yes") for name in DIAGNOSTIC_ATTRIBUTES)


def check_database(database: Database, source: str) -> None:
    """Check the contract rules on a loaded database (see the module docstring).

    Parameters
    ----------
    database:
        A cantools CAN database.
    source:
        The file it came from, for error messages.

    Raises
    ------
    ConfigError
        The first rule broken.
    """
    if not database.messages:
        raise ConfigError("DBC defines no messages", source)
    data_ids: dict[int, str] = {}
    for message in database.messages:
        _check_message(message, source)
        layout = e2e_layout(database, message, source)
        if layout is not None:
            other = data_ids.setdefault(layout.data_id, message.name)
            if other != message.name:
                raise ConfigError(
                    f"{_label(message)}: {E2E_DATA_ID_ATTRIBUTE} {layout.data_id} "
                    f"is already used by message '{other}'",
                    source,
                )


def e2e_layout(database: Database, message: Message, source: str) -> E2ELayout | None:
    """Return the E2E layout of ``message``, or ``None`` when it is not protected.

    Parameters
    ----------
    database:
        The database ``message`` belongs to (for the ``E2ESignal`` enumeration).
    message:
        The message.
    source:
        The file, for error messages.

    Raises
    ------
    ConfigError
        A data ID without CRC/counter signals or the reverse, a bad CRC or counter signal, or a
        data ID outside 0..65535.
    """
    data_id = _message_attribute(message, E2E_DATA_ID_ATTRIBUTE)
    roles = _e2e_roles(database, message)
    crcs = [signal for signal, role in roles if role == E2E_CRC]
    counters = [signal for signal, role in roles if role == E2E_COUNTER]
    label = _label(message)
    if data_id is None:
        if crcs or counters:
            raise ConfigError(
                f"{label}: has E2E signals but no {E2E_DATA_ID_ATTRIBUTE} attribute", source
            )
        return None
    if not isinstance(data_id, int) or not 0 <= data_id <= 0xFFFF:
        raise ConfigError(
            f"{label}: {E2E_DATA_ID_ATTRIBUTE} must be an integer in 0..65535, got {data_id!r}",
            source,
        )
    for role, found in ((E2E_CRC, crcs), (E2E_COUNTER, counters)):
        if len(found) != 1:
            raise ConfigError(
                f"{label}: needs exactly 1 signal with {E2E_SIGNAL_ATTRIBUTE}={role}, "
                f"found {len(found)}",
                source,
            )
    crc, counter = crcs[0], counters[0]
    if crc.length != CRC_LENGTH or crc.start % 8 or crc.is_signed or not _is_identity(crc):
        raise ConfigError(
            f"{label}: E2E CRC signal '{crc.name}' must be 8-bit unsigned, byte-aligned, "
            f"factor 1 offset 0; got {crc.length} bit at start bit {crc.start}",
            source,
        )
    if counter.length != COUNTER_LENGTH or counter.is_signed or not _is_identity(counter):
        raise ConfigError(
            f"{label}: E2E counter signal '{counter.name}' must be 4-bit unsigned, "
            f"factor 1 offset 0; got {counter.length} bit",
            source,
        )
    return E2ELayout(data_id, crc.name, counter.name, crc.start // 8, counter.start)


def raw_limits(signal: Signal) -> tuple[int, int]:
    """Return the smallest and largest raw value of ``signal``'s bit field.

    Parameters
    ----------
    signal:
        A cantools signal.
    """
    if signal.is_signed:
        return -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    return 0, (1 << signal.length) - 1


def raw_range(signal: Signal) -> tuple[int, int]:
    """Return the raw values that encode ``signal``'s DBC minimum and maximum.

    The minimum rounds up and the maximum rounds down (to 1e-9 of a step), so that every raw
    value in the range decodes to a physical value inside ``[minimum, maximum]``.

    Parameters
    ----------
    signal:
        A cantools signal with ``minimum`` and ``maximum`` set.
    """
    low = (signal.minimum - signal.offset) / signal.scale
    high = (signal.maximum - signal.offset) / signal.scale
    if low > high:
        low, high = high, low
    return math.ceil(low - 1e-9), math.floor(high + 1e-9)


def _check_frame(message: Message, source: str) -> None:
    """Standard 11-bit ID, classic CAN, DLC 8."""
    label = _label(message)
    if message.is_extended_frame or message.frame_id > MAX_STANDARD_ID:
        raise ConfigError(
            f"{label}: must have a standard 11-bit ID (<= 0x7FF), got 0x{message.frame_id:X}"
            f"{' extended' if message.is_extended_frame else ''}",
            source,
        )
    if message.is_fd:
        raise ConfigError(f"{label}: must be classic CAN, not CAN FD", source)
    if message.length != FRAME_LENGTH:
        raise ConfigError(f"{label}: DLC must be {FRAME_LENGTH}, got {message.length}", source)


def _check_message(message: Message, source: str) -> None:
    """Check the frame-level and signal-level rules of one message."""
    _check_frame(message, source)
    label = _label(message)
    if message.is_container or message.is_multiplexed():
        raise ConfigError(f"{label}: multiplexed and container messages are not supported",
                          source)
    cycle_time = message.cycle_time
    if cycle_time is None or cycle_time <= 0:
        raise ConfigError(
            f"{label}: needs a {CYCLE_TIME_ATTRIBUTE} attribute > 0 [ms], got {cycle_time!r}",
            source,
        )
    if not message.signals:
        raise ConfigError(f"{label}: has no signals", source)
    for signal in message.signals:
        _check_signal(message, signal, source)


def _check_signal(message: Message, signal: Signal, source: str) -> None:
    """Check one signal: layout the codec supports, and a representable min/max."""
    label = f"{_label(message)} signal '{signal.name}'"
    if signal.byte_order != "little_endian":
        raise ConfigError(f"{label}: must be little-endian (@1), got {signal.byte_order}",
                          source)
    if signal.is_float:
        raise ConfigError(f"{label}: IEEE float signals are not supported", source)
    if signal.scale == 0:
        raise ConfigError(f"{label}: factor must not be 0", source)
    if signal.minimum is None or signal.maximum is None or signal.minimum >= signal.maximum:
        raise ConfigError(
            f"{label}: needs a range [min|max] with min < max, got "
            f"[{signal.minimum}|{signal.maximum}]",
            source,
        )
    field_low, field_high = raw_limits(signal)
    low, high = raw_range(signal)
    if low < field_low or high > field_high:
        raise ConfigError(
            f"{label}: range [{signal.minimum}|{signal.maximum}] needs raw {low}..{high}, "
            f"beyond the {signal.length}-bit {'signed' if signal.is_signed else 'unsigned'} "
            f"field {field_low}..{field_high}",
            source,
        )
    if low > high:
        raise ConfigError(
            f"{label}: range [{signal.minimum}|{signal.maximum}] holds no multiple of the "
            f"factor {signal.scale}",
            source,
        )


def _e2e_roles(database: Database, message: Message) -> list[tuple[Signal, str]]:
    """Return ``(signal, role)`` for the signals with a non-default ``E2ESignal`` attribute."""
    definition = database.dbc.attribute_definitions.get(E2E_SIGNAL_ATTRIBUTE) if database.dbc \
        else None
    choices = list(definition.choices or ()) if definition is not None else []
    roles = []
    for signal in message.signals:
        attributes = signal.dbc.attributes if signal.dbc is not None else {}
        attribute = attributes.get(E2E_SIGNAL_ATTRIBUTE)
        if attribute is None:
            continue
        value = attribute.value
        if isinstance(value, int) and 0 <= value < len(choices):
            value = choices[value]
        roles.append((signal, str(value)))
    return roles


def _message_attribute(message: Message, name: str) -> object:
    """Return the value of message attribute ``name`` set explicitly in the DBC, or ``None``."""
    if message.dbc is None:
        return None
    attribute = message.dbc.attributes.get(name)
    return None if attribute is None else attribute.value


def _is_identity(signal: Signal) -> bool:
    """Whether ``signal`` has factor 1 and offset 0."""
    return signal.scale == 1 and signal.offset == 0


def _label(message: Message) -> str:
    """``message 'Name' (0x123)`` for error messages."""
    return f"message '{message.name}' (0x{message.frame_id:03X})"


def _one_line(text: str) -> str:
    """Collapse ``text`` to one line."""
    return " ".join(text.split())
