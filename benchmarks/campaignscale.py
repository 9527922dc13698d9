"""Scaling of ``sbw-campaign``: runs/s at 1 and 2 workers, parallel efficiency, overhead per task.

Usage::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.campaignscale [--runs N] [--batch-size B]
        [--duration S] [--tasks T] [--json FILE]

The campaign: ``yaw-rate-step`` shortened to ``--duration`` seconds at 10 ms, a grid of fault
magnitudes × speeds × seeds, ``--runs`` runs in all, run through the real engine
(:func:`sbwsim.campaignrun.execute`: batches of ``--batch-size``, a Parquet partition written
per batch, the driver's window of tasks in flight) into a temporary store.

* ``this process``: the same runs without Dask (``--workers 0``): the single-core reference;
* ``1 worker`` / ``2 workers``: a loopback ``LocalCluster`` (:func:`sbwsim.campaigncluster
  .campaign_client`).  Each worker first runs one warm-up batch (imports, numba's cached
  kernels, the ECU's speed tables) so the timed part is the steady state a long campaign sees;
  the cluster's start-up is reported on its own;
* parallel efficiency = rate(2 workers) / (2 × rate(1 worker));
* scheduler overhead per task: ``--tasks`` empty batches (``run_batch([])``) through the same
  client with the engine's window, wall time / tasks -- the round trip of a task through
  scheduler, worker and back to the driver, which a batch of B runs shares B ways.

Wall times are the driver's ``time.perf_counter``; on a shared machine, state the load
(``uptime``) next to the numbers: another user's process on one of the two cores halves the
2-worker rate.
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import json
import math
import os
import platform
import tempfile
import time
from pathlib import Path

from sbwbus.shell import OneLineArgumentParser, positive_int, positive_seconds, run_main
from sbwsim.campaigncluster import campaign_client
from sbwsim.campaignrun import execute, run_batch
from sbwsim.campaignspec import RunSpec, expand, parse_campaign
from sbwsim.campaignstore import CampaignStore

PROG = "python -m benchmarks.campaignscale"

CAMPAIGN = """\
[campaign]
name = "scale"
replicates = {replicates}
batch_size = {batch}
[base]
scenario = "yaw-rate-step"
duration_s = {duration}
[grid]
fault_magnitude = [0.01, 0.02, 0.03, 0.04]
speed_m_s = [5.0, 7.0, 9.0, 11.0]
fault_onset_s = [{onset}]
"""


def campaign_specs(runs: int, batch_size: int, duration_s: float) -> list[RunSpec]:
    """At least ``runs`` specs of the benchmark campaign (16 cells × seeds)."""
    import tomllib

    text = CAMPAIGN.format(replicates=math.ceil(runs / 16), batch=batch_size, duration=duration_s,
                           onset=duration_s / 3)
    return expand(parse_campaign(tomllib.loads(text), "<benchmark>", Path.cwd()))[:runs]


def _cpu_s(client) -> float:
    """CPU time [s] used so far: by the workers' processes, or by this one without a client."""
    if client is None:
        return time.process_time()
    return sum(client.run(time.process_time).values())


def _timed(specs: list[RunSpec], batch_size: int, client, repeat: int) -> tuple[float, float, float]:
    """(best wall time, CPU time of that repetition, this process's CPU time in it) over ``repeat`` repetitions [s].

    This process's CPU time is the driver's: with a ``LocalCluster`` it holds the scheduler and
    the nannies too (every thread of the process counts).
    """
    best = (math.inf, math.inf, math.inf)
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="sbw-scale-") as directory:
            store = CampaignStore.open(Path(directory), {"digest": "benchmark"}, resume=False)
            cpu = _cpu_s(client)
            driver = time.process_time()
            started = time.perf_counter()
            execute(specs, store, batch_size, client)
            wall = time.perf_counter() - started
            best = min(best, (wall, _cpu_s(client) - cpu, time.process_time() - driver))
    return best


def _warm(client, specs: list[RunSpec]) -> None:
    """One small batch on every worker (imports, kernels, speed tables)."""
    payload = [(spec.run_id, spec.body) for spec in specs[:2]]
    workers = list(client.nthreads())
    futures = [client.submit(run_batch, payload, workers=[worker], pure=False, allow_other_workers=False)
               for worker in workers]
    client.gather(futures)


def overhead_per_task(client, tasks: int) -> float:
    """Wall time per empty task through the engine's window of tasks in flight [s]."""
    from distributed import as_completed

    window = max(2, 2 * sum(client.nthreads().values()))
    started = time.perf_counter()
    submitted = [client.submit(run_batch, [], pure=False) for _ in range(min(window, tasks))]
    queue = as_completed(submitted)
    left = tasks - len(submitted)
    for future in queue:
        future.result()
        if left:
            queue.add(client.submit(run_batch, [], pure=False))
            left -= 1
    return (time.perf_counter() - started) / tasks


