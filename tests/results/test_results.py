"""Results folder: telemetry merge, loading, figures, reports and the report CLI, on synthetic runs."""

from __future__ import annotations

import datetime as dt
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from quadcosim import cli

from quadcosim.results import metrics

from quadcosim.results import report

from quadcosim.results import finish
from quadcosim.results import layout
from quadcosim.results import load
from quadcosim.results import telemetry
from quadcosim.core.schema.scenario import dump_scenario, parse_scenario
from quadcosim.controller.autopilot.control_log import MODES
from quadcosim.core import spool
from quadcosim.results.layout import CONTROL_COLUMNS, PLANT_OUTPUTS

# ---- synthetic run folders --------------------------------------------------------------------

DT = 0.04
T_END = 20.0


def _cell(v: float) -> str:
    return repr(float(v))


def _write_spool(path: Path, header: list[str], rows: list[list[str]]) -> None:
    """Rows as the gateway or the controller spool them while a run flies (text cells: ``mode``)."""
    labels = {k: MODES for k, name in enumerate(header) if name == "mode"}
    sp = spool.RowSpool(path, header, labels)
    for row in rows:
        sp.add([sp.label_index(k, c) if k in labels else float(c) for k, c in enumerate(row)])
    sp.close()


def _vehicle_rows(k_steps: int, pos_fn, ref_fn, phase: float) -> tuple[list[list[str]], list[list[str]]]:
    plant, control = [], []
    for k in range(k_steps):
        t_plant = k * DT                     # gateway: k · dt
        t_control = (k * 40000) / 1e6        # controller: time_usec / 1e6 (may differ in the last bit)
        p, v = pos_fn(t_plant)
        r = ref_fn(t_plant)
        phi, theta = 0.05 * math.sin(0.5 * t_plant + phase), 0.04 * math.cos(0.7 * t_plant + phase)
        omega = [400.0 + 3 * math.sin(t_plant + j + phase) for j in range(4)]
        outputs = [*p, *v, phi, theta, 0.0, 0.01, -0.02, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81, *omega]
        plant.append([_cell(t_plant), *map(_cell, outputs), "0", *map(_cell, omega)])
        u = [5.2, 0.01 * math.sin(t_plant + phase), 0.02 * math.cos(t_plant), -0.001]
        mode = "line" if 10.0 <= t_plant < 14.0 else "formation"
        control.append([_cell(t_control), *map(_cell, [*r, 0.0, 0.0, 0.0, *u, *omega]), mode])
    return plant, control


