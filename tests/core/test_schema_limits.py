"""The schema's limits: names fit file names, at most 254 vehicles (MAVLink system ids), plant
parameters within the FMU's own declared ranges (and those agree with the C checks), physical
ranges of the scenario's magnitudes, custom vehicle files, and the disk and wall-time warnings."""

from __future__ import annotations

import copy
import math
import re
import tomllib
from pathlib import Path

import pytest
import tomli_w

from quadcosim import cli
from quadcosim.core.schema import estimate
from quadcosim.core.schema.docs import json_schema
from quadcosim.core.schema.plant import plant_parameters
from quadcosim.core.schema.scenario import (
    MAX_FLEET,
    MAX_VEHICLES,
    ScenarioError,
    dump_scenario,
    load_scenario,
    loads_scenario,
    parse_scenario,
)
from quadcosim.core.vehicle import VehicleError, load_vehicle
from quadcosim.fmu.variables import PARAMETERS

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
OS4 = SCENARIOS / "vehicles" / "os4.toml"
BASE = tomllib.loads((SCENARIOS / "paper_scenario1.toml").read_text(encoding="utf-8"))


def changed(path: str, value: object) -> dict:
    """paper_scenario1 with the key at dotted ``path`` (list items by index) set to ``value``."""
    data = copy.deepcopy(BASE)
    keys = path.split(".")
    target = data
    for k in keys[:-1]:
        target = target[int(k)] if isinstance(target, list) else target.setdefault(k, {})
    target[keys[-1]] = value
    return data


def errors_of(data: dict, **kwargs) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, **kwargs)
    return info.value.errors


def the_error(data: dict, field: str, **kwargs) -> str:
    """The one error of ``data``, at ``field``, in the ``field: what; allowed: ...`` form."""
    errs = errors_of(data, **kwargs)
    assert len(errs) == 1 and errs[0].startswith(field + ": ") and "; allowed: " in errs[0], errs
    return errs[0]


def team(n: int) -> list[dict]:
    """A leader and n - 1 followers in a line formation (no formation slots to check)."""
    return [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}] + [
        {"name": f"f{i}", "role": "follower", "position": [-10.0 * (i + 1), 0.0]} for i in range(n - 1)]


def many(n_team: int, n_moving: int = 0, duration: float = 1.0) -> dict:
    data = changed("team", team(n_team))
    data["formation"] = {"shape": "line", "line_spacing": 10.0}
    data["duration"] = duration
    data["moving_obstacles"] = [{"name": f"u{k}", "waypoints": [[500.0, 20.0 * k], [0.0, 20.0 * k]], "speed": 1.0}
                                for k in range(n_moving)]
    return data


# ---- 1. names ---------------------------------------------------------------------------------

NAME_FIELDS = {
    "name": lambda v: changed("name", v),
    "team[0].name": lambda v: changed("team.0.name", v),
    "obstacles[0].name": lambda v: changed("obstacles", [{"name": v, "x_min": 100.0, "x_max": 101.0,
                                                          "y_min": 0.0, "y_max": 1.0}]),
    "moving_obstacles[0].name": lambda v: changed("moving_obstacles", [{"name": v, "waypoints": [[90.0, 0.0], [0.0, 0.0]],
                                                                        "speed": 1.0}]),
}


@pytest.mark.parametrize("field", NAME_FIELDS)
@pytest.mark.parametrize("bad", ["leader\n", "lead\ner", "lea\tder", "\x00x", "x\x7f", "x\r", "x\u2028"],
                         ids=["final-newline", "newline", "tab", "nul", "del", "cr", "line-separator"])
def test_names_hold_no_control_character_anywhere(field: str, bad: str) -> None:
    err = the_error(NAME_FIELDS[field](bad), field)
    assert "control character" in err and "allowed: 1 to 100 letters, digits" in err


