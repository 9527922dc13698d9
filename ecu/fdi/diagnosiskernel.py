"""The decision rules of :class:`~ecu.fdi.diagnosis.FaultDiagnosis`, compiled (numba).

:func:`diagnosis_step` is one period of the readable Python implementation (its test oracle:
identical verdicts over whole scenarios), on the filter bank's arrays (in the kernels'
structure-of-arrays layout, filter index last: ``mean[k, row]``, ``cov[a, b, row]``, see
:mod:`ecu.fdi.kernel`) and a few state arrays, so that one period is one call.  The helpers are inlined into it at numba's IR level
(``inline="always"``): one compiled function instead of fifteen cuts the first-use compile time
by about a quarter (numba spends ~1 s per separately compiled function on this host).  The rules and their formulas are documented in
:mod:`ecu.fdi.diagnosis` and :mod:`ecu.fdi.decision`; the comments name the Python method each
block mirrors.  Hypotheses are rows of a fault mask ``faults[j, n]`` (fault ``n`` of
:data:`~ecu.fdi.model.FAULT_NAMES` in hypothesis ``j``) and ``subset[i, j]`` says that
hypothesis ``i`` is a strict subset of ``j``.

State arrays (written in place)::

    fs  = [end_score, relevel_score, gap_rate, gap_previous, info_rate_C, info_rate_R,
           held_0 .. held_3]                                                      float64 (10,)
    ist = [k, relevels, detected, verdict, end_reference, episode_start, has_gap_previous,
           has_baseline, unexcited_C, unexcited_R, not_isolable_0..3, suspected_0..3]  int64 (18,)

Constants ``cf = [h_detect, h_isolate, h_clear, h_exclude, a_rate, T, horizon, window,
g_min_0 .. g_min_3, C_af, R_s]`` and bank roles ``roles = [H, end, end_fresh, end_hold,
end_hold_fresh, relevel, relevel_fresh, relevel_hold, relevel_hold_fresh]``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ecu.fdi import kernel

#: SHA-256 of ``ecu/fdi/kernel.py``, whose functions :func:`diagnosis_step` compiles in.  numba
#: keys the on-disk cache of this module's functions by this file's own time stamp and size only,
#: so after a change of ``kernel.py`` alone the cache would keep linking the old bank code in (a
#: silently wrong period).  Changing ``kernel.py`` therefore changes this line too
#: (``tests/unit/test_fdi_compiled.py`` checks the hash), which invalidates the cache.
KERNEL_SOURCE_SHA256 = "c92278bf985ddb6fde94da7fabeb25240ca64fdfe82618b8a557746c91128a31"

# fs
END_SCORE, RELEVEL_SCORE, GAP_RATE, GAP_PREVIOUS, INFO_RATE, HELD = 0, 1, 2, 3, 4, 6
FS_SIZE = 10
# ist
K, RELEVELS, DETECTED, VERDICT, END_REFERENCE, EPISODE_START, HAS_GAP, HAS_BASELINE = range(8)
UNEXCITED, NOT_ISOLABLE, SUSPECTED = 8, 10, 14
IST_SIZE = 18
# cf
DETECT, ISOLATE, CLEAR, EXCLUDE, A_RATE, PERIOD, HORIZON, WINDOW, MIN_FAULT, NOMINAL = 0, 1, 2, 3, 4, 5, 6, 7, 8, 12
CF_SIZE = 14
# roles
R_H, R_END, R_END_FRESH, R_END_HOLD, R_END_HOLD_FRESH, R_RELEVEL, R_RELEVEL_FRESH, R_RELEVEL_HOLD, \
    R_RELEVEL_HOLD_FRESH = range(9)
# fault states (ecu.fdi.monitor.FaultState)
OK, SUSPECTED_STATE, CONFIRMED, NOT_ISOLABLE_STATE, NOT_ESTIMABLE = 0, 1, 2, 3, 4
_NULL = 0


@numba.njit(cache=True, inline="always")
def _copy(mean, cov, destination, source):
    for a in range(mean.shape[0]):
        mean[a, destination] = mean[a, source]
        for b in range(mean.shape[0]):
            cov[a, b, destination] = cov[a, b, source]


@numba.njit(cache=True, inline="always")
def _cusum(score, continued, restarted):
    """``W = max(W + continued, restarted)``, and whether the restart won (strictly)."""
    cont = score + continued
    if restarted > cont:
        return restarted, True
    return cont, False


@numba.njit(cache=True, inline="always")
def _challenge(mean, cov, loglik, score, challenger, challenger_fresh, hold, hold_fresh):
    """FaultDiagnosis._challenge: a challenger pair against its hold pair, common restart."""
    score, restart = _cusum(score, loglik[challenger] - loglik[hold], loglik[challenger_fresh] - loglik[hold_fresh])
    if restart:
        _copy(mean, cov, challenger, challenger_fresh)
        _copy(mean, cov, hold, hold_fresh)
    return score


@numba.njit(cache=True, inline="always")
def _hidden(cov, faults, fault_state, cf, superset, subset):
    """FaultDiagnosis._hidden: the ill-posed superset can still hide a minimum-size fault."""
    row = superset
    for n in range(4):
        if not faults[superset, n] or faults[subset, n]:
            continue
        k = fault_state[n]
        g_min = cf[MIN_FAULT + n]
        variance = cov[k, k, row]
        if not variance > 0.0 or 0.5 * g_min * g_min / variance < cf[EXCLUDE]:
            return True
    return False


@numba.njit(cache=True, inline="always")
def _confirmable(j, scores, faults, subset, ill, cov, fault_state, cf):
    """ecu.fdi.decision.confirmable with FaultDiagnosis._hidden."""
    if j == 0 or ill[j] or not scores[j] >= cf[DETECT]:
        return False
    for i in range(1, scores.shape[0]):
        if i == j:
            continue
        if subset[j, i]:
            if scores[i] - scores[j] >= cf[ISOLATE]:
                return False
            if ill[i] and _hidden(cov, faults, fault_state, cf, i, j):
                return False
        elif scores[j] - scores[i] < cf[ISOLATE]:
            return False
    return True


@numba.njit(cache=True, inline="always")
def _clear_episode(fs, ist):
    """FaultDiagnosis._clear_episode."""
    ist[DETECTED] = 0
    ist[VERDICT] = 0
    fs[END_SCORE] = -math.inf
    ist[END_REFERENCE] = 0
    fs[RELEVEL_SCORE] = -math.inf
    ist[HAS_BASELINE] = 0
    for n in range(4):
        ist[NOT_ISOLABLE + n] = 0
        ist[SUSPECTED + n] = 0
        fs[HELD + n] = 0.0
    fs[GAP_RATE] = 0.0
    ist[HAS_GAP] = 0
    fs[GAP_PREVIOUS] = 0.0
    ist[EPISODE_START] = ist[K]
    for i in range(2):
        fs[INFO_RATE + i] = 0.0
        ist[UNEXCITED + i] = 0


@numba.njit(cache=True, inline="always")
def _start_verdict(j, fs, ist, cov, onset, onset_prior, faults, fault_state, cf):
    """FaultDiagnosis._start_verdict: the tests of a new verdict, its information rates."""
    ist[VERDICT] = j
    fs[END_SCORE] = -math.inf
    fs[RELEVEL_SCORE] = -math.inf
    ist[END_REFERENCE] = j
    ist[UNEXCITED] = 0
    ist[UNEXCITED + 1] = 0
    row = j                                                   # active filter of hypothesis j
    elapsed = max(ist[K] - onset[j], 1) * cf[PERIOD]
    for i in range(2):
        n = 2 + i                                             # cornering stiffness, damping
        k = fault_state[n]
        variance = cov[k, k, row]
        prior = onset_prior[j, k] + cov[k, k, _NULL]
        if faults[j, n] and variance > 0.0:
            fs[INFO_RATE + i] = max(1.0 / variance - 1.0 / prior, 0.0) / elapsed


@numba.njit(cache=True, inline="always")
def _strongest_rival(best, scores, subset, cf):
    """FaultDiagnosis._strongest_rival."""
    rival = 0
    score = -math.inf
    for i in range(1, scores.shape[0]):
        if i == best or subset[i, best] or subset[best, i]:
            continue
        if scores[i] >= cf[DETECT] and scores[i] > score:
            rival = i
            score = scores[i]
    return rival


@numba.njit(cache=True, inline="always")
def _undecided(best, ill, scores, fs, ist, faults, subset, cf, states):
    """FaultDiagnosis._undecided: suspected or not isolable; returns whether candidates are set."""
    h = scores.shape[0]
    beaten = True
    for i in range(1, h):
        if subset[i, best] and not scores[best] - scores[i] >= cf[ISOLATE]:
            beaten = False
    if ill[best] and beaten:
        for n in range(4):
            if faults[best, n]:
                ist[NOT_ISOLABLE + n] = 1
    else:
        rival = _strongest_rival(best, scores, subset, cf)
        if rival:
            gap = scores[best] - scores[rival]
            if ist[HAS_GAP] and math.isfinite(gap) and math.isfinite(fs[GAP_PREVIOUS]):
                fs[GAP_RATE] += cf[A_RATE] * ((gap - fs[GAP_PREVIOUS]) / cf[PERIOD] - fs[GAP_RATE])
            fs[GAP_PREVIOUS] = gap
            ist[HAS_GAP] = 1
            waited = (ist[K] - ist[EPISODE_START]) * cf[PERIOD] >= cf[WINDOW]
            projected = gap + max(fs[GAP_RATE], 0.0) * cf[HORIZON]
            if waited and projected < cf[ISOLATE]:
                for n in range(4):
                    if faults[best, n] or faults[rival, n]:
                        ist[NOT_ISOLABLE + n] = 1
    for n in range(4):                                        # the accumulated suspected set
        if faults[best, n]:
            ist[SUSPECTED + n] = 1
    for i in range(1, h):
        if scores[i] >= cf[DETECT] and scores[best] - scores[i] < cf[ISOLATE]:
            for n in range(4):
                if faults[i, n]:
                    ist[SUSPECTED + n] = 1
    any_not_isolable = False
    for n in range(4):
        if ist[NOT_ISOLABLE + n]:
            any_not_isolable = True
    for n in range(4):
        if any_not_isolable:
            states[n] = NOT_ISOLABLE_STATE if ist[NOT_ISOLABLE + n] else OK
        else:
            states[n] = SUSPECTED_STATE if ist[SUSPECTED + n] else OK
    return any_not_isolable


@numba.njit(cache=True, inline="always")
def _confirmed(mean, info_gain, baseline_mean, fs, ist, faults, fault_state, cf, states, magnitudes):
    """FaultDiagnosis._confirmed: states and magnitudes of the verdict, not-estimable rule."""
    verdict = ist[VERDICT]
    row = verdict                                             # active filter of the verdict
    for n in range(4):
        if not faults[verdict, n]:
            continue
        k = fault_state[n]
        if n >= 2:                                            # multiplicative: relative since onset
            i = n - 2
            base = baseline_mean[k] if ist[HAS_BASELINE] else mean[k, _NULL]
            theta = mean[k, row] - base
            gain = info_gain[k, row]
            fs[INFO_RATE + i] += cf[A_RATE] * (gain / cf[PERIOD] - fs[INFO_RATE + i])
            size = max(abs(theta), cf[MIN_FAULT + n])
            separation = 0.5 * size * size * fs[INFO_RATE + i] * cf[HORIZON]
            if ist[UNEXCITED + i]:
                ist[UNEXCITED + i] = 1 if separation < cf[CLEAR] else 0
            else:
                ist[UNEXCITED + i] = 1 if separation < 0.5 * cf[CLEAR] else 0
            if ist[UNEXCITED + i]:
                states[n] = NOT_ESTIMABLE
                magnitudes[n] = fs[HELD + n]
                continue
            fs[HELD + n] = theta * cf[NOMINAL + i]
        else:
            fs[HELD + n] = mean[k, row]
        states[n] = CONFIRMED
        magnitudes[n] = fs[HELD + n]


@numba.njit(cache=True, inline="always")
def _seed_end(mean, cov, hypothesis_of, fault_mask, baseline_mean, ist, roles, reference):
    """FaultDiagnosis._seed_end: end_fresh := the reference's faults gone, end_hold_fresh := held."""
    source = reference
    row = roles[R_END_FRESH]                                  # FilterBank.seed_end
    for a in range(mean.shape[0]):
        mean[a, row] = mean[a, source]
        for b in range(mean.shape[0]):
            cov[a, b, row] = cov[a, b, _NULL]
    for k in range(mean.shape[0]):
        if fault_mask[reference, k]:
            if k >= 9:
                mean[k, row] = 0.0
            else:
                mean[k, row] = baseline_mean[k] if ist[HAS_BASELINE] else mean[k, _NULL]
    _seed_hold(mean, cov, hypothesis_of, fault_mask, source, reference, roles[R_END_HOLD_FRESH])


