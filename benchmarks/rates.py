"""``python -m benchmarks.rates [--quick] [--jobs N] [--json PATH] [--doc PATH] [--render-only]``: achieved rates.

The thresholds of the sequential test (:mod:`ecu.fdi.decision`) are derived from the rates
declared in ``ecu/calibration.toml`` ``[decision]``; this Monte-Carlo benchmark measures the rates
the ECU actually achieves, with exact confidence intervals, next to the declared ones.

**False alarms** (``false_alarms_per_hour``, declared: detections in fault-free driving).  At the
product's 1 per hour a fault-free detection is far too rare to be seen in affordable simulation,
so the declared rate is also swept upward (1e2 ... 1e5 per hour): ``h_detect`` drops into the
measurable range and the derivation itself is checked where it can be.  For every declared rate
the ECU core (only ``false_alarms_per_hour`` overridden) drives fault-free runs:

* the shipped fault-free scenarios :data:`FAULT_FREE_SCENARIOS`, several seeds;
* the plant's model mismatch: :data:`MISMATCH_BASE` at :data:`MISMATCH_SPEEDS` with the 16 sign
  patterns of +-5 % on mass, yaw inertia and both cornering stiffnesses
  (:func:`plant.scenario.sign_patterns`); the product's row runs all 48, the others the same
  subset of every :attr:`Plan.mismatch_stride`-th (covering each sign pattern once).

*Detections* are the ``non_ok_episodes`` of :func:`ecu.metrics.score` (every maximal span in
which some fault state is not ``ok``: one per episode, however long); *confirmed* false alarms are
its ``false_alarms`` (transitions into ``confirmed``).  The achieved rate is the count over the
simulated hours, with the exact Poisson (Garwood) 95 % interval.

**Mis-isolation** (``mis_isolation_probability``, declared: confirming a wrong hypothesis).  The
declared probability is swept (the product's 0.001 and larger ones) over the single-fault shipped
scenarios and ``paper-fig9-11`` (two faults), several seeds, only ``mis_isolation_probability``
overridden.  Per injection (``metrics()["faults"]``) a mis-isolation is ``wrong_confirmations > 0``:
a fault that is not active (outside [start, end + 1 s) of all of its injections) confirmed at a
time inside [start, end + 1 s) of this injection.  The achieved probability is the fraction of
injections with one, with the exact (Clopper-Pearson) 95 % interval.

A row PASSes when the point estimate is at most the declared value; the interval is reported
either way, a row is *demonstrated* only when its upper bound is at most the declared value, and
a FAIL is *significant* when even its lower bound is above it.
Nothing is tuned here: a violated rate is reported, never corrected.

Seeded (the seeds are in the JSON), 10 ms period, runs in a process pool (``--jobs``); the numbers
do not depend on the clock or on the number of jobs.  Writes ``benchmarks/rates.json`` and
``docs/rates.md``; exit 0 even when a row fails (2 on a bad flag).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import hashlib
import json
import math
import shlex
import subprocess
import sys
import time
from pathlib import Path

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

from scipy import stats

from benchmarks.report import CODE_PATHS, ROOT, machine_info, write_json
from ecu.calibration import load_calibration
from ecu.fdi.bank import hypotheses
from ecu.fdi.core import CoreTuning
from ecu.fdi.decision import Thresholds
from plant.scenario import load_scenario, scenario_with, sign_patterns
from sbwbus.errors import ConfigError
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main
from sbwsim.lockstep import run_lockstep

PROG = "python -m benchmarks.rates"
PERIOD_S = 0.01
CONFIDENCE = 0.95
FA, MI = "false_alarm", "mis_isolation"
#: Declared rates swept [1/h] and probabilities; the calibration's own value is always added.
FA_SWEEP = (1.0, 1e2, 1e3, 1e4, 1e5)
MI_SWEEP = (0.1, 0.03, 0.01, 0.001)
FAULT_FREE_SCENARIOS = ("no-fault-60s", "random-steer-no-fault", "no-fault-mismatch")
MISMATCH_BASE = "no-fault-60s"
MISMATCH_SPEEDS = (5.0, 10.0, 15.0)
MISMATCH_FRACTION = 0.05
MI_SCENARIOS = ("yaw-rate-step", "steering-angle-step", "paper-fig8", "damping-step", "random-steer-caf",
                "caf-piecewise", "yaw-rate-step-v15", "damping-step-v12", "intermittent-yaw-rate",
                "paper-fig9-11")
QUICK_MI_SCENARIOS = ("yaw-rate-step", "paper-fig8", "paper-fig9-11")
#: Episodes and events kept per run record in the JSON (the counts are always complete).
KEEP_EVENTS = 10


# ----------------------------------------------------------------------------- confidence intervals
def garwood(events: int, exposure: float, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Garwood) two-sided interval of a Poisson rate: ``events`` over ``exposure`` (e.g. hours).

    ``[chi2(a/2; 2k) / 2, chi2(1 - a/2; 2k + 2) / 2] / T``; the lower bound is 0 for ``k = 0``
    (then the upper is ``-ln(a/2) / T``, 3.689 / T at 95 %).
    """
    if events < 0 or not exposure > 0.0:
        raise ValueError(f"garwood: events = {events!r} must be >= 0 and exposure = {exposure!r} > 0")
    alpha = 1.0 - confidence
    lower = 0.0 if events == 0 else float(stats.chi2.ppf(alpha / 2.0, 2 * events)) / 2.0
    upper = float(stats.chi2.ppf(1.0 - alpha / 2.0, 2 * events + 2)) / 2.0
    return lower / exposure, upper / exposure


