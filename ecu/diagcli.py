"""The diagnostic flags of ``sbw-ecu`` and the start of its diagnostic node (kept out of
``ecu/cli.py``, which only calls :func:`add_uds_arguments`, :func:`prepare` and :func:`attach`).

Flags::

    --nvm PATH              the fault-memory file (default $XDG_STATE_HOME/sbw-fdi/nvm.bin or
                            ~/.local/state/sbw-fdi/nvm.bin)
    --uds-config FILE       secret, identification, CAN IDs (ecu/uds/config.py)
    --uds-request-id ID     physical request ID (default 0x7E0; overrides the file)
    --uds-response-id ID    response ID (default 0x7E8)
    --uds-functional-id ID  functional request ID (default 0x7DF)
    --nvm-min-interval S    shortest time between two writes caused by status changes (1 s)
    --no-uds                no diagnostic node (cyclic frames only, nothing persisted)
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable

from ecu.app import EcuApp
from ecu.diag import EcuDiagnostics, PersistentState, calibration_document, default_nvm_path
from ecu.nvmstore import NvmStore
from ecu.uds.config import UdsAddresses, UdsSettings, load_uds_settings
from ecu.udstransport import open_transport
from sbwbus.errors import ConfigError


def _can_id(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (e.g. 0x7E0)") from None
    if not 0 <= value <= 0x7FF:
        raise argparse.ArgumentTypeError(f"{text} is not an 11-bit CAN ID (0..0x7FF)")
    return value


def add_uds_arguments(parser: argparse.ArgumentParser) -> None:
    """The diagnostic flags (module docstring)."""
    group = parser.add_argument_group("UDS diagnostics (ISO 14229-1 on ISO 15765-2)")
    group.add_argument("--nvm", metavar="PATH", help=f"fault-memory file (default: {default_nvm_path()})")
    group.add_argument("--nvm-min-interval", type=float, metavar="S", default=1.0,
                       help="shortest time between two fault-memory writes caused by status changes "
                            "[s] (default: %(default)s)")
    group.add_argument("--uds-config", metavar="FILE",
                       help="TOML with [uds] secret_hex, serial_number, vin, CAN IDs (default: none: "
                            "security access cannot be unlocked)")
    group.add_argument("--uds-request-id", type=_can_id, metavar="ID", help="physical request ID (0x7E0)")
    group.add_argument("--uds-response-id", type=_can_id, metavar="ID", help="response ID (0x7E8)")
    group.add_argument("--uds-functional-id", type=_can_id, metavar="ID", help="functional request ID (0x7DF)")
    group.add_argument("--no-uds", action="store_true", help="no diagnostic node")


@dataclasses.dataclass
class UdsStartup:
    """What :func:`prepare` read: the settings, the NVM store and the persistent state."""

    settings: UdsSettings
    nvm: NvmStore
    state: PersistentState
    commit_interval_s: float = 1.0


def prepare(namespace: argparse.Namespace) -> UdsStartup | None:
    """Read the UDS configuration and the NVM file (before the core: the tuning overrides
    shape it); None with ``--no-uds``.

    Raises
    ------
    ConfigError
        A bad UDS configuration file or CAN ID.
    """
    if namespace.no_uds:
        return None
    interval = namespace.nvm_min_interval
    if not 0.0 <= interval <= 3600.0:       # also refuses NaN
        raise ConfigError(f"--nvm-min-interval = {interval!r} must be in 0..3600 s", "<flag --nvm-min-interval>")
    settings = load_uds_settings(namespace.uds_config)
    addresses = settings.addresses
    overrides = {key: value for key, value in (
        ("physical_request_id", namespace.uds_request_id), ("response_id", namespace.uds_response_id),
        ("functional_request_id", namespace.uds_functional_id)) if value is not None}
    if overrides:
        try:
            addresses = dataclasses.replace(addresses, **overrides)
        except ConfigError as error:
            raise ConfigError(error.message, "<flags --uds-*-id>") from None
        settings = dataclasses.replace(settings, addresses=addresses)
    nvm = NvmStore(namespace.nvm or default_nvm_path(), background=True)
    document, source = calibration_document(namespace.calibration)
    state = PersistentState(nvm.load(), document, source)
    return UdsStartup(settings, nvm, state, interval)


def attach(app: EcuApp, startup: UdsStartup, say: Callable[[str], None],
           cpu_timer: Callable[[], float] | None = None) -> EcuDiagnostics:
    """Open the transport on the app's bus and attach the diagnostic node to the app
    (``cpu_timer``: see :class:`~ecu.diag.EcuDiagnostics`).

    Raises
    ------
    ConfigError
        The kernel's ISO-TP sockets cannot be opened (no ``can_isotp`` module).
    """
    addresses: UdsAddresses = startup.settings.addresses
    try:
        transport = open_transport(app.bus, addresses, app.send_frame)
    except OSError as error:
        raise ConfigError(f"ISO-TP sockets cannot be opened ({error.strerror or error}); is the can_isotp "
                          f"kernel module loaded?", f"bus {app.bus.channel_info}") from None
    diagnostics = EcuDiagnostics(transport, startup.settings, startup.nvm, startup.state,
                                 commit_interval_s=startup.commit_interval_s, cpu_timer=cpu_timer)
    app.attach_diagnostics(diagnostics)
    for notice in diagnostics.notices:
        say(notice)
    kind = type(transport).__name__
    secret = "configured" if startup.settings.secret is not None else "none configured (cannot unlock)"
    say(f"uds: request 0x{addresses.physical_request_id:03X} response 0x{addresses.response_id:03X} "
        f"functional 0x{addresses.functional_request_id:03X} transport={kind} nvm={startup.nvm.path} "
        f"secret={secret}")
    return diagnostics
