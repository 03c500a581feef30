"""Telemetry messages built from a vehicle snapshot, and the wall-clock schedule that sends them.

Every builder takes one :class:`Frame` (the snapshot plus what only the link knows) and
returns a pymavlink message with the fields in MAVLink units; SI stays on this side of the
builders. Timestamps carry simulation time, the vehicle's boot clock (as PX4 in lockstep).

The schedule runs on the wall clock so ground stations see their usual rates whatever the
simulation speed. Default rates follow PX4's ``normal`` (ground station) and ``onboard``
(offboard API) link modes in spirit: 1 Hz heartbeat, 10 Hz attitude and position to ground
stations, 20 Hz to the offboard API.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation import px4_modes
from quadcosim.controller.groundstation.geodesy import ned_to_geodetic
from quadcosim.controller.groundstation.vehicle_api import BatteryState, VehicleSnapshot

UINT16_MAX = 65535
INT16_MAX = 32767

#: Sensors the vehicle has, all present, enabled and healthy (what ground stations' pre-flight
#: checks look for: GPS and the pre-arm check bit among them).
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)

#: State of charge below which the battery is reported LOW, CRITICAL, EMERGENCY (PX4's default
#: BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR; a link's Frame carries the values in force).
BATTERY_LOW, BATTERY_CRITICAL, BATTERY_EMERGENCY = 0.15, 0.07, 0.05


@dataclass(frozen=True, slots=True)
class Frame:
    """Everything a telemetry builder may read.

    Attributes
    ----------
    snap : the vehicle
    battery : its battery
    mission_total : items in the stored mission
    failsafe : a failsafe is active (reported as MAV_STATE_CRITICAL)
    battery_levels : state of charge of the low, critical and emergency levels (BAT_LOW_THR,
        BAT_CRIT_THR, BAT_EMERGEN_THR)
    fence_enabled : a geofence is enforced (fence items or distance limits, GF_ACTION not 0)
    fence_breached : it is breached now
    """

    snap: VehicleSnapshot
    battery: BatteryState
    mission_total: int = 0
    failsafe: bool = False
    battery_levels: tuple[float, float, float] = (BATTERY_LOW, BATTERY_CRITICAL, BATTERY_EMERGENCY)
    fence_enabled: bool = False
    fence_breached: bool = False


def _ms(t: float) -> int:
    return int(round(t * 1e3)) & 0xFFFFFFFF


def _us(t: float) -> int:
    return int(round(t * 1e6))


def _cdeg_heading(psi: float) -> int:
    return int(round(math.degrees(psi) * 100.0)) % 36000


def _clamp(value: float, low: int, high: int) -> int:
    return int(min(max(round(value), low), high))


def _home_geodetic(snap: VehicleSnapshot) -> tuple[float, float, float]:
    return ned_to_geodetic(snap.home_ned, snap.home)


def heartbeat(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    if f.failsafe:
        status = mavlink.MAV_STATE_CRITICAL
    else:
        status = mavlink.MAV_STATE_ACTIVE if s.armed else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_QUADROTOR,
        mavlink.MAV_AUTOPILOT_PX4,
        px4_modes.base_mode_flags(s.main_mode, s.armed),
        px4_modes.encode_custom_mode(s.main_mode, s.sub_mode),
        status,
        3,
    )


def sys_status(f: Frame) -> mavlink.MAVLink_message:
    b = f.battery
    # The geofence bit is present and enabled while a fence is enforced; its health bit says
    # "not breached" (MAVProxy reports a breach whenever it is clear, present or not).
    sensors = SENSORS | (mavlink.MAV_SYS_STATUS_GEOFENCE if f.fence_enabled else 0)
    health = SENSORS | (0 if f.fence_breached else mavlink.MAV_SYS_STATUS_GEOFENCE)
    if b.remaining < f.battery_levels[1]:
        health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    return mavlink.MAVLink_sys_status_message(
        sensors, sensors, health, 0,
        _clamp(b.voltage * 1e3, 0, UINT16_MAX - 1),
        _clamp(b.current * 1e2, -1, INT16_MAX),
        _clamp(b.remaining * 100.0, 0, 100),
        0, 0, 0, 0, 0, 0,
    )


def attitude(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    return mavlink.MAVLink_attitude_message(_ms(s.t_sim), *(float(v) for v in s.euler), *(float(v) for v in s.rates))


def attitude_quaternion(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    return mavlink.MAVLink_attitude_quaternion_message(
        _ms(s.t_sim), *(float(v) for v in s.quaternion), *(float(v) for v in s.rates), [0.0, 0.0, 0.0, 0.0]
    )


def local_position_ned(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    return mavlink.MAVLink_local_position_ned_message(
        _ms(s.t_sim), *(float(v) for v in s.position), *(float(v) for v in s.velocity)
    )


def global_position_int(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    lat, lon, alt = ned_to_geodetic(s.position, s.home)
    relative = float(s.home_ned[2] - s.position[2])
    return mavlink.MAVLink_global_position_int_message(
        _ms(s.t_sim), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
        int(round(relative * 1e3)),
        *(_clamp(v * 100.0, -32768, 32767) for v in s.velocity),
        _cdeg_heading(s.euler[2]),
    )


def gps_raw_int(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    lat, lon, alt = ned_to_geodetic(s.position, s.home)
    ground_speed = math.hypot(s.velocity[0], s.velocity[1])
    cog = _cdeg_heading(math.atan2(s.velocity[1], s.velocity[0])) if ground_speed > 0.1 else UINT16_MAX
    return mavlink.MAVLink_gps_raw_int_message(
        _us(s.t_sim), mavlink.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)), int(round(lon * 1e7)),
        int(round(alt * 1e3)), 80, 110, _clamp(ground_speed * 100.0, 0, UINT16_MAX - 1), cog, 14,
        int(round(alt * 1e3)), 300, 500, 100, 0, 0,
    )


def home_position(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    lat, lon, alt = _home_geodetic(s)
    half = 0.5 * float(s.home_yaw)  # PX4 fills q with the heading at home
    return mavlink.MAVLink_home_position_message(
        int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1e3)),
        *(float(v) for v in s.home_ned), [math.cos(half), 0.0, 0.0, math.sin(half)], 0.0, 0.0, 0.0, _us(s.t_sim),
    )


def extended_sys_state(f: Frame) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, int(f.snap.landed_state))


def battery_status(f: Frame) -> mavlink.MAVLink_message:
    b = f.battery
    cell_mv = _clamp(b.voltage / b.cells * 1e3, 0, UINT16_MAX - 1)
    cells = [cell_mv] * min(b.cells, 10) + [UINT16_MAX] * (10 - min(b.cells, 10))
    low, critical, emergency = f.battery_levels
    if b.remaining < emergency:
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    elif b.remaining < critical:
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL
    elif b.remaining < low:
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_LOW
    else:
        charge_state = mavlink.MAV_BATTERY_CHARGE_STATE_OK
    time_remaining = 0 if not math.isfinite(b.time_remaining) else _clamp(b.time_remaining, 1, 2**31 - 1)
    return mavlink.MAVLink_battery_status_message(
        0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, INT16_MAX, cells,
        _clamp(b.current * 1e2, -1, INT16_MAX), _clamp(b.consumed * 1e3, 0, 2**31 - 1),
        _clamp(b.energy / 100.0, 0, 2**31 - 1), _clamp(b.remaining * 100.0, 0, 100),
        time_remaining, charge_state, [0, 0, 0, 0], 0, 0,
    )


def altitude(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    amsl = s.home[2] - float(s.position[2])
    relative = float(s.home_ned[2] - s.position[2])
    return mavlink.MAVLink_altitude_message(
        _us(s.t_sim), amsl, amsl, -float(s.position[2]), relative, float("nan"), float("nan")
    )


def vfr_hud(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    ground_speed = math.hypot(s.velocity[0], s.velocity[1])
    airspeed = ground_speed if s.airspeed is None else s.airspeed
    return mavlink.MAVLink_vfr_hud_message(
        float(airspeed), float(ground_speed), _cdeg_heading(s.euler[2]) // 100,
        _clamp(s.throttle * 100.0, 0, 100), s.home[2] - float(s.position[2]), -float(s.velocity[2]),
    )


def mission_current(f: Frame) -> mavlink.MAVLink_message:
    s = f.snap
    in_mission = s.main_mode == px4_modes.MainMode.AUTO and s.sub_mode == px4_modes.AutoSubMode.MISSION
    if f.mission_total == 0:
        state, total = mavlink.MISSION_STATE_NO_MISSION, UINT16_MAX
    elif s.mission_current >= f.mission_total:
        state, total = mavlink.MISSION_STATE_COMPLETE, f.mission_total
    elif in_mission:
        state, total = mavlink.MISSION_STATE_ACTIVE, f.mission_total
    elif s.mission_reached >= 0:
        state, total = mavlink.MISSION_STATE_PAUSED, f.mission_total
    else:
        state, total = mavlink.MISSION_STATE_NOT_STARTED, f.mission_total
    return mavlink.MAVLink_mission_current_message(
        min(s.mission_current, UINT16_MAX), total, state, 1 if in_mission else 0
    )


Builder = Callable[[Frame], mavlink.MAVLink_message]

#: Every stream, by message id.
BUILDERS: Mapping[int, Builder] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: altitude,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
}

#: Default intervals [s] to ground stations.
GCS_INTERVALS: Mapping[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.1,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 0.5,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
}

#: Default intervals [s] to the offboard API (MAVSDK): faster state for control programs.
OFFBOARD_INTERVALS: Mapping[int, float] = {
    **GCS_INTERVALS,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 0.05,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.05,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.05,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.05,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
}

#: The shortest interval a ground station may ask for [s] (200 Hz); shorter is clamped.
MIN_INTERVAL = 0.005


class Schedule:
    """When each stream of one link is next due, on the wall clock.

    Parameters
    ----------
    defaults : default interval per message id [s]
    now : wall-clock time of creation [s]; every stream is due at once
    """

    def __init__(self, defaults: Mapping[int, float], now: float) -> None:
        self._defaults = dict(defaults)
        self.intervals: dict[int, float] = dict(defaults)
        self._due: dict[int, float] = {msg_id: now for msg_id in defaults}
        self._next = now

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> float:
        """Apply a ``SET_MESSAGE_INTERVAL`` request; return the interval now in force [s] (−1 disabled).

        Parameters
        ----------
        interval_us : −1 disables the stream, 0 restores its default, > 0 is the interval [µs]

        Raises
        ------
        KeyError
            If ``msg_id`` is not a stream of this vehicle.
        ValueError
            If ``interval_us`` is not finite or below −1.
        """
        if msg_id not in BUILDERS:
            raise KeyError(msg_id)
        if not math.isfinite(interval_us) or interval_us < -1:
            raise ValueError(f"interval {interval_us!r} µs: use −1 (off), 0 (default) or > 0 µs")
        if interval_us == -1:
            self.intervals.pop(msg_id, None)
            self._due.pop(msg_id, None)
            return -1.0
        if interval_us == 0:
            if msg_id not in self._defaults:
                self.intervals.pop(msg_id, None)
                self._due.pop(msg_id, None)
                return -1.0
            interval = self._defaults[msg_id]
        else:
            interval = max(interval_us * 1e-6, MIN_INTERVAL)
        self.intervals[msg_id] = interval
        self._due[msg_id] = now
        self._next = min(self._next, now)
        return interval

    @property
    def next_due(self) -> float:
        """Wall-clock time the next stream is due [s]."""
        return self._next

    def interval(self, msg_id: int) -> float:
        """Interval of a stream [s], −1 when disabled."""
        return self.intervals.get(msg_id, -1.0)

    def due(self, now: float) -> list[int]:
        """Message ids due at ``now`` [s]; each is rescheduled one interval on."""
        if now < self._next:
            return []
        out = []
        for msg_id, t in self._due.items():
            if now >= t:
                out.append(msg_id)
                interval = self.intervals[msg_id]
                # Skip missed slots instead of bursting after a stall of the process.
                self._due[msg_id] = t + interval if now - t < interval else now + interval
        self._next = min(self._due.values(), default=math.inf)
        return out

