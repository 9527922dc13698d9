"""benchmarks.rates and benchmarks.detection run on the campaign engine (sbwsim.campaignrun.run_tasks):
the same records in this process and on a loopback Dask worker, in the plan's order."""

from __future__ import annotations

import json

import pytest

from benchmarks import detection, rates
from benchmarks.rates import FA, MI, RunSpec
from ecu.calibration import load_calibration
from sbwsim.campaigncluster import campaign_client

#: Short runs of both studies, the mismatch grid among them (seconds in all).
SPECS = [RunSpec(FA, 1e4, "no-fault-60s", 1, 3.0), RunSpec(FA, 1.0, "no-fault-60s", 2, 4.0, 10.0, 5),
         RunSpec(MI, 0.1, "yaw-rate-step", 1)]
#: The smallest detection plan: one period, two scenarios, one seed, one calibration seed.
PLAN = detection.DetectionPlan(("yaw-rate-step", "paper-fig8"), (0.01,), 1, 1, calibration_seeds=1)


@pytest.fixture(scope="module")
def client():
    with campaign_client(1) as client:
        yield client


def _json(value) -> str:
    return json.dumps(value, sort_keys=True)


def test_rates_records_are_the_runs_own_in_spec_order_on_any_backend(client):
    calibration = load_calibration()
    expected = [rates.run_one(spec, calibration) for spec in SPECS]
    seen = []
    here = rates.run_on(SPECS, calibration, None, lambda done, total, spec: seen.append((done, total, spec)))
    assert _json(here) == _json(expected)
    assert [done for done, _, _ in seen] == [1, 2, 3] and {total for _, total, _ in seen} == {3}
    assert [spec for _, _, spec in seen] == [SPECS[2], SPECS[1], SPECS[0]]       # longest first (None: 20 s)
    assert _json(rates.run_on(SPECS, calibration, client)) == _json(expected)


def test_detection_on_a_worker_equals_this_process(client):
    fractions = []
    here = detection.detect_on(PLAN, (), fractions.append, None)
    there = detection.detect_on(PLAN, (), None, client)
    assert fractions == [1 / 3, 2 / 3, 1.0]
    assert set(here["templates"]) == set(there["templates"]) == {0.01}
    for result in (here, there):
        del result["templates"]
    assert _json(there) == _json(here)
    assert [(r["method"], r["source"]) for r in here["records"][:4]] == [
        (method, "yaw-rate-step") for method in detection.METHODS]
    assert len(here["records"]) == 2 * len(detection.METHODS) and here["calibration_seeds"] == [1001]
