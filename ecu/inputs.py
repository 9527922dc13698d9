"""Receive side of the ECU: E2E check, timeouts and comm-fault debounce, pure (no ``can``).

:class:`InputReceiver` is a state machine fed with the frames the app drained from the bus
(:meth:`InputReceiver.on_frame`) and asked once per period for the core's inputs
(:meth:`InputReceiver.inputs`).  Time is the caller's tick time; nothing here reads a clock.

Per received frame, in order (the first failing rule decides; every rule has a counter in
:class:`RxCounters`, reported in the ECU health and RX error frames):

1. error frame → ``error_frames``;
2. ID not in the DBC, or extended → ``unknown_ids``; a DBC message the ECU does not receive
   (plant truth, the ECU's own frames) → ``not_for_ecu``, silently ignored;
3. DLC != 8, remote or FD frame → ``bad_dlc``;
4. E2E CRC bad → ``bad_crc``; counter repeated or out of sequence → ``counter_errors``
   (E2E Profile 1 rules of :func:`sbwbus.e2e.e2e_check`).  A *repeated* counter is a copy of
   the last good frame (CAN's double reception after an error in the last EOF bit, a gateway
   or a two-interface log carrying the frame twice): it is stale data, dropped and counted but
   not debounced into the counter flag -- as AUTOSAR's E2E state machine counts
   ``E2E_P_REPEATED`` neither as OK nor as an error.  A sender frozen on one frame is caught
   by the timeout instead: a repeat never refreshes it, and after the timeout reset the E2E
   reference, an ``INITIAL`` frame byte for byte the last accepted one is still a repeat (else
   a frozen sender's next copy would pass and the timeout would flap);
5. a value outside its DBC ``[min|max]`` (or NaN) → ``invalid_values``.

A frame failing any rule is discarded: its data is never used and it does not refresh the
timeout.  Per input message:

- **timeout**: no good frame for more than ``timeout_cycles`` × its DBC cycle time (e.g. 3 ×
  10 ms) → flag set, ``timeouts`` counted once, E2E reference reset; the first good frame
  clears it (the E2E checker then starts from ``INITIAL``).  Before the first frame the
  message is missing (not valid) and times out after the same delay from the first tick;
- **CRC and counter flags**: counter-based debounce (AUTOSAR DEM style): a bad frame adds
  ``increment``, a good one removes ``decrement``; the flag sets at ``threshold`` and clears at
  0.  Defaults 2/1/4: one isolated bad frame is tolerated, two in a row set the flag, four good
  frames clear it.

A message is *valid* when it has data, is not timed out and has no flag set.  The core's inputs
are valid when every required message is valid and the INS reports its sideslip valid; the
core holds while they are not and restarts by itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from types import MappingProxyType

from ecu.fdi.core import EcuInputs
from sbwbus.codec import Codec, MessageCodec
from sbwbus.e2e import COUNTER_MAX, DEFAULT_MAX_DELTA_COUNTER, E2EChecker, E2EStatus
from sbwbus.errors import ConfigError

#: The messages and signals the ECU needs, and the EcuInputs field each signal feeds.
REQUIRED_SIGNALS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "SasSteering": {"SteerAngle": "steering_angle_rad", "SteerRate": "steering_rate_rad_per_s"},
    "SasTorque": {"SteerTorqueCmd": "torque_command_n_m"},
    "YrsYawRate": {"YawRate": "yaw_rate_rad_per_s"},
    "InsSideslip": {"Sideslip": "sideslip_rad", "SideslipValid": "sideslip_valid"},
    "InsSpeed": {"VehicleSpeed": "speed_m_per_s"},
})
#: Messages whose samples the filters integrate: a period without a new good frame of each is coasted.
MEASUREMENT_MESSAGES = frozenset({"SasSteering", "SasTorque", "YrsYawRate", "InsSideslip"})
#: The message of the torque command u[k]: fresh alone, it still feeds a coasted period's prediction.
TORQUE_MESSAGE = "SasTorque"
ECU_NODE = "SBW_ECU"
#: Tolerance of the timeout comparison [s]: above the rounding of tick times on an epoch time
#: base (a replayed log: t0 + k * period, ~1.8e9 s, spacing 2.4e-7 s), far below a period.
_TIME_EPS_S = 1e-6


@dataclasses.dataclass(frozen=True, slots=True)
class DebounceConfig:
    """Counter-based debounce: +``increment`` per bad frame, -``decrement`` per good frame;
    set at ``threshold``, cleared at 0."""

    increment: int = 2
    decrement: int = 1
    threshold: int = 4

    def __post_init__(self) -> None:
        for key in ("increment", "decrement", "threshold"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"debounce {key} = {value!r} must be an integer >= 1",
                                  "DebounceConfig")


@dataclasses.dataclass(frozen=True, slots=True)
class RxConfig:
    """Receive-side tuning (code defaults; the CLI sets ``timeout_cycles``)."""

    timeout_cycles: float = 3.0
    max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER
    crc_debounce: DebounceConfig = DebounceConfig()
    counter_debounce: DebounceConfig = DebounceConfig()

    def __post_init__(self) -> None:
        cycles = self.timeout_cycles
        if isinstance(cycles, bool) or not isinstance(cycles, (int, float)) \
                or not (math.isfinite(cycles) and cycles >= 1.0):
            raise ConfigError(f"timeout_cycles = {cycles!r} must be finite and >= 1",
                              "<flag --timeout-cycles>")
        if not 1 <= self.max_delta_counter <= COUNTER_MAX:
            raise ConfigError(f"max_delta_counter = {self.max_delta_counter!r} must be in "
                              f"1..{COUNTER_MAX}", "RxConfig")


@dataclasses.dataclass(slots=True)
class RxCounters:
    """Receive counters since start (the bus frames saturate them at 65535)."""

    frames: int = 0
    error_frames: int = 0
    unknown_ids: int = 0
    not_for_ecu: int = 0
    bad_dlc: int = 0
    bad_crc: int = 0
    counter_errors: int = 0
    invalid_values: int = 0
    timeouts: int = 0


class CommFaultDebounce:
    """One debounced comm-fault flag (see :class:`DebounceConfig`)."""

    __slots__ = ("_config", "level", "active")

    def __init__(self, config: DebounceConfig) -> None:
        self._config = config
        self.level = 0
        self.active = False

    def error(self) -> None:
        """A bad frame."""
        config = self._config
        self.level = min(config.threshold, self.level + config.increment)
        if self.level >= config.threshold:
            self.active = True

    def ok(self) -> None:
        """A good frame."""
        self.level = max(0, self.level - self._config.decrement)
        if self.level == 0:
            self.active = False


class MessageRx:
    """Receive state of one input message: E2E, last good values, timeout, flags."""

    __slots__ = ("codec", "timeout_s", "checker", "crc", "counter", "values", "last_frame", "last_good_s",
                 "timed_out", "fresh", "_limits", "_protected")

    def __init__(self, codec: MessageCodec, config: RxConfig) -> None:
        self.codec = codec
        self.timeout_s = config.timeout_cycles * codec.period
        self.checker = E2EChecker(config.max_delta_counter)
        self.crc = CommFaultDebounce(config.crc_debounce)
        self.counter = CommFaultDebounce(config.counter_debounce)
        self.values: tuple[float, ...] | None = None
        self.last_frame = b""                     # the payload of the last accepted frame
        self.last_good_s: float | None = None     # the first supervision starts the clock
        self.timed_out = False
        self.fresh = False                        # a good frame since the last period's read
        self._limits = tuple((spec.minimum, spec.maximum) for spec in codec.signals)
        self._protected = codec.protected

    @property
    def valid(self) -> bool:
        """Data present, fresh, and no comm-fault flag set."""
        return (self.values is not None and not self.timed_out
                and not self.crc.active and not self.counter.active)

    def receive(self, data: bytes, now_s: float, counters: RxCounters) -> bool:
        """Check one frame of the right length; return ``True`` when its data was accepted."""
        if self._protected:
            values, counter, crc_ok = self.codec.decode_protected(data)
            status = self.checker.check(counter, crc_ok)
            if status is E2EStatus.CRC_ERROR:
                counters.bad_crc += 1
                self.crc.error()
                return False
            self.crc.ok()
            if status is E2EStatus.REPEATED or (status is E2EStatus.INITIAL and data == self.last_frame):
                counters.counter_errors += 1      # a copy of the last good frame: no new data
                return False
            if not status.valid:
                counters.counter_errors += 1
                self.counter.error()
                return False
            self.counter.ok()
        else:
            values = self.codec.decode(data)
        for value, (low, high) in zip(values, self._limits):
            if not low <= value <= high:        # also False for NaN
                counters.invalid_values += 1
                return False
        self.values = values
        self.last_frame = data
        self.last_good_s = now_s
        self.timed_out = False
        self.fresh = True
        return True

    def supervise(self, now_s: float, counters: RxCounters) -> None:
        """Time out when no good frame came for more than ``timeout_s``."""
        if self.last_good_s is None:
            self.last_good_s = now_s
        elif not self.timed_out and now_s - self.last_good_s > self.timeout_s + _TIME_EPS_S:
            self.timed_out = True
            counters.timeouts += 1
            self.checker.reset()


class InputReceiver:
    """All input messages of the ECU, fed frame by frame, read once per period.

    Parameters
    ----------
    codec:
        The DBC codecs (:func:`sbwbus.codec.load_database`).
    config:
        Timeouts, E2E and debounce tuning.
    node:
        The receiving node in the DBC.

    Raises
    ------
    ConfigError
        The DBC lacks a required message or signal.
    """

    def __init__(self, codec: Codec, config: RxConfig = RxConfig(), node: str = ECU_NODE) -> None:
        codec.require(REQUIRED_SIGNALS)
        self.codec = codec
        self.config = config
        self.counters = RxCounters()
        self.messages: dict[str, MessageRx] = {}
        self._by_id: dict[int, MessageRx | None] = {}
        for message in codec:
            rx = None
            if message.name in REQUIRED_SIGNALS or node in message.receivers:
                rx = self.messages[message.name] = MessageRx(message, config)
            self._by_id[message.frame_id] = rx
        self._fields = tuple(
            (name, tuple((codec[name].index(signal), field) for signal, field in signals.items()))
            for name, signals in REQUIRED_SIGNALS.items())

    def on_frame(self, frame_id: int, data: bytes, now_s: float, *, dlc: int | None = None,
                 is_extended: bool = False, is_remote: bool = False, is_error: bool = False,
                 is_fd: bool = False) -> bool:
        """Check one received frame at tick time ``now_s``; ``True`` when its data was used."""
        counters = self.counters
        counters.frames += 1
        if is_error:
            counters.error_frames += 1
            return False
        if is_extended or frame_id not in self._by_id:
            counters.unknown_ids += 1
            return False
        rx = self._by_id[frame_id]
        if rx is None:
            counters.not_for_ecu += 1
            return False
        length = rx.codec.length
        if is_remote or is_fd or len(data) != length or (dlc is not None and dlc != length):
            counters.bad_dlc += 1
            return False
        return rx.receive(bytes(data), now_s, counters)

    def inputs(self, now_s: float) -> EcuInputs:
        """Supervise timeouts at ``now_s`` and return the core's inputs."""
        counters = self.counters
        values: dict[str, float] = {}
        valid = True
        fresh = True
        torque_fresh = False
        measurement_fresh = True
        for name, fields in self._fields:
            rx = self.messages[name]
            rx.supervise(now_s, counters)
            valid = valid and rx.valid
            if name in MEASUREMENT_MESSAGES:
                fresh = fresh and rx.fresh
                if name == TORQUE_MESSAGE:
                    torque_fresh = rx.fresh and rx.valid
                else:
                    measurement_fresh = measurement_fresh and rx.fresh
            rx.fresh = False
            data = rx.values
            for index, field in fields:
                values[field] = math.nan if data is None else float(data[index])
        sideslip_valid = values.pop("sideslip_valid") == 1.0
        return EcuInputs(valid=valid and sideslip_valid, fresh=fresh, torque_fresh=torque_fresh,
                         measurement_fresh=measurement_fresh, **values)

    def flags(self) -> dict[str, tuple[bool, bool, bool]]:
        """``{message: (timeout, crc_error, counter_error)}`` of the current period."""
        return {name: (rx.timed_out, rx.crc.active, rx.counter.active)
                for name, rx in self.messages.items()}
