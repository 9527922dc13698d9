"""Compiled per-period kernels of the FDI core (numba ``njit(cache=True)``, typed arrays only).

One call per period does the numerical work of the filter bank (:mod:`ecu.fdi.bank` gives the
model and the numpy implementation, kept as the test oracle) and of the sliding mode observer
(:mod:`ecu.fdi.observer`).

Layout: *structure of arrays*, the filter index last -- ``mean (13, F)``, ``cov (13, 13, F)``,
``gain_mask (13, F)``, ``innovation (4, F)``, ``info_gain (13, F)`` -- so that every innermost
loop runs over the filters with unit stride and LLVM vectorises it across filters (SSE2 on a
``generic`` CPU, AVX2/AVX-512 where present; no intrinsics, the layout alone).  Every filter is
stepped on all 13 states: a state without variance (a sensor fault absent from the filter's
hypothesis) has exactly zero rows and columns, which every product below keeps exactly zero.

The structure of the 13-state filters is used instead of dense 13 x 13 products:

* the Jacobian ``F`` of one period is the identity except the vehicle rows ``0..3``
  (``J = [A, S]`` on the state and the parameters) and ``f+ = f + T f'`` (rows 9, 10);
* ``P`` is symmetric: the time update writes the upper triangle ``r <= c`` only, the measurement
  update reads and writes it, and the lower triangle is mirrored once at the end;
* the measurement map ``H`` selects ``x`` and adds ``f`` to ``y_gamma`` and ``y_delta``, so
  ``P H^T`` is four (sums of) columns of ``P``;
* ``S = L D L^T`` (unit lower ``L``): ``ln det S = ln(d_0 d_1 d_2 d_3)``, ``S^-1 = L^-T D^-1 L^-1``;
* the Joseph update ``(I - K H) P (I - K H)^T + K R K^T`` with the consider-masked gain
  ``K = M Z``, ``Z = P H^T S^-1``, ``M = diag(m)``, is exactly
  ``P - M W - W M + M W M`` with ``W = Z (P H^T)^T = P H^T S^-1 H P`` (since ``Z S Z^T = W``):
  ``P+_rc = P-_rc + (m_r m_c - m_r - m_c) W_rc``, symmetric by construction.

First use compiles the kernels (a few seconds) and writes them to numba's on-disk cache
(``__pycache__`` next to this file, or ``NUMBA_CACHE_DIR``); later processes load them in
milliseconds.  Pure computation, no I/O of its own.
"""

from __future__ import annotations

import math

import numba
import numpy as np