@pytest.mark.parametrize("field", NAME_FIELDS)
def test_names_are_at_most_100_characters(field: str) -> None:
    parse_scenario(NAME_FIELDS[field]("n" * 100))
    err = the_error(NAME_FIELDS[field]("n" * 101), field)
    assert "is 101 characters long" in err and "1 to 100 letters" in err


def test_the_json_schema_anchors_the_name_pattern() -> None:
    name = json_schema()["properties"]["name"]
    assert name["maxLength"] == 100
    pattern = re.compile(name["pattern"])
    assert pattern.search("leader") and not pattern.search("lead er")
    # JSON Schema regexes are ECMA-262: there '$' never matches before a final newline (Python's
    # does, so Python code must use fullmatch; this only checks the anchors are there)
    assert name["pattern"].startswith("^") and name["pattern"].endswith("$")


# ---- 2. vehicle count -------------------------------------------------------------------------

def test_large_teams_fly_and_moving_obstacles_need_ids_of_their_own() -> None:
    assert MAX_VEHICLES == 254
    assert len(parse_scenario(many(1000)).vehicles) == 1000  # HIL system ids repeat: i mod 254 + 1
    assert len(parse_scenario(many(250, n_moving=5)).vehicles) == 255
    err = the_error(many(10, n_moving=255), "moving_obstacles")
    assert "255 moving obstacles" in err and err.endswith("allowed: at most 254 moving obstacles")


def test_more_vehicles_than_a_run_has_ports_are_refused() -> None:
    err = the_error(many(10_000), "team")
    assert "10000 vehicles" in err and f"at most {MAX_FLEET}" in err


# ---- 3. plant parameters: the FMU's declaration, and the C code's checks -----------------------

C_SOURCE = (ROOT / "fmu" / "quadrotor.c").read_text(encoding="utf-8")


def c_checks() -> list[str]:
    """The conditions of the CHECK(...) lines of quad_check_params."""
    body = C_SOURCE[C_SOURCE.index("int quad_check_params("):]
    body = body[: body.index("\n}\n")]
    out = []
    for m in re.finditer(r"\bCHECK\(", body):
        depth, i = 1, m.end()
        while True:  # the condition ends at the first comma outside parentheses
            c = body[i]
            if c == "(":
                depth += 1
            elif c == ")":
                depth -= 1
            elif c == "," and depth == 1:
                break
            i += 1
        out.append(" ".join(body[m.end():i].split()))
    return out


_NUM = r"(-?\d+\.\d+(?:[eE][-+]?\d+)?)(?![\d.eE]|\s*\*)"


def c_bounds() -> dict[str, dict[str, float]]:
    """name -> {op: value} of every ``p->NAME op NUMBER`` term of a conjunctive CHECK."""
    out: dict[str, dict[str, float]] = {}
    for cond in c_checks():
        if "||" in cond:
            continue  # a disjunction bounds nothing alone
        for name, op, value in re.findall(r"p->(\w+)\s*(>=|>|<=|<)\s*" + _NUM, cond):
            out.setdefault(name, {})[op] = float(value)
    return out


def test_the_c_checks_are_found() -> None:
    bounds = c_bounds()
    assert bounds["m"] == {">": 0.0} and bounds["dt_internal"] == {">": 0.0}
    assert bounds["d"] == {">=": 0.0} and bounds["Cz"] == {">=": 0.0}  # a line of three terms
    assert bounds["rotor_solidity"] == {">=": 0.0, "<=": 1.0} and bounds["z0"] == {"<=": 0.0}
    assert "tau_motor" in bounds and "omega0" in bounds and len(bounds) >= 20


