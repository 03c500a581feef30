# The whole-array writer of quadcosim/results/gcs_tlog.py as it was before it wrote block by block: the
# reference tests/results/test_streaming.py checks the block-wise writer against, byte for byte.
# Definitions the block-wise writer kept unchanged are imported from it; what is here differs.
# Not part of the package.
"""The whole-array reference of :mod:`quadcosim.results.gcs_tlog` (its docstring describes the file)."""

from __future__ import annotations

import math
from bisect import bisect_left
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation import telemetry_streams as streams
from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN
from quadcosim.controller.groundstation.vehicle_api import LandedState, euler_to_quaternion
from quadcosim.core.schema.scenario import Scenario
from quadcosim.results.load import VehicleRun
# what the block-wise writer kept unchanged is taken from it; this file keeps what differs
from quadcosim.results.gcs_tlog import (
    _CheckedSnapshot,
    _epoch_usec,
    _omega_max,
    _scenario_vehicle,
    _TIME_EPS,
    DEFAULT_MODE,
    gcs_intervals,
    log,
    PX4_MODE_OF,
    ROTOR_STOPPED,
)


def _column(vehicle: VehicleRun, name: str, default: float | None = None) -> np.ndarray:
    if name in vehicle.data:
        return np.asarray(vehicle.data[name], dtype=float)
    if default is None:
        raise KeyError(f"vehicle {vehicle.name!r} (sysid {vehicle.sysid}) has no telemetry column {name!r}")
    return np.full(len(vehicle.t), default)


def _bursts(t: list[float], intervals: Mapping[int, float]) -> tuple[list[int], list[list[int]]]:
    """Rows where streams fall due and the message ids due at each, in sending order.

    Runs the link's own :class:`~quadcosim.controller.groundstation.telemetry_streams.Schedule`
    on simulation time, stepping from one due time straight to the next.
    """
    schedule = streams.Schedule(intervals, t[0])
    rows: list[int] = []
    due_ids: list[list[int]] = []
    k, n = 0, len(t)
    while True:
        due = schedule.next_due
        k = bisect_left(t, due - _TIME_EPS, k)
        if k >= n:
            return rows, due_ids
        ids = schedule.due(max(t[k], due))
        if ids:
            rows.append(k)
            due_ids.append(ids)


def _modes(vehicle: VehicleRun, rows: list[int]) -> list[tuple[int, int]]:
    """PX4 mode at each of ``rows``: the planner's mode of the last row the controller answered."""
    names = vehicle.text.get("mode")
    if names is None:
        return [DEFAULT_MODE] * len(rows)
    u1 = _column(vehicle, "U1", 0.0)
    unknown: set[str] = set()

    def mode_at(i: int) -> tuple[int, int] | None:
        name = names[i]
        if not name or not math.isfinite(u1[i]):
            return None  # the controller did not answer this row
        mode = PX4_MODE_OF.get(name)
        if mode is None:
            unknown.add(name)
            return DEFAULT_MODE
        return mode

    out: list[tuple[int, int] | None] = []
    last: tuple[int, int] | None = None
    done = -1  # rows up to here have been looked at
    for k in rows:
        found = None
        for i in range(k, done, -1):  # the last answered row since the previous message
            found = mode_at(i)
            if found is not None:
                break
        done = k
        if found is not None:
            last = found
        out.append(last)  # None until the controller's first answer
    if unknown:
        log.warning("vehicle %s: planner modes %s have no PX4 mode; reported as AUTO.MISSION", vehicle.name,
                    sorted(unknown))
    first = next((m for m in out if m is not None), DEFAULT_MODE)
    return [first if m is None else m for m in out]  # before the first answer: the mode the run starts in


def _home_ned(vehicle: VehicleRun, spec) -> np.ndarray:
    """The vehicle's home (launch point) in NED [m]: below its scenario position, as the live link has it."""
    if spec is not None and hasattr(spec, "position"):
        return np.array([spec.position[0], spec.position[1], 0.0])
    if spec is not None and hasattr(spec, "waypoints"):
        return np.array([spec.waypoints[0][0], spec.waypoints[0][1], 0.0])
    return np.array([float(vehicle.data["x"][0]), float(vehicle.data["y"][0]), 0.0])


