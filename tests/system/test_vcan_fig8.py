"""The paper's Fig. 8 drive on real SocketCAN, as a user runs it, then replayed from the capture.

One run serves every test of this module (``sbw-ecu`` takes ~35 s to start in the VM)::

    candump -L -D -d -r 8388608 vcan0 > fig8.log             # helpers.CANDUMP_ARGS
    sbw-ecu --channel vcan0                                   # once it prints "running on"
    sbw-plant --channel vcan0 --scenario paper-fig8 --truth   # 14 s, C_af -30 % from 4 s to 10 s
    kill -TERM <ecu>                                          # once the plant has ended

Then the same drive once more without the capture's ECU frames, played onto vcan0 in real time by
can-utils' ``canplayer -I fig8-inputs.log vcan0=vcan0`` while a fresh ``sbw-ecu`` runs.

Bounds (none tuned to a measurement):

- cycle time: each sender keeps the DBC's ``GenMsgCycleTime`` grid and accounts for every slot
  it could not run (:mod:`sbwbus.runner`: a missed slot is an overrun, never shifted); the median
  interval is within +-50 % of the cycle time stretched by the sender's measured
  slots/ticks ratio (exactly +-50 % of the cycle time when it keeps up); every frame a sender
  ran but the capture lacks was refused by the bus and counted by it (``tx_errors``); the ECU's
  E2E outputs have good CRCs and alive counters that skip exactly the missing frames;
- real time, asserted FIRST wherever decisions are judged: the plant and the ECU keep at least
  99 % of their slots during the drive (the plant from its stop summary, the ECU from the
  ``LoopOverruns`` of its ``EcuHealth`` frames).  The core integrates one period per tick and a
  skipped slot is a missing sample, so decisions of a program that does not run its period say
  nothing about the FDI: a program below 99 % fails the test (:func:`require_real_time`).  The
  VM runs a 1000 MIPS instruction-counted guest by default (``tests/system/conftest.py``): under
  real-time TCG the programs skipped ~66 % (ECU) and ~39 % (plant) of their slots;
- fault decisions, against the plant's truth and against the FDI core itself: the same drive
  (scenario and seed) through the pure core in lockstep on the host, no bus
  (:func:`core_reference`) is the reference the live system must reproduce: detection within the
  detection target of the onset (:data:`sbwsim.quality.TARGETS`, paper-fig8 at 10 ms, plus
  :data:`DECISION_SLACK_S` for the bus and the single run; a target is a p90 over 20 seeds);
  FaultStateCaf confirmed, within :data:`LIVE_REPLAY_TOLERANCE_S` of the core's instant (the
  bus and the processes add no decision delay); cleared after the end and before the plant
  stops (the end test integrates over seconds: a few samples the plant did not send move it by
  tenths of a second, so the core's clearing instant is reported, not asserted); no false alarm (no fault confirmed before the onset, no other
  fault confirmed).  The isolation delay *target* (p90 over 20 seeds) is a property of the FDI
  core that ``sbw-quality`` measures and reports (there: FAIL, 0.99 s against 0.8 s); here the
  core's and the live delays are reported next to it.  The reconstruction RMS error is reported
  against its target (a median over 20 seeds: one run says little), not asserted;
- live = replay: ``sbw-ecu replay`` of the capture detects, confirms and clears within
  :data:`LIVE_REPLAY_TOLERANCE_S` of the live ECU; over the ``canplayer`` playback the live
  fault states equal the replay's period for period (:func:`compare_verdicts`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from plant.scenario import load_scenario
from sbwsim.lockstep import run_lockstep
from sbwsim.quality import TARGETS
from tests.system.helpers import (FAULT_CONFIRMED, FAULT_OK, INPUTS, REPO, Capture, Frame,
                                  Product, Sample, check_e2e_sequence, cycle_time_s, dbc,
                                  intervals, median, parse_candump_line, require_real_time, slot_problems,
                                  start_capture)
from tests.vm import VcanVirtualMachine, wait_for
from tests.vm.can_tools import read_candump_log

SCENARIO = load_scenario("paper-fig8")
FAULT = SCENARIO.faults[0]
PERIOD_S = 0.01                       # the ECU's and the plant's default: the DBC cycle time
ECU_ARGV = ["sbw-ecu", "--channel", "vcan0"]
PLANT_ARGV = ["sbw-plant", "--channel", "vcan0", "--scenario", "paper-fig8", "--truth"]
ECU_MESSAGES = ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors", "EcuHealth",
                "EcuRxErrors")
PLANT_MESSAGES = INPUTS + ("PlantTruth",)
E2E_OUTPUTS = ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault", "EcuVirtualSensors")
TIMEOUT_CYCLES = 3.0                  # the ECU's default (its stderr says "timeout=3.0 cycles")
CYCLE_TOLERANCE = 0.5                 # median interval within +-50 % (TCG jitter, see module doc)
#: Added to the 10 ms quality targets (p90 over 20 seeds) for the bus and one single run.
DECISION_SLACK_S = 0.1
FAULT_STATES = {"yaw_rate_sensor": "FaultStateYrs", "steering_angle_sensor": "FaultStateSas",
                "cornering_stiffness": "FaultStateCaf", "damping": "FaultStateRs"}
#: Live vs replay: tick phase (< 1 T), frame sent after the tick's computation (< 1 T in real
#: time), an input frame drained one tick later (1 T), debounce boundaries (2 T).
LIVE_REPLAY_TOLERANCE_S = 5 * PERIOD_S


def _target(label: str) -> float:
    (target,) = [t for t in TARGETS if t.label == label and t.scenario == "paper-fig8"
                 and t.period_s == PERIOD_S]
    return target.limit


DETECTION_BOUND_S = _target("fig8 detection")               # detection p90 [s]
ISOLATION_BOUND_S = _target("fig8 isolation")               # isolation p90 [s]
RECONSTRUCTION_BOUND = _target("fig8 reconstruction")       # rmse median, relative (reported)
PLAYER_ECU_ARGV = ECU_ARGV


@dataclasses.dataclass
class Fig8Run:
    capture_path: Path                # host copy of the candump log
    capture: Capture
    ecu: Product
    plant: Product
    ecu_rc: int
    plant_rc: int
    ecu_summary: dict
    plant_summary: dict

    @property
    def plant_first(self) -> float:
        return self.capture.of("SasSteering", refresh=False)[0].timestamp

    @property
    def plant_last(self) -> float:
        return max(self.capture.of(name, refresh=False)[-1].timestamp for name in PLANT_MESSAGES)

    def truth_window(self) -> tuple[float, float, float]:
        """(onset, end, dC_af) from PlantTruth: first frame with TruthDeltaCaf != 0, first
        frame back at 0."""
        truth = self.capture.samples("PlantTruth", refresh=False)
        faulty = [i for i, s in enumerate(truth) if s.values["TruthDeltaCaf"] != 0.0]
        assert faulty, "no PlantTruth frame carries the cornering-stiffness fault"
        first, last = faulty[0], faulty[-1]
        assert faulty == list(range(first, last + 1)), "the truth fault is not one interval"
        assert last + 1 < len(truth), "the truth fault never ended"
        return (truth[first].timestamp, truth[last + 1].timestamp,
                truth[first].values["TruthDeltaCaf"])

    def skipped_slots(self) -> dict[str, tuple[int, int]]:
        """(skipped, slots) of each program during the drive (module doc: real time)."""
        plant = self.plant_summary
        return {"sbw-plant": (plant["overruns"], plant["ticks"] + plant["overruns"]),
                "sbw-ecu": self.ecu_overruns_between(self.plant_first, self.plant_last)}

    def ecu_overruns_between(self, start: float, end: float) -> tuple[int, int]:
        """(LoopOverruns increase, slots) of the ECU over [start, end] from EcuHealth."""
        health = self.capture.samples("EcuHealth", refresh=False)
        before = [s for s in health if s.timestamp <= start] or health[:1]
        upto = [s for s in health if s.timestamp <= end]
        overruns = int(upto[-1].values["LoopOverruns"] - before[-1].values["LoopOverruns"])
        return overruns, round((end - start) / PERIOD_S)


@pytest.fixture(scope="module")
def fig8(vcan_vm: VcanVirtualMachine, vcan_report, tmp_path_factory) -> Fig8Run:
    vm = vcan_vm
    path = vm.shared_dir / "fig8.log"
    dump = start_capture(vm, path)
    ecu = plant = None
    try:
        ecu = Product(vm, ECU_ARGV, "fig8-ecu")
        ecu.wait_running()
        capture = Capture(path)
        capture.wait_for_frame("EcuFaultStatus", timeout=60, what="the ECU's first "
                               "EcuFaultStatus (readiness on the bus)", sender=ecu)
        first_frame_s = time.monotonic() - ecu.started
        plant = Product(vm, PLANT_ARGV, "fig8-plant")
        plant.wait_running()
        plant_rc = plant.proc.wait(timeout=SCENARIO.duration_s + 120)
        last = max(capture.of(name)[-1].timestamp for name in INPUTS)
        capture.wait_for_frame("EcuFaultStatus",
                               lambda v: all(v[f"{name}Timeout"] for name in INPUTS),
                               since=last, timeout=60, what="the ECU to time out the inputs "
                               "after the plant's end", sender=ecu)
        ecu_rc = ecu.terminate_and_wait(60)
        assert dump.terminate()
        dump.wait(30)
    finally:
        for product in (plant, ecu):
            if product is not None:
                product.kill_quietly()
        if dump.poll() is None:
            dump.kill()
    host_copy = tmp_path_factory.mktemp("fig8") / "fig8.log"
    shutil.copy(path, host_copy)
    capture = Capture(host_copy)
    capture.refresh()
    vcan_report("fig8 start-up", f"sbw-ecu running after {ecu.startup_s:.1f} s, first "
                f"EcuFaultStatus after {first_frame_s:.1f} s (host time from the spawn), "
                f"sbw-plant running after {plant.startup_s:.1f} s; capture "
                f"{len(capture.frames)} frames; host load {os.getloadavg()[0]:.2f}")
    return Fig8Run(host_copy, capture, ecu, plant, ecu_rc, plant_rc, ecu.summary(),
                   plant.summary())


def test_every_periodic_message_at_its_cycle_time(fig8, vcan_report):
    assert fig8.plant_rc == 0, fig8.plant.tail()
    assert fig8.ecu_rc == 0, fig8.ecu.tail()
    assert fig8.capture.dropped == 0, f"candump dropped {fig8.capture.dropped} frames"
    assert len(read_candump_log(fig8.capture_path)) == len(fig8.capture.frames)
    periodic = [m.name for m in dbc().messages if m.cycle_time]
    assert sorted(periodic) == sorted(ECU_MESSAGES + PLANT_MESSAGES)
    senders = {"sbw-ecu": fig8.ecu_summary, "sbw-plant": fig8.plant_summary}
    missing = dict.fromkeys(senders, 0)
    rows, problems = [], []
    for name in periodic:
        frames = fig8.capture.of(name, refresh=False)
        cycle = cycle_time_s(name)
        assert cycle == PERIOD_S
        if not frames:
            problems.append(f"{name}: no frame captured")
            continue
        sender = "sbw-ecu" if name in ECU_MESSAGES else "sbw-plant"
        summary = senders[sender]
        slots = summary["ticks"] + summary["overruns"]
        missing[sender] += summary["ticks"] - len(frames)
        if len(frames) > summary["ticks"]:
            problems.append(f"{name}: {len(frames)} frames, {sender} ran {summary['ticks']}")
        # slot k is due at k * cycle; every slot is run or counted as an overrun; the first
        # and last frames leave within one execution (+ release jitter) of their deadline, and
        # the skips counted after the last tick are at most one execution long
        span = frames[-1].timestamp - frames[0].timestamp
        grid_error = span - (slots - 1) * cycle
        grid_bound = (2 * summary["worst_exec"] + summary["max"]) * 1e-6 + cycle
        if abs(grid_error) > grid_bound:
            problems.append(f"{name}: span {span:.3f} s is {grid_error * 1e3:+.1f} ms off the "
                            f"{cycle * 1e3:g} ms grid of {slots} slots (bound "
                            f"{grid_bound * 1e3:.1f} ms)")
        stretched = cycle * slots / summary["ticks"]
        med = median(intervals(frames))
        if not (1 - CYCLE_TOLERANCE) * stretched <= med <= (1 + CYCLE_TOLERANCE) * stretched:
            problems.append(f"{name}: median interval {med * 1e3:.2f} ms outside +-50 % of "
                            f"{stretched * 1e3:.2f} ms")
        rows.append(f"{name} {med * 1e3:.1f}")
    for sender, summary in senders.items():
        # a frame the bus refused is counted by its sender (tx_errors), never lost silently
        if missing[sender] != summary["tx_errors"]:
            problems.append(f"{sender}: {missing[sender]} frames missing from the capture, "
                            f"tx_errors={summary['tx_errors']}")
    for name in E2E_OUTPUTS:
        frames = fig8.capture.of(name, refresh=False)
        e2e, gaps = check_e2e_sequence(frames, name)
        problems += e2e[:3]
        if gaps != fig8.ecu_summary["ticks"] - len(frames):
            problems.append(f"{name}: E2E counters skip {gaps} frames, "
                            f"{fig8.ecu_summary['ticks'] - len(frames)} missing")
    health = fig8.capture.samples("EcuHealth", refresh=False)
    if not 0 <= health[-1].values["LoopOverruns"] <= fig8.ecu_summary["overruns"]:
        problems.append(f"EcuHealth LoopOverruns {health[-1].values['LoopOverruns']}, "
                        f"sbw-ecu counted {fig8.ecu_summary['overruns']}")
    vcan_report("fig8 median intervals [ms]", ", ".join(rows))
    for sender, summary in senders.items():
        share = summary["overruns"] / (summary["ticks"] + summary["overruns"])
        vcan_report(f"fig8 {sender} loop", f"ticks={summary['ticks']} overruns="
                    f"{summary['overruns']} ({share:.0%} of the slots) worst_exec="
                    f"{summary['worst_exec'] / 1e3:.1f} ms tx_errors={summary['tx_errors']}")
    assert not problems, "\n".join(problems)


@dataclasses.dataclass(frozen=True)
class Decisions:
    """The ECU's decisions on the cornering-stiffness fault, in capture time."""

    detected: float | None            # first status at/after onset with any fault not ok
    confirmed: float | None           # first FaultStateCaf confirmed at/after onset
    cleared: float | None             # first FaultStateCaf ok after `confirmed`
    other_confirmed: list[str]        # "<state signal> from <t>": other faults confirmed
    early: list[str]                  # "<state signal> at <t>": confirmed before the onset
    caf_rms_error: float | None       # RMS(DeltaCafEst - dC_af) over [confirmed, end)
    sequence: list[str]               # FaultStateCaf changes, for the report