def test_the_declared_bounds_are_the_c_checks() -> None:
    """Declared once (fmu/variables.py), checked against the copy (quadrotor.c): every lower
    bound the C code checks is the declared minimum with the same strictness, and every zero
    lower bound declared is checked by the C code."""
    bounds = c_bounds()
    for name, ops in bounds.items():
        var = PARAMETERS[name]
        if ">" in ops:
            assert (var.minimum, var.minimum_exclusive) == (ops[">"], True), name
        if ">=" in ops:
            assert (var.minimum, var.minimum_exclusive) == (ops[">="], False), name
        if "<=" in ops:
            assert var.maximum == ops["<="], name
    for name, var in PARAMETERS.items():
        if var.type == "Real" and var.minimum == 0.0:
            assert name in bounds and ({">", ">="} & set(bounds[name])), f"{name}: declared >= 0 but not checked in C"
        if var.minimum_exclusive:
            assert ">" in bounds.get(name, {}), f"{name}: declared > {var.minimum} but C checks no '>'"


def test_every_overridable_parameter_has_a_physical_maximum() -> None:
    for name in plant_parameters():
        var = PARAMETERS[name]
        assert var.minimum is not None and var.maximum is not None, name
        assert var.minimum <= var.start <= var.maximum, name  # the defaults stay what they were
    assert PARAMETERS["m"].maximum == 1000.0 and PARAMETERS["dt_internal"].maximum == 0.1


@pytest.mark.parametrize("name", plant_parameters())
def test_plant_overrides_take_the_declared_range(name: str) -> None:
    var = PARAMETERS[name]
    lo, hi = var.minimum, var.maximum
    allowed = f"a number in {'(' if var.minimum_exclusive else '['}{lo:g}, {hi:g}]" + (f" {var.unit}" if var.unit else "")
    field = f"team[1].plant.{name}"
    for bad in ([lo] if var.minimum_exclusive else []) + [lo - 1.0, hi * 1.01 + 1e-9, 1e308, -1e308]:
        err = the_error(changed("team.1.plant", {name: bad}), field)
        assert err == f"{field}: {bad!r} is out of range; allowed: {allowed}", err
    # the bounds the range includes are taken (alone: the combination checks may refuse the
    # maximum of an inertia or dt_internal with the vehicle's other values, below)
    for good in ([] if var.minimum_exclusive else [lo]) + [hi]:
        if name in ("Ixx", "Iyy", "Izz", "dt_internal"):
            continue
        assert dict(parse_scenario(changed("team.1.plant", {name: good})).team[1].plant) == {name: good}


@pytest.mark.parametrize(("plant", "field"), [({"m": 0.0}, "m"), ({"dt_internal": 0.0}, "dt_internal"),
                                              ({"m": 1e308}, "m"), ({"omega_max": 0.0}, "omega_max"),
                                              ({"m": math.inf}, "m"), ({"b": math.nan}, "b")])
def test_the_probes_of_the_brief_are_refused(plant: dict, field: str) -> None:
    err = the_error(changed("team.0.plant", plant), f"team[0].plant.{field}")
    assert "allowed: a number in (0," in err


def test_parameter_combinations_the_fmu_refuses_are_refused() -> None:
    err = the_error(changed("team.0.plant", {"Izz": 0.1}), "team[0].plant")
    assert "triangle inequality" in err and "Izz = 0.1" in err
    err = the_error(changed("team.0.plant", {"dt_internal": 0.05}), "team[0].plant")
    assert "2 * tau_motor = 0.025 s" in err and "allowed: dt_internal <= 2 * tau_motor" in err
    parse_scenario(changed("team.0.plant", {"dt_internal": 0.05, "tau_motor": 0.0}))  # ideal rotors: any step
    parse_scenario(changed("team.0.plant", {"dt_internal": 0.025}))  # the bound itself
    err = the_error(changed("moving_obstacles", [{"name": "u", "waypoints": [[90.0, 0.0], [0.0, 0.0]], "speed": 1.0,
                                                  "plant": {"Ixx": 1.0}}]), "moving_obstacles[0].plant")
    assert "triangle inequality" in err