def _armed(vehicle: VehicleRun, r: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(armed, on the ground) at rows ``r``: disarmed only on the ground with every rotor stopped
    and no rotor commanded (``omega`` the rotor speeds at those rows [rad/s])."""
    applied = np.column_stack([_column(vehicle, f"omega_applied_{j}", 0.0)[r] for j in range(1, 5)])
    on_ground = np.nan_to_num(_column(vehicle, "on_ground", 0.0)[r]) > 0.5
    stopped = (np.abs(omega).max(axis=1) < ROTOR_STOPPED) & (np.nan_to_num(np.abs(applied)).max(axis=1) < ROTOR_STOPPED)
    return ~(on_ground & stopped), on_ground


def _landed_states(armed: np.ndarray, on_ground: np.ndarray, modes: list[tuple[int, int]]) -> list[int]:
    """``MAV_LANDED_STATE`` at each message instant: on the ground when there or disarmed, taking
    off during AUTO.TAKEOFF, else in the air."""
    takeoff = PX4_MODE_OF["takeoff"]
    return [int(LandedState.ON_GROUND) if not a or g
            else int(LandedState.TAKEOFF) if m == takeoff else int(LandedState.IN_AIR)
            for a, g, m in zip(armed.tolist(), on_ground.tolist(), modes)]  # fmt: skip


def write_gcs_tlog(path: str | Path, vehicle: VehicleRun, scenario: Scenario | None) -> Path:
    """Write the tlog a ground station connected to ``vehicle`` would have recorded; return its path.

    Parameters
    ----------
    path : the tlog to write (its folder is created; an existing file is replaced)
    vehicle : the vehicle's telemetry (needs t, x y z, vx vy vz, phi theta psi, p q r,
        omega_1..4; uses when present qw..qz, on_ground, omega_applied_1..4, U1 and mode)
    scenario : the run's scenario, for the epoch, the geodetic home, the vehicle's launch point
        and its definition; None: 2024-01-01T00:00:00Z, the default home, the first position, os4

    Raises
    ------
    KeyError
        A required telemetry column is missing.
    ValueError
        The vehicle has no rows, or its sysid is not 1..255.
    """
    path = Path(path)
    sysid = int(vehicle.sysid)
    if not 1 <= sysid <= 255:
        raise ValueError(f"vehicle {vehicle.name!r}: sysid must be in 1..255, got {vehicle.sysid}")
    t_all = np.asarray(vehicle.t, dtype=float)
    if len(t_all) == 0:
        raise ValueError(f"vehicle {vehicle.name!r} has no telemetry rows: no tlog to write")
    rows, due_ids = _bursts(t_all.tolist(), gcs_intervals())
    r = np.asarray(rows, dtype=np.intp)

    def at(*names: str) -> np.ndarray:
        return np.column_stack([_column(vehicle, n)[r] for n in names])

    t = t_all[r]
    pos, vel = at("x", "y", "z"), at("vx", "vy", "vz")
    euler, rates = at("phi", "theta", "psi"), at("p", "q", "r")
    if all(q in vehicle.data for q in ("qw", "qx", "qy", "qz")):
        quat = at("qw", "qx", "qy", "qz")
    else:
        quat = np.array([euler_to_quaternion(e) for e in euler]).reshape(-1, 4)
    omega_all = np.column_stack([np.nan_to_num(_column(vehicle, f"omega_{j}")) for j in range(1, 5)])
    omega = omega_all[r]
    armed, on_ground = _armed(vehicle, r, omega)
    modes = _modes(vehicle, rows)
    landed = _landed_states(armed, on_ground, modes)

    # the work Σ Ω³ dt up to each row as the per-step model sums it (the power of row k held over
    # (t[k-1], t[k]]); each battery update is fed the mean since the previous update
    cubes = np.sum(np.abs(omega_all) ** 3, axis=1)
    work = np.concatenate(([0.0], np.cumsum(cubes[1:] * np.diff(t_all))))[r].tolist()

    spec = _scenario_vehicle(vehicle, scenario)
    home = (scenario.home.lat, scenario.home.lon, scenario.home.alt) if scenario is not None else DEFAULT_ORIGIN
    home_ned = _home_ned(vehicle, spec)
    if not np.all(np.isfinite(home_ned)):
        home_ned = np.zeros(3)
    throttle = np.minimum(np.sum(omega**2, axis=1) / (4.0 * _omega_max(spec) ** 2), 1.0).tolist()
    stamp_us = _epoch_usec(scenario) + np.rint(np.nan_to_num(t) * 1e6).astype(np.int64)
    stamps = [v.to_bytes(8, "big") for v in stamp_us.tolist()]
    # VehicleSnapshot's checks on every message instant at once (see _CheckedSnapshot)
    good = np.isfinite(t) & (t >= 0)
    for a in (pos, vel, euler, quat, rates):
        good &= np.isfinite(a).all(axis=1)
    good_list, armed_list, times = good.tolist(), armed.tolist(), t.tolist()

    battery = Battery()
    battery_reads = {mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS}
    last = -1  # message instant of the battery's last update
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
    builders = streams.BUILDERS
    out: list[bytes] = []
    for b, ids in enumerate(due_ids):
        tb = times[b]
        if not battery_reads.isdisjoint(ids):  # only these read the battery: update it there
            if last < 0 or tb <= times[last]:
                equivalent = omega[b]
            else:
                mean_cubes = max((work[b] - work[last]) / (tb - times[last]), 0.0)
                equivalent = np.full(4, (mean_cubes / 4.0) ** (1.0 / 3.0))
            battery.update(tb, equivalent)
            last = b
        if not good_list[b]:
            continue
        main, sub = modes[b]
        snap = _CheckedSnapshot(
            sysid=sysid, t_sim=tb, position=pos[b], velocity=vel[b], euler=euler[b], quaternion=quat[b],
            rates=rates[b], home=home, home_ned=home_ned, armed=armed_list[b], main_mode=main, sub_mode=sub,
            landed_state=landed[b], rotor_speeds=omega[b], throttle=throttle[b],
        )  # fmt: skip
        frame = streams.Frame(snap, battery.state)
        stamp = stamps[b]
        for msg_id in ids:
            out.append(stamp)
            out.append(builders[msg_id](frame).pack(mav))
            mav.seq = (mav.seq + 1) % 256
    skipped = len(good_list) - sum(good_list)
    if skipped:
        # a diverged plant: a link would have had no state to send
        log.warning("vehicle %s: %d message instants with a non-finite state left out of %s", vehicle.name,
                    skipped, path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"".join(out))
    return path
