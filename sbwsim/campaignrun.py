"""Execution of a campaign: run specs in batches on Dask workers (or in this process), each
finished batch written to the store as it arrives.

A worker runs :func:`run_batch` -- a list of ``(run_id, body)`` -- and returns ``(run_id,
record JSON)`` pairs.  The record of a run (:func:`run_one`) depends on its body only: the
scenario table, period, seed and tuning; the plant draws every random number from the seed
and nothing numerical reads a clock, so a run id's JSON is byte-identical on any worker, at
any batch size, with any number of workers.

The driver (:func:`execute`) keeps at most ``window`` batches in flight, so memory and the
loss on a ``kill -9`` stay bounded whatever the campaign's size; every batch is submitted with
``retries`` (a task that raises is run again) and the scheduler reschedules a task whose worker
died (up to ``distributed.scheduler.allowed-failures`` times, then ``KilledWorker``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import TextIO

import numpy as np

from ecu.calibration import load_calibration
from ecu.fdi.core import CoreTuning
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import parse_scenario
from sbwsim.campaignspec import RunSpec, batches, canonical_json
from sbwsim.campaignstore import CampaignStore, partition_name, row_of
from sbwsim.lockstep import Trace, run_lockstep
from sbwsim.virtualsensors import virtual_sensor_metrics

#: Retries of a batch whose task raised (a dead worker is rescheduled by the scheduler besides).
RETRIES = 2


def confirmed_alone_s(trace: Trace) -> dict[str, float]:
    """Per injected fault: time [s] it was the only confirmed one among ≥ 2 simultaneously active faults."""
    active = {name: np.zeros(trace.time_s.size, dtype=bool) for name in FAULT_NAMES}
    for fault in trace.scenario.faults:
        active[fault.target] |= (trace.time_s >= fault.start_s) & (trace.time_s < fault.end_s)
    overlap = np.sum([active[name] for name in FAULT_NAMES], axis=0) >= 2
    confirmed = {name: (trace.states[name] == FaultState.CONFIRMED) & active[name] for name in FAULT_NAMES}
    result = {}
    for name in dict.fromkeys(fault.target for fault in trace.scenario.faults):
        others = np.any([confirmed[other] for other in FAULT_NAMES if other != name], axis=0)
        result[name] = round(float(np.count_nonzero(overlap & confirmed[name] & ~others)) * trace.period_s, 6)
    return result


def run_one(body: dict) -> dict:
    """Run one spec ``body`` (see :class:`~sbwsim.campaignspec.RunSpec`); return its record.

    The record: ``scenario`` (name), ``source``, ``period_s``, ``seed``, ``noise`` (any sensor
    noise), ``metrics`` (:func:`ecu.metrics.score`), ``confirmed_alone_s`` and
    ``virtual_sensors`` (:func:`sbwsim.virtualsensors.virtual_sensor_metrics`).
    """
    scenario = parse_scenario(body["scenario"], body["source"])
    calibration = load_calibration()
    tuning = CoreTuning()
    if body["tuning"]:
        tuning = CoreTuning(decision=dataclasses.replace(calibration.decision_tuning(), **body["tuning"]))
    trace = run_lockstep(scenario, body["period_s"], calibration=calibration, tuning=tuning, seed=body["seed"])
    noise = any(dataclasses.astuple(trace.scenario.noise))
    return {"scenario": trace.scenario.name, "source": body["source"], "period_s": body["period_s"],
            "seed": body["seed"], "noise": noise, "metrics": trace.metrics(),
            "confirmed_alone_s": confirmed_alone_s(trace), "virtual_sensors": virtual_sensor_metrics(trace)}


def run_batch(batch: list[tuple[str, dict]]) -> list[tuple[str, str]]:
    """Run every ``(run_id, body)`` of ``batch``; return ``(run_id, record as canonical JSON)``."""
    return [(identifier, canonical_json(run_one(body))) for identifier, body in batch]


class Progress:
    """The progress line on stderr: runs done of total, rate, ETA.

    On a terminal the line is rewritten in place; elsewhere a line is written at most every
    ``every_s`` seconds (and at the end).  The clock is the driver's, never the workers'.
    """

    def __init__(self, label: str, total: int, skipped: int, stream: TextIO | None = None,
                 every_s: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.label, self.total, self.skipped = label, total, skipped
        self.stream = sys.stderr if stream is None else stream
        self.every_s, self.clock = every_s, clock
        self.done = 0
        self.started = clock()
        self.last = -math.inf
        self.tty = self.stream.isatty()

    def line(self) -> str:
        """The current progress text."""
        elapsed = max(self.clock() - self.started, 1e-9)
        rate = self.done / elapsed
        left = self.total - self.skipped - self.done
        eta = _duration(left / rate) if rate > 0 else "?"
        resumed = f" ({self.skipped} from an earlier run)" if self.skipped else ""
        return (f"{self.label}: {self.skipped + self.done}/{self.total} runs{resumed}, "
                f"{rate:.2f} runs/s, ETA {eta}")

    def __call__(self, runs: int) -> None:
        """Count ``runs`` more finished runs; print when due."""
        self.done += runs
        now = self.clock()
        finished = self.skipped + self.done >= self.total
        if self.tty or finished or now - self.last >= self.every_s:
            self.last = now
            self.stream.write(self.line() + ("\r" if self.tty and not finished else "\n"))
            self.stream.flush()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"


def fair_batch_size(runs: int, workers: int, largest: int) -> int:
    """At most ``largest`` runs per batch, and few enough that each of ``workers`` gets two batches."""
    return max(1, min(largest, math.ceil(runs / (2 * max(workers, 1)))))


def _payload(batch: list[RunSpec]) -> list[tuple[str, dict]]:
    return [(spec.run_id, spec.body) for spec in batch]


def _rows(batch: list[RunSpec], results: list[tuple[str, str]]) -> list[dict]:
    cells = {spec.run_id: spec.cell for spec in batch}
    return [row_of(identifier, cells[identifier], record) for identifier, record in results]


def execute(specs: list[RunSpec], store: CampaignStore, batch_size: int, client=None,
            progress: Callable[[int], None] | None = None, window: int | None = None) -> int:
    """Run the ``specs`` the store has not finished, in batches of ``batch_size``; return how many ran.

    Parameters
    ----------
    specs : list of RunSpec
        The expanded campaign.
    store : CampaignStore
        Where finished batches are (and are written).
    batch_size : int
        Runs per task.
    client : distributed.Client, optional
        Where to run; None runs every batch in this process (same code, same results).
    progress : callable, optional
        Called with the number of runs of each finished batch.
    window : int, optional
        Batches in flight at once (default: twice the cluster's threads, at least 2).
    """
    finished = store.finished_ids()
    pending = [spec for spec in specs if spec.run_id not in finished]
    work = batches(pending, batch_size)
    report = progress or (lambda runs: None)
    tasks = ((_batch_key(batch), run_batch, (_payload(batch),)) for batch in work)
    for index, results in run_tasks(tasks, client, window):
        store.write_batch(_rows(work[index], results))
        report(len(work[index]))
    return len(pending)


def _batch_key(batch: list[RunSpec]) -> str:
    return "sbw-batch-" + partition_name([spec.run_id for spec in batch])[5:21]


#: One task of :func:`run_tasks`: a Dask key (None: Dask's own), a function and its arguments.
Task = tuple[str | None, Callable, tuple]


def run_tasks(tasks: Iterable[Task], client=None, window: int | None = None) -> Iterator[tuple[int, object]]:
    """Run ``function(*args)`` of every task; yield ``(index of the task, result)`` as each finishes.

    The one runner of the project: the campaign's batches (:func:`execute`) and the benchmarks'
    Monte-Carlo runs go through it.  Without a client every task runs here, in order.  On a
    client at most ``window`` tasks are in flight (default: twice the cluster's threads, at least
    2; ``tasks`` is consumed lazily, so memory stays bounded), each submitted with
    :data:`RETRIES` (a task that raises runs again; a task whose worker died is rescheduled by
    the scheduler), its future released as soon as its result is here.  A task that fails on
    every retry raises here (``KilledWorker`` or the task's exception).

    Parameters
    ----------
    tasks : iterable of (key, function, args)
        ``key``: the Dask key (unique among the tasks in flight), None for a fresh one.
    client : distributed.Client, optional
        Where to run; None runs in this process.
    window : int, optional
        Tasks in flight at once.
    """
    work = enumerate(tasks)
    if client is None:
        for index, (_, function, args) in work:
            yield index, function(*args)
        return
    from distributed import as_completed       # the in-process path needs no Dask

    window = window or max(2, 2 * sum(client.nthreads().values()))
    in_flight: dict[str, int] = {}

    def submit(queue: as_completed | None = None):
        index, (key, function, args) = next(work, (None, (None, None, None)))
        if index is None:
            return None
        options = {} if key is None else {"key": key}
        future = client.submit(function, *args, retries=RETRIES, pure=False, **options)
        in_flight[future.key] = index
        if queue is not None:
            queue.add(future)
        return future

    first = [future for future in (submit() for _ in range(window)) if future is not None]
    queue = as_completed(first)
    for future in queue:
        result = future.result()
        index = in_flight.pop(future.key)
        future.release()
        yield index, result
        submit(queue)
