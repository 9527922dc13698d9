"""Detection quality of the ECU and the baselines on the same plant runs, on the campaign engine.

Plan (every step seeded):

1. **templates**: one :class:`ecu.fdi.core.EcuCore` per period, designed once and deep-copied per run;
2. **thresholds**: each baseline runs undecided on ``no-fault-60s`` with the *calibration* seeds
   ``1001 .. 1000 + N`` (disjoint from the evaluation seeds ``1 .. N``); its thresholds are
   ``1.1 x`` the highest peak of each channel after settling
   (:func:`benchmarks.baselines.decision.calibrate_thresholds`): not even a ``suspected`` state in
   any calibration run, so also no confirmed alarm (the ≤ 0.1 / min target), checked out of
   sample on the evaluation seeds;
3. **evaluation**: every (period, scenario, seed) is recorded once
   (:func:`benchmarks.recording.record_plant`) and fed to every method; each trace is scored by
   :func:`ecu.metrics.score`; ``no-fault-60s`` and ``paper-fig8`` runs also feed the threshold
   sweep (:mod:`benchmarks.sweep`); one seed at 10 ms of Fig. 8 and Fig. 9-11 keeps its time
   series for the figures.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from types import MappingProxyType

import numpy as np

from benchmarks.baselines.augmented_kf import AugmentedKalman
from benchmarks.baselines.decision import calibrate_thresholds, confirm_steps, settle_steps, peak_level
from benchmarks.baselines.kalman_chi2 import KalmanChi2
from benchmarks.baselines.paper_eq22 import PaperEq22
from benchmarks.product import EcuMethod
from benchmarks.recording import MethodTrace, record_plant, run_method
from benchmarks.sweep import sweep_fault_free, sweep_faulty
from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore
from ecu.fdi.model import FAULT_NAMES
from sbwsim.campaigncluster import campaign_client
from sbwsim.campaignrun import confirmed_alone_s, run_tasks
from sbwsim.lockstep import Trace

BASELINES = MappingProxyType({"paper-eq22": PaperEq22, "kalman-chi2": KalmanChi2,
                              "augmented-kf": AugmentedKalman})
METHODS = ("ecu-smo", *BASELINES)
CALIBRATION_SCENARIO = "no-fault-60s"
CALIBRATION_SEED_OFFSET = 1000
SWEEP_FAULTY = "paper-fig8"
PLOT_SCENARIOS = ("paper-fig8", "paper-fig9-11")
PLOT_PERIOD_S, PLOT_SEED = 0.01, 1


@dataclasses.dataclass(frozen=True)
class DetectionPlan:
    """What to run: scenario names, periods [s], evaluation seeds ``1..seeds``, worker processes."""

    scenarios: tuple[str, ...]
    periods: tuple[float, ...]
    seeds: int
    jobs: int
    calibration_seeds: int | None = None

    @property
    def calibration_seed_list(self) -> list[int]:
        count = self.calibration_seeds or self.seeds
        return [CALIBRATION_SEED_OFFSET + i for i in range(1, count + 1)]


def build_template(period_s: float) -> EcuCore:
    """The ECU core at ``period_s`` with the shipped calibration."""
    return EcuCore(load_calibration().with_period(period_s))


def calibration_task(period_s: float, seed: int) -> dict[str, list[float]]:
    """Fault-free peak of every baseline channel on one calibration run."""
    calibration = load_calibration().with_period(period_s)
    run = record_plant(CALIBRATION_SCENARIO, period_s, seed)
    skip = settle_steps(period_s)
    return {name: peak_level(run_method(klass(calibration), run).channel_statistics, skip).tolist()
            for name, klass in BASELINES.items()}


def evaluation_task(period_s: float, scenario: str, seed: int, template: EcuCore,
                    thresholds: dict[str, list[float]]) -> list[dict]:
    """Record one plant run, run every method on it, return one record per method."""
    calibration = load_calibration().with_period(period_s)
    run = record_plant(scenario, period_s, seed)
    methods = [EcuMethod(template=template)]
    methods += [klass(calibration, np.asarray(thresholds[name])) for name, klass in BASELINES.items()]
    window, skip = confirm_steps(period_s), settle_steps(period_s)
    records = []
    for method in methods:
        trace = run_method(method, run)
        record = {"method": method.name, "scenario": run.scenario.name, "source": scenario,
                  "period_s": period_s, "seed": seed, "noise": any(dataclasses.astuple(run.scenario.noise)),
                  "metrics": trace.metrics(), "confirmed_alone_s": confirmed_alone_s(_as_trace(trace))}
        if scenario == CALIBRATION_SCENARIO:
            record["sweep"] = {"alarms": sweep_fault_free(trace.detection_statistic, window, skip),
                               "minutes": (run.steps - skip) * period_s / 60.0}
        elif scenario == SWEEP_FAULTY and run.scenario.faults:
            start = int(round(min(f.start_s for f in run.scenario.faults) / period_s))
            delays = sweep_faulty(trace.detection_statistic, window, skip, start, period_s)
            record["sweep"] = {"delays": [None if math.isinf(d) else d for d in delays]}   # None: never
        if scenario in PLOT_SCENARIOS and seed == PLOT_SEED and abs(period_s - PLOT_PERIOD_S) < 1e-12:
            record["series"] = _series(trace)
        records.append(record)
    return records


def _as_trace(trace: MethodTrace) -> Trace:
    run = trace.run
    return Trace(run.scenario, run.period_s, run.time_s, np.zeros((run.steps, 4)), np.zeros((run.steps, 4)),
                 run.truth, trace.magnitudes, trace.states, trace.candidates)


def _series(trace: MethodTrace) -> dict:
    """Time series for the figures (JSON-ready lists)."""
    run = trace.run
    return {"time_s": run.time_s.tolist(),
            "truth": {name: run.truth[name].tolist() for name in FAULT_NAMES},
            "reconstructed": {name: trace.magnitudes[name].tolist() for name in FAULT_NAMES},
            "states": {name: trace.states[name].astype(int).tolist() for name in FAULT_NAMES},
            "detection_statistic": trace.detection_statistic.tolist()}


def run_detection(plan: DetectionPlan, extra_periods: tuple[float, ...] = (),
                  progress: Callable[[float], None] | None = None) -> dict:
    """Run the plan; return thresholds, records (per method and run) and the templates.

    ``extra_periods``: further periods to design an ECU template for (the speed benchmarks'
    1 ms loop), built on the same workers: a loopback ``LocalCluster`` of ``plan.jobs`` worker
    processes (:func:`sbwsim.campaigncluster.campaign_client`; 0: this process).  See
    :func:`detect_on`.
    """
    with campaign_client(plan.jobs) as client:
        return detect_on(plan, extra_periods, progress, client)


def detect_on(plan: DetectionPlan, extra_periods: tuple[float, ...] = (),
              progress: Callable[[float], None] | None = None, client=None) -> dict:
    """:func:`run_detection` on ``client`` (None: this process), through the campaign engine.

    Every task (template, calibration run, evaluation) goes through
    :func:`sbwsim.campaignrun.run_tasks`; the records do not depend on where they ran.
    """
    periods = tuple(dict.fromkeys((*plan.periods, *extra_periods)))
    calibrations = [(p, s) for p in plan.periods for s in plan.calibration_seed_list]
    tasks = [(p, sc, s) for p in plan.periods for sc in plan.scenarios for s in range(1, plan.seeds + 1)]
    total = len(calibrations) + len(tasks)
    done = 0
    first = [*((None, build_template, (p,)) for p in periods), *((None, calibration_task, c) for c in calibrations)]
    templates: dict[float, EcuCore] = {}
    peaks: dict[tuple[float, int], dict[str, list[float]]] = {}
    for index, result in run_tasks(first, client):
        if index < len(periods):
            templates[periods[index]] = result
            continue
        peaks[calibrations[index - len(periods)]] = result
        done += 1
        if progress is not None:
            progress(done / total)
    levels: dict[tuple[str, float], list] = {}
    for (period, seed) in calibrations:                     # in seed order, whatever finished first
        for name, level in peaks[(period, seed)].items():
            levels.setdefault((name, period), []).append(np.asarray(level))
    thresholds = {period: {name: calibrate_thresholds(levels[(name, period)]).tolist() for name in BASELINES}
                  for period in plan.periods}
    templates = {p: templates[p] for p in periods}
    evaluations = ((None, evaluation_task, (p, sc, s, templates[p], thresholds[p])) for p, sc, s in tasks)
    results: dict[tuple, list[dict]] = {}
    for index, result in run_tasks(evaluations, client):
        results[tasks[index]] = result
        done += 1
        if progress is not None:
            progress(done / total)
    records = [record for task in tasks for record in results[task]]
    return {"thresholds": {str(p): t for p, t in thresholds.items()}, "records": records,
            "calibration_seeds": plan.calibration_seed_list, "templates": templates}
