"""ecu.fdi.bank: the vectorised FilterBank against a loop-per-filter oracle, and against the truth.

* equivalence: ``FilterBank.step`` (and ``predict`` alone) against
  :class:`tests.oracle.reference_bank.ReferenceBank` from the same filter states, over random
  steps with the bank's seeding and copy operations interleaved;
* consistency: on data from the ECU's own discrete model with exactly the modelled noise, the
  no-fault filter's normalised innovation squared averages ``dim y = 4``;
* estimation: a yaw-rate sensor bias and a front cornering stiffness change are recovered by the
  filter of their hypothesis.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ecu.calibration import load_calibration
from ecu.fdi.bank import FAULT_STATE, N_STATE, FilterBank, hypotheses
from ecu.fdi.compiledbank import CompiledFilterBank
from ecu.fdi.core import speed_grid
from ecu.fdi.sensitivity import SpeedGrid, discrete_family
from tests.oracle.reference_bank import ReferenceBank, output_map

CAL = load_calibration()
PERIOD = CAL.observer.period_s
TUNING = CAL.bank_tuning()
FRICTION, BAND = CAL.steering.coulomb_friction_n_m, CAL.steering.friction_band_rad_per_s
REL = 1e-9


@pytest.fixture(scope="module")
def grid() -> SpeedGrid:
    return SpeedGrid(CAL, speed_grid(CAL), PERIOD)


def torque_at(t: float) -> float:
    """The scenarios' reference excitation (paper Fig. 5)."""
    return 1.6 * math.sin(2 * math.pi * 0.5 * t) + 0.8 * math.sin(2 * math.pi * 0.17 * t + 1.0)


# ---------------------------------------------------------------------------- equivalence

def _relative(actual: np.ndarray, expected: np.ndarray) -> float:
    """``max |a - e| / max |e|`` (0 for two zero arrays)."""
    scale = float(np.max(np.abs(expected)))
    error = float(np.max(np.abs(actual - expected)))
    return error / scale if scale > 0.0 else error


def _check(bank: FilterBank, ref: tuple, step: int) -> None:
    mean, cov, loglik, info, innovation = ref
    for f in range(mean.shape[0]):
        assert _relative(bank.mean[f], mean[f]) <= REL, (step, f, "mean")
        assert _relative(bank.cov[f], cov[f]) <= REL, (step, f, "cov")
        assert _relative(bank.innovation[f], innovation[f]) <= REL, (step, f, "innovation")
    np.testing.assert_allclose(bank.loglik, loglik, rtol=REL, atol=0.0, err_msg=f"loglik at step {step}")
    # the information gain is a difference of inverse variances: relative to those
    scale = np.max(1.0 / np.where(bank.cov[:, range(N_STATE), range(N_STATE)] > 0.0,
                                  bank.cov[:, range(N_STATE), range(N_STATE)], np.inf), axis=1)
    assert np.all(np.max(np.abs(bank.info_gain - info), axis=1) <= REL * scale), step


def _random_operations(bank: FilterBank, rng: np.random.Generator, y: np.ndarray) -> None:
    """What FaultDiagnosis does to the bank between steps, at random."""
    h = bank.count
    if rng.random() < 0.002:
        bank.start(y)
    if rng.random() < 0.1:                              # restarts of some hypotheses
        mask = rng.random(h - 1) < 0.3
        if mask.any():
            bank.copy(bank.active[mask], bank.fresh[mask])
    if rng.random() < 0.05:                             # the end filters of a verdict
        verdict = int(rng.integers(1, h))
        rows = (bank.end_fresh,) if rng.random() < 0.7 else (bank.end, bank.end_fresh)
        bank.seed_end(bank.active[verdict - 1], verdict, bank.mean[bank.null].copy(), rows)
        bank.seed_hold(bank.active[verdict - 1], verdict, (bank.end_hold_fresh,))
    if rng.random() < 0.05:                             # the relevel filters of a verdict
        verdict = int(rng.integers(1, h))
        bank.hypothesis_of[bank.relevel] = verdict
        rows = (bank.relevel_fresh,) if rng.random() < 0.7 else (bank.relevel, bank.relevel_fresh)
        bank.seed_relevel(bank.active[verdict - 1], verdict, rows)
    if rng.random() < 0.1:                              # nuisance learning frozen or not
        frozen = rng.random() < 0.5
        bank.gain_mask[bank.null, 4:9] = 0.0 if frozen else 1.0
        bank.gain_mask[bank.end, 4:9] = bank.gain_mask[bank.end_fresh, 4:9] = 0.0
    if rng.random() < 0.005:                            # the no-fault filter replaced (fault cleared)
        bank.copy(bank.null, bank.end)
    if rng.random() < 0.9:
        bank.seed_fresh()


