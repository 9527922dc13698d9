"""The generated fast codec against the real DBC, with cantools as the reference."""

from __future__ import annotations

import math
import random

import pytest

from sbwbus.codec import Codec, MessageCodec, load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.e2e import e2e_crc
from sbwbus.errors import ConfigError

#: The value order of every message: the API the plant and the ECU code against.
CODEC_ORDER = {
    "SasSteering": ("SteerAngle", "SteerRate"),
    "SasTorque": ("SteerTorqueCmd",),
    "YrsYawRate": ("YawRate",),
    "InsSideslip": ("Sideslip", "SideslipValid"),
    "InsSpeed": ("VehicleSpeed",),
    "EcuFaultStatus": (
        "ObserverStatus", "FaultStateYrs", "FaultStateSas", "FaultStateCaf", "FaultStateRs",
        *(f"{m}{k}" for m in ("SasSteering", "SasTorque", "YrsYawRate", "InsSideslip",
                              "InsSpeed")
          for k in ("Timeout", "CrcError", "CounterError")),
        "NotIsolableMask",
    ),
    "EcuSensorFault": ("YrsFaultEst", "SasFaultEst"),
    "EcuParamFault": ("DeltaCafEst", "DeltaRsEst"),
    "EcuVirtualSensors": ("YawRateQualifier", "SteerAngleQualifier", "YawRateCorrected", "SteerAngleCorrected",
                          "SideslipEst", "SideslipEstValid"),
    "EcuHealth": ("LoopOverruns", "WorstExecTime", "RxErrorFrames", "RxTimeouts"),
    "EcuRxErrors": ("RxBadDlc", "RxBadCrc", "RxCounterErrors", "RxUnknownIds"),
    "PlantTruth": ("TruthYrsFault", "TruthSasFault", "TruthDeltaCaf", "TruthDeltaRs"),
}


@pytest.fixture(scope="module")
def db() -> Codec:
    return load_database(DEFAULT_DBC_PATH)


def message_names():
    return list(CODEC_ORDER)


def mid_values(codec: MessageCodec) -> list[float]:
    """A valid value tuple: 0 where the range allows it, else the minimum."""
    return [0 if s.minimum <= 0 <= s.maximum else s.minimum for s in codec.signals]


def encode_any(codec: MessageCodec, values, counter=5) -> bytes:
    return codec.encode_protected(values, counter) if codec.protected else codec.encode(values)


def random_values(rng: random.Random, codec: MessageCodec) -> list[float]:
    return [
        rng.randint(s.raw_min, s.raw_max) if s.is_integer else rng.uniform(s.minimum, s.maximum)
        for s in codec.signals
    ]


# ------------------------------------------------------------------------------ structure


def test_codec_order_is_pinned(db):
    assert {c.name: c.names for c in db} == CODEC_ORDER


def test_lookups(db):
    sas = db["SasSteering"]
    assert db.by_frame_id[0x100] is sas
    assert "SasSteering" in db and "Nope" not in db
    assert sas.index("SteerRate") == 1
    assert sas.period == pytest.approx(0.010)
    assert sas.data_id == 0x1101 and sas.protected
    assert db["EcuHealth"].data_id is None
    assert [c.name for c in db.received_by("SBW_ECU")] == list(CODEC_ORDER)[:5]
    assert [c.name for c in db.sent_by("PLANT_SIM")] == ["PlantTruth"]
    with pytest.raises(KeyError, match="no message 'Nope'; messages are"):
        db["Nope"]
    with pytest.raises(KeyError, match="'SasSteering' has no data signal 'Yaw'"):
        sas.index("Yaw")


def test_dict_helpers(db):
    sas = db["SasSteering"]
    assert sas.as_dict((0.1, 0.2)) == {"SteerAngle": 0.1, "SteerRate": 0.2}
    assert sas.from_dict({"SteerRate": 0.2, "SteerAngle": 0.1}) == (0.1, 0.2)
    with pytest.raises(KeyError, match="no value for signal 'SteerRate'"):
        sas.from_dict({"SteerAngle": 0.1})
    with pytest.raises(KeyError, match="no data signal"):
        sas.from_dict({"SteerAngle": 0.1, "SteerRate": 0.0, "YawRate": 1.0})


def test_generated_source_is_readable(db):
    source = db["SasSteering"].source
    assert "def decode(data):" in source and "def encode_protected(values, counter):" in source
    assert "2.5e-05" in source


