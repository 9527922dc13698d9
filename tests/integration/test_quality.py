"""sbw-quality: statistics on synthetic metrics, target verdicts, and a tiny end-to-end run."""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState
from plant.scenario import list_scenarios, load_scenario
from sbwsim import campaignrun, quality
from sbwsim.campaignstats import quantile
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


def _fault(target="yaw_rate_sensor", detection=None, isolation=None, rmse=None, clear=0.2, ends_after_run=False,
           cycles=1, stale=False, flaps=0, wrong=0):
    return {"target": target, "start": 4.0, "end": 10.0, "detected": detection is not None,
            "detection_delay_s": detection, "isolated": isolation is not None,
            "isolation_delay_s": isolation, "rmse_rel": rmse,
            "clear_delay_s": None if ends_after_run else clear, "ends_after_run": ends_after_run,
            "stale": stale, "cycles": cycles, "flaps": flaps, "wrong_confirmations": wrong}


def _record(faults, scenario="s", period=0.01, fa=0.0, not_isolable=(), alone=None, seed=1, non_ok=0,
            non_ok_s=0.0, false_alarms=0):
    episodes = [{"time": 5.0, "candidates": list(c)} for c in not_isolable]
    non_ok_episodes = [{"start": 20.0 + i, "duration_s": non_ok_s / non_ok, "states": {"damping": ["suspected"]}}
                       for i in range(non_ok)]
    metrics = {"scenario": scenario, "period_s": period, "duration_s": 60.0, "faults": faults,
               "false_alarms": false_alarms, "false_alarms_per_min": fa, "false_alarm_events": [],
               "wrong_confirmations": false_alarms, "stale_confirmations": sum(bool(f["stale"]) for f in faults),
               "non_ok_episodes": non_ok_episodes, "non_ok_episodes_per_min": float(non_ok),
               "non_ok_time_s": non_ok_s, "state_changes": {name: 0 for name in FAULT_NAMES},
               "not_isolable": episodes}
    return {"scenario": scenario, "source": scenario, "period_s": period, "seed": seed, "noise": True,
            "metrics": metrics, "confirmed_alone_s": alone or {}}


def test_quantile_matches_numpy_and_copes_with_inf():
    values = [0.3, 0.1, 0.7, 0.2, 0.25]
    for q in (0.0, 0.5, 0.9, 1.0):
        assert quantile(values, q) == pytest.approx(np.percentile(values, 100 * q))
    assert quantile([], 0.5) is None
    assert quantile([1.0, math.inf], 0.5) == math.inf
    assert quantile([math.inf, math.inf], 0.9) == math.inf
    assert quantile([0.1, 0.2, 0.3, math.inf], 0.5) == pytest.approx(0.25)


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
        assert target.statistic in row_keys and target.op in ("<=", ">=", "report")
        assert target.fault is None or target.fault in FAULT_NAMES
        assert target.period_s in (0.01, 0.001)
    for name in quality.DEFAULT_SCENARIOS + quality.QUICK_SCENARIOS:
        assert name in shipped and f"{name}-clean" in shipped


def test_fault_scenario_lists_match_the_shipped_files():
    scenarios = {name: load_scenario(name) for name in quality.DEFAULT_SCENARIOS}
    ending = {name for name, s in scenarios.items() if s.faults and all(f.end_s < s.duration_s for f in s.faults)}
    assert set(quality.FAULT_SCENARIOS) == ending
    assert set(quality.FAULT_FREE_SCENARIOS) == {name for name, s in scenarios.items() if not s.faults}


def _bounds(statistic, period=0.01):
    return {(t.scenario, t.fault): (t.op, t.limit) for t in quality.TARGETS
            if t.statistic == statistic and t.period_s == period}


