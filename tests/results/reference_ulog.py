# The whole-array writer of quadcosim/results/ulog.py as it was before it wrote block by block: the
# reference tests/results/test_streaming.py checks the block-wise writer against, byte for byte.
# Definitions the block-wise writer kept unchanged are imported from it; what is here differs.
# Not part of the package.
"""The whole-array reference of :mod:`quadcosim.results.ulog` (its docstring describes the file)."""

from __future__ import annotations

import functools
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadcosim.controller.autopilot.control_log import ESTIMATE_COLUMNS
from quadcosim.core import geo
from quadcosim.core.schema.scenario import Scenario
from quadcosim.results.load import VehicleRun
# what the block-wise writer kept unchanged is taken from it; this file keeps what differs
from quadcosim.results.ulog import (
    _euler_quaternion,
    _rotate,
    _State,
    _version,
    ACTUATOR_OUTPUTS,
    BATTERY_STATUS,
    BATTERY_THRESHOLDS,
    FAST_INTERVAL_US,
    file_header,
    flag_bits,
    geodetic,
    HIL_STATE_ON,
    info,
    log,
    logged_string,
    MAV_TYPE_QUADROTOR,
    NAV_STATES,
    NAVIGATION_STATE_AUTO_MISSION,
    parameter,
    ROTORS_STOPPED,
    SENSOR_COMBINED,
    STATUS_INTERVAL_US,
    subscription,
    sync,
    SYNC_INTERVAL_US,
    TopicLayout,
    Values,
    VEHICLE_ANGULAR_VELOCITY,
    VEHICLE_ATTITUDE,
    VEHICLE_ATTITUDE_SETPOINT,
    VEHICLE_GLOBAL_POSITION,
    VEHICLE_GPS_POSITION,
    VEHICLE_LOCAL_POSITION,
    VEHICLE_LOCAL_POSITION_SETPOINT,
    VEHICLE_STATUS,
    VEHICLE_TYPE_ROTARY_WING,
)


# --------------------------------------------------------------------------------------------
# the ULog encoding


#: ``L`` message levels: PX4 writes the syslog level as an ASCII digit
LOG_WARNING, LOG_NOTICE, LOG_INFO = ord("4"), ord("5"), ord("6")


# --------------------------------------------------------------------------------------------
# topic layouts


#: ``vehicle_status`` constants (PX4 ``msg/VehicleStatus.msg``)
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2


# --------------------------------------------------------------------------------------------
# the flight, as arrays


def _ffill(a: np.ndarray) -> np.ndarray:
    """NaN entries replaced by the last finite value before them (leading NaNs stay)."""
    bad = np.isnan(a)
    if not bad.any():
        return a
    idx = np.where(bad, 0, np.arange(a.size))
    np.maximum.accumulate(idx, out=idx)
    return a[idx]


def _since(flags: np.ndarray, ts: np.ndarray, starts: np.ndarray | None = None) -> np.ndarray:
    """Per row, the timestamp of the last start of a stretch where ``flags`` holds (0 outside
    them); stretches start where ``flags`` turns true, or at ``starts``."""
    if starts is None:
        starts = flags & ~np.r_[False, flags[:-1]]
    idx = np.where(starts, np.arange(flags.size), 0)
    np.maximum.accumulate(idx, out=idx)
    return np.where(flags, ts[idx], 0).astype(np.uint64)


