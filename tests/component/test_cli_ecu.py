"""``sbw-ecu`` through ``main([...])``: exit codes, one-line errors, bus config, clean stop."""

from __future__ import annotations

import os
import signal
import uuid

import can
import can.util
import pytest

from ecu.cli import main
from sbwbus.clock import FakeClock
from sbwbus.dbc import DEFAULT_DBC_PATH
from ecu.calibration import default_calibration_path


@pytest.fixture(autouse=True)
def no_host_config(monkeypatch, tmp_path):
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "can.conf")])


@pytest.fixture
def channel():
    return f"test-cli-ecu-{uuid.uuid4().hex}"


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("sbw-ecu: error: ")
    return err[0]


def test_bad_calibration_key_exits_2_naming_file_and_key(tmp_path, capsys, channel):
    bad = tmp_path / "cal.toml"
    bad.write_text(default_calibration_path().read_text().replace(
        "[observer]\n", "[observer]\nwobble = 3\n"))
    assert main(["-i", "virtual", "-c", channel, "--calibration", str(bad)]) == 2
    line = one_line_error(capsys)
    assert str(bad) in line and "observer.wobble" in line


def test_missing_calibration_exits_2(tmp_path, capsys):
    assert main(["--calibration", str(tmp_path / "none.toml")]) == 2
    assert "none.toml: calibration file not found" in one_line_error(capsys)


def test_unparsable_dbc_exits_2_naming_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a DBC\n")
    assert main(["--dbc", str(bad)]) == 2
    assert f"{bad}: cannot load DBC" in one_line_error(capsys)


def test_dbc_without_an_input_message_exits_2_naming_it(tmp_path, capsys):
    text = DEFAULT_DBC_PATH.read_text()
    start = text.index("BO_ 289 InsSpeed")
    end = text.index("BO_ 512 ")
    stripped = [line for line in (text[:start] + text[end:]).splitlines()
                if " 289 " not in line]
    bad = tmp_path / "no-speed.dbc"
    bad.write_text("\n".join(stripped) + "\n")
    assert main(["--dbc", str(bad)]) == 2
    line = one_line_error(capsys)
    assert "no-speed.dbc" in line and "InsSpeed" in line


