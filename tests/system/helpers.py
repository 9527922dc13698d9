"""Helpers of the vcan system tests (``tests/system/test_vcan_*.py``).

- :func:`dbc` - the bus contract loaded with cantools: the tests decode with it, never with the
  product's own codecs;
- :class:`Capture` - a ``candump -L`` log growing in the share, parsed incrementally on the host,
  with bounded waits for a decoded frame (:meth:`Capture.wait_for_frame`);
- :func:`e2e_frame` - E2E-protected input frames crafted on the host with :mod:`sbwbus.e2e`;
- :class:`Product` - ``sbw-ecu`` / ``sbw-plant`` running in the guest: readiness (the
  ``running on ...`` line the CLIs print once the bus is open), stop summary;
- :func:`guest_time` - the guest's ``CLOCK_REALTIME``, the time base of candump's timestamps;
- :func:`start_capture` - candump with the options every capture here needs.
"""

from __future__ import annotations

import dataclasses
import functools
import re
import statistics
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import cantools

from sbwbus.e2e import COUNTER_MODULO, e2e_crc
from tests.vm import VcanVirtualMachine, wait_for
from tests.vm.can_tools import start_candump
from tests.vm.process import GuestProcess

REPO = Path(__file__).resolve().parents[2]
DBC_PATH = REPO / "dbc" / "sbw.dbc"
#: ``sbw-ecu`` needs ~50 s under TCG to listen (scipy import + observer design); two Python
#: programs starting at once on the 2 vCPUs take up to ~100 s each (measured).  Bound, not a wait.
STARTUP_TIMEOUT_S = 300.0
#: What both CLIs print on stderr once the bus is open, right before the periodic loop starts.
READY_TEXT = "running on "
#: Above this share of skipped slots a program is not running its period: ≥ 99 % of the slots
#: kept is the VM tier's real-time requirement.
REALTIME_MAX_SKIPPED = 0.01
INPUTS = ("SasSteering", "SasTorque", "YrsYawRate", "InsSideslip", "InsSpeed")
FLAG_SUFFIXES = ("Timeout", "CrcError", "CounterError")
RX_COUNTERS = ("RxBadDlc", "RxBadCrc", "RxCounterErrors", "RxUnknownIds")
#: DBC value table ObserverState.
OBSERVER_INIT, OBSERVER_SLIDING, OBSERVER_HOLDING, OBSERVER_REACHING = 0, 1, 2, 3
#: DBC value table FaultState.
FAULT_OK, FAULT_SUSPECTED, FAULT_CONFIRMED = 0, 1, 2


@functools.cache
def dbc() -> cantools.database.can.Database:
    """The bus contract ``dbc/sbw.dbc`` (cantools, loaded once)."""
    return cantools.database.load_file(str(DBC_PATH))


def message(name: str) -> cantools.database.can.Message:
    return dbc().get_message_by_name(name)


def cycle_time_s(name: str) -> float:
    """``GenMsgCycleTime`` of ``name`` [s]."""
    return message(name).cycle_time / 1000.0


def data_id(name: str) -> int:
    """``E2EDataId`` of ``name``."""
    return int(message(name).dbc.attributes["E2EDataId"].value)


def comm_flags(values: dict) -> list[str]:
    """Names of the comm-fault flags set in a decoded ``EcuFaultStatus``."""
    return [name for name, value in values.items()
            if name.endswith(FLAG_SUFFIXES) and value]


def rx_counters(values: dict) -> tuple[int, ...]:
    """``(RxBadDlc, RxBadCrc, RxCounterErrors, RxUnknownIds)`` of a decoded ``EcuRxErrors``."""
    return tuple(int(values[name]) for name in RX_COUNTERS)


# --------------------------------------------------------------------------- capture
@dataclasses.dataclass(frozen=True, slots=True)
class Frame:
    """One line of a ``candump -L`` log."""

    timestamp: float
    channel: str
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    data: bytes


@dataclasses.dataclass(frozen=True, slots=True)
class Sample:
    """A decoded frame: its capture timestamp and its signals (raw numbers, no choices)."""

    timestamp: float
    values: dict