def clopper_pearson(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact (Clopper-Pearson) two-sided interval of a binomial proportion ``successes / trials``.

    Beta quantiles ``[B(a/2; k, n - k + 1), B(1 - a/2; k + 1, n - k)]``, 0 and 1 at the ends
    (``k = 0``: upper ``1 - (a/2)^(1/n)``).
    """
    if trials <= 0 or not 0 <= successes <= trials:
        raise ValueError(f"clopper_pearson: need 0 <= successes = {successes!r} <= trials = {trials!r}, trials > 0")
    alpha = 1.0 - confidence
    lower = 0.0 if successes == 0 else float(stats.beta.ppf(alpha / 2.0, successes, trials - successes + 1))
    upper = 1.0 if successes == trials else float(stats.beta.ppf(1.0 - alpha / 2.0, successes + 1,
                                                                 trials - successes))
    return lower, upper


# ----------------------------------------------------------------------------- the plan
@dataclasses.dataclass(frozen=True)
class FaultFreeRows:
    """The fault-free runs of one declared false-alarm rate (durations None = the scenario's own)."""

    shipped_seeds: tuple[int, ...]
    shipped_duration_s: float | None
    mismatch_seeds: tuple[int, ...]
    mismatch_stride: int               # every n-th (speed, sign pattern) configuration, speed-major
    mismatch_duration_s: float


@dataclasses.dataclass(frozen=True)
class Plan:
    """What one mode runs (seeds are explicit tuples)."""

    quick: bool
    fa_declared: tuple[float, ...]
    mi_declared: tuple[float, ...]
    product_fa: float
    product_mi: float
    fa_product: FaultFreeRows          # the row at the calibration's false_alarms_per_hour
    fa_other: FaultFreeRows            # every other declared rate (a subset of the product's runs)
    mi_scenarios: tuple[str, ...]
    mi_seeds: tuple[int, ...]
    fault_free_scenarios: tuple[str, ...] = FAULT_FREE_SCENARIOS
    mismatch_speeds: tuple[float, ...] = MISMATCH_SPEEDS


def with_product(sweep: tuple[float, ...], product: float) -> tuple[float, ...]:
    """``sweep`` plus the calibration's value (if missing), in the sweep's order, product first if added."""
    return sweep if product in sweep else (product, *sweep)


def make_plan(quick: bool, product_fa: float, product_mi: float) -> Plan:
    """The full or the quick plan around the calibration's declared values.

    Sized on a measured 0.15 CPU-s per simulated second (10 ms, one core; 0.4 s wall on the shared
    2-core machine): the full plan is 2.5 simulated hours (about 30 min), the quick one 15 simulated
    minutes (about 3 min).
    """
    fa, mi = with_product(FA_SWEEP, product_fa), with_product(MI_SWEEP, product_mi)
    if quick:
        rows = FaultFreeRows(shipped_seeds=(1,), shipped_duration_s=20.0, mismatch_seeds=(1,),
                             mismatch_stride=12, mismatch_duration_s=20.0)
        return Plan(True, fa, mi, product_fa, product_mi, rows, rows,
                    mi_scenarios=QUICK_MI_SCENARIOS, mi_seeds=(1,))
    return Plan(False, fa, mi, product_fa, product_mi,
                fa_product=FaultFreeRows(shipped_seeds=(1, 2), shipped_duration_s=None, mismatch_seeds=(1,),
                                         mismatch_stride=1, mismatch_duration_s=60.0),
                fa_other=FaultFreeRows(shipped_seeds=(1,), shipped_duration_s=None, mismatch_seeds=(1,),
                                       mismatch_stride=3, mismatch_duration_s=20.0),
                mi_scenarios=MI_SCENARIOS, mi_seeds=tuple(range(1, 6)))


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """One simulation: a shipped ``scenario`` (or the mismatch base at ``speed`` / sign ``pattern``)."""

    study: str                       # FA or MI
    declared: float                  # the overridden declared rate / probability
    scenario: str
    seed: int
    duration_s: float | None = None
    speed_m_per_s: float | None = None
    pattern: int | None = None       # index into plant.scenario.sign_patterns(MISMATCH_FRACTION)

    @property
    def source(self) -> str:
        return "mismatch" if self.pattern is not None else "shipped"

    @property
    def label(self) -> str:
        text = self.scenario
        if self.pattern is not None:
            text += f"@{self.speed_m_per_s:g}m/s-p{self.pattern:02d}"
        return f"{text}#{self.seed}"


def mismatch_configs(speeds: tuple[float, ...] = MISMATCH_SPEEDS, patterns: int = 16) -> list[tuple[float, int]]:
    """The (speed, sign pattern) grid, speed-major."""
    return [(speed, pattern) for speed in speeds for pattern in range(patterns)]


def expand(plan: Plan) -> list[RunSpec]:
    """Every run of ``plan``: per declared false-alarm rate the fault-free set, per declared
    mis-isolation probability the fault scenarios x seeds.  In the full plan the product's
    false-alarm row gets all mismatch configurations and more seeds; the other rows share one
    subset of them, so all rows see common noise."""
    specs = []
    grid = mismatch_configs(plan.mismatch_speeds)
    for declared in plan.fa_declared:
        rows = plan.fa_product if declared == plan.product_fa else plan.fa_other
        for seed in rows.shipped_seeds:
            for name in plan.fault_free_scenarios:
                specs.append(RunSpec(FA, declared, name, seed, rows.shipped_duration_s))
        for seed in rows.mismatch_seeds:
            for speed, pattern in grid[::rows.mismatch_stride]:
                specs.append(RunSpec(FA, declared, MISMATCH_BASE, seed, rows.mismatch_duration_s, speed, pattern))
    for declared in plan.mi_declared:
        for seed in plan.mi_seeds:
            for name in plan.mi_scenarios:
                specs.append(RunSpec(MI, declared, name, seed))
    return specs


# ----------------------------------------------------------------------------- one run (worker)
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


_CALIBRATION = None


def _use_calibration(calibration) -> None:
    """Pool initializer: every worker runs the calibration the parent loaded (one snapshot)."""
    global _CALIBRATION
    _CALIBRATION = calibration


def run_one(spec: RunSpec) -> dict:
    """Simulate ``spec`` with the pure core in lockstep and reduce its metrics to a record."""
    global _CALIBRATION
    if _CALIBRATION is None:
        _CALIBRATION = load_calibration()
    tuning = CoreTuning(decision=decision_for(spec, _CALIBRATION.decision_tuning()))
    trace = run_lockstep(build_scenario(spec), PERIOD_S, calibration=_CALIBRATION, tuning=tuning)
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


# ----------------------------------------------------------------------------- aggregation
def thresholds_for(decision, **override) -> dict:
    """``h_detect``, ``h_isolate``, ``h_clear`` [nats] of ``decision`` with ``override`` at 10 ms."""
    th = Thresholds.from_rates(dataclasses.replace(decision, **override), len(hypotheses()), PERIOD_S)
    return {"detect": th.detect, "isolate": th.isolate, "clear": th.clear}


def _rate_row(events: int, hours: float) -> dict:
    lower, upper = garwood(events, hours)
    return {"events": events, "per_hour": events / hours, "ci95_per_hour": [lower, upper]}


def summarize_false_alarms(records: list[dict], declared_rates: tuple[float, ...], product: float,
                           decision) -> list[dict]:
    """One row per declared false-alarm rate over its fault-free records."""
    rows = []
    for declared in declared_rates:
        mine = [r for r in records if r["spec"]["study"] == FA and r["spec"]["declared"] == declared]
        if not mine:
            continue
        hours = sum(r["duration_s"] for r in mine) / 3600.0
        detections = _rate_row(sum(r["episodes"] for r in mine), hours)
        confirmed = _rate_row(sum(r["confirmed"] for r in mine), hours)
        sources = {}
        for source in ("shipped", "mismatch"):
            part = [r for r in mine if r["source"] == source]
            if part:
                sources[source] = {"runs": len(part), "hours": sum(r["duration_s"] for r in part) / 3600.0,
                                   "detections": sum(r["episodes"] for r in part),
                                   "confirmed": sum(r["confirmed"] for r in part)}
        rows.append({
            "declared_per_hour": declared, "product": declared == product, "runs": len(mine), "hours": hours,
            "h_detect": thresholds_for(decision, false_alarms_per_hour=declared)["detect"],
            "detections": detections, "confirmed": confirmed, "by_source": sources,
            "pass": detections["per_hour"] <= declared,
            "confirmed_pass": confirmed["per_hour"] <= declared,
            "demonstrated": detections["ci95_per_hour"][1] <= declared,
            "open_at_end": sum(1 for r in mine if r["open_at_end"]),
            "non_ok_fraction": sum(r["non_ok_time_s"] for r in mine) / (3600.0 * hours),
            "runs_with_detection": [r["label"] for r in mine if r["episodes"]][:KEEP_EVENTS],
        })
    return rows


def summarize_mis_isolation(records: list[dict], declared_values: tuple[float, ...], product: float,
                            decision) -> list[dict]:
    """One row per declared mis-isolation probability over its fault-scenario records."""
    rows = []
    for declared in declared_values:
        mine = [r for r in records if r["spec"]["study"] == MI and r["spec"]["declared"] == declared]
        injections = [(r, i) for r in mine for i in r["injections"]]
        if not injections:
            continue
        wrong = sum(1 for _, i in injections if i["wrong_confirmations"] > 0)
        lower, upper = clopper_pearson(wrong, len(injections))
        per_scenario = {}
        for r, i in injections:
            entry = per_scenario.setdefault(r["spec"]["scenario"], {"injections": 0, "mis_isolated": 0, "isolated": 0})
            entry["injections"] += 1
            entry["mis_isolated"] += int(i["wrong_confirmations"] > 0)
            entry["isolated"] += int(bool(i["isolated"]))
        fraction = wrong / len(injections)
        rows.append({
            "declared": declared, "product": declared == product, "runs": len(mine),
            "hours": sum(r["duration_s"] for r in mine) / 3600.0,
            "h_isolate": thresholds_for(decision, mis_isolation_probability=declared)["isolate"],
            "injections": len(injections), "mis_isolated": wrong, "fraction": fraction, "ci95": [lower, upper],
            "pass": fraction <= declared, "demonstrated": upper <= declared,
            "runs_with_wrong": sum(1 for r in mine if any(i["wrong_confirmations"] > 0 for i in r["injections"])),
            "isolated_fraction": sum(1 for _, i in injections if i["isolated"]) / len(injections),
            "wrong_confirmations_total": sum(r["wrong_total"] for r in mine),
            "wrong_outside_windows": sum(r["wrong_outside_windows"] for r in mine),
            "runs_with_mis_isolation": [r["label"] for r in mine
                                        if any(i["wrong_confirmations"] > 0 for i in r["injections"])][:KEEP_EVENTS],
            "per_scenario": per_scenario,
        })
    return rows


# ----------------------------------------------------------------------------- tables and report
def _g(value: float) -> str:
    return f"{value:.3g}"


def _ci(pair: list[float]) -> str:
    return f"[{_g(pair[0])}, {_g(pair[1])}]"


def _verdict(row: dict) -> str:
    """PASS / FAIL on the point estimate; *demonstrated*: upper bound <= declared; *significant*:
    a FAIL whose lower bound is above the declared value too."""
    declared, lower = ((row["declared_per_hour"], row["detections"]["ci95_per_hour"][0]) if "detections" in row
                       else (row["declared"], row["ci95"][0]))
    if row["pass"]:
        return "PASS (demonstrated)" if row["demonstrated"] else "PASS"
    return "FAIL (significant)" if lower > declared else "FAIL"


def false_alarm_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["declared /h", "h_detect", "runs", "sim h", "detections", "achieved /h", "95 % CI /h",
            "confirmed", "confirmed /h", "95 % CI /h", "verdict"]
    body = [[_g(r["declared_per_hour"]) + (" (product)" if r["product"] else ""), f"{r['h_detect']:.2f}",
             str(r["runs"]), f"{r['hours']:.2f}", str(r["detections"]["events"]), _g(r["detections"]["per_hour"]),
             _ci(r["detections"]["ci95_per_hour"]), str(r["confirmed"]["events"]), _g(r["confirmed"]["per_hour"]),
             _ci(r["confirmed"]["ci95_per_hour"]), _verdict(r)] for r in rows]
    return _table(head, body, markdown)


def mis_isolation_table(rows: list[dict], markdown: bool = False) -> str:
    head = ["declared", "h_isolate", "runs", "runs w/ wrong", "sim h", "injections", "mis-isolated", "achieved",
            "95 % CI", "isolated", "verdict"]
    body = [[_g(r["declared"]) + (" (product)" if r["product"] else ""), f"{r['h_isolate']:.2f}", str(r["runs"]),
             str(r["runs_with_wrong"]), f"{r['hours']:.2f}", str(r["injections"]), str(r["mis_isolated"]),
             _g(r["fraction"]), _ci(r["ci95"]),
             f"{r['isolated_fraction']:.0%}", _verdict(r)] for r in rows]
    return _table(head, body, markdown)


def _table(head: list[str], body: list[list[str]], markdown: bool) -> str:
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
        return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in body])
    widths = [max(len(row[i]) for row in [head] + body) for i in range(len(head))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in [head] + body)