def test_dbc_with_an_output_signal_the_ecu_has_no_value_for_exits_2_naming_it(tmp_path, capsys, channel):
    text = DEFAULT_DBC_PATH.read_text()
    old = ' SG_ RxUnknownIds : 48|16@1+ (1,0) [0|65535] "" TESTER\n'
    assert old in text
    bad = tmp_path / "spare.dbc"
    bad.write_text(text.replace(old, ' SG_ RxUnknownIds : 48|8@1+ (1,0) [0|255] "" TESTER\n'
                                     ' SG_ RxSpare : 56|8@1+ (1,0) [0|255] "" TESTER\n'))
    assert main(["-i", "virtual", "-c", channel, "--dbc", str(bad), "--duration", "0.05"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[-1].startswith("sbw-ecu: error: "), lines       # after the start-up line, one error line
    assert str(bad) in lines[-1] and "EcuRxErrors" in lines[-1] and "'RxSpare'" in lines[-1]


@pytest.mark.parametrize("flags, expected", [
    (["--period", "abc"], "argument --period: must be a number of seconds > 0, got 'abc'"),
    (["--period", "0"], "argument --period: must be a finite number of seconds > 0, got '0'"),
    (["--duration", "1e308"], "argument --duration: must be at most 1e+09 s, got '1e308'"),
    (["--period", "100"], "<flag --period>: observer.period_s = 100.0 is outside the physical "
                          "range [0.0005, 0.05]"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["-i", "nonsense"], "argument -i/--interface: invalid choice: 'nonsense'"),
    (["-b", "fast"], "argument -b/--bitrate: invalid int value: 'fast'"),
    (["--timeout-cycles", "0.5"], "timeout_cycles = 0.5 must be finite and >= 1"),
    (["-i", "virtual", "--bus-kwargs", "receive_own_messages=maybe"],
     "--bus-kwargs: receive_own_messages = 'maybe' must be true, false, yes, no, 1 or 0"),
    (["-i", "virtual", "--bus-kwargs", "rx_queue_size"],
     "argument --bus-kwargs: 'rx_queue_size' is not KEY=VALUE"),
])
def test_bad_flag_exits_2_with_one_line(flags, expected, capsys):
    assert main(flags) == 2
    assert expected in one_line_error(capsys)


def test_socketcan_that_cannot_open_exits_3_with_the_interface_message(capsys):
    # this kernel has no CAN: a real failure of the real interface
    assert main(["-i", "socketcan", "-c", "vcan0"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("sbw-ecu: error: cannot open CAN bus interface=socketcan "
                              "channel=vcan0: ")
    assert len(err[-1]) > len("sbw-ecu: error: cannot open CAN bus interface=socketcan "
                              "channel=vcan0: ")


def test_socketcan_is_the_default_interface(capsys):
    assert main(["--channel", "vcan0"]) == 3
    assert "bus interface=socketcan (default) channel=vcan0" in capsys.readouterr().err


def test_bus_load_past_100_percent_is_refused(capsys, channel):
    assert main(["-i", "virtual", "-c", channel, "--period", "0.001"]) == 2
    line = one_line_error(capsys)
    assert "bus load 178.2 %" in line and "exceeds the limit 100 %" in line


def test_bus_load_past_50_percent_warns_and_runs(capsys, channel):
    argv = ["-i", "virtual", "-c", channel, "-b", "500000", "--period", "0.002",
            "--duration", "0.01"]
    assert main(argv, clock=FakeClock()) == 0
    assert "warning: bus load 97.2 % (3600 frames/s" in capsys.readouterr().err


def test_runs_prints_its_configuration_and_sends_every_period(capsys, channel):
    with can.Bus(interface="virtual", channel=channel) as tester:
        assert main(["-i", "virtual", "-c", channel, "--duration", "0.05"],
                    clock=FakeClock()) == 0
        frames = []
        while (message := tester.recv(timeout=0)) is not None:
            frames.append(message.arbitration_id)
    assert frames == [0x200, 0x201, 0x202, 0x203, 0x210, 0x211] * 5
    err = capsys.readouterr().err
    assert f"dbc={DEFAULT_DBC_PATH}" in err and "period=0.01 s" in err
    assert f"bus interface=virtual (flag) channel={channel}" in err
    assert "bus load 32.4 %" in err and "stopped: ticks=5 overruns=0" in err
    assert "timeouts=5" in err                     # no plant on the bus


def test_no_flags_honour_the_can_environment(monkeypatch, capsys, channel):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    assert main(["--duration", "0.02"], clock=FakeClock()) == 0
    assert f"bus interface=virtual (python-can config) channel={channel}" in \
        capsys.readouterr().err


class SignallingClock(FakeClock):
    """Sends a signal to this process at the n-th wait, as a user pressing Ctrl-C would."""

    __slots__ = ("number", "at")

    def __init__(self, number: int, at: int) -> None:
        super().__init__()
        self.number, self.at = number, at

    def sleep_until(self, deadline_s, stop):
        if self.waits + 1 == self.at:
            os.kill(os.getpid(), self.number)
        return super().sleep_until(deadline_s, stop)


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_stop_cleanly_with_exit_0(number, capsys, channel):
    before = signal.getsignal(number)
    clock = SignallingClock(number, at=4)
    assert main(["-i", "virtual", "-c", channel], clock=clock) == 0
    assert clock.waits < 10
    assert "stopped: ticks=" in capsys.readouterr().err
    assert signal.getsignal(number) is before


def test_help_exits_0(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "--interface" in out and "--data-bitrate" in out and "--calibration" in out
