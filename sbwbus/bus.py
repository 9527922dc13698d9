"""Opening the CAN bus the way python-can users expect, with the errors the CLIs map to exits.

Configuration order (python-can's own): CLI flags (``can.cli.add_bus_arguments``) < nothing
else overrides them; what the flags leave open comes from ``can.rc``, the ``CAN_INTERFACE`` /
``CAN_CHANNEL`` / ``CAN_BITRATE`` / ``CAN_CONFIG`` environment variables and the python-can
config files (``~/can.conf``, ``/etc/can.conf``, ``~/.can``, ``~/.canrc``), resolved by
``can.util.load_config``.  Only when *no* source names an interface does
:data:`DEFAULT_INTERFACE` (SocketCAN) apply, so ``sbw-ecu --channel vcan0`` works on a bare
Linux host and a bench's config file is honoured when no flag is given.

- :func:`bus_config_from_namespace` — the flags the user gave (like python-can's
  ``create_bus_from_namespace``, without opening anything);
- :func:`resolve_bus_config` — the effective configuration; :class:`ConfigError` when a
  python-can configuration source is itself broken;
- :func:`open_bus` (in :mod:`sbwbus.busopen`) — ``can.Bus(**config)``; :class:`BusOpenError` with the interface's own
  message when the bus cannot be opened, whatever the driver raised (CLI exit 3).

Values are parsed strictly, the same way from every source (``--bus-kwargs KEY=VALUE``,
``CAN_BITRATE``, ``CAN_CONFIG``, the config files): python-can itself turns any text it does not
recognise into a string, so ``receive_own_messages=maybe`` would reach the driver as a true
value.  Each keyword has a declared type (:data:`BUS_KEYWORD_TYPES`, the constructor keywords of
every python-can 4.x interface; :data:`INTERFACE_KEYWORD_TYPES` where an interface differs):

- ``boolean``: ``true``, ``false``, ``yes``, ``no``, ``1`` or ``0``, in any case;
- ``integer``: decimal digits (``_`` between digits allowed) with an optional sign, or ``0x`` hex;
  ``positive integer`` (bit rates) also > 0;
- ``number``: a finite decimal number (``0.01``, ``1e-3``);
- ``text``: the value as given, not empty (names, hosts, serial numbers);
- ``channel`` and ``interface``: python-can's own reading (the channel's type is the
  interface's: ``can0``, ``0``, ``PCAN_USBBUS1``); ``timing`` only from ``--timing``.

A JSON value of ``CAN_CONFIG`` must already have the type (a JSON ``true``, ``500000``) or be
text of that grammar.  A bad value, or a keyword not in the tables, is a :class:`ConfigError`
naming the source, the key and the value (CLI exit 2).
"""

from __future__ import annotations

import argparse
import configparser
import json
import os
import re
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import can
import can.cli
import can.util

from sbwbus.busopen import one_line as _one_line
from sbwbus.busopen import open_bus as open_bus  # re-exported: the old import path
from sbwbus.shell import MAX_FLAG_SECONDS as MAX_FLAG_SECONDS  # re-exported: the old import path
from sbwbus.shell import OneLineArgumentParser as OneLineArgumentParser  # re-exported: the old import path
from sbwbus.shell import exit_status as exit_status  # re-exported: the old import path
from sbwbus.shell import positive_seconds as positive_seconds  # re-exported: the old import path
from sbwbus.errors import ConfigError

#: Interface used when neither a flag nor any python-can configuration source names one.
DEFAULT_INTERFACE = "socketcan"

#: Namespace attributes written by ``can.cli.add_bus_arguments`` (``bus_kwargs`` is merged).
BUS_ARGUMENT_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "can_filters",
                     "timing", "bus_kwargs")

_CONFIG_SOURCE = "python-can configuration (CAN_* environment variables, can.conf files)"

BOOLEAN, INTEGER, POSITIVE_INTEGER, NUMBER, TEXT, PYTHON_CAN = (
    "boolean", "integer", "positive integer", "number", "text", "python-can")

