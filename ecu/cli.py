"""``sbw-ecu``: the virtual ECU on a CAN bus, and ``sbw-ecu replay`` over a recorded log.

Usage::

    sbw-ecu [-i IFACE] [-c CHANNEL] [-b BITRATE] [--fd] [--data-bitrate R] [...python-can...]
            [--period S] [--calibration FILE] [--dbc FILE] [--timeout-cycles N] [--duration S]
            [--table-cache DIR | --no-table-cache]
            [--nvm PATH] [--nvm-min-interval S] [--uds-config FILE] [--uds-request-id ID]
            [--uds-response-id ID] [--uds-functional-id ID] [--no-uds]
    sbw-ecu replay LOG [--out DIR] [--period S] [--calibration FILE] [--dbc FILE]
            [--timeout-cycles N]

Bus flags are python-can's own (``can.cli.add_bus_arguments``; ``--bus-kwargs`` values typed strictly,
:mod:`sbwbus.bus`).  With no interface flag, a
python-can config file or the ``CAN_*`` environment decides; only when nothing names an
interface is SocketCAN used (:mod:`sbwbus.bus`).  The effective configuration and the bus
load are printed to stderr at start.  The UDS diagnostic node and its flags: :mod:`ecu.diagcli`.  The core's speed tables come from the table cache
(:mod:`ecu.tablecache`; default ``$XDG_CACHE_HOME/sbw-fdi`` or ``~/.cache/sbw-fdi``).

Exit status: 0 after a clean stop (SIGINT, SIGTERM, ``--duration``); 2 for a bad flag, DBC,
calibration or a bus load past 100 % (one line on stderr); 3 when the bus cannot be opened
(the interface's own message).
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import contextlib
import sys
import threading
import time
from collections.abc import Iterator, Sequence

from ecu.app import EcuApp, EcuAppConfig
from ecu.calibration import EcuCalibration, check_period, load_calibration
from ecu.diagcli import add_uds_arguments, attach, prepare
from ecu.fdi.core import EcuCore
from ecu.frames import OUTPUT_REQUIREMENTS
from ecu.inputs import ECU_NODE, REQUIRED_SIGNALS, RxConfig
from ecu.replay import check_log, replay
from ecu.tablecache import default_cache_dir, load_or_build
from sbwbus.bus import add_bus_arguments
from sbwbus.clock import Clock, MonotonicClock
from sbwbus.codec import Codec, load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.node import plan_bus, run_node
from sbwbus.shell import OneLineArgumentParser, positive_seconds, run_main, say

PROG = "sbw-ecu"


def main(argv: Sequence[str] | None = None, *, clock: Clock | None = None) -> int:
    """Run ``sbw-ecu``; return the exit status.  ``clock`` is for tests (default real time)."""
    return run_main(PROG, build_parser, lambda namespace, _argv: _main(namespace, clock or MonotonicClock()),
                    argv)


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``sbw-ecu`` (bus flags) and of its sub-command ``replay``."""
    parser = OneLineArgumentParser(prog=PROG, description="Virtual SbW FDI ECU on a CAN bus "
                                   "(sliding mode observer).  'sbw-ecu replay LOG' replays a log.")
    add_bus_arguments(parser)
    _common_arguments(parser)
    parser.add_argument("--duration", type=positive_seconds, metavar="S",
                        help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    cache = parser.add_mutually_exclusive_group()
    cache.add_argument("--table-cache", metavar="DIR",
                       help="directory of the speed-table cache (default: $XDG_CACHE_HOME/sbw-fdi or "
                            "~/.cache/sbw-fdi)")
    cache.add_argument("--no-table-cache", action="store_true",
                       help="build the speed tables without reading or writing a cache")
    add_uds_arguments(parser)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    replay_parser = commands.add_parser(
        "replay", prog=f"{PROG} replay", help="replay a CAN log through the ECU",
        description="Replay a CAN log through the ECU as fast as possible; writes DIR/ecu.log "
                    "and, with truth frames, DIR/metrics.json.")
    replay_parser.add_argument("log", metavar="LOG", help="any log python-can reads (.log .asc "
                               ".blf .trc ...)")
    replay_parser.add_argument("--out", metavar="DIR", default="out/replay",
                               help="output directory (default: %(default)s)")
    _common_arguments(replay_parser)
    return parser


def _main(namespace: argparse.Namespace, clock: Clock) -> int:
    if namespace.command == "replay":
        return _replay(namespace)
    return _run(namespace, clock)


def _common_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--period", type=positive_seconds, metavar="S",
                        help="control period [s] (default: the calibration's)")
    parser.add_argument("--calibration", metavar="FILE",
                        help="ECU calibration TOML (default: the shipped ecu/calibration.toml)")
    parser.add_argument("--dbc", metavar="FILE", default=str(DEFAULT_DBC_PATH),
                        help="the bus contract (default: %(default)s)")
    parser.add_argument("--timeout-cycles", type=float, metavar="N",
                        default=RxConfig().timeout_cycles,
                        help="input message timeout in DBC cycle times (default: %(default)s)")


