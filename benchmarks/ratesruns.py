"""One run of :mod:`benchmarks.rates` (its scenario, its decision tuning, its record) and all runs
of a plan on the campaign engine (:func:`sbwsim.campaignrun.run_tasks`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from benchmarks.ratesplan import FA, KEEP_EVENTS, MISMATCH_FRACTION, PERIOD_S, RunSpec
from ecu.calibration import load_calibration
from ecu.fdi.core import CoreTuning
from plant.scenario import load_scenario, scenario_with, sign_patterns
from sbwsim.campaigncluster import campaign_client
from sbwsim.campaignrun import run_tasks
from sbwsim.lockstep import run_lockstep


def build_scenario(spec: RunSpec):
    base = load_scenario(spec.scenario)
    changes: dict = {"seed": spec.seed}
    if spec.duration_s is not None:
        changes["duration"] = min(spec.duration_s, base.duration_s) if spec.pattern is None else spec.duration_s
    if spec.pattern is not None:
        changes.update(speed=spec.speed_m_per_s, mismatch=sign_patterns(MISMATCH_FRACTION)[spec.pattern],
                       name=f"{spec.scenario}@{spec.speed_m_per_s:g}m/s-p{spec.pattern:02d}")
    return scenario_with(base, **changes)


def decision_for(spec: RunSpec, base):
    """The calibration's :class:`DecisionTuning` ``base`` with the spec's declared value."""
    field = "false_alarms_per_hour" if spec.study == FA else "mis_isolation_probability"
    return dataclasses.replace(base, **{field: spec.declared})


def run_one(spec: RunSpec, calibration=None) -> dict:
    """Simulate ``spec`` with the pure core in lockstep and reduce its metrics to a record.

    ``calibration``: the snapshot the driver loaded (every run of a benchmark uses the same one);
    None loads ``ecu/calibration.toml``.
    """
    calibration = load_calibration() if calibration is None else calibration
    tuning = CoreTuning(decision=decision_for(spec, calibration.decision_tuning()))
    trace = run_lockstep(build_scenario(spec), PERIOD_S, calibration=calibration, tuning=tuning)
    return record_from_metrics(spec, trace.metrics())


def record_from_metrics(spec: RunSpec, metrics: dict) -> dict:
    """The JSON record of one run from its ``metrics()`` dictionary (:func:`ecu.metrics.score`)."""
    record = {"spec": dataclasses.asdict(spec), "label": spec.label, "source": spec.source,
              "duration_s": metrics["duration_s"]}
    events = metrics["false_alarm_events"]
    if spec.study == FA:
        episodes = metrics["non_ok_episodes"]
        end = metrics["duration_s"]
        record.update(episodes=len(episodes), confirmed=metrics["false_alarms"],
                      non_ok_time_s=metrics["non_ok_time_s"],
                      open_at_end=bool(episodes) and episodes[-1]["start"] + episodes[-1]["duration_s"] >= end - 1e-6,
                      episode_list=episodes[:KEEP_EVENTS], confirmed_events=events[:KEEP_EVENTS])
    else:
        windows = [(f["start"], f["end"] + 1.0) for f in metrics["faults"]]
        outside = sum(1 for e in events if not any(lo <= e["time"] < hi for lo, hi in windows))
        record.update(injections=[{key: f[key] for key in ("target", "start", "end", "wrong_confirmations",
                                                           "isolated")} for f in metrics["faults"]],
                      wrong_events=events[:KEEP_EVENTS], wrong_total=len(events), wrong_outside_windows=outside)
    return record



def run_all(specs: list[RunSpec], jobs: int, calibration,
            progress: Callable[[int, int, RunSpec], None] | None = None) -> list[dict]:
    """Run ``specs`` on a loopback ``LocalCluster`` of ``jobs`` worker processes (0: this process).

    See :func:`run_on`; the cluster is :func:`sbwsim.campaigncluster.campaign_client`'s.
    """
    with campaign_client(jobs) as client:
        return run_on(specs, calibration, client, progress)


def run_on(specs: list[RunSpec], calibration, client=None,
           progress: Callable[[int, int, RunSpec], None] | None = None) -> list[dict]:
    """Run ``specs`` (longest first) on the campaign engine; return the records in ``specs`` order.

    One task per run through :func:`sbwsim.campaignrun.run_tasks` (the engine's window of tasks
    in flight, retries and rescheduling) on ``client``, or in this process without one.  Every
    run gets the driver's ``calibration`` snapshot; a record depends on its spec only.
    """
    order = sorted(range(len(specs)), key=lambda i: -_cost(specs[i]))
    records: list[dict | None] = [None] * len(specs)
    tasks = ((None, run_one, (specs[i], calibration)) for i in order)
    for done, (position, record) in enumerate(run_tasks(tasks, client), 1):
        records[order[position]] = record
        if progress is not None:
            progress(done, len(specs), specs[order[position]])
    return records


def _cost(spec: RunSpec) -> float:
    return spec.duration_s if spec.duration_s is not None else 20.0
