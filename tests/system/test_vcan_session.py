"""One ECU session on vcan0: bench configuration, crafted frames, floods, link down/up, the
plant killed and restarted, SIGTERM.

``sbw-ecu`` takes ~50 s to start under TCG (more on a busy host), so one ECU serves every test
of this module, in file order; each test first checks that it is still the process the fixture
started (alive, one "running on" line).  A second ECU, configured by a ``~/.canrc``, starts at
the same time (the two vCPUs run both start-ups side by side)::

    candump -L -D -d -r 8388608 vcan0 > session.log          (and vcan1 > canrc.log)
    CAN_INTERFACE=socketcan CAN_CHANNEL=vcan0 sbw-ecu --timeout-cycles 25   # stopped by SIGTERM
    HOME=<share>/bench-home sbw-ecu --duration 3              # ~/.canrc: socketcan, vcan1
    sbw-plant --channel vcan0 --scenario no-fault-60s --duration 900   # from the flood test on

- bench configuration: no bus flag, the ``CAN_*`` environment resp. ``~/.canrc`` pick the bus
  (python-can 4.6 reads ``~/can.conf``, ``/etc/can.conf``, ``~/.can``, ``~/.canrc``;
  ``CAN_CONFIG`` is JSON in the environment, not a file; the guest's root is read-only, so
  ``HOME`` points into the share).  The file names a second interface, vcan1, created for the
  test: its frames there prove the channel came from the file;
- crafted frames, before the plant starts: the test's frames are the only non-ECU frames on
  vcan0 (checked in the capture), so every counter has an exact expected value after each
  step, as the component tests (``tests/component/test_app_ecu_rx.py``) predict.  E2E frames are built on
  the host (CRC with :func:`sbwbus.e2e.e2e_crc`, counter in the low nibble of byte 1) and
  cross-checked with cantools;  the repeated counter is one ``cangen -n 2`` (two identical
  frames back to back from one process: no race with the input timeout);
- the link goes down and up twice with the ECU idle (no plant);
- then the plant runs and the abuse begins.  Timing in the guest is ~20x slower than on a host,
  so the tests check behaviour (flags set, counted, cleared by themselves) with bounded waits
  and derive the timeout bound from the ECU's own rules, which do not depend on its speed.

``--timeout-cycles 25`` (250 ms): under TCG on a busy 2-core host the plant skips up to ~2/3 of
its slots and its worst tick takes ~190 ms (measured), so with the default 30 ms the ECU times
the inputs out spontaneously many times a second (correctly: see the fig8 report) and every
timeout restarts the observer's 3 s settling: "observer sliding again" would never be reached.
250 ms is above the plant's measured worst tick; the link outage (1 s) and the killed plant
still time out, and the timeout bound is derived from the configured value.
"""

from __future__ import annotations

import dataclasses
import math
import re
import signal
from pathlib import Path

import pytest

from tests.system.helpers import (INPUTS, OBSERVER_HOLDING, OBSERVER_SLIDING,
                                  STARTUP_TIMEOUT_S, Capture, Product, Sample,
                                  cansend_arg, comm_flags, e2e_frame, guest_time, message,
                                  rx_counters, start_capture, yaw_rate_payload)
from tests.vm import VcanVirtualMachine
from tests.vm.process import GuestProcess

ECU_ARGV = ["sbw-ecu", "--timeout-cycles", "25"]
ECU_ENV = {"CAN_INTERFACE": "socketcan", "CAN_CHANNEL": "vcan0"}
CANRC_DURATION_S = 3.0
CANRC_ARGV = ["sbw-ecu", "--duration", f"{CANRC_DURATION_S:g}"]
PLANT_ARGV = ["sbw-plant", "--channel", "vcan0", "--scenario", "no-fault-60s",
              "--duration", "900"]
ECU_IDS = {message(name).frame_id for name in ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault",
                                                "EcuVirtualSensors", "EcuHealth", "EcuRxErrors")}
