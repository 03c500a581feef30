"""What the runner writes before it starts anything: gateway configs, ports, progress text."""

from __future__ import annotations

import io

import pytest

from quadcosim.gateway.config import dump_config, load_config
from quadcosim.flight.progress import ProgressBar
from quadcosim.flight.runner import gateway_configs, resolve_offset, traffic_port
from quadcosim.core.schema.scenario import load_scenario


@pytest.mark.parametrize("name", ["paper_scenario1", "paper_scenario2_static", "paper_scenario2_moving",
                                  "paper_disturbance", "takeoff"])  # fmt: skip
def test_every_shipped_scenario_gives_valid_gateway_configs(name, scenarios_dir, tmp_path):
    sc = load_scenario(scenarios_dir / f"{name}.toml")
    cfgs = gateway_configs(sc, 1000, processes=2)
    for k, c in enumerate(cfgs):  # the gateway process reads what the runner writes, with the same model
        path = tmp_path / f"gateway{k}.toml"
        path.write_text(dump_config(c), encoding="utf-8")
        assert load_config(path) == c
    vehicles = [v for c in cfgs for v in c.vehicles]
    assert [v.instance for v in vehicles] == list(range(len(sc.vehicles)))
    assert [v.sysid for v in vehicles] == [i + 1 for i in range(len(sc.vehicles))]
    assert [v.name for v in vehicles] == [v.name for v in sc.vehicles]
    for c in cfgs:
        assert c.mode == "lockstep" and c.port_offset == 1000 and c.end_time == sc.duration and c.dt == sc.dt
        assert c.epoch_usec == round(sc.epoch_unix * 1e6)
    for v, s in zip(vehicles, sc.vehicles):
        assert str(v.telemetry) == f".run/{v.sysid}_{s.name}.plant.spool"
        assert str(v.tlog) == f"mavlink/{v.sysid}_{s.name}.tlog"


def test_start_states_and_disturbances_reach_the_gateway(scenarios_dir):
    sc = load_scenario(scenarios_dir / "paper_scenario2_moving.toml")
    (cfg,) = gateway_configs(sc, 0)
    by_name = {v.name: v for v in cfg.vehicles}
    assert by_name["follower1"].initial.position == (7.0, 5.0, -10.0)
    # an obstacle starts hovering at its first waypoint at its altitude
    assert by_name["oncoming_uav"].initial.position == (160.0, 0.0, -10.0)
    sc = load_scenario(scenarios_dir / "paper_disturbance.toml")
    (cfg,) = gateway_configs(sc, 0)
    ev = {v.name: v.disturbances for v in cfg.vehicles}
    assert [e.time for e in ev["follower2"]] == [39.0]
    assert ev["leader"][0].force == (2.0, 2.0, -2.0) and ev["leader"][0].duration == 0.2
    sc = load_scenario(scenarios_dir / "takeoff.toml")
    (cfg,) = gateway_configs(sc, 0)
    assert all(v.initial.position[2] == 0.0 for v in cfg.vehicles)  # on the ground


def test_ports_and_offsets(scenarios_dir):
    sc = load_scenario(scenarios_dir / "paper_scenario1.toml")
    assert resolve_offset(7, sc) == 7
    assert resolve_offset("auto", sc) >= 1000
    with pytest.raises(ValueError, match="port-offset"):
        resolve_offset(-1, sc)
    assert traffic_port(100) == 14660


def test_progress_line():
    bar = ProgressBar(60.0, stream=io.StringIO(), width=10, label="s1")
    line = bar.line(30.0, 2.0)
    assert line.startswith("s1 [#####.....]")
    assert "30.00/60.00 s sim" in line and "x  15.0 real time" in line and "ETA     2 s" in line
    assert "ETA     ? s" in bar.line(0.0, 0.0)  # no speed yet, no estimate


def test_progress_speed_is_the_flights_not_the_start_ups():
    import time

    out = io.StringIO()
    bar = ProgressBar(60.0, stream=out, width=10, plain_every=0.0)
    bar.t0 -= 10.0  # ten seconds of start-up went by with no simulated time
    bar.update(0.0)
    bar.update(5.0)  # the flight is under way: the speed is measured from here
    time.sleep(0.2)
    bar.finish(10.0)
    speed = float(out.getvalue().splitlines()[-1].split(" x")[1].split()[0])
    # 5 s simulated in about 0.2 s: ~x25; counting the start-up would give 10 / 10.2 ~ x1
    assert speed > 5.0


def test_progress_speed_follows_a_speed_change_and_the_final_line_shows_the_flights():
    out = io.StringIO()
    bar = ProgressBar(100.0, stream=out, width=10, plain_every=0.0)
    wall, sim = 0.0, 0.0
    for _ in range(100):  # 10 s at x1
        wall, sim = wall + 0.1, sim + 0.1
        bar.speed(sim, wall)
    assert bar.speed(sim, wall) == pytest.approx(1.0)
    for _ in range(30):  # the user doubled the speed 3 s ago
        wall, sim = wall + 0.1, sim + 0.2
        last = bar.speed(sim, wall)
    assert last == pytest.approx(2.0)  # the mean since the start would still say ~x1.2
    for _ in range(30):  # paused
        wall += 0.1
        last = bar.speed(sim, wall)
    assert last == 0.0
    bar.finish(sim, speed=1.23)
    assert "x   1.2 real time" in out.getvalue().splitlines()[-1]


def test_the_stop_grace_grows_with_what_the_processes_have_to_write(scenarios_dir):
    from quadcosim.core.schema.scenario import load_scenario, replace_in
    from quadcosim.flight.runner import STOP_GRACE, stop_grace

    sc = load_scenario(scenarios_dir / "paper_scenario1.toml")
    assert stop_grace(sc, 0.0) == STOP_GRACE
    long = replace_in(sc, duration=1500.0)
    # 1500 s at 250 Hz for 3 vehicles: 1.1 million rows their spools flush at the end
    assert stop_grace(long, 1500.0) > stop_grace(sc, 60.0) > STOP_GRACE


def test_a_scenario_can_leave_out_the_hil_tlog(scenarios_dir):
    from quadcosim.core.schema.scenario import load_scenario, replace_in
    from quadcosim.core.schema.scenario import Results

    sc = load_scenario(scenarios_dir / "paper_scenario1.toml")
    assert all(v.tlog is not None for c in gateway_configs(sc, 0) for v in c.vehicles)
    quiet = replace_in(sc, results=Results(hil_tlog=False))
    assert all(v.tlog is None and v.telemetry is not None for c in gateway_configs(quiet, 0) for v in c.vehicles)


def test_ground_links_are_refused_for_a_team_beyond_254_before_anything_starts(tmp_path, scenarios_dir):
    import tomllib

    from quadcosim.core.schema.scenario import parse_scenario
    from quadcosim.flight.runner import run_scenario

    data = tomllib.loads((scenarios_dir / "paper_scenario1.toml").read_text(encoding="utf-8"))
    data["team"] = [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}]
    data["team"] += [{"name": f"f{k}", "role": "follower", "position": [-10.0 * k, 0.0]} for k in range(1, 255)]
    data["formation"] = {"shape": "line", "line_spacing": 10.0}
    sc = parse_scenario(data)
    assert len(sc.team) == 255  # a valid scenario: it may fly, without ground links
    with pytest.raises(ValueError, match="at most 254 with ground links"):
        run_scenario(sc, tmp_path / "out", ground_links=True, progress=False)
    assert not (tmp_path / "out").exists()