def decisions(capture: Capture, onset: float, end: float, delta: float, start: float,
              stop: float) -> Decisions:
    """Decisions of the ECU frames of ``capture`` stamped in [start, stop] (the drive)."""
    status = [s for s in capture.samples("EcuFaultStatus", refresh=False)
              if start <= s.timestamp <= stop]
    detected = next((s.timestamp for s in status if s.timestamp >= onset
                     and any(s.values[name] != FAULT_OK for name in FAULT_STATES.values())), None)
    confirmed = next((s.timestamp for s in status if s.timestamp >= onset
                      and s.values["FaultStateCaf"] == FAULT_CONFIRMED), None)
    cleared = None if confirmed is None else next(
        (s.timestamp for s in status if s.timestamp > confirmed
         and s.values["FaultStateCaf"] == FAULT_OK), None)
    early = [f"{name} at {s.timestamp - start:.2f} s" for s in status if s.timestamp < onset
             for name in FAULT_STATES.values() if s.values[name] == FAULT_CONFIRMED]
    other: dict[str, float] = {}
    for s in status:
        for name in ("FaultStateYrs", "FaultStateSas", "FaultStateRs"):
            if s.values[name] == FAULT_CONFIRMED:
                other.setdefault(name, s.timestamp - start)
    rms = None
    if confirmed is not None:
        estimates = [s.values["DeltaCafEst"] for s in capture.samples("EcuParamFault",
                                                                      refresh=False)
                     if confirmed <= s.timestamp < end]
        if estimates:
            rms = math.sqrt(sum((e - delta) ** 2 for e in estimates) / len(estimates))
    sequence, previous = [], None
    for s in status:
        state = int(s.values["FaultStateCaf"])
        if state != previous:
            sequence.append(f"{state}@{s.timestamp - start:.2f}")
            previous = state
    return Decisions(detected, confirmed, cleared,
                     [f"{name} from {t:.2f} s" for name, t in other.items()], early[:5], rms,
                     sequence)


