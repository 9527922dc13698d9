"""Sensors of the SbW vehicle: what the ECU is told about the true state.

Per channel i (sideslip from GPS/INS, yaw rate from the yaw-rate sensor, steering angle and
steering rate from the front-wheel encoder)::

    y_i = q_i round((x_i + σ_i n_i + f_i) / q_i)        n_i ~ N(0, 1), white, seeded

with q_i the quantisation step of :class:`~plant.params.PlantParameters`, σ_i the 1-sigma
noise of :class:`SensorNoise` (0 = noise-free) and f_i the additive sensor fault of eq. (5),
y = C x + M_s f_s with M_s = [e2, e3]: the yaw-rate sensor fault on γ, the steering-angle sensor
fault on δ.  The steering rate is the encoder's and carries no injected fault.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from plant.params import PlantParameters

NOISE_BLOCK_ROWS = 1024


@dataclasses.dataclass(frozen=True, slots=True)
class SensorNoise:
    """1-sigma white noise per sensor channel, SI; zero means noise-free."""

    sideslip_rad: float = 0.0
    yaw_rate_rad_per_s: float = 0.0
    steering_angle_rad: float = 0.0
    steering_rate_rad_per_s: float = 0.0


# Reference noise of model.md: 0.1°, 0.3°/s, 0.02°, 0.3°/s.
REFERENCE_NOISE = SensorNoise(sideslip_rad=1.75e-3, yaw_rate_rad_per_s=5.2e-3,
                              steering_angle_rad=3.5e-4, steering_rate_rad_per_s=5.2e-3)


def quantise(value: float, step: float) -> float:
    """Round ``value`` to the nearest multiple of ``step`` (halves away from −∞)."""
    return math.floor(value / step + 0.5) * step


class SensorModel:
    """Noisy, quantised, possibly faulty readings of the true state.

    Parameters
    ----------
    noise : SensorNoise
        Per-channel 1-sigma white noise.
    params : PlantParameters
        Provides the quantisation steps.
    seed : int
        Seed of the one ``numpy.random.default_rng(seed)`` that draws all noise.  Four standard
        normals are consumed per reading (in channel order, also for noise-free channels), so
        the readings depend only on the seed and the sequence of calls.
    """

    def __init__(self, noise: SensorNoise, params: PlantParameters, seed: int) -> None:
        self.noise = noise
        self.seed = seed
        self._sigma = (noise.sideslip_rad, noise.yaw_rate_rad_per_s,
                       noise.steering_angle_rad, noise.steering_rate_rad_per_s)
        self._step = (params.sideslip_quantisation_rad, params.yaw_rate_quantisation_rad_per_s,
                      params.steering_angle_quantisation_rad,
                      params.steering_rate_quantisation_rad_per_s)
        self.reset()

    def reset(self) -> None:
        """Restart the noise stream from the seed."""
        self._rng = np.random.default_rng(self.seed)
        self._block: list[list[float]] = []
        self._row = 0

    def _normals(self) -> list[float]:
        if self._row >= len(self._block):
            self._block = self._rng.standard_normal((NOISE_BLOCK_ROWS, 4)).tolist()
            self._row = 0
        row = self._block[self._row]
        self._row += 1
        return row

    def measure(self, x: Sequence[float], yaw_rate_fault_rad_per_s: float = 0.0,
                steering_angle_fault_rad: float = 0.0) -> tuple[float, float, float, float]:
        """Readings (β, γ, δ, δ̇) of the true state ``x`` with noise, faults and quantisation."""
        n = self._normals()
        s, q = self._sigma, self._step
        return (
            quantise(x[0] + s[0] * n[0], q[0]),                             # y1 = β + noise
            quantise(x[1] + s[1] * n[1] + yaw_rate_fault_rad_per_s, q[1]),  # y2 = γ + f_γ
            quantise(x[2] + s[2] * n[2] + steering_angle_fault_rad, q[2]),  # y3 = δ + f_δ
            quantise(x[3] + s[3] * n[3], q[3]),                             # y4 = δ̇ (encoder)
        )
