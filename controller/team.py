"""The controller process: the autopilot of every team vehicle, flying them in lockstep.

Run as ``python -m quadcosim.controller.team --config RUN.toml`` (the scenario runner does) or
call :func:`fly_team`. It connects to each team vehicle's gateway over its HIL link
(:class:`~quadcosim.controller.autopilot.HilClient`), builds one
:class:`~quadcosim.controller.cascade.Cascade` per vehicle (nominal parameters from the vehicle
definition, inner loop ``anfis`` or ``backstepping``) and the
:class:`~quadcosim.controller.planner.TeamPlanner`, and flies:

**Lockstep for the team.** Each step gathers every vehicle's frame set for the same simulation
time (nothing is sent until all are in), learns the obstacles' positions for that time from
their broadcasts (:class:`~quadcosim.controller.obstacle_pilot.TrafficReceiver`), runs the
planner and the cascades, and only then answers every vehicle: all answers go out before the
next gather, so the team shares one round trip per step instead of paying one per vehicle.
The result depends only on the bytes received, so a run is deterministic.

**Real time** (gateways pacing the plant to the wall clock): every frame set is answered as
soon as it arrives, with the latest state of the others for the planner.

Start ``hover``: the gateways start the vehicles in flight, armed from the first answer.
Start ``ground``: the vehicles rest on the ground, are armed at the first answer and take off
along the planner's climb to the formation altitude (mode ``takeoff``), then fly.

Per vehicle it writes the raw control CSV (:mod:`.telemetry_log`) and, every ~0.2 s of wall
time, a status file (JSON: ``t`` [s], ``steps``, ``phase``) for the progress bar. Exit status:
0 done, 2 bad config, 3 a link failed (its message on stderr and in the status file), 130
interrupted.

Run config (TOML, all paths relative to the working directory, which is the results folder)::

    scenario = "scenario.toml"     # the scenario as run
    port_offset = 0                # HIL port of vehicle i: 4560 + i + offset
    traffic_port = 14560           # UDP port where obstacle broadcasts arrive (offset included)
    controller = "anfis"           # inner loop override ("" = the scenario's)
    raw_dir = "raw"                # control CSVs: raw/<sysid>_<name>.control.csv
    status_file = ".run/status.json"
    connect_timeout = 60.0         # s wall, waiting for a gateway to listen
    frame_timeout = 30.0           # s wall, waiting for a frame set before giving up
    broadcast_wait = 30.0          # s wall, waiting for an obstacle broadcast before going on
    ground_links = false           # one GroundLink per team vehicle (PX4-style UDP to ground stations)
    spin_wait = 0.0005             # s wall: non-blocking polls before a lockstep wait blocks (quadcosim.waiting)
    pilot_spin_wait = 0.0005       # s wall: the same for the obstacle pilots' process
"""

from __future__ import annotations

import argparse
import functools
import json
import logging
import os
import select
import signal
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from quadcosim import ports, waiting
from quadcosim.geo import Home

from .autopilot import HilClient, LinkClosed
from .cascade import Cascade, CascadeOutput
from .params import NominalParams
from .position import PositionController
from .telemetry_log import ControlLog
from .types import PositionReference, VehicleState

log = logging.getLogger(__name__)

INNER_LOOPS = ("anfis", "backstepping")


@dataclass(frozen=True)
class RunConfig:
    """The controller process's settings (see the module docstring for each key)."""

    scenario: str = "scenario.toml"
    port_offset: int = 0
    traffic_port: int = ports.TRAFFIC_BASE
    controller: str = ""
    raw_dir: str = "raw"
    status_file: str = ".run/status.json"
    connect_timeout: float = 60.0
    frame_timeout: float = 30.0
    broadcast_wait: float = 30.0
    ground_links: bool = False
    spin_wait: float = waiting.DEFAULT_SPIN
    pilot_spin_wait: float = waiting.DEFAULT_SPIN