def test_targets_are_the_issue_table():
    assert _bounds("detection_p90") == {
        ("yaw-rate-step", None): ("<=", 0.05), ("steering-angle-step", None): ("<=", 0.05),
        ("paper-fig8", None): ("<=", 0.25), ("damping-step", None): ("<=", 0.25),
        ("paper-fig9-11", None): ("<=", 0.2)}
    assert _bounds("isolation_p90") == {
        ("yaw-rate-step", None): ("<=", 0.3), ("steering-angle-step", None): ("<=", 0.5),
        ("paper-fig8", None): ("<=", 0.8), ("damping-step", None): ("<=", 0.5),
        ("paper-fig9-11", None): ("<=", 0.8)}
    assert _bounds("clear_p90") == {(name, None): ("<=", 0.5) for name in quality.FAULT_SCENARIOS}
    assert _bounds("rmse_median") == {
        ("yaw-rate-step", None): ("<=", 0.05), ("steering-angle-step", None): ("<=", 0.05),
        ("paper-fig8", None): ("<=", 0.05), ("paper-fig9-11", "yaw_rate_sensor"): ("<=", 0.10),
        ("paper-fig9-11", "damping"): ("<=", 0.30)}
    assert _bounds("false_alarms_per_min") == {("no-fault-60s", None): ("<=", 0.1), ("paper-fig6", None): ("<=", 0.1)}
    assert {key: op for key, (op, _) in _bounds("non_ok_episodes_per_min").items()} == {
        ("no-fault-60s", None): "report", ("paper-fig6", None): "report"}
    assert _bounds("confirmed_alone_s") == {("ill-posed-caf-delta-bias", None): ("<=", 0.0)}
    assert _bounds("not_isolable_rate") == {("ill-posed-caf-delta-bias", None): (">=", 1.0)}
    assert _bounds("detection_p90", 0.001) == {
        (f"{name}-clean", None): ("<=", 0.1)
        for name in ("yaw-rate-step", "steering-angle-step", "paper-fig8", "paper-fig9-11")}
    assert _bounds("isolation_p90", 0.001) == {
        ("paper-fig8-clean", None): ("<=", 0.3), ("yaw-rate-step-clean", None): ("<=", 0.05),
        ("steering-angle-step-clean", None): ("<=", 0.05)}
    assert _bounds("max_cycles") == {(name, None): ("<=", 1) for name in quality.FAULT_SCENARIOS}
    assert _bounds("stale") == {(name, None): ("<=", 0) for name in quality.FAULT_SCENARIOS}
    assert {t.statistic for t in quality.TARGETS} == {
        "detection_p90", "isolation_p90", "clear_p90", "rmse_median", "false_alarms_per_min",
        "non_ok_episodes_per_min", "confirmed_alone_s", "not_isolable_rate", "max_cycles", "stale"}


def test_summarize_new_statistics():
    records = [
        _record([_fault(detection=0.1, isolation=0.3, clear=0.1, cycles=1)], seed=1, non_ok=0),
        _record([_fault(detection=0.1, isolation=0.4, clear=0.3, cycles=2, flaps=3, wrong=1)], seed=2,
                non_ok=2, non_ok_s=0.5, false_alarms=1),
        _record([_fault(detection=0.1, isolation=0.5, clear=None, stale=True)], seed=3, non_ok=1, non_ok_s=0.25),
        _record([_fault(detection=0.1, isolation=0.6, ends_after_run=True, stale=None)], seed=4),
    ]
    [row] = quality.summarize(records)
    assert row["isolation_p90"] == pytest.approx(np.percentile([0.3, 0.4, 0.5, 0.6], 90))
    # ends_after_run is left out; the one never cleared counts as infinite
    assert row["clear_measured"] == 3
    assert row["clear_median"] == pytest.approx(0.3)
    assert row["clear_p90"] is None
    assert row["max_cycles"] == 2 and row["max_flaps"] == 3
    assert row["stale"] == 1 and row["wrong_confirmations"] == 1
    assert row["false_alarms"] == 1
    assert row["non_ok_episodes"] == 3 and row["non_ok_time_s"] == pytest.approx(0.75)
    assert row["non_ok_episodes_per_min"] == pytest.approx((0 + 2 + 1 + 0) / 4)
    records[2]["metrics"]["faults"][0]["clear_delay_s"] = 0.2
    [row] = quality.summarize(records)
    assert row["clear_p90"] == pytest.approx(np.percentile([0.1, 0.3, 0.2], 90))


