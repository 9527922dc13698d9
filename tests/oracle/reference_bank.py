"""Test oracle of :meth:`ecu.fdi.bank.FilterBank.step`: one EKF per filter, plain loops, no batching.

Written from the equations of :mod:`ecu.fdi.bank`'s docstring, not from its code.  State of every
filter ``s = [x (4), p (5), f (2), f' (2)]``::

    predict    u      = [tau_s, F_c tanh(delta_dot_hat / band)]
               S_i    = dPhi_i x_hat + dGamma_i u                          (4,) per parameter i
               x-     = Phi x_hat + Gamma u + sum_i p_hat_i S_i
               p-     = p_hat,   f- = f_hat + T f'_hat,   f'- = f'_hat
               F      = d s- / d s  (friction input treated as known: no d u / d x term)
               P-     = F P F^T + Q_h                                       Q_h of the filter's hypothesis
    update     H      = [I_4, 0_(4x5), M_s, 0_(4x2)],  M_s = [e_2, e_3]
               nu     = y - H s-
               S      = H P- H^T + R
               K      = (P- H^T S^-1) masked row-wise by the filter's gain mask
               s+     = s- + K nu
               P+     = (I - K H) P- (I - K H)^T + K R K^T, then symmetrised
               l      = -1/2 (nu^T S^-1 nu + ln det S + 4 ln 2 pi)
               info_k = 1 / P+_kk - 1 / P-_kk   (0 unless both variances are > 0)

``Q_h``: the state noise ``sigma_x^2 T`` on ``x`` for every hypothesis; for each fault of the
hypothesis its random walk ``walk^2 T`` on its magnitude state and, for a sensor fault, the
drift walk on its rate state; nothing on the nuisance parameters.
"""

from __future__ import annotations

import math

import numpy as np

# magnitude state of each fault (relative parameter deviations for the multiplicative ones:
# p = [mass, yaw inertia, rear C, front C, damping] at 4..8; f_gamma 9, f_delta 10; rates 11, 12)
_MAGNITUDE = {"yaw_rate_sensor": 9, "steering_angle_sensor": 10, "cornering_stiffness": 7, "damping": 8}
_FAULT_ORDER = ("yaw_rate_sensor", "steering_angle_sensor", "cornering_stiffness", "damping")


def process_noise(tuning, hypothesis: tuple[str, ...], period_s: float) -> np.ndarray:
    """``Q_h`` (13, 13) of one hypothesis."""
    q = np.zeros((13, 13))
    for i in range(4):
        q[i, i] = tuning.state_noise_per_sqrt_s[i] ** 2 * period_s
    for name in hypothesis:
        k = _MAGNITUDE[name]
        q[k, k] = tuning.fault_walk_per_sqrt_s[_FAULT_ORDER.index(name)] ** 2 * period_s
        if name == "yaw_rate_sensor":
            q[11, 11] = tuning.sensor_drift_walk_per_sqrt_s[0] ** 2 * period_s
        if name == "steering_angle_sensor":
            q[12, 12] = tuning.sensor_drift_walk_per_sqrt_s[1] ** 2 * period_s
    return q


def output_map() -> np.ndarray:
    h = np.zeros((4, 13))
    for i in range(4):
        h[i, i] = 1.0
    h[1, 9] = 1.0
    h[2, 10] = 1.0
    return h


def predict_one(mean: np.ndarray, cov: np.ndarray, q: np.ndarray, torque: float, family, period_s: float,
                friction_n_m: float, band: float) -> tuple[np.ndarray, np.ndarray]:
    """Time update of one filter."""
    x, p = mean[0:4], mean[4:9]
    u = np.array([torque, friction_n_m * math.tanh(x[3] / band)])
    sens = np.zeros((4, 5))
    for i in range(5):
        sens[:, i] = family.d_phi[i] @ x + family.d_gamma[i] @ u
    phi_p = family.phi.copy()
    for i in range(5):
        phi_p = phi_p + p[i] * family.d_phi[i]
    x_pred = family.phi @ x + family.gamma @ u + sens @ p
    mean_pred = mean.copy()
    mean_pred[0:4] = x_pred
    mean_pred[9] = mean[9] + period_s * mean[11]
    mean_pred[10] = mean[10] + period_s * mean[12]
    jac = np.eye(13)
    jac[0:4, 0:4] = phi_p
    jac[0:4, 4:9] = sens
    jac[9, 11] = period_s
    jac[10, 12] = period_s
    cov_pred = jac @ cov @ jac.T + q
    return mean_pred, cov_pred