def console(document: dict) -> str:
    return "\n".join(["FALSE ALARMS (fault-free driving; detections = non-ok episodes)",
                      false_alarm_table(document["false_alarms"]), "",
                      "MIS-ISOLATION (per injection: a fault that is not active confirmed in [start, end + 1 s))",
                      mis_isolation_table(document["mis_isolation"])])


def markdown(document: dict) -> str:
    plan, machine = document["plan"], document["machine"]
    dirty = document["machine"].get("dirty_paths") or []
    fa_rows, mi_rows = document["false_alarms"], document["mis_isolation"]
    product_fa = next((r for r in fa_rows if r["product"]), None)
    product_mi = next((r for r in mi_rows if r["product"]), None)
    lines = [
        "# Declared against achieved rates (Monte-Carlo)", "",
        "<!-- generated by python -m benchmarks.rates; do not edit by hand -->", "",
        f"Generated by `{document['command']}` ({'quick' if plan['quick'] else 'full'} run, "
        f"{document['runs']} simulations, {document['simulated_hours']:.2f} simulated hours at "
        f"{PERIOD_S * 1000:g} ms, {document['wall_time_s']:.0f} s wall time with {plan['jobs']} jobs) at commit "
        f"`{machine['git_commit'] or 'unknown'}`"
        + (f" with uncommitted changes to {', '.join(f'`{p}`' for p in dirty)}" if dirty else "")
        + f"; {machine['cpu_model']} ({machine['cpu_count']} CPUs), Python {machine['python']}.  "
        "Full run: `.venv/bin/python -m benchmarks.rates --jobs 2`; `--quick` for a few minutes.  "
        "The thresholds come from the declared rates of `ecu/calibration.toml` `[decision]` "
        "(`ecu/fdi/decision.py`, `Thresholds.from_rates`); each row overrides one declared value, "
        f"the other stays the product's (false alarms {_g(document['calibration']['false_alarms_per_hour'])} /h, "
        f"mis-isolation {_g(document['calibration']['mis_isolation_probability'])}).  Rows marked "
        "**(product)** are the shipped calibration; the others exist to put the thresholds where "
        "their achieved rate can be measured.", "",
        "A row **PASS**es when the achieved point estimate is at most the declared value; it is "
        "*demonstrated* only when the upper end of the exact 95 % interval is too, and a FAIL is "
        "*significant* when even the lower end is above the declared value.  Nothing here "
        "tunes a threshold: a violation is reported as measured.", "",
        _summary(fa_rows, mi_rows), "",
        "## False alarms per hour of fault-free driving", "",
        false_alarm_table(fa_rows, markdown=True), "",
        "*Detections* are every maximal span in which some fault state is not `ok` "
        "(`non_ok_episodes` of `ecu/metrics.py`; one per episode however long) — the event the "
        "declared `false_alarms_per_hour` bounds; *confirmed* are transitions into `confirmed` "
        "(`false_alarms`).  The interval is the exact Poisson (Garwood) one over the simulated "
        "hours; with no event in T hours its upper end is 3.689 / T.", "",
        f"Fault-free driving: the shipped {', '.join(f'`{s}`' for s in plan['fault_free_scenarios'])}, and the "
        f"plant's model mismatch: `{MISMATCH_BASE}` at {', '.join(_g(v) for v in plan['mismatch_speeds'])} m/s "
        "with the 16 sign patterns of ±5 % on mass, yaw inertia and front and rear cornering stiffness "
        "(`plant.scenario.sign_patterns(0.05)`; 48 configurations, speed-major).  Product row: "
        f"{_rows_text(plan['fa_product'])}; other rows: {_rows_text(plan['fa_other'])}.  The rows share "
        "seeds, so they see the same noise.", "",
        "An episode still open at the end of a run is counted once (*open*: runs ending inside one); a longer "
        "run could have cleared and detected again, so a row with open episodes undercounts.  *non-ok* is the "
        "fraction of the simulated time some fault state was not `ok`.", "",
        _open_table(fa_rows), "",
    ]
    if product_fa:
        lines += [_product_fa_note(product_fa), ""]
    lines += _source_split(fa_rows)
    lines += [
        "## Mis-isolation probability per injection", "",
        mis_isolation_table(mi_rows, markdown=True), "",
        "Per injected fault, a mis-isolation is a confirmation of a fault that is not active (outside "
        "[start, end + 1 s) of all of its injections) at a time inside [start, end + 1 s) of this "
        "injection (`faults[i].wrong_confirmations > 0` of `ecu/metrics.py`); the achieved value is the "
        "fraction of injections with one, with the exact (Clopper–Pearson) 95 % interval.  *isolated* is the "
        "fraction of injections whose own fault was confirmed before its end (context, not a rate).", "",
        f"Scenarios: {', '.join(f'`{s}`' for s in plan['mi_scenarios'])}, seeds {_seeds(plan['mi_seeds'])}, "
        "at their shipped durations.  A scenario with several injections counts each (`caf-piecewise` and "
        "`paper-fig9-11` have two, `intermittent-yaw-rate` three); where two injections overlap (`paper-fig9-11`) "
        "one wrong confirmation mis-isolates both, so *runs w/ wrong* (runs with at least one) is shown too.", "",
    ]
    if product_mi:
        lines += [_product_mi_note(product_mi), ""]
    lines += _per_scenario(mi_rows)
    lines += _wrong_events(document.get("records", []))
    lines += ["## Seeds and reproduction", "",
              "Every number above comes from `benchmarks/rates.json` of the same run (the per-run records, the "
              "seeds and the plan are there); the run is deterministic for a commit and calibration, whatever "
              "`--jobs`.", ""]
    return "\n".join(lines)


