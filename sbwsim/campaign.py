"""``sbw-campaign CAMPAIGN.toml [--out DIR] [--workers N | --scheduler tcp://HOST:PORT] [--resume]``.

Expands the campaign file (:mod:`sbwsim.campaignspec`) into run specs, runs them in batches on
a loopback-only Dask ``LocalCluster`` of N worker processes (default: one per core), on the
scheduler given by ``--scheduler``, or in this process (``--workers 0``), and writes every
finished batch to ``DIR/runs/`` as a Parquet partition (:mod:`sbwsim.campaignstore`).
``--resume`` runs only the runs no partition holds.  At the end it writes ``DIR/report/``
(:mod:`sbwsim.campaignreport`): ``report.md``, ``cells.json`` and the PNG plots.  Progress
(runs done, rate, ETA) goes to stderr, one summary line to stdout.

Exit status: 0 done; 1 a batch failed on every retry; 2 bad campaign file, flag or ``--out``
(naming the file or flag, the key and the value); 3 the scheduler cannot be reached: each one
line ``sbw-campaign: error: ...`` on stderr (:func:`sbwbus.shell.run_main`).
"""

from __future__ import annotations

from sbwbus.blas import limit_threads

limit_threads()  # before numpy: one BLAS thread (see sbwbus.blas)

import argparse
import os
import sys
import time
from pathlib import Path

from distributed import KilledWorker

from sbwbus.errors import ConfigError, SbwError
from sbwbus.shell import OneLineArgumentParser, positive_int, run_main
from sbwsim.campaigncluster import ClusterError, campaign_client, check_scheduler_address, describe
from sbwsim.campaignreport import write_report
from sbwsim.campaignrun import Progress, execute
from sbwsim.campaignspec import Campaign, RunSpec, expand, load_campaign, specs_digest
from sbwsim.campaignstore import CampaignStore
from sbwsim.cli import check_period


PROG = "sbw-campaign"


class BatchFailed(SbwError):
    """A batch of runs failed on every retry (its workers died; CLI exit 1)."""


def worker_count(text: str) -> int:
    """argparse type: an integer >= 0 (0: run in this process)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be an integer >= 0")
    return value


def build_parser() -> argparse.ArgumentParser:
    """Return the ``sbw-campaign`` argument parser."""
    parser = OneLineArgumentParser(prog=PROG, description="Run a fault-injection campaign on Dask.")
    parser.add_argument("campaign", type=Path, metavar="CAMPAIGN.toml", help="campaign file")
    parser.add_argument("--out", type=Path, metavar="DIR", help="result store (default out/campaign-<name>)")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--workers", type=worker_count, metavar="N",
                       help="local worker processes on 127.0.0.1 (default: CPU count; 0: this process)")
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="connect to a running Dask scheduler")
    parser.add_argument("--resume", action="store_true", help="skip the runs DIR already holds")
    parser.add_argument("--quick", action="store_true", help="the campaign's [quick] variant")
    parser.add_argument("--batch-size", type=positive_int, metavar="N", help="runs per task (default: the file's)")
    parser.add_argument("--dashboard", action="store_true", help="serve the local cluster's dashboard on 127.0.0.1")
    parser.add_argument("--no-report", dest="report", action="store_false", help="skip DIR/report")
    return parser


def check_periods(campaign: Campaign) -> None:
    """Build the ECU core once per period so that a rejected period names the campaign file."""
    for index, period in enumerate(campaign.periods_s):
        try:
            check_period(period, flag="campaign.periods_s")
        except ConfigError as error:
            raise ConfigError(f"campaign.periods_s[{index}] = {period!r}: {error.message}", campaign.source) from None


def manifest(campaign: Campaign, specs: list[RunSpec]) -> dict:
    """What ``DIR/campaign.json`` records of the campaign."""
    return {"name": campaign.name, "file": campaign.source, "digest": specs_digest(specs), "runs": len(specs),
            "axes": list(campaign.axes), "periods_s": list(campaign.periods_s), "replicates": campaign.replicates}


def prepare(args: argparse.Namespace) -> tuple[Campaign, list[RunSpec], CampaignStore]:
    """Load, validate and expand the campaign and open its store (ConfigError on any problem)."""
    campaign = load_campaign(args.campaign)
    if args.quick:
        campaign = campaign.with_quick()
    check_periods(campaign)
    specs = expand(campaign)
    out = args.out or Path("out") / f"campaign-{campaign.name}"
    store = CampaignStore.open(out, manifest(campaign, specs), args.resume)
    return campaign, specs, store


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sbw-campaign``; returns the exit status."""
    return run_main(PROG, build_parser, _main, argv, more=((ClusterError, 3), (BatchFailed, 1)))


def _main(args: argparse.Namespace, _argv: list[str]) -> int:
    started = time.perf_counter()
    if args.scheduler is not None:
        check_scheduler_address(args.scheduler)
    campaign, specs, store = prepare(args)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    batch_size = args.batch_size or campaign.batch_size
    done_before = len(store.finished_ids() & {spec.run_id for spec in specs})
    try:
        with campaign_client(workers, args.scheduler, args.dashboard) as client:
            print(f"{PROG}: {campaign.name}: {len(specs)} runs, {done_before} finished earlier, batches of "
                  f"{batch_size} on {describe(client)} -> {store.directory}", file=sys.stderr, flush=True)
            progress = Progress(PROG, len(specs), done_before)
            ran = execute(specs, store, batch_size, client, progress)
    except KilledWorker as error:
        raise BatchFailed(f"a batch failed: {type(error).__name__}: {error}") from None
    wall = time.perf_counter() - started
    report = write_report(store, campaign, specs) if args.report else None
    where = f"; report {report}" if report else ""
    print(f"{PROG}: {campaign.name}: {ran} runs in {wall:.1f} s ({done_before} earlier), "
          f"{len(store.partitions())} partitions in {store.runs}{where}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