def update_one(mean: np.ndarray, cov: np.ndarray, y: np.ndarray, r: np.ndarray, gain_mask: np.ndarray):
    """Measurement update of one filter: ``(mean, cov, loglik, info_gain, innovation)``."""
    h = output_map()
    nu = y - h @ mean
    s = h @ cov @ h.T + r
    s_inv = np.linalg.inv(s)
    gain = cov @ h.T @ s_inv
    for k in range(13):
        gain[k, :] = gain[k, :] * gain_mask[k]
    mean_new = mean + gain @ nu
    a = np.eye(13) - gain @ h
    cov_new = a @ cov @ a.T + gain @ r @ gain.T
    cov_new = 0.5 * (cov_new + cov_new.T)
    info = np.zeros(13)
    for k in range(13):
        if cov[k, k] > 0.0 and cov_new[k, k] > 0.0:
            info[k] = 1.0 / cov_new[k, k] - 1.0 / cov[k, k]
    loglik = -0.5 * (float(nu @ s_inv @ nu) + math.log(np.linalg.det(s)) + 4.0 * math.log(2.0 * math.pi))
    return mean_new, cov_new, loglik, info, nu


class ReferenceBank:
    """The filters of a bank as a list, stepped one by one."""

    def __init__(self, tuning, hypotheses: list[tuple[str, ...]], period_s: float, friction_n_m: float = 0.0,
                 band: float = 1.0) -> None:
        self.tuning = tuning
        self.hypotheses = hypotheses
        self.period_s = period_s
        self.friction_n_m = friction_n_m
        self.band = band
        self.r = np.diag([s * s for s in tuning.measurement_sigma])
        self.q = [process_noise(tuning, h, period_s) for h in hypotheses]

    def predict(self, mean, cov, hypothesis_of, torque, family):
        means, covs = [], []
        for f in range(mean.shape[0]):
            m, c = predict_one(mean[f], cov[f], self.q[int(hypothesis_of[f])], torque, family, self.period_s,
                               self.friction_n_m, self.band)
            means.append(m)
            covs.append(c)
        return np.array(means), np.array(covs)

    def update(self, mean, cov, gain_mask, y):
        out = [update_one(mean[f], cov[f], y, self.r, gain_mask[f]) for f in range(mean.shape[0])]
        return (np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out]),
                np.array([o[3] for o in out]), np.array([o[4] for o in out]))

    def step(self, mean, cov, hypothesis_of, gain_mask, y, torque, family, in_use=None, previous=None):
        """One period from the given filter states: ``(mean, cov, loglik, info_gain, innovation)``.

        Only filters ``0 .. in_use-1`` are advanced (all when None); the others keep their state
        and the ``previous = (loglik, info_gain, innovation)`` of their last update."""
        n = mean.shape[0] if in_use is None else in_use
        m, c = self.predict(mean[:n], cov[:n], hypothesis_of[:n], torque, family)
        m, c, loglik, info, nu = self.update(m, c, gain_mask[:n], y)
        if n == mean.shape[0]:
            return m, c, loglik, info, nu
        old_loglik, old_info, old_nu = previous
        return (np.concatenate([m, mean[n:]]), np.concatenate([c, cov[n:]]),
                np.concatenate([loglik, old_loglik[n:]]), np.concatenate([info, old_info[n:]]),
                np.concatenate([nu, old_nu[n:]]))
