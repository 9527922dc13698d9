"""sbwsim.campaignspec: validation of campaign files, deterministic expansion, stable run ids."""

from __future__ import annotations

import json
import textwrap
import tomllib
import types
from pathlib import Path

import numpy as np
import pytest

from plant.scenario import SCENARIO_DIR, parse_scenario
from sbwbus.errors import ConfigError
from sbwsim import campaign, campaignspec
from sbwsim.campaignspec import expand, load_campaign, parse_campaign, run_body, run_id

SHIPPED = Path(campaignspec.__file__).resolve().parent / "campaigns"
BASE = """\
[campaign]
name = "t"
seed = 5
replicates = 2
periods_s = [0.01]

[base]
scenario = "yaw-rate-step"
duration_s = 6.0
"""


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def test_shipped_campaigns_load_and_expand():
    sweep = load_campaign(SHIPPED / "yaw-step-sweep.toml")
    specs = expand(sweep)
    assert len(specs) == 2 * 3 * 3 * 2 == 36
    assert len({spec.run_id for spec in specs}) == 36
    # the first axis varies slowest, seeds fastest
    assert [spec.cell["speed_m_s"] for spec in specs[:18]] == [5.0] * 18
    assert [spec.cell["seed"] for spec in specs[:4]] == [1, 2, 1, 2]
    assert [spec.cell["false_alarms_per_hour"] for spec in specs[:6:2]] == [0.1, 1.0, 10.0]
    first = specs[0].body
    assert first["scenario"]["duration"] == 6.0 and first["scenario"]["speed"] == 5.0
    assert first["scenario"]["fault"][0] == {"target": "yaw_rate_sensor", "shape": "step", "start": 2.0,
                                             "end": 5.0, "amplitude": 0.01}
    assert first["tuning"] == {"false_alarms_per_hour": 0.1}
    quality = load_campaign(SHIPPED / "quality.toml")
    assert len(expand(quality)) == 18 * 2 * 20
    assert len(expand(quality.with_quick())) == 6 * 1 * 3
    nofault = expand(load_campaign(SHIPPED / "robustness-nofault.toml"))
    assert len(nofault) == 2 * 24 and len({spec.run_id for spec in nofault}) == 48
    speeds = sorted(spec.body["scenario"]["speed"] for spec in nofault[:24])
    assert 4.0 <= speeds[0] < 5.1 and 28.9 < speeds[-1] <= 30.0          # one LHS point per stratum
    mismatch = [spec.body["scenario"]["mismatch"] for spec in nofault]
    assert all(abs(value) <= 0.05 for table in mismatch for value in table.values())
    assert len({tuple(value > 0 for value in table.values()) for table in mismatch}) >= 10   # sign patterns
    faults = expand(load_campaign(SHIPPED / "robustness-faults.toml"))
    assert len(faults) == 5 * 8 and {spec.cell["scenario"] for spec in faults} == {
        "yaw-rate-step", "steering-angle-step", "damping-step", "paper-fig8", "yaw-rate-ramp"}


def test_expansion_is_deterministic_and_ids_are_stable(tmp_path):
    path = _write(tmp_path, BASE + '[grid]\nfault_magnitude = [0.01, 0.02]\n'
                  '[sample]\nmethod = "lhs"\npoints = 5\n[sample.ranges]\nspeed_m_s = [4.0, 12.0]\n'
                  'fault_onset_s = [1.0, 2.0]\n')
    first, second = expand(load_campaign(path)), expand(load_campaign(path))
    assert [s.run_id for s in first] == [s.run_id for s in second]
    assert [s.body for s in first] == [s.body for s in second]
    copy = tmp_path / "elsewhere" / "other-name.toml"      # the id depends on the spec, not on the file
    copy.parent.mkdir()
    copy.write_text(path.read_text())
    assert [s.run_id for s in expand(load_campaign(copy))] == [s.run_id for s in first]
    # the id is the hash of what decides the result: key order does not matter, a value does
    body = first[0].body
    shuffled = json.loads(json.dumps(dict(reversed(list(body.items())))))
    assert run_id(shuffled) == first[0].run_id
    assert run_id(dict(body, seed=body["seed"] + 1)) != first[0].run_id
    assert run_id(run_body("x", {"name": "x"}, 0.01, 1)) == "f86c6ed7648acc407747"   # pinned: format change = new ids
    # another seed draws other points
    reseeded = tmp_path / "r.toml"
    reseeded.write_text(path.read_text().replace("seed = 5", "seed = 6"))
    assert {s.cell["speed_m_s"] for s in expand(load_campaign(reseeded))} != {s.cell["speed_m_s"] for s in first}


