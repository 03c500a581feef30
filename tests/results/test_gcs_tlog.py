"""The ground-station tlog of a real run, read back by pymavlink's own tools.

One shortened take-off run (22 s: the climb in AUTO.TAKEOFF until ≈ 11.7 s, then the formation
in AUTO.MISSION, the leader moving off at 15 s) is flown once for the module; every check reads
a tlog written from its telemetry.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.geodesy import geodetic_to_ned
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode, decode_custom_mode
from quadcosim.core.ports import free_offset
from quadcosim.core.schema.scenario import dump_scenario, load_scenario, replace_in
from quadcosim.results.gcs_tlog import PX4_NORMAL_RATES, write_gcs_tlog
from quadcosim.results.load import Run, VehicleRun, load_run

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DURATION = 22.0


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Run:
    """A 22 s copy of ``scenarios/takeoff.toml`` flown by the command line."""
    tmp = tmp_path_factory.mktemp("gcs_tlog")
    scenario = tmp / "takeoff.toml"
    scenario.write_text(dump_scenario(replace_in(load_scenario(ROOT / "scenarios" / "takeoff.toml"),
                                                 duration=DURATION)), encoding="utf-8")  # fmt: skip
    out = tmp / "runs"
    proc = subprocess.run(
        [sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--out", str(out), "--no-progress",
         "--port-offset", str(free_offset(8))],
        check=False, capture_output=True, text=True, timeout=240, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    (folder,) = out.iterdir()
    return load_run(folder)


@pytest.fixture(scope="module")
def leader(run: Run) -> VehicleRun:
    return run.leader()


@pytest.fixture(scope="module")
def tlog(run: Run, leader: VehicleRun, tmp_path_factory) -> Path:
    return write_gcs_tlog(tmp_path_factory.mktemp("tlog") / "leader.tlog", leader, run.scenario)


def epoch_s(run: Run) -> float:
    return run.scenario.epoch.timestamp()


def tool(name: str, *args: str, **env: str) -> str:
    """Run one of pymavlink's scripts from the venv's bin; its standard output."""
    proc = subprocess.run([sys.executable, str(BIN / name), *args], check=False, capture_output=True, text=True,
                          timeout=120, env={**os.environ, **env})  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def records(path: Path) -> list[tuple[int, bytes]]:
    """(stamp [µs since 1970], frame) of every record, walked by the MAVLink 2 frame lengths."""
    data = path.read_bytes()
    out, pos = [], 0
    while pos < len(data):
        stamp = int.from_bytes(data[pos:pos + 8], "big")
        assert data[pos + 8] == 0xFD, f"record at byte {pos} is not a MAVLink 2 frame"
        length = 12 + data[pos + 9] + (13 if data[pos + 10] & 0x01 else 0)
        out.append((stamp, data[pos + 8:pos + 8 + length]))
        pos += 8 + length
    assert pos == len(data)
    return out


def messages(path: Path) -> list:
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        out.append(m)
    return out


# ---- the file -------------------------------------------------------------------------------


def test_records_are_stamped_mavlink2_frames_of_the_autopilot_in_sequence(run, leader, tlog):
    recs = records(tlog)
    stamps = np.array([s for s, _ in recs])
    epoch_us = round(epoch_s(run) * 1e6)
    assert stamps[0] == epoch_us + round(leader.t[0] * 1e6)
    assert np.all(np.diff(stamps) >= 0)
    assert stamps[-1] <= epoch_us + round(leader.t[-1] * 1e6)
    assert {(f[5], f[6]) for _, f in recs} == {(leader.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)}
    seqs = [f[4] for _, f in recs]
    assert seqs[:3] == [0, 1, 2]
    assert all(b == (a + 1) % 256 for a, b in pairwise(seqs))


def test_pymavlink_reads_every_record_without_bad_data(tlog):
    msgs = messages(tlog)
    assert len(msgs) == len(records(tlog))
    assert not [m for m in msgs if m.get_type() == "BAD_DATA"]
    assert {m.get_type() for m in msgs} == {mavlink.mavlink_map[i].msgname for i in PX4_NORMAL_RATES}


def test_each_stream_runs_at_the_px4_normal_mode_rate(leader, tlog):
    by_type: dict[str, list[float]] = {}
    for m in messages(tlog):
        by_type.setdefault(m.get_type(), []).append(m._timestamp)
    span = leader.t[-1] - leader.t[0]
    for msg_id, rate in PX4_NORMAL_RATES.items():
        times = np.array(by_type[mavlink.mavlink_map[msg_id].msgname])
        assert abs(len(times) - (math.floor(span * rate + 1e-6) + 1)) <= 1, (msg_id, len(times))
        measured = (len(times) - 1) / (times[-1] - times[0])
        assert measured == pytest.approx(rate, rel=0.02), (msg_id, measured)


def test_message_times_are_the_stamps_simulation_time(run, tlog):
    for m in messages(tlog):
        if hasattr(m, "time_boot_ms"):
            assert m.time_boot_ms == round((m._timestamp - epoch_s(run)) * 1e3), m


def test_two_writes_give_identical_bytes(run, leader, tlog, tmp_path):
    again = write_gcs_tlog(tmp_path / "again.tlog", leader, run.scenario)
    assert again.read_bytes() == tlog.read_bytes()


def test_stamps_count_from_the_scenario_epoch_or_2024_without_a_scenario(run, leader, tmp_path):
    later = replace_in(run.scenario, epoch="2025-06-01T12:00:00Z")
    first = records(write_gcs_tlog(tmp_path / "later.tlog", leader, later))[0][0]
    assert first == round(later.epoch.timestamp() * 1e6)
    first = records(write_gcs_tlog(tmp_path / "bare.tlog", leader, None))[0][0]
    assert first == 1_704_067_200_000_000  # 2024-01-01T00:00:00Z


# ---- what it says ---------------------------------------------------------------------------


def test_heartbeat_is_a_px4_quadrotor_armed_in_flight(tlog):
    beats = [m for m in messages(tlog) if m.get_type() == "HEARTBEAT"]
    assert len(beats) == 22 + 1
    for m in beats:
        assert (m.type, m.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
        assert m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert m.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert m.system_status == mavlink.MAV_STATE_ACTIVE


def test_mavflightmodes_finds_takeoff_then_mission_when_the_climb_ends(run, leader, tlog):
    out = tool("mavflightmodes.py", str(tlog))
    changes = [(mode, int(ts)) for mode, ts in re.findall(r"MAV\.flightmode=(\S+)\s+\(MAV\.timestamp=(\d+)", out)]
    assert [mode for mode, _ in changes] == ["TAKEOFF", "MISSION"], out
    climbed = leader.t[leader.text["mode"].index("formation")]  # the first formation row
    assert 10.0 < climbed < 13.0
    t0 = epoch_s(run)
    assert changes[0][1] == t0
    # heartbeats at 1 Hz: the first one after the climb ends shows MISSION
    assert changes[1][1] - t0 == math.ceil(climbed), out
    assert re.search(r"TAKEOFF\s+0:00:1[12]", out) and re.search(r"MISSION\s+0:00:(09|10|11)", out), out


def test_mavflighttime_finds_the_time_the_leader_moves_in_the_telemetry(leader, tlog):
    threshold = 0.5  # m/s: the leader sets off along the path at 15 s, at 0.3 m/s²
    out = tool("mavflighttime.py", "--groundspeed", str(threshold), str(tlog))
    minutes, seconds = re.search(r"Total time in air: (\d+):(\d\d)", out).groups()
    found = 60 * int(minutes) + int(seconds)
    speed = np.hypot(leader.data["vx"], leader.data["vy"])
    moving = float(np.sum(np.diff(leader.t)[speed[1:] > threshold]))
    assert moving > 4.0
    assert abs(found - moving) <= 1.5, out  # the tool counts whole seconds at 5 Hz GPS samples
    distance = float(re.search(r"Total distance travelled: ([\d.]+)", out).group(1))
    path = float(np.sum(np.hypot(np.diff(leader.data["x"]), np.diff(leader.data["y"]))))
    assert distance == pytest.approx(path, rel=0.1, abs=0.5)


def test_mavlogdump_global_position_int_is_the_telemetry(run, leader, tlog):
    out = tool("mavlogdump.py", "--types", "GLOBAL_POSITION_INT", "--format", "json", str(tlog))
    dumped = [json.loads(line)["data"] for line in out.splitlines() if line.startswith("{")]
    assert len(dumped) == 5 * 22 + 1
    home = (run.scenario.home.lat, run.scenario.home.lon, run.scenario.home.alt)
    t_ms = np.rint(leader.t * 1e3).astype(int)
    for d in dumped:
        k = int(np.searchsorted(t_ms, d["time_boot_ms"]))
        assert t_ms[k] == d["time_boot_ms"]
        north, east, down = geodetic_to_ned(d["lat"] * 1e-7, d["lon"] * 1e-7, d["alt"] * 1e-3, home)
        assert north == pytest.approx(leader.data["x"][k], abs=0.02)
        assert east == pytest.approx(leader.data["y"][k], abs=0.02)
        assert down == pytest.approx(leader.data["z"][k], abs=1e-3)
        assert d["relative_alt"] * 1e-3 == pytest.approx(-leader.data["z"][k], abs=1e-3)  # home on the ground
        for field, column in (("vx", "vx"), ("vy", "vy"), ("vz", "vz")):
            assert d[field] * 0.01 == pytest.approx(leader.data[column][k], abs=0.006)
        assert d["hdg"] == round(math.degrees(leader.data["psi"][k]) * 100) % 36000
    climbed = [d for d in dumped if d["time_boot_ms"] >= 12_000]
    assert all(abs(d["relative_alt"] - 10_000) < 200 for d in climbed)


def test_mavgraph_plots_the_altitude_with_agg(tlog, tmp_path):
    # without --xaxis mavgraph draws with Axes.plot_date, which matplotlib 3.9 removed; an x-axis
    # expression (the boot time) takes its Axes.plot path
    png = tmp_path / "altitude.png"
    tool("mavgraph.py", "--xaxis", "GLOBAL_POSITION_INT.time_boot_ms*0.001", "--output", str(png), str(tlog),
         "GLOBAL_POSITION_INT.relative_alt*0.001", MPLBACKEND="Agg")  # fmt: skip
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert png.stat().st_size > 5000


def test_battery_drains_as_the_link_model_run_every_row(leader, tlog):
    reports = [m for m in messages(tlog) if m.get_type() == "BATTERY_STATUS"]
    assert len(reports) == 12  # 0.5 Hz over 22 s
    battery = Battery()
    rotors = np.column_stack([leader.data[f"omega_{j}"] for j in range(1, 5)])
    stamps = {}
    for t, w in zip(leader.t, rotors):
        stamps[round(t * 1e3)] = battery.update(t, w)
    consumed = [m.current_consumed for m in reports]
    assert consumed[0] == 0 and consumed == sorted(consumed) and consumed[-1] > 10
    for m, t in zip(reports, range(0, 23, 2)):
        ref = stamps[t * 1000]
        assert m.current_consumed == pytest.approx(ref.consumed * 1e3, abs=1.0)
        assert m.battery_remaining == pytest.approx(ref.remaining * 100, abs=1)


# ---- what the telemetry does not say ---------------------------------------------------------


def edited(vehicle: VehicleRun, **changes) -> VehicleRun:
    """A copy of a vehicle's real telemetry with some columns replaced."""
    data = {k: np.array(vehicle.data[k], dtype=float) for k in vehicle.data}
    text = {k: tuple(vehicle.text[k]) for k in vehicle.text}
    for name, value in changes.items():
        (text if name == "mode" else data)[name] = value
    return VehicleRun(vehicle.sysid, vehicle.name, vehicle.role, data, text)


