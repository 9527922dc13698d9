"""End-to-end protection of safety-relevant frames, AUTOSAR E2E Profile 1 style.

Scheme (the DBC comment states the same, so the DBC stays the one contract):

- every protected message has a 16-bit data ID (DBC message attribute ``E2EDataId``), an 8-bit
  CRC signal (signal attribute ``E2ESignal`` = ``Crc``) and a 4-bit alive counter
  (``E2ESignal`` = ``Counter``);
- CRC = CRC-8 SAE J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the data ID low byte, the
  data ID high byte, then every payload byte except the CRC byte, in order.  This is one
  continuous ``Crc_CalculateCRC8`` computation; it is *not* bit-exact with a real Profile 1
  stack, whose chained calls start the register at 0x00;
- the counter runs 0, 1, …, 14, 0, … like Profile 1: 15 is never sent, and a received 15 is a
  sequence error.

The sender side is :class:`E2EProtector`.  The receiver side is :func:`e2e_check`, a pure
transition function, wrapped by :class:`E2EChecker`, one per received message.  Neither holds a
clock: a missing frame (``NO_NEW_DATA``, timeout) is the caller's business, who knows the time.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum
from typing import Protocol

from sbwbus.crc import CRC8_J1850_INIT, CRC8_J1850_XOROUT, crc8_j1850_update
from sbwbus.errors import ConfigError

#: Number of counter values: the counter counts 0..14 and wraps to 0.
COUNTER_MODULO = 15
#: Largest counter value ever sent.
COUNTER_MAX = COUNTER_MODULO - 1
#: Default largest accepted counter step: 1 is in sequence, 2 and 3 mean 1 or 2 frames lost.
DEFAULT_MAX_DELTA_COUNTER = 3


class E2EStatus(IntEnum):
    """Result of checking one received frame.

    ``OK``, ``OK_SOME_LOST`` and ``INITIAL`` carry usable data (:attr:`valid`); the others do
    not.  ``NO_NEW_DATA`` is never returned by the checker: the caller reports it for a frame
    that did not arrive.
    """

    OK = 0
    """CRC good, counter one step after the last good frame."""
    OK_SOME_LOST = 1
    """CRC good, counter 2..``max_delta_counter`` steps on: some frames were lost."""
    INITIAL = 2
    """CRC good, first frame since start or :meth:`E2EChecker.reset`: no reference yet."""
    REPEATED = 3
    """CRC good, same counter as the last good frame: stale data."""
    WRONG_SEQUENCE = 4
    """CRC good, counter jumped by more than ``max_delta_counter`` (or is 15).  The checker
    resynchronises on this frame: the next frame in sequence is ``OK`` again."""
    CRC_ERROR = 5
    """CRC bad: the frame is discarded and the checker state is left unchanged."""
    NO_NEW_DATA = 6
    """No frame received (reported by the caller only)."""

    @property
    def valid(self) -> bool:
        """``True`` when the frame's data may be used."""
        return self <= E2EStatus.INITIAL


def e2e_check(
    last_counter: int | None,
    counter: int,
    crc_ok: bool,
    max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
) -> tuple[int | None, E2EStatus]:
    """Pure receiver transition: the new reference counter and the status of one frame.

    Parameters
    ----------
    last_counter:
        Counter of the last accepted frame, or ``None`` when there is no reference yet.
    counter:
        Counter field of the received frame, 0..15.
    crc_ok:
        Whether the received CRC matches the one computed over the frame.
    max_delta_counter:
        Largest accepted counter step, 1..14.

    Returns
    -------
    tuple
        ``(new_last_counter, status)``.  A CRC error and a received counter 15 leave the
        reference unchanged; a wrong sequence adopts the received counter (resynchronisation).
    """
    if not crc_ok:
        return last_counter, E2EStatus.CRC_ERROR
    if counter > COUNTER_MAX or counter < 0:
        return last_counter, E2EStatus.WRONG_SEQUENCE
    if last_counter is None:
        return counter, E2EStatus.INITIAL
    delta = (counter - last_counter) % COUNTER_MODULO
    if delta == 1:
        return counter, E2EStatus.OK
    if delta == 0:
        return last_counter, E2EStatus.REPEATED
    if delta <= max_delta_counter:
        return counter, E2EStatus.OK_SOME_LOST
    return counter, E2EStatus.WRONG_SEQUENCE


