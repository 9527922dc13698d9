"""The DBC contract ``dbc/sbw.dbc``: loads cleanly in two tools, and encodes the physics.

These tests read the real file.  They pin what the plant and the ECU rely on without sharing
code: IDs, DLCs, cycle times, E2E fields and data IDs, units, ranges and resolutions.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import warnings

import cantools
import pytest

from sbwbus.codec import load_database
from sbwbus.crc import crc8_j1850
from sbwbus.dbc import DEFAULT_DBC_PATH, E2E_DATA_ID_ATTRIBUTE, e2e_layout, is_diagnostic

DBC = DEFAULT_DBC_PATH

NODES = {"SAS", "YRS", "INS", "SBW_ECU", "TESTER", "PLANT_SIM"}
ECU_INPUTS = ("SasSteering", "SasTorque", "YrsYawRate", "InsSideslip", "InsSpeed")
ECU_OUTPUTS_PROTECTED = ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors")
SAFETY_RELEVANT = ECU_INPUTS + ECU_OUTPUTS_PROTECTED

#: Reference sensor noise, 1 sigma, in the signal's SI unit.
NOISE = {"Sideslip": 1.75e-3, "YawRate": 5.2e-3, "SteerAngle": 3.5e-4, "SteerRate": 5.2e-3}

#: Physical range each signal must cover: the true value plus the largest sensor fault.
REQUIRED_RANGE = {
    "Sideslip": (-0.3, 0.3),
    "YawRate": (-2.0 - 0.5, 2.0 + 0.5),
    "SteerAngle": (-0.6 - 0.1, 0.6 + 0.1),
    "SteerRate": (-10.0, 10.0),
    "SteerTorqueCmd": (-50.0, 50.0),
    "VehicleSpeed": (0.0, 70.0),
    "YrsFaultEst": (-0.5, 0.5),
    "SasFaultEst": (-0.1, 0.1),
    "DeltaCafEst": (-5000.0, 5000.0),
    "DeltaRsEst": (-600.0, 600.0),
    "TruthYrsFault": (-0.5, 0.5),
    "TruthSasFault": (-0.1, 0.1),
    "TruthDeltaCaf": (-5000.0, 5000.0),
    "TruthDeltaRs": (-600.0, 600.0),
    "YawRateCorrected": (-2.0, 2.0),
    "SteerAngleCorrected": (-0.6, 0.6),
    "SideslipEst": (-0.3, 0.3),
}

UNITS = {
    "SteerAngle": "rad",
    "SteerRate": "rad/s",
    "SteerTorqueCmd": "N m",
    "YawRate": "rad/s",
    "Sideslip": "rad",
    "VehicleSpeed": "m/s",
    "YrsFaultEst": "rad/s",
    "SasFaultEst": "rad",
    "DeltaCafEst": "N/rad",
    "DeltaRsEst": "N m s/rad",
    "WorstExecTime": "s",
    "TruthYrsFault": "rad/s",
    "TruthSasFault": "rad",
    "TruthDeltaCaf": "N/rad",
    "TruthDeltaRs": "N m s/rad",
    "YawRateCorrected": "rad/s",
    "SteerAngleCorrected": "rad",
    "SideslipEst": "rad",
}

FAULT_STATES = {0: "ok", 1: "suspected", 2: "confirmed", 3: "not_isolable", 4: "not_estimable"}
OBSERVER_STATES = {0: "init", 1: "sliding", 2: "holding_input_invalid", 3: "reaching",
                   4: "holding_speed_out_of_range"}


@pytest.fixture(scope="module")
def cdb():
    return cantools.database.load_file(DBC, strict=True)


@pytest.fixture(scope="module")
def db():
    return load_database(DBC)


def all_signals(cdb):
    """Every signal of the signal-coded messages (not the diagnostic messages' raw ISO-TP frames)."""
    return [(message, signal) for message in cdb.messages if not is_diagnostic(message)
            for signal in message.signals]


# ------------------------------------------------------------------------------ the tools


def test_cantools_strict_loads_without_warnings(caplog):
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.INFO):
        warnings.simplefilter("always")
        database = cantools.database.load_file(DBC, strict=True)
    assert database.messages
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []


