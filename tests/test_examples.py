"""The examples run headless: each one's ``run()``, with a flight of a few seconds, into tmp_path."""

from __future__ import annotations

import importlib.util
import math
import re
from pathlib import Path
from types import ModuleType

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
HOME = (47.397742, 8.545594)  # the scenarios' default home (lat, lon) [deg]


def load(name: str) -> ModuleType:
    """The example ``examples/<name>.py`` as a module (examples/ is no package)."""
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_example_has_run_a_main_block_a_readme_line_and_a_test():
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    tests = Path(__file__).read_text(encoding="utf-8")
    scripts = sorted(EXAMPLES.glob("*.py"))
    assert len(scripts) >= 4
    for path in scripts:
        text = path.read_text(encoding="utf-8")
        assert re.search(r"^def run\(", text, re.MULTILINE), f"{path.name} has no run()"
        assert 'if __name__ == "__main__":' in text, f"{path.name} has no __main__ block"
        assert f"`{path.name}`" in readme, f"{path.name} is not listed in examples/README.md"
        assert f'load("{path.stem}")' in tests, f"{path.name} has no test here"


def test_fly_one_vehicle_fmpy():
    example = load("fly_one_vehicle_fmpy")
    hover = example.run(duration=1.0, climb_at=1.0, altitude=10.0)
    assert hover["t"] == pytest.approx(1.0)
    assert hover["z"] == pytest.approx(-10.0, abs=1e-9) and hover["vz"] == pytest.approx(0.0, abs=1e-9)
    assert hover["hover_omega"] == pytest.approx(math.sqrt(0.53 * 9.81 / (4 * 3.13e-5)))  # OS4 defaults

    ratio, climb_time = 1.02, 2.0
    s = example.run(duration=1.0 + climb_time, climb_at=1.0, climb_ratio=ratio, altitude=10.0)
    for name in ("x", "y", "vx", "vy", "phi", "theta", "psi", "p", "q", "r"):
        assert s[name] == pytest.approx(0.0, abs=1e-12), name  # four equal rotors: straight up
    for j in range(1, 5):
        assert s[f"omega_{j}"] == pytest.approx(ratio * s["hover_omega"], rel=1e-9)  # motor lag settled
    # climbing, a little slower than without drag (thrust excess per mass g·(ratio² − 1))
    a, t = 9.81 * (ratio**2 - 1.0), climb_time
    assert -a * t < s["vz"] < -0.6 * a * t
    assert -10.0 - 0.5 * a * t**2 < s["z"] < -10.0 - 0.6 * 0.5 * a * t**2


def test_fly_paper_scenario1(tmp_path):
    m = load("fly_paper_scenario1").run(duration=4.0, out=tmp_path, progress=False)
    assert Path(m["folder"]).parent == tmp_path and (Path(m["folder"]) / "report.md").exists()
    assert m["scenario"] == "paper_scenario1" and m["duration_s"] == pytest.approx(4.0)
    assert set(m["vehicles"]) == {"leader", "follower1", "follower2"}
    for name, v in m["vehicles"].items():
        assert v["samples"] == 1001, name  # 250 Hz for 4 s, both ends
        assert v["tracking_rmse_m"]["xyz"] < 0.1, name
    for name, follower in m["formation"]["followers"].items():
        assert follower["max_error_m"] < 0.5, name
    assert m["separation"]["min_distance_m"] > 5.0


def test_compare_inner_loops(tmp_path):
    table = load("compare_inner_loops").run(duration=3.0, out=tmp_path, progress=False)
    assert len(list(tmp_path.iterdir())) == 2  # one results folder per inner loop
    rows = set(table)
    assert {"formation RMSE follower1 [m]", "formation RMSE follower2 [m]"} <= rows
    assert sum(r.startswith("control effort") for r in rows) == 4
    for row, values in table.items():
        assert set(values) == {"anfis", "backstepping"}
        assert all(math.isfinite(v) and v >= 0.0 for v in values.values()), row
        if row.startswith("formation RMSE"):
            assert max(values.values()) < 0.5, row
    thrust = table["control effort U1, team [N^2*s]"]
    assert thrust["anfis"] == pytest.approx(thrust["backstepping"], rel=0.01)  # both hover the team
    roll = table["control effort U2, team [N^2*s]"]
    assert roll["anfis"] != roll["backstepping"]  # two different laws


def test_analyse_with_the_api(tmp_path):
    got = load("analyse_with_the_api").run(duration=3.0, out=tmp_path)  # before the first disturbance
    hybrid, baseline = got["runs"]
    assert hybrid.status == baseline.status == "done"
    assert hybrid.scenario.controller == "anfis" and baseline.scenario.controller == "backstepping"
    leader = hybrid.telemetry("leader")
    assert leader.index.name == "t" and leader.index[-1] == pytest.approx(3.0)
    assert leader.attrs["units"]["z"] == "m" and leader.attrs["units"]["U4"] == "N.m"
    assert hybrid.figures == []  # asked for none
    table = got["comparison"]
    assert list(table.columns) == ["anfis", "backstepping", "difference", "ratio"]
    row = "vehicles.leader.control_effort.U3"
    assert table.loc[row, "difference"] == pytest.approx(table.loc[row, "backstepping"] - table.loc[row, "anfis"])
    for name, worst in got["worst_altitude_error_m"].items():
        assert 0.0 <= worst < 0.05, name  # level flight at 10 m
    assert got["peak_pitch_control_N"]["anfis"] != got["peak_pitch_control_N"]["backstepping"]
    csv = {p.name: p for p in got["exported"]}
    assert sorted(csv) == ["1_leader.csv", "2_follower1.csv", "3_follower2.csv"]
    header = csv["1_leader.csv"].read_text().splitlines()[0].split(",")
    assert header == ["t", *leader.columns]


def test_drive_with_mavsdk(tmp_path):
    read = load("drive_with_mavsdk").run(duration=8.0, speed=2.0, out=tmp_path)
    assert read["status"] == "done" and Path(read["folder"]).parent == tmp_path
    assert read["sysid"] == 1 and read["armed"] and read["in_air"]
    north, east, down = read["ned"]
    assert down == pytest.approx(-10.0, abs=0.3) and abs(east) < 0.3 and -0.3 < north < 8.0  # on its path
    lat, lon, alt = read["geodetic"]
    assert (lat, lon) == pytest.approx(HOME, abs=1e-4) and alt == pytest.approx(10.0, abs=0.3)
    assert read["form_spacing"] == pytest.approx(math.hypot(5.0, 5.0), abs=1e-3)  # the paper's triangle
