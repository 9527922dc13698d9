"""benchmarks.rates: exact intervals, the sweep expansion and the aggregation (no long simulation)."""

from __future__ import annotations

import math

import pytest
from scipy import stats

from benchmarks import rates
from benchmarks.rates import FA, MI, RunSpec
from ecu.fdi.decision import DecisionTuning
from sbwbus.errors import ConfigError


# ----------------------------------------------------------------------------- intervals
@pytest.mark.parametrize("hours", [1.0, 0.25, 10.0])
def test_garwood_zero_events_is_3_689_over_t(hours):
    lower, upper = rates.garwood(0, hours)
    assert lower == 0.0
    assert upper == pytest.approx(3.689 / hours, rel=1e-3)
    assert upper == pytest.approx(-math.log(0.025) / hours, rel=1e-12)


@pytest.mark.parametrize("events, expected", [(1, (0.0253, 5.572)), (5, (1.6235, 11.668)), (10, (4.7954, 18.390))])
def test_garwood_known_values(events, expected):
    lower, upper = rates.garwood(events, 1.0)
    assert lower == pytest.approx(expected[0], abs=5e-4)
    assert upper == pytest.approx(expected[1], abs=5e-3)
    lower2, upper2 = rates.garwood(events, 2.0)            # a rate: scales with 1 / exposure
    assert (lower2, upper2) == pytest.approx((lower / 2.0, upper / 2.0))


@pytest.mark.parametrize("trials", [1, 14, 70, 1000])
def test_clopper_pearson_zero_successes(trials):
    lower, upper = rates.clopper_pearson(0, trials)
    assert lower == 0.0
    assert upper == pytest.approx(1.0 - 0.025 ** (1.0 / trials), rel=1e-9)


@pytest.mark.parametrize("successes, trials", [(0, 20), (1, 20), (5, 10), (3, 70), (10, 10)])
def test_clopper_pearson_matches_scipy_exact(successes, trials):
    ci = stats.binomtest(successes, trials).proportion_ci(0.95, method="exact")
    assert rates.clopper_pearson(successes, trials) == pytest.approx((ci.low, ci.high), abs=1e-9)


def test_clopper_pearson_known_value_and_all_successes():
    assert rates.clopper_pearson(5, 10) == pytest.approx((0.1871, 0.8129), abs=1e-4)
    lower, upper = rates.clopper_pearson(10, 10)
    assert upper == 1.0 and lower == pytest.approx(0.025 ** 0.1)


@pytest.mark.parametrize("call", [lambda: rates.garwood(-1, 1.0), lambda: rates.garwood(0, 0.0),
                                  lambda: rates.clopper_pearson(0, 0), lambda: rates.clopper_pearson(3, 2)])
def test_interval_arguments_checked(call):
    with pytest.raises(ValueError):
        call()


# ----------------------------------------------------------------------------- expansion
def test_with_product_adds_the_calibrated_value_once():
    assert rates.with_product((1.0, 1e2), 1.0) == (1.0, 1e2)
    assert rates.with_product((1.0, 1e2), 3.0) == (3.0, 1.0, 1e2)


def test_full_plan_expansion():
    plan = rates.make_plan(False, 1.0, 0.001)
    assert plan.fa_declared == (1.0, 1e2, 1e3, 1e4, 1e5) and plan.mi_declared == (0.1, 0.03, 0.01, 0.001)
    specs = rates.expand(plan)
    fa = [s for s in specs if s.study == FA]
    mi = [s for s in specs if s.study == MI]
    product = [s for s in fa if s.declared == 1.0]
    # product: 3 shipped fault-free scenarios x 2 seeds + the whole 3 x 16 mismatch grid
    shipped = [s for s in product if s.pattern is None]
    assert sorted({s.scenario for s in shipped}) == sorted(rates.FAULT_FREE_SCENARIOS)
    assert len(shipped) == 3 * len(plan.fa_product.shipped_seeds)
    grid = {(s.speed_m_per_s, s.pattern) for s in product if s.pattern is not None}
    assert grid == {(v, p) for v in (5.0, 10.0, 15.0) for p in range(16)}
    # every other rate: the same subset, one configuration in 3 = each sign pattern exactly once
    others = {}
    for s in fa:
        if s.declared != 1.0:
            others.setdefault(s.declared, []).append(s)
    assert sorted(others) == [1e2, 1e3, 1e4, 1e5]
    subsets = {d: sorted((s.speed_m_per_s, s.pattern, s.seed) for s in runs if s.pattern is not None)
               for d, runs in others.items()}
    first = next(iter(subsets.values()))
    assert all(subset == first for subset in subsets.values())
    assert sorted(p for _, p, _ in first) == list(range(16))
    assert {v for v, _, _ in first} == {5.0, 10.0, 15.0}
    assert {(v, p) for v, p, _ in first} <= grid
    # mis-isolation: every declared value x every scenario x every seed, nothing overridden but it
    assert len(mi) == 4 * len(rates.MI_SCENARIOS) * len(plan.mi_seeds)
    assert {(s.declared, s.scenario, s.seed) for s in mi} == {
        (d, n, k) for d in plan.mi_declared for n in rates.MI_SCENARIOS for k in plan.mi_seeds}
    assert len(set(specs)) == len(specs)