def test_canmatrix_loads_without_warnings_and_agrees_with_cantools(caplog, cdb):
    canmatrix_formats = pytest.importorskip("canmatrix.formats")
    with warnings.catch_warnings(record=True) as caught, caplog.at_level(logging.INFO):
        warnings.simplefilter("always")
        matrices = canmatrix_formats.loadp(str(DBC))
    assert [str(w.message) for w in caught] == []
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    (matrix,) = matrices.values()
    assert matrix.load_errors == []
    assert {ecu.name for ecu in matrix.ecus} == NODES
    frames = {frame.arbitration_id.id: frame for frame in matrix.frames}
    assert set(frames) == {m.frame_id for m in cdb.messages}
    for message in cdb.messages:
        frame = frames[message.frame_id]
        assert frame.name == message.name
        assert frame.size == message.length
        assert not frame.arbitration_id.extended
        assert frame.cycle_time == (message.cycle_time or 0)     # canmatrix: 0 for none
        signals = {s.name: s for s in frame.signals}
        assert set(signals) == {s.name for s in message.signals}
        if is_diagnostic(message):                  # raw ISO-TP frames: no physical range
            continue
        for signal in message.signals:
            other = signals[signal.name]
            assert (other.start_bit, other.size) == (signal.start, signal.length)
            assert other.is_little_endian and other.is_signed == signal.is_signed
            assert float(other.factor) == pytest.approx(signal.scale, rel=1e-12)
            assert float(other.offset) == pytest.approx(signal.offset, abs=1e-12)
            assert float(other.min) == pytest.approx(signal.minimum, rel=1e-12)
            assert float(other.max) == pytest.approx(signal.maximum, rel=1e-12)
            assert other.unit == (signal.unit or "")


def test_cantools_dump_is_sane():
    result = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC)],
        capture_output=True, text=True, check=False, timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    for name in SAFETY_RELEVANT + ("EcuHealth", "EcuRxErrors", "PlantTruth"):
        assert f"Name:           {name}" in result.stdout
    assert result.stdout.count("Cycle time:     10 ms") == 12
    assert "Length:         8 bytes" in result.stdout


def test_our_loader_accepts_the_contract(db):
    assert len(db) == 12


# ------------------------------------------------------------------------ frames and nodes


def test_nodes(cdb):
    assert {node.name for node in cdb.nodes} == NODES
    for message in cdb.messages:
        assert set(message.senders) <= NODES and message.receivers <= NODES


def test_classic_can_standard_ids_dlc_8(cdb):
    for message in cdb.messages:
        assert not message.is_extended_frame and message.frame_id <= 0x7FF, message.name
        assert not message.is_fd and message.length == 8, message.name
    assert len({m.frame_id for m in cdb.messages}) == len(cdb.messages)


def test_every_periodic_message_has_10_ms_cycle_time(cdb):
    for message in (m for m in cdb.messages if not is_diagnostic(m)):
        assert message.dbc.attributes["GenMsgCycleTime"].value == 10, message.name
        assert message.cycle_time == 10


def test_routing(cdb):
    for name in ECU_INPUTS:
        assert "SBW_ECU" in cdb.get_message_by_name(name).receivers, name
    for message in cdb.messages:
        if "SBW_ECU" in message.senders:
            assert message.receivers == {"TESTER"}, message.name
    truth = cdb.get_message_by_name("PlantTruth")
    assert truth.senders == ["PLANT_SIM"]
    assert "SBW_ECU" not in truth.receivers  # the ECU never sees the truth


def test_input_ids_have_priority_over_outputs(cdb):
    inputs = [cdb.get_message_by_name(name).frame_id for name in ECU_INPUTS]
    outputs = [m.frame_id for m in cdb.messages if "SBW_ECU" in m.senders]
    assert max(inputs) < min(outputs) < cdb.get_message_by_name("PlantTruth").frame_id


def test_bus_load_at_500_kbit_s(cdb):
    worst_bits = 135  # 8-byte standard frame with worst-case stuffing, plus interframe space
    load = sum(worst_bits * 1000.0 / m.cycle_time for m in cdb.messages if not is_diagnostic(m)) / 500_000
    assert load < 0.35


# ------------------------------------------------------------------------------------- E2E


