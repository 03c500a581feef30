"""Campaign files without flying: the schema's errors name the field, the plan's runs are checked
against the scenario schema, keys address the scenario's data, draws are reproducible, and
``quadcosim validate`` takes campaign files."""

from __future__ import annotations

import copy
import subprocess
import sys

import pytest
from campaign_support import ROOT, SMOKE, smoke_data, write_campaign

from quadcosim.campaign import keys
from quadcosim.campaign.plan import make_plan
from quadcosim.campaign.schema import CampaignError, load_campaign, parse_campaign


def _errors(data: dict) -> list[str]:
    with pytest.raises(CampaignError) as info:
        make_plan(parse_campaign(data, "test"))
    return info.value.errors


def test_the_shipped_campaigns_are_valid():
    for name in ("smoke", "anfis_vs_backstepping", "team_size"):
        campaign = load_campaign(ROOT / "scenarios" / "campaigns" / f"{name}.toml")
        assert make_plan(campaign)


def test_smoke_makes_four_paired_runs():
    plan = make_plan(load_campaign(SMOKE))
    assert [r.values["controller"] for r in plan] == ["anfis", "backstepping"] * 2
    # a draw's random values are the same for both inner loops (the pairing)
    for a, b in (plan[0:2], plan[2:4]):
        assert {k: v for k, v in a.values.items() if k != "controller"} == \
               {k: v for k, v in b.values.items() if k != "controller"}
        assert a.seed == b.seed and a.scenario.disturbances == b.scenario.disturbances
        assert a.scenario.controller != b.scenario.controller
    assert plan[0].values != plan[2].values
    force = plan[0].scenario.disturbances[0].force
    assert 1.0 <= sum(f * f for f in force) ** 0.5 <= 3.0


def test_draws_are_reproducible_and_more_runs_keep_the_first():
    c = load_campaign(SMOKE)
    first = make_plan(c)
    again = make_plan(load_campaign(SMOKE))
    more = make_plan(c, runs=5)
    assert [r.values for r in first] == [r.values for r in again]
    assert [r.values for r in more[:4]] == [r.values for r in first]
    assert len(more) == 10


def test_schema_errors_name_the_field():
    data = smoke_data()
    data["campaign"]["runs"] = 0
    data["campaign"]["keep"] = "some"
    data["campaign"]["colour"] = "red"
    data["parameters"][0]["normal"] = [1.0, 0.1]
    data["parameters"][1]["weights"] = [1.0]
    data["metrics"][2].pop("reduce")
    data["pairing"]["values"] = ["anfis"]
    with pytest.raises(CampaignError) as info:
        parse_campaign(data, "test")
    text = "\n".join(info.value.errors)
    assert "campaign.runs: 0 is out of range; allowed: an integer in [1, 100000]" in text
    assert "campaign.keep: 'some' is not allowed; allowed: failed, all, none" in text
    assert "campaign.colour: unknown key; allowed: name, scenario" in text
    assert "parameters[0].normal:" in text and "exactly one of values, uniform, normal, choice, direction" in text
    assert "parameters[1].weights:" in text
    assert "metrics[2].reduce:" in text and "has '*' but no reduce" in text
    assert "pairing.values: has 1 value(s)" in text


def test_a_missing_base_scenario_names_the_key(tmp_path):
    data = smoke_data()
    data["campaign"]["scenario"] = "nowhere.toml"
    with pytest.raises(CampaignError) as info:
        load_campaign(write_campaign(tmp_path, data))
    assert info.value.errors[0].startswith("campaign.scenario: scenario file ")
    assert "does not exist" in info.value.errors[0]


def test_a_run_the_scenario_schema_refuses_names_the_field_and_the_entry():
    data = smoke_data()
    data["parameters"][0]["uniform"] = [3.0, 9.0]  # past the 4 s of flight for most draws
    data["overrides"]["path.speed"] = 99.0
    errors = _errors(data)
    assert any(e.startswith("path.speed: 99.0 is out of range; allowed: a number in (0, 20] m/s "
                            '[set by overrides."path.speed"; runs 0, 1, 2, 3]') for e in errors), errors
    del data["overrides"]["path.speed"]
    errors = _errors(data)
    assert errors and all(e.startswith("disturbances[0].time: ") and "is not before the end of the run" in e
                          and "[set by parameters[0];" in e for e in errors), errors