def measure(runs: int, batch_size: int, duration_s: float, tasks: int, repeat: int = 3) -> dict:
    """Every number of the table (see the module docstring)."""
    load_before = os.getloadavg()
    specs = campaign_specs(runs, batch_size, duration_s)
    warm = campaign_specs(2, batch_size, duration_s / 2)
    run_batch([(spec.run_id, spec.body) for spec in warm])            # this process, warm
    result = {"runs": len(specs), "batch_size": batch_size, "duration_s": duration_s, "repeat": repeat}
    result["serial_s"], result["cpu_serial_s"], _ = _timed(specs, batch_size, None, repeat)
    for workers in (1, 2):
        started = time.perf_counter()
        with campaign_client(workers) as client:
            result[f"startup_{workers}_s"] = time.perf_counter() - started
            _warm(client, warm)
            result[f"wall_{workers}_s"], result[f"cpu_{workers}_s"], result[f"driver_cpu_{workers}_s"] = _timed(
                specs, batch_size, client, repeat)
            result[f"overhead_{workers}_s"] = overhead_per_task(client, tasks)
    result["rate_serial"] = len(specs) / result["serial_s"]
    result["rate_1"] = len(specs) / result["wall_1_s"]
    result["rate_2"] = len(specs) / result["wall_2_s"]
    result["efficiency_2"] = result["rate_2"] / (2 * result["rate_1"])
    result["load_before"] = load_before
    result["load_average"] = os.getloadavg()
    result["machine"] = {"platform": platform.platform(), "python": platform.python_version(),
                         "cpu_count": os.cpu_count()}
    return result


