"""Fault injection: what is wrong with the vehicle, when, and in which shape.

A ``[[fault]]`` table of a scenario (see :mod:`plant.scenario`) has the keys::

    target     "cornering_stiffness" | "damping" | "yaw_rate_sensor" | "steering_angle_sensor"
    shape      "step" | "ramp" | "triangle" | "sine" | "random" | "intermittent"
    start      s, ≥ 0          end   s, > start      the fault is zero outside [start, end)
    amplitude  step, ramp, triangle, sine, intermittent
    period     s, > 0: triangle, sine, intermittent
    hold, low, high            random: hold [s] > 0, levels uniform in [low, high]

Units of ``amplitude``, ``low`` and ``high``: a *fraction of nominal* for the multiplicative
targets (ΔC_af = fraction · C_af, ΔR_s = fraction · R_s of the plant parameters before model
mismatch), SI for the sensor targets (rad/s added to γ, rad added to δ).

Shapes, with τ = t − start on [start, end)::

    step          f = A
    ramp          f = A τ / (end − start)                 incipient drift, 0 → A
    triangle      f = A tri(τ / period)                   0 at τ = 0, rising to +A, down to −A
    sine          f = A sin(2π τ / period)
    random        f = level[floor(τ / hold)]              level[k] ~ U[low, high], seeded
    intermittent  f = A if (τ mod period) < period/2      on/off, 50 % duty, on first
                  else 0
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

FAULT_TARGETS = ("cornering_stiffness", "damping", "yaw_rate_sensor", "steering_angle_sensor")
MULTIPLICATIVE_TARGETS = ("cornering_stiffness", "damping")
FAULT_SHAPES = ("step", "ramp", "triangle", "sine", "random", "intermittent")
# Shape-specific keys of a [[fault]] table, all required for that shape and refused otherwise.
SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "step": ("amplitude",),
    "ramp": ("amplitude",),
    "triangle": ("amplitude", "period"),
    "sine": ("amplitude", "period"),
    "random": ("hold", "low", "high"),
    "intermittent": ("amplitude", "period"),
}
# Tag mixed into the scenario seed so random fault levels never share the noise stream.
RANDOM_FAULT_STREAM = 0xFA17


@dataclasses.dataclass(frozen=True, slots=True)
class FaultSpec:
    """One injected fault, as read from a ``[[fault]]`` table (units: see module docstring)."""

    target: str
    shape: str
    start_s: float
    end_s: float
    amplitude: float = 0.0
    period_s: float = 0.0
    hold_s: float = 0.0
    low: float = 0.0
    high: float = 0.0

    def minimum(self) -> float:
        """Lowest value the fault can take (0 included: it is zero outside its window)."""
        if self.shape in ("triangle", "sine"):
            return -abs(self.amplitude)
        if self.shape == "random":
            return min(0.0, self.low)
        return min(0.0, self.amplitude)


def triangle_wave(phase: float) -> float:
    """Unit triangle of period 1: 0 at phase 0, +1 at 1/4, 0 at 1/2, −1 at 3/4."""
    p = phase - math.floor(phase)
    if p < 0.25:
        return 4.0 * p
    if p < 0.75:
        return 2.0 - 4.0 * p
    return 4.0 * p - 4.0


class FaultProfile:
    """Time profile f(t) of one :class:`FaultSpec`.

    Parameters
    ----------
    spec : FaultSpec
        The fault.
    rng : numpy.random.Generator, optional
        Draws the levels of a ``random`` fault, once, at construction (required for it).
    """

    def __init__(self, spec: FaultSpec, rng: np.random.Generator | None = None) -> None:
        self.spec = spec
        self.levels: tuple[float, ...] = ()
        if spec.shape == "random":
            if rng is None:
                raise ValueError("a random fault needs a seeded numpy Generator")
            count = max(1, math.ceil((spec.end_s - spec.start_s) / spec.hold_s - 1.0e-9))
            self.levels = tuple(float(v) for v in rng.uniform(spec.low, spec.high, count))

    def value(self, t: float) -> float:
        """f(t): amplitude units of the spec (fraction or SI), zero outside [start, end)."""
        s = self.spec
        if not s.start_s <= t < s.end_s:
            return 0.0
        tau = t - s.start_s
        shape = s.shape
        if shape == "step":
            return s.amplitude
        if shape == "ramp":
            return s.amplitude * tau / (s.end_s - s.start_s)
        if shape == "triangle":
            return s.amplitude * triangle_wave(tau / s.period_s)
        if shape == "sine":
            return s.amplitude * math.sin(2.0 * math.pi * tau / s.period_s)
        if shape == "random":
            return self.levels[min(int(tau / s.hold_s), len(self.levels) - 1)]
        if shape == "intermittent":
            return s.amplitude if (tau % s.period_s) < 0.5 * s.period_s else 0.0
        raise ValueError(f"unknown fault shape {shape!r}")


class FaultSchedule:
    """All faults of a scenario, summed per target.

    Parameters
    ----------
    specs : sequence of FaultSpec
        The scenario's faults; several on one target add up.
    seed : int
        Scenario seed.  Fault ``i`` of shape ``random`` draws its levels from
        ``numpy.random.default_rng([seed, RANDOM_FAULT_STREAM, i])``: independent of the sensor
        noise stream, so a scenario and its noise-free twin get the same levels.
    """

    def __init__(self, specs: Sequence[FaultSpec], seed: int) -> None:
        profiles = [FaultProfile(spec, np.random.default_rng([seed, RANDOM_FAULT_STREAM, i])
                                 if spec.shape == "random" else None)
                    for i, spec in enumerate(specs)]
        self.by_target: dict[str, tuple[FaultProfile, ...]] = {
            target: tuple(p for p in profiles if p.spec.target == target)
            for target in FAULT_TARGETS}
        self._cornering = self.by_target["cornering_stiffness"]
        self._damping = self.by_target["damping"]
        self._yaw_rate = self.by_target["yaw_rate_sensor"]
        self._steering_angle = self.by_target["steering_angle_sensor"]

    def multiplicative(self, t: float) -> tuple[float, float]:
        """(ΔC_af / C_af, ΔR_s / R_s) at ``t``, fractions of nominal."""
        return (sum(p.value(t) for p in self._cornering) if self._cornering else 0.0,
                sum(p.value(t) for p in self._damping) if self._damping else 0.0)

    def sensor(self, t: float) -> tuple[float, float]:
        """(yaw-rate sensor fault [rad/s], steering-angle sensor fault [rad]) at ``t``."""
        return (sum(p.value(t) for p in self._yaw_rate) if self._yaw_rate else 0.0,
                sum(p.value(t) for p in self._steering_angle) if self._steering_angle else 0.0)