def _setup(namespace: argparse.Namespace) -> tuple[Codec, EcuCalibration, EcuAppConfig]:
    codec = load_database(namespace.dbc, require={**REQUIRED_SIGNALS, **OUTPUT_REQUIREMENTS})
    calibration = load_calibration(namespace.calibration)
    if namespace.period is not None:
        calibration = calibration.with_period(check_period(namespace.period, "<flag --period>"))
    app_config = EcuAppConfig(rx=RxConfig(timeout_cycles=namespace.timeout_cycles))
    return codec, calibration, app_config


def _run(namespace: argparse.Namespace, clock: Clock) -> int:
    codec, calibration, app_config = _setup(namespace)
    uds = prepare(namespace)
    if uds is not None and uds.state.tuning.overrides:   # UDS tuning of the fault memory shapes the core
        calibration = uds.state.tuning.calibration.with_period(calibration.observer.period_s)
    period = calibration.observer.period_s
    plan = plan_bus(namespace, codec, ECU_NODE, period)
    cache_dir = None if namespace.no_table_cache else (namespace.table_cache or default_cache_dir())
    tables = load_or_build(calibration, cache_dir)
    # numba compiles the FDI kernels on first use after an install (seconds), then loads them
    notice = threading.Timer(1.0, say, (PROG, "compiling the FDI kernels (first run after install; "
                                              "cached for later runs) ..."))
    notice.start()
    try:
        core = EcuCore(calibration, tables=tables.tables)
    finally:
        notice.cancel()
    say(PROG, f"dbc={codec.source} calibration={calibration.source} period={period} s "
              f"timeout={app_config.rx.timeout_cycles} cycles")
    say(PROG, tables.describe())
    for problem in tables.problems:
        say(PROG, f"warning: {problem}")
    max_slots = None if namespace.duration is None else round(namespace.duration / period)

    def core_factory() -> EcuCore:          # a hard ECUReset: the core as a restart builds it
        fresh = uds.state.tuning.calibration.with_period(period) if uds.state.tuning.overrides else calibration
        return EcuCore(fresh, tables=load_or_build(fresh, cache_dir).tables)

    def make_app(bus, stats) -> EcuApp:
        return EcuApp(bus, codec, core, app_config, stats, core_factory if uds is not None else None)

    @contextlib.contextmanager
    def diagnostics(app: EcuApp) -> Iterator[None]:
        """The UDS node on the app's bus for the run (its transport and NVM writer closed after)."""
        node = attach(app, uds, lambda text: say(PROG, text), cpu_timer=time.thread_time) \
            if uds is not None else None
        try:
            yield
        finally:
            if node is not None:
                node.close()

    run_node(PROG, plan, period, clock, make_app, max_slots, _counters, session=diagnostics)
    return 0


def _counters(app: EcuApp) -> str:
    counters = app.receiver.counters
    return (f"rx: frames={counters.frames} error_frames={counters.error_frames} "
            f"timeouts={counters.timeouts} bad_dlc={counters.bad_dlc} bad_crc={counters.bad_crc} "
            f"counter_errors={counters.counter_errors} unknown_ids={counters.unknown_ids} "
            f"invalid_values={counters.invalid_values} tx_errors={app.tx_errors} "
            f"rx_errors={app.rx_errors}"
            + (f" {app.diagnostics.cost.summary()}" if app.diagnostics is not None else ""))


def _replay(namespace: argparse.Namespace) -> int:
    check_log(namespace.log)
    codec, calibration, app_config = _setup(namespace)
    say(PROG, f"replay {namespace.log} -> {namespace.out} dbc={codec.source} "
              f"calibration={calibration.source} period={calibration.observer.period_s} s")
    result = replay(namespace.log, namespace.out, codec, calibration, app_config=app_config)
    for notice in result.notices():
        say(PROG, notice)
    say(PROG, result.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