def test_safety_relevant_messages_are_protected(cdb, db):
    for name in SAFETY_RELEVANT:
        message = cdb.get_message_by_name(name)
        layout = e2e_layout(cdb, message, str(DBC))
        assert layout is not None, name
        crc = message.get_signal_by_name(layout.crc_signal)
        counter = message.get_signal_by_name(layout.counter_signal)
        assert (crc.start, crc.length, crc.is_signed) == (0, 8, False)
        assert (counter.start, counter.length, counter.is_signed) == (8, 4, False)
        assert (counter.minimum, counter.maximum) == (0, 14)
        assert db[name].protected


def test_non_safety_messages_are_not_protected(db):
    assert {c.name for c in db if not c.protected} == {"EcuHealth", "EcuRxErrors", "PlantTruth"}


def test_data_ids_are_unique_16_bit_and_declared(cdb):
    definition = cdb.dbc.attribute_definitions[E2E_DATA_ID_ATTRIBUTE]
    assert definition.kind == "BO_" and definition.type_name == "INT"
    ids = [m.dbc.attributes[E2E_DATA_ID_ATTRIBUTE].value for m in cdb.messages
           if E2E_DATA_ID_ATTRIBUTE in m.dbc.attributes]
    assert len(ids) == len(SAFETY_RELEVANT)
    assert len(set(ids)) == len(ids)
    assert all(0 <= i <= 0xFFFF for i in ids)


def test_golden_frames_freeze_layout_and_data_ids(db, cdb):
    # If one of these changes, a plant and an ECU built from different DBCs no longer agree.
    golden = {
        "SasSteering": ((0.1, -0.5), 3, "f703a00f18fc0000"),
        "SasTorque": ((12.5,), 0, "17006a1800000000"),
        "YrsYawRate": ((-0.25,), 14, "fe0e3cf600000000"),
        "InsSideslip": ((0.02, 1), 7, "1e07e80301000000"),
        "InsSpeed": ((25.0,), 1, "5d01d43000000000"),
        "EcuFaultStatus": ((1, 2, 0, 0, 3) + (0,) * 15 + (5,), 4, "4414023000005000"),
        "EcuSensorFault": ((0.2, -0.03), 9, "3b09a00f48f40000"),
        "EcuParamFault": ((-4000, 150.0), 13, "200de0b14c1d0000"),
        "EcuVirtualSensors": ((1, 2, -0.25, 0.1, 0.02, 1), 5, "65953cf6a00ff481"),
    }
    assert set(golden) == set(SAFETY_RELEVANT)
    for name, (values, counter, expected) in golden.items():
        codec = db[name]
        data = codec.encode_protected(values, counter)
        assert data.hex() == expected, name
        # the CRC, recomputed the slow way from the data ID in the DBC
        data_id = cdb.get_message_by_name(name).dbc.attributes[E2E_DATA_ID_ATTRIBUTE].value
        assert data[0] == crc8_j1850(bytes([data_id & 0xFF, data_id >> 8]) + data[1:]), name
        decoded = cdb.decode_message(name, data, decode_choices=False)
        assert decoded[codec.e2e.counter_signal] == counter
        for signal_name, value in zip(codec.names, values, strict=True):
            assert decoded[signal_name] == pytest.approx(value, abs=1e-9), (name, signal_name)


# ---------------------------------------------------------------------- units and physics


def test_every_signal_has_unit_range_factor_offset(cdb):
    for _message, signal in all_signals(cdb):
        assert signal.minimum is not None and signal.maximum is not None, signal.name
        assert signal.minimum < signal.maximum, signal.name
        assert signal.scale != 0 and signal.offset is not None, signal.name
        assert signal.byte_order == "little_endian", signal.name
        unit = signal.unit or ""
        assert unit == UNITS.get(signal.name, ""), signal.name
        if unit == "":
            # dimensionless: states, flags, counters, E2E fields are plain integers
            assert signal.scale == 1 and signal.offset == 0, signal.name


@pytest.mark.parametrize("name", sorted(NOISE))
def test_quantisation_well_below_sensor_noise(cdb, name):
    (signal,) = [s for _, s in all_signals(cdb) if s.name == name]
    assert signal.scale <= NOISE[name] / 10


@pytest.mark.parametrize("name", sorted(REQUIRED_RANGE))
def test_ranges_cover_the_physics(cdb, name):
    (signal,) = [s for _, s in all_signals(cdb) if s.name == name]
    low, high = REQUIRED_RANGE[name]
    assert signal.minimum <= low and signal.maximum >= high


