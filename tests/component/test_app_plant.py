"""PlantApp on a virtual bus: the frames, their E2E, saturation and NaN handling."""

from __future__ import annotations

import dataclasses
import math
import uuid

import can
import pytest

from plant.app import PlantApp
from plant.simulator import PlantSample, PlantSimulator
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.e2e import E2EChecker, E2EStatus
from sbwbus.errors import ConfigError

SENSOR_IDS = {0x100, 0x101, 0x110, 0x120, 0x121}


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


@pytest.fixture
def buses():
    channel = f"test-plant-{uuid.uuid4().hex}"
    plant = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    listener = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    yield plant, listener
    plant.shutdown()
    listener.shutdown()


def drain(bus):
    frames = []
    while (message := bus.recv(timeout=0)) is not None:
        frames.append(message)
    return frames


class FixedSimulator:
    """Returns one crafted sample whatever the time."""

    def __init__(self, sample: PlantSample) -> None:
        self.sample = sample

    def step_to(self, t):
        return dataclasses.replace(self.sample, time_s=t)


def sample(**changes) -> PlantSample:
    base = PlantSimulator("paper-fig8").step_to(0.0)
    return dataclasses.replace(base, **changes)


def test_sensor_frames_every_tick_with_good_e2e_and_values(codec, buses):
    plant_bus, listener = buses
    simulator = PlantSimulator("paper-fig8")
    app = PlantApp(plant_bus, codec, simulator)
    checkers = {frame_id: E2EChecker() for frame_id in SENSOR_IDS}
    reference = PlantSimulator("paper-fig8")
    for k in range(20):
        truth = reference.step_to(k * 0.01)
        app.tick(k, k * 0.01)
        frames = drain(listener)
        assert sorted(m.arbitration_id for m in frames) == sorted(SENSOR_IDS)
        for message in frames:
            assert message.timestamp == pytest.approx(k * 0.01) and message.dlc == 8
            message_codec = codec.by_frame_id[message.arbitration_id]
            values, counter, crc_ok = message_codec.decode_protected(bytes(message.data))
            status = checkers[message.arbitration_id].check(counter, crc_ok)
            assert status is (E2EStatus.INITIAL if k == 0 else E2EStatus.OK)
            decoded = message_codec.as_dict(values)
            if message_codec.name == "SasSteering":
                assert decoded["SteerAngle"] == pytest.approx(
                    truth.measured_steering_angle_rad, abs=1.3e-5)
            if message_codec.name == "InsSideslip":
                assert decoded["SideslipValid"] == int(truth.sideslip_valid)
    assert app.nan_frames == 0 and app.tx_errors == 0


def test_truth_frame_only_on_request(codec, buses):
    plant_bus, listener = buses
    PlantApp(plant_bus, codec, PlantSimulator("paper-fig8")).tick(0, 0.0)
    assert 0x500 not in {m.arbitration_id for m in drain(listener)}
    app = PlantApp(plant_bus, codec, PlantSimulator("paper-fig8"), truth=True)
    app.tick(0, 5.0)
    truth = [m for m in drain(listener) if m.arbitration_id == 0x500]
    assert len(truth) == 1
    decoded = codec["PlantTruth"].as_dict(codec["PlantTruth"].decode(bytes(truth[0].data)))
    assert decoded["TruthDeltaCaf"] == pytest.approx(-750.0)     # -30 % of 2500 N/rad at 5 s


def test_values_saturate_to_the_dbc_range_never_raise(codec, buses):
    plant_bus, listener = buses
    crafted = sample(measured_steering_angle_rad=5.0, measured_yaw_rate_rad_per_s=-math.inf,
                     speed_m_per_s=1e9, torque_command_n_m=math.inf)
    PlantApp(plant_bus, codec, FixedSimulator(crafted)).tick(0, 0.0)
    decoded = {}
    for message in drain(listener):
        message_codec = codec.by_frame_id[message.arbitration_id]
        decoded.update(message_codec.as_dict(message_codec.decode(bytes(message.data))))
    assert decoded["SteerAngle"] == pytest.approx(0.8)
    assert decoded["YawRate"] == pytest.approx(-3.2)
    assert decoded["VehicleSpeed"] == pytest.approx(100.0)
    assert decoded["SteerTorqueCmd"] == pytest.approx(64.0)


def test_nan_sideslip_is_sent_invalid_and_other_nan_skips_the_frame(codec, buses):
    plant_bus, listener = buses
    crafted = sample(measured_sideslip_rad=math.nan, measured_yaw_rate_rad_per_s=math.nan)
    app = PlantApp(plant_bus, codec, FixedSimulator(crafted))
    app.tick(0, 0.0)
    frames = {m.arbitration_id: m for m in drain(listener)}
    assert 0x110 not in frames                                  # yaw rate NaN: not sent
    sideslip = codec["InsSideslip"].as_dict(codec["InsSideslip"].decode(bytes(frames[0x120].data)))
    assert sideslip == {"Sideslip": 0.0, "SideslipValid": 0}
    assert app.nan_frames == 1
    app.simulator = FixedSimulator(sample())                    # good again: no counter gap
    app.tick(1, 0.01)
    yaw = [m for m in drain(listener) if m.arbitration_id == 0x110]
    assert codec["YrsYawRate"].decode_protected(bytes(yaw[0].data))[1] == 0


def test_dbc_without_a_plant_signal_is_a_config_error(codec, buses, tmp_path):
    text = DEFAULT_DBC_PATH.read_text().replace("SG_ YawRate :", "SG_ YawRateX :")
    text = text.replace("SG_ 272 YawRate ", "SG_ 272 YawRateX ")
    dbc = tmp_path / "renamed.dbc"
    dbc.write_text(text)
    other = load_database(dbc)
    with pytest.raises(ConfigError, match=r"renamed.dbc.*YrsYawRate"):
        PlantApp(buses[0], other, PlantSimulator("paper-fig8"))
