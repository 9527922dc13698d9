"""Kill tests for the mutation benchmark of the decision layer (``benchmarks/mutation.py``, docs/mutation.md).

The product runs the compiled kernels (``CoreTuning(compiled=True)``, the default): the Python
:class:`~ecu.fdi.diagnosis.FaultDiagnosis` is the readable specification and the oracle, and only
its constructor (thresholds, averaging gain) and ``_grid_index`` are inherited by
:class:`~ecu.fdi.compileddiagnosis.CompiledFaultDiagnosis`.  A test that runs the product only
therefore cannot fail when the Python decision rules are broken.  This file runs them:

* the short seeded runs of ``tests/integration/test_verdicts_fast.py`` on the oracle
  (``compiled=False``), pinned to the plant's truth with the same bounds as the product;
* the same runs on product and oracle give identical states and candidates period for period and
  magnitudes equal to 1e-9 relative (the documented contract of the two implementations);
* unit checks of documented rules the short runs do not reach (threshold edge cases, the averaging
  window, the grid-speed rounding, the not-estimable rule), on the product where it shares the code.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi import diagnosiskernel as dk
from ecu.fdi.compileddiagnosis import CompiledFaultDiagnosis
from ecu.fdi.core import CoreTuning, EcuCore
from ecu.fdi.decision import DecisionTuning, Thresholds, confirmable
from ecu.fdi.diagnosis import FaultDiagnosis
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from tests.integration.test_verdicts_fast import CASES, check_case, trace
from tests.verdictcompare import assert_identical_verdicts



# ------------------------------------------------------------------- thresholds (both paths)

def test_one_onset_candidate_adds_nothing_to_the_isolation_threshold():
    # separation window = one period (or less): a single onset candidate, no union bound:
    # h_isolate = h_exclude + ln(1)
    for window in (0.01, 0.004):
        th = Thresholds.from_rates(DecisionTuning(separation_window_s=window), 11, 0.01)
        assert th.isolate == pytest.approx(th.exclude, rel=1e-14), window
    th = Thresholds.from_rates(DecisionTuning(separation_window_s=0.02), 11, 0.01)
    assert th.isolate == pytest.approx(th.exclude + math.log(2.0), rel=1e-14)


# --------------------------------------------------------- decision rules on synthetic statistics
#
# The same situation is put to the oracle's method and to the compiled kernel's function that
# mirrors it (``ecu.fdi.diagnosiskernel``, called compiled), each with the constants of its own
# diagnosis object (thresholds, averaging gain, horizon, window from calibration.toml).

Y, S, C, D = FAULT_NAMES
PERIOD = 0.01


@functools.lru_cache(maxsize=None)
def _diagnoses():
    calibration = load_calibration().with_period(PERIOD)
    return EcuCore(calibration, CoreTuning(compiled=False)).diagnosis, EcuCore(calibration).diagnosis


def oracle() -> FaultDiagnosis:
    d = _diagnoses()[0]
    d.reset(np.zeros(4))
    return d


def product() -> CompiledFaultDiagnosis:
    return _diagnoses()[1]


def index(faults: tuple[str, ...]) -> int:
    return _diagnoses()[0].hypotheses.index(tuple(n for n in FAULT_NAMES if n in faults))


def score_array(values: dict[tuple[str, ...], float]) -> np.ndarray:
    scores = np.full(len(_diagnoses()[0].hypotheses), -math.inf)
    scores[0] = 0.0
    for faults, v in values.items():
        scores[index(faults)] = v
    return scores


def ill_array(*ill: tuple[str, ...]) -> np.ndarray:
    out = np.zeros(len(_diagnoses()[0].hypotheses), dtype=bool)
    for faults in ill:
        out[index(faults)] = True
    return out


@dataclasses.dataclass
class Undecided:
    states: dict[str, FaultState]
    candidates: tuple[str, ...]
    gap_rate: float
    gap_previous: float


def undecided_both(scores: dict, best: tuple[str, ...], periods_since_start: int, gap_rate: float = 0.0,
                   gap_previous: float | None = None, ill: tuple = ()) -> list[Undecided]:
    """``_undecided`` of the oracle and ``diagnosiskernel._undecided`` (compiled) on one situation:
    an open episode ``periods_since_start`` periods old, nothing not isolable or suspected yet."""
    s, b, ill_ = score_array(scores), index(best), ill_array(*ill)
    d = oracle()
    d.scores[:] = s
    d.detected, d.k, d.episode_start = True, 100 + periods_since_start, 100
    d.gap_rate, d._gap_previous = gap_rate, gap_previous
    v = d._undecided(b, ill_)
    assert v.detected is True and v.best == best          # an open episode, whatever the states
    out = [Undecided(v.states, v.candidates, d.gap_rate, d._gap_previous)]
    p = product()
    _, _, fs, ist, _, _ = dk.empty_state(len(p.hypotheses))
    ist[dk.DETECTED], ist[dk.K], ist[dk.EPISODE_START] = 1, 100 + periods_since_start, 100
    fs[dk.GAP_RATE] = gap_rate
    if gap_previous is not None:
        fs[dk.GAP_PREVIOUS], ist[dk.HAS_GAP] = gap_previous, 1
    codes = np.zeros(4, dtype=np.int64)
    dk._undecided(b, ill_, s.copy(), fs, ist, p._faults, p._subset, p._cf, codes)
    states = {name: FaultState(int(c)) for name, c in zip(FAULT_NAMES, codes)}
    out.append(Undecided(states, tuple(n for n in FAULT_NAMES if states[n] is FaultState.NOT_ISOLABLE),
                         float(fs[dk.GAP_RATE]), float(fs[dk.GAP_PREVIOUS])))
    return out


def exact_gap(gap: float, above: float) -> tuple[float, float]:
    """Two scores above ``above`` whose floating-point difference is exactly ``gap``."""
    for i in range(1000):
        best = above + gap + 0.125 * i
        rival = best - gap
        if best - rival == gap and rival >= above:
            return best, rival
    raise AssertionError("no exact pair")


def _th():
    return _diagnoses()[0].thresholds


def _window_periods() -> int:
    window = _diagnoses()[0].tuning.separation_window_s
    n = round(window / PERIOD)
    assert n * PERIOD == window      # exact: the edge cases below rely on it
    return n


def test_a_rival_whose_gap_cannot_grow_makes_both_not_isolable_after_the_window():
    th, n = _th(), _window_periods()
    scores = {(C,): th.detect + 6.0, (S,): th.detect + 3.0}          # gap 3 nats < h_isolate, no growth
    for r in undecided_both(scores, (C,), n, gap_previous=3.0):
        assert r.candidates == (S, C)
        assert r.states == {Y: FaultState.OK, S: FaultState.NOT_ISOLABLE, C: FaultState.NOT_ISOLABLE,
                            D: FaultState.OK}
    # one period before the separation window is over: only suspected, no projection yet
    for r in undecided_both(scores, (C,), n - 1, gap_previous=3.0):
        assert r.candidates == ()
        assert r.states == {Y: FaultState.OK, S: FaultState.SUSPECTED, C: FaultState.SUSPECTED, D: FaultState.OK}


def test_a_projected_gap_of_exactly_h_isolate_is_enough_to_isolate():
    th, n = _th(), _window_periods()
    best, rival = exact_gap(th.isolate, above=th.detect)          # gap exactly h_isolate, no growth
    for r in undecided_both({(C,): best, (S,): rival}, (C,), n, gap_previous=th.isolate):
        assert r.candidates == (), "projected == h_isolate is isolable (not_isolable needs < h_isolate)"


def test_the_projection_adds_the_averaged_gap_rate_over_the_horizon():
    th, n = _th(), _window_periods()
    horizon = oracle().tuning.horizon_s
    gap = th.isolate - 1.5
    # a growing gap (rate 1 nat/s over the 2 s horizon: +2 nats) will separate the two: no flag
    for r in undecided_both({(C,): 40.0, (S,): 40.0 - gap}, (C,), n, gap_rate=1.0, gap_previous=gap):
        assert gap + 1.0 * horizon >= th.isolate and r.candidates == ()
    # a shrinking one is not extrapolated downwards (max(rate, 0)): still flagged, never "more" isolable
    for r in undecided_both({(C,): 40.0, (S,): 40.0 - gap}, (C,), n, gap_rate=-5.0, gap_previous=gap):
        assert r.candidates == (S, C)
    # no growth, gap below h_isolate by 1.5: flagged (an offset added to the rate would hide it)
    for r in undecided_both({(C,): 40.0, (S,): 40.0 - gap}, (C,), n, gap_rate=0.0, gap_previous=gap):
        assert r.candidates == (S, C)
    # a rate that only just fails: 0.7 nat/s * 2 s = 1.4 < 1.5
    for r in undecided_both({(C,): 40.0, (S,): 40.0 - gap}, (C,), n, gap_rate=0.7, gap_previous=gap):
        assert r.candidates == (S, C)


def test_the_gap_rate_is_an_exponential_average_over_the_separation_window():
    """``gap_rate += a (dgap/T - gap_rate)`` with ``a = 1 - exp(-T / window)``: after one window
    of a constant rate the average has covered 1 - 1/e of the step."""
    n = _window_periods()
    window = oracle().tuning.separation_window_s
    a = 1.0 - math.exp(-PERIOD / window)
    assert oracle()._a_rate == pytest.approx(a, rel=1e-12)
    assert product()._cf[dk.A_RATE] == pytest.approx(a, rel=1e-12)
    assert (1.0 - a) ** n == pytest.approx(math.exp(-1.0), rel=1e-9)
    # one step: the gap grew by 0.05 nats in a period = 5 nats/s, from an average of 1 nat/s
    for r in undecided_both({(C,): 40.0, (S,): 37.0}, (C,), n, gap_rate=1.0, gap_previous=2.95):
        assert r.gap_rate == pytest.approx(1.0 + a * (0.05 / PERIOD - 1.0), rel=1e-9)
        assert r.gap_previous == 3.0
    # no previous gap (first period with a rival) or an infinite one: the average is not updated
    for previous in (None, -math.inf):
        for r in undecided_both({(C,): 40.0, (S,): 37.0}, (C,), n, gap_rate=1.0, gap_previous=previous):
            assert r.gap_rate == 1.0 and r.gap_previous == 3.0


def test_the_strongest_rival_is_the_best_non_nested_explanation_above_detection():
    th = _th()
    # (S, C) is a superset of the best (C,): never its rival, however close; (Y,) below h_detect
    # does not explain the data; of (S,) and (D,) the stronger one, (D,), is the rival
    scores = {(C,): 40.0, (S, C): 39.9, (Y,): th.detect - 1e-9, (S,): th.detect, (D,): th.detect + 1.0}
    d = oracle()
    d.scores[:] = score_array(scores)
    assert d._strongest_rival(index((C,))) == index((D,))
    p = product()
    assert dk._strongest_rival(index((C,)), score_array(scores), p._subset, p._cf) == index((D,))
    # a rival at exactly h_detect explains the data (>=)
    scores = {(C,): 40.0, (S,): th.detect}
    d.scores[:] = score_array(scores)
    assert d._strongest_rival(index((C,))) == index((S,))
    assert dk._strongest_rival(index((C,)), score_array(scores), p._subset, p._cf) == index((S,))
    # no other explanation above h_detect: no rival (0), and no projection
    scores = {(C,): 40.0, (Y,): th.detect - 1.0, (S, C): 39.0}
    d.scores[:] = score_array(scores)
    assert d._strongest_rival(index((C,))) == 0
    assert dk._strongest_rival(index((C,)), score_array(scores), p._subset, p._cf) == 0
    for r in undecided_both({(Y,): 40.0, (S,): th.detect - 1.0}, (Y,), 2 * _window_periods(), gap_previous=0.0):
        assert r.candidates == () and r.states[Y] is FaultState.SUSPECTED
    # equal scores: the first (lowest index) stays the rival (strict >)
    scores = {(C,): 40.0, (Y,): 30.0, (D,): 30.0}
    d.scores[:] = score_array(scores)
    assert d._strongest_rival(index((C,))) == index((Y,))
    assert dk._strongest_rival(index((C,)), score_array(scores), p._subset, p._cf) == index((Y,))


def test_the_suspected_set_takes_explanations_above_detection_within_h_isolate():
    th = _th()
    best, behind = exact_gap(th.isolate, above=th.detect)
    # (D,) exactly h_isolate behind the best: too far; (S,) just within h_isolate: suspected
    scores = {(C,): best, (D,): behind, (S,): math.nextafter(behind, math.inf)}
    for r in undecided_both(scores, (C,), 0):
        assert r.states == {Y: FaultState.OK, S: FaultState.SUSPECTED, C: FaultState.SUSPECTED, D: FaultState.OK}
    # close to the best but just below h_detect: does not explain the data; at exactly h_detect: suspected
    for r in undecided_both({(C,): th.detect + 1.0, (Y,): math.nextafter(th.detect, -math.inf)}, (C,), 0):
        assert r.states[Y] is FaultState.OK and r.states[C] is FaultState.SUSPECTED
    for r in undecided_both({(C,): th.detect + 1.0, (Y,): th.detect}, (C,), 0):
        assert r.states[Y] is FaultState.SUSPECTED


def test_an_ill_posed_best_explanation_is_not_isolable_once_it_beats_its_subsets():
    th = _th()
    pair = (S, C)
    best, behind = exact_gap(th.isolate, above=th.detect)
    beaten = {pair: best, (S,): behind, (C,): behind - 1.0}     # (S,) exactly h_isolate behind: beaten
    for r in undecided_both(beaten, pair, 0, ill=(pair,)):
        assert r.candidates == (S, C)
        assert r.states[S] is FaultState.NOT_ISOLABLE and r.states[C] is FaultState.NOT_ISOLABLE
    close = {pair: best, (S,): math.nextafter(behind, math.inf), (C,): 30.0}   # (S,) explains it nearly as well
    for r in undecided_both(close, pair, 0, ill=(pair,)):
        assert r.candidates == ()
        assert r.states[S] is FaultState.SUSPECTED and r.states[C] is FaultState.SUSPECTED
    for r in undecided_both(beaten, pair, 0):                           # well posed: just suspected
        assert r.candidates == ()
    # every subset counts, hypothesis 1 (the yaw-rate sensor) included
    for r in undecided_both({(Y, D): 60.0, (Y,): 59.0, (D,): 20.0}, (Y, D), 0, ill=((Y, D),)):
        assert r.candidates == ()
    for r in undecided_both({(Y, D): 60.0, (D,): 59.0, (Y,): 20.0}, (Y, D), 0, ill=((Y, D),)):
        assert r.candidates == ()


def confirmable_both(j: tuple[str, ...], scores: dict, ill: tuple = ()) -> list[bool]:
    """``ecu.fdi.decision.confirmable`` (with the oracle's ``_hidden``) and the kernel's
    ``_confirmable`` (compiled) on the calibrated thresholds, ``ill`` the ill-posed hypotheses."""
    d, p = _diagnoses()
    s, jj, ill = score_array(scores), index(j), ill_array(*ill)
    return [confirmable(jj, s, d.hypotheses, ill, lambda i: d._hidden(i, jj), d.thresholds),
            dk._confirmable(jj, s, p._faults, p._subset, ill, p.bank.cov_t, p._fault_state, p._cf)]


def test_confirmation_ties_on_the_calibrated_thresholds():
    th = _th()
    assert confirmable_both((Y,), {(Y,): th.detect}) == [True, True]                       # W = h_detect
    assert confirmable_both((Y,), {(Y,): math.nextafter(th.detect, -math.inf)}) == [False, False]
    best, behind = exact_gap(th.isolate, above=th.detect)
    # a non-nested rival exactly h_isolate behind is beaten (the gap must not be < h_isolate)
    assert confirmable_both((Y,), {(Y,): best, (S,): behind}) == [True, True]
    assert confirmable_both((Y,), {(Y,): best, (S,): math.nextafter(behind, math.inf)}) == [False, False]
    # a superset exactly h_isolate better justifies its extra fault: the subset is not confirmed
    assert confirmable_both((Y,), {(Y, D): best, (Y,): behind}) == [False, False]
    assert confirmable_both((Y,), {(Y, D): best, (Y,): math.nextafter(behind, math.inf)}) == [True, True]


def test_an_ill_posed_superset_that_can_hide_the_minimum_fault_blocks_the_confirmation():
    th = _th()
    g_min = _diagnoses()[0].tuning.minimum_fault[FAULT_NAMES.index(S)]
    edge = 0.5 * g_min * g_min / th.exclude
    scores = {(C,): 40.0, (S, C): 41.0}
    assert hidden_both(2.0 * edge) == [True, True]          # the superset can still hide a bias
    assert confirmable_both((C,), scores, ill=((S, C),)) == [False, False]
    assert confirmable_both((C,), scores) == [True, True]   # well posed: judged on its score only
    assert hidden_both(0.5 * edge) == [False, False]        # ruled out
    assert confirmable_both((C,), scores, ill=((S, C),)) == [True, True]


def test_the_kernel_cusum_keeps_the_running_onset_on_a_tie():
    assert dk._cusum(1.0, 1.0, 2.0) == (2.0, False)
    assert dk._cusum(1.0, 1.0, math.nextafter(2.0, math.inf)) == (math.nextafter(2.0, math.inf), True)
    assert dk._cusum(-math.inf, 1.0, -5.0) == (-5.0, True)


# ------------------------------------------------------------- end test and level test (both)

@dataclasses.dataclass
class Decided:
    detected: bool
    verdict: int
    states: dict[str, FaultState]
    end_score: float
    relevel_score: float
    relevels: int


def decide_both(faults: tuple[str, ...], end_score: float, end_step: float, relevel_score: float = -math.inf,
                relevel_step: float = -100.0) -> list[Decided]:
    """One ``_decide`` of the oracle and of ``diagnosiskernel._decide`` (compiled) with hypothesis
    ``faults`` confirmed and far ahead of every rival, its end statistic at ``end_score`` and the
    end challenger's one-step log-likelihood ratio ``end_step`` (no restart), the level statistic
    at ``relevel_score`` with step ``relevel_step``."""
    j = index(faults)
    scores = score_array({faults: 200.0})
    out = []
    d = oracle()
    bank = d.bank
    d.scores[:] = scores
    d.detected, d.verdict, d.end_reference, d.k, d.episode_start = True, j, j, 400, 100
    d.onset[j] = 150
    d.end_score, d.relevel_score = end_score, relevel_score
    bank.loglik[:] = 0.0
    bank.loglik[bank.end], bank.loglik[bank.end_fresh] = end_step, -1e3
    bank.loglik[bank.relevel], bank.loglik[bank.relevel_fresh] = relevel_step, -1e3
    v = d._decide(j, ill_array())
    assert v.detected is d.detected                     # the verdict reports whether the episode is open
    out.append(Decided(d.detected, d.verdict, v.states, d.end_score, d.relevel_score, d.relevels))
    p = product()
    p.reset(np.zeros(4))
    b = p.bank
    scores_p, fs, ist = p.scores, p._fs, p._ist
    scores_p[:] = scores
    ist[dk.DETECTED], ist[dk.VERDICT], ist[dk.END_REFERENCE], ist[dk.K], ist[dk.EPISODE_START] = 1, j, j, 400, 100
    p.onset[j] = 150
    fs[dk.END_SCORE], fs[dk.RELEVEL_SCORE] = end_score, relevel_score
    b.loglik[:] = 0.0
    b.loglik[b.end], b.loglik[b.end_fresh] = end_step, -1e3
    b.loglik[b.relevel], b.loglik[b.relevel_fresh] = relevel_step, -1e3
    codes, magnitudes = np.zeros(4, dtype=np.int64), np.zeros(4)
    dk._decide(j, ill_array(), b.mean_t, b.cov_t, b.hypothesis_of, b.loglik, b.info_gain_t, b._onset, scores_p,
               p.onset, fs, ist, p._baseline_mean, p._faults, p._subset, p._fault_state, p._roles, p._cf, codes,
               magnitudes)
    states = {name: FaultState(int(c)) for name, c in zip(FAULT_NAMES, codes)}
    out.append(Decided(bool(ist[dk.DETECTED]), int(ist[dk.VERDICT]), states, float(fs[dk.END_SCORE]),
                       float(fs[dk.RELEVEL_SCORE]), int(ist[dk.RELEVELS])))
    return out


def test_the_end_test_clears_at_h_clear_not_at_h_isolate():
    th = _th()
    assert th.clear < th.isolate                      # 12.8 < 13.7 nats with calibration.toml
    # an end statistic that reaches h_clear (and stays below h_isolate) closes the episode
    start = 0.5 * (th.clear + th.isolate) - 0.25
    for r in decide_both((Y,), start, 0.25):
        assert th.clear <= start + 0.25 < th.isolate
        assert not r.detected and r.verdict == 0
        assert all(s is FaultState.OK for s in r.states.values())
    # exactly h_clear: cleared (>=)
    for r in decide_both((Y,), th.clear, 0.0):
        assert not r.detected and r.verdict == 0
    # just below: still confirmed, the statistic carried on
    below = math.nextafter(th.clear, -math.inf)
    for r in decide_both((Y,), below, 0.0):
        assert r.detected and r.verdict == index((Y,))
        assert r.states[Y] is FaultState.CONFIRMED
        assert r.end_score == below


def test_the_end_statistic_is_a_cusum_of_the_end_challenger():
    th = _th()
    for r in decide_both((Y,), 3.0, 1.5):              # continued: 3 + 1.5 (the fresh pair is far worse)
        assert r.end_score == 4.5 and r.detected
    for r in decide_both((Y,), 3.0, -1.0):
        assert r.end_score == 2.0
    assert 4.5 < th.clear


def test_the_level_test_needs_h_isolate_and_h_isolate_over_gone():
    th = _th()
    # level statistic reaching h_isolate while the end statistic is far below: re-level, both reset
    for r in decide_both((Y,), -50.0, 0.0, relevel_score=th.isolate - 0.5, relevel_step=0.5):
        assert r.relevels == 1 and r.relevel_score == -math.inf and r.end_score == -math.inf
        assert r.states[Y] is FaultState.CONFIRMED
    # exactly h_isolate (>=), exactly h_isolate over the end statistic (0): re-level
    for r in decide_both((Y,), 0.0, 0.0, relevel_score=th.isolate, relevel_step=0.0):
        assert r.relevels == 1 and r.relevel_score == -math.inf
    # below h_isolate: no re-level, the statistic carried on
    for r in decide_both((Y,), -50.0, 0.0, relevel_score=th.isolate - 1.0, relevel_step=0.5):
        assert r.relevels == 0 and r.relevel_score == th.isolate - 0.5
    # "gone" explains the data nearly as well (end statistic within h_isolate): no re-level
    for r in decide_both((Y,), 5.0, 0.0, relevel_score=th.isolate + 4.0, relevel_step=0.5):
        assert 0.0 < r.relevel_score - r.end_score < th.isolate and r.relevels == 0


# ------------------------------------------------------------- not-estimable rule (both)

MULTIPLICATIVE = {C: 0, D: 1}


@dataclasses.dataclass
class Confirmed:
    state: FaultState
    magnitude: float
    info_rate: float
    unexcited: bool


def confirmed_both(name: str, theta: float, info_rate: float, gain_rate: float, unexcited: bool = False,
                   held: float = 123.0) -> list[Confirmed]:
    """``_confirmed`` of the oracle and ``diagnosiskernel._confirmed`` (compiled) with the single
    fault ``name`` confirmed: relative change ``theta`` since onset, averaged information rate
    ``info_rate`` and this period's information gain ``gain_rate * T``."""
    from ecu.fdi.bank import FAULT_STATE
    j, k, i = index((name,)), FAULT_STATE[name], MULTIPLICATIVE.get(name)
    out = []
    d = oracle()
    bank = d.bank
    d.detected, d.verdict, d.baseline = True, j, None
    row = bank.active[j - 1]
    bank.mean[row, k] = bank.mean[bank.null, k] + theta
    bank.info_gain[row, k] = gain_rate * PERIOD
    if i is not None:
        d.info_rate[i] = info_rate
        d.unexcited[name] = unexcited
    d.held[name] = held
    v = d._confirmed(j)
    assert v.detected is True
    out.append(Confirmed(v.states[name], v.magnitudes[name], float(d.info_rate[i]) if i is not None else 0.0,
                         d.unexcited.get(name, False)))
    assert all(v.states[n] is FaultState.OK and v.magnitudes[n] == 0.0 for n in FAULT_NAMES if n != name)
    p = product()
    p.reset(np.zeros(4))
    b, fs, ist = p.bank, p._fs, p._ist
    ist[dk.DETECTED], ist[dk.VERDICT], ist[dk.HAS_BASELINE] = 1, j, 0
    b.mean_t[k, j] = b.mean_t[k, 0] + theta
    b.info_gain_t[k, j] = gain_rate * PERIOD
    n = FAULT_NAMES.index(name)
    if i is not None:
        fs[dk.INFO_RATE + i] = info_rate
        ist[dk.UNEXCITED + i] = int(unexcited)
    fs[dk.HELD + n] = held
    codes, magnitudes = np.zeros(4, dtype=np.int64), np.zeros(4)
    dk._confirmed(b.mean_t, b.info_gain_t, p._baseline_mean, fs, ist, p._faults, p._fault_state, p._cf, codes,
                  magnitudes)
    out.append(Confirmed(FaultState(int(codes[n])), float(magnitudes[n]),
                         float(fs[dk.INFO_RATE + i]) if i is not None else 0.0,
                         bool(ist[dk.UNEXCITED + i]) if i is not None else False))
    return out


def rate_for(separation: float, size: float) -> float:
    """The information rate whose expected separation ``1/2 size^2 I H`` is ``separation``."""
    return separation / (0.5 * size * size * _diagnoses()[0].tuning.horizon_s)


@pytest.mark.parametrize("name", [C, D])
def test_an_excited_multiplicative_fault_is_confirmed_with_its_magnitude(name):
    th, nominal = _th(), _diagnoses()[0]._nominal[MULTIPLICATIVE[name]]
    rate = rate_for(0.75 * th.clear, 0.3)
    for r in confirmed_both(name, -0.3, rate, rate):
        assert r.state is FaultState.CONFIRMED and not r.unexcited
        assert r.magnitude == pytest.approx(-0.3 * nominal, rel=1e-9)


@pytest.mark.parametrize("name", [C, D])
def test_a_fading_excitation_makes_it_not_estimable_with_the_magnitude_held(name):
    th = _th()
    rate = rate_for(0.4 * th.clear, 0.3)                  # below h_clear / 2: not estimable
    for r in confirmed_both(name, -0.3, rate, rate, held=-700.0):
        assert r.state is FaultState.NOT_ESTIMABLE and r.unexcited
        assert r.magnitude == -700.0                      # the last confident magnitude


@pytest.mark.parametrize("name", [C, D])
def test_not_estimable_has_a_hysteresis_from_h_clear_over_two_to_h_clear(name):
    th, nominal = _th(), _diagnoses()[0]._nominal[MULTIPLICATIVE[name]]
    rate = rate_for(0.75 * th.clear, 0.3)                 # between h_clear / 2 and h_clear
    for r in confirmed_both(name, -0.3, rate, rate, unexcited=True, held=-700.0):
        assert r.state is FaultState.NOT_ESTIMABLE and r.magnitude == -700.0
    rate = rate_for(1.25 * th.clear, 0.3)                 # above h_clear: estimable again
    for r in confirmed_both(name, -0.3, rate, rate, unexcited=True, held=-700.0):
        assert r.state is FaultState.CONFIRMED and r.magnitude == pytest.approx(-0.3 * nominal, rel=1e-9)


@pytest.mark.parametrize("name", [C, D])
def test_the_not_estimable_thresholds_are_strict(name):
    """Entry when the expected separation is below h_clear / 2, exit when it is no longer below
    h_clear: exactly at either threshold the fault is estimable.  theta = -1/4 and H = 2 s make
    the separation 1/2 theta^2 I H = I / 16 exactly."""
    th, nominal = _th(), _diagnoses()[0]._nominal[MULTIPLICATIVE[name]]
    assert _diagnoses()[0].tuning.horizon_s == 2.0 and _diagnoses()[0].bank.mean[0, 7:9].tolist() == [0.0, 0.0]
    rate = 8.0 * th.clear                                 # separation exactly h_clear / 2
    assert 0.5 * 0.25 * 0.25 * rate * 2.0 == 0.5 * th.clear
    for r in confirmed_both(name, -0.25, rate, rate):
        assert r.info_rate == rate
        assert r.state is FaultState.CONFIRMED and r.magnitude == -0.25 * nominal
    rate = 16.0 * th.clear                                # separation exactly h_clear, flagged before
    for r in confirmed_both(name, -0.25, rate, rate, unexcited=True, held=-700.0):
        assert r.state is FaultState.CONFIRMED and not r.unexcited


@pytest.mark.parametrize("name", [C, D])
def test_a_small_fault_is_judged_at_the_declared_minimum_size(name):
    th = _th()
    g_min = _diagnoses()[0].tuning.minimum_fault[FAULT_NAMES.index(name)]
    theta = 0.1 * g_min
    rate = rate_for(0.75 * th.clear, g_min)               # enough for g_min, far too little for theta
    for r in confirmed_both(name, theta, rate, rate):
        assert r.state is FaultState.CONFIRMED
    rate = rate_for(0.4 * th.clear, g_min)
    for r in confirmed_both(name, theta, rate, rate):
        assert r.state is FaultState.NOT_ESTIMABLE


@pytest.mark.parametrize("name", [C, D])
def test_the_information_rate_is_averaged_over_the_separation_window(name):
    a = 1.0 - math.exp(-PERIOD / _diagnoses()[0].tuning.separation_window_s)
    for r in confirmed_both(name, -0.3, 1000.0, 3000.0):
        assert r.info_rate == pytest.approx(1000.0 + a * 2000.0, rel=1e-9)


def test_a_confirmed_sensor_fault_reports_its_filter_mean():
    for name in (Y, S):
        for r in confirmed_both(name, 0.02, 0.0, 0.0):
            assert r.state is FaultState.CONFIRMED and r.magnitude == pytest.approx(0.02, rel=1e-9, abs=1e-15)


# ------------------------------------------------- ill-posed supersets, information at confirmation

def hidden_both(variance: float) -> list[bool]:
    """Whether the ill-posed (S, C) can still hide a minimum-size steering-angle bias beyond
    (C,), its variance of that bias being ``variance``: oracle and kernel (compiled)."""
    from ecu.fdi.bank import FAULT_STATE
    sup, sub, k = index((S, C)), index((C,)), FAULT_STATE[S]
    d = oracle()
    d.bank.cov[d.bank.active[sup - 1], k, k] = variance
    p = product()
    p.reset(np.zeros(4))
    p.bank.cov_t[k, k, sup] = variance
    return [d._hidden(sup, sub), dk._hidden(p.bank.cov_t, p._faults, p._fault_state, p._cf, sup, sub)]


def test_an_ill_posed_superset_hides_a_fault_while_its_expected_separation_is_below_h_exclude():
    th = _th()
    g_min = _diagnoses()[0].tuning.minimum_fault[FAULT_NAMES.index(S)]
    edge = 0.5 * g_min * g_min / th.exclude            # the variance at which 1/2 (g/sigma)^2 = h_exclude
    assert hidden_both(2.0 * edge) == [True, True]
    assert hidden_both(0.5 * edge) == [False, False]
    assert hidden_both(0.0) == [True, True]             # no information at all: cannot rule it out
    assert hidden_both(-1e-12) == [True, True]
    for v in (edge, math.nextafter(edge, 0.0), math.nextafter(edge, 1.0)):
        if 0.5 * g_min * g_min / v == th.exclude:       # exactly h_exclude: ruled out (< is strict)
            assert hidden_both(v) == [False, False]
            break
    else:
        pytest.fail("no variance gives exactly h_exclude")


def start_verdict_both(faults: tuple[str, ...], variance: float, periods: int) -> list[np.ndarray]:
    """Information rates (C_af, R_s) after ``_start_verdict`` of ``faults``, ``periods`` after its
    onset, its active filter's variance of every multiplicative fault ``variance``."""
    from ecu.fdi.bank import FAULT_STATE
    j = index(faults)
    d = oracle()
    d.k, d.onset[j] = 500, 500 - periods
    for name in (C, D):
        d.bank.cov[d.bank.active[j - 1], FAULT_STATE[name], FAULT_STATE[name]] = variance
    d._start_verdict(j)
    p = product()
    p.reset(np.zeros(4))
    p._ist[dk.K], p.onset[j] = 500, 500 - periods
    for name in (C, D):
        p.bank.cov_t[FAULT_STATE[name], FAULT_STATE[name], j] = variance
    dk._start_verdict(j, p._fs, p._ist, p.bank.cov_t, p.onset, p.bank._onset, p._faults, p._fault_state, p._cf)
    assert p._ist[dk.VERDICT] == j and d.verdict == j
    return [d.info_rate.copy(), p._fs[dk.INFO_RATE:dk.INFO_RATE + 2].copy()]


def test_the_information_rate_at_confirmation_is_the_mean_since_onset():
    """``I = (1/var - 1/prior) / elapsed``, prior = onset prior + the no-fault filter's variance."""
    from ecu.fdi.bank import FAULT_STATE
    d = oracle()
    j = index((C,))
    k = FAULT_STATE[C]
    prior = d.bank._onset[j, k] + d.bank.cov[d.bank.null, k, k]
    variance = 0.25 * prior
    for rates in start_verdict_both((C,), variance, 40):
        assert rates[0] == pytest.approx((1.0 / variance - 1.0 / prior) / (40 * PERIOD), rel=1e-12)
        assert rates[1] == 0.0                           # not in the hypothesis: not touched
    for rates in start_verdict_both((C,), variance, 0):   # onset this period: one period elapsed
        assert rates[0] == pytest.approx((1.0 / variance - 1.0 / prior) / PERIOD, rel=1e-12)
    for rates in start_verdict_both((C,), 2.0 * prior, 40):   # no information gained: 0, not negative
        assert rates[0] == 0.0
    jd = index((D,))
    kd = FAULT_STATE[D]
    prior_d = d.bank._onset[jd, kd] + d.bank.cov[d.bank.null, kd, kd]
    for rates in start_verdict_both((D,), 0.5 * prior_d, 10):
        assert rates[0] == 0.0
        assert rates[1] == pytest.approx((2.0 / prior_d - 1.0 / prior_d) / (10 * PERIOD), rel=1e-12)


# --------------------------------------------------------------------- grid speed (shared code)

def test_the_ill_posed_table_is_read_at_the_nearest_grid_speed():
    d, p = _diagnoses()
    speeds = d.grid.speeds_m_per_s
    step = speeds[1] - speeds[0]
    for diagnosis in (d, p):
        assert diagnosis._grid_index(speeds[0] + 0.5 * step) == 1            # half-way rounds up
        assert diagnosis._grid_index(speeds[0] + 0.49 * step) == 0
        assert diagnosis._grid_index(speeds[3]) == 3
        assert diagnosis._grid_index(speeds[-1]) == speeds.size - 1
        assert diagnosis._grid_index(speeds[-1] + 10.0) == speeds.size - 1   # clamped at the top


# ------------------------------------------- the statistics of oracle and kernel, period by period

def decision_state(d) -> dict:
    """The decision state of a diagnosis (oracle attributes or the kernel's arrays), comparable."""
    if isinstance(d, CompiledFaultDiagnosis):
        fs, ist = d._fs, d._ist
        has_gap, has_baseline = bool(ist[dk.HAS_GAP]), bool(ist[dk.HAS_BASELINE])
        return {"scores": d.scores.copy(), "onset": [int(v) for v in d.onset[1:]], "k": int(ist[dk.K]),
                "detected": bool(ist[dk.DETECTED]), "verdict": int(ist[dk.VERDICT]),
                "end_reference": int(ist[dk.END_REFERENCE]) if ist[dk.DETECTED] else 0,
                "episode_start": int(ist[dk.EPISODE_START]), "relevels": int(ist[dk.RELEVELS]),
                "end_score": float(fs[dk.END_SCORE]), "relevel_score": float(fs[dk.RELEVEL_SCORE]),
                "gap_rate": float(fs[dk.GAP_RATE]), "gap_previous": float(fs[dk.GAP_PREVIOUS]) if has_gap else None,
                "info_rate": fs[dk.INFO_RATE:dk.INFO_RATE + 2].copy(), "held": fs[dk.HELD:dk.HELD + 4].copy(),
                "unexcited": [bool(v) for v in ist[dk.UNEXCITED:dk.UNEXCITED + 2]],
                "not_isolable": [bool(v) for v in ist[dk.NOT_ISOLABLE:dk.NOT_ISOLABLE + 4]],
                "suspected": [bool(v) for v in ist[dk.SUSPECTED:dk.SUSPECTED + 4]],
                "baseline": d._baseline_mean.copy() if has_baseline else None,
                "gain_mask": d.bank.gain_mask_t.T.copy(), "mean": d.bank.mean_t.T.copy()}
    return {"scores": d.scores.copy(), "onset": [int(v) for v in d.onset[1:]], "k": d.k, "detected": d.detected,
            "verdict": d.verdict, "end_reference": d.end_reference if d.detected else 0,
            "episode_start": d.episode_start, "relevels": d.relevels, "end_score": d.end_score,
            "relevel_score": d.relevel_score, "gap_rate": d.gap_rate, "gap_previous": d._gap_previous,
            "info_rate": d.info_rate.copy(), "held": np.array([d.held[n] for n in FAULT_NAMES]),
            "unexcited": [d.unexcited[n] for n in (C, D)], "not_isolable": [n in d.not_isolable for n in FAULT_NAMES],
            "suspected": [n in d.suspected for n in FAULT_NAMES],
            "baseline": d.baseline[0].copy() if d.baseline is not None else None,
            "gain_mask": d.bank.gain_mask.copy(), "mean": d.bank.mean.copy()}


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    same_inf = np.array_equal(np.isinf(a), np.isinf(b)) and np.array_equal(a[np.isinf(a)], b[np.isinf(b)])
    fa, fb = a[np.isfinite(a)], b[np.isfinite(b)]
    return bool(same_inf and fa.shape == fb.shape and np.allclose(fa, fb, rtol=1e-7, atol=1e-9))


def run_both(name: str, seed: int):
    """Both diagnoses stepped on the same plant samples (the short run of ``name``); yields per period."""
    from plant.simulator import PlantSimulator
    from ecu.fdi.core import EcuInputs
    from tests.integration.test_verdicts_fast import shortened
    scenario = shortened(CASES[name], seed)
    calibration = load_calibration().with_period(PERIOD)
    cores = EcuCore(calibration, CoreTuning(compiled=False)), EcuCore(calibration)
    plant = PlantSimulator(scenario)
    for k in range(int(round(scenario.duration_s / PERIOD))):
        sample = plant.step_to(k * PERIOD)
        inputs = EcuInputs(sample.measured_sideslip_rad, sample.measured_yaw_rate_rad_per_s,
                           sample.measured_steering_angle_rad, sample.measured_steering_rate_rad_per_s,
                           sample.torque_command_n_m, sample.speed_m_per_s, valid=sample.sideslip_valid)
        for core in cores:
            core.step(inputs)
        yield k, cores[0].diagnosis, cores[1].diagnosis


@pytest.mark.parametrize("name", ["yaw-rate-step", "paper-fig8", "ill-posed-caf-delta-bias"])
def test_oracle_and_kernel_statistics_agree_period_by_period(name):
    """Not only the verdicts: every statistic, flag, average, held magnitude, the baseline and the
    gain mask of the two implementations of the same rules agree each period."""
    detected = 0
    for k, oracle_d, product_d in run_both(name, 1):
        a, b = decision_state(oracle_d), decision_state(product_d)
        if not a["detected"]:             # the kernel's tests start from 0, the oracle's from -inf:
            for key in ("end_score", "relevel_score", "gap_rate", "gap_previous"):   # unused until then
                del a[key], b[key]
        elif not a["verdict"]:
            del a["relevel_score"], b["relevel_score"]
        for key in a:
            if isinstance(a[key], (bool, int, list)) or a[key] is None or b[key] is None:
                assert a[key] == b[key], (k, key, a[key], b[key])
            else:
                assert _close(a[key], b[key]), (k, key, a[key], b[key])
        detected += a["detected"]
    assert detected > 0


# ------------------------------------------------------------- the nuisance freeze (both, one step)

def step_both(top: tuple[tuple[str, ...], float] | None, previous_top: float | None = None) -> list[dict]:
    """One ``step`` of each diagnosis on a still measurement, nothing detected, every statistic
    -inf but ``top`` = (hypothesis, W); ``previous_top``: one step before with that statistic."""
    out = []
    speed = float(_diagnoses()[0].grid.speeds_m_per_s[10])
    for d in _diagnoses():
        d.reset(np.zeros(4))
        for value in ([previous_top] if previous_top is not None else []) + [None]:
            d.scores[1:] = -math.inf
            if top is not None:
                d.scores[index(top[0])] = top[1] if value is None else value
            null_mean = (d.bank.mean_t[:, 0] if isinstance(d, CompiledFaultDiagnosis) else d.bank.mean[0]).copy()
            d.step(np.zeros(4), 0.0, speed)
        state = decision_state(d)
        state["null_mean_before"] = null_mean
        out.append(state)
    return out


def test_the_nuisance_freezes_at_half_h_isolate_before_detection():
    th = _th()
    for r in step_both(((C,), 0.5 * th.isolate)):              # exactly h_isolate / 2: frozen (>=)
        assert not r["detected"]
        assert r["baseline"] is not None and np.array_equal(r["baseline"], r["null_mean_before"])
        assert np.all(r["gain_mask"][0, 4:9] == 0.0)
    for r in step_both(((Y,), 0.5 * th.isolate)):              # hypothesis 1 counts too
        assert r["baseline"] is not None and np.all(r["gain_mask"][0, 4:9] == 0.0)
    for r in step_both(((C,), math.nextafter(0.5 * th.isolate, -math.inf))):
        assert r["baseline"] is None and np.all(r["gain_mask"][0, 4:9] == 1.0)
    for r in step_both(None):
        assert r["baseline"] is None and np.all(r["gain_mask"][0, 4:9] == 1.0)


def test_the_baseline_is_the_null_filter_at_the_freeze_and_is_dropped_on_thawing():
    th = _th()
    # not frozen, then frozen: the baseline is the no-fault filter at the start of the freezing period
    for r in step_both(((C,), 0.5 * th.isolate), previous_top=0.0):
        assert r["baseline"] is not None and np.array_equal(r["baseline"], r["null_mean_before"])
    # frozen, then not: no baseline (the no-fault filter learns again; a later freeze takes a new one)
    for r in step_both(((C,), 0.0), previous_top=th.isolate):
        assert r["baseline"] is None and np.all(r["gain_mask"][0, 4:9] == 1.0)


def test_the_confident_filters_never_learn_the_nuisance():
    d = _diagnoses()[0]
    bank = d.bank
    for r in step_both(((C,), 0.0)):
        mask = r["gain_mask"]
        assert np.all(mask[bank.confident][:, 4:9] == 0.0)
        assert np.all(mask[bank.confident][:, :4] == 1.0) and np.all(mask[bank.confident][:, 9:] == 1.0)
        assert np.all(mask[bank.active][:, 4:9] == 1.0)


def test_detection_at_exactly_h_detect():
    """``detected`` when ``max_j W_j >= h_detect``, on one real step of each implementation: the
    statistic before the step is searched (on copies) so that the CUSUM lands on h_detect exactly."""
    import copy
    th = _th()
    j = index((D,))
    speed = float(_diagnoses()[0].grid.speeds_m_per_s[10])

    def after(d, w: float) -> tuple[float, bool]:
        probe = copy.deepcopy(d)
        probe.scores[1:] = -math.inf
        probe.scores[j] = w
        probe.step(np.zeros(4), 0.0, speed)
        return float(probe.scores[j]), probe.detected

    for d in _diagnoses():
        d.reset(np.zeros(4))
        landed, _ = after(d, 10.0)
        w = th.detect - (landed - 10.0)
        for _ in range(64):                           # a few ulps around the estimate
            landed, _ = after(d, w)
            if landed == th.detect:
                break
            w = math.nextafter(w, -math.inf if landed > th.detect else math.inf)
        else:
            pytest.fail("no statistic lands on h_detect exactly")
        assert after(d, w) == (th.detect, True), type(d).__name__
        below, detected = after(d, math.nextafter(w, -math.inf))
        assert below < th.detect and not detected, type(d).__name__


def test_a_new_verdict_starts_estimable():
    """At confirmation the not-estimable flags restart from False: the first period applies the
    entry threshold h_clear / 2, not the exit threshold h_clear."""
    from ecu.fdi.bank import FAULT_STATE
    th = _th()
    j, k = index((C,)), FAULT_STATE[C]
    results = []
    d = oracle()
    d.detected, d.k = True, 500
    d.unexcited[C] = True                                       # left over from an earlier verdict
    d._start_verdict(j)
    row = d.bank.active[j - 1]
    d.bank.mean[row, k] = d.bank.mean[d.bank.null, k] - 0.3
    d.info_rate[0] = rate_for(0.75 * th.clear, 0.3)
    d.bank.info_gain[row, k] = d.info_rate[0] * PERIOD
    results.append(d._confirmed(j).states[C])
    p = product()
    p.reset(np.zeros(4))
    p._ist[dk.DETECTED], p._ist[dk.K], p._ist[dk.UNEXCITED] = 1, 500, 1
    b = p.bank
    dk._start_verdict(j, p._fs, p._ist, b.cov_t, p.onset, b._onset, p._faults, p._fault_state, p._cf)
    b.mean_t[k, j] = b.mean_t[k, 0] - 0.3
    p._fs[dk.INFO_RATE] = rate_for(0.75 * th.clear, 0.3)
    b.info_gain_t[k, j] = p._fs[dk.INFO_RATE] * PERIOD
    codes, magnitudes = np.zeros(4, dtype=np.int64), np.zeros(4)
    dk._confirmed(b.mean_t, b.info_gain_t, p._baseline_mean, p._fs, p._ist, p._faults, p._fault_state, p._cf, codes,
                  magnitudes)
    results.append(FaultState(int(codes[2])))
    assert results == [FaultState.CONFIRMED, FaultState.CONFIRMED]


# ------------------------------------------------------------- a new episode (both)

def test_the_first_period_of_an_episode_does_not_run_the_end_test():
    """The end filters are seeded from the episode's reference at the end of its first period:
    before that the end statistic must not move, whatever the (stale) end rows score."""
    th = _th()
    j = index((Y,))                                            # hypothesis 1: the first reference
    results = []
    d = oracle()
    d.scores[:] = score_array({(Y,): th.detect + 1.0})
    d.detected, d.episode_start = True, d.k
    d.bank.loglik[:] = 0.0
    d.bank.loglik[d.bank.end] = d.bank.loglik[d.bank.end_fresh] = 2.0 * th.clear
    v = d._decide(j, ill_array())
    results.append((d.detected, d.end_score, v.states[Y]))
    p = product()
    p.reset(np.zeros(4))
    p.scores[:] = score_array({(Y,): th.detect + 1.0})
    p._ist[dk.DETECTED] = 1
    b = p.bank
    b.loglik[:] = 0.0
    b.loglik[b.end] = b.loglik[b.end_fresh] = 2.0 * th.clear
    codes, magnitudes = np.zeros(4, dtype=np.int64), np.zeros(4)
    dk._decide(j, ill_array(), b.mean_t, b.cov_t, b.hypothesis_of, b.loglik, b.info_gain_t, b._onset, p.scores,
               p.onset, p._fs, p._ist, p._baseline_mean, p._faults, p._subset, p._fault_state, p._roles, p._cf, codes,
               magnitudes)
    results.append((bool(p._ist[dk.DETECTED]), float(p._fs[dk.END_SCORE]), FaultState(int(codes[0]))))
    for detected, end_score, state in results:
        assert detected and end_score == -math.inf and state is FaultState.CONFIRMED     # not cleared


def test_a_new_episode_starts_with_no_gap_rate_and_no_held_magnitude():
    th, n = _th(), _window_periods()
    gap = th.isolate - 1.0
    d = oracle()                                               # right after reset: a fresh episode
    d.scores[:] = score_array({(C,): 40.0, (S,): 40.0 - gap})
    d.detected, d.k = True, d.episode_start + n
    v = d._undecided(index((C,)), ill_array())
    assert d.gap_rate == 0.0 and v.candidates == (S, C)         # projected = the gap itself
    p = product()
    p.reset(np.zeros(4))
    assert p._fs[dk.GAP_RATE] == 0.0 and np.all(p._fs[dk.HELD:dk.HELD + 4] == 0.0)
    # a multiplicative fault not estimable from its first confirmed period has no confident magnitude: 0
    d = oracle()
    j = index((C,))
    d.detected, d.verdict = True, j
    d.info_rate[0] = 0.0
    v = d._confirmed(j)
    assert v.states[C] is FaultState.NOT_ESTIMABLE and v.magnitudes[C] == 0.0


def test_the_averaging_gain_follows_the_declared_window():
    """``a = 1 - exp(-T / window)`` for a window other than calibration.toml's 1 s."""
    calibration = load_calibration().with_period(PERIOD)
    for window in (0.25, 2.0):
        decision = dataclasses.replace(calibration.decision_tuning(), separation_window_s=window)
        d = FaultDiagnosis(_diagnoses()[0].grid, _diagnoses()[0]._ill_posed, calibration.bank_tuning(), decision,
                           (2500.0, 301.68))
        assert d._a_rate == pytest.approx(1.0 - math.exp(-PERIOD / window), rel=1e-12)


# ----------------------------------------------- whole scenarios on the oracle, against the truth

@functools.lru_cache(maxsize=None)
def full_traces(name: str, seed: int, duration: float | None = None):
    from plant.scenario import load_scenario, scenario_with
    from sbwsim.lockstep import run_lockstep
    scenario = load_scenario(name)
    if duration is not None:
        scenario = scenario_with(scenario, duration=duration)
    return (run_lockstep(scenario, PERIOD, seed=seed),
            run_lockstep(scenario, PERIOD, tuning=CoreTuning(compiled=False), seed=seed))


def test_oracle_reaches_not_estimable_with_the_magnitude_held():
    """paper-fig8 (tests/integration/test_verdicts_states.py on the product): after the excitation
    fades the confirmed ΔC_af is not estimable, its held magnitude within 10 % of the truth."""
    product, oracle_trace = full_traces("paper-fig8", 1)
    for tr in (oracle_trace, product):
        states, magnitude = tr.states[C], tr.reconstructed[C]
        unexcited = states == FaultState.NOT_ESTIMABLE
        assert unexcited.any()
        true_fault = np.min(tr.truth[C])
        assert np.all(np.abs(magnitude[unexcited] - true_fault) <= 0.1 * abs(true_fault))
        for other in (Y, S, D):
            assert not np.any(tr.states[other] == FaultState.CONFIRMED), other
    assert_identical_verdicts(product, oracle_trace)


def test_oracle_and_product_agree_on_two_simultaneous_faults():
    """8 s of paper-fig9-11 (yaw-rate sensor and damping faults at once): identical states and magnitudes."""
    product, oracle_trace = full_traces("paper-fig9-11", 4, 8.0)
    assert any(np.any(s == FaultState.CONFIRMED) for s in product.states.values())
    assert_identical_verdicts(product, oracle_trace)


# -------------------------------------------------- short runs on the oracle, against the truth

@pytest.mark.parametrize("name", list(CASES))
def test_oracle_short_run_verdicts_against_the_truth(name):
    check_case(name, 1, compiled=False)


@pytest.mark.parametrize("name", list(CASES))
def test_product_and_oracle_give_identical_short_run_verdicts(name):
    product, oracle = trace(name, 1, True), trace(name, 1, False)
    assert_identical_verdicts(product, oracle)
    assert any(np.any(s != FaultState.OK) for s in product.states.values())      # not vacuous
