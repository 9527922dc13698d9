"""The diagnosis runs on the calibrated speed grid only, pinned against the plant's truth.

Outside the grid (3..30 m/s as shipped) the models were extrapolated: a fault-free random drive
confirmed faults at 1 m/s (12 times in 30 s), 2.5 m/s and 40 m/s.  The core now suspends there
(``ObserverStatus.SPEED_OUT_OF_RANGE``: filters paused, last decisions held, no virtual sensor)
and resumes once the speed is back one grid step inside (hysteresis), re-anchored: decisions
carry over.
"""

from __future__ import annotations

import copy
import dataclasses

import pytest

from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore, EcuInputs, ObserverStatus
from ecu.fdi.monitor import FaultState
from ecu.fdi.virtual import Qualifier
from plant.scenario import load_scenario, scenario_with
from plant.simulator import PlantSimulator

PERIOD = 0.01
SUSPENDED = ObserverStatus.SPEED_OUT_OF_RANGE
RUNNING = (ObserverStatus.SLIDING, ObserverStatus.REACHING)


@pytest.fixture(scope="module")
def template():
    return EcuCore(load_calibration().with_period(PERIOD))


def drive(template, scenario):
    """Run ``scenario`` through a copy of ``template``; per period (t, speed, outputs, truth)."""
    core = copy.deepcopy(template)
    plant = PlantSimulator(scenario)
    rows = []
    for k in range(int(round(scenario.duration_s / PERIOD))):
        t = k * PERIOD
        sample = plant.step_to(t)
        out = core.step(EcuInputs(
            sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
            sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
            sample.torque_command_n_m, sample.speed_m_per_s, valid=sample.sideslip_valid))
        rows.append((t, sample.speed_m_per_s, out, sample.yaw_rate_sensor_fault_rad_per_s))
    return rows


def confirmed(out) -> set[str]:
    return {name for name, state in out.states.items() if state is FaultState.CONFIRMED}


@pytest.mark.parametrize("speed", [1.0, 2.5, 31.0, 40.0])
def test_no_false_alarm_outside_the_grid_the_diagnosis_is_suspended(template, speed):
    scenario = scenario_with(load_scenario("random-steer-no-fault"), speed=speed, duration=20.0)
    rows = drive(template, scenario)
    assert all(out.observer_status is SUSPENDED for _, _, out, _ in rows)
    assert all(not confirmed(out) and not out.detected for _, _, out, _ in rows)
    assert all(out.virtual.yaw_rate_qualifier is Qualifier.NOT_AVAILABLE for _, _, out, _ in rows)


@pytest.mark.parametrize("speed", [3.0, 30.0])
def test_the_grid_edges_are_diagnosed(template, speed):
    scenario = scenario_with(load_scenario("random-steer-no-fault"), speed=speed, duration=20.0)
    rows = drive(template, scenario)
    assert all(out.observer_status in RUNNING for t, _, out, _ in rows if t >= 1.0)
    assert all(not confirmed(out) for _, _, out, _ in rows)


STOP = {"times": [0.0, 5.0, 6.0, 7.0, 8.0], "values": [7.0, 7.0, 1.5, 1.5, 7.0]}   # 5.73..7.37 s out


def test_a_fault_stays_confirmed_through_a_stop(template):
    # yaw-rate sensor bias 4..10 s at 7 m/s; the car slows to 1.5 m/s over 5..6 s, stays, and
    # is back at 7 m/s at 8 s: the confirmation is held while suspended and carries over the
    # resumption (no clear and re-detect of a fault that never went away), then clears after 10 s
    scenario = scenario_with(load_scenario("yaw-rate-step"), speed=STOP)
    rows = drive(template, scenario)
    low = [out for _, v, out, _ in rows if v < 3.0]
    assert low and all(out.observer_status is SUSPENDED for out in low)
    assert all(confirmed(out) == {"yaw_rate_sensor"} for t, _, out, _ in rows if 4.6 <= t < 10.0)
    assert all(out.observer_status in RUNNING for t, _, out, _ in rows if 7.5 <= t)
    after = [abs(out.magnitudes["yaw_rate_sensor"] - truth) for t, _, out, truth in rows if 8.5 <= t < 10.0]
    assert max(after) < 0.01                                  # the bias 0.03 rad/s, reconstructed
    assert all(not confirmed(out) for t, _, out, _ in rows if t >= 11.0)


def test_a_fault_gone_during_a_stop_is_cleared_after_it(template):
    base = load_scenario("yaw-rate-step")
    fault = dataclasses.replace(base.faults[0], end_s=6.5)   # ends while the car stands
    scenario = scenario_with(dataclasses.replace(base, faults=(fault,)), speed=STOP)
    rows = drive(template, scenario)
    assert all(confirmed(out) == {"yaw_rate_sensor"} for t, _, out, _ in rows if 4.6 <= t < 7.3)
    resumed = min(t for t, v, out, _ in rows if t > 7.0 and out.observer_status in RUNNING)
    cleared = min(t for t, _, out, _ in rows if t > resumed and not confirmed(out))
    assert cleared - resumed <= 0.5, (resumed, cleared)
    assert all(not confirmed(out) and out.states["yaw_rate_sensor"] is FaultState.OK
               for t, _, out, _ in rows if t >= cleared + 0.5)


def test_hysteresis_a_speed_at_the_edge_does_not_restart_every_period(template):
    # 7 m/s, down to 2.9 m/s (out), up to 3.3 m/s (not yet back: re-entry at 3.5), then 4 m/s
    profile = {"times": [0.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
               "values": [7.0, 7.0, 2.9, 2.9, 3.3, 3.3, 4.0]}
    scenario = scenario_with(load_scenario("random-steer-no-fault"), speed=profile, duration=9.0)
    rows = drive(template, scenario)
    for t, v, out, _ in rows:
        if v < 3.0 or (t >= 3.0 and v < 3.5):
            assert out.observer_status is SUSPENDED, (t, v)
        elif t < 2.5 or v >= 3.55:
            assert out.observer_status is not SUSPENDED, (t, v)
    assert not any(confirmed(out) for _, _, out, _ in rows)
