"""Attacks on signed ground-station links, reproduced over real UDP on loopback: a captured signed
message replayed on the vehicle's other port or to another vehicle, and a forged frame stamped
years ahead that would lock the real ground station out."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_double import KinematicVehicle, add_gain_param
from quadcosim.controller.groundstation import signing
from quadcosim.controller.groundstation.link import GroundLink

KEY = signing.signing_key("fleet key")
TEN_YEARS = int(10 * 365 * 86400 * 1e5)  # in signing units (10 µs)


def _ground_station(key: bytes, timestamp: int | None = None) -> mavlink.MAVLink:
    """A ground station's codec (sysid 255, component 190, link 0) signing with ``key``."""
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.link_id = 0
    mav.signing.sign_outgoing = True
    mav.signing.timestamp = signing.signing_timestamp() if timestamp is None else timestamp
    return mav


def _param_set(mav: mavlink.MAVLink, value: float, target: int = 0) -> bytes:
    return bytes(mavlink.MAVLink_param_set_message(target, 1, b"FORM_KP", value, mavlink.MAV_PARAM_TYPE_REAL32).pack(mav))


@pytest.fixture
def team(port_offset):
    """Two vehicles' links sharing one replay guard (as the team's process has them), signing required."""
    guard = signing.ReplayGuard()
    vehicles, links = [], []
    for sysid in (1, 2):
        veh = KinematicVehicle(sysid, leader=sysid == 1)
        link = GroundLink(sysid, veh, offset=port_offset, signing_key=KEY, require_signing=True, replay_guard=guard)
        add_gain_param(link, veh)
        vehicles.append(veh)
        links.append(link)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield links, vehicles, sender
    sender.close()
    for link in links:
        link.close()


def _deliver(sender: socket.socket, data: bytes, link: GroundLink, channel: str) -> None:
    """Send ``data`` to one channel of ``link`` and let the link read it."""
    sender.sendto(data, ("127.0.0.1", link.local_ports[channel]))
    deadline = time.monotonic() + 2.0
    before = link.stats["received"]
    while link.stats["received"] == before and time.monotonic() < deadline:
        link.poll()
        time.sleep(0.001)
    assert link.stats["received"] > before, "the datagram never arrived"


def test_a_replayed_signed_message_is_refused_on_every_other_channel(team):
    (link1, link2), (veh1, veh2), sender = team
    captured = _param_set(_ground_station(KEY), 3.0)
    _deliver(sender, captured, link1, "gcs")
    assert veh1.gain == 3.0  # the genuine message acts
    veh1.gain = 1.5
    _deliver(sender, captured, link1, "offboard")  # the same bytes on the vehicle's other port
    _deliver(sender, captured, link1, "gcs")  # and on the same port again
    _deliver(sender, captured, link2, "gcs")  # and to another vehicle (the message targets all)
    assert veh1.gain == 1.5 and veh2.gain == 1.5
    assert link1.stats["refused_unsigned"] == 2 and link2.stats["refused_unsigned"] == 1
    assert link1.replay_guard.replays == 3


def test_a_forged_frame_from_the_future_does_not_lock_the_ground_station_out(team):
    (link1, _), (veh1, _), sender = team
    forger = _ground_station(signing.signing_key("not the key"), signing.signing_timestamp() + TEN_YEARS)
    _deliver(sender, _param_set(forger, 9.0), link1, "gcs")  # the real ground station's stream id
    assert veh1.gain == 1.5 and link1.stats["refused_unsigned"] == 1
    _deliver(sender, _param_set(_ground_station(KEY), 3.0), link1, "gcs")
    assert veh1.gain == 3.0  # still accepted: the forged timestamp was never stored


def test_messages_read_out_of_send_order_across_vehicles_are_accepted(team):
    (link1, link2), (veh1, veh2), sender = team
    gcs = _ground_station(KEY)
    first = _param_set(gcs, 2.0, target=2)  # sent first, to vehicle 2
    second = _param_set(gcs, 4.0, target=1)  # then to vehicle 1, which the process happens to read first
    _deliver(sender, second, link1, "gcs")
    _deliver(sender, first, link2, "gcs")
    assert veh1.gain == 4.0 and veh2.gain == 2.0


def test_replay_guard_window_and_bounds():
    guard = signing.ReplayGuard(window=100)
    stream = (0, 255, 190)
    now = 10_000_000
    assert guard.fresh(stream, now, now)
    assert not guard.fresh(stream, now, now)  # the same timestamp twice
    assert guard.fresh(stream, now - 50, now)  # late but inside the window, never seen
    assert not guard.fresh(stream, now - 50, now)
    assert not guard.fresh(stream, now - 100, now)  # at the window's edge: too old
    assert guard.fresh(stream, now + 1000, now)
    assert not guard.fresh(stream, now + 500, now)  # now far behind the newest
    assert not guard.fresh((1, 255, 190), now - signing.NEW_STREAM_LAG - 1, now)  # a new stream from long ago
    assert guard.replays == 5