def table(result: dict) -> str:
    """The result as the text table of docs/campaign-scaling.md."""
    n, b = result["runs"], result["batch_size"]
    tasks = math.ceil(n / b)
    rows = [("backend", "wall [s]", "runs/s", "vs 1 worker", "CPU ms/run", "driver CPU ms/run", "start-up [s]",
             "overhead/task [ms]"),
            ("this process (no Dask)", f"{result['serial_s']:.2f}", f"{result['rate_serial']:.2f}",
             f"{result['rate_serial'] / result['rate_1']:.2f}", f"{1000 * result['cpu_serial_s'] / n:.1f}", "-", "-",
             "-")]
    for workers in (1, 2):
        driver = result.get(f"driver_cpu_{workers}_s")          # absent in a JSON of an older version
        rows.append((f"LocalCluster, {workers} worker{'s' if workers > 1 else ''}",
                     f"{result[f'wall_{workers}_s']:.2f}", f"{result[f'rate_{workers}']:.2f}",
                     f"{result[f'rate_{workers}'] / result['rate_1']:.2f}",
                     f"{1000 * result[f'cpu_{workers}_s'] / n:.1f}", "-" if driver is None else f"{1000 * driver / n:.2f}",
                     f"{result[f'startup_{workers}_s']:.2f}", f"{1000 * result[f'overhead_{workers}_s']:.2f}"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
    per_run = result["wall_1_s"] / n
    lines += ["", f"best of {result['repeat']} repetitions; CPU ms/run: the workers' (or this process's) CPU time "
                  f"per run in that repetition",
              f"{n} runs of {result['duration_s']:g} s at 10 ms in {tasks} tasks of {b} runs; "
                  f"parallel efficiency at 2 workers: {100 * result['efficiency_2']:.1f} %",
              f"scheduler overhead per task {1000 * result['overhead_1_s']:.2f} ms (1 worker), "
              f"{1000 * result['overhead_2_s']:.2f} ms (2 workers) against {1000 * per_run * b:.0f} ms of "
              f"work per task ({100 * result['overhead_1_s'] / (per_run * b):.2f} %)",
              f"load average (1, 5, 15 min) before: {', '.join(f'{v:.2f}' for v in result['load_before'])}; "
              f"after: {', '.join(f'{v:.2f}' for v in result['load_average'])} on "
              f"{result['machine']['cpu_count']} CPUs"]
    return "\n".join(lines)


def estimate(result: dict, runs: float = 1e6) -> list[str]:
    """Wall-time estimates for ``runs`` runs of this kind from the measured steady-state rates."""
    per_core = result["rate_1"]
    lines = []
    for cores, where in ((2, "this machine (2 workers)"), (64, "one 64-core node"), (512, "8 nodes x 64 cores")):
        efficiency = result["efficiency_2"] if cores == 2 else min(result["efficiency_2"], 0.95)
        hours = runs / (per_core * cores * efficiency) / 3600.0
        shown = f"{hours:.1f} h" if hours >= 1 else f"{60 * hours:.0f} min"
        lines.append(f"| {where} | {cores} | {100 * efficiency:.0f} % | {shown} |")
    return lines


def document(result: dict, command: str) -> str:
    """docs/campaign-scaling.md from a measured ``result``."""
    n, b = result["runs"], result["batch_size"]
    per_run = result["wall_1_s"] / n
    return "\n".join([
        "# Campaign scaling (measured)", "",
        f"Measured with `{command}` on {result['machine']['platform']}, Python "
        f"{result['machine']['python']}, {result['machine']['cpu_count']} CPUs. Load average (1, 5, 15 min) "
        f"before the run {', '.join(f'{v:.2f}' for v in result['load_before'])}, after it "
        f"{', '.join(f'{v:.2f}' for v in result['load_average'])}: the machine is shared, and a load above "
        "the number of cores means the workers waited for a core some of the time (the 2-worker rate and "
        "the efficiency are then lower bounds of what an idle machine gives).", "",
        f"The campaign: `yaw-rate-step` shortened to {result['duration_s']:g} s at 10 ms, {n} runs (4 fault "
        f"magnitudes x 4 speeds x seeds), batches of {b} runs, through the real engine (a Parquet "
        "partition written per batch). Each worker ran a warm-up batch first (imports, numba's cached "
        "kernels, the speed tables), so the rates are the steady state of a long campaign; the cluster's "
        "start-up is listed on its own.", "",
        "```", table(result), "```", "",
        "* **runs/s** = runs / wall time of the campaign on that backend (best of the repetitions); "
        "*vs 1 worker* is the speed-up. **CPU ms/run** is the CPU time the workers (or this process) spent "
        "per run: equal CPU per run at 1 and 2 workers means the engine adds no per-run cost, and a lower "
        "wall-time efficiency is time spent waiting for a core that another process held.",
        "* **driver CPU ms/run**: the CPU time of this process (the driver, and with a `LocalCluster` its "
        "scheduler and nannies) per run. On 2 cores with 2 workers it is taken from the runs. Most of it "
        "is Dask's periodic work, not the campaign's: an idle 2-worker cluster with Dask's defaults cost "
        "58 ms/s of CPU in the driver and 26 ms/s in each worker (the 20-ms event-loop health check of every "
        "server, the 0.1-s memory monitors, the 0.5-s system monitor); `sbwsim.campaigncluster."
        "CLUSTER_SETTINGS` brings it to about 12 and 5 ms/s. The campaign's own work in the driver (the "
        "Parquet partition of each batch, the progress line) is below 0.5 ms per run, and a task's payload "
        "is small (1.7 kB of specs for 16 runs, 1.2 kB of record JSON per run back).",
        "* **parallel efficiency** = rate(2 workers) / (2 x rate(1 worker)).",
        "* **overhead/task**: wall time per empty task (`run_batch([])`) pushed through the same client "
        "with the engine's window of tasks in flight: submit, schedule, run, return the result to the "
        f"driver. A task of {b} runs carries {1000 * per_run * b:.0f} ms of work, so the scheduler's share "
        f"is {100 * result['overhead_1_s'] / (per_run * b):.2f} % at this batch size; batches of tens of "
        "runs keep it below 1 % as long as a run takes more than a few milliseconds.",
        "* **this process** runs the same batches without Dask (`--workers 0`), measured first; its "
        "CPU time per run against the workers' tells extra work from contention (the same code runs in "
        "both).", "",
        "## Wall time of 10^6 runs", "",
        f"From the measured single-worker rate ({result['rate_1']:.2f} runs/s per core for these "
        f"{result['duration_s']:g}-s runs at 10 ms) and the measured 2-worker efficiency (capped at 95 % "
        "for a larger cluster, where the driver and scheduler are on their own core):", "",
        "| where | cores | efficiency | 10^6 runs |", "|---|---|---|---|", *estimate(result), "",
        "A run's cost scales with its simulated time over its period: a 60-s drive at 10 ms costs about "
        f"{60 / result['duration_s']:g} x these runs, the same drive at 1 ms about ten times more. At "
        "10^6 runs use batches of 64 or more (about 16 000 partitions), and note the driver holds the "
        "expanded specs in memory (one scenario table per cell, shared by its seeds and periods).", ""])


def build_parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=positive_int, default=192, help="runs per backend (default 192)")
    parser.add_argument("--batch-size", type=positive_int, default=16, help="runs per task (default 16)")
    parser.add_argument("--duration", type=positive_seconds, default=10.0, help="scenario duration [s] (default 10)")
    parser.add_argument("--tasks", type=positive_int, default=400, help="empty tasks for the overhead (default 400)")
    parser.add_argument("--repeat", type=positive_int, default=3,
                        help="repetitions per backend, best kept (default 3)")
    parser.add_argument("--json", type=Path, help="write the numbers here")
    parser.add_argument("--doc", type=Path, help="write the markdown page (docs/campaign-scaling.md) here")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point: measure, print the table, optionally write JSON."""
    return run_main(PROG, build_parser, _main, argv)


def _main(args: argparse.Namespace, argv: list[str]) -> int:
    result = measure(args.runs, args.batch_size, args.duration, args.tasks, args.repeat)
    print(table(result))
    if args.doc:
        command = f"{PROG} " + " ".join(argv)
        args.doc.write_text(document(result, command.strip()))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