@pytest.mark.parametrize("method, points", [("lhs", 7), ("sobol", 8)])
def test_sampling_stays_in_range_and_stratifies(tmp_path, method, points):
    path = _write(tmp_path, BASE.replace("replicates = 2", "replicates = 1")
                  + f'[sample]\nmethod = "{method}"\npoints = {points}\n[sample.ranges]\n'
                  'speed_m_s = [4.0, 12.0]\nmismatch_mass = [-0.05, 0.05]\n')
    specs = expand(load_campaign(path))
    assert len(specs) == points
    speeds = np.array([s.cell["speed_m_s"] for s in specs])
    masses = np.array([s.cell["mismatch_mass"] for s in specs])
    assert np.all((speeds >= 4.0) & (speeds <= 12.0)) and np.all((masses >= -0.05) & (masses <= 0.05))
    for values, low, high in ((speeds, 4.0, 12.0), (masses, -0.05, 0.05)):   # one point per stratum
        strata = np.floor((values - low) / (high - low) * points).astype(int)
        assert sorted(strata) == list(range(points))
    for spec in specs:
        assert spec.body["scenario"]["speed"] == spec.cell["speed_m_s"]
        assert spec.body["scenario"]["mismatch"]["mass"] == spec.cell["mismatch_mass"]
        assert "model_mismatch" not in spec.body["scenario"]
        parse_scenario(spec.body["scenario"], "test")


def test_axes_act_on_the_scenario_and_tuning(tmp_path):
    path = _write(tmp_path, BASE + '[grid]\nfault_target = ["steering_angle_sensor"]\nfault_shape = ["sine"]\n'
                  'fault_period_s = [0.5]\nfault_magnitude = [0.004]\nfault_onset_s = [1.5]\nfault_length_s = [2.0]\n'
                  'excitation_scale = [0.5]\nnoise_scale = [2.0]\nfalse_alarms_per_hour = [3.0]\n')
    [spec, _] = expand(load_campaign(path))
    scenario = spec.body["scenario"]
    base = tomllib.loads((SCENARIO_DIR / "yaw-rate-step.toml").read_text())
    assert scenario["fault"] == [{"target": "steering_angle_sensor", "shape": "sine", "start": 1.5, "end": 3.5,
                                  "amplitude": 0.004, "period": 0.5}]
    assert scenario["excitation"]["amplitudes"] == [0.8, 0.4]
    assert scenario["noise"] == {key: 2 * value for key, value in base["noise"].items()}
    assert spec.body["tuning"] == {"false_alarms_per_hour": 3.0}


def test_grid_of_scenarios_and_quick(tmp_path):
    path = _write(tmp_path, """\
        [campaign]
        name = "q"
        replicates = 4
        periods_s = [0.01, 0.001]
        [grid]
        scenario = ["yaw-rate-step", "paper-fig8", "own.toml"]
        [quick]
        replicates = 1
        periods_s = [0.01]
        scenarios = ["own.toml"]
        """)
    (tmp_path / "own.toml").write_text((SCENARIO_DIR / "yaw-rate-step.toml").read_text().replace('name = "yaw-rate-step"', 'name = "own"'))
    specs = expand(load_campaign(path))
    assert len(specs) == 3 * 2 * 4
    assert [(s.body["source"], s.body["period_s"], s.body["seed"]) for s in specs[:5]] == [
        ("yaw-rate-step", 0.01, 1), ("yaw-rate-step", 0.01, 2), ("yaw-rate-step", 0.01, 3),
        ("yaw-rate-step", 0.01, 4), ("yaw-rate-step", 0.001, 1)]
    quick = expand(load_campaign(path).with_quick())
    assert [(s.body["scenario"]["name"], s.body["period_s"], s.body["seed"]) for s in quick] == [("own", 0.01, 1)]