def test_isolation_p90_missing_counts_as_infinite():
    records = [_record([_fault(detection=0.1, isolation=0.2)], seed=s) for s in range(1, 10)]
    records.append(_record([_fault(detection=0.1, isolation=None)], seed=10))
    [row] = quality.summarize(records)
    assert row["isolation_median"] == pytest.approx(0.2)
    assert row["isolation_p90"] is None            # p90 of 9 x 0.2 and inf interpolates to inf


def test_summarize_fault_free_row_has_no_injection_statistics():
    [row] = quality.summarize([_record([], "quiet", non_ok=3, non_ok_s=1.5)])
    assert row["fault"] is None and row["clear_p90"] is None and row["clear_measured"] == 0
    assert row["max_cycles"] is None and row["stale"] == 0
    assert row["non_ok_episodes"] == 3 and row["non_ok_episodes_per_min"] == 3.0
    line = quality.format_table([row]).splitlines()[1]
    assert "never" not in line and "3.00" in line


def test_evaluate_report_only_and_missing_statistic():
    rows = quality.summarize([_record([], "quiet", non_ok=2, non_ok_s=1.0)])
    targets = (quality.Target("nok", "quiet", 0.01, "non_ok_episodes_per_min", "report", 0.0),
               quality.Target("fa", "quiet", 0.01, "false_alarms_per_min", "<=", 0.1))
    results = quality.evaluate(targets, rows)
    assert [r["verdict"] for r in results] == ["INFO", "PASS"]
    line = quality.format_verdict(results[0])
    assert line == "INFO  nok: quiet @ 10 ms non_ok_episodes_per_min: None=2.000"
    assert quality.format_verdict(results[1]).startswith("PASS  fa: quiet @ 10 ms false_alarms_per_min <= 0.1: ")
    assert quality.verdict_counts(results) == "1 passed, 0 failed, 0 skipped, 1 reported"
    old = [{key: value for key, value in rows[0].items() if key != "non_ok_episodes_per_min"}]
    results = quality.evaluate(targets, old)                  # a report from before the statistic
    assert results[0]["verdict"] == "SKIP" and "not in report" in quality.format_verdict(results[0])
    assert "n/a" in quality.format_table(old).splitlines()[1]


def test_evaluate_flapping_and_clearing_bounds():
    rows = quality.summarize([_record([_fault(detection=0.1, isolation=0.2, cycles=2, clear=0.4)], "f", seed=1),
                              _record([_fault(detection=0.1, isolation=0.2, cycles=1, clear=None)], "f", seed=2)])
    targets = (quality.Target("cycles", "f", 0.01, "max_cycles", "<=", 1),
               quality.Target("stale", "f", 0.01, "stale", "<=", 0),
               quality.Target("clear", "f", 0.01, "clear_p90", "<=", 0.5))
    results = quality.evaluate(targets, rows)
    assert [r["verdict"] for r in results] == ["FAIL", "PASS", "FAIL"]     # never cleared: infinite
    assert quality.format_verdict(results[2]).endswith("clear_p90 <= 0.5: yaw_rate_sensor=none")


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
    alone = campaignrun.confirmed_alone_s(trace)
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


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sbw-quality: error: "), err
    return lines[0]


@pytest.mark.parametrize("argv, named", [
    (["--periods", "0.01,abc"], "argument --periods: must be a number of seconds > 0, got 'abc'"),
    (["--seeds", "0"], "argument --seeds: must be an integer >= 1, got '0'"),
    (["--jobs", "x"], "argument --jobs: must be an integer >= 1, got 'x'")])
