"""sbw-quality: statistics on synthetic metrics, target verdicts, and a tiny end-to-end run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import list_scenarios, load_scenario
from sbwsim import quality
from sbwsim.lockstep import Trace

SCENARIO = """\
name = "{name}"
duration = 2.0
speed = 7.0
seed = 1

[excitation]
kind = "sines"
amplitudes = [1.6, 0.8]
frequencies = [0.5, 0.17]
{noise}
[[fault]]
target = "yaw_rate_sensor"
shape = "step"
start = 0.5
end = 1.5
amplitude = 0.03
"""
NOISE = "\n[noise]\nyaw_rate = 5.2e-3\n"


def _fault(target="yaw_rate_sensor", detection=None, isolation=None, rmse=None):
    return {"target": target, "start": 4.0, "end": 10.0, "detected": detection is not None,
            "detection_delay_s": detection, "isolated": isolation is not None,
            "isolation_delay_s": isolation, "rmse_rel": rmse}


def _record(faults, scenario="s", period=0.01, fa=0.0, not_isolable=(), alone=None, seed=1):
    episodes = [{"time": 5.0, "candidates": list(c)} for c in not_isolable]
    metrics = {"scenario": scenario, "period_s": period, "duration_s": 60.0, "faults": faults,
               "false_alarms": 0, "false_alarms_per_min": fa, "false_alarm_events": [],
               "not_isolable": episodes}
    return {"scenario": scenario, "source": scenario, "period_s": period, "seed": seed, "noise": True,
            "metrics": metrics, "confirmed_alone_s": alone or {}}


def test_quantile_matches_numpy_and_copes_with_inf():
    values = [0.3, 0.1, 0.7, 0.2, 0.25]
    for q in (0.0, 0.5, 0.9, 1.0):
        assert quality.quantile(values, q) == pytest.approx(np.percentile(values, 100 * q))
    assert quality.quantile([], 0.5) is None
    assert quality.quantile([1.0, math.inf], 0.5) == math.inf
    assert quality.quantile([math.inf, math.inf], 0.9) == math.inf
    assert quality.quantile([0.1, 0.2, 0.3, math.inf], 0.5) == pytest.approx(0.25)


def test_summarize_fault_statistics():
    records = [
        _record([_fault(detection=0.1, isolation=0.3, rmse=0.01)], fa=0.0, seed=1),
        _record([_fault(detection=0.2, isolation=0.4, rmse=0.02)], fa=1.0, seed=2,
                not_isolable=[("yaw_rate_sensor", "damping")]),
        _record([_fault(detection=0.3, isolation=0.5, rmse=0.03)], fa=2.0, seed=3,
                not_isolable=[("damping", "cornering_stiffness")]),
        _record([_fault(detection=None)], fa=3.0, seed=4),
    ]
    [row] = quality.summarize(records)
    assert row["fault"] == "yaw_rate_sensor" and row["runs"] == 4 and row["injections"] == 4
    assert row["detection_median"] == pytest.approx(0.25)
    assert row["detection_p90"] is None                  # 1 of 4 never detected: p90 is infinite
    assert row["isolated"] == 3 and row["isolation_rate"] == pytest.approx(0.75)
    assert row["isolation_median"] == pytest.approx(0.45)
    assert row["rmse_median"] == pytest.approx(0.02)     # over isolated runs only
    assert row["rmse_p90"] == pytest.approx(np.percentile([0.01, 0.02, 0.03], 90))
    assert row["false_alarms_per_min"] == pytest.approx(1.5)
    assert row["not_isolable"] == 1 and row["not_isolable_rate"] == pytest.approx(0.25)


def test_summarize_groups_by_scenario_period_and_fault():
    two = [_fault("yaw_rate_sensor", 0.1, 0.2, 0.05), _fault("damping", 0.2, None, None)]
    records = [_record(two, "fig", alone={"yaw_rate_sensor": 0.0, "damping": 0.3}, seed=s) for s in (1, 2)]
    records += [_record([], "quiet", period=0.001, fa=0.2, not_isolable=[("damping",)])]
    rows = quality.summarize(records)
    assert [(r["scenario"], r["period_s"], r["fault"]) for r in rows] == [
        ("fig", 0.01, "yaw_rate_sensor"), ("fig", 0.01, "damping"), ("quiet", 0.001, None)]
    damping = rows[1]
    assert damping["isolation_rate"] == 0.0 and damping["isolation_median"] is None
    assert damping["rmse_median"] is None and damping["confirmed_alone_s"] == pytest.approx(0.3)
    quiet = rows[2]
    assert quiet["injections"] == 0 and quiet["isolation_rate"] is None
    assert quiet["not_isolable_rate"] == 1.0 and quiet["false_alarms_per_min"] == pytest.approx(0.2)
    table = quality.format_table(rows).splitlines()
    assert len(table) == 4 and table[0].split()[:4] == ["scenario", "period", "noise", "fault"]
    assert "never" in table[2] and "2/2" in table[1] and "0/2" in table[2]


def test_evaluate_pass_fail_skip():
    records = [_record([_fault("yaw_rate_sensor", 0.1, 0.2, 0.05), _fault("damping", 0.5, None, None)],
                       "fig", seed=s) for s in (1, 2)]
    rows = quality.summarize(records)
    targets = (quality.Target("det", "fig", 0.01, "detection_p90", "<=", 0.6),
               quality.Target("det tight", "fig", 0.01, "detection_p90", "<=", 0.2),
               quality.Target("iso yaw", "fig", 0.01, "isolation_rate", ">=", 1.0, "yaw_rate_sensor"),
               quality.Target("rmse damping", "fig", 0.01, "rmse_median", "<=", 0.1, "damping"),
               quality.Target("other period", "fig", 0.001, "detection_p90", "<=", 0.6))
    verdicts = [r["verdict"] for r in quality.evaluate(targets, rows)]
    assert verdicts == ["PASS", "FAIL", "PASS", "FAIL", "SKIP"]
    lines = [quality.format_verdict(r) for r in quality.evaluate(targets, rows)]
    assert lines[0].startswith("PASS  det: fig @ 10 ms detection_p90 <= 0.6")
    assert lines[-1].startswith("SKIP") and "not run" in lines[-1]


def test_targets_table_is_consistent():
    shipped = set(list_scenarios())
    row_keys = set(quality.summarize([_record([_fault(detection=0.1)])])[0])
    for target in quality.TARGETS:
        assert target.scenario in shipped
        assert target.statistic in row_keys and target.op in ("<=", ">=")
        assert target.fault is None or target.fault in FAULT_NAMES
        assert target.period_s in (0.01, 0.001)
    for name in quality.DEFAULT_SCENARIOS + quality.QUICK_SCENARIOS:
        assert name in shipped and f"{name}-clean" in shipped


def test_expand_scenarios(tmp_path):
    assert quality.expand_scenarios(["paper-fig8", "paper-fig8-clean", "yaw-rate-step"]) == [
        "paper-fig8", "paper-fig8-clean", "yaw-rate-step", "yaw-rate-step-clean"]
    (tmp_path / "a.toml").write_text("")
    (tmp_path / "a-clean.toml").write_text("")
    (tmp_path / "b.toml").write_text("")
    a, b = str(tmp_path / "a.toml"), str(tmp_path / "b.toml")
    assert quality.expand_scenarios([a, b]) == [a, str(tmp_path / "a-clean.toml"), b]


def test_confirmed_alone(tmp_path):
    path = tmp_path / "two.toml"
    path.write_text(SCENARIO.format(name="two", noise="") + '\n[[fault]]\ntarget = "damping"\n'
                    'shape = "step"\nstart = 1.0\nend = 2.0\namplitude = 0.2\n')
    scenario = load_scenario(path)
    time_s = np.arange(200) * 0.01
    states = {name: np.zeros(200, dtype=np.int8) for name in FAULT_NAMES}
    states["yaw_rate_sensor"][60:120] = FaultState.CONFIRMED    # alone on [1.0, 1.2)
    states["damping"][110:130] = FaultState.CONFIRMED           # together on [1.1, 1.2)
    zeros = {name: np.zeros(200) for name in FAULT_NAMES}
    trace = Trace(scenario, 0.01, time_s, np.zeros((200, 4)), np.zeros((200, 4)), zeros, zeros, states,
                  [()] * 200)
    alone = quality.confirmed_alone_s(trace)
    assert alone == {"yaw_rate_sensor": pytest.approx(0.1), "damping": pytest.approx(0.1)}


def test_quick_main_writes_json(tmp_path, capsys):
    (tmp_path / "tiny.toml").write_text(SCENARIO.format(name="tiny", noise=NOISE))
    (tmp_path / "tiny-clean.toml").write_text(SCENARIO.format(name="tiny-clean", noise=""))
    report = tmp_path / "q" / "quality.json"
    argv = ["--quick", "--scenarios", str(tmp_path / "tiny.toml"), "--seeds", "2", "--jobs", "2",
            "--json", str(report)]
    assert quality.main(argv) == 0
    out = capsys.readouterr().out
    assert "tiny-clean" in out and "yaw_rate_sensor" in out and "SKIP" in out
    document = json.loads(report.read_text())
    assert {"command", "git_commit", "machine", "wall_time_s", "summary", "targets", "runs"} <= set(document)
    assert document["command"].startswith("sbw-quality --quick")
    assert document["git_commit"] is None or len(document["git_commit"]) == 40
    assert document["machine"]["cpu_count"] >= 1 and document["wall_time_s"] > 0
    assert document["seeds"] == [1, 2] and document["periods_s"] == [0.01]
    runs = document["runs"]
    assert [(r["scenario"], r["seed"], r["noise"]) for r in runs] == [
        ("tiny", 1, True), ("tiny", 2, True), ("tiny-clean", 1, False), ("tiny-clean", 2, False)]
    assert all(r["metrics"]["faults"][0]["target"] == "yaw_rate_sensor" for r in runs)
    assert [(row["scenario"], row["fault"]) for row in document["summary"]] == [
        ("tiny", "yaw_rate_sensor"), ("tiny-clean", "yaw_rate_sensor")]
    assert len(document["targets"]) == len(quality.TARGETS)
    assert {t["verdict"] for t in document["targets"]} == {"SKIP"}


@pytest.mark.parametrize("argv", [["--scenarios", "no-such-scenario"], ["--periods", "0.5", "--quick"]])
def test_bad_input_exit_2(argv, tmp_path, capsys):
    assert quality.main([*argv, "--json", str(tmp_path / "q.json")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "q.json").exists()


@pytest.mark.parametrize("argv", [["--periods", "0.01,abc"], ["--seeds", "0"], ["--jobs", "x"]])
def test_bad_flags_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as stop:
        quality.main(argv)
    assert stop.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