BAD = [
    ("[campaign]\nname = 't'\nfoo = 1\n[base]\nscenario = 'yaw-rate-step'\n", "unknown key campaign.foo = 1"),
    (BASE + "[grid]\nspeed_m_s = []\n", "grid.speed_m_s = [] must be a non-empty list"),
    (BASE + "[grid]\nspeed_m_s = 'fast'\n", "grid.speed_m_s = 'fast' must be a non-empty list"),
    (BASE + "[grid]\nspeed_m_s = [5.0, 'x']\n", "grid.speed_m_s[1] = 'x' must be a number, not str"),
    (BASE + "[grid]\nspeed_m_s = [-1.0]\n", "grid.speed_m_s[0] = -1.0 must be > 0"),
    (BASE + "[grid]\nspeed_m_s = [5.0, 5.0]\n", "grid.speed_m_s = [5.0, 5.0] lists a value twice"),
    (BASE + "[grid]\nwarp_factor = [9]\n", "unknown key grid.warp_factor"),
    (BASE + "[grid]\nfault_target = ['brakes']\n", "grid.fault_target[0] = 'brakes' must be one of"),
    (BASE + "[sample]\nmethod = 'lhs'\npoints = 4\n[sample.ranges]\nspeed_m_s = [5.0, 5.0]\n",
     "sample.ranges.speed_m_s = [5.0, 5.0] is an empty range: low must be < high"),
    (BASE + "[sample]\nmethod = 'lhs'\npoints = 4\n[sample.ranges]\nspeed_m_s = [5.0]\n",
     "sample.ranges.speed_m_s = [5.0] must be a range [low, high]"),
    (BASE + "[sample]\nmethod = 'sobol'\npoints = 6\n[sample.ranges]\nspeed_m_s = [4.0, 9.0]\n",
     "sample.points = 6 must be a power of 2"),
    (BASE + "[sample]\nmethod = 'grid'\npoints = 4\n[sample.ranges]\nspeed_m_s = [4.0, 9.0]\n",
     "sample.method = 'grid' must be one of 'lhs', 'sobol'"),
    (BASE + "[sample]\nmethod = 'lhs'\npoints = 0\n[sample.ranges]\nspeed_m_s = [4.0, 9.0]\n",
     "sample.points = 0 must be an integer >= 1"),
    (BASE + "[sample]\nmethod = 'lhs'\npoints = 4\n[sample.ranges]\nfault_target = [1, 2]\n",
     "sample.ranges.fault_target is a text axis"),
    (BASE.replace("replicates = 2", "replicates = 0"), "campaign.replicates = 0 must be an integer >= 1"),
    (BASE.replace("replicates = 2", "replicates = true"), "campaign.replicates = True must be an integer >= 1"),
    (BASE.replace("periods_s = [0.01]", "periods_s = []"), "campaign.periods_s = [] must be a non-empty list"),
    (BASE.replace("yaw-rate-step", "no-such-scenario"), "unknown scenario 'no-such-scenario'"),
    (BASE.replace("scenario = \"yaw-rate-step\"", "scenario = \"no-fault-60s\"") + "[grid]\nfault_magnitude = [0.1]\n",
     "axis fault_magnitude needs a base scenario with a [[fault]]"),
    (BASE + "[grid]\nfault_target = ['cornering_stiffness']\nfault_magnitude = [-1.2]\n",
     "fault[0].amplitude = -1.2 would make the true cornering_stiffness non-positive"),
    (BASE + "[grid]\nmismatch_mass = [0.6]\n", "grid.mismatch_mass[0] = 0.6 must be < 0.5"),
    (BASE + "[[target]]\nlabel = 'x'\nscenario = 'yaw-rate-step'\nperiod_s = 0.01\nstatistic = 'detection_p90'\n"
            "op = '<'\nlimit = 1.0\n", "target[0].op = '<' must be one of"),
    ("[campaign]\nname = 't'\n", "missing required key base.scenario"),
    ("[campaign\nname = 't'\n", "not valid TOML"),
]


