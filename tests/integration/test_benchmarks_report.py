"""Aggregation, sweep, tables, timing and the generated documents, on synthetic data (fast)."""

from __future__ import annotations

import sys
from pathlib import Path

# benchmarks/ is not an installed package (pyproject lists ecu, plant, sbwbus, sbwsim): make the
# repository root importable also under a bare ``pytest`` or from another directory
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import json
import math

import numpy as np
import pytest

from benchmarks.baselines.decision import DebouncedStates, calibrate_thresholds, peak_level
from benchmarks.report import console, cpu_model, machine_info, markdown, write_json
from benchmarks.sweep import alarm_count, alarm_delay, episodes, summarize_sweep
from benchmarks.tables import format_detection, format_speed, markdown_table, summarize_detection, text_table
from benchmarks.timing import Target, result, sample_statistics, time_calls
from ecu.metrics import FaultInterval, score
from ecu.fdi.model import FAULT_NAMES
from ecu.fdi.monitor import FaultState

PERIOD = 0.01
OK, SUSPECTED, CONFIRMED, NOT_ISOLABLE = (int(s) for s in (FaultState.OK, FaultState.SUSPECTED,
                                                            FaultState.CONFIRMED, FaultState.NOT_ISOLABLE))


def _record(method, scenario, seed, confirm_at=None, wrong_at=None, fault="yaw_rate_sensor"):
    """A run record scored by ecu.metrics.score from synthetic states (10 s, fault on 4-8 s)."""
    time_s = np.arange(1000) * PERIOD
    faulty = scenario != "no-fault"
    truth = {name: np.zeros(time_s.size) for name in FAULT_NAMES}
    intervals = []
    if faulty:
        truth[fault][(time_s >= 4.0) & (time_s < 8.0)] = 0.03
        intervals = [FaultInterval(fault, 4.0, 8.0)]
    states = {name: np.zeros(time_s.size, dtype=np.int8) for name in FAULT_NAMES}
    reconstructed = {name: np.zeros(time_s.size) for name in FAULT_NAMES}
    if confirm_at is not None:
        states[fault][(time_s >= confirm_at - 0.5) & (time_s < confirm_at)] = SUSPECTED
        states[fault][(time_s >= confirm_at) & (time_s < 8.0)] = CONFIRMED
        reconstructed[fault][:] = truth[fault] * 0.9
    if wrong_at is not None:
        other = "damping"
        states[other][(time_s >= wrong_at) & (time_s < wrong_at + 1.0)] = CONFIRMED
    metrics = score(time_s, truth, reconstructed, states, intervals, [()] * time_s.size, scenario, PERIOD)
    return {"method": method, "scenario": scenario, "period_s": PERIOD, "seed": seed, "noise": True,
            "metrics": metrics, "confirmed_alone_s": {}}


@pytest.fixture
def records():
    return [
        _record("a", "step", 1, confirm_at=4.5), _record("a", "step", 2, confirm_at=4.7),
        _record("b", "step", 1, confirm_at=5.0, wrong_at=6.0), _record("b", "step", 2),
        _record("a", "no-fault", 1), _record("b", "no-fault", 1, wrong_at=2.0),
    ]


def test_summary_rows_per_method_adjacent_and_counted(records):
    rows = summarize_detection(records, ("a", "b"), ("step", "no-fault"))
    assert [(r["scenario"], r["method"]) for r in rows] == [("step", "a"), ("step", "b"),
                                                           ("no-fault", "a"), ("no-fault", "b")]
    a, b, free_a, free_b = rows
    assert a["isolated"] == 2 and a["isolation_rate"] == 1.0 and a["wrong_runs"] == 0
    assert a["detection_median"] == pytest.approx(0.1)           # suspected 0.5 s before confirmation: 0, 0.2
    assert a["rmse_median"] == pytest.approx(0.1)
    assert b["isolated"] == 1 and b["wrong_runs"] == 1
    assert b["detection_p90"] is None                            # one of two runs never detected
    assert free_a["false_alarms_per_min"] == 0.0 and free_b["false_alarms_per_min"] == pytest.approx(6.0)