@dataclasses.dataclass(frozen=True)
class CoreReference:
    """The pure FDI core's decisions on the same drive, in lockstep without a bus [s after onset]."""

    detection_delay_s: float | None
    isolation_delay_s: float | None
    clear_delay_s: float | None


@pytest.fixture(scope="module")
def core_reference() -> CoreReference:
    """paper-fig8 with the scenario's seed through :func:`sbwsim.lockstep.run_lockstep`."""
    (fault,) = run_lockstep(SCENARIO, PERIOD_S).metrics()["faults"]
    assert fault["target"] == "cornering_stiffness"
    return CoreReference(fault["detection_delay_s"], fault["isolation_delay_s"],
                         fault["clear_delay_s"])


def fdi_problems(d: Decisions, onset: float, end: float, delta: float, stop: float,
                 core: CoreReference) -> list[str]:
    """The FDI acceptance bounds of the module docstring, as a list of violations."""
    problems = []
    if d.detected is None or d.detected - onset > DETECTION_BOUND_S + DECISION_SLACK_S:
        problems.append(f"not detected within {DETECTION_BOUND_S} s (+{DECISION_SLACK_S} s): "
                        f"{_delay(d.detected, onset)}")
    if d.confirmed is None:
        problems.append("FaultStateCaf never confirmed")
    elif core.isolation_delay_s is None:
        problems.append("the core in lockstep never confirms the fault of this drive")
    elif abs(d.confirmed - onset - core.isolation_delay_s) > LIVE_REPLAY_TOLERANCE_S:
        problems.append(f"FaultStateCaf confirmed {_delay(d.confirmed, onset)} after onset, "
                        f"the core in lockstep {core.isolation_delay_s:.3f} s (tolerance "
                        f"{LIVE_REPLAY_TOLERANCE_S} s)")
    if d.confirmed is not None and (d.cleared is None or d.cleared < end or d.cleared > stop):
        problems.append(f"FaultStateCaf not cleared between the fault's end and the plant's "
                        f"stop: {_delay(d.cleared, end)} after the end")
    if d.early:
        problems.append(f"false alarm: fault confirmed before any fault was injected: {d.early}")
    if d.other_confirmed:
        problems.append(f"false alarm: other faults confirmed: {d.other_confirmed}")
    return problems


