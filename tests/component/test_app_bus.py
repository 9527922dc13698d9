"""Opening the bus: python-can flags, config files and CAN_* variables; bus-load check."""

from __future__ import annotations

import argparse
import ast
import json
from pathlib import Path

import can
import can.cli
import can.typechecking
import can.util
import pytest

from sbwbus.bus import (BUS_KEYWORD_TYPES, DEFAULT_INTERFACE, OneLineArgumentParser,
                        add_bus_arguments, bus_config_from_namespace, open_bus, parse_bus_value,
                        resolve_bus_config)
from sbwbus.busload import (DEFAULT_ASSUMED_BITRATE, bus_load, check_bus_load,
                            classic_frame_bits, frame_rates)
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.errors import BusOpenError, ConfigError
from sbwbus.shell import run_main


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


# ------------------------------------------------------------------- strict bus keywords


def resolved(argv):
    """The effective configuration of our CLIs' bus flags ``argv``."""
    parser = OneLineArgumentParser(prog="x")
    add_bus_arguments(parser)
    return resolve_bus_config(bus_config_from_namespace(parser.parse_args(argv)))[0]


@pytest.mark.parametrize("text, value", [
    ("true", True), ("TRUE", True), ("Yes", True), ("1", True),
    ("false", False), ("no", False), ("NO", False), ("0", False)])
def test_booleans_are_six_words_in_any_case(text, value):
    config = resolved(["-i", "virtual", "--bus-kwargs", f"receive_own_messages={text}"])
    assert config["receive_own_messages"] is value


@pytest.mark.parametrize("text", ["maybe", "", "2", "on", "t", "truee", "1.0"])
def test_any_other_boolean_is_a_config_error_naming_key_and_value(text):
    with pytest.raises(ConfigError, match=rf"^--bus-kwargs: receive_own_messages = '{text}' "
                                          r"must be true, false, yes, no, 1 or 0"):
        resolved(["-i", "virtual", "--bus-kwargs", f"receive_own_messages={text}"])


@pytest.mark.parametrize("key, text, value", [
    ("rx_queue_size", "5", 5), ("rx_queue_size", "0x10", 16), ("f_clock", "8_000_000", 8000000),
    ("rx_queue_size", "-1", -1), ("poll_interval", "0.01", 0.01), ("poll_interval", "1e-3", 1e-3),
    ("poll_interval", "2", 2.0), ("app_name", "007", "007"), ("app_name", "True", "True"),
    ("serial", "0123", "0123"), ("bitrate", "500000", 500000)])
def test_numbers_and_text_are_typed_by_the_keyword(key, text, value):
    config = resolved(["-i", "virtual", "--bus-kwargs", f"{key}={text}"])
    assert config[key] == value and type(config[key]) is type(value)


@pytest.mark.parametrize("key, text", [
    ("rx_queue_size", "5.0"), ("rx_queue_size", "five"), ("rx_queue_size", "1e3"),
    ("bitrate", "0"), ("bitrate", "-500000"), ("bitrate", "500k"), ("poll_interval", "nan"),
    ("poll_interval", "inf"), ("poll_interval", "1e999"), ("poll_interval", "0.01s"),
    ("app_name", "")])
def test_bad_numbers_are_config_errors(key, text):
    with pytest.raises(ConfigError, match=rf"^--bus-kwargs: {key} = '{text}' must be "):
        resolved(["-i", "virtual", "--bus-kwargs", f"{key}={text}"])


def test_an_unknown_keyword_is_a_config_error():
    with pytest.raises(ConfigError, match=r"^--bus-kwargs: recieve_own_messages = 'true': not a "
                                          r"bus keyword"):
        resolved(["-i", "virtual", "--bus-kwargs", "recieve_own_messages=true"])


def test_a_keyword_of_another_type_on_one_interface():
    """Vector's ``serial`` is the device's number, usb2can's and neoVI's a text."""
    assert parse_bus_value("serial", "1234", "vector", "x") == 1234
    assert parse_bus_value("serial", "0123", "usb2can", "x") == "0123"
    with pytest.raises(ConfigError, match="serial = 'ABC' must be an integer"):
        parse_bus_value("serial", "ABC", "vector", "x")


