"""The ECU app on a python-can virtual bus: one full cycle, input-to-diagnosis latency, real-time loop.

Sensor frames are recorded once from :class:`plant.app.PlantApp` (E2E-protected, the plant of
``paper-fig9-11``) and replayed onto a fresh virtual channel, so the timed region holds only the
ECU: :meth:`ecu.app.EcuApp.tick` = drain the five input frames, receive checks and E2E, the core,
encode and send the five output frames.

* **cycle**: ``EcuApp.tick`` per period (FakeClock time base, as in ``tests/component/test_app_*.py``), the
  ECU and one peer bus (sensors + tester) on the channel; the core's share timed inside it;
* **latency**: from the return of the ``send`` of the last input frame of a period to the
  return of the tester's ``recv`` that yields ``EcuFaultStatus`` -- one thread, the tester polls
  right after the tick (a second thread would measure the GIL switch interval, 5 ms);
* **loop**: the real :class:`sbwbus.runner.PeriodicRunner` on the monotonic clock for ``seconds``
  of real time; per tick the release jitter (start minus the absolute deadline) and the
  execution time; overruns as counted by the runner.
"""

from __future__ import annotations

import copy
import threading
import time
import uuid

import can

from ecu.app import EcuApp
from ecu.fdi.core import EcuCore
from plant.app import PlantApp
from plant.simulator import PlantSimulator
from sbwbus.clock import FakeClock, MonotonicClock
from sbwbus.codec import Codec
from sbwbus.runner import LoopStats, PeriodicRunner, frozen_heap
from benchmarks.timing import Target, result, sample_statistics

#: issue 9: the cycle within 1.5 x what the virtual bus alone costs for its frames
CYCLE_TARGET = Target("ratio_to_baseline", "<=", 1.5, "x")
OVERRUN_TARGET = Target("overrun_percent", "<=", 1.0, "%")
SCENARIO = "paper-fig9-11"


def record_frames(codec: Codec, period_s: float, ticks: int) -> list[list[can.Message]]:
    """The plant's frames of each of ``ticks`` periods (a long scenario is cycled through)."""
    channel = f"bench-rec-{uuid.uuid4().hex}"
    frames: list[list[can.Message]] = []
    with can.Bus(interface="virtual", channel=channel) as plant_bus, \
            can.Bus(interface="virtual", channel=channel) as capture:
        plant = PlantApp(plant_bus, codec, PlantSimulator(SCENARIO))
        duration = plant.simulator.scenario.duration_s
        for k in range(ticks):
            t = k * period_s
            if t >= duration:                       # restart the scenario, keep the E2E counters
                plant.simulator.reset()
            plant.tick(k, t % duration)
            batch = []
            while (message := capture.recv(timeout=0)) is not None:
                batch.append(message)
            frames.append(batch)
    return frames


class _Bench:
    """The ECU and one peer (sensors and tester) on a fresh virtual channel.

    python-can's virtual bus deep-copies every frame once per listener; with a single peer each
    frame is copied once, the least a virtual channel allows.
    """

    def __init__(self, codec: Codec, core: EcuCore, stats: LoopStats | None = None) -> None:
        channel = f"bench-cycle-{uuid.uuid4().hex}"
        self.peer = can.Bus(interface="virtual", channel=channel)
        self.ecu_bus = can.Bus(interface="virtual", channel=channel)
        self.app = EcuApp(self.ecu_bus, codec, core, stats=stats)
        self.status_id = codec["EcuFaultStatus"].frame_id

    def drain(self) -> None:
        while self.peer.recv(timeout=0) is not None:
            pass

    def close(self) -> None:
        for bus in (self.peer, self.ecu_bus):
            bus.shutdown()


def bench_virtual_bus(frames: list[list[can.Message]], repetitions: int) -> dict:
    """Per frame: one ``send`` on a virtual channel with one listener and its ``recv``."""
    channel = f"bench-vbus-{uuid.uuid4().hex}"
    batch = [message for messages in frames[:4] for message in messages]
    samples = []
    clock_ns = time.perf_counter_ns
    with can.Bus(interface="virtual", channel=channel) as sender, \
            can.Bus(interface="virtual", channel=channel) as receiver:
        for _ in range(repetitions):
            begin = clock_ns()
            for message in batch:
                sender.send(message)
                receiver.recv(timeout=0)
            samples.append((clock_ns() - begin) / len(batch))
    return dict(sample_statistics(samples), batch=len(batch))


