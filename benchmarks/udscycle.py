"""What the UDS diagnostic node adds to the ECU's period: ``python -m benchmarks.udscycle``.

The ECU app with its diagnostic node (:mod:`ecu.diag`, can-isotp's pure-Python transport fed from
the drain, the NVM writer thread on a temporary file, status changes rate-limited to 1 s) on a
python-can virtual channel, in lockstep on a fake clock; the recorded frames of the plant
(``benchmarks.buscycle.record_frames``, paper-fig9-11, E2E-protected) are sent onto the channel
before each tick, outside the timed region.  Timed per tick, after 3 s of settling:

* **tick**: ``EcuApp.tick`` with the node; the same recorded frames through an app *without*
  the node on its own channel, interleaved tick by tick, give the baseline;
* **step**: the node's own part, :meth:`ecu.diag.EcuDiagnostics.step` (fault memory, transport,
  server, commit scheduling), timed inside the tick.

Three loads: ``idle`` (no tester), ``tester`` (a tester on the channel -- can-isotp's stack
driven between the ticks -- with one request every period in a cycle of 19 02 FF (a
multi-frame response), 22 with five live DIDs, 19 04 snapshot, 3E 00), ``burst`` (the tester's
``14 FF FF FF`` every 10th period: a commit and an fsync on the writer thread each time).

Prints one line per load and quantity (median, p99, max in µs) and the share of the 10 ms
period the node's worst step takes.
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
import uuid
from pathlib import Path

import can
import isotp

from benchmarks.buscycle import record_frames
from benchmarks.timing import sample_statistics
from ecu.app import EcuApp
from ecu.calibration import load_calibration
from ecu.diag import EcuDiagnostics, PersistentState, calibration_document
from ecu.nvmstore import NvmStore
from ecu.fdi.core import EcuCore
from ecu.uds.config import UdsSettings
from ecu.udstransport import DrainTransport
from plant.app import plant_requirements
from sbwbus.clock import FakeClock
from sbwbus.codec import load_database
from sbwbus.dbc import DEFAULT_DBC_PATH
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main

PROG = "python -m benchmarks.udscycle"
PERIOD_S = 0.01
REQUESTS = (b"\x19\x02\xff", b"\x22\x01\x00\x01\x02\x01\x10\x01\x13\x01\x14",
            b"\x19\x04\x5a\x03\x92\x01", b"\x3e\x00")


class _TimedStep:
    """Wraps the node's ``step`` and keeps its duration [ns]."""

    def __init__(self, step) -> None:
        self._step = step
        self.last_ns = 0

    def __call__(self, *args) -> None:
        begin = time.perf_counter_ns()
        self._step(*args)
        self.last_ns = time.perf_counter_ns() - begin


def run(load: str, ticks: int, template: EcuCore, codec, frames, directory: Path) -> dict[str, dict]:
    """Time ``ticks`` ticks under ``load``; return the statistics of tick, baseline and step."""
    channel, plain_channel = f"bench-uds-{uuid.uuid4().hex}", f"bench-uds-plain-{uuid.uuid4().hex}"
    buses = [can.Bus(interface="virtual", channel=c) for c in (channel, channel, plain_channel, plain_channel)]
    peer, ecu_bus, plain_peer, plain_bus = buses
    app = EcuApp(ecu_bus, codec, copy.deepcopy(template))
    plain = EcuApp(plain_bus, codec, copy.deepcopy(template))
    nvm = NvmStore(directory / f"{load}.bin", background=True)
    document, source = calibration_document(None)
    settings = UdsSettings(bytes(range(16)))
    diag = EcuDiagnostics(DrainTransport(settings.addresses, app.send_frame), settings, nvm,
                          PersistentState(nvm.load(), document, source))
    app.attach_diagnostics(diag)
    timed = _TimedStep(diag.step)
    diag.step = timed

    def tester_rx(timeout: float):
        while (message := peer.recv(timeout=0)) is not None:
            if message.arbitration_id == 0x7E8:
                return isotp.CanMessage(arbitration_id=0x7E8, dlc=message.dlc, data=message.data)
        return None

    tester = isotp.TransportLayerLogic(
        tester_rx, lambda m: peer.send(can.Message(arbitration_id=m.arbitration_id, data=m.data,
                                                   is_extended_id=False)),
        isotp.Address(isotp.AddressingMode.Normal_11bits, rxid=0x7E8, txid=0x7E0),
        params={"tx_padding": 0xCC, "blocksize": 0})
    settle = round(3.0 / PERIOD_S)
    clock = FakeClock()
    tick_ns, plain_ns, step_ns = [], [], []
    answered = 0
    try:
        for k, batch in enumerate(frames[:settle + ticks]):
            timing = k >= settle
            if timing and load != "idle" and not tester.transmitting():
                request = b"\x14\xff\xff\xff" if load == "burst" and k % 10 == 0 else REQUESTS[k % len(REQUESTS)]
                tester.send(request)
            tester.process()
            for message in batch:
                peer.send(message)
                plain_peer.send(message)
            clock.set(k * PERIOD_S)
            begin = time.perf_counter_ns()
            app.tick(k, clock.now())
            middle = time.perf_counter_ns()
            plain.tick(k, clock.now())
            end = time.perf_counter_ns()
            tester.process()
            while tester.recv() is not None:
                answered += 1
            while plain_peer.recv(timeout=0) is not None:
                pass
            if timing:
                tick_ns.append(middle - begin)
                plain_ns.append(end - middle)
                step_ns.append(timed.last_ns)
    finally:
        diag.close()
        for bus in buses:
            bus.shutdown()
    return {"tick": sample_statistics(tick_ns), "baseline": sample_statistics(plain_ns),
            "step": sample_statistics(step_ns), "answered": answered, "writes": nvm.writes}


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=positive_int, default=2000, help="timed ticks per load (default %(default)s)")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    codec = load_database(DEFAULT_DBC_PATH, require=plant_requirements(False))
    template = EcuCore(load_calibration().with_period(PERIOD_S))
    frames = record_frames(codec, PERIOD_S, args.ticks + round(3.0 / PERIOD_S))
    with tempfile.TemporaryDirectory() as directory:
        for load in ("idle", "tester", "burst"):
            result = run(load, args.ticks, template, codec, frames, Path(directory))
            for name in ("tick", "baseline", "step"):
                s = result[name]
                print(f"{load:6s} {name:8s} median {s['median']:8.1f} us  p99 {s['p99']:8.1f} us  "
                      f"max {s['max']:8.1f} us  (n={s['samples']})")
            added = result["tick"]["median"] - result["baseline"]["median"]
            print(f"{load:6s} added to the tick (median, with - without node): {added:.1f} us; worst step "
                  f"{result['step']['max']:.0f} us = {result['step']['max'] / (PERIOD_S * 1e6) * 100:.1f} % "
                  f"of the period; responses {result['answered']}, NVM writes {result['writes']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
