"""Component tests of the ECU app on a python-can virtual bus, driven by a FakeClock.

Each bad-input case asserts what the ECU reports on the bus (EcuFaultStatus flags and
observer status, EcuHealth / EcuRxErrors counters), then that it recovers by itself once good
frames return.  The test plays the sensors (SAS, YRS, INS) and the tester on the same channel.
"""

from __future__ import annotations

import copy
import math
import uuid

import can
import pytest

from ecu.app import EcuApp, EcuAppConfig
from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore, EcuOutputs, ObserverStatus
from ecu.inputs import REQUIRED_SIGNALS
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from sbwbus.clock import FakeClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.e2e import E2EChecker, E2EProtector, e2e_crc

PERIOD = 0.01
HOLDING = ObserverStatus.HOLDING
GOOD = {"SasSteering": (0.0, 0.0), "SasTorque": (0.0,), "YrsYawRate": (0.0,),
        "InsSideslip": (0.0, 1), "InsSpeed": (7.0,)}


@pytest.fixture(scope="module")
def codec():
    return load_database(DEFAULT_DBC_PATH)


@pytest.fixture(scope="module")
def core_template():
    return EcuCore(load_calibration().with_period(PERIOD))    # the design takes ~1 s: once


@pytest.fixture
def core(core_template):
    return copy.deepcopy(core_template)


class WrappedCore:
    """Delegates to a real core; subclasses change what the app sees."""

    def __init__(self, core) -> None:
        self.core = core

    def step(self, inputs):
        return self.core.step(inputs)