#: Random IDs, lengths and data as fast as possible; 20000 frames take ~1-2 s in the guest.
RANDOM_FLOOD = ["cangen", "vcan0", "-g", "0", "-I", "r", "-L", "r", "-D", "r", "-n", "20000"]
#: Random data on the yaw-rate ID; killed once the ECU flags it (-n: hard bound ~20 s).
CRC_FLOOD = ["cangen", "vcan0", "-g", "0", "-I", "110", "-L", "8", "-D", "r", "-n", "500000"]
#: Random lengths on the steering ID: wrong DLCs.
DLC_FLOOD = ["cangen", "vcan0", "-g", "0", "-I", "100", "-L", "r", "-D", "r", "-n", "10000"]
LINK_CYCLES = 3
IDLE_LINK_CYCLES = 2


@dataclasses.dataclass
class Session:
    vm: VcanVirtualMachine
    ecu: Product
    canrc: Product
    capture: Capture
    canrc_capture: Capture
    home: Path
    plant: Product | None = None
    link_cycles: int = 0

    def check_ecu(self) -> None:
        """The ECU of the fixture is alive and was never restarted."""
        assert self.ecu.alive(), f"the session's sbw-ecu died\n{self.ecu.tail()}"
        assert self.ecu.stderr().count("running on ") == 1, self.ecu.tail()
        cmdline = self.vm.read_guest_file(f"/proc/{self.ecu.proc.pid}/cmdline")
        assert "sbw-ecu" in cmdline, cmdline

    def start_plant(self, name: str = "session-plant") -> float:
        """Start the plant (``wait_running``); return the guest time before the start."""
        before = guest_time(self.vm)
        self.plant = Product(self.vm, PLANT_ARGV, name)
        self.plant.wait_running()
        return before

    def fed(self, since: float, timeout: float = 120.0, what: str = "") -> Sample:
        """The first EcuFaultStatus after ``since`` with no comm-fault flag and the observer
        not holding: the ECU is fed by the plant again."""
        return self.capture.wait_for_frame(
            "EcuFaultStatus",
            lambda v: not comm_flags(v) and v["ObserverStatus"] != OBSERVER_HOLDING,
            since=since, timeout=timeout, what=what or "EcuFaultStatus without comm flags",
            details=lambda: f"{self.ecu.tail()}\n{self.plant.tail() if self.plant else ''}",
            sender=self.ecu)

    def with_plant(self) -> None:
        """Start the plant unless it was; wait until it feeds the ECU."""
        self.check_ecu()
        if self.plant is None:
            since = self.start_plant()
            self.fed(since, what="the ECU fed by the plant")


@pytest.fixture(scope="module")
def session(vcan_vm: VcanVirtualMachine, vcan_report):
    vm = vcan_vm
    vm.run("ip link add dev vcan1 type vcan && ip link set vcan1 up", timeout=30, check=True)
    products: list[Product] = []
    dumps: list[GuestProcess] = []
    state = None
    try:
        home = vm.shared_dir / "bench-home"
        home.mkdir(exist_ok=True)
        (home / ".canrc").write_text("[default]\ninterface = socketcan\nchannel = vcan1\n")
        capture = Capture(vm.shared_dir / "session.log")
        canrc_capture = Capture(vm.shared_dir / "canrc.log")
        dumps.append(start_capture(vm, capture.path, "vcan0"))
        dumps.append(start_capture(vm, canrc_capture.path, "vcan1"))
        ecu = Product(vm, ECU_ARGV, "session-ecu", env=ECU_ENV)
        products.append(ecu)
        canrc = Product(vm, CANRC_ARGV, "canrc-ecu", env={"HOME": str(home)})
        products.append(canrc)
        ecu.wait_running()
        state = Session(vm, ecu, canrc, capture, canrc_capture, home)
        vcan_report("session start-up", f"sbw-ecu running after {ecu.startup_s:.0f} s "
                    "(two ECUs starting together)")
        yield state
    finally:
        if state is not None and state.plant is not None:
            products.append(state.plant)
        for product in products:
            product.kill_quietly()
        for dump in dumps:
            if dump.poll() is None:
                dump.terminate()
                dump.wait(30)
        vm.run("ip link del dev vcan1", timeout=30)