#: Type of every bus keyword sbw passes to python-can: the constructor keywords of the
#: python-can 4.x interfaces (their signatures and ``kwargs.get`` keys), the bit-timing keys
#: python-can reads from a configuration, and ``can.Bus``'s own.
BUS_KEYWORD_TYPES: Mapping[str, str] = MappingProxyType({
    "interface": PYTHON_CAN, "channel": PYTHON_CAN, "timing": PYTHON_CAN,
    "can_filters": PYTHON_CAN,
    **dict.fromkeys((
        "receive_own_messages", "fd", "local_loopback", "ignore_rx_error_frames",
        "preserve_timestamps", "listen_only", "single_handle", "rtscts", "monitor",
        "log_errors", "can_termination", "tcp_tune", "extended", "exclusive",
        "override_exclusive", "accept_virtual", "no_init_access", "fd_non_iso", "auto_reset",
        "use_system_timestamp", "driver_mode"), BOOLEAN),
    **dict.fromkeys(("bitrate", "data_bitrate", "fd_bitrate"), POSITIVE_INTEGER),
    **dict.fromkeys((
        "port", "hop_limit", "rx_queue_size", "device", "device_id", "device_number",
        "tty_baudrate", "ttyBaudrate", "baudrate", "tseg1", "tseg2", "sjw", "no_samp",
        "rx_fifo_size", "tx_fifo_size", "sjw_abr", "tseg1_abr", "tseg2_abr", "sjw_dbr",
        "tseg1_dbr", "tseg2_dbr", "ssp_dbr", "rx_buffer_entries", "tx_buffer_entries",
        "flags", "channel_index", "index", "bus", "address", "type_filter", "f_clock",
        "brp", "nof_samples", "nom_brp", "nom_tseg1", "nom_tseg2", "nom_sjw",
        "data_brp", "data_tseg1", "data_tseg2", "data_sjw"), INTEGER),
    **dict.fromkeys(("poll_interval", "timeout", "sleep_after_open"), NUMBER),
    **dict.fromkeys((
        "app_name", "host", "dll", "override_library_name", "frame_type", "operation_mode",
        "state", "btr", "serial", "unique_hardware_id"), TEXT),
})
#: Where an interface's keyword has another type than in :data:`BUS_KEYWORD_TYPES`.
INTERFACE_KEYWORD_TYPES: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "vector": MappingProxyType({"serial": INTEGER}),      # Vector: the device's serial number
})
_BOOLEANS = {"true": True, "yes": True, "1": True, "false": False, "no": False, "0": False}
_DECIMAL = re.compile(r"[+-]?\d+(?:_\d+)*")
_HEX = re.compile(r"[+-]?0[xX][0-9a-fA-F]+(?:_[0-9a-fA-F]+)*")
_FLOAT = re.compile(r"[+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?")
_GRAMMAR = {BOOLEAN: "true, false, yes, no, 1 or 0", INTEGER: "an integer",
            POSITIVE_INTEGER: "an integer > 0", NUMBER: "a finite number",
            TEXT: "non-empty text"}


