"""The fault-free noise floor of every hypothesis' residual, computed exactly from impulse responses.

Observer, equivalent injection and reconstruction filters are linear in the sensor noise (inside
the boundary layer, and to first order for the least-squares products), so the steady-state
variance of residual row i under white sensor noise of 1-sigma ``sigma_j`` is

    var_i = sum_j sigma_j^2 sum_k h_ij[k]^2

with ``h_ij`` the response of row i to a unit impulse on sensor j.  The responses are run until
their energy has converged; no random numbers are drawn, so the floor is exact and repeatable.
"""

from __future__ import annotations

import numpy as np

from ecu.fdi.observer import ObserverDesign, ObserverOutput, SlidingModeObserver
from ecu.fdi.reconstruct import HypothesisEstimator, ReconstructionTuning

#: Impulse amplitude: small, so that the (second-order) least-squares products stay negligible.
_IMPULSE = 1e-6


def residual_noise_floor(design: ObserverDesign, hypotheses: list[tuple[str, ...]],
                         reconstruction: ReconstructionTuning, noise_sigma: tuple[float, ...],
                         settle_s: float = 8.0) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(row_sigma, weights)``.

    ``row_sigma[h, i]`` is the 1-sigma floor of residual row i of hypothesis h;
    ``weights[i]`` the inverse variance of the whitened target row i (least-squares weights).
    """
    sigma = np.maximum(np.asarray(noise_sigma, dtype=float), 1e-7)
    model = design.model
    steps = int(np.ceil(settle_s / model.period_s))
    energy = np.zeros((len(hypotheses), 4))
    target_energy = np.zeros(4)
    unit_weights = np.ones(4)
    for channel in range(4):
        observer = SlidingModeObserver(design)
        probes = [HypothesisEstimator(h, model, reconstruction) for h in hypotheses]
        z = np.zeros(4)
        u = np.zeros(2)
        # the period before the impulse: at rest, so that r[-1] = y[0] - ... is seen too
        previous = (ObserverOutput(np.zeros(4), np.zeros(4), True), np.zeros(4))
        for k in range(steps):
            y = np.zeros(4)
            if k == 0:
                y[channel] = _IMPULSE
            z_next, out = observer.step(z, u, y)
            r = observer.equivalent_injection(previous[0], out.output_error)
            for probe in probes:
                probe.step(r, previous[1], unit_weights)
            scale = (sigma[channel] / _IMPULSE) ** 2
            for index, probe in enumerate(probes):
                energy[index] += scale * probe.residual ** 2
            target_energy += scale * probes[0].target_filtered ** 2
            previous = (out, z)
            z = z_next
    row_sigma = np.sqrt(energy)
    weights = 1.0 / np.maximum(target_energy, 1e-300)
    return row_sigma, weights
