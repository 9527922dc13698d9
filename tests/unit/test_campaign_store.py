"""sbwsim.campaignstore (atomic partitions, resume bookkeeping) and sbwsim.campaignstats (intervals)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.stats import binomtest

from sbwbus.errors import ConfigError
from sbwsim.campaignspec import canonical_json
from sbwsim.campaignstats import cell_seed, poisson_rate, quantile_ci, wilson
from sbwsim.campaignstore import CampaignStore, atomic_write_bytes, partition_name, row_of


def _record(seed: int, detection: float | None = 0.1) -> str:
    fault = {"target": "yaw_rate_sensor", "detected": detection is not None, "detection_delay_s": detection,
             "isolated": False, "isolation_delay_s": None, "rmse_rel": None}
    return canonical_json({"scenario": "s", "source": "s", "period_s": 0.01, "seed": seed, "noise": True,
                           "confirmed_alone_s": {}, "metrics": {"faults": [fault], "false_alarms": 0,
                                                                "non_ok_episodes": [], "duration_s": 6.0}})


def _rows(ids: list[str]) -> list[dict]:
    return [row_of(run_id, {"scenario": "s", "speed_m_s": 5.0, "seed": i, "period_s": 0.01}, _record(i))
            for i, run_id in enumerate(ids, start=1)]


def test_partitions_are_named_by_their_sorted_ids_and_never_written_twice(tmp_path):
    store = CampaignStore.open(tmp_path / "s", {"digest": "d"}, resume=False)
    assert partition_name(["b", "a"]) == partition_name(["a", "b"]) != partition_name(["a", "c"])
    path = store.write_batch(_rows(["r1", "r2"]))
    assert path.name == partition_name(["r2", "r1"])
    stamp = path.stat().st_mtime_ns
    assert store.write_batch(_rows(["r1", "r2"])) == path and path.stat().st_mtime_ns == stamp
    store.write_batch(_rows(["r3"]))
    assert store.finished_ids() == {"r1", "r2", "r3"} and len(store.partitions()) == 2
    records = store.records()
    assert records["r1"][1] == _record(1)                        # the worker's JSON, byte for byte
    assert records["r2"][0] == {"scenario": "s", "speed_m_s": 5.0, "seed": 2, "period_s": 0.01}
    assert not list(store.runs.glob(".tmp-*"))


def test_iter_metrics_streams_every_record_as_written(tmp_path):
    store = CampaignStore.open(tmp_path / "s", {"digest": "d"}, resume=False)
    for ids in (["r1", "r2", "r3"], ["r4"], ["r5", "r6"]):
        store.write_batch(_rows(ids))
    whole = {run_id: record for run_id, (_, record) in store.records().items()}
    for rows in (1, 2, 4096):                                  # record batches smaller than a partition
        streamed = list(store.iter_metrics(rows=rows))
        assert len(streamed) == 6 and dict(streamed) == whole


def test_open_cleans_temporaries_and_guards_the_store(tmp_path):
    store = CampaignStore.open(tmp_path / "s", {"digest": "d", "name": "c"}, resume=False)
    store.write_batch(_rows(["r1"]))
    (store.runs / ".tmp-abc").write_bytes(b"half a partition")       # a driver killed mid-write
    with pytest.raises(ConfigError, match="already holds 1 finished batches of this campaign: pass --resume"):
        CampaignStore.open(tmp_path / "s", {"digest": "d", "name": "c"}, resume=False)
    with pytest.raises(ConfigError, match="holds campaign 'c' with other runs"):
        CampaignStore.open(tmp_path / "s", {"digest": "e", "name": "c"}, resume=True)
    again = CampaignStore.open(tmp_path / "s", {"digest": "d", "name": "c"}, resume=True)
    assert not list(again.runs.glob(".tmp-*")) and again.finished_ids() == {"r1"}
    assert json.loads((tmp_path / "s" / "campaign.json").read_text())["digest"] == "d"


def test_atomic_write_replaces_whole_files(tmp_path):
    path = tmp_path / "f"
    atomic_write_bytes(path, b"one")
    atomic_write_bytes(path, b"two")
    assert path.read_bytes() == b"two" and [p.name for p in tmp_path.iterdir()] == ["f"]


def test_row_of_flattens_the_first_fault():
    row = row_of("x", {"scenario": "s", "seed": 3, "period_s": 0.01, "fault_magnitude": 0.02}, _record(3, None))
    assert row["detection_delay_s"] is None and row["isolated"] is False and row["seed"] == 3
    assert json.loads(row["cell"]) == {"scenario": "s", "fault_magnitude": 0.02}


def test_wilson_interval():
    assert wilson(0, 0) is None
    low, high = wilson(0, 10)
    assert low == 0.0 and high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson(8, 10)
    assert (low, high) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    exact = binomtest(8, 10).proportion_ci(method="wilson")
    assert (low, high) == pytest.approx((exact.low, exact.high))


def test_poisson_rate_interval():
    assert poisson_rate(3, 0.0) is None
    zero = poisson_rate(0, 2.0)
    assert zero["value"] == 0.0 and zero["low"] == 0.0 and zero["high"] == pytest.approx(3.689 / 2, abs=1e-3)
    five = poisson_rate(5, 1.0)
    assert (five["low"], five["high"]) == pytest.approx((1.6235, 11.668), abs=1e-3)


def test_bootstrap_quantile_is_seeded_and_copes_with_misses():
    values = list(np.linspace(0.01, 0.2, 20))
    first, second = quantile_ci(values, 0.5, seed=7), quantile_ci(values, 0.5, seed=7)
    assert first == second
    assert first["value"] == pytest.approx(np.median(values)) and first["low"] <= first["value"] <= first["high"]
    misses = quantile_ci([0.1] * 8 + [math.inf] * 2, 0.9, seed=1)
    assert misses["value"] == math.inf and misses["high"] == math.inf and misses["low"] == pytest.approx(0.1)
    assert quantile_ci([], 0.5, seed=1) is None
    assert cell_seed(1, {"a": 1, "b": 2}) == cell_seed(1, {"b": 2, "a": 1}) != cell_seed(2, {"a": 1, "b": 2})
