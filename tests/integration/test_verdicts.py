"""The ECU's verdicts on the shipped scenarios, pinned to the injected truth (seeded lockstep runs).

For each scenario, seeds 1 and 2, 10 ms (``sbwsim.lockstep.run_lockstep``):

* every state ``ok`` before the first onset;
* the injected fault ``confirmed`` within its bound after its start (every seed);
* its reconstructed magnitude within its bound of the truth: ``rmse_rel`` = RMS(reconstructed -
  true) over [confirmation, end) / max |true| over [start, end) (the README's definition; the
  issue states a *median* over seeds, so the median of the seeds is bounded);
* no other fault ever ``confirmed`` (or ``not_estimable``, which only follows a confirmation);
* cleared -- every state ``ok`` and every magnitude exactly 0 from then to the run end -- within
  its bound after the end.

Bounds: ``ISSUE`` marks the issue's target (``sbwsim.quality.TARGETS``: detection / isolation /
clearing p90 -- asserted on every seed, stricter -- and the rmse median) where the current ECU meets
it; ``MEASURED`` marks a bound set to the number measured on these seeds with the calibration of
commit dca9cac plus at most 20 %, where the issue's target is not met (or the issue has none).
Each ``MEASURED`` line gives the measured values.  Never loosen a bound to make a test pass.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from sbwsim.lockstep import Trace, run_lockstep
from sbwsim.campaignstats import quantile

pytestmark = pytest.mark.slow

PERIOD = 0.01
SEEDS = (1, 2)
CONFIRMED, NOT_ESTIMABLE, NOT_ISOLABLE = FaultState.CONFIRMED, FaultState.NOT_ESTIMABLE, FaultState.NOT_ISOLABLE


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Per injected fault [s] and [fraction]; ``None``: not asserted (an ill-posed pair is not
    expected to be confirmed)."""

    target: str
    detect_s: float | None
    confirm_s: float | None
    rmse_median: float | None
    clear_s: float


FAULTY = {
    "yaw-rate-step": [Bounds("yaw_rate_sensor",
                             detect_s=0.05,         # ISSUE (measured 0.00 / 0.01)
                             confirm_s=0.3,         # ISSUE (measured 0.00 / 0.01)
                             rmse_median=0.05,      # ISSUE median (measured 0.051 / 0.038, median 0.044)
                             clear_s=0.5)],         # ISSUE (measured 0.01 / 0.00)
    "steering-angle-step": [Bounds("steering_angle_sensor",
                                   detect_s=0.05,   # ISSUE (measured 0.00 / 0.00)
                                   confirm_s=0.67,  # MEASURED 0.56 / 0.55 (+20 %); the 0.5 is NOT met
                                   rmse_median=0.05,   # ISSUE median (measured 0.019 / 0.021)
                                   clear_s=0.5)],   # ISSUE (measured 0.00 / 0.00)
    "paper-fig8": [Bounds("cornering_stiffness",
                          detect_s=0.25,            # ISSUE (measured 0.24 / 0.24)
                          confirm_s=1.03,           # MEASURED 0.86 / 0.74 (+20 %); the 0.8 is NOT met
                          rmse_median=0.062,        # MEASURED 0.058 / 0.045, median 0.0516 (+20 %); issue 0.05 NOT met
                          clear_s=3.14)],           # MEASURED 2.08 / 2.62 (+20 %); the 0.5 is NOT met
    "damping-step": [Bounds("damping",
                            detect_s=0.56,          # MEASURED 0.47 / 0.44 (+20 %); the 0.25 is NOT met
                            confirm_s=0.5,          # ISSUE (measured 0.47 / 0.44)
                            rmse_median=0.07,       # MEASURED 0.056 / 0.061, median 0.058 (+20 %); no issue target
                            clear_s=0.5)],          # ISSUE (measured 0.45 / 0.44)
    "paper-fig9-11": [Bounds("yaw_rate_sensor",
                             detect_s=0.31,         # MEASURED 0.26 / 0.23 (+20 %); the 0.2 is NOT met
                             confirm_s=0.8,         # ISSUE (measured 0.70 / 0.65)
                             rmse_median=0.10,      # ISSUE median (measured 0.063 / 0.106, median 0.084)
                             clear_s=1.39),         # MEASURED 0.13 / 1.16 (+20 %); the 0.5 is NOT met
                      Bounds("damping",
                             detect_s=0.31,         # MEASURED as above (one detection for both faults)
                             confirm_s=0.8,         # ISSUE (measured 0.70 / 0.65)
                             rmse_median=0.48,      # MEASURED 0.451 / 0.363, median 0.407 (+18 %); issue 0.30 NOT met
                             clear_s=1.39)],        # MEASURED 0.13 / 1.16 (+20 %); the 0.5 is NOT met
    # C_af -30 % with a steering-angle bias: not isolable (model.md); nothing may be confirmed
    # (detection: no issue target; the not-isolable report below bounds it)
    "ill-posed-caf-delta-bias": [Bounds("cornering_stiffness", detect_s=None, confirm_s=None, rmse_median=None,
                                        clear_s=0.5),        # ISSUE (measured 0.00 / 0.00)
                                 Bounds("steering_angle_sensor", detect_s=None, confirm_s=None, rmse_median=None,
                                        clear_s=0.5)],       # ISSUE (measured 0.00 / 0.00)
}
#: ill-posed: ``not_isolable`` reported for both faults (ISSUE: rate 1) within this [s] of the
#: onset: MEASURED first not-isolable state, see test_ill_posed_pair_is_not_isolable.
NOT_ISOLABLE_WITHIN_S = 0.25   # MEASURED 0.21 / 0.18 (+19 %)