def test_a_key_past_the_end_of_an_array_is_refused():
    data = smoke_data()
    data["overrides"]["disturbances[3].force"] = [1.0, 0.0, 0.0]
    errors = _errors(data)
    assert errors == ["disturbances[3].force: disturbances has 1 entry: index 3 is past its end (allowed: 0 to 1, "
                      '1 appends one) [set by overrides."disturbances[3].force"; runs 0, 1, 2, 3]']


def test_keys_set_table_and_array_entries():
    data = {"team": [{"name": "a", "position": [0.0, 0.0]}], "path": {"kind": "straight"}}
    keys.set_key(data, "team[0].position[1]", 4.0)
    keys.set_key(data, "path.length", 20.0)
    keys.set_key(data, "disturbances[0].time", 3.0)  # appends the first entry of a new array
    keys.set_key(data, "wind.velocity", [1.0, 0.0, 0.0])
    assert data["team"][0]["position"] == [0.0, 4.0]
    assert data["path"] == {"kind": "straight", "length": 20.0}
    assert data["disturbances"] == [{"time": 3.0}]
    assert keys.get_key(data, "wind.velocity[0]") == 1.0
    with pytest.raises(keys.KeyPathError, match="not a table"):
        keys.set_key(data, "path.length.x", 1)
    assert not keys.is_key("team[x].name") and not keys.is_key("a..b") and keys.is_key("team.size")
    assert keys.flatten({"path": {"length": 3}, "team[1].position": [1, 2]}) == {"path.length": 3, "team[1].position": [1, 2]}


def test_team_size_resizes_the_team_into_its_triangle():
    data = smoke_data()
    data["parameters"].append({"key": "team.size", "values": [2, 6]})
    data["overrides"].pop("team[2].position")
    data["overrides"]["disturbances"] = [{"vehicle": "leader", "kind": "impulse", "time": 2.0, "duration": 0.2}]
    data["parameters"] = [p for p in data["parameters"] if p["key"] != "disturbances[0].vehicle"]
    plan = make_plan(parse_campaign(data, "test"))
    sizes = sorted({len(r.scenario.team) for r in plan})
    assert sizes == [2, 6]
    six = next(r.scenario for r in plan if len(r.scenario.team) == 6)
    assert [v.name for v in six.team] == ["leader", "follower1", "follower2", "follower3", "follower4", "follower5"]
    assert len(six.formation.offsets) == 5
    # the base's followers keep their start, the new ones start in their slots
    leader = six.team[0].position
    assert six.team[2].position[:2] == (-7.0, -7.0)
    for v, o in list(zip(six.team[1:], six.formation.offsets))[2:]:
        assert v.position[:2] == pytest.approx((leader[0] + o[0], leader[1] + o[1]))


def test_validate_takes_campaign_files(tmp_path):
    ok = subprocess.run([sys.executable, "-m", "quadcosim.cli", "validate", str(SMOKE)], capture_output=True,
                        text=True, cwd=ROOT)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.startswith(f"OK {SMOKE}: campaign smoke: 4 run(s) (2 draw(s))")
    data = copy.deepcopy(smoke_data())
    data["campaign"]["time_limit"] = -1.0
    bad = subprocess.run([sys.executable, "-m", "quadcosim.cli", "validate", str(write_campaign(tmp_path, data))],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2
    assert "campaign.time_limit: -1.0 is out of range; allowed: a number in (0, 86400] s" in bad.stderr


def test_the_readme_tables_are_the_schema():
    from quadcosim.campaign.docs import readme_differences

    assert readme_differences((ROOT / "scenarios" / "README.md").read_text(encoding="utf-8")) == []
