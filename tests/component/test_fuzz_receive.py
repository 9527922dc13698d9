"""Property-based fuzzing of the ECU's receive path (ecu/inputs.py, ecu/app.py).

Arbitrary ``can.Message`` objects — any ID (standard, extended, DBC or not), any DLC and
payload length, remote, error and FD frames, NaN/inf/backward timestamps — mixed with
well-formed E2E frames of the required messages (values anywhere in, and beyond, their DBC
ranges; any counter), bus receive errors and refused sends, over ticks whose time may run
backwards.  The ECU must never raise: every frame is counted in exactly one way, and what it
sends are its own well-formed frames.  Deterministic (``derandomize=True``).
"""

from __future__ import annotations

import collections
import copy

import can
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ecu.app import EcuApp
from ecu.calibration import load_calibration
from ecu.fdi.core import EcuCore
from ecu.frames import OUTPUT_MESSAGES
from ecu.inputs import REQUIRED_SIGNALS, InputReceiver
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH

CODEC = load_database(DEFAULT_DBC_PATH)
DBC_IDS = sorted(CODEC.by_frame_id)
OUTPUT_IDS = frozenset(CODEC[name].frame_id for name in OUTPUT_MESSAGES)
RX_ERROR = "rx-error"          # the bus raises CanError on recv (a link going down)
TX_REFUSED = "tx-refused"      # the bus refuses the next sends (a full queue)
SLOW_OK = [HealthCheck.too_slow, HealthCheck.data_too_large]

timestamps = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.floats(-1e3, 1e3))
frame_ids = st.one_of(st.sampled_from(DBC_IDS), st.integers(0, 0x7FF),
                      st.integers(0, 0x1FFFFFFF), st.integers(-5, 2 ** 32))
raw_messages = st.builds(
    can.Message, timestamp=timestamps, arbitration_id=frame_ids, is_extended_id=st.booleans(),
    is_remote_frame=st.booleans(), is_error_frame=st.booleans(),
    dlc=st.one_of(st.none(), st.integers(0, 15), st.integers(-3, 100)),
    data=st.binary(max_size=64), is_fd=st.booleans(), bitrate_switch=st.booleans())


@st.composite
def good_messages(draw):
    """A well-formed E2E frame of a required message: values in and beyond the DBC range."""
    message = CODEC[draw(st.sampled_from(sorted(REQUIRED_SIGNALS)))]
    values = [draw(st.one_of(
        st.floats(spec.minimum, spec.maximum),
        st.floats(-2 * abs(spec.minimum) - 1, 2 * abs(spec.maximum) + 1),
        st.sampled_from((spec.minimum, spec.maximum, 0.0)))) for spec in message.signals]
    data = message.encode_protected(values, draw(st.integers(0, 14)))
    return can.Message(timestamp=draw(timestamps), arbitration_id=message.frame_id,
                       is_extended_id=False, data=data)


events = st.one_of(raw_messages, good_messages(), st.just(RX_ERROR), st.just(TX_REFUSED))
ticks = st.lists(st.tuples(st.lists(events, max_size=10),
                           st.one_of(st.floats(-1e3, 1e3), st.floats(-1e9, 1e9)),
                           st.integers(1, 3)),
                 min_size=1, max_size=25)


class FuzzBus(can.BusABC):
    """Serves queued messages; raises CanError for RX_ERROR; refuses sends when told."""

    def __init__(self) -> None:
        super().__init__(channel="fuzz")
        self.pending: collections.deque = collections.deque()
        self.sent: list[can.Message] = []
        self.refuse = 0
        self.refused = 0

    def recv(self, timeout=None):
        if not self.pending:
            return None
        item = self.pending.popleft()
        if item == RX_ERROR:
            raise can.CanError("link down")
        return item

    def _recv_internal(self, timeout):
        return self.recv(), False

    def send(self, msg, timeout=None):
        if self.refuse:
            self.refuse -= 1
            self.refused += 1
            raise can.CanError("queue full")
        self.sent.append(msg)


@pytest.fixture(scope="module")
def core():
    return EcuCore(load_calibration())


@settings(max_examples=500, deadline=None, derandomize=True, database=None,
          suppress_health_check=SLOW_OK)
