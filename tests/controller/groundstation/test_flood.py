"""A UDP flood of a vehicle's ground-link ports, reproduced on loopback: the link's work per poll
stays bounded, the excess is counted and dropped, and the link answers again once it ends."""

from __future__ import annotations

import os
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from gcs_double import KinematicVehicle, add_gain_param
from quadcosim.controller.groundstation import link as link_mod
from quadcosim.controller.groundstation.link import GroundLink


def _flood(port: int, count: int, size: int) -> None:
    """``count`` datagrams of ``size`` random bytes to ``port`` (a bounded loop, loopback only)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        payload = os.urandom(size)
        for _ in range(count):
            try:
                s.sendto(payload, ("127.0.0.1", port))
            except BlockingIOError:
                pass


def _read_totals(link: GroundLink) -> int:
    return link.stats["datagrams"] + link.stats["flood_dropped"] + link.stats["oversized"]


def test_a_flood_costs_each_poll_a_bounded_amount_of_work(port_offset):
    veh = KinematicVehicle(1)
    with GroundLink(1, veh, offset=port_offset) as link:
        add_gain_param(link, veh)
        _flood(link.local_ports["gcs"], 3000, 600)
        time.sleep(0.05)
        before = _read_totals(link)
        link.poll()
        assert link.stats["datagrams"] == link_mod.POLL_DATAGRAMS  # only a bounded number parsed per poll ...
        assert link.stats["flood_dropped"] > 0  # ... the excess read unparsed and counted
        assert _read_totals(link) - before <= link_mod.POLL_DATAGRAMS + link_mod.FLOOD_DRAIN
        for _ in range(200):  # the rest of the flood goes over the next polls
            link.poll()
        # after the flood, a ground station is answered again
        gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        msg = mavlink.MAVLink_param_set_message(1, 1, b"FORM_KP", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(bytes(msg.pack(gcs)), ("127.0.0.1", link.local_ports["gcs"]))
        deadline = time.monotonic() + 2.0
        while veh.gain != 3.0 and time.monotonic() < deadline:
            link.poll()
            time.sleep(0.001)
        assert veh.gain == 3.0


def test_an_oversized_datagram_is_dropped_unparsed(port_offset):
    veh = KinematicVehicle(1)
    with GroundLink(1, veh, offset=port_offset) as link:
        for k in range(3):
            _flood(link.local_ports["offboard"], 1, 60_000)
            deadline = time.monotonic() + 2.0
            while link.stats["oversized"] == k and time.monotonic() < deadline:
                link.poll()
        assert link.stats["oversized"] == 3 and link.stats["datagrams"] == 0 and link.stats["garbage"] == 0


def test_a_frame_of_an_unknown_message_id_is_garbage_and_makes_no_peer(port_offset):
    """pymavlink returns a frame whose id its dialect lacks without checking its CRC; such a frame
    (here id 60000, a random payload and a random CRC) is counted as garbage, never as received."""
    veh = KinematicVehicle(1)
    with GroundLink(1, veh, offset=port_offset) as link:
        peers = [dict(ch.peers) for ch in link.channels]
        payload = os.urandom(20)
        frame = bytes([0xFD, len(payload), 0, 0, 7, 255, 190]) + (60000).to_bytes(3, "little") + payload + os.urandom(2)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(frame, ("127.0.0.1", link.local_ports["gcs"]))
        deadline = time.monotonic() + 2.0
        while link.stats["datagrams"] == 0 and time.monotonic() < deadline:
            link.poll()
            time.sleep(0.001)
        assert link.stats["datagrams"] == 1
        assert link.stats["received"] == 0 and link.stats["garbage"] >= 1
        assert [dict(ch.peers) for ch in link.channels] == peers
