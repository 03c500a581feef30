"""The tlog a ground station connected to a vehicle would have recorded, replayed from its telemetry.

Every run gets one per vehicle, lockstep runs included (where no ground link is open): the
vehicle's telemetry is replayed on simulation time through the ground-station link's own
message builders (:mod:`quadcosim.controller.groundstation.telemetry_streams`), at the stream
rates PX4 uses on a ground-station link, and each frame is written as QGroundControl and
MAVProxy write tlogs: an 8-byte big-endian time stamp [µs since 1970-01-01 UTC] and the frame.

Stamps are ``scenario.epoch`` (default 2024-01-01T00:00:00Z, the same as the HIL link's
tlog) plus the simulation time of the telemetry row a message was built from, so two writes of
one run give identical bytes. Frames are MAVLink 2, from system ``vehicle.sysid``, component 1
(``MAV_COMP_ID_AUTOPILOT1``), numbered in sequence.

A stream due at time t is built from the first telemetry row at or after t, as the live link
builds it from the first control step after it is due; the writer visits only those rows
(a few tens per simulated second), never every row.

What the replay decides, since the telemetry does not log it:

- PX4 mode, from the planner's ``mode`` column (:data:`PX4_MODE_OF`); rows the controller did
  not answer (mode empty, controls NaN) keep the last mode;
- armed: disarmed only on the ground with the rotors stopped (every rotor speed and every
  applied rotor command below :data:`ROTOR_STOPPED`), armed otherwise;
- battery: the link's own energy model (:mod:`quadcosim.controller.groundstation.battery`)
  driven by the plant's rotor speeds; advanced at each message that reports it (SYS_STATUS,
  BATTERY_STATUS) with the mean of Σ Ω³ over the rows since its last update, so it draws the
  charge it would draw advanced every row (to the model's slow change of voltage with charge).
"""

from __future__ import annotations

import logging
from bisect import bisect_left
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.autopilot.cascades import nominal_params
from quadcosim.controller.groundstation import telemetry_streams as streams
from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import LandedState, VehicleSnapshot, euler_to_quaternion
from quadcosim.core.schema.scenario import DEFAULT_EPOCH, Scenario
from quadcosim.results.load import VehicleRun

log = logging.getLogger(__name__)

__all__ = ["PX4_MODE_OF", "PX4_NORMAL_RATES", "ROTOR_STOPPED", "gcs_intervals", "write_gcs_tlog"]

#: Stream rates [Hz] of PX4's ``normal`` MAVLink mode, the mode of a ground-station link:
#: PX4-Autopilot src/modules/mavlink/mavlink_main.cpp, table ``streams_mode_normal`` (commit
#: 002d0ab4fd6a), and HEARTBEAT at 1 Hz from ``Mavlink::task_main`` ("HEARTBEAT is constant
#: rate stream"). Only the streams this vehicle has a builder for; in PX4's order (HEARTBEAT,
#: then the table's alphabetical order), which is the order messages due together are sent in.
#: Older PX4 releases sent GPS_RAW_INT at 1 Hz; the table now has 5 Hz.
PX4_NORMAL_RATES: Mapping[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
}

_MISSION = (int(MainMode.AUTO), int(AutoSubMode.MISSION))

#: PX4 (main, sub) mode of each planner mode (``controller.autopilot.control_log.MODES``).
#:
#: - ``takeoff`` (a ground start's climb to the formation altitude): AUTO.TAKEOFF, PX4's climb
#:   to a take-off altitude above home and hold there.
#: - the formation modes: AUTO.MISSION. The vehicle flies the scenario's path on its own, and
#:   that is what the live link reports for them (``fleet.TeamCommander.snapshot_fields``, the
#:   path preloaded as the leader's mission), so a replayed tlog shows what a ground station
#:   saw live. OFFBOARD would tell ground stations a companion computer is streaming
#:   set-points, which no vehicle of a scenario run has.
#: - ``commanded`` (a ground station took the leader): AUTO.LOITER, the hold at the commanded
#:   target where the commanded mode logic goes on every reposition or stop; finer modes a
#:   ground station may have set (OFFBOARD, RTL …) are not in the telemetry.
PX4_MODE_OF: Mapping[str, tuple[int, int]] = {
    "takeoff": (int(MainMode.AUTO), int(AutoSubMode.TAKEOFF)),
    "formation": _MISSION,
    "line": _MISSION,
    "bypass": _MISSION,
    "resume": _MISSION,
    "commanded": (int(MainMode.AUTO), int(AutoSubMode.LOITER)),
}
#: Mode of a vehicle without a mode column (a moving obstacle's scripted pilot flies its
#: waypoints: a mission) and of a mode name the table does not know.
DEFAULT_MODE = _MISSION