class Bench:
    """Sensors + ECU + tester on one virtual channel, one FakeClock."""

    def __init__(self, codec, core) -> None:
        channel = f"test-rx-{uuid.uuid4().hex}"
        self.codec = codec
        self.sensors = can.Bus(interface="virtual", channel=channel)
        self.tester = can.Bus(interface="virtual", channel=channel)
        self.ecu_bus = can.Bus(interface="virtual", channel=channel)
        self.app = EcuApp(self.ecu_bus, codec, core)
        self.clock = FakeClock()
        self.k = 0
        self.protectors = {name: E2EProtector(codec[name]) for name in REQUIRED_SIGNALS}
        self.checkers = {name: E2EChecker() for name in
                         ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors")}

    def close(self) -> None:
        for bus in (self.sensors, self.tester, self.ecu_bus):
            bus.shutdown()

    def send(self, name: str, data: bytes | None = None, **flags) -> None:
        """Send ``name`` with good values (next counter) unless ``data`` is given."""
        if data is None:
            data = self.protectors[name].protect(GOOD[name])
        self.sensors.send(can.Message(arbitration_id=self.codec[name].frame_id, data=data,
                                      is_extended_id=False, **flags))

    def send_good(self, skip: tuple[str, ...] = ()) -> None:
        for name in REQUIRED_SIGNALS:
            if name not in skip:
                self.send(name)

    def tick(self) -> dict[str, dict]:
        """One ECU period; return the decoded ECU frames (E2E checked)."""
        t = self.k * PERIOD
        self.clock.set(t)
        self.app.tick(self.k, self.clock.now())
        self.k += 1
        frames = {}
        while (message := self.tester.recv(timeout=0)) is not None:
            codec = self.codec.by_frame_id.get(message.arbitration_id)
            if codec is None or "SBW_ECU" not in codec.senders:
                continue
            if codec.protected:
                values, counter, crc_ok = codec.decode_protected(bytes(message.data))
                assert self.checkers[codec.name].check(counter, crc_ok).valid
            else:
                values = codec.decode(bytes(message.data))
            frames[codec.name] = codec.as_dict(values)
        assert set(frames) == {"EcuFaultStatus", "EcuSensorFault", "EcuParamFault",
                               "EcuVirtualSensors", "EcuHealth", "EcuRxErrors"}
        return frames

    def good_tick(self, skip: tuple[str, ...] = ()) -> dict[str, dict]:
        self.send_good(skip)
        return self.tick()


@pytest.fixture
def bench(codec, core):
    bench = Bench(codec, core)
    yield bench
    bench.close()


def status(frames):
    return frames["EcuFaultStatus"]


def test_good_frames_give_valid_inputs_and_clean_reports(bench):
    for _ in range(5):
        frames = bench.good_tick()
    assert bench.app.last_inputs.valid
    assert status(frames)["ObserverStatus"] != HOLDING
    assert all(value == 0 for key, value in status(frames).items()
               if key.endswith(("Timeout", "CrcError", "CounterError")))
    assert set(frames["EcuHealth"].values()) == {0} and set(frames["EcuRxErrors"].values()) == {0}
    assert bench.app.receiver.counters.frames == 25


def test_nothing_received_times_out_every_input_and_holds(bench):
    frames = [bench.tick() for _ in range(5)]
    assert all(status(f)["ObserverStatus"] == HOLDING for f in frames)
    assert status(frames[3])["SasSteeringTimeout"] == 0        # 30 ms: not yet
    assert all(status(frames[4])[f"{name}Timeout"] == 1 for name in REQUIRED_SIGNALS)
    assert frames[4]["EcuHealth"]["RxTimeouts"] == 5


def test_virtual_sensors_carry_the_readings_and_are_not_available_without_inputs(bench):
    bench.protectors["YrsYawRate"] = E2EProtector(bench.codec["YrsYawRate"])
    for _ in range(3):
        bench.send_good(skip=("YrsYawRate",))
        bench.send("YrsYawRate", bench.protectors["YrsYawRate"].protect((0.125,)))
        virtual = bench.tick()["EcuVirtualSensors"]
    assert virtual["YawRateQualifier"] == virtual["SteerAngleQualifier"] == 0      # measured
    assert virtual["YawRateCorrected"] == pytest.approx(0.125) and virtual["SteerAngleCorrected"] == 0.0
    frames = [bench.tick() for _ in range(5)]                                      # nothing arrives
    assert all(f["EcuVirtualSensors"]["YawRateQualifier"] == 2 for f in frames)   # not available
    assert all(f["EcuVirtualSensors"]["SideslipEstValid"] == 0 for f in frames)
    assert frames[-1]["EcuVirtualSensors"]["YawRateCorrected"] == 0.0


def test_stale_message_times_out_after_the_configured_cycles_then_recovers(bench):
    bench.good_tick()
    frames = [bench.good_tick(skip=("YrsYawRate",)) for _ in range(4)]
    # last good yaw-rate frame at tick 0; 3 cycles = 30 ms tolerated, flagged at 40 ms
    assert [status(f)["YrsYawRateTimeout"] for f in frames] == [0, 0, 0, 1]
    assert [status(f)["ObserverStatus"] == HOLDING for f in frames] == [False] * 3 + [True]
    assert frames[3]["EcuHealth"]["RxTimeouts"] == 1
    assert bench.app.last_inputs.valid is False
    frames = bench.good_tick()           # the counter jumped: INITIAL after the timeout reset
    assert status(frames)["YrsYawRateTimeout"] == 0
    assert status(frames)["ObserverStatus"] != HOLDING
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 0
    assert frames["EcuHealth"]["RxTimeouts"] == 1


def test_wrong_dlc_is_counted_and_sustained_it_times_out_then_recovers(bench, codec):
    bench.good_tick()
    bench.send_good(skip=("SasSteering",))
    bench.send("SasSteering", data=bytes(7))
    frames = bench.tick()
    assert frames["EcuRxErrors"]["RxBadDlc"] == 1
    assert status(frames)["ObserverStatus"] != HOLDING          # one frame: within timeout
    for _ in range(3):
        bench.send_good(skip=("SasSteering",))
        bench.send("SasSteering", data=bytes(8) + b"\x00")      # 9 bytes: wrong too
        frames = bench.tick()
    assert frames["EcuRxErrors"]["RxBadDlc"] == 4
    assert status(frames)["SasSteeringTimeout"] == 1
    assert status(frames)["ObserverStatus"] == HOLDING
    frames = bench.good_tick()
    assert status(frames)["SasSteeringTimeout"] == 0
    assert status(frames)["ObserverStatus"] != HOLDING
    assert frames["EcuRxErrors"]["RxBadDlc"] == 4


def test_remote_frame_of_a_known_id_counts_as_bad_dlc(bench):
    bench.send_good()
    bench.sensors.send(can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=8,
                                   is_extended_id=False))
    assert bench.tick()["EcuRxErrors"]["RxBadDlc"] == 1


def test_unknown_ids_are_counted_and_do_not_disturb(bench):
    bench.good_tick()
    for frame_id, extended in ((0x7FF, False), (0x123, False), (0x100, True)):
        bench.sensors.send(can.Message(arbitration_id=frame_id, data=bytes(8),
                                       is_extended_id=extended))
    frames = bench.good_tick()
    assert frames["EcuRxErrors"]["RxUnknownIds"] == 3
    assert status(frames)["ObserverStatus"] != HOLDING
    assert bench.app.last_inputs.valid
    frames = bench.good_tick()
    assert frames["EcuRxErrors"]["RxUnknownIds"] == 3