@pytest.fixture(scope="module")
def fed_session(session: Session) -> Session:
    """The session with the plant running and feeding the ECU (from the flood test on; a
    module fixture, so the per-test cleanup of ``vcan_guest`` leaves the plant running)."""
    session.with_plant()
    return session


def _latest(capture: Capture, name: str) -> dict:
    sample = capture.latest(name)
    assert sample is not None, f"no {name} captured"
    return sample.values


def test_can_environment_and_canrc_file_pick_the_bus(session, vcan_guest, vcan_report):
    ecu, canrc = session.ecu, session.canrc
    session.check_ecu()
    assert "bus interface=socketcan (python-can config) channel=vcan0" in ecu.stderr(), \
        ecu.tail()
    assert "running on socketcan channel 'vcan0'" in ecu.stderr()
    session.capture.wait_for_frame("EcuFaultStatus", since=0.0, timeout=60, sender=ecu,
                                   what="the env-configured ECU's frames on vcan0")
    assert canrc.proc.wait(STARTUP_TIMEOUT_S + 60) == 0, canrc.tail()
    err = canrc.stderr()
    assert "bus interface=socketcan (python-can config) channel=vcan1" in err, canrc.tail()
    assert "running on socketcan channel 'vcan1'" in err, canrc.tail()
    summary = canrc.summary()
    session.canrc_capture.refresh()
    assert session.canrc_capture.dropped == 0
    status = session.canrc_capture.of("EcuFaultStatus", refresh=False)
    assert summary["ticks"] > 0
    # one frame per tick (a refused one is counted in tx_errors); the env ECU's frames, had it
    # picked vcan1 too, would exceed the ticks
    assert summary["ticks"] - summary["tx_errors"] <= len(status) <= summary["ticks"]
    vcan_report("bench ~/.canrc", f"{len(status)} EcuFaultStatus on vcan1 "
                f"(ticks={summary['ticks']} overruns={summary['overruns']}) in --duration "
                f"{CANRC_DURATION_S:g} s; CAN_INTERFACE/CAN_CHANNEL ECU on vcan0")