_LINE = re.compile(r"^\((\d+\.\d+)\)\s+(\S+)\s+([0-9A-Fa-f]+)#(#?)(\S*)(?:\s+[RT])?$")
_DROPS = re.compile(r"^DROPCOUNT: dropped (\d+) ")


def parse_candump_line(line: str) -> Frame | None:
    """Parse ``(1700000000.123456) vcan0 123#DEADBEEF`` (also ``123#R``, ``12345678#..`` and
    python-can's ``... T``/``... R`` direction suffix)."""
    match = _LINE.match(line.strip())
    if match is None:
        return None
    stamp, channel, ident, fd, payload = match.groups()
    remote = not fd and payload[:1] in ("R", "r")
    if fd:                                  # CAN FD: one flags nibble, then the data
        payload = payload[1:]
    data = b"" if remote else bytes.fromhex(payload)
    return Frame(float(stamp), channel, int(ident, 16), len(ident) == 8, remote, data)


class Capture:
    """A ``candump -L`` log in the share, read incrementally from the host.

    :meth:`refresh` parses what candump wrote since the last call; :meth:`samples` decodes the
    frames of one DBC message (cached); :meth:`wait_for_frame` polls (bounded) for a decoded
    frame matching a predicate.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.frames: list[Frame] = []
        self.dropped = 0                  # frames candump reported lost (DROPCOUNT lines)
        self.by_id: dict[int, list[Frame]] = defaultdict(list)
        self._offset = 0
        self._partial = b""
        self._decoded: dict[int, list[Sample]] = defaultdict(list)

    def refresh(self) -> int:
        """Parse the new complete lines; return how many frames were added."""
        try:
            with open(self.path, "rb") as stream:
                stream.seek(self._offset)
                chunk = stream.read()
        except FileNotFoundError:
            return 0
        self._offset += len(chunk)
        lines = (self._partial + chunk).split(b"\n")
        self._partial = lines.pop()
        added = 0
        for raw in lines:
            line = raw.decode("ascii", "replace")
            frame = parse_candump_line(line)
            if frame is None and (drops := _DROPS.match(line)):
                self.dropped += int(drops.group(1))
            if frame is not None:
                self.frames.append(frame)
                self.by_id[frame.arbitration_id].append(frame)
                added += 1
        return added

    def of(self, name: str, refresh: bool = True) -> list[Frame]:
        """Frames with the standard ID of ``name`` (data frames, any length)."""
        if refresh:
            self.refresh()
        frame_id = message(name).frame_id
        return [f for f in self.by_id.get(frame_id, ())
                if not f.is_extended_id and not f.is_remote_frame]

    def samples(self, name: str, refresh: bool = True) -> list[Sample]:
        """Decoded frames of ``name`` of the right length, in capture order."""
        frames = self.of(name, refresh)
        spec = message(name)
        done = self._decoded[spec.frame_id]
        good = [f for f in frames if len(f.data) == spec.length]
        for frame in good[len(done):]:
            done.append(Sample(frame.timestamp,
                               spec.decode(frame.data, decode_choices=False, scaling=True)))
        return done

    def latest(self, name: str) -> Sample | None:
        samples = self.samples(name)
        return samples[-1] if samples else None

    def wait_for_frame(self, name: str, predicate: Callable[[dict], object] = lambda v: True,
                       *, since: float = 0.0, timeout: float = 60.0, what: str | None = None,
                       details: Callable[[], str] | None = None,
                       sender: "Product | None" = None) -> Sample:
        """The first decoded ``name`` frame stamped after ``since`` whose values satisfy
        ``predicate``; :class:`TimeoutError` after ``timeout`` s, :class:`AssertionError` as
        soon as ``sender`` (when given) is found dead."""
        cursor = 0

        def find() -> Sample | None:
            nonlocal cursor
            if sender is not None and not sender.alive():
                raise AssertionError(f"{sender.name} exited {sender.proc.returncode} while "
                                     f"waiting for {what or name}\n{sender.tail()}")
            samples = self.samples(name)
            for index in range(cursor, len(samples)):
                sample = samples[index]
                if sample.timestamp > since and predicate(sample.values):
                    return sample
            cursor = len(samples)
            return None

        def describe() -> str:
            last = self.latest(name)
            text = f"latest {name}: {last}" if last else f"no {name} frame captured"
            return text + (f"\n{details()}" if details else "")

        return wait_for(find, timeout, interval=0.1, what=what or f"a {name} frame",
                        details=describe)

    def frames_after(self, name: str, since: float, count: int, timeout: float = 60.0
                     ) -> list[Sample]:
        """Wait until ``count`` decoded ``name`` frames stamped after ``since`` exist; return
        them all."""
        def enough() -> list[Sample] | None:
            after = [s for s in self.samples(name) if s.timestamp > since]
            return after if len(after) >= count else None

        return wait_for(enough, timeout, interval=0.1,
                        what=f"{count} {name} frames after t={since:.3f}",
                        details=lambda: f"latest {name}: {self.latest(name)}")


def intervals(frames: Sequence[Frame | Sample]) -> list[float]:
    """Consecutive timestamp differences [s]."""
    stamps = [f.timestamp for f in frames]
    return [b - a for a, b in zip(stamps, stamps[1:])]


def median(values: Iterable[float]) -> float:
    return statistics.median(list(values))


def check_e2e_sequence(frames: Sequence[Frame], name: str) -> tuple[list[str], int]:
    """Check the E2E protection of one sender's frames of ``name``: every CRC (recomputed with
    :func:`sbwbus.e2e.e2e_crc`) good, every alive counter 0..14 and never repeated.  Returns
    ``(problems, gaps)``: ``gaps`` = frames missing by the counters (a sender advances the
    counter of a frame the bus refused)."""
    problems = []
    ident = data_id(name)
    previous = None
    gaps = 0
    for index, frame in enumerate(frames):
        data = frame.data
        where = f"{name}[{index}] at {frame.timestamp:.6f}"
        if e2e_crc(ident, data[1:]) != data[0]:
            problems.append(f"{where}: bad CRC {data.hex()}")
        counter = data[1] & 0x0F
        if counter >= COUNTER_MODULO:
            problems.append(f"{where}: counter {counter}")
        elif previous is not None:
            step = (counter - previous) % COUNTER_MODULO
            if step == 0:
                problems.append(f"{where}: counter {counter} repeated")
            gaps += max(0, step - 1)
        previous = counter
    return problems, gaps


# --------------------------------------------------------------------------- crafted frames
def e2e_frame(name: str, counter: int, payload: bytes) -> bytes:
    """An E2E-protected frame of ``name``: CRC in byte 0, ``counter`` in the low nibble of
    byte 1, ``payload`` = bytes 2..7; the CRC computed with :func:`sbwbus.e2e.e2e_crc` over
    the message's data ID and bytes 1..7 (the DBC's E2E comment)."""
    if len(payload) != 6 or not 0 <= counter <= 15:
        raise ValueError("payload must be 6 bytes and counter 0..15")
    body = bytes([counter]) + payload
    return bytes([e2e_crc(data_id(name), body)]) + body


def yaw_rate_payload(rad_per_s: float) -> bytes:
    """Bytes 2..7 of ``YrsYawRate`` (YawRate int16 little-endian, 1e-4 rad/s per bit)."""
    raw = round(rad_per_s / message("YrsYawRate").get_signal_by_name("YawRate").scale)
    return raw.to_bytes(2, "little", signed=True) + bytes(4)


def cansend_arg(frame_id: int, data: bytes, extended: bool = False) -> str:
    """``cansend`` notation: ``110#0102`` or ``00000110#...`` for an extended ID."""
    ident = f"{frame_id:08X}" if extended else f"{frame_id:03X}"
    return f"{ident}#{data.hex().upper()}"


