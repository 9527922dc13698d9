"""Aggregation of :mod:`benchmarks.rates`: one row per declared value, with its exact interval and verdict."""

from __future__ import annotations

import dataclasses

from benchmarks.rateintervals import clopper_pearson, garwood
from benchmarks.ratesplan import FA, KEEP_EVENTS, MI, PERIOD_S
from ecu.fdi.bank import hypotheses
from ecu.fdi.decision import Thresholds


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