def test_crafted_bad_frames_are_counted_in_ecu_rx_errors(session, vcan_guest, vcan_report):
    vm, ecu, capture = session.vm, session.ecu, session.capture
    session.check_ecu()
    assert session.plant is None, "the crafted frames need the quiet bus (before the plant)"
    capture.wait_for_frame("EcuFaultStatus",
                           lambda v: all(v[f"{name}Timeout"] for name in INPUTS),
                           timeout=120, what="the inputs timed out on the quiet bus",
                           sender=ecu)
    assert rx_counters(_latest(capture, "EcuRxErrors")) == (0, 0, 0, 0)

    yrs = message("YrsYawRate")
    good = e2e_frame("YrsYawRate", 3, yaw_rate_payload(0.05))
    decoded = yrs.decode(good, decode_choices=False)
    assert decoded["YawRate"] == pytest.approx(0.05) and decoded["YrsYawRateCounter"] == 3
    bad_crc = bytes([good[0] ^ 0xFF]) + good[1:]
    truth = message("PlantTruth").frame_id
    twice = f"cangen vcan0 -n 2 -g 0 -I {yrs.frame_id:03X} -L 8 -D {good.hex().upper()}"
    steps = [
        # (what, command, frames sent, expected (RxBadDlc, RxBadCrc, RxCounterErrors,
        #  RxUnknownIds))
        ("wrong DLC on YrsYawRate", "cansend vcan0 110#0102", 1, (1, 0, 0, 0)),
        ("bad E2E CRC on YrsYawRate",
         f"cansend vcan0 {cansend_arg(yrs.frame_id, bad_crc)}", 1, (1, 1, 0, 0)),
        ("a good YrsYawRate frame, then its counter repeated", twice, 2, (1, 1, 1, 0)),
        ("unknown standard ID 0x123", "cansend vcan0 123#00", 1, (1, 1, 1, 1)),
        ("extended ID 0x110",
         f"cansend vcan0 {cansend_arg(yrs.frame_id, good, extended=True)}", 1, (1, 1, 1, 2)),
        ("a DBC frame for another node (PlantTruth): ignored",
         f"cansend vcan0 {cansend_arg(truth, bytes(8))}", 1, (1, 1, 1, 2)),
        ("remote frame of YrsYawRate", "cansend vcan0 110#R", 1, (2, 1, 1, 2)),
    ]
    sent = 0
    previous = (0, 0, 0, 0)
    for what, command, count, expected in steps:
        before = guest_time(vm)
        vm.run(command, timeout=60, check=True)
        sent += count
        # the third EcuRxErrors frame after the send is from a tick that drained it
        after = capture.frames_after("EcuRxErrors", guest_time(vm), 3, timeout=60)
        assert rx_counters(after[-1].values) == expected, what
        seen = [rx_counters(s.values) for s in capture.samples("EcuRxErrors")
                if s.timestamp > before]
        assert all(previous <= c <= expected for c in seen), f"{what}: {sorted(set(seen))}"
        if "repeated" in what:                 # the good frame was accepted, its copy dropped: no flag
            capture.wait_for_frame("EcuFaultStatus", lambda v: v["YrsYawRateTimeout"] == 0,
                                   since=before, timeout=30, what="YrsYawRate accepted")
            flags = {f for s in capture.samples("EcuFaultStatus") if s.timestamp > before
                     for f in comm_flags(s.values) if f.startswith("YrsYawRate")}
            assert flags <= {"YrsYawRateTimeout"}, flags
        previous = expected
    capture.refresh()
    foreign = [f for f in capture.frames if f.is_extended_id or f.arbitration_id not in ECU_IDS]
    assert len(foreign) == sent, f"the bus was not quiet: {foreign[:10]}"
    vcan_report("crafted frames", f"{sent} frames -> RxBadDlc/RxBadCrc/RxCounterErrors/"
                f"RxUnknownIds = {steps[-1][3]} as predicted")


def _link_cycle(session: Session) -> tuple[float, float]:
    """``ip link set vcan0 down``, 1 s, ``up``: return (up time, delay until the ECU's next
    EcuFaultStatus)."""
    vm = session.vm
    vm.run(["ip", "link", "set", "vcan0", "down"], timeout=30, check=True)
    vm.run(["sleep", "1"], timeout=30)
    vm.run(["ip", "link", "set", "vcan0", "up"], timeout=30, check=True)
    up = guest_time(vm)
    session.link_cycles += 1
    session.check_ecu()
    first = session.capture.wait_for_frame("EcuFaultStatus", since=up, timeout=60,
                                           what="EcuFaultStatus after the link came up",
                                           sender=session.ecu)
    return up, first.timestamp - up


def test_link_down_then_up_with_no_plant_is_survived(session, vcan_guest, vcan_report):
    """The idle ECU mostly sleeps between ticks, so its receive call, not a send, meets the
    socket's ENETDOWN: before the fix in ecu/app.py it died here about every second cycle."""
    session.check_ecu()
    assert session.plant is None
    base = _latest(session.capture, "EcuHealth")
    resumed = [_link_cycle(session)[1] for _ in range(IDLE_LINK_CYCLES)]
    health = _latest(session.capture, "EcuHealth")
    # nothing to time out again: every input has been timed out since the start
    assert health["RxTimeouts"] == base["RxTimeouts"]
    vcan_report("link down/up, no plant", f"{IDLE_LINK_CYCLES} x 1 s survived, "
                f"EcuFaultStatus resumed {max(resumed):.2f} s after up at worst")