def test_detection_tables_text_and_markdown(records):
    rows = summarize_detection(records, ("a", "b"), ("step", "no-fault"))
    text = format_detection(rows)
    assert text.splitlines()[0].split()[:4] == ["scenario", "period", "fault", "method"]
    assert "never" in text and "2/2" in text and "6.00" in text
    md = format_detection(rows, markdown=True).splitlines()
    assert md[1].startswith("| --- |") and len(md) == 2 + len(rows)


def test_table_helpers_align_and_escape():
    assert text_table(("a", "bb"), [("xxx", "y")]).splitlines() == ["a    bb", "xxx  y"]
    assert "\\|" in markdown_table(("h",), [("a|b",)])


def test_speed_rows_and_targets():
    measured = sample_statistics([500.0, 600.0, 700.0])
    row = result("thing", measured, baseline=sample_statistics([1000.0]), baseline_name="ref",
                 target=Target("median", "<=", 1.0))
    assert row["median"] == pytest.approx(0.6) and row["verdict"] == "PASS" and row["target"] == "median <= 1 µs"
    assert Target("steps_per_s", ">=", 10.0, "steps/s").verdict(5.0) == "FAIL"
    assert Target("median", "<=", 1.0).verdict(None) == "FAIL"
    loop = dict(result("loop", measured), overruns=3, slots=100, overrun_percent=3.0)
    replay = {"name": "replay", "unit": "steps/s", "steps_per_s": 1234.0, "frames_per_s": 5678.0, "note": "n"}
    memory = {"name": "rss", "unit": "MiB", "start_mib": 100.0, "end_mib": 100.5, "max_mib": 101.0,
              "growth_after_10pct_mib": 0.2, "note": "n"}
    text = format_speed([row, loop, replay, memory])
    assert "PASS" in text and "overruns 3/100 (3.00 %)" in text and "1,234" in text and "max 101.0 MiB" in text
    timed = time_calls(lambda x: x + 1, [(1,), (2,)], repetitions=5)
    assert timed["batch"] == 2 and timed["samples"] == 5 and timed["median"] > 0.0


def test_threshold_calibration_from_peaks():
    stats = np.array([[9.0, 9.0], [1.0, 2.0], [3.0, 0.5], [2.0, 1.0]])
    np.testing.assert_array_equal(peak_level(stats, skip_steps=1), [3.0, 2.0])
    np.testing.assert_allclose(calibrate_thresholds([np.array([3.0, 2.0]), np.array([1.0, 4.0])]), [3.3, 4.4])
    with pytest.raises(ValueError):
        calibrate_thresholds([np.array([0.0, 1.0])])


def test_debounced_states_settle_confirm_and_ambiguous():
    states = DebouncedStates(PERIOD, settle_s=0.1)
    assert all(states.update(isolated=("damping",)) == (OK,) * 4 for _ in range(10))   # settling
    seen = [states.update(isolated=("damping",))[3] for _ in range(50)]
    assert seen[0] == SUSPECTED and seen[-1] == CONFIRMED and seen.count(SUSPECTED) == 49
    result_states = [states.update(ambiguous=FAULT_NAMES) for _ in range(50)][-1]
    assert result_states[0] == NOT_ISOLABLE and states.candidates == FAULT_NAMES


