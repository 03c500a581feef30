"""PX4 ULog files of a run: read back with pyulog's reader and command-line tools.

One short real flight (the take-off scenario cut to 16 s: a climb in ``takeoff`` mode, then
``formation``) is flown once for the module; its telemetry is written to ULog and read back.
A few checks use arrays built from that telemetry (an estimator's columns, a plant-only
vehicle, rows whose time repeats) and a long synthetic flight.
"""

from __future__ import annotations

import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pyulog.core import ULog

from quadcosim.controller.groundstation.vehicle_api import euler_to_quaternion
from quadcosim.core import geo
from quadcosim.results import layout
from quadcosim.results.load import Run, VehicleRun, load_run
from quadcosim.results.ulog import write_ulog

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
DURATION = 16.0

# ---- the flight -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flown(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """The CLI's run of the take-off scenario cut to 16 s: (the process, its results folder)."""
    tmp = tmp_path_factory.mktemp("ulog_flight")
    text = (ROOT / "scenarios" / "takeoff.toml").read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^duration\s*=.*$", f"duration = {DURATION}", text)
    assert n == 1
    scenario = tmp / "takeoff_short.toml"
    scenario.write_text(text, encoding="utf-8")
    command = [str(BIN / "quadcosim"), "run", str(scenario), "--out", str(tmp / "runs"), "--no-figures", "--no-progress"]
    # not check=True: the results folder is kept for the other tests, the first test checks the exit status
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300, cwd=ROOT, check=False)
    folders = sorted((tmp / "runs").glob("takeoff_*"))
    assert folders, f"the run left no results folder:\n{proc.stdout}\n{proc.stderr}"
    return proc, folders[0]


@pytest.fixture(scope="module")
def run(flown) -> Run:
    return load_run(flown[1])


@pytest.fixture(scope="module")
def written(run, tmp_path_factory) -> dict[str, Path]:
    """Vehicle name → its ULog written by write_ulog."""
    out = tmp_path_factory.mktemp("ulog_written")
    return {v.name: write_ulog(out / f"{v.sysid}_{v.name}.ulg", v, run.scenario) for v in run.vehicles}


@pytest.fixture(scope="module")
def logs(written) -> dict[str, ULog]:
    return {name: ULog(str(path)) for name, path in written.items()}


def _rows(vehicle: VehicleRun, timestamps: np.ndarray) -> np.ndarray:
    """Telemetry rows of ULog timestamps [µs] (t = 0 is stamped 1 µs)."""
    ts = np.maximum(np.round(vehicle.t * 1e6).astype(np.int64), 1)
    rows = np.searchsorted(ts, timestamps.astype(np.int64))
    assert np.array_equal(ts[rows], timestamps.astype(np.int64)), "a ULog timestamp is no telemetry row's"
    return rows


def _spacing(timestamps: np.ndarray) -> set[int]:
    """The distinct steps between timestamps, counted from t = 0 (stamped 1 µs)."""
    ts = timestamps.astype(np.int64)
    assert ts[0] == 1
    return set(np.diff(np.r_[0, ts[1:]]).tolist())


def _f32(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).astype(np.float32)


def _tool(name: str, path: Path) -> str:
    proc = subprocess.run([str(BIN / name), str(path)], capture_output=True, text=True, timeout=60, check=True)
    return proc.stdout


# ---- the run's own files ------------------------------------------------------------------------


def test_the_run_writes_a_ulog_per_vehicle_identical_to_write_ulog(flown, run, written):
    proc, folder = flown
    assert proc.returncode == 0, proc.stderr[-2000:]
    for v in run.vehicles:
        path = layout.ulog_path(folder, v.sysid, v.name)
        assert path.read_bytes() == written[v.name].read_bytes(), f"{path} differs from a second write"


# ---- the file format ----------------------------------------------------------------------------

_SIZES = {"int8_t": 1, "uint8_t": 1, "int16_t": 2, "uint16_t": 2, "int32_t": 4, "uint32_t": 4, "int64_t": 8,
          "uint64_t": 8, "float": 4, "double": 8, "bool": 1, "char": 1}  # fmt: skip


def _walk(data: bytes):
    """(type, payload) of every message after the 16-byte header."""
    at = 16
    while at < len(data):
        size, kind = struct.unpack_from("<HB", data, at)
        yield chr(kind), data[at + 3 : at + 3 + size]
        at += 3 + size