def heartbeats(path: Path) -> list[tuple[float, int, int]]:
    """(time [s] since the first record, base_mode, custom_mode) of every HEARTBEAT."""
    msgs = messages(path)
    t0 = msgs[0]._timestamp
    return [(round(m._timestamp - t0, 3), m.base_mode, m.custom_mode) for m in msgs if m.get_type() == "HEARTBEAT"]


def test_unanswered_rows_keep_the_last_mode(run, leader, tmp_path):
    t = leader.t
    silent = (t >= 10.0) & (t < 13.0)  # across the end of the climb (≈ 11.7 s)
    mode = tuple("" if s else m for s, m in zip(silent, leader.text["mode"]))
    u1 = np.where(silent, np.nan, leader.data["U1"])
    path = write_gcs_tlog(tmp_path / "silent.tlog", edited(leader, mode=mode, U1=u1), run.scenario)
    names = {t: decode_custom_mode(c) for t, _, c in heartbeats(path)}
    takeoff, mission = (MainMode.AUTO, AutoSubMode.TAKEOFF), (MainMode.AUTO, AutoSubMode.MISSION)
    assert [names[s] for s in (10.0, 11.0, 12.0, 13.0)] == [takeoff, takeoff, takeoff, mission]
    answered = write_gcs_tlog(tmp_path / "answered.tlog", leader, run.scenario)
    assert {t: decode_custom_mode(c) for t, _, c in heartbeats(answered)}[12.0] == mission


