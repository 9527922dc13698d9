"""Opening the bus: python-can flags, config files and CAN_* variables; bus-load check."""

from __future__ import annotations

import argparse

import can
import can.cli
import can.util
import pytest

from sbwbus.bus import (DEFAULT_INTERFACE, OneLineArgumentParser, bus_config_from_namespace,
                        open_bus, resolve_bus_config)
from sbwbus.busload import (DEFAULT_ASSUMED_BITRATE, bus_load, check_bus_load,
                            classic_frame_bits, frame_rates)
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import BusOpenError, ConfigError


@pytest.fixture(autouse=True)
def no_host_config(monkeypatch, tmp_path):
    """No python-can configuration from the host: env, can.rc and config files cleared."""
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "can.conf")])
    return tmp_path / "can.conf"


def parse(argv):
    parser = argparse.ArgumentParser()
    can.cli.add_bus_arguments(parser)
    return bus_config_from_namespace(parser.parse_args(argv))


def test_only_given_flags_are_taken():
    assert parse([]) == {}
    assert parse(["-c", "vcan0", "-b", "250000", "--fd", "--data-bitrate", "2000000"]) == {
        "channel": "vcan0", "bitrate": 250000, "fd": True, "data_bitrate": 2000000}
    assert parse(["-i", "virtual", "--bus-kwargs", "rx_queue_size=5"]) == {
        "interface": "virtual", "rx_queue_size": 5}


def test_socketcan_is_the_default_only_when_nothing_names_an_interface():
    config, origin = resolve_bus_config(parse(["-c", "vcan0"]))
    assert (config["interface"], config["channel"], origin) == (DEFAULT_INTERFACE, "vcan0",
                                                                 "default")


def test_environment_is_honoured_when_no_flag_is_given(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "bench")
    monkeypatch.setenv("CAN_BITRATE", "250000")
    config, origin = resolve_bus_config(parse([]))
    assert (config["interface"], config["channel"], config["bitrate"], origin) == (
        "virtual", "bench", 250000, "python-can config")


def test_config_file_is_honoured_and_flags_win(no_host_config):
    no_host_config.write_text("[default]\ninterface = virtual\nchannel = from-file\n")
    config, origin = resolve_bus_config(parse([]))
    assert (config["interface"], config["channel"], origin) == ("virtual", "from-file",
                                                                 "python-can config")
    config, origin = resolve_bus_config(parse(["-c", "flag-channel"]))
    assert (config["interface"], config["channel"]) == ("virtual", "flag-channel")
    config, origin = resolve_bus_config(parse(["-i", "socketcan"]))
    assert (config["interface"], origin) == ("socketcan", "flag")


def test_broken_python_can_configuration_is_a_config_error(monkeypatch):
    monkeypatch.setenv("CAN_CONFIG", "{not json")
    with pytest.raises(ConfigError, match="python-can configuration"):
        resolve_bus_config({})
    monkeypatch.delenv("CAN_CONFIG")
    monkeypatch.setenv("CAN_INTERFACE", "no-such-interface")
    with pytest.raises(ConfigError, match="no-such-interface"):
        resolve_bus_config({})


def test_socketcan_without_kernel_support_is_a_bus_open_error():
    with pytest.raises(BusOpenError, match=r"interface=socketcan channel=vcan0: .*\S"):
        open_bus({"interface": "socketcan", "channel": "vcan0"})


def test_virtual_bus_opens():
    with open_bus({"interface": "virtual", "channel": "test-open"}) as bus:
        assert "test-open" in bus.channel_info


def test_parser_errors_are_one_line_config_errors():
    parser = OneLineArgumentParser(prog="x")
    parser.add_argument("--n", type=int)
    with pytest.raises(ConfigError, match="^command line: argument --n: invalid int value"):
        parser.parse_args(["--n", "abc"])


# ------------------------------------------------------------------------------ bus load


def test_worst_case_classic_frame_lengths():
    assert classic_frame_bits(8) == 135
    assert classic_frame_bits(0) == 55
    assert classic_frame_bits(8, extended=True) == 160
    with pytest.raises(ValueError):
        classic_frame_bits(9)


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


def test_ecu_at_10_ms_on_500_kbit(codec):
    rates = frame_rates(codec, "SBW_ECU", 0.01)
    assert sum(rates.values()) == pytest.approx(1100.0)       # 11 messages at 100 Hz
    load = bus_load(codec, rates, None)
    assert load.bitrate == DEFAULT_ASSUMED_BITRATE and load.bitrate_assumed
    assert load.fraction == pytest.approx(1100 * 135 / 500_000)
    assert check_bus_load(load) is None
    assert "assumed" in load.describe()


def test_ecu_outputs_follow_the_ecu_period(codec):
    rates = frame_rates(codec, "SBW_ECU", 0.002)
    assert rates["EcuFaultStatus"] == pytest.approx(500.0)
    assert rates["SasSteering"] == pytest.approx(100.0)
    load = bus_load(codec, rates, 500_000)
    assert 0.5 < load.fraction < 1.0
    assert check_bus_load(load).startswith("warning: bus load 83.7 %")


def test_overload_is_refused_naming_the_load_and_the_limit(codec):
    load = bus_load(codec, frame_rates(codec, "SBW_ECU", 0.01), 125_000)
    with pytest.raises(ConfigError, match=r"bus load 118\.8 % .* exceeds the limit 100 %"):
        check_bus_load(load)


def test_bad_bitrate_is_a_config_error(codec):
    with pytest.raises(ConfigError, match="bitrate = 0"):
        bus_load(codec, frame_rates(codec, "SBW_ECU", 0.01), 0)