def test_full_plan_fits_the_budget_and_quick_is_small():
    def simulated_s(plan):
        total = 0.0
        for s in rates.expand(plan):
            total += s.duration_s if s.duration_s is not None else rates.load_scenario(s.scenario).duration_s
        return total
    full = simulated_s(rates.make_plan(False, 1.0, 0.001))
    quick = simulated_s(rates.make_plan(True, 1.0, 0.001))
    assert 2.0 * 3600 <= full <= 3.0 * 3600          # ~0.4 s wall per simulated s per job on 2 shared cores
    assert quick <= 0.3 * 3600


def test_build_scenario_mismatch_and_shipped():
    spec = RunSpec(FA, 1e3, "no-fault-60s", 7, 30.0, 10.0, 15)
    scenario = rates.build_scenario(spec)
    assert scenario.speed_m_per_s == 10.0 and scenario.duration_s == 30.0 and scenario.seed == 7
    assert scenario.mismatch.as_dict() == dict(rates.sign_patterns(0.05)[15], steering_damping=0.0)
    assert set(rates.sign_patterns(0.05)[15].values()) == {-0.05}
    assert spec.source == "mismatch" and spec.label == "no-fault-60s@10m/s-p15#7"
    shipped = rates.build_scenario(RunSpec(MI, 0.01, "paper-fig9-11", 3))
    assert shipped.duration_s == 16.0 and shipped.seed == 3 and len(shipped.faults) == 2
    cut = rates.build_scenario(RunSpec(FA, 1.0, "random-steer-no-fault", 2, 20.0))
    assert cut.duration_s == 20.0 and cut.speed_m_per_s == 7.0


def test_decision_override_touches_one_field():
    base = DecisionTuning(false_alarms_per_hour=1.0, mis_isolation_probability=0.001)
    fa = rates.decision_for(RunSpec(FA, 1e4, "no-fault-60s", 1), base)
    mi = rates.decision_for(RunSpec(MI, 0.03, "yaw-rate-step", 1), base)
    assert (fa.false_alarms_per_hour, fa.mis_isolation_probability) == (1e4, 0.001)
    assert (mi.false_alarms_per_hour, mi.mis_isolation_probability) == (1.0, 0.03)


def test_thresholds_follow_the_declared_rates():
    th = rates.thresholds_for(DecisionTuning(), false_alarms_per_hour=1.0, mis_isolation_probability=0.001)
    assert th["detect"] == pytest.approx(math.log(10 * 3600 / 0.01))       # 11 hypotheses, 10 ms
    # DecisionTuning's default separation window 0.5 s: 50 onset candidates at 10 ms
    assert th["isolate"] == pytest.approx(math.log(9 / 0.001) + math.log(50))


# ----------------------------------------------------------------------------- aggregation
def _fa_metrics(duration, episodes=(), confirmed=0):
    return {"duration_s": duration, "false_alarms": confirmed,
            "false_alarm_events": [{"target": "damping", "time": 1.0}] * confirmed,
            "non_ok_episodes": [{"start": s, "duration_s": d, "states": {}} for s, d in episodes],
            "non_ok_time_s": sum(d for _, d in episodes)}


def _mi_metrics(duration, faults, events):
    return {"duration_s": duration, "false_alarms": len(events), "false_alarm_events": events,
            "faults": [dict(f, isolated=True) for f in faults]}