class _Flight:
    """One vehicle's telemetry prepared for the topics: strictly increasing µs timestamps,
    control columns held over the rows the controller did not answer."""

    def __init__(self, vehicle: VehicleRun, scenario: Scenario | None) -> None:
        data = vehicle.data
        t = np.asarray(data["t"], dtype=float)
        if t.size == 0 or not np.isfinite(t).all():
            raise ValueError(f"vehicle {vehicle.name}: the time column is empty or not finite")
        ts = np.maximum(np.round(t * 1e6).astype(np.int64), 1)
        keep = np.ones(ts.size, dtype=bool)
        keep[1:] = ts[1:] > np.maximum.accumulate(ts)[:-1]
        self.keep = None if keep.all() else keep
        if self.keep is not None:
            log.warning("vehicle %s: %d telemetry rows whose time does not advance are left out of the ULog",
                        vehicle.name, int((~keep).sum()))
        self.vehicle, self.scenario, self._data = vehicle, scenario, data
        self.ts = ts[keep].astype(np.uint64) if self.keep is not None else ts.astype(np.uint64)
        self.t = t[keep] if self.keep is not None else t
        self.n = self.ts.size
        self.dt_us = int(np.median(np.diff(self.ts))) if self.n > 1 else FAST_INTERVAL_US
        home = scenario.home.geo() if scenario is not None else geo.DEFAULT_HOME
        self.geo = geo.FlatEarth(home)
        self.truth = self._state("")
        self.flown = self._state("_est", fallback=self.truth) if self.has(*ESTIMATE_COLUMNS) else None
        self.params = self._nominal()

    # --- columns ---------------------------------------------------------------------------
    def has(self, *names: str) -> bool:
        return all(n in self._data for n in names)

    def col(self, name: str, hold: bool = False) -> np.ndarray:
        a = np.asarray(self._data[name], dtype=float)
        a = a[self.keep] if self.keep is not None else a
        return _ffill(a) if hold else a

    def cols(self, names, hold: bool = False) -> np.ndarray:
        return np.column_stack([self.col(n, hold) for n in names])

    def _state(self, suffix: str, fallback: _State | None = None) -> _State:
        def c(name: str) -> np.ndarray:
            return self.col(name + suffix, hold=fallback is not None)

        pos = np.column_stack([c("x"), c("y"), c("z")])
        vel = np.column_stack([c("vx"), c("vy"), c("vz")])
        euler = (c("phi"), c("theta"), c("psi")) if self.has(*(e + suffix for e in ("phi", "theta", "psi"))) else None
        if suffix == "" and self.has("qw", "qx", "qy", "qz"):
            q = self.cols(("qw", "qx", "qy", "qz"))
        elif euler is not None:
            q = _euler_quaternion(*euler)
        else:
            raise ValueError(f"vehicle {self.vehicle.name}: no attitude columns (qw..qz or phi, theta, psi)")
        if euler is not None:
            heading = euler[2].copy()
        else:  # ZYX yaw of the quaternion
            w, x, y, z = q.T
            heading = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        state = _State(pos, vel, q, heading)
        if fallback is not None:
            # before the estimator's first fix the autopilot flew on the ground truth
            for name in ("pos", "vel", "q", "heading"):
                mine, truth = getattr(state, name), getattr(fallback, name)
                np.copyto(mine, truth, where=np.isnan(mine))
        return state

    def _nominal(self):
        from quadcosim.controller.autopilot.cascades import nominal_params
        from quadcosim.controller.laws.params import NominalParams
        from quadcosim.core.vehicle import VehicleError

        definition = self.vehicle_definition()
        if definition is None:
            return NominalParams()
        try:
            return nominal_params(definition)
        except (VehicleError, OSError, ValueError) as exc:  # it only costs the thrust normalisation
            log.warning("vehicle %s: definition %r not readable (%s); nominal OS4 parameters used",
                        self.vehicle.name, definition, exc)
            return NominalParams()

    def vehicle_definition(self) -> str | None:
        """The scenario's vehicle definition of this vehicle (name or file), None without one."""
        if self.scenario is None:
            return None
        found = [v for v in self.scenario.vehicles if v.name == self.vehicle.name]
        return found[0].vehicle if found else None

    # --- derived quantities ----------------------------------------------------------------
    @functools.cached_property
    def accel_ned(self) -> np.ndarray:
        """(N, 3) acceleration NED [m/s²]: the specific force rotated to NED plus gravity, or the
        velocity's time derivative without specific-force columns."""
        if self.has("acc_x", "acc_y", "acc_z"):
            f = self.cols(("acc_x", "acc_y", "acc_z"))
            return _rotate(self.truth.q, f) + np.array([0.0, 0.0, self.params.g])
        if self.n < 2:
            return np.zeros((self.n, 3))
        return np.gradient(self.truth.vel, self.t, axis=0)

    def on_ground(self) -> np.ndarray:
        return self.col("on_ground") > 0.5 if self.has("on_ground") else np.zeros(self.n, dtype=bool)

    def _rotors(self, prefixes: tuple[str, ...]) -> np.ndarray | None:
        for prefix in prefixes:
            names = [f"{prefix}{j}" for j in range(1, 5)]
            if self.has(*names):
                return np.nan_to_num(self.cols(names, hold=True))
        return None

    @functools.cached_property
    def rotor_speeds(self) -> np.ndarray | None:
        """(N, 4) rotor speeds of the plant [rad/s], else the applied or commanded ones."""
        return self._rotors(("omega_", "omega_applied_", "omega_cmd_"))

    @functools.cached_property
    def rotor_commands(self) -> np.ndarray | None:
        """(N, 4) the controller's rotor-speed commands [rad/s] (held over rows it did not
        answer), else the gateway's applied ones, else the plant's rotor speeds."""
        return self._rotors(("omega_cmd_", "omega_applied_", "omega_"))

    @functools.cached_property
    def nav_states(self) -> tuple[np.ndarray, list[tuple[int, str]]]:
        """(N,) nav_state per row, and (row, mode) at each change of the mode text."""
        modes = self.vehicle.text.get("mode")
        if modes is None:
            return np.full(self.n, NAVIGATION_STATE_AUTO_MISSION, dtype=np.uint8), []
        arr = np.array(modes, dtype=object)
        if self.keep is not None:
            arr = arr[self.keep]
        # the mode changes rarely: work on its runs
        starts = np.r_[0, np.flatnonzero(arr[1:] != arr[:-1]) + 1]
        lengths = np.diff(np.r_[starts, self.n])
        run_modes, changes, current = [], [], None
        for row, mode in zip(starts.tolist(), arr[starts].tolist()):
            if mode not in ("", "nan") and mode != current:  # a row the controller did not answer keeps the mode
                current = mode
                changes.append((row, mode))
            run_modes.append(current)
        table = np.array([NAV_STATES.get(m, NAVIGATION_STATE_AUTO_MISSION) if m else NAVIGATION_STATE_AUTO_MISSION
                          for m in run_modes], dtype=np.uint8)  # fmt: skip
        return np.repeat(table, lengths), changes

    @functools.cached_property
    def rates(self) -> np.ndarray:
        """(N, 3) body rates p, q, r [rad/s]."""
        return self.cols(("p", "q", "r"))

    @functools.cached_property
    def status(self) -> dict[str, object]:
        """``vehicle_status`` fields on every row: armed unless on the ground with the
        autopilot's outputs at rest (the plant's rotors still spin up for a few steps after
        arming), nav_state from the planner mode."""
        ground = self.on_ground()
        omega = self.rotor_commands
        stopped = np.zeros(self.n, dtype=bool) if omega is None else (np.abs(omega).max(axis=1) < ROTORS_STOPPED)
        armed = ~(ground & stopped)
        nav = self.nav_states[0]
        return {
            "timestamp": self.ts, "armed_time": _since(armed, self.ts), "takeoff_time": _since(~ground, self.ts),
            "arming_state": np.where(armed, ARMING_STATE_ARMED, ARMING_STATE_DISARMED).astype(np.uint8),
            "nav_state": nav, "nav_state_user_intention": nav,
            "nav_state_timestamp": _since(np.ones(self.n, dtype=bool), self.ts, np.r_[True, nav[1:] != nav[:-1]]),
            "hil_state": HIL_STATE_ON, "vehicle_type": VEHICLE_TYPE_ROTARY_WING, "system_type": MAV_TYPE_QUADROTOR,
            "system_id": self.vehicle.sysid, "component_id": 1, "pre_flight_checks_pass": True,
        }  # fmt: skip


