"""Plant app and ECU app on one python-can virtual bus, in lockstep on one FakeClock.

The same :class:`plant.app.PlantApp` and :class:`ecu.app.EcuApp` that run in real time, with
every frame going through the DBC codec, E2E and the ECU's receive checks — but in one process,
deterministic and far faster than real time.  Each period ``k`` (``t = k * period``), driven
by one :class:`sbwbus.runner.PeriodicRunner` on a :class:`sbwbus.clock.FakeClock`:

1. the plant ticks: steps to ``t`` and sends its frames;
2. the ECU ticks: drains them, runs the core, sends its frames;
3. a third bus instance on the channel (the "candump") drains everything sent this period and
   writes it to ``bus.log`` in candump ``-L`` format (``cantools decode dbc/sbw.dbc`` reads it),
   time-stamped with the fake clock, channel name ``vcan0``.

The bus is python-can's in-process ``interface="virtual"`` on a channel name unique to the run
(no network interface of any kind), so concurrent runs in one process never see each other's
frames.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import threading
import uuid
from collections.abc import Callable
from pathlib import Path

import can

from ecu.app import EcuApp, EcuAppConfig
from ecu.calibration import EcuCalibration, load_calibration
from ecu.fdi.core import CoreTuning, EcuCore
from plant.app import PlantApp, plant_requirements
from plant.scenario import Scenario, load_scenario
from plant.simulator import PlantSimulator
from sbwbus.clock import FakeClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import PeriodicRunner
from sbwsim.lockstep import Trace, TraceRecorder

#: Channel name written in bus.log (the virtual channel itself is unique per run).
LOG_CHANNEL = "vcan0"
BUS_LOG = "bus.log"


def run_bus_lockstep(scenario: Scenario | str, period_s: float = 0.01,
                     out_dir: str | os.PathLike[str] | None = None,
                     calibration: EcuCalibration | None = None,
                     tuning: CoreTuning = CoreTuning(), seed: int | None = None,
                     truth: bool = True, dbc: str | os.PathLike[str] = DEFAULT_DBC_PATH,
                     app_config: EcuAppConfig = EcuAppConfig(),
                     progress: Callable[[float], None] | None = None) -> Trace:
    """Run ``scenario`` through the bus at ``period_s``; write ``out_dir/bus.log`` if given.

    Parameters
    ----------
    scenario:
        A scenario or a shipped name / path.
    period_s:
        Plant and ECU period [s] (the ECU core is built for it).
    out_dir:
        Directory for ``bus.log`` (created); ``None`` writes nothing.
    calibration, tuning:
        ECU calibration (default: the shipped one) and core tuning.
    seed:
        Overrides the scenario's seed.
    truth:
        The plant sends ``PlantTruth`` too (as ``sbw-plant --truth``), so the log can be scored.
    dbc:
        The DBC both apps use.
    app_config:
        ECU receive/drain tuning.
    progress:
        Called with the fraction done, about 20 times.

    Returns
    -------
    Trace
        Same type as :func:`sbwsim.lockstep.run_lockstep`: the plant truth and the ECU app's
        outputs, one row per period.

    Raises
    ------
    ConfigError
        Bad scenario, calibration, DBC or period.
    """
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    if seed is not None:
        scenario = dataclasses.replace(scenario, seed=seed)
    calibration = (calibration or load_calibration()).with_period(period_s)
    codec = load_database(dbc, require=plant_requirements(truth))
    core = EcuCore(calibration, tuning)
    steps = int(round(scenario.duration_s / period_s))
    recorder = TraceRecorder(steps)
    channel = f"sbw-lockstep-{os.getpid()}-{uuid.uuid4().hex}"
    with contextlib.ExitStack() as stack:
        buses = [stack.enter_context(can.Bus(interface="virtual", channel=channel,
                                             preserve_timestamps=True)) for _ in range(3)]
        plant_bus, ecu_bus, log_bus = buses
        writer = None
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            writer = stack.enter_context(can.CanutilsLogWriter(Path(out_dir) / BUS_LOG,
                                                               channel=LOG_CHANNEL))
        plant = PlantApp(plant_bus, codec, PlantSimulator(scenario), truth=truth)
        ecu = EcuApp(ecu_bus, codec, core, app_config)
        report_every = max(1, steps // 20)

        def tick(k: int, t: float) -> None:
            sample = plant.tick(k, t)
            outputs = ecu.tick(k, t)
            recorder.record(k, sample.time_s, sample, outputs)
            if writer is not None:
                _drain_to(log_bus, writer)
            else:
                _drain_to(log_bus, None)
            if progress is not None and k % report_every == 0:
                progress(k / steps)

        PeriodicRunner(period_s, tick, FakeClock(), threading.Event(), max_slots=steps).run()
    return recorder.trace(scenario, period_s)


def _drain_to(bus: can.BusABC, writer: can.CanutilsLogWriter | None) -> None:
    """Read everything pending on ``bus``; write it (channel renamed) when ``writer`` is set."""
    while (message := bus.recv(timeout=0)) is not None:
        if writer is not None:
            message.channel = LOG_CHANNEL
            writer.on_message_received(message)
