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
- :func:`open_bus` — ``can.Bus(**config)``; :class:`BusOpenError` with the interface's own
  message when the bus cannot be opened.
"""

from __future__ import annotations

import argparse
import configparser
import sys
from collections.abc import Callable, Mapping
from typing import Any

import can
import can.util

from sbwbus.errors import BusOpenError, ConfigError

#: Interface used when neither a flag nor any python-can configuration source names one.
DEFAULT_INTERFACE = "socketcan"

#: Namespace attributes written by ``can.cli.add_bus_arguments`` (``bus_kwargs`` is merged).
BUS_ARGUMENT_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "can_filters",
                     "timing", "bus_kwargs")

_CONFIG_SOURCE = "python-can configuration (CAN_* environment variables, can.conf files)"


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
    try:
        sources = (given, can.rc, can.util.load_environment_config(),
                   can.util.load_file_config())
    except (ValueError, configparser.Error) as error:
        raise ConfigError(f"cannot read: {_one_line(error)}", _CONFIG_SOURCE) from error
    for source in sources:
        interface = source.get("interface") or source.get("bustype")
        if interface:
            return str(interface)
    return None


def resolve_bus_config(given: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """Return the effective bus configuration and where its interface came from.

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
        A python-can source names an unknown interface or holds a bad value.
    """
    config = dict(given)
    if "interface" in config:
        origin = "flag"
    elif configured_interface(config) is not None:
        origin = "python-can config"
    else:
        config["interface"] = DEFAULT_INTERFACE
        origin = "default"
    try:
        resolved = can.util.load_config(config=config)
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError,
            configparser.Error) as error:
        raise ConfigError(_one_line(error), _CONFIG_SOURCE) from error
    return dict(resolved), origin


def describe_bus_config(config: Mapping[str, Any], origin: str) -> str:
    """One line: ``interface=socketcan (default) channel=vcan0 bitrate=500000 …``."""
    parts = [f"interface={config.get('interface')} ({origin})",
             f"channel={config.get('channel')}"]
    for key in sorted(set(config) - {"interface", "channel"}):
        parts.append(f"{key}={config[key]}")
    return " ".join(parts)


def open_bus(config: Mapping[str, Any]) -> can.BusABC:
    """Open ``can.Bus(**config)``.

    Raises
    ------
    BusOpenError
        The interface refused: its own message, prefixed by interface and channel.
    """
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError) as error:
        raise BusOpenError(
            f"cannot open CAN bus interface={config.get('interface')} "
            f"channel={config.get('channel')}: {_one_line(error)}"
        ) from error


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


def exit_status(run: Callable[[], int], prog: str) -> int:
    """Run a CLI body; map :class:`ConfigError` to exit 2 and :class:`BusOpenError` to exit 3,
    each with one line ``prog: error: ...`` on stderr."""
    try:
        return run()
    except ConfigError as error:
        message, status = error, 2
    except BusOpenError as error:
        message, status = error, 3
    print(f"{prog}: {' '.join(f'error: {message}'.split())}", file=sys.stderr)
    return status


def _one_line(error: BaseException) -> str:
    return " ".join(str(error).split()) or type(error).__name__


class OneLineArgumentParser(argparse.ArgumentParser):
    """``argparse`` whose errors raise :class:`ConfigError` (one line, CLI exit 2) instead of
    printing the usage and exiting."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise ConfigError(_one_line(message), "command line")


def positive_seconds(text: str) -> float:
    """``argparse`` type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds > 0, got {text!r}") \
            from None
    if not (value > 0.0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text!r}")
    return value
