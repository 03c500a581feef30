"""The one schema: shared tables, the FMU's parameter table, the process configs, the JSON Schema
and its command, and the inner loops' names."""

from __future__ import annotations

import datetime as dt
import json
import math
import tomllib
from pathlib import Path

import pytest

from quadcosim import cli
from quadcosim.core import geo
from quadcosim.core.schema import Home, Wind, replace
from quadcosim.core.schema.docs import json_schema
from quadcosim.core.schema.errors import ConfigError, ScenarioError, dotted
from quadcosim.core.schema.gateway import GatewayConfig, VehicleConfig, config_from_mapping, dump_config
from quadcosim.core.schema.plant import INITIAL_STATE, plant_parameters
from quadcosim.core.schema.run import RunConfig, dump_run_config, load_run_config
from quadcosim.core.schema.scenario import CONTROLLERS, Scenario, load_scenario, parse_scenario
from quadcosim.fmu.variables import PARAMETERS

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))
MINIMAL = {"name": "mini", "duration": 30.0, "path": {"kind": "straight", "length": 40.0},
           "team": [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}]}


def test_the_inner_loops_the_schema_names_are_the_registrys() -> None:
    from quadcosim.controller.laws.inner_loops import INNER_LOOPS

    assert tuple(INNER_LOOPS) == CONTROLLERS


def test_scenario_and_gateway_share_one_declaration_of_home_wind_and_events() -> None:
    from quadcosim.core.schema.common import DisturbanceEvent
    from quadcosim.core.schema.scenario import Disturbance

    assert Scenario.model_fields["home"].annotation is GatewayConfig.model_fields["home"].annotation is Home
    assert Scenario.model_fields["wind"].annotation is VehicleConfig.model_fields["wind"].annotation is Wind
    assert issubclass(Disturbance, DisturbanceEvent)
    assert list(Disturbance.model_fields) == ["vehicle", *DisturbanceEvent.model_fields]  # vehicle first in the file


def test_home_bounds_are_those_of_the_flat_earth() -> None:
    for lat in (-89.0, 89.0):
        sc = parse_scenario({**MINIMAL, "home": {"lat": lat, "alt": 9000.0}})
        geo.Home(sc.home.lat, sc.home.lon, sc.home.alt)  # accepted by the geodesy too
        assert sc.home.metres_per_rad == geo.Home(lat, sc.home.lon, 9000.0).metres_per_rad
    with pytest.raises(ValueError):
        geo.Home(89.5, 0.0, 0.0)
    with pytest.raises(ScenarioError, match=r"home.lat: 89.5 is out of range; allowed: a number in \[-89, 89\] deg"):
        parse_scenario({**MINIMAL, "home": {"lat": 89.5}})
    with pytest.raises(ConfigError, match=r"home.lat: 89.5 is out of range; allowed: a number in \[-89, 89\] deg"):
        config_from_mapping({"home": {"lat": 89.5}, "vehicle": [{"instance": 0}]})


def test_plant_overrides_follow_the_fmus_parameter_table() -> None:
    real = [n for n, v in PARAMETERS.items() if v.type == "Real" and n not in INITIAL_STATE]
    assert list(plant_parameters()) == real and "x0" not in real and "layout" not in real
    assert set(json_schema()["$defs"]["TeamVehicle"]["properties"]["plant"]["properties"]) == set(real)
    team = [{"name": "l", "role": "leader", "position": [0.0, 0.0], "plant": {"m": -0.1, "omega_max": "fast"}}]
    with pytest.raises(ScenarioError) as info:
        parse_scenario({**MINIMAL, "team": team})
    assert "team[0].plant.m: -0.1 is out of range; allowed: a number in (0, 1000] kg" in info.value.errors
    assert "team[0].plant.omega_max: must be a number, got string 'fast'; allowed: a number in (0, 10000] rad/s" in info.value.errors
    # a parameter the FMU declares no minimum for may be negative
    team[0]["plant"] = {"blade_twist": -0.05}
    assert dict(parse_scenario({**MINIMAL, "team": team}).team[0].plant) == {"blade_twist": -0.05}


def test_values_are_plain_floats_and_tuples_and_models_are_frozen() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario1.toml")
    lead = sc.team[0]
    assert type(lead.position) is tuple and all(type(x) is float for x in lead.position)
    assert type(sc.formation.offsets) is tuple and type(sc.formation.offsets[0][0]) is float
    assert type(sc.dt) is float and type(sc.seed) is int and type(lead.plant) is tuple
    with pytest.raises(AttributeError):
        lead.yaw = 1.0  # type: ignore[misc]
    assert hash(sc) == hash(load_scenario(SCENARIOS / "paper_scenario1.toml"))
    moved = replace(lead, yaw=0.5)
    assert moved.yaw == 0.5 and moved.position == lead.position
    with pytest.raises(ValueError, match="yaw"):
        replace(lead, yaw=5.0)