def _parse_format(payload: bytes) -> tuple[str, list[tuple[str, int, str]]]:
    name, body = payload.decode().split(":", 1)
    fields = []
    for item in filter(None, body.split(";")):
        type_text, field = item.split(" ")
        m = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", type_text)
        fields.append((m[1], int(m[2] or 0), field))
    return name, fields


def _check_framing(data: bytes) -> None:
    """Header, flag bits first, definitions then data; formats sorted and padded as PX4's;
    every data message the size of its format without the trailing padding; each topic's
    timestamps increasing and the data section in time order."""
    assert data[:7] == b"ULog\x01\x12\x35" and data[7] == 1
    assert struct.unpack_from("<Q", data, 8)[0] == 1  # the first sample: t = 0, stamped 1 µs
    messages = list(_walk(data))
    assert messages[0][0] == "B" and len(messages[0][1]) == 40 and messages[0][1] == bytes(40)
    kinds = "".join(k for k, _ in messages)
    first_data = kinds.index("A")
    assert set(kinds[1:first_data]) == {"F", "I", "P"}, "definitions hold formats, information and parameters"
    assert set(kinds[first_data:]) <= {"A", "D", "L", "S"}

    sizes, names = {}, {}
    for kind, payload in messages:
        if kind == "F":
            name, fields = _parse_format(payload)
            assert fields[0] == ("uint64_t", 0, "timestamp")
            real = [f for f in fields if not f[2].startswith("_padding")]
            assert fields[: len(real)] == real, f"{name}: padding only at the end"
            element = [_SIZES[t] for t, _, _ in real]
            assert element == sorted(element, reverse=True), f"{name}: fields not in PX4's size order"
            total = sum(_SIZES[t] * max(n, 1) for t, n, _ in fields)
            assert total % 8 == 0, f"{name}: struct not padded to 8 bytes"
            sizes[name] = sum(_SIZES[t] * max(n, 1) for t, n, _ in real)
        elif kind == "A":
            multi_id, msg_id = struct.unpack_from("<BH", payload)
            names[msg_id] = payload[3:].decode()
            assert multi_id == 0

    last: dict[int, int] = {}
    previous = 0
    for kind, payload in messages[first_data:]:
        if kind == "D":
            msg_id, stamp = struct.unpack_from("<HQ", payload)
            assert len(payload) - 2 == sizes[names[msg_id]], f"{names[msg_id]}: data size is not the format's"
            assert stamp > last.get(msg_id, 0), f"{names[msg_id]}: timestamps do not increase"
            last[msg_id] = stamp
        elif kind == "L":
            stamp = struct.unpack_from("<Q", payload, 1)[0]
        else:
            continue
        assert stamp >= previous, "messages are not in time order"
        previous = stamp
    assert set(last) == set(names), "a subscribed topic has no data"


def test_the_file_is_framed_as_the_spec_says(written, run, tmp_path):
    _check_framing(written["follower1"].read_bytes())
    # status changes and messages between the regularly sampled rows
    v = run.vehicle("follower1")
    modes = list(v.text["mode"])
    modes[1234:2347] = ["commanded"] * (2347 - 1234)
    variant = VehicleRun(v.sysid, v.name, v.role, v.data, {"mode": tuple(modes)})
    path = write_ulog(tmp_path / "modes.ulg", variant, run.scenario)
    _check_framing(path.read_bytes())
    status = ULog(str(path)).get_dataset("vehicle_status")
    changes = [(int(t), int(s)) for t, s in status.list_value_changes("nav_state")]
    assert changes[1:3] == [(round(v.t[1234] * 1e6), 4), (round(v.t[2347] * 1e6), 17)]


def test_pyulog_reads_every_topic_without_corruption(logs, run):
    log = logs["leader"]
    assert not log.file_corruption
    topics = {d.name for d in log.data_list}
    assert topics == {
        "sensor_combined", "vehicle_attitude", "vehicle_angular_velocity", "vehicle_local_position",
        "vehicle_local_position_setpoint", "vehicle_attitude_setpoint", "actuator_outputs",
        "vehicle_global_position", "vehicle_gps_position", "battery_status", "vehicle_status",
    }  # fmt: skip
    assert log.start_timestamp == 1 and log.last_timestamp == round(DURATION * 1e6)