def make_run(root: Path, name: str = "synthetic", controller: str = "anfis", wobble: float = 0.2) -> Path:
    """A results folder as the runner leaves it before ``finish_run``: scenario.toml and the spools."""
    folder = layout.create_run_folder(root, name, dt.datetime(2024, 1, 1, 12, 0, 0))
    scenario = {
        "name": name, "description": "synthetic flight along x", "duration": T_END, "controller": controller,
        "team": [{"name": "leader", "role": "leader", "position": [0.0, 0.0]},
                 {"name": "follower1", "role": "follower", "position": [-5.0, 5.0]},
                 {"name": "follower2", "role": "follower", "position": [-5.0, -5.0]}],
        "formation": {"offsets": [[-5.0, 5.0, 0.0], [-5.0, -5.0, 0.0]]},
        "path": {"kind": "straight", "length": 30.0, "velocity_limit": 2.0},
        "avoidance": {"protected_distance": 10.0, "member_distance": 5.0, "safety_distance": 5.0},
        "obstacles": [{"name": "box", "x_min": 12.0, "x_max": 16.0, "y_min": 15.0, "y_max": 19.0}],
        "moving_obstacles": [{"name": "intruder", "waypoints": [[40.0, 0.0], [0.0, 0.0]], "speed": 2.0, "altitude": 14.0}],
        "disturbances": [{"vehicle": "follower1", "kind": "impulse", "time": 8.0, "duration": 0.2,
                          "force": [2.0, 0.0, 0.0], "torque": [0.0, 0.0, 0.0]}],
    }
    (folder / layout.SCENARIO_FILE).write_text(dump_scenario(parse_scenario(scenario)), encoding="utf-8")
    n = int(round(T_END / DT)) + 1
    offsets = {"leader": (0.0, 0.0), "follower1": (-5.0, 5.0), "follower2": (-5.0, -5.0)}
    for sysid, (vname, (ox, oy)) in enumerate(offsets.items(), start=1):
        def ref(t, ox=ox, oy=oy):
            return (1.5 * t + ox, oy, -10.0)

        def pos(t, ox=ox, oy=oy, s=sysid):
            bump = wobble * math.exp(-max(t - 8.0, 0.0)) if (vname == "follower1" and t >= 8.0) else 0.0
            return (1.5 * t + ox + bump + 0.01 * s * math.sin(t), oy, -10.0), (1.5, 0.0, 0.0)

        plant, control = _vehicle_rows(n, pos, ref, phase=float(sysid))
        _write_spool(layout.plant_part_path(folder, sysid, vname),
                     ["t", *PLANT_OUTPUTS, "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4"], plant)
        _write_spool(layout.control_part_path(folder, sysid, vname), ["t", *CONTROL_COLUMNS, "mode"], control)
    # the intruder: flown head-on at 4 m higher, its own plant log only
    plant, _ = _vehicle_rows(n, lambda t: ((40.0 - 2.0 * t, 0.0, -14.0), (-2.0, 0.0, 0.0)), lambda t: (0, 0, 0), 0.0)
    _write_spool(layout.plant_part_path(folder, 4, "intruder"),
                 ["t", *PLANT_OUTPUTS, "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4"], plant)
    return folder


