"""EcuVirtualSensors: the corrected yaw rate and steering angle against the plant's truth.

The reference is always the plant (its true state γ, δ and its readings), never a second
computation of ``reading − f̂``: the lockstep runs give the ECU's outputs next to the plant's
truth, the bus run decodes the frames the ECU sent and lines them up with the same truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.fdi.monitor import FaultState
from ecu.fdi.virtual import SENSOR_FAULTS, UNAVAILABLE, Qualifier, corrected_signal
from sbwbus.candumplog import iter_frames
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.e2e import E2EChecker
from sbwsim.buslockstep import BUS_LOG, run_bus_lockstep
from sbwsim.lockstep import run_lockstep
from sbwsim.virtualsensors import virtual_sensor_metrics

#: signal -> (fault, index of the true state / reading)
SIGNALS = {signal: (fault, index) for signal, (fault, index) in SENSOR_FAULTS.items()}
UNSURE = {int(FaultState.SUSPECTED), int(FaultState.NOT_ISOLABLE), int(FaultState.NOT_ESTIMABLE)}
#: 1-sigma yaw-rate noise of the shipped noisy scenarios [rad/s] (their [noise] table)
YAW_RATE_NOISE = 5.2e-3


# ------------------------------------------------------------------------------ the rules


@pytest.mark.parametrize("state, expected", [
    (FaultState.OK, (0.25, Qualifier.MEASURED)),
    (FaultState.CONFIRMED, (0.25 - 0.05, Qualifier.CORRECTED)),
    (FaultState.SUSPECTED, (0.0, Qualifier.NOT_AVAILABLE)),
    (FaultState.NOT_ISOLABLE, (0.0, Qualifier.NOT_AVAILABLE)),
    (FaultState.NOT_ESTIMABLE, (0.0, Qualifier.NOT_AVAILABLE)),
])
def test_qualifier_follows_the_sensor_fault_state(state, expected):
    value, qualifier = corrected_signal(0.25, state, 0.05, candidate=False)
    assert qualifier == expected[1] and value == pytest.approx(expected[0], abs=1e-15)


def test_a_not_isolable_candidate_or_a_non_finite_value_is_not_available():
    assert corrected_signal(0.25, FaultState.OK, 0.0, candidate=True) == (0.0, Qualifier.NOT_AVAILABLE)
    assert corrected_signal(math.nan, FaultState.OK, 0.0, False) == (0.0, Qualifier.NOT_AVAILABLE)
    assert corrected_signal(0.1, FaultState.CONFIRMED, math.inf, False) == (0.0, Qualifier.NOT_AVAILABLE)
    assert UNAVAILABLE.yaw_rate_qualifier == UNAVAILABLE.steering_angle_qualifier == Qualifier.NOT_AVAILABLE
    assert not UNAVAILABLE.sideslip_valid


# ------------------------------------------------------------------ against the plant's truth


@pytest.fixture(scope="module")
def clean_runs():
    return {name: run_lockstep(name, 0.01) for name in
            ("yaw-rate-step-clean", "steering-angle-step-clean", "yaw-rate-ramp-clean")}


def _signal(trace) -> str:
    (fault,) = {f.target for f in trace.scenario.faults}
    return next(signal for signal, (name, _) in SIGNALS.items() if name == fault)


@pytest.mark.parametrize("name", ["yaw-rate-step-clean", "steering-angle-step-clean", "yaw-rate-ramp-clean"])
def test_corrected_signal_is_the_true_one_while_the_fault_is_confirmed(clean_runs, name):
    trace = clean_runs[name]
    signal = _signal(trace)
    fault, index = SIGNALS[signal]
    (injected,) = trace.scenario.faults
    window = (trace.time_s >= injected.start_s) & (trace.time_s < injected.end_s)
    corrected = trace.virtual_qualifiers[signal] == Qualifier.CORRECTED
    # corrected only while the ECU has the fault confirmed, and then most of the window
    assert np.all(trace.states[fault][corrected] == FaultState.CONFIRMED)
    assert np.count_nonzero(window & corrected) >= 0.5 * np.count_nonzero(window)
    true = trace.true_state[:, index]
    error = trace.virtual[signal][window & corrected] - true[window & corrected]
    raw = trace.measured_state[window & corrected, index] - true[window & corrected]
    # the correction removes at least 95 % of the sensor fault's error (rms)
    assert np.sqrt(np.mean(error ** 2)) <= 0.05 * np.sqrt(np.mean(raw ** 2))
    assert np.sqrt(np.mean(raw ** 2)) >= 0.5 * abs(injected.amplitude)     # there was an error
    metrics = virtual_sensor_metrics(trace)[0]
    assert metrics["rmse_corrected"] == pytest.approx(float(np.sqrt(np.mean(error ** 2))))


@pytest.mark.parametrize("name", ["yaw-rate-step-clean", "steering-angle-step-clean", "yaw-rate-ramp-clean"])
def test_measured_is_the_reading_and_not_available_is_zero_while_unsure(clean_runs, name):
    trace = clean_runs[name]
    for signal, (fault, index) in SIGNALS.items():
        qualifier = trace.virtual_qualifiers[signal]
        measured = qualifier == Qualifier.MEASURED
        assert np.array_equal(trace.virtual[signal][measured], trace.measured_state[measured, index])
        assert np.all(trace.states[fault][measured] == FaultState.OK)
        missing = qualifier == Qualifier.NOT_AVAILABLE
        assert np.all(trace.virtual[signal][missing] == 0.0)
        unsure = np.isin(trace.states[fault], list(UNSURE))
        candidate = np.array([fault in c for c in trace.candidates])
        assert np.array_equal(missing, unsure | candidate), (signal, np.flatnonzero(missing != (unsure | candidate)))
    # after the fault has ended and cleared, the reading is the truth again: measured
    signal = _signal(trace)
    assert trace.virtual_qualifiers[signal][-1] == Qualifier.MEASURED


def test_with_sensor_noise_the_corrected_yaw_rate_is_within_the_noise_of_the_truth():
    trace = run_lockstep("yaw-rate-step", 0.01)
    (entry,) = virtual_sensor_metrics(trace)
    assert entry["corrected_fraction"] >= 0.5
    assert entry["rmse_corrected"] <= 1.5 * YAW_RATE_NOISE
    assert entry["rmse_measured"] >= 0.03 * 0.9        # the 0.03 rad/s bias, uncorrected


def test_sideslip_estimate_tracks_the_true_sideslip(clean_runs):
    trace = clean_runs["yaw-rate-step-clean"]
    before = trace.time_s < trace.scenario.faults[0].start_s
    settled = before & (trace.time_s > 1.0)
    error = trace.estimated_state[settled, 0] - trace.true_state[settled, 0]
    scale = np.sqrt(np.mean(trace.true_state[settled, 0] ** 2))
    assert np.sqrt(np.mean(error ** 2)) <= 0.1 * scale


# ---------------------------------------------------------------------------- on the bus


def test_frames_on_the_bus_carry_the_corrected_yaw_rate_of_the_plant(tmp_path):
    """The ECU app's EcuVirtualSensors frames (E2E checked), decoded from the bus log, against
    the plant's true yaw rate of the same period."""
    trace = run_bus_lockstep("yaw-rate-step-clean", 0.01, tmp_path)
    codec = load_database(DEFAULT_DBC_PATH)["EcuVirtualSensors"]
    checker = E2EChecker()
    rows = []
    with open(tmp_path / BUS_LOG, encoding="ascii") as log:
        for frame in iter_frames(log):
            if frame.arbitration_id == codec.frame_id:
                values, counter, crc_ok = codec.decode_protected(frame.data)
                assert checker.check(counter, crc_ok).valid
                rows.append(codec.as_dict(values))
    assert len(rows) == trace.time_s.size            # one frame per period
    qualifier = np.array([row["YawRateQualifier"] for row in rows])
    value = np.array([row["YawRateCorrected"] for row in rows])
    (injected,) = trace.scenario.faults
    window = (trace.time_s >= injected.start_s) & (trace.time_s < injected.end_s)
    corrected = qualifier == Qualifier.CORRECTED
    assert np.count_nonzero(window & corrected) >= 0.5 * np.count_nonzero(window)
    true = trace.true_state[:, 1]
    error = value[window & corrected] - true[window & corrected]
    # the reconstruction error plus the DBC resolution (1e-4 rad/s, half of it from rounding)
    assert np.sqrt(np.mean(error ** 2)) <= 0.05 * abs(injected.amplitude) + 0.5e-4
    outside = ~window & (qualifier == Qualifier.MEASURED) & (trace.time_s > 1.0)
    assert np.max(np.abs(value[outside] - trace.measured_state[outside, 1])) <= 0.5e-4 + 1e-9
    sideslip_valid = np.array([row["SideslipEstValid"] for row in rows]) == 1
    assert np.count_nonzero(sideslip_valid) >= 0.9 * len(rows)


def test_summary_takes_median_and_p90_over_the_runs_and_prints_them():
    from sbwsim.virtualsensors import STATISTICS, format_virtual, summarize_virtual
    records = [{"scenario": "s", "period_s": 0.01, "virtual_sensors": [
        {"target": "yaw_rate_sensor", "signal": "yaw_rate", "unit": "rad/s",
         **dict.fromkeys(STATISTICS, float(value)), "not_available_fraction": None}]}
        for value in (1, 2, 3, 4, 5)] + [{"scenario": "s", "period_s": 0.01}]   # a record without
    (row,) = summarize_virtual(records)
    assert row["injections"] == 5 and row["rmse_corrected_median"] == 3.0
    assert row["rmse_corrected_p90"] == pytest.approx(4.6) and row["not_available_fraction_median"] is None
    line = format_virtual([row]).splitlines()[1]
    assert "3.00e+00" in line and "300.0" in line and line.rstrip().endswith("n/a")
