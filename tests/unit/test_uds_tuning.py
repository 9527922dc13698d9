"""The tuning DIDs (ecu.uds.tuning) and the data identifiers (ecu.uds.dids)."""

from __future__ import annotations

import math
import struct
import tomllib

import pytest

from ecu.calibration import default_calibration_path, load_calibration
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.uds.dids import DID_TABLE, DIDS, RX_COUNTER_NAMES, SNAPSHOT_DIDS, Identification, LiveValues
from ecu.uds.dtc import Snapshot
from ecu.inputs import RxCounters
from ecu.uds.dids import snapshot_record
from ecu.uds.tuning import TUNING_KEYS, TuningStore
from sbwbus.errors import ConfigError


@pytest.fixture(scope="module")
def document():
    with open(default_calibration_path(), "rb") as handle:
        return tomllib.load(handle)


def f64(value: float) -> bytes:
    return struct.pack(">d", value)


def test_every_tuning_did_names_a_calibration_key(document):
    calibration = load_calibration()
    assert len(TUNING_KEYS) == 8
    for did, key in TUNING_KEYS.items():
        section, name = key.split(".")
        assert name in document[section], key
        assert TuningStore(document, "cal.toml").read(did) == f64(float(getattr(getattr(calibration, section), name)))


def test_a_valid_write_is_kept_as_an_override_and_validated_again_with_the_others(document):
    store = TuningStore(document, "cal.toml")
    assert store.write(0x0303, f64(3.0)) == 0
    assert store.overrides == {"decision.horizon_s": 3.0}
    assert store.calibration.decision.horizon_s == 3.0 and store.read(0x0303) == f64(3.0)
    reloaded = TuningStore(document, "cal.toml", store.overrides)
    assert reloaded.calibration == store.calibration


@pytest.mark.parametrize("did, value, reason", [
    (0x0303, -1.0, "decision.horizon_s = -1.0 must be > 0"),
    (0x0303, math.nan, "must be finite"),
    (0x0301, 1.5, "decision.mis_isolation_probability = 1.5 must be in (0, 1)"),
    (0x0310, 0.0, "observer.injection_gain = 0.0 must be > 0"),
])
def test_a_value_the_calibration_file_would_refuse_is_0x31(document, did, value, reason):
    store = TuningStore(document, "cal.toml")
    assert store.write(did, f64(value)) == 0x31
    assert store.overrides == {} and reason in store.last_refusal


def test_wrong_length_and_unknown_did(document):
    store = TuningStore(document, "cal.toml")
    assert store.write(0x0303, b"\x00" * 4) == 0x13
    assert store.write(0xF190, f64(1.0)) == 0x31
    assert store.read(0xF190) is None


def test_persisted_overrides_are_checked_at_start(document):
    with pytest.raises(ConfigError, match="tuning override observer.period_s = 0.001 is not a tuning DID key"):
        TuningStore(document, "cal.toml", {"observer.period_s": 0.001})
    with pytest.raises(ConfigError, match="decision.horizon_s = -2.0 must be > 0"):
        TuningStore(document, "cal.toml", {"decision.horizon_s": -2.0})


def test_did_codecs_round_trip_and_have_fixed_lengths():
    assert len({d.did for d in DID_TABLE}) == len(DID_TABLE)
    assert DIDS[0xF190].encode("WVWZZZ1JZXW000001") == b"WVWZZZ1JZXW000001"
    assert DIDS[0xF18C].decode(DIDS[0xF18C].encode("SN1")) == "SN1"
    assert DIDS[0x0113].decode(DIDS[0x0113].encode(tuple(range(9)))) == tuple(range(9))
    with pytest.raises(ValueError, match="at most 16 ASCII characters"):
        DIDS[0xF18C].encode("x" * 17)
    with pytest.raises(ValueError, match="3 bytes, expected 4"):
        DIDS[0x0114].decode(b"\x00" * 3)


def test_rx_counter_order_is_the_receivers():
    assert RX_COUNTER_NAMES == tuple(RxCounters.__dataclass_fields__)


def test_identification_is_validated():
    ident = Identification("SN-1", "1.2.3", "WVWZZZ1JZXW000001")
    assert ident.read(0xF189) == b"1.2.3".ljust(16) and ident.read(0x0100) is None
    with pytest.raises(ConfigError, match="uds.vin = 'WVWZZZ1JZXW00000O' must be 17 characters"):
        Identification("SN-1", "1.2.3", "WVWZZZ1JZXW00000O")
    with pytest.raises(ConfigError, match="uds.serial_number = '' must be 1 to 16 printable ASCII"):
        Identification("", "1.2.3", "WVWZZZ1JZXW000001")


def test_live_values_encode_states_magnitudes_and_saturate():
    live = LiveValues({name: 0.0 for name in FAULT_NAMES} | {"cornering_stiffness": math.inf},
                      {name: FaultState.NOT_ESTIMABLE for name in FAULT_NAMES}, 0b1010, 3,
                      (1, 2, 3, 4, 5, 6, 7, 8, -1), 7.0, math.nan, 0.0)
    assert live.read(0x0110) == bytes([4, 4, 4, 4]) and live.read(0x0111) == b"\x0a"
    assert struct.unpack(">f", live.read(0x0102))[0] == pytest.approx(3.4e38)
    assert math.isnan(struct.unpack(">f", live.read(0x0120))[0])
    assert struct.unpack(">9H", live.read(0x0113))[-1] == 0
    assert live.read(0xF190) is None and live.read(0x0200) is None
    with pytest.raises(ValueError, match="rx_counters has 2 values, expected 9"):
        LiveValues({n: 0.0 for n in FAULT_NAMES}, {n: FaultState.OK for n in FAULT_NAMES}, 0, 0, (1, 2),
                   0.0, 0.0, 0.0).read(0x0113)


def test_snapshot_record_lists_the_six_dids_in_order():
    record = snapshot_record(Snapshot(1.5, 7.0, 0.1, 0.02, 0.05, 3))
    assert len(record) == sum(2 + DIDS[did].length for did in SNAPSHOT_DIDS) == 37
    assert record[:2] == b"\x02\x00" and struct.unpack(">d", record[2:10])[0] == 1.5
    assert record[-3:] == b"\x01\x11\x03"
