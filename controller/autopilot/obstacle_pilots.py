"""Moving obstacles: UAVs with their own plant, gateway and small autopilot, seen only by broadcast.

Each moving obstacle of a scenario is a simulated vehicle like a team member (its own FMU in a
gateway, system id after the team's). This module is

- **its autopilot** (``python -m quadcosim.controller.autopilot.obstacle_pilots --config RUN.toml``, or
  :func:`fly_obstacles`): a backstepping :class:`~quadcosim.controller.laws.cascade.Cascade` per
  obstacle flying its scripted path (:func:`quadcosim.controller.team.path.obstacle_pilot_path`)
  over its HIL link, in lockstep with its gateway;
- **its broadcast**: ``GLOBAL_POSITION_INT`` at ``broadcast_rate`` (≥ 10 Hz of simulation
  time), over UDP from local port ``18570 + i + offset`` (its ground-station port, vehicle
  index ``i``) to the team's traffic port (``14560 + offset``), system id ``i + 1``;
- **the team's receiver** (:class:`~quadcosim.controller.autopilot.traffic.TrafficReceiver`):
  the team's planner learns of obstacles only from these decoded broadcasts.

How the broadcasts stay deterministic, reliable and authentic: :mod:`.traffic`.
"""


from __future__ import annotations

import logging
import socket
import sys
import time
from collections.abc import Sequence

from quadcosim.controller.autopilot.cascades import build_cascade
from quadcosim.controller.autopilot.fleet_link import FleetLink, RunEnded
from quadcosim.controller.autopilot.hil_client import HilClient, controls_from_omega
from quadcosim.controller.autopilot.process import process_main
from quadcosim.controller.autopilot.traffic import TrafficBroadcaster, broadcast_period_usec
from quadcosim.core import ports
from quadcosim.core.geo import Home
from quadcosim.core.link.framing import Encoder
from quadcosim.core.link.messages import AUTOPILOT_COMPONENT_ID, encode_global_position_int
from quadcosim.core.link.numbering import system_id

log = logging.getLogger(__name__)

# -- the obstacles' autopilot ---------------------------------------------------------------------


def fly_obstacles(scenario, cfg) -> int:
    """Fly every moving obstacle of ``scenario`` along its path, broadcasting its position.

    ``cfg`` is the run's :class:`~quadcosim.controller.autopilot.team_flight.RunConfig`. Returns the number of
    control steps flown.
    """
    from quadcosim.controller.autopilot.hil_client import LinkClosed
    from quadcosim.controller.laws.types import PositionReference
    from quadcosim.controller.team.path import obstacle_pilot_path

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
    broadcasters = []
    encoders = []
    steps = 0
    fleet = None
    try:
        for k, ob in enumerate(obs):
            i = n_team + k
            clients.append(HilClient(system_id(i), ports.hil_port(i, cfg.port_offset), home=home, name=f"obstacle {i} ({ob.name})",
                                     odometry=scenario.state_source == "ground_truth"))  # as the team flies
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            # its own port: the team takes its reports only from there (see traffic.TrafficReceiver)
            s.bind(("127.0.0.1", ports.gcs_local_port(i, cfg.port_offset)))
            broadcasters.append(TrafficBroadcaster(s, ("127.0.0.1", cfg.traffic_port), system_id(i)))
            encoders.append(Encoder(system_id(i), AUTOPILOT_COMPONENT_ID))
        deadline = time.monotonic() + cfg.connect_timeout
        for c in clients:
            c.connect(timeout=max(0.1, deadline - time.monotonic()))
        lockstep = scenario.mode == "lockstep"
        grace = None if lockstep else max(0, end_usec - int(0.5e6))
        fleet = FleetLink(clients, cfg.frame_timeout, grace, cfg.pilot_spin_wait if lockstep else 0.0)  # real time never spins
        while True:
            try:
                fresh = fleet.gather(need_all=lockstep)
            except RunEnded:
                break
            for b in broadcasters:
                b.serve_requests()  # broadcasts the team missed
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
                    broadcasters[k].broadcast(t_us // 1000, frame)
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
    """``python -m quadcosim.controller.autopilot.obstacle_pilots --config RUN.toml``: exit 0 done, 2 bad config, 3 link failure."""
    from quadcosim.controller.autopilot.hil_client import LinkClosed

    def fly(scenario, cfg) -> None:
        if scenario.moving_obstacles:
            fly_obstacles(scenario, cfg)

    return process_main(argv, "python -m quadcosim.controller.autopilot.obstacle_pilots", __doc__.splitlines()[0],
                        "obstacle pilot", fly, (LinkClosed, TimeoutError, ConnectionError, OSError, ValueError))


if __name__ == "__main__":
    sys.exit(main())
