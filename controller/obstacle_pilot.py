"""Moving obstacles: UAVs with their own plant, gateway and small autopilot, seen only by broadcast.

Each moving obstacle of a scenario is a simulated vehicle like a team member (its own FMU in a
gateway, system id after the team's). This module is

- **its autopilot** (``python -m quadcosim.controller.obstacle_pilot --config RUN.toml``, or
  :func:`fly_obstacles`): a backstepping :class:`~quadcosim.controller.cascade.Cascade` per
  obstacle flying its scripted path (:func:`quadcosim.controller.path.obstacle_pilot_path`)
  over its HIL link, in lockstep with its gateway;
- **its broadcast**: ``GLOBAL_POSITION_INT`` at ``broadcast_rate`` (≥ 10 Hz of simulation
  time), over UDP from local port ``18570 + i + offset`` (its ground-station port, vehicle
  index ``i``) to the team's traffic port (``14560 + offset``), system id ``i + 1``;
- **the team's receiver** (:class:`TrafficReceiver`): the team's planner learns of obstacles
  only from these decoded broadcasts.

Determinism: an obstacle broadcasts at the first of its control steps at or after each
multiple of the broadcast period ``P``, stamping ``time_boot_ms`` with its simulation time.
At team time ``t`` the receiver uses, for every obstacle, the latest broadcast stamped at or
before ``t`` — which it can compute from ``P`` and ``dt`` — and waits for exactly that one
(bounded by ``broadcast_wait`` wall seconds, after which it goes on with the latest it has and
warns). So the team sees the same reports on every run, however the processes are scheduled.
"""

from __future__ import annotations

import logging
import math
import select
import socket
import struct
import sys
import time
from collections.abc import Sequence

import numpy as np

from quadcosim import hil, ports
from quadcosim.geo import Home, geodetic_to_ned, ned_to_geodetic

from .autopilot import HilClient, controls_from_omega

log = logging.getLogger(__name__)

MSG_GLOBAL_POSITION_INT = 33
_GPI = struct.Struct("<IiiiihhhH")


def encode_global_position_int(enc: hil.Encoder, time_usec: int, position, velocity, yaw: float, home: Home) -> bytes:
    """``GLOBAL_POSITION_INT`` frame: position NED [m] about ``home``, velocity NED [m/s], yaw [rad].

    On the wire: ``time_boot_ms`` = time_usec // 1000, lat/lon [degE7], alt AMSL and
    relative_alt (above home) [mm], velocity [cm/s], heading [cdeg] in [0, 36000).
    """
    lat, lon, alt = ned_to_geodetic(float(position[0]), float(position[1]), float(position[2]), home)
    hdg = int(round(math.degrees(yaw) * 100.0)) % 36000

    def clamp16(v: float) -> int:
        return max(-32768, min(32767, int(round(v * 100.0))))

    payload = _GPI.pack(
        int(time_usec // 1000) & 0xFFFFFFFF,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1e3)),
        int(round(-float(position[2]) * 1e3)),
        clamp16(velocity[0]),
        clamp16(velocity[1]),
        clamp16(velocity[2]),
        hdg,
    )
    return enc.frame(MSG_GLOBAL_POSITION_INT, payload)


def decode_global_position_int(payload: bytes, home: Home) -> tuple[int, np.ndarray, np.ndarray]:
    """(time_boot_ms, position NED [m] about ``home``, velocity NED [m/s]) of a padded payload."""
    ms, lat, lon, alt, _rel, vx, vy, vz, _hdg = _GPI.unpack(payload)
    x, y, z = geodetic_to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3, home)
    return ms, np.array([x, y, z]), np.array([vx, vy, vz]) * 0.01


def broadcast_period_usec(rate: float) -> int:
    """Broadcast period [µs] of a rate [Hz]."""
    if not (math.isfinite(rate) and rate > 0):
        raise ValueError(f"broadcast_rate must be > 0 [Hz], got {rate!r}")
    return int(round(1e6 / rate))


