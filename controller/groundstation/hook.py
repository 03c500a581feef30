"""The team's ground-station links: one PX4-style link per vehicle and the step hook that serves
them from the team's lockstep."""

from __future__ import annotations

import logging
import os
import select
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from quadcosim.controller.autopilot.cascades import nominal_params
from quadcosim.controller.laws.cascade import Cascade, CascadeOutput
from quadcosim.controller.laws.types import VehicleState

if TYPE_CHECKING:
    from quadcosim.controller.groundstation.vehicle_api import VehicleSnapshot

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


#: wall time [s] between two looks for a ground station's datagrams (one poll of every link's
#: sockets at once; a link with none waiting is not read)
GROUND_IO_PERIOD = 0.002
#: streams due within this wall time [s] are published together (less than a control step)
GROUND_PUBLISH_EARLY = 0.002
#: wall time [s] between two runs of a link's own timers (failsafes, parameter broadcasts,
#: mission retries, pre-flight disarm) when no datagram came
GROUND_TIMER_PERIOD = 0.02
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
                     ) -> tuple[GroundLinkHook, list]:  # fmt: skip
    """One :class:`~quadcosim.controller.groundstation.link.GroundLink` per team vehicle and the step hook
    that serves them (:class:`GroundLinkHook`: reads a link when a datagram waits, publishes its
    state when a stream is due, wall clock).

    With ``planner`` the ground stations command the team
    (:class:`~quadcosim.controller.groundstation.fleet.TeamCommander`: the leader takes commands, the
    followers keep the formation; the parameters of :func:`~quadcosim.controller.groundstation.fleet.team_parameters`);
    without, they only watch (:class:`ScenarioCommands`). Signing defaults to
    :func:`signing_from_env`.

    Returns ``(hook, links)``; close the links and the hook after the flight.
    """
    from quadcosim.controller.groundstation.fleet import (
        TeamCommander,
        preload_path_mission,
        team_parameters,
    )
    from quadcosim.controller.groundstation.flight_settings import FlightSettings
    from quadcosim.controller.groundstation.link import GroundLink

    env_key, env_require = signing_from_env()
    from quadcosim.controller.groundstation.signing import ReplayGuard, parse_key

    key = signing_key if signing_key is not None else (parse_key(env_key) if env_key else None)
    require = env_require if require_signing is None else require_signing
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
    return GroundLinkHook(scenario, links, team), links