def test_disarmed_on_the_ground_with_the_rotors_stopped(run, leader, tmp_path):
    t = leader.t
    down = t >= 18.0  # as if it had landed and stopped its rotors there
    stopped = {f"{p}{j}": np.where(down, 0.0, leader.data[f"{p}{j}"]) for p in ("omega_", "omega_applied_")
               for j in range(1, 5)}  # fmt: skip
    vehicle = edited(leader, on_ground=np.where(down, 1.0, leader.data["on_ground"]), **stopped)
    path = write_gcs_tlog(tmp_path / "landed.tlog", vehicle, run.scenario)
    armed = {t: bool(b & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) for t, b, _ in heartbeats(path)}
    assert all(armed[s] for s in range(18)) and not any(armed[s] for s in range(18, 23))
    msgs = messages(path)
    t0 = msgs[0]._timestamp
    landed = {round(m._timestamp - t0): m.landed_state for m in msgs if m.get_type() == "EXTENDED_SYS_STATE"}
    assert landed[5] == mavlink.MAV_LANDED_STATE_TAKEOFF  # climbing in AUTO.TAKEOFF
    assert landed[15] == mavlink.MAV_LANDED_STATE_IN_AIR
    assert landed[20] == mavlink.MAV_LANDED_STATE_ON_GROUND
    status = {round(m._timestamp - t0): m.system_status for m in msgs if m.get_type() == "HEARTBEAT"}
    assert status[20] == mavlink.MAV_STATE_STANDBY