def _equivalence(grid: SpeedGrid, steps: int, seed: int, bank_class: type[FilterBank] = FilterBank) -> None:
    rng = np.random.default_rng(seed)
    bank = bank_class(TUNING, PERIOD, FRICTION, BAND)
    oracle = ReferenceBank(TUNING, bank.hypotheses, PERIOD, FRICTION, BAND)
    sigma = np.asarray(TUNING.measurement_sigma)
    lo, hi = grid.speeds_m_per_s[0], grid.speeds_m_per_s[-1]
    x = np.zeros(4)
    bias = np.zeros(2)
    bank.start(x + rng.normal(0.0, sigma))
    coasts = 0
    for k in range(steps):
        t = k * PERIOD
        speed = float(rng.uniform(lo - 1.0, hi + 1.0))            # some outside: clamped
        family = grid.at(speed)
        torque = torque_at(t) + float(rng.normal(0.0, 0.5))
        u = np.array([torque, FRICTION * math.tanh(x[3] / BAND)])
        p = rng.normal(0.0, 0.1, 5)                                 # the truth off nominal, at random
        x = family.phi @ x + family.gamma @ u + np.einsum("iab,b->ai", family.d_phi, x) @ p
        if rng.random() < 0.01:
            bias = rng.normal(0.0, [0.03, 0.01]) * (rng.random(2) < 0.5)
        y = x + rng.normal(0.0, 3.0 * sigma)
        y[1:3] += bias
        _random_operations(bank, rng, y)
        mean, cov = bank.mean.copy(), bank.cov.copy()
        hypothesis_of, gain_mask = bank.hypothesis_of.copy(), bank.gain_mask.copy()
        in_use = getattr(bank, "in_use", mean.shape[0])            # rows the bank advances
        previous = (bank.loglik.copy(), bank.info_gain.copy(),
                    getattr(bank, "innovation", np.zeros((mean.shape[0], 4))).copy())
        if rng.random() < 0.02:                                     # a coasted period: predict only
            bank.predict(torque, family)
            ref_mean, ref_cov = oracle.predict(mean[:in_use], cov[:in_use], hypothesis_of[:in_use], torque, family)
            ref_mean, ref_cov = np.concatenate([ref_mean, mean[in_use:]]), np.concatenate([ref_cov, cov[in_use:]])
            for f in range(mean.shape[0]):
                assert _relative(bank.mean[f], ref_mean[f]) <= REL, (k, f, "predicted mean")
                assert _relative(bank.cov[f], ref_cov[f]) <= REL, (k, f, "predicted cov")
            coasts += 1
            continue
        bank.step(y, torque, family)
        _check(bank, oracle.step(mean, cov, hypothesis_of, gain_mask, y, torque, family, in_use, previous), k)
    assert coasts > 0
    assert np.all(np.isfinite(bank.mean)) and np.all(np.isfinite(bank.cov))


BANKS = pytest.mark.parametrize("bank_class", [FilterBank, CompiledFilterBank], ids=["numpy", "compiled"])


@BANKS
def test_step_matches_the_oracle_short(grid, bank_class):
    _equivalence(grid, 500, seed=1, bank_class=bank_class)


@pytest.mark.slow
@BANKS
def test_step_matches_the_oracle_over_ten_thousand_random_steps(grid, bank_class):
    _equivalence(grid, 10_000, seed=2, bank_class=bank_class)


def test_oracle_process_noise_matches_the_banks():
    """The oracle builds Q from the tuning on its own; the product's per-hypothesis diagonal agrees."""
    from tests.oracle.reference_bank import process_noise
    bank = FilterBank(TUNING, PERIOD)
    for j, h in enumerate(hypotheses()):
        np.testing.assert_allclose(bank._q[j], np.diag(process_noise(TUNING, h, PERIOD)), rtol=1e-15, atol=0)


# ------------------------------------------------------------------------------- truth

