"""Start-up of ``sbw-ecu``: imports, speed tables cold and warm, process start -> first output frame.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.startup [--runs N] [--json FILE]

Every number is from fresh processes (``sys.executable``, the environment of the caller with
``OPENBLAS_NUM_THREADS=1``), median and minimum over ``--runs``:

* ``python -c pass``: the interpreter alone;
* ``import ecu.cli``: wall time of the import in the process, and the cumulative time
  ``python -X importtime`` gives it;
* ``import numba`` alone, and ``import scipy.linalg`` after ``ecu.cli`` (needed by the table
  build, and by numba's BLAS/LAPACK bindings once the compiled kernels load);
* the speed tables: built with no cache (SciPy's import included, and without it) and loaded
  from a warm cache (:func:`ecu.tablecache.load_or_build`: key, read, checks);
* the first ``EcuCore`` of a process on loaded tables: the compiled kernels loaded from numba's
  cache and run once (its warm-up), SciPy's import included;
* end to end: ``sbw-ecu -i socketcand`` spawned against a minimal socketcand server on
  127.0.0.1 in this process (python-can's ``virtual`` bus does not cross processes; SocketCAN is
  not in this kernel).  The clock starts just before the spawn and stops when the first
  ``< send ... >`` of the ECU arrives on the socket: a real output frame, seen by another
  process.  Cold: ``--no-table-cache``; first run: an empty cache directory (build and write);
  warm: the populated directory.  Beside the wall time, the CPU time (user + system) of the
  whole ECU process: on a machine shared with other work the wall time includes waiting for a
  core, the CPU time does not (it bounds the wall time of an idle machine from below).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from sbwbus.shell import OneLineArgumentParser, positive_int, run_main

PROG = "python -m benchmarks.startup"
#: Budget of the issue: process start -> first output frame, natively, import included [s].
TARGET_S = 1.0


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["OPENBLAS_NUM_THREADS"] = "1"
    return env


def _python(code: str, timeout: float = 300.0) -> str:
    """Run ``code`` in a fresh interpreter; return its stdout."""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=_env(),
                          timeout=timeout, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark child failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
    return done.stdout


def _seconds(code: str) -> float:
    """``code`` must print one float (seconds) as its last line."""
    return float(_python(code).strip().splitlines()[-1])


def interpreter_start() -> float:
    start = time.perf_counter()
    _python("pass")
    return time.perf_counter() - start


def import_wall() -> float:
    return _seconds("import time; t = time.perf_counter(); import ecu.cli; print(time.perf_counter() - t)")


def import_importtime() -> float:
    """Cumulative µs that ``-X importtime`` reports for ``ecu.cli``, in seconds."""
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", "import ecu.cli"], capture_output=True,
                          text=True, env=_env(), timeout=300, check=True)
    for line in done.stderr.splitlines():
        match = re.match(r"import time:\s+\d+ \|\s+(\d+) \| ecu\.cli$", line)
        if match:
            return int(match.group(1)) * 1e-6
    raise RuntimeError("no 'ecu.cli' line in the -X importtime output")


def import_after_cli(module: str) -> float:
    return _seconds(f"import ecu.cli, time; t = time.perf_counter(); import {module}; "
                    f"print(time.perf_counter() - t)")


def import_alone(module: str) -> float:
    return _seconds(f"import time; t = time.perf_counter(); import {module}; print(time.perf_counter() - t)")


def first_core(cache_dir: Path) -> float:
    return _seconds("import ecu.cli, time; from pathlib import Path; from ecu.calibration import load_calibration; "
                    "from ecu.fdi.core import EcuCore; from ecu.tablecache import load_or_build; "
                    f"c = load_calibration(); r = load_or_build(c, Path({str(cache_dir)!r})); assert r.loaded, r; "
                    "t = time.perf_counter(); EcuCore(c, tables=r.tables); print(time.perf_counter() - t)")


def imported_by_cli() -> list[str]:
    out = _python("import ecu.cli, json, sys; print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & "
                  "{'scipy', 'numba', 'matplotlib'})))")
    return json.loads(out.strip().splitlines()[-1])


def build_cold(with_scipy_import: bool) -> float:
    pre = "" if with_scipy_import else "import scipy.linalg; "
    return _seconds("import ecu.cli, time; from ecu.calibration import load_calibration; "
                    "from ecu.fdi.tables import build_speed_tables; c = load_calibration(); " + pre +
                    "t = time.perf_counter(); build_speed_tables(c); print(time.perf_counter() - t)")


def load_warm(cache_dir: Path) -> float:
    return _seconds("import ecu.cli, time; from pathlib import Path; from ecu.calibration import load_calibration; "
                    "from ecu.tablecache import load_or_build; c = load_calibration(); t = time.perf_counter(); "
                    f"r = load_or_build(c, Path({str(cache_dir)!r})); assert r.loaded, r; "
                    "print(time.perf_counter() - t)")


class SocketcandStub:
    """The part of a socketcand server that python-can's ``socketcand`` bus talks to, on loopback.

    Accepts one client, answers the handshake (``< hi >``, ``< open CH >``, ``< rawmode >``) and
    stamps the first ``< send ... >`` it receives.
    """

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(120.0)
        self.port = self.server.getsockname()[1]
        self.first_frame_at: float | None = None
        self.first_frame = ""
        self.error: str | None = None
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            connection, _ = self.server.accept()
        except OSError as error:                 # timeout or closed: reported by the caller
            self.error = f"no connection: {error}"
            return
        with connection:
            connection.settimeout(120.0)
            try:
                connection.sendall(b"< hi >")
                for reply in (b"< ok >", b"< ok >"):   # to "< open CH >", then "< rawmode >"
                    connection.recv(256)
                    connection.sendall(reply)
                buffer = b""
                while b"< send " not in buffer:
                    chunk = connection.recv(4096)
                    if not chunk:
                        self.error = "the ECU closed the connection before sending a frame"
                        return
                    buffer += chunk
                self.first_frame_at = time.perf_counter()
                start = buffer.index(b"< send ")
                self.first_frame = buffer[start:buffer.index(b">", start) + 1].decode("ascii", "replace")
                while connection.recv(4096):           # drain until the ECU exits
                    pass
            except OSError as error:
                self.error = f"socket error: {error}"

    def close(self) -> None:
        self.server.close()
        self.thread.join(timeout=10.0)


def _sbw_ecu() -> list[str]:
    """The installed ``sbw-ecu`` console script beside this interpreter, else ``python -m ecu.cli``."""
    script = Path(sys.executable).parent / "sbw-ecu"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "ecu.cli"]


def first_frame(cache_flags: list[str]) -> tuple[float, str, float]:
    """Spawn ``sbw-ecu`` on the stub: seconds from just before the spawn to its first frame, the
    frame, and the CPU seconds (user + system) of the whole ECU process (its 5 ticks and exit
    included): on a loaded machine the wall time waits for a core, the CPU time does not."""
    stub = SocketcandStub()
    command = [*_sbw_ecu(), "-i", "socketcand", "-c", "can0", "--bus-kwargs", "host=127.0.0.1", f"port={stub.port}",
               "--duration", "0.05", *cache_flags]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=_env())
    try:
        _, err = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        stub.close()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if process.returncode != 0 or stub.first_frame_at is None:
        raise RuntimeError(f"sbw-ecu exit {process.returncode}, stub: {stub.error}; stderr: {err.strip()[-1500:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return stub.first_frame_at - start, stub.first_frame, cpu


def _stats(samples: list[float]) -> dict:
    return {"median_s": statistics.median(samples), "min_s": min(samples), "runs": len(samples),
            "samples_s": samples}


def run(runs: int, progress=print) -> list[dict]:
    """Every measurement, ``runs`` times each; a list of rows."""
    rows = []

    def row(name: str, command: str, measure, cpu: list[float] | None = None) -> None:
        samples = [measure() for _ in range(runs)]
        rows.append({"measurement": name, "command": command, **_stats(samples)})
        if cpu:
            rows[-1]["cpu_median_s"] = statistics.median(cpu[-runs:])
        progress(f"  {name}: median {statistics.median(samples) * 1e3:.0f} ms")

    py = "python"
    row("interpreter start", f"{py} -c pass", interpreter_start)
    row("import ecu.cli (wall)", f"{py} -c 'import ecu.cli' (perf_counter around the import)", import_wall)
    row("import ecu.cli (-X importtime)", f"{py} -X importtime -c 'import ecu.cli'", import_importtime)
    row("import numba alone", f"{py} -c 'import numba'", lambda: import_alone("numba"))
    row("import scipy.linalg after ecu.cli", "table build; numba's BLAS", lambda: import_after_cli("scipy.linalg"))
    row("tables build, cold (SciPy import included)", "ecu.fdi.tables.build_speed_tables",
        lambda: build_cold(True))
    row("tables build, SciPy already imported", "ecu.fdi.tables.build_speed_tables", lambda: build_cold(False))
    with tempfile.TemporaryDirectory(prefix="sbw-startup-") as scratch:
        warm_dir = Path(scratch) / "warm"
        first_frame(["--table-cache", str(warm_dir)])               # populate
        row("tables load, warm cache", "ecu.tablecache.load_or_build", lambda: load_warm(warm_dir))
        row("first EcuCore on loaded tables", "EcuCore(c, tables=...): kernels + warm-up",
            lambda: first_core(warm_dir))
        frames: list[str] = []
        cpu: list[float] = []

        def timed(flags):
            def measure():
                seconds, frame, cpu_seconds = first_frame(flags())
                frames.append(frame)
                cpu.append(cpu_seconds)
                return seconds
            return measure

        row("start -> first frame, no cache", "sbw-ecu -i socketcand ... --no-table-cache",
            timed(lambda: ["--no-table-cache"]), cpu)
        counter = iter(range(10**6))
        row("start -> first frame, empty cache (build + write)", "sbw-ecu -i socketcand ... --table-cache EMPTY",
            timed(lambda: ["--table-cache", str(Path(scratch) / f"empty-{next(counter)}")]), cpu)
        row("start -> first frame, warm cache", "sbw-ecu -i socketcand ... --table-cache WARM",
            timed(lambda: ["--table-cache", str(warm_dir)]), cpu)
    rows.append({"measurement": "modules of ecu.cli among scipy/numba/matplotlib", "command": "sys.modules",
                 "value": imported_by_cli(), "first_frame": frames[-1]})
    return rows


def format_table(rows: list[dict]) -> str:
    lines = [f"{'measurement':52} {'median':>9} {'min':>9} {'runs':>4}  command"]
    for r in rows:
        if "median_s" in r:
            cpu = f" (process CPU {r['cpu_median_s'] * 1e3:.0f} ms)" if "cpu_median_s" in r else ""
            lines.append(f"{r['measurement']:52} {r['median_s'] * 1e3:7.0f}ms {r['min_s'] * 1e3:7.0f}ms "
                         f"{r['runs']:4d}  {r['command']}{cpu}")
        else:
            lines.append(f"{r['measurement']:52} {str(r['value']):>24}  first frame seen: {r['first_frame']}")
    warm = next(r for r in rows if r["measurement"] == "start -> first frame, warm cache")
    verdict = "PASS" if warm["median_s"] <= TARGET_S else "FAIL"
    lines.append(f"target: start -> first frame with a warm cache <= {TARGET_S:g} s: {verdict} "
                 f"(median {warm['median_s']:.3f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    return "\n".join(lines)


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=5, help="repetitions of every measurement (default 5)")
    parser.add_argument("--json", type=Path, metavar="FILE", help="also write the rows as JSON")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    print(f"sbw-ecu start-up, {args.runs} runs each ({sys.executable}):", file=sys.stderr)
    rows = run(args.runs, progress=lambda text: print(text, file=sys.stderr))
    print(format_table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