def folder_bytes(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ---- layout ---------------------------------------------------------------------------------


def test_run_folder_name_and_creation_never_reuse_a_folder(tmp_path):
    when = dt.datetime(2024, 3, 5, 7, 8, 9)
    assert layout.run_folder_name("paper scenario/1", when) == "paper-scenario-1_20240305-070809"
    a = layout.create_run_folder(tmp_path, "s1", when)
    b = layout.create_run_folder(tmp_path, "s1", when)
    assert a.name == "s1_20240305-070809" and b.name == "s1_20240305-070809-2"
    assert all((a / sub).is_dir() for sub in ("telemetry", "mavlink", "ulog", "figures"))
    assert layout.telemetry_path(a, 2, "follower1") == a / "telemetry" / "2_follower1.parquet"
    assert layout.tlog_path(a, 1, "leader") == a / "mavlink" / "1_leader.tlog"
    assert layout.gcs_tlog_path(a, 1, "leader") == a / "mavlink" / "1_leader.gcs.tlog"
    assert layout.ulog_path(a, 1, "leader") == a / "ulog" / "1_leader.ulg"
    with pytest.raises(ValueError, match="sysid must be >= 1"):
        layout.vehicle_stem(0, "leader")


# ---- merge ----------------------------------------------------------------------------------


def _spooled(path: Path, header: str, rows: list[tuple]) -> Path:
    """A spool of ``rows`` (text cells for ``mode``) under ``header``."""
    _write_spool(path, header.split(","), [[str(c) for c in r] for r in rows])
    return path


def _table(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def test_merge_joins_on_microseconds_exactly(tmp_path):
    plant = _spooled(tmp_path / "p.spool", "t,x,on_ground,omega_cmd_1", [
        (0.0, 1.0, 1, 400),
        (0.012000000000000002, 1.25, 0, 400.5),   # 3 · 0.004 in floating point
        (0.016, 1.5000000000000002, 0, 401),
    ])  # fmt: skip
    control = _spooled(tmp_path / "c.spool", "t,x_ref,U1,omega_cmd_1,mode", [
        (0.012, 2, 5.2, 400.25, "formation"),     # 12000 µs / 1e6
        (0.016, 2.0, 5.1, 401.0, "line"),
        (0.02, 2.0, 5.0, 402.0, "line"),          # no plant row at 20 ms: dropped
    ])  # fmt: skip
    out = tmp_path / "m.parquet"
    stats = telemetry.merge_telemetry(plant, control, out)
    rows = _table(out)
    assert list(rows[0]) == ["t", "x", "on_ground", "x_ref", "U1", "omega_cmd_1", "mode", "omega_applied_1"]
    assert rows[0]["t"] == 0.0 and math.isnan(rows[0]["x_ref"]) and rows[0]["mode"] is None
    assert rows[0]["on_ground"] == 1.0 and rows[0]["omega_applied_1"] == 400.0
    assert rows[1] == {"t": 0.012000000000000002, "x": 1.25, "on_ground": 0.0, "x_ref": 2.0, "U1": 5.2,
                       "omega_cmd_1": 400.25, "mode": "formation", "omega_applied_1": 400.5}
    assert rows[2]["x"] == 1.5000000000000002 and rows[2]["mode"] == "line"
    assert stats == telemetry.MergeStats(rows=3, unmatched_plant=1, unmatched_control=1, bad_rows=0, duplicates=0)
    assert not plant.exists() and not control.exists()  # no second copy stays behind


def test_merged_file_carries_every_unit(tmp_path):
    import pyarrow.parquet as pq

    plant = _spooled(tmp_path / "p.spool", "t,vz,omega_cmd_1", [(0.0, 1.0, 400.0)])
    telemetry.merge_telemetry(plant, None, tmp_path / "m.parquet", {"vehicle": "leader"})
    schema = pq.read_schema(tmp_path / "m.parquet")
    assert schema.field("vz").metadata == {b"unit": b"m/s"}
    assert schema.field("omega_applied_1").metadata == {b"unit": b"rad/s"}
    assert json.loads(schema.metadata[b"quadcosim.units"]) == {"t": "s", "vz": "m/s", "omega_applied_1": "rad/s"}
    assert schema.metadata[b"vehicle"] == b"leader"


def test_merge_counts_and_drops_garbage_rows(tmp_path):
    plant = _spooled(tmp_path / "p.spool", "t,x", [(0.0, 1), (0.004, 2), ("nan", 3), (0.008, 3), (0.008, 9), (0.006, 4)])
    with open(plant, "ab") as f:
        f.write(b"\x00" * 12)  # cut mid-row
    stats = telemetry.merge_telemetry(plant, None, tmp_path / "m.parquet")
    assert [(r["t"], r["x"]) for r in _table(tmp_path / "m.parquet")] == [(0.0, 1.0), (0.004, 2.0), (0.008, 3.0)]
    assert stats.bad_rows == 1 and stats.duplicates == 2 and stats.rows == 3


def test_merge_streams_long_flights_block_by_block(tmp_path):
    # more rows than one block, control rows for every other plant row
    n = 3 * telemetry.ROW_GROUP + 17
    t = np.arange(n) * 0.004
    sp = spool.RowSpool(tmp_path / "p.spool", ("t", "x", "omega_cmd_1"))
    sp.add_array(np.column_stack([t, np.sin(t), np.full(n, 400.0)]).ravel())
    sp.close()
    sc = spool.RowSpool(tmp_path / "c.spool", ("t", "U1", "mode"), {2: MODES})
    sc.add_array(np.column_stack([t[::2], t[::2] * 2.0, np.full(len(t[::2]), 1.0)]).ravel())
    sc.close()
    stats = telemetry.merge_telemetry(tmp_path / "p.spool", tmp_path / "c.spool", tmp_path / "m.parquet")
    assert stats.rows == n and stats.unmatched_plant == n // 2 and stats.unmatched_control == 0
    data, text = telemetry.read_telemetry(tmp_path / "m.parquet")
    assert np.array_equal(data["t"], t) and np.array_equal(data["x"], np.sin(t))
    assert np.array_equal(data["U1"][::2], t[::2] * 2.0) and np.isnan(data["U1"][1::2]).all()
    assert set(text["mode"][::2]) == {MODES[1]} and set(text["mode"][1::2]) == {""}


def test_merge_refuses_clashing_columns_with_the_fix(tmp_path):
    p = _spooled(tmp_path / "p.spool", "t,x", [(0, 1)])
    c = _spooled(tmp_path / "c.spool", "t,x", [(0, 1)])
    with pytest.raises(layout.ResultsError, match=r"both have columns \['x'\]"):
        telemetry.merge_telemetry(p, c, tmp_path / "m.parquet")
    (tmp_path / "e.spool").write_bytes(b"")
    with pytest.raises(ValueError, match="no header line"):
        telemetry.merge_telemetry(tmp_path / "e.spool", None, tmp_path / "m.parquet")


def test_merge_run_is_byte_identical_on_rerun_and_has_design_columns(tmp_path):
    folder = make_run(tmp_path / "a")
    stats = telemetry.merge_leftovers(folder)
    assert set(stats) == {"1_leader", "2_follower1", "3_follower2", "4_intruder"}
    assert all(s.unmatched_plant == 0 and s.unmatched_control == 0 for k, s in stats.items() if k != "4_intruder")
    assert not list((folder / layout.WORK_DIR).glob("*.spool"))
    again = make_run(tmp_path / "b")
    telemetry.merge_leftovers(again)
    assert folder_bytes(again / "telemetry") == folder_bytes(folder / "telemetry")
    header = telemetry.telemetry_columns(folder / "telemetry" / "1_leader.parquet")
    assert header == ["t", *PLANT_OUTPUTS, *CONTROL_COLUMNS, "mode",
                      "omega_applied_1", "omega_applied_2", "omega_applied_3", "omega_applied_4"]
    units = json.loads((folder / "telemetry" / "units.json").read_text())
    assert set(header) <= set(units)
    assert units["t"] == "s" and units["z"] == "m" and units["vx"] == "m/s" and units["theta"] == "rad"
    assert units["U2"] == "N" and units["U4"] == "N.m" and units["omega_applied_3"] == "rad/s"
    assert units["acc_z"] == "m/s2" and units["psi_ref"] == "rad" and units["mode"] == "text"
    assert "?" not in units.values()


def test_load_run_roles_arrays_and_scenario(tmp_path):
    folder = make_run(tmp_path)
    telemetry.merge_leftovers(folder)
    run = load.load_run(folder)
    assert [(v.sysid, v.name, v.role) for v in run.vehicles] == [
        (1, "leader", "leader"), (2, "follower1", "follower"), (3, "follower2", "follower"), (4, "intruder", "obstacle")]
    leader = run.leader()
    n = int(round(T_END / DT)) + 1
    assert leader.t.shape == (n,) and leader.t[3] == 3 * DT
    assert leader.data["x_ref"][10] == 1.5 * (10 * DT)
    assert leader.text["mode"][0] == "formation"
    assert run.obstacles()[0].reference() is None
    assert run.scenario.controller == "anfis"
    with pytest.raises(KeyError, match="vehicles: "):
        run.vehicle("nobody")


def test_load_run_refuses_a_folder_without_telemetry(tmp_path):
    with pytest.raises(layout.ResultsError, match="no telemetry/ subfolder"):
        load.load_run(tmp_path)


def test_write_timing(tmp_path):
    path = layout.write_timing(tmp_path, wall_time_s=2.0, sim_time_s=60.0, steps=15000)
    data = json.loads(path.read_text())
    assert data == {"wall_time_s": 2.0, "sim_time_s": 60.0, "real_time_factor": 30.0, "steps": 15000}
    with pytest.raises(ValueError, match="computed here"):
        layout.write_timing(tmp_path, wall_time_s=1.0, sim_time_s=1.0, real_time_factor=3)


# ---- the whole post-flight step ---------------------------------------------------------------


def test_finish_run_writes_metrics_figures_report_and_reruns_identically(tmp_path):
    folder = make_run(tmp_path / "a")
    report_path = finish.finish_run(folder)
    assert report_path == folder / "report.md"
    m = json.loads((folder / "metrics.json").read_text())
    # the intruder flies 4 m above the team's altitude, head-on along y = 0: it passes the
    # leader at x = 1.5 t = 40 − 2 t (t = 11.43 s) only 4 m above (plus the leader's 1 cm wobble)
    ob = m["obstacles"]["obstacles"]["intruder"]
    assert ob["kind"] == "moving" and ob["vehicle"] == "leader"
    assert ob["min_distance_m"] == pytest.approx(4.0, abs=0.02)
    assert m["obstacles"]["obstacles"]["box"]["min_distance_m"] == pytest.approx(10.0, abs=0.02)  # follower1 at y = 5
    # follower1's 0.2 m bump along +x at t = 8 s brings it to (−4.8, 5) from the leader
    assert m["separation"]["min_distance_m"] == pytest.approx(math.hypot(4.8, 5.0), abs=0.03)
    assert m["separation"]["pair"] == "leader-follower1"
    d = m["disturbances"][0]
    assert d["vehicle"] == "follower1" and d["rejection_time_s"] > 0
    assert "timing.json" not in folder_bytes(folder)

    pngs = sorted(p.name for p in (folder / "figures").glob("*.png"))
    assert set(pngs) >= {"traj_x.png", "vel_y.png", "control_roll.png", "control_pitch.png", "control_yaw.png",
                         "path_xy.png", "path_xz.png", "path_xyz.png", "separation.png", "formation_error.png",
                         "disturbance.png"}
    for name in pngs:
        data = (folder / "figures" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and b"Software" not in data and b"matplotlib" not in data.lower()

    first = folder_bytes(folder)
    finish.finish_run(folder)
    assert folder_bytes(folder) == first
    # and a second, separate flight of the same data
    other = make_run(tmp_path / "b")
    finish.finish_run(other)
    assert folder_bytes(other) == first


def test_report_embeds_every_figure_and_the_metrics(tmp_path):
    folder = make_run(tmp_path)
    finish.finish_run(folder)
    text = (folder / "report.md").read_text()
    embedded = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    on_disk = sorted(f"figures/{p.name}" for p in (folder / "figures").glob("*.png"))
    assert sorted(embedded) == on_disk
    assert "| leader | leader |" in text and "| follower1 | follower |" in text
    assert "intruder" in text and "box" in text and "Rejection time" in text
    assert "paper fig. 8, 28" in text  # pitch control
    assert "| line | 10 | 14 |" in text  # the leader's mode stretches


def test_comparison_report_side_by_side(tmp_path):
    a = make_run(tmp_path / "a", controller="anfis", wobble=0.2)
    b = make_run(tmp_path / "b", controller="backstepping", wobble=0.6)
    for f in (a, b):
        telemetry.merge_leftovers(f)
    out = tmp_path / "cmp"
    path = report.write_comparison([load.load_run(a), load.load_run(b)], out)
    text = path.read_text()
    assert "# Comparison: anfis vs backstepping" in text
    assert "| metric | anfis | backstepping |" in text
    embedded = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert sorted(embedded) == sorted(f"figures/{p.name}" for p in (out / "figures").glob("*.png"))
    assert {"figures/compare_leader_x.png", "figures/compare_leader_vz.png", "figures/compare_leader_yaw.png",
            "figures/compare_path_xy.png", "figures/compare_path_xyz.png"} <= set(embedded)
    rows = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # the larger follower1 bump of the second run shows in its rejection time
    cells = rows["max disturbance rejection time [s]"].strip("| ").split(" | ")
    assert float(cells[2]) > float(cells[1])
    with pytest.raises(ValueError, match="at least 2 runs"):
        report.write_comparison([load.load_run(a)], out)


# ---- CLI ------------------------------------------------------------------------------------


def test_report_cli_redraws_one_run_and_compares_two(tmp_path, capsys):
    a = make_run(tmp_path / "a", controller="anfis")
    b = make_run(tmp_path / "b", controller="backstepping", wobble=0.5)
    for f in (a, b):
        telemetry.merge_leftovers(f)
    assert cli.main(["report", str(a)]) == 0
    assert capsys.readouterr().out.strip() == str(a / "report.md")
    assert (a / "metrics.json").exists() and (a / "figures" / "traj_z.png").exists()

    out = tmp_path / "side"
    assert cli.main(["report", str(a), str(b), "--out", str(out)]) == 0
    assert (out / "report.md").exists() and (out / "figures" / "compare_leader_y.png").exists()

    assert cli.main(["report", str(a), str(b), "--label", "hybrid", "--label", "baseline"]) == 0
    default = a.parent / f"compare_{a.name}__{b.name}"
    assert "| metric | hybrid | baseline |" in (default / "report.md").read_text()


def test_report_cli_errors_name_the_problem(tmp_path, capsys):
    assert cli.main(["report", str(tmp_path / "missing")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert cli.main(["report", str(tmp_path)]) == 2
    assert "no telemetry/ subfolder" in capsys.readouterr().err
    a = make_run(tmp_path / "a")
    telemetry.merge_leftovers(a)
    assert cli.main(["report", str(a), str(a), "--label", "only-one"]) == 2
    assert "--label given 1 time(s) for 2 run(s)" in capsys.readouterr().err


def test_metrics_of_loaded_run_match_direct_definitions(tmp_path):
    folder = make_run(tmp_path)
    telemetry.merge_leftovers(folder)
    run = load.load_run(folder)
    leader = run.leader()
    m = metrics.compute_metrics(run)
    t = leader.t
    err_x = leader.data["x"] - leader.data["x_ref"]
    assert m["vehicles"]["leader"]["tracking_rmse_m"]["x"] == pytest.approx(float(np.sqrt(np.mean(err_x**2))), rel=1e-5)
    assert m["vehicles"]["leader"]["control_effort"]["U1"] == pytest.approx(5.2**2 * t[-1], rel=1e-5)


def test_finish_run_on_a_run_stopped_early(tmp_path, caplog):
    # Ctrl-C: the leader's spool is cut mid-row, follower2 never wrote a row.
    folder = make_run(tmp_path)
    p = layout.plant_part_path(folder, 3, "follower2")
    p.write_bytes(p.read_bytes().split(b"\n", 1)[0] + b"\n")
    p = layout.plant_part_path(folder, 1, "leader")
    raw = p.read_bytes()
    p.write_bytes(raw[: len(raw) // 3])
    finish.finish_run(folder)
    run = load.load_run(folder)
    assert [v.name for v in run.vehicles] == ["leader", "follower1", "intruder"]
    assert "no rows" in caplog.text and "partial row" in caplog.text
    m = json.loads((folder / "metrics.json").read_text())
    assert set(m["separation"]["pairs"]) == {"leader-follower1"}
    assert m["vehicles"]["leader"]["samples"] < m["vehicles"]["follower1"]["samples"]
    assert (folder / "figures" / "path_xy.png").exists()


def test_every_public_function_is_documented():
    import inspect

    from quadcosim.results import figures

    from quadcosim.results import cli as report_cli

    for module in (layout, telemetry, load, finish, metrics, figures, report, report_cli):
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj):
                assert (obj.__doc__ or "").strip(), f"{module.__name__}.{name} has no docstring"


@pytest.mark.parametrize("name", ["paper_scenario1", "paper_scenario2_static", "paper_scenario2_moving", "paper_disturbance"])
def test_shipped_scenarios_as_stored_in_a_run_folder_are_understood(tmp_path, name):
    from quadcosim.results import figures
    from quadcosim.core.schema.scenario import dump_scenario, load_scenario

    root = Path(__file__).resolve().parents[2] / "scenarios"
    sc = load_scenario(root / f"{name}.toml")
    layout.write_scenario(tmp_path, dump_scenario(sc))
    data = load.read_scenario(tmp_path)
    assert data == sc  # the typed scenario, as flown
    roles = load.scenario_roles(data)
    assert [roles[v.name] for v in sc.team] == [v.role for v in sc.team]
    assert all(roles[o.name] == "obstacle" for o in sc.moving_obstacles)
    rects = metrics.stationary_obstacles(data)
    assert [(r.x_min, r.x_max, r.y_min, r.y_max) for r in rects] == [(o.x_min, o.x_max, o.y_min, o.y_max) for o in sc.obstacles]
    dists = metrics.scenario_disturbances(data)
    assert sorted((d.vehicle, d.time, d.duration) for d in dists) == sorted((d.vehicle, d.time, d.duration) for d in sc.disturbances)
    assert figures.velocity_limit(data) == sc.path.velocity_limit
    assert figures.protected_distance(data) == sc.avoidance.protected_distance
    assert report.controller_name(data) == sc.controller
    followers = [v.name for v in sc.team if v.role == "follower"]
    offsets = metrics.nominal_offsets(data, followers)
    if sc.formation.offsets:
        assert [tuple(offsets[n]) for n in followers] == [tuple(o) for o in sc.formation.offsets]


# ---- export -----------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["csv", "tsv", "json", "feather", "orc", "parquet"])
def test_export_writes_every_vehicle_in_the_format_with_the_same_values(tmp_path, fmt):
    import pandas as pd

    from quadcosim.results import export

    folder = make_run(tmp_path)
    telemetry.merge_leftovers(folder)
    out = tmp_path / "out"
    assert cli.main(["export", str(folder), "--format", fmt, "--out", str(out)]) == 0
    suffix = export.FORMATS[fmt][0]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [f"{s}{suffix}" for s in ("1_leader", "2_follower1", "3_follower2", "4_intruder")] + ["units.json"])
    reader = {"csv": pd.read_csv, "tsv": lambda p: pd.read_csv(p, sep="\t"), "feather": pd.read_feather,
              "orc": pd.read_orc, "parquet": pd.read_parquet,
              "json": lambda p: pd.read_json(p, lines=True)}[fmt]  # fmt: skip
    back = reader(out / f"1_leader{suffix}")
    original = pd.read_parquet(folder / "telemetry" / "1_leader.parquet")
    assert list(back.columns) == list(original.columns)
    numeric = [c for c in original.columns if c != "mode"]
    exact = fmt != "json"  # pandas writes JSON numbers with 15 significant digits at most
    np.testing.assert_allclose(back[numeric].to_numpy(float), original[numeric].to_numpy(float),
                               rtol=0 if exact else 1e-14, atol=0 if exact else 1e-15)  # fmt: skip
    assert list(back["mode"].fillna("")) == list(original["mode"].astype(str).replace("None", ""))


def test_export_cli_defaults_to_csv_in_the_run_and_names_bad_input(tmp_path, capsys):
    folder = make_run(tmp_path)
    telemetry.merge_leftovers(folder)
    assert cli.main(["export", str(folder), "--csv"]) == 0
    assert (folder / "export" / "1_leader.csv").exists()
    assert cli.main(["export", str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert cli.main(["export", str(tmp_path)]) == 2
    assert "no telemetry/*.parquet" in capsys.readouterr().err