#: Below this rotor speed [rad/s] a rotor counts as stopped.
ROTOR_STOPPED = 1.0
#: Tolerance [s] between a stream's due time and a row's time (both sums of floats).
_TIME_EPS = 1e-9
#: The vehicle definition assumed for the throttle scale without a scenario.
_DEFAULT_VEHICLE = "os4"


def gcs_intervals() -> dict[int, float]:
    """Interval [s] of each stream of :data:`PX4_NORMAL_RATES`."""
    return {msg_id: 1.0 / rate for msg_id, rate in PX4_NORMAL_RATES.items()}


def _bursts(schedule: streams.Schedule, t: list[float]) -> tuple[list[int], list[list[int]]]:
    """Rows of a block (times ``t``) where streams fall due and the message ids due at each, in
    sending order; ``schedule`` (the link's own
    :class:`~quadcosim.controller.groundstation.telemetry_streams.Schedule` on simulation time)
    steps from one due time straight to the next and carries on into the next block."""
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


def _scenario_vehicle(vehicle: VehicleRun, scenario: Scenario | None):
    if scenario is None:
        return None
    everyone = scenario.vehicles
    i = vehicle.sysid - 1
    if 0 <= i < len(everyone) and everyone[i].name == vehicle.name:
        return everyone[i]
    return next((v for v in everyone if v.name == vehicle.name), None)


def _home_ned(first_x: float, first_y: float, spec) -> np.ndarray:
    """The vehicle's home (launch point) in NED [m]: below its scenario position, as the live link
    has it (below its first position without one)."""
    if spec is not None and hasattr(spec, "position"):
        return np.array([spec.position[0], spec.position[1], 0.0])
    if spec is not None and hasattr(spec, "waypoints"):
        return np.array([spec.waypoints[0][0], spec.waypoints[0][1], 0.0])
    return np.array([first_x, first_y, 0.0])


def _omega_max(spec) -> float:
    """The vehicle's maximum rotor speed [rad/s], the throttle's full scale."""
    return float(nominal_params(spec.vehicle if spec is not None else _DEFAULT_VEHICLE).omega_max)


def _epoch_usec(scenario: Scenario | None) -> int:
    when = scenario.epoch if scenario is not None else DEFAULT_EPOCH
    return round(when.timestamp() * 1e6)


class _CheckedSnapshot(VehicleSnapshot):
    """A :class:`VehicleSnapshot` of a telemetry row the writer has already checked.

    ``VehicleSnapshot.__post_init__`` converts and checks each vector field of each instance,
    which is most of the cost of replaying a message instant; the writer makes the same checks
    on whole columns at once (float arrays of 3 or 4 components, all finite, ``t >= 0``, the
    sysid in 1..255) and builds snapshots only of rows that pass, from those arrays.
    """

    __slots__ = ()

    def __post_init__(self) -> None:
        pass


#: columns the tlog reads: needed, then used when present
_NEEDED = ("t", "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r",
           "omega_1", "omega_2", "omega_3", "omega_4")  # fmt: skip
_OPTIONAL = ("qw", "qx", "qy", "qz", "on_ground", "omega_applied_1", "omega_applied_2", "omega_applied_3",
             "omega_applied_4", "U1")  # fmt: skip