# ---- values round trip ------------------------------------------------------------------------------


def test_fast_topics_log_every_row_of_the_250_hz_telemetry(logs, run):
    v = run.vehicle("follower2")
    d = v.data
    att = logs["follower2"].get_dataset("vehicle_attitude").data
    assert att["timestamp"].size == v.t.size
    rows = _rows(v, att["timestamp"])
    q = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    assert np.array_equal(q, _f32(np.column_stack([d["qw"], d["qx"], d["qy"], d["qz"]])[rows]))
    rates = logs["follower2"].get_dataset("vehicle_angular_velocity").data
    assert np.array_equal(rates["xyz[2]"], _f32(d["r"][_rows(v, rates["timestamp"])]))
    imu = logs["follower2"].get_dataset("sensor_combined").data
    rows = _rows(v, imu["timestamp"])
    assert np.array_equal(imu["accelerometer_m_s2[2]"], _f32(d["acc_z"][rows]))
    assert np.array_equal(imu["gyro_rad[0]"], _f32(d["p"][rows]))
    assert np.all(imu["gyro_integral_dt"] == 4000) and np.all(imu["accelerometer_timestamp_relative"] == 0)


def test_local_position_round_trips_at_50_hz(logs, run):
    v = run.vehicle("follower1")
    lpos = logs["follower1"].get_dataset("vehicle_local_position").data
    assert _spacing(lpos["timestamp"]) == {20_000}
    rows = _rows(v, lpos["timestamp"])
    for field in ("x", "y", "z", "vx", "vy", "vz"):
        assert np.array_equal(lpos[field], _f32(v.data[field][rows])), field
    assert np.array_equal(lpos["heading"], _f32(v.data["psi"][rows]))
    home = run.scenario.home
    assert np.all(lpos["ref_lat"] == home.lat) and np.all(lpos["ref_lon"] == home.lon)
    assert np.all(lpos["xy_valid"] == 1) and np.all(lpos["z_valid"] == 1)
    # acceleration NED: hovering at the end of the run it is small, on the ground at the start zero
    assert abs(float(lpos["az"][0])) < 1e-3
    assert np.all(np.abs(lpos["az"][-50:]) < 1.0)


def test_global_position_is_the_flat_earth_of_the_scenario_home(logs, run):
    v = run.vehicle("leader")
    gpos = logs["leader"].get_dataset("vehicle_global_position").data
    assert _spacing(gpos["timestamp"]) == {100_000}
    earth = geo.FlatEarth(run.scenario.home.geo())
    for k, row in enumerate(_rows(v, gpos["timestamp"])):
        lat, lon, alt = earth.to_geodetic(v.data["x"][row], v.data["y"][row], v.data["z"][row])
        assert (gpos["lat"][k], gpos["lon"][k]) == (lat, lon)
        assert gpos["alt"][k] == np.float32(alt)
    gps = logs["leader"].get_dataset("vehicle_gps_position").data
    assert np.array_equal(gps["latitude_deg"], gpos["lat"])
    epoch_us = round(run.scenario.epoch_unix * 1e6)
    assert np.array_equal(gps["time_utc_usec"].astype(np.int64), gps["timestamp"].astype(np.int64) + epoch_us)


def test_setpoints_are_the_references(logs, run):
    v = run.vehicle("follower1")
    d = v.data
    sp = logs["follower1"].get_dataset("vehicle_local_position_setpoint").data
    rows = _rows(v, sp["timestamp"])
    for field, column in (("x", "x_ref"), ("y", "y_ref"), ("z", "z_ref"), ("yaw", "psi_ref")):
        assert np.array_equal(sp[field], _f32(d[column][rows])), field
    assert np.all(np.isnan(sp["vx"])), "no velocity references: PX4's NaN"
    att = logs["follower1"].get_dataset("vehicle_attitude_setpoint").data
    rows = _rows(v, att["timestamp"])
    q_d = np.column_stack([att[f"q_d[{i}]"] for i in range(4)])
    expected = euler_to_quaternion(np.vstack([d["phi_ref"][rows], d["theta_ref"][rows], d["psi_ref"][rows]])).T
    assert np.allclose(q_d, expected, atol=1e-7, rtol=0)
    # hover thrust of the OS4 (b = 3.13e-5 N·s², omega_max = 600 rad/s): m·g / (4·b·600²) ≈ 0.115
    assert np.allclose(att["thrust_body[2]"], -_f32(d["U1"][rows]) / (4 * 3.13e-5 * 600.0**2), rtol=1e-6)
    assert -0.2 < float(att["thrust_body[2]"][-1]) < -0.05
    out = logs["follower1"].get_dataset("actuator_outputs").data
    rows = _rows(v, out["timestamp"])
    assert np.all(out["noutputs"] == 4)
    assert np.array_equal(out["output[3]"], _f32(d["omega_cmd_4"][rows]))
    assert np.all(out["output[4]"] == 0)