@numba.njit(cache=True, inline="always")
def _seed_hold(mean, cov, hypothesis_of, fault_mask, source, verdict, row):
    """FilterBank.seed_hold for one row."""
    for a in range(mean.shape[0]):
        mean[a, row] = mean[a, source]
        for b in range(mean.shape[0]):
            cov[a, b, row] = cov[a, b, _NULL]
    hypothesis_of[row] = verdict
    for k in range(mean.shape[0]):
        if fault_mask[verdict, k]:
            cov[k, k, row] = cov[k, k, source]


@numba.njit(cache=True, inline="always")
def _seed_relevel(mean, cov, hypothesis_of, onset_prior, source, verdict, row):
    """FilterBank.seed_relevel for one row."""
    _copy(mean, cov, row, source)
    hypothesis_of[row] = verdict
    for k in range(mean.shape[0]):
        cov[k, k, row] += onset_prior[verdict, k]


@numba.njit(cache=True)
def diagnosis_step(mean, cov, gain_mask, q, hypothesis_of, loglik, innovation, info_gain, fault_mask, onset_prior,
                   grid_phi, grid_gamma, grid_d_phi, grid_d_gamma, i, w, torque, friction, band, y, r_diag,
                   scores, onset, fs, ist, baseline_mean, baseline_cov, faults, subset, fault_state, roles, ill, cf,
                   states, magnitudes):
    """One period of FaultDiagnosis.step; writes ``states``/``magnitudes``, returns ``best``.

    ``candidates`` are the ``NOT_ISOLABLE`` states; ``detected`` is ``ist[DETECTED]``."""
    h = roles[R_H]
    n_state = mean.shape[0]
    # the no-fault filter learns the nuisance only while nothing is suspected
    top = scores[1]
    for j in range(2, h):
        if scores[j] > top:
            top = scores[j]
    frozen = ist[DETECTED] == 1 or top >= 0.5 * cf[ISOLATE]
    if frozen and not ist[HAS_BASELINE]:
        for a in range(n_state):
            baseline_mean[a] = mean[a, _NULL]
            for b in range(n_state):
                baseline_cov[a, b] = cov[a, b, _NULL]
        ist[HAS_BASELINE] = 1
    elif not frozen:
        ist[HAS_BASELINE] = 0
    for a in range(4, 9):
        gain_mask[a, _NULL] = 0.0 if frozen else 1.0
        for r in (R_END, R_END_FRESH, R_END_HOLD, R_END_HOLD_FRESH, R_RELEVEL_HOLD, R_RELEVEL_HOLD_FRESH):
            gain_mask[a, roles[r]] = 0.0
    verdict = ist[VERDICT]
    if verdict:                                              # the hold filters learn the magnitudes
        for r in (R_END_HOLD, R_END_HOLD_FRESH, R_RELEVEL_HOLD, R_RELEVEL_HOLD_FRESH):
            row = roles[r]
            for a in range(n_state):
                if fault_mask[verdict, a]:
                    gain_mask[a, row] = 1.0
            hypothesis_of[row] = verdict
    rows = mean.shape[1] if ist[DETECTED] else roles[R_END]
    update = rows > 0                  # a plain bool (a literal True would compile a second bank_step)
    kernel.bank_step(mean, cov, gain_mask, q, hypothesis_of, rows, grid_phi, grid_gamma, grid_d_phi,
                     grid_d_gamma, i, w, torque, friction, band, cf[PERIOD], y, r_diag, loglik, innovation,
                     info_gain, update)
    ist[K] += 1
    # CUSUM of every hypothesis against no fault, with restart (onset estimate)
    for j in range(1, h):
        fresh = h - 1 + j
        scores[j], restart = _cusum(scores[j], loglik[j] - loglik[_NULL], loglik[fresh] - loglik[_NULL])
        if restart:
            _copy(mean, cov, j, fresh)
            onset[j] = ist[K]
    best = 1
    for j in range(2, h):
        if scores[j] > scores[best]:
            best = j
    if not ist[DETECTED] and scores[best] >= cf[DETECT]:
        ist[DETECTED] = 1
        ist[EPISODE_START] = ist[K]
    for n in range(4):
        states[n] = OK
        magnitudes[n] = 0.0
    if ist[DETECTED]:
        _decide(best, ill, mean, cov, hypothesis_of, loglik, info_gain, onset_prior, scores, onset, fs, ist,
                baseline_mean, faults, subset, fault_state, roles, cf, states, magnitudes)
    # FilterBank.seed_fresh (fresh filter h - 1 + j := no fault + the onset prior of hypothesis j)
    for a in range(n_state):
        for j in range(1, h):
            mean[a, h - 1 + j] = mean[a, _NULL]
        for b in range(n_state):
            for j in range(1, h):
                cov[a, b, h - 1 + j] = cov[a, b, _NULL]
        for j in range(1, h):
            cov[a, a, h - 1 + j] += onset_prior[j, a]
    if ist[DETECTED]:
        reference = ist[VERDICT] if ist[VERDICT] else best
        _seed_end(mean, cov, hypothesis_of, fault_mask, baseline_mean, ist, roles, reference)
        verdict = ist[VERDICT]
        if verdict:
            hypothesis_of[roles[R_RELEVEL]] = verdict
            _seed_relevel(mean, cov, hypothesis_of, onset_prior, verdict, verdict, roles[R_RELEVEL_FRESH])
            _seed_hold(mean, cov, hypothesis_of, fault_mask, verdict, verdict, roles[R_RELEVEL_HOLD_FRESH])
    return best