@given(schedule=ticks)
def test_the_ecu_never_raises_and_counts_every_frame(core, schedule):
    bus = FuzzBus()
    app = EcuApp(bus, CODEC, copy.deepcopy(core))
    k = 0
    messages = rx_errors = 0
    for items, t, step in schedule:
        for item in items:
            if item == TX_REFUSED:
                bus.refuse += 3
                continue
            bus.pending.append(item)
            messages += item != RX_ERROR
            rx_errors += item == RX_ERROR
        app.tick(k, t)                      # must not raise, whatever came and whenever
        k += step
        if app.last_inputs.valid:
            event("the core ran on valid inputs")
    left = sum(item != RX_ERROR for item in bus.pending)
    counters = app.receiver.counters
    assert counters.frames == messages - left
    rejected = (counters.error_frames + counters.unknown_ids + counters.not_for_ecu
                + counters.bad_dlc + counters.bad_crc + counters.counter_errors
                + counters.invalid_values)
    assert rejected <= counters.frames
    assert app.rx_errors == rx_errors - sum(item == RX_ERROR for item in bus.pending)
    assert app.tx_errors == bus.refused
    for sent in bus.sent:
        assert sent.arbitration_id in OUTPUT_IDS and len(sent.data) == 8
        assert not (sent.is_extended_id or sent.is_remote_frame or sent.is_error_frame)


@settings(max_examples=1000, deadline=None, derandomize=True, database=None,
          suppress_health_check=SLOW_OK)
@given(frames=st.lists(st.tuples(frame_ids, st.binary(max_size=64),
                                 st.one_of(st.none(), st.integers(-3, 100)),
                                 st.tuples(*[st.booleans()] * 4), st.floats(-1e9, 1e9)),
                       max_size=30))
def test_the_receiver_counts_each_frame_once_in_the_first_rule_it_breaks(frames):
    receiver = InputReceiver(CODEC)
    accepted = 0
    for frame_id, data, dlc, (extended, remote, error, fd), now in frames:
        accepted += receiver.on_frame(frame_id, data, now, dlc=dlc, is_extended=extended,
                                      is_remote=remote, is_error=error, is_fd=fd)
        receiver.inputs(now)
    c = receiver.counters
    assert c.frames == len(frames)
    assert accepted + c.error_frames + c.unknown_ids + c.not_for_ecu + c.bad_dlc + c.bad_crc \
        + c.counter_errors + c.invalid_values == c.frames
    assert c.error_frames == sum(f[3][2] for f in frames)


@st.composite
def driven(draw):
    """Ticks on which every required message arrives well-formed, in sequence (values anywhere
    in their DBC ranges, SideslipValid mostly 1), with junk frames and backward time mixed in."""
    counters = dict.fromkeys(REQUIRED_SIGNALS, 0)
    schedule = []
    for _ in range(draw(st.integers(1, 40))):
        frames = []
        for name in sorted(REQUIRED_SIGNALS):
            if draw(st.integers(0, 19)) == 0:
                continue                                   # a frame lost now and then
            message = CODEC[name]
            values = [draw(st.floats(spec.minimum, spec.maximum)) if spec.name != "SideslipValid"
                      else int(draw(st.integers(0, 9)) > 0) for spec in message.signals]
            counters[name] = (counters[name] + 1) % 15
            frames.append(can.Message(arbitration_id=message.frame_id, is_extended_id=False,
                                      data=message.encode_protected(values, counters[name])))
        frames += draw(st.lists(raw_messages, max_size=2))
        schedule.append((draw(st.permutations(frames)), draw(st.floats(-1e3, 1e3)),
                         draw(st.integers(1, 2))))
    return schedule


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=SLOW_OK)
@given(schedule=driven())
def test_the_core_takes_any_in_range_inputs(core, schedule):
    bus = FuzzBus()
    app = EcuApp(bus, CODEC, copy.deepcopy(core))
    k = 0
    for frames, t, step in schedule:
        bus.pending.extend(frames)
        outputs = app.tick(k, t)
        k += step
        if app.last_inputs.valid:
            event("the core ran on valid inputs")
        assert set(outputs.states) == set(outputs.magnitudes)
