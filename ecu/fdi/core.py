"""One control period of the ECU, pure computation: ``EcuCore.step(inputs) -> outputs``.

sliding mode observer (status, estimated state) and the hypothesis filter bank with its
sequential test (:mod:`ecu.fdi.diagnosis`) -> fault states and reconstructed magnitudes.

Everything speed-dependent (the discrete model and its sensitivities, the observer gains, the
posedness of every hypothesis) is precomputed at construction on the calibrated speed grid; a
speed change interpolates (model) or switches (observer gains) without blocking the period and
without resetting any estimator or decision.

Speed: the diagnosis runs on the calibrated speed grid only (``[speed_grid]``, 3..30 m/s as
shipped).  Outside it the models would be extrapolated (a fault-free drive at 1 m/s or 40 m/s
confirmed faults), so the core *suspends*: status ``SPEED_OUT_OF_RANGE``, filters paused, last
decisions held, virtual sensors not available.  It resumes once the speed is back at least one
grid step inside the grid (hysteresis: a speed hovering at the edge does not toggle it every
period), re-anchoring the state estimates on the first measurement: fault magnitudes,
statistics and decisions carry over, so a fault confirmed before a stop is still confirmed
after it, and one that went away during the stop is cleared by the end test as usual.

Inputs: a period whose inputs are not fresh (a dropped frame) or invalid (timeout, E2E error,
out of range, NaN) is *coasted*: the filters predict without a measurement and the decisions
stand.  After more than ``decision.max_coast_s`` the core holds its last decisions and restarts
the filters on the next valid inputs.  A coasted period uses its torque command when that frame
came; a period whose torque frame was lost waits for the next command and runs on the
interpolated torque (with its measurement, when only the torque frame was lost), see
:meth:`EcuCore._coast`.
"""

from __future__ import annotations

import copy
import dataclasses
import enum
import math
from typing import NamedTuple

import numpy as np

from ecu.fdi.bank import BankTuning
from ecu.fdi.compileddiagnosis import CompiledFaultDiagnosis
from ecu.fdi.compiledobserver import CompiledSlidingModeObserver
from ecu.fdi.decision import DecisionTuning
from ecu.fdi.diagnosis import FaultDiagnosis, Verdict
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from ecu.fdi.observer import SlidingModeObserver
from ecu.fdi.parameters import EcuCalibration
# speed_grid, SpeedTables and speed_tables moved to ecu.fdi.tables; still importable from here
from ecu.fdi.tables import SpeedTables, check_tables, speed_grid, speed_tables  # noqa: F401
from ecu.fdi.virtual import UNAVAILABLE, VirtualSensors, virtual_sensors

#: Longest run of lost torque commands bridged by interpolation [s].  Linear interpolation of a
#: band-limited command errs by about max|u''| g^2 / 8 over a gap g: 5e-3 N m at 30 ms for the
#: random steering of the scenarios (|u''| ~ 50 N m/s^2), 0.5 N m at 300 ms -- a bias the filters
#: read as a steering fault.  A longer gap re-anchors the state on the next measurement instead.
MAX_INTERPOLATED_GAP_S = 0.05


class ObserverStatus(enum.IntEnum):
    """Observer status reported on the bus (DBC value table)."""

    INIT = 0
    SLIDING = 1
    HOLDING = 2
    REACHING = 3
    SPEED_OUT_OF_RANGE = 4


class EcuInputs(NamedTuple):
    """Decoded inputs of one period, SI units (immutable, a named tuple like :class:`EcuOutputs`); ``valid`` is False when any is stale or bad,
    ``fresh`` False when a required message brought no new frame this period, ``torque_fresh``
    False when the torque command's did not (a coasted period still uses a fresh torque),
    ``measurement_fresh`` False when one of the sensors' did not (a period that lost only its
    torque command is measured: its update waits for the next command); ``periods`` the periods
    elapsed since the previous call (> 1 when the loop missed slots)."""

    sideslip_rad: float
    yaw_rate_rad_per_s: float
    steering_angle_rad: float
    steering_rate_rad_per_s: float
    torque_command_n_m: float
    speed_m_per_s: float
    valid: bool = True
    fresh: bool = True
    periods: int = 1
    torque_fresh: bool = True
    measurement_fresh: bool = True


