"""A small deterministic in-memory vehicle behind a real GroundLink, for the protocol tests.

``KinematicVehicle`` is the project's ``CommandedVehicle`` (PX4-like mode logic, a ready
``VehicleCommands``) on point-mass kinematics: each axis moves towards the set-point at up to
2 m/s, in 50 Hz steps, and the heading is the heading set-point.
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

from quadcosim.controller.groundstation.commanded import CommandedVehicle
from quadcosim.controller.groundstation.params import Parameter, ParamKind
from quadcosim.controller.groundstation.vehicle_api import VehicleSnapshot
from quadcosim.controller.groundstation.link import GroundLink

DT = 0.02
SPEED = 2.0
HOVER_OMEGA = 204.0


class KinematicVehicle(CommandedVehicle):
    """CommandedVehicle on a point mass; every VehicleCommands call is recorded in ``calls``."""

    def __init__(self, sysid: int, start: tuple[float, float, float] = (0.0, 0.0, 0.0), leader: bool = True) -> None:
        super().__init__(home=np.array(start, dtype=float), leader=leader, on_ground=True)
        self.sysid = sysid
        self.t = 0.0
        self.gain = 1.5
        self.calls: list[tuple] = []

    def step(self) -> None:
        self.t += DT
        if self.armed and self.in_air:
            self.velocity = np.clip(self.gain * (self.setpoint - self.position), -SPEED, SPEED)
            self.position = self.position + self.velocity * DT
        else:
            self.velocity = np.zeros(3)
        self.update(self.t, self.position, self.velocity, self.yaw_setpoint)

    def snapshot(self) -> VehicleSnapshot:
        omega = HOVER_OMEGA if (self.armed and self.in_air) else (100.0 if self.armed else 0.0)
        return VehicleSnapshot(
            sysid=self.sysid, t_sim=self.t, position=self.position, velocity=self.velocity,
            euler=[0.0, 0.0, self.yaw_setpoint or 0.0], quaternion=[1.0, 0.0, 0.0, 0.0], rates=[0.0, 0.0, 0.0],
            t_wall=time.monotonic(), rotor_speeds=[omega] * 4, **self.snapshot_fields(),
        )


def _recorded(name: str, label: str):
    method = getattr(CommandedVehicle, name)

    def call(self, *args):
        self.calls.append((label, *args))
        return method(self, *args)

    return call


_LABELS = {"return_to_launch": "rtl", "offboard_setpoint": "setpoint", "manual_input": "manual"}
for _name in ("arm", "disarm", "takeoff", "land", "return_to_launch", "set_mode", "formation_start", "formation_stop",
              "formation_shape", "offboard_setpoint", "manual_input", "mission_set", "mission_clear", "reposition",
              "mission_set_current", "land_start", "change_speed", "set_home"):
    setattr(KinematicVehicle, _name, _recorded(_name, _LABELS.get(_name, _name)))


class VehicleLoop:
    """Runs GroundLink + KinematicVehicle in a thread at 50 Hz, as the controller process would.

    ``speed`` simulation steps per wall-clock tick run the vehicle that much faster than real
    time (as a lockstep run does); the link's streams and timeouts stay on the wall clock.
    """

    def __init__(self, link: GroundLink, vehicle: KinematicVehicle, speed: int = 1) -> None:
        self.link = link
        self.vehicle = vehicle
        self.speed = speed
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self.lock:
                    self.link.poll()
                    for _ in range(self.speed):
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


def start_vehicle(sysid: int, offset: int, speed: int = 1, **link_kwargs) -> tuple[GroundLink, KinematicVehicle, VehicleLoop]:
    vehicle = KinematicVehicle(sysid, start=(0.0, 0.0, 0.0), leader=(sysid == 1))
    link = GroundLink(sysid, vehicle, offset=offset, **link_kwargs)
    add_gain_param(link, vehicle)
    loop = VehicleLoop(link, vehicle, speed).start()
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