def test_error_paths_are_dotted_with_list_items() -> None:
    assert dotted(("team", 1, "initial", "euler")) == "team[1].initial.euler"
    assert dotted(("disturbances", 0)) == "disturbances[0]"


def test_gateway_config_round_trips_and_names_file_keys() -> None:
    raw = {"gateway": {"end_time": 3.0, "fmu": "x/Quadrotor.fmu"}, "wind": {"gust_std": 0.5},
           "vehicle": [{"instance": 1, "initial": {"omega": 300.0}, "wind": {"gust_tau": 1.0}},
                       {"instance": 2, "disturbance": [{"time": 2.0}, {"time": 1.0, "kind": "step"}]}]}
    cfg = config_from_mapping(raw)
    v1, v2 = cfg.vehicles
    assert (v1.sysid, v1.name, v1.initial.omega, v2.initial.omega) == (2, "vehicle1", 300.0, None)
    assert (v1.wind.gust_std, v1.wind.gust_tau, v2.wind.gust_std) == (0.5, 1.0, 0.5)  # [wind] is the default
    assert [e.time for e in v2.disturbances] == [1.0, 2.0] and math.isinf(v2.disturbances[0].duration)
    assert config_from_mapping(tomllib.loads(dump_config(cfg))) == cfg
    with pytest.raises(ConfigError) as info:
        config_from_mapping({"gateway": {"spin_wait": 1.0, "vehicle": 3}, "mode": "realtime",
                             "vehicle": [{"instance": 0, "sensors": {"gps_rate": 0.0}, "initial": {"omega": "max"}}]})
    text = "\n".join(info.value.errors)
    for needle in ("mode: unknown key; allowed: gateway, home, wind, vehicle",
                   "gateway.spin_wait: 1.0 is out of range; allowed: a number in [0, 0.01] s",
                   "gateway.vehicle: unknown key; allowed: mode, speed, dt",
                   "vehicle[0].sensors.gps_rate: 0.0 is out of range; allowed: a number > 0 Hz",
                   "vehicle[0].initial.omega: must be a number or \"auto\""):
        assert needle in text


def test_run_config_round_trips_and_checks_every_key(tmp_path: Path) -> None:
    cfg = RunConfig(port_offset=1000, traffic_port=15560, controller="backstepping", ground_links=True)
    path = tmp_path / "run.toml"
    path.write_text(dump_run_config(cfg), encoding="utf-8")
    assert load_run_config(path) == cfg
    path.write_text('port_offset = -1\nspin_wait = 0.5\ncontroller = "pid"\nground_links = 1\n', encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_run_config(path)
    fields = {e.split(":")[0] for e in info.value.errors}
    assert fields == {"port_offset", "spin_wait", "controller", "ground_links"}


def _json_ready(data: object) -> object:
    if isinstance(data, dict):
        return {k: _json_ready(v) for k, v in data.items()}
    if isinstance(data, list):
        return [_json_ready(v) for v in data]
    if isinstance(data, dt.datetime):
        return data.isoformat()
    return data


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenarios_fit_the_json_schema(path: Path) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json_schema("scenario")
    jsonschema.validate(_json_ready(tomllib.loads(path.read_text(encoding="utf-8"))), schema)
    bad = {**MINIMAL, "mode": "fast", "team": [{"name": "l", "role": "leader", "position": [0.0, 0.0], "colour": 1}]}
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(bad))
    assert len(errors) == 2


def test_schema_command_writes_the_json_schema(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "scenario.schema.json"
    assert cli.main(["schema", "--out", str(out)]) == 0
    schema = json.loads(out.read_text(encoding="utf-8"))
    assert schema["$schema"].endswith("2020-12/schema") and schema["additionalProperties"] is False
    assert schema["properties"]["duration"]["exclusiveMinimum"] == 0
    assert "[s]" in schema["properties"]["duration"]["description"]
    capsys.readouterr()
    assert cli.main(["schema", "--of", "gateway"]) == 0
    gateway = json.loads(capsys.readouterr().out)
    assert "resend_after" in gateway["properties"]["gateway"]["properties"]
    assert cli.main(["schema", "--markdown"]) == 0
    assert "<!-- schema: team.initial -->" in capsys.readouterr().out


def test_gateway_schema_accepts_the_runners_configs() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from quadcosim.flight.runner import gateway_configs

    sc = load_scenario(SCENARIOS / "paper_disturbance.toml")
    for cfg in gateway_configs(sc, 0, processes=2):
        jsonschema.validate(tomllib.loads(dump_config(cfg)), json_schema("gateway"))