def test_nav_state_and_messages_follow_the_mode_changes(logs, run, written):
    v = run.vehicle("follower2")
    modes = v.text["mode"]
    change = next(i for i in range(1, len(modes)) if modes[i] != modes[i - 1])
    assert (modes[0], modes[change]) == ("takeoff", "formation")
    t_change = round(v.t[change] * 1e6)
    status = logs["follower2"].get_dataset("vehicle_status")
    # AUTO_TAKEOFF during the climb, then AUTO_MISSION
    assert [(int(t), int(s)) for t, s in status.list_value_changes("nav_state")] == [(1, 17), (t_change, 3)]
    assert np.all(status.data["arming_state"] == 2)
    assert np.all(status.data["nav_state_timestamp"][status.data["timestamp"] >= t_change] == t_change)
    lifted = np.flatnonzero(v.data["on_ground"] < 0.5)[0]
    takeoff = status.data["takeoff_time"][status.data["timestamp"] > round(v.t[lifted] * 1e6)]
    assert np.all(takeoff == round(v.t[lifted] * 1e6))
    assert np.all(status.data["system_id"] == v.sysid)
    logged = [(m.timestamp, m.message, m.log_level_str()) for m in logs["follower2"].logged_messages]
    assert logged == [(1, "mode: takeoff", "INFO"), (t_change, "mode: formation", "INFO")]
    text = _tool("ulog_messages", written["follower2"])
    assert "INFO: mode: takeoff" in text and "INFO: mode: formation" in text


def test_information_and_parameters_through_the_pyulog_tools(written, run):
    path = written["follower1"]
    info = _tool("ulog_info", path)
    for line in ("sys_name: quadcosim", "ver_hw: os4", "vehicle_name: follower1", "time_ref_utc: 0"):
        assert line in info, line
    assert re.search(r"vehicle_local_position \(0, 100\)\s+801\b", info), info
    params = dict(line.split(",", 1) for line in _tool("ulog_params", path).splitlines() if "," in line)
    assert params["MAV_TYPE"] == "2" and params["MAV_SYS_ID"] == "2" and params["SYS_HITL"] == "1"
    assert float(params["QCS_DT"]) == pytest.approx(run.scenario.dt, rel=1e-7)
    assert float(params["MPC_XY_CRUISE"]) == pytest.approx(run.scenario.path.speed, rel=1e-7)


def test_battery_drains_consistently(logs):
    bat = logs["leader"].get_dataset("battery_status").data
    assert _spacing(bat["timestamp"]) == {1_000_000}
    assert np.all(np.diff(bat["remaining"]) < 0) and bat["remaining"][0] == 1.0
    assert np.all((bat["voltage_v"] > 3 * 3.5) & (bat["voltage_v"] < 3 * 4.2))
    assert np.all(bat["cell_count"] == 3) and np.all(bat["warning"] == 0)
    # the charge drawn is the current integrated, and the remaining charge what is left of 2.2 A·h
    drawn = np.cumsum(bat["current_a"][1:].astype(float)) / 3.6  # mA·h over 1 s steps
    assert np.allclose(bat["discharged_mah"][1:], drawn, rtol=1e-4)
    assert np.allclose(bat["remaining"], 1.0 - bat["discharged_mah"] / 2200.0, atol=1e-6)


# ---- telemetry the flight did not have -------------------------------------------------------------


