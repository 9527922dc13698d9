"""Physical limits of a scenario: values beyond them describe no drive the plant can stand for.

Every check names the scenario key, the value, the limit and why, e.g.
``plant/scenarios/x.toml: excitation.frequencies[0] = 1000000.0 is above the limit 50 Hz (...)``
(:class:`~sbwbus.errors.ConfigError`, CLI exit 2).  The limits and where they come from:

- **duration** and every time (fault start/end, step times, chirp sweep, speed profile times):
  at most one day (86 400 s).  The lockstep keeps a row per ECU period; 1e308 s overflowed.
- **torque** [N m]: the worst-case peak of the excitation within the range of
  ``SasTorque.SteerTorqueCmd`` in ``dbc/sbw.dbc``, ±64 N m: a larger command saturates on the
  bus, so the ECU would see another torque than the plant applies.  The peak is Σ|A_i| for
  sines, |A| for a chirp, max |value| for steps and rms·√(2N) (N = 64 equal components) for a
  random excitation, its largest possible value (rms ≤ 5.66 N m).
- **frequency** [Hz]: at most 50 Hz, the Nyquist frequency of the 10 ms sensor frames (the
  plant's 1 ms grid would hold 500 Hz): faster excitation aliases in what the ECU samples.
  Fault periods and random-fault holds are therefore at least 1/50 Hz = 0.02 s.
- **speed** [m/s]: within [0.1, 100]: 100 m/s is the range of ``InsSpeed.VehicleSpeed``; the
  bicycle model is singular at standstill (its rates grow as 1/V and the plant's RK4 needs
  ever more substeps), and below 0.1 m/s a car is standing anyway.
- **fault magnitudes**: cornering-stiffness and damping faults within ±2 (±200 % of nominal;
  ``PlantTruth`` carries ±6400 N/rad = 2.56 C_af and ±640 N m s/rad = 2.12 R_s); yaw-rate
  sensor faults within ±1.6 rad/s and steering-angle sensor faults within ±0.32 rad, the ranges
  of ``PlantTruth.TruthYrsFault`` and ``TruthSasFault``.
- **noise** (1-sigma): at most the DBC range of its signal (``Sideslip`` 0.6 rad, ``YawRate``
  3.2 rad/s, ``SteerAngle`` 0.8 rad, ``SteerRate`` 16 rad/s).

``tests/contract/test_plant_limits.py`` checks the DBC-derived numbers against ``dbc/sbw.dbc``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

from sbwbus.errors import ConfigError


@dataclasses.dataclass(frozen=True, slots=True)
class Limit:
    """A bound with its unit and the reason, for the message."""

    value: float
    unit: str
    reason: str

    def _fail(self, key: str, value: float, relation: str, source: str | None) -> ConfigError:
        unit = f" {self.unit}" if self.unit else ""
        return ConfigError(f"{key} = {value!r} is {relation} the limit {self.value:g}{unit} "
                           f"({self.reason})", source)

    def check_max(self, key: str, value: float, source: str | None) -> None:
        """``|value| <= limit`` (``abs`` also catches a large negative)."""
        if not abs(value) <= self.value:
            raise self._fail(key, value, "above", source)

    def check_min(self, key: str, value: float, source: str | None) -> None:
        """``value >= limit``."""
        if not value >= self.value:
            raise self._fail(key, value, "below", source)


MAX_TIME = Limit(86_400.0, "s", "one day")
MAX_TORQUE = Limit(64.0, "N m", "the range of SasTorque.SteerTorqueCmd in the DBC")
MAX_FREQUENCY = Limit(50.0, "Hz", "the Nyquist frequency of the 10 ms sensor frames")
MIN_CHANGE_PERIOD = Limit(1.0 / MAX_FREQUENCY.value, "s", "1 / 50 Hz, the Nyquist frequency of "
                          "the 10 ms sensor frames")
MAX_SPEED = Limit(100.0, "m/s", "the range of InsSpeed.VehicleSpeed in the DBC")
MIN_SPEED = Limit(0.1, "m/s", "the bicycle model is singular at standstill")
#: Largest fault per target, in the target's units (fraction of nominal, rad/s, rad).
MAX_FAULT = {
    "cornering_stiffness": Limit(2.0, "", "+-200 % of nominal C_af"),
    "damping": Limit(2.0, "", "+-200 % of nominal R_s"),
    "yaw_rate_sensor": Limit(1.6, "rad/s", "the range of PlantTruth.TruthYrsFault in the DBC"),
    "steering_angle_sensor": Limit(0.32, "rad",
                                   "the range of PlantTruth.TruthSasFault in the DBC"),
}
#: Largest 1-sigma noise per [noise] key: the DBC range of the signal.
MAX_NOISE = {
    "sideslip": Limit(0.6, "rad", "the range of InsSideslip.Sideslip in the DBC"),
    "yaw_rate": Limit(3.2, "rad/s", "the range of YrsYawRate.YawRate in the DBC"),
    "steering_angle": Limit(0.8, "rad", "the range of SasSteering.SteerAngle in the DBC"),
    "steering_rate": Limit(16.0, "rad/s", "the range of SasSteering.SteerRate in the DBC"),
}
_NOISE_FIELDS = {"sideslip": "sideslip_rad", "yaw_rate": "yaw_rate_rad_per_s",
                 "steering_angle": "steering_angle_rad",
                 "steering_rate": "steering_rate_rad_per_s"}


def random_peak_n_m(rms_n_m: float, components: int) -> float:
    """Largest value of a random multisine of ``components`` equal sines: rms · √(2N)."""
    return rms_n_m * math.sqrt(2.0 * components)


def _times(key: str, values: Iterable[float], source: str | None) -> None:
    for i, value in enumerate(values):
        MAX_TIME.check_max(f"{key}[{i}]", value, source)


def check_excitation(spec, source: str | None, components: int) -> None:
    """The excitation's times, frequencies and worst-case peak torque."""
    kind = spec.kind
    if kind == "sines":
        for i, frequency in enumerate(spec.frequencies_hz):
            MAX_FREQUENCY.check_max(f"excitation.frequencies[{i}]", frequency, source)
        peak = math.fsum(abs(a) for a in spec.amplitudes_n_m)
        if not peak <= MAX_TORQUE.value:
            raise ConfigError(f"excitation.amplitudes = {list(spec.amplitudes_n_m)!r}: the peak "
                              f"torque {peak:g} N m (the sum of |amplitudes|) is above the limit "
                              f"{MAX_TORQUE.value:g} N m ({MAX_TORQUE.reason})", source)
    elif kind == "steps":
        _times("excitation.times", spec.times_s, source)
        for i, value in enumerate(spec.values_n_m):
            MAX_TORQUE.check_max(f"excitation.values[{i}]", value, source)
    elif kind == "chirp":
        MAX_TORQUE.check_max("excitation.amplitude", spec.amplitude_n_m, source)
        MAX_FREQUENCY.check_max("excitation.f0", spec.start_frequency_hz, source)
        MAX_FREQUENCY.check_max("excitation.f1", spec.end_frequency_hz, source)
        MAX_TIME.check_max("excitation.sweep_duration", spec.sweep_duration_s, source)
    elif kind == "random":
        peak = random_peak_n_m(spec.rms_n_m, components)
        if not peak <= MAX_TORQUE.value:
            raise ConfigError(f"excitation.rms = {spec.rms_n_m!r}: the peak torque {peak:g} N m "
                              f"(rms * sqrt(2 * {components})) is above the limit "
                              f"{MAX_TORQUE.value:g} N m ({MAX_TORQUE.reason})", source)


