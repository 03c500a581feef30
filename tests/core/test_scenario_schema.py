"""Scenario schema: shipped files validate, dumps round-trip, every class of error is reported."""

from __future__ import annotations

import copy
import datetime as dt
import math
import tomllib
from pathlib import Path

import pytest

from quadcosim import cli
from quadcosim.core.schema import scenario as S
from quadcosim.core.schema.scenario import (
    Scenario,
    ScenarioError,
    dump_scenario,
    known_vehicle_definitions,
    load_scenario,
    loads_scenario,
    parse_scenario,
    replace_in,
)

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED = sorted(SCENARIOS.glob("*.toml"))

MINIMAL = {
    "name": "mini",
    "duration": 30.0,
    "path": {"kind": "straight", "length": 40.0},
    "team": [
        {"name": "leader", "role": "leader", "position": [0.0, 0.0]},
        {"name": "f1", "role": "follower", "position": [-5.0, 5.0]},
        {"name": "f2", "role": "follower", "position": [-5.0, -5.0]},
    ],
}


def errors_of(data: dict) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value.errors


def one_error(data: dict, field: str) -> str:
    errs = [e for e in errors_of(data) if e.startswith(field + ":")]
    assert len(errs) == 1, errors_of(data)
    assert "; allowed: " in errs[0]
    return errs[0]


def modified(**changes: object) -> dict:
    data = copy.deepcopy(MINIMAL)
    for dotted, value in changes.items():
        keys = dotted.split("__")
        target = data
        for k in keys[:-1]:
            target = target[int(k)] if isinstance(target, list) else target.setdefault(k, {})
        target[keys[-1]] = value
    return data


