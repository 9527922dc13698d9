"""One node (the ECU or the plant) on a real bus: what ``sbw-ecu`` and ``sbw-plant`` share.

A CLI builds its app in two steps around its own preparation:

1. :func:`plan_bus` — the effective bus configuration (flags over python-can's sources) and the
   bus load of the node at its period; a load past 100 % is a ConfigError (exit 2) before
   anything slow is built;
2. :func:`run_node` — prints the bus lines, opens the bus, builds the app on it, ticks it with
   :class:`~sbwbus.runner.PeriodicRunner` (start-up heap frozen, :func:`~sbwbus.runner.frozen_heap`)
   until SIGINT/SIGTERM or ``max_slots``, and prints the
   ``stopped:`` line with the app's counters.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import threading
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any, Protocol

import can

from sbwbus.bus import bus_config_from_namespace, describe_bus_config, resolve_bus_config
from sbwbus.busload import BusLoad, bus_load, check_bus_load, frame_rates
from sbwbus.busopen import open_bus
from sbwbus.clock import Clock
from sbwbus.codec import Codec
from sbwbus.runner import LoopStats, PeriodicRunner, frozen_heap, stop_on_signals
from sbwbus.shell import say


class App(Protocol):
    """What :func:`run_node` ticks: ``tick(k, t)`` once per period."""

    def tick(self, k: int, t: float) -> object:
        """Run period ``k`` at tick time ``t`` [s]."""


@dataclasses.dataclass(frozen=True)
class BusPlan:
    """The bus a node will open, and its load: ``config`` (``can.Bus`` keywords), where the
    interface came from, the :class:`~sbwbus.busload.BusLoad` and its warning (or ``None``)."""

    config: dict[str, Any]
    origin: str
    load: BusLoad
    warning: str | None


def plan_bus(namespace: argparse.Namespace, codec: Codec, nodes: str, period_s: float) -> BusPlan:
    """The bus of the flags in ``namespace`` and the load of ``nodes`` sending every ``period_s``.

    Raises
    ------
    ConfigError
        A bad bus flag or python-can configuration, or a bus load past 100 %.
    """
    config, origin = resolve_bus_config(bus_config_from_namespace(namespace))
    load = bus_load(codec, frame_rates(codec, nodes, period_s), config.get("bitrate"))
    return BusPlan(config, origin, load, check_bus_load(load))


def run_node(prog: str, plan: BusPlan, period_s: float, clock: Clock,
             make_app: Callable[[can.BusABC, LoopStats], App], max_slots: int | None,
             counters: Callable[[Any], str],
             session: Callable[[Any], AbstractContextManager[Any]] | None = None
             ) -> tuple[Any, LoopStats]:
    """Open the bus of ``plan``, run the app ``make_app(bus, stats)`` every ``period_s``.

    Parameters
    ----------
    prog:
        The program name in front of every stderr line.
    plan:
        From :func:`plan_bus`.
    period_s:
        Tick period [s].
    clock:
        Real time (:class:`~sbwbus.clock.MonotonicClock`) or a test's fake clock.
    make_app:
        Builds the app on the open bus; ``stats`` are the runner's measurements.
    max_slots:
        Stop after this many slots; ``None`` runs until SIGINT/SIGTERM.
    counters:
        The app's counters for the ``stopped:`` line.
    session:
        ``session(app)``: a context the loop runs in (the ECU's diagnostic node: attached before
        the first tick, closed after the last); none by default.

    Returns
    -------
    tuple
        The app and the loop statistics, after the bus is closed.

    Raises
    ------
    BusOpenError
        The bus cannot be opened (CLI exit 3).
    """
    say(prog, f"bus {describe_bus_config(plan.config, plan.origin)}")
    say(prog, plan.load.describe())
    if plan.warning:
        say(prog, plan.warning)
    stats = LoopStats()
    stop = threading.Event()
    with stop_on_signals(stop), open_bus(plan.config) as bus:
        say(prog, f"running on {bus.channel_info}; stop with Ctrl-C")
        app = make_app(bus, stats)
        with (session(app) if session is not None else contextlib.nullcontext()), frozen_heap():
            # frozen: no 35 ms full collection of the start-up heap inside a slot
            PeriodicRunner(period_s, app.tick, clock, stop, stats, max_slots).run()
    say(prog, f"stopped: {stats.summary()} {counters(app)}")
    return app, stats
