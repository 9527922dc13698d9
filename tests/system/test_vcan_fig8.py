"""The paper's Fig. 8 drive on real SocketCAN, as a user runs it, then replayed from the capture.

One run serves every test of this module (``sbw-ecu`` takes ~50 s to start under TCG)::

    candump -L -D -d -r 8388608 vcan0 > fig8.log             # helpers.CANDUMP_ARGS
    sbw-ecu --channel vcan0                                   # once it prints "running on"
    sbw-plant --channel vcan0 --scenario paper-fig8 --truth   # 14 s, C_af -30 % from 4 s to 10 s
    kill -TERM <ecu>                                          # once the plant has ended

Bounds (none tuned to a measurement):

- cycle time: each sender keeps the DBC's ``GenMsgCycleTime`` grid and accounts for every slot
  it could not run (:mod:`sbwbus.runner`: a missed slot is an overrun, never shifted); the median
  interval is within +-50 % of the cycle time stretched by the sender's measured
  slots/ticks ratio (exactly +-50 % of the cycle time when it keeps up); every frame a sender
  ran but the capture lacks was refused by the bus and counted by it (``tx_errors``); the ECU's
  E2E outputs have good CRCs and alive counters that skip exactly the missing frames;
- fault decisions: the acceptance targets of the FDI core (:data:`sbwsim.quality.TARGETS`,
  paper-fig8 at 10 ms): detection within 0.6 s of the onset, the fault confirmed before it
  ends, reconstruction RMS error <= 10 % of |dC_af|; no target exists for clearing, so it must
  clear after the end and before the plant stops; no other fault confirmed.  Two periods are
  added for the bus (tick phase, send after compute).  These hold only when the programs run
  their period: the core integrates one period per tick, settles for a fixed number of ticks,
  and a sender's skipped slot is a missing sample (a gap over the 30 ms input timeout restarts
  the observer).  When a program skipped more than 1 % of its slots during the drive (the
  plant for the replay; the plant and the live ECU for the live decisions), the decisions are
  reported and the test is an explicit ``xfail`` (never a pass), after everything that does not
  depend on real time was asserted.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from plant.scenario import load_scenario
from sbwsim.quality import TARGETS
from tests.system.helpers import (FAULT_CONFIRMED, FAULT_OK, INPUTS, REPO, Capture, Product,
                                  check_e2e_sequence, cycle_time_s, dbc, intervals, median,
                                  start_capture)
from tests.vm import VcanVirtualMachine
from tests.vm.can_tools import read_candump_log

SCENARIO = load_scenario("paper-fig8")
FAULT = SCENARIO.faults[0]
PERIOD_S = 0.01                       # the ECU's and the plant's default: the DBC cycle time
ECU_ARGV = ["sbw-ecu", "--channel", "vcan0"]
PLANT_ARGV = ["sbw-plant", "--channel", "vcan0", "--scenario", "paper-fig8", "--truth"]
ECU_MESSAGES = ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault", "EcuHealth", "EcuRxErrors")
PLANT_MESSAGES = INPUTS + ("PlantTruth",)
E2E_OUTPUTS = ("EcuFaultStatus", "EcuSensorFault", "EcuParamFault")
TIMEOUT_CYCLES = 3.0                  # the ECU's default (its stderr says "timeout=3.0 cycles")
CYCLE_TOLERANCE = 0.5                 # median interval within +-50 % (TCG jitter, see module doc)
#: Above this share of skipped slots a program is not running its period (module doc).
REALTIME_MAX_SKIPPED = 0.01
BUS_SLACK_S = 2 * PERIOD_S
FAULT_STATES = {"yaw_rate_sensor": "FaultStateYrs", "steering_angle_sensor": "FaultStateSas",
                "cornering_stiffness": "FaultStateCaf", "damping": "FaultStateRs"}
#: Live vs replay: tick phase (< 1 T), frame sent after the tick's computation (< 1 T in real
#: time), an input frame drained one tick later (1 T), debounce boundaries (2 T).
LIVE_REPLAY_TOLERANCE_S = 5 * PERIOD_S


def _target(label: str) -> float:
    (target,) = [t for t in TARGETS if t.label == label and t.scenario == "paper-fig8"
                 and t.period_s == PERIOD_S]
    return target.limit


DETECTION_BOUND_S = _target("fig8 detection")               # 0.6 s, detection p90
RECONSTRUCTION_BOUND = _target("fig8 reconstruction")       # 0.10, rmse relative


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

    def not_realtime(self, *, live: bool) -> str | None:
        """Why the drive's decisions cannot be held to the FDI bounds (module doc), if so."""
        reasons = []
        plant = self.plant_summary
        slots = plant["ticks"] + plant["overruns"]
        if plant["overruns"] > REALTIME_MAX_SKIPPED * slots:
            reasons.append(f"sbw-plant skipped {plant['overruns']} of {slots} slots")
        if live:
            overruns, slots = self.ecu_overruns_between(self.plant_first, self.plant_last)
            if overruns > REALTIME_MAX_SKIPPED * slots:
                reasons.append(f"sbw-ecu skipped {overruns} of {slots} slots")
        return " and ".join(reasons) or None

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
    vcan_report("fig8 start-up", f"sbw-ecu running after {ecu.startup_s:.1f} s, sbw-plant after "
                f"{plant.startup_s:.1f} s; capture {len(capture.frames)} frames")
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
                     [f"{name} from {t:.2f} s" for name, t in other.items()], rms, sequence)