@pytest.mark.parametrize("text, message", BAD)
def test_bad_campaign_file_is_one_line_naming_file_key_and_value(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        expand(load_campaign(path))
    assert message in str(error.value) and str(error.value).startswith(str(path))


@pytest.mark.parametrize("text, message", BAD[:4] + BAD[-6:])
def test_bad_campaign_file_exits_2_with_one_line(tmp_path, capsys, text, message):
    path = _write(tmp_path, text)
    assert campaign.main([str(path), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and err.startswith(f"sbw-campaign: error: {path}: ")
    assert not (tmp_path / "out").exists()


def test_bad_period_names_the_campaign_file(tmp_path, capsys):
    path = _write(tmp_path, BASE.replace("periods_s = [0.01]", "periods_s = [0.01, 0.5]"))
    assert campaign.main([str(path), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "campaign.periods_s[1] = 0.5" in err and str(path) in err


@pytest.mark.parametrize("argv, named", [
    (["--workers", "-1"], "argument --workers: '-1' must be an integer >= 0"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "argument --scheduler: not allowed with argument --workers"),
    (["--batch-size", "0"], "argument --batch-size: must be an integer >= 1, got '0'"),
    ([], "the following arguments are required: CAMPAIGN.toml")])
def test_bad_flags_exit_2(tmp_path, capsys, argv, named):
    path = _write(tmp_path, BASE)
    assert campaign.main([str(path), *argv, "--out", str(tmp_path / "o")] if argv else []) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"sbw-campaign: error: command line: {named}"], err
    assert not (tmp_path / "o").exists()



def test_unreachable_scheduler_exits_3_and_a_failed_batch_exits_1(tmp_path, capsys, monkeypatch):
    from distributed import KilledWorker

    from sbwsim.campaigncluster import ClusterError
    path = _write(tmp_path, BASE)

    def unreachable(*_args):
        raise ClusterError("cannot connect to the scheduler at tcp://127.0.0.1:1: refused")

    monkeypatch.setattr(campaign, "campaign_client", unreachable)
    assert campaign.main([str(path), "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path / "a")]) == 3
    assert capsys.readouterr().err.splitlines() == [
        "sbw-campaign: error: cannot connect to the scheduler at tcp://127.0.0.1:1: refused"]
    monkeypatch.undo()

    def killed(*_args):
        raise KilledWorker("sbw-batch-x", types.SimpleNamespace(address="tcp://127.0.0.1:2"), allowed_failures=3)

    monkeypatch.setattr(campaign, "execute", killed)
    assert campaign.main([str(path), "--workers", "0", "--out", str(tmp_path / "b")]) == 1
    err = capsys.readouterr().err.splitlines()
    assert err[-1].startswith("sbw-campaign: error: a batch failed: KilledWorker: Attempted to run task "
                              "'sbw-batch-x' on 4 different workers"), err


def test_bad_scheduler_address_exits_2(tmp_path, capsys):
    path = _write(tmp_path, BASE)
    assert campaign.main([str(path), "--scheduler", "http://example:80", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "--scheduler = 'http://example:80' must be tcp://HOST:PORT" in err


def test_parse_campaign_refuses_both_base_and_grid_scenario(tmp_path):
    document = tomllib.loads(BASE + "[grid]\nscenario = ['paper-fig8']\n")
    with pytest.raises(ConfigError, match="base.scenario = 'yaw-rate-step' and grid.scenario are both given"):
        parse_campaign(document, "x.toml", tmp_path)
