"""Fault states and magnitudes of one period from the filter bank and the sequential test.

:class:`FaultDiagnosis` owns the :class:`~ecu.fdi.bank.FilterBank` and the statistics of
:mod:`ecu.fdi.decision`; ``step(y, torque, speed)`` advances both by one period and returns a
:class:`Verdict`.  The rules (formulas in :mod:`ecu.fdi.decision` and the README):

* all ``ok`` until ``max_j W_j >= h_detect`` (the episode starts);
* then ``suspected``: every fault of an explanation that explains the data (``W >= h_detect``)
  within ``h_isolate`` of the best one, accumulated over the episode (a suspicion is withdrawn
  only by a confirmation or the end test);
* ``confirmed``: the best explanation or one of its subsets once it is confirmable (its faults
  only; the others are ``ok``), latched until the end test clears it or another hypothesis is
  confirmable; a level test re-levels its magnitudes when they change;
* ``not_isolable`` (with the candidates) when the best explanation is not well posed at this
  speed and beats its subsets by ``h_isolate``, or when its gap to the strongest rival is
  projected to stay below ``h_isolate`` over the horizon (after the separation window);
* a confirmed multiplicative fault without the excitation to separate it from "gone" within the
  horizon is ``not_estimable``, its last confident magnitude held;
* the end test returns states and magnitudes to ok / 0 together.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ecu.fdi.bank import FAULT_STATE, P, BankTuning, FilterBank
from ecu.fdi.decision import DecisionTuning, Thresholds, confirmable, cusum_restart, is_subset
from ecu.fdi.model import FAULT_NAMES, MULTIPLICATIVE_FAULTS
from ecu.fdi.monitor import FaultState
from ecu.fdi.sensitivity import SpeedGrid

_NOMINAL_KEYS = {"cornering_stiffness": 0, "damping": 1}


class Verdict(NamedTuple):
    """Outcome of one period (immutable; a named tuple: one is built every period).

    Attributes
    ----------
    states : dict
        :class:`FaultState` per fault name.
    magnitudes : dict
        Reconstructed magnitude per fault, SI (rad/s, rad, N/rad, N m s/rad); 0 unless confirmed
        or not estimable (then the last confident value).
    candidates : tuple of str
        Faults of the ambiguous explanations while ``not_isolable`` (empty otherwise).
    detected : bool
        An episode is open (some hypothesis passed ``h_detect`` and the end test has not closed it).
    best : tuple of str
        The best explanation (largest ``W``), for traces.
    """

    states: dict[str, FaultState]
    magnitudes: dict[str, float]
    candidates: tuple[str, ...]
    detected: bool
    best: tuple[str, ...]


class FaultDiagnosis:
    """Bank + sequential test + state rules; pure, one call per period."""

    def __init__(self, grid: SpeedGrid, ill_posed: np.ndarray, bank: BankTuning, decision: DecisionTuning,
                 nominal_multiplicative: tuple[float, float], friction: tuple[float, float] = (0.0, 1.0),
                 bank_class: type[FilterBank] = FilterBank) -> None:
        """``ill_posed[g, j]``: hypothesis j is not well posed at grid speed g; ``nominal_multiplicative``
        = (C_af [N/rad], R_s [N m s/rad]); ``friction`` = (F_c [N m], tanh band [rad/s]);
        ``bank_class`` the numpy :class:`FilterBank` (the oracle) or the compiled bank."""
        self.grid = grid
        self.period_s = grid.period_s
        self.bank = bank_class(bank, grid.period_s, *friction)
        self.hypotheses = self.bank.hypotheses
        self.tuning = decision
        self.thresholds = Thresholds.from_rates(decision, len(self.hypotheses), grid.period_s)
        self._ill_posed = np.asarray(ill_posed, dtype=bool)
        self._nominal = nominal_multiplicative
        self._a_rate = 1.0 - math.exp(-grid.period_s / decision.separation_window_s)
        self._min_fault = decision.minimum_fault
        self.started = False

    # ------------------------------------------------------------------ state
    def reset(self, y: np.ndarray) -> None:
        """Start on measurement ``y``: no fault, every statistic at -inf (nothing known yet)."""
        h = len(self.hypotheses)
        self.bank.start(y)
        self.scores = np.full(h, -math.inf)
        self.scores[0] = 0.0
        self.onset = np.zeros(h, dtype=int)
        self.k = 0
        self.relevels = 0
        self._clear_episode()
        self.started = True

    def _clear_episode(self) -> None:
        self.detected = False
        self.verdict = 0
        self.end_score = -math.inf
        self.end_reference = 0
        self.relevel_score = -math.inf
        self.baseline: tuple[np.ndarray, np.ndarray] | None = None
        self.not_isolable: tuple[str, ...] = ()
        self.suspected: tuple[str, ...] = ()
        self.gap_rate = 0.0
        self._gap_previous: float | None = None
        self.episode_start = self.k
        self.info_rate = np.zeros(len(MULTIPLICATIVE_FAULTS))
        self.unexcited = {name: False for name in MULTIPLICATIVE_FAULTS}
        self.held = {name: 0.0 for name in FAULT_NAMES}

    # ------------------------------------------------------------------- step
    def reanchor(self, y: np.ndarray) -> None:
        """After an unknown time gap: every filter's vehicle state := ``y`` minus its sensor
        faults, with the measurement's covariance and no correlation to the rest; magnitudes,
        nuisance, statistics and decisions carry over.  No likelihood is scored this period."""
        self.bank.reanchor(y)
        self.bank.seed_fresh()

    def coast(self, torque_n_m: float, speed_m_per_s: float) -> None:
        """A period without a fresh measurement: predict only, decisions unchanged."""
        self.bank.predict_at(torque_n_m, self.grid, speed_m_per_s)
        self.bank.seed_fresh()

    def step(self, y: np.ndarray, torque_n_m: float, speed_m_per_s: float) -> Verdict:
        """One period ending with the measurement ``y`` under the mean torque ``torque_n_m``."""
        bank, th = self.bank, self.thresholds
        ill = self._ill_posed[self._grid_index(speed_m_per_s)]
        # the no-fault filter learns the nuisance only while nothing is suspected
        frozen = self.detected or float(np.max(self.scores[1:])) >= 0.5 * th.isolate
        if frozen and self.baseline is None:
            self.baseline = (bank.mean[bank.null].copy(), bank.cov[bank.null].copy())
        elif not frozen:
            self.baseline = None
        bank.gain_mask[bank.null, P] = 0.0 if frozen else 1.0
        bank.gain_mask[bank.confident[:, None], np.arange(4, 9)] = 0.0
        if self.verdict:                  # the hold filters learn the verdict's magnitudes
            learn = np.flatnonzero(bank.fault_mask[self.verdict])
            for row in (bank.end_hold, bank.end_hold_fresh, bank.relevel_hold, bank.relevel_hold_fresh):
                bank.gain_mask[row, learn] = 1.0
                bank.hypothesis_of[row] = self.verdict
        bank.challengers_armed = self.detected
        bank.step_at(y, torque_n_m, self.grid, speed_m_per_s)
        self.k += 1
        loglik = bank.loglik
        # CUSUM of every hypothesis against no fault, with restart (onset estimate)
        self.scores[1:], restart = cusum_restart(self.scores[1:], loglik[bank.active] - loglik[bank.null],
                                                 loglik[bank.fresh] - loglik[bank.null])
        if restart.any():
            bank.copy(bank.active[restart], bank.fresh[restart])
            self.onset[1:][restart] = self.k
        best = 1 + int(np.argmax(self.scores[1:]))
        if not self.detected and self.scores[best] >= th.detect:
            self.detected = True
            self.episode_start = self.k
        if self.detected:
            verdict = self._decide(best, ill)
        else:
            verdict = self._ok(best)
        bank.seed_fresh()
        if self.detected:
            reference = self.verdict or best
            self._seed_end(reference)
            if self.verdict:
                bank.hypothesis_of[bank.relevel] = self.verdict
                bank.seed_relevel(bank.active[self.verdict - 1], self.verdict, (bank.relevel_fresh,))
                bank.seed_hold(bank.active[self.verdict - 1], self.verdict, (bank.relevel_hold_fresh,))
        return verdict

    # -------------------------------------------------------------- decisions
    def _decide(self, best: int, ill: np.ndarray) -> Verdict:
        bank, th = self.bank, self.thresholds
        reference = self.verdict or best
        # end test: "faults of the reference gone since tau_end" against the reference
        if reference != self.end_reference:
            self.end_score = -math.inf
            self.end_reference = reference
        else:
            active = bank.active[reference - 1]
            self.end_score = self._challenge(self.end_score, bank.end, bank.end_fresh, bank.end_hold,
                                             bank.end_hold_fresh)
            if self.end_score >= th.clear:
                return self._clear(best)
            if self.verdict:
                self._relevel_test(active)
        # confirmation: the best explanation or one of its subsets
        hidden = self._hidden
        for j in [best] + [i for i in range(1, len(self.hypotheses))
                           if is_subset(self.hypotheses[i], self.hypotheses[best])]:
            if confirmable(j, self.scores, self.hypotheses, ill, lambda s, jj=j: hidden(s, jj), th):
                if j != self.verdict:
                    self._start_verdict(j)
                break
        if self.verdict:
            return self._confirmed(best)
        return self._undecided(best, ill)

    def _challenge(self, score: float, challenger: int, challenger_fresh: int, hold: int,
                   hold_fresh: int) -> float:
        """One CUSUM-with-restart step of a challenger pair against its hold pair; on a restart
        both fresh filters replace the continuing ones (a common restart time)."""
        bank = self.bank
        ll = bank.loglik
        score, restart = cusum_restart(score, ll[challenger] - ll[hold], ll[challenger_fresh] - ll[hold_fresh])
        if restart:
            bank.copy(challenger, challenger_fresh)
            bank.copy(hold, hold_fresh)
        return float(score)

    def _start_verdict(self, j: int) -> None:
        """A new confirmed hypothesis: its tests start, its information rates from the mean since onset."""
        bank = self.bank
        self.verdict = j
        self.end_score = self.relevel_score = -math.inf
        self.end_reference = j
        self.unexcited = {name: False for name in MULTIPLICATIVE_FAULTS}
        row = bank.active[j - 1]
        elapsed = max(self.k - self.onset[j], 1) * self.period_s
        for name, i in _NOMINAL_KEYS.items():
            k = FAULT_STATE[name]
            variance = bank.cov[row, k, k]
            prior = bank._onset[j, k] + bank.cov[bank.null, k, k]
            if name in self.hypotheses[j] and variance > 0.0:
                self.info_rate[i] = max(1.0 / variance - 1.0 / prior, 0.0) / elapsed

    def _relevel_test(self, active: int) -> None:
        """Level change of the verdict's magnitudes: CUSUM of "refitted since tau_level" against
        its hold filter; at ``h_isolate`` (and ``h_isolate`` better than "gone") the verdict's
        filter restarts its magnitudes from there."""
        bank, th = self.bank, self.thresholds
        self.relevel_score = self._challenge(self.relevel_score, bank.relevel, bank.relevel_fresh,
                                             bank.relevel_hold, bank.relevel_hold_fresh)
        if self.relevel_score >= th.isolate and self.relevel_score - self.end_score >= th.isolate:
            bank.copy(active, bank.relevel)
            self.relevel_score = -math.inf
            self.end_score = -math.inf
            self.relevels += 1

    def _hidden(self, superset: int, subset: int) -> bool:
        """Whether the ill-posed ``superset`` can still hide a fault of the minimum size among
        the faults it adds to ``subset``: ``1/2 (g_min / sigma_g)^2 < h_exclude``."""
        row = self.bank.active[superset - 1]
        for name in self.hypotheses[superset]:
            if name in self.hypotheses[subset]:
                continue
            k = FAULT_STATE[name]
            g_min = self._min_fault[FAULT_NAMES.index(name)]
            variance = self.bank.cov[row, k, k]
            if not variance > 0.0 or 0.5 * g_min * g_min / variance < self.thresholds.exclude:
                return True
        return False

    def _undecided(self, best: int, ill: np.ndarray) -> Verdict:
        th = self.thresholds
        faults = self.hypotheses[best]
        subsets_beaten = all(self.scores[best] - self.scores[i] >= th.isolate
                             for i in range(1, len(self.hypotheses)) if is_subset(self.hypotheses[i], faults))
        if ill[best] and subsets_beaten:
            self.not_isolable = tuple(name for name in FAULT_NAMES if name in set(self.not_isolable) | set(faults))
        else:
            rival = self._strongest_rival(best)
            if rival:
                gap = self.scores[best] - self.scores[rival]
                if self._gap_previous is not None and math.isfinite(gap) and math.isfinite(self._gap_previous):
                    self.gap_rate += self._a_rate * ((gap - self._gap_previous) / self.period_s - self.gap_rate)
                self._gap_previous = gap
                waited = (self.k - self.episode_start) * self.period_s >= self.tuning.separation_window_s
                projected = gap + max(self.gap_rate, 0.0) * self.tuning.horizon_s
                if waited and projected < th.isolate:
                    involved = set(self.not_isolable) | set(faults) | set(self.hypotheses[rival])
                    self.not_isolable = tuple(name for name in FAULT_NAMES if name in involved)
        # the suspected set of the episode: every fault of an explanation within h_isolate of the
        # best, accumulated (a suspicion is withdrawn only by a confirmation or the end test)
        close = set(faults)
        for i in range(1, len(self.hypotheses)):
            if self.scores[i] >= th.detect and self.scores[best] - self.scores[i] < th.isolate:
                close |= set(self.hypotheses[i])
        self.suspected = tuple(name for name in FAULT_NAMES if name in set(self.suspected) | close)
        states = {name: FaultState.OK for name in FAULT_NAMES}
        if self.not_isolable:
            for name in self.not_isolable:
                states[name] = FaultState.NOT_ISOLABLE
            return Verdict(states, dict.fromkeys(FAULT_NAMES, 0.0), self.not_isolable, True, faults)
        for name in self.suspected:
            states[name] = FaultState.SUSPECTED
        return Verdict(states, dict.fromkeys(FAULT_NAMES, 0.0), (), True, faults)

    def _strongest_rival(self, best: int) -> int:
        """The best-scoring hypothesis neither a subset nor a superset of ``best`` that also
        explains the data (``W >= h_detect``), or 0."""
        mine = self.hypotheses[best]
        rival, score = 0, -math.inf
        for i in range(1, len(self.hypotheses)):
            other = self.hypotheses[i]
            if i == best or is_subset(other, mine) or is_subset(mine, other):
                continue
            if self.scores[i] >= self.thresholds.detect and self.scores[i] > score:
                rival, score = i, self.scores[i]
        return rival

    def _confirmed(self, best: int) -> Verdict:
        bank, th = self.bank, self.thresholds
        row = bank.active[self.verdict - 1]
        faults = self.hypotheses[self.verdict]
        states = {name: FaultState.OK for name in FAULT_NAMES}
        magnitudes = dict.fromkeys(FAULT_NAMES, 0.0)
        baseline = self.baseline[0] if self.baseline is not None else bank.mean[bank.null]
        for name in faults:
            k = FAULT_STATE[name]
            if name in _NOMINAL_KEYS:
                i = _NOMINAL_KEYS[name]
                theta = float(bank.mean[row, k] - baseline[k])          # relative change since onset
                # expected separation from "gone" over the horizon for a fault of the confirmed size
                # or at least the declared minimum: 1/2 max(|theta|, g_min)^2 I_rate H
                gain = float(bank.info_gain[row, k])
                self.info_rate[i] += self._a_rate * (gain / self.period_s - self.info_rate[i])
                size = max(abs(theta), self._min_fault[FAULT_NAMES.index(name)])
                separation = 0.5 * size * size * self.info_rate[i] * self.tuning.horizon_s
                if self.unexcited[name]:
                    self.unexcited[name] = separation < th.clear
                else:
                    self.unexcited[name] = separation < 0.5 * th.clear
                if self.unexcited[name]:
                    states[name] = FaultState.NOT_ESTIMABLE
                    magnitudes[name] = self.held[name]
                    continue
                self.held[name] = theta * self._nominal[i]
            else:
                self.held[name] = float(bank.mean[row, k])
            states[name] = FaultState.CONFIRMED
            magnitudes[name] = self.held[name]
        return Verdict(states, magnitudes, (), True, self.hypotheses[best])

    def _clear(self, best: int) -> Verdict:
        """Fault gone: the end filter becomes the no-fault filter; states and magnitudes to ok / 0."""
        bank = self.bank
        bank.copy(bank.null, bank.end)
        self.scores[1:] = -math.inf
        self._clear_episode()
        return self._ok(best)

    def _ok(self, best: int) -> Verdict:
        return Verdict({name: FaultState.OK for name in FAULT_NAMES}, dict.fromkeys(FAULT_NAMES, 0.0), (),
                       False, self.hypotheses[best])

    def _seed_end(self, reference: int) -> None:
        bank = self.bank
        baseline = self.baseline[0] if self.baseline is not None else bank.mean[bank.null]
        source = bank.active[reference - 1]
        bank.seed_end(source, reference, baseline, (bank.end_fresh,))
        bank.seed_hold(source, reference, (bank.end_hold_fresh,))

    def _grid_index(self, speed_m_per_s: float) -> int:
        i, w = self.grid.index(speed_m_per_s)
        return min(i + (1 if w >= 0.5 else 0), self.grid.speeds_m_per_s.size - 1)
