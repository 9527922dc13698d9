"""Excitation: the front-wheel actuator torque command τ_s(t) of a scenario.

The ``[excitation]`` table of a scenario (see :mod:`plant.scenario`) has ``kind`` and::

    kind = "sines"   amplitudes [N m], frequencies [Hz] ≥ 0, phases [rad] (optional, default 0),
                     lists of equal length
                     τ_s = Σ_i A_i sin(2π f_i t + φ_i)
    kind = "steps"   times [s] (≥ 0, strictly increasing), values [N m], equal length
                     τ_s = values[k] for times[k] ≤ t < times[k+1]; 0 before times[0]
    kind = "chirp"   amplitude [N m], f0 [Hz] ≥ 0, f1 [Hz] ≥ 0, sweep_duration [s] > 0
                     τ_s = A sin φ(t),  φ = 2π (f0 t + (f1 − f0) t² / (2 T))   for t ≤ T
                     then φ continues at f1 (continuous phase)

The paper's reference (Fig. 5, model.md): τ_s = 1.6 sin(2π 0.5 t) + 0.8 sin(2π 0.17 t + 1) N m.
"""

from __future__ import annotations

import bisect
import dataclasses
import math

EXCITATION_KINDS = ("sines", "steps", "chirp")
# Keys of an [excitation] table besides "kind": (required, optional) per kind.
KIND_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "sines": (("amplitudes", "frequencies"), ("phases",)),
    "steps": (("times", "values"), ()),
    "chirp": (("amplitude", "f0", "f1", "sweep_duration"), ()),
}
TWO_PI = 2.0 * math.pi


@dataclasses.dataclass(frozen=True, slots=True)
class ExcitationSpec:
    """The actuator torque command of a scenario (see the module docstring for the kinds)."""

    kind: str
    amplitudes_n_m: tuple[float, ...] = ()
    frequencies_hz: tuple[float, ...] = ()
    phases_rad: tuple[float, ...] = ()
    times_s: tuple[float, ...] = ()
    values_n_m: tuple[float, ...] = ()
    amplitude_n_m: float = 0.0
    start_frequency_hz: float = 0.0
    end_frequency_hz: float = 0.0
    sweep_duration_s: float = 0.0

    def torque_n_m(self, t: float) -> float:
        """τ_s(t) [N m] at time ``t`` [s]."""
        if self.kind == "sines":
            phases = self.phases_rad or (0.0,) * len(self.amplitudes_n_m)
            return math.fsum(a * math.sin(TWO_PI * f * t + p) for a, f, p
                             in zip(self.amplitudes_n_m, self.frequencies_hz, phases))
        if self.kind == "steps":
            index = bisect.bisect_right(self.times_s, t) - 1
            return self.values_n_m[index] if index >= 0 else 0.0
        if self.kind == "chirp":
            f0, f1, sweep = self.start_frequency_hz, self.end_frequency_hz, self.sweep_duration_s
            if t <= sweep:
                phase = TWO_PI * (f0 * t + 0.5 * (f1 - f0) * t * t / sweep)
            else:
                phase = TWO_PI * (0.5 * (f0 + f1) * sweep + f1 * (t - sweep))
            return self.amplitude_n_m * math.sin(phase)
        raise ValueError(f"unknown excitation kind {self.kind!r}")


REFERENCE_EXCITATION = ExcitationSpec(kind="sines", amplitudes_n_m=(1.6, 0.8),
                                      frequencies_hz=(0.5, 0.17), phases_rad=(0.0, 1.0))
