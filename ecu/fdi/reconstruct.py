"""Fault reconstruction from the equivalent output injection, one estimator per fault hypothesis.

The observer gives, every period, the discrete injection ``r[k] = T_s Psi nu[k]`` (exactly
``z[k+1] - Phi z[k] - Gamma u[k]``).  For a hypothesised fault set H, in sliding (model.md):

    r[k] = M_s f[k+1] - Phi M_s f[k] + Gamma_m diag(Q[k]) theta             (*)

with ``f = [f_gamma, f_delta]`` the sensor faults and ``theta = [dC_af, dR_s]``.  This replaces
the paper's eq. (22) (whose ``M* = [M_m, L M_s]`` is wrong: the ``L M_s`` term cancels).

* Sensor faults are reconstructed on the row holding their own ``f'`` (row 2 for f_gamma, row 3
  for f_delta) by the exact dynamic inversion of (*):
  ``f_gamma[k+1] = Phi22 f_gamma[k] + Phi23 f_delta[k] + r2[k] - (Gamma_m diag(Q) theta)_2``
  -- stable because ``|Phi22| < 1`` (the invariant zero of that row is ``A22 < 0``).
  ``f_delta`` integrates row 3 and is pulled towards the static evidence of the other rows
  with a slow leak, so that the steering-rate noise does not random-walk it away.
* Multiplicative faults use exponentially weighted least squares on the remaining rows, after
  low-pass filtering the injection *and* the regressors with the same filter (raw noisy
  regressors bias dC_af), with the sensor-fault part of (*) removed first.  Their regressors
  ``Q1, Q2`` are computed on the corrected state ``z - M_s f_hat``.
* The consistency residual ``eps = LPF(r - r_hat(H))`` scores how well H explains the data.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ecu.fdi.model import FAULT_NAMES, DiscreteSbwModel

GAMMA, DELTA, CORNERING, DAMPING = FAULT_NAMES


@dataclasses.dataclass(frozen=True)
class ReconstructionTuning:
    """Time constants of the reconstruction [s].

    Attributes
    ----------
    sensor_filter_s : float
        Low-pass time constant of the reported sensor-fault magnitudes.
    multiplicative_filter_s : float
        Low-pass applied to injection and regressors before the least squares.
    multiplicative_window_s : float
        Time constant of the exponential forgetting of the least squares.
    residual_filter_s : float
        Low-pass of the consistency residual.
    delta_leak_s : float
        Time constant pulling the integrated steering-angle fault to its static evidence.
    """

    sensor_filter_s: float = 0.08
    multiplicative_filter_s: float = 0.2
    multiplicative_window_s: float = 0.5
    damping_window_s: float = 0.5
    change_window_s: float = 0.03
    change_detect_s: float = 0.02
    change_threshold: float = 3.0
    residual_filter_s: float = 0.3
    whitening: bool = True
    row3_filter_s: float = 1.0
    delta_leak_s: float = 3.0
    prior_sigma_cornering_n_per_rad: float = 1000.0
    prior_sigma_damping_n_m_s_per_rad: float = 150.0


def _alpha(period_s: float, tau_s: float) -> float:
    """First-order low-pass coefficient ``alpha = 1 - exp(-T_s / tau)``."""
    return 1.0 - math.exp(-period_s / tau_s)


class HypothesisEstimator:
    """Reconstruct the faults of one hypothesis H and its consistency residual.

    The estimator's state lives in this object; :meth:`step` advances it by one period.
    """

    def __init__(self, faults: tuple[str, ...], model: DiscreteSbwModel, tuning: ReconstructionTuning) -> None:
        self.faults = faults
        self.has_gamma = GAMMA in faults
        self.has_delta = DELTA in faults
        self.multiplicative = [i for i, name in enumerate((CORNERING, DAMPING)) if name in faults]
        self._phi = model.phi
        self._gamma_m = model.gamma_m
        self._phi_sens = model.phi_sensitivity
        self._gamma_sens = model.gamma_sensitivity
        self._a_over_v = model.continuous.cg_to_front_axle_m / model.continuous.speed_m_per_s
        period = model.period_s
        self._a_sensor = _alpha(period, tuning.sensor_filter_s)
        self._a_mult = self._whitening(model, tuning.row3_filter_s) if tuning.whitening \
            else np.full(4, _alpha(period, tuning.multiplicative_filter_s))
        self._forget = math.exp(-period / tuning.multiplicative_window_s)
        self._forget_damping = math.exp(-period / tuning.damping_window_s)
        self._forget_fast = math.exp(-period / tuning.change_window_s)
        self._a_misfit = _alpha(period, tuning.change_detect_s)
        self._misfit_limit = tuning.change_threshold
        self._a_white = self._whitening(model, tuning.row3_filter_s) if tuning.whitening else np.ones(4)
        self._a_resid = _alpha(period, tuning.residual_filter_s)
        self._a_leak = _alpha(period, tuning.delta_leak_s)
        # rows of (*) used by the least squares: those without f' of a fault in H
        # ridge prior, in the units of the weighted normal equations (weights ~ 1/sigma_row^2)
        self._prior_sigma = (tuning.prior_sigma_cornering_n_per_rad, tuning.prior_sigma_damping_n_m_s_per_rad)
        self._prior = 1.0 / np.square(self._prior_sigma)
        self._c_rows = [0] if self.has_gamma else [0, 1]
        self.reset()

    @staticmethod
    def _whitening(model: DiscreteSbwModel, row3_filter_s: float) -> np.ndarray:
        """Per-row filter coefficients ``alpha_i = 1 - Phi_ii``.

        The injection of row i carries the sensor noise as ``n[k+1] - Phi_ii n[k]``; the
        first-order filter with pole ``Phi_ii`` whitens it again, which turns the equation
        error into the output (simulation) error -- the efficient regression for white sensor
        noise.  Row 3 has ``Phi_33 = 1`` (a pure integrator): it gets a leak of ``row3_filter_s``.
        """
        alpha = 1.0 - np.diag(model.phi).copy()
        alpha[2] = _alpha(model.period_s, row3_filter_s)
        return np.clip(alpha, 1e-6, 1.0)

    def reset(self) -> None:
        """Forget everything (start of a run, or a restart after an input outage)."""
        self.f_gamma = 0.0
        self.f_delta = 0.0
        self.f_gamma_lpf = 0.0
        self.f_delta_lpf = 0.0
        self.theta = np.zeros(2)
        self._target_lpf = np.zeros(4)
        self._regressor_lpf = np.zeros((4, 2))
        self._info = np.zeros((2, 2))
        self._moment = np.zeros(2)
        self.excitation = np.zeros(2)
        self._damping_misfit = 1.0
        self._cornering_misfit = 1.0
        self.residual = np.zeros(4)
        self._residual_white = np.zeros(4)
        self._regressor_resid = np.zeros((4, 2))

    def restart_least_squares(self) -> None:
        """Restart the fits at a detected onset: the one-step injection has no memory, so
        filters restarted together keep ``target = theta x`` exact from the first period of
        the new regime, where filters that remember the old regime lag for seconds."""
        self._info[:] = 0.0
        self._moment[:] = 0.0
        self._target_lpf[:] = 0.0
        self._regressor_lpf[:] = 0.0

    def step(self, r: np.ndarray, z: np.ndarray, weights: np.ndarray, u: np.ndarray | None = None) -> None:
        """Advance by one period with injection ``r[k]`` and observer state ``z[k]``.

        ``weights`` are the inverse noise variances of the filtered rows.
        """
        phi = self._phi
        g_old, h_old = self.f_gamma, self.f_delta
        # corrected state x_hat = z - M_s f_hat and regressors Q1, Q2
        x_hat = np.array([z[0], z[1] - g_old, z[2] - h_old, z[3]])
        # columns: effect of a unit dC_af, dR_s over the period, dPhi x + dGamma u (exact to
        # first order; ~ Gamma_m diag(Q1, Q2) when the state is constant over the period)
        if u is None:
            u = np.zeros(2)
        mult = (self._phi_sens @ x_hat + self._gamma_sens @ u).T * self._mask()
        mult_effect = mult @ self.theta
        # sensor faults: dynamic inversion of rows 2 and 3 of (*)
        if self.has_gamma:
            g_new = phi[1, 1] * g_old + phi[1, 2] * h_old + r[1] - mult_effect[1]
        else:
            g_new = 0.0
        if self.has_delta:
            h_new = phi[2, 2] * h_old + phi[2, 1] * g_old + r[2] - mult_effect[2]
            # row 3 integrates: pull f_delta to the static evidence of row 2, where a remaining
            # error dh shows as whitened residual -Phi_23 dh.  Not when f_gamma owns row 2:
            # row 1 is then the pair's main check, and a leak would let it explain anything.
            if not self.has_gamma:
                h_new += self._a_leak * self._residual_white[1] / -phi[1, 2]
        else:
            h_new = 0.0
        # predicted sensor part of (*): M_s f[k+1] - Phi M_s f[k]
        sensor = -phi[:, 1] * g_old - phi[:, 2] * h_old
        sensor[1] += g_new
        sensor[2] += h_new
        # multiplicative faults: filtered equation-error least squares on the free rows
        target = r - sensor
        self._target_lpf += self._a_mult * (target - self._target_lpf)
        self._regressor_lpf += self._a_mult[:, None] * (mult - self._regressor_lpf)
        if self.multiplicative:
            self._least_squares(weights)
        # consistency residual of H: the whitened injection error with the current theta
        predicted = sensor + mult @ self.theta
        self._residual_white += self._a_white * ((r - predicted) - self._residual_white)
        self.residual += self._a_resid * (self._residual_white - self.residual)
        self._regressor_resid += self._a_resid * (self._regressor_lpf - self._regressor_resid)
        self.f_gamma, self.f_delta = g_new, h_new
        self.f_gamma_lpf += self._a_sensor * (g_new - self.f_gamma_lpf)
        self.f_delta_lpf += self._a_sensor * (h_new - self.f_delta_lpf)

    def _least_squares(self, weights: np.ndarray) -> None:
        """Block-triangular weighted least squares with exponential forgetting.

        dC_af is estimated on the yaw and sideslip rows (1, 2), where it is strongest and the
        friction uncertainty is absent; dR_s on the steering-rate row 4 after removing the
        dC_af part.  Row 2 is left out when f_gamma is in H (its f' row carries f_gamma).
        """
        phi_lpf, target = self._regressor_lpf, self._target_lpf
        forget = self._forget
        if 0 in self.multiplicative:
            rows = self._c_rows
            w = weights[rows]
            x = phi_lpf[rows, 0]
            # change detection as for dR_s below: a persistent misfit means dC_af has moved
            error = float(w @ (target[rows] - x * self.theta[0]) ** 2) / len(rows)
            self._cornering_misfit += self._a_misfit * (error - self._cornering_misfit)
            if self._cornering_misfit > self._misfit_limit:
                forget = self._forget_fast
            self._info[0, 0] = forget * self._info[0, 0] + float(w @ (x * x))
            self._moment[0] = forget * self._moment[0] + float(w @ (x * target[rows]))
            self.theta[0] = self._moment[0] / (self._info[0, 0] + self._prior[0])
            self.excitation[0] = self._info[0, 0]
        if 1 in self.multiplicative:
            x = phi_lpf[3, 1]
            y = target[3] - phi_lpf[3, 0] * self.theta[0]
            w4 = weights[3]
            # change detection: a residual persistently beyond the noise means dR_s has moved
            # (the piecewise-constant faults of Fig. 11): forget fast until the fit is back
            error = (y - x * self.theta[1]) * math.sqrt(w4)
            self._damping_misfit += self._a_misfit * (error * error - self._damping_misfit)
            forget = self._forget_fast if self._damping_misfit > self._misfit_limit else self._forget_damping
            self._info[1, 1] = forget * self._info[1, 1] + w4 * x * x
            self._moment[1] = forget * self._moment[1] + w4 * x * y
            self.theta[1] = self._moment[1] / (self._info[1, 1] + self._prior[1])
            self.excitation[1] = self._info[1, 1]

    def _mask(self) -> np.ndarray:
        mask = np.zeros(2)
        mask[self.multiplicative] = 1.0
        return mask

    def parameter_variance_floor(self) -> np.ndarray:
        """Per row, the residual variance that the uncertainty of theta adds to the noise floor:
        ``sum_p x_res[i, p]^2 var(theta_p)`` with ``var(theta_p) = 1 / (info_pp + prior_p)``
        (weights are inverse noise variances).  A hypothesis with estimated parameters is scored
        against noise *plus* this, the complexity penalty of the likelihood-ratio test."""
        if not self.multiplicative:
            return np.zeros(4)
        variance = 1.0 / (np.diag(self._info) + self._prior)
        variance = variance * self._mask()
        return (self._regressor_resid ** 2) @ variance

    @property
    def target_filtered(self) -> np.ndarray:
        """The whitened (filtered) injection target of the least squares, per row."""
        return self._target_lpf

    def magnitudes(self) -> dict[str, float]:
        """Reconstructed magnitudes of the faults in H, SI units."""
        values = {GAMMA: self.f_gamma_lpf, DELTA: self.f_delta_lpf,
                  CORNERING: float(self.theta[0]), DAMPING: float(self.theta[1])}
        return {name: values[name] for name in self.faults}
