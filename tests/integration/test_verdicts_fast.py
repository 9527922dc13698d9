"""Fast verdict checks for the mutation benchmark: short seeded lockstep runs pinned to the truth.

The shipped fault scenarios, shortened (``sbwsim.lockstep.run_lockstep`` at 10 ms, seeds 1 and
2): every fault starts at 2 s, lasts ``length`` s, and the run ends ``tail`` s later -- about
0.6-1.2 s of CPU per run, so ``benchmarks.mutation`` can run this file once per mutant.  Per run:

* every state ``ok`` and every magnitude 0 before the onset;
* the injected fault detected and ``confirmed`` within its bound after the onset;
* its reconstructed magnitude within its bound of the truth: RMS(reconstructed - true) over the
  second half of the fault interval / max |true| (after the convergence transient: the runs are
  short);
* no other fault ever ``confirmed`` or ``not_estimable``, and its magnitude exactly 0 throughout;
* every state ``ok`` and every magnitude 0 from at most ``clear_s`` after the end to the run end;
* the ill-posed pair (C_af with a steering-angle bias): both ``not_isolable`` within 0.25 s,
  both named as candidates, nothing estimated.

Bounds: ``ISSUE`` / ``VERDICTS`` are those of ``tests/integration/test_verdicts.py`` (the issue's target, or
that file's measured bound) where these short runs meet them; ``MEASURED`` is the largest value of
the two seeds on these short runs (commit f21b5d3) plus 20 %, with the values given.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from ecu.fdi.core import CoreTuning
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import Scenario, load_scenario
from sbwsim.lockstep import Trace, run_lockstep

PERIOD = 0.01
ONSET = 2.0
CONFIRMED, NOT_ESTIMABLE, NOT_ISOLABLE = FaultState.CONFIRMED, FaultState.NOT_ESTIMABLE, FaultState.NOT_ISOLABLE


@dataclasses.dataclass(frozen=True)
class Bounds:
    target: str
    detect_s: float
    confirm_s: float | None          # None: must never be confirmed (ill-posed pair)
    rmse: float | None
    clear_s: float


@dataclasses.dataclass(frozen=True)
class Case:
    scenario: str
    length_s: float
    tail_s: float
    bounds: tuple[Bounds, ...]


CASES = {
    "yaw-rate-step": Case("yaw-rate-step", 1.5, 1.0, (
        Bounds("yaw_rate_sensor", detect_s=0.05,      # ISSUE (measured 0.01 / 0.00)
               confirm_s=0.3,                          # ISSUE (measured 0.01 / 0.00)
               rmse=0.084,                             # MEASURED 0.070 / 0.059 (+20 %)
               clear_s=0.5),)),                        # ISSUE (measured 0.00 / 0.00)
    "steering-angle-step": Case("steering-angle-step", 1.5, 1.0, (
        Bounds("steering_angle_sensor", detect_s=0.05,   # ISSUE (measured 0.00 / 0.00)
               confirm_s=0.5,                            # ISSUE (measured 0.25 / 0.25)
               rmse=0.05,                                # ISSUE (measured 0.027 / 0.017)
               clear_s=0.5),)),                          # ISSUE (measured 0.00 / 0.00)
    "paper-fig8": Case("paper-fig8", 3.0, 3.5, (
        Bounds("cornering_stiffness", detect_s=0.25,  # ISSUE (measured 0.18 / 0.17)
               confirm_s=0.8,                          # ISSUE (measured 0.29 / 0.67)
               rmse=0.08,                              # MEASURED 0.024 / 0.066 (+20 %)
               clear_s=3.14),)),                       # VERDICTS (measured 1.30 / 0.83)
    "damping-step": Case("damping-step", 2.0, 1.0, (
        Bounds("damping", detect_s=0.56,              # VERDICTS (measured 0.37 / 0.39)
               confirm_s=0.5,                          # ISSUE (measured 0.37 / 0.39)
               rmse=0.074,                             # MEASURED 0.048 / 0.061 (+20 %)
               clear_s=0.5),)),                        # ISSUE (measured 0.42 / 0.41)
    "paper-fig9-11": Case("paper-fig9-11", 4.0, 2.0, (
        Bounds("yaw_rate_sensor", detect_s=0.31,      # VERDICTS (measured 0.22 / 0.24)
               confirm_s=1.0,                          # MEASURED 0.77 / 0.83 (+20 %); the 0.8 NOT met
               rmse=0.10,                              # ISSUE (measured 0.046 / 0.084)
               clear_s=0.5),                           # ISSUE (measured 0.14 / 0.16)
        Bounds("damping", detect_s=0.31, confirm_s=1.0,   # as above (one detection for both)
               rmse=0.52,                                 # MEASURED 0.387 / 0.426 (+20 %)
               clear_s=0.5))),                            # ISSUE (measured 0.14 / 0.16)
    "ill-posed-caf-delta-bias": Case("ill-posed-caf-delta-bias", 1.5, 1.0, (
        Bounds("cornering_stiffness", detect_s=0.05, confirm_s=None, rmse=None,   # measured 0.00 / 0.00
               clear_s=0.5),                                                       # ISSUE (measured 0.00)
        Bounds("steering_angle_sensor", detect_s=0.05, confirm_s=None, rmse=None, clear_s=0.5))),
}
NOT_ISOLABLE_WITHIN_S = 0.25          # VERDICTS (measured 0.16 / 0.15)


def shortened(case: Case, seed: int) -> Scenario:
    sc = load_scenario(case.scenario)
    faults = tuple(dataclasses.replace(f, start_s=ONSET, end_s=ONSET + case.length_s) for f in sc.faults)
    return dataclasses.replace(sc, faults=faults, duration_s=ONSET + case.length_s + case.tail_s, seed=seed)


@functools.lru_cache(maxsize=None)
def trace(name: str, seed: int, compiled: bool = True) -> Trace:
    """The short run of ``name``; ``compiled`` False: the readable Python diagnosis (the oracle)."""
    return run_lockstep(shortened(CASES[name], seed), PERIOD, tuning=CoreTuning(compiled=compiled))


def any_not_ok(tr: Trace) -> np.ndarray:
    return np.any([tr.states[name] != FaultState.OK for name in FAULT_NAMES], axis=0)


def first_after(tr: Trace, mask: np.ndarray, start_s: float) -> float | None:
    hits = np.flatnonzero(mask & (tr.time_s >= start_s - 1e-9))
    return float(tr.time_s[hits[0]] - start_s) if hits.size else None


def check_case(name: str, seed: int, compiled: bool = True) -> None:
    case, tr = CASES[name], trace(name, seed, compiled)
    t = tr.time_s
    before = t < ONSET - 1e-9
    assert not np.any(any_not_ok(tr)[before]), "not ok before the onset"
    for fault in FAULT_NAMES:
        assert np.all(tr.reconstructed[fault][before] == 0.0), fault
    end = ONSET + case.length_s
    active = (t >= ONSET - 1e-9) & (t < end - 1e-9)
    expected = {b.target for b in case.bounds if b.confirm_s is not None}
    for b in case.bounds:
        detect = first_after(tr, any_not_ok(tr), ONSET)
        assert detect is not None and detect <= b.detect_s + 1e-9, (b.target, "detect", detect)
        if b.confirm_s is not None:
            confirm = first_after(tr, tr.states[b.target] == CONFIRMED, ONSET)
            assert confirm is not None and confirm <= b.confirm_s + 1e-9, (b.target, "confirm", confirm)
            late = active & (t >= ONSET + 0.5 * case.length_s - 1e-9)
            error = tr.reconstructed[b.target][late] - tr.truth[b.target][late]
            rmse = float(np.sqrt(np.mean(error ** 2)) / np.max(np.abs(tr.truth[b.target][active])))
            assert rmse <= b.rmse, (b.target, "rmse", rmse)
        clean = ~any_not_ok(tr) & np.all([tr.reconstructed[f] == 0.0 for f in FAULT_NAMES], axis=0)
        bad = np.flatnonzero((t >= end - 1e-9) & ~clean)
        assert not bad.size or (bad[-1] < t.size - 1 and t[bad[-1]] + PERIOD - end <= b.clear_s + 1e-9), \
            (b.target, "clear", t[bad[-1]] + PERIOD - end if bad.size else 0.0)
    for fault in FAULT_NAMES:
        if fault not in expected:
            seen = set(np.unique(tr.states[fault]).tolist())
            assert not seen & {int(CONFIRMED), int(NOT_ESTIMABLE)}, (fault, seen)
            assert np.all(tr.reconstructed[fault] == 0.0), fault
    if name == "ill-posed-caf-delta-bias":
        for target in ("cornering_stiffness", "steering_angle_sensor"):
            delay = first_after(tr, tr.states[target] == NOT_ISOLABLE, ONSET)
            assert delay is not None and delay <= NOT_ISOLABLE_WITHIN_S + 1e-9, (target, "not_isolable", delay)
        flagged = np.flatnonzero(tr.states["cornering_stiffness"] == NOT_ISOLABLE)
        assert all({"cornering_stiffness", "steering_angle_sensor"} <= set(tr.candidates[k]) for k in flagged)


@pytest.mark.parametrize("seed", (1, 2))
@pytest.mark.parametrize("name", list(CASES))
def test_short_run_verdicts_against_the_truth(name, seed):
    check_case(name, seed)