# ---------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", message_names())
def test_every_signal_round_trips_within_half_a_step(db, name):
    codec = db[name]
    base = mid_values(codec)
    for i, spec in enumerate(codec.signals):
        steps = 400
        points = [spec.minimum + (spec.maximum - spec.minimum) * k / steps
                  for k in range(steps + 1)]
        points += [spec.minimum, spec.maximum, spec.raw_min * spec.scale,
                   spec.raw_max * spec.scale]
        for value in points:
            values = list(base)
            values[i] = round(value) if spec.is_integer else value
            decoded = codec.decode(encode_any(codec, values))
            tolerance = spec.resolution / 2 * (1 + 1e-9)
            assert abs(decoded[i] - values[i]) <= tolerance, (spec.name, value, decoded[i])
            slack = 1e-12 * max(1.0, abs(spec.minimum), abs(spec.maximum))  # raw * scale
            assert spec.minimum - slack <= decoded[i] <= spec.maximum + slack, (spec.name, value)
            others = [d for j, d in enumerate(decoded) if j != i]
            assert others == [
                d for j, d in enumerate(codec.decode(encode_any(codec, base))) if j != i
            ], spec.name


@pytest.mark.parametrize("name", message_names())
def test_protected_round_trip_reports_counter_and_crc(db, name):
    codec = db[name]
    if not codec.protected:
        with pytest.raises(TypeError, match=f"message '{name}' is not E2E protected"):
            codec.encode_protected(mid_values(codec), 0)
        with pytest.raises(TypeError, match="not E2E protected"):
            codec.decode_protected(bytes(8))
        return
    for counter in range(16):
        data = codec.encode_protected(mid_values(codec), counter)
        values, got_counter, crc_ok = codec.decode_protected(data)
        assert (got_counter, crc_ok) == (counter, True)
        assert values == codec.decode(data)
        assert data[0] == e2e_crc(codec.data_id, data[1:])


def test_decoded_types(db):
    status = db["EcuFaultStatus"].decode(db["EcuFaultStatus"].encode_protected(
        (1, 2, 0, 0, 3) + (1,) * 15 + (9,), 0))
    assert all(type(v) is int for v in status)
    sas = db["SasSteering"].decode(db["SasSteering"].encode((0.1, 1.0)))
    assert all(type(v) is float for v in sas)


# ------------------------------------------------------------------- agreement with cantools


@pytest.mark.parametrize("name", message_names())
def test_encode_agrees_with_cantools(db, name):
    codec = db[name]
    message = db.database.get_message_by_name(name)
    rng = random.Random(f"encode-{name}")
    for trial in range(300):
        values = random_values(rng, codec)
        counter = trial % 15
        ours = encode_any(codec, values, counter)
        signals = dict(zip(codec.names, values, strict=True))
        if codec.protected:
            signals[codec.e2e.counter_signal] = counter
            signals[codec.e2e.crc_signal] = ours[codec.e2e.crc_byte]
        theirs = message.encode(signals, strict=True)
        assert ours == theirs, (name, values)


@pytest.mark.parametrize("name", message_names())
def test_decode_agrees_with_cantools(db, name):
    codec = db[name]
    message = db.database.get_message_by_name(name)
    rng = random.Random(f"decode-{name}")
    payloads = [bytes(8), b"\xff" * 8, b"\x80" * 8, b"\x7f" * 8]
    payloads += [rng.randbytes(8) for _ in range(500)]
    for data in payloads:
        reference = message.decode(data, decode_choices=False, scaling=True)
        assert codec.decode(data) == tuple(reference[n] for n in codec.names), data.hex()
        if codec.protected:
            _, counter, crc_ok = codec.decode_protected(data)
            assert counter == reference[codec.e2e.counter_signal]
            expected_crc = e2e_crc(codec.data_id, data[1:])
            assert crc_ok == (reference[codec.e2e.crc_signal] == expected_crc)


def test_cantools_decodes_our_frames_with_choices(db):
    status = db["EcuFaultStatus"]
    data = status.encode_protected((1, 2, 0, 3, 4) + (0,) * 15 + (0b0101,), 2)
    decoded = db.database.decode_message("EcuFaultStatus", data)
    assert str(decoded["ObserverStatus"]) == "sliding"
    assert [str(decoded[f"FaultState{f}"]) for f in ("Yrs", "Sas", "Caf", "Rs")] == \
        ["confirmed", "ok", "not_isolable", "not_estimable"]
    assert decoded["NotIsolableMask"] == 5