def test_dbc_frames_for_other_nodes_are_ignored_not_unknown(bench, codec):
    truth = codec["PlantTruth"]
    bench.sensors.send(can.Message(arbitration_id=truth.frame_id,
                                   data=truth.encode((0.0, 0.0, 0.0, 0.0)),
                                   is_extended_id=False))
    frames = bench.good_tick()
    assert frames["EcuRxErrors"]["RxUnknownIds"] == 0
    assert bench.app.receiver.counters.not_for_ecu == 1


def corrupt_crc(data: bytes) -> bytes:
    return bytes([data[0] ^ 0x5A]) + data[1:]


def test_bad_crc_debounced_into_a_flag_that_clears_by_itself(bench):
    bench.good_tick()
    bench.send_good(skip=("InsSpeed",))
    bench.send("InsSpeed", data=corrupt_crc(bench.protectors["InsSpeed"].protect((7.0,))))
    frames = bench.tick()
    assert frames["EcuRxErrors"]["RxBadCrc"] == 1
    assert status(frames)["InsSpeedCrcError"] == 0              # one bad frame is tolerated
    assert status(frames)["ObserverStatus"] != HOLDING
    flags, holding = [], []
    for _ in range(2):
        bench.send_good(skip=("InsSpeed",))
        bench.send("InsSpeed", data=corrupt_crc(bench.protectors["InsSpeed"].protect((7.0,))))
        frames = bench.tick()
    assert frames["EcuRxErrors"]["RxBadCrc"] == 3
    assert status(frames)["InsSpeedCrcError"] == 1
    assert status(frames)["ObserverStatus"] == HOLDING
    for _ in range(5):
        frames = bench.good_tick()
        flags.append(status(frames)["InsSpeedCrcError"])
        holding.append(status(frames)["ObserverStatus"] == HOLDING)
    assert flags == [1, 1, 1, 0, 0]                             # four good frames clear it
    assert holding == [True, True, True, False, False]
    assert frames["EcuRxErrors"]["RxBadCrc"] == 3
    # a bad CRC leaves the E2E reference: the first good frame is 4 counts on (> 3), one
    # counter error, tolerated by the counter flag's debounce
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 1
    assert status(frames)["InsSpeedCounterError"] == 0


def test_duplicated_frames_are_counted_and_dropped_without_a_flag(bench):
    # every frame twice, byte for byte (CAN double reception, a gateway, a two-interface log):
    # the copies are stale data, counted, never a counter fault that would hold the diagnosis
    bench.good_tick()
    periods = 20
    for k in range(periods):
        for name in REQUIRED_SIGNALS:
            data = bench.protectors[name].protect(GOOD[name])
            bench.send(name, data=data)
            bench.send(name, data=data)
        frames = bench.tick()
        assert not any(v for key, v in status(frames).items() if key.endswith("Error")), k
        assert status(frames)["ObserverStatus"] != HOLDING, k
        assert bench.app.last_inputs.valid and bench.app.last_inputs.fresh, k
    assert frames["EcuRxErrors"]["RxCounterErrors"] == periods * len(REQUIRED_SIGNALS)
    assert frames["EcuRxErrors"]["RxBadCrc"] == 0


def test_repeated_counter_with_other_data_is_dropped(bench):
    bench.good_tick()
    protector = bench.protectors["YrsYawRate"]
    bench.send_good(skip=("YrsYawRate",))
    bench.send("YrsYawRate", data=protector.protect((0.0,)))
    protector.counter = (protector.counter - 1) % 15            # resend the last counter ...
    bench.send("YrsYawRate", data=protector.protect((0.3,)))    # ... with a new value
    frames = bench.tick()
    assert bench.app.last_inputs.yaw_rate_rad_per_s == 0.0      # the copy's value is not used
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 1
    assert status(frames)["YrsYawRateCounterError"] == 0


