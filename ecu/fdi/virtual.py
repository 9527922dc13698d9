"""Virtual sensors: the measured yaw rate and steering angle with a confirmed sensor fault removed.

The ECU's purpose beyond diagnosis is fault-tolerant control: once a sensor fault f is confirmed
and reconstructed (f̂), the vehicle gets the corrected signal ``y − f̂`` instead of the faulty
reading (eq. (5): y₂ = γ + f_γ, y₃ = δ + f_δ).  Per signal, from the fault state of *its* sensor:

=================  ============================================================================
qualifier          when
=================  ============================================================================
``MEASURED``       the sensor's fault is ``ok`` (and not a not-isolable candidate): the reading
``CORRECTED``      the sensor's fault is ``confirmed``: reading − reconstructed fault
``NOT_AVAILABLE``  the sensor's fault is ``suspected``, ``not_isolable`` or ``not_estimable``,
                   or it is a candidate of a not-isolable set, or the inputs of this period are
                   missing or invalid (the ECU coasts), or the value is not finite
=================  ============================================================================

A not-available value is 0.  The observer's estimated sideslip β̂ comes with it, valid while the
observer runs on valid inputs (status sliding or reaching).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from typing import NamedTuple

from ecu.fdi.monitor import FaultState


class Qualifier(enum.IntEnum):
    """Quality of one virtual-sensor signal (DBC value table ``VirtualSensorQualifier``)."""

    MEASURED = 0
    CORRECTED = 1
    NOT_AVAILABLE = 2


#: Fault name of each corrected signal: (fault, index of the reading in y = (β, γ, δ, δ̇)).
SENSOR_FAULTS = {"yaw_rate": ("yaw_rate_sensor", 1), "steering_angle": ("steering_angle_sensor", 2)}
_UNSURE = (FaultState.SUSPECTED, FaultState.NOT_ISOLABLE, FaultState.NOT_ESTIMABLE)


class VirtualSensors(NamedTuple):
    """Corrected signals of one period (SI units); see the module docstring for the qualifiers.

    Immutable; a named tuple rather than a frozen dataclass because one is built every period
    (0.3 µs against 1.2 µs for the frozen dataclass's per-field ``object.__setattr__``).

    Attributes
    ----------
    yaw_rate_rad_per_s, yaw_rate_qualifier:
        γ − f̂_γ (or the reading, or 0) and its :class:`Qualifier`.
    steering_angle_rad, steering_angle_qualifier:
        δ − f̂_δ (or the reading, or 0) and its :class:`Qualifier`.
    sideslip_rad, sideslip_valid:
        The observer's estimated sideslip β̂ (0 when not valid).
    """

    yaw_rate_rad_per_s: float = 0.0
    yaw_rate_qualifier: Qualifier = Qualifier.NOT_AVAILABLE
    steering_angle_rad: float = 0.0
    steering_angle_qualifier: Qualifier = Qualifier.NOT_AVAILABLE
    sideslip_rad: float = 0.0
    sideslip_valid: bool = False


#: Nothing available (before the first period, while the inputs are missing or invalid).
UNAVAILABLE = VirtualSensors()


def corrected_signal(reading: float, state: FaultState, magnitude: float, candidate: bool
                     ) -> tuple[float, Qualifier]:
    """One signal: ``(value, qualifier)`` from its reading and its sensor's fault state.

    Parameters
    ----------
    reading:
        The sensor's reading this period [SI].
    state:
        The fault state of that sensor.
    magnitude:
        The reconstructed fault f̂ [SI] (used when ``state`` is confirmed).
    candidate:
        The sensor's fault is in the candidate set of a not-isolable episode.
    """
    if candidate or state in _UNSURE:
        return 0.0, Qualifier.NOT_AVAILABLE
    if state == FaultState.CONFIRMED:
        value, qualifier = reading - magnitude, Qualifier.CORRECTED
    else:
        value, qualifier = reading, Qualifier.MEASURED
    if not math.isfinite(value):
        return 0.0, Qualifier.NOT_AVAILABLE
    return value, qualifier


def virtual_sensors(y: tuple[float, float, float, float], states: Mapping[str, FaultState],
                    magnitudes: Mapping[str, float], candidates: tuple[str, ...],
                    sideslip_estimate_rad: float, sideslip_valid: bool) -> VirtualSensors:
    """The virtual sensors of one period with valid inputs.

    Parameters
    ----------
    y:
        The readings (β, γ, δ, δ̇) of this period [rad, rad/s, rad, rad/s].
    states, magnitudes, candidates:
        The diagnosis of this period (:class:`~ecu.fdi.core.EcuOutputs`).
    sideslip_estimate_rad:
        The observer's β̂ [rad].
    sideslip_valid:
        Whether β̂ may be used (observer sliding or reaching).
    """
    yaw_fault, yaw_index = SENSOR_FAULTS["yaw_rate"]
    angle_fault, angle_index = SENSOR_FAULTS["steering_angle"]
    yaw_rate, yaw_qualifier = corrected_signal(y[yaw_index], states[yaw_fault], magnitudes[yaw_fault],
                                               yaw_fault in candidates)
    angle, angle_qualifier = corrected_signal(y[angle_index], states[angle_fault], magnitudes[angle_fault],
                                              angle_fault in candidates)
    valid = sideslip_valid and math.isfinite(sideslip_estimate_rad)
    return VirtualSensors(yaw_rate, yaw_qualifier, angle, angle_qualifier,
                          sideslip_estimate_rad if valid else 0.0, valid)