def test_the_fmu_refuses_what_the_schema_refuses_and_takes_its_bounds() -> None:
    """The copy of the checks in the schema agrees with the FMU's own at initialisation."""
    from quadcosim.fmu.build import ensure_fmu
    from quadcosim.gateway.plant import Plant, PlantError

    fmu = ensure_fmu()
    for bad in ({"m": 0.0}, {"dt_internal": 0.0}, {"omega_max": 0.0}, {"rotor_radius": 0.0}, {"Izz": 0.1},
                {"dt_internal": 0.05}, {"d": -1e-9}):
        with pytest.raises(PlantError):
            Plant(fmu, {"z0": -10.0, **bad})
    for good in ({"d": 0.0}, {"tau_motor": 0.0, "dt_internal": 0.1}, {"dt_internal": 0.025}, {"m": 1000.0}):
        with Plant(fmu, {"z0": -10.0, **good}):
            pass


def test_vehicle_files_are_held_to_the_declared_ranges(tmp_path: Path) -> None:
    text = OS4.read_text(encoding="utf-8")
    bad = tmp_path / "heavy.toml"
    bad.write_text(re.sub(r"(?m)^m = \{ value = [0-9.]+", "m = { value = 0.0", text), encoding="utf-8")
    assert "value = 0.0" in bad.read_text(encoding="utf-8")
    with pytest.raises(VehicleError, match=r"m = 0.0 is out of the FMU's range: give a value in \(0, 1000\] kg"):
        load_vehicle(bad)
    err = the_error(changed("team.0.vehicle", str(bad)), "team[0].vehicle")
    assert "is not a valid vehicle definition" in err and "(0, 1000] kg" in err


# ---- 4. physical ranges of the scenario's magnitudes --------------------------------------------

def _dist(**event: object) -> dict:
    return changed("disturbances", [{"vehicle": "leader", "time": 10.0, **event}])


@pytest.mark.parametrize(("data", "field", "allowed"), [
    (_dist(force=[1e30, 0.0, 0.0]), "disturbances[0].force", "components in [-10000, 10000] N"),
    (_dist(torque=[0.0, -1e30, 0.0]), "disturbances[0].torque", "components in [-10000, 10000] N·m"),
    (_dist(duration=1e12), "disturbances[0].duration", "a number in (0, 86400] s, or inf with kind = 'step'"),
    (_dist(kind="step", duration=1e12), "disturbances[0].duration", "a number in (0, 86400] s"),
    (changed("team.0.position", [1e308, 0.0]), "team[0].position", "components in [-100000, 100000] m"),
    (changed("team.2.position", [0.0, 0.0, -1e6]), "team[2].position", "components in [-100000, 100000] m"),
    (changed("path", {"kind": "waypoints", "waypoints": [[1e308, 0.0]]}), "path.waypoints[0]",
     "components in [-100000, 100000] m"),
    (changed("path.length", 1e308), "path.length", "a number in (0, 100000] m"),
    (changed("path.speed", 1e30), "path.speed", "a number in (0, 20] m/s"),
    (changed("path.start_time", 1e12), "path.start_time", "a number in [0, 86400] s"),
    (changed("formation.offsets", [[-5.0, 1e9], [-5.0, -5.0]]), "formation.offsets[0]", "[-10000, 10000]"),
    (changed("formation.join_time", 1e12), "formation.join_time", "a number in (0, 86400] s"),
    (changed("wind.velocity", [1e30, 0.0, 0.0]), "wind.velocity", "components in [-50, 50] m/s"),
    (changed("wind.gust_tau", 1e12), "wind.gust_tau", "a number in (0, 3600] s"),
    (changed("obstacles", [{"name": "o", "x_min": 1e307, "x_max": 2e307, "y_min": 0.0, "y_max": 1.0}]),
     "obstacles[0].x_min", "a number in [-100000, 100000] m"),
    (changed("moving_obstacles", [{"name": "u", "waypoints": [[1e9, 0.0], [0.0, 0.0]], "speed": 1.0}]),
     "moving_obstacles[0].waypoints[0]", "components in [-100000, 100000] m"),
    (changed("avoidance.horizon", 1e12), "avoidance.horizon", "a number in (0, 86400] s"),
    (changed("epoch", "1900-01-01T00:00:00Z"), "epoch", "a date-time from 1970-01-01T00:00:00Z on"),
], ids=lambda v: v if isinstance(v, str) and "." in v and " " not in v else None)
def test_magnitudes_have_physical_ranges(data: dict, field: str, allowed: str) -> None:
    errs = [e for e in errors_of(data) if e.startswith(field + ": ")]
    assert errs and all(allowed in e.split("; allowed: ", 1)[1] for e in errs), errors_of(data)


