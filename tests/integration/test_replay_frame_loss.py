"""Frames lost on the bus (a CAN log with holes, as a real capture has them): the verdicts of
``sbw-ecu replay`` stay those of the lossless log, against the plant's truth.

Each sensor frame of a bus-lockstep capture is dropped with a seeded probability (the truth
frames stay: the replay scores against them).  A period without all four measurement frames is
coasted; the torque command of a coasted period is used when it arrived, and when it was lost
the prediction waits for the next command and runs on the interpolated torque
(:meth:`ecu.fdi.core.EcuCore._catch_up`; a period that lost only its torque frame is updated
with its measurement then).  Holding the last torque instead made a fault-free
random-steering drive confirm a damping fault: the held command lags the real one, and the lag
looks like a steering fault.  A gap longer than interpolation bridges (a 0.3-s hole in every
sensor message confirmed a steering-angle fault) re-anchors the state on the next measurement.
"""

from __future__ import annotations

import dataclasses
import random

import pytest

from ecu.calibration import load_calibration
from ecu.replay import replay
from plant.scenario import load_scenario
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwsim.buslockstep import run_bus_lockstep

PERIOD = 0.01
SENSOR_IDS = {"SasSteering": "100", "SasTorque": "101", "YrsYawRate": "110", "InsSideslip": "120",
              "InsSpeed": "121"}
ALL = tuple(SENSOR_IDS.values())


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


@pytest.fixture(scope="module")
def captures(tmp_path_factory):
    """bus.log of a 60-s fault-free random-steering drive and of paper-fig8, 10 ms."""
    logs = {}
    for name, duration in (("random-steer-no-fault", 60.0), ("paper-fig8", None)):
        out = tmp_path_factory.mktemp(name)
        scenario = load_scenario(name)
        if duration is not None:
            scenario = dataclasses.replace(scenario, duration_s=duration)
        run_bus_lockstep(scenario, PERIOD, out)
        logs[name] = out / "bus.log"
    return logs


def lossy(source, target, rate: float, ids: tuple[str, ...], seed: int) -> int:
    """Copy candump log ``source`` to ``target`` without each frame of ``ids`` with probability
    ``rate``; return the number dropped."""
    rng = random.Random(seed)
    dropped = 0
    with open(source) as lines, open(target, "w") as out:
        for line in lines:
            if line.split()[2].split("#")[0] in ids and rng.random() < rate:
                dropped += 1
                continue
            out.write(line)
    return dropped


def holed(source, target, start_s: float, end_s: float, ids: tuple[str, ...]) -> int:
    """Copy ``source`` to ``target`` without the frames of ``ids`` in ``[start_s, end_s)``."""
    dropped = 0
    with open(source) as lines, open(target, "w") as out:
        for line in lines:
            fields = line.split()
            if fields[2].split("#")[0] in ids and start_s <= float(fields[0][1:-1]) < end_s:
                dropped += 1
                continue
            out.write(line)
    return dropped


def _metrics(log, tmp_path, codec, name: str) -> dict:
    result = replay(log, tmp_path / name, codec, load_calibration())
    return result.metrics


@pytest.mark.parametrize(("rate", "ids", "seed"), [(0.10, ALL, 1), (0.10, ALL, 2), (0.34, ("101",), 1),
                                                   (0.34, ("110",), 1)])
def test_lost_frames_raise_no_false_alarm_on_a_fault_free_drive(captures, tmp_path, codec, rate, ids, seed):
    log = tmp_path / "lossy.log"
    dropped = lossy(captures["random-steer-no-fault"], log, rate, ids, seed)
    assert dropped > 0.8 * rate * len(ids) * 6000
    metrics = _metrics(log, tmp_path, codec, "out")
    assert metrics["false_alarms"] == 0, metrics["false_alarm_events"]
    assert metrics["non_ok_episodes"] == [], metrics["non_ok_episodes"]