N_STATE = 13
_LOG_2PI = math.log(2.0 * math.pi)
_FAST = {"reassoc", "contract"}
# rows of the per-filter scalar scratch of the measurement update
_S = 0          # S = H P- H^T + R, upper triangle row by row: 00 01 02 03 11 12 13 22 23 33
_SINV = 10      # S^-1, all 16 entries, row-major
_DET = 26       # det S
_MAHALANOBIS = 27
_SCALARS = 28


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy")
def interpolate(grid_phi, grid_gamma, grid_d_phi, grid_d_gamma, i, w, phi, gamma, d_phi, d_gamma):
    """``a = (1 - w) a[i] + w a[i+1]`` for the four model arrays (``w = 0`` on a one-speed grid)."""
    j = i + 1 if grid_phi.shape[0] > 1 else i
    v = 1.0 - w
    for a in range(4):
        for b in range(4):
            phi[a, b] = v * grid_phi[i, a, b] + w * grid_phi[j, a, b]
        for b in range(2):
            gamma[a, b] = v * grid_gamma[i, a, b] + w * grid_gamma[j, a, b]
    for p in range(5):
        for a in range(4):
            for b in range(4):
                d_phi[p, a, b] = v * grid_d_phi[i, p, a, b] + w * grid_d_phi[j, p, a, b]
            for b in range(2):
                d_gamma[p, a, b] = v * grid_d_gamma[i, p, a, b] + w * grid_d_gamma[j, p, a, b]


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _predict(mean, cov, q, hypothesis_of, n, nx, npar, ns, phi, gamma, d_phi, d_gamma, torque, friction, band,
             period, jac, g, x_new):
    """Time update of filters ``0 .. n-1``: ``s- = f(s)``, upper triangle of ``P- = F P F^T + Q``.

    ``jac (4, 9, F)``, ``g (4, 13, F)`` and ``x_new (5, F)`` are scratch (``x_new[4]`` holds the
    friction input)."""
    u1 = x_new[4]
    for f in range(n):                                       # u = [tau_s, F_c tanh(dd_hat / band)]
        u1[f] = friction * math.tanh(mean[3, f] / band)
    for a in range(nx):
        for p in range(npar):                                   # S_i = dPhi_i x_hat + dGamma_i u
            c0, c1, c2, c3 = d_phi[p, a, 0], d_phi[p, a, 1], d_phi[p, a, 2], d_phi[p, a, 3]
            g0, g1 = d_gamma[p, a, 0] * torque, d_gamma[p, a, 1]
            for f in range(n):
                jac[a, 4 + p, f] = g0 + g1 * u1[f] + c0 * mean[0, f] + c1 * mean[1, f] + c2 * mean[2, f] \
                    + c3 * mean[3, f]
        for b in range(nx):                                   # A = Phi + sum_i p_i dPhi_i
            p0, e0, e1, e2, e3, e4 = phi[a, b], d_phi[0, a, b], d_phi[1, a, b], d_phi[2, a, b], d_phi[3, a, b], \
                d_phi[4, a, b]
            for f in range(n):
                jac[a, b, f] = p0 + e0 * mean[4, f] + e1 * mean[5, f] + e2 * mean[6, f] + e3 * mean[7, f] \
                    + e4 * mean[8, f]
    for a in range(nx):                                       # x- = Phi x + Gamma u + sum_i p_i S_i
        p0, p1, p2, p3 = phi[a, 0], phi[a, 1], phi[a, 2], phi[a, 3]
        g0, g1 = gamma[a, 0] * torque, gamma[a, 1]
        for f in range(n):
            x_new[a, f] = g0 + g1 * u1[f] + p0 * mean[0, f] + p1 * mean[1, f] + p2 * mean[2, f] + p3 * mean[3, f] \
                + jac[a, 4, f] * mean[4, f] + jac[a, 5, f] * mean[5, f] + jac[a, 6, f] * mean[6, f] \
                + jac[a, 7, f] * mean[7, f] + jac[a, 8, f] * mean[8, f]
    for a in range(nx):                                       # G = J P[0:9, :]  (the vehicle rows of F P)
        for c in range(ns):
            for f in range(n):
                acc = 0.0
                for b in range(9):
                    acc += jac[a, b, f] * cov[b, c, f]
                g[a, c, f] = acc
    for a in range(nx):                                       # P-_xx = G J^T (upper triangle)
        for b in range(a, nx):
            for f in range(n):
                acc = 0.0
                for k in range(9):
                    acc += g[a, k, f] * jac[b, k, f]
                cov[a, b, f] = acc
        for k in range(nx, nx + npar):                                # P-_xp = G_p (p rows of F: identity)
            for f in range(n):
                cov[a, k, f] = g[a, k, f]
        for f in range(n):                                   # P-_xf = G F_f^T
            cov[a, 9, f] = g[a, 9, f] + period * g[a, 11, f]
            cov[a, 10, f] = g[a, 10, f] + period * g[a, 12, f]
            cov[a, 11, f] = g[a, 11, f]
            cov[a, 12, f] = g[a, 12, f]
    for r in range(nx, nx + npar):                                    # P-_pf = P_pf F_f^T  (P-_pp = P_pp)
        for f in range(n):
            cov[r, 9, f] += period * cov[r, 11, f]
            cov[r, 10, f] += period * cov[r, 12, f]
    for f in range(n):                                       # P-_ff = F_f P_ff F_f^T, f+ = f + T f'
        p9_9, p9_10, p9_11, p9_12 = cov[9, 9, f], cov[9, 10, f], cov[9, 11, f], cov[9, 12, f]
        p10_10, p10_11, p10_12 = cov[10, 10, f], cov[10, 11, f], cov[10, 12, f]
        p11_11, p11_12, p12_12 = cov[11, 11, f], cov[11, 12, f], cov[12, 12, f]
        cov[9, 9, f] = p9_9 + period * p9_11 + period * (p9_11 + period * p11_11)
        cov[9, 10, f] = p9_10 + period * p9_12 + period * (p10_11 + period * p11_12)
        cov[9, 11, f] = p9_11 + period * p11_11
        cov[9, 12, f] = p9_12 + period * p11_12
        cov[10, 10, f] = p10_10 + period * p10_12 + period * (p10_12 + period * p12_12)
        cov[10, 11, f] = p10_11 + period * p11_12
        cov[10, 12, f] = p10_12 + period * p12_12
    for k in range(ns):                                 # + Q of the filter's hypothesis
        for f in range(n):
            cov[k, k, f] += q[hypothesis_of[f], k]
    for a in range(nx):
        for f in range(n):
            mean[a, f] = x_new[a, f]
    for f in range(n):
        mean[9, f] += period * mean[11, f]                   # f- = f + T f'
        mean[10, f] += period * mean[12, f]


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy", inline="always")
def _update(mean, cov, gain_mask, n, nx, ns, y, r_diag, loglik, innovation, info_gain, pht, z, sc):
    """Measurement update of filters ``0 .. n-1`` on the upper triangle of ``P-``; writes
    ``loglik = log N(nu; 0, S)``, ``innovation = nu`` and ``info_gain``.

    ``pht``, ``z`` (13, 4, F) and ``sc`` (``_SCALARS``, F) are scratch."""
    for f in range(n):                                       # nu = y - (x- + M_s f-)
        innovation[0, f] = y[0] - mean[0, f]
        innovation[1, f] = y[1] - mean[1, f] - mean[9, f]
        innovation[2, f] = y[2] - mean[2, f] - mean[10, f]
        innovation[3, f] = y[3] - mean[3, f]
    for r in range(ns):                                 # P- H^T (P- read on its upper triangle)
        for j in range(nx):
            a, b = min(r, j), max(r, j)
            if j == 1 or j == 2:
                d, e = min(r, j + 8), max(r, j + 8)
                for f in range(n):
                    pht[r, j, f] = cov[a, b, f] + cov[d, e, f]
            else:
                for f in range(n):
                    pht[r, j, f] = cov[a, b, f]
    r0, r1, r2, r3 = r_diag[0], r_diag[1], r_diag[2], r_diag[3]
    for f in range(n):
        # S = H P- H^T + R (upper triangle)
        s00 = pht[0, 0, f] + r0
        s01 = pht[0, 1, f]
        s02 = pht[0, 2, f]
        s03 = pht[0, 3, f]
        s11 = pht[1, 1, f] + pht[9, 1, f] + r1
        s12 = pht[1, 2, f] + pht[9, 2, f]
        s13 = pht[1, 3, f] + pht[9, 3, f]
        s22 = pht[2, 2, f] + pht[10, 2, f] + r2
        s23 = pht[2, 3, f] + pht[10, 3, f]
        s33 = pht[3, 3, f] + r3
        # S = L D L^T, L unit lower triangular
        d0 = s00
        l10 = s01 / d0
        l20 = s02 / d0
        l30 = s03 / d0
        d1 = s11 - l10 * l10 * d0
        l21 = (s12 - l20 * l10 * d0) / d1
        l31 = (s13 - l30 * l10 * d0) / d1
        d2 = s22 - l20 * l20 * d0 - l21 * l21 * d1
        l32 = (s23 - l30 * l20 * d0 - l31 * l21 * d1) / d2
        d3 = s33 - l30 * l30 * d0 - l31 * l31 * d1 - l32 * l32 * d2
        # M = L^-1 (unit lower triangular)
        m10 = -l10
        m21 = -l21
        m32 = -l32
        m20 = -(l20 + l21 * m10)
        m31 = -(l31 + l32 * m21)
        m30 = -(l30 + l31 * m10 + l32 * m20)
        # S^-1 = M^T D^-1 M
        e0, e1, e2, e3 = 1.0 / d0, 1.0 / d1, 1.0 / d2, 1.0 / d3
        i33 = e3
        i23 = m32 * e3
        i22 = e2 + m32 * m32 * e3
        i13 = m31 * e3
        i12 = m21 * e2 + m31 * m32 * e3
        i11 = e1 + m21 * m21 * e2 + m31 * m31 * e3
        i03 = m30 * e3
        i02 = m20 * e2 + m30 * m32 * e3
        i01 = m10 * e1 + m20 * m21 * e2 + m30 * m31 * e3
        i00 = e0 + m10 * m10 * e1 + m20 * m20 * e2 + m30 * m30 * e3
        sc[_SINV + 0, f] = i00
        sc[_SINV + 1, f] = i01
        sc[_SINV + 2, f] = i02
        sc[_SINV + 3, f] = i03
        sc[_SINV + 4, f] = i01
        sc[_SINV + 5, f] = i11
        sc[_SINV + 6, f] = i12
        sc[_SINV + 7, f] = i13
        sc[_SINV + 8, f] = i02
        sc[_SINV + 9, f] = i12
        sc[_SINV + 10, f] = i22
        sc[_SINV + 11, f] = i23
        sc[_SINV + 12, f] = i03
        sc[_SINV + 13, f] = i13
        sc[_SINV + 14, f] = i23
        sc[_SINV + 15, f] = i33
        sc[_DET, f] = d0 * d1 * d2 * d3                      # det S = prod d_j
        v0 = innovation[0, f]                                # nu^T S^-1 nu = sum_j (M nu)_j^2 / d_j
        v1 = innovation[1, f] + m10 * v0
        v2 = innovation[2, f] + m20 * v0 + m21 * innovation[1, f]
        v3 = innovation[3, f] + m30 * v0 + m31 * innovation[1, f] + m32 * innovation[2, f]
        sc[_MAHALANOBIS, f] = v0 * v0 * e0 + v1 * v1 * e1 + v2 * v2 * e2 + v3 * v3 * e3
    for r in range(ns):                                 # Z = P- H^T S^-1, K = m Z, s+ = s- + K nu
        for j in range(nx):
            for f in range(n):
                z[r, j, f] = pht[r, 0, f] * sc[_SINV + j, f] + pht[r, 1, f] * sc[_SINV + 4 + j, f] \
                    + pht[r, 2, f] * sc[_SINV + 8 + j, f] + pht[r, 3, f] * sc[_SINV + 12 + j, f]
        for f in range(n):
            mean[r, f] += gain_mask[r, f] * (z[r, 0, f] * innovation[0, f] + z[r, 1, f] * innovation[1, f]
                                             + z[r, 2, f] * innovation[2, f] + z[r, 3, f] * innovation[3, f])
    for k in range(ns):                                 # prior variances, for the information gain
        for f in range(n):
            info_gain[k, f] = cov[k, k, f]
    # P+ = P- - M W - W M + M W M,  W = Z (P- H^T)^T  (the Joseph form with the masked gain)
    for r in range(ns):
        for c in range(r, ns):
            for f in range(n):
                w_rc = z[r, 0, f] * pht[c, 0, f] + z[r, 1, f] * pht[c, 1, f] + z[r, 2, f] * pht[c, 2, f] \
                    + z[r, 3, f] * pht[c, 3, f]
                m_r = gain_mask[r, f]
                m_c = gain_mask[c, f]
                cov[r, c, f] += (m_r * m_c - m_r - m_c) * w_rc
    for k in range(ns):                                 # information gained this period
        for f in range(n):
            after = cov[k, k, f]
            before = info_gain[k, f]
            info_gain[k, f] = 1.0 / after - 1.0 / before if before > 0.0 and after > 0.0 else 0.0
    for f in range(n):                                       # l = -1/2 (nu^T S^-1 nu + ln det S + 4 ln 2 pi)
        loglik[f] = -0.5 * (sc[_MAHALANOBIS, f] + math.log(sc[_DET, f]) + 4.0 * _LOG_2PI)


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy")
def bank_step(mean, cov, gain_mask, q, hypothesis_of, rows, grid_phi, grid_gamma, grid_d_phi, grid_d_gamma,
              i, w, torque, friction, band, period, y, r_diag, loglik, innovation, info_gain, update):
    """Predict (and, if ``update``, update with ``y``) filters ``0 .. rows-1`` of the bank in place.

    Arrays in the structure-of-arrays layout of this module (filter index last).  The model is
    interpolated at ``(i, w)`` of the speed grid (:meth:`SpeedGrid.index`); ``q[h]`` is the
    process-noise diagonal of hypothesis ``h``, ``hypothesis_of[f]`` the hypothesis of filter
    ``f``; ``loglik``, ``innovation`` and ``info_gain`` are written for the updated rows only.
    ``cov`` is read and written whole (symmetric)."""
    nf = mean.shape[1]
    phi = np.empty((4, 4))
    gamma = np.empty((4, 2))
    d_phi = np.empty((5, 4, 4))
    d_gamma = np.empty((5, 4, 2))
    interpolate(grid_phi, grid_gamma, grid_d_phi, grid_d_gamma, i, w, phi, gamma, d_phi, d_gamma)
    jac = np.empty((4, 9, nf))
    pht = np.empty((N_STATE, 4, nf))                         # G (4, 13) of the time update, then P- H^T
    z = np.empty((N_STATE, 4, nf))
    sc = np.empty((_SCALARS, nf))
    # the bounds of the loops around the filter loops come from the arrays' shapes (x: 4, p: 5,
    # s: 13), not literals: LLVM would unroll those outer loops before vectorising and compile
    # one vectorised copy of the filter loop per iteration (three times the compile time, no
    # run-time gain); the short sums inside the filter loops keep their literal bounds (unrolled)
    nx, npar, ns = y.shape[0], grid_d_phi.shape[1], mean.shape[0]
    _predict(mean, cov, q, hypothesis_of, rows, nx, npar, ns, phi, gamma, d_phi, d_gamma, torque, friction, band,
             period, jac, pht.reshape((4, N_STATE, nf)), sc)
    if update:
        _update(mean, cov, gain_mask, rows, nx, ns, y, r_diag, loglik, innovation, info_gain, pht, z, sc)
    for r in range(ns):                                 # the lower triangle := the upper
        for c in range(r + 1, ns):
            for f in range(rows):
                cov[c, r, f] = cov[r, c, f]


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy")
def seed_fresh(mean, cov, fresh, onset):
    """Fresh filter ``fresh[j]`` := the no-fault filter (column 0) plus ``diag(onset[j + 1])``."""
    for a in range(N_STATE):
        for j in range(fresh.shape[0]):
            mean[a, fresh[j]] = mean[a, 0]
        for b in range(N_STATE):
            for j in range(fresh.shape[0]):
                cov[a, b, fresh[j]] = cov[a, b, 0]
        for j in range(fresh.shape[0]):
            cov[a, a, fresh[j]] += onset[j + 1, a]


