"""sbw-campaign end to end: a real loopback LocalCluster against one worker and this process,
resume after SIGKILL of the driver, a worker killed mid-task, and the report."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import dask
import psutil
import pyarrow.parquet as pq
import pytest

from sbwsim import campaign
from sbwsim.campaigncluster import campaign_client
from sbwsim.campaignreport import markdown, write_report
from sbwsim.campaignrun import execute
from sbwsim.campaignspec import Target, expand, load_campaign
from sbwsim.campaignstats import cell_statistics, group_cells, jsonable, poisson_rate, quantile_ci
from sbwsim.campaignstore import CampaignStore
from sbwsim.quality import evaluate, summarize
from tests.vm.polling import wait_for

SHIPPED = Path(campaign.__file__).resolve().parent / "campaigns" / "yaw-step-sweep.toml"
#: A campaign of 24 short runs (seconds in all).
SMALL = """\
[campaign]
name = "small"
seed = 2
replicates = 2
batch_size = 2

[base]
scenario = "yaw-rate-step"
duration_s = {duration}

[grid]
fault_magnitude = [0.01, 0.03]
speed_m_s = [6.0, 9.0, 12.0]
fault_onset_s = [1.0, 1.5]
"""
#: Every poll loop gives up after this long (a hang fails the test instead of blocking CI).
DEADLINE_S = 240.0


def _env() -> dict:
    return dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1")


def _metrics(directory: Path) -> dict[str, str]:
    return {run_id: record for run_id, (_, record) in CampaignStore(directory).records().items()}


def _rows(directory: Path) -> list[str]:
    return [run_id for path in CampaignStore(directory).partitions()
            for run_id in pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist()]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """The shipped quick campaign run in this process (no Dask): run id -> record JSON."""
    out = tmp_path_factory.mktemp("reference")
    assert campaign.main([str(SHIPPED), "--out", str(out), "--workers", "0", "--no-report"]) == 0
    return out, _metrics(out)


def test_two_workers_over_loopback_tcp_equal_one_worker_byte_for_byte(reference, tmp_path, capsys):
    _, expected = reference
    specs = expand(load_campaign(SHIPPED))
    assert set(expected) == {spec.run_id for spec in specs} and len(expected) == 36
    with campaign_client(2) as client:
        info = client.scheduler_info()
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert len(info["workers"]) == 2
        assert all(address.startswith("tcp://127.0.0.1:") for address in info["workers"])
        pids = client.run(os.getpid)
        assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()     # worker processes
        ticks = [*client.run(lambda dask_worker: dask_worker.periodic_callbacks["tick"].callback_time).values(),
                 client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.periodic_callbacks["tick"].callback_time)]
        assert ticks == [1000.0] * 3                # CLUSTER_SETTINGS: the 20-ms health check costs the runs CPU
        assert set(client.run(dask.config.get, "distributed.worker.profile.enabled").values()) == {False}
        listening = [connection.laddr for process in [psutil.Process(), *map(psutil.Process, pids.values())]
                     for connection in process.net_connections(kind="inet") if connection.status == "LISTEN"]
        assert listening and all(address.ip == "127.0.0.1" for address in listening), listening
        http = info["services"]["dashboard"]
        assert http != 8787
        for route in ("/status", "/info/main/workers.html", "/metrics"):        # no dashboard, no info pages
            with pytest.raises(urllib.error.HTTPError) as refused:
                urllib.request.urlopen(f"http://127.0.0.1:{http}{route}", timeout=10)
            assert refused.value.code == 404
        store = CampaignStore.open(tmp_path / "two", {"digest": "x"}, resume=False)
        assert execute(specs, store, 5, client) == 36
    assert _metrics(tmp_path / "two") == expected
    assert len(CampaignStore(tmp_path / "two").partitions()) == 8                     # ceil(36 / 5)
    assert campaign.main([str(SHIPPED), "--out", str(tmp_path / "one"), "--workers", "1", "--batch-size", "7"]) == 0
    assert _metrics(tmp_path / "one") == expected
    err = capsys.readouterr().err
    assert "1 workers (1 threads) at tcp://127.0.0.1:" in err and "36/36 runs" in err and "runs/s, ETA" in err
    report = (tmp_path / "one" / "report" / "report.md").read_text()
    assert "| speed_m_s=5, fault_magnitude=0.01, false_alarms_per_hour=0.1" in report
    for name in ("detection_heatmap", "isolation_rate", "roc"):
        assert (tmp_path / "one" / "report" / f"{name}.png").stat().st_size > 1000
        assert f"![{name}]({name}.png)" in report
    cells = json.loads((tmp_path / "one" / "report" / "cells.json").read_text())
    assert len(cells["cells"]) == 18 and all(c["runs"] == 2 for c in cells["cells"])
    assert [p["false_alarms_per_hour"] for p in cells["roc"]] == [0.1, 1.0, 10.0]


def test_store_refuses_a_second_run_without_resume_and_resume_of_a_finished_store_runs_nothing(reference, capsys):
    out, expected = reference
    assert campaign.main([str(SHIPPED), "--out", str(out), "--workers", "0"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert campaign.main([str(SHIPPED), "--out", str(out), "--workers", "0", "--resume"]) == 0
    assert "sbw-campaign: yaw-step-sweep: 0 runs in" in capsys.readouterr().out
    assert sorted(_rows(out)) == sorted(expected)


def test_other_campaign_in_the_store_is_refused(reference, tmp_path, capsys):
    out, _ = reference
    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(duration=3.0))
    assert campaign.main([str(path), "--out", str(out), "--workers", "0", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "holds campaign 'yaw-step-sweep' with other runs" in err and len(err.strip().splitlines()) == 1


def test_resume_after_sigkill_of_the_driver_loses_nothing_and_duplicates_nothing(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(duration=8.0))
    specs = expand(load_campaign(path))
    assert len(specs) == 24
    reference = tmp_path / "reference"
    assert campaign.main([str(path), "--out", str(reference), "--workers", "0", "--no-report"]) == 0
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, "-m", "sbwsim.campaign", str(path), "--out", str(out),
                               "--workers", "1", "--no-report"], env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE)
    runs = out / "runs"
    try:
        wait_for(lambda: len(list(runs.glob("part-*.parquet"))) >= 3 or driver.poll() is not None, DEADLINE_S,
                 what="3 partitions (or the driver's end)")
        children = psutil.Process(driver.pid).children(recursive=True)
        driver.send_signal(signal.SIGKILL)
        driver.wait(timeout=30)
    finally:
        if driver.poll() is None:
            driver.kill()
            driver.wait(timeout=30)
    for child in children:                          # the LocalCluster's worker processes, by pid
        if child.is_running():
            child.kill()
    assert driver.returncode == -signal.SIGKILL, "the driver finished before it could be killed"
    before = {p.name: p.read_bytes() for p in runs.glob("part-*.parquet")}
    assert 3 <= len(before) < 12
    finished = set(_rows(out))
    assert len(finished) == 2 * len(before)
    assert campaign.main([str(path), "--out", str(out), "--workers", "0", "--resume", "--no-report"]) == 0
    after = {p.name: p.read_bytes() for p in runs.glob("part-*.parquet")}
    assert {name: after[name] for name in before} == before                 # nothing finished was rewritten
    rows = _rows(out)
    assert len(rows) == len(set(rows)) == 24                                 # no loss, no duplicate
    assert _metrics(out) == _metrics(reference)
    assert not list(runs.glob(".tmp-*"))


def test_a_worker_killed_mid_task_is_retried(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL.format(duration=6.0).replace("batch_size = 2", "batch_size = 6"))
    reference = tmp_path / "reference"
    assert campaign.main([str(path), "--out", str(reference), "--workers", "0", "--no-report"]) == 0
    with campaign_client(2) as client:
        pids = client.run(os.getpid)
        driver = subprocess.Popen([sys.executable, "-m", "sbwsim.campaign", str(path), "--out", str(tmp_path / "out"),
                                   "--scheduler", client.scheduler.address, "--no-report"], env=_env(),
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            def busy():
                return [(worker, key) for worker, keys in client.processing().items() for key in keys
                        if str(key).startswith("sbw-batch-")]
            wait_for(lambda: busy() or driver.poll() is not None, DEADLINE_S,
                     what="a batch in progress on a worker (or the driver's end)")
            worker, key = busy()[0]
            os.kill(pids[worker], signal.SIGKILL)
            out, err = driver.communicate(timeout=DEADLINE_S)
        finally:
            if driver.poll() is None:
                driver.kill()
                driver.wait(timeout=30)
        story = client.story(key)
    assert driver.returncode == 0, err
    processing = [entry for entry in story if entry[2] == "processing"]
    assert len(processing) >= 2, story                    # ran again after its worker died
    rows = _rows(tmp_path / "out")
    assert len(rows) == len(set(rows)) == 24
    assert _metrics(tmp_path / "out") == _metrics(reference)
    assert "at tcp://127.0.0.1:" in err


def test_report_streams_the_store_and_equals_the_report_of_the_whole_records(reference, tmp_path, monkeypatch):
    """write_report reads the partitions as a stream (never CampaignStore.records) and writes the
    report the whole records give: same cells.json, same report.md, targets included."""
    out, _ = reference
    shutil.copytree(out / "runs", tmp_path / "runs")
    targets = (Target("step detection", "yaw-rate-step", 0.01, "detection_p90", "<=", 0.05),
               Target("isolation", "yaw-rate-step", 0.01, "isolation_rate", ">=", 0.99, "yaw_rate_sensor"),
               Target("elsewhere", "paper-fig8", 0.01, "detection_p90", "<=", 0.05))
    loaded = dataclasses.replace(load_campaign(SHIPPED), targets=targets)
    specs = expand(loaded)
    store = CampaignStore(tmp_path)
    whole = store.records()
    runs = [(spec.cell, json.loads(whole[spec.run_id][1])) for spec in specs if spec.run_id in whole]
    cells = [cell_statistics(cell, records, loaded.seed) for cell, records in group_cells(runs)]
    verdicts = evaluate(targets, summarize([record for _, record in runs]))
    points = []
    for threshold in sorted({cell["false_alarms_per_hour"] for cell, _ in runs}):
        records = [record for cell, record in runs if cell["false_alarms_per_hour"] == threshold]
        hours = sum(r["metrics"]["duration_s"] for r in records) / 3600.0
        delays = [math.inf if f["detection_delay_s"] is None else f["detection_delay_s"]
                  for r in records for f in r["metrics"]["faults"]]
        points.append({"false_alarms_per_hour": threshold,
                       "non_ok_episodes_per_h": poisson_rate(sum(len(r["metrics"]["non_ok_episodes"]) for r in records), hours),
                       "false_alarms_per_h": poisson_rate(sum(r["metrics"]["false_alarms"] for r in records), hours),
                       "detection_median_s": quantile_ci(delays, 0.5, loaded.seed)})
    monkeypatch.setattr(CampaignStore, "records", lambda self: pytest.fail("the report loaded every record"))
    path = write_report(store, loaded, specs)
    drawn = {name: True for name in ("detection_heatmap", "isolation_rate", "roc")}
    assert path.read_text() == markdown(loaded, cells, drawn, verdicts, len(runs))
    assert [v["verdict"] for v in verdicts][-1] == "SKIP" and "## Targets" in path.read_text()
    document = {"campaign": loaded.name, "runs": 36, "cells": cells, "roc": points, "targets": verdicts}
    assert (tmp_path / "report" / "cells.json").read_text() == json.dumps(jsonable(document), indent=1) + "\n"
