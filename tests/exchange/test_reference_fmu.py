"""The reference FMU (FormationReference) against TeamPlanner.

Bound: bitwise. The FMU transcribes the planner's free-flight arithmetic operation by operation
(path, speed profile, polar join blend, slots, climb), so at every step each of its outputs
equals TeamPlanner.update_values's number for that vehicle and time, sign of zero included.
"""

from __future__ import annotations

import math

import pytest
from exchange_support import ROOT, same_bits
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.core.schema.scenario import (
    load_scenario,
    parse_scenario,
    scenario_to_dict,
)

from quadcosim.exchange import reference_variables as rv
from quadcosim.exchange.parameters import reference_parameters, reference_problems

REF_NAMES = [name for name, _u, _d in rv.OUTPUT_ROWS]  # x_ref … dpsi_ref, t_ref


def compare(reference_fmu, scenario, seconds: float | None = None, h: float | None = None) -> int:
    """Step one FMU instance per vehicle over the scenario and compare each step with TeamPlanner;
    returns the number of values compared (raises on the first difference)."""
    h = h or scenario.dt
    steps = round((seconds or scenario.duration) / h)
    planner = TeamPlanner(scenario)
    insts = [reference_fmu.instance(reference_parameters(scenario, i)) for i in range(len(scenario.team))]
    none = [None] * len(scenario.team)
    compared = 0
    for k in range(steps + 1):
        if k:
            for inst in insts:
                inst.step(h)
        outs = [inst.get(REF_NAMES) for inst in insts]
        t = outs[0][-1]
        assert all(o[-1] == t for o in outs) and t == k * h  # the FMU's own clock: n*h
        want = planner.update_values(t, none)
        for i, (got, ref) in enumerate(zip(outs, want)):
            for j, (a, b) in enumerate(zip(got[:11], ref)):
                assert same_bits(a, b), f"t = {t!r} s, vehicle {i}, {REF_NAMES[j]}: FMU {a!r}, TeamPlanner {b!r}"
                compared += 1
    return compared


def test_fmpy_validates_the_reference_fmu(exchange_fmus):
    assert validate_fmu(str(exchange_fmus["reference"])) == []


def test_outputs_are_named_like_the_controllers_reference_inputs():
    from quadcosim.exchange.controller_variables import REFERENCE_INPUTS

    assert REF_NAMES[:11] == [name for name, _u, _d in REFERENCE_INPUTS]
    assert all(v.description and (v.unit or v.type != "Real") for v in rv.VARIABLES)


def test_scenario1_whole_flight_equals_the_planner_bit_for_bit(reference_fmu, scenario1):
    params = reference_parameters(scenario1, 1)
    assert params["join_duration"] == 15.0 and not params["leader"]
    assert compare(reference_fmu, scenario1) == 3 * 11 * (round(scenario1.duration / scenario1.dt) + 1)


def _variant(scenario1, **changes):
    data = scenario_to_dict(scenario1)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return parse_scenario(data, "variant")


def test_other_free_flights_equal_the_planner(reference_fmu, scenario1):
    """A ground start (climb, then the join), a turned path with a hold and a cruise speed the
    short path lowers, offsets in the leader's heading frame, yaw, a follower already in its slot."""
    ground = _variant(scenario1, start="ground", team=[
        {"name": "leader", "role": "leader", "position": [1.0, 2.0], "yaw": 0.3},
        {"name": "f1", "role": "follower", "position": [-3.0, 9.0]},
        {"name": "f2", "role": "follower", "position": [-4.0, -3.0], "yaw": -0.2},
    ], formation={"shape": "custom", "offsets": [[-4.0, 3.0], [-5.0, -5.0, 1.0]], "frame": "leader_heading",
                  "join_time": 6.0}, path={"heading": 30.0, "length": 9.0, "speed": 1.8, "start_time": 2.0,
                                           "acceleration": 0.4})
    planner = TeamPlanner(ground)
    assert planner.climb_time > 0 and planner.path.profile._phases[0] < 1.8  # climbs; cruise lowered
    params = [reference_parameters(ground, i) for i in range(3)]
    assert params[1]["join_start"] == planner.climb_time and params[0]["frame"] == 1
    compare(reference_fmu, ground, seconds=40.0, h=0.01)
    team = [dict(t) for t in scenario_to_dict(scenario1)["team"]]
    team[2]["position"] = [-5.0, -5.0, -10.0]  # follower 2 starts in its slot
    in_slot = _variant(scenario1, team=team)
    assert reference_parameters(in_slot, 2)["join_duration"] == 0.0
    compare(reference_fmu, in_slot, seconds=20.0)


def test_a_change_of_step_size_keeps_the_clock(reference_fmu, scenario1):
    inst = reference_fmu.instance(reference_parameters(scenario1, 2))
    for _ in range(10):
        inst.step(0.004)
    for _ in range(5):
        inst.step(0.01)
    t = inst.get(["t_ref"])[0]
    assert t == 10 * 0.004 + 5 * 0.01
    want = TeamPlanner(scenario1).update_values(t, [None] * 3)[2]
    assert all(same_bits(a, b) for a, b in zip(inst.get(REF_NAMES[:11]), want))


def test_scenarios_with_obstacles_are_refused():
    for name in ("paper_scenario2_static", "paper_scenario2_moving"):
        sc = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        assert reference_problems(sc)
        with pytest.raises(ValueError, match="cannot reproduce"):
            reference_parameters(sc, 0)


@pytest.mark.parametrize(("values", "expect"), [
    ({"path.speed": 0.0}, "path.speed = 0 m/s must be finite and > 0"),
    ({"path.length": 0.0}, "path.length"),
    ({"join_duration": -1.0}, "join_duration"),
    ({"frame": 3}, "frame = 3"),
])
def test_bad_parameters_fail_initialization_naming_the_parameter(reference_fmu, values, expect):
    inst = reference_fmu.instance(values, init=False)
    with pytest.raises(FMICallException):
        inst.slave.exitInitializationMode()
    assert any(expect in m for m in inst.errors()), inst.errors()


def test_the_start_values_are_scenario1s_leader(reference_fmu, scenario1):
    defaults = {name: v.start for name, v in rv.PARAMETERS.items()}
    leader = reference_parameters(scenario1, 0)
    assert {k: (bool(v) if k == "leader" else v) for k, v in defaults.items()} == leader
    assert not math.isnan(reference_fmu.instance().get(["x_ref"])[0])