def test_the_ranges_keep_the_edges_and_the_shipped_scenarios() -> None:
    parse_scenario(_dist(force=[1e4, -1e4, 0.0], torque=[1e4, 0.0, -1e4], duration=86400.0))
    parse_scenario(_dist(kind="step", force=[1.0, 0.0, 0.0]))  # duration inf: held to the end
    parse_scenario(changed("team.0.position", [1e5, -1e5]))
    for path in sorted(SCENARIOS.glob("*.toml")):
        load_scenario(path)


# ---- 5. custom vehicle files --------------------------------------------------------------------

def _custom_vehicle(folder: Path, mass: float = 0.6) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "my_os4.toml"
    text = re.sub(r"(?m)^m = \{ value = [0-9.]+", f"m = {{ value = {mass}", OS4.read_text(encoding="utf-8"))
    path.write_text(text, encoding="utf-8")
    return path


def test_an_absolute_vehicle_path_is_taken(tmp_path: Path) -> None:
    vehicle = _custom_vehicle(tmp_path)
    sc = parse_scenario(changed("team.0.vehicle", str(vehicle)))
    assert sc.team[0].vehicle == str(vehicle) and load_vehicle(sc.team[0].vehicle)["m"] == 0.6
    assert loads_scenario(dump_scenario(sc)) == sc


def test_a_relative_vehicle_path_is_taken_from_the_scenario_files_folder(tmp_path: Path, monkeypatch) -> None:
    vehicle = _custom_vehicle(tmp_path / "scn" / "vehicles")
    scenario = tmp_path / "scn" / "s.toml"
    scenario.write_text(tomli_w.dumps(changed("team.1.vehicle", "vehicles/my_os4.toml")), encoding="utf-8")
    monkeypatch.chdir(tmp_path)  # not the scenario's folder
    sc = load_scenario(scenario)
    assert sc.team[1].vehicle == str(vehicle) and Path(sc.team[1].vehicle).is_absolute()
    # the dumped scenario.toml of a results folder, elsewhere, loads to the same scenario
    results = tmp_path / "results" / "run"
    results.mkdir(parents=True)
    (results / "scenario.toml").write_text(dump_scenario(sc), encoding="utf-8")
    assert load_scenario(results / "scenario.toml") == sc
    # text without a file: relative to the working directory, or to the base given
    assert loads_scenario(tomli_w.dumps(changed("team.1.vehicle", "scn/vehicles/my_os4.toml"))).team[1].vehicle == str(vehicle)
    assert loads_scenario(tomli_w.dumps(changed("team.1.vehicle", "vehicles/my_os4.toml")),
                          base=tmp_path / "scn").team[1].vehicle == str(vehicle)


def test_a_missing_or_wrong_vehicle_file_names_the_field_and_the_fix(tmp_path: Path) -> None:
    err = the_error(changed("team.0.vehicle", str(tmp_path / "nope.toml")), "team[0].vehicle")
    assert f"vehicle file {tmp_path / 'nope.toml'} does not exist" in err
    assert "allowed: the path of an existing .toml vehicle file (copy scenarios/vehicles/os4.toml" in err
    err = the_error(changed("team.0.vehicle", "nope.toml"), "team[0].vehicle", base=tmp_path)
    assert f"vehicle file {tmp_path / 'nope.toml'} does not exist ('nope.toml' from the folder {tmp_path})" in err
    err = the_error(changed("team.0.vehicle", str(tmp_path / "vehicle.json")), "team[0].vehicle")
    assert "is not a .toml file" in err
    err = the_error(changed("team.0.vehicle", "os5"), "team[0].vehicle")
    assert "unknown vehicle definition 'os5'; allowed: os4, os4_icra2005, or the path of a vehicle file" in err