# ----------------------------------------------------------------------------- saturation


@pytest.mark.parametrize("name", message_names())
def test_out_of_range_saturates_to_min_max(db, name):
    codec = db[name]
    base = mid_values(codec)
    for i, spec in enumerate(codec.signals):
        span = spec.maximum - spec.minimum
        for value, limit in ((spec.maximum + span, spec.maximum),
                             (spec.maximum + spec.resolution * 0.7, spec.maximum),
                             (math.inf, spec.maximum), (1e300, spec.maximum),
                             (spec.minimum - span, spec.minimum),
                             (spec.minimum - spec.resolution * 0.7, spec.minimum),
                             (-math.inf, spec.minimum), (-1e300, spec.minimum)):
            values = list(base)
            values[i] = value
            for data in (codec.encode(values), encode_any(codec, values)):
                assert codec.decode(data)[i] == pytest.approx(limit, abs=1e-12), \
                    (spec.name, value)


def test_saturated_values_are_accepted_by_cantools_strict(db):
    sas = db["SasSteering"]
    data = sas.encode((5.0, -100.0))
    decoded = db.database.decode_message("SasSteering", data)
    assert decoded["SteerAngle"] == pytest.approx(0.8) and decoded["SteerRate"] == -16.0
    db.database.encode_message("SasSteering", decoded, strict=True)


def test_enumerations_saturate_to_the_last_defined_state(db):
    status = db["EcuFaultStatus"]
    values = [7, 9, -3, 0, 0] + [2] * 15 + [99]
    decoded = status.decode(status.encode(values))
    assert decoded[:5] == (4, 4, 0, 0, 0) and decoded[5:20] == (1,) * 15   # ObserverStatus max 4
    assert decoded[20] == 15


def test_rounding_to_resolution(db):
    yaw = db["YrsYawRate"]
    assert yaw.decode(yaw.encode((0.12344,)))[0] == pytest.approx(0.1234)
    assert yaw.decode(yaw.encode((0.12346,)))[0] == pytest.approx(0.1235)
    assert yaw.decode(yaw.encode((-0.12346,)))[0] == pytest.approx(-0.1235)


# ------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize("name", ["SasSteering", "EcuHealth"])
def test_nan_raises_value_error_naming_the_signal(db, name):
    codec = db[name]
    values = mid_values(codec)
    values[1] = math.nan
    with pytest.raises(ValueError, match=rf"message '{name}': signal\(s\) \['{codec.names[1]}'\]"
                                         " are NaN; NaN must not reach the bus"):
        codec.encode(values)
    if codec.protected:
        with pytest.raises(ValueError, match="NaN must not reach the bus"):
            codec.encode_protected(values, 0)