def _seeds(seeds: list[int]) -> str:
    seeds = list(seeds)
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}–{seeds[-1]}"
    return ", ".join(str(s) for s in seeds)



def _summary(fa_rows: list[dict], mi_rows: list[dict]) -> str:
    """One generated paragraph: the product rows and every violated declared value."""
    def name(row):
        return (f"false alarms {_g(row['declared_per_hour'])} /h" if "detections" in row
                else f"mis-isolation {_g(row['declared'])}")

    def achieved(row):
        return (f"{_g(row['detections']['per_hour'])} /h" if "detections" in row else _g(row["fraction"]))

    def upper(row):
        return (f"{_g(row['detections']['ci95_per_hour'][1])} /h" if "detections" in row else _g(row["ci95"][1]))
    rows = fa_rows + mi_rows
    parts = ["**Summary.** Product rows: " + "; ".join(
        f"{name(r)}: achieved {achieved(r)} (95 % upper bound {upper(r)}), {_verdict(r)}"
        for r in rows if r["product"]) + "."]
    failed = [r for r in rows if not r["pass"]]
    if failed:
        parts.append("Violated (point estimate above the declared value): " + "; ".join(
            f"{name(r)}: achieved {achieved(r)}{' (significant)' if _verdict(r).endswith('(significant)') else ''}"
            for r in failed) + ".")
    else:
        parts.append("No declared value is violated.")
    return "  ".join(parts)


