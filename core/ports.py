"""The run's network ports, as fixed by the project's DESIGN conventions.

Every port moves by the run's ``offset`` so that parallel runs on one machine never collide.

============================  =====================================  ==========
link                          port                                   protocol
============================  =====================================  ==========
HIL, vehicle i (gateway)      4560 + i + offset  (gateway listens)   TCP
ground stations               14550 + offset  (GCS listens)          UDP
vehicle i → ground stations   from 18570 + i + offset                UDP
offboard API, vehicle i < 10  from 14580 + i + offset → 14540 + i    UDP
obstacle traffic (team hears) 14560 + offset                         UDP
============================  =====================================  ==========

The traffic port is the project's own addition: moving obstacles are vehicles whose autopilots
broadcast ``GLOBAL_POSITION_INT`` there, and the team's controller listens.
"""

from __future__ import annotations

import random
import socket

HIL_BASE = 4560
GCS_PORT = 14550
GCS_LOCAL_BASE = 18570
OFFBOARD_LOCAL_BASE = 14580
OFFBOARD_REMOTE_BASE = 14540
OFFBOARD_PX4_COUNT = 10
#: local minus remote port of an offboard link beyond the first ten vehicles: the remote ports
#: of a team of 254 end before the local ones begin, and the two ranges stay one compact block
OFFBOARD_EXTRA_LOCAL_SHIFT = 250
TRAFFIC_BASE = 14560


def hil_port(instance: int, offset: int = 0) -> int:
    """TCP port of vehicle ``instance``'s HIL link (the gateway is the server)."""
    return HIL_BASE + instance + offset


def gcs_port(offset: int = 0) -> int:
    """UDP port where ground stations listen."""
    return GCS_PORT + offset


def gcs_local_port(instance: int, offset: int = 0) -> int:
    """UDP port vehicle ``instance`` sends to ground stations from."""
    return GCS_LOCAL_BASE + instance + offset


def offboard_ports(instance: int, offset: int = 0, extra_base: int = 24540) -> tuple[int, int]:
    """(local, remote) UDP ports of the offboard API link of vehicle ``instance``.

    The first ten vehicles follow PX4 (local 14580 + i, remote 14540 + i); beyond ten both
    come from ``extra_base`` (local ``extra_base + 250 + i``, remote ``extra_base + i``). The
    two ranges are :data:`OFFBOARD_EXTRA_LOCAL_SHIFT` apart, more than the largest team with
    ground links: no vehicle's remote port is another's local one (with PX4's 40 apart, vehicle
    i + 40 sent its offboard stream into vehicle i's link).
    """
    if instance < OFFBOARD_PX4_COUNT:
        return OFFBOARD_LOCAL_BASE + instance + offset, OFFBOARD_REMOTE_BASE + instance + offset
    return extra_base + OFFBOARD_EXTRA_LOCAL_SHIFT + instance + offset, extra_base + instance + offset


def traffic_port(offset: int = 0) -> int:
    """UDP port where the team's controller hears the obstacles' position broadcasts."""
    return TRAFFIC_BASE + offset


def run_ports(n_vehicles: int, offset: int = 0) -> list[tuple[str, int]]:
    """Every (protocol, port) a run of ``n_vehicles`` binds or sends to."""
    ports = [("udp", gcs_port(offset)), ("udp", traffic_port(offset))]
    for i in range(n_vehicles):
        ports.append(("tcp", hil_port(i, offset)))
        ports.append(("udp", gcs_local_port(i, offset)))
        ports.extend(("udp", p) for p in offboard_ports(i, offset))
    return ports


def check_offset(n_vehicles: int, offset: int) -> None:
    """Raise ValueError when a run of ``n_vehicles`` under port ``offset`` would need a port
    above 65535 (the message gives the largest offset that fits)."""
    top = max(p for _, p in run_ports(n_vehicles, offset))
    if top > 65535:
        fits = 65535 - max(p for _, p in run_ports(n_vehicles, 0))
        raise ValueError(f"port offset {offset} puts the run's ports up to {top}, above 65535; "
                         f"allowed: an offset of at most {fits} for {n_vehicles} vehicles")


def _is_free(kind: str, port: int, host: str) -> bool:
    sock_type = socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM
    with socket.socket(socket.AF_INET, sock_type) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


#: Linux's default range of ports for outgoing connections, when the kernel's own is not readable
DEFAULT_EPHEMERAL = (32768, 60999)


def ephemeral_range() -> tuple[int, int]:
    """The kernel's range of local ports for outgoing connections (Linux's
    ``net.ipv4.ip_local_port_range``; :data:`DEFAULT_EPHEMERAL` where it cannot be read)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range", encoding="ascii") as f:
            lo, hi = (int(v) for v in f.read().split())
    except (OSError, ValueError):
        return DEFAULT_EPHEMERAL
    return lo, hi


def outside_ephemeral(n_vehicles: int, offset: int) -> bool:
    """Whether every port of a run of ``n_vehicles`` under ``offset`` is outside the ephemeral range."""
    lo, hi = ephemeral_range()
    return all(p < lo or p > hi for _, p in run_ports(n_vehicles, offset))


def free_offset(n_vehicles: int, host: str = "127.0.0.1", rng: random.Random | None = None, tries: int = 200) -> int:
    """An offset under which all ports of the run are free now and none is in the kernel's
    ephemeral range.

    The range matters: every outgoing connection on the host takes its local port from it, and
    one that took a port of the run between this check and its bind would fail the run with
    "address in use" (the run's own HIL clients once did, with 100 vehicles, before the gateway
    bound all its ports before listening on any). Offsets are drawn at random from those that
    put every port below the range (from 1000 on), so that concurrent callers rarely pick the
    same one; the check binds each port briefly. A team too large for that draws from
    [1000, 40000), as before.
    """
    rng = rng or random.Random()
    at_zero = [p for _, p in run_ports(n_vehicles)]
    lo, _hi = ephemeral_range()
    below = lo - max(at_zero)  # offsets < below keep every port under the range
    top = below if below > 1000 + tries else min(40000, 65535 - max(at_zero) - 1)
    for _ in range(tries):
        offset = rng.randrange(1000, top)
        if all(_is_free(kind, port, host) for kind, port in run_ports(n_vehicles, offset)):
            return offset
    raise RuntimeError(f"no free port offset found for {n_vehicles} vehicles after {tries} tries")