def test_false_alarm_aggregation_with_fake_records():
    records = [
        rates.record_from_metrics(RunSpec(FA, 1.0, "no-fault-60s", 1), _fa_metrics(1800.0)),
        rates.record_from_metrics(RunSpec(FA, 1.0, "no-fault-60s", 1, 1800.0, 5.0, 0), _fa_metrics(1800.0)),
        rates.record_from_metrics(RunSpec(FA, 1e4, "no-fault-60s", 1), _fa_metrics(360.0, [(10.0, 2.0)], 1)),
        rates.record_from_metrics(RunSpec(FA, 1e4, "no-fault-60s", 1, 360.0, 5.0, 0),
                                  _fa_metrics(360.0, [(5.0, 1.0), (300.0, 60.0)])),
        rates.record_from_metrics(RunSpec(MI, 0.01, "yaw-rate-step", 1), _mi_metrics(14.0, [], [])),
    ]
    assert records[3]["open_at_end"] and not records[2]["open_at_end"]
    rows = rates.summarize_false_alarms(records, (1.0, 1e2, 1e4), 1.0, DecisionTuning())
    assert [r["declared_per_hour"] for r in rows] == [1.0, 1e4]               # rows without runs left out
    product, high = rows
    assert product["product"] and not high["product"]
    assert product["hours"] == pytest.approx(1.0) and product["runs"] == 2
    assert product["detections"]["events"] == 0
    assert product["detections"]["ci95_per_hour"] == pytest.approx([0.0, 3.6889], abs=1e-4)
    assert product["pass"] and not product["demonstrated"]
    assert high["hours"] == pytest.approx(0.2)
    assert high["detections"]["events"] == 3 and high["detections"]["per_hour"] == pytest.approx(15.0)
    assert high["confirmed"]["events"] == 1 and high["confirmed"]["per_hour"] == pytest.approx(5.0)
    lower, upper = rates.garwood(3, 0.2)
    assert high["detections"]["ci95_per_hour"] == pytest.approx([lower, upper])
    assert high["pass"] and high["demonstrated"]
    assert high["open_at_end"] == 1 and high["non_ok_fraction"] == pytest.approx(63.0 / 720.0)
    assert high["by_source"]["shipped"]["detections"] == 1 and high["by_source"]["mismatch"]["detections"] == 2
    assert high["h_detect"] == pytest.approx(math.log(10 * 3600 / (0.01 * 1e4)))
    violated = rates.summarize_false_alarms(
        [rates.record_from_metrics(RunSpec(FA, 1.0, "no-fault-60s", 1), _fa_metrics(3600.0, [(1.0, 1.0)] * 5))],
        (1.0,), 1.0, DecisionTuning())[0]
    assert violated["detections"]["per_hour"] == 5.0 and not violated["pass"]


def test_mis_isolation_aggregation_with_fake_records():
    one = [{"target": "yaw_rate_sensor", "start": 4.0, "end": 10.0, "wrong_confirmations": 0}]
    two = [{"target": "yaw_rate_sensor", "start": 4.0, "end": 12.0, "wrong_confirmations": 1},
           {"target": "damping", "start": 4.0, "end": 12.0, "wrong_confirmations": 1}]
    wrong = [{"target": "cornering_stiffness", "time": 4.4}, {"target": "damping", "time": 1.0}]
    records = [rates.record_from_metrics(RunSpec(MI, 0.01, "yaw-rate-step", seed), _mi_metrics(14.0, one, []))
               for seed in range(1, 9)]
    records.append(rates.record_from_metrics(RunSpec(MI, 0.01, "paper-fig9-11", 1), _mi_metrics(16.0, two, wrong)))
    records.append(rates.record_from_metrics(RunSpec(MI, 0.001, "paper-fig9-11", 1),
                                             _mi_metrics(16.0, [dict(f, wrong_confirmations=0) for f in two], [])))
    records.append(rates.record_from_metrics(RunSpec(FA, 1.0, "no-fault-60s", 1), _fa_metrics(60.0)))
    assert records[8]["wrong_total"] == 2 and records[8]["wrong_outside_windows"] == 1
    rows = rates.summarize_mis_isolation(records, (0.1, 0.01, 0.001), 0.001, DecisionTuning())
    assert [r["declared"] for r in rows] == [0.01, 0.001]
    row, product = rows
    assert row["injections"] == 10 and row["mis_isolated"] == 2 and row["fraction"] == pytest.approx(0.2)
    assert row["runs"] == 9 and row["runs_with_wrong"] == 1
    assert row["ci95"] == pytest.approx(list(rates.clopper_pearson(2, 10)))
    assert not row["pass"] and not row["demonstrated"]
    assert row["per_scenario"]["paper-fig9-11"] == {"injections": 2, "mis_isolated": 2, "isolated": 2}
    assert row["per_scenario"]["yaw-rate-step"]["mis_isolated"] == 0
    assert row["wrong_confirmations_total"] == 2 and row["wrong_outside_windows"] == 1
    assert row["h_isolate"] == pytest.approx(math.log(9 / 0.01) + math.log(50))   # + ln(0.5 s / 10 ms)
    assert product["product"] and product["mis_isolated"] == 0 and product["pass"] and not product["demonstrated"]
    assert product["ci95"][1] == pytest.approx(1.0 - 0.025 ** 0.5)


