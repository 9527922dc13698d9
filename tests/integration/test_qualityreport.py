"""sbwsim.qualityreport: the README's measured-quality section from sbw-quality JSON reports."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from sbwsim import quality, qualityreport

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.integration.test_quality import _fault, _record, _sweep_record  # noqa: E402  (the fake run records)

MACHINE = {"platform": "Linux-test", "python": "3.11.7", "cpu_count": 2}


def _document(rows, runs, command="sbw-quality --seeds 2", **extra):
    return {"command": command, "git_commit": "0123456789abcdef" * 2 + "01234567", "machine": MACHINE,
            "wall_time_s": 12.3, "summary": rows, "runs": runs, **extra}


def _write(path, document):
    path.write_text(json.dumps(document))
    return path


def test_render_new_statistics_and_targets(tmp_path):
    records = [_record([_fault(detection=0.04, isolation=0.2, clear=0.3, cycles=1)], "yaw-rate-step", seed=s)
               for s in (1, 2)]
    records += [_record([], "no-fault-60s", seed=s, non_ok=1, non_ok_s=0.2) for s in (1, 2)]
    path = _write(tmp_path / "q.json", _document(quality.summarize(records), records))
    text = qualityreport.render([path])
    assert "`sbw-quality --seeds 2` — 4 runs in 12 s on 2 CPUs" in text and "commit `0123456789`" in text
    header = next(line for line in text.splitlines() if line.startswith("scenario"))
    assert {"iso_p90", "clr_p90", "cycles", "stale", "NOK/min"} <= set(header.split())
    assert "PASS  sensor step detection: yaw-rate-step @ 10 ms detection_p90 <= 0.05: yaw_rate_sensor=0.040" in text
    assert "PASS  sensor step isolation: yaw-rate-step @ 10 ms isolation_p90 <= 0.3: yaw_rate_sensor=0.200" in text
    assert "PASS  clearing: yaw-rate-step: yaw-rate-step @ 10 ms clear_p90 <= 0.5: yaw_rate_sensor=0.300" in text
    assert "INFO  fault-free non-ok episodes /min: no-fault-60s: no-fault-60s @ 10 ms " \
           "non_ok_episodes_per_min: None=1.000" in text
    assert text.splitlines()[-1].endswith(" reported.") and "1 reported" in text.splitlines()[-1]


def test_render_an_older_report_without_the_new_statistics(tmp_path):
    records = [_record([_fault(detection=0.04, isolation=0.2)], "yaw-rate-step", seed=s) for s in (1, 2)]
    rows = [{key: value for key, value in row.items()
             if key not in ("isolation_p90", "clear_p90", "clear_measured", "clear_median", "max_cycles",
                            "max_flaps", "stale", "wrong_confirmations", "false_alarms", "non_ok_episodes",
                            "non_ok_episodes_per_min", "non_ok_time_s")}
            for row in quality.summarize(records)]
    text = qualityreport.render([_write(tmp_path / "old.json", _document(rows, records))])
    assert "n/a" in text
    assert "SKIP  sensor step isolation: yaw-rate-step @ 10 ms isolation_p90 <= 0.3: not in report" in text
    assert "PASS  sensor step detection: yaw-rate-step @ 10 ms detection_p90 <= 0.05" in text


def test_render_a_sweep_report(tmp_path):
    runs = quality.sweep_runs(duration_s=10.0, seeds=1)
    records = [_sweep_record(run) for run in runs]
    records[7] = _sweep_record(runs[7], non_ok=[(0.3, ["suspected"])])
    report = quality.summarize_sweep(records)
    sweep = {"base": "no-fault-60s.toml", "speeds_m_per_s": [5.0, 10.0, 15.0], "fraction": 0.05,
             "parameters": list(quality.SWEEP_PARAMETERS), "duration_s": 10.0, **report}
    path = _write(tmp_path / "sweep.json", _document([], records, "sbw-quality --mismatch-sweep", sweep=sweep))
    text = qualityreport.render([path])
    assert "Mismatch sweep (10 s fault-free drives of `no-fault-60s.toml` at 5, 10, 15 m/s" in text
    assert "total @ 10 ms: 48 runs, 0 confirmed false alarms (0 runs), 1 non-ok episodes (1 runs, 0.30 s)" in text
    flagged = [line for line in text.splitlines() if line.startswith("10ms ")]
    assert len(flagged) == 1 and runs[7].pattern in flagged[0]       # only the run that flagged
    assert "PASS  mismatch sweep: confirmed false alarms" in text and "FAIL  mismatch sweep: non-ok" in text
    assert "sensor step detection" not in text                       # no scenario rows: no scenario targets
    assert text.splitlines()[-1] == "1 passed, 1 failed, 0 skipped."


def test_update_writes_between_the_markers(tmp_path):
    records = [_record([], "no-fault-60s")]
    path = _write(tmp_path / "q.json", _document(quality.summarize(records), records))
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{qualityreport.BEGIN}\nold\n{qualityreport.END}\n\nafter\n")
    assert qualityreport.main([str(path), "--update", str(readme)]) == 0
    content = readme.read_text()
    assert "old" not in content and content.endswith(f"{qualityreport.END}\n\nafter\n")
    assert qualityreport.render([path]) in content
