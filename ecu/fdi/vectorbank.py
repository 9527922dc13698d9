"""All hypothesis estimators of the bank advanced at once, as arrays over the hypotheses.

Exactly the equations of :class:`ecu.fdi.reconstruct.HypothesisEstimator` (the readable reference,
kept for tests and the noise floor), laid out as ``(H, ...)`` arrays so one period costs a few
dozen numpy operations instead of a Python loop over the hypotheses.  The two must agree to
rounding (``tests/test_ecu_vectorbank.py``).
"""

from __future__ import annotations

import math

import numpy as np

from ecu.fdi.model import DiscreteSbwModel
from ecu.fdi.reconstruct import CORNERING, DAMPING, DELTA, GAMMA, HypothesisEstimator, ReconstructionTuning


class VectorisedReconstruction:
    """State and step of every hypothesis' reconstruction, vectorised over the hypotheses."""

    def __init__(self, hypotheses: list[tuple[str, ...]], model: DiscreteSbwModel,
                 tuning: ReconstructionTuning) -> None:
        reference = HypothesisEstimator((), model, tuning)     # the per-row coefficients
        self.hypotheses = hypotheses
        n = len(hypotheses)
        self._gamma_on = np.array([GAMMA in h for h in hypotheses], dtype=float)
        self._delta_on = np.array([DELTA in h for h in hypotheses], dtype=float)
        self.mask = np.array([[CORNERING in h, DAMPING in h] for h in hypotheses], dtype=float)
        phi = model.phi
        self._phi = phi
        # phi_sens (2, 4, 4) -> (8, 4) so that x_hat @ P.T gives (H, 2, 4) in one product
        self._sens_x = model.phi_sensitivity.reshape(8, 4).T.copy()
        self._gamma_sens = model.gamma_sensitivity
        self._a_sensor = reference._a_sensor
        self._a_mult = reference._a_mult
        self._a_resid = reference._a_resid
        self._forget = reference._forget
        self._forget_damping = reference._forget_damping
        self._forget_fast = reference._forget_fast
        self._a_misfit = reference._a_misfit
        self._misfit_limit = reference._misfit_limit
        self._prior = reference._prior
        # dC_af rows: 1 and 2, or only 1 when f_gamma owns row 2
        self._c_rows = np.zeros((n, 4))
        self._c_rows[:, 0] = 1.0
        self._c_rows[:, 1] = 1.0 - self._gamma_on
        # f_delta leak: from row 2, or row 1 when f_gamma owns row 2
        self._leak_row = np.where(self._gamma_on > 0, 0, 1)
        # no leak when f_gamma owns row 2: row 1 is then the pair's main check, and a leak
        # would let (f_gamma, f_delta) explain anything there
        self._leak_gain = (1.0 - self._gamma_on) * reference._a_leak / -phi[self._leak_row, 2]
        self._rows = np.arange(n)
        self.reset()

    def reset(self) -> None:
        n = len(self.hypotheses)
        self.f_gamma = np.zeros(n)
        self.f_delta = np.zeros(n)
        self.f_gamma_lpf = np.zeros(n)
        self.f_delta_lpf = np.zeros(n)
        self.theta = np.zeros((n, 2))
        self.target_lpf = np.zeros((n, 4))
        self.regressor_lpf = np.zeros((n, 4, 2))
        self.info = np.zeros((n, 2))
        self.moment = np.zeros((n, 2))
        self.misfit = np.ones(n)
        self.misfit_c = np.ones(n)
        self.residual = np.zeros((n, 4))
        self.residual_white = np.zeros((n, 4))
        self.regressor_resid = np.zeros((n, 4, 2))

    def restart_least_squares(self) -> None:
        """Restart the fits at a detected onset: the one-step injection has no memory, so
        filters restarted together keep ``target = theta x`` exact from the first period of
        the new regime, where filters that remember the old regime lag for seconds."""
        self.info[:] = 0.0
        self.moment[:] = 0.0
        self.target_lpf[:] = 0.0
        self.regressor_lpf[:] = 0.0
        # the explanations are compared on the new regime only (the fault-free hypothesis,
        # index 0, keeps its memory: it carries the detection)
        self.residual_white[1:] = 0.0
        self.residual[1:] = 0.0

    @property
    def excitation(self) -> np.ndarray:
        return self.info * self.mask

    def step(self, r: np.ndarray, x: np.ndarray, weights: np.ndarray, u: np.ndarray) -> None:
        """One period for every hypothesis (see HypothesisEstimator.step for the equations)."""
        phi = self._phi
        g_old, h_old = self.f_gamma, self.f_delta
        n = g_old.shape[0]
        x_hat = np.empty((n, 4))
        x_hat[:] = x
        x_hat[:, 1] -= g_old
        x_hat[:, 2] -= h_old
        # mult[h, i, j] = (dPhi_j x_hat_h + dGamma_j u)_i, columns outside H zeroed
        mult = (x_hat @ self._sens_x).reshape(n, 2, 4) + (self._gamma_sens @ u)
        mult = mult.transpose(0, 2, 1) * self.mask[:, None, :]
        effect = (mult * self.theta[:, None, :]).sum(axis=2)
        # sensor faults: dynamic inversion of rows 2 and 3
        g_new = self._gamma_on * (phi[1, 1] * g_old + phi[1, 2] * h_old + r[1] - effect[:, 1])
        leak = self._leak_gain * self.residual_white[self._rows, self._leak_row]
        h_new = self._delta_on * (phi[2, 2] * h_old + phi[2, 1] * g_old + r[2] - effect[:, 2] + leak)
        sensor = np.outer(-g_old, phi[:, 1]) - np.outer(h_old, phi[:, 2])
        sensor[:, 1] += g_new
        sensor[:, 2] += h_new
        # whitened target and regressors
        self.target_lpf += self._a_mult * ((r - sensor) - self.target_lpf)
        self.regressor_lpf += self._a_mult[:, None] * (mult - self.regressor_lpf)
        target, reg = self.target_lpf, self.regressor_lpf
        # dC_af: weighted LS on its rows
        wc = weights * self._c_rows
        xc = reg[:, :, 0]
        error_c = (wc * (target - xc * self.theta[:, 0:1]) ** 2).sum(axis=1) / self._c_rows.sum(axis=1)
        self.misfit_c += self._a_misfit * (error_c - self.misfit_c)
        forget_c = np.where(self.misfit_c > self._misfit_limit, self._forget_fast, self._forget)
        self.info[:, 0] = forget_c * self.info[:, 0] + (wc * xc * xc).sum(axis=1)
        self.moment[:, 0] = forget_c * self.moment[:, 0] + (wc * xc * target).sum(axis=1)
        self.theta[:, 0] = self.mask[:, 0] * self.moment[:, 0] / (self.info[:, 0] + self._prior[0])
        # dR_s: row 4 after the dC_af part, change-adaptive forgetting
        w4 = weights[3]
        xr = reg[:, 3, 1]
        yr = target[:, 3] - reg[:, 3, 0] * self.theta[:, 0]
        error = (yr - xr * self.theta[:, 1]) * math.sqrt(w4)
        self.misfit += self._a_misfit * (error * error - self.misfit)
        forget = np.where(self.misfit > self._misfit_limit, self._forget_fast, self._forget_damping)
        self.info[:, 1] = forget * self.info[:, 1] + w4 * xr * xr
        self.moment[:, 1] = forget * self.moment[:, 1] + w4 * xr * yr
        self.theta[:, 1] = self.mask[:, 1] * self.moment[:, 1] / (self.info[:, 1] + self._prior[1])
        # consistency residual in the whitened domain, current theta
        predicted = sensor + (mult * self.theta[:, None, :]).sum(axis=2)
        self.residual_white += self._a_mult * ((r - predicted) - self.residual_white)
        self.residual += self._a_resid * (self.residual_white - self.residual)
        self.regressor_resid += self._a_resid * (reg - self.regressor_resid)
        self.f_gamma, self.f_delta = g_new, h_new
        self.f_gamma_lpf += self._a_sensor * (g_new - self.f_gamma_lpf)
        self.f_delta_lpf += self._a_sensor * (h_new - self.f_delta_lpf)

    def parameter_variance_floor(self) -> np.ndarray:
        """(H, 4): residual variance added by the uncertainty of theta (see the reference)."""
        variance = self.mask / (self.info + self._prior)
        return ((self.regressor_resid ** 2) * variance[:, None, :]).sum(axis=2)

    def magnitudes(self, index: int) -> dict[str, float]:
        """Reconstructed magnitudes of hypothesis ``index``, SI units."""
        values = {GAMMA: float(self.f_gamma_lpf[index]), DELTA: float(self.f_delta_lpf[index]),
                  CORNERING: float(self.theta[index, 0]), DAMPING: float(self.theta[index, 1])}
        return {name: values[name] for name in self.hypotheses[index]}