def test_floods_are_survived_counted_flagged_and_cleared(fed_session, vcan_guest, vcan_report):
    session = fed_session
    vm, capture = session.vm, session.capture
    session.check_ecu()
    start = guest_time(vm)
    base_rx = rx_counters(_latest(capture, "EcuRxErrors"))
    base_health = _latest(capture, "EcuHealth")

    result = vm.run(RANDOM_FLOOD, timeout=120)
    assert result.returncode == 0, result.stderr
    # random IDs include the ECU's own (0x200..0x211): frames of the flood, not of the ECU, so
    # no ECU frame stamped during it is used
    random_end = guest_time(vm)
    session.check_ecu()
    after_random = rx_counters(capture.wait_for_frame(
        "EcuRxErrors", lambda v: v["RxUnknownIds"] > base_rx[3], since=random_end, timeout=60,
        what="RxUnknownIds rising").values)

    crc_start = guest_time(vm)
    flood = vm.spawn(CRC_FLOOD, name="cangen-crc")
    try:
        flagged = capture.wait_for_frame(
            "EcuFaultStatus",
            lambda v: v["YrsYawRateCrcError"] or v["YrsYawRateCounterError"], since=crc_start,
            timeout=60, what="YrsYawRate CrcError/CounterError during the flood on 0x110")
    finally:
        flood.kill()
        flood.wait(30)
    session.check_ecu()

    result = vm.run(DLC_FLOOD, timeout=120)
    assert result.returncode == 0, result.stderr
    end = guest_time(vm)
    session.check_ecu()
    cleared = session.fed(since=end, what="the comm flags cleared after the floods")
    final_rx = rx_counters(_latest(capture, "EcuRxErrors"))
    final_health = _latest(capture, "EcuHealth")
    assert final_rx[0] > base_rx[0], f"RxBadDlc did not rise: {base_rx} -> {final_rx}"
    assert final_rx[1] > base_rx[1], f"RxBadCrc did not rise: {base_rx} -> {final_rx}"
    assert final_rx[3] > base_rx[3]
    assert final_health["LoopOverruns"] > base_health["LoopOverruns"]
    history = [rx_counters(s.values) for s in capture.samples("EcuRxErrors")
               if s.timestamp >= start and not start <= s.timestamp <= random_end]
    assert all(all(b >= a for a, b in zip(x, y)) for x, y in zip(history, history[1:])), \
        "an EcuRxErrors counter went down"
    session.check_ecu()
    delta = [b - a for a, b in zip(base_rx, final_rx)]
    vcan_report("flood", f"random 20000 frames -> RxUnknownIds +{after_random[3] - base_rx[3]}"
                f" in {random_end - start:.1f} s; flags "
                f"{comm_flags(flagged.values)} {flagged.timestamp - crc_start:.2f} s into the "
                f"0x110 flood; totals RxBadDlc/RxBadCrc/RxCounterErrors/RxUnknownIds +{delta}, "
                f"RxTimeouts +{final_health['RxTimeouts'] - base_health['RxTimeouts']}, "
                f"LoopOverruns +{final_health['LoopOverruns'] - base_health['LoopOverruns']}, "
                f"WorstExecTime {final_health['WorstExecTime'] * 1e3:.1f} ms (saturates at "
                f"65.5); flags clear {cleared.timestamp - end:.2f} s after the last flood")


def test_link_down_then_up_is_reported_and_survived(fed_session, vcan_guest, vcan_report):
    session = fed_session
    vm, capture = session.vm, session.capture
    session.check_ecu()
    session.fed(since=guest_time(vm), what="the ECU fed before the link goes down")
    base = _latest(capture, "EcuHealth")["RxTimeouts"]
    resumed = []
    for _ in range(LINK_CYCLES):
        up, delay = _link_cycle(session)
        resumed.append(delay)
    # every input timed out during each 1 s outage: the ECU's report of the lost bus
    timeouts = capture.wait_for_frame("EcuHealth",
                                      lambda v: v["RxTimeouts"] >= base + 5 * LINK_CYCLES,
                                      since=up, timeout=60, what="RxTimeouts of the outages")
    cleared = session.fed(since=up, what="the ECU fed again after the last outage")
    session.check_ecu()
    flagged = sum(1 for s in capture.samples("EcuFaultStatus")
                  if s.timestamp > up and any(f.endswith("Timeout") for f in comm_flags(s.values)))
    vcan_report("link down/up", f"{LINK_CYCLES} x 1 s: RxTimeouts +"
                f"{timeouts.values['RxTimeouts'] - base}, EcuFaultStatus resumed "
                f"{max(resumed):.2f} s after up at worst, {flagged} status frames with Timeout "
                f"flags after the last up, fed again after {cleared.timestamp - up:.2f} s")