class E2EChecker:
    """Receiver-side E2E state of one message: the last accepted counter, nothing else.

    Parameters
    ----------
    max_delta_counter:
        Largest accepted counter step, 1..14 (default 3: up to 2 lost frames are
        ``OK_SOME_LOST``, more are ``WRONG_SEQUENCE``).

    Raises
    ------
    ConfigError
        ``max_delta_counter`` outside 1..14.
    """

    __slots__ = ("last_counter", "max_delta_counter")

    def __init__(self, max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER) -> None:
        if not 1 <= max_delta_counter <= COUNTER_MAX:
            raise ConfigError(
                f"E2E max_delta_counter must be in 1..{COUNTER_MAX}, got {max_delta_counter!r}"
            )
        self.max_delta_counter = max_delta_counter
        self.last_counter: int | None = None

    def check(self, counter: int, crc_ok: bool) -> E2EStatus:
        """Check one received frame and update the reference counter.

        Parameters
        ----------
        counter:
            Counter field of the frame (``MessageCodec.decode_protected`` returns it).
        crc_ok:
            Whether the frame's CRC is good (also from ``decode_protected``).

        Returns
        -------
        E2EStatus
            See :func:`e2e_check`.
        """
        self.last_counter, status = e2e_check(
            self.last_counter, counter, crc_ok, self.max_delta_counter
        )
        return status

    def reset(self) -> None:
        """Forget the reference: the next good frame is ``INITIAL`` (e.g. after a timeout)."""
        self.last_counter = None


class ProtectedEncoder(Protocol):
    """What :class:`E2EProtector` needs of a message codec."""

    def encode_protected(self, values: Sequence[float], counter: int) -> bytes:
        """Return the 8 payload bytes with ``counter`` and the CRC filled in."""
        ...


class E2EProtector:
    """Sender-side E2E state of one message: the next alive counter.

    Parameters
    ----------
    codec:
        The message's codec (anything with ``encode_protected(values, counter)``).
    counter:
        First counter to send, 0..14.
    """

    __slots__ = ("_encode", "counter")

    def __init__(self, codec: ProtectedEncoder, counter: int = 0) -> None:
        if not 0 <= counter <= COUNTER_MAX:
            raise ValueError(f"E2E counter must be in 0..{COUNTER_MAX}, got {counter!r}")
        self._encode = codec.encode_protected
        self.counter = counter

    def protect(self, values: Sequence[float]) -> bytes:
        """Encode ``values`` with the current counter and CRC, then advance the counter.

        The counter advances only when encoding succeeds, so a frame that is not sent (e.g.
        ``ValueError`` for a NaN) leaves no gap in the sequence seen by the receiver.

        Parameters
        ----------
        values:
            Physical values in the codec's signal order.

        Returns
        -------
        bytes
            The 8 payload bytes, ready to send.
        """
        data = self._encode(values, self.counter)
        self.counter = self.counter + 1 if self.counter < COUNTER_MAX else 0
        return data


def e2e_crc(data_id: int, payload: bytes) -> int:
    """Return the E2E CRC of ``payload`` (all bytes except the CRC byte) under ``data_id``.

    A slow reference of what the generated codecs compute; for tests and tools.

    Parameters
    ----------
    data_id:
        The message's 16-bit data ID.
    payload:
        The payload bytes in order, without the CRC byte.
    """
    register = e2e_crc_start(data_id)
    return crc8_j1850_update(register, payload) ^ CRC8_J1850_XOROUT


def e2e_crc_start(data_id: int) -> int:
    """Return the raw CRC register after the data ID bytes (low byte, then high byte).

    Parameters
    ----------
    data_id:
        The message's 16-bit data ID, 0..65535.
    """
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID must be in 0..65535, got {data_id!r}")
    return crc8_j1850_update(CRC8_J1850_INIT, (data_id & 0xFF, data_id >> 8))