def _variant(vehicle: VehicleRun, data: dict, text: dict | None = None) -> VehicleRun:
    return VehicleRun(vehicle.sysid, vehicle.name, vehicle.role, data, vehicle.text if text is None else text)


def test_an_estimating_vehicle_logs_its_estimate_and_the_ground_truth(run, tmp_path):
    v = run.vehicle("leader")
    d = dict(v.data)
    offsets = {"x": 0.5, "y": -0.25, "z": 0.125, "vx": 0.1, "vy": 0.2, "vz": -0.1, "phi": 0.01, "theta": -0.02,
               "psi": 0.05}  # fmt: skip
    for name, off in offsets.items():
        d[f"{name}_est"] = d[name] + off
    log = ULog(str(write_ulog(tmp_path / "est.ulg", _variant(v, d), run.scenario)))
    lpos = log.get_dataset("vehicle_local_position").data
    truth = log.get_dataset("vehicle_local_position_groundtruth").data
    rows = _rows(v, lpos["timestamp"])
    assert np.array_equal(lpos["x"], _f32(d["x_est"][rows])) and np.array_equal(truth["x"], _f32(d["x"][rows]))
    assert np.array_equal(lpos["heading"], _f32(d["psi_est"][rows]))
    att = log.get_dataset("vehicle_attitude").data
    expected = euler_to_quaternion(np.vstack([d["phi_est"], d["theta_est"], d["psi_est"]])).T
    assert np.allclose(att["q[3]"], expected[_rows(v, att["timestamp"]), 3], atol=1e-7, rtol=0)
    gt = log.get_dataset("vehicle_attitude_groundtruth").data
    assert np.array_equal(gt["q[0]"], _f32(d["qw"][_rows(v, gt["timestamp"])]))
    assert "vehicle_global_position_groundtruth" in {x.name for x in log.data_list}


def test_a_vehicle_with_plant_columns_only(run, tmp_path):
    v = run.vehicle("follower1")
    plant = ("t", "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "qw", "qx", "qy", "qz",
             "acc_x", "acc_y", "acc_z", "omega_1", "omega_2", "omega_3", "omega_4", "on_ground")  # fmt: skip
    bare = VehicleRun(v.sysid, v.name, "obstacle", {c: v.data[c] for c in plant}, {})
    log = ULog(str(write_ulog(tmp_path / "bare.ulg", bare, None)))
    assert not log.file_corruption
    topics = {x.name for x in log.data_list}
    assert not topics & {"vehicle_local_position_setpoint", "vehicle_attitude_setpoint"}
    assert {"vehicle_local_position", "actuator_outputs", "battery_status"} <= topics
    status = log.get_dataset("vehicle_status").data
    assert np.all(status["nav_state"] == 3) and not log.logged_messages
    # without a scenario: the default home, no UTC time, an unknown vehicle definition
    assert log.get_dataset("vehicle_local_position").data["ref_lat"][0] == geo.DEFAULT_LAT
    assert np.all(log.get_dataset("vehicle_gps_position").data["time_utc_usec"] == 0)
    assert log.msg_info_dict["ver_hw"] == "unknown"


def test_rows_whose_time_does_not_advance_are_left_out(run, tmp_path, caplog):
    v = run.vehicle("follower2")
    idx = np.r_[np.arange(100), 50, 99, np.arange(100, 200)]  # a repeated row and a step back
    d = {k: np.asarray(a)[idx] for k, a in v.data.items()}
    modes = tuple(v.text["mode"][i] for i in idx)
    log = ULog(str(write_ulog(tmp_path / "repeat.ulg", _variant(v, d, {"mode": modes}), run.scenario)))
    stamps = log.get_dataset("sensor_combined").data["timestamp"].astype(np.int64)
    assert stamps.size == 200 and _spacing(stamps) == {4000}
    assert "2 telemetry rows" in caplog.text


def test_controls_the_controller_did_not_answer_are_held(run, tmp_path):
    v = run.vehicle("follower1")
    d = dict(v.data)
    d["x_ref"] = d["x_ref"].copy()
    d["x_ref"][500:600] = np.nan
    modes = list(v.text["mode"])
    modes[3000:3010] = [""] * 10
    log = ULog(str(write_ulog(tmp_path / "held.ulg", _variant(v, d, {"mode": tuple(modes)}), run.scenario)))
    sp = log.get_dataset("vehicle_local_position_setpoint").data
    rows = _rows(v, sp["timestamp"])
    held = (rows >= 500) & (rows < 600)
    assert np.all(sp["x"][held] == np.float32(d["x_ref"][499]))
    assert [m.message for m in log.logged_messages] == ["mode: takeoff", "mode: formation"]