def _rows_text(rows: dict) -> str:
    shipped = "" if rows["shipped_duration_s"] is None else f" cut to {_g(rows['shipped_duration_s'])} s"
    configs = "all 48 configurations" if rows["mismatch_stride"] == 1 else \
        f"one configuration in {rows['mismatch_stride']} ({math.ceil(48 / rows['mismatch_stride'])})"
    return (f"shipped scenarios{shipped} with seeds {_seeds(rows['shipped_seeds'])}, {configs} of the mismatch "
            f"grid for {_g(rows['mismatch_duration_s'])} s with seeds {_seeds(rows['mismatch_seeds'])}")


def _open_table(rows: list[dict]) -> str:
    lines = ["| declared /h | runs | open at end | non-ok time |", "| --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {_g(r['declared_per_hour'])}{' (product)' if r['product'] else ''} | {r['runs']} | "
                     f"{r['open_at_end']} | {r['non_ok_fraction']:.2%} |")
    return "\n".join(lines)


def _product_fa_note(row: dict) -> str:
    det = row["detections"]
    text = (f"**Product row** ({_g(row['declared_per_hour'])} /h, h_detect = {row['h_detect']:.2f}): "
            f"{det['events']} detection(s) in {row['hours']:.2f} simulated hours, achieved "
            f"{_g(det['per_hour'])} /h, 95 % upper bound {_g(det['ci95_per_hour'][1])} /h.  ")
    if row["demonstrated"]:
        return text + "The declared rate is demonstrated."
    hours = -math.log((1.0 - CONFIDENCE) / 2.0) / row["declared_per_hour"]
    return text + (f"A zero-event run only demonstrates the declared rate at 95 % after "
                   f"{hours:.1f} fault-free hours ({_g(hours / max(row['hours'], 1e-9))} times those simulated here); the "
                   "higher declared rates check the derivation where it is measurable.")