@functools.lru_cache(maxsize=None)
def trace(name: str, seed: int) -> Trace:
    return run_lockstep(name, PERIOD, seed=seed)


def first_time(trace: Trace, mask: np.ndarray, start_s: float) -> float | None:
    """Delay [s] from ``start_s`` to the first period with ``mask`` at or after it."""
    hits = np.flatnonzero(mask & (trace.time_s >= start_s - 1e-9))
    return float(trace.time_s[hits[0]] - start_s) if hits.size else None


def any_not_ok(trace: Trace) -> np.ndarray:
    return np.any([trace.states[name] != FaultState.OK for name in FAULT_NAMES], axis=0)


def clear_delay(trace: Trace, end_s: float) -> float | None:
    """From ``end_s`` to the first period from which on every state is ok and every magnitude 0."""
    clean = ~any_not_ok(trace) & np.all([trace.reconstructed[name] == 0.0 for name in FAULT_NAMES], axis=0)
    after = trace.time_s >= end_s - 1e-9
    bad = np.flatnonzero(after & ~clean)
    if not bad.size:
        return 0.0
    if bad[-1] == trace.time_s.size - 1:
        return None                                     # never cleared before the run end
    return float(trace.time_s[bad[-1]] + PERIOD - end_s)


def fault_of(trace: Trace, target: str):
    return next(f for f in trace.scenario.faults if f.target == target)


def rmse_rel(trace: Trace, target: str) -> float | None:
    fault = fault_of(trace, target)
    t = trace.time_s
    active = (t >= fault.start_s - 1e-9) & (t < fault.end_s - 1e-9)
    confirmed = np.flatnonzero(active & (trace.states[target] == CONFIRMED))
    if not confirmed.size:
        return None
    sel = active & (t >= t[confirmed[0]])
    error = trace.reconstructed[target][sel] - trace.truth[target][sel]
    return float(np.sqrt(np.mean(error ** 2)) / np.max(np.abs(trace.truth[target][active])))


CASES = [(name, seed) for name in FAULTY for seed in SEEDS]


@pytest.mark.parametrize("name, seed", CASES + [("no-fault-60s", s) for s in SEEDS])
def test_ok_before_the_onset(name, seed):
    tr = trace(name, seed)
    onset = min((f.start_s for f in tr.scenario.faults), default=tr.time_s[-1] + PERIOD)
    before = tr.time_s < onset - 1e-9
    assert before.any()
    assert not np.any(any_not_ok(tr)[before]), name
    for fault in FAULT_NAMES:
        assert np.all(tr.reconstructed[fault][before] == 0.0), fault