class EcuOutputs(NamedTuple):
    """Diagnostic result of one period (immutable; a named tuple rather than a frozen dataclass:
    one is built every period, in 0.3 µs instead of 1.3 µs).

    ``states`` and ``magnitudes`` are keyed by :data:`~ecu.fdi.model.FAULT_NAMES`; magnitudes in SI
    (rad/s, rad, N/rad, N m s/rad), zero for a fault that is not confirmed (or not estimable).
    ``virtual``: the readings with a confirmed sensor fault removed (:mod:`ecu.fdi.virtual`).
    """

    states: dict[str, FaultState]
    magnitudes: dict[str, float]
    candidates: tuple[str, ...]
    observer_status: ObserverStatus
    estimated_state: tuple[float, float, float, float]
    detected: bool
    virtual: VirtualSensors = UNAVAILABLE


@dataclasses.dataclass(frozen=True)
class CoreTuning:
    """Overrides of the calibration's ``[bank]`` / ``[decision]`` sections (None: the calibration's);
    ``compiled`` False runs the readable Python diagnosis and numpy bank (the test oracle) instead
    of the compiled kernels."""

    bank: BankTuning | None = None
    decision: DecisionTuning | None = None
    compiled: bool = True


class EcuCore:
    """The FDI core at a fixed period; the period travels with the calibration."""

    def __init__(self, calibration: EcuCalibration, tuning: CoreTuning = CoreTuning(),
                 tables: SpeedTables | None = None) -> None:
        """``tables``: the calibration's :class:`~ecu.fdi.tables.SpeedTables` if already at hand
        (e.g. loaded from a cache), checked against its values, grid and period; None builds them."""
        self.calibration = calibration
        self.period_s = calibration.observer.period_s
        bank_tuning = tuning.bank or calibration.bank_tuning()
        self.decision_tuning = tuning.decision or calibration.decision_tuning()
        if tables is None:
            tables = speed_tables(calibration)
        else:
            check_tables(tables, calibration)
        self.grid, self.designs, self.ill_posed = tables.grid, tables.designs, tables.ill_posed
        steering = calibration.steering
        diagnosis = CompiledFaultDiagnosis if tuning.compiled else FaultDiagnosis
        self.diagnosis = diagnosis(self.grid, self.ill_posed, bank_tuning, self.decision_tuning,
                                        (calibration.vehicle.front_cornering_stiffness_n_per_rad,
                                         steering.damping_n_m_s_per_rad),
                                        (steering.coulomb_friction_n_m, steering.friction_band_rad_per_s))
        self._max_coast = max(0, int(round(self.decision_tuning.max_coast_s / self.period_s)))
        self._max_pending = max(1, int(round(MAX_INTERPOLATED_GAP_S / self.period_s)))
        self._coulomb_n_m = float(steering.coulomb_friction_n_m)       # F_c of tau_f = F_c tanh(dd / band)
        self._friction_band = float(steering.friction_band_rad_per_s)  # [rad/s]
        self.speed_m_per_s = calibration.vehicle.speed_m_per_s
        low, high = float(self.grid.speeds_m_per_s[0]), float(self.grid.speeds_m_per_s[-1])
        margin = min(float(self.grid.speeds_m_per_s[1]) - low, 0.25 * (high - low))   # one grid step
        # the diagnosis' speed range [m/s]: left below low or above high, re-entered one step inside
        self._speed_range = (low, high)
        self._speed_reentry = (low + margin, high - margin)
        self._speed_enabled = True
        self._observer_class = CompiledSlidingModeObserver if tuning.compiled else SlidingModeObserver
        self._grid_index = -1
        self._observer_speed = math.nan
        self._select_observer(self.speed_m_per_s)
        self._z: np.ndarray | None = None
        self._torque: float | None = None
        self._coasted = 0
        self._pending: list[np.ndarray | None] = []
        self._reanchor = False
        self._status = ObserverStatus.INIT
        self._last = Verdict({name: FaultState.OK for name in FAULT_NAMES}, dict.fromkeys(FAULT_NAMES, 0.0), (),
                             False, ())
        if tuning.compiled:
            self._warm_up()

    def _warm_up(self) -> None:
        """Run every compiled path once on a copy (start, step, coast), so the first real period
        does not compile: numba compiles on first call (seconds, once per installation: the
        machine code is cached on disk) or loads from its cache (milliseconds)."""
        scratch = copy.deepcopy(self)
        y = (0.0, 0.01, 0.001, 0.0)
        low, high = self._speed_range
        speed = min(max(scratch.speed_m_per_s, low), high)    # a speed the diagnosis runs at
        for k, fresh in enumerate((True, True, True, False, True)):
            scratch.step(EcuInputs(*y, 0.1 * k, speed, fresh=fresh))

    def _select_observer(self, speed_m_per_s: float) -> None:
        if speed_m_per_s == self._observer_speed:
            return
        self._observer_speed = speed_m_per_s
        index = int(np.argmin(np.abs(self.grid.speeds_m_per_s - speed_m_per_s)))
        if index != self._grid_index:
            self._grid_index = index
            self.design = self.designs[index]
            self.observer = self._observer_class(self.design)
            self.model = self.design.model.continuous

    @property
    def bank(self):
        """The filter bank (read access for traces and benchmarks)."""
        return self.diagnosis.bank

    def step(self, inputs: EcuInputs) -> EcuOutputs:
        """Run one period."""
        values = (inputs.sideslip_rad, inputs.yaw_rate_rad_per_s, inputs.steering_angle_rad,
                  inputs.steering_rate_rad_per_s)
        finite = all(map(math.isfinite, values)) and math.isfinite(inputs.torque_command_n_m)
        y = np.array(values, dtype=float)
        speed = inputs.speed_m_per_s
        if math.isfinite(speed):                           # NaN: an input fault, handled below
            low, high = self._speed_range if self._speed_enabled else self._speed_reentry
            self._speed_enabled = low <= speed <= high
            if self._speed_enabled:
                self.speed_m_per_s = speed
        if not self._speed_enabled and inputs.valid and finite:
            return self._suspend()                         # an input fault outranks the speed
        if not (inputs.valid and finite and inputs.fresh):
            known = inputs.torque_fresh and math.isfinite(inputs.torque_command_n_m)
            measured = inputs.valid and inputs.measurement_fresh and all(map(math.isfinite, values))
            return self._coast(not (inputs.valid and finite), float(inputs.torque_command_n_m) if known else None,
                               y if measured else None)
        self._coasted = 0
        if self.speed_m_per_s != self._observer_speed:
            self._select_observer(self.speed_m_per_s)
        if self._z is None or not self.diagnosis.started:
            self._z = self.observer.initial_state(y)
        z = self._z
        torque = float(inputs.torque_command_n_m)
        friction = self._coulomb_n_m * math.tanh(float(z[3]) / self._friction_band)   # model.friction_torque
        z_next, sliding = self.observer.advance(z, torque, friction, y)
        if not self.diagnosis.started or self._torque is None:
            self.diagnosis.reset(y)
            self._pending, self._reanchor = [], False
            status = ObserverStatus.INIT
        elif inputs.periods > 1 or self._reanchor or len(self._pending) > self._max_pending:
            # the loop missed slots (the samples' spacing is unknown) or the torque command was
            # lost for longer than interpolation bridges: the state estimates are re-anchored on
            # this measurement (faults, nuisance and decisions carry over)
            self._pending = []
            self._reanchor = False
            self.diagnosis.reanchor(y)
            self._z = self.observer.initial_state(y)
            z = self._z
            z_next, sliding = self.observer.advance(z, torque, friction, y)
            status = ObserverStatus.SLIDING if sliding else ObserverStatus.REACHING
        else:
            if self._pending:
                z = self._catch_up(torque)
                z_next, sliding = self.observer.advance(z, torque, self.model.friction_torque(float(z[3])), y)
            # the torque is sampled, not held: over the period it moves from u[k-1] to u[k]
            self._last = self.diagnosis.step(y, 0.5 * (self._torque + torque), self.speed_m_per_s)
            status = ObserverStatus.SLIDING if sliding else ObserverStatus.REACHING
        self._torque = torque
        self._z = z_next
        self._status = status
        last = self._last
        estimate = tuple(z.tolist())
        virtual = virtual_sensors(values, last.states, last.magnitudes, last.candidates, estimate[0],
                                  status in (ObserverStatus.SLIDING, ObserverStatus.REACHING))
        return EcuOutputs(dict(last.states), dict(last.magnitudes), last.candidates, status,
                          estimate, last.detected, virtual)

    def _coast(self, held: bool, torque_n_m: float | None = None, y: np.ndarray | None = None) -> EcuOutputs:
        """Inputs missing or invalid: predict through a short gap, hold (and restart later) beyond.

        The prediction of a coasted period uses its mean torque when its torque command arrived
        (``torque_n_m``: a frame of another message was lost).  When the torque command itself
        was lost the period waits (:meth:`_catch_up`): it is predicted -- and updated with its
        measurement ``y`` when only the torque frame was lost -- on the torque interpolated
        between the last known command and the next, once that one arrives; a held torque lags a
        moving command, and the lag looks like a steering fault to the filters.  Beyond
        :data:`MAX_INTERPOLATED_GAP_S` of lost commands the state is re-anchored instead.  The
        status is ``HOLDING`` while an input is invalid (or the gap outlasts the coast), else the
        last status (a period without a new sample is not an input fault)."""
        last = self._last
        if self.diagnosis.started and self._torque is not None and self._coasted < self._max_coast:
            self._coasted += 1
            if torque_n_m is None:
                self._pending.append(y)
            elif self._reanchor or len(self._pending) > self._max_pending:
                self._pending = []                 # too long to interpolate: re-anchor when measured
                self._reanchor = True
                self._torque = torque_n_m
            else:
                if self._pending:
                    self._catch_up(torque_n_m)
                self._predict(0.5 * (self._torque + torque_n_m))   # u moves from u[k-1] to u[k]
                self._torque = torque_n_m
        else:
            self.diagnosis.started = False
            self._z = None
            self._torque = None
            self._pending = []
            self._reanchor = False
            held = True
        status = ObserverStatus.HOLDING if held else self._status
        estimate = (0.0, 0.0, 0.0, 0.0) if held or self._z is None else tuple(float(v) for v in self._z)
        return EcuOutputs(dict(last.states), dict(last.magnitudes), last.candidates, status, estimate,
                          last.detected)

    def _suspend(self) -> EcuOutputs:
        """Speed outside the calibrated range: the filters pause and the last decisions are held
        (no virtual sensor); back in range the state estimates are re-anchored on the first
        measurement, magnitudes, statistics and decisions carrying over (:meth:`step`)."""
        self._reanchor = True
        self._pending = []
        self._coasted = 0
        self._status = ObserverStatus.SPEED_OUT_OF_RANGE
        last = self._last
        return EcuOutputs(dict(last.states), dict(last.magnitudes), last.candidates,
                          ObserverStatus.SPEED_OUT_OF_RANGE, (0.0, 0.0, 0.0, 0.0), last.detected)

    def _predict(self, torque_n_m: float) -> None:
        """One coasted period under the mean torque ``torque_n_m``: filters and observer predict."""
        self.diagnosis.coast(torque_n_m, self.speed_m_per_s)
        if self._z is not None:
            u = np.array([torque_n_m, self.model.friction_torque(self._z[3])])
            self._z = self.observer.design.model.phi @ self._z + self.observer.design.model.gamma @ u

    def _catch_up(self, torque_n_m: float) -> np.ndarray:
        r"""The ``m`` periods whose torque command was lost, run now that ``u[k]`` = ``torque_n_m``
        is known, on the command interpolated linearly from the last known one ``u[k-m-1]``:

        .. math:: u_j = u_{k-m-1} + \frac{j}{m + 1} (u_k - u_{k-m-1}), \quad
                  \bar u_j = \tfrac12 (u_{j-1} + u_j), \quad j = 1..m;

        a period with its measurement is a full step (observer and diagnosis), one without is
        predicted.  Afterwards ``u[k-1]`` is the interpolated command.  Returns the observer state."""
        pending, before = self._pending, self._torque
        self._pending = []
        m = len(pending)
        change = torque_n_m - before
        previous = before
        for j, y in enumerate(pending, start=1):
            u = before + j / (m + 1) * change                  # u_j
            mean = 0.5 * (previous + u)                        # over the period: u_{j-1} -> u_j
            if y is None or self._z is None:
                self._predict(mean)
            else:
                friction = self.model.friction_torque(float(self._z[3]))
                self._z, sliding = self.observer.advance(self._z, u, friction, y)
                self._last = self.diagnosis.step(y, mean, self.speed_m_per_s)
                self._status = ObserverStatus.SLIDING if sliding else ObserverStatus.REACHING
            previous = u
        self._torque = previous
        return self._z