def fdi_problems(d: Decisions, onset: float, end: float, delta: float, stop: float
                 ) -> list[str]:
    """The FDI acceptance bounds of the module docstring, as a list of violations."""
    problems = []
    if d.detected is None or d.detected - onset > DETECTION_BOUND_S + BUS_SLACK_S:
        problems.append(f"not detected within {DETECTION_BOUND_S} s (+{BUS_SLACK_S} s bus): "
                        f"{_delay(d.detected, onset)}")
    if d.confirmed is None or d.confirmed >= end + BUS_SLACK_S:
        problems.append(f"FaultStateCaf not confirmed before the fault ended: "
                        f"{_delay(d.confirmed, onset)}")
    elif d.caf_rms_error is None or d.caf_rms_error > RECONSTRUCTION_BOUND * abs(delta):
        problems.append(f"DeltaCafEst RMS error {d.caf_rms_error} N/rad > "
                        f"{RECONSTRUCTION_BOUND:.0%} of {abs(delta):g} N/rad")
    if d.confirmed is not None and (d.cleared is None or d.cleared < end or d.cleared > stop):
        problems.append(f"FaultStateCaf not cleared between the fault's end and the plant's "
                        f"stop: {_delay(d.cleared, end)} after the end")
    if d.other_confirmed:
        problems.append(f"other faults confirmed: {d.other_confirmed}")
    return problems


def _delay(t: float | None, reference: float) -> str:
    return "never" if t is None else f"{t - reference:.3f} s"


def test_cornering_stiffness_fault_confirmed_then_cleared(fig8, vcan_report):
    onset, end, delta = fig8.truth_window()
    start, stop = fig8.plant_first, fig8.plant_last
    # the plant's drive on the bus: the scenario's fault, -30 % of the nominal C_af
    assert delta == pytest.approx(-750.0, abs=0.2)
    assert onset - start == pytest.approx(FAULT.start_s, abs=0.1)
    assert end - start == pytest.approx(FAULT.end_s, abs=0.1)
    live = decisions(fig8.capture, onset, end, delta, start, stop)
    status = fig8.capture.samples("EcuFaultStatus", refresh=False)
    before = [s for s in status if start <= s.timestamp < onset]
    assert before, "no EcuFaultStatus before the onset"
    early = [f"{name} at {s.timestamp - start:.2f} s" for s in before
             for name in FAULT_STATES.values() if s.values[name] == FAULT_CONFIRMED]
    assert not early, f"fault confirmed before any fault was injected: {early[:5]}"
    overruns, slots = fig8.ecu_overruns_between(start, stop)
    skipped = overruns / slots
    health = [s for s in fig8.capture.samples("EcuHealth", refresh=False)
              if start <= s.timestamp <= stop]
    timeouts = int(health[-1].values["RxTimeouts"] - health[0].values["RxTimeouts"])
    vcan_report("fig8 live decisions", f"ECU skipped {overruns} of {slots} slots ({skipped:.0%})"
                f" during the drive, {timeouts} input timeouts (plant gaps); detection "
                f"{_delay(live.detected, onset)}, FaultStateCaf confirmed "
                f"{_delay(live.confirmed, onset)} after onset, cleared "
                f"{_delay(live.cleared, end)} after end, DeltaCafEst RMS error "
                f"{live.caf_rms_error}; other confirmed {live.other_confirmed}; "
                f"FaultStateCaf {' '.join(live.sequence)}")
    reason = fig8.not_realtime(live=True)
    if reason:
        pytest.xfail(f"{reason} (> {REALTIME_MAX_SKIPPED:.0%}): the live FDI decisions are "
                     f"not assessable (FaultStateCaf {' '.join(live.sequence)})")
    problems = fdi_problems(live, onset, end, delta, stop)
    assert not problems, "\n".join(problems)


def expected_timeout_rises(capture: Capture, ticks: int, cycles: float) -> dict[str, list[int]]:
    """Per input, the replay ticks at which its Timeout flag must rise, from the capture alone.

    The replay drains a frame stamped ``ts`` in tick ``ceil((ts - t0) / T - 1e-6)``
    (``ecu/replay.py``); a tick receives before it supervises; an input times out at the first
    tick more than ``cycles`` periods after its last good frame (after tick 0 before any frame)
    that brings none (``ecu/inputs.py``).  Every frame of the capture must be good.
    """
    t0 = capture.frames[0].timestamp
    allowed = math.floor(cycles) + 1
    rises = {}
    for name in INPUTS:
        frames = capture.of(name, refresh=False)
        ks = sorted({max(0, math.ceil((f.timestamp - t0) / PERIOD_S - 1e-6)) for f in frames})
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


def test_replay_of_the_capture_gives_the_live_decisions(fig8, tmp_path, vcan_report):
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
                f"{replay.caf_rms_error}; other confirmed {replay.other_confirmed}; metrics "
                f"false_alarms={metrics['false_alarms']}")
    # the ECU at its nominal period over the real capture: the FDI bounds apply when the plant
    # sent every sample
    reason = fig8.not_realtime(live=False)
    if reason:
        pytest.xfail(f"{reason}: the replayed decisions are not assessable (replayed "
                     f"FaultStateCaf {' '.join(replay.sequence)})")
    problems = fdi_problems(replay, onset, end, delta, stop)
    assert not problems, "replayed decisions:\n" + "\n".join(problems)
    reason = fig8.not_realtime(live=True)
    if reason:
        pytest.xfail(f"{reason}: live and replayed decisions cannot agree (live FaultStateCaf "
                     f"{' '.join(live.sequence)}; replayed {' '.join(replay.sequence)})")
    for label, a, b in (("detected", live.detected, replay.detected),
                        ("confirmed", live.confirmed, replay.confirmed),
                        ("cleared", live.cleared, replay.cleared)):
        assert (a is None) == (b is None), f"{label}: live {a} replay {b}"
        if a is not None:
            assert abs(a - b) <= LIVE_REPLAY_TOLERANCE_S, f"{label}: live {a - b:+.3f} s"