class GroundLinkHook:
    """The step hook of the team's ground-station links (see :func:`ground_link_hook`).

    Each control step it hands the vehicle's state to the team's commander (the leader's mode
    logic runs in simulation time); on the wall clock it reads a link only when one of its
    sockets holds a datagram (looked for every :data:`GROUND_IO_PERIOD`, one poll for all
    links), runs the link's timers every :data:`GROUND_TIMER_PERIOD`, and builds and publishes
    the vehicle's snapshot only when one of its streams is due (with those due within
    :data:`GROUND_PUBLISH_EARLY`).

    Call it as a ``StepHook`` (index, state, output, armed, mode), or, on the team's hot path,
    :meth:`step_values` with the state's and the cascade's plain floats.
    """

    def __init__(self, scenario, links: list, team) -> None:
        from quadcosim.core import waiting

        self.scenario = scenario
        self.links = links
        self.team = team
        self.home = (scenario.home.lat, scenario.home.lon, scenario.home.alt)
        self.starts = [np.array(v.position, dtype=float) for v in scenario.team]
        self.yaws = [float(v.yaw) for v in scenario.team]
        self.wmax = [nominal_params(v.vehicle).omega_max for v in scenario.team]
        self._poller = waiting.make_poller()
        self._owner: dict[int, int] = {}
        for i, link in enumerate(links):
            for ch in link.channels:
                fd = ch.sock.fileno()
                self._poller.register(fd, select.POLLIN)
                self._owner[fd] = i
        now = time.monotonic()
        self._next_look = now
        self._readable = [False] * len(links)
        self._next_timers = [now] * len(links)
        self._next_due = [link.next_due for link in links]
        #: reads of a link that held datagrams (a command may have changed the cascades' gains)
        self.commands_served = 0

    def __call__(self, i: int, state: VehicleState, out: CascadeOutput, armed: bool, mode: str) -> None:
        """The ``StepHook`` form: vehicle ``i``'s state and cascade output objects."""
        self.step_values(i, state.values(), (*out.attitude_ref.euler.tolist(), *out.commands.as_array().tolist(),
                                        *out.omega.tolist()), armed, mode)  # fmt: skip

    def step_values(self, i: int, s: Sequence[float], v: Sequence[float], armed: bool, mode: str) -> None:
        """Vehicle ``i``'s step: ``s`` its state's 13 floats (t [s], position [m], velocity
        [m/s] NED, φ, θ, ψ [rad], p, q, r [rad/s]), ``v`` the cascade's 11 (Ω1…Ω4 [rad/s] last)."""
        team = self.team
        if team is not None:
            team.step(i, s[0], np.array(s[1:4]), np.array(s[4:7]), s[9])
        now = time.monotonic()
        if now >= self._next_look:
            self._look(now)
        link = self.links[i]
        readable = self._readable[i]
        if readable or now >= self._next_timers[i]:
            if readable:
                self.commands_served += 1
            self._readable[i] = False
            self._next_timers[i] = now + GROUND_TIMER_PERIOD
            link.poll(read=readable)  # the timers alone when the last look found no datagram
            self._next_due[i] = link.next_due
        if now + GROUND_PUBLISH_EARLY < self._next_due[i]:
            return
        link.publish(self._snapshot(i, s, v, armed, mode), early=GROUND_PUBLISH_EARLY)
        self._next_due[i] = link.next_due

    def _look(self, now: float) -> None:
        """Mark the links whose sockets hold datagrams (one poll of them all, no wait)."""
        self._next_look = now + GROUND_IO_PERIOD
        owner, readable = self._owner, self._readable
        for fd, _ev in self._poller.poll(0):
            readable[owner[fd]] = True

    def _snapshot(self, i: int, s: Sequence[float], v: Sequence[float], armed: bool, mode: str) -> VehicleSnapshot:
        """Vehicle ``i``'s :class:`~.vehicle_api.VehicleSnapshot` of this step."""
        from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
        from quadcosim.controller.groundstation.vehicle_api import (
            LandedState,
            VehicleSnapshot,
        )
        from quadcosim.core.link.messages import euler_to_quaternion

        team = self.team
        position, velocity, euler, rates = np.array(s[1:4]), np.array(s[4:7]), np.array(s[7:10]), np.array(s[10:13])
        o1, o2, o3, o4 = float(v[7]), float(v[8]), float(v[9]), float(v[10])
        if team is not None:
            fields = team.snapshot_fields(i)
            if not fields["armed"]:
                o1 = o2 = o3 = o4 = 0.0
        else:
            on_ground = mode == "takeoff" and s[3] > -0.05
            fields = dict(armed=armed, main_mode=int(MainMode.AUTO), sub_mode=int(AutoSubMode.MISSION),
                          landed_state=int(LandedState.ON_GROUND if on_ground else LandedState.IN_AIR),
                          home_ned=self.starts[i], home_yaw=self.yaws[i])  # fmt: skip
        omega = np.array((o1, o2, o3, o4))
        # Σ Ω² in numpy's order for four values (((Ω1² + Ω2²) + Ω3²) + Ω4²), without an array op
        squares = o1 * o1 + o2 * o2 + o3 * o3 + o4 * o4
        return VehicleSnapshot(
            sysid=i + 1, t_sim=s[0], position=position, velocity=velocity, euler=euler,
            quaternion=euler_to_quaternion(*euler), rates=rates, t_wall=time.monotonic(), home=self.home,
            rotor_speeds=omega, throttle=min(1.0, squares / (4.0 * self.wmax[i] ** 2)), **fields,
        )  # fmt: skip

    def close(self) -> None:
        """Release the poller of the links' sockets (the links are closed by their owner)."""
        from quadcosim.core import waiting

        waiting.close_poller(self._poller)