def load_run_config(path: str | Path) -> RunConfig:
    """Read a run config TOML; unknown keys and wrong types raise ValueError naming the key."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: cannot read the run config: {exc}") from exc
    known = {f.name: f for f in fields(RunConfig)}
    errors = []
    kwargs = {}
    for key, value in raw.items():
        f = known.get(key)
        if f is None:
            errors.append(f"{key}: unknown key; allowed: {', '.join(known)}")
            continue
        want = type(getattr(RunConfig(), key))
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, want) or (isinstance(value, bool) and want is not bool):
            errors.append(f"{key}: must be {want.__name__}, got {value!r}")
            continue
        kwargs[key] = value
    cfg = RunConfig(**kwargs)
    if cfg.controller and cfg.controller not in INNER_LOOPS:
        errors.append(f"controller: {cfg.controller!r} is not an inner loop; allowed: {', '.join(INNER_LOOPS)} or \"\"")
    if errors:
        raise ValueError(f"{path}: " + "; ".join(errors))
    return cfg


def dump_run_config(cfg: RunConfig) -> str:
    """TOML text of a run config."""
    import tomli_w

    return tomli_w.dumps({f.name: getattr(cfg, f.name) for f in fields(cfg)})


# -- building the controllers ---------------------------------------------------------------


@functools.lru_cache(maxsize=32)
def nominal_params(vehicle: str) -> NominalParams:
    """The autopilot's nominal parameters from vehicle definition ``vehicle`` (as the plant
    reads it); read once per name (the parameters are immutable)."""
    from quadcosim.vehicle import VehicleError, load_vehicle

    try:
        values = load_vehicle(vehicle)
    except VehicleError:
        # scenario names the ICRA 2005 set "icra2005"; its file is os4_icra2005.toml
        values = load_vehicle(f"os4_{vehicle}")
    return NominalParams.from_mapping(values)


def make_inner_loop(kind: str, params: NominalParams):
    """The inner loop ``kind`` (``anfis`` or ``backstepping``) for a vehicle of ``params``."""
    if kind == "anfis":
        from .anfis_controller import AnfisAttitudeController

        return AnfisAttitudeController(params)
    if kind == "backstepping":
        from .attitude import BacksteppingAttitude

        return BacksteppingAttitude(params)
    raise ValueError(f"inner loop {kind!r} is unknown; allowed: {', '.join(INNER_LOOPS)}")


def make_estimator(scenario, home: Home):
    """The state estimator of one team vehicle when the scenario flies on estimates
    (``state_source = "estimator"``), else None (ground truth)."""
    if scenario.state_source != "estimator":
        return None
    from .estimator import StateEstimator

    return StateEstimator(home)


def build_cascade(vehicle: str, inner: str) -> Cascade:
    """One vehicle's cascade: default outer loop, inner loop ``inner``, nominal params of ``vehicle``."""
    p = nominal_params(vehicle)
    return Cascade(p, PositionController(p), make_inner_loop(inner, p))


# -- the lockstep exchange ---------------------------------------------------------------------


class RunEnded(LinkClosed):
    """Every gateway closed its link at the end of a real-time run."""