def bench_cycle(template: EcuCore, codec: Codec, ticks: int, period_s: float = 0.01) -> list[dict]:
    """Full ECU cycle and input-to-diagnosis latency, every tick after 3 s of settling."""
    frames = record_frames(codec, period_s, ticks + int(round(3.0 / period_s)))
    core = _TimedCore(copy.deepcopy(template))
    bench = _Bench(codec, core)
    clock = FakeClock()
    cycle, latency, shell = [], [], []
    ecu_frames = 0                              # frames the ECU sent
    settle = int(round(3.0 / period_s))
    clock_ns = time.perf_counter_ns
    try:
        for k, batch in enumerate(frames):
            for message in batch:
                bench.peer.send(message)
            sent = clock_ns()
            clock.set(k * period_s)
            bench.app.tick(k, clock.now())
            ticked = clock_ns()
            received = None
            while (message := bench.peer.recv(timeout=0)) is not None:
                ecu_frames += 1
                if received is None and message.arbitration_id == bench.status_id:
                    received = clock_ns()
            bench.drain()
            if k >= settle:
                cycle.append(ticked - sent)
                shell.append(ticked - sent - core.last_ns)
                latency.append(received - sent)
    finally:
        bench.close()
    note = f"{ticks} ticks at {period_s * 1000:g} ms"
    virtual = bench_virtual_bus(frames, repetitions=max(100, ticks // 5))
    # the floor: python-can's virtual bus alone for the frames of a tick (the inputs and outputs)
    per_tick = (sum(len(batch) for batch in frames) + ecu_frames) / len(frames)
    floor = {k: virtual[k] * per_tick for k in ("median", "p99")}
    return [result("ECU cycle on virtual bus (EcuApp.tick)", sample_statistics(cycle), target=CYCLE_TARGET,
                   baseline=floor, baseline_name=f"virtual bus floor ({per_tick:.1f} frames x send + recv)",
                   note=note + ": drain 5 frames, E2E, core, encode + send 5"),
            result("ECU cycle minus EcuCore.step (I/O shell)", sample_statistics(shell),
                   note="10 frames through python-can, receive checks, E2E, codec"),
            result("python-can virtual bus send + recv / frame", virtual,
                   note="1 listener (one deepcopy per frame): the floor of the shell, x10 frames a cycle"),
            result("latency last input sent -> EcuFaultStatus received", sample_statistics(latency), note=note)]


class _TimedCore:
    """Delegates to the core and keeps the duration of each ``step`` [ns]."""

    def __init__(self, core: EcuCore) -> None:
        self.core = core
        self.last_ns = 0

    def step(self, inputs):
        begin = time.perf_counter_ns()
        outputs = self.core.step(inputs)
        self.last_ns = time.perf_counter_ns() - begin
        return outputs


class _StartClock(MonotonicClock):
    """The monotonic clock, remembering its first reading (the runner's ``start``)."""

    def __init__(self) -> None:
        self.start: float | None = None

    def now(self) -> float:
        value = time.monotonic()
        if self.start is None:
            self.start = value
        return value


def bench_runner(template: EcuCore, codec: Codec, period_s: float, seconds: float) -> list[dict]:
    """The real PeriodicRunner ticking the ECU app for ``seconds`` of real time."""
    slots = int(round(seconds / period_s))
    frames = record_frames(codec, period_s, slots + 1)
    stats = LoopStats()
    bench = _Bench(codec, copy.deepcopy(template), stats)
    clock = _StartClock()
    jitter, execution = [], []
    clock_ns = time.perf_counter_ns

    def tick(k: int, t: float) -> None:
        jitter.append((time.monotonic() - (clock.start + k * period_s)) * 1e9)
        for message in frames[k]:
            bench.peer.send(message)
        begin = clock_ns()
        bench.app.tick(k, t)
        execution.append(clock_ns() - begin)
        bench.drain()

    try:
        with frozen_heap():                 # as the CLIs run their loop
            PeriodicRunner(period_s, tick, clock, threading.Event(), stats, max_slots=slots).run()
    finally:
        bench.close()
    label = f"{period_s * 1000:g} ms"
    overruns = {"overruns": stats.overruns, "slots": slots, "overrun_percent": 100.0 * stats.overruns / slots}
    return [result(f"loop {label}: release jitter", dict(sample_statistics(jitter), **overruns),
                   target=OVERRUN_TARGET if period_s < 0.005 else None,
                   note=f"{seconds:g} s real time, PeriodicRunner + MonotonicClock"),
            result(f"loop {label}: EcuApp.tick execution", sample_statistics(execution),
                   note=f"{stats.ticks} ticks, {stats.overruns} overruns of {slots} slots")]
