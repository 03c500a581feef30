"""Fixtures of the ground-station tests: a vehicle double behind a real GroundLink, a GCS socket."""

from __future__ import annotations

import os
import socket

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil picks the MAVLink 2 dialect from this

from collections.abc import Iterator

import pytest
from pymavlink import mavutil

from gcs_double import KinematicVehicle, VehicleLoop, start_vehicle
from quadcosim.controller.groundstation.link import GroundLink


@pytest.fixture
def vehicle(port_offset: int) -> Iterator[tuple[GroundLink, KinematicVehicle, VehicleLoop]]:
    """Vehicle sysid 1 with its GroundLink running under the test's port offset."""
    link, veh, loop = start_vehicle(1, port_offset)
    yield link, veh, loop
    loop.stop()
    link.close()
    assert loop.error is None, loop.error


@pytest.fixture
def gcs(port_offset: int) -> Iterator[mavutil.mavfile]:
    """A pymavlink ground station listening where ground stations listen (14550 + offset)."""
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14550 + port_offset}", source_system=255,
                                      source_component=190, dialect="common")
    # The vehicle streams ~150 datagrams/s here; the default buffer holds about a second of them,
    # and a loaded machine can deschedule the test that long: a full buffer drops the answers
    # the test waits for. A few MB (as far as the system allows) hold many seconds.
    conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    yield conn
    conn.close()