class FleetLink:
    """The HIL links of several vehicles, gathered together.

    Parameters
    ----------
    clients : sequence of HilClient
        Connected clients.
    frame_timeout : float
        Wall seconds to wait for a frame set before :meth:`gather` raises.
    end_grace_usec : int, optional
        Links closed after this simulation time [µs] mark the end of the run (real time:
        :class:`RunEnded`), not a failure.
    """

    def __init__(self, clients: Sequence[HilClient], frame_timeout: float = 30.0, end_grace_usec: int | None = None,
                 spin_wait: float = waiting.DEFAULT_SPIN) -> None:
        self.clients = list(clients)
        self.frame_timeout = frame_timeout
        self.spin_wait = spin_wait  # s wall, see quadcosim.waiting
        #: real time: a link closed after this time is the end of the run, not a failure
        self.end_grace_usec = end_grace_usec
        self.poller = waiting.make_poller()
        self.by_fd = {}
        self.index = {}
        for i, c in enumerate(self.clients):
            self.poller.register(c.fileno(), select.POLLIN)
            self.by_fd[c.fileno()] = c
            self.index[c.fileno()] = i
        #: wall time [s] waiting for frames, and the part of it spent reading and decoding them
        self.wait_time = 0.0
        self.receive_time = 0.0

    def gather(self, need_all: bool = True, timeout: float | None = None) -> list[int]:
        """Wait until every client (or, with ``need_all=False``, any) has a fresh frame set.

        Re-sent frame sets are answered again on the way. Returns the indices of fresh clients.

        Raises
        ------
        LinkClosed
            A gateway closed its link.
        TimeoutError
            No frame set within ``frame_timeout`` (names the vehicles waited for).
        """
        t0 = time.monotonic()
        limit = self.frame_timeout if timeout is None else timeout
        clients = self.clients
        # counted as they come (one pass per gather, not one per poll: teams may be large)
        is_fresh = [c.fresh for c in clients]
        count = sum(is_fresh)
        want = len(clients) if need_all else 1
        while count < want:
            for i in self.arrivals(max(0.0, limit - (time.monotonic() - t0)), _started=t0):
                if not is_fresh[i]:
                    is_fresh[i] = True
                    count += 1
        return [i for i, f in enumerate(is_fresh) if f]

    def arrivals(self, timeout: float | None = None, _started: float | None = None) -> list[int]:
        """Wait until at least one client completes a new frame set; return the indices of those
        that did (in the order their links were read). Re-sent sets are answered on the way.

        Raises
        ------
        LinkClosed
            A gateway closed its link before its frame set came (at its end time the last set
            still arrives first: it is returned, the close is not an error).
        TimeoutError
            Nothing within ``timeout`` [s wall] (default ``frame_timeout``); names the vehicles
            whose frames are not in.
        """
        entered = time.monotonic()
        try:
            return self._arrivals(entered if _started is None else _started, self.frame_timeout if timeout is None else timeout)
        finally:
            self.wait_time += time.monotonic() - entered

    def _arrivals(self, t0: float, limit: float) -> list[int]:
        clients = self.clients
        index = self.index
        new: list[int] = []
        while True:
            if not self.by_fd and all(c.closed and not c.fresh for c in clients):
                if self.end_grace_usec is not None and all(c.time_usec >= self.end_grace_usec for c in clients):
                    raise RunEnded("every gateway ended its run")
                raise LinkClosed(f"every gateway closed its HIL link (t = {clients[0].t:.3f} s)")
            waited = time.monotonic() - t0
            if waited > limit:
                missing = ", ".join(c.name for c in clients if not c.fresh)
                raise TimeoutError(f"no sensor frames from {missing} for {limit:g} s (t = {clients[0].t:.3f} s)")
            for fd, _ev in waiting.poll(self.poller, min(100.0, (limit - waited) * 1000.0 + 1.0), self.spin_wait):
                c = self.by_fd[fd]
                was_fresh = c.fresh
                r0 = time.perf_counter()
                try:
                    got = c.receive()
                    self.receive_time += time.perf_counter() - r0
                    if got:
                        c.answer_repeat()
                except LinkClosed:
                    # A gateway at its end time closes the link right after its last frame
                    # set; that set is still to be answered, the others still to be gathered.
                    self.poller.unregister(fd)
                    del self.by_fd[fd]
                    if not c.fresh and (self.end_grace_usec is None or c.time_usec < self.end_grace_usec):
                        raise
                    # (real time: the gateway's last frames may come while older ones are still
                    # being answered; its close at the end is not a failure)
                if not was_fresh and c.fresh:
                    new.append(index[fd])
            if new:
                return new

    def close(self) -> None:
        for c in self.clients:
            c.close()
        waiting.close_poller(self.poller)


# -- status file ------------------------------------------------------------------------------


class Status:
    """The progress/status file the runner reads (JSON, written atomically)."""

    def __init__(self, path: str | Path | None, every: float = 0.2) -> None:
        self.path = Path(path) if path else None
        self.every = every
        self._next = 0.0
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)

    def write(self, force: bool = False, **data: object) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.every
        tmp = self.path.with_name(self.path.name + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(data), encoding="utf-8")
        os.replace(tmp, self.path)


# -- the team -------------------------------------------------------------------------------------


