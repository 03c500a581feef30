"""A scenario whose leader is a vehicle file of its own (a path relative to the scenario file):
the gateway flies that plant and the controller that vehicle's nominal parameters."""

from __future__ import annotations

import math
import re
import statistics
from pathlib import Path

import pytest

from quadcosim.core.ports import free_offset
from quadcosim.core.schema.scenario import load_scenario
from quadcosim.results.telemetry import read_telemetry
from quadcosim.flight.runner import run_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
MASS = 0.7  # kg, the OS4 is 0.53: a difference neither side could hide
G, B = 9.81, 3.13e-5  # the OS4's g and thrust factor, kept in the copy


def _rows(path: Path) -> list[dict[str, float]]:
    data, _text = read_telemetry(path)
    return [dict(zip(data, values)) for values in zip(*(a.tolist() for a in data.values()))]


def test_a_leader_with_a_copied_vehicle_file_flies_it(tmp_path: Path) -> None:
    folder = tmp_path / "my_scenarios"
    (folder / "vehicles").mkdir(parents=True)
    os4 = (SCENARIOS / "vehicles" / "os4.toml").read_text(encoding="utf-8")
    heavy = re.sub(r"(?m)^m = \{ value = [0-9.]+", f"m = {{ value = {MASS}", os4)
    assert heavy != os4
    (folder / "vehicles" / "heavy.toml").write_text(heavy, encoding="utf-8")
    text = (SCENARIOS / "paper_scenario1.toml").read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = .*$", "duration = 3.0", text)
    text = text.replace('name = "leader"\n', 'name = "leader"\nvehicle = "vehicles/heavy.toml"\n', 1)
    scenario = folder / "heavy_leader.toml"
    scenario.write_text(text, encoding="utf-8")
    sc = load_scenario(scenario)
    assert sc.team[0].vehicle == str(folder / "vehicles" / "heavy.toml") and sc.team[1].vehicle == "os4"

    result = run_scenario(scenario, tmp_path / "results", progress=False, port_offset=free_offset(len(sc.vehicles) + 2))
    assert result.status == "done"
    # the results folder's scenario holds the file's absolute path and loads again
    assert load_scenario(result.folder / "scenario.toml") == sc
    leader = _rows(result.folder / "telemetry" / "1_leader.parquet")
    follower = _rows(result.folder / "telemetry" / "2_follower1.parquet")
    assert len(leader) == 751  # 3 s at 250 Hz, both ends
    # the gateway: the plant starts at the hover speed of a 0.7 kg vehicle and hovers there
    assert leader[0]["omega_1"] == pytest.approx(math.sqrt(MASS * G / (4.0 * B)))
    assert follower[0]["omega_1"] == pytest.approx(math.sqrt(0.53 * G / (4.0 * B)))
    # the controller: its hover thrust is the file's mass times g (nominal = true parameters)
    assert statistics.mean(r["U1"] for r in leader) == pytest.approx(MASS * G, rel=0.01)
    assert statistics.mean(r["U1"] for r in follower) == pytest.approx(0.53 * G, rel=0.01)
    # both sides agree: had one of them flown the OS4, the leader would climb or sink
    assert max(abs(r["z"] - r["z_ref"]) for r in leader) < 0.01

