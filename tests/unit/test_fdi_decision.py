"""ecu.fdi.decision: thresholds from the declared rates, CUSUM with restart, the confirmation rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ecu.fdi.bank import hypotheses
from ecu.fdi.decision import DecisionTuning, Thresholds, confirmable, cusum_restart, is_subset

HYPOTHESES = hypotheses()
INDEX = {h: i for i, h in enumerate(HYPOTHESES)}
Y, S, C, D = "yaw_rate_sensor", "steering_angle_sensor", "cornering_stiffness", "damping"


# ------------------------------------------------------------------------------ thresholds

def test_thresholds_from_rates_by_hand():
    # 11 hypotheses (empty, 4 singles, 6 pairs), 10 ms, 1 false alarm / h, 1 % mis-isolation,
    # 1 false clear / h:
    #   h_detect  = ln(10 * 3600 / (0.01 * 1))  = ln(3.6e6)
    #   h_exclude = ln(9 / 0.01)                = ln(900)
    #   h_isolate = h_exclude + ln(0.5 s / 0.01 s) = ln(900 * 50)   (default separation window 0.5 s)
    #   h_clear   = ln(3600 / (0.01 * 1))       = ln(3.6e5)
    th = Thresholds.from_rates(DecisionTuning(1.0, 0.01, 1.0), 11, 0.01)
    assert th.detect == pytest.approx(15.096444, abs=1e-6)
    assert th.exclude == pytest.approx(6.802395, abs=1e-6)
    assert th.isolate == pytest.approx(6.802395 + 3.912023, abs=1e-6)
    assert th.clear == pytest.approx(12.793859, abs=1e-6)


def test_thresholds_from_other_rates_by_hand():
    # 1 ms, 0.5 false alarms / h, 0.1 % mis-isolation, 2 false clears / h, 11 hypotheses:
    #   h_detect = ln(10 * 3600 / (0.001 * 0.5)) = ln(7.2e7), h_exclude = ln(9 / 0.001) = ln(9000),
    #   h_isolate = ln(9000 * 0.5 / 0.001) = ln(4.5e6), h_clear = ln(3600 / (0.001 * 2)) = ln(1.8e6)
    th = Thresholds.from_rates(DecisionTuning(0.5, 0.001, 2.0), 11, 0.001)
    assert th.detect == pytest.approx(math.log(7.2e7), rel=1e-14)
    assert th.exclude == pytest.approx(math.log(9000.0), rel=1e-14)
    assert th.isolate == pytest.approx(math.log(4.5e6), rel=1e-14)
    assert th.clear == pytest.approx(math.log(1.8e6), rel=1e-14)
    assert th.detect == pytest.approx(18.092177, abs=1e-6)


def test_two_hypotheses_have_at_least_one_rival():
    # M = 2: one alternative, no rival -> the isolation count is clamped to 1: ln(1 / p)
    th = Thresholds.from_rates(DecisionTuning(1.0, 0.05, 1.0), 2, 0.01)
    assert th.detect == pytest.approx(math.log(3.6e5), rel=1e-14)
    assert th.exclude == pytest.approx(math.log(20.0), rel=1e-14)
    assert th.isolate == pytest.approx(math.log(20.0 * 50), rel=1e-14)
    with pytest.raises(ValueError):
        Thresholds.from_rates(DecisionTuning(), 1, 0.01)


def test_rarer_declared_false_alarms_raise_the_threshold():
    base = Thresholds.from_rates(DecisionTuning(1.0), 11, 0.01).detect
    assert Thresholds.from_rates(DecisionTuning(0.1), 11, 0.01).detect == pytest.approx(base + math.log(10.0))


# ---------------------------------------------------------------------------------- CUSUM

def run_cusum(z: np.ndarray) -> tuple[np.ndarray, list[int]]:
    """CUSUM of increments ``z`` with the fresh filter's one-step ratio equal to ``z[k]`` (the
    increment does not depend on the onset): returns ``W`` and the onset estimate per step."""
    w, onset, scores, onsets = -math.inf, 0, [], []
    for k, value in enumerate(z):
        w, restart = cusum_restart(w, value, value)
        w = float(w)
        if restart:
            onset = k
        scores.append(w)
        onsets.append(onset)
    return np.array(scores), onsets


def test_known_change_time_is_the_last_restart():
    k0 = 37
    z = np.where(np.arange(100) < k0, -1.0, 0.5)
    scores, onsets = run_cusum(z)
    assert onsets[-1] == k0
    assert all(o == k0 for o in onsets[k0:])
    assert scores[-1] == pytest.approx(0.5 * (100 - k0))


def test_negative_drift_restarts_every_step():
    z = -0.1 - np.abs(np.random.default_rng(3).normal(0.0, 1.0, 200))
    w = -math.inf
    for k, value in enumerate(z):
        w, restart = cusum_restart(w, value, value)
        assert bool(restart), k
        assert float(w) == value                                      # W[k] = the one-step ratio
    assert float(w) < 0.0


@pytest.mark.parametrize("seed", range(5))
def test_statistic_is_the_best_onset_and_the_restart_its_argmax(seed):
    """``W[k] = max_tau sum_{j=tau..k} z_j`` and the onset estimate is that maximising ``tau``."""
    z = np.random.default_rng(seed).normal(-0.2, 1.0, 300)
    z[150:] += 0.8                                                     # a change at 150
    scores, onsets = run_cusum(z)
    for k in range(z.size):
        tails = np.array([z[tau:k + 1].sum() for tau in range(k + 1)])
        assert scores[k] == pytest.approx(tails.max(), abs=1e-9)
        assert onsets[k] == int(np.argmax(tails))


def test_cusum_restart_is_vectorised_and_starts_from_minus_infinity():
    score = np.array([-math.inf, 2.0, 2.0, -1.0])
    continued = np.array([1.0, 1.0, -3.0, 0.5])
    restarted = np.array([-5.0, 0.0, 0.5, 0.0])
    w, restart = cusum_restart(score, continued, restarted)
    np.testing.assert_array_equal(w, [-5.0, 3.0, 0.5, 0.0])
    np.testing.assert_array_equal(restart, [True, False, True, True])
    # a tie keeps the running onset
    w, restart = cusum_restart(1.0, 1.0, 2.0)
    assert float(w) == 2.0 and not bool(restart)


# --------------------------------------------------------------------------- confirmation

TH = Thresholds(detect=10.0, isolate=5.0, clear=8.0, exclude=5.0)


def scores_with(values: dict[tuple[str, ...], float], default: float = 0.0) -> np.ndarray:
    scores = np.full(len(HYPOTHESES), default)
    scores[0] = 0.0
    for h, v in values.items():
        scores[INDEX[h]] = v
    return scores


def no_ill() -> np.ndarray:
    return np.zeros(len(HYPOTHESES), dtype=bool)


def never_hidden(i: int) -> bool:
    raise AssertionError("hidden() must only be asked about ill-posed supersets")


def ok(j, scores, ill=None, hidden=never_hidden) -> bool:
    return confirmable(INDEX[j], scores, HYPOTHESES, no_ill() if ill is None else ill, hidden, TH)


def test_hypothesis_table():
    assert HYPOTHESES[0] == () and len(HYPOTHESES) == 11
    assert is_subset((Y,), (Y, D)) and not is_subset((Y, D), (Y, D)) and not is_subset((S,), (Y, D))
    assert is_subset((), (Y,))


def test_single_fault_beating_every_non_nested_rival_is_confirmed():
    # (y) at 20; every non-nested rival at most 15 (beaten by h_isolate = 5); its supersets
    # (y,s) (y,c) (y,d) may score up to 20 + 5 - eps without being preferred
    scores = scores_with({(Y,): 20.0, (S,): 15.0, (C,): 12.0, (D,): 3.0, (S, C): 15.0, (S, D): 14.0,
                          (C, D): 10.0, (Y, S): 24.9, (Y, C): 21.0, (Y, D): 20.0})
    assert ok((Y,), scores)


def test_a_close_non_nested_rival_blocks():
    scores = scores_with({(Y,): 20.0, (S,): 15.01})
    assert not ok((Y,), scores)
    scores = scores_with({(Y,): 20.0, (S, C): 16.0})                # a pair is a rival too
    assert not ok((Y,), scores)


def test_a_superset_better_by_h_isolate_blocks():
    # the extra fault is justified: (y) must not be confirmed alone
    assert not ok((Y,), scores_with({(Y,): 20.0, (Y, D): 25.0}))
    assert ok((Y,), scores_with({(Y,): 20.0, (Y, D): 24.99}))


def test_a_pair_needs_to_beat_both_of_its_subsets():
    base = {(Y, D): 30.0, (S,): 10.0, (C,): 10.0, (S, C): 10.0, (Y, S): 20.0, (Y, C): 25.0, (S, D): 25.0,
            (C, D): 24.0}
    assert ok((Y, D), scores_with({**base, (Y,): 25.0, (D,): 24.0}))
    assert not ok((Y, D), scores_with({**base, (Y,): 25.01, (D,): 24.0}))   # (y) explains it nearly as well
    assert not ok((Y, D), scores_with({**base, (Y,): 25.0, (D,): 26.0}))
    assert not ok((Y, D), scores_with({**base, (Y,): 25.0, (D,): 24.0, (Y, C): 26.0}))   # rival pair


def test_below_detection_or_the_empty_hypothesis_is_never_confirmed():
    assert not ok((Y,), scores_with({(Y,): 9.99}, default=-100.0))
    assert ok((Y,), scores_with({(Y,): 10.0}, default=-100.0))
    assert not confirmable(0, scores_with({}, default=-100.0), HYPOTHESES, no_ill(), never_hidden, TH)
    assert not ok((Y,), scores_with({(Y,): math.nan}, default=-100.0))


def test_an_ill_posed_hypothesis_is_never_confirmed():
    ill = no_ill()
    ill[INDEX[(S, C)]] = True
    assert not ok((S, C), scores_with({(S, C): 1e6}, default=-1e6), ill)


def test_an_ill_posed_superset_that_can_hide_a_fault_blocks():
    ill = no_ill()
    ill[INDEX[(S, C)]] = True
    scores = scores_with({(C,): 30.0, (S, C): 31.0}, default=-50.0)
    asked = []

    def hidden(i):
        asked.append(i)
        return True

    assert not ok((C,), scores, ill, hidden)
    assert asked == [INDEX[(S, C)]]
    assert ok((C,), scores, ill, lambda i: False)                       # the superset is ruled out
    # a superset that is well posed is judged on its score only (hidden() not asked)
    assert ok((C,), scores, no_ill())