@dataclass
class TeamTiming:
    """Wall time [s] the process spent, by part."""

    steps: int = 0
    wall: float = 0.0
    wait: float = 0.0
    #: the part of ``wait`` spent reading and decoding the frames that came in
    receive: float = 0.0
    planner: float = 0.0
    cascades: float = 0.0
    traffic: float = 0.0
    #: answering the gateways and writing the control CSVs
    io: float = 0.0
    #: CPU time of this process over the flight (user + system): unlike the wall times above,
    #: it does not count time the machine gave to other processes
    cpu: float = 0.0

    def as_dict(self) -> dict[str, float]:
        d = {k: getattr(self, k) for k in ("steps", "wall", "wait", "receive", "planner", "cascades", "traffic", "io", "cpu")}
        if self.steps:
            d["per_step_us"] = 1e6 * self.wall / self.steps
            d["per_step_control_us"] = 1e6 * (self.planner + self.cascades) / self.steps
        return d


#: hook called every control step for each team vehicle: (index, state, output, armed, mode)
StepHook = Callable[[int, VehicleState, CascadeOutput, bool, str], None]


class ScenarioCommands:
    """Ground-station commands of a watch-only link (no planner to command): every request (arm,
    mode, mission, set-point …) is refused with ``MAV_RESULT_DENIED`` and the reason. Runs of the
    controller process command the team through :class:`~quadcosim.controller.gcs.fleet.TeamCommander`."""

    REASON = "this vehicle is flown by its scenario file; commands are not accepted"

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        from .gcs.vehicle_api import Outcome
        from pymavlink.dialects.v20 import common as mavlink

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
    """One :class:`~quadcosim.controller.groundlink.GroundLink` per team vehicle and the step hook
    that polls each every step and publishes its state when a stream is due (wall clock).

    With ``planner`` the ground stations command the team
    (:class:`~quadcosim.controller.gcs.fleet.TeamCommander`: the leader takes commands, the
    followers keep the formation; the parameters of :func:`~quadcosim.controller.gcs.fleet.team_parameters`);
    without, they only watch (:class:`ScenarioCommands`). Signing defaults to
    :func:`signing_from_env`.

    Returns ``(hook, links)``; close the links after the flight.
    """
    from quadcosim.hil import euler_to_quaternion

    from .gcs.fleet import TeamCommander, preload_path_mission, team_parameters
    from .gcs.px4_modes import AutoSubMode, MainMode
    from .gcs.vehicle_api import LandedState, VehicleSnapshot
    from .groundlink import GroundLink

    env_key, env_require = signing_from_env()
    from .gcs.signing import parse_key

    key = signing_key if signing_key is not None else (parse_key(env_key) if env_key else None)
    require = env_require if require_signing is None else require_signing
    home = (scenario.home.lat, scenario.home.lon, scenario.home.alt)
    team = TeamCommander(planner, scenario) if planner is not None else None
    rows = team_parameters(planner, cascades) if planner is not None else []
    links = []
    try:
        for i, _v in enumerate(scenario.team):
            if team is None:
                commands = ScenarioCommands()
            else:
                commands = team.leader_commands() if i == team.leader else team.follower_commands(i + 1)
            link = GroundLink(i + 1, commands, offset, signing_key=key, require_signing=require)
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
            team.step(i, state.t, state.position, state.velocity)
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
                          home_ned=starts[i])  # fmt: skip
            omega = out.omega
        link.publish(VehicleSnapshot(
            sysid=i + 1, t_sim=state.t, position=state.position, velocity=state.velocity, euler=state.euler,
            quaternion=euler_to_quaternion(*state.euler), rates=state.rates, t_wall=time.monotonic(), home=home,
            rotor_speeds=omega, throttle=min(1.0, float(np.sum(omega**2)) / (4.0 * wmax[i] ** 2)), **fields,
        ))  # fmt: skip

    return hook, links