@pytest.mark.parametrize("name, seed", CASES)
def test_no_other_fault_is_ever_confirmed(name, seed):
    tr = trace(name, seed)
    expected = {b.target for b in FAULTY[name] if b.confirm_s is not None}
    for fault in FAULT_NAMES:
        if fault not in expected:
            seen = set(np.unique(tr.states[fault]).tolist())
            assert not seen & {int(CONFIRMED), int(NOT_ESTIMABLE)}, (fault, seen)
            assert np.all(tr.reconstructed[fault] == 0.0), fault


@pytest.mark.parametrize("name, seed", CASES)
def test_detected_and_the_right_fault_confirmed_in_time(name, seed):
    tr = trace(name, seed)
    for bounds in FAULTY[name]:
        fault = fault_of(tr, bounds.target)
        detect = first_time(tr, any_not_ok(tr), fault.start_s)
        assert detect is not None and fault.start_s + detect < fault.end_s, bounds.target
        if bounds.detect_s is not None:
            assert detect <= bounds.detect_s + 1e-9, (bounds.target, detect)
        if bounds.confirm_s is None:
            continue
        confirm = first_time(tr, tr.states[bounds.target] == CONFIRMED, fault.start_s)
        assert confirm is not None and confirm <= bounds.confirm_s + 1e-9, (bounds.target, confirm)
        assert fault.start_s + confirm < fault.end_s


@pytest.mark.parametrize("name", [n for n in FAULTY if any(b.rmse_median is not None for b in FAULTY[n])])
def test_reconstructed_magnitude_close_to_the_truth(name):
    for bounds in FAULTY[name]:
        if bounds.rmse_median is None:
            continue
        errors = [rmse_rel(trace(name, seed), bounds.target) for seed in SEEDS]
        assert all(e is not None for e in errors), (bounds.target, errors)
        median = quantile(errors, 0.5)
        assert median <= bounds.rmse_median, (bounds.target, errors, median)


@pytest.mark.parametrize("name, seed", CASES)
def test_cleared_after_the_end(name, seed):
    tr = trace(name, seed)
    for bounds in FAULTY[name]:
        fault = fault_of(tr, bounds.target)
        assert fault.end_s < tr.time_s[-1]
        delay = clear_delay(tr, fault.end_s)
        assert delay is not None and delay <= bounds.clear_s + 1e-9, (bounds.target, delay)


@pytest.mark.parametrize("seed", SEEDS)
def test_ill_posed_pair_is_not_isolable(seed):
    tr = trace("ill-posed-caf-delta-bias", seed)
    start = min(f.start_s for f in tr.scenario.faults)
    for target in ("cornering_stiffness", "steering_angle_sensor"):
        delay = first_time(tr, tr.states[target] == NOT_ISOLABLE, start)
        assert delay is not None and delay <= NOT_ISOLABLE_WITHIN_S + 1e-9, (target, delay)
    # both named as candidates while not isolable, and nothing estimated
    flagged = np.flatnonzero(tr.states["cornering_stiffness"] == NOT_ISOLABLE)
    assert all({"cornering_stiffness", "steering_angle_sensor"} <= set(tr.candidates[k]) for k in flagged)
    for fault in FAULT_NAMES:
        assert np.all(tr.reconstructed[fault] == 0.0), fault


@pytest.mark.parametrize("seed", SEEDS)
def test_no_fault_run_stays_ok(seed):
    """ISSUE: <= 0.1 confirmed false alarms / min; measured: no non-ok period at all (asserted)."""
    tr = trace("no-fault-60s", seed)
    assert tr.time_s[-1] >= 59.0
    assert not np.any(any_not_ok(tr))
    for fault in FAULT_NAMES:
        assert np.all(tr.reconstructed[fault] == 0.0), fault