class _Replay:
    """The tlog of one vehicle, fed its telemetry block by block (see :func:`write_gcs_tlog`).

    Carried from one block to the next: the stream schedule, the last answered planner mode, the
    work Σ Ω³ dt so far and the last row's time, the battery model and the MAVLink sequence.
    Message instants before the controller's first answer wait until the first mode is known
    (they are reported in it)."""

    def __init__(self, vehicle: VehicleRun, scenario: Scenario | None, fh) -> None:
        self.vehicle, self.scenario, self.fh = vehicle, scenario, fh
        self.sysid = int(vehicle.sysid)
        self.spec = _scenario_vehicle(vehicle, scenario)
        self.home = (scenario.home.lat, scenario.home.lon, scenario.home.alt) if scenario is not None else DEFAULT_ORIGIN
        self.omega_max = _omega_max(self.spec)
        self.epoch = _epoch_usec(scenario)
        self.has_quat = all(q in vehicle.data for q in ("qw", "qx", "qy", "qz"))
        self.modes = "mode" in vehicle.text
        self.schedule: streams.Schedule | None = None
        self.home_ned: np.ndarray | None = None
        self.mode: tuple[int, int] | None = None  # of the last answered row
        self.unknown: set[str] = set()
        self.work: tuple[float, float] | None = None  # (Σ Ω³ dt so far, the last row's time)
        self.waiting: list[tuple] = []  # message instants before the first answer
        self.battery = Battery()
        self.battery_reads = {mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS}
        self.last: tuple[float, float] | None = None  # (time, work) of the battery's last update
        self.mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.skipped = 0

    def _mode_of(self, name: str) -> tuple[int, int]:
        mode = PX4_MODE_OF.get(name)
        if mode is None:
            self.unknown.add(name)
            return DEFAULT_MODE
        return mode

    def _modes(self, b: dict[str, np.ndarray], rows: np.ndarray) -> list[tuple[int, int] | None]:
        """PX4 mode at each of ``rows``: the planner's mode of the last row the controller
        answered up to it (None before the first answer)."""
        if not self.modes:
            return [DEFAULT_MODE] * len(rows)
        names = b["mode"]
        u1 = b["U1"] if "U1" in b else np.zeros(len(names))
        answered = (names != "") & np.isfinite(u1)
        idx = np.where(answered, np.arange(len(names)), -1)
        np.maximum.accumulate(idx, out=idx)
        out: list[tuple[int, int] | None] = []
        for j in idx[rows].tolist():
            out.append(self._mode_of(names[j]) if j >= 0 else self.mode)
        hits = np.flatnonzero(answered)
        if hits.size:
            self.mode = self._mode_of(names[hits[-1]])
        return out

    def feed(self, b: dict[str, np.ndarray]) -> None:
        t_all = b["t"]
        if not len(t_all):
            return
        if self.schedule is None:
            self.schedule = streams.Schedule(gcs_intervals(), float(t_all[0]))
            self.home_ned = _home_ned(float(b["x"][0]), float(b["y"][0]), self.spec)
            if not np.all(np.isfinite(self.home_ned)):
                self.home_ned = np.zeros(3)
        rows, due_ids = _bursts(self.schedule, t_all.tolist())
        omega_all = np.column_stack([np.nan_to_num(b[f"omega_{j}"]) for j in range(1, 5)])
        # the work Σ Ω³ dt up to each row as the per-step model sums it (the power of row k held
        # over (t[k-1], t[k]]), summed in the flight's order; each battery update is fed the mean
        # since the previous update
        cubes = np.sum(np.abs(omega_all) ** 3, axis=1)
        if self.work is None:
            work = np.cumsum(np.r_[0.0, cubes[1:] * np.diff(t_all)])
        else:
            work = np.cumsum(np.r_[self.work[0], cubes * np.diff(np.r_[self.work[1], t_all])])[1:]
        self.work = (float(work[-1]), float(t_all[-1]))
        if not rows:
            if self.modes:
                self._modes(b, np.zeros(0, dtype=np.intp))
            return
        r = np.asarray(rows, dtype=np.intp)

        def at(*names: str) -> np.ndarray:
            return np.column_stack([b[n][r] for n in names])

        t = t_all[r]
        pos, vel = at("x", "y", "z"), at("vx", "vy", "vz")
        euler, rates = at("phi", "theta", "psi"), at("p", "q", "r")
        if self.has_quat:
            quat = at("qw", "qx", "qy", "qz")
        else:
            quat = np.array([euler_to_quaternion(e) for e in euler]).reshape(-1, 4)
        omega = omega_all[r]
        # armed: disarmed only on the ground with every rotor stopped and no rotor commanded
        applied = np.column_stack([b[f"omega_applied_{j}"][r] if f"omega_applied_{j}" in b else np.zeros(len(r))
                                   for j in range(1, 5)])  # fmt: skip
        on_ground = np.nan_to_num(b["on_ground"][r] if "on_ground" in b else np.zeros(len(r))) > 0.5
        stopped = (np.abs(omega).max(axis=1) < ROTOR_STOPPED) & (np.nan_to_num(np.abs(applied)).max(axis=1) < ROTOR_STOPPED)
        armed = ~(on_ground & stopped)
        modes = self._modes(b, r)
        throttle = np.minimum(np.sum(omega**2, axis=1) / (4.0 * self.omega_max**2), 1.0).tolist()
        stamp_us = self.epoch + np.rint(np.nan_to_num(t) * 1e6).astype(np.int64)
        # VehicleSnapshot's checks on every message instant at once (see _CheckedSnapshot)
        good = np.isfinite(t) & (t >= 0)
        for a in (pos, vel, euler, quat, rates):
            good &= np.isfinite(a).all(axis=1)
        instants = zip(t.tolist(), good.tolist(), pos, vel, euler, quat, rates, armed.tolist(), on_ground.tolist(),
                       omega, throttle, stamp_us.tolist(), work[r].tolist(), due_ids, modes)  # fmt: skip
        if self.waiting or modes[0] is None:
            self.waiting.extend(instants)
            first = next((m for m in modes if m is not None), None)
            if first is None:
                return  # no message instant since the controller's first answer yet
            instants, self.waiting = self.waiting, []
            self._send(instants, first)
            return
        self._send(instants, None)

    def _send(self, instants, first: tuple[int, int] | None) -> None:
        """Build and write the frames of message instants; ``first``: the mode of those before
        the controller's first answer (the mode the run starts in)."""
        takeoff = PX4_MODE_OF["takeoff"]
        builders = streams.BUILDERS
        mav, battery = self.mav, self.battery
        out: list[bytes] = []
        for tb, good, pos, vel, euler, quat, rates, armed, ground, omega, throttle, stamp_us, work, ids, mode in instants:
            if not self.battery_reads.isdisjoint(ids):  # only these read the battery: update it there
                if self.last is None or tb <= self.last[0]:
                    equivalent = omega
                else:
                    mean_cubes = max((work - self.last[1]) / (tb - self.last[0]), 0.0)
                    equivalent = np.full(4, (mean_cubes / 4.0) ** (1.0 / 3.0))
                battery.update(tb, equivalent)
                self.last = (tb, work)
            if not good:
                self.skipped += 1
                continue
            main, sub = mode if mode is not None else first
            landed = (int(LandedState.ON_GROUND) if not armed or ground
                      else int(LandedState.TAKEOFF) if (main, sub) == takeoff else int(LandedState.IN_AIR))  # fmt: skip
            snap = _CheckedSnapshot(
                sysid=self.sysid, t_sim=tb, position=pos, velocity=vel, euler=euler, quaternion=quat,
                rates=rates, home=self.home, home_ned=self.home_ned, armed=armed, main_mode=main, sub_mode=sub,
                landed_state=landed, rotor_speeds=omega, throttle=throttle,
            )  # fmt: skip
            frame = streams.Frame(snap, battery.state)
            stamp = stamp_us.to_bytes(8, "big")
            for msg_id in ids:
                out.append(stamp)
                out.append(builders[msg_id](frame).pack(mav))
                mav.seq = (mav.seq + 1) % 256
        self.fh.write(b"".join(out))

    def finish(self, path: Path) -> None:
        if self.waiting:  # the controller never answered: the mode a run without modes has
            self._send(self.waiting, DEFAULT_MODE)
            self.waiting = []
        if self.unknown:
            log.warning("vehicle %s: planner modes %s have no PX4 mode; reported as AUTO.MISSION", self.vehicle.name,
                        sorted(self.unknown))
        if self.skipped:
            # a diverged plant: a link would have had no state to send
            log.warning("vehicle %s: %d message instants with a non-finite state left out of %s", self.vehicle.name,
                        self.skipped, path)


