"""A yaw-rate controller on the plant, fed by the raw reading or by EcuVirtualSensors.

The reference is the plant's true yaw rate: with the corrected signal the vehicle keeps
tracking as it does without the fault; with the raw reading it tracks the faulty reading.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ecu.fdi.virtual import Qualifier
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.errors import ConfigError
from sbwsim.closedloop import MAX_TORQUE_N_M, run_closed_loop


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario("yaw-rate-step")
    return {"no fault": run_closed_loop(dataclasses.replace(scenario, faults=()), "measured"),
            "measured": run_closed_loop(scenario, "measured"),
            "virtual": run_closed_loop(scenario, "virtual")}


def test_with_the_virtual_sensor_the_vehicle_keeps_tracking(runs):
    (fault,) = runs["virtual"].scenario.faults
    window = (fault.start_s, fault.end_s)
    baseline_rms, _ = runs["no fault"].tracking_error(*window)
    rms, mean = runs["virtual"].tracking_error(*window)
    assert rms <= 1.2 * baseline_rms
    assert abs(mean) <= 0.2 * fault.amplitude


def test_with_the_raw_reading_the_vehicle_follows_the_fault(runs):
    (fault,) = runs["measured"].scenario.faults
    rms, mean = runs["measured"].tracking_error(fault.start_s, fault.end_s)
    assert mean >= 0.8 * fault.amplitude         # the true yaw rate is off by the sensor's bias
    assert rms >= 1.5 * runs["virtual"].tracking_error(fault.start_s, fault.end_s)[0]


def test_before_the_fault_both_loops_are_the_same(runs):
    assert np.array_equal(runs["measured"].torque_n_m[:300], runs["virtual"].torque_n_m[:300])
    assert np.all(np.abs(runs["virtual"].torque_n_m) <= MAX_TORQUE_N_M)


def test_while_not_available_the_last_value_is_held():
    run = run_closed_loop("steering-angle-step", "virtual")
    missing = np.flatnonzero(run.qualifier == Qualifier.NOT_AVAILABLE)
    assert missing.size > 0                          # the yaw rate is suspected with the angle
    for k in missing:
        assert run.feedback_rad_per_s[k] == run.feedback_rad_per_s[k - 1]


def test_an_external_torque_needs_the_python_path():
    with pytest.raises(ConfigError, match="external torque needs compiled=False"):
        PlantSimulator("yaw-rate-step", torque=lambda _t: 0.0)
    with pytest.raises(ValueError, match="feedback"):
        run_closed_loop("yaw-rate-step", "guessed")