# --------------------------------------------------------------------------------------------
# topic contents: field → values at the selected rows (scalars broadcast; absent fields are 0)


def _sensor_combined(f: _Flight, rows: np.ndarray) -> Values:
    return {"timestamp": f.ts[rows], "gyro_rad": f.rates[rows], "gyro_integral_dt": f.dt_us,
            "accelerometer_m_s2": f.cols(("acc_x", "acc_y", "acc_z"))[rows], "accelerometer_integral_dt": f.dt_us,
            "accelerometer_timestamp_relative": 0}  # fmt: skip


def _attitude(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "q": state(f).q[rows]}

    return build


def _angular_velocity(f: _Flight, rows: np.ndarray) -> Values:
    rates = f.rates
    deriv = np.gradient(rates, f.t, axis=0) if f.n > 1 else np.zeros_like(rates)
    return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "xyz": rates[rows], "xyz_derivative": deriv[rows]}


def _local_position(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        s = state(f)
        pos, vel, acc = s.pos[rows], s.vel[rows], f.accel_ned[rows]
        return {
            "timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "ref_timestamp": f.ts[0],
            "xy_valid": True, "z_valid": True, "v_xy_valid": True, "v_z_valid": True,
            "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2],
            "z_deriv": vel[:, 2], "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
            "heading": s.heading[rows], "heading_good_for_control": True, "xy_global": True, "z_global": True,
            "ref_lat": f.geo.lat, "ref_lon": f.geo.lon, "ref_alt": f.geo.alt,
            # the ground is flat at home's altitude
            "dist_bottom": np.maximum(-pos[:, 2], 0.0), "dist_bottom_valid": True,
        }  # fmt: skip

    return build


def _global_position(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        pos = state(f).pos[rows]
        lat, lon, alt = geodetic(f.geo, pos[:, 0], pos[:, 1], pos[:, 2])
        return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "lat": lat, "lon": lon, "alt": alt,
                "lat_lon_valid": True, "alt_valid": True, "terrain_alt": f.geo.alt, "terrain_alt_valid": True}

    return build


def _gps_position(f: _Flight, rows: np.ndarray) -> Values:
    pos, vel = f.truth.pos[rows], f.truth.vel[rows]
    lat, lon, alt = geodetic(f.geo, pos[:, 0], pos[:, 1], pos[:, 2])
    utc = 0  # PX4: 0 while the UTC time is not known
    if f.scenario is not None:
        utc = f.ts[rows] + np.uint64(round(f.scenario.epoch_unix * 1e6))
    return {
        "timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "latitude_deg": lat, "longitude_deg": lon,
        "altitude_msl_m": alt, "fix_type": 3, "vel_m_s": np.hypot(vel[:, 0], vel[:, 1]), "vel_n_m_s": vel[:, 0],
        "vel_e_m_s": vel[:, 1], "vel_d_m_s": vel[:, 2], "cog_rad": np.arctan2(vel[:, 1], vel[:, 0]),
        "vel_ned_valid": True, "time_utc_usec": utc, "heading": np.nan,
    }  # fmt: skip


def _status_rows(f: _Flight) -> np.ndarray:
    """Rows where the arming or navigation state changes, plus one a second."""
    s = f.status
    change = np.r_[True, (s["nav_state"][1:] != s["nav_state"][:-1])
                   | (s["arming_state"][1:] != s["arming_state"][:-1])]  # fmt: skip
    return np.union1d(np.flatnonzero(change), _decimate(f.ts, np.arange(f.n), STATUS_INTERVAL_US))


def _vehicle_status(f: _Flight, rows: np.ndarray) -> Values:
    return {k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in f.status.items()}


def _actuator_outputs(f: _Flight, rows: np.ndarray) -> Values:
    out = np.zeros((rows.size, 16))
    out[:, :4] = f.rotor_commands[rows]
    return {"timestamp": f.ts[rows], "noutputs": 4, "output": out}


def _battery_status(f: _Flight, rows: np.ndarray) -> Values:
    from quadcosim.controller.groundstation.battery import Battery

    battery = Battery()
    p = battery.params
    omega = f.rotor_speeds
    # Σ Ω³ integrated over time, so each update drains at the interval's mean shaft power
    cube = np.sum(np.abs(omega) ** 3, axis=1)
    integral = np.r_[0.0, np.cumsum(0.5 * (cube[1:] + cube[:-1]) * np.diff(f.t))]
    t, acc = f.t[rows], integral[rows]
    mean = np.r_[cube[rows[0]], np.diff(acc) / np.maximum(np.diff(t), 1e-12)]
    n = rows.size
    volt, curr, used, left, t_left = (np.empty(n) for _ in range(5))
    for k in range(n):
        s = battery.update(float(t[k]), np.full(4, (mean[k] / 4.0) ** (1.0 / 3.0)))
        volt[k], curr[k], used[k], left[k], t_left[k] = s.voltage, s.current, s.consumed, s.remaining, s.time_remaining
    warning = np.zeros(n, dtype=np.uint8)
    for threshold, level in BATTERY_THRESHOLDS:
        warning[left < threshold] = level
    cells = np.zeros((n, 14))
    cells[:, : p.cells] = (volt / p.cells)[:, None]
    return {
        "timestamp": f.ts[rows], "connected": True, "voltage_v": volt, "voltage_filtered_v": volt,
        "current_a": curr, "current_filtered_a": curr, "current_average_a": curr, "discharged_mah": used * 1000.0,
        "remaining": left, "time_remaining_s": np.where(np.isfinite(t_left), t_left, np.nan),
        "temperature": np.nan, "cell_count": p.cells, "capacity": round(p.capacity * 1000.0), "id": 1,
        "voltage_cell_v": cells, "warning": warning,
    }  # fmt: skip


def _position_setpoint(f: _Flight, rows: np.ndarray) -> Values:
    ref = f.cols(("x_ref", "y_ref", "z_ref", "psi_ref"), hold=True)[rows]
    out: Values = {"timestamp": f.ts[rows], "x": ref[:, 0], "y": ref[:, 1], "z": ref[:, 2], "yaw": ref[:, 3]}
    for axis in ("vx", "vy", "vz"):
        # PX4: NaN where the axis is not controlled in velocity
        out[axis] = f.col(f"{axis}_ref", hold=True)[rows] if f.has(f"{axis}_ref") else np.nan
    return out


def _attitude_setpoint(f: _Flight, rows: np.ndarray) -> Values:
    ref = f.cols(("phi_ref", "theta_ref", "psi_ref"), hold=True)[rows]
    out: Values = {"timestamp": f.ts[rows], "roll_body": ref[:, 0], "pitch_body": ref[:, 1], "yaw_body": ref[:, 2],
                   "q_d": _euler_quaternion(ref[:, 0], ref[:, 1], ref[:, 2])}
    if f.has("U1"):
        # collective thrust normalised by the four rotors' maximum, b·Ω_max² each; body z is down
        thrust = np.zeros((rows.size, 3))
        thrust[:, 2] = -f.col("U1", hold=True)[rows] / (4.0 * f.params.b * f.params.omega_max**2)
        out["thrust_body"] = thrust
    return out


@dataclass(frozen=True)
class _Topic:
    """A logged topic: its layout, logging interval [µs], contents, the columns it needs, and
    (vehicle_status) its own rows instead of the interval's."""

    layout: TopicLayout
    interval_us: int
    build: Callable[[_Flight, np.ndarray], Values]
    needs: tuple[str, ...] = ()
    rows: Callable[[_Flight], np.ndarray] | None = None
    when: Callable[[_Flight], bool] = lambda f: True


def _flown(f: _Flight) -> _State:
    return f.flown if f.flown is not None else f.truth


def _truth(f: _Flight) -> _State:
    return f.truth


def _estimated(f: _Flight) -> bool:
    return f.flown is not None


def _has_rotors(f: _Flight) -> bool:
    return f.rotor_speeds is not None


TOPICS: tuple[_Topic, ...] = (
    _Topic(TopicLayout.of("sensor_combined", SENSOR_COMBINED), FAST_INTERVAL_US, _sensor_combined,
           ("p", "q", "r", "acc_x", "acc_y", "acc_z")),
    _Topic(TopicLayout.of("vehicle_attitude", VEHICLE_ATTITUDE), FAST_INTERVAL_US, _attitude(_flown)),
    _Topic(TopicLayout.of("vehicle_angular_velocity", VEHICLE_ANGULAR_VELOCITY), FAST_INTERVAL_US, _angular_velocity,
           ("p", "q", "r")),
    _Topic(TopicLayout.of("vehicle_local_position", VEHICLE_LOCAL_POSITION), 20_000, _local_position(_flown)),
    _Topic(TopicLayout.of("vehicle_local_position_setpoint", VEHICLE_LOCAL_POSITION_SETPOINT), 20_000,
           _position_setpoint, ("x_ref", "y_ref", "z_ref", "psi_ref")),
    _Topic(TopicLayout.of("vehicle_attitude_setpoint", VEHICLE_ATTITUDE_SETPOINT), 20_000, _attitude_setpoint,
           ("phi_ref", "theta_ref", "psi_ref")),
    _Topic(TopicLayout.of("actuator_outputs", ACTUATOR_OUTPUTS), 20_000, _actuator_outputs, when=_has_rotors),
    _Topic(TopicLayout.of("vehicle_attitude_groundtruth", VEHICLE_ATTITUDE), 20_000, _attitude(_truth),
           when=_estimated),
    _Topic(TopicLayout.of("vehicle_local_position_groundtruth", VEHICLE_LOCAL_POSITION), 20_000,
           _local_position(_truth), when=_estimated),
    _Topic(TopicLayout.of("vehicle_global_position", VEHICLE_GLOBAL_POSITION), 100_000, _global_position(_flown)),
    _Topic(TopicLayout.of("vehicle_global_position_groundtruth", VEHICLE_GLOBAL_POSITION), 100_000,
           _global_position(_truth), when=_estimated),
    _Topic(TopicLayout.of("vehicle_gps_position", VEHICLE_GPS_POSITION), 100_000, _gps_position),
    _Topic(TopicLayout.of("battery_status", BATTERY_STATUS), 1_000_000, _battery_status, when=_has_rotors),
    _Topic(TopicLayout.of("vehicle_status", VEHICLE_STATUS), STATUS_INTERVAL_US, _vehicle_status, rows=_status_rows),
)  # fmt: skip


# --------------------------------------------------------------------------------------------
# writing


def _decimate(ts: np.ndarray, rows: np.ndarray, interval_us: int) -> np.ndarray:
    """The rows of ``rows`` that open a new ``interval_us`` slot of their timestamps."""
    slot = ts[rows] // np.uint64(interval_us)
    return rows[np.r_[True, slot[1:] != slot[:-1]]]


def _records(topics: list[tuple[int, _Topic]], f: _Flight, rows: np.ndarray) -> np.ndarray:
    """One packed record per row holding a ``D`` message of each topic (same rows, one after another)."""
    dtype = np.dtype([(t.layout.name, t.layout.dtype()) for _, t in topics])
    out = np.zeros(rows.size, dtype=dtype)
    for msg_id, t in topics:
        sub = out[t.layout.name]
        sub["_msg_size"] = sub.dtype.itemsize - 3
        sub["_msg_type"] = ord("D")
        sub["_msg_id"] = msg_id
        for name, value in t.build(f, rows).items():
            sub[name] = value
    return out


def _parameters(f: _Flight) -> list[bytes]:
    from quadcosim.controller.groundstation.battery import BatteryParams

    bat = BatteryParams()
    params: list[tuple[str, int | float]] = [
        ("MAV_SYS_ID", f.vehicle.sysid), ("MAV_TYPE", MAV_TYPE_QUADROTOR), ("SYS_HITL", 1),
        ("SDLOG_UTC_OFFSET", 0), ("BAT1_N_CELLS", bat.cells), ("BAT1_CAPACITY", bat.capacity * 1000.0),
        ("BAT1_V_CHARGED", bat.v_full), ("BAT1_V_EMPTY", bat.v_empty),
    ]  # fmt: skip
    s = f.scenario
    if s is not None:
        # the co-simulation's own settings (not PX4 parameters): QCS_ prefix
        params += [("QCS_DT", float(s.dt)), ("QCS_DECIMATION", int(s.results.decimation))]
        if s.seed < 2**31:  # a ULog parameter is an int32; the INFO message "seed" holds any seed
            params.append(("QCS_SEED", int(s.seed)))
        if f.vehicle.role != "obstacle":
            params += [("MPC_XY_CRUISE", float(s.path.speed)), ("MPC_XY_VEL_MAX", float(s.path.velocity_limit))]
    return [parameter(name, value) for name, value in params]


def _infos(f: _Flight) -> list[bytes]:
    v, s = f.vehicle, f.scenario
    definition = f.vehicle_definition()
    run = s.name if s is not None else "unknown"
    items: list[tuple[str, str | int | float]] = [
        ("sys_name", "quadcosim"),
        ("ver_hw", Path(definition).stem if definition else "unknown"),
        ("ver_sw", _version()),
        ("sys_uuid", uuid.uuid5(uuid.NAMESPACE_URL, f"quadcosim:{run}:{v.sysid}:{v.name}").hex),
        ("time_ref_utc", 0),  # PX4: the UTC offset [s] of the local time; the clock is UTC
        ("vehicle_name", v.name), ("vehicle_role", v.role), ("scenario", run),
    ]  # fmt: skip
    if s is not None:
        items += [("sim_epoch_utc", s.epoch.isoformat()), ("seed", str(s.seed))]
    return [info(k, val) for k, val in items]


def _strings(f: _Flight) -> list[tuple[int, bytes]]:
    """(timestamp, ``L`` message) of the mode changes and the disturbances on this vehicle."""
    out = [(int(f.ts[r]), logged_string(int(f.ts[r]), f"mode: {mode}")) for r, mode in f.nav_states[1]]
    if f.scenario is not None:
        for d in f.scenario.disturbances:
            if d.vehicle != f.vehicle.name:
                continue
            ts = max(round(d.time * 1e6), 1)
            text = (f"disturbance: {d.kind}, force {list(d.force)} N (NED), torque {list(d.torque)} N*m (body), "
                    f"for {d.duration:g} s")
            out.append((ts, logged_string(ts, text, LOG_WARNING)))
    return out


def _fold(base: np.ndarray, recs: np.ndarray, k: int) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The base records with ``recs`` after every ``k``-th of them (from the first), as bytes
    (block copies); and the byte offset of the point before base record p, for the other inserts."""
    n, f_size, g_size = base.size, base.dtype.itemsize, recs.dtype.itemsize
    # opaque records: a copy is one memcpy per record, not one per field
    base = base.view(f"V{f_size}")[:, None].view(np.uint8)
    recs = recs.view(f"V{g_size}")[:, None].view(np.uint8)
    full, block = n // k, f_size * k + g_size
    out = np.empty(n * f_size + recs.size, dtype=np.uint8)
    blocks = out[: full * block].reshape(full, block)
    blocks[:, :f_size] = base[: full * k : k]
    blocks[:, f_size : f_size + g_size] = recs[:full]
    if k > 1:
        blocks[:, f_size + g_size :] = base[: full * k].reshape(full, k, f_size)[:, 1:].reshape(full, -1)
    if full * k < n:  # the last, short block
        rest = [base[full * k], recs[full:].ravel(), base[full * k + 1 :].ravel()]
        out[full * block :] = np.concatenate(rest)

    def offset(p: np.ndarray) -> np.ndarray:
        j, r = np.divmod(p.astype(np.int64), k)
        return j * block + (r > 0) * g_size + r * f_size

    return out, offset


def _stride(pos: np.ndarray, n: int) -> int | None:
    """k when insert positions ``pos`` are after every k-th of ``n`` base records (1, 1 + k, …), else None."""
    if pos.size == 0 or pos[0] != 1:
        return None
    k = int(pos[1] - pos[0]) if pos.size > 1 else max(n, 1)
    if k < 1 or pos.size != -(-n // k) or (pos.size > 1 and np.any(np.diff(pos) != k)):
        return None
    return k


Insert = tuple[np.ndarray, "np.ndarray | list[bytes]"]


def _data_section(base: np.ndarray, inserts: list[Insert]) -> list[bytes | memoryview]:
    """The data section: the ``base`` records (one per fast row) in order, each insert
    (positions: the number of base records before it; records: a packed record array or a list
    of messages) put in at its place.

    The biggest regular insert (one record after every k-th base record, as a decimated topic
    group of uniformly sampled telemetry gives) is folded in by block copies and comes first at
    its places; the others go in one by one, those of one place in list order."""
    n = base.size
    strides = {i: _stride(pos, n) for i, (pos, recs) in enumerate(inserts) if isinstance(recs, np.ndarray)}
    regular = [i for i, k in strides.items() if k is not None]
    if regular:
        i = max(regular, key=lambda i: inserts[i][0].size)
        k = strides[i]
        _, recs = inserts.pop(i)
        stream, offset = _fold(base, recs, k)
    else:
        stream, size = base.view(np.uint8), base.dtype.itemsize

        def offset(p: np.ndarray) -> np.ndarray:
            return p.astype(np.int64) * size

    where = [offset(pos) for pos, _ in inserts]
    rank = [np.full(pos.size, g) for g, (pos, _) in enumerate(inserts)]
    seq = [np.arange(pos.size) for pos, _ in inserts]
    cat = [np.concatenate(a) if a else np.zeros(0, dtype=np.int64) for a in (where, rank, seq)]
    order = np.lexsort((cat[2], cat[1], cat[0]))
    blobs = [(r.tobytes(), r.dtype.itemsize) if isinstance(r, np.ndarray) else (r, 0) for _, r in inserts]
    view = memoryview(stream)
    chunks: list[bytes | memoryview] = []
    done = 0
    for at, g, j in zip(cat[0][order].tolist(), cat[1][order].tolist(), cat[2][order].tolist()):
        if at > done:
            chunks.append(view[done:at])
            done = at
        blob, size = blobs[g]
        chunks.append(blob[j * size : (j + 1) * size] if size else blob[j])
    chunks.append(view[done:])
    return chunks


def ulog_chunks(vehicle: VehicleRun, scenario: Scenario | None) -> list[bytes | memoryview]:
    """The ULog of ``vehicle`` as a list of chunks, in file order (see :func:`write_ulog`)."""
    f = _Flight(vehicle, scenario)
    topics = [t for t in TOPICS if f.has(*t.needs) and t.when(f)]
    ids = list(enumerate(topics))
    fast = [(i, t) for i, t in ids if t.interval_us == FAST_INTERVAL_US and t.rows is None]
    base_rows = _decimate(f.ts, np.arange(f.n), FAST_INTERVAL_US)
    base = _records(fast, f, base_rows)
    base_ts = f.ts[base_rows]

    # everything else goes in after the base record of the row it belongs to; topics of one
    # interval are sampled on the same rows and go in together
    in_base = {i for i, _ in fast}
    groups: dict[object, list[tuple[int, _Topic]]] = {}
    for i, t in ids:
        if i not in in_base:
            groups.setdefault(t.rows if t.rows is not None else t.interval_us, []).append((i, t))
    inserts: list[Insert] = []
    for key, members in groups.items():
        rows = key(f) if callable(key) else _decimate(f.ts, base_rows, key)
        inserts.append((np.searchsorted(base_ts, f.ts[rows], side="right"), _records(members, f, rows)))
    strings = _strings(f)
    stamps = np.array([ts for ts, _ in strings], dtype=np.uint64)
    inserts.append((np.searchsorted(base_ts, stamps, side="right"), [m for _, m in strings]))
    syncs = np.arange(SYNC_INTERVAL_US, int(f.ts[-1]) + 1, SYNC_INTERVAL_US, dtype=np.uint64)
    inserts.append((np.searchsorted(base_ts, syncs, side="left"), [sync()] * syncs.size))

    head = [file_header(int(f.ts[0])), flag_bits(), *(t.layout.format() for t in topics), *_infos(f), *_parameters(f),
            *(subscription(i, t.layout.name) for i, t in ids)]  # fmt: skip
    return [b"".join(head), *_data_section(base, inserts)]


def write_ulog(path: str | Path, vehicle: VehicleRun, scenario: Scenario | None) -> Path:
    """Write the PX4 ULog of ``vehicle`` to ``path`` (its folder is created); returns the path.

    ``scenario`` gives the home of the NED frame (the default home without one), the vehicle
    definition, the UTC date of simulation time 0 and the parameters; see the module docstring
    for the topics, rates and clock.

    Raises
    ------
    ValueError
        The telemetry has no time, position, velocity or attitude columns, or its time is not finite.
    """
    path = Path(path)
    missing = [c for c in ("t", "x", "y", "z", "vx", "vy", "vz") if c not in vehicle.data]
    if missing:
        raise ValueError(f"vehicle {vehicle.name}: telemetry lacks {', '.join(missing)}, a ULog needs them")
    chunks = ulog_chunks(vehicle, scenario)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        fh.writelines(chunks)
    return path