@numba.njit(cache=True, inline="always")
def _decide(best, ill, mean, cov, hypothesis_of, loglik, info_gain, onset_prior, scores, onset, fs, ist,
            baseline_mean, faults, subset, fault_state, roles, cf, states, magnitudes):
    """FaultDiagnosis._decide: end test, relevel test, confirmation, else undecided."""
    reference = ist[VERDICT] if ist[VERDICT] else best
    if reference != ist[END_REFERENCE]:
        fs[END_SCORE] = -math.inf
        ist[END_REFERENCE] = reference
    else:
        active = reference
        fs[END_SCORE] = _challenge(mean, cov, loglik, fs[END_SCORE], roles[R_END], roles[R_END_FRESH],
                                   roles[R_END_HOLD], roles[R_END_HOLD_FRESH])
        if fs[END_SCORE] >= cf[CLEAR]:                        # FaultDiagnosis._clear
            _copy(mean, cov, _NULL, roles[R_END])
            for j in range(1, scores.shape[0]):
                scores[j] = -math.inf
            _clear_episode(fs, ist)
            return
        if ist[VERDICT]:                                      # FaultDiagnosis._relevel_test
            fs[RELEVEL_SCORE] = _challenge(mean, cov, loglik, fs[RELEVEL_SCORE], roles[R_RELEVEL],
                                           roles[R_RELEVEL_FRESH], roles[R_RELEVEL_HOLD],
                                           roles[R_RELEVEL_HOLD_FRESH])
            if fs[RELEVEL_SCORE] >= cf[ISOLATE] and fs[RELEVEL_SCORE] - fs[END_SCORE] >= cf[ISOLATE]:
                _copy(mean, cov, active, roles[R_RELEVEL])
                fs[RELEVEL_SCORE] = -math.inf
                fs[END_SCORE] = -math.inf
                ist[RELEVELS] += 1
    # confirmation: the best explanation or one of its subsets
    for j in range(0, scores.shape[0]):
        candidate = best if j == 0 else j
        if j > 0 and not subset[j, best]:
            continue
        if _confirmable(candidate, scores, faults, subset, ill, cov, fault_state, cf):
            if candidate != ist[VERDICT]:
                _start_verdict(candidate, fs, ist, cov, onset, onset_prior, faults, fault_state, cf)
            break
    if ist[VERDICT]:
        _confirmed(mean, info_gain, baseline_mean, fs, ist, faults, fault_state, cf, states, magnitudes)
    else:
        _undecided(best, ill, scores, fs, ist, faults, subset, cf, states)


def empty_state(hypothesis_count: int) -> tuple[np.ndarray, ...]:
    """Fresh ``(scores, onset, fs, ist, baseline_mean, baseline_cov)`` for :func:`diagnosis_step`."""
    scores = np.full(hypothesis_count, -math.inf)
    scores[0] = 0.0
    return (scores, np.zeros(hypothesis_count, dtype=np.int64), np.zeros(FS_SIZE), np.zeros(IST_SIZE, dtype=np.int64),
            np.zeros(kernel.N_STATE), np.zeros((kernel.N_STATE, kernel.N_STATE)))