def test_the_json_schema_takes_a_vehicle_path() -> None:
    ref = json_schema()["$defs"]["TeamVehicle"]["properties"]["vehicle"]
    assert {"type": "string", "pattern": r"\.toml$"} in ref["anyOf"]


# ---- 6. disk and wall-time estimates, warnings ----------------------------------------------------

#: ``du -sb`` of a 60 s, 3-vehicle run of paper_scenario1 (every step written), and its flight's wall time
MEASURED_BYTES = 86_155_728
MEASURED_FLIGHT_S = 2.65


def test_the_estimates_are_calibrated_on_a_real_run() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario1.toml")
    assert 1.0 <= sc.estimated_disk_bytes() / MEASURED_BYTES <= 1.25
    assert sc.estimated_wall_s() > MEASURED_FLIGHT_S  # conservative
    assert sc.resource_warnings() == []
    thin = parse_scenario(changed("results", {"decimation": 10}))
    assert thin.estimated_disk_bytes() < 0.3 * sc.estimated_disk_bytes()
    # real time: the duration over the speed
    assert sc.estimated_wall_s(mode="realtime", speed=0.5) == pytest.approx(120.0 + estimate.FIXED_WALL_S)


def test_a_big_run_is_warned_about_not_refused() -> None:
    sc = parse_scenario(many(100, duration=3600.0))
    assert sc.estimated_disk_bytes() > 5e9 and sc.estimated_wall_s() > 3600.0
    disk, wall = sc.resource_warnings()
    assert disk.startswith("paper_scenario1: the results will take about ") and "over 5.0 GB" in disk
    assert "raise results.decimation" in disk
    assert wall.startswith("paper_scenario1: the run will take about ") and "over 1.0 h" in wall
    assert len(parse_scenario(many(100, duration=3600.0)).resource_warnings(runs=2)) == 2


def test_validate_prints_the_warning_and_succeeds(tmp_path: Path, capsys) -> None:
    big = tmp_path / "big.toml"
    big.write_text(tomli_w.dumps(many(100, duration=3600.0)), encoding="utf-8")
    assert cli.main(["validate", str(big), str(SCENARIOS / "paper_scenario1.toml")]) == 0
    out, err = capsys.readouterr()
    assert out.count("OK ") == 2
    assert err.count("warning: paper_scenario1: ") == 2 and "GB of disk" in err and "of wall time" in err


def test_run_prints_the_warning_before_the_run_starts(tmp_path: Path, monkeypatch, capsys) -> None:
    from quadcosim.flight import runner

    big = tmp_path / "big.toml"
    big.write_text(tomli_w.dumps(many(100, duration=3600.0)), encoding="utf-8")
    seen = []

    def no_flight(*args, **kwargs):  # the run itself: only look at what was printed before it
        seen.append(capsys.readouterr().err)
        raise runner.RunError("not flown in this test")

    monkeypatch.setattr(runner, "run_scenario", no_flight)
    assert cli.main(["run", str(big), "--out", str(tmp_path / "out"), "--no-progress"]) == 3
    assert len(seen) == 1 and "warning: paper_scenario1: the results will take about" in seen[0]
    assert "of wall time" in seen[0]
    monkeypatch.setattr(runner, "run_scenario", no_flight)
    assert cli.main(["run", str(SCENARIOS / "paper_scenario1.toml"), "--no-progress"]) == 3
    assert "warning" not in seen[-1]