def test_frozen_sender_times_out_and_stays_timed_out(bench):
    # a sender stuck on one frame: every period the same bytes.  The copies never refresh the
    # timeout, and after the timeout reset the E2E reference the next copy is still a copy
    # (not a fresh INITIAL frame): the flag stays set, it does not flap
    bench.good_tick()
    frozen = bench.protectors["SasTorque"].protect(GOOD["SasTorque"])
    bench.send_good(skip=("SasTorque",))
    bench.send("SasTorque", data=frozen)
    bench.tick()
    timeouts = []
    for _ in range(12):
        bench.send_good(skip=("SasTorque",))
        bench.send("SasTorque", data=frozen)
        frames = bench.tick()
        timeouts.append(status(frames)["SasTorqueTimeout"])
        assert status(frames)["SasTorqueCounterError"] == 0
    assert timeouts == [0, 0, 0] + [1] * 9                       # > 3 cycles of 10 ms, then held
    assert status(frames)["ObserverStatus"] == HOLDING
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 12
    for _ in range(2):
        frames = bench.good_tick()                              # the sender moves on
    assert status(frames)["SasTorqueTimeout"] == 0
    assert status(frames)["ObserverStatus"] != HOLDING


def test_jumping_counter_is_counted_flagged_and_recovers(bench):
    bench.good_tick()
    protector = bench.protectors["YrsYawRate"]
    bench.send_good(skip=("YrsYawRate",))
    protector.counter = (protector.counter + 5) % 15            # 5 frames "lost": too many
    bench.send("YrsYawRate")
    frames = bench.tick()
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 1
    assert status(frames)["YrsYawRateCounterError"] == 0        # debounced
    bench.send_good(skip=("YrsYawRate",))
    protector.counter = (protector.counter + 7) % 15
    bench.send("YrsYawRate")
    frames = bench.tick()
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 2
    assert status(frames)["YrsYawRateCounterError"] == 1
    assert status(frames)["ObserverStatus"] == HOLDING
    for _ in range(4):
        frames = bench.good_tick()
    assert status(frames)["YrsYawRateCounterError"] == 0
    assert status(frames)["ObserverStatus"] != HOLDING
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 2


def test_small_counter_gap_is_accepted(bench):
    bench.good_tick()
    bench.protectors["InsSideslip"].counter += 2                 # 2 frames lost: OK_SOME_LOST
    frames = bench.good_tick()
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 0
    assert bench.app.last_inputs.valid


def test_error_frames_are_counted_and_do_not_disturb(bench):
    bench.good_tick()
    for _ in range(3):
        bench.sensors.send(can.Message(is_error_frame=True))
    frames = bench.good_tick()
    assert frames["EcuHealth"]["RxErrorFrames"] == 3
    assert status(frames)["ObserverStatus"] != HOLDING
    assert bench.good_tick()["EcuHealth"]["RxErrorFrames"] == 3


def out_of_range_steering(codec) -> bytes:
    """SasSteering with SteerAngle raw 0x7FFF = 0.819 rad > 0.8 rad, good E2E."""
    sas = codec["SasSteering"]
    data = bytearray(sas.encode((0.0, 0.0)))
    data[2:4] = (0x7FFF).to_bytes(2, "little")
    return bytes(data)


def protect_raw(codec, name, payload: bytes, protector: E2EProtector) -> bytes:
    """E2E-protect an already packed payload (a value the encoder would have saturated)."""
    message = codec[name]
    values = message.decode(payload)
    data = bytearray(protector.protect([0.0] * len(values)))
    data[2:] = payload[2:]
    crc_byte = message.e2e.crc_byte
    body = bytes(b for i, b in enumerate(data) if i != crc_byte)
    data[crc_byte] = e2e_crc(message.data_id, body)
    return bytes(data)


def test_out_of_range_value_is_discarded_counted_and_sustained_times_out(bench, codec):
    bench.good_tick()
    for _ in range(4):
        bench.send_good(skip=("SasSteering",))
        data = protect_raw(codec, "SasSteering", out_of_range_steering(codec),
                           bench.protectors["SasSteering"])
        assert codec["SasSteering"].decode_protected(data)[2]          # CRC is good
        bench.send("SasSteering", data=data)
        frames = bench.tick()
    assert bench.app.receiver.counters.invalid_values == 4
    assert frames["EcuRxErrors"]["RxBadCrc"] == 0
    assert frames["EcuRxErrors"]["RxCounterErrors"] == 0
    assert status(frames)["SasSteeringTimeout"] == 1
    assert status(frames)["ObserverStatus"] == HOLDING
    frames = bench.good_tick()
    assert status(frames)["SasSteeringTimeout"] == 0
    assert status(frames)["ObserverStatus"] != HOLDING