def _product_mi_note(row: dict) -> str:
    text = (f"**Product row** ({_g(row['declared'])}, h_isolate = {row['h_isolate']:.2f}): "
            f"{row['mis_isolated']} of {row['injections']} injections mis-isolated, 95 % interval {_ci(row['ci95'])}.  ")
    if row["demonstrated"]:
        return text + "The declared probability is demonstrated."
    needed = math.ceil(math.log((1.0 - CONFIDENCE) / 2.0) / math.log(1.0 - row["declared"]))
    return text + (f"Zero mis-isolations in {needed} injections would be needed to demonstrate it at 95 %; the "
                   "larger declared values check the derivation where it is measurable.")


def _source_split(rows: list[dict]) -> list[str]:
    lines = ["Split by source (detections / confirmed in simulated hours):", "",
             "| declared /h | shipped scenarios | model-mismatch grid |", "| --- | --- | --- |"]
    for r in rows:
        cells = []
        for source in ("shipped", "mismatch"):
            s = r["by_source"].get(source)
            cells.append("–" if s is None else f"{s['detections']} / {s['confirmed']} in {s['hours']:.2f} h "
                                               f"({s['runs']} runs)")
        lines.append(f"| {_g(r['declared_per_hour'])}{' (product)' if r['product'] else ''} | {cells[0]} | {cells[1]} |")
    return lines + [""]


