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
    kind = "random"  rms [N m] > 0, bandwidth [Hz] in (0, 10], seed (optional int ≥ 0)
                     band-limited random torque, a seeded random-phase multisine:
                     τ_s = Σ_{i<N} A sin(2π f_i t + φ_i),   N = 64,  A = rms √(2/N)
                     f_i uniform in (i B/N, (i+1) B/N]  (one per slot of (0, B]),
                     φ_i uniform in [0, 2π)
                     The mean square over a long window is rms² (≈ within 3 % over 120 s at
                     B = 1.5 Hz); nothing above B.  Drawn from
                     ``numpy.random.default_rng([seed, RANDOM_EXCITATION_STREAM])``; without
                     ``seed`` the run's seed is used (see :meth:`ExcitationSpec.torque_function`),
                     so every run seed is another realisation.

The paper's reference (Fig. 5, model.md): τ_s = 1.6 sin(2π 0.5 t) + 0.8 sin(2π 0.17 t + 1) N m.
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
from collections.abc import Callable

import numpy as np

from sbwbus.schema import Table

EXCITATION_KINDS = ("sines", "steps", "chirp", "random")
# Keys of an [excitation] table besides "kind": (required, optional) per kind.
KIND_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "sines": (("amplitudes", "frequencies"), ("phases",)),
    "steps": (("times", "values"), ()),
    "chirp": (("amplitude", "f0", "f1", "sweep_duration"), ()),
    "random": (("rms", "bandwidth"), ("seed",)),
}
TWO_PI = 2.0 * math.pi
RANDOM_COMPONENTS = 64
MAX_RANDOM_BANDWIDTH_HZ = 10.0
# Tag mixed into the seed so the excitation never shares the noise or random-fault streams.
RANDOM_EXCITATION_STREAM = 0xE7C1


@functools.lru_cache(maxsize=64)
def random_multisine(rms_n_m: float, bandwidth_hz: float, seed: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(amplitudes [N m], angular frequencies [rad/s], phases [rad]) of a ``random`` excitation.

    Deterministic for the arguments (read-only arrays, cached).  See the module docstring.
    """
    rng = np.random.default_rng([seed, RANDOM_EXCITATION_STREAM])
    n = RANDOM_COMPONENTS
    slots = np.arange(n) + (1.0 - rng.random(n))           # in (i, i + 1]
    frequencies = bandwidth_hz * slots / n
    phases = rng.uniform(0.0, TWO_PI, n)
    amplitudes = np.full(n, rms_n_m * math.sqrt(2.0 / n))
    arrays = (amplitudes, TWO_PI * frequencies, phases)
    for array in arrays:
        array.setflags(write=False)
    return arrays


class RandomTorque:
    """τ_s(t) of a ``random`` excitation for one seed, at any time ``t`` (a callable)."""

    __slots__ = ("_amplitudes", "_omega", "_phases")

    def __init__(self, rms_n_m: float, bandwidth_hz: float, seed: int) -> None:
        self._amplitudes, self._omega, self._phases = random_multisine(
            float(rms_n_m), float(bandwidth_hz), int(seed))

    @property
    def frequencies_hz(self) -> np.ndarray:
        return self._omega / TWO_PI

    @property
    def components(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_i [N m], ω_i [rad/s], φ_i [rad]), read-only: τ_s = Σ_i A_i sin(ω_i t + φ_i)."""
        return self._amplitudes, self._omega, self._phases

    def __call__(self, t: float) -> float:
        return float(np.dot(self._amplitudes, np.sin(self._omega * t + self._phases)))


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
    rms_n_m: float = 0.0
    bandwidth_hz: float = 0.0
    seed: int | None = None

    def torque_function(self, run_seed: int = 0) -> Callable[[float], float]:
        """τ_s as a function of t [s] for a run seeded ``run_seed``.

        Only a ``random`` excitation without its own ``seed`` depends on ``run_seed``; every
        other one returns :meth:`torque_n_m`.
        """
        if self.kind == "random":
            return RandomTorque(self.rms_n_m, self.bandwidth_hz,
                                run_seed if self.seed is None else self.seed)
        return self.torque_n_m

    def torque_n_m(self, t: float) -> float:
        """τ_s(t) [N m] at time ``t`` [s] (``random``: with its ``seed``, or 0 if it has none)."""
        if self.kind == "random":
            return self.torque_function(0)(t)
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


def parse_excitation(table: dict, source: str) -> ExcitationSpec:
    """Validate the ``[excitation]`` table of a scenario read from ``source``."""
    every_key = tuple(dict.fromkeys(k for req, opt in KIND_KEYS.values() for k in req + opt))
    kind = Table(table, "excitation.", source, ("kind",) + every_key)
    kind_name = kind.text("kind", choices=EXCITATION_KINDS)
    required, optional = KIND_KEYS[kind_name]
    t = Table(table, "excitation.", source, ("kind",) + required + optional)
    if kind_name == "chirp":
        return ExcitationSpec(kind="chirp", amplitude_n_m=t.number("amplitude"),
                              start_frequency_hz=t.number("f0", minimum=0.0),
                              end_frequency_hz=t.number("f1", minimum=0.0),
                              sweep_duration_s=t.number("sweep_duration", minimum=0.0,
                                                        strict=True))
    if kind_name == "random":
        bandwidth = t.number("bandwidth", minimum=0.0, strict=True)
        if bandwidth > MAX_RANDOM_BANDWIDTH_HZ:
            raise t.fail("bandwidth", f"must be <= {MAX_RANDOM_BANDWIDTH_HZ:g} Hz")
        return ExcitationSpec(kind="random", rms_n_m=t.number("rms", minimum=0.0, strict=True),
                              bandwidth_hz=bandwidth, seed=t.integer("seed"))
    if kind_name == "steps":
        times, values = t.numbers("times", minimum=0.0), t.numbers("values")
        if len(values) != len(times):
            raise t.fail("values", f"must have as many entries as excitation.times ({len(times)})")
        if any(b <= a for a, b in zip(times, times[1:])):
            raise t.fail("times", "must be strictly increasing")
        return ExcitationSpec(kind="steps", times_s=times, values_n_m=values)
    amplitudes, frequencies = t.numbers("amplitudes"), t.numbers("frequencies", minimum=0.0)
    phases = t.numbers("phases") if "phases" in table else (0.0,) * len(amplitudes)
    for key, values in (("frequencies", frequencies), ("phases", phases)):
        if len(values) != len(amplitudes):
            raise t.fail(key, f"must have as many entries as excitation.amplitudes "
                              f"({len(amplitudes)})")
    return ExcitationSpec(kind="sines", amplitudes_n_m=amplitudes, frequencies_hz=frequencies,
                          phases_rad=phases)


REFERENCE_EXCITATION = ExcitationSpec(kind="sines", amplitudes_n_m=(1.6, 0.8),
                                      frequencies_hz=(0.5, 0.17), phases_rad=(0.0, 1.0))