def test_report_renders_from_a_document():
    fa = [rates.record_from_metrics(RunSpec(FA, d, "no-fault-60s", 1), _fa_metrics(600.0, [(3.0, 1.0)] * (d > 10)))
          for d in (1.0, 1e5)]
    mi = [rates.record_from_metrics(RunSpec(MI, d, "yaw-rate-step", 1),
                                    _mi_metrics(14.0, [{"target": "yaw_rate_sensor", "start": 4.0, "end": 10.0,
                                                        "wrong_confirmations": 0}], [])) for d in (0.1, 0.001)]
    plan = rates.make_plan(True, 1.0, 0.001)
    document = {
        "command": "python -m benchmarks.rates --quick", "wall_time_s": 12.0, "runs": 4, "simulated_hours": 0.35,
        "machine": {"git_commit": "abc", "cpu_model": "cpu", "cpu_count": 2, "python": "3.11", "dirty_paths": []},
        "calibration": {"false_alarms_per_hour": 1.0, "mis_isolation_probability": 0.001},
        "plan": dict(rates.dataclasses.asdict(plan), jobs=2),
        "false_alarms": rates.summarize_false_alarms(fa, plan.fa_declared, 1.0, DecisionTuning()),
        "mis_isolation": rates.summarize_mis_isolation(mi, plan.mi_declared, 0.001, DecisionTuning()),
    }
    text = rates.console(document)
    assert "1 (product)" in text and "0.001 (product)" in text and "PASS" in text
    page = rates.markdown(document)
    assert "| 1 (product) |" in page and "Clopper" in page and "Garwood" in page
    assert "3.7 fault-free hours" in page                   # what 0 events would need at 1 /h


def test_parser_defaults(tmp_path):
    args = rates.build_parser().parse_args([])
    assert args.jobs == 2 and not args.quick
    assert args.json == rates.ROOT / "benchmarks" / "rates.json" and args.doc == rates.ROOT / "docs" / "rates.md"
    args = rates.build_parser().parse_args(["--quick", "--jobs", "1", "--json", str(tmp_path / "r.json")])
    assert args.quick and args.jobs == 1 and args.json == tmp_path / "r.json"
    with pytest.raises(ConfigError, match="^command line: argument --jobs: must be an integer >= 1, got '0'$"):
        rates.build_parser().parse_args(["--jobs", "0"])


def test_bad_flag_is_one_line_exit_2(tmp_path, capsys):
    assert rates.main(["--jobs", "0", "--json", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [
        "python -m benchmarks.rates: error: command line: argument --jobs: must be an integer >= 1, got '0'"], err
    assert not (tmp_path / "r.json").exists()


def test_verdicts_demonstrated_and_significant():
    def mi_row(k, n, declared):
        lower, upper = rates.clopper_pearson(k, n)
        return {"declared": declared, "ci95": [lower, upper], "pass": k / n <= declared, "demonstrated": upper <= declared}
    assert rates._verdict(mi_row(0, 1000, 0.01)) == "PASS (demonstrated)"
    assert rates._verdict(mi_row(0, 70, 0.001)) == "PASS"
    assert rates._verdict(mi_row(9, 70, 0.1)) == "FAIL"                     # 0.129, interval holds 0.1
    assert rates._verdict(mi_row(5, 70, 0.01)) == "FAIL (significant)"      # lower bound 0.024 > 0.01
    lower, upper = rates.garwood(5, 1.0)
    fa = {"declared_per_hour": 1.0, "detections": {"ci95_per_hour": [lower, upper]}, "pass": False,
          "demonstrated": False}
    assert rates._verdict(fa) == "FAIL (significant)"


def test_render_only_rewrites_the_page_from_the_json(tmp_path, capsys):
    mi = [rates.record_from_metrics(RunSpec(MI, 0.1, "paper-fig9-11", 1), _mi_metrics(
        16.0, [{"target": "damping", "start": 4.0, "end": 12.0, "wrong_confirmations": 1}],
        [{"target": "cornering_stiffness", "time": 4.4}]))]
    plan = rates.make_plan(True, 1.0, 0.001)
    document = {
        "command": "python -m benchmarks.rates --quick", "wall_time_s": 1.0, "runs": 1, "simulated_hours": 0.01,
        "machine": {"git_commit": "abc", "cpu_model": "cpu", "cpu_count": 2, "python": "3.11", "dirty_paths": []},
        "calibration": {"false_alarms_per_hour": 1.0, "mis_isolation_probability": 0.001},
        "plan": dict(rates.dataclasses.asdict(plan), jobs=2), "false_alarms": [],
        "mis_isolation": rates.summarize_mis_isolation(mi, plan.mi_declared, 0.001, DecisionTuning()), "records": mi,
    }
    path, doc = tmp_path / "rates.json", tmp_path / "rates.md"
    rates.write_json(document, path)
    assert rates.main(["--render-only", "--json", str(path), "--doc", str(doc)]) == 0
    page = doc.read_text(encoding="utf-8")
    assert "`paper-fig9-11#1`" in page and "onset + 0.40 s" in page and "FAIL" in capsys.readouterr().out
    assert rates.main(["--render-only", "--json", str(tmp_path / "missing.json"), "--doc", str(doc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("python -m benchmarks.rates: error: <flag --json>: --json = "), err