def test_the_five_paper_scenarios_are_shipped() -> None:
    names = {p.stem for p in SHIPPED}
    assert {"paper_scenario1", "paper_scenario2_static", "paper_scenario2_moving",
            "paper_disturbance", "takeoff"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_validates_and_round_trips(path: Path) -> None:
    scenario = load_scenario(path)
    text = dump_scenario(scenario)
    again = loads_scenario(text)
    assert again == scenario
    assert dump_scenario(again) == text


def test_paper_scenario1_says_what_the_paper_says() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario1.toml")
    assert [v.position[:2] for v in sc.team] == [(0.0, 0.0), (7.0, 5.0), (-7.0, -7.0)]
    assert sc.formation.offsets == ((-5.0, 5.0, 0.0), (-5.0, -5.0, 0.0))
    assert sc.path.velocity_limit == 2.0 and sc.path.speed <= 2.0
    assert all(v.position[2] == -sc.formation.altitude for v in sc.team)  # hovering at altitude
    assert 40.0 <= sc.duration <= 90.0


def test_shipped_obstacle_and_disturbance_scenarios() -> None:
    static = load_scenario(SCENARIOS / "paper_scenario2_static.toml")
    assert len(static.obstacles) == 1
    moving = load_scenario(SCENARIOS / "paper_scenario2_moving.toml")
    assert len(moving.moving_obstacles) == 2
    assert all(m.broadcast_rate >= 10.0 for m in moving.moving_obstacles)
    disturbed = load_scenario(SCENARIOS / "paper_disturbance.toml")
    assert {d.vehicle for d in disturbed.disturbances} == {v.name for v in disturbed.team}
    assert len({d.time for d in disturbed.disturbances}) == 3
    assert len({(d.force, d.torque, d.duration) for d in disturbed.disturbances}) == 1  # equal pulses
    takeoff = load_scenario(SCENARIOS / "takeoff.toml")
    assert takeoff.start == "ground" and all(v.position[2] == 0.0 for v in takeoff.team)


def test_defaults_are_filled_in_and_dumped() -> None:
    sc = parse_scenario(MINIMAL)
    assert sc.dt == 0.004 and sc.mode == "lockstep" and sc.controller == "anfis" and sc.start == "hover"
    assert (sc.home.lat, sc.home.lon, sc.home.alt) == (47.397742, 8.545594, 488.0)
    assert sc.formation.offsets == ((-5.0, 5.0, 0.0), (-5.0, -5.0, 0.0))  # triangle from spacing 5 m
    assert sc.avoidance.safety_radius == 20.0 and sc.avoidance.protected_distance == 10.0
    assert sc.formation.line_spacing == 10.0 and sc.path.velocity_limit == 2.0
    assert sc.team[0].position == (0.0, 0.0, -10.0)
    assert sc.epoch == dt.datetime(2024, 1, 1, tzinfo=dt.timezone.utc)
    dumped = tomllib.loads(dump_scenario(sc))
    for table, key in [("", "dt"), ("", "seed"), ("home", "lat"), ("avoidance", "side_rule"),
                       ("formation", "offsets"), ("wind", "gust_std"), ("sensors", "noise"),
                       ("results", "decimation"), ("path", "corner_radius")]:
        assert key in (dumped[table] if table else dumped), (table, key)
    assert "waypoints" not in dumped["path"]  # a straight path has no waypoints


def test_step_disturbance_lasts_to_the_end_and_round_trips() -> None:
    data = modified(disturbances=[{"vehicle": "f1", "kind": "step", "time": 3.0, "force": [0.0, 1.0, 0.0]}])
    sc = parse_scenario(data)
    assert math.isinf(sc.disturbances[0].duration)
    assert loads_scenario(dump_scenario(sc)) == sc


def test_replace_in_revalidates() -> None:
    sc = parse_scenario(MINIMAL)
    assert replace_in(sc, controller="backstepping").controller == "backstepping"
    with pytest.raises(ScenarioError, match="controller: 'pid' is not allowed; allowed: anfis, backstepping"):
        replace_in(sc, controller="pid")


# ---- one test per class of error -------------------------------------------------------------


def test_unknown_keys_are_named_with_the_allowed_ones() -> None:
    err = one_error(modified(durration=3.0), "durration")
    assert "unknown key" in err and "duration" in err
    err = one_error(modified(formation__shap="line"), "formation.shap")
    assert "shape" in err and "line_spacing" in err
    err = one_error(modified(team__1__colour="red"), "team[1].colour")
    assert "role" in err


def test_wrong_types() -> None:
    assert "must be a number, got string" in one_error(modified(duration="long"), "duration")
    assert "must be an integer" in one_error(modified(seed=1.5), "seed")
    assert "true or false" in one_error(modified(sensors={"noise": "yes"}), "sensors.noise")
    assert "a list of 2 numbers or a list of 3 numbers" in one_error(
        modified(team__0__position=[0.0]), "team[0].position")
    assert "must be a table" in one_error(modified(home=3), "home")
    assert "must be a number" in one_error(modified(team__2__yaw=True), "team[2].yaw")


def test_out_of_range_values_name_the_range() -> None:
    assert "allowed: a number in (0, 86400] s" in one_error(modified(duration=-1.0), "duration")
    assert "allowed: a number in [0.0001, 0.1] s" in one_error(modified(dt=0.5), "dt")
    # ±89°: the flat-earth conversion (quadcosim.core.geo.Home) is singular at the poles
    assert "allowed: a number in [-89, 89] deg" in one_error(modified(home={"lat": 91.0}), "home.lat")
    assert "allowed: a number in [10, 1000] Hz" in one_error(
        modified(moving_obstacles=[{"name": "u", "waypoints": [[0, 0], [1, 0]], "speed": 1.0,
                                    "broadcast_rate": 5.0}]), "moving_obstacles[0].broadcast_rate")
    assert "exceeds velocity_limit" in one_error(modified(path__speed=3.0), "path.speed")
    assert "is not greater than x_min" in one_error(
        modified(obstacles=[{"name": "b", "x_min": 5.0, "x_max": 1.0, "y_min": 0.0, "y_max": 1.0}]),
        "obstacles[0].x_max")


def test_choices_list_the_allowed_values() -> None:
    assert one_error(modified(mode="fast"), "mode").endswith("allowed: lockstep, realtime")
    assert one_error(modified(team__1__role="wingman"), "team[1].role").endswith("allowed: leader, follower")
    assert one_error(modified(formation__shape="diamond"), "formation.shape").endswith(
        "allowed: triangle, line, custom")
    assert one_error(modified(avoidance={"side_rule": "up"}), "avoidance.side_rule").endswith(
        "allowed: away, left, right")
    assert one_error(modified(start="air"), "start").endswith("allowed: hover, ground")


def test_unknown_vehicle_refs() -> None:
    err = one_error(modified(team__0__vehicle="x500"), "team[0].vehicle")
    assert "unknown vehicle definition 'x500'" in err
    assert all(name in err for name in known_vehicle_definitions())
    err = one_error(modified(disturbances=[{"vehicle": "ghost", "time": 1.0}]), "disturbances[0].vehicle")
    assert "unknown vehicle 'ghost'" in err and "leader, f1, f2" in err


def test_duplicate_names() -> None:
    err = one_error(modified(team__2__name="f1"), "team[2].name")
    assert "duplicate name 'f1' (also team[1])" in err
    data = modified(obstacles=[{"name": "leader", "x_min": 0, "x_max": 1, "y_min": 0, "y_max": 1}])
    assert "duplicate name 'leader'" in one_error(data, "obstacles[0].name")


def test_offsets_must_match_the_followers() -> None:
    err = one_error(modified(formation={"offsets": [[-5.0, 5.0]]}), "formation.offsets")
    assert "1 offsets for 2 follower(s)" in err and "exactly one offset per follower" in err
    err = one_error(modified(formation={"shape": "custom"}), "formation.offsets")
    assert "required" in err
    err = one_error(modified(formation={"shape": "line", "offsets": [[-5, 5], [-5, -5]]}), "formation.offsets")
    assert "not used by shape 'line'" in err


def test_leaders_and_team() -> None:
    assert "2 leaders (leader, f1)" in one_error(modified(team__1__role="leader"), "team")
    assert "no vehicles" in one_error(modified(team=[]), "team")


def test_formation_slots_keep_member_distance() -> None:
    err = one_error(modified(formation={"offsets": [[-2.0, 1.0], [-5.0, -5.0]]}), "formation.offsets[0]")
    assert "from the leader" in err and "member_distance = 5 m" in err


def test_plant_overrides() -> None:
    sc = parse_scenario(modified(team__1__plant={"m": 0.6, "Ixx": 7e-3}))
    assert dict(sc.team[1].plant) == {"Ixx": 7e-3, "m": 0.6}
    err = one_error(modified(team__1__plant={"mass": 0.6}), "team[1].plant.mass")
    assert "unknown key" in err and "Ixx" in err
    assert "x0" not in err  # the start state comes from position, not from overrides


def test_ground_start_needs_ground_positions() -> None:
    err = one_error(modified(start="ground", team__0__position=[0.0, 0.0, -3.0]), "team[0].position")
    assert "start is 'ground'" in err
    sc = parse_scenario(modified(start="ground"))
    assert all(v.position[2] == 0.0 for v in sc.team)


def test_every_error_is_collected_in_one_exception() -> None:
    data = modified(duration=-1.0, mode="fast", team__1__role="wingman", formation__colour="red")
    errs = errors_of(data)
    fields = {e.split(":")[0] for e in errs}
    assert {"duration", "mode", "team[1].role", "formation.colour"} <= fields


def test_bad_files() -> None:
    with pytest.raises(ScenarioError, match="not valid TOML"):
        loads_scenario("name = \n")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario("/nonexistent/scenario.toml")
    with pytest.raises(ScenarioError, match="epoch: .* has no UTC offset"):
        loads_scenario('name = "a"\nduration = 1.0\nepoch = 2024-01-01T00:00:00\n'
                       '[[team]]\nname = "l"\nrole = "leader"\nposition = [0.0, 0.0]\n')


# ---- the CLI --------------------------------------------------------------------------------


def test_validate_cli_ok(capsys: pytest.CaptureFixture[str]) -> None:
    path = SCENARIOS / "paper_scenario1.toml"
    assert cli.main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"OK {path}: paper_scenario1: 60 s")
    assert "team of 3 (triangle" in out