def test_sweep_episodes_alarms_and_delays():
    s = np.array([0, 2, 2, 2, 0, 2, 0, 2, 2, 2, 2, 0], dtype=float)
    starts, ends = episodes(s > 1.0)
    assert starts.tolist() == [1, 5, 7] and ends.tolist() == [4, 6, 11]
    assert alarm_count(s, 1.0, window_steps=3, skip_steps=0) == 2
    assert alarm_count(s, 1.0, window_steps=3, skip_steps=2) == 1       # the first is cut by settling
    assert alarm_delay(s, 1.0, 3, 0, start_step=2, period_s=0.5) == pytest.approx(2.5)
    assert alarm_delay(s, 1.0, 3, 0, start_step=8, period_s=0.5) == pytest.approx(0.0)   # running: counts from 8
    assert math.isinf(alarm_delay(s, 1.0, 5, 0, start_step=0, period_s=0.5))


def test_sweep_summary_with_missed_runs():
    free = [{"method": "m", "period_s": 0.01, "alarms": [4, 0], "minutes": 2.0}]
    faulty = [{"method": "m", "period_s": 0.01, "delays": [0.1, 0.5]},
              {"method": "m", "period_s": 0.01, "delays": [0.3, None]}]
    (curve,) = summarize_sweep(free, faulty, multipliers=(0.5, 2.0))
    low, high = curve["points"]
    assert low["false_alarms_per_min"] == 2.0 and low["delay_median_s"] == pytest.approx(0.2)
    assert high["false_alarms_per_min"] == 0.0 and high["delay_median_s"] is None     # median is "never"


def _document(tmp_path, records):
    rows = summarize_detection(records, ("a", "b"), ("step", "no-fault"))
    figure = tmp_path / "docs" / "figures" / "x.png"
    return {"command": "python -m benchmarks.run --quick", "wall_time_s": 12.3,
            "machine": {"platform": "Linux-x", "cpu_model": "Some CPU", "cpu_count": 2, "python": "3.11.7",
                        "git_commit": "abc123", "git_dirty": False, "load_average_before_speed": [0.5, 0.4, 0.3]},
            "plan": {"quick": True, "scenarios": ["step", "no-fault"], "periods_s": [0.01], "seeds": 2,
                     "calibration_seeds": [1001, 1002], "jobs": 2},
            "methods": {"a": "method a", "b": "method b"},
            "speed": [result("thing", sample_statistics([500.0]), target=Target("median", "<=", 1.0))],
            "detection": {"summary": rows, "thresholds": {"0.01": {"b": [1.5]}}, "channels": {"b": ("nis",)}},
            "figures": {"sweep": str(figure)}}


def test_markdown_and_console_documents(tmp_path, records):
    document = _document(tmp_path, records)
    page = markdown(document, tmp_path / "docs" / "benchmarks.md")
    for text in ("python -m benchmarks.run --quick", "Some CPU", "abc123", "## Speed", "## Detection quality",
                 "](figures/x.png)", "b: nis=1.5", "* **a**: method a"):
        assert text in page, text
    out = console(document)
    assert out.startswith("SPEED") and "DETECTION QUALITY" in out


def test_json_is_strict(tmp_path, records):
    document = _document(tmp_path, records)
    path = tmp_path / "out" / "results.json"
    write_json(document, path)
    assert json.loads(path.read_text())["plan"]["seeds"] == 2
    with pytest.raises(ValueError):
        write_json({"x": math.inf}, path)


def test_machine_info_fields():
    info = machine_info()
    assert set(info) >= {"platform", "cpu_model", "cpu_count", "python", "git_commit"}
    assert cpu_model() is None or isinstance(cpu_model(), str)


def test_render_only_rewrites_the_page_from_the_json(tmp_path, records, capsys):
    from benchmarks.run import main
    document = _document(tmp_path, records)
    out, doc = tmp_path / "results.json", tmp_path / "docs" / "benchmarks.md"
    write_json(document, out)
    assert main(["--render-only", "--out", str(out), "--doc", str(doc)]) == 0
    assert "## Detection quality" in doc.read_text() and "DETECTION QUALITY" in capsys.readouterr().out
    assert main(["--render-only", "--out", str(tmp_path / "missing.json"), "--doc", str(doc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m benchmarks.run: error: <flag --out>: --out = "), err