def test_fault_estimates_and_truth_share_scaling(cdb):
    estimate = cdb.get_message_by_name("EcuSensorFault").signals + \
        cdb.get_message_by_name("EcuParamFault").signals
    truth = {s.name: s for s in cdb.get_message_by_name("PlantTruth").signals}
    pairs = {"YrsFaultEst": "TruthYrsFault", "SasFaultEst": "TruthSasFault",
             "DeltaCafEst": "TruthDeltaCaf", "DeltaRsEst": "TruthDeltaRs"}
    for signal in estimate:
        if signal.name in pairs:
            other = truth[pairs[signal.name]]
            assert (signal.scale, signal.minimum, signal.maximum, signal.unit) == \
                (other.scale, other.minimum, other.maximum, other.unit)


def test_corrected_signals_share_the_scaling_of_the_readings(cdb):
    """The virtual sensors replace the readings: same resolution, range and unit."""
    virtual = {s.name: s for s in cdb.get_message_by_name("EcuVirtualSensors").signals}
    readings = {s.name: s for name in ("YrsYawRate", "SasSteering") for s in cdb.get_message_by_name(name).signals}
    for corrected, reading in (("YawRateCorrected", "YawRate"), ("SteerAngleCorrected", "SteerAngle")):
        a, b = virtual[corrected], readings[reading]
        assert (a.scale, a.minimum, a.maximum, a.unit, a.length) == (b.scale, b.minimum, b.maximum, b.unit, b.length)
    sideslip = cdb.get_message_by_name("InsSideslip").get_signal_by_name("Sideslip")
    assert (virtual["SideslipEst"].minimum, virtual["SideslipEst"].maximum) == (sideslip.minimum, sideslip.maximum)
    assert virtual["SideslipEst"].scale <= NOISE["Sideslip"] / 10
    for name in ("YawRateQualifier", "SteerAngleQualifier"):
        assert virtual[name].choices == {0: "measured", 1: "corrected", 2: "not_available"}


def test_worst_exec_time_has_microsecond_resolution(cdb):
    signal = cdb.get_message_by_name("EcuHealth").get_signal_by_name("WorstExecTime")
    assert signal.scale == pytest.approx(1e-6) and signal.unit == "s"
    assert signal.maximum >= 0.05  # well past the 10 ms period


def test_health_counters_are_saturating_16_bit(cdb):
    names = {"LoopOverruns", "RxErrorFrames", "RxTimeouts", "RxBadDlc", "RxBadCrc",
             "RxCounterErrors", "RxUnknownIds"}
    found = {s.name: s for m in ("EcuHealth", "EcuRxErrors")
             for s in cdb.get_message_by_name(m).signals}
    assert names <= set(found)
    for name in names:
        signal = found[name]
        assert (signal.length, signal.is_signed, signal.minimum, signal.maximum) == \
            (16, False, 0, 65535)


# ------------------------------------------------------------------------- ECU status frame


def test_fault_states_and_observer_status_value_tables(cdb):
    status = cdb.get_message_by_name("EcuFaultStatus")
    for fault in ("Yrs", "Sas", "Caf", "Rs"):
        signal = status.get_signal_by_name(f"FaultState{fault}")
        assert {int(k): str(v) for k, v in signal.choices.items()} == FAULT_STATES
        assert (signal.minimum, signal.maximum) == (0, 4)
    observer = status.get_signal_by_name("ObserverStatus")
    assert {int(k): str(v) for k, v in observer.choices.items()} == OBSERVER_STATES
    mask = status.get_signal_by_name("NotIsolableMask")
    assert (mask.length, mask.minimum, mask.maximum) == (4, 0, 15)


def test_communication_fault_flags_per_input(cdb):
    status = cdb.get_message_by_name("EcuFaultStatus")
    for name in ECU_INPUTS:
        for kind in ("Timeout", "CrcError", "CounterError"):
            signal = status.get_signal_by_name(f"{name}{kind}")
            assert (signal.length, signal.minimum, signal.maximum) == (1, 0, 1)


def test_sideslip_validity_signal(cdb):
    signal = cdb.get_message_by_name("InsSideslip").get_signal_by_name("SideslipValid")
    assert {int(k): str(v) for k, v in signal.choices.items()} == {0: "invalid", 1: "valid"}