def check_fault(index: int, spec, source: str | None) -> None:
    """One fault's window, magnitude and rate of change."""
    prefix = f"fault[{index}]."
    MAX_TIME.check_max(prefix + "start", spec.start_s, source)
    MAX_TIME.check_max(prefix + "end", spec.end_s, source)
    limit = MAX_FAULT[spec.target]
    if spec.shape == "random":
        limit.check_max(prefix + "low", spec.low, source)
        limit.check_max(prefix + "high", spec.high, source)
        MIN_CHANGE_PERIOD.check_min(prefix + "hold", spec.hold_s, source)
        MAX_TIME.check_max(prefix + "hold", spec.hold_s, source)
    else:
        limit.check_max(prefix + "amplitude", spec.amplitude, source)
    if spec.shape in ("triangle", "sine", "intermittent"):
        MIN_CHANGE_PERIOD.check_min(prefix + "period", spec.period_s, source)
        MAX_TIME.check_max(prefix + "period", spec.period_s, source)


def check_speed(speed_m_per_s: float, profile, source: str | None) -> None:
    """A constant speed, or every point of a profile, in [0.1, 100] m/s; times within a day."""
    if profile is None:
        points = (("speed", speed_m_per_s),)
    else:
        _times("speed.times", profile.times_s, source)
        points = tuple((f"speed.values[{i}]", v) for i, v in enumerate(profile.values_m_per_s))
    for key, value in points:
        MIN_SPEED.check_min(key, value, source)
        MAX_SPEED.check_max(key, value, source)


def check_scenario(scenario, components: int) -> None:
    """Every limit of the module docstring on a built scenario; ConfigError at the first."""
    source = scenario.source
    MAX_TIME.check_max("duration", scenario.duration_s, source)
    check_speed(scenario.speed_m_per_s, scenario.speed_profile, source)
    check_excitation(scenario.excitation, source, components)
    for key, field in _NOISE_FIELDS.items():
        MAX_NOISE[key].check_max(f"noise.{key}", getattr(scenario.noise, field), source)
    for index, fault in enumerate(scenario.faults):
        check_fault(index, fault, source)