def broadcast_stamp_ms(t_usec: int, period_usec: int, dt_usec: int) -> int:
    """``time_boot_ms`` of the latest broadcast sent at or before simulation time ``t_usec``.

    Broadcast k goes out at the first control step at or after k·P, i.e. at
    ceil(k·P / dt)·dt.
    """
    k = t_usec // period_usec
    while k > 0:
        sent = -(-k * period_usec // dt_usec) * dt_usec
        if sent <= t_usec:
            return sent // 1000
        k -= 1
    return 0


class TrafficReceiver:
    """The team's view of the moving obstacles: their decoded broadcasts (UDP, loopback).

    Parameters
    ----------
    scenario : Scenario
    port : int
        UDP port to listen on (the run's traffic port, offset included).
    offset : int
        The run's port offset (to know each obstacle's source port).
    home : Home
    """

    def __init__(self, scenario, port: int, offset: int, home: Home) -> None:
        self.home = home
        self.dt_usec = int(round(scenario.dt * 1e6))
        n_team = len(scenario.team)
        self.names = {n_team + k + 1: ob.name for k, ob in enumerate(scenario.moving_obstacles)}
        self.period = {ob.name: broadcast_period_usec(ob.broadcast_rate) for ob in scenario.moving_obstacles}
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(("127.0.0.1", port))
        except OSError as exc:
            self.sock.close()
            raise ConnectionError(f"cannot listen for obstacle broadcasts on UDP 127.0.0.1:{port}: {exc.strerror}; "
                                  "choose another port offset") from exc  # fmt: skip
        # obstacles may run ahead of the team; their reports wait here until read
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.setblocking(False)
        self.parser = hil.FrameParser(accept_msgids=(MSG_GLOBAL_POSITION_INT,))
        #: name -> {time_boot_ms: position NED}
        self.reports: dict[str, dict[int, np.ndarray]] = {n: {} for n in self.period}
        self.late = 0
        self.datagrams = 0

    def close(self) -> None:
        self.sock.close()

    def drain(self) -> None:
        """Read every datagram waiting (garbage is counted by the parser and dropped)."""
        while True:
            try:
                data = self.sock.recv(65535)
            except (BlockingIOError, InterruptedError):
                return
            self.datagrams += 1
            for frame in self.parser.feed(data):
                name = self.names.get(frame.sysid)
                if name is None:
                    continue
                ms, pos, _vel = decode_global_position_int(frame.payload, self.home)
                self.reports[name][ms] = pos
            self.parser.reset()  # a datagram is whole; nothing carries over

    def tracks_at(self, t_usec: int, wait: float = 30.0) -> dict[str, tuple[float, np.ndarray]]:
        """The report of every obstacle valid at team time ``t_usec``: name -> (t_report [s], NED [m]).

        Waits (up to ``wait`` wall seconds in all) for reports not yet received; with
        ``wait = 0`` (real time) it takes the latest report stamped at or before ``t_usec``.
        """
        out: dict[str, tuple[float, np.ndarray]] = {}
        deadline = None
        self.drain()  # every step: datagrams must not pile up beyond the socket's buffer
        for name, period in self.period.items():
            want = broadcast_stamp_ms(t_usec, period, self.dt_usec)
            got = self.reports[name]
            while want not in got and wait > 0:
                self.drain()
                if want in got:
                    break
                if deadline is None:
                    deadline = time.monotonic() + wait
                left = deadline - time.monotonic()
                if left <= 0:
                    self.late += 1
                    if self.late == 1 or self.late % 100 == 0:
                        log.warning("no broadcast of %s stamped %d ms after %.1f s; using the latest received (run no longer deterministic)",
                                    name, want, wait)  # fmt: skip
                    break
                select.select([self.sock], [], [], min(left, 0.1))
            if want in got:
                out[name] = (want / 1000.0, got[want])
                for ms in [m for m in got if m < want]:
                    del got[ms]
            else:
                older = [m for m in got if m <= want]
                if older:
                    m = max(older)
                    out[name] = (m / 1000.0, got[m])
        return out


# -- the obstacles' autopilot ---------------------------------------------------------------------


def fly_obstacles(scenario, cfg) -> int:
    """Fly every moving obstacle of ``scenario`` along its path, broadcasting its position.

    ``cfg`` is the run's :class:`~quadcosim.controller.team.RunConfig`. Returns the number of
    control steps flown.
    """
    from .path import obstacle_pilot_path
    from .autopilot import LinkClosed
    from .team import FleetLink, RunEnded, build_cascade
    from .types import PositionReference

    obs = scenario.moving_obstacles
    n_team = len(scenario.team)
    dt = scenario.dt
    end_usec = scenario.steps * int(round(dt * 1e6))
    home = Home(scenario.home.lat, scenario.home.lon, scenario.home.alt)
    paths = [obstacle_pilot_path(ob, corner_radius=scenario.path.corner_radius) for ob in obs]
    cascades = [build_cascade(ob.vehicle, "backstepping") for ob in obs]
    periods = [broadcast_period_usec(ob.broadcast_rate) for ob in obs]
    last_k = [-1] * len(obs)
    clients = []
    socks = []
    encoders = []
    steps = 0
    fleet = None
    try:
        for k, ob in enumerate(obs):
            i = n_team + k
            clients.append(HilClient(i + 1, ports.hil_port(i, cfg.port_offset), home=home, name=f"obstacle {i} ({ob.name})"))
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", ports.gcs_local_port(i, cfg.port_offset)))
            socks.append(s)
            encoders.append(hil.Encoder(i + 1, hil.AUTOPILOT_COMPONENT_ID))
        deadline = time.monotonic() + cfg.connect_timeout
        for c in clients:
            c.connect(timeout=max(0.1, deadline - time.monotonic()))
        lockstep = scenario.mode == "lockstep"
        grace = None if lockstep else max(0, end_usec - int(0.5e6))
        fleet = FleetLink(clients, cfg.frame_timeout, grace, cfg.pilot_spin_wait)
        while True:
            try:
                fresh = fleet.gather(need_all=lockstep)
            except RunEnded:
                break
            for k in fresh:
                c = clients[k]
                st = c.state
                t_us = c.time_usec
                sample = paths[k](t_us / 1e6)
                ref = PositionReference(position=sample.position, velocity=sample.velocity, acceleration=sample.acceleration)
                out = cascades[k].step(st, ref, dt)
                u, _ = controls_from_omega(out.omega, cascades[k].params.omega_max)
                try:
                    c.send_controls(u, armed=True, lockstep=lockstep)
                except LinkClosed:
                    if grace is None or t_us < grace:
                        raise
                    continue  # real time: its gateway ended while older frames were answered
                kb = t_us // periods[k]
                if kb > last_k[k]:
                    last_k[k] = kb
                    frame = encode_global_position_int(encoders[k], t_us, st.position, st.velocity, float(st.euler[2]), home)
                    socks[k].sendto(frame, ("127.0.0.1", cfg.traffic_port))
            steps += 1
            if all(c.time_usec >= end_usec for c in clients):
                break
    finally:
        if fleet is not None:
            fleet.close()
        for c in clients:
            c.close()
        for s in socks:
            s.close()
    return steps


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quadcosim.controller.obstacle_pilot --config RUN.toml``: exit 0 done, 2 bad config, 3 link failure."""
    from .autopilot import LinkClosed
    from .team import process_main

    def fly(scenario, cfg) -> None:
        if scenario.moving_obstacles:
            fly_obstacles(scenario, cfg)

    return process_main(argv, "python -m quadcosim.controller.obstacle_pilot", __doc__.splitlines()[0],
                        "obstacle pilot", fly, (LinkClosed, TimeoutError, ConnectionError, OSError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
