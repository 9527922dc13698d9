"""A bench for the UDS host tests: the real plant and ECU apps (with the diagnostic node) on one
python-can virtual channel, and a tester on the same channel.

* :meth:`Bench.run` ticks plant and ECU in lockstep on a fake clock (deterministic);
* :meth:`Bench.request` is a tester with can-isotp's pure-Python stack driven in the same
  thread: it sends one request, then ticks the bench until the response is complete (lockstep,
  no thread, no real time);
* :meth:`Bench.live` ticks the bench with the real-time runner in a thread, for udsoncan's
  ``Client`` (:meth:`Bench.client`), which has its own threads and real-time timeouts.

The channel name is unique per bench; no network interface of any kind is used.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import dataclasses
import os
import random
import threading
import uuid
from pathlib import Path

import can
import isotp
import udsoncan
from udsoncan.client import Client
from udsoncan.connections import PythonIsoTpConnection

from ecu.app import EcuApp
from ecu.calibration import load_calibration
from ecu.diag import EcuDiagnostics, PersistentState, calibration_document
from ecu.nvmstore import NvmStore
from ecu.fdi.core import EcuCore
from ecu.uds.config import UdsSettings
from ecu.uds.dids import DIDS, Identification
from ecu.udstransport import DrainTransport
from plant.app import PlantApp, plant_requirements
from plant.scenario import load_scenario
from plant.simulator import PlantSimulator
from sbwbus.clock import MonotonicClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.runner import LoopStats, PeriodicRunner

PERIOD_S = 0.01
SECRET = bytes.fromhex("00112233445566778899aabbccddeeff0123")
IDENT = Identification("SBW-TEST-0001", "sbw-fdi 0.1.0", "WVWZZZ1JZXW000001")


def settings() -> UdsSettings:
    return UdsSettings(SECRET, IDENT)


class Bench:
    """Plant + ECU (+ diagnostics) + tester on one virtual channel (module docstring)."""

    def __init__(self, nvm_path: Path | None, scenario: str = "paper-fig8", background_nvm: bool = False,
                 seed: int = 7, cpu_timer=None) -> None:
        self.channel = f"sbw-uds-{os.getpid()}-{uuid.uuid4().hex}"
        self._stack = contextlib.ExitStack()
        bus = lambda: self._stack.enter_context(can.Bus(interface="virtual", channel=self.channel))  # noqa: E731
        self.plant_bus, self.ecu_bus, self.tester_bus = bus(), bus(), bus()
        codec = load_database(DEFAULT_DBC_PATH, require=plant_requirements(False))
        self.calibration = load_calibration().with_period(PERIOD_S)
        self.plant = PlantApp(self.plant_bus, codec, PlantSimulator(load_scenario(scenario)), truth=False)
        self.stats = LoopStats()
        self.app = EcuApp(self.ecu_bus, codec, EcuCore(self.calibration), stats=self.stats,
                          core_factory=lambda: EcuCore(self.calibration))
        self.nvm = NvmStore(nvm_path, background=background_nvm)
        document, source = calibration_document(None)
        self.state = PersistentState(self.nvm.load(), document, source)
        rng = random.Random(seed)
        self.diag = EcuDiagnostics(DrainTransport(settings().addresses, self.app.send_frame), settings(), self.nvm,
                                   self.state, rng=lambda n: bytes(rng.getrandbits(8) for _ in range(n)),
                                   cpu_timer=cpu_timer)
        self.app.attach_diagnostics(self.diag)
        self.k = 0
        self.tester = isotp.TransportLayerLogic(
            self._tester_rx, lambda m: self.tester_bus.send(can.Message(arbitration_id=m.arbitration_id,
                                                                         data=m.data, is_extended_id=False)),
            isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=0x7E8, txid=0x7E0),
            params={"tx_padding": 0xCC, "blocksize": 0, "stmin": 0})
        self.functional = isotp.TransportLayerLogic(
            lambda timeout: None, self.tester.txfn,
            isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=0x7E9, txid=0x7DF), params={"tx_padding": 0xCC})
        self.frames: list[can.Message] = []        # every frame the tester saw

    def _tester_rx(self, timeout: float) -> isotp.CanMessage | None:
        while (message := self.tester_bus.recv(timeout=0)) is not None:
            self.frames.append(message)
            if message.arbitration_id == 0x7E8:
                return isotp.CanMessage(arbitration_id=message.arbitration_id, dlc=message.dlc, data=message.data)
        return None

    def collect(self) -> list[can.Message]:
        """Every frame pending on the tester's bus (kept in :attr:`frames`); return them."""
        new = []
        while (message := self.tester_bus.recv(timeout=0)) is not None:
            new.append(message)
        self.frames.extend(new)
        return new

    def tick(self) -> None:
        """One lockstep period; a background NVM write submitted in it completes before the next
        (lockstep time: a write takes less than a period, whatever the real disk's latency)."""
        self._tick()
        assert self.nvm.wait_idle(30.0), "the NVM writer did not finish within 30 s"

    def _tick(self) -> None:
        t = self.k * PERIOD_S
        self.plant.tick(self.k, t)
        self.app.tick(self.k, t)
        self.k += 1

    def run(self, duration_s: float) -> None:
        """Lockstep for ``duration_s`` [s] of bench time."""
        for _ in range(round(duration_s / PERIOD_S)):
            self.tick()

    def request(self, payload: bytes, functional: bool = False, max_ticks: int = 50) -> list[bytes]:
        """Send one request, tick until a final response is complete (or ``max_ticks``); return
        every response received (NRC 0x78 first when pending)."""
        (self.functional if functional else self.tester).send(bytes(payload))
        self.functional.process()
        responses: list[bytes] = []
        for _ in range(max_ticks):
            self.tester.process()
            self.tick()
            self.tester.process()
            while (response := self.tester.recv()) is not None:
                responses.append(bytes(response))
            if responses and not (responses[-1][0] == 0x7F and responses[-1][2] == 0x78):
                break
        return responses

    @contextlib.contextmanager
    def live(self):
        """Tick the bench in real time on a thread (slot k continues the lockstep's)."""
        stop = threading.Event()
        k0 = self.k

        def tick(k: int, t: float) -> None:
            self.k = k0 + k
            self._tick()

        runner = PeriodicRunner(PERIOD_S, tick, MonotonicClock(), stop, LoopStats())
        thread = threading.Thread(target=runner.run, name="bench-live")
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()

    @contextlib.contextmanager
    def client(self):
        """udsoncan's Client over can-isotp's notifier-based stack on a fourth bus instance."""
        bus = self._stack.enter_context(can.Bus(interface="virtual", channel=self.channel))
        notifier = can.Notifier(bus, [], timeout=0.05)
        stack = isotp.NotifierBasedCanStack(bus, notifier, address=isotp.Address(
            isotp.AddressingMode.Normal_11bits, rxid=0x7E8, txid=0x7E0), params={"tx_padding": 0xCC})
        config = dict(udsoncan.configs.default_client_config)
        config.update({"request_timeout": 10.0, "p2_timeout": 5.0, "p2_star_timeout": 10.0,
                       "use_server_timing": False, "dtc_snapshot_did_size": 2,
                       "data_identifiers": {did: d.layout for did, d in DIDS.items() if not d.layout.startswith("ascii")},
                       "security_algo": lambda level, seed, params: _key(seed)})
        config["data_identifiers"].update({did: udsoncan.AsciiCodec(d.length) for did, d in DIDS.items()
                                           if d.layout.startswith("ascii")})
        try:
            with Client(PythonIsoTpConnection(stack), config=config) as client:
                yield client
        finally:
            notifier.stop()

    def close(self) -> None:
        self.diag.close()
        self._stack.close()


def _key(seed: bytes) -> bytes:
    return hmac.new(SECRET, bytes(seed), hashlib.sha256).digest()[:4]


@dataclasses.dataclass
class Decoded:
    """A response split: positive (sid, body) or negative (sid, nrc)."""

    positive: bool
    sid: int
    data: bytes


def decode(response: bytes) -> Decoded:
    if response[0] == 0x7F:
        return Decoded(False, response[1], response[2:])
    return Decoded(True, response[0] - 0x40, response[1:])