def test_validate_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nduration = 10.0\nmode = "fast"\n[[team]]\nname = "l"\nrole = "boss"\n'
                   'position = [0.0, 0.0]\n', encoding="utf-8")
    assert cli.main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "mode: 'fast' is not allowed; allowed: lockstep, realtime" in err
    assert "team[0].role: 'boss' is not allowed; allowed: leader, follower" in err


def test_scenario_is_frozen() -> None:
    sc = parse_scenario(MINIMAL)
    assert isinstance(sc, Scenario)
    with pytest.raises(AttributeError):
        sc.duration = 3.0  # type: ignore[misc]


def test_readme_tables_are_the_schemas() -> None:
    from quadcosim.core.schema.docs import REGENERATE, readme_differences
    from quadcosim.core.schema.messages import is_model, items_of, unwrap

    readme = (SCENARIOS / "README.md").read_text(encoding="utf-8")
    stale = readme_differences(readme)
    assert not stale, (f"scenarios/README.md's key tables of {', '.join(stale)} differ from the schema "
                       f"(quadcosim.core.schema); regenerate them with: {REGENERATE}")
    # every table a scenario file can hold has its section (and so its generated table)
    documented = {model for _, model in S.SECTIONS}
    todo, seen = [S.Scenario], set()
    while todo:
        model = todo.pop()
        seen.add(model)
        for info in model.model_fields.values():
            ann = unwrap(info.annotation)
            sub = ann if is_model(ann) else unwrap(items_of(ann))
            if is_model(sub) and sub not in seen:
                todo.append(sub)
    assert seen <= documented, seen - documented