def _core_text(core: CoreReference) -> str:
    return (f"core in lockstep: detection {core.detection_delay_s} s, confirmed "
            f"{core.isolation_delay_s} s after onset (isolation target {ISOLATION_BOUND_S} s, a "
            f"p90 over 20 seeds measured by sbw-quality), cleared {core.clear_delay_s} s after end")


def _slots_text(skipped: dict[str, tuple[int, int]]) -> str:
    return ", ".join(f"{name} skipped {n}/{slots} ({n / slots:.1%})"
                     for name, (n, slots) in skipped.items())


def _rms_text(d: Decisions, delta: float) -> str:
    if d.caf_rms_error is None:
        return "none (not confirmed)"
    return (f"{d.caf_rms_error:.1f} N/rad = {d.caf_rms_error / abs(delta):.1%} of |dC_af| "
            f"(target {RECONSTRUCTION_BOUND:.0%}, a median over 20 seeds)")


def _delay(t: float | None, reference: float) -> str:
    return "never" if t is None else f"{t - reference:.3f} s"


def test_cornering_stiffness_fault_confirmed_then_cleared(fig8, core_reference, vcan_report):
    onset, end, delta = fig8.truth_window()
    start, stop = fig8.plant_first, fig8.plant_last
    live = decisions(fig8.capture, onset, end, delta, start, stop)
    skipped = fig8.skipped_slots()
    health = [s for s in fig8.capture.samples("EcuHealth", refresh=False)
              if start <= s.timestamp <= stop]
    timeouts = int(health[-1].values["RxTimeouts"] - health[0].values["RxTimeouts"])
    vcan_report("fig8 live decisions", f"{_slots_text(skipped)} during the drive, {timeouts} "
                f"input timeouts (plant gaps); truth onset {onset - start:.2f} s, end "
                f"{end - start:.2f} s; detection {_delay(live.detected, onset)}, "
                f"FaultStateCaf confirmed {_delay(live.confirmed, onset)} after onset, cleared "
                f"{_delay(live.cleared, end)} after end, DeltaCafEst RMS error "
                f"{_rms_text(live, delta)}; confirmed before onset {live.early}, other confirmed "
                f"{live.other_confirmed}; FaultStateCaf {' '.join(live.sequence)}; "
                f"{_core_text(core_reference)}")
    require_real_time(slot_problems(skipped))
    # the plant's drive on the bus: the scenario's fault, -30 % of the nominal C_af
    assert delta == pytest.approx(-750.0, abs=0.2)
    assert onset - start == pytest.approx(FAULT.start_s, abs=0.1)
    assert end - start == pytest.approx(FAULT.end_s, abs=0.1)
    status = fig8.capture.samples("EcuFaultStatus", refresh=False)
    assert [s for s in status if start <= s.timestamp < onset], \
        "no EcuFaultStatus before the onset"
    problems = fdi_problems(live, onset, end, delta, stop, core_reference)
    assert not problems, "\n".join(problems)