def test_environment_and_files_go_through_the_same_parser(monkeypatch, no_host_config):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_BITRATE", "500k")
    with pytest.raises(ConfigError, match=r"^CAN_BITRATE: bitrate = '500k' must be an integer"):
        resolve_bus_config({})
    monkeypatch.delenv("CAN_BITRATE")
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"receive_own_messages": "maybe"}))
    with pytest.raises(ConfigError, match=r"^CAN_CONFIG: receive_own_messages = 'maybe'"):
        resolve_bus_config({})
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"receive_own_messages": True, "bitrate": 250000,
                                                 "poll_interval": 1}))
    config, _ = resolve_bus_config({})
    assert (config["receive_own_messages"], config["bitrate"], config["poll_interval"]) == (
        True, 250000, 1.0)
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"bitrate": 2.5e5}))
    with pytest.raises(ConfigError, match=r"^CAN_CONFIG: bitrate = 250000.0 must be an integer"):
        resolve_bus_config({})
    monkeypatch.delenv("CAN_CONFIG")
    no_host_config.write_text("[default]\nfd = perhaps\n")
    with pytest.raises(ConfigError, match=rf"^{no_host_config}: fd = 'perhaps' must be true"):
        resolve_bus_config({})


def test_can_config_must_be_a_json_object(monkeypatch):
    monkeypatch.setenv("CAN_CONFIG", "[1, 2]")
    with pytest.raises(ConfigError, match="CAN_CONFIG = '\\[1, 2\\]' must be a JSON object"):
        resolve_bus_config({})


def test_flags_win_over_the_environment_for_each_key(monkeypatch):
    monkeypatch.setenv("CAN_CONFIG", json.dumps({"receive_own_messages": "maybe"}))
    config = resolved(["-i", "virtual", "--bus-kwargs", "receive_own_messages=no"])
    assert config["receive_own_messages"] is False      # the bad value is never read


def _interface_keywords() -> set[str]:
    """Every constructor keyword of every python-can interface class, read from its source."""
    root = Path(can.__file__).parent
    keywords: set[str] = set()
    for module, class_name in can.interfaces.BACKENDS.values():
        path = root.joinpath(*module.split(".")[1:])
        files = [path.with_suffix(".py")] if path.with_suffix(".py").exists() else \
            sorted(path.glob("*.py"))
        for file in files:
            for node in ast.walk(ast.parse(file.read_text(encoding="utf-8"))):
                if not (isinstance(node, ast.ClassDef) and node.name == class_name):
                    continue
                for item in node.body:
                    if isinstance(item, ast.FunctionDef) and item.name == "__init__":
                        arguments = item.args.args[1:] + item.args.kwonlyargs
                        keywords.update(argument.arg for argument in arguments)
                        keywords.update(
                            call.args[0].value for call in ast.walk(item)
                            if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute)
                            and call.func.attr in ("get", "pop") and call.args
                            and isinstance(call.func.value, ast.Name)
                            and call.func.value.id == "kwargs"
                            and isinstance(call.args[0], ast.Constant))
    return keywords


def test_every_keyword_of_every_python_can_interface_has_a_type():
    # _testing: python-can's own test hook; protocol: virtual's CanProtocol enum, not text
    timing = set(can.typechecking.BitTimingDict.__annotations__) \
        | set(can.typechecking.BitTimingFdDict.__annotations__)    # read from a config file
    missing = (_interface_keywords() | timing) - set(BUS_KEYWORD_TYPES) - {"_testing", "protocol"}
    assert not missing, f"bus keywords without a declared type: {sorted(missing)}"


# ----------------------------------------------------------------------- opening the bus


@pytest.mark.parametrize("error", [
    NameError("name 'canGetNumberOfChannels' is not defined"),
    TypeError("__init__() missing 2 required positional arguments: 'host' and 'port'"),
    AttributeError("module 'ctypes' has no attribute 'windll'"), RuntimeError("driver\nstate"),
    can.CanInterfaceNotImplementedError("no driver"), OSError(19, "No such device")])
def test_whatever_a_driver_raises_is_a_one_line_bus_open_error(monkeypatch, error):
    def refuse(**_):
        raise error
    monkeypatch.setattr(can, "Bus", refuse)
    with pytest.raises(BusOpenError) as caught:
        open_bus({"interface": "kvaser", "channel": 0})
    text = str(caught.value)
    assert text.startswith("cannot open CAN bus interface=kvaser channel=0: ")
    assert "\n" not in text and " ".join(str(error).split()) in text
    if not isinstance(error, (can.CanError, OSError)):
        assert f": {type(error).__name__}: " in text
    assert caught.value.__cause__ is error


