"""A small deterministic in-memory vehicle behind a real GroundLink, for the protocol tests.

``KinematicVehicle`` implements ``VehicleCommands`` with point-mass kinematics (each axis moves
towards its target at up to 2 m/s, 50 Hz steps), PX4-like modes and a mission follower.
It is a stand-in for the controller process so that the ground-station protocols can be
tested alone against real clients over real UDP; the full fleet (FMU plants, gateways and the
controller process) is tested with the runner in tests/system.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil picks the MAVLink 2 dialect from this

import threading
import time

import numpy as np
from pymavlink import mavutil

from quadcosim.controller.gcs.params import Parameter, ParamKind
from quadcosim.controller.gcs.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.gcs.vehicle_api import (
    LandedState, ManualInput, MissionCommand, MissionItem, OffboardSetpoint, Outcome, VehicleSnapshot)
from quadcosim.controller.groundlink import GroundLink

DT = 0.02
SPEED = 2.0
HOVER_OMEGA = 204.0


class KinematicVehicle:
    """VehicleCommands of a point-mass vehicle; every request is recorded in ``calls``."""

    def __init__(self, sysid: int, start: tuple[float, float, float] = (0.0, 0.0, 0.0), leader: bool = True) -> None:
        self.sysid = sysid
        self.leader = leader
        self.t = 0.0
        self.position = np.array(start, dtype=float)
        self.velocity = np.zeros(3)
        self.home = np.array(start, dtype=float)
        self.target = self.position.copy()
        self.yaw = 0.0
        self.armed = False
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.landed = LandedState.ON_GROUND
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_reached = -1
        self.formation = {"flying": False, "shape": 0, "spacing": 10.0}
        self.gain = 1.5
        self.manual: ManualInput | None = None
        self.calls: list[tuple] = []

    # --- VehicleCommands ---------------------------------------------------------------
    def arm(self, force: bool) -> Outcome:
        self.calls.append(("arm", force))
        self.armed = True
        return Outcome.ok()

    def disarm(self, force: bool) -> Outcome:
        self.calls.append(("disarm", force))
        if self.landed != LandedState.ON_GROUND and not force:
            return Outcome.denied("disarm refused: vehicle in air (force with param2 = 21196)")
        self.armed = False
        return Outcome.ok()

    def takeoff(self, altitude: float) -> Outcome:
        self.calls.append(("takeoff", altitude))
        if not self.armed:
            return Outcome.denied("takeoff refused: not armed")
        self.target = np.array([self.position[0], self.position[1], self.home[2] - altitude])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.TAKEOFF
        self.landed = LandedState.TAKEOFF
        return Outcome.ok()

    def land(self) -> Outcome:
        self.calls.append(("land",))
        if self.landed == LandedState.ON_GROUND:
            return Outcome.denied("land refused: already on the ground")
        self.target = np.array([self.position[0], self.position[1], self.home[2]])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LAND
        self.landed = LandedState.LANDING
        return Outcome.ok()

    def return_to_launch(self) -> Outcome:
        self.calls.append(("rtl",))
        self.target = np.array([self.home[0], self.home[1], self.position[2]])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.RTL
        return Outcome.ok()

    def set_mode(self, main: int, sub: int) -> Outcome:
        self.calls.append(("set_mode", main, sub))
        if main == MainMode.AUTO and sub == AutoSubMode.MISSION:
            if not self.mission:
                return Outcome.denied("mission mode refused: no mission")
        elif main == MainMode.AUTO and sub == AutoSubMode.LOITER:
            self.target = self.position.copy()
        elif main == MainMode.AUTO and sub == AutoSubMode.LAND:
            return self.land()
        elif main not in (MainMode.OFFBOARD, MainMode.POSCTL):
            return Outcome.denied(f"mode {main}.{sub} not available")
        self.main, self.sub = main, sub
        return Outcome.ok()

    def formation_start(self) -> Outcome:
        self.calls.append(("formation_start",))
        self.formation["flying"] = True
        return Outcome.ok()

    def formation_stop(self) -> Outcome:
        self.calls.append(("formation_stop",))
        self.formation["flying"] = False
        return Outcome.ok()

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        self.calls.append(("formation_shape", shape, spacing))
        self.formation["shape"] = shape
        if spacing == spacing:
            self.formation["spacing"] = spacing
        return Outcome.ok()

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> Outcome:
        if not self.leader:
            return Outcome.denied("follower keeps the formation")
        self.calls.append(("setpoint", setpoint))
        if self.main == MainMode.OFFBOARD and setpoint.position is not None:
            self.target = setpoint.position.copy()
        return Outcome.ok()

    def manual_input(self, manual: ManualInput | None) -> Outcome:
        self.calls.append(("manual", manual))
        self.manual = manual
        return Outcome.ok()

    def mission_set(self, items: list[MissionItem]) -> Outcome:
        self.calls.append(("mission_set", items))
        self.mission = list(items)
        self.mission_current, self.mission_reached = 0, -1
        return Outcome.ok()

    def mission_clear(self) -> Outcome:
        self.calls.append(("mission_clear",))
        self.mission = []
        self.mission_current, self.mission_reached = 0, -1
        return Outcome.ok()

    def mission_set_current(self, seq: int) -> Outcome:
        self.calls.append(("mission_set_current", seq))
        if not 0 <= seq < len(self.mission):
            return Outcome.denied(f"mission item {seq} does not exist ({len(self.mission)} items)")
        self.mission_current = seq
        return Outcome.ok()

    # --- kinematics ------------------------------------------------------------------------
    def _mission_target(self) -> None:
        if self.mission_current >= len(self.mission):
            return
        item = self.mission[self.mission_current]
        goal = np.where(np.isnan(item.position), self.position, item.position)
        if item.command == MissionCommand.LAND:
            goal[2] = self.home[2]
        self.target = goal
        radius = item.acceptance_radius or 0.3
        if np.linalg.norm(self.position - goal) < radius:
            self.mission_reached = self.mission_current
            self.mission_current += 1

    def step(self) -> None:
        self.t += DT
        if self.main == MainMode.AUTO and self.sub == AutoSubMode.MISSION:
            self._mission_target()
        if self.main == MainMode.POSCTL and self.manual is not None:
            self.target = self.position + 0.5 * np.array([self.manual.pitch, self.manual.roll,
                                                           -(self.manual.throttle - 0.5) * 2.0])
        flying = self.armed and (self.landed != LandedState.ON_GROUND)
        if flying:
            self.velocity = np.clip(self.gain * (self.target - self.position), -SPEED, SPEED)
            self.position = self.position + self.velocity * DT
        else:
            self.velocity = np.zeros(3)
        if self.landed == LandedState.TAKEOFF and abs(self.position[2] - self.target[2]) < 0.1:
            self.landed = LandedState.IN_AIR
            if (self.main, self.sub) == (MainMode.AUTO, AutoSubMode.TAKEOFF):
                self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        if self.landed == LandedState.LANDING and self.position[2] > self.home[2] - 0.05:
            self.position[2] = self.home[2]
            self.landed = LandedState.ON_GROUND
            self.armed = False
            self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER

    def snapshot(self) -> VehicleSnapshot:
        in_air = self.landed != LandedState.ON_GROUND
        omega = HOVER_OMEGA if (self.armed and in_air) else (100.0 if self.armed else 0.0)
        return VehicleSnapshot(
            sysid=self.sysid, t_sim=self.t, position=self.position, velocity=self.velocity,
            euler=[0.0, 0.0, self.yaw], quaternion=[1.0, 0.0, 0.0, 0.0], rates=[0.0, 0.0, 0.0],
            t_wall=time.monotonic(), home_ned=self.home, armed=self.armed, main_mode=self.main,
            sub_mode=self.sub, landed_state=self.landed, rotor_speeds=[omega] * 4,
            mission_current=self.mission_current, mission_reached=self.mission_reached,
        )


class VehicleLoop:
    """Runs GroundLink + KinematicVehicle in a thread at 50 Hz, as the controller process would."""

    def __init__(self, link: GroundLink, vehicle: KinematicVehicle) -> None:
        self.link = link
        self.vehicle = vehicle
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self.lock:
                    self.link.poll()
                    self.vehicle.step()
                    self.link.publish(self.vehicle.snapshot())
                time.sleep(DT)
        except BaseException as exc:  # surfaced by the fixture after the test
            self.error = exc
            raise

    def start(self) -> "VehicleLoop":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def add_gain_param(link: GroundLink, vehicle: KinematicVehicle) -> None:
    """A live controller setting, as the process registers its gains."""
    link.register_param(Parameter("FORM_KP", lambda: vehicle.gain, lambda v: setattr(vehicle, "gain", v),
                                  ParamKind.FLOAT, 0.1, 10.0, "1/s", "position gain"))
    link.register_param(Parameter("FORM_SHAPE", lambda: vehicle.formation["shape"],
                                  lambda v: vehicle.formation.__setitem__("shape", int(v)),
                                  ParamKind.INT, 0, 1, "", "formation shape"))


def start_vehicle(sysid: int, offset: int, **link_kwargs) -> tuple[GroundLink, KinematicVehicle, VehicleLoop]:
    vehicle = KinematicVehicle(sysid, start=(0.0, 0.0, 0.0), leader=(sysid == 1))
    link = GroundLink(sysid, vehicle, offset=offset, **link_kwargs)
    add_gain_param(link, vehicle)
    loop = VehicleLoop(link, vehicle).start()
    return link, vehicle, loop


def wait_for(conn: mavutil.mavfile, kind: str | list[str], timeout: float = 3.0, condition=None):
    """The next message of ``kind`` (satisfying ``condition``) within ``timeout`` wall seconds, else None."""
    kinds = [kind] if isinstance(kind, str) else kind
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kinds, blocking=True, timeout=0.1)
        if msg is not None and (condition is None or condition(msg)):
            return msg
    return None