def test_optional_and_nested_values_round_trip() -> None:
    data = modified(
        team__1__plant={"m": 0.6},
        obstacles=[{"name": "tower", "x_min": 10.0, "x_max": 12.0, "y_min": -1.0, "y_max": 1.0, "height": 30.0},
                   {"name": "wall", "x_min": 20.0, "x_max": 22.0, "y_min": -1.0, "y_max": 1.0}],
        moving_obstacles=[{"name": "u", "waypoints": [[50, 0], [0, 0]], "speed": 1.0, "plant": {"b": 3.0e-5}}],
        epoch="2025-06-01T12:00:00+02:00",
        wind={"velocity": [1.0, 0.0, 0.0], "gust_std": 0.5},
    )
    sc = parse_scenario(data)
    assert sc.obstacles[1].height is None
    assert sc.epoch == dt.datetime(2025, 6, 1, 10, 0, tzinfo=dt.timezone.utc)
    assert sc.vehicles[-1].name == "u" and len(sc.vehicles) == 4  # system id 4
    assert loads_scenario(dump_scenario(sc)) == sc


def test_team_start_state_defaults_round_trips_and_reaches_the_gateway() -> None:
    from quadcosim.flight.runner import gateway_configs

    data = modified(team__0__yaw=0.6,
                    team__0__initial={"offset": [-2.0, 0.0, 0.5], "euler": [0.3, -0.2], "rates": [0.0, 0.0, 1.0]},
                    team__1__initial={"euler": [0.1, 0.0, -0.4], "velocity": [1.0, 0.0, 0.0]})
    sc = parse_scenario(data)
    lead, f1, f2 = sc.team
    assert lead.initial.euler == (0.3, -0.2, 0.6)  # ψ defaults to the vehicle's yaw
    assert lead.initial.velocity == (0.0, 0.0, 0.0) and f2.initial is None
    assert loads_scenario(dump_scenario(sc)) == sc
    gw = [v.initial for v in gateway_configs(sc, 0)[0].vehicles]
    # the plant starts off the reference; the reference (scenario position, yaw) is unchanged
    assert (gw[0].position, gw[0].euler, gw[0].velocity, gw[0].rates) == (
        (-2.0, 0.0, -9.5), (0.3, -0.2, 0.6), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    assert gw[1].euler == (0.1, 0.0, -0.4) and gw[1].velocity == (1.0, 0.0, 0.0)
    assert (gw[2].position, gw[2].euler, gw[2].velocity, gw[2].rates) == (
        (-5.0, -5.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize(
    "initial, field, words",
    [
        ({"euler": [1.3, 0.0]}, "team[0].initial.euler", "exceeds 1.2 rad"),
        ({"euler": [0.0, 0.0, 4.0]}, "team[0].initial.euler", "outside [-pi, pi]"),
        ({"rates": [0.0, 25.0, 0.0]}, "team[0].initial.rates", "exceeds 20 rad/s"),
        ({"offset": [0.0, 0.0, 10.0]}, "team[0].initial.offset", "below the ground"),
        ({"offset": [0.0, 0.0]}, "team[0].initial.offset", "a list of 3 numbers"),
        ({"spin": 1.0}, "team[0].initial.spin", "unknown key"),
    ],
)
def test_team_start_state_errors_name_the_field(initial: dict, field: str, words: str) -> None:
    assert words in one_error(modified(team__0__initial=initial), field)


def test_team_start_state_needs_an_airborne_start() -> None:
    data = modified(start="ground", team__0__position=[0.0, 0.0], team__0__initial={"euler": [0.1, 0.0]})
    assert "start is 'ground'" in one_error(data, "team[0].initial")