@numba.njit(cache=True, fastmath=_FAST, error_model="numpy")
def observer_step(z, y, u0, u1, matrices, delta, out):
    """One step of the discrete SMO (:meth:`SlidingModeObserver.step`) with ``u = [u0, u1]``.

    ``matrices (5, 4, 4)`` = ``[Phi, Gamma (columns 0, 1), T Psi, L, lambda rho]`` (one array: one
    argument to unbox per call instead of five); writes ``out (3, 4)`` = ``[z+, e_y, nu]``; returns
    whether ``||e_y|| < delta`` (sliding)."""
    phi, gamma, t_psi, gain_l, lambda_rho = matrices[0], matrices[1], matrices[2], matrices[3], matrices[4]
    z_next, error, injection = out[0], out[1], out[2]
    norm2 = 0.0
    for a in range(4):
        error[a] = y[a] - z[a]                               # e_y = y - C z
        norm2 += error[a] * error[a]
    norm = math.sqrt(norm2)
    for a in range(4):                                       # nu = L e_y + lambda e_y / (||e_y|| + delta)
        acc = 0.0
        for b in range(4):
            acc += gain_l[a, b] * error[b] + lambda_rho[a, b] * (error[b] / (norm + delta))
        injection[a] = acc
    for a in range(4):                                       # z+ = Phi z + Gamma u + T Psi nu
        acc = gamma[a, 0] * u0 + gamma[a, 1] * u1
        for b in range(4):
            acc += phi[a, b] * z[b] + t_psi[a, b] * injection[b]
        z_next[a] = acc
    return norm < delta
