"""``sbw-plant`` through ``main([...])``: exit codes, one-line errors, frames, clean stop."""

from __future__ import annotations

import os
import signal
import uuid

import can
import can.util
import pytest

from plant.cli import main
from sbwbus.clock import FakeClock


@pytest.fixture(autouse=True)
def no_host_config(monkeypatch, tmp_path):
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr(can.util, "CONFIG_FILES", [str(tmp_path / "can.conf")])


@pytest.fixture
def channel():
    return f"test-cli-plant-{uuid.uuid4().hex}"


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("sbw-plant: error: ")
    return err[0]


def test_runs_the_scenario_and_sends_sensor_and_truth_frames(capsys, channel):
    with can.Bus(interface="virtual", channel=channel) as listener:
        argv = ["-i", "virtual", "-c", channel, "--scenario", "paper-fig8", "--truth",
                "--duration", "0.05"]
        assert main(argv, clock=FakeClock()) == 0
        frames = []
        while (message := listener.recv(timeout=0)) is not None:
            frames.append(message.arbitration_id)
    assert frames == [0x100, 0x101, 0x110, 0x120, 0x121, 0x500] * 6   # t = 0 .. 50 ms
    err = capsys.readouterr().err
    assert "scenario=paper-fig8" in err and "truth=on" in err and "period=0.01 s" in err
    assert "stopped: ticks=6 overruns=0" in err and "nan_frames=0" in err


def test_truth_is_off_by_default(channel):
    with can.Bus(interface="virtual", channel=channel) as listener:
        assert main(["-i", "virtual", "-c", channel, "--scenario", "paper-fig8",
                     "--duration", "0.01"], clock=FakeClock()) == 0
        ids = set()
        while (message := listener.recv(timeout=0)) is not None:
            ids.add(message.arbitration_id)
    assert 0x500 not in ids and 0x100 in ids


def test_unknown_scenario_exits_2_naming_it(capsys):
    assert main(["--scenario", "no-such-drive"]) == 2
    assert "unknown scenario 'no-such-drive'" in one_line_error(capsys)


def test_bad_scenario_file_exits_2_naming_file_and_key(tmp_path, capsys):
    bad = tmp_path / "drive.toml"
    bad.write_text('name = "x"\nduration = -1.0\nspeed = 7.0\n[excitation]\nkind = "sines"\n')
    assert main(["--scenario", str(bad)]) == 2
    line = one_line_error(capsys)
    assert "drive.toml" in line and "duration" in line


@pytest.mark.parametrize("flags, expected", [
    ([], "the following arguments are required: --scenario"),
    (["--scenario", "paper-fig8", "--seed", "-1"], "argument --seed: must be an integer >= 0"),
    (["--scenario", "paper-fig8", "--period", "nan"], "argument --period"),
    (["--scenario", "paper-fig8", "--duration", "1e308"], "argument --duration: must be at most"),
    (["--scenario", "paper-fig8", "-i", "virtual", "--bus-kwargs", "receive_own_messages=maybe"],
     "--bus-kwargs: receive_own_messages = 'maybe' must be true, false, yes, no, 1 or 0"),
])
def test_bad_flag_exits_2(flags, expected, capsys):
    assert main(flags) == 2
    assert expected in one_line_error(capsys)


def test_bus_that_cannot_open_exits_3(capsys):
    assert main(["-c", "vcan0", "--scenario", "paper-fig8"]) == 3
    err = capsys.readouterr().err
    assert "interface=socketcan (default)" in err
    assert "error: cannot open CAN bus interface=socketcan channel=vcan0: " in err


def test_bus_load_refused(capsys, channel):
    assert main(["-i", "virtual", "-c", channel, "--scenario", "paper-fig8", "--period",
                 "0.001", "-b", "125000"]) == 2
    assert "exceeds the limit 100 %" in one_line_error(capsys)


def test_sigterm_stops_cleanly(capsys, channel):
    class Clock(FakeClock):
        __slots__ = ()

        def sleep_until(self, deadline_s, stop):
            if self.waits == 2:
                os.kill(os.getpid(), signal.SIGTERM)
            return super().sleep_until(deadline_s, stop)

    assert main(["-i", "virtual", "-c", channel, "--scenario", "paper-fig8"],
                clock=Clock()) == 0
    assert "stopped: ticks=" in capsys.readouterr().err
