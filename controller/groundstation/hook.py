"""The team's ground-station links: one PX4-style link per vehicle and the step hook that serves
them from the team's lockstep."""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from quadcosim.controller.autopilot.cascades import nominal_params
from quadcosim.controller.laws.cascade import Cascade, CascadeOutput
from quadcosim.controller.laws.types import VehicleState

if TYPE_CHECKING:
    from quadcosim.controller.autopilot.team_flight import StepHook
log = logging.getLogger(__name__)


class ScenarioCommands:
    """Ground-station commands of a watch-only link (no planner to command): every request (arm,
    mode, mission, set-point …) is refused with ``MAV_RESULT_DENIED`` and the reason. Runs of the
    controller process command the team through :class:`~quadcosim.controller.groundstation.fleet.TeamCommander`."""

    REASON = "this vehicle is flown by its scenario file; commands are not accepted"

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        from pymavlink.dialects.v20 import common as mavlink
        from quadcosim.controller.groundstation.vehicle_api import Outcome

        def refuse(*_args: object, **_kwargs: object) -> Outcome:
            return Outcome(mavlink.MAV_RESULT_DENIED, self.REASON)

        return refuse


#: wall time [s] between two reads of a ground-station link (its fastest stream is 200 Hz)
GROUND_IO_PERIOD = 0.002
#: environment variables of the ground-station signing (kept out of the results folder's files)
SIGNING_KEY_ENV = "QUADCOSIM_SIGNING_KEY"
REQUIRE_SIGNING_ENV = "QUADCOSIM_REQUIRE_SIGNING"


def signing_from_env() -> tuple[str | None, bool]:
    """``(key, require)`` of the ground-station links from the environment.

    ``QUADCOSIM_SIGNING_KEY``: 64 hex digits (the 32-byte key) or a passphrase (its SHA-256);
    ``QUADCOSIM_REQUIRE_SIGNING=1`` refuses unsigned messages. The runner's processes inherit them.
    """
    key = os.environ.get(SIGNING_KEY_ENV) or None
    return key, os.environ.get(REQUIRE_SIGNING_ENV, "") == "1"


def ground_link_hook(scenario, offset: int, planner=None, cascades: Sequence[Cascade] = (), *,
                     signing_key: str | bytes | None = None, require_signing: bool | None = None,
                     ) -> tuple[StepHook, list]:  # fmt: skip
    """One :class:`~quadcosim.controller.groundstation.link.GroundLink` per team vehicle and the step hook
    that polls each every step and publishes its state when a stream is due (wall clock).

    With ``planner`` the ground stations command the team
    (:class:`~quadcosim.controller.groundstation.fleet.TeamCommander`: the leader takes commands, the
    followers keep the formation; the parameters of :func:`~quadcosim.controller.groundstation.fleet.team_parameters`);
    without, they only watch (:class:`ScenarioCommands`). Signing defaults to
    :func:`signing_from_env`.

    Returns ``(hook, links)``; close the links after the flight.
    """
    from quadcosim.controller.groundstation.fleet import (
        TeamCommander,
        preload_path_mission,
        team_parameters,
    )
    from quadcosim.controller.groundstation.flight_settings import FlightSettings
    from quadcosim.controller.groundstation.link import GroundLink
    from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
    from quadcosim.controller.groundstation.vehicle_api import (
        LandedState,
        VehicleSnapshot,
    )
    from quadcosim.core.link.messages import euler_to_quaternion

    env_key, env_require = signing_from_env()
    from quadcosim.controller.groundstation.signing import ReplayGuard, parse_key

    key = signing_key if signing_key is not None else (parse_key(env_key) if env_key else None)
    require = env_require if require_signing is None else require_signing
    home = (scenario.home.lat, scenario.home.lon, scenario.home.alt)
    team = TeamCommander(planner, scenario) if planner is not None else None
    rows = team_parameters(planner, cascades) if planner is not None else []
    links = []
    guard = ReplayGuard()  # one replay state for every channel of the team: a message is used once
    # one set of PX4 parameters for the team: every vehicle's link shows (and sets) the same values
    settings = team.settings if team is not None else FlightSettings()
    try:
        for i, _v in enumerate(scenario.team):
            if team is None:
                commands = ScenarioCommands()
            else:
                commands = team.leader_commands() if i == team.leader else team.follower_commands(i + 1)
            link = GroundLink(i + 1, commands, offset, signing_key=key, require_signing=require, replay_guard=guard,
                              settings=settings)
            links.append(link)
            for row in rows:
                link.register_param(row)
            if team is not None and i == team.leader:
                preload_path_mission(link, team, scenario)
    except OSError:
        for link in links:
            link.close()
        raise
    starts = [np.array(v.position, dtype=float) for v in scenario.team]
    wmax = [nominal_params(v.vehicle).omega_max for v in scenario.team]
    no_rotors = np.zeros(4)

    next_io = [0.0] * len(links)

    def hook(i: int, state: VehicleState, out: CascadeOutput, armed: bool, mode: str) -> None:
        if team is not None:
            team.step(i, state.t, state.position, state.velocity, float(state.euler[2]))
        now = time.monotonic()
        if now < next_io[i]:
            return  # the sockets are read at most every GROUND_IO_PERIOD of wall time
        next_io[i] = now + GROUND_IO_PERIOD
        link = links[i]
        link.poll()
        if not link.due():
            return
        if team is not None:
            fields = team.snapshot_fields(i)
            omega = out.omega if fields["armed"] else no_rotors
        else:
            on_ground = mode == "takeoff" and state.position[2] > -0.05
            fields = dict(armed=armed, main_mode=int(MainMode.AUTO), sub_mode=int(AutoSubMode.MISSION),
                          landed_state=int(LandedState.ON_GROUND if on_ground else LandedState.IN_AIR),
                          home_ned=starts[i], home_yaw=float(scenario.team[i].yaw))  # fmt: skip
            omega = out.omega
        link.publish(VehicleSnapshot(
            sysid=i + 1, t_sim=state.t, position=state.position, velocity=state.velocity, euler=state.euler,
            quaternion=euler_to_quaternion(*state.euler), rates=state.rates, t_wall=time.monotonic(), home=home,
            rotor_speeds=omega, throttle=min(1.0, float(np.sum(omega**2)) / (4.0 * wmax[i] ** 2)), **fields,
        ))  # fmt: skip

    return hook, links