def simulate(family, steps: int, rng: np.random.Generator, yaw_bias: float = 0.0, fault_from: int = 0,
             faulty_family=None) -> np.ndarray:
    """Measurements ``y[0..steps]`` of ``x[k+1] = Phi x + Gamma u + w``, ``y = x + v``, with
    ``w ~ N(0, Q_x)``, ``v ~ N(0, R)`` as the bank assumes, no friction; from ``y[fault_from]`` on
    a yaw-rate sensor bias ``yaw_bias`` and/or the dynamics of ``faulty_family``."""
    q_sigma = np.asarray(TUNING.state_noise_per_sqrt_s) * math.sqrt(PERIOD)
    r_sigma = np.asarray(TUNING.measurement_sigma)
    x = np.zeros(4)
    ys = np.empty((steps + 1, 4))
    for k in range(steps + 1):
        ys[k] = x + rng.normal(0.0, r_sigma)
        if k >= fault_from:
            ys[k, 1] += yaw_bias
        u = np.array([torque_at(k * PERIOD), 0.0])
        true = faulty_family if faulty_family is not None and k + 1 >= fault_from else family
        x = true.phi @ x + true.gamma @ u + rng.normal(0.0, q_sigma)
    return ys


def test_no_fault_filter_is_consistent(grid):
    """Normalised innovation squared of the no-fault filter: mean 4 (std of the mean ~0.03)."""
    steps = 10_000
    family = grid.at(7.0)
    ys = simulate(family, steps, np.random.default_rng(7))
    bank = FilterBank(TUNING, PERIOD)                   # friction 0, as the data
    bank.start(ys[0])
    h, r = output_map(), np.diag(np.square(TUNING.measurement_sigma))
    nis = np.empty(steps)
    for k in range(steps):
        bank.predict(torque_at(k * PERIOD), family)
        s = h @ bank.cov[bank.null] @ h.T + r
        bank.update(ys[k + 1])
        nu = bank.innovation[bank.null]
        nis[k] = nu @ np.linalg.solve(s, nu)
    assert abs(nis.mean() - 4.0) <= 0.12, nis.mean()            # +-3 %
    assert abs(nis[steps // 2:].mean() - 4.0) <= 0.16, nis[steps // 2:].mean()


def _run_hypothesis(family, ys, hypothesis, onset, true_family=None):
    bank = FilterBank(TUNING, PERIOD)
    row = bank.active[bank.hypotheses.index(hypothesis) - 1]
    bank.start(ys[0])
    history = []
    for k in range(ys.shape[0] - 1):
        if k + 1 == onset:                              # the fault starts now: seed from no fault
            bank.seed_fresh()
            bank.copy(row, bank.fresh[bank.hypotheses.index(hypothesis) - 1])
        bank.step(ys[k + 1], torque_at(k * PERIOD), family)
        history.append((bank.mean[row].copy(), bank.cov[row].copy()))
    return history


def test_yaw_rate_bias_is_estimated_within_three_sigma(grid):
    family = grid.at(7.0)
    b, onset, steps = 0.03, 200, 3000
    ys = simulate(family, steps, np.random.default_rng(11), yaw_bias=b, fault_from=onset)
    history = _run_hypothesis(family, ys, ("yaw_rate_sensor",), onset)
    k = FAULT_STATE["yaw_rate_sensor"]
    for mean, cov in history[-500:]:                    # the last 5 s
        sigma = math.sqrt(cov[k, k])
        assert abs(mean[k] - b) <= 3.0 * sigma, (mean[k], sigma)
        assert sigma <= 0.1 * b                         # and the estimate is informative


def test_front_cornering_stiffness_change_is_estimated(grid):
    """Data from the exact ZOH with C_af at 70 %: the (cornering_stiffness,) filter reads ~ -0.3."""
    speed = 7.0
    vehicle = dataclasses.replace(CAL.vehicle, front_cornering_stiffness_n_per_rad=0.7 * CAL.vehicle.front_cornering_stiffness_n_per_rad)
    faulty = discrete_family(dataclasses.replace(CAL, vehicle=vehicle), speed, PERIOD)
    family = grid.at(speed)
    onset, steps = 200, 3000
    ys = simulate(family, steps, np.random.default_rng(5), fault_from=onset, faulty_family=faulty)
    history = _run_hypothesis(family, ys, ("cornering_stiffness",), onset)
    k = FAULT_STATE["cornering_stiffness"]
    estimates = np.array([mean[k] for mean, _ in history[-500:]])
    sigmas = np.array([math.sqrt(cov[k, k]) for _, cov in history[-500:]])
    assert np.all(np.abs(estimates + 0.3) <= 0.03), (estimates.min(), estimates.max())   # 10 % of the fault
    assert np.all(sigmas <= 0.03)