def expected_timeout_rises(capture: Capture, ticks: int, cycles: float) -> dict[str, list[int]]:
    """Per input, the replay ticks at which its Timeout flag must rise, from the capture alone.

    The replay drains a frame stamped ``ts`` in tick ``ceil(r / T)`` with ``r`` the integer
    microseconds from the first frame (candump's resolution; ``ecu/replay.py``'s integer time base); a tick receives before it supervises; an input times out at the first
    tick more than ``cycles`` periods after its last good frame (after tick 0 before any frame)
    that brings none (``ecu/inputs.py``).  Every frame of the capture must be good.
    """
    t0 = capture.frames[0].timestamp
    allowed = math.floor(cycles) + 1
    rises = {}
    for name in INPUTS:
        frames = capture.of(name, refresh=False)
        period_us = round(PERIOD_S * 1e6)
        ks = sorted({max(0, -(-round((f.timestamp - t0) * 1e6) // period_us)) for f in frames})
        rises[name], previous = [], 0
        for k in ks + [math.inf]:
            if k > previous + allowed and previous + allowed <= ticks - 1:
                rises[name].append(previous + allowed)
            previous = k
    return rises


def replayed_timeout_rises(replayed: Capture, t0: float) -> dict[str, list[int]]:
    """Per input, the ticks at which the replayed EcuFaultStatus raised its Timeout flag."""
    rises = {}
    status = replayed.samples("EcuFaultStatus", refresh=False)
    for name in INPUTS:
        flags = [(round((s.timestamp - t0) / PERIOD_S), s.values[f"{name}Timeout"])
                 for s in status]
        rises[name] = [k for (_, before), (k, now) in zip([(0, 0)] + flags, flags)
                       if now and not before]
    return rises


def test_replay_of_the_capture_gives_the_live_decisions(fig8, core_reference, tmp_path,
                                                         vcan_report):
    out = tmp_path / "replay"
    command = [str(Path(sys.prefix) / "bin" / "sbw-ecu"), "replay", str(fig8.capture_path),
               "--out", str(out)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600, cwd=REPO)
    assert result.returncode == 0, result.stderr
    frames = fig8.capture.frames
    span = frames[-1].timestamp - frames[0].timestamp
    ticks = math.ceil(span / PERIOD_S - 1e-6) + 1
    assert f"{ticks} ticks, {len(frames)} frames read" in result.stderr, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    replayed = Capture(out / "ecu.log")
    replayed.refresh()
    for name in ECU_MESSAGES:
        assert len(replayed.of(name, refresh=False)) == ticks, name
    for name in E2E_OUTPUTS:
        assert check_e2e_sequence(replayed.of(name, refresh=False), name) == ([], 0)
    # the real capture's gaps (the plant skips slots in the guest): the replay tolerates
    # exactly --timeout-cycles periods without a frame, no more, no less
    for name in INPUTS:
        e2e, _ = check_e2e_sequence(fig8.capture.of(name, refresh=False), name)
        assert e2e == [], e2e[:3]
    assert fig8.plant_summary["tx_errors"] == 0, "plant frames lost: counter jumps"
    assert f"timeout={TIMEOUT_CYCLES} cycles" in fig8.ecu.stderr()
    expected = expected_timeout_rises(fig8.capture, ticks, TIMEOUT_CYCLES)
    got = replayed_timeout_rises(replayed, frames[0].timestamp)
    wrong = {name: (sorted(set(got[name]) - set(expected[name]))[:5],
                    sorted(set(expected[name]) - set(got[name]))[:5])
             for name in INPUTS if got[name] != expected[name]}
    vcan_report("fig8 replay timeouts", f"{sum(map(len, expected.values()))} input timeouts "
                f"expected from the capture's gaps, {sum(map(len, got.values()))} replayed")
    assert not wrong, f"replayed Timeout rises at ticks (unexpected, missing): {wrong}"
    onset, end, delta = fig8.truth_window()
    start, stop = fig8.plant_first, fig8.plant_last
    replay = decisions(replayed, onset, end, delta, start, stop)
    live = decisions(fig8.capture, onset, end, delta, start, stop)
    (scored,) = metrics["faults"]
    assert scored["target"] == "cornering_stiffness"
    if replay.confirmed is not None:       # metrics.json and ecu.log tell the same story
        assert scored["isolation_delay_s"] == pytest.approx(replay.confirmed - onset,
                                                            abs=PERIOD_S + 1e-6)
    vcan_report("fig8 replay decisions", f"detection {_delay(replay.detected, onset)}, "
                f"FaultStateCaf confirmed {_delay(replay.confirmed, onset)} after onset, "
                f"cleared {_delay(replay.cleared, end)} after end, DeltaCafEst RMS error "
                f"{_rms_text(replay, delta)}; other confirmed {replay.other_confirmed}; metrics "
                f"false_alarms={metrics['false_alarms']}")
    # the ECU at its nominal period over the real capture: the FDI bounds apply when the plant
    # sent every sample; live and replay agree when the live ECU ran every period too
    require_real_time(slot_problems(fig8.skipped_slots()))
    problems = fdi_problems(replay, onset, end, delta, stop, core_reference)
    assert not problems, "replayed decisions:\n" + "\n".join(problems)
    for label, a, b in (("detected", live.detected, replay.detected),
                        ("confirmed", live.confirmed, replay.confirmed),
                        ("cleared", live.cleared, replay.cleared)):
        assert (a is None) == (b is None), f"{label}: live {a} replay {b}"
        if a is not None:
            assert abs(a - b) <= LIVE_REPLAY_TOLERANCE_S, f"{label}: live {a - b:+.3f} s"


# --------------------------------------------------------------------------- canplayer
#: A live fault state may take the old or the new value within this many periods of the
#: replay's change: the live tick's phase against the played bursts is arbitrary, so a tick
#: may see part of a burst one period early (module doc).
VERDICT_EDGE_PERIODS = 1


#: The played bursts must reach the ECU away from the instant its tick drains the socket: a
#: burst drained by the wrong tick is an input the replay never sees.  The phase is measured on
#: the ECU's status frames before the playback, while it idles on missing inputs: they leave
#: ~0.5 ms (guest) after the drain.  The bursts are aimed at the middle of the period, ~5 ms
#: after the drain, because both margins matter: a tick released late by more than the burst's
#: offset drains the next period's burst early (seen: one release 2.3 ms late, no slot skipped,
#: with bursts landing 0.7-2.2 ms after the phase), and a burst late by more than the rest of
#: the period reaches the next drain.  canplayer's delay from its exec to its first frame on the
#: bus is measured first (:func:`player_start_delay`) and subtracted; the bursts still land
#: 0-2 ms before the aim (that delay varies by as much), hence PLAYBACK_LEAD_S = 5.5 ms after
#: the phase for bursts at ~3.5-5.5 ms after it.
PLAYBACK_LEAD_S = 0.0055
CALIBRATION_RUNS = 3
#: An ID outside the DBC, played before the ECU starts (no node reads it).
CALIBRATION_FRAME = "7FF#00"
AT_PHASE = Path(__file__).with_name("at_phase.py")
#: canplayer reads the log from the guest's tmpfs, not over 9p (a buffer refill over 9p under
#: TCG stalls for milliseconds), and runs SCHED_FIFO: on the one vCPU it stands for the rest of
#: the vehicle, whose frames do not wait for the ECU's tick to end.
PLAYER_DIR = "/dev/shm"
PLAYER_PRIORITY = ["chrt", "--fifo", "10"]


def player_start_delay(vm: VcanVirtualMachine, capture: Capture) -> float:
    """Median delay [s] from ``at_phase.py``'s exec of canplayer to its first frame on vcan0
    (candump time), over :data:`CALIBRATION_RUNS` one-frame playbacks from the tmpfs."""
    log = f"{PLAYER_DIR}/calibration.log"
    command = f"echo '(0.000000) vcan0 {CALIBRATION_FRAME}' > {log}"
    assert vm.run(command, timeout=60).returncode == 0
    frame_id = int(CALIBRATION_FRAME.split("#")[0], 16)
    delays = []
    for run in range(CALIBRATION_RUNS):
        player = vm.spawn(PLAYER_PRIORITY + ["python", "-I", "-S", str(AT_PHASE), "1", "0",
                                             "canplayer", "-I", log, "vcan0=vcan0"],
                          name=f"calibration{run}")
        assert player.wait(timeout=120) == 0, player.output_tail()
        due = float(player.read_stdout().split("due=")[1].split()[0])
        def calibration_frames() -> list[Frame]:
            capture.refresh()
            return [f for f in capture.frames if f.arbitration_id == frame_id]

        wait_for(lambda run=run: len(calibration_frames()) > run, timeout=60,
                 what="the calibration frame in the capture")
        frame = calibration_frames()[run]
        delays.append(frame.timestamp - due)
    return sorted(delays)[len(delays) // 2]


def send_phase(capture: Capture, name: str = "EcuFaultStatus", count: int = 200) -> float:
    """A wall-clock instant (guest, candump time) at the median phase of the last ``count``
    ``name`` frames on the ``PERIOD_S`` grid."""
    stamps = [f.timestamp for f in capture.of(name)[-count:]]
    last = stamps[-1]
    phases = sorted((t - last + PERIOD_S / 2) % PERIOD_S - PERIOD_S / 2 for t in stamps)
    return last + phases[len(phases) // 2]


def input_log(capture_path: Path, dest: Path) -> int:
    """Write the log's lines without the ECU's own frames to ``dest`` as ``candump -L`` lines
    (timestamp, interface, frame: python-can's direction suffix dropped); their number."""
    ecu_ids = {dbc().get_message_by_name(name).frame_id for name in ECU_MESSAGES}
    kept = []
    for line in capture_path.read_text().splitlines():
        frame = parse_candump_line(line)
        if frame is not None and frame.arbitration_id not in ecu_ids:
            kept.append(" ".join(line.split()[:3]) + "\n")
    dest.write_text("".join(kept))
    return len(kept)


def status_slots(capture: Capture) -> list[tuple[int, Frame, Sample]]:
    """``(slot, frame, status)`` of every EcuFaultStatus of one ECU run: slot = ticks before it +
    the LoopOverruns its tick reported (the EcuHealth sent right after it, same tick), so a
    skipped slot leaves a hole in the numbering."""
    status_id = dbc().get_message_by_name("EcuFaultStatus").frame_id
    health_id = dbc().get_message_by_name("EcuHealth").frame_id
    statuses = capture.samples("EcuFaultStatus", refresh=False)
    healths = iter(capture.samples("EcuHealth", refresh=False))
    out, index, pending = [], 0, None
    first_overruns = None
    for frame in capture.frames:
        if frame.arbitration_id == status_id and len(frame.data) == 8:
            pending = (frame, statuses[index])
            index += 1
        elif frame.arbitration_id == health_id and pending is not None:
            overruns = int(next(healths).values["LoopOverruns"])
            if first_overruns is None:
                first_overruns = overruns
            out.append((len(out) + overruns - first_overruns, *pending))
            pending = None
        elif frame.arbitration_id == health_id:
            next(healths)
    return out


@dataclasses.dataclass
class VerdictComparison:
    """Live fault states against the replay's, per replay tick (see :func:`compare_verdicts`)."""

    shift: int                        # replay tick = live slot + shift
    compared: int                     # replay ticks with a live status
    missing: int                      # replay ticks of the playback without a live status
    strict: int                       # ticks where a state differs
    mismatches: list[str]             # ticks differing beyond VERDICT_EDGE_PERIODS of a change
    live_changes: dict[str, list[int]]
    replay_changes: dict[str, list[int]]


def _changes(series: dict[int, int]) -> list[int]:
    """The states a series goes through (consecutive duplicates removed)."""
    out = []
    for k in sorted(series):
        if not out or out[-1] != series[k]:
            out.append(series[k])
    return out


def compare_verdicts(live: list[tuple[int, Frame, Sample]], replayed: Capture,
                     estimate: int) -> VerdictComparison:
    """Map each live slot to the replay tick ``slot + shift`` and compare the four fault states.

    The replay runs every tick and sends one EcuFaultStatus per tick: its k-th status is tick k
    (whatever timestamps the replay gives its output).

    ``estimate`` is the shift from the time bases (the played frames' capture times against the
    log's); the live tick's phase against the bursts makes it uncertain by one period, so the
    shift within +-2 of it with the fewest strict mismatches is taken (a constant: with no slot
    skipped the live ECU and the replay run the same ticks on the same frames).
    """
    replay_states = {k: tuple(int(sample.values[name]) for name in FAULT_STATES.values())
                     for k, sample in enumerate(replayed.samples("EcuFaultStatus",
                                                                 refresh=False))}
    ticks = len(replay_states)
    live_states = {slot: tuple(int(status.values[name]) for name in FAULT_STATES.values())
                   for slot, _, status in live}

    def strict(shift: int) -> int:
        return sum(1 for slot, states in live_states.items()
                   if slot + shift in replay_states and replay_states[slot + shift] != states)

    shift = min(range(estimate - 2, estimate + 3), key=lambda c: (strict(c), abs(c - estimate)))
    mapped = {slot + shift: states for slot, states in live_states.items()
              if 0 <= slot + shift < ticks}
    mismatches = []
    for k, states in sorted(mapped.items()):
        if states == replay_states[k]:
            continue
        for i, name in enumerate(FAULT_STATES.values()):
            near = {replay_states[j][i] for j in range(k - VERDICT_EDGE_PERIODS,
                                                       k + VERDICT_EDGE_PERIODS + 1)
                    if j in replay_states}
            if states[i] not in near:
                mismatches.append(f"tick {k} ({k * PERIOD_S:.2f} s): {name} live {states[i]} "
                                  f"replay {replay_states[k][i]}")
    first_live = min(mapped) if mapped else 0
    missing = sum(1 for k in range(first_live, ticks) if k not in mapped)
    return VerdictComparison(
        shift, len(mapped), missing, sum(1 for k, v in mapped.items() if v != replay_states[k]),
        mismatches,
        {name: _changes({k: v[i] for k, v in mapped.items()})
         for i, name in enumerate(FAULT_STATES.values())},
        {name: _changes({k: v[i] for k, v in replay_states.items() if k in mapped})
         for i, name in enumerate(FAULT_STATES.values())})


@pytest.fixture(scope="module")
def recorded_log(tmp_path_factory) -> Path:
    """paper-fig8 recorded on python-can's virtual bus by ``sbw-sim --bus`` (lockstep): the
    sensors' frames on their exact 10 ms grid, as separate sensor ECUs send them.

    Not the VM capture: there plant and ECU share one vCPU, so the plant's bursts sit anywhere
    from -3 to +5 ms about its grid (measured), and a burst near a tick boundary is drained by
    the live ECU in one tick and by the replay (its grid anchored at the first frame) in the
    other -- two samplers with different grid phases cannot agree on such an input, whatever
    the ECU does.  A regular log isolates what the test is about: real-time playback on vcan."""
    out = tmp_path_factory.mktemp("recorded")
    result = subprocess.run([str(Path(sys.prefix) / "bin" / "sbw-sim"), "paper-fig8", "--bus",
                             "--no-plots", "--out", str(out)], capture_output=True, text=True,
                            timeout=600, cwd=REPO)
    assert result.returncode == 0, result.stderr
    return out / "bus.log"


def test_canplayer_playback_live_verdicts_equal_the_replay(recorded_log, vcan_vm, vcan_report,
                                                           tmp_path):
    """A recorded log without the ECU's frames, played in real time by ``canplayer`` while a
    fresh ``sbw-ecu`` runs: its fault states per period equal ``sbw-ecu replay`` of that log."""
    vm = vcan_vm
    inputs = vm.shared_dir / "fig8-inputs.log"
    count = input_log(recorded_log, inputs)
    logged = Capture(inputs)
    logged.refresh()
    assert count == len(logged.frames) > 0
    path = vm.shared_dir / "player.log"
    dump = start_capture(vm, path)
    ecu = player = None
    try:
        delay = player_start_delay(vm, Capture(path))
        ecu = Product(vm, PLAYER_ECU_ARGV, "player-ecu")
        ecu.wait_running()
        capture = Capture(path)
        capture.wait_for_frame("EcuFaultStatus", timeout=60, what="the ECU's first "
                               "EcuFaultStatus", sender=ecu)
        span = logged.frames[-1].timestamp - logged.frames[0].timestamp
        capture.frames_after("EcuFaultStatus", capture.latest("EcuFaultStatus").timestamp,
                             50, timeout=120)
        guest_inputs = f"{PLAYER_DIR}/{inputs.name}"
        assert vm.run(["cp", str(inputs), guest_inputs], timeout=120).returncode == 0
        phase = send_phase(capture)
        player = vm.spawn(PLAYER_PRIORITY + ["python", "-I", "-S", str(AT_PHASE), f"{PERIOD_S}",
                                             f"{phase + PLAYBACK_LEAD_S - delay:.6f}",
                                             "canplayer", "-I", guest_inputs, "vcan0=vcan0"],
                          name="canplayer")
        player_rc = player.wait(timeout=span + 300)
        capture.refresh()
        played = [f for f in capture.frames if f.arbitration_id in
                  {g.arbitration_id for g in logged.frames}]
        assert played, "no played frame reached the capture"
        capture.wait_for_frame("EcuFaultStatus",
                               lambda v: all(v[f"{name}Timeout"] for name in INPUTS),
                               since=played[-1].timestamp, timeout=120, what="the ECU to time "
                               "out the inputs after the playback", sender=ecu)
        ecu_rc = ecu.terminate_and_wait(60)
        assert dump.terminate()
        dump.wait(30)
    finally:
        if player is not None and player.poll() is None:
            player.kill()
        if ecu is not None:
            ecu.kill_quietly()
        if dump.poll() is None:
            dump.kill()
    host_copy = tmp_path / "player.log"
    shutil.copy(path, host_copy)
    capture = Capture(host_copy)
    capture.refresh()
    assert player_rc == 0, player.output_tail()
    assert ecu_rc == 0, ecu.tail()
    assert capture.dropped == 0, f"candump dropped {capture.dropped} frames"

    # the playback: every logged frame on the bus, in order, at its relative time
    calibration_id = int(CALIBRATION_FRAME.split("#")[0], 16)
    capture.frames = [f for f in capture.frames if f.arbitration_id != calibration_id]
    ids = {f.arbitration_id for f in logged.frames}
    played = [f for f in capture.frames if f.arbitration_id in ids]
    assert [(f.arbitration_id, f.data) for f in played] == \
        [(f.arbitration_id, f.data) for f in logged.frames], "canplayer did not play the log"
    offsets = sorted(p.timestamp - f.timestamp for p, f in zip(played, logged.frames))
    offset = offsets[len(offsets) // 2]
    lateness = [o - offsets[0] for o in offsets]
    # where the bursts landed in the ECU's period: first frame of each burst after the status
    bursts = [p for p, f, g in zip(played, logged.frames, [None] + logged.frames[:-1])
              if g is None or f.timestamp - g.timestamp > PERIOD_S / 2]
    arrival = sorted((b.timestamp - phase) % PERIOD_S for b in bursts)
    # the log's own burst timing: phase of each burst on the PERIOD_S grid of its first one
    logged_bursts = [f for f, g in zip(logged.frames, [None] + logged.frames[:-1])
                     if g is None or f.timestamp - g.timestamp > PERIOD_S / 2]
    log_phase = sorted((f.timestamp - logged_bursts[0].timestamp + PERIOD_S / 2) % PERIOD_S
                       - PERIOD_S / 2 for f in logged_bursts)

    # the replay of the same log (host, as in test_replay_of_the_capture_gives_the_live_decisions)
    out = tmp_path / "replay"
    result = subprocess.run([str(Path(sys.prefix) / "bin" / "sbw-ecu"), "replay", str(inputs),
                             "--out", str(out)], capture_output=True, text=True, timeout=600,
                            cwd=REPO)
    assert result.returncode == 0, result.stderr
    replayed = Capture(out / "ecu.log")
    replayed.refresh()
    t0 = logged.frames[0].timestamp             # the replay's tick k is at t0 + k T

    live = [entry for entry in status_slots(capture)
            if played[0].timestamp <= entry[1].timestamp <= played[-1].timestamp + 0.5]
    assert live, "no EcuFaultStatus during the playback"
    slot0, frame0, _ = live[0]
    estimate = math.floor((frame0.timestamp - offset - t0) / PERIOD_S) - slot0
    skipped = live[-1][0] - live[0][0] + 1 - len(live)
    slots = live[-1][0] - live[0][0] + 1
    cmp = compare_verdicts(live, replayed, estimate)
    histogram = Counter(round(1e3 * x) for x in lateness)
    vcan_report("canplayer playback", f"{len(played)} frames over {span:.2f} s, lateness "
                f"against the log p50 {1e3 * lateness[len(lateness) // 2]:.1f} ms max "
                f"{1e3 * lateness[-1]:.1f} ms; bursts {1e3 * arrival[0]:.1f}.."
                f"{1e3 * arrival[-1]:.1f} ms (median {1e3 * arrival[len(arrival) // 2]:.1f}) "
                f"after the ECU's status phase (aimed at {1e3 * PLAYBACK_LEAD_S:.1f} ms, canplayer's "
                f"start delay {1e3 * delay:.1f} ms; the log's own bursts "
                f"{1e3 * log_phase[0]:+.1f}..{1e3 * log_phase[-1]:+.1f} ms about its grid); "
                f"sbw-ecu skipped {skipped} of {slots} slots "
                f"({skipped / slots:.1%}); verdicts over {cmp.compared} replay ticks (shift "
                f"{cmp.shift}, time base {estimate}): {cmp.missing} ticks without a live "
                f"status, {cmp.strict} ticks with a different state, {len(cmp.mismatches)} "
                f"beyond {VERDICT_EDGE_PERIODS} period of a change; host load "
                f"{os.getloadavg()[0]:.2f}")
    vcan_report("canplayer fault states", f"live {cmp.live_changes}; replay "
                f"{cmp.replay_changes}; lateness histogram [ms] "
                f"{dict(sorted(histogram.items())[:12])}")
    require_real_time(slot_problems({"sbw-ecu (playback)": (skipped, slots)}))
    assert cmp.missing == 0, f"{cmp.missing} replay ticks have no live status"
    assert cmp.live_changes == cmp.replay_changes, "the fault states go through other values"
    assert not cmp.mismatches, (f"{len(cmp.mismatches)} periods differ:\n"
                                + "\n".join(cmp.mismatches[:20]))