def test_a_truncated_file_reads_up_to_the_cut(written, logs, tmp_path):
    data = written["leader"].read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2 + 5])  # in the middle of a message
    log = ULog(str(cut))
    full = logs["leader"].get_dataset("vehicle_attitude").data
    part = log.get_dataset("vehicle_attitude").data
    assert 0 < part["timestamp"].size < full["timestamp"].size
    assert np.array_equal(part["q[1]"], full["q[1]"][: part["q[1]"].size])
    assert 0.3 * DURATION * 1e6 < log.last_timestamp < 0.7 * DURATION * 1e6


def test_a_long_flight_keeps_every_row_and_decimates_the_slow_topics(run, tmp_path):
    """Three vehicles of 100,000 rows (400 s at 250 Hz); how fast they are written is
    bench/results.py's to measure."""
    n = 100_000
    vehicles = []
    for v in run.vehicles:
        idx = np.arange(n) % v.t.size
        data = {k: np.asarray(a)[idx] for k, a in v.data.items()}
        data["t"] = np.arange(n) * 0.004
        modes = ["formation"] * n
        modes[40_000:50_000] = ["line"] * 10_000
        vehicles.append(VehicleRun(v.sysid, v.name, v.role, data, {"mode": tuple(modes)}))
    paths = [write_ulog(tmp_path / f"{v.sysid}.ulg", v, run.scenario) for v in vehicles]
    log = ULog(str(paths[0]), message_name_filter_list=["vehicle_attitude", "vehicle_local_position"])
    assert log.get_dataset("vehicle_attitude").data["timestamp"].size == n
    assert log.get_dataset("vehicle_local_position").data["timestamp"].size == n // 5


@pytest.mark.parametrize("dt, rows", [(0.001, 3000), (0.006, 500), (0.01, 300), (0.004, 1), (0.004, 2)])
def test_other_telemetry_rates_and_lengths(run, tmp_path, dt, rows):
    """1 kHz telemetry is decimated to 250 Hz; 6 ms rows do not fall on 20 ms slots (no regular
    pattern); 100 Hz rows are all logged; one and two rows still make a file."""
    v = run.vehicle("follower1")
    idx = np.arange(rows) % v.t.size
    data = {k: np.asarray(a)[idx] for k, a in v.data.items()}
    data["t"] = np.arange(rows) * dt
    variant = VehicleRun(v.sysid, v.name, v.role, data, {"mode": tuple(v.text["mode"][i] for i in idx)})
    path = write_ulog(tmp_path / "rate.ulg", variant, run.scenario)
    _check_framing(path.read_bytes())
    log = ULog(str(path))
    assert not log.file_corruption
    stamps = np.round(data["t"] * 1e6).astype(np.int64)
    for topic, interval in (("vehicle_attitude", 4000), ("vehicle_local_position", 20_000),
                            ("vehicle_global_position", 100_000), ("battery_status", 1_000_000)):  # fmt: skip
        # the first row of each interval (the first of a slow slot is the first of its 4 ms slot)
        slots = stamps // interval
        first = np.flatnonzero(np.r_[True, slots[1:] != slots[:-1]])
        got = log.get_dataset(topic).data["timestamp"].astype(np.int64)
        assert np.array_equal(got, np.maximum(stamps[first], 1)), topic


def test_a_seed_beyond_int32_goes_to_the_info_messages_only(run, tmp_path):
    from quadcosim.core.schema.scenario import replace_in

    big = replace_in(run.scenario, seed=2**40 + 3)
    path = write_ulog(tmp_path / "big.ulg", run.vehicle("leader"), big)
    log = ULog(str(path))
    assert log.msg_info_dict["seed"] == str(2**40 + 3) and "QCS_SEED" not in log.initial_parameters
    small = ULog(str(write_ulog(tmp_path / "small.ulg", run.vehicle("leader"), run.scenario)))
    assert small.initial_parameters["QCS_SEED"] == run.scenario.seed