def _fly_lockstep(fleet: FleetLink, leader: int, dt_usec: int, end_usec: int, plan: Callable[[int], None],
                  answer: Callable[[int], None], stop: Callable[[], bool] | None) -> None:  # fmt: skip
    """Lockstep for the team, pipelined: each step's planner runs as soon as the leader's frame
    set of that time is in (it needs the leader's state and the time only), and then each
    vehicle is answered as soon as its own frame set is in, while the gateway is still stepping
    the others. A vehicle's answer depends only on its own state and the step's references, so
    the order in which frames arrive changes nothing in the results. A step begins only when
    every vehicle has been answered for the one before.

    Raises
    ------
    RuntimeError
        A frame set is not of the step being answered (names the vehicle and both times).
    """
    clients = fleet.clients
    n = len(clients)
    early: list[int] = []  # fresh for the next step while the current one was still answered
    t_us = None
    while True:
        if stop is not None and stop():
            return
        lead = clients[leader]
        while not lead.fresh:
            early.extend(fleet.arrivals())
        t_us = lead.time_usec if t_us is None else t_us + dt_usec
        if lead.time_usec != t_us:
            raise RuntimeError(f"lockstep broken: {lead.name} is at t = {lead.t:.6f} s, the team at {t_us / 1e6:.6f} s")
        plan(t_us)
        answer(leader)
        answered = 1
        queue, early = early, []
        while True:
            for i in queue:
                c = clients[i]
                if i == leader or not c.fresh:
                    if c.fresh and c.time_usec > t_us:
                        early.append(i)  # the leader's next set, already back
                    continue
                if c.time_usec != t_us:
                    if c.time_usec == t_us + dt_usec:
                        early.append(i)  # answered already: the gateway sent its next set
                        continue
                    raise RuntimeError(f"lockstep broken: {c.name} is at t = {c.t:.6f} s, the team at {t_us / 1e6:.6f} s")
                answer(i)
                answered += 1
            if answered == n:
                break
            queue = fleet.arrivals()
        if t_us >= end_usec:
            return


def _fly_realtime(fleet: FleetLink, leader: int, end_usec: int, plan: Callable[[int], None],
                  answer: Callable[[int], None], stop: Callable[[], bool] | None) -> None:  # fmt: skip
    """Real time: every frame set is answered as soon as it arrives, the planner run for the
    latest time among them with the latest state of the others (once every vehicle has sent one)."""
    clients = fleet.clients
    while True:
        if stop is not None and stop():
            return
        try:
            fresh = fleet.gather(need_all=any(c.values is None for c in clients))
        except RunEnded:
            return
        t_us = max(clients[i].time_usec for i in fresh)
        plan(t_us)
        for i in fresh:
            answer(i)
        if t_us >= end_usec:
            return