def write_gcs_tlog(path: str | Path, vehicle: VehicleRun, scenario: Scenario | None, block_rows: int | None = None) -> Path:
    """Write the tlog a ground station connected to ``vehicle`` would have recorded; return its path.

    The telemetry is read block by block (at most :data:`~quadcosim.core.telemetry_table.READ_ROWS`
    rows of one Parquet row group, or ``block_rows`` rows, at a time) and the frames written as
    they are built, so the writer's memory does not grow with the flight.

    Parameters
    ----------
    path : the tlog to write (its folder is created; an existing file is replaced)
    vehicle : the vehicle's telemetry (needs t, x y z, vx vy vz, phi theta psi, p q r,
        omega_1..4; uses when present qw..qz, on_ground, omega_applied_1..4, U1 and mode)
    scenario : the run's scenario, for the epoch, the geodetic home, the vehicle's launch point
        and its definition; None: 2024-01-01T00:00:00Z, the default home, the first position, os4
    block_rows : at most this many rows per block (default READ_ROWS rows of a row group)

    Raises
    ------
    KeyError
        A required telemetry column is missing.
    ValueError
        The vehicle has no rows, or its sysid is not 1..255.
    """
    from quadcosim.results.blocks import vehicle_blocks
    from quadcosim.results.telemetry import row_count
    from quadcosim.results.load import Columns

    path = Path(path)
    sysid = int(vehicle.sysid)
    if not 1 <= sysid <= 255:
        raise ValueError(f"vehicle {vehicle.name!r}: sysid must be in 1..255, got {vehicle.sysid}")
    missing = [n for n in _NEEDED if n not in vehicle.data]
    if missing:
        raise KeyError(f"vehicle {vehicle.name!r} (sysid {vehicle.sysid}) has no telemetry column {missing[0]!r}")
    rows = row_count(vehicle.data.path) if isinstance(vehicle.data, Columns) else len(vehicle.data["t"])
    if rows == 0:
        raise ValueError(f"vehicle {vehicle.name!r} has no telemetry rows: no tlog to write")
    columns = [*_NEEDED, *(c for c in _OPTIONAL if c in vehicle.data), *(["mode"] if "mode" in vehicle.text else [])]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        replay = _Replay(vehicle, scenario, fh)
        for block in vehicle_blocks(vehicle, columns, block_rows):
            replay.feed(block)
        replay.finish(path)
    return path