class _RawBusKwargs(can.cli._BusKwargsAction):  # noqa: SLF001  (python-can's own action)
    """``--bus-kwargs KEY=VALUE ...`` kept as text: :func:`resolve_bus_config` types each value
    once the interface is known (python-can's action would guess a type from the text)."""

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        kwargs: dict[str, str] = {}
        for item in values:
            key, sep, value = item.partition("=")
            if not sep or not re.fullmatch(r"[_a-zA-Z][_a-zA-Z0-9]*", key):
                raise argparse.ArgumentError(self, f"{item!r} is not KEY=VALUE")
            kwargs[key] = value
        setattr(namespace, self.dest, kwargs)


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus flags (``can.cli.add_bus_arguments``), ``--bus-kwargs`` values as text."""
    can.cli.add_bus_arguments(parser)
    action = parser._option_string_actions["--bus-kwargs"]  # noqa: SLF001  (argparse's table)
    action.__class__ = _RawBusKwargs        # same fields, our __call__: keep the raw text


def parse_bus_value(key: str, value: Any, interface: str | None, source: str) -> Any:
    """Return ``value`` of bus keyword ``key`` typed by the grammar of the module docstring.

    Raises
    ------
    ConfigError
        Unknown keyword, or a value that is not of its type; names ``source``, key and value.
    """
    kind = INTERFACE_KEYWORD_TYPES.get(interface or "", {}).get(key) or BUS_KEYWORD_TYPES.get(key)
    if kind is None:
        raise ConfigError(f"{key} = {value!r}: not a bus keyword of a python-can interface "
                          f"(sbw passes only keywords whose type it knows: "
                          f"{', '.join(sorted(BUS_KEYWORD_TYPES))})", source)
    if kind == PYTHON_CAN:
        if key in ("timing", "can_filters") and isinstance(value, str):
            raise ConfigError(f"{key} = {value!r}: give it with the --{key.replace('_', '-')} "
                              f"flag", source)
        return value
    typed = _typed(kind, value)
    if typed is None:
        raise ConfigError(f"{key} = {value!r} must be {_GRAMMAR[kind]} ({kind} keyword)", source)
    return typed


def _typed(kind: str, value: Any) -> Any:
    """``value`` as ``kind``, or ``None`` when it is not one."""
    if isinstance(value, str):
        text = value
        if kind == BOOLEAN:
            return _BOOLEANS.get(text.lower())
        if kind == TEXT:
            return text or None
        if kind == NUMBER:
            number = float(text) if _FLOAT.fullmatch(text) else None
            return number if number is not None and abs(number) < float("inf") else None
        if _HEX.fullmatch(text):
            number = int(text, 16)
        elif _DECIMAL.fullmatch(text):
            number = int(text, 10)
        else:
            return None
        return None if kind == POSITIVE_INTEGER and number <= 0 else number
    if isinstance(value, bool):                       # a JSON true/false (CAN_CONFIG), a flag
        return value if kind == BOOLEAN else None
    if isinstance(value, int):
        if kind == BOOLEAN:
            return {1: True, 0: False}.get(value)
        if kind in (INTEGER, NUMBER):
            return float(value) if kind == NUMBER else value
        return value if kind == POSITIVE_INTEGER and value > 0 else None
    if isinstance(value, float) and kind == NUMBER and abs(value) < float("inf"):
        return value
    return None


def bus_config_from_namespace(namespace: argparse.Namespace) -> dict[str, Any]:
    """Return the bus settings the user gave on the command line (absent flags are absent).

    Parameters
    ----------
    namespace:
        Parsed arguments of a parser set up with ``can.cli.add_bus_arguments`` (whose defaults
        are ``argparse.SUPPRESS``, so only given flags are attributes).
    """
    config: dict[str, Any] = {}
    for key in BUS_ARGUMENT_KEYS:
        if key in namespace:
            value = getattr(namespace, key)
            if key == "bus_kwargs":
                config.update(value)
            else:
                config[key] = value
    return config


def configured_interface(given: Mapping[str, Any]) -> str | None:
    """Return the interface named by ``given`` or any python-can source, else ``None``.

    Raises
    ------
    ConfigError
        A python-can configuration source cannot be read (bad ``CAN_CONFIG`` JSON, a
        malformed config file).
    """
    for _, source in _sources(given):
        interface = source.get("interface") or source.get("bustype")
        if interface:
            return str(interface)
    return None


def _sources(given: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """python-can's configuration sources, first wins, each with its name for messages:
    the flags, ``can.rc``, ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_BITRATE`` over
    ``CAN_CONFIG``, the config files (``can.util.load_config``'s order)."""
    sources: list[tuple[str, Mapping[str, Any]]] = [("command line", given), ("can.rc", can.rc)]
    for variable, key in (("CAN_INTERFACE", "interface"), ("CAN_CHANNEL", "channel"),
                          ("CAN_BITRATE", "bitrate")):
        if os.environ.get(variable):
            sources.append((variable, {key: os.environ[variable]}))
    text = os.environ.get("CAN_CONFIG")
    if text is not None:
        try:
            document = json.loads(text)
        except ValueError as error:
            raise ConfigError(f"cannot read: CAN_CONFIG is not JSON: {_one_line(error)}",
                              _CONFIG_SOURCE) from error
        if not isinstance(document, dict):
            raise ConfigError(f"cannot read: CAN_CONFIG = {text!r} must be a JSON object",
                              _CONFIG_SOURCE)
        sources.append(("CAN_CONFIG", document))
    try:
        files = can.util.load_file_config()
    except (ValueError, configparser.Error) as error:
        raise ConfigError(f"cannot read: {_one_line(error)}", _CONFIG_SOURCE) from error
    if files:
        names = [os.path.expanduser(path) for path in can.util.CONFIG_FILES]
        sources.append((" + ".join(name for name in names if os.path.isfile(name))
                        or "python-can config file", files))
    return sources


def resolve_bus_config(given: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """Return the effective bus configuration and where its interface came from.

    Every value, from whichever source, is typed by :func:`parse_bus_value`.

    Parameters
    ----------
    given:
        The flags the user gave (:func:`bus_config_from_namespace`).

    Returns
    -------
    tuple
        ``(config, origin)``: the ``can.Bus`` keyword arguments, and ``"flag"``,
        ``"python-can config"`` or ``"default"`` for the interface.

    Raises
    ------
    ConfigError
        A python-can source names an unknown interface or holds a bad value or keyword.
    """
    merged: dict[str, tuple[Any, str]] = {}
    for name, source in _sources(given):
        entries = dict(source)
        legacy = entries.pop("bustype", None)        # python-can's old name of "interface"
        if legacy and not entries.get("interface"):
            entries["interface"] = legacy
        if not entries.get("interface"):
            entries.pop("interface", None)
        for key, value in entries.items():
            merged.setdefault(key, (value, name))
    if "interface" in merged:
        origin = "flag" if merged["interface"][1] == "command line" else "python-can config"
    else:
        merged["interface"] = (DEFAULT_INTERFACE, "default")
        origin = "default"
    interface = str(merged["interface"][0])
    typed = {key: parse_bus_value(key, value, interface, _flag_name(key, value, name))
             for key, (value, name) in merged.items()}
    try:
        resolved = dict(can.util.load_config(config=typed))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError,
            configparser.Error) as error:
        raise ConfigError(_one_line(error), _CONFIG_SOURCE) from error
    for key, value in typed.items():      # python-can re-reads text as numbers: keep ours
        if isinstance(value, str) and key not in ("interface", "channel", "state"):
            resolved[key] = value
    return resolved, origin


def _flag_name(key: str, value: Any, source: str) -> str:
    """``--bus-kwargs`` for the text values of the command line (the other flags are typed)."""
    if source == "command line" and isinstance(value, str) and key not in ("channel",
                                                                            "interface"):
        return "--bus-kwargs"
    return source


def describe_bus_config(config: Mapping[str, Any], origin: str) -> str:
    """One line: ``interface=socketcan (default) channel=vcan0 bitrate=500000 …``."""
    parts = [f"interface={config.get('interface')} ({origin})",
             f"channel={config.get('channel')}"]
    for key in sorted(set(config) - {"interface", "channel"}):
        parts.append(f"{key}={config[key]}")
    return " ".join(parts)


def send_nonblocking(bus: can.BusABC, frame_id: int, data: bytes, t: float) -> bool:
    """Send one standard-ID frame without blocking; return False (never raise) if refused.

    Shared by the plant and the ECU: a full transmit queue or a link that is down is a counted
    event of the periodic loop, not an exception.
    """
    message = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False,
                          is_rx=False, timestamp=t)
    try:
        bus.send(message, timeout=0)
    except can.CanError:
        return False
    return True


class FrameSender:
    """The transmit side both apps share: ``self.bus`` and a ``tx_errors`` counter.

    :meth:`_send` sends one frame with :func:`send_nonblocking`; a refused frame is counted in
    ``tx_errors``, never raised.  A subclass may replace ``_send`` (the replay writes its log).
    """

    bus: can.BusABC
    tx_errors: int

    def _send(self, frame_id: int, data: bytes, t: float) -> None:
        """Send one frame without blocking; a refused frame is counted, not raised."""
        if not send_nonblocking(self.bus, frame_id, data, t):
            self.tx_errors += 1