def test_our_own_interrupts_are_not_bus_errors(monkeypatch):
    def interrupted(**_):
        raise KeyboardInterrupt
    monkeypatch.setattr(can, "Bus", interrupted)
    with pytest.raises(KeyboardInterrupt):
        open_bus({"interface": "virtual", "channel": "x"})


def test_parser_errors_are_one_line_config_errors():
    parser = OneLineArgumentParser(prog="x")
    parser.add_argument("--n", type=int)
    with pytest.raises(ConfigError, match="^command line: argument --n: invalid int value"):
        parser.parse_args(["--n", "abc"])


class _Unreachable(Exception):
    pass


def _prog_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog="prog")
    parser.add_argument("--n", type=int, default=0)
    return parser


@pytest.mark.parametrize("argv, raised, status, line", [
    (["--n", "x"], None, 2, "prog: error: command line: argument --n: invalid int value: 'x'"),
    ([], ConfigError("bad value", "f.toml"), 2, "prog: error: f.toml: bad value"),
    ([], BusOpenError("cannot open CAN bus interface=x"), 3, "prog: error: cannot open CAN bus interface=x"),
    ([], _Unreachable("no scheduler"), 4, "prog: error: no scheduler")])
def test_run_main_maps_errors_to_one_line_and_an_exit_status(capsys, argv, raised, status, line):
    seen = []

    def body(namespace, args):
        seen.append((namespace.n, args))
        if raised is not None:
            raise raised
        return 0

    assert run_main("prog", _prog_parser, body, argv, more=((_Unreachable, 4),)) == status
    assert capsys.readouterr().err.splitlines() == [line]
    assert seen == ([] if argv else [(0, [])])


def test_run_main_runs_the_body_with_the_command_line_and_help_exits_0(capsys):
    assert run_main("prog", _prog_parser, lambda namespace, args: namespace.n + len(args), ["--n", "5"]) == 7
    assert run_main("prog", _prog_parser, lambda namespace, args: 1 / 0, ["--help"]) == 0
    captured = capsys.readouterr()
    assert captured.out.startswith("usage: prog ") and not captured.err
    with pytest.raises(ZeroDivisionError):            # our own bugs are never caught
        run_main("prog", _prog_parser, lambda namespace, args: 1 / 0, [], more=((_Unreachable, 4),))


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
    assert sum(rates.values()) == pytest.approx(1200.0)       # 12 messages at 100 Hz
    load = bus_load(codec, rates, None)
    assert load.bitrate == DEFAULT_ASSUMED_BITRATE and load.bitrate_assumed
    assert load.fraction == pytest.approx(1200 * 135 / 500_000)
    assert check_bus_load(load) is None
    assert "assumed" in load.describe()


def test_ecu_outputs_follow_the_ecu_period(codec):
    rates = frame_rates(codec, "SBW_ECU", 0.002)
    assert rates["EcuFaultStatus"] == pytest.approx(500.0)
    assert rates["SasSteering"] == pytest.approx(100.0)
    load = bus_load(codec, rates, 500_000)
    assert 0.5 < load.fraction < 1.0
    assert check_bus_load(load).startswith("warning: bus load 97.2 %")


def test_overload_is_refused_naming_the_load_and_the_limit(codec):
    load = bus_load(codec, frame_rates(codec, "SBW_ECU", 0.01), 125_000)
    with pytest.raises(ConfigError, match=r"bus load 129\.6 % .* exceeds the limit 100 %"):
        check_bus_load(load)


def test_bad_bitrate_is_a_config_error(codec):
    with pytest.raises(ConfigError, match="bitrate = 0"):
        bus_load(codec, frame_rates(codec, "SBW_ECU", 0.01), 0)


def test_bit_timing_from_a_config_file_is_typed_and_built(no_host_config):
    no_host_config.write_text("[default]\ninterface = virtual\nf_clock = 8_000_000\nbrp = 1\n"
                              "tseg1 = 5\ntseg2 = 2\nsjw = 1\nnof_samples = 1\n")
    config, _ = resolve_bus_config({})
    assert config["timing"].f_clock == 8_000_000
    no_host_config.write_text("[default]\ninterface = virtual\nbrp = one\n")
    with pytest.raises(ConfigError, match="brp = 'one' must be an integer"):
        resolve_bus_config({})