# --------------------------------------------------------------------------- guest side
def guest_time(vm: VcanVirtualMachine) -> float:
    """The guest's wall clock [s since the epoch], the base of candump -L timestamps."""
    return float(vm.run(["date", "+%s.%N"], timeout=30, check=True).stdout)


_SUMMARY_FIELD = re.compile(r"(\w+)=(-?\d+)")


class Product:
    """``sbw-ecu`` or ``sbw-plant`` started in the guest exactly as given (``argv``)."""

    def __init__(self, vm: VcanVirtualMachine, argv: Sequence[str], name: str,
                 env: dict[str, str] | None = None) -> None:
        self.vm = vm
        self.argv = list(argv)
        self.name = name
        self.started = time.monotonic()
        self.startup_s: float | None = None
        self.proc: GuestProcess = vm.spawn(self.argv, name=name, env=env)

    def __repr__(self) -> str:
        return f"<Product {self.name} pid={self.proc.pid} `{' '.join(self.argv)}`>"

    def stderr(self) -> str:
        return self.proc.read_stderr()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def tail(self) -> str:
        return f"{self!r}\n{self.proc.output_tail(4000)}"

    def wait_running(self, timeout: float = STARTUP_TIMEOUT_S) -> float:
        """Wait for the ``running on ...`` line; return the start-up time [s]."""
        def ready() -> bool:
            if READY_TEXT in self.stderr():
                return True
            if self.proc.poll() is not None:
                raise AssertionError(f"{self.name} exited {self.proc.returncode} before "
                                     f"running\n{self.tail()}")
            return False

        wait_for(ready, timeout, interval=0.2, what=f"{self.name} to print '{READY_TEXT}...'",
                 details=self.tail)
        self.startup_s = time.monotonic() - self.started
        return self.startup_s

    def terminate_and_wait(self, timeout: float = 60.0) -> int:
        """SIGTERM (the user's ``kill``), then the exit status (no SIGKILL fallback)."""
        self.proc.terminate()
        return self.proc.wait(timeout)

    def summary(self) -> dict[str, int]:
        """The integers of the ``stopped: ...`` line (``ticks``, ``overruns``, ``tx_errors``,
        ...; ``worst_exec`` in us)."""
        lines = [line for line in self.stderr().splitlines() if "stopped: " in line]
        assert lines, f"{self.name} printed no 'stopped:' line\n{self.tail()}"
        return {key: int(value) for key, value in _SUMMARY_FIELD.findall(lines[-1])}

    def kill_quietly(self) -> None:
        """Teardown: SIGKILL if still running."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(30.0)


#: candump options of every capture: ``-D`` keeps candump running across ``ip link set vcan0
#: down`` (it exits otherwise), ``-r`` gives its socket 8 MiB so a starved candump does not drop
#: frames, ``-d`` writes ``DROPCOUNT`` lines if it does anyway (:attr:`Capture.dropped`).
CANDUMP_ARGS = ("-D", "-d", "-r", str(8 << 20))


def start_capture(vm: VcanVirtualMachine, path: str | Path, interface: str = "vcan0"
                  ) -> GuestProcess:
    """``candump -L`` :data:`CANDUMP_ARGS` ``interface > path``, once it listens."""
    return start_candump(vm, path, interface, extra_args=CANDUMP_ARGS)


def slot_problems(skipped: dict[str, tuple[int, int]], period_s: float = 0.01) -> list[str]:
    """Programs that skipped more than :data:`REALTIME_MAX_SKIPPED` of their slots;
    ``skipped[name] = (slots skipped, slots in all)``."""
    return [f"{name} skipped {n} of {slots} slots ({n / slots:.1%} > "
            f"{REALTIME_MAX_SKIPPED:.0%}): it does not run its {period_s * 1e3:g} ms period"
            for name, (n, slots) in skipped.items() if n > REALTIME_MAX_SKIPPED * slots]


def require_real_time(problems: list[str]) -> None:
    """Live results are assessable only when the programs ran their period: a program that
    skipped more than :data:`REALTIME_MAX_SKIPPED` of its slots fails the test."""
    assert not problems, "not real time in the VM: " + "; ".join(problems)