def fly_team(scenario, cfg: RunConfig, hooks: Sequence[StepHook] = (), stop: Callable[[], bool] | None = None) -> TeamTiming:
    """Fly the scenario's team until its duration; return where the wall time went.

    Parameters
    ----------
    scenario : quadcosim.scenario.Scenario
    cfg : RunConfig
    hooks : sequence of StepHook
        Called after each control step per vehicle (e.g. one ground-station link per vehicle
        publishing the vehicle's state and polling for requests).
    stop : callable, optional
        Polled every step; True ends the flight early (as Ctrl-C does).

    Raises
    ------
    LinkClosed, TimeoutError, ConnectionError
        A link failed; the message names the vehicle.
    """
    from .obstacle_pilot import TrafficReceiver
    from .planner import TeamPlanner

    inner = cfg.controller or scenario.controller
    lockstep = scenario.mode == "lockstep"
    dt = scenario.dt
    dt_usec = int(round(dt * 1e6))
    end_usec = scenario.steps * dt_usec
    home = Home(scenario.home.lat, scenario.home.lon, scenario.home.alt)
    team = scenario.team
    status = Status(cfg.status_file)
    timing = TeamTiming()

    cascades = [build_cascade(v.vehicle, inner) for v in team]
    omega_max = [c.params.omega_max for c in cascades]
    planner = TeamPlanner(scenario)
    estimating = scenario.state_source == "estimator"
    logs = [ControlLog(Path(cfg.raw_dir) / f"{i + 1}_{v.name}.control.csv", scenario.results.decimation, dt, estimate=estimating)
            for i, v in enumerate(team)]  # fmt: skip
    traffic = TrafficReceiver(scenario, cfg.traffic_port, cfg.port_offset, home) if scenario.moving_obstacles else None
    # "connecting" also says the traffic port listens: obstacle pilots may start broadcasting
    status.write(force=True, phase="connecting", t=0.0, steps=0, duration=scenario.duration)
    estimators = [make_estimator(scenario, home) for _ in team]
    clients = [HilClient(i + 1, ports.hil_port(i, cfg.port_offset), home=home, name=f"vehicle {i} ({v.name})",
                         estimator=estimators[i]) for i, v in enumerate(team)]  # fmt: skip
    fleet = None
    links: list = []
    if cfg.ground_links:
        hook, links = ground_link_hook(scenario, cfg.port_offset, planner, cascades)
        hooks = (*hooks, hook)
    t_wall0 = time.monotonic()
    cpu0 = time.process_time()
    try:
        deadline = time.monotonic() + cfg.connect_timeout
        for c in clients:
            c.connect(timeout=max(0.1, deadline - time.monotonic()))
        # a link the gateway closes once its vehicle has reached the end is the end, not a failure:
        # in lockstep the leader, answered first, may see its link close while the others'
        # last frame sets are still read; in real time frames of the last 0.5 s may be in flight
        grace = end_usec if lockstep else max(0, end_usec - int(0.5e6))
        fleet = FleetLink(clients, cfg.frame_timeout, grace, cfg.spin_wait)
        status.write(force=True, phase="flying", t=0.0, steps=0, duration=scenario.duration)
        ground = scenario.start == "ground"
        climb = planner.climb_time if ground else 0.0
        # the hot path carries each state as its 13 floats; VehicleState objects are built only
        # where they are used: the leader's for the planner, every one for the hooks
        states: list[VehicleState | None] = [None] * len(team)
        leader = planner.leader
        step: list = [None, "", ()]  # the planner's output for the step being answered: refs, mode, armed

        def plan(t_us: int) -> None:
            """Run the planner for time t_us [µs] (the leader's state of that time is in)."""
            t = t_us / 1e6
            a = time.perf_counter()
            # lockstep waits for the broadcast of this very time (determinism); real time takes the latest
            tracks = traffic.tracks_at(t_us, cfg.broadcast_wait if lockstep else 0.0) if traffic is not None else None
            b = time.perf_counter()
            states[leader] = clients[leader].state if planner.senses_leader else None
            step[:] = planner.update_values(t, states, tracks), "takeoff" if t < climb else planner.mode, planner.armed
            timing.traffic += b - a
            timing.planner += time.perf_counter() - b
            timing.steps += 1
            status.write(phase="flying", t=t, steps=timing.steps, duration=scenario.duration)

        def answer(i: int) -> None:
            """Vehicle i's cascade on its fresh state and the step's reference; send, log, hooks."""
            c0 = time.perf_counter()
            client = clients[i]
            refs, mode, armed = step
            ref = refs[i]
            armed = armed[i]
            if hooks:
                # the hooks take the full output objects (the same numbers as step_floats)
                states[i] = client.state
                out = cascades[i].step(states[i], PositionReference.from_values(ref), dt)
                v = (*out.attitude_ref.euler.tolist(), *out.commands.as_array().tolist(), *out.omega.tolist())
            else:
                v = cascades[i].step_floats(client.values, ref, dt)
            e = time.perf_counter()
            try:
                client.send_rotor_speeds(v[7], v[8], v[9], v[10], omega_max[i], armed=armed, lockstep=lockstep)
            except LinkClosed:
                if grace is None or client.time_usec < grace:
                    raise
                # real time: the gateway ended while older frames were being answered
            logs[i].write_values(client.time_usec, ref[0], ref[1], ref[2], v, mode, client.values[1:10] if estimating else ())
            f = time.perf_counter()
            if hooks:
                for hook in hooks:
                    hook(i, states[i], out, armed, mode)
            timing.cascades += e - c0 + time.perf_counter() - f
            timing.io += f - e

        t_wall0 = time.monotonic()
        cpu0 = time.process_time()
        if lockstep:
            _fly_lockstep(fleet, leader, dt_usec, end_usec, plan, answer, stop)
        else:
            _fly_realtime(fleet, leader, end_usec, plan, answer, stop)
    finally:
        timing.wall = time.monotonic() - t_wall0
        timing.cpu = time.process_time() - cpu0
        if fleet is not None:
            timing.wait = fleet.wait_time
            timing.receive = fleet.receive_time
        for lg in logs:
            lg.close()
        if fleet is not None:
            fleet.close()
        for c in clients:
            c.close()
        if traffic is not None:
            traffic.close()
        for link in links:
            link.close()
        for ev in planner.events:
            log.info("planner t = %.2f s: %s: %s", ev.t, ev.kind, ev.detail)
    status.write(force=True, phase="done", t=scenario.duration, steps=timing.steps, duration=scenario.duration,
                 timing=timing.as_dict(), events=[[e.t, e.kind, e.detail] for e in planner.events])  # fmt: skip
    return timing