def _wrong_events(records: list[dict]) -> list[str]:
    """Every run of the mis-isolation study with a wrong confirmation: which fault, how long after the onset."""
    lines = []
    for r in records:
        if r["spec"]["study"] != MI or not r["wrong_total"]:
            continue
        def onset(t: float, r: dict = r) -> float:     # the latest injection start at or before t
            return max((i["start"] for i in r["injections"] if i["start"] <= t),
                       default=min(i["start"] for i in r["injections"]))
        events = ", ".join(f"`{e['target']}` at {e['time']:.2f} s (onset + {e['time'] - onset(e['time']):.2f} s)"
                           for e in r["wrong_events"])
        more = f" and {r['wrong_total'] - len(r['wrong_events'])} more" if r["wrong_total"] > len(r["wrong_events"]) else ""
        lines.append(f"| {_g(r['spec']['declared'])} | `{r['label']}` | {events}{more} |")
    if not lines:
        return ["No run of the mis-isolation study confirmed a wrong fault.", ""]
    return ["Wrong confirmations seen (declared value, run, the fault confirmed while not active):", "",
            "| declared | run | wrong confirmations |", "| --- | --- | --- |", *lines, ""]


def _per_scenario(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    names = list(rows[0]["per_scenario"])
    lines = ["Mis-isolated / injections per scenario:", "",
             "| scenario | " + " | ".join(_g(r["declared"]) + (" (product)" if r["product"] else "") for r in rows) + " |",
             "|" + "|".join(" --- " for _ in range(len(rows) + 1)) + "|"]
    for name in names:
        cells = []
        for r in rows:
            e = r["per_scenario"].get(name)
            cells.append("–" if e is None else f"{e['mis_isolated']}/{e['injections']}")
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return lines + [""]


# ----------------------------------------------------------------------------- driver
def dirty_paths() -> list[str]:
    """Tracked files with uncommitted changes under the code paths (they are what ran)."""
    try:
        done = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE_PATHS],
                              cwd=ROOT, capture_output=True, text=True, check=False)
    except OSError:
        return []
    return sorted(line[3:] for line in done.stdout.splitlines() if line.strip()) if done.returncode == 0 else []