def test_bad_flags_exit_2(argv, named, tmp_path, capsys):
    assert quality.main([*argv, "--json", str(tmp_path / "q.json")]) == 2
    assert _one_error_line(capsys) == f"sbw-quality: error: command line: {named}"
    assert not (tmp_path / "q.json").exists()



def test_unwritable_json_is_one_line_exit_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(quality, "run_all", lambda sources, periods, seeds, jobs: [])
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert quality.main(["--quick", "--jobs", "1", "--json", str(blocker / "q.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"sbw-quality: error: <flag --json>: --json = '{blocker / 'q.json'}': cannot write")


# ------------------------------------------------------------------------------ mismatch sweep

def test_sign_patterns():
    patterns = quality.sign_patterns()
    assert len(patterns) == 16 == len(set(patterns))
    assert patterns[0] == (1, 1, 1, 1) and patterns[1] == (1, 1, 1, -1) and patterns[-1] == (-1, -1, -1, -1)
    assert all(len(p) == 4 and set(p) <= {1, -1} for p in patterns)


def test_toml_text_round_trips():
    document = {"name": "x \"quoted\" ü", "duration": 1.5, "seed": 3, "flag": True,
                "excitation": {"kind": "sines", "amplitudes": [1.6, 0.8]}, "small": {"a": 1e-05, "b": -0.05},
                "fault": [{"target": "damping", "start": 1.0}, {"target": "yaw_rate_sensor", "start": 2.0}],
                "speed": {"profile": {"times": [0.0, 5.0], "values": [5.0, 10.0]}}, "empty": {}}
    assert tomllib.loads(quality.toml_text(document)) == document
    with pytest.raises(ValueError):
        quality.toml_text({"bad": math.nan})


def test_sweep_runs_expand_to_144_fault_free_scenarios():
    runs = quality.sweep_runs()
    assert len(runs) == 3 * 16 * 3 == 144
    assert len({(r.speed_m_per_s, r.signs, r.seed) for r in runs}) == 144
    assert len({r.filename for r in runs}) == 144
    assert [r.speed_m_per_s for r in runs[::48]] == [5.0, 10.0, 15.0]
    assert [r.seed for r in runs[:4]] == [1, 2, 3, 1]
    base = tomllib.loads(quality.SWEEP_BASE.read_text())
    for run in runs:
        document = tomllib.loads(run.toml)
        assert document["duration"] == 120.0 and document["speed"] == run.speed_m_per_s
        assert document["seed"] == run.seed and document["name"] == run.name
        assert document["mismatch"] == run.mismatch == {
            key: sign * 0.05 for key, sign in zip(quality.SWEEP_PARAMETERS, run.signs)}
        assert set(document["mismatch"]) == {"mass", "yaw_inertia", "front_cornering_stiffness",
                                             "rear_cornering_stiffness"}
        assert document["excitation"] == base["excitation"] and document["noise"] == base["noise"]
        assert "fault" not in document and "model_mismatch" not in document
        assert run.name == f"mismatch-sweep-{run.speed_m_per_s:g}mps-{run.pattern}"
    assert {r.pattern for r in runs} == {"".join("+" if s > 0 else "-" for s in p) for p in quality.sign_patterns()}


def test_sweep_runs_shortened():
    runs = quality.sweep_runs(duration_s=5.0, seeds=1)
    assert len(runs) == 48 and {r.seed for r in runs} == {1}
    assert {tomllib.loads(r.toml)["duration"] for r in runs} == {5.0}


def test_sweep_toml_is_a_valid_scenario_apart_from_the_mismatch_table(tmp_path):
    # this branch's plant loader does not know [mismatch] yet: check everything else loads
    run = quality.sweep_runs(duration_s=7.0, seeds=2)[32 + 2 * 5 + 1]    # 10 m/s, pattern 5, seed 2
    document = tomllib.loads(run.toml)
    del document["mismatch"]
    path = tmp_path / run.filename
    path.write_text(quality.toml_text(document))
    scenario = load_scenario(path)
    assert scenario.faults == () and scenario.duration_s == 7.0 and scenario.speed_m_per_s == 10.0
    assert scenario.seed == run.seed == 2 and scenario.name == "mismatch-sweep-10mps-+-+-"
    assert scenario.model_mismatch == 0.0 and any(dataclasses.astuple(scenario.noise))


def _sweep_record(run, false_alarms=0, non_ok=(), period=0.01):
    episodes = [{"start": 10.0, "duration_s": d, "states": {"damping": list(states)}} for d, states in non_ok]
    record = _record([], run.name, period=period, seed=run.seed, false_alarms=false_alarms)
    record["metrics"]["non_ok_episodes"] = episodes
    record["metrics"]["non_ok_time_s"] = round(sum(d for d, _ in non_ok), 6)
    record["sweep"] = {"speed_m_per_s": run.speed_m_per_s, "pattern": run.pattern, "mismatch": run.mismatch,
                       "duration_s": run.duration_s}
    return record


def test_summarize_sweep_counts_per_run_and_in_total():
    runs = quality.sweep_runs(duration_s=10.0, seeds=1)
    records = [_sweep_record(run) for run in runs]
    records[3] = _sweep_record(runs[3], false_alarms=2, non_ok=[(0.5, ["suspected", "confirmed"])])
    records[40] = _sweep_record(runs[40], non_ok=[(0.25, ["not_estimable"]), (0.5, ["suspected"])])
    report = quality.summarize_sweep(records)
    assert len(report["rows"]) == 48
    row = report["rows"][3]
    assert (row["speed_m_per_s"], row["pattern"], row["seed"]) == (5.0, runs[3].pattern, 1)
    assert (row["false_alarms"], row["non_ok_episodes"], row["non_ok_time_s"]) == (2, 1, 0.5)
    assert row["non_ok_states"] == ["confirmed", "suspected"]
    assert report["rows"][40]["non_ok_states"] == ["not_estimable", "suspected"]
    [summary] = report["summary"]
    assert summary == {"scenario": "mismatch-sweep", "period_s": 0.01, "fault": None, "runs": 48,
                       "false_alarms": 2, "non_ok_episodes": 3, "non_ok_time_s": 1.25,
                       "runs_with_false_alarms": 1, "runs_with_non_ok_episodes": 2}
    assert [r["verdict"] for r in quality.evaluate(quality.SWEEP_TARGETS, report["summary"])] == ["FAIL", "FAIL"]
    text = quality.format_sweep(report).splitlines()
    assert len(text) == 1 + 48 + 1
    assert text[-1] == ("total @ 10 ms: 48 runs, 2 confirmed false alarms (1 runs), 3 non-ok episodes "
                        "(2 runs, 1.25 s)")
    clean = quality.summarize_sweep([_sweep_record(run) for run in runs])
    assert [r["verdict"] for r in quality.evaluate(quality.SWEEP_TARGETS, clean["summary"])] == ["PASS", "PASS"]
    records[40] = _sweep_record(runs[40])                      # confirmed only, no other non-ok episode
    records[3] = _sweep_record(runs[3], false_alarms=1)
    verdicts = quality.evaluate(quality.SWEEP_TARGETS, quality.summarize_sweep(records)["summary"])
    assert [r["verdict"] for r in verdicts] == ["FAIL", "PASS"]


def test_summarize_sweep_per_period():
    runs = quality.sweep_runs(duration_s=10.0, seeds=1)[:2]
    records = [_sweep_record(runs[0]), _sweep_record(runs[0], non_ok=[(1.0, ["suspected"])], period=0.001),
               _sweep_record(runs[1]), _sweep_record(runs[1], period=0.001)]
    summary = quality.summarize_sweep(records)["summary"]
    assert [(s["period_s"], s["runs"], s["non_ok_episodes"]) for s in summary] == [(0.01, 2, 0), (0.001, 2, 1)]
    verdicts = quality.evaluate(quality.sweep_targets((0.01, 0.001)), summary)
    assert [(r["period_s"], r["verdict"]) for r in verdicts] == [
        (0.01, "PASS"), (0.01, "PASS"), (0.001, "PASS"), (0.001, "FAIL")]


def test_sweep_main_with_a_fake_runner(tmp_path, monkeypatch, capsys):
    seen = []

    def fake_load(path):
        seen.append(tomllib.loads(Path(path).read_text()))          # the file exists while running

    def fake_tasks(tasks, jobs):
        assert all(Path(source).is_file() for source, _, _ in tasks)
        records = []
        for source, period, seed in tasks:
            document = tomllib.loads(Path(source).read_text())
            assert document["seed"] == seed and period == 0.01
            false_alarms = 1 if document["mismatch"]["mass"] < 0 and document["speed"] == 15.0 else 0
            metrics = _record([], document["name"], seed=seed, false_alarms=false_alarms)["metrics"]
            records.append({"scenario": document["name"], "source": source, "period_s": period, "seed": seed,
                            "noise": True, "metrics": metrics, "confirmed_alone_s": {}})
        return records

    monkeypatch.setattr(quality, "load_scenario", fake_load)
    monkeypatch.setattr(quality, "run_tasks", fake_tasks)
    report = tmp_path / "sweep.json"
    argv = ["--mismatch-sweep", "--sweep-duration", "2", "--sweep-seeds", "2", "--json", str(report)]
    assert quality.main(argv) == 0
    assert len(seen) == 96 and {d["duration"] for d in seen} == {2.0}
    out = capsys.readouterr().out
    assert "total @ 10 ms: 96 runs, 16 confirmed false alarms (16 runs), 0 non-ok episodes" in out
    assert "FAIL  mismatch sweep: confirmed false alarms" in out and "PASS  mismatch sweep: non-ok" in out
    document = json.loads(report.read_text())
    assert document["mode"] == "mismatch-sweep" and document["command"].startswith("sbw-quality --mismatch-sweep")
    assert document["sweep"]["duration_s"] == 2.0 and document["sweep"]["fraction"] == 0.05
    assert document["sweep"]["summary"][0]["false_alarms"] == 16 and len(document["sweep"]["rows"]) == 96
    assert len(document["runs"]) == 96 and document["runs"][0]["sweep"]["pattern"] == "++++"
    assert document["runs"][0]["source"].startswith("<mismatch-sweep>/")
    assert [t["verdict"] for t in document["targets"]] == ["FAIL", "PASS"]


def test_help_names_the_sweep_flags():
    text = quality.build_parser().format_help()
    assert "--mismatch-sweep" in text and "--sweep-duration" in text and "--sweep-seeds" in text


@pytest.mark.parametrize("argv, named", [
    (["--mismatch-sweep", "--scenarios", "paper-fig8"], "--mismatch-sweep cannot be combined with --scenarios"),
    (["--mismatch-sweep", "--quick"], "--mismatch-sweep cannot be combined with --quick"),
    (["--sweep-seeds", "2"], "--sweep-duration and --sweep-seeds need --mismatch-sweep"),
    (["--sweep-duration", "0"], "argument --sweep-duration: must be a finite number of seconds > 0, got '0'")])
def test_sweep_flag_errors_exit_2(argv, named, tmp_path, capsys):
    assert quality.main([*argv, "--json", str(tmp_path / "q.json")]) == 2
    assert _one_error_line(capsys).startswith(f"sbw-quality: error: command line: {named}")
    assert not (tmp_path / "q.json").exists()