@pytest.mark.parametrize(("rate", "ids"), [(0.10, ALL), (0.20, ("101",))])
def test_lost_frames_keep_the_decisions_of_the_lossless_log(captures, tmp_path, codec, rate, ids):
    clean = _metrics(captures["paper-fig8"], tmp_path, codec, "clean")["faults"][0]
    log = tmp_path / "lossy.log"
    lossy(captures["paper-fig8"], log, rate, ids, 1)
    metrics = _metrics(log, tmp_path, codec, "lossy")
    (fault,) = metrics["faults"]
    assert fault["target"] == "cornering_stiffness" and fault["detected"] and fault["isolated"]
    assert fault["detection_delay_s"] <= clean["detection_delay_s"] + 0.15, (fault, clean)
    assert fault["isolation_delay_s"] <= clean["isolation_delay_s"] + 0.3, (fault, clean)
    assert abs(fault["rmse_rel"] - clean["rmse_rel"]) < 0.05, (fault, clean)
    assert fault["wrong_confirmations"] == 0 and metrics["false_alarms"] == 0
    assert fault["clear_delay_s"] is not None and fault["clear_delay_s"] <= clean["clear_delay_s"] + 0.5


@pytest.mark.parametrize(("length_s", "ids"), [(0.3, ALL), (0.45, ALL), (0.3, ("101",)), (0.3, ("100", "110", "120"))])
def test_a_hole_in_the_log_raises_no_false_alarm(captures, tmp_path, codec, length_s, ids):
    log = tmp_path / "holed.log"
    assert holed(captures["random-steer-no-fault"], log, 30.0, 30.0 + length_s, ids) > 0
    metrics = _metrics(log, tmp_path, codec, "out")
    assert metrics["false_alarms"] == 0, metrics["false_alarm_events"]
    assert metrics["non_ok_episodes"] == [], metrics["non_ok_episodes"]


def test_a_hole_during_the_fault_keeps_it_confirmed(captures, tmp_path, codec):
    clean = _metrics(captures["paper-fig8"], tmp_path, codec, "clean")["faults"][0]
    log = tmp_path / "holed.log"
    holed(captures["paper-fig8"], log, 6.0, 6.3, ALL)
    (fault,) = _metrics(log, tmp_path, codec, "holed")["faults"]
    assert fault["isolated"] and fault["cycles"] == 1 and fault["flaps"] == 0, fault
    assert fault["isolation_delay_s"] == pytest.approx(clean["isolation_delay_s"], abs=0.05)


def duplicated(source, target, rate: float, seed: int, channel: str | None = None) -> int:
    """Copy ``source`` to ``target`` with each sensor frame followed, with probability ``rate``,
    by a byte-identical copy (on ``channel`` instead of the frame's own when given: a log of two
    interfaces on one bus); return the number of copies."""
    rng = random.Random(seed)
    copies = 0
    with open(source) as lines, open(target, "w") as out:
        for line in lines:
            out.write(line)
            fields = line.split()
            if fields[2].split("#")[0] in ALL and rng.random() < rate:
                if channel is not None:
                    fields[1] = channel
                out.write(" ".join(fields) + "\n")
                copies += 1
    return copies


def _diagnosis_frames(out) -> list[str]:
    """The EcuFaultStatus .. EcuVirtualSensors frames (ID#data) of a replay's ecu.log."""
    frames = [line.split()[2] for line in (out / "ecu.log").read_text().splitlines()]
    return [frame for frame in frames if frame.split("#")[0] in ("200", "201", "202", "203")]


@pytest.mark.parametrize(("rate", "channel"), [(1.0, None), (0.3, None), (1.0, "can1")])
def test_duplicated_frames_leave_every_verdict_of_the_clean_log(captures, tmp_path, codec, rate, channel):
    # CAN's double reception, a gateway loop or `candump any` on two interfaces of one bus: the
    # copies repeat their E2E counter, are counted (RxCounterErrors) and change nothing else
    replay(captures["paper-fig8"], tmp_path / "clean", codec, load_calibration())
    log = tmp_path / "duplicated.log"
    copies = duplicated(captures["paper-fig8"], log, rate, 1, channel)
    assert copies > 0.8 * rate * len(ALL) * 1400
    result = replay(log, tmp_path / "duplicated", codec, load_calibration())
    assert _diagnosis_frames(tmp_path / "duplicated") == _diagnosis_frames(tmp_path / "clean")
    (fault,) = result.metrics["faults"]
    assert fault["isolated"] and fault["cycles"] == 1 and result.metrics["false_alarms"] == 0, fault