def dirty_diff_sha256() -> str | None:
    """SHA-256 of ``git diff HEAD`` over the code paths (None when clean or without git)."""
    try:
        done = subprocess.run(["git", "diff", "HEAD", "--", *CODE_PATHS], cwd=ROOT, capture_output=True, check=False)
    except OSError:
        return None
    return hashlib.sha256(done.stdout).hexdigest() if done.returncode == 0 and done.stdout else None


def run_all(specs: list[RunSpec], jobs: int, calibration, progress=None) -> list[dict]:
    """Run ``specs`` in a pool of ``jobs`` processes (longest first); records in ``specs`` order."""
    order = sorted(range(len(specs)), key=lambda i: -_cost(specs[i]))
    records: list[dict | None] = [None] * len(specs)
    with concurrent.futures.ProcessPoolExecutor(max_workers=jobs, initializer=_use_calibration,
                                                initargs=(calibration,)) as pool:
        futures = {pool.submit(run_one, specs[i]): i for i in order}
        for done, future in enumerate(concurrent.futures.as_completed(futures), 1):
            records[futures[future]] = future.result()
            if progress is not None:
                progress(done, len(specs), specs[futures[future]])
    return records


def _cost(spec: RunSpec) -> float:
    return spec.duration_s if spec.duration_s is not None else 20.0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineArgumentParser(prog=PROG,
                                   description="Monte-Carlo benchmark: achieved against declared false-alarm and "
                                               "mis-isolation rates.")
    parser.add_argument("--quick", action="store_true", help="a few minutes: short runs, one seed, a subset")
    parser.add_argument("--jobs", type=positive_int, default=2, metavar="N", help="worker processes (default 2)")
    parser.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "rates.json", metavar="PATH",
                        help="JSON output (default benchmarks/rates.json)")
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "rates.md", metavar="PATH",
                        help="markdown report (default docs/rates.md)")
    parser.add_argument("--render-only", action="store_true",
                        help="run nothing: rewrite --doc and print the tables from an existing --json")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    if args.render_only:
        try:
            document = json.loads(args.json.read_text(encoding="utf-8"))
        except (OSError, ValueError) as error:
            raise ConfigError(f"--json = {str(args.json)!r}: cannot read: {error}", "<flag --json>") from None
        args.doc.parent.mkdir(parents=True, exist_ok=True)
        args.doc.write_text(markdown(document), encoding="utf-8")
        print(console(document))
        return 0
    started = time.perf_counter()
    # the commit that runs (before others move HEAD) and what of the code is not committed
    machine = dict(machine_info(), dirty_paths=dirty_paths(), dirty_diff_sha256=dirty_diff_sha256())
    calibration = load_calibration()
    decision = calibration.decision_tuning()
    plan = make_plan(args.quick, decision.false_alarms_per_hour, decision.mis_isolation_probability)
    specs = expand(plan)
    total_s = sum(build_scenario(s).duration_s for s in specs)
    print(f"benchmarks.rates: {len(specs)} runs, {total_s / 3600:.2f} simulated hours, {args.jobs} jobs",
          file=sys.stderr, flush=True)

    def progress(done: int, total: int, spec: RunSpec) -> None:
        if done == total or done % max(1, total // 20) == 0:
            print(f"benchmarks.rates: {done}/{total} ({time.perf_counter() - started:.0f} s, last {spec.label})",
                  file=sys.stderr, flush=True)

    records = run_all(specs, args.jobs, calibration, progress)
    document = {
        "command": shlex.join(["python", "-m", "benchmarks.rates", *argv]),
        "machine": machine,
        "wall_time_s": round(time.perf_counter() - started, 1),
        "period_s": PERIOD_S, "confidence": CONFIDENCE,
        "calibration": {"false_alarms_per_hour": decision.false_alarms_per_hour,
                        "mis_isolation_probability": decision.mis_isolation_probability,
                        "thresholds": thresholds_for(decision)},
        "plan": dict(dataclasses.asdict(plan), jobs=args.jobs),
        "runs": len(records), "simulated_hours": sum(r["duration_s"] for r in records) / 3600.0,
        "false_alarms": summarize_false_alarms(records, plan.fa_declared, plan.product_fa, decision),
        "mis_isolation": summarize_mis_isolation(records, plan.mi_declared, plan.product_mi, decision),
        "records": records,
    }
    write_json(document, args.json)
    args.doc.parent.mkdir(parents=True, exist_ok=True)
    args.doc.write_text(markdown(document), encoding="utf-8")
    print(console(document))
    print(f"\nwall time {document['wall_time_s']:.1f} s -> {args.json}, {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