def test_sideslip_invalid_holds_without_a_comm_fault(bench):
    bench.good_tick()
    for _ in range(3):
        bench.send_good(skip=("InsSideslip",))
        bench.send("InsSideslip", data=bench.protectors["InsSideslip"].protect((0.0, 0)))
        frames = bench.tick()
        assert status(frames)["ObserverStatus"] == HOLDING
        assert not any(v for k, v in status(frames).items() if k.startswith("InsSideslip"))
    assert status(bench.good_tick())["ObserverStatus"] != HOLDING


def test_observer_holds_its_decisions_while_inputs_are_invalid(codec, core):
    class RecordingCore(WrappedCore):
        seen: list[bool] = []

        def step(self, inputs):
            self.seen.append(inputs.valid)
            return super().step(inputs)

    core = RecordingCore(core)
    bench = Bench(codec, core)
    try:
        for _ in range(3):
            bench.good_tick()
        for _ in range(6):
            frames = bench.good_tick(skip=("SasTorque",))
        for _ in range(3):
            frames = bench.good_tick()
    finally:
        bench.close()
    assert core.seen == [True] * 6 + [False] * 3 + [True] * 3
    assert status(frames)["ObserverStatus"] != HOLDING
    assert frames["EcuHealth"]["RxTimeouts"] == 1


def test_nan_magnitude_never_reaches_the_bus(codec, core):
    class NanCore(WrappedCore):
        def step(self, inputs):
            out = super().step(inputs)
            return EcuOutputs(out.states, {name: math.nan for name in FAULT_NAMES},
                              out.candidates, out.observer_status, out.estimated_state,
                              out.detected)

    bench = Bench(codec, NanCore(core))
    try:
        bench.send_good()
        bench.app.tick(0, 0.0)
        names = []
        while (message := bench.tester.recv(timeout=0)) is not None:
            names.append(codec.by_frame_id[message.arbitration_id].name)
    finally:
        bench.close()
    assert "EcuSensorFault" not in names and "EcuParamFault" not in names
    assert {"EcuFaultStatus", "EcuHealth", "EcuRxErrors"} <= set(names)
    assert bench.app.encoder.nan_frames == 2


def test_fault_states_and_loop_stats_are_encoded(codec, core):
    class FixedCore(WrappedCore):
        def step(self, inputs):
            super().step(inputs)
            states = dict.fromkeys(FAULT_NAMES, FaultState.OK)
            states["cornering_stiffness"] = FaultState.NOT_ISOLABLE
            states["damping"] = FaultState.NOT_ISOLABLE
            return EcuOutputs(states, {"yaw_rate_sensor": 9.0, "steering_angle_sensor": -0.05,
                                       "cornering_stiffness": -750.0, "damping": 0.0},
                              ("cornering_stiffness", "damping"), ObserverStatus.SLIDING,
                              (0.0,) * 4, True)

    bench = Bench(codec, FixedCore(core))
    bench.app.stats.overruns = 70000
    bench.app.stats.worst_exec_s = 0.000321
    try:
        frames = bench.good_tick()
    finally:
        bench.close()
    assert status(frames)["FaultStateCaf"] == 3 and status(frames)["FaultStateRs"] == 3
    assert status(frames)["NotIsolableMask"] == 0b1100
    assert frames["EcuSensorFault"]["YrsFaultEst"] == pytest.approx(1.6)   # saturated
    assert frames["EcuSensorFault"]["SasFaultEst"] == pytest.approx(-0.05)
    assert frames["EcuParamFault"]["DeltaCafEst"] == pytest.approx(-750.0)
    assert frames["EcuHealth"]["LoopOverruns"] == 65535                    # saturated
    assert frames["EcuHealth"]["WorstExecTime"] == pytest.approx(0.000321)


def test_drain_is_bounded_and_leaves_the_rest_for_the_next_tick(codec, core):
    bench = Bench(codec, core)
    bench.app = EcuApp(bench.ecu_bus, codec, core, EcuAppConfig(max_frames_per_tick=8))
    try:
        for _ in range(20):
            bench.sensors.send(can.Message(arbitration_id=0x7F0, data=bytes(8),
                                           is_extended_id=False))
        assert bench.app.drain(0.0) == 8
        assert bench.app.drain_limit_hits == 1
        assert bench.app.drain(0.0) == 8
        assert bench.app.drain(0.0) == 4
        assert bench.app.receiver.counters.unknown_ids == 20
    finally:
        bench.close()
