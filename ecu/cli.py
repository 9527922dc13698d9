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
import sys
import threading
from collections.abc import Sequence

from ecu.app import EcuApp, EcuAppConfig
from ecu.calibration import EcuCalibration, check_period, load_calibration
from ecu.diagcli import add_uds_arguments, attach, prepare
from ecu.fdi.core import EcuCore
from ecu.frames import OUTPUT_MESSAGES
from ecu.inputs import ECU_NODE, REQUIRED_SIGNALS, RxConfig
from ecu.replay import check_log, replay
from ecu.tablecache import default_cache_dir, load_or_build
from sbwbus.bus import (OneLineArgumentParser, add_bus_arguments, bus_config_from_namespace,
                        describe_bus_config, exit_status, open_bus, positive_seconds,
                        resolve_bus_config)
from sbwbus.busload import bus_load, check_bus_load, frame_rates
from sbwbus.clock import Clock, MonotonicClock
from sbwbus.codec import Codec, load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import ConfigError
from sbwbus.runner import LoopStats, PeriodicRunner, frozen_heap, stop_on_signals

PROG = "sbw-ecu"


def main(argv: Sequence[str] | None = None, *, clock: Clock | None = None) -> int:
    """Run ``sbw-ecu``; return the exit status.  ``clock`` is for tests (default real time)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "replay":
        return exit_status(lambda: _replay(args[1:]), PROG)
    return exit_status(lambda: _run(args, clock or MonotonicClock()), PROG)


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


def _parse(parser: argparse.ArgumentParser, args: list[str]) -> argparse.Namespace | int:
    try:
        return parser.parse_args(args)
    except SystemExit as done:             # --help
        return int(done.code or 0)


def _setup(namespace: argparse.Namespace) -> tuple[Codec, EcuCalibration, EcuAppConfig]:
    require = {name: tuple(signals) for name, signals in REQUIRED_SIGNALS.items()}
    codec = load_database(namespace.dbc, require=require)
    for name in OUTPUT_MESSAGES:
        if name not in codec:
            raise ConfigError(f"required message '{name}' is missing", namespace.dbc)
    calibration = load_calibration(namespace.calibration)
    if namespace.period is not None:
        calibration = calibration.with_period(check_period(namespace.period, "<flag --period>"))
    app_config = EcuAppConfig(rx=RxConfig(timeout_cycles=namespace.timeout_cycles))
    return codec, calibration, app_config


def _run(args: list[str], clock: Clock) -> int:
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
    namespace = _parse(parser, args)
    if isinstance(namespace, int):
        return namespace
    codec, calibration, app_config = _setup(namespace)
    uds = prepare(namespace)
    if uds is not None and uds.state.tuning.overrides:   # UDS tuning of the fault memory shapes the core
        calibration = uds.state.tuning.calibration.with_period(calibration.observer.period_s)
    period = calibration.observer.period_s
    bus_config, origin = resolve_bus_config(bus_config_from_namespace(namespace))
    load = bus_load(codec, frame_rates(codec, ECU_NODE, period), bus_config.get("bitrate"))
    warning = check_bus_load(load)
    cache_dir = None if namespace.no_table_cache else (namespace.table_cache or default_cache_dir())
    tables = load_or_build(calibration, cache_dir)
    # numba compiles the FDI kernels on first use after an install (seconds), then loads them
    notice = threading.Timer(1.0, _say, ("compiling the FDI kernels (first run after install; cached for "
                                          "later runs) ...",))
    notice.start()
    try:
        core = EcuCore(calibration, tables=tables.tables)
    finally:
        notice.cancel()
    _say(f"dbc={codec.source} calibration={calibration.source} period={period} s "
         f"timeout={app_config.rx.timeout_cycles} cycles")
    _say(tables.describe())
    for problem in tables.problems:
        _say(f"warning: {problem}")
    _say(f"bus {describe_bus_config(bus_config, origin)}")
    _say(load.describe())
    if warning:
        _say(warning)
    max_slots = None if namespace.duration is None else round(namespace.duration / period)
    stats = LoopStats()
    stop = threading.Event()

    def core_factory() -> EcuCore:          # a hard ECUReset: the core as a restart builds it
        fresh = uds.state.tuning.calibration.with_period(period) if uds.state.tuning.overrides else calibration
        return EcuCore(fresh, tables=load_or_build(fresh, cache_dir).tables)

    with stop_on_signals(stop), open_bus(bus_config) as bus:
        _say(f"running on {bus.channel_info}; stop with Ctrl-C")
        app = EcuApp(bus, codec, core, app_config, stats, core_factory if uds is not None else None)
        diagnostics = attach(app, uds, _say) if uds is not None else None
        try:
            with frozen_heap():             # no 35 ms full collection of the start-up heap in a slot
                PeriodicRunner(period, app.tick, clock, stop, stats, max_slots).run()
        finally:
            if diagnostics is not None:
                diagnostics.close()
    counters = app.receiver.counters
    _say(f"stopped: {stats.summary()} rx: frames={counters.frames} "
         f"error_frames={counters.error_frames} timeouts={counters.timeouts} "
         f"bad_dlc={counters.bad_dlc} bad_crc={counters.bad_crc} "
         f"counter_errors={counters.counter_errors} unknown_ids={counters.unknown_ids} "
         f"invalid_values={counters.invalid_values} tx_errors={app.tx_errors} "
         f"rx_errors={app.rx_errors}")
    return 0


def _replay(args: list[str]) -> int:
    parser = OneLineArgumentParser(prog=f"{PROG} replay",
                                   description="Replay a CAN log through the ECU as fast as "
                                   "possible; writes DIR/ecu.log and, with truth frames, "
                                   "DIR/metrics.json.")
    parser.add_argument("log", metavar="LOG", help="any log python-can reads (.log .asc .blf "
                        ".trc ...)")
    parser.add_argument("--out", metavar="DIR", default="out/replay",
                        help="output directory (default: %(default)s)")
    _common_arguments(parser)
    namespace = _parse(parser, args)
    if isinstance(namespace, int):
        return namespace
    check_log(namespace.log)
    codec, calibration, app_config = _setup(namespace)
    _say(f"replay {namespace.log} -> {namespace.out} dbc={codec.source} "
         f"calibration={calibration.source} period={calibration.observer.period_s} s")
    result = replay(namespace.log, namespace.out, codec, calibration, app_config=app_config)
    for notice in result.notices():
        _say(notice)
    _say(result.summary())
    return 0


def _say(text: str) -> None:
    print(f"{PROG}: {' '.join(text.split())}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
