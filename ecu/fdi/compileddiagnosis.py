"""The product's diagnosis: :class:`~ecu.fdi.diagnosis.FaultDiagnosis` with one compiled call a period.

The bank is the :class:`~ecu.fdi.compiledbank.CompiledFilterBank`; the statistics and decision
state live in the arrays of :mod:`ecu.fdi.diagnosiskernel` and :meth:`step` is one
:func:`~ecu.fdi.diagnosiskernel.diagnosis_step`.  The Python :class:`FaultDiagnosis` is the
readable specification and the test oracle (identical verdicts over whole scenarios).
"""

from __future__ import annotations

import math

import numpy as np

from ecu.fdi import diagnosiskernel as dk
from ecu.fdi.bank import FAULT_STATE
from ecu.fdi.compiledbank import CompiledFilterBank
from ecu.fdi.diagnosis import FaultDiagnosis, Verdict
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState

_STATES = tuple(FaultState)


class CompiledFaultDiagnosis(FaultDiagnosis):
    """:class:`FaultDiagnosis` whose ``step`` runs compiled (same constructor, same verdicts)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs["bank_class"] = CompiledFilterBank
        super().__init__(*args, **kwargs)
        bank, th, tuning = self.bank, self.thresholds, self.tuning
        h = len(self.hypotheses)
        self._faults = np.array([[name in hyp for name in FAULT_NAMES] for hyp in self.hypotheses])
        self._subset = np.array([[set(a) < set(b) for b in self.hypotheses] for a in self.hypotheses])
        self._fault_state = np.array([FAULT_STATE[name] for name in FAULT_NAMES], dtype=np.int64)
        self._roles = np.array([h, bank.end, bank.end_fresh, bank.end_hold, bank.end_hold_fresh, bank.relevel,
                                bank.relevel_fresh, bank.relevel_hold, bank.relevel_hold_fresh], dtype=np.int64)
        self._cf = np.array([th.detect, th.isolate, th.clear, th.exclude, self._a_rate, self.period_s,
                             tuning.horizon_s, tuning.separation_window_s, *self._min_fault, *self._nominal],
                            dtype=float)
        assert self._cf.size == dk.CF_SIZE
        self._grid_arrays = (self.grid.phi, self.grid.gamma, self.grid.d_phi, self.grid.d_gamma)
        self._friction = (float(bank.friction_n_m), float(bank.friction_band_rad_per_s))   # F_c [N m], band [rad/s]
        self._states = np.zeros(4, dtype=np.int64)
        self._magnitudes = np.zeros(4)
        self._speed = math.nan
        self._position: tuple = ()
        # fault-state codes -> (their {name: FaultState} dict, the not-isolable candidates), to copy
        self._named: dict[tuple, tuple[dict, tuple]] = {}

    def reset(self, y: np.ndarray) -> None:
        """Start on measurement ``y``: no fault, every statistic at -inf."""
        self.bank.start(y)
        (self.scores, self.onset, self._fs, self._ist, self._baseline_mean,
         self._baseline_cov) = dk.empty_state(len(self.hypotheses))
        # the arguments of diagnosis_step around the period's own (grid position, torque, friction,
        # y), gathered once: the bank's arrays are allocated at construction and only written in
        # place, these state arrays here (30 attribute reads a period saved)
        bank = self.bank
        self._head = (bank.mean_t, bank.cov_t, bank.gain_mask_t, bank._q, bank.hypothesis_of, bank.loglik,
                      bank.innovation_t, bank.info_gain_t, bank.fault_mask, bank._onset, *self._grid_arrays)
        self._tail = (bank._r_diag, self.scores, self.onset, self._fs, self._ist, self._baseline_mean,
                      self._baseline_cov, self._faults, self._subset, self._fault_state, self._roles)
        self.started = True

    @property
    def detected(self) -> bool:
        return bool(self._ist[dk.DETECTED])

    @property
    def verdict(self) -> int:
        return int(self._ist[dk.VERDICT])

    @property
    def relevels(self) -> int:
        return int(self._ist[dk.RELEVELS])

    def step(self, y: np.ndarray, torque_n_m: float, speed_m_per_s: float) -> Verdict:
        """One period ending with the measurement ``y`` under the mean torque ``torque_n_m``."""
        bank = self.bank
        if speed_m_per_s != self._speed:                   # the grid position of this speed
            self._speed = speed_m_per_s
            # a writable copy: the tables' arrays are read-only, a deep copy's (the warm-up's) are not,
            # and numba types the two apart -- a second overload loaded inside a period (30 ms)
            ill_row = np.array(self._ill_posed[self._grid_index(speed_m_per_s)], dtype=bool)
            self._position = self.grid.index(speed_m_per_s) + (ill_row,)
        i, w, ill = self._position
        detected = bool(self._ist[dk.DETECTED])
        bank.challengers_armed = detected                   # rows a coasted period predicts
        best = dk.diagnosis_step(*self._head, i, w, float(torque_n_m), *self._friction,
                                 np.ascontiguousarray(y, dtype=float), *self._tail, ill, self._cf, self._states,
                                 self._magnitudes)
        codes = tuple(self._states.tolist())
        named = self._named.get(codes)
        if named is None:                                   # a combination of states seen first now
            states = {name: _STATES[s] for name, s in zip(FAULT_NAMES, codes)}
            named = self._named[codes] = (states, tuple(name for name, s in states.items()
                                                        if s is FaultState.NOT_ISOLABLE))
        magnitudes = dict(zip(FAULT_NAMES, self._magnitudes.tolist()))
        # the cached states dict itself: a Verdict is read, never written (EcuCore copies it out)
        return Verdict(named[0], magnitudes, named[1], bool(self._ist[dk.DETECTED]), self.hypotheses[best])