def test_wrong_value_count_is_type_error(db):
    sas = db["SasSteering"]
    with pytest.raises(TypeError, match=r"'SasSteering': expected 2 values \['SteerAngle', "
                                        r"'SteerRate'\], got 3"):
        sas.encode((0.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="expected 2 values"):
        sas.encode_protected((0.0,), 0)
    with pytest.raises(TypeError, match="expected 1 values"):
        db["YrsYawRate"].encode(())


def test_wrong_payload_length_is_value_error(db):
    with pytest.raises(ValueError, match="'SasSteering': payload must be 8 bytes, got 7"):
        db["SasSteering"].decode(bytes(7))
    with pytest.raises(ValueError, match="payload must be 8 bytes, got 9"):
        db["SasSteering"].decode_protected(bytes(9))


@pytest.mark.parametrize("counter", [-1, 16, 255])
def test_counter_outside_the_field_is_value_error(db, counter):
    with pytest.raises(ValueError, match=rf"E2E counter must be in 0..15 .*got {counter}"):
        db["SasSteering"].encode_protected((0.0, 0.0), counter)


def test_accepts_bytearray_and_memoryview(db):
    sas = db["SasSteering"]
    data = sas.encode_protected((0.25, 2.0), 1)
    assert sas.decode(bytearray(data)) == sas.decode(memoryview(data)) == (0.25, 2.0)
    assert sas.decode_protected(bytearray(data)) == ((0.25, 2.0), 1, True)


# ---------------------------------------------------------------------- load_database errors


def variant(tmp_path, old: str, new: str):
    """Write a copy of the real DBC with ``old`` replaced by ``new``."""
    text = DEFAULT_DBC_PATH.read_text(encoding="cp1252")
    assert old in text, old
    path = tmp_path / "variant.dbc"
    path.write_text(text.replace(old, new), encoding="cp1252")
    return path


def expect_config_error(path, *fragments, require=None):
    with pytest.raises(ConfigError) as caught:
        load_database(path, require=require)
    message = str(caught.value)
    assert "\n" not in message
    assert caught.value.source == str(path)
    assert message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message, message
    return message


def test_missing_file(tmp_path):
    expect_config_error(tmp_path / "nope.dbc", "DBC file not found")


def test_directory(tmp_path):
    expect_config_error(tmp_path, "is a directory")


def test_syntax_error(tmp_path):
    path = variant(tmp_path, "SteerRate : 32|16@1- (0.0005,0)", "SteerRate : 32|16@1- (0.0005,0")
    expect_config_error(path, "cannot load DBC", "Invalid syntax at line")


def test_overlapping_signals(tmp_path):
    path = variant(tmp_path, "SteerRate : 32|16", "SteerRate : 24|16")
    expect_config_error(path, "cannot load DBC", "overlapping")


def test_dlc_mismatch(tmp_path):
    path = variant(tmp_path, "BO_ 256 SasSteering: 8 SAS", "BO_ 256 SasSteering: 7 SAS")
    expect_config_error(path, "message 'SasSteering' (0x100)", "DLC must be 8, got 7")


def test_extended_id(tmp_path):
    path = variant(tmp_path, "BO_ 1280 PlantTruth: 8", "BO_ 2147484928 PlantTruth: 8")
    expect_config_error(path, "message 'PlantTruth'", "standard 11-bit ID", "extended")


def test_missing_cycle_time(tmp_path):
    path = variant(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 257 10;\n', "")
    expect_config_error(path, "message 'SasTorque' (0x101)", "GenMsgCycleTime", "None")


def test_data_id_without_crc_signal(tmp_path):
    path = variant(tmp_path, 'BA_ "E2ESignal" SG_ 257 SasTorqueCrc 1;\n', "")
    expect_config_error(path, "message 'SasTorque'", "E2ESignal=Crc, found 0")


def test_e2e_signals_without_data_id(tmp_path):
    path = variant(tmp_path, 'BA_ "E2EDataId" BO_ 257 4354;\n', "")
    expect_config_error(path, "message 'SasTorque'", "E2E signals but no E2EDataId")


def test_duplicate_data_id(tmp_path):
    path = variant(tmp_path, 'BA_ "E2EDataId" BO_ 257 4354;', 'BA_ "E2EDataId" BO_ 257 4353;')
    expect_config_error(path, "message 'SasTorque'", "E2EDataId 4353", "'SasSteering'")


def test_bad_counter_signal(tmp_path):
    path = variant(tmp_path, "SasTorqueCounter : 8|4@1+", "SasTorqueCounter : 8|5@1+")
    expect_config_error(path, "counter signal 'SasTorqueCounter' must be 4-bit", "got 5 bit")


def test_big_endian_signal(tmp_path):
    path = variant(tmp_path, "SteerTorqueCmd : 16|16@1-", "SteerTorqueCmd : 31|16@0-")
    expect_config_error(path, "signal 'SteerTorqueCmd'", "little-endian", "big_endian")


def test_range_beyond_the_raw_field(tmp_path):
    path = variant(tmp_path, '(2.5e-05,0) [-0.8|0.8]', '(2.5e-05,0) [-0.9|0.9]')
    expect_config_error(path, "signal 'SteerAngle'", "[-0.9|0.9]", "raw -36000..36000",
                        "16-bit signed field -32768..32767")


def test_missing_range(tmp_path):
    path = variant(tmp_path, '(0.0001,0) [-3.2|3.2]', '(0.0001,0) [0|0]')
    expect_config_error(path, "signal 'YawRate'", "needs a range", "[None|None]")


def test_required_message_and_signal(tmp_path):
    expect_config_error(DEFAULT_DBC_PATH, "required message 'Steering' is missing",
                        require={"Steering": ["SteerAngle"]})
    expect_config_error(DEFAULT_DBC_PATH, "message 'SasSteering' (0x100)",
                        "required signal 'SteerAcceleration' is missing",
                        require={"SasSteering": ["SteerAngle", "SteerAcceleration"]})
    db = load_database(DEFAULT_DBC_PATH, require={"SasSteering": ["SteerAngle", "SteerRate"]})
    assert db["SasSteering"].names == ("SteerAngle", "SteerRate")