# -- process entry ---------------------------------------------------------------------------------


def _install_term_handler() -> None:
    """Turn SIGTERM (how the runner stops its children) into KeyboardInterrupt, as Ctrl-C is."""

    def on_term(signum, frame):  # noqa: ARG001
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)


#: Exit codes of the controller processes: done, interrupted (SIGINT/SIGTERM), bad config, run failure.
EXIT_OK, EXIT_INTERRUPTED, EXIT_CONFIG, EXIT_FAILURE = 0, 130, 2, 3


def process_main(
    argv: Sequence[str] | None,
    prog: str,
    description: str,
    label: str,
    fly: Callable[[object, RunConfig], object],
    failures: tuple[type[BaseException], ...],
    status: bool = False,
) -> int:
    """Shared entry of a controller process (``team``, ``obstacle_pilot``): ``--config RUN.toml [-v]``.

    Parses the arguments, sets up logging (``-v`` info, ``-vv`` debug), turns SIGTERM into an
    interrupt, loads the run config and its scenario, then calls ``fly(scenario, cfg)``.

    Parameters
    ----------
    argv : sequence of str or None
        Arguments (None: ``sys.argv[1:]``).
    prog, description : str
        For the argument parser.
    label : str
        Prefix of the error lines on stderr (``controller``, ``obstacle pilot``).
    fly : callable
        The process's work.
    failures : tuple of exception types
        Errors of the run itself (links, timeouts): reported in one line, exit 3.
    status : bool
        Write ``interrupted`` / ``error`` phases to the run config's status file.

    Returns
    -------
    int
        ``EXIT_OK`` (0), ``EXIT_CONFIG`` (2: the config or scenario is bad), ``EXIT_FAILURE``
        (3: one of ``failures``), ``EXIT_INTERRUPTED`` (130: SIGINT or SIGTERM).
    """
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--config", required=True, help="run config TOML (see quadcosim.controller.team)")
    parser.add_argument("-v", "--verbose", action="count", default=0)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), format="%(name)s %(levelname)s: %(message)s")
    _install_term_handler()
    from quadcosim.scenario import ScenarioError, load_scenario

    try:
        cfg = load_run_config(args.config)
        scenario = load_scenario(cfg.scenario)
    except (ValueError, ScenarioError) as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    st = Status(cfg.status_file) if status else None
    try:
        fly(scenario, cfg)
    except KeyboardInterrupt:
        if st is not None:
            st.write(force=True, phase="interrupted")
        return EXIT_INTERRUPTED
    except failures as exc:
        print(f"{label}: {exc}", file=sys.stderr)
        if st is not None:
            st.write(force=True, phase="error", error=str(exc))
        return EXIT_FAILURE
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m quadcosim.controller.team --config RUN.toml``; see the module docstring."""
    return process_main(argv, "python -m quadcosim.controller.team", __doc__.splitlines()[0], "controller",
                        fly_team, (LinkClosed, TimeoutError, ConnectionError, RuntimeError, ValueError), status=True)


if __name__ == "__main__":
    sys.exit(main())