def test_plant_killed_times_out_inputs_then_recovers_and_ecu_stops_on_sigterm(
        fed_session, vcan_guest, vcan_report):
    session = fed_session
    vm, capture, ecu = session.vm, session.capture, session.ecu
    session.check_ecu()
    fed = session.fed(since=guest_time(vm), what="the ECU fed before the plant is killed")
    cycles = float(re.search(r"timeout=(\S+) cycles", ecu.stderr()).group(1))
    killed = guest_time(vm)
    session.plant.proc.kill()
    assert session.plant.proc.wait(30) == -signal.SIGKILL
    all_out = capture.wait_for_frame("EcuFaultStatus",
                                     lambda v: all(v[f"{name}Timeout"] for name in INPUTS),
                                     since=killed, timeout=60, what="every input timed out",
                                     sender=ecu)
    status = capture.samples("EcuFaultStatus")
    # tick k drains the last frame; ticks up to k + floor(cycles) are within the timeout; the
    # tick after them flags it.  Frames after the last plant frame: one tick computing while
    # it arrived, tick k, floor(cycles) ticks (fewer when slots are skipped), then the flag.
    bound = math.floor(cycles) + 2
    rows, problems = [], []
    for name in INPUTS:
        last = capture.of(name)[-1].timestamp
        after = [s for s in status if s.timestamp > last]
        index = next(i for i, s in enumerate(after) if s.values[f"{name}Timeout"])
        flag = after[index]
        rows.append(f"{name} {index} frames/{(flag.timestamp - last) * 1e3:.0f} ms")
        if index > bound:
            problems.append(f"{name}: {index} EcuFaultStatus frames before its Timeout flag "
                            f"(bound {bound})")
        if flag.values["ObserverStatus"] != OBSERVER_HOLDING:
            problems.append(f"{name}: observer {flag.values['ObserverStatus']} when timed out")
        early = [s.timestamp for s in status if fed.timestamp <= s.timestamp <= last
                 and s.values[f"{name}Timeout"]]
        if early:
            problems.append(f"{name}: Timeout flag before the plant's last frame")
    assert not problems, "\n".join(problems)

    restart = session.start_plant("session-plant-2")
    dead = [s for s in capture.samples("EcuFaultStatus")
            if all_out.timestamp <= s.timestamp <= restart]
    assert all(s.values["ObserverStatus"] == OBSERVER_HOLDING
               and all(s.values[f"{name}Timeout"] for name in INPUTS) for s in dead), \
        "not holding with every input timed out while the plant was dead"
    cleared = session.fed(since=restart, what="the inputs back after the plant's restart")
    sliding = capture.wait_for_frame(
        "EcuFaultStatus",
        lambda v: v["ObserverStatus"] == OBSERVER_SLIDING and not comm_flags(v),
        since=cleared.timestamp, timeout=180, what="the observer sliding again")
    session.check_ecu()

    ecu.proc.send_signal(signal.SIGTERM)
    assert ecu.proc.wait(60) == 0, ecu.tail()
    summary = ecu.summary()
    if session.link_cycles:
        assert summary["tx_errors"] > 0, "frames sent while the link was down not counted"
    vcan_report("plant SIGKILL", f"timeout={cycles:g} cycles, bound {bound} frames: "
                f"{', '.join(rows)}")
    vcan_report("plant restart", f"sbw-plant running after {session.plant.startup_s:.0f} s, flags "
                f"clear {cleared.timestamp - restart:.1f} s after the restart, sliding "
                f"{sliding.timestamp - cleared.timestamp:.1f} s later")
    vcan_report("session sbw-ecu stop", f"exit 0 on SIGTERM; ticks={summary['ticks']} "
                f"overruns={summary['overruns']} timeouts={summary['timeouts']} "
                f"tx_errors={summary['tx_errors']} rx_errors={summary.get('rx_errors', 'n/a')}")
